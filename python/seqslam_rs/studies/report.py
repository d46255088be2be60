"""The report of a study: the rendered command, number formatting, the report folder
(markdown, tables, figures, results.json, match browser pages) and the sections every
study shares."""

from __future__ import annotations

import csv
import io
import os
import platform
import shlex
import shutil
import time
from collections.abc import Mapping, Sequence
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__, viewer
from .. import evaluate as ev
from ..files import clean_stale, fresh_dir, replace_dir
from ..formatting import dumps_json, number, percent
from ..params import PRESETS, Params
from ..result import MatchResult
from .settings import Settings
from .traverses import Loaded

# ---------------------------------------------------------------------------------------
# Command rendering (the exact command and the Python equivalent of every report)
# ---------------------------------------------------------------------------------------


def _default_of(name: str, defaults: Mapping[str, Any]) -> Any:
    return defaults[name] if name in defaults else Settings.default_of(name)


def _cli_value(name: str, v: Any) -> list[str]:
    if name in ("size", "effects_size"):
        return [f"{v[0]}x{v[1]}"]
    if isinstance(v, (list, tuple)):
        return [number_text(x) for x in v]
    return [number_text(v)]


def number_text(v: Any) -> str:
    """``v`` as text, a float with an integer value without its ``.0`` (``2.0`` -> ``"2"``)."""
    if isinstance(v, float) and v.is_integer():
        return str(int(v))
    return str(v)


def commands(
    study: str,
    positional: Sequence[Any],
    opts: Mapping[str, Any],
    defaults: Mapping[str, Any],
    command: str | None,
) -> tuple[str, str]:
    """``(shell command, Python equivalent)`` that reproduce a study: ``python -m seqslam_rs
    study STUDY POSITIONAL... --option...`` and ``studies.STUDY(...)`` with the options of
    ``opts`` that differ from their defaults (``defaults``, else the :class:`Settings`
    defaults); a given ``command`` is kept as the shell command."""
    changed = {}
    for k, v in opts.items():
        d = _default_of(k, defaults)
        same = v == d or (
            isinstance(v, (list, tuple)) and isinstance(d, (list, tuple)) and list(v) == list(d)
        )
        if not same and v is not None:
            changed[k] = v
    if command is None:
        args = ["python", "-m", "seqslam_rs", "study", study] + [os.fspath(p) for p in positional]
        for k, v in changed.items():
            flag = "--" + k.replace("_", "-")
            if k == "overrides":
                for kk, vv in v.items():
                    args += ["--set", f"{kk}={vv}"]
            elif k in ("conditions", "variants"):
                for kk, vv in v.items():
                    args += ["--" + k[:-1], f"{kk}={vv}"]
            elif k == "progress":
                args.append("--quiet")
            elif isinstance(v, bool):
                args.append(flag)
            else:
                args += [flag] + _cli_value(k, v)
        command = shlex.join(args)
    pos = ", ".join(repr(os.fspath(p)) for p in positional)
    kws = ", ".join(f"{k}={_py(v)}" for k, v in changed.items())
    call = ", ".join(x for x in (pos, kws) if x)
    py = f"from seqslam_rs import studies\n\nstudies.{study}({call})"
    return command, py


def _py(v: Any) -> str:
    if isinstance(v, tuple):
        return repr(list(v))
    if isinstance(v, float) and v.is_integer():
        return repr(int(v))
    return repr(v)


# ---------------------------------------------------------------------------------------
# Report writing
# ---------------------------------------------------------------------------------------


def _png_bytes(fig: Any, dpi: int = 110, limit: int = 250_000) -> bytes:
    """A figure as PNG; one larger than ``limit`` bytes (the noisy difference matrices)
    becomes a 256-colour palette PNG instead, about a third of the size."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    data = buf.getvalue()
    if len(data) <= limit:
        return data
    try:
        from PIL import Image
    except ImportError:  # pragma: no cover - Pillow comes with matplotlib
        return data
    out = io.BytesIO()
    with Image.open(io.BytesIO(data)) as im:
        q = im.convert("RGB").quantize(colors=256, method=Image.Quantize.FASTOCTREE)
        q.save(out, format="png", optimize=True)
    return out.getvalue()


class Report:
    """The report skeleton every study fills in, built in memory.

    The constructor writes the opening (the title, what the study is and how to reproduce
    it); the study adds its sections (:meth:`h`, :meth:`table`, :meth:`figure`, and the
    shared ones: :meth:`protocol`, :meth:`inputs`, :meth:`params_table`,
    :meth:`definitions`, :meth:`browser`); :meth:`write` adds ``results.json`` (the run's
    metadata, then the study's entries) and writes the folder into a temporary folder
    beside ``out`` that then replaces ``out``: a study that fails or is interrupted leaves
    no partial folder (an earlier ``out`` stays as it was).

    Args:
        out: the report folder.
        study: the study's name (``"blur"``, ...).
        settings: the common options of the run.
        command: ``(shell command, Python equivalent)`` that reproduce the run
            (:func:`commands`).
        title: the report's title; ``intro``: one paragraph saying what the study is.
    """

    def __init__(self, out: str | os.PathLike, study: str, settings: Settings,
                 command: tuple[str, str], title: str, intro: str) -> None:
        self.out = Path(out)
        self.study = study
        self.settings = settings
        self.command, self.python = command
        self.lines: list[str] = [f"# {title}", ""]
        self.tables: list[str] = []
        self.figures: list[str] = []
        self.pages: list[str] = []
        self._files: dict[str, bytes] = {}
        self._runs: list[tuple[str, str, MatchResult, Any, Any, Any]] = []
        self.p(intro)
        self.p(
            f"Generated by `seqslam_rs.studies.{study}` (seqslam_rs {__version__}). Every number "
            "below was computed by this run and is also in [`results.json`](results.json)."
        )
        self.h("Reproduce")
        self.p("From the repository root:")
        self.code(self.command, "sh")
        self.p("or from Python:")
        self.code(self.python, "python")

    def h(self, text: str, level: int = 2) -> None:
        self.lines += ["#" * level + " " + text, ""]

    def p(self, text: str) -> None:
        self.lines += [text, ""]

    def code(self, text: str, lang: str = "") -> None:
        self.lines += [f"```{lang}", text, "```", ""]

    def table(
        self,
        headers: Sequence[str],
        rows: Sequence[Sequence[Any]],
        name: str | None = None,
        caption: str | None = None,
    ) -> None:
        if caption:
            self.p(caption)
        self.lines.append("| " + " | ".join(headers) + " |")
        self.lines.append("|" + "|".join("---" for _ in headers) + "|")
        for r in rows:
            self.lines.append("| " + " | ".join(str(c) for c in r) + " |")
        self.lines.append("")
        if name:
            fn = f"{name}.csv"
            buf = io.StringIO(newline="")
            w = csv.writer(buf)
            w.writerow(headers)
            w.writerows(rows)
            self._files[fn] = buf.getvalue().encode("utf-8")
            self.tables.append(fn)
            self.p(f"(Table file: [`{fn}`]({fn}).)")

    def figure(self, fig: Any, name: str, caption: str) -> None:
        fn = f"{name}.png"
        self._files[fn] = _png_bytes(fig)
        self.figures.append(fn)
        self.lines += [f"![{caption}]({fn})", "", f"*{caption}*", ""]

    def browser(self, runs: Sequence[tuple[str, MatchResult, Any, Any, Any]]) -> None:
        """One match-browser page (:mod:`seqslam_rs.viewer`) per ``(label, result,
        reference, query, ground truth)`` run in ``pages/``, linked from the report; a
        match counts correct as in the study (the tolerance and position of its settings)."""
        if not runs:
            return
        links = []
        for i, (label, r, ref, qry, gt) in enumerate(runs):
            fn = f"pages/run{i}.html"
            self._runs.append((fn, label, r, ref, qry, gt))
            self.pages.append(fn)
            links.append(f"[{label}]({fn})")
        self.h("Match browser")
        self.p("One page per run to browse every query (its frame, the matched and the true "
               "reference, the trajectory; keys left/right and n/p): " + ", ".join(links) + ".")

    def protocol(self, elements: Sequence[tuple[str, str, str, bool]]) -> dict[str, Any]:
        """Writes the report's Protocol section: for each element of the paper's protocol
        (Section IV) ``(element, this run, the paper, follows)``; returns it for results.json
        (``name`` is ``"paper"`` when every element follows the paper, else ``"custom"``)."""
        differ = [name for name, _, _, ok in elements if not ok]
        self.h("Protocol")
        if differ:
            self.p(f"**Custom protocol**: differs from the paper's (Section IV) in {', '.join(differ)}.")
        else:
            self.p("**The paper's protocol** (Section IV).")
        self.table(
            ["element", "this run", "the paper", "follows the paper"],
            [[n, used, paper, "yes" if ok else "**no**"] for n, used, paper, ok in elements],
        )
        return {
            "name": "custom" if differ else "paper",
            "differences": differ,
            "elements": [{"element": n, "used": u, "paper": pp, "follows": ok} for n, u, pp, ok in elements],
        }

    def inputs(self, items: Sequence[tuple[str, Loaded]], gt_desc: str) -> list[dict]:
        """The Inputs section: per ``(role, traverse)`` its source, simulation, frames and size,
        then the ground truth ``gt_desc``; returns the rows for results.json."""
        self.h("Inputs")
        rows, out = [], []
        for role, t in items:
            fr = t.frames
            rows.append([role, f"`{t.source}`", t.chain.spec, len(t), f"{fr.shape[2]}x{fr.shape[1]}"])
            out.append(
                {
                    "role": role,
                    "source": t.source,
                    "chain": t.chain.spec,
                    "frames": len(t),
                    "size": [int(fr.shape[2]), int(fr.shape[1])],
                    "k": t.k,
                }
            )
        self.table(["role", "source", "simulation", "frames", "size"], rows)
        self.p(f"Ground truth: {gt_desc}.")
        return out

    def params_table(self, params: Mapping[str, Params]) -> None:
        """The fields of ``params`` (per run label) that differ from the ``paper`` preset."""
        base = PRESETS["paper"]
        names = [f.name for f in fields(Params)]
        diffs = sorted({n for p in params.values() for n in names if getattr(p, n) != getattr(base, n)})
        if not diffs:
            self.p("Parameters: the `paper` preset (Table II of the paper), unchanged.")
            return
        self.p("Parameters (the fields that differ from the `paper` preset in at least one run):")
        rows = [[lab] + [number(getattr(p, n), 4) for n in diffs] for lab, p in params.items()]
        self.table(["run"] + diffs, rows)

    def definitions(self, extra: str = "") -> None:
        """The Definitions section: what correct, the PR curve, AUC and the operating points
        mean under the study's settings; ``extra``: one more markdown item."""
        st = self.settings
        den = "queries with ground truth" if st.denominator == "with_truth" else "all queries"
        where = (
            "centre of the matched sequence (as the paper does)"
            if st.position == "centre"
            else "reported (query, reference) pair"
        )
        self.h("Definitions")
        truth = (
            f"its matched reference lies within {st.radius:g} m of the query's position (ground "
            "truth from positions)" + (f" or within {st.tol:g} frames of such a reference" if st.tol else "")
            if st.gt_positions is not None
            else f"its localisation error is at most {st.tol:g} frames"
        )
        large = f"{st.large_error_m:g} m" if st.large_error_m is not None else f"{st.large:g} frames"
        lines = [
            f"- A match is **correct** when {truth}. The error is the ground-truth distance "
            f"(reference frames) between the matched reference and the closest correct one, "
            f"measured at the {where}"
            + ("; in metres, the distance between the two frames' positions." if st.gt_positions else "."),
            f"- Precision-recall: the threshold is swept over the per-query "
            f"{st.statistic or 'criterion statistic (score for the paper preset, ratio for openseqslam)'}"
            f" (lower = more confident). Recall denominator: **{den}**; queries without a full "
            "sequence (the first frames) stay in it, so the *maximum achievable recall* is below 100%.",
            "- AUC: `np.trapezoid(precision, recall)` over the curve starting at (recall 0, precision 1).",
            "- *Recall@100%P*: largest recall with no false positive.",
            f"- *Max recall w/o large errors* (the paper's Tables III-IV): the largest threshold at "
            f"which no accepted match has an error > {large} (a query without truth "
            "counts as a large error); recall = accepted / denominator, with the mean and maximum "
            "error of the accepted matches.",
        ]
        if st.ks:
            lines.append(
                "- *Recall@K*: a correct reference among the K best distinct sequence anchors "
                "(anchors farther apart than `r_exclude // 2`), or among the K best single images "
                "(raw difference matrix)."
            )
        if extra:
            lines.append(extra)
        self.p("\n".join(lines))

    def write(self, started: float, entries: dict[str, Any]) -> dict[str, Any]:
        """Writes everything (report.md, results.json, tables, figures, pages) and commits
        the folder. ``results.json`` holds the run's metadata (the study, its command, the
        settings, the versions and the seconds since ``started``, a ``time.perf_counter()``),
        then the study's ``entries``, then the file list; returns that dict."""
        st = self.settings
        results: dict[str, Any] = {
            "study": self.study,
            "command": self.command,
            "python": self.python,
            "settings": st.options(),
            "versions": {"seqslam_rs": __version__, "numpy": np.__version__,
                         "python": platform.python_version()},
            "elapsed_s": time.perf_counter() - started,
            **entries,
        }
        results["files"] = {"report": "report.md", "tables": self.tables, "figures": self.figures,
                            "pages": self.pages}
        text = dumps_json(results)
        self.out.parent.mkdir(parents=True, exist_ok=True)
        clean_stale(self.out)
        tmp = fresh_dir(self.out.parent, f".{self.out.name}.tmp-")
        try:
            for fn, data in self._files.items():
                (tmp / fn).write_bytes(data)
            if self._runs:
                (tmp / "pages").mkdir()
                for fn, label, r, ref, qry, gt in self._runs:
                    viewer.write_html(tmp / fn, r, ref, qry, gt, st.tol,
                                      title=f"{self.study}: {label}", position=st.position)
            (tmp / "report.md").write_text("\n".join(self.lines).rstrip() + "\n", encoding="utf-8")
            (tmp / "results.json").write_text(text + "\n", encoding="utf-8")
            replace_dir(tmp, self.out)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        return results


def error_elements(st: Settings) -> list[tuple[str, str, str, bool]]:
    """The protocol elements of the evaluation shared by every study."""
    where = "centre of the matched sequence" if st.position == "centre" else "reported pair"
    if st.gt_positions is not None:
        correct = f"within {st.radius:g} m (positions)"
    else:
        correct = f"within {st.tol:g} frames"
    large = f"> {st.large_error_m:g} m" if st.large_error_m is not None else f"> {st.large:g} frames"
    return [
        ("localisation error measured at", where, "centre of the matched sequence", st.position == "centre"),
        ("correct match", correct, "frames or metres", True),
        ("large error", large, "frames or metres", True),
    ]


def eval_row(e: ev.Evaluation, ks: Sequence[int]) -> list[str]:
    """The cells of one run in a table of :func:`eval_headers` (recall@K for ``ks``)."""
    nle = e.no_large_errors
    row = [
        str(e.n_query),
        percent(e.max_achievable_recall),
        number(e.auc),
        percent(e.recall_at_100p.recall),
        f"{number(e.best_f1.f1)} (P {percent(e.best_f1.precision)}, R {percent(e.best_f1.recall)})",
        percent(nle.recall),
        number(nle.mean_error, 2),
        number(nle.max_error, 1),
    ]
    if e.metres_per_frame is not None or e.metres_from_positions:
        row += [number(nle.mean_error_m, 1), number(nle.max_error_m, 1)]
    if e.recall_at_k is not None and e.recall_at_k_single is not None:
        row += [
            " / ".join(percent(e.recall_at_k[k]) for k in ks),
            " / ".join(percent(e.recall_at_k_single[k]) for k in ks),
        ]
    return row


def eval_headers(metres: bool, ks: Sequence[int]) -> list[str]:
    """The headers of an evaluation table: the metrics, the errors in metres when
    ``metres``, recall@K for ``ks``."""
    h = [
        "queries",
        "max achievable recall",
        "AUC",
        "recall@100%P",
        "best F1",
        "max recall w/o large errors",
        "mean error (frames)",
        "max error (frames)",
    ]
    if metres:
        h += ["mean error (m)", "max error (m)"]
    if ks:
        kk = "/".join(str(k) for k in ks)
        h += [f"recall@{kk} (sequences)", f"recall@{kk} (single image)"]
    return h


def accepted_at_no_large_errors(r: MatchResult, e: ev.Evaluation) -> np.ndarray:
    """bool ``[M]``: the matches of ``r`` accepted at the threshold of ``e``'s maximum recall
    without large errors (a query without a sequence, or a NaN statistic, is rejected)."""
    stat = np.nan_to_num(np.asarray(getattr(r, e.statistic), dtype=float), nan=np.inf)
    return (np.asarray(r.reference_index) >= 0) & (stat < e.no_large_errors.threshold)


def dataset_name(st: Settings, source: str) -> str:
    """The dataset name of a study's titles: ``st.name``, else from the source path (a
    file's stem, or a folder with its parent)."""
    if st.name:
        return st.name
    p = Path(source)
    return p.stem if p.suffix else (p.parent.name + "/" + p.name if p.parent.name else p.name)


#: PR curves longer than this are thinned in results.json (the metrics use the full curve).
CURVE_POINTS = 1000


def eval_json(e: ev.Evaluation) -> dict[str, Any]:
    """One evaluation for results.json, its PR curve thinned to :data:`CURVE_POINTS`."""
    return e.to_dict(curve=True, max_points=CURVE_POINTS)


def pair_commands(
    study: str,
    reference: str,
    query: str | None,
    out: Any,
    opts: dict[str, Any],
    defaults: dict[str, Any],
    command: str | None,
) -> tuple[str, str]:
    """:func:`commands` of the studies of a reference and a query traverse: ``REF [QUERY]``
    positionals (the query left out when it is the reference), then ``--out``."""
    positional = [reference] if query in (None, reference) else [reference, query]
    ordered = {"out": os.fspath(out)}
    ordered.update(opts)
    ordered["overrides"] = dict(opts.get("overrides") or {})
    return commands(study, positional, ordered, defaults, command)
