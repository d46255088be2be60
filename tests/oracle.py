"""Slow, obviously-correct numpy reference implementations ("oracles") of every
stage of seqslam_rs, written directly from ``docs/algorithm.md``.

Everything here is written for clarity, not speed: explicit Python loops over
frames, patches, windows, queries, anchors and velocities. The functions are
meant to be run on *small* random inputs and compared (with tolerances) against
the fast Rust core.

Conventions (identical to ``docs/algorithm.md``):

* All indices are 0-based.
* ``N`` = number of reference frames, ``M`` = number of query frames,
  ``H x W`` = frame size, ``D = H * W`` pixels per template.
* The difference matrix and the enhanced matrix are ``[N, M]``:
  **rows = reference, columns = query**.
* Arithmetic is float64 unless a stage explicitly quantises (templates are
  uint8 or float32). Sums that must be order independent use ``math.fsum``
  (correctly rounded), so the oracle does not depend on a summation order.
* Modes: ``"trailing"`` and ``"centred"`` (the paper's maths, "paper" in the
  normalisation stages) and ``"openseqslam"`` (OpenSeqSLAM 2013 semantics).

Where float ties can make an argmin ambiguous (so that an oracle and a fast
implementation may legitimately disagree on an index while agreeing on the
value), it is said in the docstring of the function concerned.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "round_half_away",
    "patch_normalise",
    "difference_matrix",
    "velocities",
    "normalise_neighbourhood",
    "normalise_queries",
    "trajectory_offsets",
    "anchor_scores",
    "search",
]

SEARCH_MODES = ("trailing", "centred", "openseqslam")


# --------------------------------------------------------------------------------------
# small scalar helpers
# --------------------------------------------------------------------------------------


def round_half_away(x):
    """Round to the nearest integer, halves away from zero (MATLAB ``round``,
    Rust ``f64::round``). Works on Python floats (returns float) and numpy arrays
    (returns float64 array). Exact: uses ``x - trunc(x)``, which is exact in binary
    floating point, instead of the inexact ``floor(x + 0.5)``.
    """
    a = np.asarray(x, dtype=np.float64)
    t = np.trunc(a)
    frac = a - t  # exact
    out = t + np.where(np.abs(frac) >= 0.5, np.sign(a), 0.0)
    if np.ndim(x) == 0:
        return float(out)
    return out


def _round_half_even(x: float) -> float:
    """Round half to even (numpy ``np.rint``), scalar version."""
    return float(np.rint(np.float64(x)))


def _clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


def _force_even(ds: int) -> int:
    """OpenSeqSLAM's ``ds = ds + mod(ds, 2)``."""
    ds = int(ds)
    return ds + (ds % 2)


# --------------------------------------------------------------------------------------
# 1. patch normalisation
# --------------------------------------------------------------------------------------


def _mean_and_sq_dev(values: list[float]) -> tuple[float, float]:
    """Two-pass mean and sum of squared deviations, both correctly rounded sums."""
    n = len(values)
    mean = math.fsum(values) / n
    ssd = math.fsum((v - mean) * (v - mean) for v in values)
    return mean, ssd


def patch_normalise(frames, patch_size, mode, template_dtype="uint8"):
    """Patch-normalise a stack of frames and return one flattened template per frame.

    Parameters
    ----------
    frames : array [N, H, W], uint8 or any float dtype
        Grey frames. Statistics are computed in float64.
    patch_size : int
        ``P``; the frame is tiled by non-overlapping ``P x P`` patches starting at
        pixel (0, 0) with stride ``P``.
    mode : "paper" or "openseqslam"
    template_dtype : "uint8" or "float32"
        Only used by ``"paper"`` mode (``"openseqslam"`` always returns uint8).

    Returns
    -------
    templates : array [N, H*W]
        The normalised frames flattened in C order (row-major). dtype uint8, or
        float32 for ``mode="paper", template_dtype="float32"``.

    ``"paper"``
        Every pixel belongs to exactly one patch; when ``H`` or ``W`` is not a
        multiple of ``P`` the last row/column of patches is a smaller patch (the
        remainder strip) normalised on its own. ``z = (x - mean) / std`` with the
        *population* std (two-pass, float64). ``std == 0`` exactly -> ``z = 0`` for
        the whole patch. ``"float32"`` stores ``z`` (rounded to float32);
        ``"uint8"`` stores ``clamp(round_half_even(16 z) + 128, 0, 255)``.
    ``"openseqslam"``
        Only complete patches are normalised, with the *sample* std (``n - 1``; a
        one-pixel patch has std 0). Stored as ``clamp(127 + round_half_away(z), 0,
        255)``. ``std == 0`` (flat patch) -> every pixel of the patch is 0 (MATLAB's
        NaN -> uint8 0). Pixels of the remainder strip keep their original value;
        float input is rounded half away from zero and clamped to [0, 255] there.

    Note: for *float* input with a constant patch of a non-integer value, the
    "std == 0 exactly" test relies on ``mean == x``; this oracle computes the mean
    with a correctly rounded sum (``math.fsum``), a fast implementation with a
    different summation order could see a tiny non-zero std instead. For uint8 or
    integer-valued input every sum is exact and there is no ambiguity.
    """
    if mode not in ("paper", "openseqslam"):
        raise ValueError(f"unknown mode {mode!r}")
    if template_dtype not in ("uint8", "float32"):
        raise ValueError(f"unknown template_dtype {template_dtype!r}")
    frames = np.asarray(frames)
    if frames.ndim != 3:
        raise ValueError("frames must be [N, H, W]")
    P = int(patch_size)
    if P < 1:
        raise ValueError("patch_size must be >= 1")
    n_frames, H, W = frames.shape
    f64 = frames.astype(np.float64)

    if mode == "paper":
        z = np.zeros((n_frames, H, W), dtype=np.float64)
        for f in range(n_frames):
            for r0 in range(0, H, P):
                for c0 in range(0, W, P):
                    r1 = min(r0 + P, H)  # remainder strip: smaller patch
                    c1 = min(c0 + P, W)
                    values = [f64[f, r, c] for r in range(r0, r1) for c in range(c0, c1)]
                    n = len(values)
                    mean, ssd = _mean_and_sq_dev(values)
                    std = math.sqrt(ssd / n)  # population std
                    for r in range(r0, r1):
                        for c in range(c0, c1):
                            if std == 0.0:
                                z[f, r, c] = 0.0
                            else:
                                z[f, r, c] = (f64[f, r, c] - mean) / std
        if template_dtype == "float32":
            return z.astype(np.float32).reshape(n_frames, H * W)
        q = np.zeros((n_frames, H, W), dtype=np.uint8)
        for f in range(n_frames):
            for r in range(H):
                for c in range(W):
                    qv = _round_half_even(16.0 * z[f, r, c]) + 128.0
                    q[f, r, c] = int(_clamp(qv, 0.0, 255.0))
        return q.reshape(n_frames, H * W)

    # openseqslam
    out = np.zeros((n_frames, H, W), dtype=np.uint8)
    for f in range(n_frames):
        # start from the original values (this is what the remainder strip keeps)
        for r in range(H):
            for c in range(W):
                out[f, r, c] = int(_clamp(round_half_away(f64[f, r, c]), 0.0, 255.0))
        for r0 in range(0, H - P + 1, P):  # complete patches only
            for c0 in range(0, W - P + 1, P):
                values = [f64[f, r, c] for r in range(r0, r0 + P) for c in range(c0, c0 + P)]
                n = len(values)
                mean, ssd = _mean_and_sq_dev(values)
                std = math.sqrt(ssd / (n - 1)) if n > 1 else 0.0  # sample std
                for r in range(r0, r0 + P):
                    for c in range(c0, c0 + P):
                        if std == 0.0:
                            out[f, r, c] = 0  # 0/0 = NaN -> uint8 0
                        else:
                            zz = (f64[f, r, c] - mean) / std
                            out[f, r, c] = int(_clamp(127.0 + round_half_away(zz), 0.0, 255.0))
    return out.reshape(n_frames, H * W)


# --------------------------------------------------------------------------------------
# 2. difference matrix
# --------------------------------------------------------------------------------------


def difference_matrix(ref, qry, divisor):
    """Sum of absolute differences between every reference and query template.

    Parameters
    ----------
    ref : array [N, D] (uint8 or float templates)
    qry : array [M, D]
    divisor : number
        ``D`` (paper, float32 templates), ``16 * D`` (paper, uint8 templates) or
        ``N`` (openseqslam's ``/n`` quirk).

    Returns
    -------
    Dmat : float64 [N, M], ``Dmat[i, j] = sum_p |ref[i, p] - qry[j, p]| / divisor``;
        rows = reference, columns = query. For integer templates the sum is exact;
        the Rust core returns float32, compare with a relative tolerance.
    """
    ref = np.asarray(ref)
    qry = np.asarray(qry)
    if ref.ndim != 2 or qry.ndim != 2 or ref.shape[1] != qry.shape[1]:
        raise ValueError("ref must be [N, D] and qry [M, D] with the same D")
    N, M = ref.shape[0], qry.shape[0]
    r64 = ref.astype(np.float64)
    q64 = qry.astype(np.float64)
    out = np.zeros((N, M), dtype=np.float64)
    for i in range(N):
        for j in range(M):
            sad = math.fsum(np.abs(r64[i] - q64[j]).tolist())
            out[i, j] = sad / float(divisor)
    return out


# --------------------------------------------------------------------------------------
# velocities and trajectories
# --------------------------------------------------------------------------------------


def velocities(mode, ds, vmin, vmax, vstep=0.1, v_av=1.0):
    """The velocity list searched by ``mode`` (list of Python floats).

    ``"trailing"`` / ``"centred"``: ``v_i = v_av * (vmin + i * vstep)`` for
    ``i = 0, 1, ...`` while ``vmin + i * vstep <= vmax + 1e-9`` (``ds`` unused).
    Example: 0.84 .. 1.19 step 0.04 -> 9 values 0.84, 0.88, ..., 1.16.

    ``"openseqslam"``: ``ds`` is forced even first; ``v = m / ds`` for
    ``m = vmin*ds + i`` (steps of 1, i.e. MATLAB's ``vmin*ds : vmax*ds``) while
    ``m <= vmax*ds + 1e-9``. ``vstep`` and ``v_av`` are ignored.
    Example: ds = 10, 0.8 .. 1.2 -> [0.8, 0.9, 1.0, 1.1, 1.2].

    The exact float expressions above matter: offsets are obtained by rounding
    ``v * t``, so a velocity that is one ulp off can move a rounded offset when
    ``v * t`` is (nearly) a half integer.
    """
    if mode in ("trailing", "centred"):
        if not vstep > 0:
            raise ValueError("vstep must be > 0")
        out = []
        i = 0
        while vmin + i * vstep <= vmax + 1e-9:
            out.append(float(v_av * (vmin + i * vstep)))
            i += 1
        return out
    if mode == "openseqslam":
        ds = _force_even(ds)
        lo = vmin * ds
        hi = vmax * ds
        out = []
        i = 0
        while lo + i <= hi + 1e-9:
            out.append(float((lo + i) / ds))
            i += 1
        return out
    raise ValueError(f"unknown mode {mode!r}")


def trajectory_offsets(mode, ds, v):
    """Query offsets ``t_k`` and reference offsets ``o_k(v)`` of one trajectory.

    Returns ``(t, o)``: two lists of Python ints of length ``L``. The trajectory
    anchored at reference ``a`` for query ``j`` visits ``(a + o[k], j + t[k])``.

    ============  ==============================  =========================  ======
    mode          t_k                             o_k(v)                     L
    ============  ==============================  =========================  ======
    trailing      -(ds-1) .. 0                    -round(v * (ds-1-k))       ds
    centred       -((ds-1)//2) .. ds//2           round(v * t_k)             ds
    openseqslam   -ds/2 .. ds/2 (ds forced even)  floor(k * v), k = 0..ds    ds + 1
    ============  ==============================  =========================  ======

    ``round`` is round-half-away-from-zero, computed on the float64 product
    exactly as written (``v * (ds-1-k)``, ``v * t_k``, ``k * v``).

    Note on ``centred``: docs/algorithm.md writes ``-(ds-1)//2``; it is read here as
    ``-((ds-1)//2)`` (the only reading that gives ``L = ds`` offsets; Python's
    ``(-(ds-1))//2`` would give ``ds + 1`` for even ``ds``).
    """
    ds = int(ds)
    if ds < 1:
        raise ValueError("ds must be >= 1")
    if mode == "trailing":
        t = [-(ds - 1) + k for k in range(ds)]
        o = [-int(round_half_away(v * (ds - 1 - k))) for k in range(ds)]
        return t, o
    if mode == "centred":
        first = -((ds - 1) // 2)
        t = [first + k for k in range(ds)]
        o = [int(round_half_away(v * tk)) for tk in t]
        return t, o
    if mode == "openseqslam":
        ds = _force_even(ds)
        t = [-(ds // 2) + k for k in range(ds + 1)]
        o = [int(math.floor(k * v)) for k in range(ds + 1)]
        return t, o
    raise ValueError(f"unknown mode {mode!r}")


# --------------------------------------------------------------------------------------
# 3. local neighbourhood normalisation
# --------------------------------------------------------------------------------------


def _matlab_single_z(window, k):
    """``(x_k - mean) / std`` of a window as MATLAB computes it on single data: float32
    throughout, sums accumulated one value at a time, sample std; NaN (0/0 of a window
    whose float32 deviations all vanish) -> +inf. A one-value window has std 0 -> +inf."""
    f = np.float32
    w = [f(x) for x in window]
    n = len(w)
    if n < 2:
        return math.inf
    acc = w[0]
    for x in w[1:]:
        acc = f(acc + x)
    mu = f(acc / f(n))
    sq = f(0)
    for x in w:
        dev = f(x - mu)
        sq = f(sq + f(dev * dev))
    sd = f(np.sqrt(f(sq / f(n - 1))))
    num = f(w[k] - mu)
    if sd == 0:
        return math.inf if num == 0 else math.copysign(math.inf, num)
    return float(f(num / sd))


def normalise_neighbourhood(Dmat, r_window, mode, eps=1e-6):
    """Local contrast enhancement along the reference axis.

    Parameters
    ----------
    Dmat : array [N, M] (rows = reference, columns = query), any float dtype
    r_window : int, ``h = r_window // 2``
    mode : "paper" (also accepts "trailing"/"centred") or "openseqslam"
    eps : float, paper mode only

    Returns
    -------
    DD : float64 [N, M]

    For query ``j`` and reference ``i`` the window is rows ``a = max(0, i-h) ..
    b = min(N-1, i+h)`` inclusive, ``n = b - a + 1``; two-pass mean/std in float64.

    * paper: ``DD = (Dmat[i,j] - mean) / (std + eps)``, population std; a window
      whose values are all equal gives exactly 0.
    * openseqslam: ``DD = (Dmat[i,j] - mean) / std`` computed as MATLAB does on single
      data (float32, sequential sums, sample std; see ``_matlab_single_z``); a window
      whose std is exactly 0 gives ``+inf`` (MATLAB's NaN, skipped by the search). Then
      every finite cell is shifted by the global minimum over the finite cells, so
      that ``DD >= 0``.
    """
    if mode in ("trailing", "centred"):
        mode = "paper"
    if mode not in ("paper", "openseqslam"):
        raise ValueError(f"unknown mode {mode!r}")
    D = np.asarray(Dmat, dtype=np.float64)
    if D.ndim != 2:
        raise ValueError("Dmat must be [N, M]")
    N, M = D.shape
    h = int(r_window) // 2
    out = np.zeros((N, M), dtype=np.float64)
    for j in range(M):
        for i in range(N):
            a = max(0, i - h)
            b = min(N - 1, i + h)
            window = [float(D[r, j]) for r in range(a, b + 1)]
            n = len(window)
            all_equal = all(w == window[0] for w in window)
            mean, ssd = _mean_and_sq_dev(window)
            if mode == "paper":
                if all_equal:
                    out[i, j] = 0.0
                else:
                    std = math.sqrt(ssd / n)
                    out[i, j] = (D[i, j] - mean) / (std + eps)
            else:
                out[i, j] = _matlab_single_z(D[a : b + 1, j], i - a)
    if mode == "openseqslam":
        finite = np.isfinite(out)
        if finite.any():
            gmin = min(float(x) for x in out[finite])
            for i in range(N):
                for j in range(M):
                    if math.isfinite(out[i, j]):
                        out[i, j] = out[i, j] - gmin
    return out


def normalise_queries(DD, q_window, eps=1e-6):
    """Normalisation across queries (docs section 3b), after :func:`normalise_neighbourhood`.

    For reference ``i`` and query ``j`` the window is the columns ``a = max(0, j-h) ..
    b = min(M-1, j+h)`` inclusive of row ``i``, ``h = q_window // 2``:
    ``out = (DD[i,j] - mean) / (std + eps)``, population std, two-pass float64; a window
    whose values are all equal gives exactly 0. Returns float64 ``[N, M]``.
    """
    D = np.asarray(DD, dtype=np.float64)
    N, M = D.shape
    h = int(q_window) // 2
    out = np.zeros((N, M), dtype=np.float64)
    for i in range(N):
        for j in range(M):
            window = [float(D[i, c]) for c in range(max(0, j - h), min(M - 1, j + h) + 1)]
            if all(w == window[0] for w in window):
                continue
            mean, ssd = _mean_and_sq_dev(window)
            out[i, j] = (D[i, j] - mean) / (math.sqrt(ssd / len(window)) + eps)
    return out


# --------------------------------------------------------------------------------------
# 4. sequence search and 5. match selection
# --------------------------------------------------------------------------------------


def anchor_scores(DD, mode, ds, velocities, j, score="mean", ds_min=0):
    """Best score per anchor for one query (the inner part of :func:`search`).

    Parameters
    ----------
    DD : array [N, M] (rows = reference, columns = query); NaN cells are treated as
        ``+inf`` (MATLAB's ``min`` skips NaN).
    mode : "trailing", "centred" or "openseqslam"
    ds : int
    velocities : sequence of floats, searched in this order
    j : int, the query
    score : "mean" or "sum" of the ``L`` visited cells (float64, summed in ``k`` order)
    ds_min : trailing mode: a query with only ``j + 1 < ds`` frames so far uses the cells
        ``k`` with ``j + t_k >= 0`` when there are ``L' >= ds_min`` of them, scored
        ``sum / sqrt(L' ds)`` (mean score); ``0`` = whole sequences only

    Returns
    -------
    (best, best_v, any_valid):
        ``best`` float64 [N], ``best[a] = min over v`` of the score of the trajectory
        anchored at ``a`` (``+inf`` when no velocity gives a valid trajectory);
        ``best_v`` float64 [N], the velocity achieving it (first velocity on ties,
        NaN when invalid); ``any_valid`` bool, whether any trajectory of this query
        is valid (every visited reference and query index in range).

    Ties: the "first velocity on ties" rule compares float64 scores exactly; two
    velocities whose trajectories visit cells with (nearly) equal sums can be
    ordered differently by an implementation that sums in float32 or in another
    order. The best *value* still agrees within tolerance.
    """
    if mode not in SEARCH_MODES:
        raise ValueError(f"unknown mode {mode!r}")
    if score not in ("mean", "sum"):
        raise ValueError(f"unknown score {score!r}")
    DD = np.asarray(DD, dtype=np.float64)
    N, M = DD.shape
    best = np.full(N, np.inf, dtype=np.float64)
    best_v = np.full(N, np.nan, dtype=np.float64)
    any_valid = False
    offsets = [trajectory_offsets(mode, ds, v) for v in velocities]
    for a in range(N):
        for v, (t, o) in zip(velocities, offsets, strict=True):
            ks = list(range(len(t)))
            divisor = float(len(t))
            have = [k for k in ks if j + t[k] >= 0]
            if mode == "trailing" and ds_min and len(have) < len(ks):
                if len(have) < ds_min:
                    continue
                ks, divisor = have, math.sqrt(len(have) * len(t))
            valid = all(0 <= j + t[k] < M and 0 <= a + o[k] < N for k in ks)
            if not valid:
                continue
            any_valid = True
            total = 0.0
            for k in ks:
                cell = float(DD[a + o[k], j + t[k]])
                if math.isnan(cell):
                    cell = math.inf
                total = total + cell
            s = total / divisor if score == "mean" else total
            if s < best[a]:  # strict: the first velocity wins ties
                best[a] = s
                best_v[a] = v
    return best, best_v, any_valid


def _score_floor(mode, score, r_window, L):
    h = int(r_window) // 2
    if mode == "openseqslam":
        return 0.0
    if score == "mean":
        return -math.sqrt(2 * h)
    # sum score in a paper mode: not specified by docs/algorithm.md; the lowest
    # possible sum of L z-scores is L times the lowest mean.
    return -L * math.sqrt(2 * h)


def search(DD, mode, ds, velocities, r_window, score="mean", ds_min=0, floor=None):
    """Brute-force sequence search and match selection (docs sections 4 and 5).

    Parameters
    ----------
    DD : array [N, M], the enhanced difference matrix (rows = reference,
        columns = query); ``+inf``/NaN cells are never chosen.
    mode : "trailing", "centred" or "openseqslam" (see :func:`trajectory_offsets`)
    ds : int, sequence length parameter (forced even in openseqslam mode)
    velocities : sequence of floats (e.g. from :func:`velocities`), in search order
    r_window : int, exclusion half-width ``h = r_window // 2`` for the second best
    score : "mean" (paper) or "sum" (openseqslam)
    ds_min : see :func:`anchor_scores`
    floor : the ratio's floor when not the one of ``r_window`` (e.g. ``-sqrt(2 (q_window // 2))``
        after :func:`normalise_queries`)

    Returns
    -------
    dict of numpy arrays, one entry per query (length ``M``):

    * ``reference_index`` int64: the anchor ``a*`` (trailing/centred) or
      ``a* + ds/2`` (openseqslam, 0-based start + ds/2); ``-1`` when the query has
      no valid trajectory, or (not covered by the docs) when every valid
      trajectory has an infinite score.
    * ``velocity`` float32: velocity of the winning trajectory (NaN where -1).
    * ``score`` float32: ``best[a*]`` (NaN where -1).
    * ``ratio`` float32: ``(score - floor) / (second - floor)`` where ``second`` is
      the minimum of ``best[a]`` over anchors with ``|a - a*| > r_window // 2``;
      ``second == +inf`` (or no such anchor) gives 0; NaN where -1.
      ``floor = -sqrt(2 * (r_window // 2))`` for trailing/centred with the mean
      score, ``0`` for openseqslam. (For trailing/centred with the *sum* score the
      docs give no floor; ``-L * sqrt(2 h)`` is used.) ``second == floor`` gives
      IEEE ``0/0 = NaN`` like MATLAB's ``min / min2``.

    The ``matched`` criterion is applied elsewhere.

    Ties: ``a* = first argmin`` over exact float64 scores. When two anchors (or two
    velocities, see :func:`anchor_scores`) have scores within float rounding of
    each other, a fast float32 implementation may pick the other one. Tests should
    accept an index mismatch when the oracle's ``best`` at both indices agree
    within tolerance, and then also expect ``second``/``ratio`` to differ.
    """
    if mode not in SEARCH_MODES:
        raise ValueError(f"unknown mode {mode!r}")
    DD = np.asarray(DD, dtype=np.float64)
    N, M = DD.shape
    h = int(r_window) // 2
    ds_eff = _force_even(ds) if mode == "openseqslam" else int(ds)
    L = ds_eff + 1 if mode == "openseqslam" else ds_eff
    floor = _score_floor(mode, score, r_window, L) if floor is None else floor

    ref_idx = np.full(M, -1, dtype=np.int64)
    vel = np.full(M, np.nan, dtype=np.float32)
    sc = np.full(M, np.nan, dtype=np.float32)
    ratio = np.full(M, np.nan, dtype=np.float32)

    for j in range(M):
        best, best_v, any_valid = anchor_scores(DD, mode, ds, velocities, j, score, ds_min)
        if not any_valid:
            continue
        a_star = -1
        for a in range(N):  # first argmin
            if a_star < 0 or best[a] < best[a_star]:
                a_star = a
        s = float(best[a_star])
        if not math.isfinite(s):
            continue  # every valid trajectory hits an infinite cell
        second = math.inf
        for a in range(N):
            if abs(a - a_star) > h and best[a] < second:
                second = float(best[a])
        if second == math.inf:
            r = 0.0
        else:
            with np.errstate(divide="ignore", invalid="ignore"):
                r = float(np.float64(s - floor) / np.float64(second - floor))
        ref_idx[j] = a_star + ds_eff // 2 if mode == "openseqslam" else a_star
        vel[j] = best_v[a_star]
        sc[j] = s
        ratio[j] = r
    return {"reference_index": ref_idx, "velocity": vel, "score": sc, "ratio": ratio}


# --------------------------------------------------------------------------------------
# candidate search (docs/algorithm.md, section 10)
# --------------------------------------------------------------------------------------

CANDIDATE_STRIDE = 8
CANDIDATE_AVERAGED = 4
CANDIDATE_MARGIN = 1


def candidate_anchors(rt, qt, mode, ds, velocities, r_window, k, ds_min=0):
    """The anchors the candidate search scores exactly, per query.

    Coarse value ``g`` of a template is the mean of its values ``8 g .. 8 g + 4`` (fewer at
    the end), rounded half up (float templates quantised first as
    ``clip(round_half_even(16 z) + 128, 0, 255)``); the coarse SAD column of query ``j`` is
    z-scored over the reference window ``i - r_window//2 ..= i + r_window//2`` (clipped;
    population std, plus 1); the coarse score of anchor ``a`` is the sum of those values
    along the trajectory of the middle velocity ``velocities[len // 2]``; the ``k`` lowest
    local minima (``<=`` the anchor before, ``<`` the one after, within the valid
    anchors; ties by anchor) are kept, each with the anchors within 1 of it. ``k >= N``:
    every anchor. Trailing/centred windows only.

    Returns a list of ``M`` sorted int arrays (empty where the query has no sequence).
    """
    rt, qt = np.asarray(rt), np.asarray(qt)
    N, M = rt.shape[0], qt.shape[0]

    def coarse(t):
        if t.dtype != np.uint8:
            t = np.clip(np.round(16.0 * t.astype(np.float64)) + 128, 0, 255)
        t = t.astype(np.int64)
        out = []
        for g in range(0, t.shape[1], CANDIDATE_STRIDE):
            run = t[:, g:g + CANDIDATE_AVERAGED]
            c = run.shape[1]
            out.append((2 * run.sum(1) + c) // (2 * c))
        return np.stack(out, 1).astype(np.float64)

    C = difference_matrix(coarse(rt), coarse(qt), 1.0)  # [N, M]
    h = int(r_window) // 2
    Z = np.zeros_like(C)
    for j in range(M):
        for i in range(N):
            w = C[max(0, i - h):min(N, i + h + 1), j]
            mean = w.mean()
            Z[i, j] = (C[i, j] - mean) / (math.sqrt(((w - mean) ** 2).mean()) + 1.0)
    v = velocities[len(velocities) // 2]
    t, o = trajectory_offsets(mode, ds, v)
    out = []
    for j in range(M):
        ks = list(range(len(t)))
        have = [kk for kk in ks if j + t[kk] >= 0]
        if mode == "trailing" and ds_min and len(have) < len(ks) and len(have) >= ds_min:
            ks = have
        if not all(0 <= j + t[kk] < M for kk in ks):
            out.append(np.zeros(0, dtype=np.int64))
            continue
        if k >= N:
            out.append(np.arange(N))
            continue
        valid = [a for a in range(N) if all(0 <= a + o[kk] < N for kk in ks)]
        if not valid:
            out.append(np.zeros(0, dtype=np.int64))
            continue
        lo, hi = valid[0], valid[-1]
        score = {a: sum(Z[a + o[kk], j + t[kk]] for kk in ks) for a in valid}
        minima = [
            a for a in valid
            if all(score[a] <= score[b] for b in range(max(a - CANDIDATE_MARGIN, lo), a))
            and all(score[a] < score[b] for b in range(a + 1, min(a + CANDIDATE_MARGIN, hi) + 1))
        ]
        picks = sorted(minima, key=lambda a: (score[a], a))[:k]
        anchors = {b for p in picks
                   for b in range(max(0, p - CANDIDATE_MARGIN), min(N, p + CANDIDATE_MARGIN + 1))}
        out.append(np.array(sorted(anchors), dtype=np.int64))
    return out
