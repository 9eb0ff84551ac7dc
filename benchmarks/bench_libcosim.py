"""Our master against DNV's libcosim on the same SSP, side by side in one run.

    .venv/bin/python benchmarks/bench_libcosim.py [--repeats 5] [--system fmus/ExoSystem.ssp]
                                                  [--scenario default]
                                                  [--json out/bench/libcosim.json]

Each round runs, one after the other, in fresh processes (all pythonfmu FMUs of one process
share its interpreter, so libcosim gets a process of its own, and so do we):

* ours: ``cosim/run.py SCENARIO --algorithm jacobi --time-base ns --system SSP`` (Jacobi, the
  only order libcosim's fixed-step algorithm has; the same communication points to the bit),
  every output recorded, streamed to results.csv; its ``wall_time_s`` is the stepping loop;
* libcosim: ``interop/libcosim_run.py --ssp SSP`` with the scenario's ``[parameters]`` as
  initial values, every Real output observed (its time-series observer); its
  ``wall_time_s`` is ``simulate_until``, the stepping alone;

(both through :mod:`interop.compare_libcosim`), and ours again recording only ``--record
plant.*.qM`` (the exchange then gets only what a connection or the summary reads,
cosim/README.md section 3). Printed: the median stepping time of each, the
ratio libcosim / ours of each round and their median (target >= 5), the whole processes'
medians beside them, and the 1-minute load average before each round and after the last
(the machine is shared: read the ratios). libcosimpy missing: exit 2 with the line to
install it.
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from interop import compare_libcosim as cmp  # noqa: E402

TARGET = 5.0


#: what the third run of a round records
FEW = "plant.*.qM"


def ours(ssp: Path, scenario: str, folder: Path, extra=()):
    """``(stepping s, whole process s)`` of one run of our master (Jacobi, ns time base)."""
    t = time.perf_counter()
    cmp.run_master(ssp, scenario, folder, algorithm="jacobi", time_base="ns", extra=extra)
    return (json.loads((folder / "metrics.json").read_text())["wall_time_s"],
            time.perf_counter() - t)


def one_round(ssp: Path, scenario: str, folder: Path, stop_time: float, step: float):
    """``(ours, libcosim, ours recording FEW)``: ``(stepping s, whole process s)`` of each."""
    lib_dir = folder / "libcosim"
    mine = ours(ssp, scenario, folder / "ours")
    t = time.perf_counter()
    cmp.run_libcosim(ssp, cmp.scenario_settings(scenario), lib_dir, stop_time, step)
    lib = (json.loads((lib_dir / "libcosim.json").read_text())["wall_time_s"],
           time.perf_counter() - t)
    return mine, lib, ours(ssp, scenario, folder / "few", ["--record", FEW])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="bench_libcosim.py", description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--system", default=str(ROOT / "fmus" / "ExoSystem.ssp"))
    p.add_argument("--scenario", default="default")
    p.add_argument("--json", default=str(ROOT / "out" / "bench" / "libcosim.json"))
    args = p.parse_args(argv)
    ssp = Path(args.system)
    if not ssp.exists():
        print(f"bench_libcosim: {ssp} not found; build it with 'make fmus'", file=sys.stderr)
        return 2
    if importlib.util.find_spec("libcosimpy") is None:
        print("bench_libcosim: libcosimpy is not installed: .venv/bin/pip install "
              "libcosimpy==0.0.6 (see interop/README.md)", file=sys.stderr)
        return 2
    if args.repeats < 1:
        print(f"bench_libcosim: --repeats {args.repeats}: give at least 1", file=sys.stderr)
        return 2
    stop_time, step = cmp.experiment_of(args.scenario)      # libcosim starts at 0 s
    mine, lib, few, load = [], [], [], []
    with tempfile.TemporaryDirectory(prefix="bench_libcosim_") as tmp:
        for k in range(args.repeats):
            load.append(os.getloadavg()[0])
            try:
                o, li, f = one_round(ssp, args.scenario, Path(tmp) / str(k), stop_time, step)
            except cmp.RunFailed as err:
                print(f"bench_libcosim: {' '.join(str(err).split())[:400]}", file=sys.stderr)
                return 1
            mine.append(o)
            lib.append(li)
            few.append(f)
    load.append(os.getloadavg()[0])
    ratios = [b[0] / a[0] for a, b in zip(mine, lib)]
    whole = [b[1] / a[1] for a, b in zip(mine, lib)]
    few_ratios = [b[0] / a[0] for a, b in zip(few, mine)]     # every output / FEW
    med = statistics.median
    sim = stop_time
    res = dict(scenario=args.scenario, ssp=str(ssp), repeats=args.repeats, simulated_s=sim,
               load_average_1min=load,
               ours_loop_s=[a[0] for a in mine], libcosim_loop_s=[b[0] for b in lib],
               ours_process_s=[a[1] for a in mine], libcosim_process_s=[b[1] for b in lib],
               ours_loop_median_s=med([a[0] for a in mine]),
               ours_record_few=FEW, ours_few_loop_s=[a[0] for a in few],
               ours_few_loop_median_s=med([a[0] for a in few]),
               ratio_ours_over_few_median=med(few_ratios),
               libcosim_loop_median_s=med([b[0] for b in lib]),
               ratio_libcosim_over_ours_per_round=ratios,
               ratio_libcosim_over_ours_median=med(ratios),
               ratio_process_libcosim_over_ours_median=med(whole))
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=1) + "\n")
    r = res["ratio_libcosim_over_ours_median"]
    print(f"{args.scenario} on {ssp.name} ({sim:g} s at {step * 1e3:g} ms, Jacobi, every output "
          f"recorded), median of {args.repeats} rounds side by side, load average "
          f"{min(load):.2f}..{max(load):.2f} (1 min; read the ratios):")
    print(f"  ours     stepping loop {res['ours_loop_median_s']:.3f} s "
          f"({sim / res['ours_loop_median_s']:.1f}x real time), whole process "
          f"{med(res['ours_process_s']):.2f} s")
    print(f"  libcosim simulate_until {res['libcosim_loop_median_s']:.3f} s "
          f"({sim / res['libcosim_loop_median_s']:.1f}x real time), whole process "
          f"{med(res['libcosim_process_s']):.2f} s")
    print(f"  libcosim / ours: {r:.2f} (median of the rounds' ratios, range "
          f"{min(ratios):.2f}..{max(ratios):.2f}; target >= {TARGET:g}: "
          f"{'met' if r >= TARGET else 'NOT met'}); whole processes "
          f"{res['ratio_process_libcosim_over_ours_median']:.2f}")
    print(f"  ours recording --record {FEW} only: stepping loop "
          f"{res['ours_few_loop_median_s']:.3f} s; recording every output takes "
          f"{res['ratio_ours_over_few_median']:.3f} x as long (median of the rounds' ratios)")
    print(f"  wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
