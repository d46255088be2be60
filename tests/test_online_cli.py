"""``seqslam-rs learn`` / ``localise`` end to end on tiny generated data."""

from __future__ import annotations

import csv
import json

import cv2
import numpy as np
import pytest
from conftest import NORDLAND

from seqslam_rs import Map, Params, match
from seqslam_rs.cli import main
from seqslam_rs.evaluate import correct_matches
from seqslam_rs.groundtruth import aligned


def _write_frames(folder, frames):
    folder.mkdir()
    for i, f in enumerate(frames):
        cv2.imwrite(str(folder / f"frame{i}.png"), f)


@pytest.fixture()
def route(tmp_path):
    rng = np.random.default_rng(0)
    ref = rng.integers(0, 256, (60, 32, 64), dtype=np.uint8)
    qry = np.clip(ref[5:55].astype(int) + rng.integers(-30, 30, (50, 32, 64)), 0, 255).astype(np.uint8)
    _write_frames(tmp_path / "ref", ref)
    _write_frames(tmp_path / "qry", qry)
    return tmp_path, ref, qry


def test_learn_then_localise_equals_batch(route, capsys):
    tmp, ref, qry = route
    assert main(["learn", str(tmp / "ref"), "--out", str(tmp / "r.map"), "-q"]) == 0
    m = Map.load(tmp / "r.map")
    assert len(m) == 60 and m.frame_shape == (32, 64)
    assert main(["localise", "--map", str(tmp / "r.map"), str(tmp / "qry"), "--out",
                 str(tmp / "out"), "-q"]) == 0
    with open(tmp / "out" / "matches.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 50 and rows[12]["name"] == "frame12.png"
    want = match(ref, qry, params=Params())
    np.testing.assert_array_equal([int(r["reference"]) for r in rows], want.reference_index)
    summary = json.loads((tmp / "out" / "summary.json").read_text())
    assert summary["frames"] == 50 and summary["timings"]["frames_per_second"] > 0


def test_localise_on_a_video_and_errors(route, capsys):
    tmp, ref, qry = route
    video = tmp / "q.avi"
    w = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 32))
    for f in qry:
        w.write(cv2.cvtColor(f, cv2.COLOR_GRAY2BGR))
    w.release()
    assert main(["learn", str(tmp / "ref"), "--out", str(tmp / "r.map"), "-q"]) == 0
    assert main(["learn", str(tmp / "ref"), "--out", str(tmp / "r.map"), "-q"]) == 2
    assert "already exists" in capsys.readouterr().err
    assert main(["localise", "--map", str(tmp / "r.map"), str(video), "--out", str(tmp / "v"),
                 "-q"]) == 0
    assert len((tmp / "v" / "matches.csv").read_text().splitlines()) == 51
    assert main(["localise", "--map", str(tmp / "r.map"), str(video), "--out", str(tmp / "v"),
                 "-q"]) == 2
    (tmp / "bad.map").write_bytes(b"nonsense")
    assert main(["localise", "--map", str(tmp / "bad.map"), str(video), "--out", str(tmp / "w")]) == 2
    assert "not a seqslam_rs map" in capsys.readouterr().err
    assert main(["localise", "--map", str(tmp / "r.map"), str(tmp / "missing"), "--out",
                 str(tmp / "w")]) == 2
    assert not (tmp / "w").exists() and not list(tmp.glob(".w.tmp-*"))
    assert main(["learn", "--help"]) == 0
    assert "examples" in capsys.readouterr().out


def test_learn_and_localise_nordland(tmp_path, capsys):
    if not (NORDLAND / "summer").is_dir():
        pytest.skip(f"Nordland not available: {NORDLAND} is absent (../shared/datasets)")
    assert main(["learn", str(NORDLAND / "summer"), "--every", "4", "--out",
                 str(tmp_path / "s.map"), "-q"]) == 0
    assert main(["localise", "--map", str(tmp_path / "s.map"), str(NORDLAND / "winter"),
                 "--every", "4", "--out", str(tmp_path / "w"), "-q"]) == 0
    with open(tmp_path / "w" / "matches.csv") as f:
        ref = np.array([int(r["reference"]) for r in csv.DictReader(f)])
    recall = correct_matches(ref, aligned(len(ref), len(ref)), tolerance=1).mean()  # -1 never counts
    assert len(ref) == 894 and recall > 0.5, recall


def _video(path, frames, fps):
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (64, 32))
    for f in frames:
        w.write(cv2.cvtColor(f, cv2.COLOR_GRAY2BGR))
    w.release()


def test_localise_ground_truth_metrics_equal_batch(route, capsys):
    tmp, ref, qry = route
    (tmp / "gt.csv").write_text("query,reference\n" + "".join(f"{i},{i + 5}\n" for i in range(50)))
    assert main(["learn", str(tmp / "ref"), "--out", str(tmp / "r.map"), "-q"]) == 0
    assert main(["localise", "--map", str(tmp / "r.map"), str(tmp / "qry"), "--out",
                 str(tmp / "loc"), "--gt", str(tmp / "gt.csv"), "--tolerance", "1"]) == 0
    assert "precision" in capsys.readouterr().out
    assert main(["match", str(tmp / "ref"), str(tmp / "qry"), "--out", str(tmp / "bat"), "-q",
                 "--gt", str(tmp / "gt.csv"), "--tolerance", "1"]) == 0
    online = json.loads((tmp / "loc" / "summary.json").read_text())["metrics"]
    batch = json.loads((tmp / "bat" / "summary.json").read_text())["metrics"]
    assert online == batch and online["recall"] > 0.5
    assert main(["localise", "--map", str(tmp / "r.map"), str(tmp / "qry"), "--out",
                 str(tmp / "x"), "--gt", str(tmp / "missing.csv"), "-q"]) == 2


def test_localise_calibrates_speed_from_timestamps(tmp_path, capsys):
    rng = np.random.default_rng(4)
    ref = rng.integers(0, 256, (80, 32, 64), dtype=np.uint8)
    qry = np.clip(ref[::2].astype(int) + rng.integers(-20, 20, (40, 32, 64)), 0, 255).astype(np.uint8)
    _video(tmp_path / "ref.avi", ref, 10)
    _video(tmp_path / "qry.avi", qry, 5)
    assert main(["learn", str(tmp_path / "ref.avi"), "--out", str(tmp_path / "r.map"), "-q"]) == 0
    assert main(["localise", "--map", str(tmp_path / "r.map"), str(tmp_path / "qry.avi"),
                 "--out", str(tmp_path / "plain"), "-q"]) == 0
    assert "--calibrate-speed" in capsys.readouterr().err  # the rates disagree with v_av = 1
    assert main(["localise", "--map", str(tmp_path / "r.map"), str(tmp_path / "qry.avi"),
                 "--out", str(tmp_path / "cal"), "--calibrate-speed", "-q"]) == 0
    s = json.loads((tmp_path / "cal" / "summary.json").read_text())
    assert abs(s["parameters"]["v_av"] - 2.0) < 1e-6
    with open(tmp_path / "cal" / "matches.csv") as f:
        rows = [r for r in csv.DictReader(f) if int(r["reference"]) >= 0]
    ok = sum(abs(int(r["reference"]) - 2 * int(r["query"])) <= 2 for r in rows)
    assert ok >= 0.8 * len(rows)
    assert main(["localise", "--map", str(tmp_path / "r.map"), str(tmp_path / "qry.avi"),
                 "--out", str(tmp_path / "bad"), "--calibrate-speed", "--set", "v_av=2", "-q"]) == 2


def test_localise_with_tracking(route, capsys):
    tmp, ref, qry = route
    assert main(["learn", str(tmp / "ref"), "--out", str(tmp / "r.map"), "-q"]) == 0
    assert main(["localise", "--map", str(tmp / "r.map"), str(tmp / "qry"), "--out",
                 str(tmp / "out"), "--tracking", "--track-margin", "5", "-q"]) == 0
    with open(tmp / "out" / "matches.csv") as f:
        rows = list(csv.DictReader(f))
    want = match(ref, qry, params=Params())
    np.testing.assert_array_equal([int(r["reference"]) for r in rows], want.reference_index)
    t = json.loads((tmp / "out" / "summary.json").read_text())["tracking"]
    assert (t["margin"], t["full_every"]) == (5, 100)
    assert t["searches"]["tracked"] > 20 and sum(t["searches"].values()) == 41
    assert main(["localise", "--map", str(tmp / "r.map"), str(tmp / "qry"), "--out",
                 str(tmp / "out2"), "--full-every", "5", "-q"]) == 2
    assert "--tracking" in capsys.readouterr().err
