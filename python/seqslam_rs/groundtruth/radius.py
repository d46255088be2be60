"""Ground truth from positions: every reference within a radius of the query."""

from __future__ import annotations

import math

import numpy as np

from .truth import GroundTruth, _positions

_CANDIDATES_PER_CHUNK = 1 << 22  # candidate pairs per step: bounds the working memory (~200 MB)


def from_positions(reference_xy, query_xy, radius: float = 25.0) -> GroundTruth:
    """Ground truth from positions: the correct references of query ``q`` are every
    reference ``r`` with ``(x_r - x_q)^2 + (y_r - y_q)^2 <= radius^2`` (float64).

    Args:
        reference_xy, query_xy (float ``[N, 2]`` and ``[M, 2]``):
            Positions of every reference and query frame in metres, in ONE planar frame (see
            :mod:`seqslam_rs.positions` for loaders); finite.
        radius (float):
            Metres, > 0; 25 m by default, the usual choice for driving datasets.

    The result keeps both position arrays (:attr:`GroundTruth.reference_positions`,
    :attr:`GroundTruth.query_positions`), so errors in metres are distances between them.
    A query with no reference within ``radius`` has no truth. Heading is ignored: see the
    module docstring on forward and backward passes.

    Cost: O((N + M) log N + P) time for P candidate pairs, and bounded memory (no N x M
    matrix): references are bucketed into square cells of side >= ``radius``, so a
    query's neighbours lie in its cell or the 8 around it.
    """
    arrays = []
    for name, xy in (("reference_xy", reference_xy), ("query_xy", query_xy)):
        a = np.asarray(xy, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] != 2 or a.shape[0] == 0:
            raise ValueError(f"{name}: expected float [N, 2] positions in metres, got shape {a.shape}")
        positions = _positions(name, a, a.shape[0])
        assert positions is not None
        arrays.append(positions)
    ref, qry = arrays
    try:
        rad = float(radius)
    except (TypeError, ValueError):
        raise ValueError(f"radius must be a positive number of metres, got {radius!r}") from None
    if not math.isfinite(rad) or rad <= 0:
        raise ValueError(f"radius must be a positive number of metres, got {radius!r}")

    lo = np.minimum(ref.min(axis=0), qry.min(axis=0))
    span = float((np.maximum(ref.max(axis=0), qry.max(axis=0)) - lo).max())
    mag = float(max(np.abs(ref).max(), np.abs(qry).max()))
    # a margin over the radius for the rounding of (x - lo) / cell; at most 2^30 cells per
    # axis so that the cell keys fit int64 whatever the radius
    cell = max(rad * (1 + 1e-6) + 1e-9 * mag, span / 2**30)
    cr = np.floor((ref - lo) / cell).astype(np.int64) + 1  # +1: neighbour -1 stays >= 0
    cq = np.floor((qry - lo) / cell).astype(np.int64) + 1
    ny = int(max(cr[:, 1].max(), cq[:, 1].max())) + 2
    key_r = cr[:, 0] * ny + cr[:, 1]
    order = np.argsort(key_r, kind="stable")
    sorted_keys = key_r[order]
    starts, stops = [], []
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            k = (cq[:, 0] + dx) * ny + (cq[:, 1] + dy)
            starts.append(np.searchsorted(sorted_keys, k, side="left"))
            stops.append(np.searchsorted(sorted_keys, k, side="right"))
    start = np.stack(starts)  # [9, M]: each query's candidates are 9 runs of `order`
    length = np.stack(stops) - start

    m = qry.shape[0]
    r2 = rad * rad
    found_q, found_r = [], []
    per_query = np.cumsum(length.sum(axis=0))
    q0 = 0
    while q0 < m:
        # the largest chunk of queries within the candidate budget (at least one query)
        base = per_query[q0 - 1] if q0 else 0
        q1 = max(q0 + 1, int(np.searchsorted(per_query, base + _CANDIDATES_PER_CHUNK, side="right")))
        ln = length[:, q0:q1].ravel()
        st = start[:, q0:q1].ravel()
        qs = np.tile(np.arange(q0, q1), 9)
        total = int(ln.sum())
        if total:
            first = np.cumsum(ln) - ln
            cand_q = np.repeat(qs, ln)
            cand_r = order[np.repeat(st, ln) + (np.arange(total) - np.repeat(first, ln))]
            dx = ref[cand_r, 0] - qry[cand_q, 0]
            dy = ref[cand_r, 1] - qry[cand_q, 1]
            keep = dx * dx + dy * dy <= r2
            found_q.append(cand_q[keep])
            found_r.append(cand_r[keep])
        q0 = q1
    fq = np.concatenate(found_q) if found_q else np.zeros(0, dtype=np.int64)
    fr = np.concatenate(found_r) if found_r else np.zeros(0, dtype=np.int64)
    srt = np.lexsort((fr, fq))
    fq, fr = fq[srt], fr[srt]
    bounds = np.searchsorted(fq, np.arange(m + 1))
    refs = [fr[bounds[q] : bounds[q + 1]] for q in range(m)]
    return GroundTruth(
        refs,
        ref.shape[0],
        m,
        source=f"from_positions(radius={rad:g} m)",
        reference_positions=ref,
        query_positions=qry,
    )
