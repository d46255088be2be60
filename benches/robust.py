"""Frames -> matches time of the robust preset and its components against the paper preset,
on Nordland summer -> winter (3576 x 3576 frames of 64x32), in one run.

Usage::

    python benches/robust.py [--rounds 3] [--repeats 7] [--out benches/results/robust.json]

The configurations are timed interleaved (one run of each, then again), best of
``repeats`` per configuration, so that the shared machine's load hits all of them alike;
the ratios to ``paper`` of the same round are the result. Several rounds show how much the
load of the shared machine moves them. Writes a JSON file that
``docs/results/robust_table.py`` copies into ``docs/results/robust.md``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import seqslam_rs as s
from seqslam_rs.camera import Preprocess
from seqslam_rs.io import load_folder
from seqslam_rs.params import resolve_simd, resolve_threads

NORDLAND = Path(__file__).resolve().parents[2] / "shared" / "datasets" / "nordland-trimmed"
CONFIGS = {
    "paper": s.Params(),
    "q_window 20": s.Params(q_window=20),
    "ds 15 ds_min 8": s.Params(ds=15, ds_min=8),
    "ds 20 ds_min 10": s.Params(ds=20, ds_min=10),
    "robust": s.Params.preset("robust"),
    "robust ds 15": s.Params.preset("robust", ds=15, ds_min=8),
}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--out", default="benches/results/robust.json")
    args = ap.parse_args()
    if not NORDLAND.is_dir():
        print(f"Nordland not available: {NORDLAND} is absent", file=sys.stderr)
        return 1
    pre = Preprocess(size=(64, 32))
    ref = load_folder(NORDLAND / "summer", pre, progress=False).frames
    qry = load_folder(NORDLAND / "winter", pre, progress=False).frames
    rounds = []
    for _ in range(args.rounds):
        best = {k: float("inf") for k in CONFIGS}
        for _ in range(args.repeats):
            for k, p in CONFIGS.items():
                t0 = time.perf_counter()
                s.match(ref, qry, params=p)
                best[k] = min(best[k], time.perf_counter() - t0)
        rounds.append(best)
        print("  ".join(f"{k} {v:.3f} s {v / best['paper']:.2f}x" for k, v in best.items()))
    cmd = f"python benches/robust.py --rounds {args.rounds} --repeats {args.repeats} --out {args.out}"
    level = resolve_simd("auto")  # "auto": the best level the CPU has, the last listed
    out = {"command": cmd, "rounds": rounds, "repeats": args.repeats,
           "threads": resolve_threads(None),
           "simd": s.simd_levels()[-1] if level == "auto" else level}
    Path(args.out).write_text(json.dumps(out, indent=1) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
