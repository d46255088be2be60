"""Rankings: recall@K of sequences and single images, and the frame-matching analysis of
the paper's Section V.E (ranks of the true reference under four conditions)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..groundtruth import GroundTruth
from ..matching import difference_matrix, normalise_neighbourhood, patch_normalise, trajectories
from ..params import Params
from ..result import MatchResult
from .common import RANK_CONDITIONS, _check_gt, recall_denominator, resolve_tolerance
from .localisation import signed_offsets


def correct_mask(gt: GroundTruth, tolerance: int | None = None) -> np.ndarray:
    """bool ``[N, M]`` (rows = reference): True where reference ``i`` is within
    ``tolerance`` frames of a correct reference of query ``j``."""
    tol = int(resolve_tolerance(tolerance, gt.has_positions))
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
    tolerance: float | None = None,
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
    tol = resolve_tolerance(tolerance, gt.has_positions)
    top = top_k_indices(a, max(ks), exclude)
    return _recall_from_top(top, gt, ks, tol or 0.0, denominator)


def sequence_recall_at_k(
    result: MatchResult,
    gt: GroundTruth,
    ks: Sequence[int] = (1, 5, 10),
    *,
    tolerance: float | None = None,
    denominator: str = "with_truth",
) -> dict[int, float]:
    """Recall@K of sequence matching: the K best distinct anchors of every query by
    :func:`sequence_scores` on ``result.normalised`` (distinct = farther apart than
    ``r_exclude // 2``, the exclusion of the uniqueness ratio), reported like
    ``reference_index`` (anchor + the window's report offset). Recall@1 equals the recall
    of ``result`` with every match accepted."""
    if result.normalised is None:
        raise ValueError("sequence recall@K needs result.normalised: match with keep_matrices=True")
    ks = [int(k) for k in ks]
    if not ks or min(ks) < 1:
        raise ValueError(f"ks: expected integers >= 1, got {ks}")
    _check_gt(gt, len(result), result.n_reference)
    s = sequence_scores(result.normalised, result.params)
    top = top_k_indices(s, max(ks), result.params.r_exclude // 2)
    rep = int(trajectories(result.params)["report_offset"])
    tol = resolve_tolerance(tolerance, gt.has_positions)
    return _recall_from_top(top, gt, ks, tol or 0.0, denominator, offset=rep)


def frame_ranks(matrix: np.ndarray, gt: GroundTruth, tolerance: int | None = None) -> np.ndarray:
    """Rank of the true reference of every query in a difference matrix ``[N, M]``
    (lower = more similar): ``1 +`` the number of references strictly more similar than the
    most similar correct one (correct = within ``tolerance`` frames of the truth), so rank 1
    = the best match is correct (ties count in the query's favour). int64 ``[M]``; 0 where
    the query has no truth."""
    a = np.asarray(matrix, dtype=np.float32)
    _check_gt(gt, a.shape[1], a.shape[0])
    mask = correct_mask(gt, tolerance)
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
    tolerance: int | None = None,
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
        tolerance=int(resolve_tolerance(tolerance, gt.has_positions)),
        matrices=mats if keep_matrices else None,
    )
