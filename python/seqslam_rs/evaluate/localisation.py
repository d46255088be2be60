"""Where each match lies against the ground truth: signed offsets, localisation errors in
frames and metres (at the reported pair or the sequence centre), correct matches."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..groundtruth import GroundTruth
from ..matching import trajectories
from ..result import MatchResult
from .common import (
    DEFAULT_POSITION,
    POSITIONS,
    _check_gt,
    _choice,
    _mpf,
    _nonneg,
    _reference_index,
    resolve_tolerance,
)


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
    position: str = DEFAULT_POSITION,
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
    position: str = DEFAULT_POSITION,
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
    tolerance: float | None = None,
    *,
    tolerance_m: float | None = None,
    metres_per_frame: float | None = None,
    position: str = DEFAULT_POSITION,
) -> np.ndarray:
    """bool ``[M]``: the query has a match whose localisation error is ``<= tolerance``
    frames, or ``<= tolerance_m`` metres when that is given (then ``tolerance`` is ignored;
    metres as :func:`localisation_error` computes them: from the positions of a ground
    truth that has them, else frames x ``metres_per_frame`` or ``gt.metres_per_frame``)."""
    tol = resolve_tolerance(tolerance, gt.has_positions)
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
