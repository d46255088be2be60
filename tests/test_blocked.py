"""The blocked pipeline: every block size and thread count gives the bits of the
whole-matrix stages, the budget formula of docs/algorithm.md holds, bad budgets are clear
errors, and progress callbacks and interruptions reach the caller."""

from __future__ import annotations

import numpy as np
import oracle
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import seqslam_rs as s
from seqslam_rs import _core
from seqslam_rs.memory import parse_size

SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
FIELDS = ("reference_index", "velocity", "score", "ratio", "matched")


def assert_same_bits(a: s.MatchResult, b: s.MatchResult) -> None:
    for f in FIELDS:
        x, y = getattr(a, f), getattr(b, f)
        assert x.dtype == y.dtype and x.shape == y.shape, f
        if x.dtype.kind == "f":
            np.testing.assert_array_equal(x.view(np.uint32), y.view(np.uint32), err_msg=f)
        else:
            np.testing.assert_array_equal(x, y, err_msg=f)


def budget_for(p: s.Params, n: int, m: int, rows: int, n_threads: int) -> int:
    """The documented working set for ``rows`` queries per block: 4 (B + H + 2 Q) W
    (+ 4 (B + H) W with the normalisation across queries, Q = q_window // 2) + T (4 W + 8 A)."""
    lay = _core.job_layout(p.compiled, n, m, (0, m, 0, n, 1 << 62), n_threads)
    w = lay["c1"] - lay["c0"]
    searched, q = rows + lay["before"] + lay["after"], lay["across"]
    second = searched if q else 0
    return 4 * (searched + 2 * q + second) * w + n_threads * (4 * w + 8 * n)


def whole_stages(rt: np.ndarray, qt: np.ndarray, p: s.Params) -> s.MatchResult:
    """The in-memory path: the whole matrix through the stage functions."""
    D = s.difference_matrix(rt, qt, params=p)
    DD = s.normalise_neighbourhood(D, params=p)
    if p.q_window:
        DD = s.normalise_queries(DD, params=p)
    return s.search(DD, params=p)


PRESETS = {
    "paper-trailing": dict(preset="paper"),
    "paper-centred": dict(preset="paper", window="centred"),
    "paper-float32": dict(preset="paper", template_dtype="float32"),
    "openseqslam": dict(preset="openseqslam"),
    "openseqslam-trailing": dict(preset="openseqslam", window="trailing", score="mean"),
    "robust": dict(preset="robust", features="patch", max_shift=0, ds_min=2),
    "robust-q3": dict(preset="robust", features="patch", max_shift=0, q_window=3, ds_min=0),
}


@SETTINGS
@given(n=st.integers(12, 70), m=st.integers(2, 50), ds=st.integers(2, 12),
       kind=st.sampled_from(sorted(PRESETS)), rows=st.integers(1, 60),
       threads=st.sampled_from([1, 2, 3]), r_exclude=st.sampled_from([0, 2, 10, 40]),
       seed=st.integers(0, 2**32 - 1))
def test_every_block_size_gives_the_whole_bits(n, m, ds, kind, rows, threads, r_exclude, seed):
    spec = dict(PRESETS[kind])
    p = s.Params.preset(spec.pop("preset"), ds=ds, n_threads=threads, r_exclude=r_exclude, **spec)
    L = len(s.trajectories(p)["query_offsets"])
    if m < L:
        m = L
    rng = np.random.default_rng(seed)
    # Few grey levels: ties between anchors and velocities are common.
    ref = rng.integers(0, 4, (n, 8, 8), dtype=np.uint8) * 60
    qry = rng.integers(0, 4, (m, 8, 8), dtype=np.uint8) * 60
    rt, qt = s.patch_normalise(ref, p), s.patch_normalise(qry, p)
    try:
        want = whole_stages(rt, qt, p)
    except ValueError as e:  # the reference is too short for one sequence
        with pytest.raises(ValueError, match="reference"):
            s.match_templates(rt, qt, params=p)
        assert "reference" in str(e)
        return
    budget = budget_for(p, n, m, rows, threads)
    assert _core.job_layout(p.compiled, n, m, (0, m, 0, n, budget), threads)["block"] == min(rows, m)
    assert_same_bits(s.match_templates(rt, qt, params=p, max_memory=budget), want)
    assert_same_bits(s.match(ref, qry, params=p, max_memory=budget), want)
    D = s.difference_matrix(rt, qt, params=p)
    assert_same_bits(s.match_matrix(D, params=p, max_memory=budget), want)
    D64 = np.asfortranarray(D.astype(np.float64))
    assert_same_bits(s.match_matrix(D64, params=p, max_memory=budget), want)


@pytest.mark.parametrize("preset", ["paper", "openseqslam", "robust"])
def test_kept_matrices_equal_the_stages(preset):
    rng = np.random.default_rng(1)
    ref = rng.integers(0, 256, (90, 16, 32), dtype=np.uint8)
    qry = rng.integers(0, 256, (70, 16, 32), dtype=np.uint8)
    # robust's search on patch templates without lateral shifts (the chained stages are one
    # front end's, unshifted).
    p = s.Params.preset(preset, ds=8, **({"ds_min": 4, "features": "patch", "max_shift": 0}
                                         if preset == "robust" else {}))
    rt, qt = s.patch_normalise(ref, p), s.patch_normalise(qry, p)
    D = s.difference_matrix(rt, qt, params=p)
    DD = s.normalise_neighbourhood(D, params=p)
    if p.q_window:
        DD = s.normalise_queries(DD, params=p)
    for budget in (None, budget_for(p, 90, 70, 3, p.n_threads or 2)):
        r = s.match_templates(rt, qt, params=p, keep_matrices=True, max_memory=budget)
        np.testing.assert_array_equal(r.difference, D)
        np.testing.assert_array_equal(r.normalised, DD)
        assert_same_bits(r, s.search(DD, params=p))


@pytest.mark.parametrize("metric", ["cosine", "euclidean", "sad"])
def test_descriptor_blocks_equal_the_whole_matrix(metric):
    rng = np.random.default_rng(2)
    R, Q = rng.standard_normal((150, 96)), rng.standard_normal((97, 96)).astype(np.float32)
    p = s.Params(ds=6)
    want = s.match_matrix(s.distance_matrix(R, Q, metric), params=p)
    for rows in (1, 7, 64, 97):
        got = s.match_descriptors(R, Q, metric=metric, params=p, max_memory=budget_for(p, 150, 97, rows, 2))
        assert_same_bits(got, want)


def test_nordland_blocks_equal_the_whole_matrix(nordland):
    summer, winter = nordland
    ref, qry = summer[:1500], winter[:1200]
    for preset in ("paper", "openseqslam", "robust"):
        extra = {"ds_min": 5, "features": "patch", "max_shift": 0} if preset == "robust" else {}
        p = s.Params.preset(preset, ds=10, **extra)
        rt, qt = s.patch_normalise(ref, p), s.patch_normalise(qry, p)
        want = whole_stages(rt, qt, p)
        for budget in ("1MiB", "3MiB", None):
            assert_same_bits(s.match(ref, qry, params=p, max_memory=budget), want)


@pytest.mark.parametrize("r", list(range(1, 70, 3)) + [64, 65, 66, 67])
def test_normalisation_kernels_at_every_window_and_level(r):
    # Rows longer than the window plus two vector widths reach the vector body, an odd
    # length leaves a remainder; windows beyond 33 values use the scalar cells.
    rng = np.random.default_rng(r)
    D = (rng.random((2 * r + 37, 3)) * 3 + 100).astype(np.float32)
    want = oracle.normalise_neighbourhood(D.astype(np.float64), r, "paper")
    got = {lv: s.normalise_neighbourhood(D, r_window=r, simd=lv) for lv in s.simd_levels()}
    for lv, g in got.items():
        np.testing.assert_allclose(g, want, rtol=1e-4, atol=2e-4, err_msg=lv)
        np.testing.assert_array_equal(g, got["scalar"], err_msg=lv)


def test_constant_windows_are_exactly_zero():
    D = np.full((50, 4), 0.37, np.float32)
    for lv in s.simd_levels():
        assert not s.normalise_neighbourhood(D, simd=lv).any()


def test_too_small_a_budget_names_the_minimum():
    rng = np.random.default_rng(3)
    ref = rng.integers(0, 256, (100, 8, 8), dtype=np.uint8)
    qry = rng.integers(0, 256, (40, 8, 8), dtype=np.uint8)
    p = s.Params(ds=10, n_threads=2)
    least = budget_for(p, 100, 40, 1, 2)
    s.match(ref, qry, params=p, max_memory=least)
    with pytest.raises(ValueError, match=rf"max_memory: expected at least {least} bytes .* 9 halo rows"):
        s.match(ref, qry, params=p, max_memory=least - 1)


@pytest.mark.parametrize("text, want", [
    ("512MiB", 512 * 2**20), ("2 GB", 2 * 10**9), ("1.5GiB", int(1.5 * 2**30)), ("1000", 1000),
    (123, 123), ("64kib", 65536),
])  # fmt: skip
def test_sizes_parse(text, want):
    assert parse_size(text) == want


@pytest.mark.parametrize("bad", ["", "12 parsecs", "-5MiB", "0", 0, -1, "MiB", 1.5, True, None])
def test_bad_sizes_are_named(bad):
    with pytest.raises((ValueError, TypeError), match="max_memory"):
        parse_size(bad)


def test_kept_matrices_that_cannot_fit_say_how_much():
    R = np.ones((10**6, 1), np.float32)
    with pytest.raises(MemoryError, match=r"keep_matrices: .*\[1000000, 1000000\] .* need 7450.58 GiB"):
        s.match_descriptors(R, R, metric="sad", keep_matrices=True)


def _recorder(out: list):
    return lambda done, total: out.append((done, total))


def test_progress_reports_every_block_and_stops_on_an_error():
    rng = np.random.default_rng(4)
    ref = rng.integers(0, 256, (200, 8, 8), dtype=np.uint8)
    qry = rng.integers(0, 256, (120, 8, 8), dtype=np.uint8)
    for preset, passes in (("paper", 1), ("openseqslam", 2)):
        p = s.Params.preset(preset, ds=10, n_threads=1)
        rt, qt = s.patch_normalise(ref, p), s.patch_normalise(qry, p)
        seen: list[tuple[int, int]] = []
        budget = budget_for(p, 200, 120, 25, 1)
        _core.match_templates(rt, qt, p.compiled, False, budget, "auto", 1, _recorder(seen))
        assert seen[-1] == (passes * 120, passes * 120)
        assert len(seen) >= passes * 120 // 25
        assert [d for d, _ in seen] == sorted(d for d, _ in seen)

    def interrupt(done, total):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        _core.match_templates(rt, qt, p.compiled, False, budget, "auto", 1, interrupt)


def test_float64_matrices_beyond_float32_are_errors():
    D = np.random.default_rng(5).random((40, 30))
    D[7, 3] = 1e39
    with pytest.raises(ValueError, match=r"matrix: expected finite float32 values, found 10{39} .*\[7, 3\]"):
        s.match_matrix(D, ds=5)


def test_a_huge_exclusion_equals_the_map_width():
    rng = np.random.default_rng(6)
    ref = rng.integers(0, 256, (60, 8, 8), dtype=np.uint8)
    qry = rng.integers(0, 256, (30, 8, 8), dtype=np.uint8)
    p = s.Params(ds=5, r_exclude=2**61)
    rt, qt = s.patch_normalise(ref, p), s.patch_normalise(qry, p)
    want = whole_stages(rt, qt, p)
    assert_same_bits(s.match_templates(rt, qt, params=p, max_memory=budget_for(p, 60, 30, 4, 2)), want)
    assert np.all(want.ratio[want.reference_index >= 0] == 0)
    core = p.compiled
    parts = [
        (a0, a1,
         _core.run_job(rt[c0:c1], qt, (c0, 60, 0, 30), core, (0, 30, a0, a1, 1 << 30), None, "auto", 1))
        for (a0, a1), (c0, c1) in (((0, 25), (0, 30)), ((25, 60), (0, 60)))
    ]
    assert parts[0][2]["edges"].shape == (30, 120)
    assert_same_bits(s.MatchResult.from_core(_core.merge_jobs(parts, core), p, 60), want)


def test_descriptor_blocks_stay_within_the_budget_and_name_zero_descriptors():
    rng = np.random.default_rng(7)
    R = rng.standard_normal((300, 64)).astype(np.float32)
    Q = rng.standard_normal((200, 64)).astype(np.float32)
    Q[150] = 0
    with pytest.raises(ValueError, match="query: expected non-zero descriptors .* descriptor 150"):
        s.match_descriptors(R, Q, metric="cosine", ds=5, max_memory="64kB")


@pytest.mark.parametrize("bad", [2**64, "99999999TiB", "1" * 400, np.int64(-3)])
def test_sizes_beyond_the_range_are_named(bad):
    with pytest.raises(ValueError, match="max_memory: expected a size"):
        parse_size(bad)


def test_numpy_integer_sizes():
    assert parse_size(np.int64(4096)) == 4096
