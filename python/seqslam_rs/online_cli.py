"""``seqslam-rs learn`` and ``seqslam-rs localise``: maps on disk and online localisation.

``learn`` turns a traverse (folder, glob or video) into a map file; ``localise`` streams
another traverse through a :class:`~seqslam_rs.online.Localizer` against it, frame by
frame, writing each match to ``matches.csv`` as it happens (the output folder is built
beside ``DIR`` and renamed at the end, like ``seqslam-rs match``).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .camera import Preprocess
from .cli import (
    PROG,
    UsageError,
    _ArgError,
    _check_creatable,
    _check_out,
    _commit,
    _common,
    _crop,
    _error,
    _int_at_least,
    _mark_completed,
    _Parser,
    _resolve_params,
    _size,
    _source_kind,
    _versions,
    run_command,
)
from .online import Localizer, Map, check_online
from .result import fresh_dir

__all__ = ["main"]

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
most recent frames per frame. DIR receives matches.csv (frame, name, reference, velocity,
score, ratio, matched; written as the matches happen; reference -1 until a full sequence
exists) and summary.json (parameters, timings, frames per second).

examples:
  {PROG} localise --map night.map day.mp4 --out day
  {PROG} localise --map night.map day_frames/ --every 2 --set threshold=-1.0 --out day
"""


def _parser(name: str) -> _Parser:
    fmt = argparse.RawDescriptionHelpFormatter
    if name == "learn":
        p = _Parser(prog=f"{PROG} learn", formatter_class=fmt, epilog=_LEARN_EPILOG,
                    description="Learn a map for online localisation from a traverse.")
        p.add_argument("source", metavar="SOURCE", help="folder, glob pattern or video")
        p.add_argument("--out", "-o", required=True, metavar="FILE", help="map file to write")
        p.add_argument("--preset", choices=("paper",), default=None,
                       help="parameter set (online matching uses the paper's causal search)")
        p.add_argument("--config", metavar="FILE", help="TOML parameter file")
        p.add_argument("--size", type=_size, default=(64, 32), metavar="WxH",
                       help="template size, pixels (default 64x32)")
    else:
        p = _Parser(prog=f"{PROG} localise", formatter_class=fmt, epilog=_LOCALISE_EPILOG,
                    description="Localise a traverse against a map, online, frame by frame.")
        p.add_argument("source", metavar="SOURCE", help="folder, glob pattern or video")
        p.add_argument("--map", required=True, metavar="FILE", help="map written by learn")
        p.add_argument("--out", "-o", required=True, metavar="DIR", help="output folder")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="override one parameter (repeatable)")
    p.add_argument("--crop", type=_crop, metavar="x0,y0,x1,y1",
                   help="crop in pixels of the original image, before the resize")
    p.add_argument("--interpolation", choices=("area", "lanczos", "linear"), default="area")
    p.add_argument("--every", type=_int_at_least(1), default=1, metavar="K",
                   help="use every K-th image / video frame (default 1)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output")
    _common(p)
    return p


def _frames(spec: str, pre: Preprocess, every: int):
    from .io import iter_frames

    _source_kind("SOURCE", spec)
    return iter_frames(os.path.expanduser(spec), pre, every)


def _progress(quiet: bool, total: int | None, desc: str):
    from tqdm.auto import tqdm  # type: ignore[import-untyped]

    return tqdm(total=total, desc=desc, unit="frame", disable=quiet, dynamic_ncols=True)


def _is_map(path: Path) -> bool:
    """Whether ``path`` is a regular file that starts like a map (any version)."""
    from .mapfile import MAGIC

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
    pre = Preprocess(size=args.size, crop=args.crop, interpolation=args.interpolation)
    t0 = time.perf_counter()
    frames, stamps = [], []
    with _progress(args.quiet, None, "learn") as bar:
        for _, t, f in _frames(args.source, pre, args.every):
            frames.append(f)
            stamps.append(np.nan if t is None else t)
            bar.update()
    if not frames:
        raise ValueError(f"SOURCE: {args.source} gave no frame")
    timestamps = None if np.isnan(stamps).all() else np.asarray(stamps)
    m = Map.from_frames(np.stack(frames), params, timestamps=timestamps)
    out.parent.mkdir(parents=True, exist_ok=True)
    m.save(out)
    _mark_completed(out)
    if not args.quiet:
        print(f"learned {len(m)} templates of {m.frame_shape[1]}x{m.frame_shape[0]} from "
              f"{args.source} in {time.perf_counter() - t0:.2f} s -> {out} "
              f"({out.stat().st_size / 2**20:.1f} MiB)")
    return 0


def _localise(args: argparse.Namespace, argv: list[str]) -> int:
    out = Path(args.out)
    _check_out(out, args.overwrite)
    try:
        m = Map.load(args.map)
    except FileNotFoundError as e:
        raise UsageError(f"--map: no such file: {args.map}") from e
    except ValueError as e:
        raise UsageError(f"--map: {e}") from e
    from .config import ConfigError, parse_set

    try:
        params = m.params.replace(**dict(parse_set(item) for item in args.sets))
        loc = Localizer(params=params, map=m)
    except (ConfigError, ValueError, TypeError) as e:
        raise UsageError(str(e)) from e
    h, w = m.frame_shape
    pre = Preprocess(size=(w, h), crop=args.crop, interpolation=args.interpolation)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = fresh_dir(out.parent, f".{out.name}.tmp-")
    t0 = time.perf_counter()
    n = matched = 0
    try:
        with open(tmp / "matches.csv", "w", newline="") as fh, \
                _progress(args.quiet, None, "localise") as bar:
            writer = csv.writer(fh)
            writer.writerow(["frame", "name", "reference", "velocity", "score", "ratio", "matched"])
            for name, _, frame in _frames(args.source, pre, args.every):
                r = loc.step(frame)
                if r is None:
                    writer.writerow([n, name, -1, "", "", "", 0])
                else:
                    writer.writerow([n, name, r.reference_index, f"{r.velocity:.6g}",
                                     f"{r.score:.6g}", f"{r.ratio:.6g}", int(r.matched)])
                    matched += int(r.matched)
                    bar.set_postfix_str(
                        f"ref {r.reference_index} {'match' if r.matched else '-'}", refresh=False)
                fh.flush()
                n += 1
                bar.update()
        if n == 0:
            raise ValueError(f"SOURCE: {args.source} gave no frame")
        elapsed = time.perf_counter() - t0
        summary = {
            "command": "localise",
            "argv": argv,
            "map": {"path": str(args.map), "abspath": os.path.abspath(args.map),
                    "templates": len(m), "frame_shape": list(m.frame_shape)},
            "inputs": {"query": {"source": args.source,
                                 "path": os.path.abspath(os.path.expanduser(args.source))}},
            "preprocess": {"size": [w, h], "crop": list(args.crop) if args.crop else None,
                           "interpolation": args.interpolation, "every": args.every,
                           "skip_bad": False},
            "params": params.to_dict(),
            "versions": _versions(),
            "frames": n,
            "matched": matched,
            "timings": {"total": elapsed, "frames_per_second": n / elapsed if elapsed else None},
        }
        (tmp / "summary.json").write_text(json.dumps(summary, indent=2))
        _commit(tmp, out, args.overwrite)
        _mark_completed(out)
    except BaseException:
        import shutil

        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if not args.quiet:
        print(f"localised {n} frames against {len(m)} templates: {matched} matched, "
              f"{n / elapsed:.0f} frames/s including decoding -> {out}")
    return 0


def main(argv: Sequence[str]) -> int:
    """Entry point: ``argv[0]`` is ``"learn"`` or ``"localise"``; returns the exit code."""
    name, rest = argv[0], list(argv[1:])
    debug = "--debug" in rest
    try:
        args = _parser(name).parse_args(rest)
    except _ArgError as e:
        _error(f"{e} (see: {e.prog} --help)")
        return 2
    except SystemExit as e:  # --help
        return e.code if isinstance(e.code, int) else 0
    if name == "learn":
        return run_command(lambda: _learn(args), debug)
    return run_command(lambda: _localise(args, list(argv)), debug)
