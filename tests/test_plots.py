"""Every figure function returns a Figure with the expected axes, on tiny data."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("matplotlib")
import matplotlib  # noqa: E402

matplotlib.use("Agg")
from matplotlib.figure import Figure  # noqa: E402

import seqslam_rs as s  # noqa: E402
from seqslam_rs import evaluate as ev  # noqa: E402
from seqslam_rs import groundtruth as G  # noqa: E402
from seqslam_rs import plots  # noqa: E402


@pytest.fixture(scope="module")
def tiny():
    rng = np.random.default_rng(0)
    ref = rng.integers(0, 256, (40, 16, 32), dtype=np.uint8)
    qry = np.clip(ref.astype(int) + rng.integers(-40, 40, ref.shape), 0, 255).astype(np.uint8)
    r = s.match(ref, qry, keep_matrices=True)
    gt = G.aligned(40, 40)
    return ref, qry, r, gt


def _visible(fig):
    return [a for a in fig.axes if a.get_visible() and a.get_label() != "<colorbar>"]


def _data_axes(fig):
    return [a for a in _visible(fig) if a.get_xlabel() or a.get_title()]


def test_difference_matrix_raw_and_normalised(tiny, tmp_path):
    _, _, r, gt = tiny
    fig = plots.plot_difference_matrix(r.difference, r.normalised, r, gt=gt, title="t")
    assert isinstance(fig, Figure)
    axes = _data_axes(fig)
    assert len(axes) == 2
    for ax in axes:
        assert "query" in ax.get_xlabel() and "reference" in ax.get_ylabel()
        assert len(ax.images) == 1
        assert ax.images[0].get_array().shape == (40, 40)  # [N, M]: queries along x
    assert [a.get_title() for a in axes] == ["raw difference", "normalised"]
    p = plots.save(fig, tmp_path / "m.png")
    assert (tmp_path / "m.png").stat().st_size > 1000 and p.endswith("m.png")
    one = plots.plot_difference_matrix(None, r.normalised)
    assert len(_data_axes(one)) == 1
    with pytest.raises(ValueError):
        plots.plot_difference_matrix(None, None)


def test_difference_matrix_orientation_non_square():
    m = np.arange(12, dtype=np.float32).reshape(4, 3)  # 4 references, 3 queries
    fig = plots.plot_difference_matrix(m, result=np.array([0, -1, 3]))
    ax = _data_axes(fig)[0]
    assert ax.get_xlim() == (-0.5, 2.5) and ax.get_ylim() == (-0.5, 3.5)


def test_matches_with_zoom_and_series(tiny):
    _, _, r, gt = tiny
    fig = plots.plot_matches(r, gt, tolerance=1, zoom=(10, 20), title="m")
    axes = _data_axes(fig)
    assert len(axes) == 2 and axes[1].get_xlim() == (9.5, 20.5)
    assert "query" in axes[0].get_xlabel() and "reference" in axes[0].get_ylabel()
    labels = [t.get_text() for t in axes[0].get_legend().get_texts()]
    assert "accepted, correct" in labels and any("ground truth" in t for t in labels)
    fig2 = plots.plot_matches(
        {"a": r.reference_index, "b": r.reference_index - 2},
        x={"a": np.arange(40) + 0.5, "b": np.arange(40.0)},
        xlabel="time",
    )
    ax = _data_axes(fig2)[0]
    assert ax.get_xlabel() == "time"
    assert {t.get_text() for t in ax.get_legend().get_texts()} >= {"a", "b"}


def test_pr_curves_on_one_axes(tiny):
    _, _, r, gt = tiny
    e = ev.evaluate(r, gt, tolerance=1)
    c2 = ev.precision_recall(r, gt, statistic="ratio")
    fig = plots.plot_pr_curves({"score": e.curve, "ratio": c2}, points={"score": e.recall_at_100p})
    axes = _data_axes(fig)
    assert len(axes) == 1
    ax = axes[0]
    assert ax.get_xlabel().startswith("recall") and ax.get_ylabel() == "precision"
    assert len([t for t in ax.get_legend().get_texts()]) == 2
    assert "AUC" in ax.get_legend().get_texts()[0].get_text()
    assert isinstance(plots.plot_pr_curves(e.curve), Figure)


def test_rank_histograms_and_cumulative(tiny):
    ref, qry, _, gt = tiny
    fm = ev.frame_matching_analysis(ref, qry, gt)
    fig = plots.plot_rank_histograms(fm, 40, bins=8)
    axes = _data_axes(fig)
    assert len(axes) == 4
    assert all("rank" in a.get_xlabel() for a in axes)
    assert sum(p.get_height() for p in axes[0].patches) == 40
    fig = plots.plot_cumulative_ranks(fm, 40)
    ax = _data_axes(fig)[0]
    assert len(ax.lines) == 4 and ax.get_ylim()[1] > 100
    fig = plots.plot_cumulative_ranks({"x": fm.ranks["raw"]}, 40, percent_of_references=False, log=True)
    assert _data_axes(fig)[0].get_xscale() == "log"
    one = plots.plot_rank_histograms(fm.ranks["raw"], 40)
    assert len(_data_axes(one)) == 1


def test_frame_pairs(tiny):
    ref, qry, _, _ = tiny
    fig = plots.plot_frame_pairs(qry, ref, [(3, 3), (10, 11)], labels=["a", "b"])
    axes = _visible(fig)
    assert len(axes) == 8
    assert axes[0].get_title() == "query" and axes[3].get_title() == "reference, patch-normalised"
    assert axes[0].images[0].get_array().shape == (16, 32)
    with pytest.raises(ValueError):
        plots.plot_frame_pairs(qry, ref, [])


def test_sweep_numeric_and_categorical():
    fig = plots.plot_sweep(
        [5, 10, 20],
        {"recall": {"AUC": [0.1, 0.5, None], "R@100P": [0, 0.2, 0.4]}, "error": {"mean": [1, 2, 3]}},
        xlabel="ds",
    )
    axes = _data_axes(fig)
    assert len(axes) == 2 and axes[0].get_xlabel() == "ds" and axes[0].get_ylabel() == "recall"
    assert len(axes[0].lines) == 2
    fig = plots.plot_sweep(["16x8", "64x32"], {"AUC": {"a": [0.2, 0.7]}}, xlabel="size")
    ax = _data_axes(fig)[0]
    assert [t.get_text() for t in ax.get_xticklabels()] == ["16x8", "64x32"]
    with pytest.raises(ValueError):
        plots.plot_sweep([1, 2], {"x": {"a": [1]}}, xlabel="p")


def test_large_matrix_is_block_averaged_on_the_original_axes():
    m = np.random.default_rng(1).random((1300, 700)).astype(np.float32)
    m[:3, :2] = np.inf  # ignored by the block means
    fig = plots.plot_difference_matrix(m, max_pixels=600)
    ax = _data_axes(fig)[0]
    img = ax.images[0].get_array()
    assert img.shape == (434, 350)  # ceil(1300 / 3), 700 / 2
    assert np.isclose(img[1, 1], m[3:6, 2:4].mean())
    assert ax.get_xlim() == (-0.5, 699.5) and ax.get_ylim() == (-0.5, 1299.5)


def test_zoom_keeps_the_lag_visible_despite_a_far_wrong_match():
    from seqslam_rs import groundtruth as G

    idx = np.arange(400) + 3  # a lag of 3 frames
    idx[120] = 390  # one far wrong match inside the zoom
    fig = plots.plot_matches(idx, G.aligned(400, 400), tolerance=1, zoom=(100, 150))
    lo, hi = fig.axes[1].get_ylim()
    assert lo >= 90 and hi <= 220, (lo, hi)  # the band and the lagged matches, not ref 390


def test_pooled_normalised_matrix_has_contrast():
    rng = np.random.default_rng(3)
    z = rng.standard_normal((1800, 1800)).astype(np.float32)
    fig = plots.plot_difference_matrix(None, z, max_pixels=300)
    im = fig.axes[0].images[0]
    lo, hi = im.get_clim()
    assert hi - lo < 1.0  # limits of the 6x6 block means (std 1/6), not of the cells (+-2.3)
