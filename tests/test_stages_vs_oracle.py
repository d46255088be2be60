"""Each Rust stage against the slow numpy oracle (tests/oracle.py) on random inputs,
at every SIMD level the CPU has, including awkward shapes and memory layouts."""

from __future__ import annotations

import numpy as np
import oracle
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

import seqslam_rs as s
from seqslam_rs import _core

LEVELS = s.simd_levels()
SETTINGS = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _layout(a: np.ndarray, how: str) -> np.ndarray:
    """The same values in another memory layout."""
    if how == "fortran":
        return np.asfortranarray(a)
    if how == "strided":
        big = np.repeat(a, 2, axis=-1)
        return big[..., ::2]
    return a


@st.composite
def frames(draw):
    n = draw(st.integers(1, 3))
    h, w = draw(st.integers(1, 19)), draw(st.integers(1, 19))
    kind = draw(st.sampled_from(["uint8", "float32", "float64", "constant", "two-level"]))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    if kind == "constant":
        x = np.full((n, h, w), draw(st.integers(0, 255)), np.uint8)
    elif kind == "two-level":
        x = rng.choice(np.array([10, 200], np.uint8), size=(n, h, w))
    elif kind == "uint8":
        x = rng.integers(0, 256, (n, h, w), dtype=np.uint8)
    else:
        x = (rng.random((n, h, w)) * 255).astype(kind)
    return _layout(x, draw(st.sampled_from(["c", "fortran", "strided"])))


@SETTINGS
@given(x=frames(), p=st.integers(1, 9), mode=st.sampled_from(["paper", "openseqslam"]),
       dtype=st.sampled_from(["uint8", "float32"]))
def test_patch_normalise(x, p, mode, dtype):
    if mode == "openseqslam":
        dtype = "uint8"
    got = s.patch_normalise(x, patch_size=p, patch_mode=mode, template_dtype=dtype)
    want = oracle.patch_normalise(np.ascontiguousarray(x), p, mode, dtype)
    assert got.shape == want.shape == (x.shape[0], x.shape[1] * x.shape[2])
    if dtype == "uint8":
        assert got.dtype == np.uint8
        np.testing.assert_array_equal(got, want)
    else:
        assert got.dtype == np.float32
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)


def _template_pair(rng, n, m, d, dtype):
    """Random reference [n, d] and query [m, d] templates of ``dtype``."""
    if dtype == "uint8":
        return rng.integers(0, 256, (n, d), dtype=np.uint8), rng.integers(0, 256, (m, d), dtype=np.uint8)
    return rng.normal(size=(n, d)).astype(np.float32), rng.normal(size=(m, d)).astype(np.float32)


@SETTINGS
@given(n=st.integers(1, 11), m=st.integers(1, 11), d=st.integers(1, 200),
       dtype=st.sampled_from(["uint8", "float32"]), seed=st.integers(0, 2**32 - 1),
       layout=st.sampled_from(["c", "fortran", "strided"]))
def test_difference_matrix(n, m, d, dtype, seed, layout):
    ref, qry = _template_pair(np.random.default_rng(seed), n, m, d, dtype)
    want = oracle.difference_matrix(ref, qry, float(d))
    results = []
    for level in LEVELS:
        got = s.difference_matrix(_layout(ref, layout), _layout(qry, layout),
                                  template_dtype=dtype, patch_mode="openseqslam"
                                  if dtype == "uint8" else "paper", simd=level)
        assert got.shape == (n, m) and got.dtype == np.float32
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)
        results.append(got)
    for other in results[1:]:  # bitwise identical across instruction sets
        np.testing.assert_array_equal(other, results[0])


@SETTINGS
@given(n=st.integers(1, 40), m=st.integers(1, 6), r=st.integers(1, 12),
       mode=st.sampled_from(["paper", "openseqslam"]), alphabet=st.integers(2, 50),
       seed=st.integers(0, 2**32 - 1), f64=st.booleans())
def test_normalise_neighbourhood(n, m, r, mode, alphabet, seed, f64):
    rng = np.random.default_rng(seed)
    # A small alphabet makes constant windows (std exactly 0) common.
    D = (rng.integers(0, alphabet, (n, m)) / 7.0).astype(np.float64 if f64 else np.float32)
    got = s.normalise_neighbourhood(D, r_window=r, enhance=mode)
    want = oracle.normalise_neighbourhood(D.astype(np.float64), r, mode)
    assert got.shape == (n, m) and got.dtype == np.float32
    np.testing.assert_array_equal(np.isinf(got), np.isinf(want))
    fin = np.isfinite(want)
    np.testing.assert_allclose(got[fin], want[fin], rtol=1e-4, atol=2e-4)


def _assert_ratio_close(got, want, score, floor):
    """Ratios ``(score - floor) / (second - floor)`` within their float32 conditioning: an
    error of ~1e-5 in ``second`` moves the ratio by ``ratio * 1e-5 / |second - floor|``."""
    with np.errstate(divide="ignore", invalid="ignore"):
        second = floor + (score - floor) / want
        cond = np.where(np.isfinite(second), np.abs(want) * (1 + np.abs(second)) / np.abs(second - floor), 0)
    tol = 1e-4 * np.abs(want) + 1e-5 + 1e-5 * np.nan_to_num(cond)
    same = (got == want) | (np.isnan(got) & np.isnan(want))
    assert (same | (np.abs(got - want) <= tol)).all(), (got, want)


WINDOWS = {"trailing": ("paper", "mean"), "centred": ("paper", "mean"),
           "openseqslam": ("openseqslam", "sum")}


@SETTINGS
@given(n=st.integers(1, 40), m=st.integers(1, 30), ds=st.integers(2, 8),
       window=st.sampled_from(sorted(WINDOWS)), r=st.sampled_from([2, 4, 10]),
       vmin=st.sampled_from([0.5, 0.8, 0.84, 1.0]), span=st.sampled_from([0.0, 0.2, 0.4, 1.0]),
       vstep=st.sampled_from([0.04, 0.1, 0.25]), seed=st.integers(0, 2**32 - 1),
       with_inf=st.booleans())
def test_search(n, m, ds, window, r, vmin, span, vstep, seed, with_inf):
    enhance, score = WINDOWS[window]
    rng = np.random.default_rng(seed)
    DD = rng.random((n, m)).astype(np.float32)
    if enhance == "paper":
        DD = DD * 4 - 2
    if with_inf:
        DD[rng.random((n, m)) < 0.1] = np.inf
    p = s.Params(window=window, enhance=enhance, score=score, ds=ds, vmin=vmin,
                 vmax=vmin + span, vstep=vstep, r_window=r, r_exclude=r)
    vs = s.trajectories(p)["velocities"]
    np.testing.assert_allclose(vs, oracle.velocities(window, ds, vmin, vmin + span, vstep, 1.0))
    floor = oracle._score_floor(window, score, r, len(s.trajectories(p)["query_offsets"]))
    try:
        want = oracle.search(DD.astype(np.float64), window, ds, vs, r, score)
    except ValueError:
        want = None
    lengths_fit = True
    for level in LEVELS:
        try:
            got = s.search(DD, p, simd=level)
        except ValueError as e:
            assert "query" in str(e) or "reference" in str(e)
            lengths_fit = False
            continue
        assert want is not None
        np.testing.assert_array_equal(got.reference_index, want["reference_index"])
        valid = want["reference_index"] >= 0
        np.testing.assert_allclose(got.velocity[valid], want["velocity"][valid], rtol=1e-6)
        np.testing.assert_allclose(got.score[valid], want["score"][valid], rtol=1e-5, atol=1e-5)
        length = ds + ds % 2 + 1 if window == "openseqslam" else ds
        floor = oracle._score_floor(window, score, r, length)
        _assert_ratio_close(got.ratio[valid], want["ratio"][valid], want["score"][valid], floor)
        assert np.isnan(got.score[~valid]).all() and not got.matched[~valid].any()
    event("traverses too short" if not lengths_fit else "compared")
    if not lengths_fit:
        # The core refuses exactly when no query has a full valid trajectory anywhere.
        assert want is None or (want["reference_index"] < 0).all()


@settings(max_examples=60, deadline=None)
@given(preset=st.sampled_from(["paper", "openseqslam"]), n=st.integers(12, 30),
       m=st.integers(12, 30), seed=st.integers(0, 2**32 - 1),
       dtype=st.sampled_from(["uint8", "float32"]))
def test_pipeline_matches_the_chained_oracles(preset, n, m, seed, dtype):
    rng = np.random.default_rng(seed)
    ref = rng.integers(0, 256, (n, 16, 24), dtype=np.uint8)
    qry = np.clip(ref[rng.integers(0, n, m)].astype(int) + rng.integers(-30, 30, (m, 16, 24)),
                  0, 255).astype(np.uint8)
    p = s.Params.preset(preset, ds=6)
    if preset == "paper":
        p = p.replace(template_dtype=dtype)
    got = s.match(ref, qry, params=p, keep_matrices=True)
    rt = oracle.patch_normalise(ref, 8, p.patch_mode, p.template_dtype)
    qt = oracle.patch_normalise(qry, 8, p.patch_mode, p.template_dtype)
    if preset == "openseqslam":
        divisor = float(n)
    else:
        divisor = float(rt.shape[1]) * (16 if dtype == "uint8" else 1)
    D = oracle.difference_matrix(rt.astype(np.float64), qt.astype(np.float64), divisor)
    np.testing.assert_allclose(got.difference, D, rtol=1e-5, atol=1e-5)
    DD = oracle.normalise_neighbourhood(D, p.r_window, p.enhance)
    fin = np.isfinite(DD)
    np.testing.assert_allclose(got.normalised[fin], DD[fin], rtol=1e-4, atol=1e-4)
    vs = s.trajectories(p)["velocities"]
    want = oracle.search(got.normalised.astype(np.float64), p.window, p.ds, vs, p.r_window, p.score)
    np.testing.assert_array_equal(got.reference_index, want["reference_index"])


@pytest.mark.parametrize("level", LEVELS)
def test_each_level_can_be_forced(level):
    rng = np.random.default_rng(1)
    ref = rng.integers(0, 256, (30, 8, 8), dtype=np.uint8)
    r = s.match(ref, ref, simd=level, ds=5)
    ok = r.reference_index >= 0
    assert (r.reference_index[ok] == np.arange(30)[ok]).all()


# Sizes that reach the vector bodies and leave remainders, at every level (the hypothesis
# tests above stay small). On an AVX-512 machine the AVX2 kernels run only when forced.


def _assert_same_bits(results: dict, fields) -> None:
    first = next(iter(results.values()))
    for level, got in results.items():
        for f in fields:
            np.testing.assert_array_equal(getattr(got, f), getattr(first, f), err_msg=f"{level} {f}")


@pytest.mark.parametrize("n,m,d", [(64, 5, 64), (67, 13, 127), (300, 7, 2048 + 33), (7, 300, 191),
                                   (131, 67, 65), (1, 300, 300)])
@pytest.mark.parametrize("dtype", ["uint8", "float32"])
def test_difference_matrix_vector_bodies_at_every_level(n, m, d, dtype):
    # Register tiles of 6 x 4 (AVX-512 uint8) and 4 x 4 templates with partial tiles at
    # both edges; pixels in 64-byte (zmm), 32-byte (ymm) or 16-float steps and a tail.
    ref, qry = _template_pair(np.random.default_rng(n * m + d), n, m, d, dtype)
    want = oracle.difference_matrix(ref, qry, float(d))
    mode = "openseqslam" if dtype == "uint8" else "paper"
    got = {lv: s.difference_matrix(ref, qry, template_dtype=dtype, patch_mode=mode, simd=lv)
           for lv in LEVELS}
    for lv, g in got.items():
        if dtype == "uint8":  # an exact integer sum, divided once
            np.testing.assert_array_equal(g, want.astype(np.float32), err_msg=lv)
        else:
            np.testing.assert_allclose(g, want, rtol=1e-5, atol=1e-6, err_msg=lv)
        np.testing.assert_array_equal(g, got[LEVELS[0]], err_msg=lv)


@pytest.mark.parametrize("n", [64, 77, 141, 300])
@pytest.mark.parametrize("window", sorted(WINDOWS))
def test_search_vector_bodies_at_every_level(n, window):
    # Each velocity searches n - (largest offset) anchors: >= 64 (one register chunk of
    # chunk_avx512 / chunk_avx2) from n = 77 on, with a remainder of scalar anchors.
    enhance, score = WINDOWS[window]
    rng = np.random.default_rng(n)
    m = 24
    DD = rng.random((n, m)).astype(np.float32)
    DD[rng.random((n, m)) < 0.05] = np.inf
    p = s.Params(window=window, enhance=enhance, score=score, ds=6, vmin=0.8, vmax=1.2, vstep=0.1)
    vs = s.trajectories(p)["velocities"]
    want = oracle.search(DD.astype(np.float64), window, p.ds, vs, p.r_window, score)
    got = {lv: s.search(DD, p, simd=lv) for lv in LEVELS}
    for lv, g in got.items():
        np.testing.assert_array_equal(g.reference_index, want["reference_index"], err_msg=lv)
        valid = want["reference_index"] >= 0
        assert valid.sum() >= m - 8
        np.testing.assert_allclose(g.score[valid], want["score"][valid], rtol=1e-5, atol=1e-5)
    _assert_same_bits(got, ["reference_index", "velocity", "score", "ratio", "matched"])


@pytest.mark.parametrize("n", [64, 65, 131, 300])
@pytest.mark.parametrize("r", [2, 10, 11, 32])
def test_normalise_neighbourhood_vector_bodies_at_every_level(n, r):
    # The paper interior runs 8 (zmm) or 4 (ymm) windows per step; n - r leaves remainders.
    rng = np.random.default_rng(n + r)
    D = (rng.random((n, 5)) * 3 + 100).astype(np.float32)
    want = oracle.normalise_neighbourhood(D.astype(np.float64), r, "paper")
    got = {lv: s.normalise_neighbourhood(D, r_window=r, simd=lv) for lv in LEVELS}
    for lv, g in got.items():
        np.testing.assert_allclose(g, want, rtol=1e-4, atol=2e-4, err_msg=lv)
        np.testing.assert_array_equal(g, got[LEVELS[0]], err_msg=lv)


# ---------------------------------------------------------------------------------------
# The robust preset's components (docs/algorithm.md, sections 3b and 4)
# ---------------------------------------------------------------------------------------


@SETTINGS
@given(n=st.integers(1, 40), m=st.integers(1, 40), q=st.integers(1, 25), alphabet=st.integers(2, 50),
       seed=st.integers(0, 2**32 - 1), f64=st.booleans())
def test_normalise_queries(n, m, q, alphabet, seed, f64):
    rng = np.random.default_rng(seed)
    # A small alphabet makes constant windows (std exactly 0) common.
    D = (rng.integers(0, alphabet, (n, m)) / 7.0 - 2).astype(np.float64 if f64 else np.float32)
    want = oracle.normalise_queries(D.astype(np.float32).astype(np.float64), q)
    got = {lv: s.normalise_queries(D, q_window=q, simd=lv) for lv in LEVELS}
    for lv, g in got.items():
        assert g.shape == (n, m) and g.dtype == np.float32
        np.testing.assert_allclose(g, want, rtol=1e-5, atol=1e-5, err_msg=lv)
        np.testing.assert_array_equal(g, got[LEVELS[0]], err_msg=lv)


@pytest.mark.parametrize("n", [1, 15, 16, 17, 33, 300])
@pytest.mark.parametrize("q", [1, 2, 20, 41])
def test_normalise_queries_vector_bodies_at_every_level(n, q):
    # Strips of 16 reference columns with the remainder column by column.
    rng = np.random.default_rng(n + q)
    D = (rng.random((n, 50)) * 3 + 100).astype(np.float32)
    want = oracle.normalise_queries(D.astype(np.float64), q)
    got = {lv: s.normalise_queries(D, q_window=q, simd=lv) for lv in LEVELS}
    for lv, g in got.items():
        np.testing.assert_allclose(g, want, rtol=1e-4, atol=2e-4, err_msg=lv)
        np.testing.assert_array_equal(g, got[LEVELS[0]], err_msg=lv)


@SETTINGS
@given(n=st.integers(1, 40), m=st.integers(2, 30), ds=st.integers(2, 8), ds_min=st.integers(1, 8),
       vmin=st.sampled_from([0.5, 0.8, 1.0]), span=st.sampled_from([0.0, 0.2, 0.4]),
       seed=st.integers(0, 2**32 - 1))
def test_search_with_shortened_sequences(n, m, ds, ds_min, vmin, span, seed):
    ds_min = min(ds_min, ds)
    rng = np.random.default_rng(seed)
    DD = (rng.random((n, m)) * 4 - 2).astype(np.float32)
    p = s.Params(ds=ds, ds_min=ds_min, vmin=vmin, vmax=vmin + span, vstep=0.1)
    vs = s.trajectories(p)["velocities"]
    try:
        want = oracle.search(DD.astype(np.float64), "trailing", ds, vs, p.r_window, "mean", ds_min)
    except ValueError:
        want = None
    for level in LEVELS:
        try:
            got = s.search(DD, p, simd=level)
        except ValueError as e:
            assert "query" in str(e) or "reference" in str(e)
            continue
        assert want is not None
        np.testing.assert_array_equal(got.reference_index, want["reference_index"])
        valid = want["reference_index"] >= 0
        np.testing.assert_allclose(got.score[valid], want["score"][valid], rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(got.velocity[valid], want["velocity"][valid], rtol=1e-6)
        floor = oracle._score_floor("trailing", "mean", p.r_window, ds)
        _assert_ratio_close(got.ratio[valid], want["ratio"][valid], want["score"][valid], floor)
        # The first queries have a match exactly when ds_min of their frames exist.
        short = np.arange(m) < ds - 1
        assert not (valid & short & (np.arange(m) + 1 < ds_min)).any()


@settings(max_examples=40, deadline=None)
@given(n=st.integers(12, 40), m=st.integers(12, 40), seed=st.integers(0, 2**32 - 1),
       q=st.sampled_from([2, 7, 20]), ds=st.integers(3, 10),
       budget=st.sampled_from([None, 1, 3]))
def test_robust_pipeline_matches_the_chained_oracles(n, m, seed, q, ds, budget):
    """The blocked pipeline with both components, in blocks as small as one query (halo rows
    of the query window on both sides) and whole: the chained oracles, and the same bits."""
    rng = np.random.default_rng(seed)
    ref = rng.integers(0, 256, (n, 16, 24), dtype=np.uint8)
    qry = np.clip(ref[rng.integers(0, n, m)].astype(int) + rng.integers(-30, 30, (m, 16, 24)),
                  0, 255).astype(np.uint8)
    p = s.Params.preset("robust", features="patch", max_shift=0, ds=ds, ds_min=(ds + 1) // 2, q_window=q,
                        n_threads=2)
    whole = s.match(ref, qry, params=p, keep_matrices=True)
    rt = oracle.patch_normalise(ref, 8, "paper", "uint8")
    qt = oracle.patch_normalise(qry, 8, "paper", "uint8")
    D = oracle.difference_matrix(rt.astype(np.float64), qt.astype(np.float64), 16.0 * rt.shape[1])
    np.testing.assert_allclose(whole.difference, D, rtol=1e-5, atol=1e-5)
    DD = oracle.normalise_neighbourhood(D, p.r_window, "paper")
    first = s.normalise_neighbourhood(whole.difference, params=p)
    np.testing.assert_allclose(first, DD, rtol=1e-4, atol=1e-4)
    # The second step divides by a std over as few as 2 q_window//2 + 1 values, which can
    # magnify the float32 rounding of the first: compared on the core's first step.
    np.testing.assert_allclose(whole.normalised, oracle.normalise_queries(first, q), rtol=1e-5,
                               atol=1e-5)
    vs = s.trajectories(p)["velocities"]
    want = oracle.search(whole.normalised.astype(np.float64), "trailing", ds, vs, p.r_window,
                         "mean", p.ds_min, floor=-np.sqrt(2 * (q // 2)))
    np.testing.assert_array_equal(whole.reference_index, want["reference_index"])
    valid = want["reference_index"] >= 0
    _assert_ratio_close(whole.ratio[valid], want["ratio"][valid], want["score"][valid],
                        -np.sqrt(2 * (q // 2)))
    if budget is not None:
        # The documented working set (docs/algorithm.md, section 6) for `budget` queries per
        # block: the filled rows with the query window's halo, the searched rows, per thread.
        searched, w = budget + ds - 1, n
        bytes_ = 4 * (searched + 2 * (q // 2)) * w + 4 * searched * w + 2 * (4 * w + 8 * n)
        lay = _core.job_layout(p.compiled, n, m, (0, m, 0, n, bytes_), 2)
        assert lay["across"] == q // 2 and lay["block"] == min(budget, m)
        if budget == 1:
            with pytest.raises(ValueError, match=f"max_memory: expected at least {bytes_} bytes"):
                s.match(ref, qry, params=p, max_memory=bytes_ - 1)
        blocked = s.match(ref, qry, params=p, max_memory=bytes_)
        for f in ("reference_index", "velocity", "score", "ratio", "matched"):
            np.testing.assert_array_equal(getattr(blocked, f), getattr(whole, f), err_msg=f)
