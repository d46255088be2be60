"""Online localisation against a learned map (``seqslam_rs.Map``, ``seqslam_rs.Localizer``).

Learn a map from one traverse (Nordland summer), save it and load it back as a robot
would at start-up, then stream the other traverse (winter) one frame at a time: each
``Localizer.step`` returns the map frame reached, its score and whether it is accepted.
The online result is the same, bit for bit, as the batch ``seqslam_rs.match`` with the
same (trailing-window) parameters, which the example checks:

    python examples/online_localisation.py [--data DIR] [--frames N] [--out DIR]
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
    files, _, _ = io.list_images(data / season)
    return io.load_folder(files[:frames], Preprocess(size=(64, 32)), progress=False)


def main(argv: list[str] | None = None) -> int:
    """Runs the example; returns the exit code (1 if online and batch results differ)."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA, help="folder with summer/ and winter/")
    ap.add_argument("--frames", type=int, default=None, help="use the first N frames of each season")
    ap.add_argument("--tolerance", type=int, default=evaluate.DEFAULT_TOLERANCE,
                    help="frames of error still counted correct")
    ap.add_argument("--out", type=Path, default=None, help="output folder (default: a new temporary one)")
    args = ap.parse_args(argv)
    out = args.out or Path(tempfile.mkdtemp(prefix="seqslam-online-"))
    out.mkdir(parents=True, exist_ok=True)

    summer = load_season(args.data, "summer", args.frames)
    winter = load_season(args.data, "winter", args.frames)

    # Learn once, save (atomic, checksummed), load at start-up.
    map_path = seqslam_rs.Map.from_frames(summer).save(out / "summer.map")
    loc = seqslam_rs.Localizer(map=seqslam_rs.Map.load(map_path))

    index = np.full(len(winter), -1, dtype=np.int64)
    score = np.full(len(winter), np.nan)
    accepted = np.zeros(len(winter), dtype=bool)
    latency = np.zeros(len(winter))
    for j, frame in enumerate(winter.frames):
        t = time.perf_counter()
        m = loc.step(frame)  # None for the first ds - 1 frames: no full sequence yet
        latency[j] = time.perf_counter() - t
        if m is not None and m.reference_index >= 0:
            index[j], score[j], accepted[j] = m.reference_index, m.score, m.matched

    batch = seqslam_rs.match(summer, winter, params=loc.params)
    same = bool(np.array_equal(index, batch.reference_index) and np.array_equal(accepted, batch.matched))

    gt = groundtruth.aligned(len(summer), len(winter))
    correct = evaluate.correct_matches(index, gt, args.tolerance)
    curve = evaluate.pr_curve(score, correct, evaluate.recall_denominator(gt), "score")
    full = evaluate.recall_at_precision(curve, 1.0)
    n_acc = int(accepted.sum())
    precision = float(correct[accepted].mean()) if n_acc else float("nan")
    summary = {
        "map_templates": len(summer),
        "streamed": len(winter),
        "accepted": n_acc,
        "accepted_correct": int((correct & accepted).sum()),
        "precision_accepted": precision,
        "recall_accepted": float((correct & accepted).sum() / evaluate.recall_denominator(gt)),
        "recall_at_100p": full.recall,
        "auc": curve.auc(),
        "step_ms_median": 1e3 * float(np.median(latency)),
        "step_ms_max": 1e3 * float(latency.max()),
        "identical_to_batch": same,
    }
    print(f"map: {len(summer)} summer templates ({map_path.stat().st_size} bytes); "
          f"streamed {len(winter)} winter frames")
    print(f"accepted at s_m = {loc.params.threshold:g}: {n_acc}, of which {summary['accepted_correct']} "
          f"correct within +-{args.tolerance} frames (precision {precision:.3f})")
    print(f"recall at 100% precision: {full.recall:.3f}, PR AUC {summary['auc']:.3f}")
    print(f"Localizer.step: median {summary['step_ms_median']:.2f} ms, max {summary['step_ms_max']:.2f} ms")
    print(f"identical to the batch match: {same}")

    plots.save(plots.plot_matches(index, gt, tolerance=args.tolerance, accepted=accepted, correct=correct,
                                  title="online localisation, summer map, winter stream"),
               out / "online_matches.png")
    plots.save(plots.plot_pr_curves({"online": curve}, points={"online": full}), out / "online_pr_curve.png")
    (out / "summary.json").write_text(json.dumps(summary, indent=2), encoding="utf-8")
    print(f"map, figures and summary.json in {out}")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
