"""Step time of the FuzzyPDController, compiled core against its Python twin, side by side.

    .venv/bin/python benchmarks/bench_controller.py [--steps 5000] [--repeats 3] [--fmu FMU]
    .venv/bin/python benchmarks/bench_controller.py --fast-path-error   # vs skfuzzy, 10,081 points

The inputs are a recorded closed loop (the default case, fuzzy PD, monolithic loop), so the
fuzzy scheduler sees the signals it sees in a run. Three layers, each with the compiled core
(``controller_fmu/fuzzypd_core.c``) and with the Python twin, fuzzy PD and conventional PD:

* through FMPy, the built FMU as a master drives it: per communication point ``fmi2SetReal``
  (4 inputs), ``fmi2GetReal`` (6 outputs: U, Kp, Kd, computed at the last step) and
  ``fmi2DoStep`` (samples the inputs, evaluates the law and commits the step), each timed on
  its own and the three together; the twin is the same FMU with ``resources/
  libfuzzypd_core.so`` removed (as on a platform the core was not built for);
* the slave's ``do_step`` called in Python (no FMI in between);
* the law alone: ``fuzzypd_core`` stepper's ``step`` (evaluate and commit, both joints).

Timed with ``time.perf_counter_ns``: the median over ``--steps`` steps, then the median of
those over ``--repeats`` runs (their range beside it), core and twin alternating in each run,
so that their ratio is measured under the same load; the load average is printed at the start
and the end (the machine is shared). The target: the compiled FMU's ``fmi2DoStep`` median
<= 5 us (fuzzy PD). Writes ``--json`` (default out/bench/controller.json).
"""
from __future__ import annotations

import functools
import json
import os
import statistics
import sys
import time
from pathlib import Path

from bench_common import (check_step_time_args, fmpy_point_us, median_us, slave_step_ns,
                          step_time_parser)
from controller_fmu import fuzzypd_core as core
from controller_fmu import fuzzypd_model as ctl
from controller_fmu import fuzzypd_rules as rules
from cosim.testing import use_test_helpers

ROOT = Path(__file__).resolve().parents[1]
use_test_helpers()                   # tests/fmi_helpers.py, tests/test_controller_fuzzy.py

TARGET_US = 5.0
H = 1e-3
IMPLS = ("core", "twin")


def recorded_inputs(steps: int):
    """(T_HM, T_L) rows of the default case run in the monolithic loop, repeated to length."""
    from cosim.studies import tuning as tune
    run = tune.simulate(ctl.ControllerParameters(), 0.0, 1.0 / 3.0)
    rows = [(float(a), float(b), float(c), float(d))
            for (a, b), (c, d) in zip(run.THM, run.TL)]
    return [rows[k % len(rows)] for k in range(steps)]


def open_fmu(path: Path, impl: str):
    """The built FMU extracted; for the twin without its compiled core."""
    from fmi_helpers import Fmu
    fmu = Fmu(path)
    if impl == "twin":
        os.remove(os.path.join(fmu.dir, "resources", core.CORE_LIBRARY))
    return fmu


def bench_fmu(fmu, rows, fuzzy: bool):
    s = fmu.slave("controller")
    vin = [fmu.vr[n] for n in ("shoulder.THM", "elbow.THM", "shoulder.TL", "elbow.TL")]
    vout = [fmu.vr[n] for n in ("shoulder.U", "elbow.U", "shoulder.Kp", "shoulder.Kd",
                                "elbow.Kp", "elbow.Kd")]
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.setBoolean([fmu.vr["fuzzy"]], [fuzzy])
    s.exitInitializationMode()
    times = fmpy_point_us(s, vin, rows, functools.partial(s.getReal, vout), H, "4 inputs",
                          "fmi2GetReal (6 outputs)")
    s.terminate()
    s.freeInstance()
    return times


def bench_slave(rows, fuzzy: bool, resources: str):
    """The slave's ``do_step`` called in Python, as pythonfmu's C++ layer calls it."""
    sys.path.insert(0, str(ROOT / "controller_fmu"))
    from FuzzyPDController import FuzzyPDController
    s = FuzzyPDController(instance_name="controller", resources=resources)
    vr = {v.name: r for r, v in s.vars.items()}
    vin = [vr[n] for n in ("shoulder.THM", "elbow.THM", "shoulder.TL", "elbow.TL")]
    s.setup_experiment(0.0, None, None)
    s.enter_initialization_mode()
    s.set_boolean([vr["fuzzy"]], [fuzzy])
    s.exit_initialization_mode()
    return {"slave do_step in-process": median_us(slave_step_ns(s, vin, rows, H))}


def bench_law(rows, fuzzy: bool, impl: str):
    law = ctl.make_law(ctl.ControllerParameters.from_flat({"fuzzy": fuzzy}))
    step = core.stepper(law, use_core=impl == "core").step
    ts = []
    clock = time.perf_counter_ns
    for THM0, THM1, TL0, TL1 in rows:
        a = clock()
        step(THM0, THM1, TL0, TL1, H)
        ts.append(clock() - a)
    return {"law step (evaluate + commit)": median_us(ts)}


def stats(ns):
    us = sorted(v / 1e3 for v in ns)
    return dict(median=statistics.median(us), p90=us[int(0.9 * len(us))],
                p99=us[int(0.99 * len(us))])


def bench_inference(rows):
    out = {}
    clock = time.perf_counter_ns
    for k, spec in enumerate((rules.SHOULDER_FUZZY, rules.ELBOW_FUZZY)):
        infer = rules.make_fast_inference(spec)
        ts = []
        prev = rows[0][k]
        for row in rows:
            e, de = -row[k], -(row[k] - prev) / 1e-3
            prev = row[k]
            a = clock()
            infer(e, de)
            ts.append(clock() - a)
        out[spec.joint] = stats(ts)
    return out


def bench_skfuzzy(n: int = 20):
    """skfuzzy's own compute on distinct inputs, result cache off (what the fast path avoids)."""
    import random
    from skfuzzy import control as sctrl
    system, _ = rules.build_control_system(rules.SHOULDER_FUZZY)
    sim = sctrl.ControlSystemSimulation(system, cache=False)
    rng = random.Random(0)
    ts = []
    for _ in range(n):
        a = time.perf_counter_ns()
        sim.input["T_e"] = rng.uniform(-5.0, 5.0)
        sim.input["dT_e"] = rng.uniform(-3.0, 3.0)
        sim.compute()
        ts.append(time.perf_counter_ns() - a)
    return stats(ts)


def fast_path_error() -> None:
    """Max |fast path - skfuzzy ControlSystemSimulation.compute| on the test's input sets."""
    import warnings
    import numpy as np
    from test_controller_fuzzy import _random_inputs, _skfuzzy_batch
    warnings.filterwarnings("ignore", category=DeprecationWarning)
    for spec, seed in ((rules.SHOULDER_FUZZY, 7), (rules.ELBOW_FUZZY, 11)):
        cs, _ = rules.build_control_system(spec)
        te, dte = _random_inputs(spec, 10_000, seed)
        kp, kd = _skfuzzy_batch(cs, te, dte)
        infer = rules.make_fast_inference(spec)
        out = np.array([infer(float(a), float(b))[:2] for a, b in zip(te, dte)])
        print(f"{spec.joint:8s} {len(te)} points ({rules.UNIVERSE_POINTS}-point universes): "
              f"max |dKp error| {np.abs(out[:, 0] - kp).max():.3g}, "
              f"max |dKd error| {np.abs(out[:, 1] - kd).max():.3g}")


def load_average() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def main(argv=None) -> int:
    parser = step_time_parser(__doc__, 3, ROOT / "fmus" / "FuzzyPDController.fmu",
                              ROOT / "out" / "bench" / "controller.json")
    parser.add_argument("--fast-path-error", action="store_true",
                        help="only measure the fast path's error against skfuzzy")
    args = parser.parse_args(argv)
    if args.fast_path_error:
        fast_path_error()
        return 0
    check_step_time_args(parser, args)
    if core.load_core() is None:
        print(f"bench_controller: {core.CORE_LIBRARY} is not built; run 'make fmus'",
              file=sys.stderr)
        return 2
    rows = recorded_inputs(args.steps)
    fmu_path = Path(args.fmu)
    load_start = load_average()
    fmus = {impl: open_fmu(fmu_path, impl) for impl in IMPLS} if fmu_path.exists() else {}
    import tempfile
    bare = tempfile.mkdtemp(prefix="bench_controller_")     # resources/ without the core
    resources = {"core": str(ROOT / "controller_fmu"), "twin": bare}
    runs = []              # per run: {fuzzy: {impl: {measure: us}}}
    try:
        for _ in range(args.repeats):
            run = {}
            for fuzzy in (True, False):
                run[fuzzy] = {}
                for impl in IMPLS:
                    r = {}
                    if fmus:
                        r.update(bench_fmu(fmus[impl], rows, fuzzy))
                    r.update(bench_slave(rows, fuzzy, resources[impl]))
                    r.update(bench_law(rows, fuzzy, impl))
                    run[fuzzy][impl] = r
            runs.append(run)
    finally:
        for fmu in fmus.values():
            fmu.cleanup()
        os.rmdir(bare)
    load_end = load_average()
    if not fmus:
        print(f"FMPy: {fmu_path} not built (make fmus); skipped")
    print(f"FuzzyPDController step time, {args.steps} steps x {args.repeats} runs: median of "
          f"the runs' medians [us] (range over the runs); load average {load_start} at the "
          f"start, {load_end} at the end")
    print(f"  {'':34s} {'compiled core':>20s} {'Python twin':>20s} {'twin/core':>9s}")
    summary = {}
    for fuzzy in (True, False):
        label = "fuzzy PD" if fuzzy else "conventional PD"
        print(f" {label}")
        summary[label] = {}
        for key in runs[0][fuzzy]["core"]:
            cell = {}
            for impl in IMPLS:
                values = [r[fuzzy][impl][key] for r in runs]
                cell[impl] = dict(median=statistics.median(values), min=min(values),
                                  max=max(values))
            summary[label][key] = cell
            c, t = cell["core"], cell["twin"]
            print(f"  {key:34s} {c['median']:7.2f} ({c['min']:5.2f}-{c['max']:5.2f}) "
                  f"{t['median']:7.2f} ({t['min']:5.2f}-{t['max']:5.2f}) "
                  f"{t['median'] / c['median']:8.1f}x")
    for joint, v in bench_inference(rows).items():
        print(f"  fast fuzzy inference (Python), {joint:8s}  {v['median']:7.2f}  "
              f"({v['p90']:.2f}, {v['p99']:.2f})")
    v = bench_skfuzzy()
    print(f"  skfuzzy ControlSystemSimulation.compute, shoulder, 20 calls: median "
          f"{v['median'] / 1e3:.2f} ms")
    ok = None
    if fmus:
        ok = summary["fuzzy PD"]["FMPy fmi2DoStep"]["core"]["median"] <= TARGET_US
        print(f"target: FMPy fmi2DoStep median (compiled core, fuzzy PD) <= {TARGET_US:g} us: "
              f"{'met' if ok else 'NOT met'}")
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(dict(steps=args.steps, repeats=args.repeats, summary=summary,
                                   load_average=[load_start, load_end], target_us=TARGET_US,
                                   met=ok), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main() or 0)
