"""Numpy prototypes of the robust-preset candidates that are not parameters of the core,
measured with the library's own stages and evaluation on every shared dataset
(docs/results/robust.md). Writes one JSON file of AUC, recall@100%P and recall@1 per
candidate and dataset.

    python docs/results/robust_prototypes.py --out docs/results/robust-prototypes.json \
        --synthetic /tmp/seqslam-robust-synthetic

Candidates (each on top of the paper preset):
- ``global std rows, cols``: every reference row of the raw difference matrix standardised
  to mean 0 / std 1 over all queries, then every query column over all references, before
  the neighbourhood normalisation (``cols, rows``: the other order).
- ``multi-resolution 32x16``: the normalised matrix of the 64x32 (or 64x48) frames averaged
  with that of the same frames resized to half the size (area interpolation, P = 4).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import cv2
import numpy as np

import seqslam_rs as sr
from seqslam_rs import evaluate as ev
from seqslam_rs.studies.settings import Settings
from seqslam_rs.studies.traverses import Loader

D = Path(__file__).resolve().parents[3] / "shared" / "datasets"


def datasets(synthetic: Path) -> dict[str, tuple]:
    """name -> (reference frames, query frames, ground truth, tolerance), loaded exactly as
    the study commands of robust.sh load them."""
    video = str(D / "dashcam-solidwhiteright" / "solidWhiteRight.mp4")
    specs = {
        "Nordland": (dict(), str(D / "nordland-trimmed/summer"), str(D / "nordland-trimmed/winter"),
                     "real", 2),
        "Corridor": (dict(size=(64, 48), gt=str(D / "corridor/ground_truth.csv")),
                     str(D / "corridor/ref"), str(D / "corridor/query"), "real", 0),
        "dash-cam night 40 ms": (dict(every=2, effects_size=(320, 180)), video, video,
                                 "dark:exposure=0.000003,gain=83333", 2),
        "dash-cam night 200 ms": (dict(every=2, effects_size=(320, 180)), video, video,
                                  "long:ms=200+dark:exposure=0.000015,gain=16667", 2),
        "synthetic": (dict(gt=str(synthetic / "ground_truth.csv")),
                      str(synthetic / "frames/reference"), str(synthetic / "frames/query"), "real", 2),
    }
    out = {}
    for name, (kw, ref, qry, sim, tol) in specs.items():
        loader = Loader(Settings(progress=False, **kw))
        r, q = loader.load(ref), loader.load(qry, sim)
        out[name] = (r.frames, q.frames, loader.truth(r, q), tol)
    return out


def standardise(m: np.ndarray, axis: int) -> np.ndarray:
    """z-score along ``axis`` (population std, float64)."""
    m = np.asarray(m, np.float64)
    return ((m - m.mean(axis, keepdims=True)) / (m.std(axis, keepdims=True) + 1e-6)).astype(np.float32)


def normalised(ref: np.ndarray, qry: np.ndarray, p: sr.Params, order=()) -> np.ndarray:
    d = sr.difference_matrix(sr.patch_normalise(ref, p), sr.patch_normalise(qry, p), p)
    for axis in order:
        d = standardise(d, axis)
    return sr.normalise_neighbourhood(d, p)


def half(frames: np.ndarray) -> np.ndarray:
    h, w = frames.shape[1:]
    return np.stack([cv2.resize(f, (w // 2, h // 2), interpolation=cv2.INTER_AREA) for f in frames])


CANDIDATES = {
    "global std rows, cols": lambda r, q, p: normalised(r, q, p, (1, 0)),
    "global std cols, rows": lambda r, q, p: normalised(r, q, p, (0, 1)),
    "multi-resolution 32x16": lambda r, q, p: (
        normalised(r, q, p) + normalised(half(r), half(q), p.replace(patch_size=4))) / 2,
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--synthetic", required=True, type=Path,
                    help="output folder of `seqslam-rs demo` (frames/, ground_truth.csv)")
    args = ap.parse_args()
    p = sr.Params()
    rows = []
    for name, (ref, qry, gt, tol) in datasets(args.synthetic).items():
        for cand, fn in CANDIDATES.items():
            t0 = time.perf_counter()
            r = sr.search(fn(ref, qry, p), p)
            secs = time.perf_counter() - t0
            e = ev.evaluate(r, gt, tolerance=tol, large_error=tol, position="centre")
            rows.append(dict(dataset=name, candidate=cand, auc=e.auc,
                             recall_at_100p=e.recall_at_100p.recall,
                             recall_at_1=e.accept_all.recall, seconds=secs))
            print(name, cand, f"AUC {e.auc:.3f}", flush=True)
    Path(args.out).write_text(json.dumps(dict(command=" ".join(
        ["python docs/results/robust_prototypes.py", "--out", args.out, "--synthetic",
         str(args.synthetic)]), rows=rows), indent=1) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
