"""Figures of SeqSLAM results (matplotlib, headless).

Every function returns a :class:`matplotlib.figure.Figure` built with the object API
(no ``pyplot``, no global state, no display needed): save it with
``fig.savefig("name.png")`` (or :func:`save`). matplotlib (a dependency of the package) is
imported when a function is called, so that ``import seqslam_rs`` stays fast.

Orientation: difference matrices are ``[N_reference, M_query]``; every figure puts the
**query frame on the x axis and the reference frame on the y axis** (reference 0 at the
bottom), and says so in the axis labels.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from .evaluate import RANK_CONDITIONS, OperatingPoint, PRCurve, cumulative_ranks, signed_offsets
from .groundtruth import GroundTruth
from .matching import patch_normalise
from .params import Params
from .result import MatchResult

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = [
    "QUERY_LABEL",
    "REFERENCE_LABEL",
    "save",
    "plot_difference_matrix",
    "plot_matches",
    "plot_pr_curves",
    "plot_rank_histograms",
    "plot_cumulative_ranks",
    "plot_frame_pairs",
    "plot_sweep",
]

#: x-axis label of every matrix-like figure.
QUERY_LABEL = "query frame (column of the [reference, query] matrix)"
#: y-axis label of every matrix-like figure.
REFERENCE_LABEL = "reference frame (row)"


def _figure(figsize: tuple[float, float]) -> Figure:
    try:
        from matplotlib.figure import Figure
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError("seqslam_rs.plots needs matplotlib: pip install matplotlib") from e
    return Figure(figsize=figsize, layout="constrained")


def save(fig: Figure, path: str | os.PathLike, dpi: int = 110) -> str:
    """Writes ``fig`` to ``path`` (format from the extension, e.g. PNG) and returns the path."""
    p = os.fspath(path)
    fig.savefig(p, dpi=dpi)
    return p


def _index_and_mask(x: Any) -> tuple[np.ndarray, np.ndarray | None]:
    """(reference_index [M], accepted mask or None) of a MatchResult or an index array."""
    if isinstance(x, MatchResult):
        return np.asarray(x.reference_index, dtype=np.int64), np.asarray(x.matched, dtype=bool)
    a = np.asarray(x)
    if a.ndim != 1:
        raise ValueError(f"expected a MatchResult or reference indices [M], got shape {a.shape}")
    return a.astype(np.int64), None


def _series(matches: Any) -> dict[str, Any]:
    if isinstance(matches, Mapping):
        if not matches:
            raise ValueError("no matches to plot")
        return dict(matches)
    return {"": matches}


def colour_limits(m: np.ndarray) -> tuple[float, float]:
    """Colour limits of a matrix: its 1st and 99th percentiles of the finite cells."""
    fin = m[np.isfinite(m)]
    if fin.size == 0:
        return 0.0, 1.0
    if fin.size > 2_000_000:  # a subsample is enough for the colour limits
        fin = fin[:: fin.size // 1_000_000]
    lo, hi = np.percentile(fin, [1, 99])
    if hi <= lo:
        hi = lo + 1.0
    return float(lo), float(hi)


def pool_blocks(m: np.ndarray, max_pixels: int) -> np.ndarray:
    """Block means of ``m`` (ignoring non-finite cells) so that no side exceeds ~max_pixels."""
    n, k = m.shape
    fr, fc = max(1, math.ceil(n / max_pixels)), max(1, math.ceil(k / max_pixels))
    if fr == 1 and fc == 1:
        return m
    pad = np.full((math.ceil(n / fr) * fr, math.ceil(k / fc) * fc), np.nan, dtype=np.float32)
    pad[:n, :k] = np.where(np.isfinite(m), m, np.nan)
    blocks = pad.reshape(pad.shape[0] // fr, fr, pad.shape[1] // fc, fc)
    cnt = np.isfinite(blocks).sum(axis=(1, 3))
    tot = np.nansum(blocks, axis=(1, 3))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(cnt > 0, tot / np.maximum(cnt, 1), np.nan).astype(np.float32)


def _truth_band(ax: Axes, gt: GroundTruth, tolerance: float, label: str = "ground truth") -> None:
    refs = gt.references
    q = np.array([i for i, r in enumerate(refs) if r.size], dtype=np.int64)
    if q.size == 0:
        return
    lo = np.array([refs[i][0] for i in q], dtype=np.float64) - tolerance
    hi = np.array([refs[i][-1] for i in q], dtype=np.float64) + tolerance
    # break the band where queries without truth interrupt it
    breaks = np.flatnonzero(np.diff(q) > 1) + 1
    first = True
    for qs, l0, h0 in zip(np.split(q, breaks), np.split(lo, breaks), np.split(hi, breaks), strict=True):
        ax.fill_between(
            qs,
            l0 - 0.5,
            h0 + 0.5,
            color="0.6",
            alpha=0.45,
            linewidth=0,
            label=(f"{label} (± {tolerance:g})" if tolerance else label) if first else None,
        )
        first = False


def plot_difference_matrix(
    difference: np.ndarray | None,
    normalised: np.ndarray | None = None,
    result: MatchResult | np.ndarray | None = None,
    *,
    accepted: np.ndarray | None = None,
    gt: GroundTruth | None = None,
    title: str | None = None,
    cmap: str = "viridis",
    labels: tuple[str, str] = ("accepted match", "rejected match"),
    max_pixels: int = 600,
) -> Figure:
    """The raw and/or neighbourhood-normalised difference matrices ``[N, M]`` side by side,
    with the matches overlaid (queries on x, references on y, reference 0 at the bottom).

    Args:
        difference, normalised: float ``[N, M]`` (either may be None, not both). Colours are
            clipped to the 1st-99th percentile of the finite cells shown (block means when
            pooled); ``+inf`` cells are blank.
        result: a :class:`MatchResult` or reference indices ``[M]`` (-1 = none) to overlay.
        accepted: bool ``[M]`` of accepted matches (default ``result.matched``; every match
            when indices are given); accepted matches are drawn filled, the others hollow.
        gt: optional ground truth drawn as small grey dots.
        labels: legend labels of the filled and hollow markers.
        max_pixels: matrices larger than this along an axis are shown block-averaged
            (``+inf`` cells ignored) to at most about this many pixels, which is all a
            figure can show anyway; the axes keep the original frame indices.
    """
    mats = [(n, m) for n, m in (("raw difference", difference), ("normalised", normalised)) if m is not None]
    if not mats:
        raise ValueError("give a difference and/or a normalised matrix")
    fig = _figure((5.2 * len(mats) + 0.6, 4.8))
    axes = fig.subplots(1, len(mats), squeeze=False)[0]
    idx: np.ndarray | None = None
    acc = np.zeros(0, dtype=bool)
    if result is not None:
        idx, acc0 = _index_and_mask(result)
        if accepted is not None:
            acc = np.asarray(accepted, dtype=bool)
        else:
            acc = acc0 if acc0 is not None else idx >= 0
    for ax, (name, m) in zip(axes, mats, strict=True):
        m = np.asarray(m, dtype=np.float32)
        if m.ndim != 2:
            raise ValueError(f"{name}: expected a matrix [N, M], got shape {m.shape}")
        pooled = pool_blocks(m, max_pixels)
        # Limits of what is shown: block means of z-scores span far less than the cells do,
        # so limits from the cells would paint a pooled normalised matrix in one colour.
        vmin, vmax = colour_limits(pooled)
        shown = np.ma.masked_invalid(pooled)
        im = ax.imshow(
            shown,
            origin="lower",
            aspect="auto",
            cmap=cmap,
            vmin=vmin,
            vmax=vmax,
            interpolation="antialiased",
            extent=(-0.5, m.shape[1] - 0.5, -0.5, m.shape[0] - 0.5),
        )
        fig.colorbar(im, ax=ax, shrink=0.85, label="difference (lower = more similar)")
        if gt is not None:
            pq = gt.pairs()
            ax.plot(pq[:, 0], pq[:, 1], ",", color="tab:cyan", label="ground truth")
        if idx is not None:
            q = np.arange(idx.shape[0])
            v = idx >= 0
            small = idx.shape[0] < 500
            # rejected first, so that the accepted matches stay visible on dense diagonals
            ax.scatter(
                q[v & ~acc],
                idx[v & ~acc],
                s=10 if small else 1.5,
                facecolors="none" if small else "white",
                edgecolors="white",
                linewidths=0.5 if small else 0,
                alpha=1.0 if small else 0.6,
                label=labels[1],
            )
            ax.scatter(
                q[v & acc],
                idx[v & acc],
                s=10 if small else 3,
                c="red",
                marker="o",
                linewidths=0,
                label=labels[0],
            )
            ax.legend(loc="upper left", fontsize=7, markerscale=2)
        ax.set_xlim(-0.5, m.shape[1] - 0.5)
        ax.set_ylim(-0.5, m.shape[0] - 0.5)
        ax.set_title(name)
        ax.set_xlabel(QUERY_LABEL)
        ax.set_ylabel(REFERENCE_LABEL)
    if title:
        fig.suptitle(title)
    return fig


def plot_matches(
    matches: Any,
    gt: GroundTruth | None = None,
    *,
    tolerance: float = 0,
    accepted: Any = None,
    zoom: tuple[int, int] | None = None,
    x: Any = None,
    title: str | None = None,
    show_rejected: bool = True,
    correct: Any = None,
    xlabel: str | None = None,
    ylabel: str | None = None,
) -> Figure:
    """Matched reference frame against query frame, over the ground truth (the paper's
    Figs. 4 and 8), with an optional zoomed view of a query range (Fig. 5: the lag).

    Args:
        matches: a :class:`MatchResult`, reference indices ``[M]`` (-1 = none), or a mapping
            ``label -> either`` to overlay several series (e.g. one per exposure).
        gt: ground truth drawn as a grey band (its lowest to highest correct reference per
            query, widened by ``tolerance``). With a single series and a ground truth,
            accepted matches are coloured correct (green) / wrong (red) by
            ``|error| <= tolerance``.
        accepted: bool ``[M]`` (or a mapping like ``matches``) of the matches to draw as
            accepted (default: ``result.matched``, or every match for index arrays).
        zoom: ``(first, last)`` query range (inclusive) for a second, zoomed panel.
        x: optional x positions per series (``[M]`` or mapping), e.g. source frame numbers;
            default the query index.
        show_rejected: also draw the rejected matches, small and grey.
        xlabel, ylabel: axis labels (default: query frame / reference frame).
        correct: bool ``[M]``, which matches are correct (e.g. ``Evaluation.correct``, which
            may measure the error at the sequence centre); default: the reported pair is
            within ``tolerance`` frames of the ground truth.
    """
    series = _series(matches)
    acc_map = accepted if isinstance(accepted, Mapping) else {k: accepted for k in series}
    x_map = x if isinstance(x, Mapping) else {k: x for k in series}
    ncol = 2 if zoom is not None else 1
    fig = _figure((6.0 * ncol, 4.8))
    axes = fig.subplots(1, ncol, squeeze=False)[0]
    colours = [f"C{i}" for i in range(10)]
    for pi, ax in enumerate(axes):
        if gt is not None:
            _truth_band(ax, gt, tolerance)
        for si, (label, s) in enumerate(series.items()):
            idx, acc0 = _index_and_mask(s)
            acc = acc_map.get(label)
            acc = (acc0 if acc0 is not None else idx >= 0) if acc is None else np.asarray(acc, bool)
            q = np.arange(idx.shape[0]) if x_map.get(label) is None else np.asarray(x_map[label])
            v = idx >= 0
            size = 12 if idx.shape[0] < 400 else 3
            lab = label or "match"
            if len(series) == 1 and gt is not None and x_map.get(label) is None:
                if correct is not None:
                    ok = np.asarray(correct, dtype=bool)
                else:
                    with np.errstate(invalid="ignore"):
                        ok = np.abs(signed_offsets(gt, np.arange(idx.shape[0]), idx)) <= tolerance
                good, bad = v & acc & ok, v & acc & ~ok
                ax.scatter(
                    q[good],
                    idx[good],
                    s=size,
                    c="tab:green",
                    linewidths=0,
                    label="accepted, correct",
                )
                ax.scatter(q[bad], idx[bad], s=size, c="tab:red", linewidths=0, label="accepted, wrong")
            else:
                ax.scatter(q[v & acc], idx[v & acc], s=size, c=colours[si % 10], linewidths=0, label=lab)
            if show_rejected and (v & ~acc).any():
                ax.scatter(
                    q[v & ~acc],
                    idx[v & ~acc],
                    s=max(1, size // 3),
                    c="0.55",
                    linewidths=0,
                    label="rejected" if si == 0 else None,
                )
        if pi == 1 and zoom is not None:
            q0, q1 = float(zoom[0]), float(zoom[1])
            ax.set_xlim(q0 - 0.5, q1 + 0.5)
            ys: list[float] = []
            for label, s in series.items():
                idx = _index_and_mask(s)[0]
                xq = np.arange(idx.shape[0]) if x_map.get(label) is None else np.asarray(x_map[label])
                sel = (xq >= q0) & (xq <= q1) & (idx >= 0)
                ys.extend(idx[sel].tolist())
            truth: list[float] = []
            if gt is not None:
                for r in gt.references[max(int(q0), 0) : int(q1) + 1]:
                    truth.extend(r.tolist())
            if truth:
                # Around the truth, with the matches near it (a lag shows as an offset); a
                # far wrong match would squash the lag into a flat line, so it is left out.
                reach = max(q1 - q0, 10.0)
                near = [y for y in ys if min(truth) - reach <= y <= max(truth) + reach]
                ys = truth + near
            elif ys:
                ys = list(np.percentile(ys, [5, 95]))  # robust to a few outliers
            if ys:
                ax.set_ylim(min(ys) - 2 - tolerance, max(ys) + 2 + tolerance)
            ax.set_title(f"zoom: queries {q0:g}-{q1:g}")
        else:
            ax.set_title("matches over ground truth" if gt is not None else "matches")
        ax.set_xlabel(xlabel or QUERY_LABEL)
        ax.set_ylabel(ylabel or REFERENCE_LABEL)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left", fontsize=7, markerscale=2)
    if zoom is not None:
        axes[0].axvspan(zoom[0] - 0.5, zoom[1] + 0.5, color="gold", alpha=0.2)
    if title:
        fig.suptitle(title)
    return fig


def plot_pr_curves(
    curves: Mapping[str, PRCurve] | PRCurve,
    *,
    points: Mapping[str, OperatingPoint] | None = None,
    title: str | None = None,
) -> Figure:
    """Several precision-recall curves on one axes (recall on x, precision on y), each
    labelled with its AUC; optional operating points (``label -> point``) marked."""
    cs = {"": curves} if isinstance(curves, PRCurve) else dict(curves)
    if not cs:
        raise ValueError("no curves to plot")
    fig = _figure((6.0, 4.8))
    ax = fig.subplots()
    for i, (label, c) in enumerate(cs.items()):
        name = f"{label} (AUC {c.auc():.3f})" if label else f"AUC {c.auc():.3f}"
        ax.plot(c.recall, c.precision, "-", color=f"C{i % 10}", lw=1.4, label=name, drawstyle="default")
        if points and label in points:
            p = points[label]
            ax.plot([p.recall], [p.precision], "o", color=f"C{i % 10}", ms=5)
    ax.set_xlim(0, 1.0)
    ax.set_ylim(0, 1.02)
    ax.set_xlabel(f"recall (of {next(iter(cs.values())).denominator} queries)")
    ax.set_ylabel("precision")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower left", fontsize=8)
    ax.set_title(title or "precision-recall")
    return fig


def _rank_mapping(ranks: Any) -> dict[str, np.ndarray]:
    if isinstance(ranks, Mapping):
        return {str(k): np.asarray(v) for k, v in ranks.items()}
    if hasattr(ranks, "ranks"):
        return {k: np.asarray(v) for k, v in ranks.ranks.items()}
    return {"": np.asarray(ranks)}


def plot_rank_histograms(ranks: Any, n_reference: int, *, bins: int = 50, title: str | None = None) -> Figure:
    """Histograms of the rank of the true reference (paper Fig. 9), one panel per
    condition. ``ranks``: a mapping ``condition -> ranks [M]`` (0 = no truth, ignored), a
    :class:`~seqslam_rs.evaluate.FrameMatching`, or one array."""
    rm = _rank_mapping(ranks)
    n = len(rm)
    ncol = 2 if n > 1 else 1
    nrow = math.ceil(n / ncol)
    fig = _figure((5.0 * ncol, 3.3 * nrow))
    axes = fig.subplots(nrow, ncol, squeeze=False).ravel()
    for ax, (cond, r) in zip(axes, rm.items(), strict=False):
        r = r[r > 0]
        ax.hist(r, bins=bins, range=(0.5, n_reference + 0.5), color="C0")
        pct1 = 100.0 * (r == 1).mean() if r.size else float("nan")
        ax.set_title(f"{RANK_CONDITIONS.get(cond, cond)}\nrank 1: {pct1:.1f}%", fontsize=9)
        ax.set_xlabel(f"rank of the true reference (1 = best, of {n_reference})")
        ax.set_ylabel("number of queries")
        ax.set_xlim(0, n_reference + 1)
    for ax in axes[n:]:
        ax.set_visible(False)
    if title:
        fig.suptitle(title)
    return fig


def plot_cumulative_ranks(
    ranks: Any,
    n_reference: int,
    *,
    percent_of_references: bool = True,
    log: bool = False,
    title: str | None = None,
) -> Figure:
    """Cumulative match-rank curves (paper Fig. 10): % of queries whose true reference is
    within the best ``r`` references, against ``r`` (as % of the references, or the rank
    itself; optionally log x), one curve per condition."""
    rm = _rank_mapping(ranks)
    fig = _figure((6.0, 4.5))
    ax = fig.subplots()
    for i, (cond, r) in enumerate(rm.items()):
        rank, frac = cumulative_ranks(r, n_reference)
        xs = 100.0 * rank / n_reference if percent_of_references else rank
        ax.plot(xs, 100.0 * frac, color=f"C{i % 10}", lw=1.4, label=RANK_CONDITIONS.get(cond, cond))
    if log:
        ax.set_xscale("log")
    ax.set_xlabel("rank as % of the references" if percent_of_references else "rank (1 = best)")
    ax.set_ylabel("% of queries with the true reference within that rank")
    ax.set_ylim(0, 101)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(title or "cumulative match rank")
    return fig


def plot_frame_pairs(
    query_frames: np.ndarray,
    reference_frames: np.ndarray,
    pairs: Sequence[tuple[int, int]],
    params: Params | None = None,
    *,
    labels: Sequence[str] | None = None,
    title: str | None = None,
) -> Figure:
    """Matched frame pairs side by side with their patch-normalised versions (paper Figs.
    6-7). One row per ``(query, reference)`` pair (0-based indices): query, reference,
    patch-normalised query, patch-normalised reference (``params.patch_size``, float32
    z-scores shown from -2 to 2 std)."""
    pairs = [(int(q), int(r)) for q, r in pairs]
    if not pairs:
        raise ValueError("no pairs to plot")
    p = (params or Params()).replace(patch_mode="paper", template_dtype="float32")
    qf, rf = np.asarray(query_frames), np.asarray(reference_frames)
    h, w = qf.shape[1:3]
    nrow = len(pairs)
    fig = _figure((9.0, max(1.6, 1.25 * nrow * h / w * 2.2) + 0.4))
    axes = fig.subplots(nrow, 4, squeeze=False)
    qn = patch_normalise(qf[[q for q, _ in pairs]], p).reshape(nrow, h, w)
    rn = patch_normalise(rf[[r for _, r in pairs]], p).reshape(nrow, h, w)
    heads = ["query", "reference", "query, patch-normalised", "reference, patch-normalised"]
    for i, (q, r) in enumerate(pairs):
        imgs = [(qf[q], 0, 255), (rf[r], 0, 255), (qn[i], -2, 2), (rn[i], -2, 2)]
        for j, (img, lo, hi) in enumerate(imgs):
            ax = axes[i, j]
            ax.imshow(img, cmap="gray", vmin=lo, vmax=hi, interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            if i == 0:
                ax.set_title(heads[j], fontsize=8)
        extra = f" {labels[i]}" if labels else ""
        axes[i, 0].set_ylabel(f"q {q} / r {r}{extra}", fontsize=7)
    if title:
        fig.suptitle(title)
    return fig


def plot_sweep(
    values: Sequence[Any],
    panels: Mapping[str, Mapping[str, Sequence[float | None]]],
    *,
    xlabel: str,
    title: str | None = None,
    log_x: bool = False,
) -> Figure:
    """Metrics against a swept parameter: one panel per entry of ``panels``
    (``y label -> {series label -> one value per swept value}``; None/NaN = missing).
    Numeric ``values`` are plotted at their value, others (e.g. ``"64x32"``) as categories."""
    if not panels:
        raise ValueError("no panels to plot")
    numeric = all(
        isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) for v in values
    )
    xs = np.asarray(values, dtype=float) if numeric else np.arange(len(values))
    fig = _figure((5.0 * len(panels), 4.0))
    axes = fig.subplots(1, len(panels), squeeze=False)[0]
    for ax, (ylabel, series) in zip(axes, panels.items(), strict=True):
        for i, (label, ys) in enumerate(series.items()):
            y = np.array([np.nan if v is None else float(v) for v in ys], dtype=float)
            if y.shape[0] != xs.shape[0]:
                raise ValueError(f"{label}: {y.shape[0]} values for {xs.shape[0]} swept values")
            style = ("-", "--", ":", "-.")[i % 4]
            ax.plot(xs, y, marker="o", ls=style, color=f"C{i % 10}", label=label, ms=4)
        if not numeric:
            ax.set_xticks(xs, [str(v) for v in values])
        elif log_x:
            ax.set_xscale("log")
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    if title:
        fig.suptitle(title)
    return fig
