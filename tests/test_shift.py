"""Lateral shifts (``Params.max_shift``): column-major template layout, the shifted SAD
against a slow numpy oracle, bit-identical results at every SIMD level and on every route
(whole, blocked, Dask, Localizer), real behaviour on sideways-shifted routes (synthetic and
Nordland), errors, and the front end recorded with maps."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st

import seqslam_rs as s
from seqslam_rs import Localizer, Map, Params, _core
from seqslam_rs.errors import InvalidParameter
from seqslam_rs.evaluate import correct_matches
from seqslam_rs.groundtruth import aligned
from seqslam_rs.matching import lower_of
from seqslam_rs.online import stream_result

LEVELS = s.simd_levels()
FIELDS = ("reference_index", "velocity", "score", "ratio", "matched")


# --- the oracle ---------------------------------------------------------------------------

def _grid(p: Params, h: int, w: int) -> tuple[int, int, int, int, int]:
    """(rows, cols, unit, step in grid columns, step in pixels) of one front end's template."""
    if p.features == "patch":
        return h, w, 1, p.patch_size, p.patch_size
    b = p.hog_block
    return h // p.hog_cell - b + 1, w // p.hog_cell - b + 1, b * b * p.hog_bins, 1, p.hog_cell


def _parts(p: Params) -> list[tuple[Params, slice]]:
    """The single front end, or the two parts of features="patch+hog", with their columns."""
    return p.parts() if p.features == "patch+hog" else [(p, slice(None))]


def _fits(p: Params, max_shift: int, h: int, w: int) -> bool:
    """Whether every part keeps a grid column under its largest shift, K = max_shift // step_px."""
    return all(max_shift // g[4] * g[3] < g[1] for g in (_grid(q, h, w) for q, _ in _parts(p)))


def _columns(t: np.ndarray, p: Params, h: int, w: int) -> np.ndarray:
    """Row-major (r, c, k) templates [n, D] to column-major (c, r, k), each part on its grid."""
    out = []
    for q, cols in _parts(p):
        rows, ncol, unit, _, _ = _grid(q, h, w)
        out.append(t[:, cols].reshape(len(t), rows, ncol, unit).transpose(0, 2, 1, 3).reshape(len(t), -1))
    return np.concatenate(out, axis=1)


def _unit(p: Params) -> float:
    """The per-value divisor of Params.sad_divisor for one front end."""
    if p.template_dtype == "float32":
        return 1.0
    return 255.0 if p.features == "hog" else (16.0 if p.patch_mode == "paper" else 1.0)


def _oracle(rt: np.ndarray, qt: np.ndarray, p: Params, h: int, w: int) -> np.ndarray:
    """Shifted differences [N, M] (rows = reference) of one front end's row-major templates
    (made with max_shift=0): per cell the lowest, over s in -K..K, of the mean absolute
    difference of query grid columns x against reference columns x + s step, overlap only,
    times 1 + shift_penalty |s| (folded into the float32 divisor, as the core does)."""
    rows, cols, unit, step, step_px = _grid(p, h, w)
    k = p.max_shift // step_px
    exact = rt.dtype == np.uint8
    R = rt.reshape(len(rt), rows, cols, unit).astype(np.int64 if exact else np.float64)
    Q = qt.reshape(len(qt), rows, cols, unit).astype(R.dtype)
    best = np.full((len(rt), len(qt)), np.inf)
    for shift in range(-k, k + 1):
        c = abs(shift) * step
        q = Q[:, :, : cols - c] if shift >= 0 else Q[:, :, c:]
        r = R[:, :, c:] if shift >= 0 else R[:, :, : cols - c]
        sad = np.abs(r[:, None] - q[None]).reshape(len(rt), len(qt), -1).sum(-1)
        divisor = np.float32(_unit(p) * q[0].size)
        if shift:
            divisor = np.float32(np.float64(divisor) / (1 + p.shift_penalty * abs(shift)))
        value = (sad / np.float64(divisor)).astype(np.float32)
        best = np.minimum(best, value)
    return best.astype(np.float32)


def _assert_oracle(got: np.ndarray, want: np.ndarray) -> None:
    if got.dtype == want.dtype and np.array_equal(got, want):
        return  # bit-equal (always, for uint8 templates: exact sums, one rounding)
    np.testing.assert_allclose(got, want, rtol=2e-6, atol=1e-7)


def _same(a: s.MatchResult, b: s.MatchResult) -> None:
    """The match fields bit for bit (NaN bits included), and the shifts."""
    for f in FIELDS:
        x, y = getattr(a, f), getattr(b, f)
        assert x.dtype == y.dtype and x.shape == y.shape, f
        np.testing.assert_array_equal(x.view(np.uint8), y.view(np.uint8), err_msg=f)
    assert (a.shift is None) == (b.shift is None)
    if a.shift is not None:
        np.testing.assert_array_equal(a.shift, b.shift)


def _lower(a: s.MatchResult, b: s.MatchResult) -> dict:
    pick = b.score < a.score
    return {f: np.where(pick, getattr(b, f), getattr(a, f)) for f in FIELDS}


def _random(n: int, h: int, w: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (n, h, w), dtype=np.uint8)


# --- a sideways-shifted synthetic route -----------------------------------------------------

PAD = 8


def _scene(n: int, h: int = 32, w: int = 64, seed: int = 0) -> np.ndarray:
    """Places along a route, float [n, h, w + 2 PAD]: smooth random scenes (features of
    about 4 px), each blended from its neighbours so consecutive places are related."""
    rng = np.random.default_rng(seed)
    key = rng.random((n // 4 + 2, h // 4, (w + 2 * PAD) // 4)).astype(np.float32)
    t = np.arange(n) / 4
    i, a = t.astype(int), (t - t.astype(int))[:, None, None].astype(np.float32)
    coarse = (1 - a) * key[i] + a * key[i + 1]
    return np.stack([cv2.resize(c, (w + 2 * PAD, h), interpolation=cv2.INTER_CUBIC) for c in coarse])


def _view(scene: np.ndarray, x: int, seed: int, w: int = 64) -> np.ndarray:
    """uint8 frames of the scene from column x (a camera moved sideways), with noise."""
    crop = scene[:, :, x : x + w]
    noise = np.random.default_rng(seed).normal(0, 8, crop.shape)
    return np.clip(crop * 200 + 28 + noise, 0, 255).astype(np.uint8)


@pytest.fixture(scope="module")
def route():
    """120 places; the query camera 8 px to the side of the reference's."""
    scene = _scene(120)
    return _view(scene, PAD, seed=1), _view(scene, 2 * PAD, seed=2)


def _recall(index: np.ndarray, skip: int = 0) -> float:
    """Recall@1 within +-2 frames, same index = same place, after the first `skip` queries
    (those before a full sequence)."""
    n = len(index)
    return float(correct_matches(index, aligned(n, n), tolerance=2)[skip:].mean())


# --- 1. layout and 3. the shifted differences ----------------------------------------------

@pytest.mark.parametrize("h, w", [(32, 64), (24, 40), (20, 37)])
@pytest.mark.parametrize("features", ["patch", "hog", "patch+hog"])
def test_templates_are_the_column_major_permutation(h, w, features):
    """make_templates with max_shift > 0 is make_templates with 0, each part's grid
    transposed to column-major (sizes not divisible by the cell included)."""
    f = _random(5, h, w, seed=h + w)
    p = Params(features=features, max_shift=8).at_frame_size(h, w)
    got = s.make_templates(f, p)
    want = _columns(s.make_templates(f, p.replace(max_shift=0)), p, h, w)
    assert got.dtype == want.dtype
    np.testing.assert_array_equal(got, want)


SIZES = st.tuples(st.integers(8, 40), st.integers(8, 72))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(hw=SIZES, features=st.sampled_from(["patch", "hog", "patch+hog"]), side=st.integers(2, 9),
       block=st.integers(1, 2), bins=st.sampled_from([4, 9]), max_shift=st.integers(1, 40),
       dtype=st.sampled_from(["uint8", "float32"]), mode=st.sampled_from(["paper", "openseqslam"]),
       penalty=st.sampled_from([0.0, 0.05, 0.3]), seed=st.integers(0, 2**31 - 1))
def test_differences_equal_the_oracle(hw, features, side, block, bins, max_shift, dtype, mode,
                                      penalty, seed):
    """On random frames, sizes, patch sizes, HOG cells, shifts and penalties: the layout is
    the permutation, each part's raw difference matrix is the oracle's (bit-equal for
    uint8), and a shift that leaves no column is a ValueError naming max_shift."""
    h, w = hw
    assume(not (mode == "openseqslam" and dtype == "float32"))
    assume(features == "patch" or (h // side >= block and w // side >= block))
    base = Params(features=features, patch_size=side, hog_cell=side, hog_block=block, hog_bins=bins,
                  template_dtype=dtype, patch_mode=mode, ds=4, hog_size=f"{w}x{h}")
    if not _fits(base, max_shift, h, w):
        event("refused: no column left")
        with pytest.raises(ValueError, match="max_shift"):
            base.replace(max_shift=max_shift)
        return
    p = base.replace(max_shift=max_shift, shift_penalty=penalty)
    event(f"compared: K = {max(max_shift // _grid(q, h, w)[4] for q, _ in _parts(p))}")
    ref, qry = _random(20, h, w, seed), _random(14, h, w, seed + 1)
    rt, qt = s.make_templates(ref, p), s.make_templates(qry, p)
    r0, q0 = s.make_templates(ref, base), s.make_templates(qry, base)
    np.testing.assert_array_equal(rt, _columns(r0, p, h, w))
    for part, cols in _parts(p):
        got = s.match_templates(rt[:, cols], qt[:, cols], params=part, keep_matrices=True).difference
        _assert_oracle(got, _oracle(r0[:, cols], q0[:, cols], part, h, w))


# --- 4a. max_shift = 0, and shifts of less than one step --------------------------------

@pytest.mark.parametrize("features", ["patch", "hog", "patch+hog"])
def test_no_shift_is_todays_result(route, features):
    """max_shift=0 is the default and gives today's bits; a max_shift below one step
    (K = 0: only the layout changes) gives the same uint8 matches too."""
    ref, qry = route
    today = s.match(ref, qry, features=features, keep_matrices=True)
    assert Params().max_shift == 0 and "layout" not in Params(features=features).front_end()
    zero = s.match(ref, qry, features=features, max_shift=0, keep_matrices=True)
    assert zero == today
    under = s.match(ref, qry, features=features, max_shift=7, keep_matrices=True)
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(under, f).view(np.uint8), getattr(today, f).view(np.uint8))
    np.testing.assert_array_equal(under.difference, today.difference)


# --- 4b. SIMD levels and threads -------------------------------------------------------------

@pytest.mark.parametrize("h, w", [(32, 64), (24, 40)])
@pytest.mark.parametrize("features", ["patch", "hog"])
@pytest.mark.parametrize("dtype", ["uint8", "float32"])
def test_every_simd_level_gives_the_same_bits(h, w, features, dtype):
    """37 references x 23 queries (full tiles and remainders), templates of 64x32 and
    40x24 frames: templates, raw matrices and matches are the same bits at every SIMD
    level and thread count, and the matrix is the oracle's."""
    ref, qry = _random(37, h, w, 5), _random(23, h, w, 6)
    p = Params(features=features, max_shift=16, ds=5, template_dtype=dtype).at_frame_size(h, w)
    runs = {(lv, nt): s.match(ref, qry, params=p.replace(simd=lv, n_threads=nt), keep_matrices=True)
            for lv in LEVELS for nt in (1, 2)}
    first = runs[("scalar", 1)]
    for key, r in runs.items():
        _same(r, first)
        np.testing.assert_array_equal(r.difference.view(np.uint32), first.difference.view(np.uint32),
                                      err_msg=str(key))
        np.testing.assert_array_equal(s.make_templates(ref, p.replace(simd=key[0])), s.make_templates(ref, p))
    p0 = p.replace(max_shift=0)
    _assert_oracle(first.difference, _oracle(s.make_templates(ref, p0), s.make_templates(qry, p0), p, h, w))


# --- 4d. routes ------------------------------------------------------------------------------

def _budget(p: Params, n: int, m: int, rows: int) -> int:
    """The documented working set of `rows` queries per block (tests/test_blocked.py)."""
    lay = _core.job_layout(p.compiled, n, m, (0, m, 0, n, 1 << 62), 1)
    width, q = lay["c1"] - lay["c0"], lay["across"]
    searched = rows + lay["before"] + lay["after"]
    return 4 * (searched + 2 * q + (searched if q else 0)) * width + 4 * width + 8 * n


@pytest.mark.parametrize("features", ["patch", "hog", "patch+hog"])
def test_routes_agree_bit_for_bit(route, features):
    """On the shifted route ("paper", trailing window, max_shift=8): match, match_templates
    whole and blocked (3 queries per block) and the online Localizer give the same bits;
    patch+hog is the lower of its parts, each shifted by its own step."""
    ref, qry = route
    p = Params.preset("paper", features=features, max_shift=8, n_threads=1)
    want = s.match(ref, qry, params=p, keep_matrices=True)
    rt, qt = s.make_templates(ref, p), s.make_templates(qry, p)
    whole = s.match_templates(rt, qt, params=p, keep_matrices=True)
    blocked = s.match_templates(rt, qt, params=p, keep_matrices=True,
                                max_memory=_budget(_parts(p)[0][0], len(ref), len(qry), 3))
    for r in (whole, blocked):
        _same(r, want)
        np.testing.assert_array_equal(r.difference, want.difference)
        np.testing.assert_array_equal(r.normalised, want.normalised)
    online = stream_result(Localizer(map=Map.from_frames(ref, p)).extend(list(qry)), p, len(ref))
    _same(online, want)
    if features == "patch+hog":
        a, b = (s.match(ref, qry, params=part) for part, _ in p.parts())
        for f, v in _lower(a, b).items():
            np.testing.assert_array_equal(getattr(want, f), v, err_msg=f)


def test_distributed_equals_match(route):
    """seqslam_rs.distributed.match on a one-worker local cluster (two shards, blocks of
    30 queries) gives match's bits with max_shift=8, for every front end."""
    distributed = pytest.importorskip("distributed", reason="needs the extra seqslam_rs[distributed]")
    from seqslam_rs import distributed as sd

    ref, qry = route
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  dashboard_address=":0") as cl, distributed.Client(cl) as client:
        for features in ("patch", "hog", "patch+hog"):
            p = Params(features=features, max_shift=8, n_threads=1)
            got = sd.match(ref, qry, params=p, client=client, block=30, shards=2, progress=False)
            want = s.match(ref, qry, params=p)
            _same(got, want)
            # Each query's shift from the shard that found its match.
            np.testing.assert_array_equal(got.shift, want.shift)


@pytest.mark.parametrize("features", ["patch", "hog", "patch+hog"])
def test_candidates_score_their_anchors_shifted(route, features):
    """Candidate search with max_shift > 0 (docs/algorithm.md, section 2c: a shifted coarse
    shortlist, shifted exact scores): a shortlist that covers the map gives the exhaustive
    shifted search's bits, and a short one still finds the sideways-shifted places."""
    ref, qry = route
    p = Params(features=features, max_shift=8)
    exhaustive = s.match(ref, qry, params=p)
    _same(s.match(ref, qry, params=p.replace(candidates=len(ref))), exhaustive)
    short = s.match(ref, qry, params=p.replace(candidates=5))
    assert _recall(short.reference_index, skip=10) >= _recall(exhaustive.reference_index, skip=10) - 0.02


# --- 4e. real behaviour ----------------------------------------------------------------------

@pytest.mark.parametrize("x", [0, 2 * PAD], ids=["left", "right"])
@pytest.mark.parametrize("features", ["patch", "hog"])
def test_a_sideways_shifted_route_is_matched_with_shifts(features, x):
    """The query camera 8 px to either side: matched with max_shift=8 (measured recall 1.0),
    poorly without (patch 0.0, hog 0.27)."""
    scene = _scene(120)
    ref, qry = _view(scene, PAD, seed=1), _view(scene, x, seed=2)
    shifted = s.match(ref, qry, features=features, max_shift=8)
    plain = s.match(ref, qry, features=features)
    assert _recall(shifted.reference_index, skip=9) >= 0.95
    assert _recall(plain.reference_index, skip=9) <= 0.5
    # The query camera to the left sees the reference's column x at x + 8: shift -8.
    assert np.mean(shifted.shift[9:] == (8 if x > PAD else -8)) > 0.9


def test_nordland_queries_shifted_sideways(nordland):
    """Real data: 200 Nordland places, winter queries seen 6 px (about 10% of the width)
    to the side of the summer references: HOG recall@1 (+-2 frames) with max_shift=8 beats
    max_shift=0 and is that of unshifted crops (measured 0.915 / 0.68 / 0.89)."""
    summer, winter = nordland
    sl, d = slice(2000, 2200), 6
    ref = np.ascontiguousarray(summer[sl, :, : 64 - d])
    qry = np.ascontiguousarray(winter[sl, :, d:])
    aligned_qry = np.ascontiguousarray(winter[sl, :, : 64 - d])
    shifted = _recall(s.match(ref, qry, features="hog", max_shift=8).reference_index)
    plain = _recall(s.match(ref, qry, features="hog").reference_index)
    same_view = _recall(s.match(ref, aligned_qry, features="hog").reference_index)
    assert shifted > plain + 0.15, (shifted, plain)
    assert shifted > 0.85 and shifted >= same_view - 0.03, (shifted, same_view)


# --- 4e'. one shift per traverse (shift_rule="traverse") -------------------------------------

def _one_shift(rt: np.ndarray, qt: np.ndarray, p: Params, k: int, h: int, w: int) -> s.MatchResult:
    """The oracle of one shift of k steps for the whole traverse: per part, the search on
    the values of the column-major templates that overlap under it (this file's grid), no
    penalty, parts combined by the lower score, shift = k steps in pixels (0 without a
    match)."""
    results = []
    for part, cols in _parts(p):
        rows, ncol, unit, step, step_px = _grid(part, h, w)
        kk = int(np.sign(k)) * min(abs(k), (ncol - 1) // step, p.max_shift // step_px)
        c = abs(kk) * step * rows * unit  # values of the columns shifted out
        r_t, q_t = rt[:, cols], qt[:, cols]
        n = r_t.shape[1] - c
        # Query column x against reference column x + shift (docs/algorithm.md, 2c).
        r_sub, q_sub = (r_t[:, c:], q_t[:, :n]) if kk > 0 else (r_t[:, :n], q_t[:, c:])
        plain = part.replace(max_shift=0, shift_penalty=0.0, shift_rule="cell", shift_step=None)
        got = s.match_templates(np.ascontiguousarray(r_sub), np.ascontiguousarray(q_sub), params=plain)
        results.append((got, kk * step_px))
    if len(results) == 1:
        r, shift = results[0][0], np.full(len(qt), results[0][1])
    else:
        (a, sa), (b, sb) = results
        r, shift = lower_of(a, b, p), np.where(b.score < a.score, sb, sa)
    return r, np.where(r.reference_index >= 0, shift, 0)  # 0 for a query without a match


@pytest.mark.parametrize("features", ["patch", "hog", "patch+hog"])
@pytest.mark.parametrize("x", [0, PAD, 2 * PAD])
def test_one_shift_per_traverse_is_the_oracles_lowest_median(features, x):
    """shift_rule="traverse": the result of the single shift (0, -1, +1 columns) whose
    search gives the lowest median score, bit for bit the oracle's; the camera 8 px to
    either side or not at all is found as that shift for every query."""
    scene = _scene(120)
    ref, qry = _view(scene, PAD, seed=1), _view(scene, x, seed=2)
    p = Params(features=features, max_shift=8, shift_rule="traverse").at_frame_size(32, 64)
    rt, qt = s.make_templates(ref, p), s.make_templates(qry, p)
    runs = [_one_shift(rt, qt, p, k, 32, 64) for k in (0, -1, 1)]
    medians = [np.median(r.score[np.isfinite(r.score)]) for r, _ in runs]
    want, want_shift = runs[int(np.argmin(medians))]
    for got in (s.match(ref, qry, params=p), s.match_templates(rt, qt, params=p)):
        for f in FIELDS:
            np.testing.assert_array_equal(getattr(got, f).view(np.uint8), getattr(want, f).view(np.uint8))
        np.testing.assert_array_equal(got.shift, want_shift)
        assert got.params.shift_rule == "traverse"
    assert set(np.unique(got.shift[got.reference_index >= 0])) == {x - PAD}  # the camera's (as 4e)
    assert _recall(got.reference_index, skip=9) >= 0.95


@pytest.mark.parametrize("features", ["patch", "hog", "patch+hog"])
def test_one_known_shift_is_the_oracles_and_runs_online(route, features):
    """shift_step=k compares only the shift of k steps (a part with fewer steps its largest
    of that sign): batch and blocked bit for bit the oracle's, the Localizer's stream the
    batch result; without max_shift it is an error naming shift_step."""
    ref, qry = route
    for k in (-2, -1, 0, 1):
        p = Params(features=features, max_shift=8, shift_step=k).at_frame_size(32, 64)
        want, want_shift = _one_shift(s.make_templates(ref, p), s.make_templates(qry, p), p, k, 32, 64)
        for got in (s.match(ref, qry, params=p), s.match(ref, qry, params=p, max_memory="256KiB")):
            for f in FIELDS:
                np.testing.assert_array_equal(getattr(got, f).view(np.uint8), getattr(want, f).view(np.uint8))
            np.testing.assert_array_equal(got.shift, want_shift)
        online = Localizer(params=p, map=Map.from_frames(ref, p))
        _same(stream_result(online.extend(list(qry)), p, len(ref)), got)
    # A huge penalty on the one shift compared (the camera's, k = 1): the candidate search's
    # coarse values stay in range (it drops the constant factor) and it finds the exhaustive
    # matches.
    heavy = p.replace(shift_step=1, shift_penalty=1e6)
    short, full = (s.match(ref, qry, params=heavy.replace(candidates=c)) for c in (4, None))
    assert np.mean(short.reference_index == full.reference_index) >= 0.9
    with pytest.raises(InvalidParameter, match="^shift_step"):
        Params(shift_step=1)


def test_one_shift_per_traverse_where_it_runs(tmp_path):
    """shift_rule is validated, survives dict / TOML / the command line, is the unshifted
    search with max_shift=0, and with shifts is refused where there is no whole query
    traverse (the Localizer) and for templates of the wrong length, each naming what is
    wrong (Dask: tests/test_distributed.py and test_patch_hog.py, robust's default)."""
    from seqslam_rs import cli
    from seqslam_rs.config import dumps_params, resolve_params

    p = Params(max_shift=8, shift_rule="traverse")
    assert Params.from_dict(p.to_dict()) == p
    (tmp_path / "p.toml").write_text(dumps_params(p))
    assert resolve_params(None, tmp_path / "p.toml")[0] == p
    # Without shifts there is nothing to choose: both rules are the unshifted search, online too.
    unshifted = _random(40, 32, 64, 4)
    _same(s.match(unshifted, unshifted, shift_rule="traverse"), s.match(unshifted, unshifted))
    Localizer(params=Params(shift_rule="traverse"))
    with pytest.raises(InvalidParameter, match=r"^shift_rule: expected one of \['cell', 'traverse'\]"):
        Params(max_shift=8, shift_rule="sequence")
    frames = _random(40, 32, 64, 3)
    with pytest.raises(ValueError, match=r"^shift_rule: expected 'cell' for online localisation"):
        Localizer(params=p, map=Map.from_frames(frames, p.replace(shift_rule="cell")))
    # Frames are checked as for the per-cell rule (the same core call per shift).
    with pytest.raises(ValueError, match="^query"):
        s.match(frames, np.ascontiguousarray(frames[:, :, :32]), params=p)
    with pytest.raises(ValueError, match=r"^templates: expected 2048 values per template"):
        s.match_templates(frames.reshape(40, -1)[:, :960], frames.reshape(40, -1)[:, :960], params=p)
    scene = _scene(60)
    for name, x in (("ref", PAD), ("qry", 2 * PAD)):
        (tmp_path / name).mkdir()
        for i, fr in enumerate(_view(scene, x, seed=len(name))):
            assert cv2.imwrite(str(tmp_path / name / f"{i:04d}.png"), fr)
    out = tmp_path / "run"
    assert cli.main(["match", str(tmp_path / "ref"), str(tmp_path / "qry"), "--out", str(out), "--quiet",
                     "--max-shift", "8", "--shift-rule", "traverse"]) == 0
    import csv
    import json

    assert json.loads((out / "summary.json").read_text())["parameters"]["shift_rule"] == "traverse"
    with open(out / "matches.csv", newline="") as fh:
        shifts = {r["shift_px"] for r in csv.DictReader(fh) if r["shift_px"]}
    assert shifts == {"8"}  # the query camera 8 px to the right


# --- 4f. errors ------------------------------------------------------------------------------

def test_errors_name_the_parameter():
    """Negative or non-int max_shift, a shift leaving no column (per part for patch+hog),
    sad_scale="reference" with shifts, and templates of another frame size than hog_size
    are clear errors naming what is wrong."""
    for bad in (-1, 1.5, 8.0, "8", True, None):
        with pytest.raises(InvalidParameter, match="^max_shift"):
            Params(max_shift=bad)
    assert Params(max_shift=np.int64(8)).max_shift == 8
    with pytest.raises(ValueError, match="^max_shift"):
        Params(max_shift=64)  # 64x32: 8 steps of 8 px leave no patch column
    Params(max_shift=56)
    with pytest.raises(ValueError, match="^max_shift"):
        Params(features="hog", max_shift=56)  # 7 block columns
    with pytest.raises(ValueError, match="^max_shift"):
        Params(features="patch+hog", hog_cell=16, max_shift=48)  # the HOG part: 3 block columns
    f = _random(20, 24, 40, 0)
    with pytest.raises(ValueError, match="^max_shift"):
        s.match(f, f, ds=5, max_shift=40)
    with pytest.raises(InvalidParameter, match="^sad_scale"):
        Params(max_shift=8, sad_scale="reference")
    for features in ("patch", "hog"):
        t = s.make_templates(f, features=features, max_shift=8)
        with pytest.raises(ValueError, match=r"^templates: .*max_shift > 0 .*64x32"):
            s.match_templates(t, t, features=features, max_shift=8, ds=5)


# --- 4g. parameters and maps -----------------------------------------------------------------

def test_params_and_maps_keep_the_layout(route, tmp_path):
    """max_shift survives to_dict/from_dict and map files; the front end records the
    column layout (not max_shift), so a map learned without shifts refuses shifted params
    (and back), while a shifted map serves any max_shift with the batch bits."""
    p = Params(features="hog", max_shift=8)
    assert Params.from_dict(p.to_dict()) == p and p.to_dict()["max_shift"] == 8
    assert p.front_end()["layout"] == "columns" and p.front_end()["hog_size"] == "64x32"
    assert p.front_end() == p.replace(max_shift=16).front_end()
    assert "layout" not in p.replace(max_shift=0).front_end()
    ref, qry = route
    plain = Map.from_frames(ref, p.replace(max_shift=0))
    shifted = Map.load(Map.from_frames(ref, p).save(tmp_path / "shift.map"))
    assert shifted.params.max_shift == 8 and shifted.params.front_end() == p.front_end()
    for params, m in ((p, plain), (p.replace(max_shift=0), shifted)):
        with pytest.raises(ValueError, match=r"^params: the front end \(features='hog'") as e:
            Localizer(params=params, map=m)
        mine, theirs = str(e.value).split("map's")
        assert ("layout='columns'" in mine, "layout='columns'" in theirs) == (m is plain, m is shifted)
    wider = p.replace(max_shift=16)
    got = stream_result(Localizer(params=wider, map=shifted).extend(list(qry)), wider, len(ref))
    _same(got, s.match(ref, qry, params=wider))


def test_difference_matrix_honours_shifts(route):
    """difference_matrix with max_shift > 0 is the matrix match keeps (the shifted SAD),
    not the unshifted SAD of the column-major templates."""
    ref, qry = route
    p = Params(max_shift=8)
    rt, qt = s.make_templates(ref, p), s.make_templates(qry, p)
    got = s.difference_matrix(rt, qt, p)
    np.testing.assert_array_equal(got, s.match(ref, qry, params=p, keep_matrices=True).difference)


# --- the command line ---------------------------------------------------------------------------

def test_cli_max_shift_writes_the_shift_of_each_match(tmp_path, route):
    """`seqslam-rs match --max-shift 8` on image folders of a sideways-shifted route:
    matches.csv gains shift_px (+8 for the matched queries, the query camera 8 px to the
    side), result.npz keeps it, and a run without --max-shift has no such column."""
    import csv

    from seqslam_rs import cli

    ref, qry = route
    for name, frames in (("ref", ref), ("qry", qry)):
        (tmp_path / name).mkdir()
        for i, f in enumerate(frames):
            assert cv2.imwrite(str(tmp_path / name / f"{i:04d}.png"), f)
    out = tmp_path / "run"
    args = ["match", tmp_path / "ref", tmp_path / "qry", "--preset", "paper", "--quiet"]
    assert cli.main([str(a) for a in [*args, "--max-shift", "8", "--out", out]]) == 0
    with open(out / "matches.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    shifts = [int(r["shift_px"]) for r in rows if r["reference"] != "-1"]
    assert shifts and np.mean(np.array(shifts) == 8) > 0.9
    assert all(r["shift_px"] == "" for r in rows if r["reference"] == "-1")
    assert s.MatchResult.load(out / "result.npz").shift is not None
    plain = tmp_path / "plain"
    assert cli.main([str(a) for a in [*args, "--out", plain]]) == 0
    with open(plain / "matches.csv", newline="") as fh:
        assert "shift_px" not in next(csv.reader(fh))


@pytest.mark.parametrize("features", ["patch", "patch+hog"])
def test_the_localizer_reports_the_batch_shift(route, features):
    """Localizer.step gives each match's shift (Match.shift), the batch's bit for bit in
    localise mode, and the stream's MatchResult carries it; slam mode reports it too."""
    from seqslam_rs.online import stream_result

    ref, qry = route
    p = Params(features=features, max_shift=8)
    loc = Localizer(Map.from_frames(ref, p), params=p)
    got = stream_result([loc.step(f) for f in qry], p, len(ref))
    want = s.match(ref, qry, params=p)
    np.testing.assert_array_equal(got.reference_index, want.reference_index)
    np.testing.assert_array_equal(got.shift, want.shift)
    slam = Localizer(params=p, mode="slam")
    steps = [slam.step(f) for f in np.concatenate([ref, qry])]
    assert {m.shift for m in steps[-20:] if m is not None and m.matched} == {8}
    plain = Localizer(Map.from_frames(ref, Params(features=features)), params=Params(features=features))
    assert all(m is None or m.shift is None for m in (plain.step(f) for f in qry))


def test_a_penalty_keeps_real_shifts_and_is_refused_when_negative(route):
    """shift_penalty: a sideways route is still matched at its shift with a penalty of 0.1
    per step; a negative or non-finite penalty is an InvalidParameter naming it."""
    ref, qry = route
    r = s.match(ref, qry, "paper", max_shift=8, shift_penalty=0.1)
    assert _recall(r.reference_index, skip=10) > 0.95 and np.mean(r.shift[10:] == 8) > 0.9
    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(InvalidParameter, match="shift_penalty"):
            Params(max_shift=8, shift_penalty=bad)



def test_patch_hog_reports_the_kept_parts_shift(route):
    """patch+hog where the parts shift differently (patches of 4 px shift by 4, HOG blocks
    of 8-px cells not at all with max_shift=4): each query's shift is that of the part whose
    result was kept (the lower score), batch and Dask alike."""
    ref, qry = route
    p = Params(features="patch+hog", patch_size=4, max_shift=4, ds=10)
    got = s.match(ref, qry, params=p)
    a, b = (s.match(ref, qry, params=part) for part, _ in p.parts())
    assert b.shift is not None and not b.shift.any()  # HOG: K = 0 for this part
    # K = 0 changes only the layout: the HOG part's matches are the unshifted HOG's bits.
    plain = s.match(ref, qry, params=p.parts()[1][0].replace(max_shift=0, hog_size="64x32"))
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(b, f).view(np.uint8), getattr(plain, f).view(np.uint8))
    want = np.where(b.score < a.score, b.shift, a.shift)
    np.testing.assert_array_equal(got.shift, want)
    assert (want != 0).any() and (b.score < a.score).any()


def test_distributed_shift_with_a_report_offset_beyond_the_trajectories():
    """OpenSeqSLAM's window reports start + ds/2, beyond the slowest trajectory's reach:
    with several shards each task holds that reference too, and Dask gives match's shift."""
    distributed = pytest.importorskip("distributed")
    import seqslam_rs.distributed as sd

    scene = _scene(120)
    ref, qry = _view(scene, PAD, seed=1), _view(scene, 2 * PAD, seed=2)
    p = Params(max_shift=8, window="openseqslam", ds=10, vmin=0.1, vmax=0.3, vstep=0.1, r_window=3,
               n_threads=1)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=":0") as cl, distributed.Client(cl) as client:
        got = sd.match(ref, qry, params=p, client=client, block=30, shards=3, progress=False)
    _same(got, s.match(ref, qry, params=p))


def test_what_shifts_nothing_is_refused(route):
    """patch_normalise with shifts is an error naming max_shift (its templates are
    row-major); difference_matrix of patch+hog names features; a matrix's run, where
    max_shift is unused like the patch fields, reports no shift."""
    ref, qry = route
    p = Params(max_shift=8)
    m = s.match_matrix(np.random.default_rng(0).random((60, 60), dtype=np.float32), params=p)
    assert m.shift is None
    with pytest.raises(InvalidParameter, match="max_shift"):
        s.patch_normalise(ref, p)
    with pytest.raises(ValueError, match="features"):
        _core.difference_matrix(s.make_templates(ref, p.replace(features="patch+hog")),
                                s.make_templates(qry, p.replace(features="patch+hog")),
                                p.replace(features="patch+hog").compiled, "auto", 1)


def test_view_of_a_localise_run_shows_its_shifts(tmp_path, route):
    """learn --max-shift 8, localise, view: the page has matches.csv's shifts (not zeros),
    and the map's column-major templates are shown as the frames' patch templates."""
    import csv
    import json
    import re

    from seqslam_rs import cli
    from seqslam_rs.cli.view import write_page

    ref, qry = route
    for name, frames in (("ref", ref), ("qry", qry)):
        (tmp_path / name).mkdir()
        for i, f in enumerate(frames):
            assert cv2.imwrite(str(tmp_path / name / f"{i:04d}.png"), f)
    run = lambda *a: cli.main([str(x) for x in a])  # noqa: E731
    assert run("learn", tmp_path / "ref", "--max-shift", "8", "--out", tmp_path / "r.map", "--quiet") == 0
    assert run("localise", "--map", tmp_path / "r.map", tmp_path / "qry", "--out", tmp_path / "loc",
               "--quiet") == 0
    with open(tmp_path / "loc" / "matches.csv", newline="") as fh:
        csv_shift = [int(r["shift_px"]) if r["shift_px"] else 0 for r in csv.DictReader(fh)]
    assert csv_shift.count(8) > len(csv_shift) // 2
    page = write_page(tmp_path / "loc", tmp_path / "page.html").read_text(encoding="utf-8")
    block = re.search(r'<script id="data" type="application/json">(.*?)</script>', page, re.S)
    assert block and json.loads(block.group(1))["shift"] == csv_shift
