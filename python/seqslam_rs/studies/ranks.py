"""The frame-matching analysis of the paper's Section V.E."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import evaluate as ev
from .. import plots
from ..errors import UsageError
from ..formatting import number
from ..params import Params
from .report import Report, dataset_name, pair_commands
from .settings import Settings
from .traverses import Loaded, Loader, sources, truth_description

# ---------------------------------------------------------------------------------------
# Frame-matching analysis (Section V.E)
# ---------------------------------------------------------------------------------------

_RANKS_DEFAULTS: dict[str, Any] = {"reference_sim": "real", "query_sim": "real", "bins": 50, "pairs": 4}


@dataclass
class RanksResult:
    """What :func:`run_ranks` computed, before anything is written.

    Attributes:
        settings: the common options.
        sources: the reference and query sources as given.
        options: the study's own options (``reference_sim``, ``query_sim``, ``bins``,
            ``pairs``), for the rendered command.
        reference, query: the loaded traverses (sources, frames, simulations).
        truth: the ground truth between them.
        analysis: the ranks, summaries and histograms
            (:class:`seqslam_rs.evaluate.FrameMatching`).
        params: the parameters of the analysis.
        name: the dataset name of the titles.
        started: ``time.perf_counter()`` when the run started.
    """

    settings: Settings
    sources: tuple[str, str]
    options: dict[str, Any]
    reference: Loaded
    query: Loaded
    truth: Any
    analysis: ev.FrameMatching
    params: Params
    name: str
    started: float


def ranks(
    reference: str | os.PathLike,
    query: str | os.PathLike | None,
    out: str | os.PathLike,
    *,
    command: str | None = None,
    **kwargs: Any,
) -> dict[str, Any]:
    """The frame-matching analysis of the paper's Section V.E, written to the report folder
    ``out``: :func:`render_ranks` of :func:`run_ranks` (``kwargs`` are its options);
    returns the dict written to ``results.json``."""
    return render_ranks(run_ranks(reference, query, **kwargs), out, command)


def run_ranks(
    reference: str | os.PathLike,
    query: str | os.PathLike | None = None,
    *,
    reference_sim: str = "real",
    query_sim: str = "real",
    bins: int = 50,
    pairs: int = 4,
    **settings: Any,
) -> RanksResult:
    """The frame-matching analysis of the paper's Section V.E: for every query, the rank of
    its true reference among all references by single-image difference under four
    conditions (raw grey SAD, patch-normalised SAD, each with and without the neighbourhood
    normalisation; see :func:`seqslam_rs.evaluate.frame_matching_analysis`). ``bins`` and
    ``pairs`` shape the report (histogram bins, example frame pairs); ``settings`` are the
    common options of :class:`Settings`. Nothing is written.
    """
    t0 = time.perf_counter()
    st = Settings.from_options(settings)
    reference, query = sources(reference, query)
    if int(bins) < 1:
        raise UsageError(f"bins: expected an integer >= 1, got {bins!r}")
    options = {"reference_sim": reference_sim, "query_sim": query_sim, "bins": bins, "pairs": pairs}
    p = st.params
    ref, qry, gt = Loader(st).pair(reference, query, reference_sim, query_sim)
    name = dataset_name(st, reference)
    fm = ev.frame_matching_analysis(ref.frames, qry.frames, gt, params=p, tolerance=int(st.tol))
    return RanksResult(st, (reference, query), options, ref, qry, gt, fm, p, name, t0)


def render_ranks(
    result: RanksResult, out: str | os.PathLike, command: str | None = None
) -> dict[str, Any]:
    """Writes the report of a :func:`run_ranks` result into the folder ``out`` (histograms,
    cf. Fig. 9; cumulative match-rank curves, Fig. 10; % at rank 1 and within the top
    10/20/50%); ``command`` is the command line it records (default: rendered from the
    options). Returns the dict written to ``results.json``."""
    st, ref, qry, gt, fm, p, name = (result.settings, result.reference, result.query, result.truth,
                                     result.analysis, result.params, result.name)
    bins, pairs = result.options["bins"], result.options["pairs"]
    rep = Report(
        out, "ranks", st,
        pair_commands("ranks", *result.sources, out, {**result.options, **st.options()}, _RANKS_DEFAULTS,
                      command),
        f"Frame-matching analysis (paper Section V.E): {name}",
        "For every query, the rank of its true reference among all references by "
        "single-image difference, under four conditions.",
    )
    protocol = rep.protocol(
        [
            ("ranked", f"each query against all {len(ref)} references, single images",
             "all templates, single images", True),
            ("conditions", "raw / patch-normalised SAD, without / with neighbourhood normalisation",
             "the same four (Figs. 9-10)", True),
            ("true reference", f"within {int(st.tol)} frames of a correct one"
             + (f" (within {st.radius:g} m)" if st.gt_positions is not None else ""),
             "frames or metres", True),
        ],
    )
    inputs = rep.inputs([("reference", ref), ("query", qry)], truth_description(st))
    rep.p(
        "Conditions: **raw** = SAD of the raw grey frames as float32 / 255 (mean absolute grey "
        "difference per pixel, full scale = 1); **patch** = SAD of float32 patch-normalised "
        f"templates (P = {fm.params.patch_size}, mean absolute z difference per pixel); "
        f"**+ neighbourhood** = after the local neighbourhood normalisation (R_window = "
        f"{fm.params.r_window}, `{fm.params.enhance}`). Rank 1 = the most similar reference is "
        f"correct (within {int(st.tol)} frames); ties count in the query's favour."
    )
    rep.h("Results")
    n = len(ref)
    rows = []
    for c, label in ev.RANK_CONDITIONS.items():
        s = fm.summary[c]
        rows.append(
            [label, s["n_queries"], number(s["pct_rank1"], 1)]
            + [number(v, 1) for v in s["pct_within"].values()]
            + [number(s["median_rank"], 1), number(s["mean_rank"], 1)]
        )
    fr = list(fm.summary["raw"]["pct_within"])
    rep.table(
        ["condition", "queries", "% rank 1"]
        + [f"% within top {f}" for f in fr]
        + ["median rank", "mean rank"],
        rows,
        "ranks",
        f"Rank of the true reference among {n} references.",
    )
    rep.figure(
        plots.plot_rank_histograms(fm, n, bins=bins, title=f"Rank histograms ({name})"),
        "rank_histograms",
        "Histograms of the rank of the true reference (cf. paper Fig. 9).",
    )
    rep.figure(
        plots.plot_cumulative_ranks(fm, n, title=f"Cumulative match rank ({name})"),
        "cumulative_ranks",
        "Cumulative match-rank curves (cf. paper Fig. 10).",
    )
    rep.figure(
        plots.plot_cumulative_ranks(
            fm, n, percent_of_references=False, log=True, title=f"Cumulative match rank, log scale ({name})"
        ),
        "cumulative_ranks_log",
        "The same curves against the rank, log scale.",
    )
    q_truth = np.flatnonzero(fm.ranks["raw"] > 0)
    if pairs > 0 and q_truth.size:
        qs = q_truth[np.linspace(0, q_truth.size - 1, min(pairs, q_truth.size)).round().astype(int)]
        prs, labs = [], []
        for qq in np.unique(qs):
            prs.append((int(qq), int(gt.references[qq][0])))
            labs.append(f"(rank {fm.ranks['patch'][qq]} patch, {fm.ranks['raw'][qq]} raw)")
        fig = plots.plot_frame_pairs(
            qry.frames, ref.frames, prs, p, labels=labs, title="queries and their true references"
        )
        rep.figure(
            fig,
            "pairs",
            "Queries and their true reference frames, raw and patch-normalised (cf. paper Figs. 6-7).",
        )
    rep.h("Definitions")
    rep.p(f"- Within the top f%: rank <= f x {n}.\n- Queries without ground truth are left out.")
    cum = {}
    for c, r in fm.ranks.items():
        rk, frac = ev.cumulative_ranks(r, n)
        pts = np.unique(np.r_[np.geomspace(1, n, 60).round().astype(int), n])
        cum[c] = {"rank": pts.tolist(), "fraction": frac[pts - 1].tolist()}
    return rep.write(result.started, {"inputs": inputs, "params": fm.params.to_dict(), "protocol": protocol,
                                      "analysis": fm.to_dict(bins), "cumulative": cum})
