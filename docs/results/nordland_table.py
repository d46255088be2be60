"""Prints the tables of docs/results.md: Nordland summer -> winter, both presets.

Run from the repository root (reads ../shared/datasets/nordland-trimmed)::

    python docs/results/nordland_table.py
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

import seqslam_rs as s
from seqslam_rs.camera import Preprocess
from seqslam_rs.evaluate import correct_matches
from seqslam_rs.groundtruth import aligned
from seqslam_rs.io import load_folder

ROOT = Path(__file__).resolve().parents[2]
NORDLAND = ROOT.parent / "shared" / "datasets" / "nordland-trimmed"


def main() -> None:
    summer, winter = (load_folder(NORDLAND / x, Preprocess(size=(64, 32)), progress=False).frames
                      for x in ("summer", "winter"))
    gt = aligned(len(summer), len(winter))
    variants = [
        ("`paper` (uint8 templates, trailing window, s_m = -1.2)", dict(preset="paper")),
        ('`paper`, `template_dtype="float32"`', dict(preset="paper", template_dtype="float32")),
        ('`paper`, `window="centred"`', dict(preset="paper", window="centred")),
        ("`openseqslam` (ratio <= 0.9)", dict(preset="openseqslam")),
    ]
    print("| preset / variant | recall +-2 (all queries) | queries with a sequence | matched "
          "| precision of matched | recall of matched +-2 |")
    print("|---|---|---|---|---|---|")
    results = {}
    for name, kw in variants:
        kw = dict(kw)
        r = s.match(summer, winter, kw.pop("preset"), ds=10, **kw)
        results[name] = r
        ok = correct_matches(r, gt, tolerance=2)
        m = r.matched
        print(f"| {name} | {ok.mean():.4f} | {(r.reference_index >= 0).sum()} | {m.sum()} "
              f"| {ok[m].mean():.4f} | {(ok & m).sum() / len(ok):.4f} |")
    u8, f32 = (results[variants[i][0]] for i in (0, 1))
    both = u8.matched & f32.matched
    right = correct_matches(f32, gt, tolerance=2)
    same = u8.reference_index == f32.reference_index
    print(f"\nuint8 vs float32 templates: same index on {same[both].mean():.2%} of the {both.sum()} "
          f"queries both accept, on {same[right].mean():.2%} of the {right.sum()} queries the float32 "
          f"path gets right, {same.mean():.1%} over all queries")
    print("\ns_m (paper preset): matched precision / recall +-2")
    ok = correct_matches(u8, gt, tolerance=2)
    for sm in (-1.0, -1.2, -1.4):
        m = u8.score < sm
        print(f"  s_m = {sm}: {ok[m].mean():.3f} / {(ok & m).sum() / len(ok):.3f}")
    np.seterr(all="ignore")


if __name__ == "__main__":
    main()
