"""Your own descriptors through SeqSLAM's sequence search (``seqslam_rs.match_descriptors``).

Any per-frame descriptor (a CNN embedding, a hand-made feature) can replace SeqSLAM's
patch-normalised images: give float arrays ``[N, K]`` and ``[M, K]`` and a metric; the
distances are computed in Rust block by block and searched for sequences as usual.

This example makes two simple descriptors from the Nordland frames itself (no download):

* ``tiny``: each frame downsampled to 16x8 and normalised to zero mean, unit norm (128 values);
* ``projection``: the ``tiny`` descriptor projected onto 32 random Gaussian directions
  (a fixed seed), which keeps cosine distances roughly (Johnson-Lindenstrauss) in a quarter
  of the size;

and compares them with the library's own pipeline (``seqslam_rs.match``) on the same frames:

    python examples/own_descriptors.py [--data DIR] [--frames N] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import cv2
import numpy as np

import seqslam_rs
from seqslam_rs import evaluate, groundtruth, io, plots
from seqslam_rs.camera import Preprocess

DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared" / "datasets" / "nordland-trimmed"


def load_season(data: Path, season: str, frames: int | None) -> io.Traverse:
    """The first ``frames`` images (all when None) of one season, grey 64x32."""
    files, _, _ = io.list_images(data / season)
    return io.load_folder(files[:frames], Preprocess(size=(64, 32)), progress=False)


def tiny_descriptors(frames: np.ndarray, size: tuple[int, int] = (16, 8)) -> np.ndarray:
    """float32 ``[N, w * h]``: frames area-downsampled to ``size`` (w, h), each row zero
    mean and unit norm (so the descriptor ignores global brightness and contrast)."""
    small = np.stack([cv2.resize(f, size, interpolation=cv2.INTER_AREA) for f in frames])
    d = small.reshape(len(frames), -1).astype(np.float32)
    d -= d.mean(axis=1, keepdims=True)
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-6)  # a flat frame stays 0
    return d


def random_projection(d: np.ndarray, k: int, seed: int = 0) -> np.ndarray:
    """float32 ``[N, k]``: ``d`` times a fixed Gaussian matrix ``[K, k]`` (same seed, same
    matrix, so reference and query land in the same space)."""
    rng = np.random.default_rng(seed)
    return (d @ rng.standard_normal((d.shape[1], k), dtype=np.float32)).astype(np.float32)


def main(argv: list[str] | None = None) -> int:
    """Runs the example; returns the exit code."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA, help="folder with summer/ and winter/")
    ap.add_argument("--frames", type=int, default=None, help="use the first N frames of each season")
    ap.add_argument("--tolerance", type=int, default=evaluate.DEFAULT_TOLERANCE,
                    help="frames of error still counted correct")
    ap.add_argument("--dims", type=int, default=32, help="dimensions of the random projection")
    ap.add_argument("--out", type=Path, default=None, help="output folder (default: a new temporary one)")
    args = ap.parse_args(argv)
    out = args.out or Path(tempfile.mkdtemp(prefix="seqslam-descriptors-"))
    out.mkdir(parents=True, exist_ok=True)

    summer = load_season(args.data, "summer", args.frames)
    winter = load_season(args.data, "winter", args.frames)
    ref_tiny, qry_tiny = tiny_descriptors(summer.frames), tiny_descriptors(winter.frames)
    results = {
        "patch-normalised SAD (match)": seqslam_rs.match(summer, winter),
        "tiny, cosine": seqslam_rs.match_descriptors(ref_tiny, qry_tiny, metric="cosine"),
        f"projection to {args.dims}, cosine": seqslam_rs.match_descriptors(
            random_projection(ref_tiny, args.dims), random_projection(qry_tiny, args.dims), metric="cosine"),
    }

    gt = groundtruth.aligned(len(summer), len(winter))
    summary, curves = {}, {}
    print(f"{len(summer)} summer -> {len(winter)} winter frames, correct within +-{args.tolerance} frames")
    for name, result in results.items():
        # The PR curve sweeps the threshold over the sequence score, so the descriptors are
        # compared at every operating point, not only at the preset's s_m.
        ev = evaluate.evaluate(result, gt, tolerance=args.tolerance)
        summary[name], curves[name] = ev.summary(), ev.curve
        print(f"  {name:32s} recall@100%P {ev.recall_at_100p.recall:.3f}  AUC {ev.auc:.3f}  "
              f"all accepted: recall {ev.accept_all.recall:.3f}")
    plots.save(plots.plot_pr_curves(curves, title="own descriptors vs SeqSLAM's templates"),
               out / "pr_curves.png")
    name = f"projection to {args.dims}, cosine"
    plots.save(plots.plot_matches(results[name], gt, tolerance=args.tolerance, title=name),
               out / "matches_projection.png")
    (out / "summary.json").write_text(json.dumps(summary, indent=2), encoding="utf-8")
    print(f"figures and summary.json in {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
