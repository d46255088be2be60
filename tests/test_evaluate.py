"""Metrics of seqslam_rs.evaluate against hand-computed cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

import seqslam_rs as s
from seqslam_rs import evaluate as ev
from seqslam_rs import groundtruth as G
from seqslam_rs.params import Params
from seqslam_rs.result import MatchResult


def _result(idx, score, ratio=None, n_reference=10, params=None):
    idx = np.asarray(idx, dtype=np.int64)
    score = np.asarray(score, dtype=np.float32)
    m = idx.shape[0]
    return MatchResult(
        reference_index=idx,
        velocity=np.where(idx >= 0, 1.0, np.nan).astype(np.float32),
        score=score,
        ratio=np.asarray(score if ratio is None else ratio, dtype=np.float32),
        matched=np.zeros(m, dtype=bool),
        params=params or Params(),
        n_reference=n_reference,
    )


# Six queries, each with one correct reference (query q <-> reference q):
#   q0 -> 0 correct, score 0.1     q3 -> 3 correct, 0.4
#   q1 -> 5 wrong (error 4), 0.2   q4 -> no match (too close to the start)
#   q2 -> 2 correct, 0.3           q5 -> 9 wrong (error 4), 0.5
IDX = [0, 5, 2, 3, -1, 9]
SCORE = [0.1, 0.2, 0.3, 0.4, np.nan, 0.5]


@pytest.fixture
def case():
    gt = G.from_lists([[q] for q in range(6)], 10)
    return _result(IDX, SCORE), gt


def test_hand_pr_curve(case):
    r, gt = case
    c = ev.precision_recall(r, gt, position="reported")
    # accept nothing, then 0.1 (T), 0.2 (F), 0.3 (T), 0.4 (T), 0.5 (F)
    np.testing.assert_allclose(c.recall, [0, 1 / 6, 1 / 6, 2 / 6, 3 / 6, 3 / 6])
    np.testing.assert_allclose(c.precision, [1, 1, 1 / 2, 2 / 3, 3 / 4, 3 / 5])
    np.testing.assert_array_equal(c.accepted, [0, 1, 2, 3, 4, 5])
    np.testing.assert_array_equal(c.true_positives, [0, 1, 1, 2, 3, 3])
    assert c.denominator == 6 and c.statistic == "score"
    # trapezoids: 1/6 * 1 + 0 + 1/6 * (1/2 + 2/3) / 2 + 1/6 * (2/3 + 3/4) / 2 + 0 = 55/144
    assert c.auc() == pytest.approx(55 / 144)
    assert ev.auc(c) == pytest.approx(55 / 144)


def test_hand_operating_points(case):
    r, gt = case
    c = ev.precision_recall(r, gt, position="reported")
    p100 = ev.recall_at_precision(c, 1.0)
    assert p100.recall == pytest.approx(1 / 6) and p100.n_accepted == 1
    assert p100.threshold == pytest.approx(0.15)  # between 0.1 and 0.2
    # F1 per point: 2/7, 1/4, 4/9, 3/5, 6/11 -> the best is 0.4 (threshold 0.45)
    np.testing.assert_allclose(c.f1[1:], [2 / 7, 1 / 4, 4 / 9, 3 / 5, 6 / 11])
    b = ev.best_f1(c)
    assert b.f1 == pytest.approx(0.6) and b.precision == pytest.approx(0.75)
    assert b.recall == pytest.approx(0.5) and b.threshold == pytest.approx(0.45)
    # the threshold reproduces the accepted set with a strict "<"
    acc = np.nan_to_num(np.asarray(SCORE), nan=np.inf) < b.threshold
    assert acc.sum() == b.n_accepted == 4
    assert ev.max_achievable_recall(r, gt) == pytest.approx(5 / 6)
    assert ev.recall_at_precision(c, 0.7).recall == pytest.approx(0.5)


def test_hand_max_recall_without_large_errors(case):
    r, gt = case
    err = ev.localisation_error(r, gt)
    np.testing.assert_array_equal(err[[0, 1, 2, 3, 5]], [0, 4, 0, 0, 4])
    assert math.isnan(err[4])
    vals = np.asarray(SCORE)
    # "large" = more than 3 frames: stop before q1 (score 0.2, error 4)
    p = ev.max_recall_without_large_errors(vals, err, 6, 3.0)
    assert p.n_accepted == 1 and p.recall == pytest.approx(1 / 6)
    assert p.mean_error == 0 and p.max_error == 0 and p.threshold == pytest.approx(0.15)
    # "large" = more than 4 frames: nothing is large, all five matches accepted
    ok = err <= 0
    p = ev.max_recall_without_large_errors(vals, err, 6, 4.0, correct=ok, metres_per_frame=2.5)
    assert p.n_accepted == 5 and p.recall == pytest.approx(5 / 6)
    assert p.mean_error == pytest.approx(8 / 5) and p.max_error == 4
    assert p.mean_error_m == pytest.approx(4.0) and p.max_error_m == pytest.approx(10.0)
    assert p.n_correct == 3 and p.precision == pytest.approx(3 / 5)
    # a large error first: nothing accepted
    p = ev.max_recall_without_large_errors([0.1, 0.2], [9.0, 0.0], 2, 1.0)
    assert p.n_accepted == 0 and p.recall == 0 and math.isnan(p.mean_error)


def test_evaluate_gathers_everything(case):
    r, gt = case
    e = ev.evaluate(r, gt, tolerance=0, large_error=4, position="reported")
    assert e.auc == pytest.approx(55 / 144)
    assert e.recall_at_100p.recall == pytest.approx(1 / 6)
    assert e.best_f1.f1 == pytest.approx(0.6)
    assert e.no_large_errors.recall == pytest.approx(5 / 6)
    assert e.max_achievable_recall == pytest.approx(5 / 6)
    assert e.accept_all.recall == pytest.approx(0.5) and e.n_matched == 5
    np.testing.assert_array_equal(e.correct, [True, False, True, True, False, False])
    np.testing.assert_array_equal(e.offset[[0, 1, 5]], [0, 4, 4])
    d = e.to_dict()
    assert d["curve"]["values"][0] is None and len(d["curve"]["recall"]) == 6
    assert d["recall_at_100p"]["recall"] == pytest.approx(1 / 6)
    # tolerance 4 makes every match correct
    e4 = ev.evaluate(r, gt, tolerance=4, position="reported")
    assert e4.recall_at_100p.recall == pytest.approx(5 / 6)
    assert e4.auc == pytest.approx(5 / 6)


def test_ratio_statistic_and_ties():
    gt = G.from_lists([[0], [1], [2], [3]], 10)
    # ratios 0.2, 0.2 (tied: one correct, one wrong), 0.5, 0.7
    r = _result([0, 7, 2, 3], [9, 9, 9, 9], ratio=[0.2, 0.2, 0.5, 0.7])
    c = ev.precision_recall(r, gt, statistic="ratio", position="reported")
    np.testing.assert_array_equal(c.accepted, [0, 2, 3, 4])  # tied values accepted together
    np.testing.assert_allclose(c.precision, [1, 1 / 2, 2 / 3, 3 / 4])
    assert ev.recall_at_precision(c).recall == 0
    assert c.threshold(1) == pytest.approx(0.35) and c.threshold(3) > c.values[3]


def test_denominator_all_vs_with_truth():
    # q2 has no truth: its accepted match is a false positive; it counts only in "all"
    gt = G.from_lists([[0], [1], None, [3]], 10)
    r = _result([0, 1, 5, -1], [0.1, 0.2, 0.3, np.nan])
    cw = ev.precision_recall(r, gt, position="reported", denominator="with_truth")
    ca = ev.precision_recall(r, gt, position="reported", denominator="all")
    assert cw.denominator == 3 and ca.denominator == 4
    assert cw.recall[-1] == pytest.approx(2 / 3) and ca.recall[-1] == pytest.approx(2 / 4)
    assert cw.precision[-1] == pytest.approx(2 / 3)
    assert ev.max_achievable_recall(r, gt, "with_truth") == pytest.approx(2 / 3)
    assert ev.max_achievable_recall(r, gt, "all") == pytest.approx(2 / 4)
    e = ev.evaluate(r, gt, position="reported", large_error=10)
    assert e.no_large_errors.n_accepted == 2  # the query without truth is a large error
    with pytest.raises(ValueError, match="denominator"):
        ev.precision_recall(r, gt, denominator="some")


def test_signed_offsets_match_groundtruth_nearest():
    rng = np.random.default_rng(3)
    lists = [sorted(rng.choice(40, size=rng.integers(0, 4), replace=False).tolist()) for _ in range(30)]
    gt = G.from_lists(lists, 40)
    q = rng.integers(0, 30, 500)
    r = rng.integers(0, 40, 500)
    off = ev.signed_offsets(gt, q, r)
    for qi, ri, o in zip(q, r, off, strict=True):
        assert abs(o) == gt.nearest(int(qi), int(ri))
    # ties go to the lower reference (positive offset); no match -> NaN
    g2 = G.from_lists([[2, 6]], 10)
    assert ev.signed_offsets(g2, [0, 0, 0, 0], [4, 1, 9, -1]).tolist()[:3] == [2.0, -1.0, 3.0]
    assert math.isnan(ev.signed_offsets(g2, [0], [-1])[0])


def test_metres_and_tolerance_in_metres(case):
    r, _ = case
    gt = G.from_lists([[q] for q in range(6)], 10, metres_per_frame=2.0)
    np.testing.assert_array_equal(ev.localisation_error(r, gt, metres=True)[[0, 1]], [0.0, 8.0])
    ok = ev.correct_matches(r, gt, tolerance_m=8.0)
    np.testing.assert_array_equal(ok, [True, True, True, True, False, True])
    with pytest.raises(ValueError, match="metres_per_frame"):
        ev.localisation_error(r, G.from_lists([[q] for q in range(6)], 10), metres=True)


# Uneven spacing: reference frames 1 m and 19 m apart in turn (mean 9 m), the queries at
# the positions of references 0..5, truth q <-> q (radius 0.5 m).
UNEVEN_X = np.array([0, 1, 20, 21, 40, 41, 60, 61, 80, 81], dtype=np.float64)


@pytest.fixture
def uneven():
    ref = np.column_stack([UNEVEN_X, np.zeros(10)])
    gt = G.from_positions(ref, ref[:6], radius=0.5)
    assert [r.tolist() for r in gt.references] == [[q] for q in range(6)]
    return _result([0, 5, 2, 3, -1, 8], SCORE), gt


def test_metres_from_positions_not_mean_spacing(uneven):
    r, gt = uneven
    # q1 matched 5: |41 - 1| = 40 m (4 frames x 9 m would say 36); q5 matched 8: |80 - 41|
    err_m = ev.localisation_error(r, gt, metres=True)
    np.testing.assert_array_equal(err_m[[0, 1, 2, 3, 5]], [0.0, 40.0, 0.0, 0.0, 39.0])
    assert math.isnan(err_m[4])
    # metres_per_frame is not used when there are positions
    np.testing.assert_array_equal(
        ev.localisation_error(r, gt, metres=True, metres_per_frame=9.0), err_m, strict=True
    )
    np.testing.assert_array_equal(ev.localisation_error(r, gt)[[1, 5]], [4.0, 3.0])  # frames
    ok = ev.correct_matches(r, gt, tolerance_m=39.5)
    np.testing.assert_array_equal(ok, [True, False, True, True, False, True])
    # the same truth without positions: the mean-spacing approximation
    flat = G.GroundTruth(gt.references, 10, metres_per_frame=9.0)
    np.testing.assert_array_equal(ev.localisation_error(r, flat, metres=True)[[1, 5]], [36.0, 27.0])
    np.testing.assert_array_equal(
        ev.correct_matches(r, flat, tolerance_m=39.5), [True, True, True, True, False, True]
    )


def test_metres_from_positions_no_truth_is_inf():
    ref = np.column_stack([UNEVEN_X, np.zeros(10)])
    qry = np.array([[0.0, 0.0], [0.0, 500.0]])  # query 1 is far from the route
    gt = G.from_positions(ref, qry, 25.0)
    e = ev.localisation_error(np.array([0, 0]), gt, metres=True)
    assert e[0] == 0.0 and e[1] == math.inf
    assert ev.correct_matches(np.array([0, 0]), gt, tolerance_m=1e6).tolist() == [True, False]


def test_evaluate_mean_and_max_metres_from_positions(uneven):
    r, gt = uneven
    e = ev.evaluate(r, gt, large_error=4, metres_per_frame=9.0)
    assert e.metres_from_positions and e.summary()["metres_from_positions"] is True
    nle = e.no_large_errors
    # every match accepted (errors 0, 4, 0, 0, 3 frames <= 4): metres 0, 40, 0, 0, 39
    assert nle.n_accepted == 5 and nle.mean_error == pytest.approx(7 / 5)
    assert nle.mean_error_m == pytest.approx(79 / 5) and nle.max_error_m == 40.0
    np.testing.assert_array_equal(e.error_m, ev.localisation_error(r, gt, metres=True))
    np.testing.assert_array_equal(e.correct, [True, False, True, True, False, False])
    # without positions the summary says so and uses frames x metres_per_frame
    flat = ev.evaluate(r, G.GroundTruth(gt.references, 10), large_error=4, metres_per_frame=9.0)
    assert not flat.metres_from_positions
    assert flat.no_large_errors.mean_error_m == pytest.approx(7 / 5 * 9.0)
    assert flat.no_large_errors.max_error_m == 36.0
    none = ev.evaluate(r, G.GroundTruth(gt.references, 10), large_error=4)
    assert none.error_m is None and none.no_large_errors.mean_error_m is None


@pytest.mark.parametrize("seed", range(4))
def test_tolerance_m_at_the_radius_is_the_truth(seed):
    rng = np.random.default_rng(seed)
    # integer positions: many pairs exactly at the radius
    ref = rng.integers(-40, 40, (80, 2)).astype(np.float64)
    qry = rng.integers(-40, 40, (50, 2)).astype(np.float64)
    gt = G.from_positions(ref, qry, radius=10.0)
    idx = rng.integers(-1, 80, 50)
    want = [i >= 0 and gt.is_correct(q, int(i)) for q, i in enumerate(idx)]
    np.testing.assert_array_equal(ev.correct_matches(idx, gt, tolerance_m=10.0), want)
    np.testing.assert_array_equal(ev.correct_matches(idx, gt, tolerance=0), want)


def test_centre_metres_from_positions():
    # the query drives the same route in a lane 3 m to the side: identical images, so
    # every match is exact and its error in metres is the lane offset, at the centre too
    frames = _route()
    step = np.where(np.arange(60) % 2, 1.0, 19.0)
    ref = np.column_stack([np.cumsum(step), np.zeros(60)])
    gt = G.from_positions(ref, ref + [0.0, 3.0], radius=5.0)
    for preset in ("paper", "openseqslam"):
        r = s.match(frames, frames, preset)
        ok = r.reference_index >= 0
        assert ok.sum() > 40
        for where in ("reported", "centre"):
            e = ev.localisation_error(r, gt, where, metres=True)
            np.testing.assert_allclose(e[ok], 3.0)
            assert np.isnan(e[~ok]).all()


def _route(n=60, seed=0):
    rng = np.random.default_rng(seed)
    return rng.integers(0, 256, (n, 16, 32), dtype=np.uint8)


@pytest.mark.parametrize("preset", ["paper", "openseqslam"])
def test_centre_error_and_offset(preset):
    ref = _route()
    r = s.match(ref, ref, preset)
    gt = G.aligned(60, 60)
    ok = r.reference_index >= 0
    assert np.all(ev.localisation_error(r, gt, "centre")[ok] == 0)
    # truth shifted by +2 reference frames: every match is 2 frames behind it
    g2 = G.aligned(60, 60, offset=2)
    off = ev.match_offsets(r, g2, "centre")
    fin = np.isfinite(off)
    assert fin.sum() > 40 and np.all(off[fin] == -2)


def test_sequence_scores_agree_with_the_core_search():
    rng = np.random.default_rng(5)
    d = rng.normal(size=(50, 40)).astype(np.float32)
    for p in (Params(), Params(window="centred", ds=7), Params.preset("openseqslam"),
              Params(ds=9, ds_min=3), Params.preset("robust")):
        sc = ev.sequence_scores(d, p)
        r = s.search(d, p)
        rep = s.trajectories(p)["report_offset"]
        ok = r.reference_index >= 0
        np.testing.assert_array_equal(np.argmin(sc, axis=0)[ok], r.reference_index[ok] - rep)
        np.testing.assert_allclose(sc.min(axis=0)[ok], r.score[ok], rtol=1e-5, atol=1e-5)
        assert np.isinf(sc[:, ~ok]).all()


def test_recall_at_k_hand_matrix():
    # 5 references x 3 queries; truth q -> q
    m = np.array(
        [
            [0.0, 0.5, 0.9],
            [0.2, 0.0, 0.1],
            [0.1, 0.3, 0.4],
            [0.9, 0.9, 0.2],
            [0.8, 0.1, 0.0],
        ],
        dtype=np.float32,
    )
    gt = G.from_lists([[0], [1], [2]], 5)
    # ranks of the truth: q0 rank 1, q1 rank 1 (tie with nothing), q2: 0.4 is 4th (tolerance 0: exact)
    assert ev.recall_at_k(m, gt, (1, 2, 3, 4), tolerance=0) == {1: 2 / 3, 2: 2 / 3, 3: 2 / 3, 4: 1.0}
    np.testing.assert_array_equal(ev.frame_ranks(m, gt, tolerance=0), [1, 1, 4])
    np.testing.assert_array_equal(ev.top_k_indices(m, 2)[:, 2], [4, 1])
    # with exclusion 1, the second pick of q2 cannot be row 3 (next to row 4): it is row 1
    np.testing.assert_array_equal(ev.top_k_indices(m, 2, exclude=1)[:, 2], [4, 1])
    # q0: row 0, then row 2 (row 1 is excluded), then row 4, then nothing is left
    np.testing.assert_array_equal(ev.top_k_indices(m, 4, exclude=1)[:, 0], [0, 2, 4, -1])
    # tolerance 1: row 1 is within one frame of q2's truth
    assert ev.recall_at_k(m, gt, (2,), tolerance=1) == {2: 1.0}


def test_sequence_recall_at_1_is_the_accept_all_recall():
    ref = _route(80, 1)
    qry = np.clip(ref.astype(int) + np.random.default_rng(2).integers(-60, 60, ref.shape), 0, 255)
    r = s.match(ref, qry.astype(np.uint8), keep_matrices=True)
    gt = G.aligned(80, 80)
    e = ev.evaluate(r, gt, tolerance=1, ks=(1, 3))
    assert e.recall_at_k[1] == pytest.approx(e.accept_all.recall)
    assert e.recall_at_k[3] >= e.recall_at_k[1]
    assert set(e.recall_at_k_single) == {1, 3}


def test_known_rank_histogram_and_summary():
    ranks = np.array([1, 1, 2, 5, 10, 0, 3])  # 0 = no truth
    counts, edges = ev.rank_histogram(ranks, 10, bins=5)
    np.testing.assert_array_equal(counts, [3, 1, 1, 0, 1])  # [1,2], [3,4], [5,6], [7,8], [9,10]
    np.testing.assert_allclose(edges, [0.5, 2.5, 4.5, 6.5, 8.5, 10.5])
    rk, frac = ev.cumulative_ranks(ranks, 10)
    np.testing.assert_allclose(frac[[0, 1, 2, 4, 9]], [2 / 6, 3 / 6, 4 / 6, 5 / 6, 1.0])
    assert rk[0] == 1 and rk[-1] == 10
    sm = ev.rank_summary(ranks, 10, fractions=(0.1, 0.2, 0.5))
    assert sm["n_queries"] == 6 and sm["pct_rank1"] == pytest.approx(100 * 2 / 6)
    assert sm["pct_within"] == pytest.approx({"10%": 100 * 2 / 6, "20%": 100 * 3 / 6, "50%": 100 * 5 / 6})
    assert sm["median_rank"] == 2.5


def test_frame_matching_analysis_four_conditions():
    ref = _route(30, 7)
    qry = np.clip(ref.astype(np.int32) // 2 + 40, 0, 255).astype(np.uint8)  # darker, same places
    gt = G.aligned(30, 30)
    fm = ev.frame_matching_analysis(ref, qry, gt, keep_matrices=True)
    assert set(fm.ranks) == set(ev.RANK_CONDITIONS)
    # patch normalisation removes the gain/offset change: every query is rank 1
    assert (fm.ranks["patch"] == 1).all()
    assert fm.summary["patch"]["pct_rank1"] == 100.0
    assert fm.matrices["raw"].shape == (30, 30)
    np.testing.assert_allclose(
        fm.matrices["raw"][0, 1], np.abs(ref[0] / 255.0 - qry[1] / 255.0).mean(), rtol=1e-5
    )
    d = fm.to_dict(bins=10)
    assert sum(d["histograms"]["patch"]["counts"]) == 30


def test_correct_mask_dilation():
    gt = G.from_lists([[2], [], [0]], 6)
    m = ev.correct_mask(gt, 1)
    np.testing.assert_array_equal(np.flatnonzero(m[:, 0]), [1, 2, 3])
    assert not m[:, 1].any()
    np.testing.assert_array_equal(np.flatnonzero(m[:, 2]), [0, 1])


def test_nordland_summer_winter(nordland):
    summer, winter = nordland
    r = s.match(summer, winter, keep_matrices=True)
    gt = G.aligned(len(summer), len(winter))
    e = ev.evaluate(r, gt, tolerance=2, ks=(1, 5))
    assert e.max_achievable_recall == pytest.approx((3576 - 9) / 3576)
    assert e.recall_at_k[1] == pytest.approx(e.accept_all.recall)
    assert 0.5 < e.auc < e.max_achievable_recall
    assert e.recall_at_100p.precision == 1.0 and e.recall_at_100p.recall > 0.3


def test_one_default_tolerance():
    # 2 frames for truth given as indices, 0 for truth from positions (the radius is one)
    idx = np.array([0, 3, 6, 9])
    gt = G.aligned(12, 4, velocity=2.0)  # query q is reference 2q: errors 0, 1, 2, 3
    assert ev.DEFAULT_TOLERANCE == 2 and ev.resolve_tolerance(positions=gt.has_positions) == 2
    np.testing.assert_array_equal(ev.correct_matches(idx, gt), [True, True, True, False])
    np.testing.assert_array_equal(ev.correct_matches(idx, gt, tolerance=0), [True, False, False, False])
    xy = np.column_stack([np.arange(12.0) * 10, np.zeros(12)])
    gp = G.from_positions(xy, xy[::2][:4], radius=5.0)  # 10 m per reference frame
    assert ev.resolve_tolerance(positions=gp.has_positions) == 0
    np.testing.assert_array_equal(ev.correct_matches(idx, gp), [True, False, False, False])
    with pytest.raises(ValueError, match="tolerance"):
        ev.resolve_tolerance(-1, gt.has_positions)


def test_large_errors_in_metres():
    # reference frames 10 m apart, but frame 5 -> 6 is a 100 m gap: a one-frame error
    # there is small in frames and large in metres
    xs = np.array([0, 10, 20, 30, 40, 50, 150, 160, 170, 180], dtype=float)
    xy = np.column_stack([xs, np.zeros(10)])
    gt = G.from_positions(xy, xy, radius=1.0)
    idx = np.arange(10)
    idx[6] = 5  # 100 m off, 1 frame off
    vals = np.linspace(-2, -1, 10)  # query 6 is the 7th most confident
    err = ev.localisation_error(idx, gt)
    err_m = ev.localisation_error(idx, gt, metres=True)
    frames = ev.max_recall_without_large_errors(vals, err, 10, 1.0, errors_m=err_m)
    metres = ev.max_recall_without_large_errors(vals, err, 10, 1.0, errors_m=err_m, large_error_m=50.0)
    assert frames.n_accepted == 10 and frames.max_error == 1.0
    assert metres.n_accepted == 6 and metres.max_error_m == 0.0
    with pytest.raises(ValueError, match="large_error_m needs errors_m"):
        ev.max_recall_without_large_errors(vals, err, 10, 1.0, large_error_m=50.0)


def test_centre_of_a_shortened_sequence_is_the_centre_of_its_visited_cells():
    # ds_min: query j < ds - 1 visits queries 0 .. j; its centre pair lies among them.
    rng = np.random.default_rng(2)
    ref = rng.integers(0, 256, (60, 16, 32), dtype=np.uint8)
    p = Params.preset("robust", ds=12, ds_min=3)
    r = s.match(ref, ref, params=p)
    err = ev.localisation_error(r, G.aligned(60, 60), position="centre")
    assert (r.reference_index[2:] >= 0).all()
    np.testing.assert_array_equal(err[2:], 0.0)
    assert np.isnan(err[:2]).all()
