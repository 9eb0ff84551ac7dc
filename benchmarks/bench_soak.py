"""Soak: one hour simulated in one run, memory bounded and results steady.

    .venv/bin/python benchmarks/bench_soak.py [--minutes 60] [--parquet] [--json out/bench/soak.json]

Runs ``cosim/run.py long --stop-time 3600 --no-plots`` (the default case, 3.6e6 steps of
1 ms) in a subprocess, sampling its resident set size (psutil) with the size of results.csv
(how far the run is), then the same with ``--output-interval 0.01`` (and, with ``--parquet``,
``--output-interval 0.01 --format parquet``). Reports

* peak RSS of the run (``ru_maxrss`` of the child; target <= 300 MB);
* the RSS spread from the 10th to the last minute of simulated time, ``(max - min) / min``
  over the samples taken while results.csv held more than 1/6 of its final rows (target
  <= 10 %);
* the position RMS ``q_H - q_M`` per 10-minute window ``[k 600 s, (k+1) 600 s)`` of
  simulated time, per joint, read back from results.csv, and its largest relative deviation
  from the last window's, over all windows and after the first (which holds the start
  transient) (target <= 1e-6; the motion is periodic, 1/3 Hz, so every window holds whole
  periods);
* the size of the decimated output against the full CSV (target <= 1/10).

Not part of ``make bench`` (it takes several minutes of CPU per run).
"""
import argparse
import itertools
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import psutil

ROOT = Path(__file__).resolve().parents[1]
RUN = [sys.executable, str(ROOT / "cosim" / "run.py"), "long", "--no-plots", "--no-progress"]
JOINTS = ("shoulder", "elbow")


def run(out: Path, stop: float, extra=(), by_size=True):
    """One run: its peak RSS (``VmHWM`` of the child, read while it runs: ``ru_maxrss`` of a
    child starts from the parent's size at the fork), RSS samples as ``(fraction of the run
    done, MB)`` (by results.csv's size, or by wall time), wall time."""
    out.mkdir(parents=True, exist_ok=True)
    results = out / ("results.parquet" if "parquet" in extra else "results.csv")
    t0 = time.perf_counter()
    with open(out / "stdout.txt", "w") as so, open(out / "stderr.txt", "w") as se:
        proc = subprocess.Popen(RUN + ["--stop-time", repr(stop), "--out", str(out), *extra],
                                stdout=so, stderr=se, env=dict(os.environ, CI="true"))
        ps = psutil.Process(proc.pid)
        samples = []
        hwm = 0.0
        while True:
            pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
            if pid:
                break
            try:
                with open(f"/proc/{proc.pid}/status") as fh:
                    for line in fh:
                        if line.startswith("VmHWM:"):
                            hwm = max(hwm, int(line.split()[1]) / 1024)
                rss = ps.memory_info().rss / 2 ** 20
                size = results.stat().st_size if results.exists() else 0
                samples.append((time.perf_counter() - t0, size, rss))
            except (psutil.NoSuchProcess, FileNotFoundError, ProcessLookupError):
                pass
            time.sleep(0.25)
    wall = time.perf_counter() - t0
    code = os.waitstatus_to_exitcode(status)
    if code != 0:
        raise SystemExit(f"bench_soak: the run failed ({code}): "
                         f"{(out / 'stderr.txt').read_text().strip()}")
    final = results.stat().st_size
    # the samples while the run steps: the last ones (file complete, process exiting) left out
    if by_size:
        trace = [(s[1] / final, s[2]) for s in samples if s[1] < final]
    else:
        trace = [(s[0] / wall, s[2]) for s in samples]
    return dict(peak_rss_mb=hwm, trace=trace, wall_s=wall, bytes=final,
                path=str(results))


def window_rms(path: Path, window_s: float, step: float = 1e-3):
    """Position RMS per window of simulated time, read back block by block."""
    with open(path) as fh:
        header = fh.readline().strip().split(",")
        cols = [header.index("time")] + [header.index(f"{w}.{j}.{v}") for j in JOINTS
                                         for w, v in (("human", "qH"), ("plant", "qM"))]
        per = int(round(window_s / step))
        sums, counts = {}, {}
        k = 0
        while True:
            lines = list(itertools.islice(fh, 200_000))
            if not lines:
                break
            block = np.loadtxt(lines, delimiter=",", usecols=cols, ndmin=2)
            idx = np.minimum((np.arange(k, k + len(block)) // per), 10 ** 9)
            k += len(block)
            for w in np.unique(idx):
                sel = block[idx == w]
                for n, j in enumerate(JOINTS):
                    e = sel[:, 1 + 2 * n] - sel[:, 2 + 2 * n]
                    sums[(w, j)] = sums.get((w, j), 0.0) + float(np.dot(e, e))
                counts[w] = counts.get(w, 0) + len(sel)
    last = max(counts)
    if counts[last] < per:               # the row at the stop time alone: not a window
        for j in JOINTS:
            sums.pop((last, j))
        counts.pop(last)
    return {j: [math.sqrt(sums[(w, j)] / counts[w]) for w in sorted(counts)] for j in JOINTS}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=60.0, help="simulated minutes (60)")
    ap.add_argument("--window", type=float, default=600.0,
                    help="simulated seconds per RMS window (600: 10 minutes)")
    ap.add_argument("--parquet", action="store_true",
                    help="also the decimated output as results.parquet")
    ap.add_argument("--out", default=str(ROOT / "out" / "bench" / "soak"))
    ap.add_argument("--json", default=str(ROOT / "out" / "bench" / "soak.json"))
    ap.add_argument("--keep", action="store_true", help="keep the (large) results files")
    args = ap.parse_args(argv)
    stop = args.minutes * 60.0
    out = Path(args.out)
    print(f"bench_soak: {stop:g} s simulated, full CSV ...", flush=True)
    full = run(out / "full", stop)
    late = [rss for frac, rss in full["trace"] if frac >= 1 / 6]
    spread = (max(late) - min(late)) / min(late) if late else math.nan
    rms = window_rms(Path(full["path"]), args.window)
    last = {j: rms[j][-1] for j in JOINTS}
    dev_all = max(abs(v - last[j]) / last[j] for j in JOINTS for v in rms[j])
    dev_after_first = max((abs(v - last[j]) / last[j] for j in JOINTS for v in rms[j][1:]),
                          default=math.nan)
    print(f"bench_soak: output interval 0.01 s, CSV ...", flush=True)
    dec = run(out / "dec", stop, ["--output-interval", "0.01"])
    report = dict(
        command=f"python cosim/run.py long --stop-time {stop:g} --no-plots",
        simulated_s=stop, wall_s=full["wall_s"], peak_rss_mb=full["peak_rss_mb"],
        rss_mb_from_minute_10=dict(min=min(late), max=max(late)) if late else None,
        rss_spread_from_minute_10=spread,
        rms_position_per_window={j: rms[j] for j in JOINTS}, window_s=args.window,
        rms_max_rel_deviation_all_windows=dev_all,
        rms_max_rel_deviation_after_first_window=dev_after_first,
        csv_bytes=full["bytes"], decimated_csv_bytes=dec["bytes"],
        decimated_ratio=dec["bytes"] / full["bytes"], decimated_peak_rss_mb=dec["peak_rss_mb"],
        decimated_wall_s=dec["wall_s"])
    if args.parquet:
        print(f"bench_soak: output interval 0.01 s, Parquet ...", flush=True)
        pq = run(out / "pq", stop, ["--output-interval", "0.01", "--format", "parquet"],
                 by_size=False)
        report.update(decimated_parquet_bytes=pq["bytes"],
                      decimated_parquet_ratio=pq["bytes"] / full["bytes"],
                      decimated_parquet_peak_rss_mb=pq["peak_rss_mb"])
    if not args.keep:
        for sub in ("full", "dec", "pq"):
            for f in (out / sub).glob("results.*"):
                f.unlink()
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(report, indent=1) + "\n")
    print(f"peak RSS {report['peak_rss_mb']:.0f} MB (target <= 300); RSS from minute 10: "
          f"{report['rss_mb_from_minute_10']['min']:.1f}-{report['rss_mb_from_minute_10']['max']:.1f}"
          f" MB, spread {spread * 100:.2f} % (target <= 10 %); position RMS per {args.window:g} s: "
          f"max "
          f"relative deviation {dev_all:.2g} over all windows, {dev_after_first:.2g} after the "
          f"first (target <= 1e-6); output interval 0.01: {dec['bytes'] / 2 ** 20:.0f} MB of "
          f"{full['bytes'] / 2 ** 20:.0f} MB = {report['decimated_ratio']:.4f} (target <= 0.1)"
          + (f"; as Parquet {report['decimated_parquet_bytes'] / 2 ** 20:.1f} MB = "
             f"{report['decimated_parquet_ratio']:.4f}" if args.parquet else "")
          + f"; wall {full['wall_s']:.0f} s; wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
