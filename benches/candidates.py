"""Recall and speed of the candidate search (``Params.candidates``) against the exhaustive
search, over K, in one run.

Usage::

    python benches/candidates.py [--repeats 3] [--large 30000] [--sizes 2000,5000,10000,20000]
                                 [--out docs/candidates.md]
    python benches/candidates.py --report benches/results/candidates.json

Four workloads, each timed on the templates (making them excluded, the same on both
sides), best of ``--repeats`` for every configuration on both sides, all cores:

* Nordland summer -> winter (3576 x 3576, 64x32), recall from ``seqslam_rs.evaluate``
  (index-aligned truth, +-2 frames), on patch and on HOG templates (each front end's
  default parameters);
* the synthetic route of ``seqslam-rs demo`` with 2000 frames (seed 0), exact truth, the
  same two front ends;
* ``--sizes``: random templates of N = M frames of both front ends' lengths (2048 and 756
  values), the exhaustive search against the default K, to find the size from which the
  candidate search pays (``seqslam_rs.params.CANDIDATES_PAY_FROM``);
* ``--large`` random templates on both sides (no truth: time, and the peak resident memory
  beyond the templates from ``bench.peak_rss_mb``, a second run in a fresh interpreter;
  one timed run of each side, as the exhaustive side takes minutes).

Writes ``docs/candidates.md`` and ``benches/results/candidates.json``.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import warnings
from pathlib import Path

import cv2
import numpy as np
from bench import best_of, host, host_text, peak_rss_mb  # the harness's helpers (benches/ is on sys.path)

import seqslam_rs as s
from seqslam_rs.camera import Preprocess
from seqslam_rs.demo import make_demo
from seqslam_rs.errors import PerformanceWarning
from seqslam_rs.evaluate import evaluate
from seqslam_rs.groundtruth import GroundTruth, aligned, from_lists
from seqslam_rs.io import load_folder
from seqslam_rs.params import DEFAULT_CANDIDATES, resolve_threads

ROOT = Path(__file__).resolve().parents[1]
NORDLAND = ROOT.parent / "shared" / "datasets" / "nordland-trimmed"
KS = [None, 1, 5, 10, 20, 40, 80]


def routes(p: s.Params | None = None) -> list[tuple[str, np.ndarray, np.ndarray, GroundTruth]]:
    """The routes with a truth, as templates of ``p`` (default parameters: patch
    templates): ``(name, reference [N, D], query [M, D], truth)``: Nordland summer -> winter
    (when ``../shared`` has it) and the synthetic route of ``seqslam-rs demo`` with 2000
    frames (seed 0), both at ``p.load_size`` (64x32 for both front ends' defaults)."""
    p = p or s.Params()
    size = p.load_size
    out = []
    if NORDLAND.is_dir():
        pre = Preprocess(size=size)
        summer = load_folder(NORDLAND / "summer", pre, progress=False).frames
        winter = load_folder(NORDLAND / "winter", pre, progress=False).frames
        out.append(("Nordland", s.make_templates(summer, params=p), s.make_templates(winter, params=p),
                    aligned(len(summer), len(winter))))
    route = make_demo(2000, seed=0)

    def small(frames: np.ndarray) -> np.ndarray:
        return np.stack([cv2.resize(f, size, interpolation=cv2.INTER_AREA) for f in frames])

    truth = {int(j): [int(t)] for j, t in enumerate(route.truth) if t >= 0}
    gt = from_lists(truth, n_reference=len(route.reference), n_query=len(route.query))
    out.append(("synthetic 2000", s.make_templates(small(route.reference), params=p),
                s.make_templates(small(route.query), params=p), gt))
    return out


def _curve(name: str, rt: np.ndarray, qt: np.ndarray, gt, repeats: int, base: s.Params) -> list[dict]:
    rows = []
    for k in KS:
        p = base.replace(candidates=k)
        sec, res = best_of(lambda p=p: s.match_templates(rt, qt, params=p), repeats)
        e = evaluate(res, gt)
        rows.append({"dataset": name, "candidates": k, "seconds": sec,
                     "recall": e.accept_all.recall, "recall_at_100p": e.recall_at_100p.recall})
        print(rows[-1], flush=True)
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--large", type=int, default=30000)
    ap.add_argument("--sizes", default="2000,5000,10000,20000",
                    help="comma-separated N = M of the break-even sweep")
    ap.add_argument("--out", default=str(ROOT / "docs" / "candidates.md"))
    ap.add_argument("--report", metavar="JSON", help="only write the page from a results file")
    args = ap.parse_args()
    # The small workloads run the candidate search where it does not pay, on purpose.
    warnings.simplefilter("ignore", PerformanceWarning)
    if args.report:
        data = json.loads(Path(args.report).read_text())
        Path(args.out).write_text(_report(data["meta"], data["curves"], data["large"], data["sweep"]))
        return 0
    rows: list[dict] = []
    for features in ("patch", "hog"):
        p = s.Params(features=features)
        for name, rt, qt, gt in routes(p):
            rows += _curve(f"{name}, {features}", rt, qt, gt, args.repeats, p)
    sweep = _sweep([int(x) for x in args.sizes.split(",")], args.repeats)
    rng = np.random.default_rng(0)
    n = args.large
    rt = rng.integers(0, 256, (n, 2048), dtype=np.uint8)
    qt = rng.integers(0, 256, (n, 2048), dtype=np.uint8)
    setup = ("import numpy as np, seqslam_rs as s\nrng = np.random.default_rng(0)\n"
             f"rt = rng.integers(0, 256, ({n}, 2048), dtype=np.uint8)\n"
             f"qt = rng.integers(0, 256, ({n}, 2048), dtype=np.uint8)\n# --- measure\n")
    large = []
    for k in (None, 1, 10, DEFAULT_CANDIDATES):
        sec, _ = best_of(lambda k=k: s.match_templates(rt, qt, params=s.Params(candidates=k)), 1)
        # The same run again in a fresh interpreter, for its peak memory (not the exhaustive
        # one, minutes long: its working set is the blocked pipeline's budget).
        mib = None if k is None else peak_rss_mb(
            setup + f"s.match_templates(rt, qt, params=s.Params(candidates={k}))\n")
        large.append({"candidates": k, "seconds": sec, "peak_MiB": mib})
        print(n, large[-1], flush=True)
    meta = {"date": dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
            "machine": host(), "threads": resolve_threads(None),
            "version": s.__version__, "repeats": args.repeats, "large": n}
    out_json = ROOT / "benches" / "results" / "candidates.json"
    out_json.write_text(json.dumps({"meta": meta, "curves": rows, "large": large, "sweep": sweep}, indent=1))
    Path(args.out).write_text(_report(meta, rows, large, sweep))
    return 0


def _sweep(sizes: list[int], repeats: int) -> list[dict]:
    """Exhaustive and default-K times on random templates of ``n`` x ``n`` frames for each
    size and template length (best of ``repeats`` below 10,000 frames, else one run)."""
    out = []
    rng = np.random.default_rng(1)
    for d in (2048, 756):
        for n in sizes:
            rt = rng.integers(0, 256, (n, d), dtype=np.uint8)
            qt = rng.integers(0, 256, (n, d), dtype=np.uint8)
            reps = repeats if n < 10000 else 1
            t = {}
            for k in (None, DEFAULT_CANDIDATES):
                p = s.Params(candidates=k)
                t[k], _ = best_of(lambda p=p, rt=rt, qt=qt: s.match_templates(rt, qt, params=p), reps)
            out.append({"values": d, "n": n, "exhaustive_s": t[None], "candidates_s": t[DEFAULT_CANDIDATES],
                        "repeats": reps})
            print(out[-1], flush=True)
    return out


def _report(meta: dict, rows: list[dict], large: list[dict], sweep: list[dict]) -> str:
    lines = [
        "# Candidate search: recall and speed over K",
        "",
        f"Measured by `python benches/candidates.py --large {meta['large']}` on "
        f"{host_text(meta['machine']) if isinstance(meta['machine'], dict) else meta['machine']} "
        f"({meta['threads']} threads), "
        f"seqslam_rs {meta['version']}, {meta['date']}. Times are on templates (patch normalisation "
        f"excluded), best of {meta['repeats']} on both sides; recall from `seqslam_rs.evaluate` "
        "(+-2 frames; `accept_all` = every query's best match, `@100%P` = recall at precision 1). "
        "K = exhaustive is `candidates=None`. This machine is shared and noisy: absolute times move "
        "20-60% between runs. The algorithm is in docs/algorithm.md, section 10.",
        "",
        "| dataset | K | time (s) | time / exhaustive | recall | recall @100%P |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        base = next(x for x in rows if x["dataset"] == r["dataset"] and x["candidates"] is None)
        k = "exhaustive" if r["candidates"] is None else str(r["candidates"])
        lines.append(f"| {r['dataset']} | {k} | {r['seconds']:.3f} | {r['seconds'] / base['seconds']:.2f} | "
                     f"{r['recall']:.4f} | {r['recall_at_100p']:.4f} |")
    lines += ["", f"At the default K = {DEFAULT_CANDIDATES} (`--candidates` alone): recall minus the "
              "exhaustive recall (accept_all) is"]
    for r in rows:
        if r["candidates"] == DEFAULT_CANDIDATES:
            base = next(x for x in rows if x["dataset"] == r["dataset"] and x["candidates"] is None)
            lines.append(f"- {r['dataset']}: {r['recall'] - base['recall']:+.4f}, "
                         f"time {r['seconds'] / base['seconds']:.2f}x the exhaustive search's;")
    lines[-1] = lines[-1][:-1] + "."
    lines += ["", "## Where it pays: random templates, the exhaustive search against "
              f"K = {DEFAULT_CANDIDATES}",
              "", "N = M frames of random templates of each front end's length (patch 2048 values, HOG 756); "
              "best of the run count given; the candidate search's cost per query grows with N like a "
              "coarse row (an eighth of the SAD's bytes per cell) plus the exact cells of its K "
              "intervals, which do not grow with N, so it pays from some N on.",
              "", "| values | N = M | exhaustive (s) | candidates (s) | candidates / exhaustive | runs |",
              "|---|---|---|---|---|---|"]
    for r in sweep:
        lines.append(f"| {r['values']} | {r['n']:,} | {r['exhaustive_s']:.3f} | {r['candidates_s']:.3f} | "
                     f"{r['candidates_s'] / r['exhaustive_s']:.2f} | {r['repeats']} |")
    pays = []
    for d in sorted({r["values"] for r in sweep}, reverse=True):
        rs = sorted((r for r in sweep if r["values"] == d), key=lambda r: r["n"])
        # The smallest size from which every larger measured size is faster too.
        first = next((r["n"] for i, r in enumerate(rs)
                      if all(x["candidates_s"] < x["exhaustive_s"] for x in rs[i:])), None)
        pays.append(f"{d} values: " + (f"from N = {first:,}" if first else "at none of the sizes measured"))
    lines += ["", f"Where it pays (faster than exhaustive at that size and every larger one measured): "
              f"{'; '.join(pays)}. `seqslam_rs.params.CANDIDATES_PAY_FROM` is set from this table: below it, "
              "`candidates` warns (`seqslam_rs.errors.PerformanceWarning`) that the exhaustive search is "
              "faster."]
    base = next(x for x in large if x["candidates"] is None)
    lines += [
        "",
        f"## {meta['large']:,} x {meta['large']:,} random templates (time and memory, one run each)",
        "",
        "| K | time (s) | speed-up over exhaustive | peak memory beyond the templates (MiB) |",
        "|---|---|---|---|",
    ]
    for r in large:
        k = "exhaustive" if r["candidates"] is None else str(r["candidates"])
        mem = "not measured" if r.get("peak_MiB") is None else f"{r['peak_MiB']:.0f}"
        lines.append(f"| {k} | {r['seconds']:.1f} | {base['seconds'] / r['seconds']:.2f}x | {mem} |")
    coarse = next((x for x in large if x["candidates"] == 1), None)
    if coarse:
        lines += ["", f"K = 1 is almost only the coarse stage (one shortlisted minimum per query): "
                  f"{coarse['seconds']:.1f} s, {coarse['seconds'] / base['seconds']:.0%} of the exhaustive "
                  f"search, so no K can be more than {base['seconds'] / coarse['seconds']:.1f}x faster "
                  "at this size."]
    lines += ["", "The coarse stage is quadratic (docs/algorithm.md, section 10): one coarse row of every "
              "reference per query, with an eighth of the SAD's bytes per cell, so the speed-up is bounded "
              "by the exhaustive cost per cell over the coarse cost per cell, whatever N. Random templates "
              "have no route, so the timings at this size say nothing about recall. The sub-linear "
              "shortlists that would lift that bound (a coarse search in time, per-frame or sequence "
              "nearest-neighbour indexes) are measured in [shortlists.md](shortlists.md), second table: "
              "what each keeps of the exhaustive correct matches on both front ends.",
              "", "Regenerate the page from the last measurement: `python benches/candidates.py --report "
              "benches/results/candidates.json`."]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    raise SystemExit(main())
