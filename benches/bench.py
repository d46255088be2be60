"""Benchmark harness: seqslam_rs against the vectorised numpy reference, in one run.

Usage::

    python benches/bench.py [--quick] [--skip-numpy] [--out benches/results]

Every workload times seqslam_rs and, where it is affordable, the numpy reference
pipeline (``benches/numpy_reference.py``, OpenSeqSLAM semantics) on the same input and
prints the ratio. Where the numpy run would take minutes (SAD at N = M = 5000), numpy
is timed on a block of query rows and scaled linearly by the number of rows, which is
exact for SAD's cost (say so in the table: "numpy (scaled)"). Peak memory is measured in
a fresh subprocess (``ru_maxrss``) per workload. Results go to
``benches/results/<date>.json`` and ``docs/benchmarks.md``.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import numpy_reference as ref  # noqa: E402

import seqslam_rs as s  # noqa: E402
from seqslam_rs.evaluate import correct_matches  # noqa: E402
from seqslam_rs.groundtruth import aligned  # noqa: E402

NORDLAND = HERE.parents[1] / "shared" / "datasets" / "nordland-trimmed"


def best_of(f, repeat=3):
    """Minimum wall time of ``repeat`` calls (seconds) and the last result."""
    times, out = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        out = f()
        times.append(time.perf_counter() - t)
    return min(times), out


def templates(n, seed):
    frames = np.random.default_rng(seed).integers(0, 256, (n, 32, 64), dtype=np.uint8)
    return frames, s.patch_normalise(frames)


def nordland():
    if not (NORDLAND / "summer").is_dir():
        return None
    from seqslam_rs.camera import Preprocess
    from seqslam_rs.io import load_folder

    return tuple(load_folder(NORDLAND / season, Preprocess(size=(64, 32)), progress=False).frames
                 for season in ("summer", "winter"))


def peak_rss_mb(code: str) -> float:
    """Peak resident memory (MiB) that the part of ``code`` after ``# --- measure`` adds to
    a fresh interpreter: the kernel's peak (VmHWM) is reset after the setup part through
    ``/proc/self/clear_refs``, then compared with the resident size at that point."""
    setup, work = code.split("# --- measure\n")
    script = setup + (
        "import gc\ngc.collect()\n"
        "def status(key):\n"
        "    with open('/proc/self/status') as f:\n"
        "        return next(int(l.split()[1]) for l in f if l.startswith(key))\n"
        "with open('/proc/self/clear_refs', 'w') as f:\n"
        "    f.write('5')\n"
        "base = status('VmRSS:')\n"
        + work + "\nprint(status('VmHWM:') - base)\n"
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True)
    return int(out.stdout.split()[-1]) / 1024


def bench_sad(n, skip_numpy, rows=200):
    _, rt = templates(n, 1)
    _, qt = templates(n, 2)
    rec = {"workload": f"difference matrix {n}x{n}, 2048 px", "n": n}
    for level in s.simd_levels():
        if level == "scalar" and n > 2000:
            continue
        t, _ = best_of(lambda lv=level: s.difference_matrix(rt, qt, simd=lv))
        rec[f"rust_{level}_s"] = t
    t_rust = rec[f"rust_{s.simd_levels()[-1]}_s"]
    rec["rust_s"] = t_rust
    rec["pixel_pairs_GBps"] = n * n * 2048 / t_rust / 1e9
    if not skip_numpy:
        t, _ = best_of(lambda: ref.difference_matrix(rt, qt[:rows]), repeat=1)
        rec["numpy_s"] = t * n / rows
        rec["numpy_scaled_from_rows"] = rows
        rec["ratio"] = rec["numpy_s"] / t_rust
    return rec


def bench_pipeline(n, ds, skip_numpy):
    _, rt = templates(n, 1)
    _, qt = templates(n, 2)
    rec = {"workload": f"difference + normalisation + search from templates {n}x{n}, ds={ds}",
           "n": n, "ds": ds}
    rec["rust_s"], _ = best_of(lambda: s.match_templates(rt, qt, ds=ds))
    if not skip_numpy:
        t_sad = bench_sad(n, False)["numpy_s"] if n > 2000 else best_of(
            lambda: ref.difference_matrix(rt, qt), repeat=1)[0]
        D = s.difference_matrix(rt, qt)
        t_enh, DD = best_of(lambda: ref.enhance(D), repeat=1)
        t_search, _ = best_of(lambda: ref.search(DD, ds=ds), repeat=1)
        rec["numpy_s"] = t_sad + t_enh + t_search
        rec["numpy_parts_s"] = {"sad": t_sad, "enhance": t_enh, "search": t_search}
        rec["ratio"] = rec["numpy_s"] / rec["rust_s"]
    matrix_mb = n * n * 4 / 2**20
    rec["matrix_MiB"] = matrix_mb
    setup = ("import numpy as np, seqslam_rs as s\n"
             f"rng = np.random.default_rng(0)\nf = rng.integers(0, 256, ({n}, 32, 64), dtype=np.uint8)\n"
             "t = s.patch_normalise(f)\nq = t.copy()\n# --- measure\n")
    rec["peak_extra_MiB"] = peak_rss_mb(setup + f"s.match_templates(t, q, ds={ds})\n")
    rec["peak_extra_keep_matrices_MiB"] = peak_rss_mb(
        setup + f"r = s.match_templates(t, q, ds={ds}, keep_matrices=True)\n")
    return rec


def bench_nordland(data, skip_numpy):
    summer, winter = data
    rec = {"workload": "Nordland 3576 x 3576, in-memory frames to matches (paper preset)"}
    rec["rust_s"], r = best_of(lambda: s.match(summer, winter))
    rec["rust_openseqslam_s"], ro = best_of(lambda: s.match(summer, winter, "openseqslam"))
    gt = aligned(len(summer), len(winter))
    rec["recall_pm2_paper"] = float(correct_matches(r, gt, tolerance=2).mean())
    rec["recall_pm2_openseqslam"] = float(correct_matches(ro, gt, tolerance=2).mean())
    if not skip_numpy:
        t, idx = best_of(lambda: ref.pipeline(summer, winter, ds=10), repeat=1)
        rec["numpy_s"] = t
        rec["ratio"] = t / rec["rust_s"]
        rec["ratio_openseqslam"] = t / rec["rust_openseqslam_s"]
        rec["numpy_agrees_with_openseqslam_preset"] = float((idx == ro.reference_index).mean())
    return rec


def bench_online(sizes, steps=200):
    recs = []
    rng = np.random.default_rng(0)
    for n in sizes:
        templates_ = rng.integers(96, 160, (n, 2048), dtype=np.uint8)
        m = s.Map(templates_, s.Params(), (32, 64))
        loc = s.Localizer(map=m)
        frames = rng.integers(0, 256, (steps + 10, 32, 64), dtype=np.uint8)
        lat = []
        for i, f in enumerate(frames):
            t = time.perf_counter()
            loc.step(f)
            if i >= 10:
                lat.append(time.perf_counter() - t)
        med = statistics.median(lat)
        recs.append({
            "workload": f"Localizer.step, map of {n} templates x 2048 px",
            "n": n,
            "median_ms": med * 1e3,
            "p99_ms": float(np.quantile(lat, 0.99)) * 1e3,
            "map_GBps": n * 2048 / med / 1e9,
        })
        del loc, m, templates_
    return recs


def bench_cli():
    """Frames/s of the whole `seqslam-rs localise` path, decoding included."""
    import tempfile

    from seqslam_rs.cli import main

    recs = []
    sources = [("dash-cam mp4 960x540", NORDLAND.parent / "dashcam-solidwhiteright" / "solidWhiteRight.mp4"),
               ("Nordland PNG folder 64x32", NORDLAND / "winter")]
    for label, src in sources:
        if not src.exists():
            continue
        ref = src if src.is_file() else NORDLAND / "summer"
        with tempfile.TemporaryDirectory() as d:
            main(["learn", str(ref), "--out", f"{d}/m.map", "-q"])
            main(["localise", "--map", f"{d}/m.map", str(src), "--out", f"{d}/out", "-q"])
            summary = json.loads(Path(f"{d}/out/summary.json").read_text())
        recs.append({"workload": f"seqslam-rs localise, {label}", "frames": summary["frames"],
                     "map_templates": summary["map"]["templates"],
                     "frames_per_second": summary["timings"]["frames_per_second"]})
    return recs


def markdown(results) -> str:
    lines = [
        "# Benchmarks",
        "",
        f"Measured by `python benches/bench.py` on {results['machine']['cpu']} "
        f"({results['machine']['cores']} cores), SIMD levels {results['machine']['simd']}, "
        f"{results['date']}. Best of 3 wall times. numpy = the vectorised reference pipeline "
        "in `benches/numpy_reference.py` (OpenSeqSLAM semantics), timed in the same run.",
        "",
        "| workload | seqslam_rs (s) | numpy (s) | ratio | notes |",
        "|---|---|---|---|---|",
    ]
    for r in results["batch"]:
        notes = []
        if "pixel_pairs_GBps" in r:
            notes.append(f"{r['pixel_pairs_GBps']:.0f} GB/s of pixel pairs")
            notes += [f"{k[5:-2]} {v:.3f} s" for k, v in r.items()
                      if k.startswith("rust_") and k.endswith("_s") and k != "rust_s"]
        if "numpy_scaled_from_rows" in r:
            notes.append(f"numpy scaled from {r['numpy_scaled_from_rows']} query rows")
        if "peak_extra_MiB" in r:
            notes.append(f"peak +{r['peak_extra_MiB']:.0f} MiB for a {r['matrix_MiB']:.0f} MiB matrix "
                         f"(+{r['peak_extra_keep_matrices_MiB']:.0f} MiB returning both matrices)")
        if "recall_pm2_paper" in r:
            notes.append(f"recall +-2: paper {r['recall_pm2_paper']:.3f}, "
                         f"openseqslam {r['recall_pm2_openseqslam']:.3f} "
                         f"({r['rust_openseqslam_s']:.3f} s)")
        if "numpy_agrees_with_openseqslam_preset" in r:
            notes.append(f"numpy index = openseqslam preset on "
                         f"{100 * r['numpy_agrees_with_openseqslam_preset']:.2f}% of queries")
        np_s = f"{r['numpy_s']:.2f}" if "numpy_s" in r else "-"
        ratio = f"{r['ratio']:.0f}x" if "ratio" in r else "-"
        lines.append(f"| {r['workload']} | {r['rust_s']:.3f} | {np_s} | {ratio} | {'; '.join(notes)} |")
    if results.get("online"):
        lines += ["", "| online step | median (ms) | p99 (ms) | map bandwidth (GB/s) |",
                  "|---|---|---|---|"]
        for r in results["online"]:
            lines.append(f"| {r['workload']} | {r['median_ms']:.3f} | {r['p99_ms']:.3f} | "
                         f"{r['map_GBps']:.1f} |")
    if results.get("cli"):
        lines += ["", "| command line | frames | map templates | frames/s (decoding included) |",
                  "|---|---|---|---|"]
        for r in results["cli"]:
            lines.append(f"| {r['workload']} | {r['frames']} | {r['map_templates']} | "
                         f"{r['frames_per_second']:.0f} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="small sizes only (a smoke test)")
    ap.add_argument("--skip-numpy", action="store_true", help="time seqslam_rs only")
    ap.add_argument("--out", type=Path, default=HERE / "results")
    ap.add_argument("--docs", type=Path, default=HERE.parent / "docs" / "benchmarks.md")
    a = ap.parse_args()
    n = 1000 if a.quick else 5000
    results = {
        "date": dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "machine": {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
                    "simd": s.simd_levels(), "python": platform.python_version(),
                    "numpy": np.__version__, "seqslam_rs": s.__version__},
        "batch": [],
        "online": [],
        "cli": [],
    }
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line for line in f if line.startswith("model name"))
            results["machine"]["cpu"] = cpu.split(":", 1)[1].strip()
    except (OSError, StopIteration):
        pass
    steps = [lambda: bench_sad(n, a.skip_numpy), lambda: bench_pipeline(n, 10, a.skip_numpy),
             lambda: bench_pipeline(n, 50, a.skip_numpy)]
    data = None if a.quick else nordland()
    if data is not None:
        steps.append(lambda: bench_nordland(data, a.skip_numpy))
    for step in steps:
        rec = step()
        print(json.dumps(rec), flush=True)
        results["batch"].append(rec)
    sizes = [1000, 10000] if a.quick else [1000, 10000, 100000, 1000000]
    for rec in bench_online(sizes):
        print(json.dumps(rec), flush=True)
        results["online"].append(rec)
    if not a.quick:
        for rec in bench_cli():
            print(json.dumps(rec), flush=True)
            results["cli"].append(rec)
    results["peak_rss_MiB_harness"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    a.out.mkdir(parents=True, exist_ok=True)
    name = dt.datetime.now(dt.timezone.utc).strftime("%Y%m%d-%H%M") + ("-quick" if a.quick else "")
    (a.out / f"{name}.json").write_text(json.dumps(results, indent=2))
    if not a.quick:
        a.docs.write_text(markdown(results))
    print(markdown(results))


if __name__ == "__main__":
    main()
