"""Nordland, summer (reference) against winter (query), end to end.

load -> match -> ground truth -> evaluate -> figures, with the library's own functions:

    python examples/nordland_end_to_end.py [--data DIR] [--frames N] [--out DIR]

``--data`` is the folder holding ``summer/`` and ``winter/`` (default: the shared datasets
beside the repository, ``../shared/datasets/nordland-trimmed``). The same file name is the
same place in both seasons, so the ground truth is index-aligned. Prints the key numbers,
writes ``summary.json`` and the figures to ``--out`` (default: a new temporary folder).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

import seqslam_rs
from seqslam_rs import evaluate, groundtruth, io, plots
from seqslam_rs.camera import Preprocess

DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared" / "datasets" / "nordland-trimmed"


def load_season(data: Path, season: str, frames: int | None) -> io.Traverse:
    """The first ``frames`` images (all when None) of one season, grey 64x32."""
    files, _, _ = io.list_images(data / season)  # natural order: images-00010, -00020, ...
    return io.load_folder(files[:frames], Preprocess(size=(64, 32)), progress=False)


def main(argv: list[str] | None = None) -> int:
    """Runs the example; returns the exit code."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA, help="folder with summer/ and winter/")
    ap.add_argument("--frames", type=int, default=None, help="use the first N frames of each season")
    ap.add_argument("--tolerance", type=int, default=evaluate.DEFAULT_TOLERANCE,
                    help="frames of error still counted correct")
    ap.add_argument("--out", type=Path, default=None, help="output folder (default: a new temporary one)")
    args = ap.parse_args(argv)
    out = args.out or Path(tempfile.mkdtemp(prefix="seqslam-nordland-"))
    out.mkdir(parents=True, exist_ok=True)

    t0 = time.perf_counter()
    summer = load_season(args.data, "summer", args.frames)
    winter = load_season(args.data, "winter", args.frames)
    t1 = time.perf_counter()
    # The matrices are only needed for the figure; without keep_matrices the pipeline
    # runs in bounded memory whatever the route length.
    result = seqslam_rs.match(summer, winter, keep_matrices=True)
    t2 = time.perf_counter()

    # Query i is reference i; the tolerance is applied once, by the evaluation.
    gt = groundtruth.aligned(len(summer), len(winter))
    ev = evaluate.evaluate(result, gt, tolerance=args.tolerance)

    print(f"reference {len(summer)} summer frames, query {len(winter)} winter frames, "
          f"loaded in {t1 - t0:.1f} s, matched in {t2 - t1:.2f} s")
    print(f"queries with a sequence match: {ev.n_matched} of {ev.n_query}")
    print(f"correct within +-{args.tolerance} frames, all matches accepted: "
          f"recall {ev.accept_all.recall:.3f}, precision {ev.accept_all.precision:.3f}")
    print(f"recall at 100% precision: {ev.recall_at_100p.recall:.3f}")
    print(f"best F1: {ev.best_f1.f1:.3f} (recall {ev.best_f1.recall:.3f}, "
          f"precision {ev.best_f1.precision:.3f})")
    print(f"PR AUC: {ev.auc:.3f} (statistic {ev.statistic}; max achievable recall "
          f"{ev.max_achievable_recall:.3f})")

    title = f"Nordland summer -> winter, {len(winter)} queries"
    q0 = len(winter) // 2
    zoom = (q0, min(q0 + 50, len(winter) - 1))
    # Every query after the first ds - 1 has a sequence match (trailing window).
    with_match = np.flatnonzero(result.reference_index >= 0)
    picks = with_match[np.linspace(0, len(with_match) - 1, 4).astype(int)]
    pairs = [(int(q), int(result.reference_index[q])) for q in picks]
    figures = {
        "difference_matrix.png": plots.plot_difference_matrix(
            result.difference, result.normalised, result, gt=gt, title=title),
        "matches.png": plots.plot_matches(result, gt, tolerance=args.tolerance, zoom=zoom,
                                          correct=ev.correct, title=title),
        "pr_curve.png": plots.plot_pr_curves({"paper preset": ev.curve},
                                             points={"paper preset": ev.recall_at_100p}, title=title),
        "frame_pairs.png": plots.plot_frame_pairs(winter.frames, summer.frames, pairs, result.params,
                                                  title="four matches along the route"),
    }
    for name, fig in figures.items():
        plots.save(fig, out / name)
    (out / "summary.json").write_text(json.dumps(ev.summary(), indent=2), encoding="utf-8")
    print(f"figures and summary.json in {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
