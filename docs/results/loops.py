"""Leave-one-traverse-out choice of the loop-closure acceptance rule of slam mode.

Usage (from the repository root, with ../shared/datasets beside it)::

    python docs/results/loops.py [--out docs/results]

Writes ``loops.md`` and ``loops.json``. Each loop traverse is one drive that revisits its
route: two traverses of the shared data joined end to end (the first revisits nothing, frame
``q`` of the second revisits what the pair's truth gives query ``q``). Every traverse is
streamed through a slam-mode ``Localizer`` once per search configuration; a rule is a search
configuration, a statistic with a threshold, and an edge margin
(``seqslam_rs.online.closure_eligible``). For every traverse left out, the rule with the highest
mean AUC over the *other* traverses is chosen (as presets.py chooses), its threshold is fitted on
them (the largest recall at which their frames, pooled, are accepted at precision TARGET), and
precision / recall / false closures at that threshold are measured on the traverse left out:
only those figures are results. Every number comes from
``seqslam_rs.online``, ``seqslam_rs.groundtruth.loops`` and ``seqslam_rs.evaluate``.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from seqslam_rs import Localizer, Params, online
from seqslam_rs import evaluate as ev
from seqslam_rs import groundtruth as G
from seqslam_rs.camera import Preprocess
from seqslam_rs.demo import make_demo
from seqslam_rs.io import load_traverse
from seqslam_rs.studies.settings import Settings
from seqslam_rs.studies.traverses import Loader

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT.parent / "shared" / "datasets"
TARGET = 1.0  # precision the threshold is fitted for: a false closure corrupts a map
COMMAND = "python docs/results/loops.py"
SIZE = (64, 32)  # every search below loads 64x32 frames (Params.load_size)

#: robust run online as the loop rule was chosen: without lateral shifts (a loop revisits
#: the same drive, and the rule was fitted before robust had them; online.LOOP_PARAMS).
ROBUST_ONLINE = {"q_window": 0, "max_shift": 0, "shift_penalty": 0.0}

#: Search configurations: the parameters and the exclusion of recent frames (in ds).
SEARCHES: dict[str, tuple[Params, int]] = {
    "paper, exclude 2 ds": (Params(), 2),
    "paper, exclude 4 ds": (Params(), 4),
    "robust online, exclude 2 ds": (Params.preset("robust", **ROBUST_ONLINE), 2),
    "robust online, exclude 4 ds": (Params.preset("robust", **ROBUST_ONLINE), 4),
}
STATISTICS = ("z", "ratio")
EDGES = (0, 1)  # edge margin in ds


def rules() -> dict[str, tuple[str, str, int]]:
    """Every candidate rule: label -> (search, statistic, edge margin in ds)."""
    return {f"{s}, {stat}, edge {e} ds": (s, stat, e)
            for s, stat, e in itertools.product(SEARCHES, STATISTICS, EDGES)}


def _pair(reference: Path | str, query: Path | str, query_sim: str = "real", **kw):
    st = Settings.from_options({"size": SIZE, "progress": False, "ks": (), **kw})
    ref, qry, gt = Loader(st).pair(str(reference), str(query), "real", query_sim)
    return np.concatenate([ref.frames, qry.frames]), G.loops_from_revisit(gt)


def traverses() -> dict[str, dict]:
    """The loop traverses: frames uint8 ``[N, 32, 64]``, loop-closure truth ``[N, N]`` and
    the tolerance in frames (that of docs/results/presets.md for each dataset)."""
    n, c = DATA / "nordland-trimmed", DATA / "corridor"
    video = DATA / "dashcam-solidwhiteright" / "solidWhiteRight.mp4"
    out = {}
    frames, truth = _pair(n / "summer", n / "winter")
    out["Nordland summer then winter"] = {"frames": frames, "truth": truth, "tolerance": 2}
    frames, truth = _pair(c / "ref", c / "query", gt=str(c / "ground_truth.csv"))
    out["Corridor ref then query"] = {"frames": frames, "truth": truth, "tolerance": 0}
    frames, truth = _pair(video, video, "dark:exposure=0.000003,gain=83333", every=2,
                          effects_size=(320, 180))
    out["dash-cam day then night 40 ms"] = {"frames": frames, "truth": truth, "tolerance": 2}
    route = make_demo(300, seed=0)  # the route of `seqslam-rs demo`: day, then evening
    pre = Preprocess(size=SIZE)
    frames = np.concatenate([load_traverse(route.reference, pre, progress=False).frames,
                             load_traverse(route.query, pre, progress=False).frames])
    pairs = route.truth_pairs()
    gt = G.GroundTruth([pairs[pairs[:, 0] == q, 1] for q in range(len(route.query))],
                       len(route.reference), len(route.query))
    out["synthetic route twice"] = {"frames": frames, "truth": G.loops_from_revisit(gt),
                                    "tolerance": 2}
    return out


def measure(t: dict) -> dict[str, dict]:
    """Per search: the stream's result, its r_recent and ds, and per frame whether its
    reported closure is correct."""
    out = {}
    for label, (p, k) in SEARCHES.items():
        t0 = time.perf_counter()
        r_recent = k * p.ds
        steps = Localizer(params=p, r_recent=r_recent).extend(t["frames"])
        res = online.stream_result(steps, p, len(t["frames"]))
        out[label] = {"result": res, "r_recent": r_recent, "ds": p.ds,
                      "correct": ev.correct_matches(res, t["truth"], t["tolerance"]),
                      "seconds": time.perf_counter() - t0}
    return out


def values(m: dict, stat: str, edge: int) -> np.ndarray:
    """float64 ``[N]``: the statistic of the frames the rule may accept, NaN elsewhere."""
    ok = online.closure_eligible(m["result"], m["r_recent"], edge * m["ds"])
    return np.where(ok, np.asarray(getattr(m["result"], stat), np.float64), np.nan)


def fit(runs: list[tuple[dict, np.ndarray, int]]) -> float:
    """The threshold at which the frames of ``runs`` ((measurement, values, revisits) per
    traverse), pooled, are accepted at precision TARGET with the largest recall
    (``evaluate.recall_at_precision``; ``-inf`` accepts nothing)."""
    v = np.concatenate([x for _, x, _ in runs])
    ok = np.concatenate([m["correct"] for m, _, _ in runs])
    curve = ev.pr_curve(v, ok, sum(n for _, _, n in runs))
    point = ev.recall_at_precision(curve, TARGET)
    return point.threshold if point.n_accepted else -np.inf


def operating(m: dict, v: np.ndarray, revisits: int, t: float) -> dict:
    """Accepted closures, false closures, precision and recall at ``statistic < t``."""
    with np.errstate(invalid="ignore"):
        acc = v < t
    n_acc, n_ok = int(acc.sum()), int((acc & m["correct"]).sum())
    return {"accepted": n_acc, "false_closures": n_acc - n_ok,
            "precision": n_ok / n_acc if n_acc else None, "recall": n_ok / revisits}


def scores(data: dict, trav: dict) -> dict[str, dict[str, dict]]:
    """Per traverse and rule: the values it may accept (:func:`values`) and its
    threshold-free figures (``evaluate_loops``: AUC, recall at 100% precision)."""
    out: dict[str, dict[str, dict]] = {}
    for n, t in trav.items():
        out[n] = {}
        for label, (search, stat, edge) in rules().items():
            m = data[n][search]
            v = values(m, stat, edge)
            e = ev.evaluate_loops(m["result"], t["truth"], tolerance=t["tolerance"], statistic=stat,
                                  eligible=~np.isnan(v))
            out[n][label] = {"values": v, "auc": e.auc, "recall_at_100p": e.recall_at_100p}
    return out


def choose(data: dict, sc: dict, revisits: dict, names: list[str], by: str) -> tuple[str, float]:
    """The rule chosen on the traverses ``names`` (first in order on ties) and its threshold
    fitted on them. ``by="auc"``: the highest mean AUC over them (the selection of
    presets.py); ``by="recall"``: the highest mean recall over them at the fitted threshold."""
    best, best_t, best_score = "", -np.inf, -np.inf
    for label, (search, _, _) in rules().items():
        runs = [(data[n][search], sc[n][label]["values"], revisits[n]) for n in names]
        t = fit(runs)
        if by == "auc":
            score = float(np.mean([sc[n][label]["auc"] for n in names]))
        else:
            score = float(np.mean([operating(m, v, r, t)["recall"] for m, v, r in runs]))
        if score > best_score:
            best, best_t, best_score = label, t, score
    return best, best_t


def leave_one_out(data: dict, sc: dict, revisits: dict, names: list[str], by: str) -> list[dict]:
    """Per traverse left out: the rule and threshold chosen on the others (``by``) and what
    they give on it."""
    rows = []
    for held in names:
        label, t = choose(data, sc, revisits, [n for n in names if n != held], by)
        search = rules()[label][0]
        rows.append({"held_out": held, "rule": label, "threshold": t, "auc": sc[held][label]["auc"],
                     **operating(data[held][search], sc[held][label]["values"], revisits[held], t)})
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "docs" / "results"))
    args = ap.parse_args()
    if not DATA.is_dir():
        print(f"the shared datasets are absent: {DATA}", file=sys.stderr)
        return 1
    trav = traverses()
    names = list(trav)
    revisits = {n: t["truth"].n_with_truth for n, t in trav.items()}
    data = {}
    for n, t in trav.items():
        data[n] = measure(t)
        print(f"{n}: {len(t['frames'])} frames, "
              + ", ".join(f"{s} {m['seconds']:.1f} s" for s, m in data[n].items()), flush=True)
    sc = scores(data, trav)
    label, t_all = choose(data, sc, revisits, names, "auc")
    search, stat, edge = rules()[label]
    p, k = SEARCHES[search]
    shipped = {"params": online.LOOP_PARAMS.to_dict(), "exclude_ds": online.LOOP_EXCLUDE_DS,
               "edge_ds": online.LOOP_EDGE_DS}
    # Rounded down: the shipped threshold accepts no more than the fitted one.
    chosen = {"params": p.replace(criterion=stat, threshold=math.floor(t_all * 1000) / 1000).to_dict(),
              "exclude_ds": k, "edge_ds": edge}
    # The shipped rule on every traverse, at its rounded threshold: in-sample figures.
    at_shipped = {n: operating(data[n][search], sc[n][label]["values"], revisits[n],
                               online.LOOP_PARAMS.threshold) for n in names}
    # The former default: slam mode with the paper preset as it is (score < -1.2, 2 ds).
    before = {}
    for n in names:
        m = data[n]["paper, exclude 2 ds"]
        e = ev.evaluate_loops(m["result"], trav[n]["truth"], tolerance=trav[n]["tolerance"])
        before[n] = {key: e.to_dict()[key] for key in ("accepted", "false_closures", "precision", "recall")}
    out = {"command": COMMAND, "target_precision": TARGET,
           "leave_one_out": leave_one_out(data, sc, revisits, names, "auc"),
           "leave_one_out_by_recall": leave_one_out(data, sc, revisits, names, "recall"),
           "chosen_on_all": {"rule": label, "threshold": t_all, **chosen},
           "shipped": shipped, "shipped_matches_choice": shipped == chosen,
           "shipped_in_sample": at_shipped, "before": before,
           "in_sample": {n: {lab: {key: v[key] for key in ("auc", "recall_at_100p")}
                             for lab, v in per.items()} for n, per in sc.items()},
           "traverses": {n: {"frames": len(t["frames"]), "revisits": revisits[n],
                             "tolerance": t["tolerance"], "truth": t["truth"].source,
                             "closest_revisit": int(np.ptp(t["truth"].pairs(), axis=1).min())}
                         for n, t in trav.items()}}
    folder = Path(args.out)
    (folder / "loops.json").write_text(json.dumps(out, indent=1) + "\n", encoding="utf-8")
    (folder / "loops.md").write_text(render(out), encoding="utf-8")
    print(f"wrote {folder / 'loops.md'}; chosen on all: {label!r}, threshold {t_all:.4g}"
          + ("" if out["shipped_matches_choice"] else
             f"; the shipped default differs: {shipped} vs {chosen}"))
    return 0


def _f3(x: float | None) -> str:
    return "-" if x is None else f"{x:.3f}"


def _table(rows: list[dict]) -> list[str]:
    lines = ["| left out | rule chosen on the others | threshold < | accepted | false closures | "
             "precision | recall | AUC |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['held_out']} | {r['rule']} | {r['threshold']:.3f} | {r['accepted']} | "
                     f"{r['false_closures']} | {_f3(r['precision'])} | {_f3(r['recall'])} | "
                     f"{_f3(r['auc'])} |")
    return lines


def render(out: dict) -> str:
    """docs/results/loops.md from the protocol's output."""
    c = out["chosen_on_all"]
    target = f"{out['target_precision']:g}"
    closest = min(t["closest_revisit"] for t in out["traverses"].values())
    lines = [
        "# Loop closure: the acceptance rule chosen on traverses it was not tuned on",
        "",
        f"Generated by `{out['command']}` ([`loops.py`](loops.py)); every number comes from the "
        "library (`seqslam_rs.online.Localizer` in slam mode, `seqslam_rs.online.closure_eligible`, "
        "`seqslam_rs.groundtruth.loops`, `seqslam_rs.evaluate`).",
        "",
        "## Loop traverses",
        "",
        "Each is two traverses of the shared data joined end to end and streamed as one drive: "
        "the first part revisits nothing (any closure accepted there is false), frame `q` of the "
        "second part revisits the frames the pair's ground truth gives query `q` "
        "(`groundtruth.loops_from_revisit`). Frames 64x32, every frame (no subsampling; the "
        "dash-cam every 2nd video frame, its second part through the simulated 40 ms night "
        "camera of [`presets.md`](presets.md); the synthetic route is `seqslam-rs demo`'s, seed "
        "0: day, then evening). A closure is correct when it lies within the tolerance of a true "
        "earlier frame.",
        "",
        "| traverse | frames | revisiting frames | closest revisit (frames later) | tolerance (frames) |",
        "|---|---|---|---|---|",
    ]
    for n, t in out["traverses"].items():
        lines.append(f"| {n} | {t['frames']} | {t['revisits']} | {t['closest_revisit']} | "
                     f"{t['tolerance']:g} |")
    lines += [
        "",
        "## Before: slam mode with the paper preset as it is",
        "",
        "`Localizer(mode=\"slam\")` with `Params()` (accept when score < -1.2) and its default "
        "`r_recent = 2 ds = 20`, no other condition (nothing fitted):",
        "",
        "| traverse | accepted | false closures | precision | recall |",
        "|---|---|---|---|---|",
    ]
    for n, b in out["before"].items():
        lines.append(f"| {n} | {b['accepted']} | {b['false_closures']} | {_f3(b['precision'])} | "
                     f"{_f3(b['recall'])} |")
    lines += [
        "",
        "## Protocol (leave one traverse out)",
        "",
        "A rule is a search (parameters and the exclusion of recent frames, `r_recent`, in "
        "sequence lengths `ds`), a statistic (`z` or the uniqueness `ratio`, lower = more "
        "confident) with a threshold, and an edge margin: a closure is never accepted onto the "
        "`margin` newest searchable frames, nor without a second-best anchor "
        "(`seqslam_rs.online.closure_eligible`). Searches: "
        + "; ".join(SEARCHES)
        + " (`robust online` = `Params.preset('robust', q_window=0, max_shift=0, shift_penalty=0.0)`: patch + HOG templates without lateral shifts, "
        f"ds 20, ds_min 10); statistics z and ratio; edge margins 0 and 1 ds: {len(rules())} rules. "
        "For each traverse left out, as [`presets.py`](presets.py) does: the rule with the "
        "highest mean AUC over the other three traverses is chosen, its threshold is fitted on "
        "them (the threshold of the largest recall at which their frames, pooled, are accepted "
        f"at precision {target}: `evaluate.pr_curve` and `evaluate.recall_at_precision`), and it "
        "is measured at that threshold on the traverse left out. The precision target is 1, not "
        "presets.py's 0.95: one false closure corrupts a map.",
        "",
        "## Results (out of sample)",
        "",
        f"Command: `{out['command']}`",
        "",
        *_table(out["leave_one_out"]),
        "",
        "Precision `-`: nothing accepted (no false closure, recall 0). AUC: the chosen rule's "
        "threshold-free precision-recall curve on the traverse left out, over its statistic.",
        "",
        f"Limits: every revisit of these traverses comes at least {closest} frames after the "
        "first visit and under another condition (season, viewpoint, night, evening), so "
        "closures fewer frames apart than the exclusion plus the edge margin "
        f"({(c['exclude_ds'] + c['edge_ds']) * c['params']['ds']} frames with the chosen rule, "
        "which can never accept them) were never tested; the night dash-cam "
        "and the Corridor are revisits the rule almost never accepts.",
        "",
        "Sensitivity to the selection (also out of sample): choosing instead the rule with the "
        "highest mean recall over the other three at its fitted threshold gives",
        "",
        *_table(out["leave_one_out_by_recall"]),
        "",
        "## The shipped default",
        "",
        f"Chosen by the same protocol on all four traverses: **{c['rule']}**, threshold "
        f"{c['threshold']:.4f} (fitted on all four: an in-sample figure; its out-of-sample "
        "evidence is the first table above). `seqslam_rs.online` ships it as `LOOP_PARAMS` "
        "(`criterion`, `threshold`), `LOOP_EXCLUDE_DS` and `LOOP_EDGE_DS`, the defaults of "
        "`seqslam-rs loops`"
        + (" (checked: the shipped constants equal this choice, threshold rounded down to 3 decimals)."
           if out["shipped_matches_choice"]
           else f" - **the shipped constants differ from this choice**: {out['shipped']}."),
        "",
        "The shipped rule on every traverse (in-sample: its threshold was fitted on all four):",
        "",
        "| traverse | accepted | false closures | precision | recall |",
        "|---|---|---|---|---|",
    ]
    for n, r in out["shipped_in_sample"].items():
        lines.append(f"| {n} | {r['accepted']} | {r['false_closures']} | {_f3(r['precision'])} | "
                     f"{_f3(r['recall'])} |")
    lines += [
        "",
        "## Every rule on every traverse (in-sample: for reference only)",
        "",
        "| rule | " + " | ".join(out["in_sample"]) + " |",
        "|---|" + "---|" * len(out["in_sample"]),
    ]
    for lab in rules():
        cells = [f"{_f3(v[lab]['auc'])} / {_f3(v[lab]['recall_at_100p'])}"
                 for v in out["in_sample"].values()]
        lines.append(f"| {lab} | " + " | ".join(cells) + " |")
    lines += ["", "Cells: AUC / recall at 100% precision (threshold-free, over the rule's statistic "
              "on its eligible frames).", ""]
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
