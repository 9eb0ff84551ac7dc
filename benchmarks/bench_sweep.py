"""Speed of the sweep.

    .venv/bin/python benchmarks/bench_sweep.py [--repeats 3] [--spec bench] [--json FILE]

1. Parallel speed-up: the 24-run sweep ``cosim/studies/sweeps/bench.toml`` (3 loads x 4 frequencies x
   PD/fuzzy, 3 s at 1 ms each) through :func:`cosim.studies.sweep.run_sweep` (runs.csv written and
   flushed row by row, as on the command line) on a local pool of 1 worker and of 2 workers,
   alternately, ``--repeats`` times each; the pool is started and its workers have imported
   the run module before the clock starts (process start-up is reported apart). Target:
   median(1 worker) / median(2 workers) >= 1.8.
2. Per-run overhead = (wall time of a run in its worker - its stepping loop) / stepping loop,
   from runs.csv of the runs above: median and worst over the runs on reset instances
   (fmi2Reset, the steady state) and over the first run of each worker (instantiation).
   Target: <= 10 %. Also the same ratio from the throughput of the 2-worker sweep
   (sweep wall time x workers / runs against the median stepping loop), which adds the
   executor's own costs (pickling, scheduling, writing runs.csv).
3. For comparison, a fresh ``Master.run()`` per run (instantiate and free every time).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from cosim.core import ssp
from cosim.core.master import Master
from cosim.studies import sweep
from cosim.studies.executors import LocalExecutor

ROOT = Path(__file__).resolve().parents[1]


def timed_sweep(spec, n_workers: int, folder: Path):
    ex = LocalExecutor(n_workers)
    t = time.perf_counter()
    ex.warm_up()
    startup = time.perf_counter() - t
    try:
        t = time.perf_counter()
        report = sweep.run_sweep(spec, folder, executor=ex, plots=False, progress=False)
        wall = time.perf_counter() - t
    finally:
        ex.close()
    assert report.ran == len(report.runs) and report.failed == 0, "the benchmark sweep failed"
    return wall, startup, list(report.rows.values())


def _f(row, k):
    return float(row[k])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--spec", default="bench")
    p.add_argument("--json", help="write the figures to this file")
    args = p.parse_args(argv)
    spec = sweep.load_spec(args.spec)
    tmp = Path(tempfile.mkdtemp(prefix="bench_sweep_"))
    path = sweep.system_path(spec, tmp)
    spec = replace(spec, system=path)
    n_runs = len(sweep.plan(spec, ssp.read(path), sweep.load_gains(spec.gains)))
    print(f"sweep {spec.name}: {n_runs} runs of {spec.experiment.stop_time:g} s at "
          f"{spec.experiment.step:g} s; {os.cpu_count()} cores; {args.repeats} repeats")
    walls = {1: [], 2: []}
    startups = {1: [], 2: []}
    rows = {1: [], 2: []}
    k = 0
    for r in range(args.repeats):
        for n in ((1, 2) if r % 2 == 0 else (2, 1)):
            wall, startup, rr = timed_sweep(spec, n, tmp / f"run{k}")
            k += 1
            walls[n].append(wall)
            startups[n].append(startup)
            rows[n].extend(rr)
            print(f"  {n} worker(s): {wall:.2f} s (pool start-up {startup:.2f} s)")
    med = {n: statistics.median(v) for n, v in walls.items()}
    speedup = med[1] / med[2]
    print(f"1. speed-up 2 workers / 1 worker: {speedup:.2f}x (medians {med[1]:.2f} s / "
          f"{med[2]:.2f} s; per repeat: "
          + ", ".join(f"{a / b:.2f}" for a, b in zip(walls[1], walls[2])) + "); target >= 1.8")
    loops = {n: statistics.median(_f(r, "wall_time_s") for r in rows[n]) for n in (1, 2)}
    print(f"   stepping loop of a run, median: {loops[1]:.4f} s alone, {loops[2]:.4f} s with "
          f"two running at once ({100 * (loops[2] / loops[1] - 1):+.1f} %: the machine's share, "
          f"not the sweep's); sum of the loops / sweep wall time, 2 workers: "
          f"{statistics.median(sum(_f(r, 'wall_time_s') for r in rows[2][k:k + n_runs]) / w for k, w in zip(range(0, len(rows[2]), n_runs), walls[2])):.2f}")
    all_rows = rows[1] + rows[2]
    warm = [r for r in all_rows if r["warm"] == "true"]
    cold = [r for r in all_rows if r["warm"] != "true"]
    ow = sorted(_f(r, "overhead_frac") for r in warm)
    oc = sorted(_f(r, "overhead_frac") for r in cold)
    loop = statistics.median(_f(r, "wall_time_s") for r in all_rows)
    per_run = statistics.median(_f(r, "run_time_s") - _f(r, "wall_time_s") for r in warm)
    thr = (med[2] * 2 / n_runs - loop) / loop
    thr1 = (med[1] / n_runs - loop) / loop
    print(f"2. per-run overhead (run - loop) / loop, {len(warm)} runs on reset instances: "
          f"median {100 * statistics.median(ow):.2f} %, worst {100 * ow[-1]:.2f} % "
          f"(median {1e3 * per_run:.1f} ms against a median loop of {loop:.3f} s); "
          f"{len(cold)} first runs (instantiation): median {100 * statistics.median(oc):.1f} %, "
          f"worst {100 * oc[-1]:.1f} %; target <= 10 %")
    print(f"   from the throughput (executor, pickling, runs.csv included): 1 worker "
          f"{100 * thr1:.1f} %, 2 workers {100 * thr:.1f} % of the median loop")
    system = ssp.read(path)
    runs = sweep.plan(spec, system, sweep.load_gains(spec.gains))[:4]
    fresh = []
    for run in runs:
        t = time.perf_counter()
        res = Master(system, run.settings, run.experiment, progress=False).run()
        total = time.perf_counter() - t
        fresh.append((total - res.wall_time_s) / res.wall_time_s)
    print(f"3. a fresh Master.run() per run (instantiate, free): overhead "
          + ", ".join(f"{100 * x:.1f} %" for x in fresh) + " (the first includes loading)")
    figures = dict(runs=n_runs, stop_time=spec.experiment.stop_time, repeats=args.repeats,
                   walls=walls, startups=startups, speedup=speedup,
                   overhead_warm_median=statistics.median(ow), overhead_warm_max=ow[-1],
                   overhead_cold_median=statistics.median(oc), overhead_cold_max=oc[-1],
                   overhead_per_run_s=per_run, loop_median_s=loop,
                   overhead_throughput_1=thr1, overhead_throughput_2=thr,
                   overhead_fresh_master=fresh, loop_median_1=loops[1], loop_median_2=loops[2])
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(figures, indent=1) + "\n")
    ok = speedup >= 1.8 and ow[-1] <= 0.10
    print("targets met" if ok else "TARGETS NOT MET")
    return 0


if __name__ == "__main__":
    sys.exit(main() or 0)
