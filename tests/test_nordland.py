"""Real data: Nordland summer (reference) -> winter (query), 3576 frames each, from
../shared/datasets (skipped with a reason when absent). Same index = same place."""

from __future__ import annotations

import numpy as np
import oracle

import seqslam_rs as s
from seqslam_rs.evaluate import correct_matches
from seqslam_rs.groundtruth import aligned


def _correct(index, tol=2):
    """The library's count (-1, no sequence, is never correct), index-aligned truth."""
    return correct_matches(index, aligned(len(index), len(index)), tolerance=tol)


def _recall(index, tol=2):
    return float(_correct(index, tol).mean())


def test_openseqslam_preset_agrees_with_the_numpy_transcription(nordland, nordland_openseqslam_numpy):
    summer, winter = nordland
    got = s.match(summer, winter, "openseqslam", ds=10)
    want = nordland_openseqslam_numpy
    agree = float((got.reference_index == want["reference_index"]).mean())
    assert agree >= 0.999, agree
    both = got.reference_index >= 0
    np.testing.assert_allclose(got.ratio[both], want["ratio"][both], rtol=1e-4, atol=1e-5)
    assert 0.45 < _recall(got.reference_index) < 0.55  # measured 0.4997 (docs/results.md)


def test_paper_preset_recall_and_quantisation(nordland):
    summer, winter = nordland
    q = s.match(summer, winter)
    f = s.match(summer, winter, template_dtype="float32")
    # Quantised (uint8, vpsadbw) and float32 templates agree on the matches: the queries
    # both accept at the default s_m, and the queries the float32 path gets right.
    both = q.matched & f.matched
    assert both.sum() > 2000
    assert (q.reference_index[both] == f.reference_index[both]).mean() >= 0.995
    right = _correct(f.reference_index)
    assert (q.reference_index[right] == f.reference_index[right]).mean() >= 0.995
    # Ambiguous queries (neither right) may flip: all queries agree on ~95% (measured).
    assert (q.reference_index == f.reference_index).mean() > 0.93
    assert _recall(q.reference_index) > 0.68  # measured 0.7106 (docs/results.md)


def test_stages_against_the_oracle_on_real_frames(nordland):
    summer, winter = nordland
    ref, qry = summer[1000:1060], winter[1000:1050]
    for mode in ["paper", "openseqslam"]:
        rt = s.patch_normalise(ref, patch_mode=mode)
        np.testing.assert_array_equal(rt, oracle.patch_normalise(ref, 8, mode, "uint8"))
    rt, qt = s.patch_normalise(ref), s.patch_normalise(qry)
    D = s.difference_matrix(rt, qt)
    np.testing.assert_allclose(D, oracle.difference_matrix(rt, qt, 16.0 * rt.shape[1]), rtol=1e-6)
    DD = s.normalise_neighbourhood(D)
    np.testing.assert_allclose(DD, oracle.normalise_neighbourhood(D.astype(np.float64), 10, "paper"),
                               rtol=1e-4, atol=1e-4)
    p = s.Params()
    got = s.search(DD, p)
    want = oracle.search(DD.astype(np.float64), "trailing", 10, s.trajectories(p)["velocities"], 10)
    np.testing.assert_array_equal(got.reference_index, want["reference_index"])


def test_robust_preset_accuracy(nordland):
    """docs/results/robust.md: AUC 0.896 and recall@1 0.898 (paper preset: 0.703, 0.711),
    +-2 frames, every query, the score swept; asserted with a margin."""
    from seqslam_rs.evaluate import evaluate

    summer, winter = nordland
    r = s.match(summer, winter, "robust")
    e = evaluate(r, aligned(len(summer), len(winter)), tolerance=2, large_error=2,
                 position="centre")
    assert e.auc > 0.88, e.auc
    assert e.accept_all.recall > 0.88, e.accept_all.recall
    assert (r.reference_index[:9] == -1).all() and (r.reference_index[9:] >= 0).all()
