"""``seqslam-rs view``: the match browser of an output folder."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from ..errors import UsageError
from .common import PROG, _common, _warn
from .output import SHIFT_COLUMN, read_matches_csv

_EPILOG = f"""\
RESULT_DIR is an output folder of `{PROG} match`, `{PROG} demo` or `{PROG} localise`. The
page (default RESULT_DIR/index.html, with its images in index_files/ beside it) opens from
disk in any browser, without a server or the internet.

In the page: left/right = previous/next query (within the filter), n/p = next/previous
wrong match, click a matrix column to select that query; the selection is the address
fragment #q=J (0-based), so a view can be linked.

examples:
  {PROG} view results/ --open
  {PROG} view nordland/ --out nordland.html
  {PROG} match summer/ winter/ --gt aligned --out nordland --html   # written with the run
"""


def add_parser(sub: Any) -> None:
    """Adds the ``view`` command to the subcommands ``sub`` of the top-level parser."""
    p = sub.add_parser("view", formatter_class=argparse.RawDescriptionHelpFormatter,
                       epilog=_EPILOG, help="browse the matches of a run in an HTML page",
                       description="Browse the matches of a run in an HTML page.")
    p.set_defaults(handler=lambda args, argv: _view(args))
    p.add_argument("result", metavar="RESULT_DIR",
                   help="output folder of match, demo, localise or loops")
    p.add_argument("--out", "-o", metavar="FILE", help="page to write (default RESULT_DIR/index.html)")
    p.add_argument("--open", action="store_true", help="open the page in the default browser")
    _common(p)


def _summary(folder: Path) -> dict[str, Any]:
    from ..files import open_regular

    try:
        with open_regular(folder / "summary.json", "summary.json") as fh:
            s = json.loads(fh.read().decode("utf-8"))
    except FileNotFoundError:
        raise UsageError(f"RESULT_DIR: {folder} has no summary.json (not a {PROG} output folder)") from None
    except (OSError, ValueError) as e:
        raise UsageError(f"RESULT_DIR: cannot read {folder / 'summary.json'}: {e}") from None
    if not isinstance(s, dict) or s.get("command") not in ("match", "demo", "localise", "loops"):
        raise UsageError(f"RESULT_DIR: {folder} is not the output of match, demo, localise or loops")
    return s


def _frames(folder: Path, summary: dict, name: str, expected: int, quiet: bool) -> Any:
    """The traverse ``name`` as the run loaded it (absolute path, preprocessing and
    ``--skip-bad`` of the summary), or None with a warning when it is gone or changed."""
    import warnings

    from ..camera import Preprocess
    from ..io import load_traverse

    info = summary.get("inputs", {}).get(name, {})
    pre = summary.get("preprocess") or {}
    if info.get("kind") == "synthetic":
        source: Any = folder / "frames" / name
    else:
        source = info.get("path") or info.get("source")
    if source is None:
        return None
    try:
        p = Preprocess(size=tuple(pre.get("size", (64, 32))),
                       crop=tuple(pre["crop"]) if pre.get("crop") else None,
                       interpolation=pre.get("interpolation", "area"))
        kw: dict[str, Any] = {"every": int(pre.get("every", 1)), "progress": not quiet}
        if pre.get("skip_bad"):
            kw["skip_bad"] = True
        if info.get("kind") == "bag":
            kw["topic"] = info.get("topic")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the run reported them already
            t = load_traverse(os.path.expanduser(str(source)), p, **kw)
    except (OSError, ValueError) as e:
        if not quiet:
            _warn(f"the {name} frames are not shown: {e}")
        return None
    if len(t) != expected:
        if not quiet:
            _warn(f"the {name} frames are not shown: {source} now gives {len(t)} frames, the "
                  f"run had {expected}")
        return None
    return t


def _ground_truth(folder: Path, summary: dict, ref: Any, qry: Any) -> tuple[Any, float]:
    """The ground truth and tolerance the run recorded in its summary (``ground_truth``),
    mapped onto the frames ``ref`` / ``qry`` as the run mapped it; ``(None, 0)`` when it
    has none or it cannot be rebuilt (with a warning). A localise run has no reference
    traverse: its references are the map's templates."""
    from .inputs import _load_ground_truth

    info = summary.get("ground_truth")
    if not info:
        return None, 0
    if ref is None or qry is None:
        _warn("the ground truth is not shown: it is mapped onto the frames, which are not")
        return None, 0
    spec = info["source"]
    if summary["command"] == "demo":
        spec = str(folder / spec)
    positions = info.get("format") == "positions"
    bag = info.get("format") == "bag positions"
    args = SimpleNamespace(gt=None if positions or bag else spec,
                           gt_format="auto" if positions or bag else info.get("format", "auto"),
                           gt_positions=spec if positions else None,
                           positions_topic=info.get("positions_topic") if bag else None,
                           positions_format=info.get("positions_format", "auto"),
                           positions_offset=info.get("positions_offset"),
                           radius=info.get("radius_m"),
                           tolerance=info.get("tolerance"), gt_one_based=info.get("one_based", False),
                           reference=summary["inputs"].get("reference", {}).get("source"),
                           query=summary["inputs"]["query"].get("source"),
                           every=int((summary.get("preprocess") or {}).get("every", 1)))
    if summary["command"] == "demo":
        args.reference = args.query = None
    try:
        return _load_ground_truth(args, ref, qry)[0]
    except UsageError as e:
        _warn(f"the ground truth is not shown: {e}")
        return None, 0


def _loops_truth(summary: dict, traverse: Any, result: Any) -> tuple[Any, float, Any]:
    """The loop-closure truth a ``loops`` run recorded (``ground_truth``), rebuilt on its
    frames, its tolerance and the run's evaluation against it (with the run's acceptance
    rule); ``(None, 0, None)`` when it has none or it cannot be rebuilt (with a warning)."""
    from ..evaluate import evaluate_loops
    from ..online import closure_eligible
    from .loops import _truth

    info = summary.get("ground_truth")
    if not info or traverse is None:
        return None, 0, None
    positions = info.get("format") == "positions"
    args = SimpleNamespace(source=summary["inputs"]["traverse"]["path"],
                           every=int((summary.get("preprocess") or {}).get("every", 1)),
                           gt=None if positions else info["source"],
                           gt_positions=info["source"] if positions else None,
                           positions_format=info.get("positions_format", "auto"),
                           radius=info.get("radius_m"), gt_one_based=info.get("one_based", False))
    try:
        truth = _truth(args, traverse, int(info["min_gap"]))[0]
    except UsageError as e:
        _warn(f"the ground truth is not shown: {e}")
        return None, 0, None
    a = summary["acceptance"]
    eligible = closure_eligible(result, int(a["exclude_recent"]), int(a["edge_margin"]))
    tol = float(info["tolerance"])
    return truth, tol, evaluate_loops(result, truth, tolerance=tol, eligible=eligible)


def _localise_result(folder: Path, summary: dict) -> Any:
    """A MatchResult from a localise folder's matches.csv (no matrices), and the names."""
    from ..online import Match, stream_result
    from ..params import Params

    rows = read_matches_csv(folder / "matches.csv")
    # A row with no velocity is a frame before the first full sequence.
    steps = [None if r["velocity"] == "" else
             Match(int(r["query"]), int(r["reference"]), float(r["velocity"]), float(r["score"]),
                   float(r["ratio"]), r["matched"] == "1",
                   int(r[SHIFT_COLUMN]) if r.get(SHIFT_COLUMN) else None) for r in rows]
    params = Params.from_dict(summary["parameters"])
    return stream_result(steps, params, int(summary["map"]["templates"])), [r["name"] for r in rows]


def write_page(folder: Path, out: Path, quiet: bool = True) -> Path:
    """Writes the page of the output folder ``folder`` to ``out``; returns ``out``."""
    from ..result import MatchResult
    from ..viewer import write_html

    summary = _summary(folder)
    if summary["command"] == "localise":
        result, names = _localise_result(folder, summary)
        qry = _frames(folder, summary, "query", len(result), quiet)
        templates = None
        try:
            from ..online import Map

            m = Map.load(summary["map"].get("abspath") or summary["map"]["path"])
            if len(m) == result.n_reference and m.params.features == "patch":  # HOG: not images
                h, w = m.frame_shape
                templates = np.asarray(m.templates)
                # Shifted templates are column-major (docs/algorithm.md, section 2c).
                templates = (templates.reshape(len(m), w, h).transpose(0, 2, 1) if m.params.max_shift > 0
                             else templates.reshape(len(m), h, w))
                if m.templates.dtype == np.float32:  # z-scores shown like uint8 templates
                    templates = np.clip(np.round(128 + 16 * templates), 0, 255)
        except (OSError, ValueError) as e:
            _warn(f"the map's templates are not shown: {e}")
        from .online import _Stream

        gt, tol = _ground_truth(folder, summary, _Stream(list(range(result.n_reference))), qry)
        return write_html(out, result, None, qry, gt, tol, title=_title(summary, folder),
                          query_names=names, reference_templates=templates)
    try:
        result = MatchResult.load(folder / "result.npz")
    except FileNotFoundError:
        raise UsageError(f"RESULT_DIR: {folder} has no result.npz") from None
    if summary["command"] == "loops":
        # One traverse, both sides: each frame's closure is an earlier frame of it.
        t = _frames(folder, summary, "traverse", len(result), quiet)
        gt, tol, loops = _loops_truth(summary, t, result)
        return write_html(out, result, t, t, gt, tol, title=_title(summary, folder),
                          loop_closures=loops)
    ref = _frames(folder, summary, "reference", result.n_reference, quiet)
    qry = _frames(folder, summary, "query", len(result), quiet)
    if result.difference is None and ref is not None and qry is not None:
        from ..matching import match

        result = match(ref.frames, qry.frames, params=result.params, keep_matrices=True,
                       progress=not quiet)
    gt, tol = _ground_truth(folder, summary, ref, qry)
    return write_html(out, result, ref, qry, gt, tol, title=_title(summary, folder))


def _title(summary: dict, folder: Path) -> str:
    """The page title ``match --html`` gives the same run (``REF vs QUERY``)."""
    if summary.get("title"):
        return str(summary["title"])
    inputs = summary.get("inputs", {})
    if summary["command"] == "localise":
        return f"{summary['map']['path']} vs {inputs.get('query', {}).get('source', folder.name)}"
    if summary["command"] == "loops":
        return f"loop closures of {inputs['traverse']['source']}"
    if "reference" in inputs and "query" in inputs:
        return f"{inputs['reference']['source']} vs {inputs['query']['source']}"
    return folder.name


def _view(args: argparse.Namespace) -> int:
    folder = Path(os.path.expanduser(args.result))
    if not folder.is_dir():
        raise UsageError(f"RESULT_DIR: {folder} is not a folder")
    out = Path(args.out) if args.out else folder / "index.html"
    if not out.parent.is_dir():
        raise UsageError(f"--out: the folder {out.parent} does not exist")
    try:
        page = write_page(folder, out, quiet=args.quiet)
    except (KeyError, TypeError, AttributeError, IndexError) as e:
        # A summary.json that parses but lacks a field or has one of the wrong type.
        raise UsageError(f"RESULT_DIR: {folder / 'summary.json'} is damaged "
                         f"({type(e).__name__}: {e!s:.100})") from None
    if not args.quiet:
        print(f"wrote {page} ({page.stat().st_size / 2**20:.1f} MiB)")
    if args.open:
        import webbrowser

        webbrowser.open(page.resolve().as_uri())
    return 0
