"""The seqslam-rs command line, end to end on tiny generated data (and on the real datasets
in ../shared/datasets when they are present)."""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

import seqslam_rs
from seqslam_rs import MatchResult, Params, cli
from seqslam_rs.camera import Preprocess
from seqslam_rs.demo import make_demo
from seqslam_rs.io import load_traverse

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10: tomli, if installed
    try:
        import tomli as tomllib  # type: ignore[no-redef]
    except ModuleNotFoundError:
        tomllib = None  # type: ignore[assignment]

needs_toml = pytest.mark.skipif(
    tomllib is None, reason="reading TOML needs Python 3.11+ or the tomli package")

DATASETS = Path(__file__).resolve().parents[1].parent / "shared" / "datasets"
COLUMNS = ["query", "name", "reference", "velocity", "score", "ratio", "matched"]
N = 40  # frames per generated traverse


# ---------------------------------------------------------------------------------------
# Helpers
# ---------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def route():
    return make_demo(N, seed=7)


def _write_folder(folder: Path, frames: np.ndarray) -> Path:
    folder.mkdir(parents=True)
    for i, f in enumerate(frames):
        assert cv2.imwrite(str(folder / f"frame{i}.png"), f)
    return folder


def _write_video(path: Path, frames: np.ndarray, fps: float = 10.0) -> Path:
    h, w = frames.shape[1:]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (w, h))
    assert writer.isOpened()
    for f in frames:
        writer.write(cv2.cvtColor(f, cv2.COLOR_GRAY2BGR))
    writer.release()
    return path


@pytest.fixture()
def folders(tmp_path, route):
    """Reference and query folders of the synthetic route (frame0.png ... frame39.png)."""
    return (_write_folder(tmp_path / "ref", route.reference),
            _write_folder(tmp_path / "qry", route.query))


def _run(args, capsys=None):
    rc = cli.main([str(a) for a in args])
    if capsys is None:
        return rc
    out, err = capsys.readouterr()
    return rc, out, err


def _error_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, f"expected one line on stderr, got {err!r}"
    assert lines[0].startswith("seqslam-rs: error: "), lines[0]
    return lines[0]


def _read_csv(path: Path) -> tuple[list[str], list[dict]]:
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        return list(reader.fieldnames or []), list(reader)


def _summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text(encoding="utf-8"))


def _leftovers(parent: Path) -> list[str]:
    return sorted(p.name for p in parent.iterdir() if p.name.startswith("."))


def _assert_results_equal(a: MatchResult, b: MatchResult) -> None:
    for k in ("reference_index", "velocity", "score", "ratio", "matched"):
        x, y = getattr(a, k), getattr(b, k)
        assert x.dtype == y.dtype, k
        np.testing.assert_array_equal(x, y, err_msg=k)
    assert a.params == b.params and a.n_reference == b.n_reference


# ---------------------------------------------------------------------------------------
# match: outputs
# ---------------------------------------------------------------------------------------


def test_match_folders_writes_csv_npz_and_summary(tmp_path, folders, capsys):
    ref, qry = folders
    out = tmp_path / "out"
    rc, stdout, err = _run(["match", ref, qry, "--out", out], capsys)
    assert rc == 0, err
    assert sorted(os.listdir(out)) == ["matches.csv", "result.npz", "summary.json"]
    assert f"wrote {out}" in stdout and "matched" in stdout

    # matches.csv: one row per query, the documented columns.
    header, rows = _read_csv(out / "matches.csv")
    assert header == COLUMNS
    assert len(rows) == N
    assert [int(r["query"]) for r in rows] == list(range(N))

    # result.npz reloads losslessly and equals a direct match() on the same frames.
    loaded = MatchResult.load(out / "result.npz")
    pre = Preprocess(size=(64, 32))
    direct = seqslam_rs.match(load_traverse(ref, pre, progress=False).frames,
                              load_traverse(qry, pre, progress=False).frames)
    _assert_results_equal(loaded, direct)
    assert loaded.extra["reference_names"] == [f"frame{i}.png" for i in range(N)]
    again = MatchResult.load(loaded.save(tmp_path / "again.npz"))
    _assert_results_equal(again, loaded)
    assert again.extra == loaded.extra

    # The CSV says what the result says.
    idx = np.array([int(r["reference"]) for r in rows])
    np.testing.assert_array_equal(idx, loaded.reference_index)
    assert (idx[: Params().ds - 1] == -1).all()
    assert [r["matched"] == "1" for r in rows] == loaded.matched.tolist()
    for r, v, s, q in zip(rows, loaded.velocity, loaded.score, loaded.ratio, strict=True):
        for text, value in ((r["velocity"], v), (r["score"], s), (r["ratio"], q)):
            if np.isnan(value):
                assert text == ""  # no sequence: an empty cell
            else:
                assert np.float32(float(text)) == value

    # summary.json
    s = _summary(out)
    for key in ("parameters", "versions", "timings", "frames", "skipped", "metrics",
                "inputs", "preprocess", "results", "preset", "command", "files"):
        assert key in s, key
    assert s["command"] == "match" and s["preset"] == "paper"
    assert Params.from_dict(s["parameters"]) == Params()
    assert set(s["versions"]) >= {"seqslam_rs", "numpy", "opencv", "python"}
    assert s["versions"]["seqslam_rs"] == seqslam_rs.__version__
    assert s["versions"]["opencv"] == cv2.__version__
    for stage in ("load_reference", "load_query", "match", "write", "total"):
        assert isinstance(s["timings"][stage], float) and s["timings"][stage] >= 0
    assert s["frames"] == {"reference": N, "query": N}
    assert s["skipped"] == [] and s["metrics"] is None and s["ground_truth"] is None
    assert s["results"]["matched"] == int(loaded.matched.sum())
    assert s["files"] == ["matches.csv", "result.npz", "summary.json"]


def test_match_on_videos(tmp_path, route):
    ref = _write_video(tmp_path / "ref.avi", route.reference)
    qry = _write_video(tmp_path / "qry.avi", route.query)
    out = tmp_path / "out"
    assert _run(["match", ref, qry, "--out", out, "--quiet"]) == 0
    header, rows = _read_csv(out / "matches.csv")
    assert header == COLUMNS and len(rows) == N
    s = _summary(out)
    assert s["inputs"]["reference"]["kind"] == s["inputs"]["query"]["kind"] == "video"
    assert s["frames"] == {"reference": N, "query": N}
    r = MatchResult.load(out / "result.npz")
    assert r.extra["query_names"] == list(range(N))


def test_every_and_size_and_crop_apply(tmp_path, folders):
    ref, qry = folders
    out = tmp_path / "out"
    args = ["match", ref, qry, "--out", out, "--quiet", "--every", "2", "--size", "32x16",
            "--crop", "0,0,128,60", "--set", "ds=5"]
    assert _run(args) == 0
    s = _summary(out)
    assert s["frames"] == {"reference": N // 2, "query": N // 2}
    assert s["inputs"]["reference"]["size"] == [32, 16]
    assert s["preprocess"]["crop"] == [0, 0, 128, 60] and s["parameters"]["ds"] == 5
    assert MatchResult.load(out / "result.npz").extra["query_names"][:2] == [
        "frame0.png", "frame2.png"]


def test_plot_and_keep_matrices(tmp_path, folders):
    pytest.importorskip("matplotlib")
    ref, qry = folders
    out = tmp_path / "out"
    assert _run(["match", ref, qry, "--out", out, "-q", "--plot", "--keep-matrices"]) == 0
    assert (out / "matches.png").stat().st_size > 0
    r = MatchResult.load(out / "result.npz")
    assert r.difference.shape == r.normalised.shape == (N, N)
    out2 = tmp_path / "out2"
    assert _run(["match", ref, qry, "--out", out2, "-q", "--plot"]) == 0
    assert MatchResult.load(out2 / "result.npz").difference is None  # not kept by default


# ---------------------------------------------------------------------------------------
# Ground truth
# ---------------------------------------------------------------------------------------


def test_gt_with_an_aligned_csv(tmp_path, route):
    # The query is the reference itself, darker, noisier and shifted in brightness: the
    # ground truth is index-aligned, query i = reference i.
    rng = np.random.default_rng(0)
    noisy = np.clip(route.reference * 0.6 + 20 + rng.normal(0, 6, route.reference.shape),
                    0, 255).astype(np.uint8)
    ref = _write_folder(tmp_path / "ref", route.reference)
    qry = _write_folder(tmp_path / "qry", noisy)
    gt = tmp_path / "aligned.csv"
    gt.write_text("query,reference\n" + "".join(f"{i},{i}\n" for i in range(N)))
    out = tmp_path / "out"
    assert _run(["match", ref, qry, "--gt", gt, "--tolerance", "1", "--out", out, "-q"]) == 0
    s = _summary(out)
    m = s["metrics"]
    assert s["ground_truth"]["format"] == "csv" and s["ground_truth"]["tolerance"] == 1
    assert m["queries_with_truth"] == N and m["tolerance"] == 1
    assert m["queries_with_sequence"] == N - (Params().ds - 1)
    assert m["matched"] == s["results"]["matched"]
    assert m["recall"] >= 0.7 and m["precision"] >= 0.9
    assert m["fraction_correct_with_sequence"] >= 0.9
    for key in ("precision", "recall", "fraction_correct_with_sequence"):
        assert 0.0 <= m[key] <= 1.0

    # The word "aligned" gives the same truth, without a file.
    out2 = tmp_path / "out2"
    assert _run(["match", ref, qry, "--gt", "aligned", "--tolerance", "1", "--out", out2,
                 "-q"]) == 0
    assert _summary(out2)["metrics"] == m


def test_gt_pairs_of_the_varying_speed_route(tmp_path, folders, route, capsys):
    ref, qry = folders
    gt = tmp_path / "gt.csv"
    gt.write_text("query,reference\n" + "".join(f"{q},{r}\n" for q, r in route.truth_pairs()))
    out = tmp_path / "out"
    rc, stdout, _ = _run(["match", ref, qry, "--gt", gt, "--tolerance", "2", "--out", out],
                         capsys)
    assert rc == 0
    m = _summary(out)["metrics"]
    assert "recall" in stdout and "precision" in stdout
    assert m["queries_with_truth"] == int((route.truth >= 0).sum())
    assert m["recall"] >= 0.6


def test_gt_prints_and_records_the_threshold_free_figures(tmp_path, folders, route, capsys):
    from seqslam_rs import evaluate as ev
    from seqslam_rs import groundtruth as G

    ref, qry = folders
    gt_file = tmp_path / "gt.csv"
    gt_file.write_text("query,reference\n" + "".join(f"{q},{r}\n" for q, r in route.truth_pairs()))
    out = tmp_path / "out"
    rc, stdout, _ = _run(["match", ref, qry, "--gt", gt_file, "--out", out], capsys)
    assert rc == 0
    m = _summary(out)["metrics"]
    # the same numbers as evaluate() with its defaults on the run's result
    e = ev.evaluate(MatchResult.load(out / "result.npz"), G.from_csv(gt_file, N, N))
    assert m["statistic"] == e.statistic and m["position"] == e.position == "reported"
    assert m["auc"] == e.auc and m["recall_at_100p"] == e.recall_at_100p.recall
    assert m["r_at_1"] == e.accept_all.recall
    assert 0 < m["recall_at_100p"] <= m["r_at_1"] <= 1 and 0 < m["auc"] <= m["r_at_1"]
    assert (f"AUC {m['auc']:.3f}, recall at 100% precision {m['recall_at_100p']:.3f}, "
            f"R@1 {m['r_at_1']:.3f}") in stdout
    assert "error at the reported frame" in stdout


def test_gt_aligned_warns_when_the_lengths_differ(tmp_path, route, capsys):
    ref = _write_folder(tmp_path / "ref", route.reference)
    short = _write_folder(tmp_path / "short", route.query[:30])
    rc, _, err = _run(["match", ref, short, "--gt", "aligned", "--out", tmp_path / "a"], capsys)
    assert rc == 0
    assert ("warning: --gt aligned: aligned ground truth pairs query i with reference i, but "
            "the reference has 40 frames and the query 30 (25% apart): references 30..39 are "
            "never correct") in err
    # a frame short of the reference is within the slack: no warning
    near = _write_folder(tmp_path / "near", route.query[:39])
    rc, _, err = _run(["match", ref, near, "--gt", "aligned", "--out", tmp_path / "b"], capsys)
    assert rc == 0 and "warning" not in err


def test_gt_with_every_maps_source_indices(tmp_path, folders):
    ref, qry = folders
    gt = tmp_path / "aligned.csv"
    gt.write_text("".join(f"{i},{i}\n" for i in range(N)))  # no header, 0-based
    out = tmp_path / "out"
    args = ["match", ref, ref, "--gt", gt, "--every", "2", "--set", "ds=5", "--out", out, "-q"]
    assert _run(args) == 0
    m = _summary(out)["metrics"]
    assert m["queries_with_truth"] == N // 2
    assert m["recall"] == pytest.approx((N // 2 - 4) / (N // 2))  # all but the first ds-1


def _write_xy(path: Path, metres: np.ndarray) -> Path:
    path.write_text("x,y\n" + "".join(f"{x:.3f},0\n" for x in metres))
    return path


def test_gt_positions_give_radius_truth_and_errors_in_metres(tmp_path, folders, route, capsys):
    ref, qry = folders
    # 10 m between reference frames; the query's true route positions
    ref_xy = _write_xy(tmp_path / "ref.csv", np.arange(N) * 10.0)
    qry_xy = _write_xy(tmp_path / "qry.csv", route.positions * 10.0)
    out = tmp_path / "out"
    rc, stdout, _ = _run(["match", ref, qry, "--gt-positions", ref_xy, qry_xy, "--radius", "15",
                          "--set", "threshold=1e9", "--out", out], capsys)
    assert rc == 0 and "errors of the matches" in stdout
    s = _summary(out)
    m, info = s["metrics"], s["ground_truth"]
    assert info["format"] == "positions" and info["radius_m"] == 15 and m["tolerance"] == 0
    idx = np.array([int(r["reference"]) for r in _read_csv(out / "matches.csv")[1]])
    err = np.abs(idx * 10.0 - route.positions * 10.0)[idx >= 0]
    assert m["mean_error_m"] == pytest.approx(err.mean(), abs=0.01)
    assert m["max_error_m"] == pytest.approx(err.max(), abs=0.01)
    assert m["correct_matches"] == int((err <= 15).sum())
    # --every keeps the source frames' positions: every second row of the files
    out2 = tmp_path / "out2"
    assert _run(["match", ref, ref, "--gt-positions", ref_xy, ref_xy, "--every", "2",
                 "--set", "ds=5", "--out", out2, "-q"]) == 0
    assert _summary(out2)["metrics"]["queries_with_truth"] == N // 2


def test_gt_positions_offset_maps_rows_to_source_frames(tmp_path, folders):
    ref, qry = folders
    # The query file starts 3 frames late (its row k is source frame k + 3) and stops 2
    # early; the reference file starts 2 late. Queries 0-2 and N-2.. have no truth.
    ref_xy = _write_xy(tmp_path / "ref.csv", np.arange(2, N) * 10.0)
    qry_xy = _write_xy(tmp_path / "qry.csv", np.arange(3, N - 2) * 10.0)
    out = tmp_path / "out"
    assert _run(["match", ref, ref, "--gt-positions", ref_xy, qry_xy, "--positions-offset", "2", "3",
                 "--radius", "5", "--set", "ds=5", "--out", out, "-q"]) == 0
    s = _summary(out)
    info, m = s["ground_truth"], s["metrics"]
    assert info["positions_offset"] == [2, 3] and info["frames_without_position"] == [2, 5]
    assert m["queries_with_truth"] == N - 5
    # Self-match: query q's truth is reference q (references 0, 1 sit at row 0's 20 m, so
    # query 3's truth is reference 3 alone at radius 5).
    assert m["recall"] == pytest.approx((N - 5 - 1) / (N - 5))  # all but query 3 (< ds)


def test_gt_positions_of_a_video_with_every_map_onto_its_frames(tmp_path):
    # 23 frames kept every 5th (0, 5, ..., 20): the file has one row per source frame, 23,
    # which a count from the kept frames alone (20 + 5) would refuse.
    import cv2

    video = tmp_path / "v.avi"
    w = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (64, 32), False)
    rng = np.random.default_rng(0)
    for _ in range(23):
        w.write(rng.integers(0, 256, (32, 64), dtype=np.uint8))
    w.release()
    xy = _write_xy(tmp_path / "xy.csv", np.arange(23) * 10.0)
    out = tmp_path / "o"
    assert _run(["match", video, video, "--every", "5", "--set", "ds=2", "--gt-positions", xy, xy,
                 "--radius", "1", "--out", out, "-q"]) == 0
    m = _summary(out)["metrics"]
    assert m["queries_with_truth"] == 5 and m["recall"] == pytest.approx(4 / 5)


def test_a_self_match_decodes_its_source_once(tmp_path, folders, monkeypatch):
    ref, _ = folders
    from seqslam_rs.cli import match as match_command

    calls = []
    real = match_command._load

    def counted(*a, **k):
        calls.append(a[1])
        return real(*a, **k)

    monkeypatch.setattr(match_command, "_load", counted)
    assert _run(["match", ref, str(ref) + "/", "--set", "ds=5", "--out", tmp_path / "o", "-q"]) == 0
    assert len(calls) == 1
    assert _summary(tmp_path / "o")["inputs"]["query"]["frames"] == N


def test_gt_positions_are_checked_before_any_frame_is_decoded(tmp_path, folders, capsys, monkeypatch):
    ref, qry = folders
    bad = tmp_path / "bad.txt"
    bad.write_text("1 0 0 0 0 1 0 0 0 0 1\n")  # 11 numbers
    from seqslam_rs.cli import match as match_command

    def no_decoding(*a, **k):
        raise AssertionError("frames were decoded before the position files were checked")

    monkeypatch.setattr(match_command, "_load", no_decoding)
    rc, _, err = _run(["match", ref, qry, "--gt-positions", bad, bad, "--out", tmp_path / "o", "-q"],
                      capsys)
    assert rc == 2 and "bad.txt, line 1: expected 2 values, found 11" in _error_line(err)


@pytest.mark.parametrize("extra, text", [
    (["--radius", "10"], "--radius, --positions-format and --positions-offset need --gt-positions"),
    (["--gt", "aligned", "--gt-positions", "{r}", "{r}"], "--gt-positions replaces --gt"),
    (["--gt-positions", "{r}", "{short}"], "has 5 positions, the query has 40 source frames"),
    (["--gt-positions", "{r}", "{nope}"], "not found"),
])
def test_gt_positions_usage_errors(tmp_path, folders, capsys, extra, text):
    ref, qry = folders
    files = {"r": _write_xy(tmp_path / "r.csv", np.arange(N) * 10.0),
             "short": _write_xy(tmp_path / "short.csv", np.arange(5) * 10.0),
             "nope": tmp_path / "nope.csv"}
    args = [a.format(**files) for a in extra]
    rc, _, err = _run(["match", ref, qry, *args, "--out", tmp_path / "o", "-q"], capsys)
    assert rc == 2 and text in _error_line(err)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("content, text", [
    ("query,reference\n0,999\n", "out of range"),
    ("1,2,3,4\n", "columns"),
])
def test_bad_ground_truth_is_a_usage_error(tmp_path, folders, capsys, content, text):
    ref, qry = folders
    gt = tmp_path / "gt.csv"
    gt.write_text(content)
    rc, _, err = _run(["match", ref, qry, "--gt", gt, "--out", tmp_path / "o", "-q"], capsys)
    assert rc == 2
    line = _error_line(err)
    assert str(gt) in line and text in line
    assert not (tmp_path / "o").exists()


def test_missing_ground_truth_file(tmp_path, folders, capsys):
    ref, qry = folders
    missing = tmp_path / "nope.csv"
    rc, _, err = _run(["match", ref, qry, "--gt", missing, "--out", tmp_path / "o"], capsys)
    assert rc == 2 and str(missing) in _error_line(err)


# ---------------------------------------------------------------------------------------
# Parameters and TOML
# ---------------------------------------------------------------------------------------


@needs_toml
def test_dump_config_round_trips_through_config(tmp_path, folders, capsys):
    rc, text, _ = _run(["match", "--preset", "openseqslam", "--set", "ds=12",
                        "--set", "vmax=1.3", "--dump-config"], capsys)
    assert rc == 0
    want = Params.preset("openseqslam", ds=12, vmax=1.3)
    data = tomllib.loads(text)
    assert set(data) == {f for f in Params.__dataclass_fields__} - {"n_threads", "candidates", "shift_step"}
    assert Params.from_dict(data) == want
    path = tmp_path / "params.toml"
    path.write_text(text, encoding="utf-8")

    # --config FILE --dump-config prints the same parameter set.
    rc, text2, _ = _run(["match", "--config", path, "--dump-config"], capsys)
    assert rc == 0 and tomllib.loads(text2) == data

    # ... and a run with it uses exactly these parameters.
    ref, qry = folders
    out = tmp_path / "out"
    assert _run(["match", ref, qry, "--config", path, "--out", out, "-q"]) == 0
    assert Params.from_dict(_summary(out)["parameters"]) == want
    assert MatchResult.load(out / "result.npz").params == want


@needs_toml
def test_config_preset_key_and_set_precedence(tmp_path, capsys):
    path = tmp_path / "p.toml"
    path.write_text('preset = "openseqslam"\nds = 14\n')
    rc, text, _ = _run(["match", "--config", path, "--set", "ds=16", "--dump-config"], capsys)
    assert rc == 0
    assert Params.from_dict(tomllib.loads(text)) == Params.preset("openseqslam", ds=16)
    # --preset on the command line wins over the file's preset key.
    rc, text, _ = _run(["match", "--preset", "paper", "--config", path, "--dump-config"], capsys)
    assert Params.from_dict(tomllib.loads(text)) == Params(ds=14)
    # --set parses TOML-like scalars and bare words.
    rc, text, _ = _run(["match", "--set", "window=centred", "--set", "eps=1e-5",
                        "--set", "n_threads=3", "--set", 'simd="scalar"', "--dump-config"], capsys)
    p = Params.from_dict(tomllib.loads(text))
    assert (p.window, p.eps, p.n_threads, p.simd) == ("centred", 1e-5, 3, "scalar")


@needs_toml
@pytest.mark.parametrize("content, key", [
    ("dss = 3\n", "dss"),
    ("ds = 1\n", "ds"),
    ('window = "middle"\n', "window"),
    ("[table]\nds = 3\n", "table"),
])
def test_bad_config_is_exit_2_naming_the_key(tmp_path, folders, capsys, content, key):
    path = tmp_path / "bad.toml"
    path.write_text(content)
    ref, qry = folders
    out = tmp_path / "out"
    rc, _, err = _run(["match", ref, qry, "--config", path, "--out", out], capsys)
    assert rc == 2
    line = _error_line(err)
    assert f"error: {key}:" in line and str(path) in line
    assert not out.exists()


@needs_toml
def test_invalid_toml_and_bad_set(tmp_path, capsys):
    path = tmp_path / "broken.toml"
    path.write_text("ds = = 3\n")
    rc, _, err = _run(["match", "--config", path, "--dump-config"], capsys)
    assert rc == 2 and "invalid TOML" in _error_line(err) and str(path) in err
    rc, _, err = _run(["match", "--set", "ds", "--dump-config"], capsys)
    assert rc == 2 and "key=value" in _error_line(err)
    rc, _, err = _run(["match", "--set", "vmin=abc", "--dump-config"], capsys)
    assert rc == 2 and "error: vmin:" in _error_line(err)
    rc, _, err = _run(["match", "--config", tmp_path / "missing.toml", "--dump-config"], capsys)
    assert rc == 2 and "missing.toml" in _error_line(err)


def test_config_without_a_toml_reader_is_a_clean_error(tmp_path, monkeypatch, capsys):
    path = tmp_path / "p.toml"
    path.write_text("ds = 12\n")
    monkeypatch.setitem(sys.modules, "tomllib", None)
    monkeypatch.setitem(sys.modules, "tomli", None)
    rc, _, err = _run(["match", "--config", path, "--dump-config"], capsys)
    assert rc == 2 and "tomli" in _error_line(err)
    # Writing needs no TOML library.
    rc, text, _ = _run(["match", "--set", "ds=12", "--dump-config"], capsys)
    assert rc == 0 and "ds = 12" in text.splitlines()


# ---------------------------------------------------------------------------------------
# Usage errors, failures and atomic output
# ---------------------------------------------------------------------------------------


def test_existing_out_is_refused_unless_overwrite(tmp_path, folders, capsys):
    ref, qry = folders
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").write_text("{}")
    rc, _, err = _run(["match", ref, qry, "--out", out, "-q"], capsys)
    assert rc == 2
    line = _error_line(err)
    assert str(out) in line and "--overwrite" in line
    assert os.listdir(out) == ["summary.json"]
    rc, _, err = _run(["match", ref, qry, "--out", out, "-q", "--overwrite"], capsys)
    assert rc == 0, err
    assert sorted(os.listdir(out)) == ["matches.csv", "result.npz", "summary.json"]
    assert _leftovers(tmp_path) == []


def test_overwrite_never_replaces_a_foreign_folder(tmp_path, folders, capsys):
    ref, qry = folders
    precious = tmp_path / "precious"
    precious.mkdir()
    (precious / "thesis.tex").write_text("years of work")
    rc, _, err = _run(["match", ref, qry, "--out", precious, "-q", "--overwrite"], capsys)
    assert rc == 2 and "not a seqslam-rs output folder" in _error_line(err)
    assert (precious / "thesis.tex").read_text() == "years of work"


@pytest.mark.parametrize("which", ["reference", "query"])
def test_missing_folder_is_one_line_naming_it(tmp_path, folders, capsys, which):
    ref, qry = folders
    missing = tmp_path / "no-such-folder"
    args = [missing, qry] if which == "reference" else [ref, missing]
    rc, _, err = _run(["match", *args, "--out", tmp_path / "out"], capsys)
    assert rc == 2
    line = _error_line(err)
    assert str(missing) in line and which in line
    assert not (tmp_path / "out").exists()


def test_empty_folder_and_unsupported_file(tmp_path, folders, capsys):
    ref, _ = folders
    empty = tmp_path / "empty"
    empty.mkdir()
    rc, _, err = _run(["match", ref, empty, "--out", tmp_path / "o"], capsys)
    assert rc == 2 and str(empty) in _error_line(err)
    txt = tmp_path / "notes.txt"
    txt.write_text("hello")
    rc, _, err = _run(["match", txt, ref, "--out", tmp_path / "o"], capsys)
    assert rc == 2 and str(txt) in _error_line(err)


def test_corrupt_image_fails_without_skip_bad_and_is_recorded_with_it(tmp_path, route, capsys):
    ref = _write_folder(tmp_path / "ref", route.reference)
    qry = _write_folder(tmp_path / "qry", route.query)
    bad = ref / "frame5.png"
    bad.write_bytes(b"\x89PNG\r\n\x1a\n this is not an image")
    out = tmp_path / "out"
    rc, _, err = _run(["match", ref, qry, "--out", out, "-q"], capsys)
    assert rc == 1
    line = _error_line(err)
    assert "frame5.png" in line and "--skip-bad" in line
    assert not out.exists() and _leftovers(tmp_path) == []

    rc, _, err = _run(["match", ref, qry, "--out", out, "--skip-bad", "-q"], capsys)
    assert rc == 0, err
    s = _summary(out)
    assert s["frames"] == {"reference": N - 1, "query": N}
    assert len(s["skipped"]) == 1
    assert s["skipped"][0]["traverse"] == "reference"
    assert s["skipped"][0]["name"] == "frame5.png" and s["skipped"][0]["reason"]
    assert "frame5.png" not in MatchResult.load(out / "result.npz").extra["reference_names"]

    # Without --quiet the skip is reported as a one-line warning.
    rc, _, err = _run(["match", ref, qry, "--out", out, "--skip-bad", "--overwrite"], capsys)
    assert rc == 0
    assert any(ln.startswith("seqslam-rs: warning: reference:") and "frame5.png" in ln
               for ln in err.splitlines())


@pytest.mark.parametrize("exc, code", [(RuntimeError("disk on fire"), 1),
                                       (KeyboardInterrupt(), 130)])
def test_interrupted_write_leaves_nothing(tmp_path, folders, monkeypatch, capsys, exc, code):
    ref, qry = folders
    out = tmp_path / "results"
    calls = []

    def boom(path, summary):
        calls.append(sorted(os.listdir(Path(path).parent)))  # the others are written
        raise exc

    monkeypatch.setattr(cli.output, "write_json", boom)
    rc, _, err = _run(["match", ref, qry, "--out", out, "-q"], capsys)
    assert rc == code
    assert calls == [["matches.csv", "result.npz"]]
    line = _error_line(err)
    assert ("disk on fire" in line) if code == 1 else ("interrupted" in line)
    assert not out.exists()
    assert sorted(os.listdir(tmp_path)) == ["qry", "ref"]  # no temporary folder either


def test_interrupted_overwrite_keeps_the_old_output(tmp_path, folders, monkeypatch):
    ref, qry = folders
    out = tmp_path / "results"
    assert _run(["match", ref, qry, "--out", out, "-q"]) == 0
    before = (out / "summary.json").read_bytes()

    def boom(path, result):
        raise RuntimeError("no space left")

    monkeypatch.setattr(cli.output, "write_matches_csv", boom)
    assert _run(["match", ref, qry, "--out", out, "-q", "--overwrite"]) == 1
    assert (out / "summary.json").read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["qry", "ref", "results"]


def test_core_errors_are_one_line_with_traceback_only_with_debug(tmp_path, route, capsys):
    ref = _write_folder(tmp_path / "ref", route.reference)
    short = _write_folder(tmp_path / "short", route.query[:5])  # shorter than ds = 10
    # errors.SequenceTooShort: bad input, exit 2 like every UsageError
    rc, _, err = _run(["match", ref, short, "--out", tmp_path / "o", "-q"], capsys)
    assert rc == 2
    assert "query" in _error_line(err) and "Traceback" not in err
    rc, _, err = _run(["match", ref, short, "--out", tmp_path / "o", "--debug", "-q"], capsys)
    assert rc == 2
    assert "Traceback" in err and err.strip().splitlines()[-1].startswith("seqslam-rs: error:")


def test_argparse_errors_are_exit_2_one_line(tmp_path, capsys):
    for args in (["match", "a", "b", "--size", "64"], ["match", "a", "b", "--every", "0"],
                 ["match", "a", "b", "--crop", "1,2,3"], ["nope"], ["--bogus"],
                 ["match", "a", "b", "--preset", "fancy"], ["match", "a"],
                 ["demo", "--frames", "5"]):
        rc, _, err = _run(args, capsys)
        assert rc == 2, args
        _error_line(err)


def _parsers(parser, path=()):
    """(command path, parser) of the top-level parser and every (sub)command's."""
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _parsers(sub, (*path, name))


def test_help_has_examples_for_every_subcommand(capsys):
    for path, parser in _parsers(cli.build_parser()):
        rc, out, _ = _run([*path, "--help"], capsys)
        assert rc == 0 and "examples:" in out and "seqslam-rs" in out, path
        for action in parser._actions:  # every option and argument says what it is
            assert action.help, (path, action.option_strings or action.dest)
    rc, out, _ = _run(["--version"], capsys)
    assert rc == 0 and seqslam_rs.__version__ in out


def test_python_dash_m_help():
    proc = subprocess.run([sys.executable, "-m", "seqslam_rs", "--help"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "usage: seqslam-rs" in proc.stdout
    for name in ("match", "demo", "study", "learn", "localise"):
        assert name in proc.stdout
    proc = subprocess.run([sys.executable, "-m", "seqslam_rs", "match", "x", "y"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and proc.stderr.startswith("seqslam-rs: error:")


def test_non_ascii_output_path(tmp_path, folders, capsys):
    ref, qry = folders
    out = tmp_path / "résultats – 出力 ✓"
    rc, stdout, err = _run(["match", ref, qry, "--out", out], capsys)
    assert rc == 0, err
    assert str(out) in stdout
    assert _summary(out)["frames"]["query"] == N
    assert len(MatchResult.load(out / "result.npz")) == N


def test_nested_output_parent_is_created(tmp_path, folders):
    ref, qry = folders
    out = tmp_path / "a" / "b" / "c"
    assert _run(["match", ref, qry, "--out", out, "-q"]) == 0
    assert (out / "matches.csv").is_file()


# ---------------------------------------------------------------------------------------
# One parser for every command
# ---------------------------------------------------------------------------------------


def test_every_command_is_in_the_one_parser(capsys):
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    assert set(sub.choices) == {"match", "demo", "study", "learn", "localise", "view", "loops"}
    for command in (["study", "blur"], ["learn"], ["localise"], ["view"], ["loops"], ["study", "nope"]):
        rc, _, err = _run([*command, "--no-such-option"], capsys)
        assert rc == 2, command
        _error_line(err)  # one line, "seqslam-rs: error: ..."


# ---------------------------------------------------------------------------------------
# Real data (../shared/datasets; skipped when absent)
# ---------------------------------------------------------------------------------------


def _dataset(*parts: str) -> Path:
    path = DATASETS.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"real dataset not available: {path} is absent (../shared/datasets)")
    return path


def _first(folder: Path, n: int, dest: Path) -> Path:
    """A folder of links to the first n images of folder (natural order)."""
    from seqslam_rs.io import list_images

    paths, names, _ = list_images(folder)
    dest.mkdir()
    for p, name in zip(paths[:n], names[:n], strict=True):
        os.symlink(p, dest / name)
    return dest


def test_nordland_first_300_summer_vs_winter(tmp_path):
    nordland = _dataset("nordland-trimmed")
    ref = _first(nordland / "summer", 300, tmp_path / "summer")
    qry = _first(nordland / "winter", 300, tmp_path / "winter")
    out = tmp_path / "nordland"
    args = ["match", ref, qry, "--gt", "aligned", "--tolerance", "2", "--out", out, "-q"]
    assert _run(args) == 0
    s = _summary(out)
    m = s["metrics"]
    assert s["frames"] == {"reference": 300, "query": 300}
    assert m["queries_with_truth"] == 300 and m["queries_with_sequence"] == 291
    # Measured (paper preset, s_m = -1.2, 64x32, +-2 frames): 152 matched, all correct
    # (precision 1.0, recall 0.507); 202 of the 291 best matches are correct (0.694)
    # whatever the threshold.
    assert m["fraction_correct_with_sequence"] >= 0.65
    assert m["precision"] >= 0.95
    assert m["recall"] >= 0.45


def test_corridor_with_pair_ground_truth(tmp_path):
    corridor = _dataset("corridor")
    out = tmp_path / "corridor"
    # tolerance 0: the file lists every correct reference (VPR-Bench's convention)
    args = ["match", corridor / "ref", corridor / "query", "--gt",
            corridor / "ground_truth.csv", "--tolerance", "0", "--out", out, "-q"]
    assert _run(args) == 0
    s = _summary(out)
    m = s["metrics"]
    assert s["frames"] == {"reference": 111, "query": 111}
    assert s["ground_truth"]["format"] == "csv" and m["tolerance"] == 0
    assert m["queries_with_truth"] == 111 and m["queries_with_sequence"] == 102
    # Measured (paper preset, 64x32, the file's 3-5 correct references per query): 50 of
    # the 102 best matches are correct (0.490; chance is about 4.5 / 111). Viewpoint
    # change through a fisheye lens at 64x32 is hard: at s_m = -1.2 only 17 queries are
    # matched, 9 correctly (recall 0.081, precision 0.53).
    assert m["fraction_correct_with_sequence"] >= 0.42
    assert m["recall"] >= 0.05
    # Accepting every sequence (a huge s_m), recall = 50 / 111 = 0.45.
    out2 = tmp_path / "corridor-all"
    assert _run([*args[:-3], "--set", "threshold=1e9", "--out", out2, "-q"]) == 0
    m2 = _summary(out2)["metrics"]
    assert m2["matched"] == 102
    assert m2["recall"] == pytest.approx(m["correct_with_sequence"] / 111)
    assert m2["recall"] >= 0.38


def test_calibrate_speed_from_video_frame_rates(tmp_path):
    """A query filmed at twice the reference's frame rate: v_av = 0.5 reference frames per
    query frame, and the calibrated search finds the route."""
    rng = np.random.default_rng(4)
    route = rng.integers(0, 256, (60, 32, 64), dtype=np.uint8)

    def video(path, frames, fps):
        w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (64, 32))
        for f in frames:
            w.write(cv2.cvtColor(f, cv2.COLOR_GRAY2BGR))
        w.release()

    video(tmp_path / "ref.avi", route, 10)
    video(tmp_path / "qry.avi", np.repeat(route, 2, axis=0), 20)
    rc = cli.main(["match", str(tmp_path / "ref.avi"), str(tmp_path / "qry.avi"), "--calibrate-speed",
               "--out", str(tmp_path / "out"), "-q"])
    assert rc == 0
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["parameters"]["v_av"] == pytest.approx(0.5)
    with open(tmp_path / "out" / "matches.csv") as f:
        rows = [r for r in csv.DictReader(f) if int(r["reference"]) >= 0]
    ok = [abs(int(r["reference"]) - int(r["query"]) // 2) <= 1 for r in rows]
    assert len(rows) > 80 and np.mean(ok) > 0.9
    assert cli.main(["match", str(tmp_path / "ref.avi"), str(tmp_path / "qry.avi"), "--calibrate-speed",
                 "--set", "v_av=2", "--out", str(tmp_path / "o2"), "-q"]) == 2


def test_file_names_that_are_not_utf8_are_written_as_their_bytes(tmp_path, route):
    # Issue 23, item 5: match and localise used to compute everything, then fail writing
    # matches.csv ("'utf-8' codec can't encode character '\udce9'").
    folders = []
    for name, frames in (("ref", route.reference), ("qry", route.query)):
        folder = os.fsencode(tmp_path / name)
        os.mkdir(folder)
        for i, f in enumerate(frames):
            ok, buf = cv2.imencode(".png", f)
            with open(folder + b"/f%03d\xe9.png" % i, "wb") as fh:
                fh.write(buf.tobytes())
        folders.append(os.fsdecode(folder))
    out = tmp_path / "out"
    assert _run(["match", *folders, "--out", out, "--html", "-q"]) == 0
    raw = (out / "matches.csv").read_bytes()
    assert b"f005\xe9.png" in raw
    assert _run(["learn", folders[0], "--out", tmp_path / "m.map", "-q"]) == 0
    assert _run(["localise", folders[1], "--map", tmp_path / "m.map", "--out", tmp_path / "loc", "-q"]) == 0
    assert b"f005\xe9.png" in (tmp_path / "loc" / "matches.csv").read_bytes()
    assert _run(["view", out, "-q"]) == 0
