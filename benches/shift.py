"""The cost of lateral shifts (``max_shift``), in one run: the SAD of shifted templates
against the same templates without shifts, as time ratios and as a fraction of the vpsadbw
roofline measured in the same run (pairs compared per second over the overlaps), for patch
(2048 values) and HOG (756 values) templates of 64x32 frames; and frames -> matches of
``robust`` with and without shifts on Nordland when the shared data is present.

Usage::

    python benches/shift.py [--n 3000] [--out benches/results/shift.json]

Best of 3 on both sides (``bench.best_of``), all cores (the thread count is in the output).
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

#: Shifts measured, pixels of 64x32 frames (8 px: one patch and one HOG block column).
SHIFTS = (0, 8, 16)


def _pairs_compared(p: s.Params, d: int) -> int:
    """Values compared per (reference, query) cell under ``p``'s shifts: the overlaps'
    lengths summed (``d`` without shifts)."""
    if p.max_shift == 0:
        return d
    step = p.patch_size if p.features == "patch" else p.hog_cell
    k = p.max_shift // step
    w, h = s.params.parse_frame_size(p.hog_size, "hog_size")
    cols = w if p.features == "patch" else w // p.hog_cell - p.hog_block + 1
    per_step = step if p.features == "patch" else 1
    col_len = d // cols
    return sum((cols - abs(j) * per_step) * col_len for j in range(-k, k + 1))


def bench_sad(roof, n):
    """The SAD of ``n x n`` random templates per front end and shift."""
    rng = np.random.default_rng(1)
    frames = rng.integers(0, 256, (n, 32, 64), dtype=np.uint8)
    threads = str(resolve_threads(None))
    peaks = {k.rsplit("_", 1)[1]: v[threads] for k, v in roof.items() if k.startswith("sad_G_pairs")}
    out = {}
    for features in ("patch", "hog"):
        base = None
        for shift in SHIFTS:
            p = s.Params(features=features, max_shift=shift)
            t = s.make_templates(frames, p)
            secs, _ = bench.best_of(lambda t=t, p=p: s.difference_matrix(t, t, p))
            compared = _pairs_compared(p, t.shape[1])
            rate = n * n * compared / secs / 1e9
            base = secs if shift == 0 else base
            out[f"{features} max_shift {shift}"] = {
                "values": int(t.shape[1]), "values_compared_per_cell": compared, "s": secs,
                "ratio_to_no_shift": secs / base, "G_pairs_per_s": rate,
                "fraction_of_peak": {lv: rate / peak for lv, peak in peaks.items()}}
    return out


def bench_nordland(data):
    """Nordland summer -> winter frames -> matches with robust, max_shift 0 / 8 / 16."""
    summer, winter = data
    out = {}
    for shift in SHIFTS:
        p = s.Params.preset("robust", max_shift=shift)
        secs, _ = bench.best_of(lambda p=p: s.match(summer, winter, params=p))
        out[f"robust max_shift {shift}"] = {"frames_to_matches_s": secs}
    base = out["robust max_shift 0"]["frames_to_matches_s"]
    for v in out.values():
        v["ratio_to_no_shift"] = v["frames_to_matches_s"] / base
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=3000)
    ap.add_argument("--out", default=str(HERE / "results" / "shift.json"))
    args = ap.parse_args()
    roof = bench.roofline()
    res = {"command": f"python benches/shift.py --n {args.n}", "host": bench.host(),
           "threads": resolve_threads(None), "roofline": roof, "sad": bench_sad(roof, args.n)}
    data = bench.nordland()
    if data is not None:
        res["nordland"] = bench_nordland(data)
    Path(args.out).write_text(json.dumps(res, indent=1) + "\n", encoding="utf-8")
    print(json.dumps({k: v for k, v in res.items() if k != "roofline"}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
