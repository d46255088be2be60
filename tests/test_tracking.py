"""Tracking in the online Localizer (``tracking=True``) against a slow numpy oracle of the
tracking rule, against exhaustive streaming, and on Nordland."""

from __future__ import annotations

import math

import numpy as np
import oracle
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from seqslam_rs import Localizer, Map, Params, _core

LEVELS = _core.simd_levels()


def _route(n, seed=0, h=8, w=16):
    return np.random.default_rng(seed).integers(0, 256, (n, h, w), dtype=np.uint8)


def _noisy(frames, seed=1, amp=30):
    rng = np.random.default_rng(seed)
    return np.clip(frames.astype(int) + rng.integers(-amp, amp, frames.shape), 0, 255).astype(np.uint8)


def _stream(loc, frames):
    out, how = [], []
    for f in frames:
        out.append(loc.step(f))
        how.append(loc.last_search)
    return out, how


def _oracle_tracking(ref, qry, p, margin, full_every, allowed=None):
    """The tracking rule written out on the oracle's whole normalised matrix: per frame,
    the predicted anchor range moves by the slowest and fastest velocity searched
    (``allowed``: the velocities of an odometry hint, the same every frame); a tracked frame
    selects over the window's anchors only and is kept when accepted and not on an edge of
    the window (unless that edge is an end of the map); otherwise the frame is searched in
    full. Returns ``(reference_index, score, ratio, matched, search)`` per frame (``None``
    before a full sequence)."""
    tr, tq = (oracle.patch_normalise(x, p.patch_size, "paper", p.template_dtype) for x in (ref, qry))
    divisor = (16 if p.template_dtype == "uint8" else 1) * tr.shape[1]
    dd = oracle.normalise_neighbourhood(oracle.difference_matrix(tr, tq, divisor), p.r_window,
                                        "paper", p.eps)
    vs = _core.trajectories(p.compiled)["velocities"]
    if allowed is not None:
        vs = [v for v, a in zip(vs, allowed, strict=True) if a]
    n, m, h = dd.shape[0], dd.shape[1], p.r_exclude // 2
    floor = -math.sqrt(2 * (p.r_window // 2))

    def select(best, a0, a1):
        window = best[a0:a1]
        if not np.isfinite(window).any():
            return None
        a = a0 + int(np.argmin(window))
        far = [best[b] for b in range(a0, a1) if abs(b - a) > h]
        second = min(far, default=math.inf)
        ratio = 0.0 if second == math.inf else (best[a] - floor) / (second - floor)
        return a, float(best[a]), ratio, bool(best[a] < p.threshold)

    out, pred, since = [], None, 0
    for j in range(m):
        if j < p.ds - 1:
            out.append(None)
            continue
        best = oracle.anchor_scores(dd, "trailing", p.ds, vs, j, "mean")[0]
        if pred is not None:
            pred = (pred[0] + min(vs), pred[1] + max(vs))
        got = None
        if pred is not None and since < full_every:
            a0 = int(min(max(math.floor(pred[0]) - margin, 0), n))
            a1 = int(min(max(math.ceil(pred[1]) + margin + 1, 0), n))
            sel = select(best, a0, a1) if a0 < a1 else None
            if sel and sel[3] and (a0 == 0 or sel[0] > a0) and (a1 == n or sel[0] + 1 < a1):
                got, since, pred = (*sel, "tracked"), since + 1, (sel[0], sel[0])
        if got is None:
            sel = select(best, 0, n)
            since = 0
            pred = (sel[0], sel[0]) if sel and sel[3] else None
            got = (*sel, "full") if sel else (-1, math.nan, math.nan, False, "full")
        out.append(got)
    return out


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(n=st.integers(12, 45), m=st.integers(6, 30), ds=st.integers(2, 6),
       start=st.integers(0, 10), margin=st.integers(0, 8), full_every=st.integers(1, 12),
       dtype=st.sampled_from(["uint8", "float32"]), hint=st.sampled_from([None, 0.85, 1.0, 1.2]),
       seed=st.integers(0, 2**16))
def test_tracking_equals_the_oracle_of_the_rule(n, m, ds, start, margin, full_every, dtype, hint,
                                                seed):
    ref = _route(n, seed)
    # A revisit of ref[start:] at speed 1 (wrapping), then unseen frames.
    idx = (start + np.arange(m)) % n
    qry = _noisy(ref[idx], seed + 1)
    qry[2 * m // 3:] = _route(m - 2 * m // 3, seed + 2)
    p = Params(template_dtype=dtype, ds=ds, vmin=0.8, vmax=1.2, vstep=0.1, threshold=-1.0)
    loc = Localizer(Map.from_frames(ref, p), params=p, tracking=True, track_margin=margin,
                    full_every=full_every)
    allowed = None
    if hint is not None:  # the documented rule: within hint_tolerance = 0.1, and the nearest
        v = np.asarray(_core.trajectories(p.compiled)["velocities"])
        allowed = np.abs(v - hint) <= 0.1 * hint
        allowed[np.argmin(np.abs(v - hint))] = True
    want = _oracle_tracking(ref, qry, p, margin, full_every, allowed)
    got, how = [], []
    for f in qry:
        got.append(loc.step(f, velocity_hint=hint))
        how.append(loc.last_search)
    for j, (g, w, hw) in enumerate(zip(got, want, how)):
        if w is None:
            assert g is None
            continue
        assert (g.reference_index, g.matched, hw) == (w[0], w[3], w[4]), j
        if w[0] >= 0:
            np.testing.assert_allclose([g.score, g.ratio], w[1:3], rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("simd", LEVELS)
@pytest.mark.parametrize("dtype", ["uint8", "float32"])
def test_a_window_over_the_whole_map_is_exhaustive_bit_for_bit(simd, dtype):
    # 150 map templates: chunks of 64 anchors with remainders in the vector search.
    ref = _route(150, seed=3)
    qry = _noisy(ref[20:120], seed=4)
    p = Params(template_dtype=dtype, ds=8, simd=simd)
    m = Map.from_frames(ref, p)
    ex = _stream(Localizer(m, params=p), qry)[0]
    tr, how = _stream(Localizer(m, params=p, tracking=True, track_margin=10**6, full_every=10**6), qry)
    assert how.count("tracked") > 50
    for a, b in zip(ex, tr):
        assert a == b


def test_slam_tracking_over_two_drives_follows_the_revisit():
    ref = _route(200, seed=5)
    qry = _noisy(ref[:150], seed=6)
    frames = np.concatenate([ref, qry])
    ex = _stream(Localizer(params=Params(ds=10), r_recent=30), frames)[0]
    tr, how = _stream(Localizer(params=Params(ds=10), r_recent=30, tracking=True), frames)
    assert how[200:].count("tracked") > 100
    same = [a == b if a is None else (a.reference_index, a.matched) == (b.reference_index, b.matched)
            for a, b in zip(ex, tr)]
    assert np.mean(same) >= 0.99


def test_a_shortlist_that_misses_the_place_relocalises():
    # The stream jumps to another part of the map: the tracked window misses it, the
    # tracked match is rejected, and the full search finds the new place.
    ref = _route(300, seed=7)
    qry = _noisy(np.concatenate([ref[10:60], ref[200:260]]), seed=8)
    loc = Localizer(map=Map.from_frames(ref), tracking=True, full_every=10**6)
    out, how = _stream(loc, qry)
    assert "full" in how[50:60]
    assert all(o.reference_index >= 200 and o.matched for o in out[62:])
    assert how[70:].count("tracked") > 30


def test_velocity_hint_narrows_the_window():
    ref = _route(120, seed=9)
    loc = Localizer(map=Map.from_frames(ref), tracking=True, track_margin=0, full_every=10**6)
    out = loc.extend(_noisy(ref[:80], seed=10), velocity_hints=[1.0] * 80)
    assert all(o.reference_index == j for j, o in enumerate(out) if o is not None and j > 20)


def test_bad_tracking_settings():
    m = Map.from_frames(_route(30))
    with pytest.raises(ValueError, match="tracking"):
        Localizer(map=m, tracking="yes")
    with pytest.raises(ValueError, match="track_margin"):
        Localizer(map=m, tracking=True, track_margin=-1)
    with pytest.raises(ValueError, match="full_every"):
        Localizer(map=m, tracking=True, full_every=0)


def _agreement(ex, tr):
    pairs = [(a, b) for a, b in zip(ex, tr) if a is not None]
    return np.mean([(a.reference_index, a.matched) == (b.reference_index, b.matched)
                    for a, b in pairs])


def test_tracking_agrees_with_exhaustive_on_nordland(nordland):
    # Target >= 0.99 of the frames (issue 12); measured 0.994 (docs/benchmarks.md).
    summer, winter = nordland
    m = Map.from_frames(summer)
    ex = _stream(Localizer(map=m), winter)[0]
    tr, how = _stream(Localizer(map=m, tracking=True), winter)
    assert how.count("tracked") > len(winter) // 2
    assert _agreement(ex, tr) >= 0.985


def test_slam_tracking_agrees_with_exhaustive_on_nordland(nordland):
    summer, winter = nordland
    frames = np.concatenate([summer, winter])
    ex = _stream(Localizer(r_recent=50), frames)[0]
    tr, how = _stream(Localizer(r_recent=50, tracking=True), frames)
    assert how.count("tracked") > len(winter) // 2
    assert _agreement(ex, tr) >= 0.985
