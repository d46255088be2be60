"""Leave-one-dataset-out choice of the `robust` preset and of its acceptance threshold.

Usage (from the repository root, with ../shared/datasets beside it)::

    python docs/results/presets.py [--out docs/results]

Writes ``presets.md`` and ``presets.json``. For every dataset left out, the candidate with
the highest mean AUC on the *other* datasets is chosen, its ``z`` threshold is fitted on
the other datasets (precision 0.95 over their queries pooled), and AUC, R@1 and
precision / recall at that threshold are reported on the dataset left out: only those
figures are results. The transfer of the threshold across ``ds`` is shown for the ``score``
and the ``z`` statistic. Every number comes from ``seqslam_rs.studies.run_compare`` and
``seqslam_rs.evaluate``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from seqslam_rs import Params
from seqslam_rs import evaluate as ev
from seqslam_rs.studies.compare import run_compare

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT.parent / "shared" / "datasets"
TARGET = 0.95  # precision the threshold is fitted for
COMMAND = "python docs/results/presets.py"

#: The candidates: robust's search on patch templates (its front end before 2026-12-20),
#: on HOG front ends, and on both (per query the part with the lower score).
CANDIDATES: dict[str, Params] = {
    "robust (patch, 2026-12)": Params.preset("robust", features="patch", criterion="z", threshold=0.0),
    "patch + hog 64x32, ds 20": Params.preset(
        "robust", features="patch+hog", criterion="z", threshold=0.0),
    "hog 64x32 cell 8, ds 20": Params.preset(
        "robust", features="hog", criterion="z", threshold=0.0),
    "hog 128x64 cell 16, ds 20": Params.preset(
        "robust", features="hog", hog_cell=16, hog_size="128x64", criterion="z", threshold=0.0),
    "hog 64x32 cell 8, ds 10": Params.preset(
        "robust", features="hog", ds=10, ds_min=5, criterion="z", threshold=0.0),
    "hog 128x64 cell 16, ds 10": Params.preset(
        "robust", features="hog", hog_cell=16, hog_size="128x64", ds=10, ds_min=5,
        criterion="z", threshold=0.0),
}

def datasets(synthetic: Path) -> dict[str, dict]:
    """Each dataset as the `run_compare` arguments of docs/results/robust.sh (the frame size
    is each candidate's own, `Params.load_size`)."""
    n, c = DATA / "nordland-trimmed", DATA / "corridor"
    v = str(DATA / "dashcam-solidwhiteright" / "solidWhiteRight.mp4")
    dash = {"every": 2, "effects_size": (320, 180), "tolerance": 2, "large_error": 5}
    return {
        "Nordland": {"reference": n / "summer", "query": n / "winter", "tolerance": 2, "large_error": 5},
        "Corridor": {"reference": c / "ref", "query": c / "query", "gt": str(c / "ground_truth.csv"),
                     "tolerance": 0, "large_error": 2},
        "dash-cam night 40 ms": {"reference": v, "query": v, **dash,
                                 "query_sim": "dark:exposure=0.000003,gain=83333"},
        "dash-cam night 200 ms": {"reference": v, "query": v, **dash,
                                  "query_sim": "long:ms=200+dark:exposure=0.000015,gain=16667"},
        "synthetic": {"reference": synthetic / "frames" / "reference",
                      "query": synthetic / "frames" / "query",
                      "gt": str(synthetic / "ground_truth.csv"), "tolerance": 2, "large_error": 5},
    }


def measure(spec: dict, params: dict[str, Params]) -> dict[str, dict]:
    """Per candidate: its evaluation and, per query, z and correctness (`correct` counts
    toward recall only where the query has a truth)."""
    out = {}
    by_size: dict[tuple[int, int], dict[str, Params]] = {}
    for label, p in params.items():
        by_size.setdefault(p.load_size, {})[label] = p
    for size, group in by_size.items():
        args = dict(spec)
        res = run_compare(args.pop("reference"), args.pop("query"), variants=group, size=size,
                          progress=False, ks=(), **args)
        for label in group:
            r, e = res.results[label], res.evals[label]
            ok = ev.correct_matches(r, res.gt, res.st.tolerance)
            out[label] = {
                "auc": e.auc, "r_at_1": e.accept_all.recall, "z": r.z.astype(np.float64), "score":
                r.score.astype(np.float64), "correct": ok, "has": r.reference_index >= 0,
                "denominator": ev.recall_denominator(res.gt), "result": r, "gt": res.gt,
                "tolerance": res.st.tolerance,
            }
    return out


def operating(m: dict, t: float, stat: str = "z") -> tuple[float, float, int]:
    """Precision, recall and accepted count at ``stat < t``."""
    acc = m["has"] & (np.nan_to_num(m[stat], nan=np.inf) < t)
    n_acc, n_ok = int(acc.sum()), int((acc & m["correct"]).sum())
    return (n_ok / n_acc if n_acc else 1.0), n_ok / max(m["denominator"], 1), n_acc


def fit(ms: list[dict], stat: str = "z") -> float:
    """The largest threshold on ``stat`` at which the accepted queries of the datasets
    ``ms``, pooled, are correct at precision TARGET or more (``-inf`` if none is)."""
    z = np.concatenate([m[stat][m["has"]] for m in ms])
    ok = np.concatenate([m["correct"][m["has"]] for m in ms])
    order = np.argsort(z, kind="stable")
    precision = np.cumsum(ok[order]) / np.arange(1, len(z) + 1)
    good = np.nonzero(precision >= TARGET)[0]
    return float(np.nextafter(z[order][good[-1]], np.inf)) if len(good) else -np.inf


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "docs" / "results"))
    args = ap.parse_args()
    if not DATA.is_dir():
        print(f"the shared datasets are absent: {DATA}", file=sys.stderr)
        return 1
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        synthetic = Path(tmp) / "synthetic"
        # The synthetic route of `seqslam-rs demo` (seed 0), as robust.sh draws it.
        subprocess.run([sys.executable, "-m", "seqslam_rs", "demo", "--out", str(synthetic), "--quiet"],
                       check=True)
        data = {name: measure(spec, CANDIDATES) for name, spec in datasets(synthetic).items()}
        names = list(data)
        all_auc = {c: float(np.mean([data[n][c]["auc"] for n in names])) for c in CANDIDATES}
        winner = max(all_auc, key=all_auc.get)
        transfer = ds_transfer(datasets(synthetic), CANDIDATES[winner])
    rows = []
    for held in names:
        train = [n for n in names if n != held]
        mean_auc = {c: float(np.mean([data[n][c]["auc"] for n in train])) for c in CANDIDATES}
        pick = max(mean_auc, key=mean_auc.get)
        t = fit([data[n][pick] for n in train])
        m = data[held][pick]
        prec, rec, n_acc = operating(m, t)
        base = data[held]["robust (patch, 2026-12)"]
        t_base = fit([data[n]["robust (patch, 2026-12)"] for n in train])
        bprec, brec, _ = operating(base, t_base)
        rows.append({"held_out": held, "chosen": pick, "threshold_z": t, "auc": m["auc"],
                     "r_at_1": m["r_at_1"], "precision": prec, "recall": rec, "accepted": n_acc,
                     "baseline_auc": base["auc"], "baseline_r_at_1": base["r_at_1"],
                     "baseline_precision": bprec, "baseline_recall": brec,
                     "baseline_threshold_z": t_base})
    t_all = fit([data[n][winner] for n in names])
    out = {"command": COMMAND, "target_precision": TARGET, "leave_one_out": rows,
           "winner": winner, "winner_params": CANDIDATES[winner].to_dict(),
           "winner_threshold_z": t_all, "ds_transfer": transfer,
           "in_sample": {n: {c: {"auc": data[n][c]["auc"], "r_at_1": data[n][c]["r_at_1"]}
                             for c in CANDIDATES} for n in names}}
    folder = Path(args.out)
    (folder / "presets.json").write_text(json.dumps(out, indent=1) + "\n", encoding="utf-8")
    (folder / "presets.md").write_text(render(out), encoding="utf-8")
    print(f"wrote {folder / 'presets.md'}; winner {winner!r}, threshold z < {t_all:.3f}")
    return 0


def ds_transfer(specs: dict[str, dict], base: Params) -> list[dict]:
    """A threshold fitted at ds 20 (on Nordland) used at ds 10 and 30 with the ``base``
    candidate, on every dataset: the share of queries accepted and the precision, for the
    score and for z."""
    rows = []
    cfg = {f"ds {d}": base.replace(ds=d, ds_min=d // 2) for d in (10, 20, 30)}
    meas = {name: measure(spec, cfg) for name, spec in specs.items()}
    fitted = {stat: fit([meas["Nordland"]["ds 20"]], stat) for stat in ("score", "z")}
    for name, per in meas.items():
        for label, m in per.items():
            row = {"dataset": name, "ds": label}
            for stat in ("score", "z"):
                prec, rec, n_acc = operating(m, fitted[stat], stat)
                row[stat] = {"threshold": fitted[stat], "accepted": n_acc / len(m["has"]),
                             "precision": prec, "recall": rec}
            rows.append(row)
    return rows


def render(out: dict) -> str:
    f3 = "{:.3f}".format
    lines = [
        "# Presets chosen on data they were not tuned on",
        "",
        f"Generated by `{out['command']}` ([`presets.py`](presets.py)); every number comes from "
        "the library's own matching and evaluation (`seqslam_rs.studies.run_compare`, "
        "`seqslam_rs.evaluate`). Datasets, tolerances and simulated conditions are those of "
        "[`robust.md`](robust.md); each candidate loads the files at its own frame size "
        "(`Params.load_size`), with no other argument.",
        "",
        "## Protocol (leave one dataset out)",
        "",
        "For each dataset left out: the candidate with the highest mean AUC over the **other** "
        "datasets is chosen; its acceptance threshold on the z statistic (`criterion = \"z\"`, "
        f"`score * sqrt(ds)`) is fitted on the other datasets for precision {out['target_precision']} "
        "(over their queries pooled: the largest threshold at which the accepted ones are that "
        "precise); then AUC, R@1 (every query's best sequence accepted) and "
        "precision / recall at the fitted threshold are measured on the dataset left out. The "
        "baseline is `robust`'s search on patch templates (its front end before 2026-12-20) through "
        f"the same protocol. A match is correct when its reported pair is within the dataset's "
        f"tolerance (the error at the {ev.DEFAULT_POSITION} pair, `evaluate.DEFAULT_POSITION`).",
        "",
        "## Results (out of sample)",
        "",
        "| left out | chosen on the others | AUC | R@1 | threshold z < | precision | recall | "
        "baseline AUC | baseline R@1 | baseline precision | baseline recall |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in out["leave_one_out"]:
        lines.append(
            f"| {r['held_out']} | {r['chosen']} | {f3(r['auc'])} | {f3(r['r_at_1'])} | "
            f"{r['threshold_z']:.2f} | {f3(r['precision'])} | {f3(r['recall'])} | "
            f"{f3(r['baseline_auc'])} | {f3(r['baseline_r_at_1'])} | {f3(r['baseline_precision'])} | "
            f"{f3(r['baseline_recall'])} |")
    lines += [
        "",
        f"The shipped `robust` is the protocol's choice on all datasets: **{out['winner']}**, "
        f"threshold z < {out['winner_threshold_z']:.2f} (fitted on all of them: in-sample as a "
        "figure; its out-of-sample evidence is the table above).",
        "",
        "## The threshold across sequence lengths",
        "",
        f"The shipped candidate ({out['winner']}) with a threshold fitted at ds 20 on Nordland "
        "(precision target as above; in-sample there) applied at ds 10 and 30 on every dataset, "
        "on the mean score and on z. Cells: share of queries accepted / precision.",
        "",
        "| dataset | ds | score | z |",
        "|---|---|---|---|",
    ]
    for r in out["ds_transfer"]:
        sc, z = r["score"], r["z"]
        lines.append(f"| {r['dataset']} | {r['ds']} | {f3(sc['accepted'])} / {f3(sc['precision'])} | "
                     f"{f3(z['accepted'])} / {f3(z['precision'])} |")
    lines += [
        "",
        "## Every candidate on every dataset (in-sample: for reference only)",
        "",
        "| candidate | " + " | ".join(out["in_sample"]) + " |",
        "|---|" + "---|" * len(out["in_sample"]),
    ]
    for c in CANDIDATES:
        cells = [f"{f3(v[c]['auc'])} / {f3(v[c]['r_at_1'])}" for v in out["in_sample"].values()]
        lines.append(f"| {c} | " + " | ".join(cells) + " |")
    lines += ["", "Cells: AUC / R@1.", ""]
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
