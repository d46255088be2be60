"""Precision-recall curves over a per-query statistic and their operating points: AUC,
recall at a precision, best F1, the paper's maximum recall without large errors."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..groundtruth import GroundTruth
from ..result import MatchResult
from .common import (
    DEFAULT_POSITION,
    STATISTICS,
    _check_gt,
    _choice,
    _f,
    _nonneg,
    _reference_index,
    recall_denominator,
)
from .localisation import correct_matches


@dataclass(frozen=True)
class OperatingPoint:
    """One decision threshold and what it gives.

    ``threshold``: accept a query when it has a match and ``statistic < threshold``
    (``-inf``: nothing accepted). ``value``: the largest accepted statistic value
    (``-inf`` if none). Errors are over the accepted queries (frames and, when known,
    metres); NaN when nothing is accepted.
    """

    threshold: float
    value: float
    recall: float
    precision: float
    f1: float
    n_accepted: int
    n_correct: int
    mean_error: float = math.nan
    max_error: float = math.nan
    mean_error_m: float | None = None
    max_error_m: float | None = None

    def to_dict(self) -> dict[str, Any]:
        return {k: (_f(v) if isinstance(v, float) else v) for k, v in self.__dict__.items()}


@dataclass(frozen=True)
class PRCurve:
    """A precision-recall curve: point 0 accepts nothing (recall 0, precision 1 by
    convention), point ``k >= 1`` accepts every match whose statistic is
    ``<= values[k]`` (the k-th distinct value, ascending).

    Attributes:
        values: float64 ``[K+1]``, ``values[0] = -inf``.
        precision, recall: float64 ``[K+1]``.
        true_positives, accepted: int64 ``[K+1]`` counts.
        denominator: the recall denominator (a count of queries).
        statistic: name of the swept statistic.
    """

    values: np.ndarray
    precision: np.ndarray
    recall: np.ndarray
    true_positives: np.ndarray
    accepted: np.ndarray
    denominator: int
    statistic: str = ""

    def __len__(self) -> int:
        return int(self.values.shape[0])

    @property
    def f1(self) -> np.ndarray:
        """F1 score of every point (0 where precision + recall = 0)."""
        s = self.precision + self.recall
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(s > 0, 2 * self.precision * self.recall / np.where(s > 0, s, 1), 0.0)

    def threshold(self, k: int) -> float:
        """A threshold ``t`` accepting exactly point ``k``'s queries (``statistic < t``)."""
        v = self.values
        if k + 1 < v.shape[0]:
            if k == 0:
                return float(v[1])
            return float((v[k] + v[k + 1]) / 2)
        if k == 0:
            return -math.inf
        return float(np.nextafter(v[k], np.inf))

    def point(self, k: int) -> OperatingPoint:
        """Point ``k`` as an :class:`OperatingPoint`."""
        return OperatingPoint(
            threshold=self.threshold(k),
            value=float(self.values[k]),
            recall=float(self.recall[k]),
            precision=float(self.precision[k]),
            f1=float(self.f1[k]),
            n_accepted=int(self.accepted[k]),
            n_correct=int(self.true_positives[k]),
        )

    def auc(self) -> float:
        """Area under the curve, ``np.trapezoid(precision, recall)``."""
        return float(np.trapezoid(self.precision, self.recall))

    def to_dict(self, max_points: int | None = None) -> dict[str, Any]:
        """JSON-friendly dict (``values[0]`` written as None; values to 7 significant digits,
        precision and recall to 6 decimals). ``max_points`` thins a longer curve to about that
        many evenly spaced points (always keeping the first and the last); ``"points"`` lists
        the kept point numbers and ``"n_points"`` the full length."""
        n = len(self)
        keep = np.arange(n)
        if max_points is not None and n > max_points >= 2:
            keep = np.unique(np.r_[np.linspace(0, n - 1, max_points).round().astype(np.int64), n - 1])
        vals = [None if k == 0 else float(f"{self.values[k]:.7g}") for k in keep]
        d: dict[str, Any] = {
            "statistic": self.statistic,
            "denominator": self.denominator,
            "n_points": n,
            "values": vals,
            "precision": [round(float(self.precision[k]), 6) for k in keep],
            "recall": [round(float(self.recall[k]), 6) for k in keep],
            "true_positives": [int(self.true_positives[k]) for k in keep],
            "accepted": [int(self.accepted[k]) for k in keep],
        }
        if keep.shape[0] != n:
            d["points"] = keep.tolist()
        return d


def _groups(values: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Valid (non-NaN) queries sorted by value: (order, distinct values, end index of each
    group of equal values in ``order``, exclusive)."""
    valid = ~np.isnan(values)
    idx = np.flatnonzero(valid)
    order = idx[np.argsort(values[idx], kind="stable")]
    v = values[order]
    if v.size == 0:
        return order, v, np.zeros(0, dtype=np.int64)
    last = np.flatnonzero(np.r_[v[1:] != v[:-1], True])
    return order, v[last], last + 1


def pr_curve(values: Any, correct: Any, denominator: int, statistic: str = "") -> PRCurve:
    """The precision-recall curve of per-query ``values`` (float ``[M]``, lower = more
    confident, NaN = no match, never accepted) and ``correct`` (bool ``[M]``) for a recall
    denominator ``denominator`` (>= 1). See the module docstring for the conventions."""
    v = np.asarray(values, dtype=np.float64).ravel()
    c = np.asarray(correct, dtype=bool).ravel()
    if v.shape != c.shape:
        raise ValueError(f"values {v.shape} and correct {c.shape} must have the same length")
    if isinstance(denominator, bool) or int(denominator) != denominator or denominator < 1:
        raise ValueError(f"denominator: expected an integer >= 1, got {denominator!r}")
    if np.isinf(v).any():
        raise ValueError("values must be finite or NaN (NaN = no match)")
    order, distinct, ends = _groups(v)
    tp_cum = np.cumsum(c[order])
    tp = np.r_[0, tp_cum[ends - 1]] if ends.size else np.zeros(1, dtype=np.int64)
    acc = np.r_[0, ends].astype(np.int64)
    with np.errstate(invalid="ignore", divide="ignore"):
        precision = np.where(acc > 0, tp / np.maximum(acc, 1), 1.0)
    recall = tp / float(denominator)
    return PRCurve(
        values=np.r_[-np.inf, distinct],
        precision=precision.astype(np.float64),
        recall=recall.astype(np.float64),
        true_positives=tp.astype(np.int64),
        accepted=acc,
        denominator=int(denominator),
        statistic=statistic,
    )


def _statistic(result: MatchResult, statistic: str | None) -> tuple[str, np.ndarray]:
    name = result.params.criterion if statistic is None else statistic
    _choice("statistic", name, STATISTICS)
    vals = np.asarray(getattr(result, name), dtype=np.float64).copy()
    vals[np.asarray(result.reference_index) < 0] = np.nan
    return name, vals


def precision_recall(
    result: MatchResult,
    gt: GroundTruth,
    *,
    tolerance: float | None = None,
    statistic: str | None = None,
    denominator: str = "with_truth",
    position: str = DEFAULT_POSITION,
    tolerance_m: float | None = None,
    metres_per_frame: float | None = None,
) -> PRCurve:
    """Precision-recall curve of ``result`` against ``gt``, sweeping the threshold over
    ``statistic`` (``"score"``/``"ratio"``; default ``result.params.criterion``)."""
    name, vals = _statistic(result, statistic)
    _check_gt(gt, len(result))
    ok = correct_matches(
        result,
        gt,
        tolerance,
        tolerance_m=tolerance_m,
        metres_per_frame=metres_per_frame,
        position=position,
    )
    return pr_curve(vals, ok, recall_denominator(gt, denominator), name)


def auc(curve: PRCurve) -> float:
    """Area under a precision-recall curve (``np.trapezoid``)."""
    return curve.auc()


def recall_at_precision(curve: PRCurve, precision: float = 1.0) -> OperatingPoint:
    """The point of largest recall whose precision is ``>= precision`` (default 1: recall at
    100% precision); the accept-nothing point when no other qualifies. Ties in recall go to
    the lower threshold."""
    ok = curve.precision >= precision - 1e-12
    ok[0] = True
    rec = np.where(ok, curve.recall, -1.0)
    return curve.point(int(np.argmax(rec)))


def calibrate_threshold(
    result: MatchResult,
    gt: GroundTruth,
    precision: float = 0.95,
    *,
    statistic: str | None = None,
    tolerance: float | None = None,
    position: str = DEFAULT_POSITION,
) -> OperatingPoint:
    """The acceptance threshold for a target ``precision`` on your own ground truth.

    Sweeps ``statistic`` (default ``result.params.criterion``: ``"score"``, ``"ratio"`` or
    ``"z"``) over ``result`` against ``gt`` and returns the point of largest recall whose
    precision is ``>= precision``; its ``threshold`` is the value to put in
    ``Params.threshold`` (with ``criterion=statistic``) to accept exactly those queries.
    ``ValueError`` for a ``precision`` outside ``(0, 1]``.
    """
    if not (isinstance(precision, (int, float)) and 0 < precision <= 1):
        raise ValueError(f"precision: expected a number in (0, 1], got {precision!r}")
    curve = precision_recall(result, gt, tolerance=tolerance, statistic=statistic, position=position)
    return recall_at_precision(curve, float(precision))


def best_f1(curve: PRCurve) -> OperatingPoint:
    """The point of maximum F1 (the lowest threshold on ties)."""
    return curve.point(int(np.argmax(curve.f1)))


def max_recall_without_large_errors(
    values: Any,
    errors: Any,
    denominator: int,
    large_error: float,
    *,
    correct: Any = None,
    metres_per_frame: float | None = None,
    errors_m: Any = None,
    large_error_m: float | None = None,
) -> OperatingPoint:
    """The paper's operating point (Tables III and IV): the largest threshold at which no
    accepted match has a **large** localisation error (``error > large_error`` frames, or
    ``errors_m > large_error_m`` metres when that is given; a query without truth, error
    ``inf``, always counts as large).

    ``recall`` = accepted / ``denominator`` (every accepted match is then localised within
    ``large_error``); ``precision`` and ``n_correct`` count the accepted matches that are
    ``correct`` (default: ``error <= large_error``, so precision is 1). Mean and maximum
    error are over the accepted matches, in frames, and in metres from ``errors_m``
    (float ``[M]``, metres per query, e.g. from positions) or else frames x
    ``metres_per_frame`` when either is given.
    """
    v = np.asarray(values, dtype=np.float64).ravel()
    e = np.asarray(errors, dtype=np.float64).ravel()
    if v.shape != e.shape:
        raise ValueError(f"values {v.shape} and errors {e.shape} must have the same length")
    em = None if errors_m is None else np.asarray(errors_m, dtype=np.float64).ravel()
    if em is not None and em.shape != e.shape:
        raise ValueError(f"errors_m {em.shape} and errors {e.shape} must have the same length")
    large = _nonneg("large_error", large_error)
    assert large is not None
    large_m = _nonneg("large_error_m", large_error_m)
    if large_m is not None and em is None:
        raise ValueError("large_error_m needs errors_m (metres per query)")
    # the errors a large error is judged on, and its bound
    judged, bound = (e, large) if large_m is None else (em, large_m)
    if correct is None:
        c = np.isfinite(judged) & (judged <= bound)
    else:
        c = np.asarray(correct, dtype=bool).ravel()
    v = np.where(np.isnan(e), np.nan, v)  # no match: never accepted
    order, distinct, ends = _groups(v)
    bad = ~(judged[order] <= bound)  # inf and > bound
    n_ok = order.size
    if bad.any():
        first_bad = int(np.argmax(bad))
        # stop before the group that holds the first large error
        g = int(np.searchsorted(ends, first_bad, side="right"))
        n_ok = int(ends[g - 1]) if g > 0 else 0
    else:
        g = distinct.size
    acc = order[:n_ok]
    if n_ok:
        nxt = distinct[g] if g < distinct.size else np.nextafter(distinct[g - 1], np.inf)
        value = float(distinct[g - 1])
        thr = float((distinct[g - 1] + nxt) / 2) if g < distinct.size else float(nxt)
        ee = e[acc]
        mean_e, max_e = float(ee.mean()), float(ee.max())
    else:
        value = -math.inf
        thr = float(distinct[0]) if distinct.size else -math.inf
        mean_e = max_e = math.nan
    mean_m = max_m = None
    if em is not None:
        mean_m, max_m = (float(em[acc].mean()), float(em[acc].max())) if n_ok else (math.nan, math.nan)
    elif metres_per_frame is not None:
        mean_m, max_m = mean_e * metres_per_frame, max_e * metres_per_frame
    n_correct = int(c[acc].sum())
    recall = n_ok / float(denominator)
    precision = n_correct / n_ok if n_ok else 1.0
    rc = n_correct / float(denominator)
    f1 = 2 * precision * rc / (precision + rc) if precision + rc > 0 else 0.0
    return OperatingPoint(
        threshold=thr,
        value=value,
        recall=recall,
        precision=precision,
        f1=f1,
        n_accepted=n_ok,
        n_correct=n_correct,
        mean_error=mean_e,
        max_error=max_e,
        mean_error_m=mean_m,
        max_error_m=max_m,
    )


def max_achievable_recall(
    result: MatchResult | np.ndarray | Sequence[int],
    gt: GroundTruth,
    denominator: str = "with_truth",
) -> float:
    """(Queries with a match and with ground truth) / denominator: the recall a perfect
    matcher could reach given which queries have a full sequence (paper: "the maximum
    recall achievable was 93.2%")."""
    idx = _reference_index(result)
    _check_gt(gt, idx.shape[0])
    has = np.array([r.size > 0 for r in gt.references])
    return float(((idx >= 0) & has).sum() / recall_denominator(gt, denominator))
