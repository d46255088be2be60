"""features="patch+hog" (robust's front end): per query, of the patch part and the HOG part
matched on their own, the result with the lower score; on every route that takes
templates (match, match_templates, blocked, candidates, Dask, Localizer and Map, the
command line), each against the parts run separately."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import seqslam_rs as s
from seqslam_rs import Localizer, Map, Params, cli
from seqslam_rs.demo import make_demo
from seqslam_rs.online import stream_result

FIELDS = ("reference_index", "velocity", "score", "ratio", "matched")


@pytest.fixture(scope="module")
def route():
    """The demo route at 64x32 (robust's hog_size)."""
    import cv2

    demo = make_demo(n_frames=200, seed=3)
    small = [np.stack([cv2.resize(f, (64, 32), interpolation=cv2.INTER_AREA) for f in t])
             for t in (demo.reference, demo.query)]
    return type("Route", (), {"reference": small[0], "query": small[1]})


def _lower(a, b):
    """The oracle: per query, b's result where its score is lower, else a's."""
    pick = b.score < a.score
    return {k: np.where(pick, getattr(b, k), getattr(a, k)) for k in FIELDS}


def _same(got, want: dict):
    for k in FIELDS:
        np.testing.assert_array_equal(getattr(got, k), want[k], err_msg=k)


def _fields(r) -> dict:
    return {k: getattr(r, k) for k in FIELDS}


def _parts(ref, qry, p, **kw):
    return [s.match(ref, qry, params=part, **kw) for part, _ in p.parts()]


def test_parts_and_templates(route):
    p = Params.preset("robust")
    assert p.features == "patch+hog" and p.load_size == (64, 32)
    (pa, ca), (pb, cb) = p.parts()
    assert (pa.features, pb.features) == ("patch", "hog") and (ca, cb) == (slice(0, 2048), slice(2048, None))
    assert pa.replace(features="patch+hog") == p == pb.replace(features="patch+hog")
    t = s.make_templates(route.reference, p)
    np.testing.assert_array_equal(t[:, ca], s.make_templates(route.reference, pa))
    np.testing.assert_array_equal(t[:, cb], s.make_templates(route.reference, pb))
    assert t.shape[1] == s._core.template_length(p.compiled, 32, 64) == 2048 + 756
    assert p.front_end()["hog_size"] == "64x32" and p.front_end()["patch_size"] == 8
    # Frames of another size: hog_size becomes theirs (the templates depend on it).
    small = route.reference[:, :16, :32].copy()
    assert s.make_templates(small, p).shape[1] == 512 + 3 * 1 * 36
    assert p.at_frame_size(16, 32).hog_size == "32x16" and Params().at_frame_size(16, 32) == Params()


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), noise=st.integers(0, 120), ds=st.integers(4, 12),
       dtype=st.sampled_from(["uint8", "float32"]), keep=st.booleans())
def test_match_is_the_lower_part_per_query(seed, noise, ds, dtype, keep):
    rng = np.random.default_rng(seed)
    ref = rng.integers(0, 256, (40, 16, 24), dtype=np.uint8)
    qry = np.clip(np.roll(ref, 2, axis=0).astype(int) + rng.integers(-noise, noise + 1, ref.shape),
                  0, 255).astype(np.uint8)
    p = Params(features="patch+hog", hog_cell=4, hog_size="24x16", ds=ds, template_dtype=dtype)
    got = s.match(ref, qry, params=p, keep_matrices=keep)
    a, b = _parts(ref, qry, p, keep_matrices=keep)
    _same(got, _lower(a, b))
    if keep:
        # The matrices: the patch part's raw differences, the lower normalised cell.
        np.testing.assert_array_equal(got.difference, a.difference)
        np.testing.assert_array_equal(got.normalised, np.minimum(a.normalised, b.normalised))


def test_every_route_equals_match(route):
    # The parts' own results combined: the per-cell shift rule (one shift for the whole
    # traverse is chosen on the combined result: tests/test_shift.py).
    p = Params.preset("robust", shift_rule="cell")
    want = s.match(route.reference, route.query, params=p)
    _same(want, _lower(*_parts(route.reference, route.query, p)))
    rt, qt = s.make_templates(route.reference, p), s.make_templates(route.query, p)
    assert s.match_templates(rt, qt, params=p) == want
    assert s.match_templates(rt, qt, params=p, max_memory="1MiB") == want
    # Candidates (exhaustive when K covers the map, and a shortlist per part).
    p0 = p.replace(q_window=0)
    exact = s.match(route.reference, route.query, params=p0)
    _same(s.match(route.reference, route.query, params=p0.replace(candidates=400)), _fields(exact))
    short = s.match(route.reference, route.query, params=p0.replace(candidates=8))
    _same(short, _lower(*_parts(route.reference, route.query, p0.replace(candidates=8))))
    # A front end that does not apply (a matrix) runs once.
    m = s.match(route.reference, route.query, params=Params(ds=10), keep_matrices=True).difference
    _same(s.match_matrix(m, params=p0), _fields(s.match_matrix(m, params=p0.replace(features="patch"))))


def test_refused_where_it_cannot_apply(route):
    p = Params.preset("robust")
    rt = s.make_templates(route.reference, p)
    with pytest.raises(ValueError, match="^features: expected 'patch' or 'hog'"):
        s.difference_matrix(rt, rt, p)
    small = s.make_templates(route.reference[:, :16, :32].copy(), p)
    # Templates of other frames than hog_size says are named, not split wrongly.
    with pytest.raises(ValueError, match=r"templates: expected 2804 values per template .*64x32"):
        s.match_templates(small, small, params=p)
    # The core's job entry points take one front end (the distributed layer runs the parts).
    with pytest.raises(ValueError, match="^features: expected 'patch' or 'hog' in run_job"):
        s._core.run_job(rt, rt, (0, 200, 0, 200), p.compiled, (0, 200, 0, 200, 1 << 30), None, "auto", 1)
    with pytest.raises(ValueError, match="hog_size"):
        Params(features="patch+hog", hog_size="8x8")
    with pytest.raises(ValueError, match="template_dtype"):
        Params(features="patch+hog", patch_mode="openseqslam", template_dtype="float32")


def test_distributed_equals_match(route):
    pytest.importorskip("distributed")
    from seqslam_rs import distributed

    p = Params.preset("robust", n_threads=1)
    want = s.match(route.reference, route.query, params=p)
    got = distributed.match(route.reference, route.query, params=p, workers=1, block=80, shards=2,
                            progress=False)
    assert got == want


def test_localizer_and_map(route, tmp_path):
    from seqslam_rs.online import ROBUST_ONLINE as p  # the robust preset as it runs online

    batch = s.match(route.reference, route.query, params=p)
    m = Map.from_frames(route.reference, p)
    loaded = Map.load(m.save(tmp_path / "both.map"))
    assert loaded.params.front_end() == p.front_end()
    loc = Localizer(map=loaded)
    assert stream_result(loc.extend(list(route.query)), p, len(route.reference)) == batch
    assert loc.last_search == "full"
    with pytest.raises(ValueError, match=r"front end \(features='hog'.*map's \(features='patch\+hog'"):
        Localizer(params=p.replace(features="hog"), map=loaded)
    # Slam mode learns both parts; its map is their templates side by side.
    slam = Localizer(params=p, mode="slam")
    slam.extend(list(route.query[:50]))
    np.testing.assert_array_equal(slam.map.templates, s.make_templates(route.query[:50], p))
    # Frames of another size set hog_size from the map.
    small = route.reference[:, :16, :32].copy()
    ms = Map.from_frames(small, p)
    assert ms.params.hog_size == "32x16" and Localizer(params=p, map=ms).params.hog_size == "32x16"


def test_cli_match_and_learn(route, tmp_path):
    import cv2

    for name, frames in (("ref", route.reference[:120]), ("qry", route.query[:120])):
        (tmp_path / name).mkdir()
        for i, f in enumerate(frames):
            cv2.imwrite(str(tmp_path / name / f"f{i:03d}.png"), cv2.resize(f, (128, 64)))
    out = tmp_path / "out"
    assert cli.main(["match", str(tmp_path / "ref"), str(tmp_path / "qry"), "--preset", "robust",
                     "--out", str(out), "--quiet"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["parameters"]["features"] == "patch+hog"
    api = s.match(str(tmp_path / "ref"), str(tmp_path / "qry"), "robust")
    got = np.loadtxt(out / "matches.csv", delimiter=",", skiprows=1, usecols=2, dtype=np.int64)
    np.testing.assert_array_equal(got, api.reference_index)
    assert cli.main(["learn", str(tmp_path / "ref"), "--features", "patch+hog",
                     "--out", str(tmp_path / "m.map"), "--quiet"]) == 0
    assert Map.load(tmp_path / "m.map").params.features == "patch+hog"
    assert cli.main(["localise", str(tmp_path / "qry"), "--map", str(tmp_path / "m.map"),
                     "--out", str(tmp_path / "loc"), "--quiet"]) == 0
