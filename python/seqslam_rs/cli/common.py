"""What every command shares: the parser class, argument types and groups, one-line
messages and the mapping of outcomes to exit codes."""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import signal
import sys
import threading
import traceback
import warnings
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from ..errors import PerformanceWarning, UsageError
from ..evaluate import DEFAULT_TOLERANCE
from ..groundtruth.truth import ALIGNED_LENGTH_SLACK
from ..params import _CHOICES, DEFAULT_CANDIDATES, MAX_INT, PRESETS, parse_frame_size
from ..positions import FORMATS, load_pair

PROG = "seqslam-rs"




GT_FORMATS = ("auto", "aligned", "csv", "correspondences", "matrix")


class _ArgError(Exception):
    """An argparse error, raised instead of argparse's print-and-exit."""

    def __init__(self, message: str, prog: str) -> None:
        super().__init__(message)
        self.prog = prog


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # type: ignore[override]
        raise _ArgError(message, self.prog)


def _size(text: str) -> tuple[int, int]:
    """argparse type of ``--size``: :func:`seqslam_rs.params.parse_frame_size`."""
    try:
        return parse_frame_size(text)
    except UsageError as e:
        raise argparse.ArgumentTypeError(str(e).removeprefix("size: ")) from None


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


def _fraction(text: str) -> float:
    """argparse type: a number in (0, 1], e.g. a precision."""
    try:
        x = float(text)
    except ValueError:
        x = math.nan
    if not (math.isfinite(x) and 0 < x <= 1):
        raise argparse.ArgumentTypeError(f"expected a number in (0, 1], got {text!r}")
    return x


def _positive(unit: str) -> Callable[[str], float]:
    """argparse type: a finite number of ``unit`` (e.g. metres) > 0."""
    def parse(text: str) -> float:
        try:
            x = float(text)
        except ValueError:
            x = math.nan
        if not (math.isfinite(x) and x > 0):
            raise argparse.ArgumentTypeError(f"expected a number of {unit} > 0, got {text!r}")
        return x

    parse.__name__ = f"number of {unit}"
    return parse


def _gt_arguments(p: argparse.ArgumentParser, bag_positions: bool = False) -> None:
    """The ground-truth options, the same for every command that takes them; with
    ``bag_positions`` also ``--positions-topic`` (match: two bags of positions)."""
    gt = p.add_argument_group("ground truth")
    gt.add_argument("--gt", metavar="FILE",
                    help='ground-truth file, or "aligned" for index-aligned traverses (query '
                    "source frame i is reference source frame i; a warning when the lengths "
                    f"differ by more than {100 * ALIGNED_LENGTH_SLACK:g}%%)")
    gt.add_argument("--gt-format", choices=GT_FORMATS, default="auto",
                    help="auto (default): aligned for the word aligned, matrix for "
                    ".npy/.npz, else csv")
    gt.add_argument("--gt-one-based", action="store_true",
                    help="the file's indices are 1-based (MATLAB, OpenSeqSLAM2)")
    gt.add_argument("--gt-positions", nargs=2, metavar=("REF_FILE", "QUERY_FILE"),
                    help="ground truth from the positions of every source frame of each "
                    "traverse (KITTI poses, GPS CSV or x,y CSV)")
    gt.add_argument("--positions-format", choices=FORMATS, default="auto",
                    help="format of the --gt-positions files (default: detected; KITTI poses "
                    "with a timestamp column are accepted)")
    gt.add_argument("--positions-offset", nargs=2, type=int, metavar=("REF_N", "QUERY_N"),
                    help="row k of each --gt-positions file is source frame k + N (e.g. 2 for a "
                    "KITTI video that starts two frames before its poses; default 0 0: one row per "
                    "source frame). Queries outside the rows have no truth; references outside take "
                    "the nearest row's position")
    if bag_positions:
        gt.add_argument("--positions-topic", metavar="TOPIC",
                        help="ground truth from the positions of a pose or GNSS topic of both ROS "
                        "bag inputs (nav_msgs/Odometry, geometry_msgs/PoseStamped or "
                        "sensor_msgs/NavSatFix; each frame paired with the message nearest in "
                        "time, within 0.5 s)")
    gt.add_argument("--radius", type=_positive("metres"), metavar="M",
                    help="with --gt-positions: references within M metres are correct "
                    "(default 25)")
    gt.add_argument("--tolerance", type=_int_at_least(0), metavar="N",
                    help="frames either side of a correct reference still counted correct "
                    f"(default {DEFAULT_TOLERANCE}, 0 with --gt-positions)")


def _params_arguments(p: argparse.ArgumentParser, presets: Sequence[str] | None = None) -> Any:
    """The parameter options, the same for every command that takes them: ``--preset``,
    ``--config FILE`` (TOML), ``--set KEY=VALUE``; returns the group."""
    g = p.add_argument_group("parameters")
    g.add_argument("--preset", choices=sorted(presets or PRESETS),
                   help="starting parameter set (default: the config file's preset, else paper)")
    g.add_argument("--config", metavar="FILE",
                   help="TOML parameter file: Params fields and an optional preset key")
    g.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="override one parameter, e.g. --set ds=20 (repeatable, applied last)")
    _features_argument(g)
    g.add_argument("--candidates", dest="sets", nargs="?", type=int, const=DEFAULT_CANDIDATES,
                   action=_SetParam, metavar="K",
                   help="approximate candidate search: score exactly only the anchors near the K "
                        f"best of a coarse search per query (default K: {DEFAULT_CANDIDATES}; the "
                        "same as --set candidates=K; docs/algorithm.md, section 10)")
    return g


class _SetParam(argparse.Action):
    """``--FIELD VALUE`` (e.g. ``--candidates 20``, ``--features hog``): appends
    ``FIELD=VALUE`` to the ``--set`` items, in order."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: Any, option_string: str | None = None) -> None:
        field = self.option_strings[0].lstrip("-").replace("-", "_")
        namespace.sets = [*(namespace.sets or []), f"{field}={values}"]


def _features_argument(g: Any) -> None:
    """``--features patch|hog``, ``--max-shift PX`` and ``--shift-rule cell|traverse``: the
    front end and its lateral shifts (the same as ``--set features=...``, ``--set
    max_shift=...``, ``--set shift_rule=...``)."""
    g.add_argument("--features", dest="sets", choices=_CHOICES["features"], action=_SetParam,
                   help="front end that makes templates: patch (the paper's patch normalisation) "
                        "or hog (gradient histograms; settings --set hog_cell=8, hog_bins=9, "
                        "hog_block=2, hog_size=64x32; docs/algorithm.md, section 1b)")
    g.add_argument("--max-shift", dest="sets", metavar="PX", action=_SetParam,
                   help="compare templates under lateral shifts of up to PX pixels of the frame "
                        "the front end works on (whole patches or HOG block columns; default 0; "
                        "the same as --set max_shift=PX; docs/algorithm.md, section 2c)")
    g.add_argument("--shift-rule", dest="sets", choices=_CHOICES["shift_rule"], action=_SetParam,
                   help="how those shifts are chosen: cell (per pair of frames) or traverse (one "
                        "shift for the whole query traverse, robust's; match only; the same as "
                        "--set shift_rule=...)")


def _frame_options(g: Any, skip_bad: bool = True) -> None:
    """The options of how frames are read, the same for every command that reads them:
    ``--crop``, ``--interpolation``, ``--every``, (``--skip-bad``) and ``--topic``."""
    g.add_argument("--crop", type=_crop, metavar="x0,y0,x1,y1",
                   help="crop in pixels of the original image, before the resize")
    g.add_argument("--interpolation", choices=("area", "lanczos", "linear"), default="area",
                   help="resize filter (default area)")
    g.add_argument("--every", type=_int_at_least(1), default=1, metavar="K",
                   help="keep every K-th image / video / bag frame (default 1)")
    if skip_bad:
        g.add_argument("--skip-bad", action="store_true",
                       help="skip unreadable images (recorded in summary.json) instead of failing")
    _topic_argument(g)


def _topic_argument(g: Any) -> None:
    """``--topic NAME``: the image topic of ROS bag inputs."""
    g.add_argument("--topic", metavar="NAME",
                   help="image topic of the ROS bag inputs (.bag, .db3, .mcap or a ROS 2 bag "
                        "folder; sensor_msgs/Image or CompressedImage): required for a bag, whose "
                        "image topics the error lists")


def _has_gt(args: argparse.Namespace) -> bool:
    """The command was given ground truth (--gt, --gt-positions or --positions-topic)."""
    return (args.gt is not None or args.gt_positions is not None
            or getattr(args, "positions_topic", None) is not None)


def _position_files(args: argparse.Namespace) -> tuple[Any, Any]:
    """The rows of the --gt-positions files (reference, query), read once per run: the
    first call (from ``_check_gt_args``, before any frame is decoded) parses and checks
    them, later calls reuse the arrays."""
    cached = getattr(args, "_positions_xy", None)
    if cached is None:
        try:
            cached = load_pair(*args.gt_positions, args.positions_format)
        except (ValueError, OSError) as e:
            raise UsageError(f"--gt-positions: {e}") from e
        args._positions_xy = cached
    return cached


def _check_gt_args(args: argparse.Namespace) -> None:
    """Completes and checks the ground-truth options before any work (UsageError)."""
    if getattr(args, "positions_topic", None) is not None:
        if args.gt is not None or args.gt_positions is not None:
            raise UsageError("--positions-topic replaces --gt and --gt-positions: give one of them")
        if args.positions_format != "auto" or args.positions_offset:
            raise UsageError("--positions-format and --positions-offset are for --gt-positions files")
        return
    if args.gt_positions is not None:
        if args.gt is not None or args.gt_format != "auto":
            raise UsageError("--gt-positions replaces --gt and --gt-format: give one of them")
        for name in args.gt_positions:
            if not os.path.isfile(os.path.expanduser(name)):
                what = "is not a regular file" if os.path.exists(os.path.expanduser(name)) else "not found"
                raise UsageError(f"--gt-positions: position file {name} {what}")
        args.gt_positions = [os.path.expanduser(n) for n in args.gt_positions]
        _position_files(args)  # malformed files fail now, before any frame is decoded
        return
    if args.radius is not None or args.positions_format != "auto" or args.positions_offset:
        raise UsageError("--radius, --positions-format and --positions-offset need --gt-positions "
                         "REF_FILE QUERY_FILE")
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


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--quiet", "-q", action="store_true",
                   help="no progress bars and no report (errors are still printed)")
    p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                   help="print the traceback of an error")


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


#: Outputs the running command has completed: an interruption after them says so.
_completed: list[Path] = []


def _mark_completed(out: Path) -> None:
    """Records that ``out`` is complete (called right after it is committed)."""
    _completed.append(out)


def run_command(command: Callable[[], int], debug: bool) -> int:
    """Runs ``command`` and maps its outcome to an exit code with a one-line message:
    :class:`UsageError` -> 2, interruption (Ctrl-C, SIGTERM) -> 130, any other error -> 1
    (the traceback too with ``debug``). A :class:`PerformanceWarning` on the way is one
    warning line."""
    try:
        with _terminate_as_interrupt(), warnings.catch_warnings():
            warnings.simplefilter("always", PerformanceWarning)
            default = warnings.showwarning

            def show(message, category, *rest, **kw):  # type: ignore[no-untyped-def]
                if issubclass(category, PerformanceWarning):
                    _warn(str(message))
                else:
                    default(message, category, *rest, **kw)

            warnings.showwarning = show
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
