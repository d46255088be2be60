"""The HOG front end's speed, in one run: against skimage.feature.hog, in frames per second,
the SAD of HOG templates against patch templates as a fraction of the vpsadbw roofline, and
Nordland frames -> matches with robust (patch+hog) and its search on HOG alone against patch
templates, stage by stage.

Usage::

    python benches/hog.py [--frames 20000] [--out benches/results/hog.json]

Best of 3 on both sides (``bench.best_of``); thread counts are stated in the output.
skimage is timed on a sample of frames on one thread (it has no threads) and compared per
frame with our one-thread and all-core runs.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import bench  # noqa: E402

import seqslam_rs as s  # noqa: E402
from seqslam_rs.params import resolve_threads  # noqa: E402

HOG128 = s.Params(features="hog", hog_cell=16)
SKIMAGE_FRAMES = 200


def bench_hog(n):
    from skimage.feature import hog

    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (n, 64, 128), dtype=np.uint8)
    t_all, _ = bench.best_of(lambda: s.make_templates(frames, HOG128))
    t_one, _ = bench.best_of(lambda: s.make_templates(frames, HOG128.replace(n_threads=1)))
    sample = frames[:SKIMAGE_FRAMES]

    def sk():
        return [hog(f, orientations=9, pixels_per_cell=(16, 16), cells_per_block=(2, 2),
                    block_norm="L2-Hys") for f in sample]

    t_sk, _ = bench.best_of(sk)
    per_sk, per_all, per_one = t_sk / len(sample), t_all / n, t_one / n
    return {"workload": f"HOG of {n} random 128x64 frames, 16-px cells (756 values)",
            "threads": resolve_threads(None), "frames_per_s": n / t_all,
            "frames_per_s_1thread": n / t_one, "skimage_frames_per_s": 1 / per_sk,
            "skimage_frames_timed": len(sample), "ratio_1thread": per_sk / per_one,
            "ratio_all_threads": per_sk / per_all}


def bench_sad_lengths(roof, n=3000):
    """The SAD of 756-value HOG and 2048-value patch templates, as a fraction of the peak."""
    rng = np.random.default_rng(1)
    frames = rng.integers(0, 256, (n, 32, 64), dtype=np.uint8)
    out = {}
    threads = str(resolve_threads(None))
    peaks = {k.rsplit("_", 1)[1]: v[threads] for k, v in roof.items() if k.startswith("sad_G_pairs")}
    for label, p in (("patch 2048", s.Params()), ("hog 756", s.Params(features="hog"))):
        t = s.make_templates(frames, p)
        secs, _ = bench.best_of(lambda t=t, p=p: s.difference_matrix(t, t, p))
        rate = n * n * t.shape[1] / secs / 1e9
        out[label] = {"values": int(t.shape[1]), "s": secs, "G_pairs_per_s": rate,
                      "fraction_of_peak": {lv: rate / peak for lv, peak in peaks.items()}}
    return out


def bench_nordland_stages(data):
    """Frames -> matches on Nordland: robust's search on patch templates (its front end before
    2026-12-20), on HOG templates and on both, without lateral shifts, with shifts chosen per
    cell at a 5% cost (robust before shift_rule="traverse"), and robust itself (one shift
    per traverse); each stage (templates of both traverses, the rest of the pipeline) timed
    in the same run."""
    summer, winter = data
    out = {}
    # robust's search on one front end without lateral shifts (the front-end issue's
    # baseline), both front ends without shifts, and robust itself (with its max_shift).
    unshifted = {"max_shift": 0, "shift_penalty": 0.0}
    for label, p in (("robust (patch)", s.Params.preset("robust", features="patch", **unshifted)),
                     ("robust (hog)", s.Params.preset("robust", features="hog", **unshifted)),
                     ("robust (patch+hog, no shifts)", s.Params.preset("robust", **unshifted)),
                     ("robust (patch+hog, shifts per cell)",
                      s.Params.preset("robust", shift_rule="cell", shift_penalty=0.05)),
                     ("robust (patch+hog)", s.Params.preset("robust"))):
        t_t, (rt, qt) = bench.best_of(lambda p=p: (s.make_templates(summer, p), s.make_templates(winter, p)))
        t_m, _ = bench.best_of(lambda p=p, rt=rt, qt=qt: s.match_templates(rt, qt, params=p))
        t_all, _ = bench.best_of(lambda p=p: s.match(summer, winter, params=p))
        out[label] = {"templates_s": t_t, "match_templates_s": t_m, "frames_to_matches_s": t_all}
    for key, label in (("ratio_hog_over_patch", "robust (hog)"),
                       ("ratio_patch_hog_unshifted_over_patch", "robust (patch+hog, no shifts)"),
                       ("ratio_patch_hog_per_cell_over_patch", "robust (patch+hog, shifts per cell)"),
                       ("ratio_patch_hog_over_patch", "robust (patch+hog)")):
        out[key] = out[label]["frames_to_matches_s"] / out["robust (patch)"]["frames_to_matches_s"]
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20000)
    ap.add_argument("--out", default=str(HERE / "results" / "hog.json"))
    args = ap.parse_args()
    roof = bench.roofline()
    res = {"command": f"python benches/hog.py --frames {args.frames}", "host": bench.host(),
           "roofline": roof,
           "hog": bench_hog(args.frames), "sad": bench_sad_lengths(roof)}
    data = bench.nordland()
    if data is not None:
        res["nordland"] = bench_nordland_stages(data)
    Path(args.out).write_text(json.dumps(res, indent=1) + "\n", encoding="utf-8")
    print(json.dumps({k: v for k, v in res.items() if k != "roofline"}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
