"""A fast, vectorised numpy SeqSLAM pipeline with OpenSeqSLAM (2013) semantics.

This is the speed baseline "a competent numpy user would write": no Python loop
over pixels, windows or queries; only a few loops over blocks, velocities and
sequence positions. It is independent of ``tests/`` and of the Rust core.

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

__all__ = ["patch_normalise", "difference_matrix", "enhance", "search", "pipeline"]


def _round_half_away(x):
    t = np.trunc(x)
    return t + np.where(np.abs(x - t) >= 0.5, np.sign(x), 0.0)


def patch_normalise(frames, patch=8):
    """uint8 frames [N, H, W] -> uint8 templates [N, H*W] (C-order flatten)."""
    frames = np.asarray(frames)
    N, H, W = frames.shape
    hp, wp = H // patch, W // patch
    out = frames.astype(np.uint8, copy=True)
    if hp == 0 or wp == 0:
        return out.reshape(N, H * W)
    core = frames[:, : hp * patch, : wp * patch].astype(np.float64)
    blocks = core.reshape(N, hp, patch, wp, patch)
    mean = blocks.mean(axis=(2, 4), keepdims=True)
    std = blocks.std(axis=(2, 4), ddof=1, keepdims=True) if patch > 1 else np.zeros_like(mean)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = (blocks - mean) / std
    val = 127.0 + _round_half_away(z)
    val = np.where(np.isnan(val), 0.0, np.clip(val, 0.0, 255.0)).astype(np.uint8)
    out[:, : hp * patch, : wp * patch] = val.reshape(N, hp * patch, wp * patch)
    return out.reshape(N, H * W)


def difference_matrix(ref_t, qry_t, ref_block=64, qry_block=128):
    """SAD / N in float32. ``ref_t`` [N, D], ``qry_t`` [M, D] -> D [N, M].

    Broadcasts in blocks of ``ref_block`` references x ``qry_block`` queries so
    the temporary stays at ``ref_block * qry_block * D * 4`` bytes (64 MB for the
    defaults and D = 2048)."""
    ref = np.asarray(ref_t, dtype=np.float32)
    qry = np.asarray(qry_t, dtype=np.float32)
    N, M = ref.shape[0], qry.shape[0]
    out = np.empty((N, M), dtype=np.float32)
    buf = np.empty((ref_block, qry_block, ref.shape[1]), dtype=np.float32)
    for i0 in range(0, N, ref_block):
        r = ref[i0 : i0 + ref_block]
        for j0 in range(0, M, qry_block):
            q = qry[j0 : j0 + qry_block]
            b = buf[: r.shape[0], : q.shape[0]]
            np.subtract(r[:, None, :], q[None, :, :], out=b)
            np.abs(b, out=b)
            out[i0 : i0 + r.shape[0], j0 : j0 + q.shape[0]] = b.sum(axis=2)
    out /= np.float32(N)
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


def enhance(D, R=10):
    """Local contrast enhancement along the reference axis (rows of ``D`` [N, M]).

    Clipped window of rows ``max(0, i - R/2) .. min(N-1, i + R/2)``, sample std,
    two passes in float32 with sequential accumulation, exactly like MATLAB/Octave
    on single data (so a flat window only gives NaN when the float32 mean is exact),
    then ``DD -= nanmin(DD)``. Vectorised over all interior rows at once by summing
    shifted views. Returns float32 [N, M] (NaN = never chosen)."""
    D = np.asarray(D, dtype=np.float32)
    N, M = D.shape
    h = R // 2
    w = 2 * h + 1
    DD = np.empty((N, M), dtype=np.float32)
    with np.errstate(divide="ignore", invalid="ignore"):
        n_in = N - 2 * h  # rows h .. N-1-h have a full window
        if n_in > 0:
            acc = D[0:n_in].copy()
            for s in range(1, w):
                acc += D[s : s + n_in]
            mu = acc / np.float32(w)
            dev = D[0:n_in] - mu
            sq = dev * dev
            for s in range(1, w):
                np.subtract(D[s : s + n_in], mu, out=dev)
                dev *= dev
                sq += dev
            sd = np.sqrt(sq / np.float32(w - 1))
            DD[h : h + n_in] = (D[h : h + n_in] - mu) / sd
        border = [i for i in range(N) if i < h or i > N - 1 - h]
        for i in border:
            a, b = max(0, i - h), min(N - 1, i + h) + 1
            if b - a > 1:
                mu, sd = _window_mean_std(D, a, b)
            else:
                mu, sd = D[i], np.zeros(M, np.float32)
            DD[i] = (D[i] - mu) / sd
    if not np.all(np.isnan(DD)):
        DD -= np.nanmin(DD)
    return DD


def search(DD, ds=10, vmin=0.8, vmax=1.2, r_window=10):
    """OpenSeqSLAM sequence search on DD [N, M] (NaN = never chosen).

    Returns ``(index, ratio)``: int64 [M] 0-based reference index (start + ds/2,
    -1 for queries without a full query window) and float32 [M] ratio min/min2."""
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
    vs = moves / ds
    k = np.arange(ds + 1)
    # +inf sentinel row; NaN behaves like +inf (skipped by min)
    ext = np.vstack([np.where(np.isnan(DD), np.inf, DD), np.full((1, M), np.inf, np.float32)])
    starts = np.arange(N)
    best = np.full((N, n_q), np.inf, dtype=np.float32)
    for v in vs:
        offs = np.floor(k * v).astype(np.int64)
        acc = np.zeros((N, n_q), dtype=np.float32)
        for kk in range(ds + 1):
            rows = np.minimum(starts + offs[kk], N)
            acc += ext[rows, kk : kk + n_q]
        np.minimum(best, acc, out=best)
    amin = np.argmin(best, axis=0)
    cols = np.arange(n_q)
    smin = best[amin, cols]
    excl = np.abs(starts[:, None] - amin[None, :]) <= r_window // 2
    second = np.where(excl, np.inf, best).min(axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = smin / second
    ok = np.isfinite(smin)
    index[half : half + n_q] = np.where(ok, amin + half, -1)
    ratio[half : half + n_q] = np.where(ok, r, np.nan)
    return index, ratio


def pipeline(ref_frames, qry_frames, ds=10):
    """uint8 [N, H, W] reference and [M, H, W] query frames -> int64 [M] index."""
    ref_t = patch_normalise(ref_frames)
    qry_t = patch_normalise(qry_frames)
    D = difference_matrix(ref_t, qry_t)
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
    D = difference_matrix(rt, qt)
    t2 = time.perf_counter()
    DD = enhance(D)
    t3 = time.perf_counter()
    idx, _ = search(DD)
    t4 = time.perf_counter()
    print(f"N=M={n}: patch {t1 - t0:.2f}s  sad {t2 - t1:.2f}s  enhance {t3 - t2:.2f}s  "
          f"search {t4 - t3:.2f}s  total {t4 - t0:.2f}s")
    valid = idx >= 0
    q = np.arange(n)
    print(f"within +-2: {np.mean(np.abs(idx[valid] - q[valid]) <= 2):.4f} of {valid.sum()} queries")
