"""Scaling benchmarks of the blocked pipeline and of seqslam_rs.distributed.

Usage::

    python benches/scaling.py [--quick] [--out benches/results]

Workloads (each in a fresh subprocess, so that its peak resident memory is its own):

* ``long``: a route of N = M = 100,000 random templates (64x32, 2048 values) with the
  default ``max_memory``: wall time (one run) and peak RSS, against two references
  measured in the same subprocess: the SAD floor ``N M / (SAD rate)`` (SAD alone, best of
  3 on a 4,000 x 4,000 block) and the in-memory pipeline rate (the whole pipeline on the
  same 4,000 x 4,000 block, one block, best of 3), both scaled by ``N M / 4000^2``.
* ``map``: a map of 1,000,000 templates against 10,000 queries, the same measurements.
* ``nordland``: N = M = 35,768 random frames (the full Nordland traverse's size), from
  frames to matches: local ``match`` on 1 and 2 threads, and ``distributed.match`` on a
  LocalCluster of 1 and of 2 single-threaded worker processes (best of 2 each).

``--quick`` divides every size by 10 (a smoke run, not a measurement). Results go to
``benches/results/scaling-<date>.json`` and ``docs/scaling.md`` (with the projection).
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import math
import os
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
D = 2048  # values per template (64 x 32)
PROBE = 4000  # side of the block the references are measured on

_COMMON = r"""
import json, os, sys, time
import numpy as np
import seqslam_rs as s

def peak_mib():
    with open('/proc/self/status') as f:
        return next(int(l.split()[1]) for l in f if l.startswith('VmHWM:')) / 1024

def best(f, k):
    ts = []
    for _ in range(k):
        t = time.perf_counter(); f(); ts.append(time.perf_counter() - t)
    return min(ts)

def templates(n, seed):
    return np.random.default_rng(seed).integers(0, 256, (n, 2048), dtype=np.uint8)
"""

_LONG = _COMMON + r"""
n, m, probe = (int(x) for x in sys.argv[1:4])
rt, qt = templates(n, 1), templates(m, 2)
a, b = rt[:probe], qt[:probe]
t_sad = best(lambda: s.difference_matrix(a, b), 3)
t_pipe = best(lambda: s.match_templates(a, b), 3)
rss_before = peak_mib()
t = time.perf_counter()
r = s.match_templates(rt, qt)
t_run = time.perf_counter() - t
print(json.dumps({
    "n": n, "m": m, "probe": probe, "sad_probe_s": t_sad, "pipeline_probe_s": t_pipe,
    "run_s": t_run, "peak_rss_mib": peak_mib(), "peak_rss_before_run_mib": rss_before,
    "templates_mib": (rt.nbytes + qt.nbytes) / 2**20,
    "default_max_memory": s.memory.default_budget(),
    "matched": int(r.matched.sum()),
}))
"""

_NORDLAND = _COMMON + r"""
from distributed import Client, LocalCluster
from seqslam_rs import distributed as sd
n, k = int(sys.argv[1]), int(sys.argv[2])
rng = np.random.default_rng(3)
ref = rng.integers(0, 256, (n, 32, 64), dtype=np.uint8)
qry = rng.integers(0, 256, (n, 32, 64), dtype=np.uint8)
out = {"n": n, "repeat": k}
# Both sides from frames: templates, difference, normalisation, search.
for threads in (1, 2):
    out[f"local_{threads}_s"] = best(lambda: s.match(ref, qry, n_threads=threads), k)
want = s.match(ref, qry)
for workers in (1, 2):
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                      dashboard_address=":0") as cl, Client(cl) as c:
        c.run(lambda: __import__("seqslam_rs"))  # workers import the library before timing
        res = {}
        def run():
            res["r"] = sd.match(ref, qry, client=c, progress=False)
        out[f"dask_{workers}_s"] = best(run, k)
        out[f"dask_{workers}_equal"] = bool(res["r"] == want)
print(json.dumps(out))
"""


def _run(code: str, *args: object) -> dict:
    proc = subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True,
                          text=True, env={**os.environ, "PYTHONWARNINGS": "ignore"})
    if proc.returncode != 0:
        raise RuntimeError(f"benchmark subprocess failed:\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _derived(r: dict) -> dict:
    scale = r["n"] * r["m"] / r["probe"] ** 2
    floor = r["sad_probe_s"] * scale
    pipe = r["pipeline_probe_s"] * scale
    return {
        "sad_rate_gbs": r["probe"] ** 2 * D / r["sad_probe_s"] / 1e9,
        "sad_floor_s": floor,
        "pipeline_in_memory_s": pipe,
        "ratio_to_sad_floor": r["run_s"] / floor,
        "ratio_to_in_memory_pipeline": r["run_s"] / pipe,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="every size / 10 (smoke run)")
    ap.add_argument("--out", type=Path, default=HERE / "results")
    ap.add_argument("--report", type=Path, metavar="JSON",
                    help="only rewrite docs/scaling.md from a saved results file")
    args = ap.parse_args()
    if args.report:
        (ROOT / "docs" / "scaling.md").write_text(report(json.loads(args.report.read_text())))
        return 0
    f = 10 if args.quick else 1
    from bench import host, host_text  # benches/ is on sys.path

    import seqslam_rs as s

    meta = {
        "date": dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "command": "python benches/scaling.py" + (" --quick" if args.quick else ""),
        "cpu": host_text(host()),
        "host": host(),
        "cores": os.cpu_count(),
        "simd": s.simd_levels(),
        "version": s.__version__,
    }
    results: dict = {"meta": meta}
    probe = PROBE // f
    print("long route ...", flush=True)
    r = _run(_LONG, 100_000 // f, 100_000 // f, probe)
    results["long"] = {**r, **_derived(r)}
    print(json.dumps(results["long"]), flush=True)
    print("large map ...", flush=True)
    r = _run(_LONG, 1_000_000 // f, 10_000 // f, probe)
    results["map"] = {**r, **_derived(r)}
    print(json.dumps(results["map"]), flush=True)
    print("nordland size, local and distributed ...", flush=True)
    r = _run(_NORDLAND, 35_768 // f, 2)
    r["speedup_2_workers"] = r["dask_1_s"] / r["dask_2_s"]
    r["overhead_vs_local_2_threads"] = r["dask_2_s"] / r["local_2_s"]
    r["overhead_1_worker_vs_local_1_thread"] = r["dask_1_s"] / r["local_1_s"]
    results["nordland"] = r
    print(json.dumps(r), flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    stamp = dt.datetime.now(dt.timezone.utc).strftime("%Y%m%d-%H%M")
    path = args.out / f"scaling-{stamp}{'-quick' if args.quick else ''}.json"
    meta["file"] = str(path.relative_to(ROOT))
    path.write_text(json.dumps(results, indent=2) + "\n")
    if not args.quick:
        (ROOT / "docs" / "scaling.md").write_text(report(results))
    print(f"wrote {path}")
    return 0


def report(res: dict) -> str:
    """docs/scaling.md from one run's results, with the cluster projection."""
    m, lg, mp, nd = res["meta"], res["long"], res["map"], res["nordland"]
    gib = 2**30
    # Projection: the per-cell cost of one core on a map of 10^6 templates (the map
    # workload: rows of 10^6 references behave as in the projected run), times the task
    # overhead of Dask measured on one single-threaded worker, and the task layout's traffic.
    cores = m["cores"]
    per_cell = mp["run_s"] * cores / (mp["n"] * mp["m"])
    dask_factor = nd["overhead_1_worker_vs_local_1_thread"]
    N = M = 10**6
    workers = 64
    block = 4096
    halo = 9
    tasks = math.ceil(M / block)
    t_compute = N * M * per_cell * dask_factor / workers
    ref_bytes = N * D
    task_in = (block + halo) * D
    task_out = block * (8 + 4 + 4 + 4 + 4 + 4 * 2 * 5)
    per_worker_in = ref_bytes + tasks / workers * task_in
    lines = [
        "# Scaling: routes of any length, and clusters",
        "",
        f"Measured by `{m['command']}` (this page: `python benches/scaling.py --report "
        f"{m.get('file', 'benches/results/scaling-<date>.json')}`) on {m['cpu']} "
        f"({m['cores']} cores, SIMD {m['simd']}), "
        f"seqslam_rs {m['version']}, {m['date']}. This machine is shared and noisy: absolute "
        "times move 20-60% between runs; the ratios are measured within one run.",
        "",
        "## One machine, bounded memory",
        "",
        "| workload | wall time (1 run) | peak RSS | SAD floor (same run) | ratio to SAD floor "
        "| in-memory pipeline rate (same run) | ratio to it |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, r in (("N = M = 100,000", lg), ("map 1,000,000 x 10,000 queries", mp)):
        lines.append(
            f"| {name} | {r['run_s']:.1f} s | {r['peak_rss_mib'] / 1024:.2f} GiB "
            f"(templates {r['templates_mib'] / 1024:.2f} GiB) | {r['sad_floor_s']:.1f} s "
            f"({r['sad_rate_gbs']:.0f} G pixel pairs/s) | {r['ratio_to_sad_floor']:.2f} "
            f"| {r['pipeline_in_memory_s']:.1f} s | {r['ratio_to_in_memory_pipeline']:.2f} |"
        )
    lines += [
        "",
        f"Default `max_memory` in this run: {lg['default_max_memory'] / gib:.2f} GiB (a quarter of "
        "the available memory, at most 1 GiB). The SAD floor is the SAD alone at the rate "
        f"measured on a {lg['probe']:,} x {lg['probe']:,} block (best of 3), scaled by "
        "N M / probe^2 (an extrapolation). The in-memory pipeline rate is the whole pipeline "
        "(SAD, normalisation, search) on that block in one piece, scaled the same way: the "
        "ratio to it is what the blocking costs; the ratio to the SAD floor also counts the "
        "normalisation and the search, which the floor leaves out. Threads: all cores (2).",
        "",
        f"Against the targets of issue 8: peak RSS of the 100,000 route {lg['peak_rss_mib'] / 1024:.2f} "
        f"GiB (target <= 2 GiB: {'met' if lg['peak_rss_mib'] <= 2048 else 'missed'}); its time "
        f"{lg['ratio_to_sad_floor']:.2f}x the SAD floor (target <= 1.15x: "
        f"{'met' if lg['ratio_to_sad_floor'] <= 1.15 else 'missed'}; the normalisation and the "
        "search, not the blocking, are the difference: against the in-memory pipeline rate the "
        f"blocked run takes {lg['ratio_to_in_memory_pipeline']:.2f}x). The map's search reads rows "
        "of 10^6 references (4 MB each) that no longer stay in cache between queries, hence its "
        "larger ratio to the in-memory pipeline rate.",
        "",
        "## The same on Dask",
        "",
        f"N = M = {nd['n']:,} random 64x32 frames (the full Nordland traverse's size), frames to "
        f"matches on both sides (templates included), best of {nd['repeat']}:",
        "",
        "| run | wall time | equal to `match` |",
        "|---|---|---|",
        f"| `match`, 1 thread | {nd['local_1_s']:.1f} s | (reference) |",
        f"| `match`, 2 threads | {nd['local_2_s']:.1f} s | (reference) |",
        f"| `distributed.match`, LocalCluster of 1 single-threaded worker | {nd['dask_1_s']:.1f} s "
        f"| {nd['dask_1_equal']} |",
        f"| `distributed.match`, LocalCluster of 2 single-threaded workers | {nd['dask_2_s']:.1f} s "
        f"| {nd['dask_2_equal']} |",
        "",
        f"Speed-up from 1 to 2 workers: **{nd['speedup_2_workers']:.2f}x**. Overhead against local "
        f"`match` on the same 2 cores: **{(nd['overhead_vs_local_2_threads'] - 1) * 100:+.0f}%** "
        f"(1 worker against 1 thread: {(nd['overhead_1_worker_vs_local_1_thread'] - 1) * 100:+.0f}%). "
        "Wall times include starting the tasks, sending the reference templates once per "
        "worker and the query blocks with their tasks, and the merge on the client. Targets: "
        f"speed-up >= 1.7x ({'met' if nd['speedup_2_workers'] >= 1.7 else 'missed'}; local threads "
        f"on the same two cores gave {nd['local_1_s'] / nd['local_2_s']:.2f}x in this run), "
        f"overhead <= 15% ({'met' if nd['overhead_vs_local_2_threads'] <= 1.15 else 'missed'}).",
        "",
        "## Projection: 10^6 x 10^6 on 64 workers",
        "",
        "From the per-core cost measured on the 10^6-template map above and the traffic of the "
        "task layout; an extrapolation, not measured on a cluster:",
        "",
        f"- cost per (reference, query) cell and core on a map of {mp['n']:,} templates: "
        f"{per_cell * 1e9:.1f} ns ({mp['run_s']:.0f} s x {cores} cores / "
        f"{mp['n'] * mp['m']:.3g} cells), "
        f"times Dask's task overhead measured above on one worker ({dask_factor:.2f});",
        f"- compute: 10^12 cells x {per_cell * 1e9:.1f} ns x {dask_factor:.2f} / {workers} "
        f"single-threaded workers = **{t_compute / 60:.0f} min**;",
        f"- tasks: {tasks} query blocks of {block} queries (+{halo} halo rows at ds = 10), about "
        f"{tasks / workers:.0f} per worker; the map (10^6 templates of {D} bytes, "
        f"{ref_bytes / gib:.1f} GiB) fits one worker, so there is one shard;",
        f"- bytes in per worker: the map once ({ref_bytes / gib:.1f} GiB) plus "
        f"{tasks / workers:.0f} x {task_in / 2**20:.1f} MiB of query frames = "
        f"{per_worker_in / gib:.1f} GiB; at an assumed 1 GB/s per worker that is "
        f"{per_worker_in / 1e9:.0f} s, under 1% of the compute;",
        f"- bytes out per task: {task_out / 2**10:.0f} KiB of partials "
        f"({task_out * tasks / 2**20:.0f} MiB in all to the client);",
        "- each worker holds the map plus one task's working set (`max_memory`).",
        "",
        "A map bigger than a worker (e.g. 10^7 templates, 20 GB) is split with `shards=k`: each "
        "shard carries the halo its trajectories and normalisation windows need (a few dozen "
        "templates) and lives on two workers; the number of tasks is then blocks x shards.",
        "",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
