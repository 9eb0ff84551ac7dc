"""Speed of the ExoPlant FMU's doStep through FMPy (target: median <= 100 us per 1 ms step).

    .venv/bin/python benchmarks/bench_plant.py [--repeats 5] [--json out/bench/plant.json]

Drives fmus/ExoPlant.fmu as a master does (FMPy FMU2Slave, logging on): each step sets the six
inputs (the seed's motion, random voltages), calls doStep and reads the 13 outputs. Reports the
median over all steps of all repeats of (a) doStep alone, (b) the whole exchange, and the
stepping time of a 3 s run; then the same integrator in-process, compiled core against its
Python twin, for the ratio.
"""
import argparse
import json
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from cosim.testing import use_test_helpers
from plant_fmu import exoplant_model as em

ROOT = Path(__file__).resolve().parents[1]
use_test_helpers()                   # tests/fmi_helpers.py, tests/plant_reference.py
from fmi_helpers import Fmu  # noqa: E402
import plant_reference as ref  # noqa: E402

INPUTS = ("shoulder.U", "elbow.U", "shoulder.qH", "elbow.qH", "shoulder.dqH", "elbow.dqH")
H, STEPS = 1e-3, 3000


def fmu_run(fmu, U, qH, dqH):
    s = fmu.slave("plant")
    vin = [fmu.vr[n] for n in INPUTS]
    vout = [v.valueReference for v in fmu.md.modelVariables if v.causality == "output"]
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.setReal(vin[2:4], list(qH[0]))
    s.exitInitializationMode()
    do_step, exchange = [], []
    clock = time.perf_counter_ns
    t_run = clock()
    for k in range(STEPS):
        inputs = [U[k, 0], U[k, 1], qH[k, 0], qH[k, 1], dqH[k, 0], dqH[k, 1]]
        t0 = clock()
        s.setReal(vin, inputs)
        t1 = clock()
        s.doStep(k * H, H)
        t2 = clock()
        s.getReal(vout)
        t3 = clock()
        do_step.append(t2 - t1)
        exchange.append(t3 - t0)
    t_run = clock() - t_run
    s.terminate()
    s.freeInstance()
    return do_step, exchange, t_run


def in_process(stepper, U, qH, dqH):
    x = (qH[0, 0], qH[0, 1], 0.0, 0.0, 0.0, 0.0)
    t0 = time.perf_counter_ns()
    for k in range(STEPS):
        x = stepper.step(x, (U[k, 0], U[k, 1], qH[k, 0], qH[k, 1], dqH[k, 0], dqH[k, 1]), H)
    return (time.perf_counter_ns() - t0) / STEPS


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--json", default=str(ROOT / "out" / "bench" / "plant.json"))
    args = parser.parse_args()
    rng = np.random.default_rng(1)
    U = rng.uniform(-12, 12, size=(STEPS, 2))
    _, qH, dqH = ref.seed_motion(STEPS, H)
    fmu = Fmu(ROOT / "fmus" / "ExoPlant.fmu")
    do_step, exchange, runs = [], [], []
    try:
        for _ in range(args.repeats):
            a, b, t = fmu_run(fmu, U, qH, dqH)
            do_step += a
            exchange += b
            runs.append(t)
    finally:
        fmu.cleanup()
    p = em.PlantParameters()
    compiled = statistics.median(in_process(em.Stepper(p, use_core=True), U, qH, dqH)
                                 for _ in range(args.repeats))
    python = statistics.median(in_process(em.Stepper(p, use_core=False), U, qH, dqH)
                               for _ in range(max(1, args.repeats // 2)))
    result = dict(
        doStep_median_us=statistics.median(do_step) / 1e3,
        doStep_p99_us=float(np.percentile(do_step, 99)) / 1e3,
        exchange_median_us=statistics.median(exchange) / 1e3,
        run_3s_stepping_s=statistics.median(runs) / 1e9,
        in_process_compiled_us=compiled / 1e3,
        in_process_python_us=python / 1e3,
        substeps_per_ms=em.SUBSTEPS_PER_MS,
        repeats=args.repeats, steps=STEPS,
    )
    print(f"ExoPlant doStep through FMPy: median {result['doStep_median_us']:.1f} us "
          f"(p99 {result['doStep_p99_us']:.1f} us) per 1 ms step; target <= 100 us")
    print(f"  setReal(6) + doStep + getReal(13): median {result['exchange_median_us']:.1f} us")
    print(f"  3 s run (3000 steps), stepping only: {result['run_3s_stepping_s']:.3f} s "
          f"(target <= 0.3 s)")
    print(f"  integrator in-process: compiled core {result['in_process_compiled_us']:.1f} us, "
          f"Python twin {result['in_process_python_us']:.1f} us per step "
          f"({result['in_process_python_us'] / result['in_process_compiled_us']:.0f}x)")
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    sys.exit(main() or 0)
