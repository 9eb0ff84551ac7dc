"""Step time of the SafetySupervisor: through FMPy (the built FMU), the slave in-process and
its model in pure Python.

    .venv/bin/python benchmarks/bench_supervisor.py [--steps 5000] [--repeats 5] [--fmu FMU]

The inputs are a recorded closed loop (the ``default`` scenario run by the master over
``--steps`` communication points, the 13 signals the supervisor samples), so every check sees
a nominal run's signals (no trip: the benchmark says so). Per communication point the master
does ``fmi2SetReal`` (13 inputs), ``fmi2GetReal`` (its 8 Real outputs) with
``fmi2GetInteger`` (``reason``, ``reason_joint``, ``mode``) and ``fmi2DoStep`` (samples the
inputs, runs the checks S1-S11, the latch and, on a trip, the reaction). Each is timed on its own and the three together, with
``time.perf_counter_ns``; the median over ``--steps`` steps, then the median of those over
``--repeats`` runs (the runs' range beside it). Also timed: the slave's ``do_step`` called in
Python (no FMI in between) and the model's ``Supervisor.sample`` alone. The target is a median
of 5 us for ``fmi2DoStep``.
"""
from __future__ import annotations

import json
import statistics
import sys
import time
from pathlib import Path

from bench_common import (check_step_time_args, fmpy_point_us, median_us, slave_step_ns,
                          step_time_parser)
from cosim.testing import use_test_helpers

ROOT = Path(__file__).resolve().parents[1]
use_test_helpers()                   # tests/fmi_helpers.py, the models under their plain names

from supervisor_fmu import safetysupervisor_model as sm  # noqa: E402

TARGET_US = 5.0
H = 1e-3
INPUTS = [n for n, *_ in sm.INPUTS]
REALS = [n for n, *_ in sm.OUTPUTS]
INTEGERS = ["reason", "reason_joint", "mode"]
#: the producer's output each input is connected to
SOURCES = [("controller." if n.endswith(".U") else "plant.") + n for n in INPUTS]


def recorded_inputs(steps: int):
    """The supervisor's 13 inputs at each of ``steps`` communication points of ``default``."""
    from cosim.core.master import Experiment, Master
    from cosim.studies import scenarios
    sc = scenarios.load("default")
    master = scenarios.prepare(sc, progress=False)
    r = Master(master.system, sc.parameters, Experiment(stop_time=steps * H),
               progress=False).run()
    assert r.failure is None, r.failure
    assert not r["supervisor.tripped"].any(), "the recorded run tripped"
    cols = [r[c] for c in SOURCES]
    return [[float(c[k]) for c in cols] for k in range(steps)]


def bench_fmu(path: Path, rows):
    from fmi_helpers import Fmu
    fmu = Fmu(path)
    s = fmu.slave("supervisor")
    vin = [fmu.vr[n] for n in INPUTS]
    vout = [fmu.vr[n] for n in REALS]
    vint = [fmu.vr[n] for n in INTEGERS]
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()

    def get():
        s.getReal(vout)
        s.getInteger(vint)

    times = fmpy_point_us(s, vin, rows, get, H, "13 inputs",
                          f"fmi2GetReal ({len(REALS)}) + fmi2GetInteger ({len(INTEGERS)})")
    tripped = s.getReal([fmu.vr["tripped"]])[0]
    s.terminate()
    s.freeInstance()
    fmu.cleanup()
    assert tripped == 0.0, "the supervisor tripped on the recorded run"
    return times


def bench_slave(rows):
    """The slave's ``do_step`` called in Python, as pythonfmu's C++ layer calls it."""
    sys.path.insert(0, str(ROOT / "supervisor_fmu"))
    from SafetySupervisor import SafetySupervisor
    s = SafetySupervisor(instance_name="supervisor", resources=str(ROOT / "supervisor_fmu"))
    vr = {v.name: r for r, v in s.vars.items()}
    vin = [vr[n] for n in INPUTS]
    s.setup_experiment(0.0, None, None)
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    ts = slave_step_ns(s, vin, rows, H)
    assert s.get_real([vr["tripped"]])[0] == 0.0
    return {"slave do_step in-process": median_us(ts)}


def bench_model(rows):
    sup = sm.Supervisor(sm.SupervisorParameters())
    ts = []
    clock = time.perf_counter_ns
    sample = sup.sample
    for k, row in enumerate(rows):
        x = list(row)                  # a fresh sequence each sample, as the slave gives
        a = clock()
        sample(k * H, x)
        ts.append(clock() - a)
    assert sup.out.tripped == 0.0
    return {"model Supervisor.sample": median_us(ts)}


def main(argv=None) -> int:
    parser = step_time_parser(__doc__, 5, ROOT / "fmus" / "SafetySupervisor.fmu",
                              ROOT / "out" / "bench" / "supervisor.json")
    args = parser.parse_args(argv)
    check_step_time_args(parser, args)
    rows = recorded_inputs(args.steps)
    fmu_path = Path(args.fmu)
    runs = []
    for _ in range(args.repeats):
        r = {}
        if fmu_path.exists():
            r.update(bench_fmu(fmu_path, rows))
        r.update(bench_slave(rows))
        r.update(bench_model(rows))
        runs.append(r)
    if not fmu_path.exists():
        print(f"FMPy: {fmu_path} not built (make fmus); skipped")
    print(f"SafetySupervisor step time, default scenario's inputs, {args.steps} steps x "
          f"{args.repeats} runs: median of the runs' medians [us] (range over the runs)")
    summary = {}
    for key in runs[0]:
        values = [r[key] for r in runs]
        summary[key] = dict(median=statistics.median(values), min=min(values), max=max(values))
        print(f"  {key:42s} {summary[key]['median']:7.2f}  ({min(values):.2f}-{max(values):.2f})")
    ok = None
    if "FMPy fmi2DoStep" in summary:
        ok = summary["FMPy fmi2DoStep"]["median"] <= TARGET_US
        print(f"target: FMPy doStep median <= {TARGET_US:g} us: {'met' if ok else 'NOT met'}")
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(dict(steps=args.steps, repeats=args.repeats, runs=runs,
                                   summary=summary, target_us=TARGET_US, met=ok), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main() or 0)
