"""The worked examples in examples/ run end to end on the first 600 Nordland frames of each
season (skipped with a reason when ../shared/datasets is absent) and report what they
measure: the numbers here were measured on that subset."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import NORDLAND

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
PNG = b"\x89PNG\r\n\x1a\n"


def _run(name: str, *args: str, env: dict[str, str] | None = None) -> str:
    if not NORDLAND.is_dir():
        pytest.skip(f"Nordland not available: {NORDLAND} is absent (../shared/datasets)")
    # Run as a user would, from another folder: the default --data must not depend on the cwd.
    proc = subprocess.run(
        [sys.executable, str(EXAMPLES / name), "--frames", "600", *args],
        capture_output=True, text=True, timeout=300, cwd=Path.home(), env=env,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc.stdout


def _figures(out: Path, *names: str) -> None:
    for n in names:
        assert (out / n).read_bytes()[:8] == PNG, n


def test_nordland_end_to_end(tmp_path):
    stdout = _run("nordland_end_to_end.py", env={**os.environ, "TMPDIR": str(tmp_path)})
    # Without --out the results go to a new temporary folder, named on the last line.
    out = Path(stdout.strip().splitlines()[-1].split(" in ", 1)[1])
    assert out.parent == tmp_path
    _figures(out, "difference_matrix.png", "matches.png", "pr_curve.png", "frame_pairs.png")
    s = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert s["n_query"] == s["n_reference"] == 600 and s["tolerance"] == 2
    assert s["n_matched"] == 591  # all but the first ds - 1 = 9 queries (trailing window)
    assert 0.55 < s["recall_at_100p"]["recall"] < 0.70  # measured 0.627
    assert f"recall at 100% precision: {s['recall_at_100p']['recall']:.3f}" in stdout


def test_own_descriptors(tmp_path):
    stdout = _run("own_descriptors.py", "--out", str(tmp_path))
    _figures(tmp_path, "pr_curves.png", "matches_projection.png")
    s = json.loads((tmp_path / "summary.json").read_text(encoding="utf-8"))
    auc = {k: v["auc"] for k, v in s.items()}
    assert list(auc) == ["patch-normalised SAD (match)", "tiny, cosine", "projection to 32, cosine"]
    # measured 0.721, 0.671, 0.623: the projection loses a little, all stay far above chance
    assert auc["patch-normalised SAD (match)"] > auc["tiny, cosine"] > auc["projection to 32, cosine"] > 0.5
    assert "projection to 32, cosine" in stdout


def test_online_localisation(tmp_path):
    stdout = _run("online_localisation.py", "--out", str(tmp_path))
    _figures(tmp_path, "online_matches.png", "online_pr_curve.png")
    assert (tmp_path / "summer.map").stat().st_size > 600 * 64 * 32  # one uint8 template per frame
    s = json.loads((tmp_path / "summary.json").read_text(encoding="utf-8"))
    assert s["identical_to_batch"] is True and "identical to the batch match: True" in stdout
    assert s["streamed"] == s["map_templates"] == 600
    assert s["accepted"] > 300 and s["precision_accepted"] > 0.98  # measured 384, 0.997
