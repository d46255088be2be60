"""Leave-one-dataset-out choice of the `robust` preset and of its acceptance threshold.

Usage (from the repository root, with ../shared/datasets beside it)::

    python docs/results/presets.py [--out docs/results]

Writes ``presets.md`` and ``presets.json``. For every dataset left out, the eligible
candidate (below) with the highest mean AUC on the *other* datasets is chosen, its ``z``
threshold is fitted on the other datasets (precision 0.95 over their queries pooled), and AUC, R@1 and
precision / recall at that threshold are reported on the dataset left out: only those
figures are results. The transfer of the threshold across ``ds`` is shown for the ``score``
and the ``z`` statistic. Every number comes from ``seqslam_rs.studies.run_compare`` and
``seqslam_rs.evaluate``.

Besides the shared datasets as they are, shifted validation traverses are built from them
(issue 26, ``Params.max_shift``): every query frame a crop of its original frame moved
sideways by a fraction of the width, the reference frame cropped to the same size without
the shift, both cropped before the resize to each candidate's frame size (written as PNG
files to a temporary folder and loaded like any folder). The report also compares robust's
front end at max_shift 0, 8 and 16 and at max_shift 8 with each ``shift_penalty`` on every
dataset (in-sample comparison figures), repeats that on the simulated nights under other
noise seeds of the dark camera, and sets the out-of-sample figures against the acceptance
figures of issue 26. The choice honours the issue's constraint: a candidate is eligible only
if on every unshifted fit dataset its AUC is at most 0.01 below the baseline's (robust
before issue 26); the eligible candidate with the highest mean AUC wins.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np

from seqslam_rs import Params
from seqslam_rs import evaluate as ev
from seqslam_rs.studies.compare import run_compare

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT.parent / "shared" / "datasets"
TARGET = 0.95  # precision the threshold is fitted for
COMMAND = "python docs/results/presets.py"

#: The candidates: robust's search on patch templates (its front end before 2026-12-20),
#: on HOG front ends, and on both (per query the part with the lower score), without lateral
#: shifts (``max_shift = 0``: robust before issue 26) and with them (issue 26: at 64x32
#: frames 8 px is one patch and one HOG block column, 16 px two), the shifts of 8 px also
#: with a cost (``shift_penalty``: a shift of s columns multiplies its difference by
#: 1 + penalty |s|) or chosen once per traverse (``shift_rule = "traverse"``).
_ROBUST = {"criterion": "z", "threshold": 0.0, "max_shift": 0, "shift_penalty": 0.0, "shift_rule": "cell"}
#: The penalties of the patch + hog shift-8 candidates besides 0.
PENALTIES = (0.02, 0.05, 0.1, 0.2)
CANDIDATES: dict[str, Params] = {
    "robust (patch, 2026-12)": Params.preset("robust", features="patch", **_ROBUST),
    "patch + hog 64x32, ds 20": Params.preset("robust", features="patch+hog", **_ROBUST),
    "hog 64x32 cell 8, ds 20": Params.preset("robust", features="hog", **_ROBUST),
    "hog 128x64 cell 16, ds 20": Params.preset(
        "robust", features="hog", hog_cell=16, hog_size="128x64", **_ROBUST),
    "hog 64x32 cell 8, ds 10": Params.preset("robust", features="hog", ds=10, ds_min=5, **_ROBUST),
    "hog 128x64 cell 16, ds 10": Params.preset(
        "robust", features="hog", hog_cell=16, hog_size="128x64", ds=10, ds_min=5, **_ROBUST),
    "patch + hog 64x32, ds 20, shift 8": Params.preset(
        "robust", features="patch+hog", **{**_ROBUST, "max_shift": 8}),
    **{f"patch + hog 64x32, ds 20, shift 8, penalty {pen:g}": Params.preset(
        "robust", features="patch+hog", **{**_ROBUST, "max_shift": 8, "shift_penalty": pen})
       for pen in PENALTIES},
    "patch + hog 64x32, ds 20, shift 16": Params.preset(
        "robust", features="patch+hog", **{**_ROBUST, "max_shift": 16}),
    "hog 64x32 cell 8, ds 20, shift 8": Params.preset(
        "robust", features="hog", **{**_ROBUST, "max_shift": 8}),
    # One shift for the whole traverse (shift_rule="traverse"): the shift whose result has
    # the lowest median score (docs/results/shift_rules.md).
    "patch + hog 64x32, ds 20, shift 8 per traverse": Params.preset(
        "robust", features="patch+hog", **{**_ROBUST, "max_shift": 8, "shift_rule": "traverse"}),
}
#: The baseline of the out-of-sample table: robust before issue 26 (no lateral shift).
BASELINE = "patch + hog 64x32, ds 20"
#: robust's front end at each max_shift, for the comparison table.
SHIFTS = {0: "patch + hog 64x32, ds 20", 8: "patch + hog 64x32, ds 20, shift 8",
          16: "patch + hog 64x32, ds 20, shift 16"}
#: Shifts of 8 px without a cost: the candidate whose eligibility each fold reports.
NO_PENALTY = SHIFTS[8]

#: The dark cameras of the simulated nights (docs/results/robust.md): 40 ms and, after a
#: 200 ms exposure (5 frames at 25 frames/s), its lower gain.
NIGHT_40, NIGHT_200 = "dark:exposure=0.000003,gain=83333", "dark:exposure=0.000015,gain=16667"
#: Seeds of the dark camera's noise for the seed check (0: the protocol's).
NOISE_SEEDS = tuple(range(8))

#: The share of the width every crop of a shifted traverse loses: queries are shifted by up
#: to this share (the reference crop and the query crop are both ``1 - CROP_LOSS`` wide).
CROP_LOSS = 0.15
#: Frames per segment of the varied shift, and the range its shares are drawn from
#: (uniformly, seed SEED).
SEGMENT, VARIED, SEED = 100, (0.05, 0.15), 26


def crop_pair(frames: list[tuple[str, np.ndarray, np.ndarray]], shares: np.ndarray,
              out: Path) -> tuple[Path, Path]:
    """Writes ``out/reference`` and ``out/query``: per ``(name, reference frame, query
    frame)`` of the original traverses (as OpenCV reads them) the crop ``1 - CROP_LOSS`` of
    the width wide, full height, the query's moved sideways by ``shares[i]`` of the width
    (positive: to the right) from the reference's; lossless PNG, the same names."""
    ref, qry = out / "reference", out / "query"
    ref.mkdir(parents=True)
    qry.mkdir(parents=True)
    for (name, r, q), share in zip(frames, shares, strict=True):
        w = r.shape[1]
        cw, d = w - round(CROP_LOSS * w), round(float(share) * w)
        x0 = max(0, -d)
        assert x0 + d >= 0 and max(x0, x0 + d) + cw <= w, (share, w)
        cv2.imwrite(str(ref / f"{name}.png"), r[:, x0:x0 + cw], [cv2.IMWRITE_PNG_COMPRESSION, 1])
        cv2.imwrite(str(qry / f"{name}.png"), q[:, x0 + d:x0 + d + cw], [cv2.IMWRITE_PNG_COMPRESSION, 1])
    return ref, qry


def varied_shares(n: int) -> np.ndarray:
    """Per frame of ``n``, the share of its segment (``SEGMENT`` frames, drawn from ``VARIED``)."""
    per = np.random.default_rng(SEED).uniform(*VARIED, size=-(-n // SEGMENT))
    return np.repeat(per, SEGMENT)[:n]


def build_shifted(folder: Path) -> dict[str, dict]:
    """The shifted validation traverses, built from the shared data into ``folder``: the
    dataset specifications (as :func:`datasets`) and, per dataset, the shifts in pixels of
    the original frames (``"shift_px"``, for the report)."""
    n = DATA / "nordland-trimmed"
    names = sorted(p.stem for p in (n / "summer").glob("images-*.png"))
    read = lambda p: cv2.imread(str(p), cv2.IMREAD_UNCHANGED)  # noqa: E731
    nord = [(k, read(n / "summer" / f"{k}.png"), read(n / "winter" / f"{k}.png")) for k in names]
    width = nord[0][1].shape[1]
    specs = {}
    for label, shares in (("Nordland shifted 10%", np.full(len(nord), 0.10)),
                          ("Nordland shifted 5-15%", varied_shares(len(nord)))):
        ref, qry = crop_pair(nord, shares, folder / label.replace(" ", "_").replace("%", ""))
        px = np.round(shares * width).astype(int)
        specs[label] = {"spec": {"reference": ref, "query": qry, "tolerance": 2, "large_error": 5},
                        "shift_px": sorted(set(px.tolist())), "width": width}
    cap = cv2.VideoCapture(str(DATA / "dashcam-solidwhiteright" / "solidWhiteRight.mp4"))
    video = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        video.append((f"{len(video):05d}", frame, frame))
    cap.release()
    h, w = video[0][1].shape[:2]
    cw = w - round(CROP_LOSS * w)
    # The query camera to the left of the reference's: the query crop 10% of the width left;
    # the two simulated nights of the unshifted dash-cam, the dark camera at its working
    # scale (320x180 of 960x540: the crop's 816x540 at 272x180).
    ref, qry = crop_pair(video, np.full(len(video), -0.10), folder / "dashcam_shifted")
    dash = {"reference": ref, "query": qry, "every": 2, "tolerance": 2, "large_error": 5,
            "effects_size": (round(cw * 180 / h), 180)}
    for label, sim in (("dash-cam night 40 ms shifted 10%", NIGHT_40),
                       ("dash-cam night 200 ms shifted 10%", "long:fps=25,ms=200+" + NIGHT_200)):
        specs[label] = {"spec": {**dash, "query_sim": sim}, "shift_px": [-round(0.10 * w)], "width": w}
    return specs


def datasets(synthetic: Path, shifted: dict[str, dict]) -> dict[str, dict]:
    """Each dataset as the `run_compare` arguments of docs/results/robust.sh (the frame size
    is each candidate's own, `Params.load_size`), then the shifted ones (:func:`build_shifted`)."""
    n, c = DATA / "nordland-trimmed", DATA / "corridor"
    v = str(DATA / "dashcam-solidwhiteright" / "solidWhiteRight.mp4")
    dash = {"every": 2, "effects_size": (320, 180), "tolerance": 2, "large_error": 5}
    return {
        "Nordland": {"reference": n / "summer", "query": n / "winter", "tolerance": 2, "large_error": 5},
        "Corridor": {"reference": c / "ref", "query": c / "query", "gt": str(c / "ground_truth.csv"),
                     "tolerance": 0, "large_error": 2},
        "dash-cam night 40 ms": {"reference": v, "query": v, **dash,
                                 "query_sim": NIGHT_40},
        "dash-cam night 200 ms": {"reference": v, "query": v, **dash,
                                  "query_sim": "long:ms=200+" + NIGHT_200},
        "synthetic": {"reference": synthetic / "frames" / "reference",
                      "query": synthetic / "frames" / "query",
                      "gt": str(synthetic / "ground_truth.csv"), "tolerance": 2, "large_error": 5},
        **{name: d["spec"] for name, d in shifted.items()},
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
    import time

    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        synthetic = Path(tmp) / "synthetic"
        # The synthetic route of `seqslam-rs demo` (seed 0), as robust.sh draws it.
        subprocess.run([sys.executable, "-m", "seqslam_rs", "demo", "--out", str(synthetic), "--quiet"],
                       check=True)
        shifted = build_shifted(Path(tmp) / "shifted")
        specs = datasets(synthetic, shifted)
        data = {}
        for name, spec in specs.items():
            t0 = time.perf_counter()
            data[name] = measure(spec, CANDIDATES)
            print(f"{name}: {time.perf_counter() - t0:.0f} s", file=sys.stderr)
        names = list(data)
        winner, all_choice = choose(data, names)
        transfer = ds_transfer(specs, CANDIDATES[winner])
        seeds = seed_check(specs, winner)
    rows = []
    for held in names:
        train = [n for n in names if n != held]
        pick, why = choose(data, train)
        t = fit([data[n][pick] for n in train])
        m = data[held][pick]
        prec, rec, n_acc = operating(m, t)
        base = data[held][BASELINE]
        t_base = fit([data[n][BASELINE] for n in train])
        bprec, brec, _ = operating(base, t_base)
        rows.append({"held_out": held, "chosen": pick, "threshold_z": t, "auc": m["auc"],
                     "r_at_1": m["r_at_1"], "precision": prec, "recall": rec, "accepted": n_acc,
                     "baseline_auc": base["auc"], "baseline_r_at_1": base["r_at_1"],
                     "baseline_precision": bprec, "baseline_recall": brec,
                     "baseline_threshold_z": t_base, "eligible": why["eligible"],
                     "no_penalty_eligible": why["no_penalty_eligible"],
                     "no_penalty_worst": why["worst"][NO_PENALTY]})
    t_all = fit([data[n][winner] for n in names])
    out = {"command": COMMAND, "target_precision": TARGET, "leave_one_out": rows,
           "baseline": BASELINE, "max_loss": MAX_LOSS, "no_penalty": NO_PENALTY,
           "winner": winner, "winner_params": CANDIDATES[winner].to_dict(),
           "winner_choice": all_choice,
           "winner_threshold_z": t_all, "ds_transfer": transfer,
           "shifted": {n: {"shift_px": d["shift_px"], "width": d["width"]} for n, d in shifted.items()},
           "shifts": {str(k): v for k, v in SHIFTS.items()}, "noise_seeds": list(NOISE_SEEDS),
           "seed_check": seeds, "issue_check": issue_check(rows, data, winner),
           "in_sample": {n: {c: {"auc": data[n][c]["auc"], "r_at_1": data[n][c]["r_at_1"]}
                             for c in CANDIDATES} for n in names}}
    folder = Path(args.out)
    (folder / "presets.json").write_text(json.dumps(out, indent=1) + "\n", encoding="utf-8")
    (folder / "presets.md").write_text(render(out), encoding="utf-8")
    print(f"wrote {folder / 'presets.md'}; winner {winner!r}, threshold z < {t_all:.3f} "
          f"({time.perf_counter() - t_start:.0f} s)")
    return 0


def unshifted(name: str) -> bool:
    """Whether the dataset ``name`` is a pair with no shift added (see :func:`kind`)."""
    return kind(name) == "no shift added"


def choose(data: dict[str, dict], fit_names: list[str]) -> tuple[str, dict]:
    """The protocol's choice on the datasets ``fit_names``: a candidate is eligible when on
    every unshifted one of them (:func:`unshifted`) its AUC is at most ``MAX_LOSS`` below
    the baseline's (the baseline always is); the eligible candidate with the highest mean
    AUC over ``fit_names`` wins (the first in ``CANDIDATES`` order on a tie). Also returns
    the mean AUCs, the eligible candidates and per candidate its worst unshifted dataset
    with its AUC change against the baseline."""
    mean_auc = {c: float(np.mean([data[n][c]["auc"] for n in fit_names])) for c in CANDIDATES}
    flat = [n for n in fit_names if unshifted(n)]
    worst = {}
    for c in CANDIDATES:
        d = {n: data[n][c]["auc"] - data[n][BASELINE]["auc"] for n in flat}
        n = min(d, key=d.get) if d else None
        worst[c] = {"dataset": n, "d_auc": d[n] if d else 0.0}
    eligible = [c for c in CANDIDATES if c == BASELINE or worst[c]["d_auc"] >= -MAX_LOSS]
    pick = max(eligible, key=mean_auc.get)
    return pick, {"mean_auc": mean_auc, "eligible": eligible, "worst": worst,
                  "no_penalty_eligible": NO_PENALTY in eligible}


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


def seed_check(specs: dict[str, dict], winner: str) -> dict[str, dict]:
    """robust's front end at every ``SHIFTS`` and the ``winner`` on the simulated nights,
    with the dark camera's noise drawn from each of ``NOISE_SEEDS``: per dataset and
    candidate the AUC and R@1 of every seed (the protocol's figures are one draw, seed 0)."""
    out: dict[str, dict] = {}
    cfg = {label: CANDIDATES[label] for label in (*SHIFTS.values(), winner)}
    for name, spec in specs.items():
        if "dark:" not in spec.get("query_sim", ""):
            continue
        runs = [measure({**spec, "query_sim": f"{spec['query_sim']},seed={k}"}, cfg) for k in NOISE_SEEDS]
        out[name] = {label: {"auc": [r[label]["auc"] for r in runs],
                             "r_at_1": [r[label]["r_at_1"] for r in runs]} for label in cfg}
    return out


#: The acceptance figures of issue 26 (on data the project does not have), tried on the
#: proxies here: R@1 at least this on a side-shifted day / night pair, and no loss of AUC or
#: R@1 larger than this against robust before issue 26 on a pair with no shift.
DAY_R1, NIGHT_R1, MAX_LOSS = 0.90, 0.85, 0.01


def kind(name: str) -> str:
    """What the issue's figures call the dataset ``name``: a side-shifted day or night pair
    (the shifted Nordland ones are day pairs, the shifted dash-cam ones night pairs) or a
    pair with no shift added."""
    if "shifted" not in name:
        return "no shift added"
    return "side-shifted night" if "night" in name else "side-shifted day"


def meets(k: str, auc: float, r1: float, base_auc: float, base_r1: float) -> tuple[str, bool]:
    """The issue's target for a dataset of kind ``k`` and whether the figures meet it."""
    if k == "no shift added":
        return (f"AUC and R@1 within -{MAX_LOSS} of the baseline",
                bool(min(auc - base_auc, r1 - base_r1) >= -MAX_LOSS))
    need = NIGHT_R1 if "night" in k else DAY_R1
    return f"R@1 >= {need}", bool(r1 >= need)


def issue_check(rows: list[dict], data: dict[str, dict], winner: str) -> list[dict]:
    """Per left-out dataset, the protocol's out-of-sample figures against the issue's, and
    whether the fold chose the ``winner`` (the choice on all datasets); with the winner's
    in-sample figures there, against the same target."""
    out = []
    for r in rows:
        k = kind(r["held_out"])
        d_auc, d_r1 = r["auc"] - r["baseline_auc"], r["r_at_1"] - r["baseline_r_at_1"]
        target, met = meets(k, r["auc"], r["r_at_1"], r["baseline_auc"], r["baseline_r_at_1"])
        w = data[r["held_out"]][winner]
        _, w_met = meets(k, w["auc"], w["r_at_1"], r["baseline_auc"], r["baseline_r_at_1"])
        out.append({"dataset": r["held_out"], "kind": k, "d_auc": d_auc, "d_r_at_1": d_r1,
                    "target": target, "met": met, "fold_chose_winner": r["chosen"] == winner,
                    "winner_auc": w["auc"], "winner_r_at_1": w["r_at_1"],
                    "winner_met_in_sample": w_met})
    return out


def shifted_text(out: dict) -> str:
    """The sentence that lists the shifted traverses and their shifts."""
    parts = []
    for n, d in out["shifted"].items():
        px = d["shift_px"]
        what = f"{px[0]:+d} px" if len(px) == 1 else f"{px[0]:+d} to {px[-1]:+d} px"
        parts.append(f"**{n}** ({what} of {d['width']} px)")
    return (f"They are {', '.join(parts)}; positive shifts move the query crop right. "
            f"Nordland 5-15% draws one share per segment of {SEGMENT} frames uniformly from "
            f"{VARIED[0]:.0%} - {VARIED[1]:.0%} (seed {SEED}); the dash-cam pairs crop the "
            "960x540 video frames (query 96 px left of the reference) and simulate the two "
            "nights of robust.md on the query crops (the dark camera at 272x180, the scale of "
            "the unshifted pairs' 320x180).")


def choice_text(out: dict) -> str:
    """Whether the choice changed robust's max_shift / shift_penalty, and what it misses of
    the issue's figures."""
    shift, pen = out["winner_params"]["max_shift"], out["winner_params"]["shift_penalty"]
    if shift == 0:
        text = ("Its `max_shift` is 0: the protocol does not choose lateral shifts, so `robust` "
                "keeps `max_shift = 0` (robust before issue 26, python/seqslam_rs/params.py).")
    elif out["winner_params"].get("shift_rule") == "traverse":
        text = (f"Its `max_shift` is {shift} with `shift_rule = \"traverse\"`: `robust` compares "
                f"lateral shifts up to {shift} px and keeps one for the whole query traverse, the "
                "one whose result has the lowest median score (python/seqslam_rs/params.py; "
                "docs/algorithm.md, section 2c).")
    else:
        text = (f"Its `max_shift` is {shift} and its `shift_penalty` {pen:g}: `robust` compares "
                f"lateral shifts up to {shift} px, a shift of s columns multiplying its difference "
                f"by 1 + {pen:g} |s| (python/seqslam_rs/params.py).")
    return text + " Which of the issue's figures it meets: the next table."


def eligibility(ok: bool, worst: dict) -> str:
    """A cell: eligible or not, with the worst unshifted fit dataset and its AUC change."""
    where = f"{worst['dataset']} {worst['d_auc']:+.3f}" if worst["dataset"] else "no unshifted dataset"
    return f"eligible (worst: {where})" if ok else f"**ineligible** ({where})"


def targets_text(out: dict) -> str:
    """The plain statement of which of the issue's figures the final choice meets."""
    checks = out["issue_check"]
    met = [c["dataset"] for c in checks if c["met"]]
    missed = [c["dataset"] for c in checks if not c["met"]]
    text = (f"**What the final choice ({out['winner']}) meets.** Out of sample (the `met` column) "
            "the targets are **met** on: " + (", ".join(met) if met else "none") + "; and **missed** "
            "on: " + (", ".join(missed) if missed else "none") + ".")
    other = [c for c in checks if not c["fold_chose_winner"]]
    if other:
        rows = {r["held_out"]: r for r in out["leave_one_out"]}
        parts = []
        for c in other:
            r = rows[c["dataset"]]
            parts.append(
                f"on {c['dataset']} the fold chose {r['chosen']}, not the final choice; the final "
                f"choice's figures there are in-sample only (AUC {c['winner_auc']:.4f} / R@1 "
                f"{c['winner_r_at_1']:.4f}: the target {'met' if c['winner_met_in_sample'] else 'missed'} "
                "in-sample, not shown out of sample)")
        text += (" The out-of-sample figures are each fold's choice's: " + "; ".join(parts) + ".")
    groups = []
    for k, name in (("side-shifted day", f"the side-shifted day target (R@1 >= {DAY_R1})"),
                    ("side-shifted night", f"the side-shifted night target (R@1 >= {NIGHT_R1})"),
                    ("no shift added", "the no-loss target on pairs with no shift added "
                     f"(AUC and R@1 within {MAX_LOSS})")):
        cs = [c for c in checks if c["kind"] == k]
        n_ok = sum(c["met"] for c in cs)
        state = "**met**" if n_ok == len(cs) else ("**missed**" if n_ok == 0 else "**partly met**")
        groups.append(f"{name}: {state} out of sample ({n_ok} of {len(cs)} proxies)")
    return text + " By target: " + "; ".join(groups) + "."


def render(out: dict) -> str:
    f3 = "{:.3f}".format
    lines = [
        "# Presets chosen on data they were not tuned on",
        "",
        f"Generated by `{out['command']}` ([`presets.py`](presets.py)); every number comes from "
        "the library's own matching and evaluation (`seqslam_rs.studies.run_compare`, "
        "`seqslam_rs.evaluate`). Datasets, tolerances and simulated conditions are those of "
        "[`robust.md`](robust.md), plus the shifted validation traverses below; each candidate "
        "loads the files at its own frame size (`Params.load_size`), with no other argument.",
        "",
        "## Protocol (leave one dataset out)",
        "",
        "For each dataset left out, a candidate is chosen on the **other** datasets (the fit "
        "datasets) by a rule declared here, before the results: a candidate is **eligible** only "
        "if on every fit dataset with no shift added (Nordland, Corridor, the two unshifted "
        "dash-cam nights, synthetic: those among the fit datasets) its AUC is at most "
        f"{out['max_loss']} below the baseline's (issue 26: \"without losing more than "
        f"{out['max_loss']} on a pair with no shift\"; the baseline, below, is always eligible); "
        "among the eligible candidates the one with the highest mean AUC over the fit datasets "
        "is chosen. Its acceptance threshold on the z statistic (`criterion = \"z\"`, "
        f"`score * sqrt(ds)`) is fitted on the other datasets for precision {out['target_precision']} "
        "(over their queries pooled: the largest threshold at which the accepted ones are that "
        "precise); then AUC, R@1 (every query's best sequence accepted) and "
        "precision / recall at the fitted threshold are measured on the dataset left out. The "
        f"baseline is `robust` before issue 26 (**{out['baseline']}**, `max_shift = 0`) through "
        f"the same protocol. A match is correct when its reported pair is within the dataset's "
        f"tolerance (the error at the {ev.DEFAULT_POSITION} pair, `evaluate.DEFAULT_POSITION`).",
        "",
        "## Shifted validation traverses (issue 26, `max_shift`)",
        "",
        "The shared datasets have little lateral shift, so validation traverses with it are "
        "**built from the shared data** by [`presets.py`](presets.py) (`build_shifted`): every "
        f"frame is cropped to {1 - CROP_LOSS:.0%} of its width (full height), the query's crop "
        "moved sideways from the reference's by a share of the width, both crops made at the "
        "original resolution, before the resize to the candidate's frame size (as a camera on "
        "another line would see the place), written as PNG files and loaded as folders. They "
        "are therefore **not independent** of the unshifted pairs of the same data (the same "
        "places, frames and simulated conditions); Corridor (a real viewpoint change) is used "
        "as it is. " + shifted_text(out) + " Each shifted traverse is one more dataset of the "
        "protocol (left out in turn like the others).",
        "",
        "## Results (out of sample)",
        "",
        "| left out | chosen on the others | AUC | R@1 | threshold z < | precision | recall | "
        "baseline AUC | baseline R@1 | baseline precision | baseline recall | "
        "shift 8 without penalty on the others |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in out["leave_one_out"]:
        lines.append(
            f"| {r['held_out']} | {r['chosen']} | {f3(r['auc'])} | {f3(r['r_at_1'])} | "
            f"{r['threshold_z']:.2f} | {f3(r['precision'])} | {f3(r['recall'])} | "
            f"{f3(r['baseline_auc'])} | {f3(r['baseline_r_at_1'])} | {f3(r['baseline_precision'])} | "
            f"{f3(r['baseline_recall'])} | {eligibility(r['no_penalty_eligible'], r['no_penalty_worst'])} |")
    lines += [
        "",
        f"Last column: whether **{out['no_penalty']}** (lateral shifts at no cost) was eligible "
        "on the fit datasets of that row, with its largest AUC loss against the baseline on an "
        "unshifted fit dataset. On all datasets: "
        + eligibility(out["winner_choice"]["no_penalty_eligible"],
                      out["winner_choice"]["worst"][out["no_penalty"]]) + ".",
        "",
        f"The shipped `robust` is the protocol's choice on all datasets: **{out['winner']}**, "
        f"threshold z < {out['winner_threshold_z']:.2f} (fitted on all of them: in-sample as a "
        "figure; its out-of-sample evidence is the table above). " + choice_text(out),
        "",
        "### The issue's acceptance figures, on these proxies",
        "",
        "Issue 26 asks of `robust` with its defaults R@1 >= "
        f"{NIGHT_R1} on a side-shifted night pair and >= {DAY_R1} on a side-shifted day pair, "
        f"without losing more than {MAX_LOSS} on a pair with no shift, on data the project does "
        "not have. The same figures on the datasets here, out of sample (the leave-one-out "
        "table: the candidate chosen without the dataset, against the baseline through the same "
        "protocol; the last two columns say whether that is the final choice and give the final "
        "choice's own figures there, in-sample, against the same target); the shifted Nordland "
        "traverses stand for the day pairs, the shifted dash-cam ones for the night pairs. Four "
        "decimals, so that a figure at the target reads as it is.",
        "",
        "| left out | kind | chosen: AUC / R@1 | baseline: AUC / R@1 | AUC change | R@1 change | "
        "target | met | chosen is the final choice | final choice in-sample: AUC / R@1, target |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    f4, d4 = "{:.4f}".format, "{:+.4f}".format
    for r, c in zip(out["leave_one_out"], out["issue_check"], strict=True):
        lines.append(f"| {r['held_out']} | {c['kind']} | {f4(r['auc'])} / {f4(r['r_at_1'])} | "
                     f"{f4(r['baseline_auc'])} / {f4(r['baseline_r_at_1'])} | {d4(c['d_auc'])} | "
                     f"{d4(c['d_r_at_1'])} | {c['target']} | {'yes' if c['met'] else '**no**'} | "
                     f"{'yes' if c['fold_chose_winner'] else '**no**'} | {f4(c['winner_auc'])} / "
                     f"{f4(c['winner_r_at_1'])}, {'met' if c['winner_met_in_sample'] else 'missed'} |")
    lines += ["", targets_text(out), "",
              "Why the night target is missed, and what other rules for choosing the shifts give on "
              "those pairs (the true shift alone as a bound): [shift_rules.md](shift_rules.md) "
              "(`python docs/results/shift_rules.py`)."]
    lines += [
        "",
        "## robust at max_shift 0, 8 and 16 (comparison figures, in-sample)",
        "",
        "robust's front end (patch + hog 64x32, ds 20) with each `max_shift` on every dataset, "
        "as measured (no threshold: AUC sweeps it, R@1 accepts every query). These are "
        "comparison figures; the out-of-sample ones are the leave-one-out table above.",
        "",
        "| dataset | max_shift 0 | max_shift 8 | max_shift 16 | AUC 8 - 0 | AUC 16 - 0 | R@1 8 - 0 | "
        "R@1 16 - 0 |",
        "|---|---|---|---|---|---|---|---|",
    ]
    shifts = out["shifts"]
    for n, per in out["in_sample"].items():
        a = [per[shifts[k]] for k in ("0", "8", "16")]
        d = "{:+.3f}".format
        lines.append(f"| {n} | " + " | ".join(f"{f3(v['auc'])} / {f3(v['r_at_1'])}" for v in a) +
                     f" | {d(a[1]['auc'] - a[0]['auc'])} | {d(a[2]['auc'] - a[0]['auc'])} | "
                     f"{d(a[1]['r_at_1'] - a[0]['r_at_1'])} | {d(a[2]['r_at_1'] - a[0]['r_at_1'])} |")
    pens = [(0.0, NO_PENALTY)] + [(pen, f"{NO_PENALTY}, penalty {pen:g}") for pen in PENALTIES]
    lines += [
        "",
        "Cells: AUC / R@1.",
        "",
        "### max_shift 8 at each shift_penalty (comparison figures, in-sample)",
        "",
        "robust's front end with `max_shift = 8` and each `shift_penalty` candidate, against "
        "max_shift 0 (the baseline). Cells: AUC / R@1 (AUC change against max_shift 0).",
        "",
        "| dataset | max_shift 0 | " + " | ".join(f"penalty {pen:g}" for pen, _ in pens) + " |",
        "|---|---|" + "---|" * len(pens),
    ]
    for n, per in out["in_sample"].items():
        b = per[shifts["0"]]
        lines.append(f"| {n} | {f3(b['auc'])} / {f3(b['r_at_1'])} | " + " | ".join(
            f"{f3(per[c]['auc'])} / {f3(per[c]['r_at_1'])} ({per[c]['auc'] - b['auc']:+.3f})"
            for _, c in pens) + " |")
    lines += [
        "",
        "### The simulated nights under other noise draws",
        "",
        "The dark camera of the simulated nights draws its shot and read noise from a seed "
        "(0 in every table above). The same comparison with seeds "
        f"{out['noise_seeds'][0]}-{out['noise_seeds'][-1]}, and the choice on all datasets "
        f"({out['winner']}) where it is none of them: mean AUC over the seeds (lowest - "
        "highest), mean R@1; and at how many seeds max_shift 8 (and the choice) has the lower "
        f"AUC than max_shift 0, and by more than {out['max_loss']}.",
        "",
    ]
    cols = [(f"max_shift {k}", shifts[k]) for k in ("0", "8", "16")]
    if out["winner"] not in shifts.values():
        cols.append(("chosen", out["winner"]))
    who = ["8"] + (["chosen"] if len(cols) > 3 else [])
    counts = [f"seeds with AUC {w} < 0{f' - {m}' if m else ''}" for m in (0, out["max_loss"]) for w in who]
    lines += ["| dataset | " + " | ".join([h for h, _ in cols] + counts) + " |",
              "|---|" + "---|" * (len(cols) + len(counts))]
    n_seeds = len(out["noise_seeds"])
    for n, per in out["seed_check"].items():
        cells = []
        for _, label in cols:
            v = per[label]
            cells.append(f"{np.mean(v['auc']):.3f} ({min(v['auc']):.3f} - {max(v['auc']):.3f}), "
                         f"R@1 {np.mean(v['r_at_1']):.3f}")
        base = per[shifts["0"]]["auc"]
        lower = [[sum(a < b - m for a, b in zip(per[label]["auc"], base, strict=True))
                  for _, label in cols[1:2] + cols[3:]] for m in (0.0, out["max_loss"])]
        lines.append(f"| {n} | " + " | ".join(cells) + " | "
                     + " | ".join(f"{k} of {n_seeds}" for ks in lower for k in ks) + " |")
    lines += [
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
