"""``seqslam-rs demo``: the whole pipeline on a synthetic route generated on the spot."""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

from ..evaluate import DEFAULT_TOLERANCE
from ..formatting import fraction
from ..params import Params
from .common import PROG, _common, _error, _int_at_least
from .match import _html_page, _results
from .output import _check_out, _summary, summary_metrics, write_output

DEMO_OUT = "seqslam-demo-output"


DEMO_MIN_RECALL = 0.8  # at the default size: measured 0.84-0.96 over seeds 0-15


DEMO_FRAMES = 300


DEMO_KEEP_MATRICES = 2_000_000  # keep the [N, M] matrices in result.npz up to this size


_DEMO_EPILOG = f"""\
Generates a synthetic street (buildings, windows, trees, kerbs: structure at several
scales), films it on a bright day (with cast shadows) and again in the evening at 0.9-1.1x
the speed (dim light, street lamps, contrast change, blur, sensor noise in the dark),
matches the two with the paper preset and reports the recall within +-{DEFAULT_TOLERANCE}
frames of the known ground truth. Nothing is downloaded. The output folder (default
./{DEMO_OUT}) holds what `{PROG} match` writes, plus the frames, ground_truth.csv and,
when matplotlib is installed, matches.png.

examples:
  {PROG} demo
  {PROG} demo --out /tmp/demo --frames 500 --seed 3
  {PROG} demo --overwrite --quiet
"""


def add_parser(sub: Any) -> None:
    """Adds the ``demo`` command to the subcommands ``sub`` of the top-level parser."""
    fmt = argparse.RawDescriptionHelpFormatter
    d = sub.add_parser(
        "demo",
        help="the whole pipeline on a synthetic route, in seconds",
        description="Run SeqSLAM on a synthetic route generated on the spot and report "
        "what it found.",
        epilog=_DEMO_EPILOG,
        formatter_class=fmt,
    )
    d.add_argument("--out", "-o", metavar="DIR", default=DEMO_OUT,
                   help=f"output folder (default ./{DEMO_OUT}; must not exist)")
    d.add_argument("--frames", type=_int_at_least(30), default=DEMO_FRAMES, metavar="N",
                   help=f"frames per traverse (default {DEMO_FRAMES}; longer routes have more "
                   "look-alike places)")
    d.add_argument("--seed", type=_int_at_least(0), default=0, metavar="S",
                   help="seed of the synthetic route (default 0)")
    d.add_argument("--overwrite", action="store_true",
                   help="replace DIR if it is a previous output folder")
    _common(d)
    d.set_defaults(handler=_cmd_demo)


def _is_demo_output(out: Path) -> bool:
    try:
        return json.loads((out / "summary.json").read_text()).get("command") == "demo"
    except (OSError, ValueError, AttributeError):
        return False


def _cmd_demo(args: argparse.Namespace, argv: list[str]) -> int:
    from ..camera import Preprocess
    from ..demo import STEP, make_demo
    from ..groundtruth import GroundTruth
    from ..io import load_traverse
    from ..matching import match

    t_start = time.perf_counter()
    out = Path(os.path.expanduser(args.out))
    # Re-running the README's first command replaces the previous demo output in the
    # default folder; any other existing folder still needs --overwrite.
    args.overwrite = args.overwrite or (args.out == DEMO_OUT and _is_demo_output(out))
    _check_out(out, args.overwrite)
    params = Params.preset("paper")
    summary = _summary("demo", argv, "paper", params)
    pre = Preprocess(size=(64, 32))
    quiet = args.quiet

    t = time.perf_counter()
    route = make_demo(args.frames, args.seed)
    t_gen = time.perf_counter() - t
    t = time.perf_counter()
    ref = load_traverse(route.reference, pre)
    t_ref = time.perf_counter() - t
    t = time.perf_counter()
    qry = load_traverse(route.query, pre)
    t_qry = time.perf_counter() - t
    gt = GroundTruth([[int(r)] if r >= 0 else None for r in route.truth], len(ref), len(qry),
                     source="synthetic route")

    t = time.perf_counter()
    result = match(ref.frames, qry.frames, params=params, keep_matrices=True)
    t_match = time.perf_counter() - t
    result.extra = {"reference_source": "demo day", "query_source": "demo evening",
                    "seed": args.seed}
    metrics = summary_metrics(result, gt, DEFAULT_TOLERANCE)

    summary.update({
        "title": f"seqslam-rs demo (seed {args.seed}): recall {fraction(metrics['recall'])} "
                 f"within +-{DEFAULT_TOLERANCE} frames",
        "inputs": {
            "reference": {"source": "synthetic day", "kind": "synthetic", "frames": len(ref),
                          "size": list(ref.size), "seed": args.seed,
                          "world_pixels_per_frame": STEP},
            "query": {"source": "synthetic evening", "kind": "synthetic", "frames": len(qry),
                      "size": list(qry.size), "seed": args.seed,
                      "speed_min": float(route.speed.min()),
                      "speed_max": float(route.speed.max())},
        },
        "preprocess": {"size": list(pre.size), "crop": None, "interpolation": pre.interpolation,
                       "every": 1, "skip_bad": False},
        "frames": {"reference": len(ref), "query": len(qry)},
        "skipped": [],
        "timings": {"generate": t_gen, "load_reference": t_ref, "load_query": t_qry,
                    "match": t_match},
        "results": _results(result),
        "ground_truth": {"source": "ground_truth.csv", "format": "csv",
                         "tolerance": DEFAULT_TOLERANCE, "one_based": False,
                         "queries_with_truth": int(gt.n_with_truth)},
        "metrics": metrics,
    })

    def extra(folder: Path) -> list[str]:
        import cv2

        for name, frames in (("reference", route.reference), ("query", route.query)):
            d = folder / "frames" / name
            d.mkdir(parents=True)
            for i, f in enumerate(frames):
                ok, buf = cv2.imencode(".png", f)
                if not ok:
                    raise OSError(f"cannot encode frame {i} of the {name} as PNG")
                buf.tofile(str(d / f"{i:05d}.png"))
        with open(folder / "ground_truth.csv", "w", encoding="utf-8", newline="") as fh:
            fh.write("query,reference\n")
            for q, r in route.truth_pairs():
                fh.write(f"{int(q)},{int(r)}\n")
        files = ["frames/reference/", "frames/query/", "ground_truth.csv"]
        return files + _html_page(result, ref, qry, gt, DEFAULT_TOLERANCE, summary["title"])(folder)

    small = len(ref) * len(qry) <= DEMO_KEEP_MATRICES
    names = [f"{i:05d}.png" for i in range(len(qry))]  # the query frames it writes
    write_output(out, result, summary, names=names, overwrite=args.overwrite, keep_matrices=small,
                 plot=True, gt=gt, extra=extra, t_start=t_start)
    elapsed = time.perf_counter() - t_start
    recall = metrics["recall"] or 0.0
    if not quiet:
        shown = out.resolve()
        png = " matches.png," if (out / "matches.png").exists() else ""
        print(f"seqslam-rs demo: a synthetic route of {len(ref)} frames, filmed on a bright day "
              f"and again in the evening at {route.speed.min():.2f}-{route.speed.max():.2f}x "
              f"the speed (seed {args.seed})")
        print(f"  matched {metrics['matched']} of {metrics['queries']} queries with the paper "
              f"preset ({metrics['queries_with_sequence']} with a full sequence of "
              f"{params.ds} frames)")
        print(f"  recall {recall:.3f} within +-{DEFAULT_TOLERANCE} frames of the ground truth "
              f"(precision {fraction(metrics['precision'])}, {metrics['correct_matches']} of "
              f"{metrics['queries_with_truth']} queries found)")
        print(f"  took {elapsed:.2f} s (generate {t_gen:.2f} s, match {t_match:.3f} s, "
              f"write {summary['timings']['write']:.2f} s)")
        print(f"  output: {shown} (matches.csv, result.npz, summary.json,{png} frames/, "
              "ground_truth.csv)")
        print(f"  browse the matches: open {shown / 'index.html'} in a browser")
        print(f"  next: {PROG} match {shown / 'frames' / 'reference'} "
              f"{shown / 'frames' / 'query'} --gt {shown / 'ground_truth.csv'} "
              f"--tolerance {DEFAULT_TOLERANCE} --out my-first-match")
    if args.frames == DEMO_FRAMES and recall < DEMO_MIN_RECALL:
        _error(f"the demo found only {recall:.3f} of the route (expected at least "
               f"{DEMO_MIN_RECALL}): this installation may be broken")
        return 1
    return 0
