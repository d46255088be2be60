"""How the lateral shifts of ``robust`` could be chosen, on the dash-cam night pairs with and
without a sideways shift (and on Nordland, its shifted traverses and Corridor): the rules
behind issue 26's missed night target, side by side.

Usage (from the repository root, with ../shared/datasets beside it)::

    python docs/results/shift_rules.py [--out docs/results]

Writes ``shift_rules.md``. The four dash-cam night pairs of ``presets.md`` (40 ms and 200 ms
simulated exposures, unshifted and with the query camera 10% of the width to the left; built
by ``presets.build_shifted``), Nordland with its two shifted traverses and Corridor are loaded
as the protocol loads them (``run_compare``, 64x32).
For each part of ``robust`` (patch and HOG templates, column-major with ``max_shift = 8``:
one patch or HOG block column each way, docs/algorithm.md section 2c) the raw difference
matrix of each single shift ``s`` in -1, 0, +1 columns is ``difference_matrix`` with
``shift_step = s`` (mean absolute difference per value of the overlapping columns). Each rule
below turns those three matrices into what robust's search then runs on
(``match_matrix`` with robust's settings, the parts combined per query by the lower score,
``matching.lower_of``), evaluated by ``seqslam_rs.evaluate`` (AUC / R@1):

* the library's runs: ``max_shift = 0``; the shipped ``robust`` (per cell the lowest of the
  three, shifted ones multiplied by 1.05); the same without the penalty; one shift for the
  whole traverse (``shift_rule = "traverse"``: the shift whose result has the lowest median
  score). The per-cell ones are also recomputed from the per-shift matrices, which checks
  them;
* one shift for every cell (0, -1 or +1 columns): with the true one this bounds what any
  choice of whole-column shifts can reach;
* per cell, the shifted differences plus ``lam`` times the local standard deviation of the
  unshifted row (over robust's normalisation window): a penalty in units of the spread
  between places, not of the difference's level;
* per query, the shift whose best sequence scores lowest (each shift searched on its own),
  the shifted ones plus ``pen`` in score units;
* each shift's matrix normalised on its own, then per cell the lowest of the normalised
  values, the shifted ones plus ``lam``.

In-sample comparison figures (no rule is chosen here).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import presets  # noqa: E402  (docs/results: the protocol's datasets)

import seqslam_rs as s  # noqa: E402
from seqslam_rs import evaluate as ev  # noqa: E402
from seqslam_rs.matching import lower_of  # noqa: E402
from seqslam_rs.studies.compare import run_compare  # noqa: E402

COMMAND = "python docs/results/shift_rules.py"
ROBUST_ROW = "per cell lowest, shifted x 1.05 (the library; robust before shift_rule)"
NAMES = ("dash-cam night 40 ms", "dash-cam night 200 ms", "dash-cam night 40 ms shifted 10%",
         "dash-cam night 200 ms shifted 10%", "Nordland", "Nordland shifted 10%", "Nordland shifted 5-15%",
         "Corridor")
#: robust's search with the per-cell rule and its cost of 5% per column: the preset before
#: shift_rule="traverse" (docs/results/presets.md chose between them).
ROBUST = s.Params.preset("robust", shift_rule="cell", shift_penalty=0.05)
SHIFTS = (0, -1, 1)


def per_shift(ref: np.ndarray, qry: np.ndarray, part: s.Params) -> dict[int, np.ndarray]:
    """Raw ``[N, M]`` difference matrices of each shift of ``SHIFTS`` (steps) alone: the
    library's ``shift_step``, no penalty."""
    rt, qt = s.make_templates(ref, part), s.make_templates(qry, part)
    return {k: s.difference_matrix(rt, qt, params=part.replace(shift_step=k, shift_penalty=0.0))
            for k in SHIFTS}


def local_std(d: np.ndarray, h: int) -> np.ndarray:
    """Population std of each cell's window of references ``a - h ..= a + h`` (clipped)."""
    n = len(d)
    c1 = np.vstack([np.zeros((1, d.shape[1])), np.cumsum(d, 0)])
    c2 = np.vstack([np.zeros((1, d.shape[1])), np.cumsum(d * d, 0)])
    a = np.arange(n)
    lo, hi = np.maximum(a - h, 0), np.minimum(a + h + 1, n)
    cnt = (hi - lo)[:, None]
    mean = (c1[hi] - c1[lo]) / cnt
    return np.sqrt(np.maximum((c2[hi] - c2[lo]) / cnt - mean * mean, 0))


Matrices = dict[int, np.ndarray]


def _spread_penalty(lam: float) -> Callable[[Matrices, Matrices], np.ndarray]:
    """Per cell the lowest, the shifted ones plus ``lam`` local stds of the unshifted row."""
    def rule(d: Matrices, z: Matrices) -> np.ndarray:
        return np.minimum(d[0], np.minimum(d[-1], d[1]) + lam * local_std(d[0], ROBUST.r_window // 2))
    return rule


def _normalised(lam: float) -> Callable[[Matrices, Matrices], np.ndarray]:
    """Per cell the lowest of the per-shift normalised values, the shifted ones plus ``lam``."""
    def rule(d: Matrices, z: Matrices) -> np.ndarray:
        return np.minimum(z[0], np.minimum(z[-1], z[1]) + lam)
    return rule

#: Rules that make one matrix of a part's per-shift raw (``d``) and normalised (``z``) ones.
CELL_RULES: dict[str, Callable[[Matrices, Matrices], np.ndarray]] = {
    "per cell lowest, shifted x 1.05 (recomputed)":
        lambda d, z: np.minimum(d[0], np.minimum(d[-1], d[1]) * 1.05),
    "per cell lowest, no penalty (recomputed)": lambda d, z: np.minimum(d[0], np.minimum(d[-1], d[1])),
    "one shift: 0": lambda d, z: d[0],
    "one shift: -1": lambda d, z: d[-1],
    "one shift: +1": lambda d, z: d[1],
    **{f"per cell lowest, shifted + {lam} local std": _spread_penalty(lam) for lam in (0.5, 1.0, 2.0)},
    **{f"each shift normalised, per cell lowest, shifted + {lam}": _normalised(lam) for lam in (0.0, 0.5)},
}
#: Per query, the shift whose own best sequence is lowest, shifted ones + this many score units.
SEQUENCE_PENALTIES = (0.0, 0.2, 0.4)


def by_query(results: dict[int, s.MatchResult], pen: float) -> s.MatchResult:
    """Per query the result of the shift with the lowest score (+ ``pen`` when shifted)."""
    sc = np.stack([results[k].score + (pen if k else 0.0) for k in SHIFTS])
    pick = np.argmin(sc, 0)[None]
    fields = {f: np.take_along_axis(np.stack([getattr(results[k], f) for k in SHIFTS]), pick, 0)[0]
              for f in ("reference_index", "velocity", "score", "ratio", "matched")}
    return dataclasses.replace(results[0], **fields)


def measure(name: str, spec: dict) -> dict[str, tuple[float, float]]:
    """AUC and R@1 of every rule on one dataset."""
    spec = dict(spec)
    variants = {"max_shift 0 (the library)": ROBUST.replace(max_shift=0),
                "per cell lowest, shifted x 1.05 (the library; robust before shift_rule)": ROBUST,
                "per cell lowest, no penalty (the library)": ROBUST.replace(shift_penalty=0.0),
                "one shift per traverse, the lowest median score (the library, shift_rule='traverse')":
                    ROBUST.replace(shift_penalty=0.0, shift_rule="traverse")}
    res = run_compare(spec.pop("reference"), spec.pop("query"), variants=variants, size=ROBUST.load_size,
                      progress=False, ks=(), **spec)
    tol = res.st.tolerance

    def score(r: s.MatchResult) -> tuple[float, float]:
        e = ev.evaluate(r, res.gt, tolerance=tol)
        return e.auc, e.accept_all.recall

    out = {k: score(res.results[k]) for k in variants}
    parts = []
    for part, _ in ROBUST.parts():
        d = per_shift(res.ref.frames, res.qry.frames, part)
        plain = part.replace(max_shift=0)
        z = {k: s.match_matrix(v, params=plain, keep_matrices=True).normalised for k, v in d.items()}
        each = {k: s.match_matrix(v, params=plain) for k, v in d.items()}
        parts.append((plain, d, z, each))
    both = ROBUST.replace(max_shift=0)
    for label, rule in CELL_RULES.items():
        a, b = (s.match_matrix(rule(d, z).astype(np.float32), params=plain) for plain, d, z, _ in parts)
        out[label] = score(lower_of(a, b, both))
    for pen in SEQUENCE_PENALTIES:
        a, b = (by_query(each, pen) for _, _, _, each in parts)
        out[f"per query the shift of the lowest sequence, shifted + {pen}"] = score(lower_of(a, b, both))
    print(name, {k: (round(x, 3), round(y, 3)) for k, (x, y) in out.items()}, flush=True)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent))
    args = ap.parse_args()
    warnings.simplefilter("ignore")  # the simulated nights' clipping notes
    with tempfile.TemporaryDirectory() as tmp:
        specs = presets.datasets(Path(tmp) / "unused", presets.build_shifted(Path(tmp)))
        table = {name: measure(name, specs[name]) for name in NAMES}
    rules = list(next(iter(table.values())))
    lines = ["# Choosing the lateral shifts: rules on the dash-cam night pairs", "",
             f"Generated by `{COMMAND}` ([`shift_rules.py`](shift_rules.py)); the method is in its "
             "docstring. Cells: AUC / R@1 of `robust`'s search (patch + hog 64x32, ds 20) on each "
             "pair, the parts combined per query by the lower score. The pairs are those of "
             "[presets.md](presets.md) (simulated nights of the shared dash-cam clip, the shifted "
             "ones cropped with the query camera 10% of the width to the left, about one 8-px "
             "column at 64x32; Nordland and its traverses shifted 10% and 5-15% to the right; "
             "Corridor as it is). In-sample comparison figures: no rule is chosen on them.", "",
             "| rule | " + " | ".join(NAMES) + " |", "|---|" + "---|" * len(NAMES)]
    for rule in rules:
        lines.append(f"| {rule} | " + " | ".join(f"{table[n][rule][0]:.3f} / {table[n][rule][1]:.3f}"
                                                 for n in NAMES) + " |")
    checks = {"per cell lowest, shifted x 1.05 (recomputed)":
              "per cell lowest, shifted x 1.05 (the library; robust before shift_rule)",
              "per cell lowest, no penalty (recomputed)": "per cell lowest, no penalty (the library)"}
    same = all(table[n][a] == table[n][b] for n in NAMES for a, b in checks.items())
    base, night, shifted = "max_shift 0 (the library)", NAMES[0], NAMES[3]
    keeps = [r for r in rules if table[night][r][0] >= table[night][base][0] - 0.01]
    best = max(keeps, key=lambda r: table[shifted][r][1])
    better = [r for r in rules if table[shifted][r][1] > table[shifted][best][1]]
    lines += ["", f"The recomputed rows {'equal' if same else 'DIFFER FROM'} the library's runs of the "
              "same rule (a check of the per-shift matrices). `one shift: -1` on the shifted pairs is "
              "the true shift for every cell: an upper bound for any choice among whole-column "
              f"shifts: R@1 {table[NAMES[3]]['one shift: -1'][1]:.3f} on the shifted 200 ms night, "
              f"{table[NAMES[2]]['one shift: -1'][1]:.3f} on the shifted 40 ms one (out of reach of "
              "shifts: its two crops have 75% of the original width in common, against the whole "
              "frame of the unshifted pair, under the heavier noise). Of the rules that keep the "
              "unshifted 40 ms night within 0.01 AUC of "
              f"max_shift 0 ({len(keeps)} of {len(rules)}), the best on the shifted 200 ms night is "
              f"`{best}`: R@1 {table[shifted][best][1]:.3f} there; "
              + (f"the {len(better)} rules that do better there lose the unshifted 40 ms night, "
                 "whose templates are mostly noise, where the lowest of several noisy "
                 "comparisons favours wrong places." if better else "no rule does better there.")]
    trav = "one shift per traverse, the lowest median score (the library, shift_rule='traverse')"
    lines += ["", "One shift per traverse (`shift_rule = \"traverse\"`), against the per-cell rule "
              "with its 5% cost (robust before `shift_rule`): "
              + "; ".join(f"{n} {table[n][trav][0]:.3f} / {table[n][trav][1]:.3f} "
                          f"({table[n][trav][0] - table[n][ROBUST_ROW][0]:+.3f} AUC)" for n in NAMES)
              + ". Which of them `robust` ships is the leave-one-out protocol's choice "
              "([presets.md](presets.md))."]
    Path(args.out, "shift_rules.md").write_text("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
