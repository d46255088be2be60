"""How much of the exhaustive search's correct matches a shortlist keeps, for coarse
designs cheaper and dearer than the candidate search's own (docs/algorithm.md, section 10).

Usage::

    python benches/shortlists.py [--out docs/shortlists.md]

For each route of ``benches/candidates.py`` (Nordland summer -> winter when ``../shared``
has it, the synthetic route), the exhaustive search (``seqslam_rs.match_templates``, default
parameters) gives each query's best anchor, and ``seqslam_rs.evaluate.correct_matches``
says which are correct (+-2 frames). A shortlist *keeps* a correct match when that anchor
is among the anchors it would score exactly: the candidate search then returns the
exhaustive match. Kept fraction = kept / correct.

Sequence shortlists follow the candidate search (coarse SAD rows z-scored over
``r_window``, summed along the middle velocity, the K lowest local minima, each with its
neighbours) with different coarse templates; the library's is "mean of 4 in each 8".
"frame top-K" is what a nearest-neighbour index returns: the K references of lowest full
SAD for each frame of the query's sequence, turned into the anchors whose middle-velocity
trajectory passes through them (each with its neighbours). It is exact k-NN, so an
approximate index (kd-tree, IVF, HNSW) keeps at most as much.

The cost column is the coarse stage's bytes per cell over the full SAD's: the candidate
search's coarse stage touches every (query, reference) cell, so the speed-up over the
exhaustive search cannot exceed its inverse (less the z-score and sum per cell).

A second table measures, on both front ends (patch and HOG templates, default parameters
of each), the sub-linear routes of issue 25 against the library's coarse sequence
shortlist:

* coarse in time (MRS-VPR's coarse-to-fine): the means of ``step`` consecutive coarse
  templates on both sides, so the coarse stage visits 1 / step^2 of the cells, z-scored over
  ``max(1, round(h / step))`` pooled references, summed along the middle velocity over
  ``span / step`` pooled rows ending at the query (``span`` = ds, or 2 ds for a longer
  coarse sequence); a pooled anchor keeps the match when the exhaustive anchor is within
  ``step + 1`` of its centre (what an exact stage widened by a step would score);
* frame top-K: the K_f references of lowest full SAD for each frame of the query's
  sequence (exact k-NN: an index keeps at most as much), either all of their anchors
  (``ds K_f`` intervals to score exactly) or the K anchors with most votes (each frame's
  hits vote for the anchor of the middle velocity through them, counted within +-1);
* sequence descriptors: the coarse templates of a sequence concatenated along the middle
  velocity and compared by L1 with no neighbourhood normalisation (the distance an index
  over sequences could serve), K lowest local minima.
"""

from __future__ import annotations

import argparse
import datetime as dt
from collections.abc import Callable
from pathlib import Path

import numpy as np
from candidates import routes  # benches/ is on sys.path when run as a script

import seqslam_rs as s
from seqslam_rs.evaluate.localisation import correct_matches

ROOT = Path(__file__).resolve().parents[1]
KS = (10, 20, 80)


def _runs(t: np.ndarray, run: int, take: int) -> np.ndarray:
    """Mean of the first ``take`` values of each run of ``run`` values (fewer in a short last
    run), ``[n, ceil(d / run)]``, unrounded: ``_runs(t, 8, 4)`` is the library's coarse
    template of templates of any length."""
    d = t.shape[1]
    return np.stack([t[:, a:min(a + take, d)].astype(np.float64).mean(1) for a in range(0, d, run)], 1)


def _pca(rt: np.ndarray, qt: np.ndarray, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """Both traverses projected on the ``dim`` leading principal axes of the reference."""
    r = rt.astype(np.float64)
    mu = r.mean(0)
    axes = np.linalg.svd(r - mu, full_matrices=False)[2][:dim].T
    return (r - mu) @ axes, (qt.astype(np.float64) - mu) @ axes


#: name -> (coarse values per 2048-value template, coarse templates of (rt, qt)).
DESIGNS: dict[str, tuple[int, Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]]] = {
    "every 8th value": (256, lambda r, q: (_runs(r, 8, 1), _runs(q, 8, 1))),
    "mean of 4 in each 8 (the library's)": (256, lambda r, q: (_runs(r, 8, 4), _runs(q, 8, 4))),
    "mean of each 8": (256, lambda r, q: (_runs(r, 8, 8), _runs(q, 8, 8))),
    "mean of 4 in each 16": (128, lambda r, q: (_runs(r, 16, 4), _runs(q, 16, 4))),
    "mean of 4 in each 32": (64, lambda r, q: (_runs(r, 32, 4), _runs(q, 32, 4))),
    "PCA 64 (of the reference)": (64, lambda r, q: _pca(r, q, 64)),
    "PCA 32 (of the reference)": (32, lambda r, q: _pca(r, q, 32)),
}


def _sad(q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """``[M, N]`` sums of absolute differences (float64), in blocks of queries: of float
    coarse values too (means, PCA), which ``numpy_reference``'s uint8 SADs cannot take."""
    q32, r32 = q.astype(np.float32), r.astype(np.float32)
    out = np.empty((len(q), len(r)))
    for i in range(0, len(q), 32):
        out[i:i + 32] = np.abs(q32[i:i + 32, None, :] - r32[None]).sum(-1)
    return out


def _zscore(c: np.ndarray, h: int) -> np.ndarray:
    """Each row z-scored over the window ``a - h ..= a + h`` (clipped; population std + 1)."""
    n = c.shape[1]
    p1 = np.pad(np.cumsum(c, 1), ((0, 0), (1, 0)))
    p2 = np.pad(np.cumsum(c * c, 1), ((0, 0), (1, 0)))
    a = np.arange(n)
    lo, hi = np.maximum(a - h, 0), np.minimum(a + h + 1, n)
    mean = (p1[:, hi] - p1[:, lo]) / (hi - lo)
    var = np.maximum((p2[:, hi] - p2[:, lo]) / (hi - lo) - mean**2, 0)
    return (c - mean) / (np.sqrt(var) + 1)


def _middle(p: s.Params) -> tuple[list[int], list[int]]:
    t = s.trajectories(p)
    return t["query_offsets"], t["reference_offsets"][len(t["velocities"]) // 2]


def _kept(anchor_sets: Callable[[int], np.ndarray], best: np.ndarray, correct: np.ndarray) -> float:
    kept = [np.abs(anchor_sets(j) - best[j]).min(initial=10**9) <= 1 for j in np.nonzero(correct)[0]]
    return float(np.mean(kept))


def _sequence_kept(z: np.ndarray, p: s.Params, best, correct, k: int) -> float:
    tq, tr = _middle(p)
    m, n = z.shape
    lo, hi = -min(tr), n - 1 - max(tr)

    def anchors(j: int) -> np.ndarray:
        score = sum(z[j + a, lo + b:hi + 1 + b] for a, b in zip(tq, tr))
        padded = np.concatenate([[np.inf], score, [np.inf]])
        minima = np.nonzero((padded[1:-1] <= padded[:-2]) & (padded[1:-1] < padded[2:]))[0]
        return minima[np.argsort(score[minima], kind="stable")[:k]] + lo

    return _kept(anchors, best, correct)


def _frame_kept(full: np.ndarray, p: s.Params, best, correct, k: int) -> float:
    tq, tr = _middle(p)
    top = np.argpartition(full, k, axis=1)[:, :k]  # [M, k] references of lowest SAD

    def anchors(j: int) -> np.ndarray:
        return np.concatenate([top[j + a] - b for a, b in zip(tq, tr)])

    return _kept(anchors, best, correct)


def _pooled(t: np.ndarray, step: int) -> np.ndarray:
    """Means of ``step`` consecutive rows (a short last group dropped), ``[n // step, d]``."""
    n = len(t) // step * step
    return t[:n].reshape(-1, step, t.shape[1]).mean(1)


def _minima(score: np.ndarray, k: int) -> np.ndarray:
    """Indices of the ``k`` lowest local minima of ``score`` (``<=`` left, ``<`` right)."""
    pad = np.concatenate([[np.inf], score, [np.inf]])
    m = np.nonzero((score <= pad[:-2]) & (score < pad[2:]))[0]
    return m[np.argsort(score[m], kind="stable")[:k]]


def _in_time_kept(c_r, c_q, p: s.Params, best, correct, k: int, step: int, span: int) -> float:
    """Coarse in time (module docstring): kept fraction of the correct matches."""
    v = s.trajectories(p)["velocities"]
    v = v[len(v) // 2]
    z = _zscore(_sad(_pooled(c_q, step), _pooled(c_r, step)), max(1, round(p.r_window // 2 / step)))
    n = z.shape[1]
    rows = span // step
    kept = []
    for j in np.nonzero(correct)[0]:
        last = (j + 1) // step - 1  # the last pooled row wholly at or before query j
        terms = [(last - i, -round(i * v)) for i in range(rows) if last - i >= 0]
        if not terms:
            kept.append(False)
            continue
        lo, hi = -min(o for _, o in terms), n - 1
        score = sum(z[r, lo + o:hi + 1 + o] for r, o in terms)
        centre = (_minima(score, k) + lo) * step + (step - 1) / 2 + (j - (last * step + (step - 1) / 2)) * v
        kept.append(np.abs(centre - best[j]).min(initial=np.inf) <= step + 1)
    return float(np.mean(kept))


def _voted_kept(full: np.ndarray, p: s.Params, best, correct, per_frame: int, k: int) -> float:
    """Frame top-K voted to K anchors (module docstring)."""
    tq, tr = _middle(p)
    top = np.argpartition(full, per_frame, axis=1)[:, :per_frame]
    n = full.shape[1]

    def anchors(j: int) -> np.ndarray:
        votes = np.zeros(n + 2)
        for a, b in zip(tq, tr):
            hit = top[j + a] - b
            np.add.at(votes, hit[(hit >= 0) & (hit < n)] + 1, 1.0)
        # Votes within +-1, the anchor's own counted half again so that a peak is unique.
        near = votes[:-2] + 1.5 * votes[1:-1] + votes[2:]
        return _minima(np.where(near > 0, -near, np.inf), k)

    return _kept(anchors, best, correct)


def _descriptor_kept(c_r, c_q, p: s.Params, best, correct, k: int) -> float:
    """Sequence descriptors compared by L1, no neighbourhood normalisation (docstring)."""
    tq, tr = _middle(p)
    n = len(c_r)
    lo, hi = -min(tr), n - 1 - max(tr)
    ref = np.concatenate([c_r[lo + b:hi + 1 + b] for b in tr], 1).astype(np.float32)

    def anchors(j: int) -> np.ndarray:
        q = np.concatenate([c_q[j + a] for a in tq]).astype(np.float32)
        return _minima(np.abs(ref - q).sum(1), k) + lo

    return _kept(anchors, best, correct)


def _routes_table() -> list[str]:
    """Issue 25's sub-linear routes on both front ends (module docstring), as markdown."""
    kept: dict[tuple[str, str, int], dict[str, float]] = {}
    cols = []
    for features in ("patch", "hog"):
        p = s.Params(features=features)
        for name, rt, qt, gt in routes(p):
            col = f"{name}, {features}"
            cols.append(col)
            res = s.match_templates(rt, qt, params=p)
            best, correct = res.reference_index, correct_matches(res, gt)
            c_r, c_q = _runs(rt, 8, 4), _runs(qt, 8, 4)
            z = _zscore(_sad(c_q, c_r), p.r_window // 2)

            def put(route: str, cells: str, k: int, value: float, col: str = col) -> None:
                kept.setdefault((route, cells, k), {})[col] = value
                print(col, route, k, round(value, 4), flush=True)

            for k in (10, 20, 40):
                put("coarse sequence (the library's)", "1", k, _sequence_kept(z, p, best, correct, k))
            for step in (2, 4):
                for span in (p.ds, 2 * p.ds):
                    for k in (10, 20, 40):
                        put(f"coarse in time, step {step}, span {span // p.ds} ds", f"1/{step * step}", k,
                            _in_time_kept(c_r, c_q, p, best, correct, k, step, span))
            full = s.difference_matrix(rt, qt, params=p).T.astype(np.float64)  # [M, N]
            for per_frame in (5, 20):
                put(f"frame top-{per_frame}, every anchor", "index", per_frame * p.ds,
                    _frame_kept(full, p, best, correct, per_frame))
            for k in (10, 20, 40):
                put("frame top-20, voted", "index", k, _voted_kept(full, p, best, correct, 20, k))
            for k in (10, 20, 40):
                put("sequence descriptors, L1", "index", k, _descriptor_kept(c_r, c_q, p, best, correct, k))
    lines = [
        "## Sub-linear routes (issue 25), both front ends",
        "",
        "The routes of the module docstring of `benches/shortlists.py`, on the patch and HOG "
        "templates of each front end's default parameters (ds 10). Cells visited: the coarse "
        "stage's share of the (query, reference) cells; `index`: what a nearest-neighbour "
        "index over frames or sequences would serve (sub-linear), here computed exactly so "
        "that an approximate index keeps at most as much. K: anchors (intervals) scored "
        "exactly per query; for `every anchor` that is ds K_f.",
        "",
        "| route | cells visited | K | " + " | ".join(f"kept, {c}" for c in cols) + " |",
        "|---|---|---|" + "---|" * len(cols),
    ]
    for (route, cells, k), row in kept.items():
        lines.append(f"| {route} | {cells} | {k} | " + " | ".join(f"{row[c]:.4f}" for c in cols) + " |")
    # Per sub-linear route, its best K: the one whose worst column keeps most.
    worst: dict[str, tuple[float, int, str]] = {}
    for (route, cells, k), row in kept.items():
        if cells != "1":
            low = min(row, key=lambda c: row[c])
            worst[route] = max(worst.get(route, (-1.0, 0, "")), (row[low], k, low))
    lines += ["", "Each sub-linear route at its best K above, the lowest share it keeps over the four "
              "columns (where): "
              + "; ".join(f"{r} (K = {k}): {v:.4f} ({c})" for r, (v, k, c) in worst.items())
              + ". A shortlist that keeps less than about 0.99 of the correct matches loses more than "
              "0.01 of recall wherever it misses them, so none of these can replace the coarse "
              "sequence shortlist, which visits every cell, at the recall the candidate search "
              "promises."]
    return lines


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "docs" / "shortlists.md"))
    args = ap.parse_args()
    p = s.Params()
    table: dict[tuple[str, int], dict[str, float]] = {}
    names = []
    for name, rt, qt, gt in routes():
        names.append(name)
        res = s.match_templates(rt, qt, params=p)
        best, correct = res.reference_index, correct_matches(res, gt)
        for design, (_, coarse) in DESIGNS.items():
            cr, cq = coarse(rt, qt)
            z = _zscore(_sad(cq, cr), p.r_window // 2)
            for k in KS:
                table.setdefault((design, k), {})[name] = _sequence_kept(z, p, best, correct, k)
                print(name, design, k, table[design, k][name], flush=True)
        full = s.difference_matrix(rt, qt).T.astype(np.float64)  # [M, N]
        for k in KS:
            kept = _frame_kept(full, p, best, correct, k)
            table.setdefault(("frame top-K (exact k-NN)", k), {})[name] = kept
    date = dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    lines = [
        "# Shortlists: what a cheaper coarse stage keeps",
        "",
        f"Measured by `python benches/shortlists.py` ({date}, seqslam_rs {s.__version__}): the "
        "fraction of the exhaustive search's correct matches (+-2 frames, "
        "`seqslam_rs.evaluate.correct_matches`) whose anchor a shortlist of K per query would "
        "score exactly, so that the candidate search returns them. Default parameters; 64x32 "
        "templates (2048 values). Coarse values / template values bounds the speed-up of a coarse "
        "stage that visits every cell (PCA: float coordinates compared by L1, a best case for "
        "that many values). The method is in the script's docstring.",
        "",
        "| shortlist | coarse values / template values | K | "
        + " | ".join(f"kept, {n}" for n in names) + " |",
        "|---|---|---|" + "---|" * len(names),
    ]
    for (design, k), kept in table.items():
        cost = f"1/{2048 // DESIGNS[design][0]}" if design in DESIGNS else "1 (full SAD per frame)"
        lines.append(f"| {design} | {cost} | {k} | " + " | ".join(f"{kept[n]:.4f}" for n in names) + " |")
    frame = table["frame top-K (exact k-NN)", max(KS)]
    lines += ["", f"A per-frame shortlist, even exact and of K = {max(KS)} per frame over the whole "
              "sequence, keeps " + ", ".join(f"{frame[n]:.4f} on {n}" for n in names) + ": single "
              "patch-normalised frames do not retrieve their place well enough across seasons, so an "
              "index (sub-linear) cannot feed the exact stage without losing matches. Sequence "
              "shortlists keep more, but visit every cell, so their cost per cell sets the speed-up: "
              "docs/candidates.md measures it.", ""]
    lines += _routes_table()
    Path(args.out).write_text("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
