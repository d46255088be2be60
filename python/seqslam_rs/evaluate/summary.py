"""Every metric of a match result in one :class:`Evaluation`."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..groundtruth import GroundTruth
from ..result import MatchResult
from .common import (
    DEFAULT_POSITION,
    DENOMINATORS,
    _check_gt,
    _choice,
    _f,
    _mpf,
    _nonneg,
    recall_denominator,
    resolve_tolerance,
)
from .curves import (
    OperatingPoint,
    PRCurve,
    _statistic,
    best_f1,
    max_achievable_recall,
    max_recall_without_large_errors,
    pr_curve,
    recall_at_precision,
)
from .localisation import localisation_error, match_offsets
from .ranking import recall_at_k, sequence_recall_at_k


@dataclass
class Evaluation:
    """All metrics of one result against one ground truth (see :func:`evaluate`).

    ``error`` is in frames; ``error_m`` in metres (float64 ``[M]``, see
    :func:`localisation_error`) when the ground truth has positions or a
    ``metres_per_frame`` is known, else None; ``metres_from_positions`` says which.
    """

    n_query: int
    n_reference: int
    n_matched: int
    n_with_truth: int
    denominator: int
    denominator_kind: str
    statistic: str
    position: str
    tolerance: float
    large_error: float
    metres_per_frame: float | None
    correct: np.ndarray
    error: np.ndarray
    offset: np.ndarray
    curve: PRCurve
    auc: float
    recall_at_100p: OperatingPoint
    best_f1: OperatingPoint
    no_large_errors: OperatingPoint
    max_achievable_recall: float
    accept_all: OperatingPoint
    mean_offset: float
    median_offset: float
    recall_at_k: dict[int, float] | None = None
    recall_at_k_single: dict[int, float] | None = None
    error_m: np.ndarray | None = None
    metres_from_positions: bool = False
    large_error_m: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        """Every scalar, JSON-friendly (no per-query arrays, no curve)."""
        d: dict[str, Any] = {
            "n_query": self.n_query,
            "n_reference": self.n_reference,
            "n_matched": self.n_matched,
            "n_with_truth": self.n_with_truth,
            "denominator": self.denominator,
            "denominator_kind": self.denominator_kind,
            "statistic": self.statistic,
            "position": self.position,
            "tolerance": self.tolerance,
            "large_error": self.large_error,
            "large_error_m": self.large_error_m,
            "metres_per_frame": self.metres_per_frame,
            "metres_from_positions": self.metres_from_positions,
            "auc": self.auc,
            "max_achievable_recall": self.max_achievable_recall,
            "recall_at_100p": self.recall_at_100p.to_dict(),
            "best_f1": self.best_f1.to_dict(),
            "no_large_errors": self.no_large_errors.to_dict(),
            "accept_all": self.accept_all.to_dict(),
            "mean_offset": _f(self.mean_offset),
            "median_offset": _f(self.median_offset),
        }
        if self.recall_at_k is not None:
            d["recall_at_k"] = {str(k): v for k, v in self.recall_at_k.items()}
        if self.recall_at_k_single is not None:
            d["recall_at_k_single"] = {str(k): v for k, v in self.recall_at_k_single.items()}
        d.update(self.extra)
        return d

    def to_dict(self, curve: bool = True, max_points: int | None = None) -> dict[str, Any]:
        """:meth:`summary` plus the PR curve (see :meth:`PRCurve.to_dict`)."""
        d = self.summary()
        if curve:
            d["curve"] = self.curve.to_dict(max_points)
        return d


def evaluate(
    result: MatchResult,
    gt: GroundTruth,
    *,
    tolerance: float | None = None,
    large_error: float | None = None,
    large_error_m: float | None = None,
    statistic: str | None = None,
    denominator: str = "with_truth",
    position: str = DEFAULT_POSITION,
    metres_per_frame: float | None = None,
    ks: Sequence[int] | None = None,
) -> Evaluation:
    """Every metric of ``result`` against ``gt``.

    Args:
        result: a :class:`MatchResult` (with ``keep_matrices=True`` if ``ks`` is given).
        gt: the ground truth, ``gt.n_query == len(result)``.
        tolerance: a match is correct when its error is ``<= tolerance`` frames (default
            :func:`resolve_tolerance`: 2 frames, 0 for truth from positions).
        large_error: an error ``> large_error`` frames is "large" (default ``tolerance``).
        large_error_m: a large error in metres instead: an error ``> large_error_m``
            metres (needs positions in ``gt`` or ``metres_per_frame``).
        statistic: ``"score"`` or ``"ratio"`` (default ``result.params.criterion``).
        denominator: ``"with_truth"`` or ``"all"`` (see the module docstring).
        position: ``"reported"`` (default, :data:`DEFAULT_POSITION`) or ``"centre"``
            (where the error is measured).
        metres_per_frame: overrides ``gt.metres_per_frame`` for the errors in metres; not
            used when the ground truth has positions (errors in metres come from them).
        ks: recall@K for these K: ``recall_at_k`` over the K best distinct sequence
            anchors (:func:`sequence_recall_at_k`, on ``result.normalised``) and
            ``recall_at_k_single`` over the K best single images (``result.difference``).
    """
    tol = resolve_tolerance(tolerance, gt.has_positions)
    assert tol is not None
    large = tol if large_error is None else _nonneg("large_error", large_error)
    assert large is not None
    _choice("denominator", denominator, DENOMINATORS)
    _check_gt(gt, len(result), result.n_reference)
    name, vals = _statistic(result, statistic)
    mpf = _mpf(gt, metres_per_frame)
    off = match_offsets(result, gt, position)
    err = localisation_error(result, gt, position)
    err_m = None
    if gt.has_positions or mpf is not None:
        err_m = localisation_error(result, gt, position, metres=True, metres_per_frame=mpf)
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(err) & (err <= tol)
    den = recall_denominator(gt, denominator)
    curve = pr_curve(vals, ok, den, name)
    if large_error_m is not None and err_m is None:
        raise ValueError("large_error_m needs errors in metres: ground truth from positions or "
                         "metres_per_frame")
    nle = max_recall_without_large_errors(
        vals,
        err,
        den,
        large,
        correct=ok,
        metres_per_frame=None if gt.has_positions or large_error_m is not None else mpf,
        errors_m=err_m if gt.has_positions or large_error_m is not None else None,
        large_error_m=large_error_m,
    )
    fin = np.isfinite(off)
    rk = rk1 = None
    if ks:
        if result.normalised is None or result.difference is None:
            raise ValueError("recall@K needs the matrices: match with keep_matrices=True")
        rk = sequence_recall_at_k(result, gt, ks, tolerance=tol, denominator=denominator)
        rk1 = recall_at_k(result.difference, gt, ks, tolerance=tol, denominator=denominator)
    return Evaluation(
        n_query=len(result),
        n_reference=result.n_reference,
        n_matched=int((np.asarray(result.reference_index) >= 0).sum()),
        n_with_truth=gt.n_with_truth,
        denominator=den,
        denominator_kind=denominator,
        statistic=name,
        position=position,
        tolerance=tol,
        large_error=large,
        large_error_m=_nonneg("large_error_m", large_error_m),
        metres_per_frame=mpf,
        correct=ok,
        error=err,
        offset=off,
        curve=curve,
        auc=curve.auc(),
        recall_at_100p=recall_at_precision(curve, 1.0),
        best_f1=best_f1(curve),
        no_large_errors=nle,
        max_achievable_recall=max_achievable_recall(result, gt, denominator),
        accept_all=curve.point(len(curve) - 1),
        mean_offset=float(off[fin].mean()) if fin.any() else math.nan,
        median_offset=float(np.median(off[fin])) if fin.any() else math.nan,
        recall_at_k=rk,
        recall_at_k_single=rk1,
        error_m=err_m,
        metres_from_positions=gt.has_positions,
    )
