"""seqslam-rs demo: the synthetic route, end to end, in-process."""

from __future__ import annotations

import csv
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from seqslam_rs import MatchResult, Params, cli, match
from seqslam_rs.camera import Preprocess
from seqslam_rs.demo import RENDER_SIZE, make_demo
from seqslam_rs.io import load_traverse


def _summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "seqslam-demo-output"
    t = time.perf_counter()
    rc = cli.main(["demo", "--out", str(out), "--quiet"])
    return rc, out, time.perf_counter() - t


def test_demo_finds_most_of_the_route(demo_run):
    rc, out, elapsed = demo_run
    assert rc == 0
    s = _summary(out)
    m = s["metrics"]
    assert s["command"] == "demo" and s["preset"] == "paper"
    assert m["tolerance"] == 2
    assert m["queries"] == 300 and m["queries_with_truth"] >= 290
    assert m["recall"] >= 0.8
    assert m["precision"] >= 0.8
    assert elapsed < 30  # a few seconds on a laptop; generous for loaded CI machines


def test_demo_writes_what_match_writes(demo_run):
    _, out, _ = demo_run
    for name in ("matches.csv", "result.npz", "summary.json", "ground_truth.csv"):
        assert (out / name).is_file(), name
    with open(out / "matches.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["query", "name", "reference", "velocity", "score", "ratio", "matched"]
    assert len(rows) == 300
    r = MatchResult.load(out / "result.npz")
    assert len(r) == 300 and r.params == Params.preset("paper")
    assert r.difference.shape == (300, 300)  # the demo keeps its small matrices
    s = _summary(out)
    for stage in ("generate", "load_reference", "load_query", "match", "write", "total"):
        assert s["timings"][stage] >= 0
    assert len(os.listdir(out / "frames" / "reference")) == 300
    assert len(os.listdir(out / "frames" / "query")) == 300
    if "matches.png" in s["files"]:
        assert (out / "matches.png").stat().st_size > 0


def test_match_on_the_demo_frames_reproduces_the_demo(demo_run, tmp_path):
    _, out, _ = demo_run
    again = tmp_path / "again"
    rc = cli.main(["match", str(out / "frames" / "reference"), str(out / "frames" / "query"),
                   "--gt", str(out / "ground_truth.csv"), "--tolerance", "2",
                   "--out", str(again), "-q"])
    assert rc == 0
    assert (again / "matches.csv").read_bytes() == (out / "matches.csv").read_bytes()
    assert _summary(again)["metrics"] == _summary(out)["metrics"]


def test_demo_prints_what_it_found(tmp_path, capsys):
    out = tmp_path / "d"
    assert cli.main(["demo", "--out", str(out), "--frames", "120", "--seed", "1"]) == 0
    text = capsys.readouterr().out
    s = _summary(out)
    assert f"recall {s['metrics']['recall']:.3f} within +-2 frames" in text
    assert f"matched {s['metrics']['matched']} of 120" in text
    assert str(out.resolve()) in text and "took" in text


def test_demo_out_is_refused_when_it_exists(tmp_path, capsys):
    out = tmp_path / "d"
    assert cli.main(["demo", "--out", str(out), "--frames", "40", "-q"]) == 0
    capsys.readouterr()
    assert cli.main(["demo", "--out", str(out), "--frames", "40", "-q"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("seqslam-rs: error:") and str(out) in err
    assert cli.main(["demo", "--out", str(out), "--frames", "40", "-q", "--overwrite"]) == 0


def test_demo_default_output_is_under_the_current_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["demo", "--frames", "40", "-q"]) == 0
    assert (tmp_path / "seqslam-demo-output" / "summary.json").is_file()


def test_demo_is_deterministic_for_a_seed(tmp_path):
    a, b, c = make_demo(60, seed=5), make_demo(60, seed=5), make_demo(60, seed=6)
    for k in ("reference", "query", "truth", "positions", "speed"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=k)
    assert not np.array_equal(a.query, c.query)
    outs = []
    for name in ("x", "y"):
        out = tmp_path / name
        assert cli.main(["demo", "--out", str(out), "--frames", "60", "--seed", "5", "-q"]) == 0
        outs.append(out)
    assert (outs[0] / "matches.csv").read_bytes() == (outs[1] / "matches.csv").read_bytes()
    assert _summary(outs[0])["metrics"] == _summary(outs[1])["metrics"]


def test_demo_route_properties():
    d = make_demo(200, seed=2)
    w, h = RENDER_SIZE
    assert d.reference.shape == d.query.shape == (200, h, w)
    assert d.reference.dtype == d.query.dtype == np.uint8
    assert 0.89 <= d.speed.min() and d.speed.max() <= 1.11 and np.ptp(d.speed) > 0.1
    assert np.all(np.diff(d.positions) > 0)
    valid = d.truth >= 0
    assert valid.sum() >= 190
    np.testing.assert_array_equal(d.truth[valid], np.rint(d.positions[valid]))
    # Strong appearance change: the evening is much darker than the day.
    assert d.query.mean() < 0.5 * d.reference.mean()
    with pytest.raises(ValueError, match="frames"):
        make_demo(10)
    with pytest.raises(ValueError, match="seed"):
        make_demo(100, seed=-1)


def test_patch_normalisation_and_velocity_search_matter():
    """The route is designed so that SeqSLAM's ingredients pay off: whole-frame
    normalisation (one patch) and a single velocity do clearly worse than the paper."""
    d = make_demo(300, seed=0)
    pre = Preprocess(size=(64, 32))
    ref, qry = load_traverse(d.reference, pre).frames, load_traverse(d.query, pre).frames

    def recall(**kw):
        r = match(ref, qry, "paper", **kw)
        ok = (r.reference_index >= 0) & (d.truth >= 0) & r.matched
        ok &= np.abs(r.reference_index - d.truth) <= 2
        return ok.sum() / (d.truth >= 0).sum()

    paper = recall()
    assert paper >= 0.8
    assert recall(patch_size=64) < paper - 0.2
    assert recall(vmin=1.0, vmax=1.0) < paper


def test_demo_without_matplotlib(tmp_path, monkeypatch):
    for name in ("matplotlib", "matplotlib.figure", "matplotlib.backends",
                 "matplotlib.backends.backend_agg"):
        monkeypatch.setitem(sys.modules, name, None)
    out = tmp_path / "d"
    assert cli.main(["demo", "--out", str(out), "--frames", "40", "-q"]) == 0
    assert not (out / "matches.png").exists()
    assert "matches.png" not in _summary(out)["files"]


def test_rerunning_the_default_demo_replaces_its_own_output(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["demo", "--quiet", "--frames", "120"]) == 0
    assert cli.main(["demo", "--quiet", "--frames", "120"]) == 0
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "mine.txt").write_text("keep")
    assert cli.main(["demo", "--quiet", "--frames", "120", "--out", "other"]) == 2
    assert (tmp_path / "other" / "mine.txt").read_text() == "keep"
