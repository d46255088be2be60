"""Several presets or parameter sets on the same data."""

from __future__ import annotations

import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from tqdm.auto import tqdm  # type: ignore[import-untyped]

from .. import evaluate as ev
from .. import groundtruth as gtm
from .. import plots
from ..errors import UsageError
from ..formatting import number
from ..params import Params
from ..result import MatchResult
from .report import (
    Report,
    accepted_at_no_large_errors,
    dataset_name,
    eval_headers,
    eval_json,
    eval_row,
    pair_commands,
)
from .settings import Settings
from .specs import parse_variant
from .traverses import Loaded, Loader, evaluate_run, sources, timed_match, truth_description

# ---------------------------------------------------------------------------------------
# Compare presets / parameter sets
# ---------------------------------------------------------------------------------------

_CMP_DEFAULTS: dict[str, Any] = {"variants": None, "reference_sim": "real", "query_sim": "real"}


@dataclass
class CompareResult:
    """What :func:`run_compare` computed, before anything is written.

    Attributes:
        reference, query: the sources as given; ``opts``: every option, for the command.
        name: the dataset name; ``st``: the settings.
        ref, qry, gt: the loaded traverses and their ground truth.
        cfgs: per label the parameters and the variant's specification.
        evals, results, runs: per label the evaluation, the match result and the
            ``results.json`` row; ``t0``: ``time.perf_counter()`` at the start.
    """

    reference: str
    query: str
    opts: dict[str, Any]
    name: str
    ref: Loaded
    qry: Loaded
    st: Settings
    evals: dict[str, ev.Evaluation]
    cfgs: dict[str, tuple[Params, str]]
    runs: list[dict[str, Any]]
    results: dict[str, MatchResult]
    gt: gtm.GroundTruth
    t0: float


def compare(
    reference: str | os.PathLike,
    query: str | os.PathLike | None,
    out: str | os.PathLike,
    *,
    command: str | None = None,
    **kwargs: Any,
) -> dict[str, Any]:
    """Several parameter sets on the same data written to the report folder ``out``: :func:`render_compare` of
    :func:`run_compare` (``kwargs`` are its options; ``command`` the command line the report
    records, default rendered from them); returns the dict written to ``results.json``."""
    return render_compare(run_compare(reference, query, **kwargs), out, command)


def run_compare(
    reference: str | os.PathLike,
    query: str | os.PathLike | None = None,
    *,
    variants: Mapping[str, str | Params] | Sequence[str | Params] = ("paper", "openseqslam"),
    reference_sim: str = "real",
    query_sim: str = "real",
    **settings: Any,
) -> CompareResult:
    """Several presets or parameter sets on the same data in one report.

    ``variants``: ``{label: spec}`` or a list of specs ``"[LABEL=]PRESET[,KEY=VALUE...]"``
    (see :func:`parse_variant`) or :class:`Params`. ``overrides`` (``--set``) apply to every
    configuration on top of its own; ``preset`` is not used. Each configuration is evaluated
    on its own criterion's statistic unless ``statistic`` is given.

    Nothing is written: :func:`render_compare` writes the report.
    """
    t0 = time.perf_counter()
    st = Settings.from_options(settings)
    reference, query = sources(reference, query)
    items: list[tuple[str | None, str | Params]]
    if isinstance(variants, Mapping):
        items = [(str(k), v) for k, v in variants.items()]
    else:
        items = [(None, c) for c in variants]
    if not items:
        raise UsageError("variants: expected at least one configuration")
    cfgs: dict[str, tuple[Params, str]] = {}
    for lab, spec in items:
        label, prm, text = parse_variant(spec, lab)
        if st.overrides:
            try:
                prm = prm.replace(**st.overrides)
            except (ValueError, TypeError) as exc:
                raise UsageError(str(exc)) from None
        if label in cfgs:
            raise UsageError(f"variants: duplicate label {label!r}")
        cfgs[label] = (prm, text)
    opts = {
        "variants": {k: t for k, (_, t) in cfgs.items()},
        "reference_sim": reference_sim,
        "query_sim": query_sim,
        **st.options(),
    }
    opts.pop("preset")
    ref, qry, gt = Loader(st).pair(reference, query, reference_sim, query_sim)
    name = dataset_name(st, reference)
    evals: dict[str, ev.Evaluation] = {}
    results: dict[str, MatchResult] = {}
    runs = []
    for lab, (prm, text) in tqdm(list(cfgs.items()), desc="variants", disable=not st.progress):
        r, secs = timed_match(ref.frames, qry.frames, prm, bool(st.ks))
        e = evaluate_run(r, gt, st)
        evals[lab], results[lab] = e, r
        runs.append(
            {
                "label": lab,
                "spec": text,
                "params": prm.to_dict(),
                "match_seconds": secs,
                "evaluation": eval_json(e),
            }
        )
    return CompareResult(
        reference=reference,
        query=query,
        opts=opts,
        name=name,
        ref=ref,
        qry=qry,
        st=st,
        evals=evals,
        cfgs=cfgs,
        runs=runs,
        results=results,
        gt=gt,
        t0=t0,
    )


def render_compare(
    result: CompareResult, out: str | os.PathLike, command: str | None = None
) -> dict[str, Any]:
    """Writes the report of a :func:`run_compare` result into the folder ``out``; ``command``
    is the command line it records. Returns the dict written to ``results.json``."""
    name, ref, qry, st, evals, cfgs, runs, results, gt = (
        result.name, result.ref, result.qry, result.st, result.evals, result.cfgs, result.runs,
        result.results, result.gt)
    rep = Report(
        out, "compare", st,
        pair_commands("compare", result.reference, result.query, out, result.opts, _CMP_DEFAULTS, command),
        f"Comparison of parameter sets: {name}",
        "Several presets or parameter sets on the same data.",
    )
    inputs = rep.inputs([("reference", ref), ("query", qry)], truth_description(st))
    rep.table(
        ["label", "specification", "PR statistic"],
        [[k, f"`{t}`", evals[k].statistic] for k, (_, t) in cfgs.items()],
    )
    rep.params_table({k: p for k, (p, _) in cfgs.items()})
    rep.h("Results")
    metres = st.metres_per_frame is not None or st.gt_positions is not None
    rows = [
        [lab] + eval_row(e, st.ks) + [number(run["match_seconds"], 3)]
        for (lab, e), run in zip(evals.items(), runs, strict=True)
    ]
    rep.table(["configuration"] + eval_headers(metres, st.ks) + ["match seconds"], rows, "compare")
    rep.figure(
        plots.plot_pr_curves(
            {k: e.curve for k, e in evals.items()},
            points={k: e.recall_at_100p for k, e in evals.items()},
            title=f"Precision-recall ({name})",
        ),
        "pr_curves",
        "Precision-recall per configuration (dots: recall at 100% "
        "precision). Note that the curves sweep each configuration's own "
        "statistic.",
    )
    for i, (lab, r) in enumerate(results.items()):
        e = evals[lab]
        rep.figure(
            plots.plot_matches(
                r, gt, tolerance=st.tol, accepted=accepted_at_no_large_errors(r, e), correct=e.correct,
                title=f"{lab} ({name})",
            ),
            f"matches_{i}",
            f"{lab}: matches over the ground truth at the max-recall-without-large-errors threshold.",
        )
    rep.definitions()
    rep.browser([(lab, results[lab], ref, qry, gt) for lab in results])
    return rep.write(result.t0, {"inputs": inputs, "runs": runs})
