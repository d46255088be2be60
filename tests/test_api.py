"""The public Python API: parameters, results, bad input, threads and the GIL."""

from __future__ import annotations

import threading
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

import seqslam_rs as s
from seqslam_rs import MatchResult, Params, match, match_descriptors, match_matrix


def _route(n=60, seed=0, h=16, w=32):
    rng = np.random.default_rng(seed)
    return rng.integers(0, 256, (n, h, w), dtype=np.uint8)


def test_match_result_fields_and_conventions():
    ref = _route()
    r = match(ref, ref)
    assert isinstance(r, MatchResult) and len(r) == 60 and r.n_reference == 60
    assert r.reference_index.dtype == np.int64
    assert r.velocity.dtype == r.score.dtype == r.ratio.dtype == np.float32
    assert r.matched.dtype == np.bool_
    # Trailing window: the first ds - 1 queries have no full sequence.
    assert (r.reference_index[:9] == -1).all() and np.isnan(r.score[:9]).all()
    assert (r.reference_index[9:] == np.arange(9, 60)).all()
    assert ((r.ratio[9:] >= 0) & (r.ratio[9:] <= 1)).all()
    assert r.difference is None and r.params == Params()


def test_keep_matrices_gives_reference_by_query_views():
    ref, qry = _route(40), _route(30, seed=1)
    r = match(ref, qry, keep_matrices=True)
    assert r.difference.shape == r.normalised.shape == (40, 30)
    want = s.difference_matrix(s.patch_normalise(ref), s.patch_normalise(qry))
    np.testing.assert_array_equal(r.difference, want)


def test_presets_and_overrides():
    p = Params.preset("openseqslam", ds=12)
    assert p.window == "openseqslam" and p.ds == 12 and p.criterion == "ratio"
    t = s.trajectories(p)
    assert len(t["query_offsets"]) == 13 and t["report_offset"] == 6
    assert s.trajectories(Params())["velocities"] == pytest.approx(
        [0.84 + 0.04 * i for i in range(9)])
    with pytest.raises(ValueError, match="preset"):
        Params.preset("nope")
    with pytest.raises(ValueError, match="dss: unknown parameter"):
        match(_route(), _route(), dss=3)


def test_robust_preset_and_its_components():
    p = Params.preset("robust")
    assert (p.q_window, p.ds, p.ds_min, p.window, p.enhance) == (20, 20, 10, "trailing", "paper")
    assert s.trajectories(p)["min_len"] == 10
    assert s.trajectories(Params())["min_len"] == 10  # ds_min = 0: whole sequences only
    # Each component alone is a documented parameter; bad combinations name the field.
    with pytest.raises(ValueError, match="^q_window: expected 0 with enhance='openseqslam'"):
        Params.preset("openseqslam", q_window=20)
    with pytest.raises(ValueError, match="^ds_min: expected 0 or ds with window='centred'"):
        Params(window="centred", ds_min=3)
    Params(window="centred", ds_min=10)  # = ds: nothing shortened
    with pytest.raises(ValueError, match="^ds_min: expected an integer <= 10"):
        Params(ds_min=11)
    with pytest.raises(ValueError, match="^q_window: expected an integer <= 1000"):
        Params(q_window=1001)
    with pytest.raises(ValueError, match="^q_window: expected an integer >= 1"):
        s.normalise_queries(np.zeros((5, 5), np.float32))
    with pytest.raises(ValueError, match="^q_window: expected 0 for online localisation"):
        s.Localizer(params=p)
    # The first queries get a match along the frames they have (at least ds_min).
    ref = _route(60)
    r = match(ref, ref, params=p)
    assert (r.reference_index[:9] == -1).all() and (r.reference_index[9:] >= 0).all()


@pytest.mark.parametrize(
    "field, value",
    [("ds", 1), ("ds", 2.5), ("q_window", -1), ("ds_min", -1), ("ds_min", 1.5),
     ("vmin", 0.0), ("vmax", 0.5), ("vstep", 0.0), ("vstep", -1.0),
     ("r_window", 0), ("n_threads", 0), ("patch_size", 0), ("window", "middle"),
     ("threshold", float("nan")), ("simd", "sse9"), ("ds", True)],
)
def test_bad_parameters_name_the_field(field, value):
    with pytest.raises(ValueError, match=f"^{field}: expected"):
        Params(**{field: value})


def test_openseqslam_patch_mode_needs_uint8_templates():
    with pytest.raises(ValueError, match="template_dtype"):
        Params(patch_mode="openseqslam", template_dtype="float32")


@pytest.mark.parametrize(
    "ref, qry, exc, text",
    [
        (np.zeros((20, 8, 8), np.float32), _route(20, h=8, w=8), TypeError,
         "reference: expected a 3-D uint8"),
        (_route(20, h=8, w=8), np.zeros((20, 64), np.uint8), TypeError, "query: expected a 3-D uint8"),
        (np.zeros((0, 8, 8), np.uint8), _route(20, h=8, w=8), ValueError, "reference"),
        (_route(20, h=8, w=8), np.zeros((20, 8, 0), np.uint8), ValueError, "query"),
        (_route(20, h=8, w=8), _route(20, h=8, w=16), ValueError,
         "query: expected frames of the reference's size"),
        (_route(20, h=8, w=8), _route(5, h=8, w=8), ValueError, "query: expected at least 10 frames"),
        (_route(5, h=8, w=8), _route(20, h=8, w=8), ValueError, "reference: expected at least"),
        ("/nonexistent/folder", _route(20), FileNotFoundError, "nonexistent"),
    ],
)
def test_bad_traverses(ref, qry, exc, text):
    with pytest.raises(exc, match=text):
        match(ref, qry)


def test_bad_matrices():
    D = np.random.default_rng(0).random((30, 30))
    for bad, text in [(np.nan, "matrix: expected finite"), (np.inf, "matrix: expected finite")]:
        E = D.copy()
        E[3, 4] = bad
        with pytest.raises(ValueError, match=text):
            match_matrix(E)
    with pytest.raises(TypeError, match="matrix: expected a 2-D float32 or float64"):
        match_matrix(np.zeros((30, 30), np.int32))
    with pytest.raises(TypeError, match="matrix"):
        match_matrix(np.zeros((30, 30, 1)))
    with pytest.raises(ValueError, match="matrix: expected a non-empty"):
        match_matrix(np.zeros((0, 30)))
    with pytest.raises(ValueError, match=r"matrix: expected finite values of magnitude <= 1e18 or "
                                         r"\+inf"):
        s.search(np.full((30, 30), np.nan))
    with pytest.raises(ValueError, match="NaN, -inf or a larger value"):
        s.search(np.full((30, 30), -np.inf))


def test_match_matrix_and_descriptors_find_a_shifted_route():
    rng = np.random.default_rng(3)
    ref = rng.normal(size=(80, 32)).astype(np.float32)
    qry = ref[10:70] + rng.normal(scale=0.3, size=(60, 32)).astype(np.float32)
    for metric in ["cosine", "euclidean", "sad"]:
        r = match_descriptors(ref, qry, metric=metric)
        ok = r.reference_index >= 0
        assert (r.reference_index[ok] == np.arange(10, 70)[ok]).mean() > 0.95, metric
    dist = s.distance_matrix(ref, qry, "euclidean")
    want = np.linalg.norm(ref[:, None] - qry[None], axis=2)
    np.testing.assert_allclose(dist, want, rtol=1e-4, atol=1e-4)
    r2 = match_matrix(dist.astype(np.float64))
    direct = match_descriptors(ref, qry, metric="euclidean")
    np.testing.assert_array_equal(r2.reference_index, direct.reference_index)
    # The preset is the third positional argument, as in match.
    robust = match_descriptors(ref, qry, "robust", metric="euclidean")
    want = match_matrix(dist.astype(np.float64), "robust")
    np.testing.assert_array_equal(robust.reference_index, want.reference_index)
    assert robust.params == want.params != direct.params
    with pytest.raises(ValueError, match=r"preset: 'euclidean' is a metric.*metric='euclidean'"):
        match_descriptors(ref, qry, "euclidean")
    with pytest.raises(ValueError, match="metric"):
        match_descriptors(ref, qry, metric="manhattan")
    with pytest.raises(ValueError, match="query: expected descriptors of dimension 32"):
        s.distance_matrix(ref, qry[:, :5])
    with pytest.raises(ValueError, match="reference: expected non-zero descriptors"):
        s.distance_matrix(np.zeros((3, 32), np.float32), qry)


def test_result_save_load_round_trip(tmp_path):
    ref, qry = _route(40), _route(35, seed=2)
    r = match(ref, qry, "openseqslam", keep_matrices=True)
    r.extra["note"] = "x"
    path = r.save(tmp_path / "result.npz")
    back = MatchResult.load(path)
    for k in ["reference_index", "velocity", "score", "ratio", "matched", "difference", "normalised"]:
        np.testing.assert_array_equal(getattr(back, k), getattr(r, k))
        assert getattr(back, k).dtype == getattr(r, k).dtype
    assert back.params == r.params and back.n_reference == 40 and back.extra == {"note": "x"}
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="junk.npz: not a seqslam_rs result file"):
        MatchResult.load(tmp_path / "junk.npz")


def test_concurrent_calls_equal_sequential_calls():
    jobs = [(_route(120, seed=i), _route(100, seed=i + 50), preset)
            for i in range(4) for preset in ["paper", "openseqslam"]]
    sequential = [match(a, b, p, n_threads=1) for a, b, p in jobs]
    with ThreadPoolExecutor(4) as ex:
        concurrent = list(ex.map(lambda j: match(j[0], j[1], j[2], n_threads=2), jobs))
    for a, b in zip(sequential, concurrent):
        np.testing.assert_array_equal(a.reference_index, b.reference_index)
        np.testing.assert_array_equal(a.score, b.score)
        np.testing.assert_array_equal(a.ratio, b.ratio)


def test_the_gil_is_released_while_the_core_computes():
    ref = _route(1500, h=32, w=64)
    done = threading.Event()
    ticks = 0

    def work():
        s.difference_matrix(s.patch_normalise(ref), s.patch_normalise(ref), simd="scalar", n_threads=1)
        done.set()

    t = threading.Thread(target=work)
    t.start()
    while not done.is_set():
        ticks += 1
        time.sleep(0.001)
    t.join()
    # With the GIL held for the whole call this loop could not run while it lasted.
    assert ticks > 20


def test_threads_from_the_environment(monkeypatch):
    monkeypatch.setenv("SEQSLAM_RS_THREADS", "0")
    with pytest.raises(ValueError, match="SEQSLAM_RS_THREADS"):
        match(_route(), _route())
    monkeypatch.setenv("SEQSLAM_RS_THREADS", "1")
    monkeypatch.setenv("SEQSLAM_RS_SIMD", "scalar")
    r = match(_route(), _route())
    assert (r.reference_index[9:] == np.arange(9, 60)).all()


def test_match_accepts_folders_and_traverses(tmp_path):
    import cv2

    from seqslam_rs.io import load_traverse

    frames = _route(40, h=32, w=64)
    (tmp_path / "ref").mkdir()
    for i, f in enumerate(frames):
        cv2.imwrite(str(tmp_path / "ref" / f"f{i}.png"), f)
    from_folder = match(str(tmp_path / "ref"), tmp_path / "ref")
    from_traverse = match(load_traverse(str(tmp_path / "ref"), progress=False), frames)
    np.testing.assert_array_equal(from_folder.reference_index, match(frames, frames).reference_index)
    np.testing.assert_array_equal(from_traverse.reference_index, from_folder.reference_index)


def test_non_finite_templates_and_frames_are_errors():
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (60, 16, 32), dtype=np.uint8)
    p = Params(template_dtype="float32")
    rt = s.patch_normalise(frames, p)
    rt[20, 0] = np.nan
    with pytest.raises(ValueError, match=r"reference: expected finite values of magnitude <= 1e18, "
                                         r"found NaN at "
                                         r"\[template, value\] \[20, 0\]"):
        s.match_templates(rt, s.patch_normalise(frames, p), params=p)
    bad = frames.astype(np.float32)
    bad[3, 2, 1] = np.inf
    with pytest.raises(ValueError, match="frames: expected finite values"):
        s.patch_normalise(bad)
    with pytest.raises(ValueError, match="templates: expected finite values"):
        s.Map(rt, p, (16, 32))


@pytest.mark.parametrize("field, value, name", [("ds", 10**12, "ds"), ("vstep", 1e-13, "vstep"),
                                                ("vstep", 1e-300, "vstep"), ("v_av", 1e19, "v_av"),
                                                ("n_threads", 10**6, "n_threads")])
def test_extreme_parameters_are_errors_not_crashes(field, value, name):
    with pytest.raises(ValueError, match=f"^{name}: expected"):
        Params(**{field: value})


def test_velocity_grid_matches_the_documented_rule():
    import oracle

    vs = s.trajectories(vmin=1.0, vmax=1.0099999999, vstep=0.001)["velocities"]
    assert vs == pytest.approx(oracle.velocities("trailing", 10, 1.0, 1.0099999999, 0.001, 1.0))


def test_normalisation_is_shift_invariant():
    rng = np.random.default_rng(0)
    low = (rng.integers(0, 32, (100_000, 1)) / 128.0).astype(np.float32)
    high = np.float32(1e5) + low
    a, b = s.normalise_neighbourhood(low), s.normalise_neighbourhood(high)
    # high holds low to float32's resolution at 1e5 (~0.008): compare within that.
    assert np.abs(a - b).max() < 0.05


def test_openseqslam_index_always_exists_and_ratio_is_defined():
    rng = np.random.default_rng(1)
    D = rng.random((60, 30)).astype(np.float32) + 1
    D[58:] = 0
    r = match_matrix(D, "openseqslam", vmin=0.1, vmax=0.2)
    assert r.reference_index.max() < 60
    i, j = np.arange(100)[:, None], np.arange(40)[None]
    rep = match_matrix(np.where((i - j) % 25 == 0, 0.0, 1.0).astype(np.float32), "openseqslam")
    ok = rep.reference_index >= 0
    assert np.isfinite(rep.ratio[ok]).all() and ((rep.ratio[ok] >= 0) & (rep.ratio[ok] <= 1)).all()


def test_distance_matrix_does_not_depend_on_threads():
    rng = np.random.default_rng(2)
    ref = (100 + 30 * rng.standard_normal((50, 512))).astype(np.float32)
    qry = ref[:29].copy()
    for metric in ["cosine", "euclidean"]:
        one = s.distance_matrix(ref, qry, metric, params=Params(n_threads=1))
        many = s.distance_matrix(ref, qry, metric, params=Params(n_threads=29))
        np.testing.assert_array_equal(one, many)
        assert np.abs(np.diagonal(one[:29])).max() < 1e-2
        assert one.min() >= 0


def test_localizer_map_of_another_template_size_is_an_error():
    from seqslam_rs import _core

    st = _core.OnlineState(Params().compiled, 64, "localise", 0)
    with pytest.raises(ValueError, match="map: expected templates of 64 values"):
        st.step(np.zeros((10, 128), np.uint8), np.zeros(64, np.uint8), None, "auto", 1)


def test_one_docstring_style_and_small_modules():
    """Google-style sections only (no NumPy underlined headers), no module over 600 lines."""
    import re
    from pathlib import Path

    root = Path(s.__file__).parent
    for path in root.rglob("*.py"):
        text = path.read_text(encoding="utf-8")
        numpy_section = r"^\s*(Parameters|Returns|Raises|Attributes|Yields)\n\s*-{3,}$"
        assert not re.search(numpy_section, text, re.M), path
        assert text.count("\n") <= 600, (path, text.count("\n"))
