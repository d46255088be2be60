"""The output folder of a run: matches.csv, result.npz, summary.json (one schema), written
atomically, and the metrics it records."""

from __future__ import annotations

import csv
import dataclasses
import math
import os
import platform
import shutil
import time
from collections.abc import Callable, Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import UsageError
from ..evaluate import correct_matches, evaluate, localisation_error, resolve_tolerance
from ..files import clean_stale, fresh_dir, replace_dir
from ..formatting import fraction, write_json
from ..params import Params, resolve_simd, resolve_threads
from ..result import MatchResult
from .common import PROG, _mark_completed

SUMMARY_FORMAT = "seqslam_rs.summary"


SUMMARY_VERSION = 1


def summary_metrics(result: MatchResult, gt: Any, tolerance: float | None = None) -> dict[str, Any]:
    """Single-match metrics of ``result`` against the ground truth ``gt``.

    A query's match is correct when its reference lies within ``tolerance`` frames of a
    correct reference (:func:`seqslam_rs.evaluate.correct_matches`; tolerance default
    :func:`seqslam_rs.evaluate.resolve_tolerance`).

    Returns a dict: ``tolerance``, ``queries``, ``queries_with_truth``,
    ``queries_with_sequence``, ``matched`` (all matched queries), ``matched_with_truth``,
    ``correct_matches``, ``precision`` (correct matches / matched; ``None`` when nothing is
    matched), ``recall`` (correct matches / queries with truth), ``correct_with_sequence``
    and ``fraction_correct_with_sequence`` (correct best matches, matched or not / queries
    with a sequence: ``ds`` frames, or a shortened one of at least ``ds_min``). With
    positions in ``gt`` also ``mean_error_m``, ``median_error_m`` and ``max_error_m``:
    distances between the query's and its matched reference's positions over the matched
    queries with truth (``None`` when there are none).

    The threshold-free figures of :func:`seqslam_rs.evaluate.evaluate` (with its defaults,
    so a study of the same run gives the same numbers): ``statistic`` (the one swept),
    ``position`` (where the error is measured), ``auc``, ``recall_at_100p`` (the largest
    recall at precision 1) and ``r_at_1`` (the recall with every match accepted, whatever
    the threshold).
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
    correct = correct_matches(idx, gt, tolerance)
    n_matched = int(matched.sum())
    n_truth = int(has_truth.sum())
    n_seq = int(has_seq.sum())
    tp = int((correct & matched).sum())
    e = evaluate(result, gt, tolerance=tolerance)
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
        "statistic": e.statistic,
        "position": e.position,
        "auc": e.auc,
        "recall_at_100p": e.recall_at_100p.recall,
        "r_at_1": e.accept_all.recall,
        **metres,
    }


def metrics_lines(m: dict[str, Any], what: str = "queries") -> list[str]:
    """The lines a command prints for the :func:`summary_metrics` ``m``: precision and
    recall at the run's threshold, then the threshold-free figures; ``what`` names the
    queries (``"frames"`` for a stream)."""
    lines = [
        f"ground truth (+-{m['tolerance']:g} frames, {m['queries_with_truth']} {what}): "
        f"precision {fraction(m['precision'])}, recall {fraction(m['recall'])}, "
        f"correct with a sequence {fraction(m['fraction_correct_with_sequence'])}",
        f"threshold-free ({m['statistic']} swept, error at the {m['position']} frame): "
        f"AUC {fraction(m['auc'])}, recall at 100% precision {fraction(m['recall_at_100p'])}, "
        f"R@1 {fraction(m['r_at_1'])} (every match accepted)",
    ]
    if m.get("mean_error_m") is not None:
        lines.append(f"errors of the matches: mean {m['mean_error_m']:.1f} m, median "
                     f"{m['median_error_m']:.1f} m, max {m['max_error_m']:.1f} m")
    return lines


#: The columns of ``matches.csv``, the one table of matches that ``match``, ``demo``,
#: ``localise`` and ``loops`` write: the 0-based query index, the query frame's name (its
#: file name, or its frame number in a video), the matched reference (0-based; -1 before
#: the first full sequence, with empty velocity, score and ratio; ``loops``: empty where no
#: closure is accepted) and ``matched`` 0/1. A run with lateral shifts (``max_shift > 0``)
#: adds :data:`SHIFT_COLUMN`, the shift in pixels of the matched pair (empty without a match).
MATCHES_COLUMNS = ("query", "name", "reference", "velocity", "score", "ratio", "matched")
#: The extra column of ``matches.csv`` with lateral shifts (``MatchResult.shift``).
SHIFT_COLUMN = "shift_px"


def _cell(v: Any) -> str:
    """A float32 value as its shortest exact decimal; empty when missing (NaN)."""
    f = float(v)
    return "" if math.isnan(f) else str(np.float32(f))


class MatchesCsv:
    """Writes ``matches.csv`` (:data:`MATCHES_COLUMNS`) row by row; an online run calls
    :meth:`flush` after each row so that it can be followed while it runs. A context
    manager."""

    def __init__(self, path: str | os.PathLike, shift: bool = False) -> None:
        # surrogateescape: a file name that is not UTF-8 (legal on Linux) is written as its
        # own bytes, as the file system has it, instead of failing after the whole run.
        self._fh = open(path, "w", encoding="utf-8", errors="surrogateescape", newline="")
        self._csv = csv.writer(self._fh)
        self._shift = shift
        self._csv.writerow(MATCHES_COLUMNS + ((SHIFT_COLUMN,) if shift else ()))

    def row(self, query: int, name: Any, reference: int, velocity: float, score: float,
            ratio: float, matched: bool, accepted_only: bool = False, shift: int = 0) -> None:
        """One query's row; ``reference < 0`` writes empty velocity, score and ratio (and
        shift); ``accepted_only`` (loop closures) writes the reference only where
        ``matched``; ``shift`` (pixels) goes in :data:`SHIFT_COLUMN` when the file has it."""
        cells = ("", "", "") if reference < 0 else (_cell(velocity), _cell(score), _cell(ratio))
        shown = "" if accepted_only and (reference < 0 or not matched) else int(reference)
        tail = (["" if reference < 0 else int(shift)] if self._shift else [])
        self._csv.writerow([int(query), name, shown, *cells, 1 if matched else 0, *tail])

    def flush(self) -> None:
        """Makes the rows written so far visible to readers of the file."""
        self._fh.flush()

    def __enter__(self) -> MatchesCsv:
        return self

    def __exit__(self, *exc: Any) -> None:
        self._fh.close()


def write_matches_csv(path: str | os.PathLike, result: MatchResult,
                      names: Sequence[Any] | None = None, accepted_only: bool = False) -> None:
    """``matches.csv`` of ``result`` (:data:`MATCHES_COLUMNS`, and :data:`SHIFT_COLUMN` when
    it has shifts); ``names`` of the query
    frames default to their indices; ``accepted_only``: see :meth:`MatchesCsv.row`."""
    shift = result.shift
    with MatchesCsv(path, shift=shift is not None) as out:
        for j in range(len(result)):
            out.row(j, j if names is None else names[j], int(result.reference_index[j]),
                    result.velocity[j], result.score[j], result.ratio[j], bool(result.matched[j]),
                    accepted_only, 0 if shift is None else int(shift[j]))


def read_matches_csv(path: str | os.PathLike) -> list[dict[str, str]]:
    """The rows of a ``matches.csv`` as dicts of strings (:data:`MATCHES_COLUMNS`)."""
    with open(path, newline="", encoding="utf-8", errors="surrogateescape") as fh:
        return list(csv.DictReader(fh))


def plot_matches(path: str | os.PathLike, result: MatchResult, gt: Any = None, title: str = "") -> bool:
    """Writes ``matches.png``: the run's raw and normalised difference matrices with its
    matches and the ground truth (:func:`seqslam_rs.plots.plot_difference_matrix`, pooled
    to the figure's resolution); returns False (and writes nothing) without matrices or
    without matplotlib (a dependency, but a broken installation should not lose the run)."""
    if result.difference is None:
        return False
    try:
        from .. import plots

        fig = plots.plot_difference_matrix(result.difference, result.normalised, result, gt=gt,
                                           title=title or None)
    except ImportError:
        return False
    plots.save(fig, path)
    return True


def _check_creatable(out: Path) -> None:
    """:class:`UsageError` when ``out`` cannot be created because its nearest existing
    ancestor is not a folder, or one this process may not write into (checked before any
    work is done)."""
    parent = out.absolute().parent
    while not os.path.lexists(parent) and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise UsageError(f"output {out} cannot be created: {parent} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise UsageError(f"output {out} cannot be created: the folder {parent} is not writable")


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
    _check_creatable(out)  # the replacement is made beside it


def write_output(
    out: str | os.PathLike,
    result: MatchResult,
    summary: dict,
    *,
    names: Sequence[Any] | None = None,
    overwrite: bool = False,
    keep_matrices: bool = False,
    plot: bool = False,
    gt: Any = None,
    extra: Callable[[Path], list[str]] | None = None,
    t_start: float | None = None,
    accepted_only: bool = False,
) -> Path:
    """Writes a run atomically into the folder ``out``: ``matches.csv`` (query frame
    ``names``, default their indices; ``accepted_only`` as in :meth:`MatchesCsv.row`),
    ``result.npz``,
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
    clean_stale(out)
    tmp = fresh_dir(parent, f".{out.name}.tmp-")
    try:
        files = ["matches.csv", "result.npz"]
        write_matches_csv(tmp / "matches.csv", result, names, accepted_only)
        saved = result
        if not keep_matrices and (result.difference is not None or result.normalised is not None):
            saved = dataclasses.replace(result, difference=None, normalised=None)
        saved.save(tmp / "result.npz")
        if plot and plot_matches(tmp / "matches.png", result, gt, title=summary.get("title", "")):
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
        write_json(tmp / "summary.json", summary)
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


def _versions() -> dict[str, str]:
    import cv2

    from .. import __version__

    return {
        "seqslam_rs": __version__,
        "numpy": np.__version__,
        "opencv": cv2.__version__,
        "python": platform.python_version(),
        "platform": platform.platform(),
    }


def _execution(params: Params) -> dict[str, Any]:
    from .. import simd_levels

    try:
        threads: Any = resolve_threads(params.n_threads)
        simd: Any = resolve_simd(params.simd)
    except ValueError as e:
        raise UsageError(str(e)) from e
    return {"n_threads": threads, "simd": simd, "simd_available": list(simd_levels())}


def _summary(command: str, argv: list[str], preset: str | None, params: Params) -> dict[str, Any]:
    """The header of every summary.json: format, version, command, argv, creation time, preset
    (None when the parameters come from a map), parameters, execution and versions."""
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


def _traverse_info(spec: str, kind: str, traverse: Any, topic: str | None = None) -> dict[str, Any]:
    """What summary.json records of an input (``topic``: a ROS bag's image topic)."""
    info = {
        "source": spec,
        "path": os.path.abspath(os.path.expanduser(spec)),
        "kind": kind,
        "frames": len(traverse),
        "size": list(traverse.size),
    }
    if kind == "bag":
        info["topic"] = topic
    return info


def _skipped(name: str, traverse: Any) -> list[dict[str, Any]]:
    return [{"traverse": name, "name": str(n), "reason": r} for n, r in traverse.skipped]


def _names(traverse: Any) -> list[Any]:
    return [int(n) if isinstance(n, (int, np.integer)) else str(n) for n in traverse.names]
