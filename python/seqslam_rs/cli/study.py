"""``seqslam-rs study``: the paper's studies (:mod:`seqslam_rs.studies`)."""

from __future__ import annotations

import argparse
import os
import shlex
from dataclasses import fields
from typing import Any

from .. import evaluate as ev
from ..errors import UsageError
from ..params import PRESETS
from ..positions import FORMATS
from ..studies import PAPER_EXPOSURES_MS, Settings, blur, compare, daynight, ranks, sweep
from .common import _Parser


def _add_common(p: argparse.ArgumentParser, sources: bool = True) -> None:
    if sources:
        p.add_argument("--reference", required=True, help="reference folder, glob or video")
        p.add_argument("--query", default=None, help="query folder, glob or video (default: the reference)")
    p.add_argument("--out", "-o", required=True, help="output folder (created)")
    g = p.add_argument_group("common options")
    g.add_argument("--size", default="64x32", help="frame size WIDTHxHEIGHT (default 64x32)")
    g.add_argument("--every", type=int, default=None,
                   help="keep every N-th frame (default 1; blur: the --reference-fps spacing)")
    g.add_argument("--preset", default="paper", choices=sorted(PRESETS))
    g.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a Params field (repeatable), e.g. --set ds=20",
    )
    g.add_argument("--truth", default="aligned", help="'aligned' (default) or a ground-truth .csv/.npy file")
    g.add_argument("--one-based", action="store_true", help="the truth file is 1-based")
    g.add_argument(
        "--tolerance",
        type=float,
        default=None,
        help=f"a match is correct within this many frames (default {ev.DEFAULT_TOLERANCE}, "
        "0 with --gt-positions)",
    )
    g.add_argument(
        "--large-error",
        type=float,
        default=None,
        help="errors above this many frames are large (default: the tolerance)",
    )
    g.add_argument(
        "--large-error-m",
        type=float,
        default=None,
        help="errors above this many metres are large (needs metres: --gt-positions, "
        "--metres-per-frame or blur's --speed)",
    )
    g.add_argument(
        "--gt-positions",
        dest="positions",
        nargs=2,
        default=None,
        metavar=("REF_FILE", "QUERY_FILE"),
        help="ground truth from the positions of every source frame (KITTI poses, GPS or x,y "
        "CSV; for blur give the video's file twice): references within --radius are correct",
    )
    g.add_argument("--positions-format", default="auto", choices=FORMATS,
                   help="format of the --gt-positions files (default: detected)")
    g.add_argument("--radius", type=float, default=25.0,
                   help="metres, with --gt-positions (default 25)")
    g.add_argument(
        "--denominator",
        default="with_truth",
        choices=ev.DENOMINATORS,
        help="recall denominator (default with_truth)",
    )
    g.add_argument(
        "--statistic",
        default=None,
        choices=ev.STATISTICS,
        help="statistic swept for PR (default: the criterion)",
    )
    g.add_argument(
        "--position",
        default="centre",
        choices=ev.POSITIONS,
        help="where the error is measured (default centre of the sequence)",
    )
    g.add_argument(
        "--metres-per-frame",
        type=float,
        default=None,
        help="mean reference frame spacing, for errors in metres",
    )
    g.add_argument(
        "--ks", type=int, nargs="*", default=[1, 5, 10], help="K of recall@K (default 1 5 10; none to skip)"
    )
    g.add_argument("--effects-size", default=None, help="working size WxH of the effects")
    g.add_argument(
        "--truth-at",
        default="centre",
        choices=("centre", "end"),
        help="truth of a long exposure at its centre (default) or end",
    )
    g.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bars")
    g.add_argument("--name", default=None, help="dataset name for the titles")


def add_parser(top: Any) -> None:
    """Adds the ``study`` command and its studies to the subcommands ``top`` of the
    top-level parser."""
    parser = top.add_parser(
        "study",
        help="the paper's studies: blur, daynight, ranks, sweep, compare",
        description="Run one of the paper's studies and write a report folder.",
    )
    sub = parser.add_subparsers(dest="study", required=True, metavar="STUDY", parser_class=_Parser)
    p = sub.add_parser("blur", help="Study 1: simulated long exposures of a dense video")
    p.add_argument("video", help="a dense video file")
    p.add_argument("--exposures-ms", type=float, nargs="+", default=list(PAPER_EXPOSURES_MS),
                   help="simulated exposures (default the paper's: 132 250 500 1000 2000 5000 10000)")
    p.add_argument("--reference-fps", type=float, default=None,
                   help="reference frames per second of video (default 1, the paper's; not with --every)")
    p.add_argument("--speed", type=float, default=None, help="speed in m/s (errors in metres)")
    p.add_argument("--fps", type=float, default=None, help="video frame rate (default: the file's)")
    _add_common(p, sources=False)
    p = sub.add_parser("daynight", help="Studies 2-4: real and simulated day/night traverses")
    p.add_argument(
        "--condition",
        dest="conditions",
        action="append",
        default=None,
        metavar="LABEL=CHAIN",
        help="a query condition (repeatable; default real)",
    )
    p.add_argument("--reference-sim", default="real", metavar="CHAIN")
    p.add_argument("--pairs", type=int, default=4, help="example frame pairs per condition")
    _add_common(p)
    p = sub.add_parser("ranks", help="frame-matching analysis of Section V.E")
    p.add_argument("--reference-sim", default="real", metavar="CHAIN")
    p.add_argument("--query-sim", default="real", metavar="CHAIN")
    p.add_argument("--bins", type=int, default=50)
    p.add_argument("--pairs", type=int, default=4)
    _add_common(p)
    p = sub.add_parser("sweep", help="one parameter over a list of values")
    p.add_argument("--param", required=True, help="a Params field or 'size'")
    p.add_argument("--values", required=True, nargs="+")
    p.add_argument("--reference-sim", default="real", metavar="CHAIN")
    p.add_argument("--query-sim", default="real", metavar="CHAIN")
    _add_common(p)
    p = sub.add_parser("compare", help="several presets or parameter sets")
    p.add_argument(
        "--config",
        dest="configs",
        action="append",
        default=None,
        metavar="[LABEL=]PRESET[,KEY=VALUE...]",
        help="a configuration (repeatable; default paper and openseqslam)",
    )
    p.add_argument("--reference-sim", default="real", metavar="CHAIN")
    p.add_argument("--query-sim", default="real", metavar="CHAIN")
    _add_common(p)
    for choice in sub.choices.values():
        choice.set_defaults(handler=_run)


_SETTING_NAMES = [f.name for f in fields(Settings)]


def _run(args: argparse.Namespace, argv: list[str]) -> int:
    """Runs the study ``args.study``; ``argv`` is the whole command line after the program."""
    kw = {k: v for k, v in vars(args).items() if k not in ("command", "study", "handler", "debug")}
    study = args.study
    command = shlex.join(["python", "-m", "seqslam_rs", *argv])
    common = {k: kw.pop(k) for k in _SETTING_NAMES if k in kw}
    common["ks"] = tuple(common.get("ks") or ())
    if common.get("every") is None:  # not given: the study's default spacing
        common.pop("every", None)
    try:
        if study == "blur":
            blur(kw.pop("video"), kw.pop("out"), command=command, **kw, **common)
        elif study == "daynight":
            daynight(kw.pop("reference"), kw.pop("query"), kw.pop("out"), command=command, **kw, **common)
        elif study == "ranks":
            ranks(kw.pop("reference"), kw.pop("query"), kw.pop("out"), command=command, **kw, **common)
        elif study == "sweep":
            sweep(kw.pop("reference"), kw.pop("query"), kw.pop("out"), command=command, **kw, **common)
        else:
            common.pop("preset", None)
            if kw.get("configs") is None:
                kw.pop("configs")
            compare(kw.pop("reference"), kw.pop("query"), kw.pop("out"), command=command, **kw, **common)
    except FileNotFoundError as e:  # a missing input is bad usage, as in every command
        raise UsageError(str(e)) from e
    print(f"wrote {os.path.join(args.out, 'report.md')}")
    return 0
