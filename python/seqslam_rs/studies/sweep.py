"""One parameter over a list of values, recomputing only what changes."""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from tqdm.auto import tqdm  # type: ignore[import-untyped]

from .. import evaluate as ev
from .. import groundtruth as gtm
from .. import plots
from ..errors import UsageError
from ..formatting import number
from ..matching import difference_matrix, match, normalise_neighbourhood, patch_normalise, search
from ..params import Params, parse_frame_size
from ..result import MatchResult
from .report import (
    Report,
    dataset_name,
    eval_headers,
    eval_json,
    eval_row,
    number_text,
    pair_commands,
)
from .settings import Settings
from .specs import FIELD_TYPES, field_value
from .traverses import Loaded, Loader, evaluate_run, sources, truth_description

_TEMPLATE_FIELDS = {"patch_size", "patch_mode", "template_dtype", "sad_scale", "n_threads", "simd"}
#: Params fields of the neighbourhood normalisation (the difference matrix is reused).
_ENHANCE_FIELDS = {"r_window", "enhance", "eps"}


# ---------------------------------------------------------------------------------------
# Parameter sweep
# ---------------------------------------------------------------------------------------

_SWEEP_DEFAULTS: dict[str, Any] = {
    "param": None,
    "values": None,
    "reference_sim": "real",
    "query_sim": "real",
}


@dataclass
class SweepResult:
    """What :func:`run_sweep` computed, before anything is written.

    Attributes:
        reference, query: the sources as given; ``opts``: every option, for the command.
        param, vals, labels: the swept parameter, its values and their labels.
        name: the dataset name; ``st``: the settings; ``base``: the parameters before the
            sweep; ``stage``: what was recomputed per value (``"search"``, ``"enhance"``,
            ``"templates"`` or ``"size"``).
        gt_first, loaded_inputs: the ground truth and the traverses of the first value.
        evals, runs, pages: per label the evaluation, the ``results.json`` row and the
            match-browser page; ``t0``: ``time.perf_counter()`` at the start.
    """

    reference: str
    query: str
    opts: dict[str, Any]
    param: str
    name: str
    labels: list[str]
    gt_first: gtm.GroundTruth
    loaded_inputs: list[tuple[str, Loaded]]
    st: Settings
    base: Params
    stage: str
    evals: dict[str, ev.Evaluation]
    runs: list[dict[str, Any]]
    vals: list[Any]
    pages: list[tuple[str, MatchResult, Any, Any, Any]]
    t0: float


def sweep(
    reference: str | os.PathLike,
    query: str | os.PathLike | None,
    out: str | os.PathLike,
    *,
    command: str | None = None,
    **kwargs: Any,
) -> dict[str, Any]:
    """One parameter over a list of values written to the report folder ``out``: :func:`render_sweep` of
    :func:`run_sweep` (``kwargs`` are its options; ``command`` the command line the report
    records, default rendered from them); returns the dict written to ``results.json``."""
    return render_sweep(run_sweep(reference, query, **kwargs), out, command)


def run_sweep(
    reference: str | os.PathLike,
    query: str | os.PathLike | None = None,
    *,
    param: str,
    values: Sequence[Any],
    reference_sim: str = "real",
    query_sim: str = "real",
    **settings: Any,
) -> SweepResult:
    """One parameter over a list of values: AUC, recall at 100% precision, the max recall
    without large errors and its errors, against the value.

    ``param`` is any :class:`Params` field or ``"size"`` (values ``"64x32"`` or
    ``(64, 32)``: frames are reloaded at each size). Only what changes is recomputed:
    search parameters (``ds``, ``vmin``, ...) reuse one normalised matrix
    (``keep_matrices=True``, then :func:`seqslam_rs.search` per value), ``r_window``,
    ``enhance`` and ``eps`` reuse one difference matrix.

    Nothing is written: :func:`render_sweep` writes the report.
    """
    t0 = time.perf_counter()
    st = Settings.from_options(settings)
    reference, query = sources(reference, query)
    if param != "size" and param not in FIELD_TYPES:
        raise UsageError(f"param: expected 'size' or a Params field {sorted(FIELD_TYPES)}, got {param!r}")
    if not values:
        raise UsageError("values: expected at least one value")
    if param == "size":
        vals: list[Any] = [parse_frame_size(v) for v in values]
    else:
        vals = [field_value(param, v) for v in values]
    opts = {
        "param": param,
        "values": [f"{v[0]}x{v[1]}" for v in vals] if param == "size" else list(vals),
        "reference_sim": reference_sim,
        "query_sim": query_sim,
        **st.options(),
    }
    base = st.params
    name = dataset_name(st, reference)
    stage = (
        "size"
        if param == "size"
        else "templates"
        if param in _TEMPLATE_FIELDS
        else "enhance"
        if param in _ENHANCE_FIELDS
        else "search"
    )
    runs = []
    evals: dict[str, ev.Evaluation] = {}
    pages: list[tuple[str, MatchResult, Any, Any, Any]] = []
    labels = [f"{v[0]}x{v[1]}" if param == "size" else number_text(v) for v in vals]
    cache: dict[tuple[int, int], tuple[Loaded, Loaded, gtm.GroundTruth]] = {}
    mats: dict[str, np.ndarray] = {}
    loaded_inputs: list[tuple[str, Loaded]] = []
    gt_first = None
    for lab, v in tqdm(list(zip(labels, vals, strict=True)), desc=f"sweep {param}", disable=not st.progress):
        if param == "size":
            sst = dataclasses.replace(st, size=v)
            p = base
        else:
            sst = st
            try:
                p = base.replace(**{param: v})
            except (ValueError, TypeError) as exc:
                raise UsageError(f"{param}={v!r}: {exc}") from None
        key = sst.size
        if key not in cache:
            cache[key] = Loader(sst).pair(reference, query, reference_sim, query_sim)
        ref, qry, gt = cache[key]
        if gt_first is None:
            gt_first = gt
            loaded_inputs = [("reference", ref), ("query", qry)]
        t1 = time.perf_counter()
        if stage == "search":
            if "normalised" not in mats:
                r0 = match(ref.frames, qry.frames, params=base, keep_matrices=True)
                assert r0.normalised is not None and r0.difference is not None
                mats["normalised"] = np.ascontiguousarray(r0.normalised)
                mats["difference"] = r0.difference
            r = search(mats["normalised"], p)
            r.difference, r.normalised = mats["difference"], mats["normalised"]
        elif stage == "enhance":
            if "difference" not in mats:
                tr, tq = patch_normalise(ref.frames, base), patch_normalise(qry.frames, base)
                mats["difference"] = difference_matrix(tr, tq, base)
            nm = normalise_neighbourhood(mats["difference"], p)
            r = search(nm, p)
            r.difference, r.normalised = mats["difference"], nm
        else:
            r = match(ref.frames, qry.frames, params=p, keep_matrices=bool(st.ks))
        secs = time.perf_counter() - t1
        pages.append((str(lab), r, ref, qry, gt))
        e = evaluate_run(r, gt, st)
        evals[lab] = e
        runs.append(
            {
                "value": lab if param == "size" else v,
                "seconds": secs,
                "params": p.to_dict(),
                "size": list(sst.size),
                "evaluation": eval_json(e),
            }
        )
    return SweepResult(
        reference=reference,
        query=query,
        opts=opts,
        param=param,
        name=name,
        labels=labels,
        gt_first=gt_first,
        loaded_inputs=loaded_inputs,
        st=st,
        base=base,
        stage=stage,
        evals=evals,
        runs=runs,
        vals=vals,
        pages=pages,
        t0=t0,
    )


def render_sweep(
    result: SweepResult, out: str | os.PathLike, command: str | None = None
) -> dict[str, Any]:
    """Writes the report of a :func:`run_sweep` result into the folder ``out``; ``command``
    is the command line it records. Returns the dict written to ``results.json``."""
    param, name, labels, st, base, stage, evals, runs, vals = (
        result.param, result.name, result.labels, result.st, result.base, result.stage, result.evals,
        result.runs, result.vals)
    rep = Report(
        out, "sweep", st,
        pair_commands("sweep", result.reference, result.query, out, result.opts, _SWEEP_DEFAULTS, command),
        f"Parameter sweep: {param}, {name}",
        f"SeqSLAM with `{param}` swept over {', '.join(labels)}; everything else fixed.",
    )
    inputs = rep.inputs(result.loaded_inputs, truth_description(st))
    rep.params_table({"base": base})
    reuse = {
        "search": "one normalised matrix (match with keep_matrices=True), then `seqslam_rs.search` per value",
        "enhance": "one difference matrix, then `normalise_neighbourhood` and `search` per value",
        "templates": "the frames, loaded once; the whole pipeline per value",
        "size": "nothing: the frames are reloaded at each size",
    }[stage]
    rep.p(
        f"Reused across values: {reuse}. *seconds* is the computation time of each value (the "
        "first value's includes computing what is reused; loading frames is not included)."
    )
    rep.h("Results")
    metres = st.metres_per_frame is not None or st.gt_positions is not None
    rows = [
        [lab] + eval_row(e, st.ks) + [number(run["seconds"], 3)]
        for (lab, e), run in zip(evals.items(), runs, strict=True)
    ]
    rep.table([param] + eval_headers(metres, st.ks) + ["seconds"], rows, "sweep")
    numeric = param != "size" and all(isinstance(v, (int, float)) for v in vals)
    xs = vals if numeric else labels
    panels: dict[str, dict[str, list[Any]]] = {
        "AUC / recall": {
            "AUC": [e.auc for e in evals.values()],
            "recall@100%P": [e.recall_at_100p.recall for e in evals.values()],
            "max recall w/o large errors": [e.no_large_errors.recall for e in evals.values()],
            "best F1": [e.best_f1.f1 for e in evals.values()],
        },
        "error at that point (frames)": {
            "mean error": [e.no_large_errors.mean_error for e in evals.values()],
            "max error": [e.no_large_errors.max_error for e in evals.values()],
        },
    }
    rep.figure(
        plots.plot_sweep(xs, panels, xlabel=param, title=f"Sweep of {param} ({name})"),
        "sweep",
        f"AUC, recall and error against {param}.",
    )
    rep.figure(
        plots.plot_pr_curves(
            {f"{param}={k}": e.curve for k, e in evals.items()}, title=f"PR curves, {param} sweep ({name})"
        ),
        "pr_curves",
        "Precision-recall for every value.",
    )
    rep.definitions()
    rep.browser(result.pages)
    return rep.write(result.t0, {"inputs": inputs, "param": param, "stage": stage,
                                 "base_params": base.to_dict(), "runs": runs})
