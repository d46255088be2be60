"""Evaluation of SeqSLAM matches against ground truth (pure numpy, vectorised).

Conventions (as everywhere in seqslam_rs): indices are 0-based, matrices are
``[N_reference, M_query]`` (rows = reference, columns = query), and for both per-query
statistics of a :class:`~seqslam_rs.MatchResult` (``score`` and ``ratio``) **lower means
more confident**.

Per query ``j`` with a match (``reference_index[j] >= 0``):

* **localisation error** (frames): the distance, in reference frames, between the matched
  reference and the closest correct reference of the ground truth
  (:meth:`GroundTruth.nearest`, vectorised here by :func:`signed_offsets`). With
  ``position="centre"`` it is measured, as the paper does (Milford, Turner and Corke,
  ICRA 2013), between the frames at the **centre of the matched sequence**: the query
  frame at the middle of the sequence window and the reference frame the best trajectory
  visits there (for an even sequence length, the mean of the two middle pairs). Metres:
  when the ground truth has positions (:func:`seqslam_rs.groundtruth.from_positions`),
  the distance between the positions of the query frame and the matched reference frame
  (at the same pair(s)); otherwise frames x ``metres_per_frame`` (the mean reference frame
  spacing, from the ground truth or given explicitly), an approximation that is wrong
  wherever the spacing is uneven. ``inf`` when the query has no truth, NaN when it has no
  match.
  The functions here default to ``position="reported"`` (they also take plain index
  arrays); the studies (:mod:`seqslam_rs.studies`) default to ``"centre"``.
* **correct**: error ``<= tolerance`` frames (or ``<= tolerance_m`` metres).

Precision-recall sweeps a decision threshold ``t`` over a statistic (``score`` or
``ratio``): a query is *accepted* when it has a match and ``statistic < t``. Accepted
correct matches are true positives; every other accepted match (wrong place, or a query
with no truth at all) is a false positive.

* precision = TP / accepted; recall = TP / **denominator**, where the denominator is
  explicit: ``"with_truth"`` (default) = the number of queries that have ground truth,
  ``"all"`` = every query. Queries too close to the start (or end) of the traverse for a
  full sequence (``reference_index == -1``) stay in the denominator, as the paper counts
  them, so the **maximum achievable recall** is below 1: it is reported as
  ``max_achievable_recall`` = (queries with a match and with truth) / denominator.
* The curve has one point per distinct statistic value (ties are accepted together),
  preceded by the point (recall 0, precision 1) of the threshold that accepts nothing.
  AUC = ``np.trapezoid(precision, recall)`` over that curve (so AUC <= the curve's
  largest recall).
* An operating point's ``threshold`` is a value ``t`` such that exactly the accepted
  queries have ``statistic < t`` (the midpoint between the last accepted value and the
  next one), so it can be used directly as ``Params.threshold`` with either criterion.

The frame-matching analysis of the paper's Section V.E (:func:`frame_matching_analysis`)
ranks, for every query, its true reference among all references by single-image
difference, under four conditions (see :data:`RANK_CONDITIONS`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .groundtruth import GroundTruth
from .params import Params
from .result import MatchResult

__all__ = [
    "DENOMINATORS",
    "STATISTICS",
    "POSITIONS",
    "RANK_CONDITIONS",
    "OperatingPoint",
    "PRCurve",
    "Evaluation",
    "FrameMatching",
    "recall_denominator",
    "signed_offsets",
    "match_offsets",
    "localisation_error",
    "correct_matches",
    "pr_curve",
    "precision_recall",
    "auc",
    "recall_at_precision",
    "best_f1",
    "max_recall_without_large_errors",
    "max_achievable_recall",
    "evaluate",
    "correct_mask",
    "sequence_scores",
    "top_k_indices",
    "recall_at_k",
    "sequence_recall_at_k",
    "frame_ranks",
    "rank_summary",
    "rank_histogram",
    "cumulative_ranks",
    "raw_templates",
    "frame_matching_analysis",
]

#: Recall denominators: every query, or the queries that have ground truth.
DENOMINATORS: tuple[str, ...] = ("with_truth", "all")
#: Per-query statistics the threshold is swept over (lower = more confident).
STATISTICS: tuple[str, ...] = ("score", "ratio")
#: Where the localisation error is measured: at the reported pair, or at the sequence centre.
POSITIONS: tuple[str, ...] = ("reported", "centre")
#: The four conditions of the frame-matching analysis (paper Section V.E), key -> label.
RANK_CONDITIONS: dict[str, str] = {
    "raw": "raw grey SAD",
    "patch": "patch-normalised SAD",
    "raw+neighbourhood": "raw SAD + neighbourhood normalisation",
    "patch+neighbourhood": "patch-normalised SAD + neighbourhood normalisation",
}


# ---------------------------------------------------------------------------------------
# Small helpers
# ---------------------------------------------------------------------------------------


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


# ---------------------------------------------------------------------------------------
# Localisation error
# ---------------------------------------------------------------------------------------


def signed_offsets(gt: GroundTruth, queries: Any, references: Any) -> np.ndarray:
    """Signed offset ``reference - r*`` (reference frames) from the closest correct
    reference ``r*`` of each query: the vectorised, signed form of
    :meth:`GroundTruth.nearest` (``abs`` of it equals ``nearest``).

    ``queries`` and ``references`` are integer arrays of the same shape (0-based). When two
    correct references are equally close, ``r*`` is the lower one (positive offset).
    Returns float64 of that shape: ``inf`` where the query has no truth, NaN where the
    reference is negative (no match) or an index is out of range.
    """
    q = np.asarray(queries, dtype=np.int64)
    r = np.asarray(references, dtype=np.int64)
    if q.shape != r.shape:
        raise ValueError(f"queries {q.shape} and references {r.shape} must have the same shape")
    shape = q.shape
    q, r = q.ravel(), r.ravel()
    out = np.full(q.shape, np.nan)
    ok = (q >= 0) & (q < gt.n_query) & (r >= 0) & (r < gt.n_reference)
    pairs = gt.pairs()
    if pairs.shape[0] == 0:
        out[ok] = np.inf
        return out.reshape(shape)
    qq, rr = q[ok], r[ok]
    stride = np.int64(gt.n_reference + 1)
    keys = pairs[:, 0] * stride + pairs[:, 1]
    start = np.searchsorted(pairs[:, 0], qq, side="left")
    stop = np.searchsorted(pairs[:, 0], qq, side="right")
    pos = np.searchsorted(keys, qq * stride + rr, side="left")
    last = pairs.shape[0] - 1
    hi_ok = pos < stop
    lo_ok = pos - 1 >= start
    hi_ref = pairs[np.minimum(pos, last), 1]
    lo_ref = pairs[np.clip(pos - 1, 0, last), 1]
    d_hi = np.where(hi_ok, (hi_ref - rr).astype(np.float64), np.inf)  # >= 0
    d_lo = np.where(lo_ok, (rr - lo_ref).astype(np.float64), np.inf)  # > 0
    # offset = rr - r*: negative when the closest truth lies above the match
    res = np.where(d_lo <= d_hi, d_lo, -d_hi)
    res[~hi_ok & ~lo_ok] = np.inf  # no truth for this query
    out[ok] = res
    return out.reshape(shape)


def _centre_pairs(result: MatchResult) -> list[tuple[np.ndarray, np.ndarray]]:
    """(query, reference) index arrays of the one or two middle pairs of each query's best
    trajectory (-1 where there is no match)."""
    from .matching import trajectories

    t = trajectories(result.params)
    vel = np.asarray(t["velocities"], dtype=np.float64)
    qoff = np.asarray(t["query_offsets"], dtype=np.int64)
    roff = np.asarray(t["reference_offsets"], dtype=np.int64)
    rep = int(t["report_offset"])
    m = len(result)
    idx = np.asarray(result.reference_index, dtype=np.int64)
    valid = idx >= 0
    v = np.where(valid, np.asarray(result.velocity, dtype=np.float64), vel[0])
    vi = np.argmin(np.abs(v[:, None] - vel[None, :]), axis=1)
    anchor = idx - rep
    length = qoff.shape[0]
    # ds_min: a shortened sequence at the start visits only its last L' = j + 1 cells; its
    # centre is theirs.
    j = np.arange(m, dtype=np.int64)
    visited = np.where(valid & (j + qoff[0] < 0), np.minimum(j + 1, length), length)
    first = length - visited
    out = []
    for k in np.unique([first + (visited - 1) // 2, first + visited // 2], axis=0):
        qk = j + qoff[k]
        rk = anchor + roff[vi, k]
        out.append((np.where(valid, qk, -1), np.where(valid, rk, -1)))
    return out


def match_offsets(
    result: MatchResult | np.ndarray | Sequence[int],
    gt: GroundTruth,
    position: str = "reported",
) -> np.ndarray:
    """Signed localisation offset of every query's match, reference frames (float64
    ``[M]``): matched reference minus the closest correct one (see :func:`signed_offsets`).

    ``position="reported"`` uses the pair (query ``j``, ``reference_index[j]``);
    ``"centre"`` the middle of the matched sequence (needs a :class:`MatchResult`; the mean
    of the two middle pairs for an even length). NaN = no match, ``inf`` = no truth.
    """
    _choice("position", position, POSITIONS)
    if position == "reported":
        idx = _reference_index(result)
        _check_gt(gt, idx.shape[0])
        return signed_offsets(gt, np.arange(idx.shape[0]), idx)
    if not isinstance(result, MatchResult):
        raise TypeError("position='centre' needs a MatchResult (velocity and parameters)")
    _check_gt(gt, len(result))
    parts = [signed_offsets(gt, q, r) for q, r in _centre_pairs(result)]
    with np.errstate(invalid="ignore"):
        return np.mean(parts, axis=0)


def localisation_error(
    result: MatchResult | np.ndarray | Sequence[int],
    gt: GroundTruth,
    position: str = "reported",
    *,
    metres: bool = False,
    metres_per_frame: float | None = None,
) -> np.ndarray:
    """Localisation error of every query's match (float64 ``[M]``): frames, or metres with
    ``metres=True``.

    Metres: when ``gt.has_positions``, the distance between the positions of the query and
    of the matched reference (:meth:`GroundTruth.position_distances`; ``metres_per_frame``
    is then not used); otherwise the frame error x ``metres_per_frame`` (default
    ``gt.metres_per_frame``).

    ``position="centre"`` measures it at the centre of the matched sequence, as the paper
    does; with an even sequence length it is the mean of the errors of the two middle pairs.
    NaN where the query has no match, ``inf`` where it has no ground truth.
    """
    _choice("position", position, POSITIONS)
    if position == "reported":
        idx = _reference_index(result)
        _check_gt(gt, idx.shape[0])
        pairs = [(np.arange(idx.shape[0]), idx)]
    else:
        if not isinstance(result, MatchResult):
            raise TypeError("position='centre' needs a MatchResult (velocity and parameters)")
        _check_gt(gt, len(result))
        pairs = _centre_pairs(result)
    if metres and gt.has_positions:
        return np.mean([gt.position_distances(q, r) for q, r in pairs], axis=0)
    err = np.mean([np.abs(signed_offsets(gt, q, r)) for q, r in pairs], axis=0)
    if metres:
        mpf = _mpf(gt, metres_per_frame)
        if mpf is None:
            raise ValueError(
                "metres_per_frame is unknown and the ground truth has no positions: pass "
                "metres_per_frame, set it on the ground truth or use groundtruth.from_positions"
            )
        err = err * mpf
    return err


def correct_matches(
    result: MatchResult | np.ndarray | Sequence[int],
    gt: GroundTruth,
    tolerance: float = 0,
    *,
    tolerance_m: float | None = None,
    metres_per_frame: float | None = None,
    position: str = "reported",
) -> np.ndarray:
    """bool ``[M]``: the query has a match whose localisation error is ``<= tolerance``
    frames, or ``<= tolerance_m`` metres when that is given (then ``tolerance`` is ignored;
    metres as :func:`localisation_error` computes them: from the positions of a ground
    truth that has them, else frames x ``metres_per_frame`` or ``gt.metres_per_frame``)."""
    tol = _nonneg("tolerance", tolerance)
    tol_m = _nonneg("tolerance_m", tolerance_m)
    if tol_m is not None:
        if not gt.has_positions and _mpf(gt, metres_per_frame) is None:
            raise ValueError(
                "tolerance_m needs metres_per_frame (argument or ground truth) or a ground "
                "truth with positions"
            )
        err = localisation_error(result, gt, position, metres=True, metres_per_frame=metres_per_frame)
        tol = tol_m
    else:
        err = localisation_error(result, gt, position)
    with np.errstate(invalid="ignore"):
        return np.isfinite(err) & (err <= tol)


# ---------------------------------------------------------------------------------------
# Precision-recall
# ---------------------------------------------------------------------------------------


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
    tolerance: float = 0,
    statistic: str | None = None,
    denominator: str = "with_truth",
    position: str = "reported",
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
) -> OperatingPoint:
    """The paper's operating point (Tables III and IV): the largest threshold at which no
    accepted match has a **large** localisation error (``error > large_error`` frames; a
    query without truth, error ``inf``, always counts as large).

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
    if correct is None:
        c = np.isfinite(e) & (e <= large)
    else:
        c = np.asarray(correct, dtype=bool).ravel()
    v = np.where(np.isnan(e), np.nan, v)  # no match: never accepted
    order, distinct, ends = _groups(v)
    bad = ~(e[order] <= large)  # inf and > large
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


# ---------------------------------------------------------------------------------------
# Everything at once
# ---------------------------------------------------------------------------------------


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
    tolerance: float = 0,
    large_error: float | None = None,
    statistic: str | None = None,
    denominator: str = "with_truth",
    position: str = "reported",
    metres_per_frame: float | None = None,
    ks: Sequence[int] | None = None,
) -> Evaluation:
    """Every metric of ``result`` against ``gt``.

    Args:
        result: a :class:`MatchResult` (with ``keep_matrices=True`` if ``ks`` is given).
        gt: the ground truth, ``gt.n_query == len(result)``.
        tolerance: a match is correct when its error is ``<= tolerance`` frames.
        large_error: an error ``> large_error`` frames is "large" (default ``tolerance``).
        statistic: ``"score"`` or ``"ratio"`` (default ``result.params.criterion``).
        denominator: ``"with_truth"`` or ``"all"`` (see the module docstring).
        position: ``"reported"`` or ``"centre"`` (where the error is measured).
        metres_per_frame: overrides ``gt.metres_per_frame`` for the errors in metres; not
            used when the ground truth has positions (errors in metres come from them).
        ks: recall@K for these K: ``recall_at_k`` over the K best distinct sequence
            anchors (:func:`sequence_recall_at_k`, on ``result.normalised``) and
            ``recall_at_k_single`` over the K best single images (``result.difference``).
    """
    tol = _nonneg("tolerance", tolerance)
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
    nle = max_recall_without_large_errors(
        vals,
        err,
        den,
        large,
        correct=ok,
        metres_per_frame=None if gt.has_positions else mpf,
        errors_m=err_m if gt.has_positions else None,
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


# ---------------------------------------------------------------------------------------
# Rankings: recall@K
# ---------------------------------------------------------------------------------------


def correct_mask(gt: GroundTruth, tolerance: int = 0) -> np.ndarray:
    """bool ``[N, M]`` (rows = reference): True where reference ``i`` is within
    ``tolerance`` frames of a correct reference of query ``j``."""
    tol = int(_nonneg("tolerance", tolerance) or 0)
    m = gt.as_matrix()
    if tol == 0:
        return m
    # dilation along the reference axis by a running count
    n = m.shape[0]
    c = np.cumsum(np.vstack([np.zeros((1, m.shape[1]), dtype=np.int32), m.astype(np.int32)]), axis=0)
    lo = np.clip(np.arange(n) - tol, 0, n)
    hi = np.clip(np.arange(n) + tol + 1, 0, n)
    return (c[hi] - c[lo]) > 0


def sequence_scores(normalised: np.ndarray, params: Params | None = None) -> np.ndarray:
    """The best trajectory score of every anchor, float32 ``[N, M]`` (rows = anchor
    reference ``a``, columns = query ``j``; ``+inf`` where no trajectory is valid), computed
    in numpy from the normalised matrix exactly as ``docs/algorithm.md`` section 4 defines
    it: ``min`` over velocities of the ``mean`` (or ``sum``) of the visited cells (with
    ``ds_min``, of the shortened sequences of the first queries too). For each
    query its column minimum and argmin are :func:`seqslam_rs.search`'s ``score`` and
    anchor (``reference_index - report_offset``).
    """
    from .matching import trajectories

    p = params or Params()
    d = np.asarray(normalised, dtype=np.float32)
    if d.ndim != 2:
        raise ValueError(f"normalised: expected a matrix [N, M], got shape {d.shape}")
    n, m = d.shape
    t = trajectories(p)
    qoff = np.asarray(t["query_offsets"], dtype=np.int64)
    roffs = np.unique(np.asarray(t["reference_offsets"], dtype=np.int64), axis=0)
    length = qoff.shape[0]
    pr = int(max(0, -roffs.min(), roffs.max()))
    pq = int(max(0, -qoff.min(), qoff.max()))
    pad = np.full((n + 2 * pr, m + 2 * pq), np.inf, dtype=np.float32)
    pad[pr : pr + n, pq : pq + m] = d
    best = np.full((n, m), np.inf, dtype=np.float32)
    acc = np.empty((n, m), dtype=np.float32)
    for roff in roffs:
        acc.fill(0)
        for k in range(length):
            r0, q0 = pr + int(roff[k]), pq + int(qoff[k])
            acc += pad[r0 : r0 + n, q0 : q0 + m]
        if p.score == "mean":
            acc /= np.float32(length)
        np.minimum(best, acc, out=best)
    # ds_min: the first queries along the L' >= ds_min frames they have, sum / sqrt(L' ds).
    for j in range(int(t["min_len"]) - 1, min(m, length - 1)):
        ks = range(length - 1 - j, length)
        div = np.float32(np.sqrt(len(ks) * length))
        for roff in roffs:
            col = np.zeros(n, dtype=np.float32)
            for k in ks:
                r0 = pr + int(roff[k])
                col += pad[r0 : r0 + n, pq + j + int(qoff[k])]
            np.minimum(best[:, j], col / div, out=best[:, j])
    return best


def top_k_indices(matrix: np.ndarray, k: int, exclude: int = 0) -> np.ndarray:
    """int64 ``[k, M]``: for every column, the rows of its ``k`` smallest values, best
    first, keeping only rows farther than ``exclude`` from every row already taken
    (greedy non-maximum suppression; ``exclude=0``: plain top-k). ``-1`` once a column has
    no finite value left."""
    a = np.array(matrix, dtype=np.float32, order="F")  # column-contiguous: argmin per query
    if a.ndim != 2:
        raise ValueError(f"matrix: expected [N, M], got shape {a.shape}")
    n, m = a.shape
    k = int(k)
    if k < 1:
        raise ValueError(f"k: expected an integer >= 1, got {k}")
    a[np.isnan(a)] = np.inf
    out = np.full((k, m), -1, dtype=np.int64)
    cols = np.arange(m)
    band = np.arange(-int(exclude), int(exclude) + 1)[:, None]
    for i in range(min(k, n)):
        j = np.argmin(a, axis=0)
        finite = np.isfinite(a[j, cols])
        out[i] = np.where(finite, j, -1)
        a[np.clip(j[None, :] + band, 0, n - 1), cols[None, :]] = np.inf
    return out


def _recall_from_top(
    top: np.ndarray,
    gt: GroundTruth,
    ks: Sequence[int],
    tolerance: float,
    denominator: str,
    offset: int = 0,
) -> dict[int, float]:
    kk, m = top.shape
    qs = np.broadcast_to(np.arange(m), top.shape)
    refs = np.where(top >= 0, top + offset, -1)
    refs = np.where(refs < gt.n_reference, refs, -1)
    with np.errstate(invalid="ignore"):
        hit = np.abs(signed_offsets(gt, qs, refs)) <= tolerance  # NaN/inf -> False
    cum = np.logical_or.accumulate(hit, axis=0)
    den = recall_denominator(gt, denominator)
    return {int(k): float(cum[min(int(k), kk) - 1].sum() / den) for k in ks}


def recall_at_k(
    matrix: np.ndarray,
    gt: GroundTruth,
    ks: Sequence[int] = (1, 5, 10),
    *,
    tolerance: float = 0,
    exclude: int = 0,
    denominator: str = "with_truth",
) -> dict[int, float]:
    """Recall@K of a ranking matrix ``[N, M]`` (lower = better; e.g. the single-image
    difference matrix): the fraction (of the denominator) of queries whose ``K`` best
    references (distinct by more than ``exclude`` rows, see :func:`top_k_indices`) contain
    one within ``tolerance`` frames of a correct reference."""
    a = np.asarray(matrix)
    _check_gt(gt, a.shape[1], a.shape[0])
    ks = [int(k) for k in ks]
    if not ks or min(ks) < 1:
        raise ValueError(f"ks: expected integers >= 1, got {ks}")
    tol = _nonneg("tolerance", tolerance)
    top = top_k_indices(a, max(ks), exclude)
    return _recall_from_top(top, gt, ks, tol or 0.0, denominator)


def sequence_recall_at_k(
    result: MatchResult,
    gt: GroundTruth,
    ks: Sequence[int] = (1, 5, 10),
    *,
    tolerance: float = 0,
    denominator: str = "with_truth",
) -> dict[int, float]:
    """Recall@K of sequence matching: the K best distinct anchors of every query by
    :func:`sequence_scores` on ``result.normalised`` (distinct = farther apart than
    ``r_exclude // 2``, the exclusion of the uniqueness ratio), reported like
    ``reference_index`` (anchor + the window's report offset). Recall@1 equals the recall
    of ``result`` with every match accepted."""
    from .matching import trajectories

    if result.normalised is None:
        raise ValueError("sequence recall@K needs result.normalised: match with keep_matrices=True")
    ks = [int(k) for k in ks]
    if not ks or min(ks) < 1:
        raise ValueError(f"ks: expected integers >= 1, got {ks}")
    _check_gt(gt, len(result), result.n_reference)
    s = sequence_scores(result.normalised, result.params)
    top = top_k_indices(s, max(ks), result.params.r_exclude // 2)
    rep = int(trajectories(result.params)["report_offset"])
    tol = _nonneg("tolerance", tolerance)
    return _recall_from_top(top, gt, ks, tol or 0.0, denominator, offset=rep)


# ---------------------------------------------------------------------------------------
# Frame-matching analysis (paper Section V.E)
# ---------------------------------------------------------------------------------------


def frame_ranks(matrix: np.ndarray, gt: GroundTruth, tolerance: int = 0) -> np.ndarray:
    """Rank of the true reference of every query in a difference matrix ``[N, M]``
    (lower = more similar): ``1 +`` the number of references strictly more similar than the
    most similar correct one (correct = within ``tolerance`` frames of the truth), so rank 1
    = the best match is correct (ties count in the query's favour). int64 ``[M]``; 0 where
    the query has no truth."""
    a = np.asarray(matrix, dtype=np.float32)
    _check_gt(gt, a.shape[1], a.shape[0])
    mask = correct_mask(gt, int(tolerance))
    best = np.where(mask, a, np.inf).min(axis=0)
    ranks = 1 + (a < best[None, :]).sum(axis=0)
    return np.where(mask.any(axis=0), ranks, 0).astype(np.int64)


def rank_summary(
    ranks: Any, n_reference: int, fractions: Sequence[float] = (0.1, 0.2, 0.5)
) -> dict[str, Any]:
    """Summary of ranks (0 = no truth, ignored): number of queries, % at rank 1, % within
    the top ``f`` of the references (``rank <= f * n_reference``) for each fraction,
    median and mean rank."""
    r = np.asarray(ranks, dtype=np.int64)
    r = r[r > 0]
    n = int(r.size)
    out: dict[str, Any] = {"n_queries": n, "n_reference": int(n_reference)}
    if n == 0:
        out.update({"pct_rank1": None, "pct_within": {}, "median_rank": None, "mean_rank": None})
        return out
    out["pct_rank1"] = float(100.0 * (r == 1).sum() / n)
    out["pct_within"] = {
        f"{round(100 * f)}%": float(100.0 * (r <= f * n_reference).sum() / n) for f in fractions
    }
    out["median_rank"] = float(np.median(r))
    out["mean_rank"] = float(r.mean())
    return out


def rank_histogram(ranks: Any, n_reference: int, bins: int = 50) -> tuple[np.ndarray, np.ndarray]:
    """Histogram of ranks (0 = no truth, ignored) over ``1 .. n_reference`` in ``bins``
    equal bins: (counts int64 ``[bins]``, edges float64 ``[bins + 1]``)."""
    r = np.asarray(ranks, dtype=np.int64)
    r = r[r > 0]
    counts, edges = np.histogram(r, bins=int(bins), range=(0.5, n_reference + 0.5))
    return counts.astype(np.int64), edges


def cumulative_ranks(ranks: Any, n_reference: int) -> tuple[np.ndarray, np.ndarray]:
    """Cumulative match-rank curve: (rank ``1 .. n_reference`` int64, fraction of the
    queries with truth whose rank is ``<= rank``, float64)."""
    r = np.asarray(ranks, dtype=np.int64)
    r = r[r > 0]
    counts = np.bincount(r, minlength=n_reference + 1)[1 : n_reference + 1]
    frac = np.cumsum(counts) / max(r.size, 1)
    return np.arange(1, n_reference + 1, dtype=np.int64), frac


def raw_templates(frames: np.ndarray) -> np.ndarray:
    """Raw grey templates: float32 ``[N, H*W]`` = frame / 255, row-major flatten (the
    "raw" condition of :func:`frame_matching_analysis`; their SAD with
    ``Params(template_dtype="float32")`` is the mean absolute grey difference per pixel in
    units of full scale)."""
    f = np.asarray(frames)
    if f.ndim != 3:
        raise ValueError(f"frames: expected [N, H, W], got shape {f.shape}")
    return f.reshape(f.shape[0], -1).astype(np.float32) / np.float32(255.0)


@dataclass
class FrameMatching:
    """Result of :func:`frame_matching_analysis`: ``ranks[condition]`` int64 ``[M]`` (0 =
    no truth) and ``summary[condition]`` (see :func:`rank_summary`) for every condition of
    :data:`RANK_CONDITIONS`; ``matrices[condition]`` when kept."""

    ranks: dict[str, np.ndarray]
    summary: dict[str, dict[str, Any]]
    n_reference: int
    params: Params
    tolerance: int
    matrices: dict[str, np.ndarray] | None = None

    def to_dict(self, bins: int = 50) -> dict[str, Any]:
        """JSON-friendly: summaries and histograms (counts and edges) per condition."""
        hist = {}
        for c, r in self.ranks.items():
            counts, edges = rank_histogram(r, self.n_reference, bins)
            hist[c] = {"counts": counts.tolist(), "edges": edges.tolist()}
        return {
            "n_reference": self.n_reference,
            "tolerance": self.tolerance,
            "conditions": dict(RANK_CONDITIONS),
            "summary": self.summary,
            "histograms": hist,
        }


def frame_matching_analysis(
    reference_frames: np.ndarray,
    query_frames: np.ndarray,
    gt: GroundTruth,
    *,
    params: Params | None = None,
    tolerance: int = 0,
    keep_matrices: bool = False,
    fractions: Sequence[float] = (0.1, 0.2, 0.5),
) -> FrameMatching:
    """The frame-matching analysis of the paper's Section V.E.

    For every query, the rank (:func:`frame_ranks`) of its true reference among all
    references by single-image difference, under four conditions:

    * ``raw``: SAD of raw grey frames (:func:`raw_templates`: float32 frame / 255),
      i.e. the mean absolute grey difference per pixel;
    * ``patch``: SAD of float32 patch-normalised templates
      (``patch_normalise`` with ``params.patch_size``/``patch_mode``, ``template_dtype``
      forced to ``"float32"``), mean absolute z difference per pixel;
    * ``raw+neighbourhood`` and ``patch+neighbourhood``: the same matrices after the local
      neighbourhood normalisation (``normalise_neighbourhood`` with ``params.r_window``,
      ``enhance``, ``eps``).

    ``params`` defaults to the paper preset. Ranks within ``tolerance`` frames count as the
    true reference.
    """
    from .matching import difference_matrix, normalise_neighbourhood, patch_normalise

    base = params or Params()
    p = base.replace(patch_mode="paper", template_dtype="float32", sad_scale="pixel")
    ref = np.asarray(reference_frames)
    qry = np.asarray(query_frames)
    n = ref.shape[0]
    _check_gt(gt, qry.shape[0], n)
    mats: dict[str, np.ndarray] = {}
    mats["raw"] = difference_matrix(raw_templates(ref), raw_templates(qry), p)
    mats["patch"] = difference_matrix(patch_normalise(ref, p), patch_normalise(qry, p), p)
    mats["raw+neighbourhood"] = normalise_neighbourhood(mats["raw"], p)
    mats["patch+neighbourhood"] = normalise_neighbourhood(mats["patch"], p)
    ranks = {c: frame_ranks(mats[c], gt, tolerance) for c in RANK_CONDITIONS}
    summary = {c: rank_summary(ranks[c], n, fractions) for c in RANK_CONDITIONS}
    return FrameMatching(
        ranks=ranks,
        summary=summary,
        n_reference=n,
        params=p,
        tolerance=int(tolerance),
        matrices=mats if keep_matrices else None,
    )
