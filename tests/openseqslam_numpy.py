"""An independent numpy transcription of OpenSeqSLAM (MATLAB, 2013), written from
the behavioural description in ``shared/docs/prior-art.md`` section 1 (no code was
copied from OpenSeqSLAM). It deliberately does NOT reuse ``tests/oracle.py``.

It follows MATLAB semantics stage by stage:

* ``patchNormalize``: complete ``s x s`` patches only, z-score in double with the
  sample std, written back as ``127 + round(z)`` into a uint8 image (MATLAB's
  conversion: round half away, saturate, NaN -> 0), so a flat patch becomes 0 and
  the remainder strip keeps its pixels.
* Templates stored as uint8 columns, then converted to ``single``.
* ``doDifferenceMatrix``: ``D(i,:) = sum(abs(query - ref_i)) / n`` in single,
  ``n`` = number of reference images.
* ``doContrastEnhancement``: rows ``max(1,i-R/2) .. min(n,i+R/2)``; two-pass mean
  and sample std per column in single; no epsilon (0/0 -> NaN); then
  ``DD = DD - min(DD(:))`` with NaN-skipping ``min``.
* ``doFindMatches``: ds forced even; queries ``ds/2+1 .. Q-ds/2`` (1-based);
  velocities ``(vmin*ds : vmax*ds)/ds``; offsets ``floor(k*v)``, ``k = 0..ds``;
  a ``+Inf`` sentinel row appended to DD and rows clipped to it; for every start
  ``s = 1 .. R+1`` the score is ``min over v`` (NaN-skipping) of the single sum of
  the ``ds+1`` cells (NaN propagates through the sum); ``[min_value, min_idx] =
  min(score)``; ``min_value_2nd`` = NaN-skipping min outside the inclusive window
  ``max(1, min_idx - Rwindow/2) : min(R+1, min_idx + Rwindow/2)`` (11 entries);
  ``matches(N,:) = [min_idx + ds/2, min_value / min_value_2nd]``, the quotient in double
  (``score`` is a double row holding the single sums).

All computations are vectorised across queries (columns) or frames where that
stays an obvious transcription; loops stay where MATLAB loops (reference rows in
the enhancement, patch positions, velocities and sequence positions).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "matlab_round",
    "to_uint8",
    "rgb2gray",
    "patch_normalize",
    "preprocess",
    "difference_matrix",
    "contrast_enhancement",
    "find_matches",
    "openseqslam",
]


def matlab_round(x):
    """MATLAB ``round``: half away from zero (exact, via ``x - trunc(x)``)."""
    x = np.asarray(x, dtype=np.float64)
    t = np.trunc(x)
    return t + np.where(np.abs(x - t) >= 0.5, np.sign(x), 0.0)


def to_uint8(x):
    """MATLAB conversion of a double array to uint8: NaN -> 0, round half away from
    zero, saturate to [0, 255]."""
    x = np.asarray(x, dtype=np.float64)
    r = matlab_round(np.nan_to_num(x, nan=0.0, posinf=255.0, neginf=0.0))
    return np.clip(r, 0, 255).astype(np.uint8)


def rgb2gray(rgb):
    """MATLAB ``rgb2gray`` on a uint8 [H, W, 3] RGB image (R, G, B channel order):
    ``0.2989 R + 0.5870 G + 0.1140 B`` rounded to uint8."""
    rgb = np.asarray(rgb, dtype=np.float64)
    g = 0.2989 * rgb[..., 0] + 0.5870 * rgb[..., 1] + 0.1140 * rgb[..., 2]
    return to_uint8(g)


# --------------------------------------------------------------------------------------
# preprocessing
# --------------------------------------------------------------------------------------


def patch_normalize(imgs, side=8):
    """``patchNormalize.m`` (mode 1) applied to a stack of uint8 images [N, H, W]
    (vectorised across the N images; loops over patch positions as MATLAB does).

    Grid starts ``1:s:rows+1`` and ``1:s:cols+1`` (1-based), so only complete patches
    are processed. Returns uint8 [N, H, W]."""
    imgs = np.asarray(imgs)
    if imgs.dtype != np.uint8 or imgs.ndim != 3:
        raise ValueError("expected uint8 [N, H, W] images")
    out = imgs.copy()
    N, H, W = imgs.shape
    s = int(side)
    n_starts = list(range(0, H + 1, s))  # 0-based version of 1:s:rows+1
    m_starts = list(range(0, W + 1, s))
    for i in range(len(n_starts) - 1):
        for j in range(len(m_starts) - 1):
            r0, r1 = n_starts[i], n_starts[i + 1]
            c0, c1 = m_starts[j], m_starts[j + 1]
            # pp = double(p(:)) for every image at once: [N, s*s]
            pp = imgs[:, r0:r1, c0:c1].reshape(N, -1).astype(np.float64)
            n = pp.shape[1]
            mean = pp.sum(axis=1, keepdims=True) / n
            if n > 1:
                std = np.sqrt(((pp - mean) ** 2).sum(axis=1, keepdims=True) / (n - 1))
            else:
                std = np.zeros_like(mean)  # MATLAB std of a scalar is 0
            with np.errstate(divide="ignore", invalid="ignore"):
                z = (pp - mean) / std
            val = 127.0 + matlab_round(z)  # 127 + round(z); NaN stays NaN
            out[:, r0:r1, c0:c1] = to_uint8(val).reshape(N, r1 - r0, c1 - c0)
    return out


def preprocess(frames, side=8):
    """``doPreprocessing.m`` without resize/crop, for uint8 grey frames [N, H, W]:
    patch normalisation, then ``images(:, j) = img(:)`` (column-major flatten) into a
    uint8 ``P x N`` matrix, then ``single``. Returns float32 [P, N]."""
    normed = patch_normalize(frames, side)
    N = normed.shape[0]
    cols = np.empty((normed.shape[1] * normed.shape[2], N), dtype=np.uint8)
    for j in range(N):
        cols[:, j] = normed[j].flatten(order="F")
    return cols.astype(np.float32)


# --------------------------------------------------------------------------------------
# difference matrix and contrast enhancement
# --------------------------------------------------------------------------------------


def difference_matrix(ref_t, qry_t):
    """``doDifferenceMatrix.m``: float32 [n, m] with
    ``D(i,:) = sum(abs(qry - ref_i)) / n`` (n = number of reference images).

    ``ref_t`` [P, n], ``qry_t`` [P, m] float32 (columns = images, as MATLAB).

    MATLAB sums in single; here the templates are uint8 values converted to
    single, so every partial sum is an integer below 2^24 and the single sum is
    exact whatever the order. The transcription therefore computes the same exact
    integer sum faster in uint8 (``|a - b| = max(a,b) - min(a,b)``, no overflow),
    converts it to single and divides by ``n`` in single, which is bit-identical to
    MATLAB. Non-integer templates fall back to a float32 sum."""
    ref_t = np.asarray(ref_t, dtype=np.float32)
    qry_t = np.asarray(qry_t, dtype=np.float32)
    n = ref_t.shape[1]
    m = qry_t.shape[1]
    D = np.zeros((n, m), dtype=np.float32)
    nf = np.float32(n)
    integral = all(
        bool(np.all((x >= 0) & (x <= 255) & (x == np.round(x)))) for x in (ref_t, qry_t)
    )
    if integral:
        qry_rows = np.ascontiguousarray(qry_t.T).astype(np.uint8)  # [m, P]
        ref_rows = np.ascontiguousarray(ref_t.T).astype(np.uint8)  # [n, P]
        buf = np.empty_like(qry_rows)
        for i in range(n):
            np.maximum(qry_rows, ref_rows[i], out=buf)
            buf -= np.minimum(qry_rows, ref_rows[i])
            sad = buf.sum(axis=1, dtype=np.uint32)  # exact integer SAD
            D[i, :] = sad.astype(np.float32) / nf
    else:
        qry_rows = np.ascontiguousarray(qry_t.T)
        for i in range(n):
            D[i, :] = np.abs(qry_rows - ref_t[:, i][None, :]).sum(axis=1, dtype=np.float32) / nf
    return D


def _mean_std_single(window):
    """MATLAB ``mean`` and ``std`` of a single matrix [k, m] along dim 1 (k > 1):
    two passes, sequential float32 accumulation down the rows."""
    k = window.shape[0]
    acc = window[0].astype(np.float32).copy()
    for r in range(1, k):
        acc = acc + window[r]
    mu = acc / np.float32(k)
    dev = window[0] - mu
    sq = dev * dev
    for r in range(1, k):
        dev = window[r] - mu
        sq = sq + dev * dev
    sd = np.sqrt(sq / np.float32(k - 1))
    return mu.astype(np.float32), sd.astype(np.float32)


def contrast_enhancement(D, R=10):
    """``doContrastEnhancement.m``: float32 DD [n, m], NaN where a window is flat.

    For reference row i (1-based): rows ``a = max(1, i - R/2)`` .. ``b = min(n, i +
    R/2)``; ``DD(i,:) = (D(i,:) - mean(D(a:b,:))) ./ std(D(a:b,:))`` in single;
    finally ``DD = DD - min(DD(:))`` (NaN-skipping min)."""
    if R % 2 != 0:
        raise ValueError("MATLAB would fail: R/2 is not an integer index")
    D = np.asarray(D, dtype=np.float32)
    n, m = D.shape
    DD = np.zeros((n, m), dtype=np.float32)
    half = R // 2
    with np.errstate(divide="ignore", invalid="ignore"):
        for i in range(1, n + 1):  # 1-based like MATLAB
            a = max(1, i - half)
            b = min(n, i + half)
            window = D[a - 1 : b, :]
            if window.shape[0] > 1:
                mu, sd = _mean_std_single(window)
            else:
                # MATLAB quirk: mean/std of a 1 x m row vector reduce along the row
                row = window[0]
                mu = np.float32(row.sum(dtype=np.float32) / np.float32(m))
                sq = ((row - mu) ** 2).sum(dtype=np.float32)
                sd = np.sqrt(sq / np.float32(m - 1)) if m > 1 else np.float32(0)
            DD[i - 1, :] = (D[i - 1, :] - mu) / sd
        finite_or_inf = DD[~np.isnan(DD)]
        if finite_or_inf.size:
            DD = (DD - finite_or_inf.min()).astype(np.float32)
    return DD


# --------------------------------------------------------------------------------------
# sequence search
# --------------------------------------------------------------------------------------


def _matlab_colon(a, b):
    """``a : b`` with step 1 (MATLAB tolerates a rounding error at the end)."""
    count = int(np.floor((b - a) + 1e-10)) + 1
    return np.array([a + i for i in range(max(count, 0))], dtype=np.float64)


def find_matches(DD, ds=10, vmin=0.8, vmax=1.2, r_window=10):
    """``doFindMatches.m`` / ``findSingleMatch``.

    DD: float32 [R, Q] (NaN allowed). Returns ``matches`` float64 [Q, 2] exactly as
    MATLAB's ``results.matches`` (1-based reference index, ratio; NaN rows for the
    first and last ds/2 queries)."""
    if r_window % 2 != 0:
        raise ValueError("MATLAB would fail: Rwindow/2 is not an integer index")
    DD = np.asarray(DD, dtype=np.float32)
    R, Q = DD.shape
    ds = int(ds)
    ds = ds + ds % 2  # force even
    half = ds // 2

    move = _matlab_colon(vmin * ds, vmax * ds)
    v = move / ds
    k = np.arange(ds + 1, dtype=np.float64)
    idx_add = np.floor(k[None, :] * v[:, None]).astype(np.int64)  # [nv, ds+1]

    # append the +Inf sentinel row: DD is now (R+1) x Q
    DDs = np.vstack([DD, np.full((1, Q), np.inf, dtype=np.float32)])
    y_max = R + 1

    matches = np.full((Q, 2), np.nan, dtype=np.float64)
    first = half + 1  # 1-based first query
    last = Q - half  # 1-based last query
    if last < first:
        return matches
    n_q = last - first + 1
    # 1-based query N uses columns N-half .. N+half; column of sequence position k
    # for all processed queries at once: (first - half + k) .. (last - half + k)
    starts = np.arange(1, y_max + 1)  # s = 1 .. R+1

    score = np.full((y_max, n_q), np.nan, dtype=np.float32)
    for vi in range(idx_add.shape[0]):
        acc = None
        for kk in range(ds + 1):
            y = np.minimum(starts + idx_add[vi, kk], y_max)  # 1-based rows
            c0 = first - half + kk  # 1-based first column
            cells = DDs[y - 1, c0 - 1 : c0 - 1 + n_q]
            acc = cells.copy() if acc is None else (acc + cells)  # single sum, NaN propagates
        score = np.fmin(score, acc)  # NaN-skipping min over v (all NaN -> NaN)

    for qi in range(n_q):
        N = first + qi  # 1-based query
        col = score[:, qi]
        nan = np.isnan(col)
        filled = np.where(nan, np.inf, col)
        min_value = filled.min()
        if np.isinf(min_value):
            # MATLAB returns the first non-NaN entry equal to the minimum
            min_idx = int(np.flatnonzero(col == min_value)[0]) + 1
        else:
            min_idx = int(np.argmax(filled == min_value)) + 1
        w0 = max(1, min_idx - r_window // 2)
        w1 = min(y_max, min_idx + r_window // 2)
        outside = np.concatenate([col[: w0 - 1], col[w1:]])
        outside = outside[~np.isnan(outside)]
        if outside.size:
            min_value_2nd = outside.min()
        else:
            # MATLAB: min([]) -> [] and the assignment fails; report NaN instead
            min_value_2nd = np.float32(np.nan)
        # ``score = zeros(1, ...)`` is a double row holding the single sums, so MATLAB
        # divides in double (../shared/fixtures: Octave's ratios are these quotients).
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.float64(min_value) / np.float64(min_value_2nd)
        matches[N - 1, 0] = min_idx + half
        matches[N - 1, 1] = float(ratio)
    return matches


def openseqslam(
    ref_frames, qry_frames, ds=10, vmin=0.8, vmax=1.2, r_window=10, enhance_r=10, patch=8
):
    """Run OpenSeqSLAM 2013 (no resize, no crop) on uint8 grey frames.

    Parameters
    ----------
    ref_frames : uint8 [N, H, W] (dataset 1, reference)
    qry_frames : uint8 [M, H, W] (dataset 2, query)

    Returns
    -------
    dict with
      ``reference_index`` int64 [M]: 0-based matched reference per query
        (MATLAB's ``matches(:,1) - 1``), -1 where MATLAB leaves NaN;
      ``ratio`` float64 [M]: ``min / min2`` (NaN where MATLAB leaves NaN);
      ``matches`` float64 [M, 2]: MATLAB's raw 1-based ``results.matches``;
      ``D`` float32 [N, M]; ``DD`` float32 [N, M] (NaN at flat windows, no sentinel).
    """
    ref_t = preprocess(ref_frames, patch)
    qry_t = preprocess(qry_frames, patch)
    D = difference_matrix(ref_t, qry_t)
    DD = contrast_enhancement(D, enhance_r)
    matches = find_matches(DD, ds, vmin, vmax, r_window)
    one_based = np.nan_to_num(matches[:, 0], nan=0.0)
    idx = np.where(np.isnan(matches[:, 0]), -1, one_based - 1).astype(np.int64)
    return {
        "reference_index": idx,
        "ratio": matches[:, 1].copy(),
        "matches": matches,
        "D": D,
        "DD": DD,
    }
