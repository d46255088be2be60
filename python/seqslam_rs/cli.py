"""The ``seqslam-rs`` command line (also ``python -m seqslam_rs``).

Subcommands:

* ``match REF QUERY --out DIR``: SeqSLAM between two traverses (folders, globs or videos),
  written atomically into DIR (``matches.csv``, ``result.npz``, ``summary.json``);
* ``demo``: the whole pipeline on a synthetic route generated on the spot
  (:mod:`seqslam_rs.demo`), written by the same writer;
* ``study``: delegated to ``seqslam_rs.studies.main(argv)`` (imported lazily);
* ``learn`` / ``localise``: delegated to ``seqslam_rs.online_cli.main(argv)`` with the
  subcommand name as ``argv[0]`` (imported lazily).

Exit codes: 0 success, 1 failure while processing, 2 bad usage (argparse errors, invalid
parameters, missing inputs, an existing output folder), 130 interrupted. Errors are one
line on stderr, ``seqslam-rs: error: ...``; ``--debug`` adds the traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import importlib
import json
import math
import os
import platform
import shutil
import signal
import sys
import threading
import time
import traceback
import warnings
from collections.abc import Callable, Iterator, Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from .errors import UsageError
from .evaluate import DEFAULT_TOLERANCE, localisation_error, resolve_tolerance
from .params import MAX_INT, MAX_THREADS, PRESETS, Params, resolve_simd, resolve_threads
from .positions import FORMATS
from .result import MatchResult, fresh_dir, replace_dir

__all__ = [
    "main",
    "build_parser",
    "UsageError",
    "summary_metrics",
    "write_output",
    "write_matches_csv",
    "plot_matches",
]

PROG = "seqslam-rs"
#: Largest --size accepted, pixels per frame.
MAX_FRAME_PIXELS = 1 << 20
SUMMARY_FORMAT = "seqslam_rs.summary"
SUMMARY_VERSION = 1
DEMO_OUT = "seqslam-demo-output"
DEMO_MIN_RECALL = 0.8  # at the default size: measured 0.84-0.96 over seeds 0-15
DEMO_FRAMES = 300
DEMO_KEEP_MATRICES = 2_000_000  # keep the [N, M] matrices in result.npz up to this size
GT_FORMATS = ("auto", "aligned", "csv", "correspondences", "matrix")

#: Subcommands handled by other modules: name -> (module, pass the name as argv[0], help).
DELEGATED: dict[str, tuple[str, bool, str]] = {
    "study": ("seqslam_rs.studies", False, "experiments and parameter studies"),
    "learn": ("seqslam_rs.online_cli", True, "build a map for online localisation"),
    "localise": ("seqslam_rs.online_cli", True, "localise frames against a map, online"),
    "view": ("seqslam_rs.view_cli", False, "browse the matches of a run in an HTML page"),
}


class _ArgError(Exception):
    """An argparse error, raised instead of argparse's print-and-exit."""

    def __init__(self, message: str, prog: str) -> None:
        super().__init__(message)
        self.prog = prog


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # type: ignore[override]
        raise _ArgError(message, self.prog)


# ---------------------------------------------------------------------------------------
# Argument parsing
# ---------------------------------------------------------------------------------------

_TOP_EPILOG = f"""\
start with `{PROG} demo`; every command has its own --help with examples.

examples:
  {PROG} demo
  {PROG} match ref_frames/ query_frames/ --out results/
  {PROG} match day.mp4 night.mp4 --preset openseqslam --every 5 --out night-vs-day
  {PROG} match --preset paper --dump-config > params.toml
  {PROG} view results/ --open
  {PROG} match --help

exit codes: 0 success, 1 failure while processing, 2 bad usage, 130 interrupted.
"""

_MATCH_EPILOG = f"""\
REF and QUERY are each a folder of images (sorted naturally: img2 < img10), a quoted glob
pattern ("frames/*.jpg", "**" recurses) or a video file. Every frame is converted to grey,
cropped (--crop, in original pixels), resized (--size) and matched with SeqSLAM.

DIR receives matches.csv (query, reference, velocity, score, ratio, matched; 0-based
indices into the loaded traverses, reference -1 where no full sequence exists), result.npz
(seqslam_rs.MatchResult.load reads it back) and summary.json (parameters, versions,
timings, frame counts, skipped files, metrics). DIR is built in a temporary folder beside
it and renamed at the end: an interrupted run leaves nothing behind. An existing DIR is
refused unless --overwrite (which only replaces a previous {PROG} output folder).

parameters: the preset, then --config FILE (flat TOML: Params fields plus an optional
"preset" key), then every --set key=value in order. --dump-config prints the result as
TOML and exits; docs/algorithm.md defines every field.

ground truth (--gt): "aligned" (query i is reference i, e.g. Nordland), a CSV of
query,reference pairs (e.g. VPR-Bench Corridor) or OpenSeqSLAM2 query,reference,tolerance
rows, sparse correspondences (--gt-format correspondences, interpolated) or a .npy/.npz
matrix [n_reference, n_query]; or positions (--gt-positions REF_FILE QUERY_FILE: KITTI
poses, GPS latitude/longitude or x,y metres, one row per source frame), where the correct
references of a query lie within --radius metres (default 25) and errors are reported in
metres too. A match is correct when it lies within --tolerance reference frames of a
correct reference (default 2 frames, 0 with --gt-positions: the radius is the tolerance;
seqslam_rs.evaluate.DEFAULT_TOLERANCE is the one default). precision = correct matches /
matches; recall = correct matches / queries with ground truth;
fraction_correct_with_sequence = correct best matches / queries with a full sequence
(ignores the threshold). With --every or --skip-bad, the indices of
the file refer to the source frames and are mapped onto the loaded ones.

examples:
  {PROG} match summer/ winter/ --gt aligned --tolerance 2 --out nordland
  {PROG} match corridor/ref corridor/query --gt corridor/ground_truth.csv --out corridor
  {PROG} match day/ night/ --gt-positions day_gps.csv night_gps.csv --radius 25 --out run2
  {PROG} match day.mp4 night.mp4 --every 5 --crop 0,0,1280,600 --size 64x32 --out run1
  {PROG} match "ref/*.png" "qry/*.png" --preset openseqslam --set ds=20 --out run2
  {PROG} match ref/ qry/ --config params.toml --set vmax=1.3 --skip-bad --out run3
  {PROG} match --preset openseqslam --set ds=20 --dump-config > params.toml
"""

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


def _size(text: str) -> tuple[int, int]:
    parts = text.lower().replace("×", "x").split("x")
    try:
        w, h = (int(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected WIDTHxHEIGHT in pixels, e.g. 64x32, got {text!r}"
        ) from None
    if w < 1 or h < 1:
        raise argparse.ArgumentTypeError(f"expected a positive WIDTHxHEIGHT, got {text!r}")
    if w * h > MAX_FRAME_PIXELS:
        raise argparse.ArgumentTypeError(
            f"expected at most {MAX_FRAME_PIXELS} pixels (SeqSLAM compares tiny frames, e.g. "
            f"64x32), got {text!r}")
    return w, h


def _crop(text: str) -> tuple[int, int, int, int]:
    try:
        x0, y0, x1, y1 = (int(p) for p in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected x0,y0,x1,y1 in pixels of the original image, got {text!r}"
        ) from None
    if min(x0, y0) < 0 or x1 <= x0 or y1 <= y0:
        raise argparse.ArgumentTypeError(
            f"expected 0 <= x0 < x1 and 0 <= y0 < y1 (half-open pixel rectangle), got {text!r}"
        )
    return x0, y0, x1, y1


def _int_at_least(lo: int, hi: int = MAX_INT) -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if v < lo:
            raise argparse.ArgumentTypeError(f"expected an integer >= {lo}, got {v}")
        if v > hi:
            raise argparse.ArgumentTypeError(f"expected an integer <= {hi}, got {v}")
        return v

    parse.__name__ = f"integer >= {lo}"
    return parse


def _gt_arguments(p: argparse.ArgumentParser) -> None:
    """The ground-truth options, the same for every command that takes them."""
    gt = p.add_argument_group("ground truth")
    gt.add_argument("--gt", metavar="FILE",
                    help='ground-truth file, or "aligned" for index-aligned traverses')
    gt.add_argument("--gt-format", choices=GT_FORMATS, default="auto",
                    help="auto (default): aligned for the word aligned, matrix for "
                    ".npy/.npz, else csv")
    gt.add_argument("--gt-one-based", action="store_true",
                    help="the file's indices are 1-based (MATLAB, OpenSeqSLAM2)")
    gt.add_argument("--gt-positions", nargs=2, metavar=("REF_FILE", "QUERY_FILE"),
                    help="ground truth from the positions of every source frame of each "
                    "traverse (KITTI poses, GPS CSV or x,y CSV)")
    gt.add_argument("--positions-format", choices=FORMATS, default="auto",
                    help="format of the --gt-positions files (default: detected)")
    gt.add_argument("--radius", type=_positive_metres, metavar="M",
                    help="with --gt-positions: references within M metres are correct "
                    "(default 25)")
    gt.add_argument("--tolerance", type=_int_at_least(0), metavar="N",
                    help="frames either side of a correct reference still counted correct "
                    f"(default {DEFAULT_TOLERANCE}, 0 with --gt-positions)")


def _has_gt(args: argparse.Namespace) -> bool:
    """The command was given ground truth (--gt or --gt-positions)."""
    return args.gt is not None or args.gt_positions is not None


def _check_gt_args(args: argparse.Namespace) -> None:
    """Completes and checks the ground-truth options before any work (UsageError)."""
    if args.gt_positions is not None:
        if args.gt is not None or args.gt_format != "auto":
            raise UsageError("--gt-positions replaces --gt and --gt-format: give one of them")
        for name in args.gt_positions:
            if not os.path.isfile(os.path.expanduser(name)):
                what = "is not a regular file" if os.path.exists(os.path.expanduser(name)) else "not found"
                raise UsageError(f"--gt-positions: position file {name} {what}")
        args.gt_positions = [os.path.expanduser(n) for n in args.gt_positions]
        return
    if args.radius is not None or args.positions_format != "auto":
        raise UsageError("--radius and --positions-format need --gt-positions REF_FILE QUERY_FILE")
    if args.gt is None and (args.gt_format != "auto" or args.tolerance is not None):
        if args.gt_format == "aligned":
            args.gt = "aligned"
        else:
            raise UsageError("--gt-format and --tolerance need --gt FILE (or --gt aligned)")
    if args.gt is not None and args.gt != "aligned" and args.gt_format != "aligned":
        if not os.path.isfile(os.path.expanduser(args.gt)):
            what = "is not a regular file" if os.path.exists(os.path.expanduser(args.gt)) else "not found"
            raise UsageError(f"--gt: ground-truth file {args.gt} {what}")
        args.gt = os.path.expanduser(args.gt)
    if args.gt_format == "aligned" and args.gt not in (None, "aligned"):
        raise UsageError('--gt-format aligned takes no file: use --gt aligned')


def _positive_metres(text: str) -> float:
    """argparse type: a finite number of metres > 0."""
    try:
        x = float(text)
    except ValueError:
        x = math.nan
    if not (math.isfinite(x) and x > 0):
        raise argparse.ArgumentTypeError(f"expected a number of metres > 0, got {text!r}")
    return x


def _positive_seconds(text: str) -> float:
    """argparse type: a finite number of seconds > 0."""
    try:
        x = float(text)
    except ValueError:
        x = math.nan
    if not (math.isfinite(x) and x > 0):
        raise argparse.ArgumentTypeError(f"expected a number of seconds > 0, got {text!r}")
    return x


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--quiet", "-q", action="store_true",
                   help="no progress bars and no report (errors are still printed)")
    p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                   help="print the traceback of an error")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``seqslam-rs`` (delegated subcommands are listed only)."""
    from . import __version__

    fmt = argparse.RawDescriptionHelpFormatter
    parser = _Parser(
        prog=PROG,
        description="SeqSLAM visual place recognition with a fast Rust core.",
        epilog=_TOP_EPILOG,
        formatter_class=fmt,
    )
    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    parser.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help="print the traceback of an error")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    m = sub.add_parser(
        "match",
        usage=f"{PROG} match REF QUERY --out DIR [options]\n"
        f"       {PROG} match --dump-config [--preset NAME] [--config FILE] [--set KEY=VALUE]",
        help="match a query traverse against a reference traverse",
        description="Match every frame of QUERY to REF with SeqSLAM and write the result "
        "into DIR.",
        epilog=_MATCH_EPILOG,
        formatter_class=fmt,
    )
    m.add_argument("reference", nargs="?", metavar="REF",
                   help="reference traverse: folder, glob pattern or video")
    m.add_argument("query", nargs="?", metavar="QUERY",
                   help="query traverse: folder, glob pattern or video")
    m.add_argument("--out", "-o", metavar="DIR", help="output folder (must not exist)")
    g = m.add_argument_group("parameters")
    g.add_argument("--preset", choices=sorted(PRESETS),
                   help="starting parameter set (default: the config file's preset, else paper)")
    g.add_argument("--config", metavar="FILE", help="TOML parameter file")
    g.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="override one parameter, e.g. --set ds=20 (repeatable)")
    g.add_argument("--dump-config", action="store_true",
                   help="print the full parameter set as TOML and exit")
    pp = m.add_argument_group("frames")
    pp.add_argument("--size", type=_size, default=(64, 32), metavar="WxH",
                    help="frame size SeqSLAM compares, pixels (default 64x32)")
    pp.add_argument("--crop", type=_crop, metavar="x0,y0,x1,y1",
                    help="crop in pixels of the original image, before the resize")
    pp.add_argument("--interpolation", choices=("area", "lanczos", "linear"), default="area",
                    help="resize filter (default area)")
    pp.add_argument("--every", type=_int_at_least(1), default=1, metavar="K",
                    help="keep every K-th image / video frame (default 1)")
    pp.add_argument("--skip-bad", action="store_true",
                    help="skip unreadable images (recorded in summary.json) instead of failing")
    pp.add_argument("--calibrate-speed", action="store_true",
                    help="set v_av from the two videos' frame rates (paper IV.F): reference fps "
                    "/ query fps, the reference frames passed per query frame at equal speed")
    _gt_arguments(m)
    ex = m.add_argument_group("execution")
    ex.add_argument("--max-memory", metavar="SIZE",
                    help="working-set budget of the blocked pipeline (per task on a cluster), "
                    "e.g. 512MiB (default: a quarter of the available memory, at most 1 GiB)")
    ex.add_argument("--scheduler", metavar="ADDRESS",
                    help="run the tasks on a Dask cluster, e.g. tcp://host:8786 "
                    "(needs seqslam_rs[distributed])")
    ex.add_argument("--connect-timeout", type=_positive_seconds, default=30.0, metavar="S",
                    help="seconds to wait for the --scheduler (default 30; used with --scheduler)")
    ex.add_argument("--workers", type=_int_at_least(1, MAX_THREADS), metavar="N",
                    help="run the tasks on a local Dask cluster of N worker processes")
    o = m.add_argument_group("output")
    o.add_argument("--overwrite", action="store_true",
                   help="replace DIR if it is a previous output folder")
    o.add_argument("--keep-matrices", action="store_true",
                   help="also store the [N, M] difference matrices in result.npz")
    o.add_argument("--plot", action="store_true",
                   help="also write matches.png")
    o.add_argument("--html", action="store_true",
                   help="also write index.html, a match browser to open from disk (see "
                   f"{PROG} view --help)")
    _common(m)
    m.set_defaults(handler=_cmd_match)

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

    for name, (_, _, text) in DELEGATED.items():
        sub.add_parser(name, help=text, add_help=False)
    return parser


# ---------------------------------------------------------------------------------------
# Entry point
# ---------------------------------------------------------------------------------------


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _error(message: str) -> None:
    print(f"{PROG}: error: {_one_line(message)}", file=sys.stderr, flush=True)


def _warn(message: str) -> None:
    print(f"{PROG}: warning: {_one_line(message)}", file=sys.stderr, flush=True)


def _describe(exc: BaseException) -> str:
    text = str(exc)
    if isinstance(exc, (ValueError, OSError, UsageError)) and text:
        return text
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def main(argv: Sequence[str] | None = None) -> int:
    """Runs ``seqslam-rs`` with ``argv`` (default ``sys.argv[1:]``); returns the exit code."""
    args_in = list(sys.argv[1:] if argv is None else argv)
    k = 0
    while k < len(args_in) and args_in[k] == "--debug":
        k += 1
    if k < len(args_in) and args_in[k] in DELEGATED:
        return _delegate(args_in[k], args_in[k + 1 :], debug=k > 0)

    parser = build_parser()
    try:
        args = parser.parse_args(args_in)
    except _ArgError as e:
        _error(f"{e} (see: {e.prog} --help)")
        return 2
    except SystemExit as e:  # --help, --version
        return e.code if isinstance(e.code, int) else 0
    debug = bool(getattr(args, "debug", False))
    if getattr(args, "handler", None) is None:
        parser.print_help(sys.stderr)
        return 2
    return run_command(lambda: args.handler(args, args_in), debug)


#: Outputs the running command has completed: an interruption after them says so.
_completed: list[Path] = []


def _mark_completed(out: Path) -> None:
    """Records that ``out`` is complete (called right after it is committed)."""
    _completed.append(out)


def run_command(command: Callable[[], int], debug: bool) -> int:
    """Runs ``command`` and maps its outcome to an exit code with a one-line message:
    :class:`UsageError` -> 2, interruption (Ctrl-C, SIGTERM) -> 130, any other error -> 1
    (the traceback too with ``debug``)."""
    try:
        with _terminate_as_interrupt():
            return int(command())
    except UsageError as e:
        if debug:
            traceback.print_exc()
        _error(_describe(e))
        return 2
    except KeyboardInterrupt:
        if debug:
            traceback.print_exc()
        if _completed:
            done = ", ".join(str(p) for p in _completed)
            _error(f"interrupted after the output was complete ({done} was written in full)")
        else:
            _error("interrupted (no output was written)")
        return 130
    except Exception as e:  # noqa: BLE001 - every failure becomes one line and exit 1
        if debug:
            traceback.print_exc()
        _error(_describe(e))
        return 1
    finally:
        _completed.clear()


@contextlib.contextmanager
def _terminate_as_interrupt() -> Iterator[None]:
    """SIGTERM raises KeyboardInterrupt while a command runs (main thread only), so that
    ``kill`` cleans up the temporary output folder like Ctrl-C does."""
    if threading.current_thread() is not threading.main_thread() or not hasattr(
        signal, "SIGTERM"
    ):
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    try:
        previous = signal.signal(signal.SIGTERM, handler)
    except (ValueError, OSError):  # not allowed here (embedded interpreter)
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _delegate(name: str, rest: list[str], debug: bool) -> int:
    module_name, with_name, _ = DELEGATED[name]
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as e:
        if debug:
            traceback.print_exc()
        if e.name == module_name:
            _error(f"the {name} command is not available: this installation of seqslam_rs "
                   f"has no {module_name} module")
        else:
            _error(f"the {name} command needs the module {e.name}, which is not installed")
        return 1
    except Exception as e:  # noqa: BLE001
        if debug:
            traceback.print_exc()
        _error(f"the {name} command failed to load ({module_name}): {_describe(e)}")
        return 1
    entry = getattr(module, "main", None)
    if not callable(entry):
        _error(f"the {name} command is not available: {module_name} has no main(argv)")
        return 1
    try:
        rc = entry([name, *rest] if with_name else list(rest))
    except SystemExit as e:
        if e.code is None or isinstance(e.code, int):
            return e.code or 0
        _error(str(e.code))
        return 1
    except KeyboardInterrupt:
        _error("interrupted")
        return 130
    except Exception as e:  # noqa: BLE001
        if debug:
            traceback.print_exc()
        _error(_describe(e))
        return 1
    return 0 if rc is None else int(rc)


# ---------------------------------------------------------------------------------------
# Inputs
# ---------------------------------------------------------------------------------------


def _source_kind(what: str, spec: str) -> str:
    """'video' or 'images'; :class:`UsageError` naming the path when it cannot be a
    traverse (missing, empty folder, no match for a pattern, unsupported file)."""
    from .io import IMAGE_EXTENSIONS, VIDEO_EXTENSIONS, list_images

    s = os.path.expanduser(spec)
    if os.path.isdir(s) or (not os.path.exists(s) and any(c in s for c in "*?[")):
        try:
            list_images(s)
        except (ValueError, OSError) as e:
            raise UsageError(f"{what}: {e}") from e
        return "images"
    if os.path.isfile(s):
        ext = os.path.splitext(s)[1].lower()
        if ext in VIDEO_EXTENSIONS:
            return "video"
        if ext in IMAGE_EXTENSIONS:
            return "images"
        raise UsageError(
            f"{what}: {s} is neither a folder, an image ({', '.join(IMAGE_EXTENSIONS)}) nor a "
            f"video ({', '.join(VIDEO_EXTENSIONS)})"
        )
    raise UsageError(f"{what}: no such folder or file: {s}")


def _load(what: str, spec: str, kind: str, pre: Any, every: int, skip_bad: bool,
          quiet: bool) -> Any:
    from .io import load_traverse

    kw: dict[str, Any] = {"every": every, "progress": not quiet}
    if kind == "images":
        kw["skip_bad"] = skip_bad
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            traverse = load_traverse(os.path.expanduser(spec), pre, **kw)
        except FileNotFoundError as e:
            raise UsageError(f"{what}: {e}") from e
        except ValueError as e:
            hint = ""
            text = str(e)
            if kind == "images" and not skip_bad and (
                "cannot decode" in text or "cannot read" in text or "is empty" in text
            ):
                hint = " (pass --skip-bad to skip unreadable images)"
            raise ValueError(f"{what}: {text}{hint}") from e
    if not quiet:
        for w in caught:
            _warn(f"{what}: {w.message}")
    return traverse


def _source_positions(spec: str | None, traverse: Any, every: int) -> tuple[np.ndarray, int]:
    """For each loaded frame its position in the source (file list or video), and the
    number of source frames."""
    n = len(traverse)
    if spec is None or (every == 1 and not traverse.skipped):
        return np.arange(n, dtype=np.int64), n
    names = traverse.names
    if all(isinstance(x, (int, np.integer)) for x in names):  # video frame numbers
        pos = np.asarray(names, dtype=np.int64)
        return pos, int(pos.max()) + every
    from .io import list_images

    _, all_names, _ = list_images(os.path.expanduser(spec))
    index = {name: i for i, name in enumerate(all_names)}
    return np.asarray([index[x] for x in names], dtype=np.int64), len(all_names)


def _positions_truth(args: argparse.Namespace, ref: Any, qry: Any) -> tuple[Any, dict]:
    """Ground truth from --gt-positions: rows of the files are source frames."""
    from . import groundtruth as G
    from .positions import load_pair

    pos_r, n_r = _source_positions(args.reference, ref, args.every)
    pos_q, n_q = _source_positions(args.query, qry, args.every)
    ref_file, qry_file = args.gt_positions
    try:
        ref_xy, qry_xy = load_pair(ref_file, qry_file, args.positions_format)
    except (ValueError, OSError) as e:
        raise UsageError(f"--gt-positions: {e}") from e
    for name, xy, n, role in ((ref_file, ref_xy, n_r, "reference"), (qry_file, qry_xy, n_q, "query")):
        if len(xy) != n:
            raise UsageError(f"--gt-positions: {name} has {len(xy)} positions, the {role} has "
                             f"{n} source frames (one row per source frame expected)")
    radius = 25.0 if args.radius is None else args.radius
    gt = G.from_positions(ref_xy[pos_r], qry_xy[pos_q], radius=radius)
    tol = resolve_tolerance(args.tolerance, gt.has_positions)
    info = {
        "source": [ref_file, qry_file],
        "format": "positions",
        "positions_format": args.positions_format,
        "radius_m": radius,
        "tolerance": tol,
        "one_based": False,
        "queries_with_truth": int(gt.n_with_truth),
    }
    return (gt, tol), info


def _load_ground_truth(args: argparse.Namespace, ref: Any, qry: Any) -> tuple[Any, dict]:
    from . import groundtruth as G

    if getattr(args, "gt_positions", None) is not None:
        return _positions_truth(args, ref, qry)
    fmt = args.gt_format
    spec = args.gt
    if fmt == "auto":
        if spec == "aligned":
            fmt = "aligned"
        elif spec.lower().endswith((".npy", ".npz")):
            fmt = "matrix"
        else:
            fmt = "csv"
    pos_r, n_r = _source_positions(args.reference, ref, args.every)
    pos_q, n_q = _source_positions(args.query, qry, args.every)
    try:
        if fmt == "aligned":
            src = G.aligned(n_r, n_q)
        elif fmt == "csv":
            src = G.from_csv(spec, n_r, n_q, one_based=args.gt_one_based)
        elif fmt == "correspondences":
            src = G.from_correspondences(spec, n_r, n_q, one_based=args.gt_one_based)
        else:
            src = G.from_matrix(spec, n_r, n_q)
    except (ValueError, OSError) as e:
        raise UsageError(f"--gt: {e}") from e
    if np.array_equal(pos_r, np.arange(len(ref))) and np.array_equal(
        pos_q, np.arange(len(qry))
    ) and (n_r, n_q) == (len(ref), len(qry)):
        gt = src
    else:
        inverse = {int(p): i for i, p in enumerate(pos_r)}
        refs = [
            [inverse[int(r)] for r in src.references[int(pq)] if int(r) in inverse]
            for pq in pos_q
        ]
        gt = G.GroundTruth(refs, len(ref), len(qry), source=src.source)
    tol = resolve_tolerance(args.tolerance, gt.has_positions)
    info = {
        "source": spec if fmt != "aligned" else "aligned",
        "format": fmt,
        "tolerance": tol,
        "one_based": bool(args.gt_one_based),
        "queries_with_truth": int(gt.n_with_truth),
    }
    return (gt, tol), info


# ---------------------------------------------------------------------------------------
# Metrics
# ---------------------------------------------------------------------------------------


def summary_metrics(result: MatchResult, gt: Any, tolerance: float | None = None) -> dict[str, Any]:
    """Single-match metrics of ``result`` against the ground truth ``gt``.

    A query's match is correct when its reference lies within ``tolerance`` frames of a
    correct reference (``gt.nearest(q, r) <= tolerance``; default
    :func:`seqslam_rs.evaluate.resolve_tolerance`).

    Returns a dict: ``tolerance``, ``queries``, ``queries_with_truth``,
    ``queries_with_sequence``, ``matched`` (all matched queries), ``matched_with_truth``,
    ``correct_matches``, ``precision`` (correct matches / matched; ``None`` when nothing is
    matched), ``recall`` (correct matches / queries with truth), ``correct_with_sequence``
    and ``fraction_correct_with_sequence`` (correct best matches, matched or not / queries
    with a full sequence). With positions in ``gt`` also ``mean_error_m``,
    ``median_error_m`` and ``max_error_m``: distances between the query's and its matched
    reference's positions over the matched queries with truth (``None`` when there are none).
    """
    idx = np.asarray(result.reference_index)
    matched = np.asarray(result.matched, dtype=bool)
    m = len(idx)
    if gt.n_query != m or gt.n_reference != result.n_reference:
        raise ValueError(
            f"the ground truth is for {gt.n_reference} reference x {gt.n_query} query frames, "
            f"the result for {result.n_reference} x {m}"
        )
    tolerance = resolve_tolerance(tolerance, gt.has_positions)
    has_seq = idx >= 0
    has_truth = np.array([r.size > 0 for r in gt.references], dtype=bool)
    correct = np.zeros(m, dtype=bool)
    for j in np.flatnonzero(has_seq & has_truth):
        correct[j] = gt.nearest(int(j), int(idx[j])) <= tolerance
    n_matched = int(matched.sum())
    n_truth = int(has_truth.sum())
    n_seq = int(has_seq.sum())
    tp = int((correct & matched).sum())
    metres: dict[str, float | None] = {}
    if gt.has_positions:
        err = localisation_error(idx, gt, metres=True)[matched & has_truth & has_seq]
        for key, f in (("mean_error_m", np.mean), ("median_error_m", np.median), ("max_error_m", np.max)):
            metres[key] = float(f(err)) if err.size else None
    return {
        "tolerance": tolerance,
        "queries": m,
        "queries_with_truth": n_truth,
        "queries_with_sequence": n_seq,
        "matched": n_matched,
        "matched_with_truth": int((matched & has_truth).sum()),
        "correct_matches": tp,
        "precision": tp / n_matched if n_matched else None,
        "recall": tp / n_truth if n_truth else None,
        "correct_with_sequence": int(correct.sum()),
        "fraction_correct_with_sequence": int(correct.sum()) / n_seq if n_seq else None,
        **metres,
    }


# ---------------------------------------------------------------------------------------
# Writing
# ---------------------------------------------------------------------------------------


def _fmt(v: Any) -> str:
    f = float(v)
    if math.isnan(f):
        return "nan"
    return str(np.float32(f))


def write_matches_csv(path: str | os.PathLike, result: MatchResult) -> None:
    """``matches.csv``: one row per query, columns query, reference, velocity, score,
    ratio, matched (0/1); 0-based indices, reference -1 (and nan) where no sequence."""
    with open(path, "w", encoding="utf-8", newline="") as fh:
        fh.write("query,reference,velocity,score,ratio,matched\n")
        for j in range(len(result)):
            fh.write(
                f"{j},{int(result.reference_index[j])},{_fmt(result.velocity[j])},"
                f"{_fmt(result.score[j])},{_fmt(result.ratio[j])},"
                f"{1 if result.matched[j] else 0}\n"
            )


def _json_clean(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _json_clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_clean(v) for v in x]
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        f = float(x)
        return f if math.isfinite(f) else None
    if isinstance(x, os.PathLike):
        return os.fspath(x)
    return x


def _write_summary(path: str | os.PathLike, summary: dict) -> None:
    with open(path, "w", encoding="utf-8") as fh:
        json.dump(_json_clean(summary), fh, indent=2, ensure_ascii=False, allow_nan=False)
        fh.write("\n")


def plot_matches(path: str | os.PathLike, result: MatchResult, gt: Any = None,
                 tolerance: int = 0, title: str = "") -> bool:
    """Writes a PNG of the difference matrices with the matches; returns False (and
    writes nothing) when matplotlib is not installed or the result has no matrices."""
    if result.difference is None:
        return False
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        return False
    idx = result.reference_index
    q = np.flatnonzero(idx >= 0)
    matched = result.matched[q]
    good = np.zeros(len(q), dtype=bool)
    if gt is not None:
        good = np.array([gt.references[j].size > 0 and gt.nearest(int(j), int(idx[j]))
                         <= tolerance for j in q], dtype=bool)
    panels = [("difference matrix", result.difference)]
    if result.normalised is not None:
        panels.append(("neighbourhood-normalised", result.normalised))
    fig = Figure(figsize=(5.0 * len(panels), 4.6), dpi=110)
    FigureCanvasAgg(fig)
    for k, (name, mat) in enumerate(panels):
        ax = fig.add_subplot(1, len(panels), k + 1)
        a = np.asarray(mat, dtype=np.float32)
        finite = a[np.isfinite(a)]
        lo, hi = (np.percentile(finite, [1, 99]) if finite.size else (0.0, 1.0))
        ax.imshow(np.where(np.isfinite(a), a, hi), cmap="gray", vmin=lo, vmax=hi,
                  aspect="auto", interpolation="nearest", origin="upper")
        if gt is not None:
            pairs = gt.pairs()
            if len(pairs):
                ax.plot(pairs[:, 0], pairs[:, 1], ",", color="tab:cyan", alpha=0.5)
            ok = matched & good
            bad = matched & ~good
            ax.plot(q[ok], idx[q[ok]], ".", ms=3, color="tab:green", label="correct match")
            ax.plot(q[bad], idx[q[bad]], ".", ms=3, color="tab:red", label="wrong match")
        else:
            ax.plot(q[matched], idx[q[matched]], ".", ms=3, color="tab:red", label="match")
        ax.plot(q[~matched], idx[q[~matched]], "x", ms=2, color="tab:orange",
                label="not matched")
        ax.set_xlabel("query frame")
        ax.set_ylabel("reference frame")
        ax.set_title(name, fontsize=10)
        ax.set_xlim(-0.5, a.shape[1] - 0.5)
        ax.set_ylim(a.shape[0] - 0.5, -0.5)
        if k == 0:
            ax.legend(loc="lower left", fontsize=7, markerscale=2, framealpha=0.8)
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    fig.savefig(os.fspath(path))
    return True


def _check_creatable(out: Path) -> None:
    """:class:`UsageError` when ``out`` cannot be created because its nearest existing
    ancestor is not a folder (checked before any work is done)."""
    parent = out.absolute().parent
    while not os.path.lexists(parent) and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise UsageError(f"output {out} cannot be created: {parent} is not a folder")


def _check_out(out: Path, overwrite: bool) -> None:
    """:class:`UsageError` when ``out`` exists and may not be replaced, or cannot be
    created (see :func:`_check_creatable`)."""
    if not os.path.lexists(out):
        _check_creatable(out)
        return
    if not out.is_dir() or out.is_symlink():
        raise UsageError(f"output {out} already exists and is not a folder; choose another --out")
    if not overwrite:
        raise UsageError(f"output folder {out} already exists (pass --overwrite to replace it)")
    try:
        entries = os.listdir(out)
    except OSError as e:
        raise UsageError(f"output folder {out}: {e.strerror or e}") from e
    if entries and "summary.json" not in entries:
        raise UsageError(
            f"refusing to overwrite {out}: it is not empty and is not a {PROG} output folder "
            "(no summary.json)"
        )
    if out.resolve() in (Path.cwd().resolve(), *Path.cwd().resolve().parents):
        raise UsageError(f"refusing to overwrite {out}: it holds the current directory")


def write_output(
    out: str | os.PathLike,
    result: MatchResult,
    summary: dict,
    *,
    overwrite: bool = False,
    keep_matrices: bool = False,
    plot: bool = False,
    gt: Any = None,
    tolerance: int = 0,
    extra: Callable[[Path], list[str]] | None = None,
    t_start: float | None = None,
) -> Path:
    """Writes a run atomically into the folder ``out``: ``matches.csv``, ``result.npz``,
    optionally ``matches.png`` and whatever ``extra(tmp_folder)`` writes, then
    ``summary.json`` (``summary`` is completed in place with the write time, the total
    time since ``t_start`` and the file list).

    Everything is written into a temporary folder beside ``out`` that is renamed to
    ``out`` at the end; on any error (or interruption) the temporary folder is removed and
    ``out`` is left as it was. An existing ``out`` raises :class:`UsageError` unless
    ``overwrite`` (and then only an empty folder or a previous output folder is replaced).
    """
    out = Path(out)
    _check_out(out, overwrite)
    t0 = time.perf_counter()
    parent = out.parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp = fresh_dir(parent, f".{out.name}.tmp-")
    try:
        files = ["matches.csv", "result.npz"]
        write_matches_csv(tmp / "matches.csv", result)
        saved = result
        if not keep_matrices and (result.difference is not None or result.normalised is not None):
            saved = dataclasses.replace(result, difference=None, normalised=None)
        saved.save(tmp / "result.npz")
        if plot and plot_matches(tmp / "matches.png", result, gt, tolerance,
                                 title=summary.get("title", "")):
            files.append("matches.png")
        if extra is not None:
            files.extend(extra(tmp))
        files.append("summary.json")
        timings = dict(summary.get("timings", {}))
        timings["write"] = time.perf_counter() - t0
        if t_start is not None:
            timings["total"] = time.perf_counter() - t_start
        summary["timings"] = timings
        summary["files"] = files
        _write_summary(tmp / "summary.json", summary)
        _commit(tmp, out, overwrite)
        _mark_completed(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def _commit(tmp: Path, out: Path, overwrite: bool) -> None:
    if os.path.lexists(out):
        _check_out(out, overwrite)  # it may have appeared while we were working
        replace_dir(tmp, out)
    else:
        try:
            os.rename(tmp, out)
        except OSError as e:
            if os.path.lexists(out):
                raise UsageError(f"output folder {out} appeared while running; not replaced") from e
            raise


# ---------------------------------------------------------------------------------------
# Summary
# ---------------------------------------------------------------------------------------


def _versions() -> dict[str, str]:
    import cv2

    from . import __version__

    return {
        "seqslam_rs": __version__,
        "numpy": np.__version__,
        "opencv": cv2.__version__,
        "python": platform.python_version(),
        "platform": platform.platform(),
    }


def _execution(params: Params) -> dict[str, Any]:
    from . import simd_levels

    try:
        threads: Any = resolve_threads(params.n_threads)
        simd: Any = resolve_simd(params.simd)
    except ValueError as e:
        raise UsageError(str(e)) from e
    return {"n_threads": threads, "simd": simd, "simd_available": list(simd_levels())}


def _summary(command: str, argv: list[str], preset: str, params: Params) -> dict[str, Any]:
    return {
        "format": SUMMARY_FORMAT,
        "version": SUMMARY_VERSION,
        "command": command,
        "argv": [PROG, *argv],
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "preset": preset,
        "parameters": params.to_dict(),
        "execution": _execution(params),
        "versions": _versions(),
    }


def _traverse_info(spec: str, kind: str, traverse: Any) -> dict[str, Any]:
    return {
        "source": spec,
        "path": os.path.abspath(os.path.expanduser(spec)),
        "kind": kind,
        "frames": len(traverse),
        "size": list(traverse.size),
    }


def _skipped(name: str, traverse: Any) -> list[dict[str, Any]]:
    return [{"traverse": name, "name": str(n), "reason": r} for n, r in traverse.skipped]


def _names(traverse: Any) -> list[Any]:
    return [int(n) if isinstance(n, (int, np.integer)) else str(n) for n in traverse.names]


# ---------------------------------------------------------------------------------------
# match
# ---------------------------------------------------------------------------------------


def _resolve_params(args: argparse.Namespace) -> tuple[Params, str]:
    from .config import resolve_params

    try:
        return resolve_params(args.preset, args.config, args.sets)
    except (ValueError, TypeError) as e:
        raise UsageError(str(e)) from e


def _cmd_match(args: argparse.Namespace, argv: list[str]) -> int:
    from .camera import Preprocess
    from .config import dumps_params

    t_start = time.perf_counter()
    params, preset = _resolve_params(args)
    if args.dump_config:
        sys.stdout.write(dumps_params(params, preset))
        return 0
    missing = [n for n, v in (("REF", args.reference), ("QUERY", args.query),
                              ("--out", args.out)) if not v]
    if missing:
        raise UsageError(
            f"match: the following arguments are required: {', '.join(missing)} "
            f"(see: {PROG} match --help)"
        )
    _check_gt_args(args)
    out = Path(os.path.expanduser(args.out))
    _check_out(out, args.overwrite)
    _check_execution(args)
    try:
        pre = Preprocess(size=args.size, crop=args.crop, interpolation=args.interpolation)
    except ValueError as e:
        raise UsageError(str(e)) from e
    kind_r = _source_kind("reference", args.reference)
    kind_q = _source_kind("query", args.query)
    summary = _summary("match", argv, preset, params)
    quiet = args.quiet

    t = time.perf_counter()
    ref = _load("reference", args.reference, kind_r, pre, args.every, args.skip_bad, quiet)
    t_ref = time.perf_counter() - t
    t = time.perf_counter()
    qry = _load("query", args.query, kind_q, pre, args.every, args.skip_bad, quiet)
    t_qry = time.perf_counter() - t

    if args.calibrate_speed:
        params = _calibrate_speed(params, args.sets, ref, qry)
        summary["params"] = params.to_dict()

    gt_pair, gt_info = (None, None)
    if _has_gt(args):
        gt_pair, gt_info = _load_ground_truth(args, ref, qry)

    t = time.perf_counter()
    keep = bool(args.keep_matrices or args.plot or args.html)
    result = _match_frames(args, ref.frames, qry.frames, params, keep)
    t_match = time.perf_counter() - t
    result.extra = {
        "reference_source": args.reference,
        "query_source": args.query,
        "reference_names": _names(ref),
        "query_names": _names(qry),
    }

    summary.update({
        "inputs": {
            "reference": _traverse_info(args.reference, kind_r, ref),
            "query": _traverse_info(args.query, kind_q, qry),
        },
        "preprocess": {"size": list(pre.size), "crop": list(pre.crop) if pre.crop else None,
                       "interpolation": pre.interpolation, "every": args.every,
                       "skip_bad": bool(args.skip_bad)},
        "frames": {"reference": len(ref), "query": len(qry)},
        "execution": {"max_memory": args.max_memory, "scheduler": args.scheduler,
                      "workers": args.workers},
        "skipped": _skipped("reference", ref) + _skipped("query", qry),
        "timings": {"load_reference": t_ref, "load_query": t_qry, "match": t_match},
        "results": _results(result),
        "ground_truth": gt_info,
        "metrics": summary_metrics(result, *gt_pair) if gt_pair else None,
    })
    gt, tol = gt_pair if gt_pair else (None, 0)
    page = _html_page(result, ref, qry, gt, tol, f"{args.reference} vs {args.query}") \
        if args.html else None
    write_output(out, result, summary, overwrite=args.overwrite,
                 keep_matrices=args.keep_matrices, plot=args.plot, gt=gt, tolerance=tol,
                 extra=page, t_start=t_start)
    if not quiet:
        _report_match(out, ref, qry, summary, t_match)
    return 0


def _html_page(result: MatchResult, ref: Any, qry: Any, gt: Any, tolerance: float,
               title: str) -> Callable[[Path], list[str]]:
    """An ``extra`` writer of :func:`write_output`: the match browser ``index.html``."""
    from .viewer import write_html

    def write(folder: Path) -> list[str]:
        write_html(folder / "index.html", result, ref, qry, gt, tolerance, title)
        return ["index.html", "index_files/"]

    return write


def _check_execution(args: argparse.Namespace) -> None:
    """Checks --max-memory (replaced by bytes), --scheduler, --workers before any loading."""
    from .memory import parse_size

    try:
        if args.max_memory is not None:
            args.max_memory = parse_size(args.max_memory, "--max-memory")
    except (TypeError, ValueError) as e:
        raise UsageError(str(e)) from e
    if args.scheduler is not None and args.workers is not None:
        raise UsageError("--scheduler and --workers: give one (a cluster, or a local one of N workers)")
    if (args.scheduler is not None or args.workers is not None) and (
            args.keep_matrices or args.plot or args.html):
        raise UsageError("--keep-matrices, --plot and --html need the matrices, which a cluster "
                         "run does not gather: run without --scheduler / --workers")


def _match_frames(args: argparse.Namespace, ref: np.ndarray, qry: np.ndarray, params: Params,
                  keep: bool) -> Any:
    """``match`` in this process, or on a Dask cluster with --scheduler / --workers."""
    if args.scheduler is None and args.workers is None:
        from .matching import match

        return match(ref, qry, params=params, keep_matrices=keep, max_memory=args.max_memory,
                     progress=not args.quiet)
    from . import distributed

    return distributed.match(ref, qry, params=params, client=args.scheduler, workers=args.workers,
                             max_memory=args.max_memory, progress=not args.quiet,
                             timeout=args.connect_timeout)


def _calibrate_speed(params: Params, sets: list[str], ref: Any, qry: Any) -> Params:
    """``params`` with ``v_av`` from the traverses' frame rates (timestamps of videos)."""
    from .camera import frame_rate, velocity_ratio

    if any(item.split("=", 1)[0].strip() == "v_av" for item in sets):
        raise UsageError("--calibrate-speed sets v_av: do not also --set v_av")
    rates = []
    for what, t in (("reference", ref), ("query", qry)):
        rate = frame_rate(t.timestamps)
        if rate is None:
            raise UsageError(f"--calibrate-speed: the {what} has no frame timestamps (use videos)")
        rates.append(rate)
    return params.replace(v_av=velocity_ratio(fps_reference=rates[0], fps_query=rates[1]))


def _results(result: MatchResult) -> dict[str, int]:
    return {
        "queries": len(result),
        "with_sequence": int((result.reference_index >= 0).sum()),
        "matched": int(result.matched.sum()),
    }


def _pct(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.3f}"


def _report_match(out: Path, ref: Any, qry: Any, summary: dict, t_match: float) -> None:
    r = summary["results"]
    print(f"reference: {len(ref)} frames ({summary['inputs']['reference']['source']})"
          + (f", skipped {len(ref.skipped)} unreadable" if ref.skipped else ""))
    print(f"query:     {len(qry)} frames ({summary['inputs']['query']['source']})"
          + (f", skipped {len(qry.skipped)} unreadable" if qry.skipped else ""))
    print(f"matched {r['matched']} of {r['queries']} queries ({r['with_sequence']} with a full "
          f"sequence) in {t_match:.2f} s")
    m = summary.get("metrics")
    if m:
        print(f"ground truth (+-{m['tolerance']:g} frames, {m['queries_with_truth']} queries): "
              f"precision {_pct(m['precision'])}, recall {_pct(m['recall'])}, "
              f"correct with a sequence {_pct(m['fraction_correct_with_sequence'])}")
        if m.get("mean_error_m") is not None:
            print(f"errors of the matches: mean {m['mean_error_m']:.1f} m, median "
                  f"{m['median_error_m']:.1f} m, max {m['max_error_m']:.1f} m")
    print(f"wrote {out}")


# ---------------------------------------------------------------------------------------
# demo
# ---------------------------------------------------------------------------------------


def _is_demo_output(out: Path) -> bool:
    try:
        return json.loads((out / "summary.json").read_text()).get("command") == "demo"
    except (OSError, ValueError, AttributeError):
        return False


def _cmd_demo(args: argparse.Namespace, argv: list[str]) -> int:
    from .camera import Preprocess
    from .demo import STEP, make_demo
    from .groundtruth import GroundTruth
    from .io import load_traverse
    from .matching import match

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
        "title": f"seqslam-rs demo (seed {args.seed}): recall {_pct(metrics['recall'])} "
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
    write_output(out, result, summary, overwrite=args.overwrite, keep_matrices=small,
                 plot=True, gt=gt, tolerance=DEFAULT_TOLERANCE, extra=extra, t_start=t_start)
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
              f"(precision {_pct(metrics['precision'])}, {metrics['correct_matches']} of "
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


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
