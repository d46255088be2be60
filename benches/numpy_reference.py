"""The fastest numpy SeqSLAM pipeline we could write, with OpenSeqSLAM (2013) semantics.

This is the speed baseline of ``benches/bench.py``: no Python loop over pixels, windows
or queries; every stage is blocked so its temporaries stay in the L2 cache, and the SAD
has three exact implementations (:data:`SAD_METHODS`: uint8 ``max - min`` per reference
row, ``scipy`` ``cdist(..., "cityblock")``, and a float32 GEMM over level indicators for
templates with few distinct values) so the benchmark can time each and compare with the
fastest. It is independent of ``tests/`` and of the Rust core. numpy runs its ufuncs on
one thread; only the GEMM of the ``levels`` SAD uses every core (OpenBLAS).

Semantics (OpenSeqSLAM): 8x8 patch z-score with the sample std written as
``127 + round(z)`` to uint8 (flat patch -> 0, remainder strip untouched); SAD
divided by the number of reference images; contrast enhancement over the
``R + 1`` clipped rows around each reference with the sample std, flat windows ->
NaN (never chosen), global min shift; centred ``ds + 1`` query window, ``floor(k v)``
reference offsets, ``v = (vmin ds : vmax ds) / ds``, sum score, trajectories that
leave the reference traverse disqualified, ratio ``min / min2`` outside an inclusive
``+-Rwindow/2`` window, reported index ``start + ds/2`` (0-based), -1 for the first
and last ``ds/2`` queries.

The window statistics are two float32 passes with sequential accumulation, like
MATLAB/Octave on single data: on Nordland this reproduces OpenSeqSLAM's DD bit for
bit (exact-zero detection of flat windows in float64 would change queries 5-14).

Run ``python3 benches/numpy_reference.py [N]`` for stage timings (Nordland if
``../shared/datasets/nordland-trimmed`` exists, random frames otherwise).
"""

from __future__ import annotations

import numpy as np

__all__ = ["SAD_METHODS", "patch_normalise", "difference_matrix", "enhance", "search", "pipeline"]


def _round_half_away(x):
    t = np.trunc(x)
    return t + np.where(np.abs(x - t) >= 0.5, np.sign(x), 0.0)


def patch_normalise(frames, patch=8, block=128):
    """uint8 frames [N, H, W] -> uint8 templates [N, H*W] (C-order flatten).

    The patch mean and sample variance come from exact integer sums (``sum x``,
    ``sum x^2``: in float64 ``sum (x - mean)^2 = sum x^2 - (sum x)^2 / n`` exactly, so the
    bits equal numpy's two-pass ``std(ddof=1)``), in blocks of ``block`` frames that
    stay in the L2 cache."""
    frames = np.asarray(frames)
    N, H, W = frames.shape
    hp, wp = H // patch, W // patch
    out = frames.astype(np.uint8, copy=True)
    if hp == 0 or wp == 0:
        return out.reshape(N, H * W)
    n = patch * patch
    for f0 in range(0, N, block):
        core = frames[f0 : f0 + block, : hp * patch, : wp * patch].astype(np.int32)
        blocks = core.reshape(-1, hp, patch, wp, patch)
        s1 = blocks.sum(axis=(2, 4), keepdims=True)
        s2 = (blocks * blocks).sum(axis=(2, 4), keepdims=True)
        mean = s1 / n
        with np.errstate(divide="ignore", invalid="ignore"):
            std = np.sqrt((s2 - s1.astype(np.float64) * s1 / n) / (n - 1)) if patch > 1 else mean * 0
            z = (blocks - mean) / std
        val = 127.0 + _round_half_away(z)
        val = np.where(np.isnan(val), 0.0, np.clip(val, 0.0, 255.0)).astype(np.uint8)
        out[f0 : f0 + block, : hp * patch, : wp * patch] = val.reshape(-1, hp * patch, wp * patch)
    return out.reshape(N, H * W)


def _sad_rows(ref, qry, block=128):
    """Exact integer SAD [N, M] (uint32): per reference row, ``max - min`` in uint8
    (``|a - b|`` without widening) against query blocks of ``block`` templates, so the
    uint8 temporaries (``block * D`` bytes) stay in the L2 cache."""
    N, M = ref.shape[0], qry.shape[0]
    out = np.empty((N, M), dtype=np.uint32)
    buf = np.empty((min(block, M), ref.shape[1]), dtype=np.uint8)
    low = np.empty_like(buf)
    for j0 in range(0, M, block):
        q = qry[j0 : j0 + block]
        b, lo = buf[: q.shape[0]], low[: q.shape[0]]
        for i in range(N):
            np.maximum(q, ref[i], out=b)
            np.minimum(q, ref[i], out=lo)
            b -= lo
            out[i, j0 : j0 + q.shape[0]] = b.sum(axis=1, dtype=np.uint32)
    return out


def _sad_cdist(ref, qry):
    """Exact SAD [N, M] (float64) by ``scipy.spatial.distance.cdist(..., "cityblock")``."""
    from scipy.spatial.distance import cdist

    return cdist(ref.astype(np.float64), qry.astype(np.float64), "cityblock")


def _sad_levels(ref, qry):
    """Exact SAD [N, M] (float32) as GEMMs, for templates with few distinct values.

    With the sorted distinct values ``v_0 < ... < v_L`` of both sets,
    ``|a - b| = sum_l w_l ([a >= v_l] - [b >= v_l])^2`` with ``w_l = v_l - v_{l-1}``, so
    ``SAD = sum_l w_l (n_a(l) + n_b(l) - 2 [A >= v_l] . [B >= v_l])``: one float32 GEMM
    (BLAS, all cores) of inner size D per level. Every product and partial sum is an
    integer below ``255 * D < 2^24``, so the float32 result is exact in any summation
    order. OpenSeqSLAM's templates (``127 + round(z)`` on 8 x 8 patches, flat -> 0) take
    about 18 values; 256 values would cost 256 GEMMs."""
    values = np.union1d(np.unique(ref), np.unique(qry))
    out = np.zeros((ref.shape[0], qry.shape[0]), dtype=np.float32)
    prod = np.empty_like(out)
    for v, w in zip(values[1:], np.diff(values).astype(np.float32)):
        a = (ref >= v).astype(np.float32)
        b = (qry >= v).astype(np.float32)
        np.matmul(a, b.T, out=prod)
        prod *= -2 * w
        prod += w * a.sum(axis=1)[:, None]
        prod += w * b.sum(axis=1)[None, :]
        out += prod
    return out


#: The exact SAD implementations of :func:`difference_matrix` (``levels`` only for few values).
SAD_METHODS = ("rows", "cdist", "levels")


def difference_matrix(ref_t, qry_t, method="rows"):
    """SAD / N in float32 (N = number of references). ``ref_t`` [N, D], ``qry_t`` [M, D]
    uint8 -> D [N, M]. ``method`` is one of :data:`SAD_METHODS`; all give the same bits
    (the SAD is an exact integer, divided once in float32 as MATLAB does)."""
    ref = np.ascontiguousarray(ref_t, dtype=np.uint8)
    qry = np.ascontiguousarray(qry_t, dtype=np.uint8)
    sad = {"rows": _sad_rows, "cdist": _sad_cdist, "levels": _sad_levels}[method](ref, qry)
    out = sad.astype(np.float32, copy=False)
    out /= np.float32(ref.shape[0])
    return out


def _window_mean_std(D, a, b):
    """Two-pass float32 mean and sample std over rows a..b-1 of D (sequential
    accumulation, as MATLAB/Octave ``mean``/``std`` of a single matrix)."""
    w = D[a:b]
    acc = w[0].copy()
    for r in range(1, w.shape[0]):
        acc += w[r]
    mu = acc / np.float32(w.shape[0])
    dev = w[0] - mu
    sq = dev * dev
    for r in range(1, w.shape[0]):
        dev = w[r] - mu
        sq += dev * dev
    return mu, np.sqrt(sq / np.float32(w.shape[0] - 1))


def enhance(D, R=10, rows=256, cols=256):
    """Local contrast enhancement along the reference axis (rows of ``D`` [N, M]).

    Clipped window of rows ``max(0, i - R/2) .. min(N-1, i + R/2)``, sample std,
    two passes in float32 with sequential accumulation, exactly like MATLAB/Octave
    on single data (so a flat window only gives NaN when the float32 mean is exact),
    then ``DD -= nanmin(DD)``. The interior rows are summed as shifted views, in blocks
    of ``rows`` x ``cols`` cells so the temporaries stay in the L2 cache (elementwise
    float32 operations: the bits do not depend on the blocking). Returns float32 [N, M]
    (NaN = never chosen)."""
    D = np.asarray(D, dtype=np.float32)
    N, M = D.shape
    h = R // 2
    w = 2 * h + 1
    DD = np.empty((N, M), dtype=np.float32)
    wf, w1 = np.float32(w), np.float32(w - 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        n_in = N - 2 * h  # rows h .. N-1-h have a full window
        acc = np.empty((min(rows, max(n_in, 0)), min(cols, M)), dtype=np.float32)
        dev, sq = np.empty_like(acc), np.empty_like(acc)
        for i0 in range(0, max(n_in, 0), rows):
            nr = min(rows, n_in - i0)
            for j0 in range(0, M, cols):
                nc = min(cols, M - j0)
                a, dv, q = acc[:nr, :nc], dev[:nr, :nc], sq[:nr, :nc]
                win = D[i0 : i0 + nr + 2 * h, j0 : j0 + nc]
                a[:] = win[0:nr]
                for s in range(1, w):
                    a += win[s : s + nr]
                a /= wf  # the mean
                np.subtract(win[0:nr], a, out=q)
                q *= q
                for s in range(1, w):
                    np.subtract(win[s : s + nr], a, out=dv)
                    dv *= dv
                    q += dv
                q /= w1
                np.sqrt(q, out=q)
                out = DD[h + i0 : h + i0 + nr, j0 : j0 + nc]
                np.subtract(win[h : h + nr], a, out=out)
                out /= q
        border = [i for i in range(N) if i < h or i > N - 1 - h]
        for i in border:
            a, b = max(0, i - h), min(N - 1, i + h) + 1
            if b - a > 1:
                mu, sd = _window_mean_std(D, a, b)
            else:
                mu, sd = D[i], np.zeros(M, np.float32)
            DD[i] = (D[i] - mu) / sd
    lo = np.fmin.reduce(DD, axis=None)
    if not np.isnan(lo):
        DD -= lo
    return DD


def search(DD, ds=10, vmin=0.8, vmax=1.2, r_window=10, rows=512, cols=256):
    """OpenSeqSLAM sequence search on DD [N, M] (NaN = never chosen).

    The trajectory sums are added as padded slices (one view per velocity and sequence
    position, no gathers) in blocks of ``rows`` anchors x ``cols`` queries that stay in
    the L2 cache. Returns ``(index, ratio)``: int64 [M] 0-based reference index
    (start + ds/2, -1 for queries without a full query window) and float32 [M] ratio
    min/min2."""
    DD = np.asarray(DD, dtype=np.float32)
    N, M = DD.shape
    ds = ds + ds % 2
    half = ds // 2
    index = np.full(M, -1, dtype=np.int64)
    ratio = np.full(M, np.nan, dtype=np.float32)
    n_q = M - ds
    if n_q <= 0:
        return index, ratio
    lo, hi = vmin * ds, vmax * ds
    moves = lo + np.arange(int(np.floor(hi - lo + 1e-9)) + 1)
    k = np.arange(ds + 1)
    offsets = [np.floor(k * v).astype(np.int64) for v in moves / ds]
    pad = max(int(o[-1]) for o in offsets)
    # Rows past the end are +inf (a trajectory leaving the traverse); NaN acts as +inf.
    ext = np.full((N + pad, M), np.inf, dtype=np.float32)
    np.copyto(ext[:N], DD)
    ext[:N][np.isnan(DD)] = np.inf
    best = np.empty((N, n_q), dtype=np.float32)
    acc = np.empty((min(rows, N), min(cols, n_q)), dtype=np.float32)
    for i0 in range(0, N, rows):
        nr = min(rows, N - i0)
        for j0 in range(0, n_q, cols):
            nc = min(cols, n_q - j0)
            a, b = acc[:nr, :nc], best[i0 : i0 + nr, j0 : j0 + nc]
            for vi, offs in enumerate(offsets):
                a[:] = ext[i0 + offs[0] : i0 + offs[0] + nr, j0 : j0 + nc]
                for kk in range(1, ds + 1):
                    o = i0 + offs[kk]
                    a += ext[o : o + nr, j0 + kk : j0 + kk + nc]
                if vi == 0:
                    b[:] = a
                else:
                    np.minimum(b, a, out=b)
    cols_ = np.arange(n_q)
    amin = np.argmin(best, axis=0)
    smin = best[amin, cols_]
    # Second best outside the window: the window is set to +inf in place (clipped rows
    # stay inside it).
    for o in range(-(r_window // 2), r_window // 2 + 1):
        best[np.clip(amin + o, 0, N - 1), cols_] = np.inf
    second = best.min(axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = smin / second
    ok = np.isfinite(smin)
    index[half : half + n_q] = np.where(ok, amin + half, -1)
    ratio[half : half + n_q] = np.where(ok, r, np.nan)
    return index, ratio


def pipeline(ref_frames, qry_frames, ds=10, sad="levels"):
    """uint8 [N, H, W] reference and [M, H, W] query frames -> int64 [M] index."""
    ref_t = patch_normalise(ref_frames)
    qry_t = patch_normalise(qry_frames)
    D = difference_matrix(ref_t, qry_t, sad)
    DD = enhance(D)
    index, _ = search(DD, ds)
    return index


def _load_nordland(n):
    import os

    here = os.path.dirname(os.path.abspath(__file__))
    root = os.path.join(here, "..", "..", "shared", "datasets", "nordland-trimmed")
    if not os.path.isdir(root):
        return None
    import cv2

    w = np.array([0.2989, 0.5870, 0.1140])
    seasons = []
    for season in ("summer", "winter"):
        frames = []
        for i in range(1, n + 1):
            path = os.path.join(root, season, f"images-{10 * i:05d}.png")
            bgr = cv2.imread(path, cv2.IMREAD_COLOR)
            g = bgr[..., ::-1].astype(np.float64) @ w
            frames.append(np.clip(_round_half_away(g), 0, 255).astype(np.uint8))
        seasons.append(np.stack(frames))
    return seasons


if __name__ == "__main__":
    import sys
    import time

    from seqslam_rs.evaluate import correct_matches
    from seqslam_rs.groundtruth import aligned

    n = int(sys.argv[1]) if len(sys.argv) > 1 else 3576
    data = _load_nordland(n)
    if data is None:
        rng = np.random.default_rng(0)
        data = [rng.integers(0, 256, (n, 32, 64), dtype=np.uint8) for _ in range(2)]
        print("dataset absent: random frames")
    ref, qry = data
    t0 = time.perf_counter()
    rt, qt = patch_normalise(ref), patch_normalise(qry)
    t1 = time.perf_counter()
    D = difference_matrix(rt, qt, "levels")
    t2 = time.perf_counter()
    DD = enhance(D)
    t3 = time.perf_counter()
    idx, _ = search(DD)
    t4 = time.perf_counter()
    print(f"N=M={n}: patch {t1 - t0:.2f}s  sad (levels) {t2 - t1:.2f}s  enhance {t3 - t2:.2f}s  "
          f"search {t4 - t3:.2f}s  total {t4 - t0:.2f}s")
    ok = correct_matches(idx, aligned(n, n), tolerance=2)
    print(f"recall +-2 (seqslam_rs.evaluate.correct_matches, all {n} queries): {ok.mean():.4f}")
