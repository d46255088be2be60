"""The HOG front end: against skimage.feature.hog (the oracle), at every SIMD level, and
through every route that takes templates (match, blocked, candidates, Dask, Localizer and
Map, the command line)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import seqslam_rs as s
from seqslam_rs import Localizer, Map, Params, cli
from seqslam_rs.demo import make_demo

skimage_feature = pytest.importorskip("skimage.feature", reason="the HOG oracle needs scikit-image")

LEVELS = s.simd_levels()
SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
#: Largest difference accepted between our float32 HOG and skimage's float64 one, before
#: quantisation: both sum the same magnitudes in the same order, ours in float32 throughout.
TOLERANCE = 2e-6


def _skimage(frame: np.ndarray, cell: int, bins: int, block: int) -> np.ndarray:
    return skimage_feature.hog(frame, orientations=bins, pixels_per_cell=(cell, cell),
                               cells_per_block=(block, block), block_norm="L2-Hys", feature_vector=True)


def _hog(frames, cell=8, bins=9, block=2, dtype="float32", simd="auto"):
    p = Params(features="hog", hog_cell=cell, hog_bins=bins, hog_block=block,
               template_dtype=dtype, simd=simd)
    return s.make_templates(frames, p)


@st.composite
def hog_cases(draw):
    cell = draw(st.integers(2, 12))
    block = draw(st.integers(1, 3))
    bins = draw(st.sampled_from([1, 2, 3, 4, 6, 8, 9, 12, 18]))
    # Sizes from one block up to above two AVX-512 widths, not divisible by the cell.
    h = draw(st.integers(block * cell, block * cell + 2 * cell + 5))
    w = draw(st.integers(block * cell, max(block * cell, 40) + cell + 3))
    kind = draw(st.sampled_from(["random", "constant", "levels", "stripes"]))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    n = draw(st.integers(1, 3))
    if kind == "constant":
        x = np.full((n, h, w), draw(st.integers(0, 255)), np.uint8)
    elif kind == "levels":  # many gradients exactly on 45 and 90 degree boundaries
        x = (rng.integers(0, 3, (n, h, w)) * 100).astype(np.uint8)
    elif kind == "stripes":
        x = np.broadcast_to(((np.arange(w) // 3) % 2 * 255).astype(np.uint8), (n, h, w)).copy()
    else:
        x = rng.integers(0, 256, (n, h, w), dtype=np.uint8)
    return x, cell, bins, block


@SETTINGS
@given(case=hog_cases())
def test_hog_equals_skimage(case):
    x, cell, bins, block = case
    got = _hog(x, cell, bins, block)
    for i in range(len(x)):
        want = _skimage(x[i], cell, bins, block)
        assert got[i].shape == want.shape
        np.testing.assert_allclose(got[i], want, rtol=0, atol=TOLERANCE)
    q = _hog(x, cell, bins, block, dtype="uint8")
    # uint8 templates are round(255 v) of the float values, half away from zero.
    np.testing.assert_array_equal(q, np.floor(got.astype(np.float64) * 255 + 0.5).astype(np.uint8))
    if np.ptp(x) == 0:
        assert not q.any()


@pytest.mark.parametrize("shape", [(32, 64), (37, 70), (64, 128), (9, 17), (20, 33), (16, 16)])
@pytest.mark.parametrize("cell,bins,block", [(8, 9, 2), (4, 8, 2), (3, 4, 1), (5, 7, 3)])
def test_every_level_gives_the_scalar_bits(shape, cell, bins, block):
    h, w = shape
    if min(h, w) < cell * block:
        pytest.skip("frame smaller than one block")
    rng = np.random.default_rng(h * w + cell)
    x = rng.integers(0, 256, (4, h, w), dtype=np.uint8)
    x[1] = (rng.integers(0, 3, (h, w)) * 120).astype(np.uint8)
    want = _hog(x, cell, bins, block, simd="scalar")
    for level in LEVELS:
        got = _hog(x, cell, bins, block, simd=level)
        assert got.tobytes() == want.tobytes(), level
        assert np.array_equal(_hog(x, cell, bins, block, "uint8", level),
                              _hog(x, cell, bins, block, "uint8", "scalar"))


def test_hog_on_nordland_equals_skimage(nordland):
    summer, winter = nordland
    for frames in (summer[::400], winter[::400]):
        got = _hog(frames)
        for g, f in zip(got, frames):
            np.testing.assert_allclose(g, _skimage(f, 8, 9, 2), rtol=0, atol=TOLERANCE)


def test_template_length_and_errors():
    p = Params(features="hog")
    assert s.make_templates(np.zeros((2, 32, 64), np.uint8), p).shape == (2, 756)
    assert s.make_templates(np.zeros((1, 64, 128), np.uint8), p.replace(hog_cell=16)).shape == (1, 756)
    with pytest.raises(ValueError, match="frames.*16x16"):
        s.make_templates(np.zeros((1, 15, 64), np.uint8), p)
    with pytest.raises((TypeError, ValueError), match="uint8 frames"):
        s.make_templates(np.zeros((1, 32, 64), np.float32), p)
    for field, bad in (("hog_cell", 0), ("hog_bins", 181), ("hog_block", 0), ("features", "sift")):
        with pytest.raises(ValueError, match=field):
            Params(**{"features": "hog", field: bad})
    with pytest.raises(ValueError, match="hog_size"):
        Params(hog_size="64")


def test_params_round_trip_and_set():
    from seqslam_rs.config import dumps_params, parse_set, resolve_params

    p = Params(features="hog", hog_cell=16, hog_bins=12, hog_block=3, hog_size="128x64")
    assert Params.from_dict(p.to_dict()) == p
    assert p.load_size == (128, 64) and Params().load_size == (64, 32)
    q, _ = resolve_params("paper", None, ["features=hog", "hog_cell=16"])
    assert (q.features, q.hog_cell) == ("hog", 16)
    assert "features" in dumps_params(p, None) and parse_set
    assert "hog" in dict(s._core.choices())["features"]


# ---------------------------------------------------------------------------------------
# Routes
# ---------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def route():
    return make_demo(300, seed=3)


def _equal(a, b):
    for k in ("reference_index", "velocity", "score", "ratio", "matched"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=k)


@pytest.mark.parametrize("dtype", ["uint8", "float32"])
def test_match_equals_match_templates_and_blocked(route, dtype):
    # robust's search on HOG templates without lateral shifts (with them, templates are of
    # hog_size frames: tests/test_shift.py covers every route with shifts).
    p = Params.preset("robust", features="hog", template_dtype=dtype, max_shift=0)
    r = s.match(route.reference, route.query, params=p)
    rt, qt = s.make_templates(route.reference, p), s.make_templates(route.query, p)
    assert rt.shape[1] == s._core.template_length(p.compiled, *route.reference.shape[1:])
    _equal(r, s.match_templates(rt, qt, params=p))
    _equal(r, s.match(route.reference, route.query, params=p, max_memory="100KiB"))
    # Candidate search with K >= references is the exhaustive search.
    exact = s.match(route.reference, route.query, params=p.replace(q_window=0))
    _equal(exact, s.match(route.reference, route.query, params=p.replace(q_window=0, candidates=400)))
    ok = np.abs(r.reference_index - np.arange(len(route.query))) <= 3
    assert ok[p.ds:].mean() > 0.8


def test_distributed_equals_match(route):
    pytest.importorskip("distributed")
    from seqslam_rs import distributed

    p = Params(features="hog", n_threads=1)
    want = s.match(route.reference, route.query, params=p)
    got = distributed.match(route.reference, route.query, params=p, workers=1, block=100)
    _equal(want, got)


def test_localizer_and_map_with_hog(route, tmp_path):
    p = Params(features="hog")
    m = Map.from_frames(route.reference, p)
    assert m.templates.shape == (300, s._core.template_length(p.compiled, *route.reference.shape[1:]))
    path = m.save(tmp_path / "hog.map")
    loaded = Map.load(path)
    assert loaded.params.front_end() == p.front_end()
    loc = Localizer(map=loaded)
    got = [loc.step(f) for f in route.query]
    batch = s.match(route.reference, route.query, params=p)
    idx = np.array([-1 if g is None else g.reference_index for g in got])
    np.testing.assert_array_equal(idx[p.ds - 1:], batch.reference_index[p.ds - 1:])
    with pytest.raises(ValueError, match=r"front end \(features='patch'.*map's \(features='hog'"):
        Localizer(params=Params(), map=loaded)
    with pytest.raises(ValueError, match=r"hog_cell=16.*hog_cell=8"):
        Localizer(params=p.replace(hog_cell=16), map=loaded)


def test_cli_features_hog(route, tmp_path, capsys):
    import cv2

    for name, frames in (("ref", route.reference[:120]), ("qry", route.query[:120])):
        (tmp_path / name).mkdir()
        for i, f in enumerate(frames):
            # Files at twice the size: loaded back at hog_size.
            cv2.imwrite(str(tmp_path / name / f"f{i:03d}.png"), cv2.resize(f, (128, 64)))
    out = tmp_path / "out"
    rc = cli.main(["match", str(tmp_path / "ref"), str(tmp_path / "qry"), "--features", "hog",
                   "--set", "hog_size=64x32", "--out", str(out), "--quiet"])
    assert rc == 0
    import json

    summary = json.loads((out / "summary.json").read_text())
    assert summary["parameters"]["features"] == "hog"
    api = s.match(str(tmp_path / "ref"), str(tmp_path / "qry"), features="hog")
    got = np.loadtxt(out / "matches.csv", delimiter=",", skiprows=1, usecols=2, dtype=np.int64)
    np.testing.assert_array_equal(got, api.reference_index)
    rc = cli.main(["learn", str(tmp_path / "ref"), "--features", "hog", "--out", str(tmp_path / "m.map"),
                   "--quiet"])
    assert rc == 0 and Map.load(tmp_path / "m.map").params.features == "hog"
    rc = cli.main(["localise", str(tmp_path / "qry"), "--map", str(tmp_path / "m.map"),
                   "--out", str(tmp_path / "loc"), "--quiet"])
    assert rc == 0


# ---------------------------------------------------------------------------------------
# The z criterion and calibration
# ---------------------------------------------------------------------------------------


def test_z_criterion_is_the_scaled_score(route):
    from seqslam_rs.evaluate import calibrate_threshold
    from seqslam_rs.groundtruth import aligned

    for ds, score in ((10, "mean"), (20, "mean"), (10, "sum")):
        p = Params(ds=ds, score=score, criterion="z", threshold=-3.0)
        r = s.match(route.reference, route.query, params=p)
        root = np.sqrt(ds)
        want = r.score * root if score == "mean" else r.score / root
        np.testing.assert_allclose(r.z, want, rtol=1e-6)
        has = r.reference_index >= 0
        # The core's decision is score < threshold / sqrt(ds) in float32; away from ties it
        # is z < threshold.
        clear = has & (np.abs(r.z + 3.0) > 1e-4)
        np.testing.assert_array_equal(r.matched[clear], (r.z < -3.0)[clear])
    gt = aligned(len(route.reference), len(route.query))
    point = calibrate_threshold(r, gt, 0.9, tolerance=3)
    assert point.precision >= 0.9
    again = s.match(route.reference, route.query, params=r.params.replace(threshold=point.threshold))
    assert again.matched.sum() == point.n_accepted
    with pytest.raises(ValueError, match="precision"):
        calibrate_threshold(r, gt, 1.5)


def test_cli_calibrate(route, tmp_path, capsys):
    import json

    import cv2

    for name, frames in (("ref", route.reference[:100]), ("qry", route.query[:100])):
        (tmp_path / name).mkdir()
        for i, f in enumerate(frames):
            cv2.imwrite(str(tmp_path / name / f"f{i:03d}.png"), f)
    out = tmp_path / "out"
    rc = cli.main(["match", str(tmp_path / "ref"), str(tmp_path / "qry"), "--preset", "robust",
                   "--gt", "aligned", "--tolerance", "3", "--calibrate", "0.9", "--out", str(out)])
    assert rc == 0
    c = json.loads((out / "summary.json").read_text())["calibration"]
    assert c["criterion"] == "z" and c["precision"] >= 0.9 and c["target_precision"] == 0.9
    assert "calibrated on this ground truth" in capsys.readouterr().out
    assert cli.main(["match", str(tmp_path / "ref"), str(tmp_path / "qry"), "--calibrate", "0.9",
                     "--out", str(tmp_path / "o2")]) == 2
    assert "--calibrate needs ground truth" in capsys.readouterr().err


def test_robust_is_the_winner_of_the_leave_one_out_protocol():
    """docs/results/presets.json (python docs/results/presets.py) chose robust's front end
    and its z threshold; the preset is that choice, and paper/openseqslam are unchanged."""
    import json
    from pathlib import Path

    doc = json.loads((Path(__file__).resolve().parents[1] / "docs/results/presets.json").read_text())
    won = Params.from_dict({k: v for k, v in doc["winner_params"].items() if k != "threshold"})
    robust = Params.preset("robust")
    assert robust.front_end() == won.front_end()
    assert (robust.criterion, robust.threshold) == ("z", round(doc["winner_threshold_z"], 2))
    assert robust.replace(threshold=won.threshold) == won
    assert Params.preset("paper") == Params() and Params().features == "patch"
    assert Params.preset("openseqslam").features == "patch"


def test_match_browser_of_a_hog_run(route, tmp_path):
    """The page of a HOG run shows the frames and the matches; HOG templates are not images,
    so no template sheets are drawn (patch runs keep theirs)."""
    import json
    import re

    from seqslam_rs.viewer import write_html

    ref, qry = route.reference[:80], route.query[:80]
    r = s.match(ref, qry, features="hog", keep_matrices=True)
    page = write_html(tmp_path / "p.html", r, ref, qry, None, tolerance=2).read_text()
    d = json.loads(re.search(r'<script id="data" type="application/json">(.*?)</script>', page, re.S)[1])
    assert d["reference_index"] == r.reference_index.tolist()
    assert {"reference_frames", "query_frames"} <= set(d["sheets"])
    assert not any(k.endswith("_templates") for k in d["sheets"])


def test_compare_puts_the_two_front_ends_side_by_side(route, tmp_path):
    import cv2

    from seqslam_rs.studies.compare import run_compare

    for name, frames in (("ref", route.reference[:150]), ("qry", route.query[:150])):
        (tmp_path / name).mkdir()
        for i, f in enumerate(frames):
            cv2.imwrite(str(tmp_path / name / f"f{i:03d}.png"), f)
    res = run_compare(tmp_path / "ref", tmp_path / "qry",
                      variants=["patch=robust,features=patch", "hog=robust,features=hog", "both=robust"],
                      progress=False, ks=())
    assert [res.results[k].params.features for k in ("patch", "hog", "both")] == ["patch", "hog", "patch+hog"]
    for label in ("patch", "hog", "both"):
        want = s.match(res.ref.frames, res.qry.frames, params=res.cfgs[label][0])
        _equal(res.results[label], want)


def test_huge_hog_templates_are_a_memory_error_not_an_abort():
    # 20000 x 20000 frame, one-pixel cells and 180 bins: 72 GB of templates, refused up front.
    frames = np.zeros((1, 20000, 20000), np.uint8)
    p = Params(features="hog", hog_cell=1, hog_block=1, hog_bins=180)
    with pytest.raises(MemoryError, match="frames"):
        s.make_templates(frames, p)
