"""Step time of the FuzzyPDController: through FMPy (the built FMU) and in pure Python.

    .venv/bin/python benchmarks/bench_controller.py [--steps 5000] [--fmu FMU]
    .venv/bin/python benchmarks/bench_controller.py --fast-path-error   # vs skfuzzy, 10,081 points

The inputs are a recorded closed loop (the default case, fuzzy PD, monolithic loop), so the
fuzzy scheduler sees the signals it sees in a run. Per communication point the master does
``fmi2SetReal`` (4 inputs), ``fmi2GetReal`` (6 outputs: U, Kp, Kd, computed at the last step)
and ``fmi2DoStep`` (samples the inputs, evaluates the law and commits the step). Each is timed on its own and
the three together, with ``time.perf_counter_ns``; medians over ``--steps`` repetitions
(>= 1000). The target is a median of 40 us for the controller's step, both joints.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

from controller_fmu import fuzzypd_model as ctl
from controller_fmu import fuzzypd_rules as rules
from cosim.testing import use_test_helpers

ROOT = Path(__file__).resolve().parents[1]
use_test_helpers()                   # tests/fmi_helpers.py, tests/test_controller_fuzzy.py

TARGET_US = 40.0


def recorded_inputs(steps: int):
    """(T_HM, T_L) rows of the default case run in the monolithic loop, repeated to length."""
    from cosim.studies import tuning as tune
    run = tune.simulate(ctl.ControllerParameters(), 0.0, 1.0 / 3.0)
    rows = [(float(a), float(b), float(c), float(d))
            for (a, b), (c, d) in zip(run.THM, run.TL)]
    return [rows[k % len(rows)] for k in range(steps)]


def stats(ns):
    us = sorted(v / 1e3 for v in ns)
    return dict(median=statistics.median(us), p90=us[int(0.9 * len(us))],
                p99=us[int(0.99 * len(us))])


def bench_fmu(path: Path, rows, fuzzy: bool):
    from fmi_helpers import Fmu
    fmu = Fmu(path)
    s = fmu.slave("controller")
    vin = [fmu.vr[n] for n in ("shoulder.THM", "elbow.THM", "shoulder.TL", "elbow.TL")]
    vout = [fmu.vr[n] for n in ("shoulder.U", "elbow.U", "shoulder.Kp", "shoulder.Kd",
                                "elbow.Kp", "elbow.Kd")]
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.setBoolean([fmu.vr["fuzzy"]], [fuzzy])
    s.exitInitializationMode()
    t_set, t_get, t_step, t_all = [], [], [], []
    clock = time.perf_counter_ns
    h = 1e-3
    for k, row in enumerate(rows):
        a = clock()
        s.setReal(vin, row)
        b = clock()
        s.getReal(vout)
        c = clock()
        s.doStep(k * h, h)
        d = clock()
        t_set.append(b - a)
        t_get.append(c - b)
        t_step.append(d - c)
        t_all.append(d - a)
    s.terminate()
    s.freeInstance()
    fmu.cleanup()
    return dict(setReal=stats(t_set), getReal=stats(t_get), doStep=stats(t_step),
                cycle=stats(t_all))


def bench_pure(rows, fuzzy: bool):
    law = ctl.make_law(ctl.ControllerParameters.from_flat({"fuzzy": fuzzy}))
    state = ctl.initial_state()
    t_out, t_commit = [], []
    clock = time.perf_counter_ns
    for row in rows:
        THM, TL = row[:2], row[2:]
        a = clock()
        ev = law.evaluate(state, THM, TL)
        b = clock()
        state = law.commit(state, ev, THM, 1e-3)
        c = clock()
        t_out.append(b - a)
        t_commit.append(c - b)
    return dict(output=stats(t_out), advance=stats(t_commit),
                step=stats([a + b for a, b in zip(t_out, t_commit)]))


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


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000, help="repetitions (>= 1000)")
    parser.add_argument("--fmu", default=str(ROOT / "fmus" / "FuzzyPDController.fmu"))
    parser.add_argument("--fast-path-error", action="store_true",
                        help="only measure the fast path's error against skfuzzy")
    args = parser.parse_args(argv)
    if args.fast_path_error:
        fast_path_error()
        return 0
    if args.steps < 1000:
        parser.error("--steps must be >= 1000")
    rows = recorded_inputs(args.steps)
    fmu_path = Path(args.fmu)
    print(f"FuzzyPDController step time, {args.steps} steps, medians [us] (p90, p99)")
    ok = True
    for fuzzy in (True, False):
        label = "fuzzy PD" if fuzzy else "conventional PD"
        if fmu_path.exists():
            r = bench_fmu(fmu_path, rows, fuzzy)
            for key in ("setReal", "getReal", "doStep", "cycle"):
                v = r[key]
                print(f"  FMPy  {label:16s} {key:8s} {v['median']:7.2f}  "
                      f"({v['p90']:.2f}, {v['p99']:.2f})")
            ok &= r["doStep"]["median"] <= TARGET_US and r["cycle"]["median"] <= TARGET_US
        else:
            print(f"  FMPy: {fmu_path} not built (make fmus); skipped")
        r = bench_pure(rows, fuzzy)
        for key in ("output", "advance", "step"):
            v = r[key]
            print(f"  pure  {label:16s} {key:8s} {v['median']:7.2f}  "
                  f"({v['p90']:.2f}, {v['p99']:.2f})")
    for joint, v in bench_inference(rows).items():
        print(f"  fast fuzzy inference, {joint:8s}  {v['median']:7.2f}  ({v['p90']:.2f}, "
              f"{v['p99']:.2f})")
    v = bench_skfuzzy()
    print(f"  skfuzzy ControlSystemSimulation.compute, shoulder, 20 calls: median "
          f"{v['median'] / 1e3:.2f} ms")
    print(f"target: FMPy doStep and full cycle medians <= {TARGET_US:g} us: "
          f"{'met' if ok else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main() or 0)
