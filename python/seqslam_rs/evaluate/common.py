"""Conventions and argument checks shared by the evaluation: tolerance, denominators,
statistics, positions."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..groundtruth import GroundTruth
from ..result import MatchResult

#: Frames either side of a correct reference that still count as correct: the default of
#: every function, command and study of seqslam_rs (``tolerance=None``, no ``--tolerance``)
#: for ground truth given as frame indices (2 frames is the usual convention for
#: index-aligned routes such as Nordland). Truth from positions (references within a radius)
#: is a tolerance already, so there the default is 0. Set it with ``tolerance=`` /
#: ``--tolerance``; the ground-truth constructors take none.
DEFAULT_TOLERANCE: int = 2


#: Recall denominators: every query, or the queries that have ground truth.
DENOMINATORS: tuple[str, ...] = ("with_truth", "all")


#: Per-query statistics the threshold is swept over (lower = more confident).
STATISTICS: tuple[str, ...] = ("score", "ratio", "z")


#: Where the localisation error is measured: at the reported pair, or at the sequence centre.
POSITIONS: tuple[str, ...] = ("reported", "centre")


#: Where every function, command, study and page of seqslam_rs measures the localisation
#: error unless asked otherwise (``position=`` / ``--position``): at the **reported** pair,
#: query ``j`` and ``reference_index[j]``. That pair is the match the matcher outputs (the
#: ``reference`` column of ``matches.csv``, the :class:`~seqslam_rs.online.Localizer`'s
#: answer) and, in the paper's ``trailing`` search, the reference of the current query
#: frame: the place the robot is told it is at, so the evaluation scores what is used and
#: anyone can recompute it from ``matches.csv`` and the ground truth. ``"centre"`` (the
#: middle of the matched sequence, the protocol of Milford, Turner and Corke, ICRA 2013)
#: scores a pair that is never reported (``ds / 2`` frames back in ``trailing`` mode); it
#: stays available for reproducing that protocol.
DEFAULT_POSITION: str = "reported"


#: The four conditions of the frame-matching analysis (paper Section V.E), key -> label.
RANK_CONDITIONS: dict[str, str] = {
    "raw": "raw grey SAD",
    "patch": "patch-normalised SAD",
    "raw+neighbourhood": "raw SAD + neighbourhood normalisation",
    "patch+neighbourhood": "patch-normalised SAD + neighbourhood normalisation",
}


def _choice(name: str, value: str, options: Sequence[str]) -> str:
    if value not in options:
        raise ValueError(f"{name}: expected one of {list(options)}, got {value!r}")
    return value


def _nonneg(name: str, value: float | None) -> float | None:
    if value is None:
        return None
    v = float(value)
    if not math.isfinite(v) or v < 0:
        raise ValueError(f"{name}: expected a finite number >= 0, got {value!r}")
    return v


def resolve_tolerance(tolerance: float | None = None, positions: bool = False) -> float:
    """The tolerance in frames: ``tolerance`` when given (finite, >= 0), else
    :data:`DEFAULT_TOLERANCE`, or 0 when the ground truth comes from positions
    (``positions=True``, e.g. ``gt.has_positions``: its radius is the tolerance)."""
    if tolerance is None:
        return 0.0 if positions else float(DEFAULT_TOLERANCE)
    v = _nonneg("tolerance", tolerance)
    assert v is not None
    return v


def _reference_index(result: MatchResult | np.ndarray | Sequence[int]) -> np.ndarray:
    if isinstance(result, MatchResult):
        return np.asarray(result.reference_index, dtype=np.int64)
    a = np.asarray(result)
    if a.ndim != 1 or a.dtype.kind not in "iu":
        raise TypeError(
            f"expected a MatchResult or an integer array [M] of reference indices, got {a.dtype} {a.shape}"
        )
    return a.astype(np.int64)


def _check_gt(gt: GroundTruth, n_query: int, n_reference: int | None = None) -> None:
    if not isinstance(gt, GroundTruth):
        raise TypeError(f"gt: expected a seqslam_rs.groundtruth.GroundTruth, got {type(gt).__name__}")
    if gt.n_query != n_query:
        raise ValueError(f"gt has {gt.n_query} queries but the result has {n_query}")
    if n_reference is not None and gt.n_reference != n_reference:
        raise ValueError(f"gt has {gt.n_reference} references but the result has {n_reference}")


def _mpf(gt: GroundTruth | None, metres_per_frame: float | None) -> float | None:
    if metres_per_frame is not None:
        v = float(metres_per_frame)
        if not math.isfinite(v) or v <= 0:
            raise ValueError(f"metres_per_frame: expected a positive number, got {metres_per_frame!r}")
        return v
    return None if gt is None else gt.metres_per_frame


def _f(x: Any) -> float | None:
    """A JSON-friendly float (None for NaN, strings never)."""
    if x is None:
        return None
    v = float(x)
    if math.isnan(v):
        return None
    return v


def recall_denominator(gt: GroundTruth, denominator: str = "with_truth") -> int:
    """The recall denominator: ``gt.n_with_truth`` (``"with_truth"``) or ``gt.n_query``
    (``"all"``)."""
    _choice("denominator", denominator, DENOMINATORS)
    return int(gt.n_with_truth if denominator == "with_truth" else gt.n_query)
