"""``seqslam-rs learn`` and ``seqslam-rs localise``: maps and online localisation."""

from __future__ import annotations

import argparse
import math
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..camera import Preprocess
from ..errors import UsageError
from ..files import clean_stale, fresh_dir
from ..formatting import write_json
from ..online import FULL_EVERY, TRACK_MARGIN, Localizer, Map, check_online, stream_result
from .common import (
    PROG,
    _check_gt_args,
    _common,
    _features_argument,
    _frame_options,
    _gt_arguments,
    _has_gt,
    _int_at_least,
    _mark_completed,
    _size,
    _warn,
)
from .inputs import _load_ground_truth, _resolve_params, _source_kind
from .output import (
    MatchesCsv,
    _check_creatable,
    _check_out,
    _commit,
    _summary,
    metrics_lines,
    summary_metrics,
)

_LEARN_EPILOG = f"""\
SOURCE is a folder of images, a quoted glob pattern or a video. Every frame is converted to
grey, cropped, resized and patch-normalised into one template of the map. The map file
holds the templates, the parameters, the frame timestamps (videos), a format version and a
checksum; it is written atomically.

examples:
  {PROG} learn night.mp4 --out night.map
  {PROG} learn night_frames/ --size 64x32 --every 2 --out night.map
  {PROG} learn night.mp4 --set ds=20 --set threshold=-1.4 --out night.map
"""


_LOCALISE_EPILOG = f"""\
Streams SOURCE frame by frame against the map (frames are resized to the map's size):
one SAD row against the map, its neighbourhood normalisation and the search over the ds
most recent frames per frame. DIR receives matches.csv (query, name, reference, velocity,
score, ratio, matched, as match writes it; row by row as the matches happen; reference -1
until a full sequence exists) and summary.json (the schema of every command: parameters,
versions, timings, frames per second).

examples:
  {PROG} localise --map night.map day.mp4 --out day
  {PROG} localise --map night.map day_frames/ --every 2 --set threshold=-1.0 --out day
  {PROG} localise --map night.map day.mp4 --calibrate-speed --gt aligned --out day
  {PROG} localise --map big.map day.mp4 --tracking --out day

With --tracking, a frame after a confident match is searched only near where the stream
can be now (summary.json counts the full and the tracked searches); see docs/algorithm.md.

With --gt, summary.json and the last line also give precision and recall (the ground
truth's indices are the map's templates and the stream's frames, before --every). When
the map and the stream have timestamps whose frame rates differ from v_av, a warning
suggests --calibrate-speed.
"""


def add_parser(sub: Any) -> None:
    """Adds the ``learn`` and ``localise`` commands to the subcommands ``sub`` of the
    top-level parser."""
    for name in ("learn", "localise"):
        _add(sub, name)


def _add(sub: Any, name: str) -> None:
    fmt = argparse.RawDescriptionHelpFormatter
    if name == "learn":
        p = sub.add_parser("learn", formatter_class=fmt, epilog=_LEARN_EPILOG,
                           help="build a map for online localisation",
                           description="Learn a map for online localisation from a traverse.")
        p.set_defaults(handler=lambda args, argv: _learn(args))
        p.add_argument("source", metavar="SOURCE", help="folder, glob pattern, video or ROS bag (--topic)")
        p.add_argument("--out", "-o", required=True, metavar="FILE", help="map file to write")
        p.add_argument("--preset", choices=("paper",), default=None,
                       help="parameter set (online matching uses the paper's causal search)")
        p.add_argument("--config", metavar="FILE", help="TOML parameter file")
        p.add_argument("--size", type=_size, default=None, metavar="WxH",
                       help="frame size of the templates, pixels (default 64x32; with --features "
                            "hog the hog_size parameter)")
    else:
        p = sub.add_parser("localise", formatter_class=fmt, epilog=_LOCALISE_EPILOG,
                           help="localise frames against a map, online",
                           description="Localise a traverse against a map, online, frame by frame.")
        p.set_defaults(handler=_localise)
        p.add_argument("source", metavar="SOURCE", help="folder, glob pattern, video or ROS bag (--topic)")
        p.add_argument("--map", required=True, metavar="FILE", help="map written by learn")
        p.add_argument("--out", "-o", required=True, metavar="DIR", help="output folder")
        p.add_argument("--calibrate-speed", action="store_true",
                       help="set v_av from the frame rates: the map's stored timestamps and the "
                       "stream's (videos), map fps / stream fps (paper IV.F)")
        p.add_argument("--tracking", action="store_true",
                       help="after a confident match, search only the templates the velocities "
                       "allow since then (plus --track-margin); full searches every "
                       "--full-every frames and whenever the tracked match is rejected")
        p.add_argument("--track-margin", type=_int_at_least(0), default=None, metavar="N",
                       help="templates added on each side of the tracked window (default "
                       f"{TRACK_MARGIN})")
        p.add_argument("--full-every", type=_int_at_least(1), default=None, metavar="K",
                       help=f"at most K tracked frames between full searches (default {FULL_EVERY})")
        _gt_arguments(p)
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="override one parameter (repeatable)")
    if name == "learn":
        _features_argument(p)  # after --set: the two share its list
    _frame_options(p, skip_bad=False)
    p.add_argument("--overwrite", action="store_true", help="replace an existing output")
    _common(p)


def _frames(spec: str, pre: Preprocess, every: int, topic: str | None):
    """The frames of SOURCE, streamed: ``(name, time, frame)`` (a bag's with ``topic``)."""
    from ..io import iter_frames

    if _source_kind("SOURCE", spec) != "bag" and topic is not None:
        raise UsageError(f"--topic: SOURCE {spec} is not a ROS bag")
    return iter_frames(os.path.expanduser(spec), pre, every, topic=topic)


def _progress(quiet: bool, total: int | None, desc: str):
    from tqdm.auto import tqdm  # type: ignore[import-untyped]

    return tqdm(total=total, desc=desc, unit="frame", disable=quiet, dynamic_ncols=True)


def _is_map(path: Path) -> bool:
    """Whether ``path`` is a regular file that starts like a map (any version)."""
    from ..mapfile import MAGIC

    try:
        with open(path, "rb") as fh:
            return path.is_file() and fh.read(len(MAGIC)) == MAGIC
    except OSError:
        return False


def _learn(args: argparse.Namespace) -> int:
    out = Path(args.out)
    if out.exists() and not args.overwrite:
        raise UsageError(f"map file {out} already exists (pass --overwrite to replace it)")
    if out.exists() and not _is_map(out):
        raise UsageError(f"--out: {out} exists and is not a map file; it is not replaced")
    _check_creatable(out)
    args.preset = args.preset or "paper"
    params, _ = _resolve_params(args)
    try:
        check_online(params)  # a map for other parameters could never be localised against
    except ValueError as e:
        raise UsageError(str(e)) from e
    pre = Preprocess(size=args.size or params.load_size, crop=args.crop,
                     interpolation=args.interpolation)
    t0 = time.perf_counter()
    frames, stamps = [], []
    with _progress(args.quiet, None, "learn") as bar:
        for _, t, f in _frames(args.source, pre, args.every, args.topic):
            frames.append(f)
            stamps.append(np.nan if t is None else t)
            bar.update()
    if not frames:
        raise ValueError(f"SOURCE: {args.source} gave no frame")
    timestamps = None if np.isnan(stamps).all() else np.asarray(stamps)
    m = Map.from_frames(np.stack(frames), params, timestamps=timestamps)
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        m.save(out, overwrite=args.overwrite)
    except FileExistsError:  # another run wrote it meanwhile: not replaced
        raise UsageError(f"map file {out} appeared while learning; not replaced "
                         "(pass --overwrite to replace it)") from None
    _mark_completed(out)
    if not args.quiet:
        print(f"learned {len(m)} templates of {m.frame_shape[1]}x{m.frame_shape[0]} from "
              f"{args.source} in {time.perf_counter() - t0:.2f} s -> {out} "
              f"({out.stat().st_size / 2**20:.1f} MiB)")
    return 0


def _speed(args: argparse.Namespace, params: Any, m: Map, stream: Any) -> tuple[Any, Any]:
    """``params`` with ``v_av`` from the frame rates for --calibrate-speed, else as they
    are with a warning when the rates disagree with ``v_av``; and the stream, unchanged
    (its first two frames are read ahead for the stream's rate)."""
    import itertools

    from ..camera import frame_rate, velocity_ratio

    head = list(itertools.islice(stream, 2))
    stream = itertools.chain(head, stream)
    fps_map = frame_rate(m.timestamps)
    fps_stream = frame_rate([t for _, t, _ in head]) if all(t is not None for _, t, _ in head) else None
    if args.calibrate_speed:
        if any(item.split("=", 1)[0].strip() == "v_av" for item in args.sets):
            raise UsageError("--calibrate-speed sets v_av: do not also --set v_av")
        if fps_map is None or fps_stream is None:
            raise UsageError("--calibrate-speed: needs timestamps of the map (learned from a "
                             "video) and of the stream (a video)")
        return params.replace(v_av=velocity_ratio(fps_reference=fps_map, fps_query=fps_stream)), stream
    if fps_map is not None and fps_stream is not None:
        want = fps_map / fps_stream
        if abs(want / params.v_av - 1) > 0.1:
            _warn(f"the map was learned at {fps_map:.3g} frames/s and the stream runs at "
                  f"{fps_stream:.3g}: v_av = {params.v_av:g} but the frame rates give "
                  f"{want:.3g}; pass --calibrate-speed (or --set v_av={want:.3g})")
    return params, stream


class _Stream:
    """What ground truth needs of the streamed traverse: its length and frame names."""

    def __init__(self, names: list[Any]) -> None:
        self.names, self.skipped, self.source_frames = names, [], None

    def __len__(self) -> int:
        return len(self.names)


def _localise(args: argparse.Namespace, argv: list[str]) -> int:
    out = Path(args.out)
    _check_out(out, args.overwrite)
    _check_gt_args(args)
    try:
        m = Map.load(args.map)
    except FileNotFoundError as e:
        raise UsageError(f"--map: no such file: {args.map}") from e
    except ValueError as e:
        raise UsageError(f"--map: {e}") from e
    from ..config import parse_set

    try:
        params = m.params.replace(**dict(parse_set(item) for item in args.sets))
        Localizer(params=params, map=m)  # checks the parameters against the map
    except (ValueError, TypeError) as e:
        raise UsageError(str(e)) from e
    h, w = m.frame_shape
    pre = Preprocess(size=(w, h), crop=args.crop, interpolation=args.interpolation)
    stream = iter(_frames(args.source, pre, args.every, args.topic))
    params, stream = _speed(args, params, m, stream)
    if not args.tracking and (args.track_margin, args.full_every) != (None, None):
        raise UsageError("--track-margin and --full-every need --tracking")
    margin = TRACK_MARGIN if args.track_margin is None else args.track_margin
    every = FULL_EVERY if args.full_every is None else args.full_every
    loc = Localizer(params=params, map=m, tracking=args.tracking, track_margin=margin,
                    full_every=every)
    searches = {"full": 0, "tracked": 0}
    out.parent.mkdir(parents=True, exist_ok=True)
    clean_stale(out)
    tmp = fresh_dir(out.parent, f".{out.name}.tmp-")
    t0 = time.perf_counter()
    n = matched = 0
    names: list[Any] = []
    steps: list[Any] = []
    try:
        shifted = params.max_shift > 0
        with MatchesCsv(tmp / "matches.csv", shift=shifted) as table, \
                _progress(args.quiet, None, "localise") as bar:
            for name, _, frame in stream:
                r = loc.step(frame)
                if loc.last_search is not None:
                    searches[loc.last_search] += 1
                names.append(name)
                steps.append(r)
                if r is None:
                    table.row(n, name, -1, math.nan, math.nan, math.nan, False)
                else:
                    table.row(n, name, r.reference_index, r.velocity, r.score, r.ratio, r.matched,
                              shift=r.shift or 0)
                    matched += int(r.matched)
                    bar.set_postfix_str(
                        f"ref {r.reference_index} {'match' if r.matched else '-'}", refresh=False)
                table.flush()
                n += 1
                bar.update()
        if n == 0:
            raise ValueError(f"SOURCE: {args.source} gave no frame")
        elapsed = time.perf_counter() - t0
        summary = _summary("localise", argv, None, params)
        summary.update({
            "map": {"path": str(args.map), "abspath": os.path.abspath(args.map),
                    "templates": len(m), "frame_shape": list(m.frame_shape)},
            "inputs": {"query": {"source": args.source,
                                 "path": os.path.abspath(os.path.expanduser(args.source))}},
            "preprocess": {"size": [w, h], "crop": list(args.crop) if args.crop else None,
                           "interpolation": args.interpolation, "every": args.every,
                           "skip_bad": False},
            "frames": n,
            "matched": matched,
            "tracking": ({"margin": margin, "full_every": every,
                          "searches": searches} if args.tracking else None),
            "ground_truth": None,
            "metrics": None,
            "timings": {"total": elapsed, "frames_per_second": n / elapsed if elapsed else None},
            "files": ["matches.csv", "summary.json"],
        })
        if _has_gt(args):
            summary["ground_truth"], summary["metrics"] = _metrics(args, m, params, names, steps)
        write_json(tmp / "summary.json", summary)
        _commit(tmp, out, args.overwrite)
        _mark_completed(out)
    except BaseException:
        import shutil

        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if not args.quiet:
        print(f"localised {n} frames against {len(m)} templates: {matched} matched, "
              f"{n / elapsed:.0f} frames/s including decoding -> {out}")
        mt = summary["metrics"]
        if mt:
            print("\n".join(metrics_lines(mt, "frames")))
    return 0


def _metrics(args: argparse.Namespace, m: Map, params: Any, names: list[Any],
             steps: list[Any]) -> tuple[dict, dict]:
    """The ground truth's description and the single-match metrics of the stream."""
    gt_args = argparse.Namespace(**vars(args))
    gt_args.reference, gt_args.query = None, args.source
    if _source_kind("SOURCE", args.source) != "images":
        names = [int(n) for n in names]  # streamed video / bag frames: their frame numbers
    (gt, tol), info = _load_ground_truth(gt_args, _Stream(list(range(len(m)))), _Stream(names))
    return info, summary_metrics(stream_result(steps, params, len(m)), gt, tol)
