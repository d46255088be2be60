"""Studies 2-4 of the paper: templates from one traverse, localisation in others, real or
simulated."""

from __future__ import annotations

import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from tqdm.auto import tqdm  # type: ignore[import-untyped]

from .. import evaluate as ev
from .. import plots
from ..errors import UsageError
from ..params import Params
from ..result import MatchResult
from .report import (
    Report,
    accepted_at_no_large_errors,
    dataset_name,
    error_elements,
    eval_headers,
    eval_json,
    eval_row,
    pair_commands,
)
from .settings import Settings
from .specs import parse_chain
from .traverses import Loaded, Loader, calibrate_v_av, evaluate_run, sources, timed_match, truth_description

# ---------------------------------------------------------------------------------------
# Studies 2-4: day/night (any combination of real and simulated conditions)
# ---------------------------------------------------------------------------------------

_DN_DEFAULTS: dict[str, Any] = {"conditions": None, "reference_sim": "real", "pairs": 4}


@dataclass
class DaynightResult:
    """What :func:`run_daynight` computed, before anything is written: the settings, the
    sources as given and the study's options; the base parameters and the dataset name; the
    reference and the query traverses (``loaded``: ``(role, traverse)``); per condition
    label the match result, its evaluation, its ground truth and its parameters (``v_av``
    calibrated); the ``v_av`` descriptions for the protocol, the per-run rows of
    ``results.json`` and the start time."""

    settings: Settings
    sources: tuple[str, str]
    options: dict[str, Any]
    params: Params
    name: str
    reference: Loaded
    loaded: list[tuple[str, Loaded]]
    results: dict[str, MatchResult]
    evaluations: dict[str, ev.Evaluation]
    truths: dict[str, Any]
    run_params: dict[str, Params]
    v_avs: list[tuple[str, bool]]
    runs: list[dict[str, Any]]
    started: float


def daynight(
    reference: str | os.PathLike,
    query: str | os.PathLike | None,
    out: str | os.PathLike,
    *,
    command: str | None = None,
    **kwargs: Any,
) -> dict[str, Any]:
    """Studies 2-4 written to the report folder ``out``: :func:`render_daynight` of
    :func:`run_daynight` (``kwargs`` are its options); returns the dict written to
    ``results.json``."""
    return render_daynight(run_daynight(reference, query, **kwargs), out, command)


def run_daynight(
    reference: str | os.PathLike,
    query: str | os.PathLike | None = None,
    *,
    conditions: Mapping[str, str] | Sequence[str] | None = None,
    reference_sim: str = "real",
    pairs: int = 4,
    **settings: Any,
) -> DaynightResult:
    """Studies 2-4: templates learned from one traverse, localisation in others (nothing
    is written; :func:`render_daynight` writes the report).

    Args:
        reference: the reference source (folder, glob or video).
        query: the default source of the query conditions (None: the reference itself,
            e.g. to localise in simulated night versions of the day traverse).
        conditions: ``{label: chain}`` (or ``["label=chain", ...]``); each is one query
            traverse: ``"real"`` = the query source as recorded, or an effect chain (module
            docstring), e.g. ``"long:ms=1000+dark:exposure=0.25,gain=1"``. Default
            ``{"query": "real"}``.
        reference_sim: an effect chain for the reference (default ``"real"``).
        pairs: number of example frame pairs shown per condition.
        **settings: the common options of :class:`Settings`.
    """
    t0 = time.perf_counter()
    st = Settings.from_options(settings)
    reference, query = sources(reference, query)
    conds = _conditions(conditions)
    options = {"conditions": conds, "reference_sim": reference_sim, "pairs": pairs}
    p = st.params
    loader = Loader(st)
    ref = loader.load(reference, reference_sim, "reference")
    name = dataset_name(st, reference)
    keep = True
    evals: dict[str, ev.Evaluation] = {}
    runs, loaded, results = [], [], {}
    gts = {}
    run_params: dict[str, Params] = {}
    v_avs: list[tuple[str, bool]] = []
    for lab, spec in tqdm(list(conds.items()), desc="conditions", disable=not st.progress):
        q = loader.load(query, spec, lab)
        loaded.append((f"query: {lab}", q))
        gt = loader.truth(ref, q)
        run_params[lab], v_desc, v_ok = calibrate_v_av(st, p, ref, q)
        v_avs.append((f"{lab}: {v_desc}", v_ok))
        r, secs = timed_match(ref.frames, q.frames, run_params[lab], keep)
        e = evaluate_run(r, gt, st)
        evals[lab], results[lab], gts[lab] = e, r, gt
        runs.append(
            {
                "condition": lab,
                "chain": spec,
                "n_query": len(q),
                "match_seconds": secs,
                "v_av": run_params[lab].v_av,
                "evaluation": eval_json(e),
            }
        )
    return DaynightResult(st, (reference, query), options, p, name, ref, loaded, results, evals, gts,
                          run_params, v_avs, runs, t0)


def render_daynight(
    result: DaynightResult, out: str | os.PathLike, command: str | None = None
) -> dict[str, Any]:
    """Writes the report of a :func:`run_daynight` result into the folder ``out``: the
    table of conditions, precision-recall curves, matches over the ground truth (cf. paper
    Figs. 4 and 8), the difference matrices and example frame pairs (Figs. 6-7); ``command``
    is the command line it records. Returns the dict written to ``results.json``."""
    r0 = result
    st, p, name, ref, loaded = r0.settings, r0.params, r0.name, r0.reference, r0.loaded
    results, evals, gts, run_params, v_avs, runs = (r0.results, r0.evaluations, r0.truths,
                                                    r0.run_params, r0.v_avs, r0.runs)
    pairs = r0.options["pairs"]
    rep = Report(
        out, "daynight", st,
        pair_commands("daynight", *r0.sources, out, {**r0.options, **st.options()}, _DN_DEFAULTS, command),
        f"Day/night study: {name}",
        "Templates learned from one traverse, localisation in other traverses, real or "
        "simulated (paper Studies 2-4).",
    )
    protocol = rep.protocol(
        [
            ("V_av", "; ".join(d for d, _ in v_avs), "from the frame rates", all(ok for _, ok in v_avs)),
            *error_elements(st),
        ],
    )
    gt_desc = truth_description(st)
    if any(not q.chain.real for _, q in loaded) or not ref.chain.real:
        gt_desc += f", mapped to the simulated traverses by frame time (truth at the exposure {st.truth_at})"
    inputs = rep.inputs([("reference", ref)] + loaded, gt_desc)
    rep.params_table(run_params)
    rep.h("Results")
    metres = st.metres_per_frame is not None or st.gt_positions is not None
    rows = [[lab] + eval_row(e, st.ks) for lab, e in evals.items()]
    rep.table(["condition"] + eval_headers(metres, st.ks), rows, "conditions")
    rep.figure(
        plots.plot_pr_curves(
            {k: e.curve for k, e in evals.items()},
            points={k: e.recall_at_100p for k, e in evals.items()},
            title=f"Precision-recall ({name})",
        ),
        "pr_curves",
        "Precision-recall per condition (dots: recall at 100% precision).",
    )
    for i, (lab, r) in enumerate(results.items()):
        e = evals[lab]
        acc = accepted_at_no_large_errors(r, e)
        fig = plots.plot_matches(
            r,
            gts[lab],
            tolerance=st.tol,
            accepted=acc,
            correct=e.correct,
            title=f"{lab} ({name})",
        )
        rep.figure(
            fig,
            f"matches_{i}",
            f"{lab}: matches over the ground truth (cf. paper Figs. 4 and 8), accepted at the "
            "threshold of the maximum recall without large errors; grey dots are rejected.",
        )
        fig = plots.plot_difference_matrix(
            r.difference, r.normalised, r, accepted=acc, title=f"{lab} ({name})"
        )
        rep.figure(
            fig,
            f"matrix_{i}",
            f"{lab}: raw and normalised difference matrices with the matches (filled = accepted).",
        )
        ex = _example_pairs(r, e, pairs)
        if ex:
            q = loaded[i][1]
            fig = plots.plot_frame_pairs(
                q.frames,
                ref.frames,
                [(a, b) for a, b, _ in ex],
                p,
                labels=[c for _, _, c in ex],
                title=f"{lab}: matched frames",
            )
            rep.figure(
                fig,
                f"pairs_{i}",
                f"{lab}: query frames and their matched reference "
                "frames, with the patch-normalised versions (cf. paper "
                "Figs. 6-7).",
            )
    rep.definitions()
    rep.browser([(lab, results[lab], ref, q, gts[lab])
                 for (lab, q) in zip(results, [q for _, q in loaded])])
    return rep.write(r0.started, {"inputs": inputs, "params": p.to_dict(), "protocol": protocol,
                                  "runs": runs})


def _conditions(conditions: Mapping[str, str] | Sequence[str] | None) -> dict[str, str]:
    if conditions is None:
        return {"query": "real"}
    if isinstance(conditions, Mapping):
        out = {str(k): str(v) for k, v in conditions.items()}
    else:
        out = {}
        for c in conditions:
            lab, sep, spec = str(c).partition("=")
            if not sep:
                lab, spec = str(c), str(c)
            out[lab.strip()] = spec.strip()
    if not out:
        raise UsageError("conditions: expected at least one condition")
    for spec in out.values():
        parse_chain(spec)
    return out


def _example_pairs(r: MatchResult, e: ev.Evaluation, n: int) -> list[tuple[int, int, str]]:
    """Up to n (query, matched reference, label) pairs spread over the traverse."""
    idx = r.reference_index
    cand = np.flatnonzero(idx >= 0)
    if n <= 0 or cand.size == 0:
        return []
    pick = cand[np.linspace(0, cand.size - 1, min(n, cand.size)).round().astype(int)]
    out = []
    for q in np.unique(pick):
        lab = "correct" if e.correct[q] else "wrong"
        out.append((int(q), int(idx[q]), f"({lab})"))
    return out
