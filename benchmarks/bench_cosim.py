"""Speed of the co-simulation master.

    .venv/bin/python benchmarks/bench_cosim.py [--repeats 5] [--system fmus/ExoSystem.ssp]
                                               [--json out/bench/cosim.json]

1. Real-time factor of the ``default`` scenario's stepping loop (3 s at 1 ms, Gauss-Seidel),
   median over ``--repeats`` runs; target >= 10 (3 s in <= 0.3 s).
2. The monolithic loop over the same model code (``cosim/core/monolithic.py``), run alternately
   with (1) so that both see the same machine; the ratio co-simulation / monolithic of the
   medians; target <= 1.5. The co-simulation runs the compiled stepping loop
   (``cosim/core/exchange.c``); the same ratio with the master's Python loop is reported beside it.
3. Where the co-simulation's time goes: the median cost of each FMI call of the exchange
   (instrumented run, a Python loop with a timer around each call), the master's own loop
   (the compiled one, and the Python fallback) with every FMI call replaced by a C no-op, and
   pythonfmu's per-call cost: ``fmi2GetReal`` of one variable through
   the FMU against the same slave method called in Python, and a ctypes call of a C no-op.
   The front-end's own cost per call: ``fmi2GetReal`` through ``binaries/linux64/<id>.so``
   against the same call on pythonfmu's wrapper directly (target <= 0.5 us).
4. The whole process for 30 simulated seconds, start-up included
   (``python cosim/run.py long``, with and without the plots), median of 3; target >= 10x.
"""
from __future__ import annotations

import argparse
import ctypes
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from cosim.core import exchange, monolithic, ssp
from cosim.core.fmu import Slave
from cosim.core.master import Master
from cosim.studies import scenarios

ROOT = Path(__file__).resolve().parents[1]


def default_master(system_path):
    sc = scenarios.load("default").with_options(system=system_path)
    return scenarios.prepare(sc, progress=False), sc


def side_by_side(system_path, repeats):
    """Alternately: the co-simulation with the compiled loop, with the Python loop, and the
    monolithic loop; wall times of the stepping loops."""
    master, sc = default_master(system_path)
    system = master.system
    co, co_python, mono = [], [], []
    compiled = exchange.available()
    for _ in range(repeats):
        r = Master(system, sc.parameters, sc.experiment, progress=False).run()
        assert r.failure is None, r.failure
        co.append(r.wall_time_s)
        os.environ[exchange.ENV] = "python"
        try:
            r = Master(system, sc.parameters, sc.experiment, progress=False).run()
        finally:
            del os.environ[exchange.ENV]
        assert r.failure is None and r.exchange == "python", r.failure
        co_python.append(r.wall_time_s)
        m = monolithic.simulate(system, sc.parameters, sc.experiment)
        mono.append(m.wall_time_s)
    return co, co_python, mono, sc.experiment, compiled


def call_breakdown(system_path):
    """Median cost per call of each step of the exchange, from one instrumented run."""
    master, _ = default_master(system_path)
    costs = {}
    pc = time.perf_counter_ns

    def loop(self, ops, steps, record, slaves, result):
        n = self.n_steps
        base, rowbytes = record.ctypes.data, record.shape[1] * 8
        h = self.experiment.step
        samples = [[] for _ in ops] + [[] for _ in steps]
        t_all = pc()
        for k in range(n + 1):
            row = base + k * rowbytes
            for i, op in enumerate(ops):
                a = pc()
                op.fn(op.component, op.vr, op.n, row + op.column * 8)
                samples[i].append(pc() - a)
            if k == n:
                break
            for i, op in enumerate(steps):
                a = pc()
                op.fn(op.component, k * h, h, 1)
                samples[len(ops) + i].append(pc() - a)
        wall = (pc() - t_all) * 1e-9
        labels = [f"{op.function} {op.slave.name} ({op.n} values)" for op in ops]
        labels += [f"fmi2DoStep {op.slave.name}" for op in steps]
        for label, s in zip(labels, samples):
            costs[label] = statistics.median(s) / 1000.0
        result.data, result.steps = record, n
        return wall

    original = Master._loop
    Master._loop = loop
    try:
        master.run()
    finally:
        Master._loop = original
    return costs


def master_overhead(system_path, repeats=5, python=False):
    """The stepping loop with every FMI call replaced by a C function that returns 0 at once
    (libc ``abs`` of a null component): what the master itself costs per step; the compiled
    loop, or with ``python`` the Python loop (``EXO_COSIM_EXCHANGE=python``)."""
    master, _ = default_master(system_path)
    libc = ctypes.CDLL(None)
    noop, noop_step = libc["abs"], libc["abs"]          # two function objects, two prototypes
    noop.argtypes = (ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p)
    noop_step.argtypes = (ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int)
    noop.restype = noop_step.restype = ctypes.c_int
    walls = []
    original = Master._loop

    def loop(self, ops, steps, record, slaves, result):
        fake_ops = [op._replace(fn=noop, component=0) for op in ops]
        fake_steps = [op._replace(fn=noop_step, component=0) for op in steps]
        self._others = [op._replace(fn=noop, component=0) for op in self._others]
        return original(self, fake_ops, fake_steps, record, slaves, result)

    Master._loop = loop
    if python:
        os.environ[exchange.ENV] = "python"
    try:
        for _ in range(repeats):
            r = master.run()
            assert r.exchange == ("python" if python or not exchange.available() else
                                  "compiled"), r.exchange
            walls.append(r.wall_time_s)
    finally:
        Master._loop = original
        if python:
            del os.environ[exchange.ENV]
    return statistics.median(walls) / master.n_steps * 1e6


def pythonfmu_call_cost(system_path, n=20000):
    """fmi2GetReal(1 value) through pythonfmu vs the slave's get_real in Python vs ctypes."""
    system = ssp.read(system_path)
    archive = system.components["human"]
    slave = Slave("human", archive)
    slave.instantiate()
    try:
        slave.call("setupExperiment", startTime=0.0)
        slave.call("enterInitializationMode")
        slave.call("exitInitializationMode")
        comp, get, _, _ = slave.fast_functions()
        vr = (ctypes.c_uint * 1)(archive.variables["shoulder.qH"].valueReference)
        val = (ctypes.c_double * 1)()
        va, vv = ctypes.addressof(vr), ctypes.addressof(val)
        pc = time.perf_counter_ns
        samples = []
        for _ in range(n):
            a = pc()
            get(comp, va, 1, vv)
            samples.append(pc() - a)
        through_fmu = statistics.median(samples) / 1000.0
    finally:
        slave.close()
    # the same slave class in Python (its model under the plain name, as in the FMU)
    from cosim.testing import alias_models
    alias_models()
    from human_fmu.HumanMotion import HumanMotion
    py = HumanMotion(instance_name="bench", resources=str(ROOT / "human_fmu"))
    py.exit_initialization_mode()
    vrs = [archive.variables["shoulder.qH"].valueReference]
    samples = []
    for _ in range(n):
        a = pc()
        py.get_real(vrs)
        samples.append(pc() - a)
    in_python = statistics.median(samples) / 1000.0
    libc = ctypes.CDLL(None)
    getpid = libc.getpid
    samples = []
    for _ in range(n):
        a = pc()
        getpid()
        samples.append(pc() - a)
    ctypes_noop = statistics.median(samples) / 1000.0
    timer = []
    for _ in range(n):
        a = pc()
        timer.append(pc() - a)
    return dict(fmi2GetReal_1_value_us=through_fmu, python_get_real_us=in_python,
                ctypes_c_noop_us=ctypes_noop, timer_us=statistics.median(timer) / 1000.0)


def frontend_call_cost(system_path, n=5000, repeats=15):
    """The front-end's own cost per FMI call (interop/fmu_frontend.c): ``fmi2GetReal`` of one
    value through ``binaries/linux64/<id>.so`` (front-end, then pythonfmu's wrapper) against
    the same call on an instance made directly with the wrapper
    (``binaries/linux64/pythonfmu-export.so``), both through ctypes, in alternating blocks of
    ``n`` calls; the median over ``repeats`` of the difference of the blocks' medians."""
    from fmpy.fmi2 import (fmi2CallbackFunctions, fmi2CallbackLoggerTYPE,
                           fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, calloc,
                           free)
    system = ssp.read(system_path)
    archive = system.components["human"]
    slave = Slave("human", archive)
    slave.instantiate()
    unzip = Path(archive.unzip_dir)
    wrapper = ctypes.CDLL(str(unzip / "binaries" / "linux64" / "pythonfmu-export.so"))
    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(lambda *a: None)
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    inst = wrapper.fmi2Instantiate
    inst.restype, inst.argtypes = ctypes.c_void_p, (
        ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p, ctypes.c_void_p,
        ctypes.c_int, ctypes.c_int)
    direct = inst(b"direct", 1, archive.md.guid.encode(),
                  f"file://{unzip / 'resources'}".encode(), ctypes.byref(cb), 0, 0)
    assert direct, "pythonfmu's wrapper did not instantiate"
    try:
        for name in ("setupExperiment", "enterInitializationMode", "exitInitializationMode"):
            slave.call(name, **({"startTime": 0.0} if name == "setupExperiment" else {}))
        w = {k: getattr(wrapper, f"fmi2{k}") for k in ("SetupExperiment",
                                                         "EnterInitializationMode",
                                                         "ExitInitializationMode", "GetReal",
                                                         "FreeInstance")}
        w["SetupExperiment"].argtypes = (ctypes.c_void_p, ctypes.c_int, ctypes.c_double,
                                         ctypes.c_double, ctypes.c_int, ctypes.c_double)
        for k in ("EnterInitializationMode", "ExitInitializationMode", "FreeInstance"):
            w[k].argtypes = (ctypes.c_void_p,)
        assert w["SetupExperiment"](direct, 0, 0.0, 0.0, 0, 0.0) == 0
        assert w["EnterInitializationMode"](direct) == 0
        assert w["ExitInitializationMode"](direct) == 0
        comp, get_front, _, _ = slave.fast_functions()
        get_direct = w["GetReal"]
        get_direct.argtypes, get_direct.restype = (ctypes.c_void_p, ctypes.c_void_p,
                                                   ctypes.c_size_t, ctypes.c_void_p), ctypes.c_int
        vr = (ctypes.c_uint * 1)(archive.variables["shoulder.qH"].valueReference)
        val = (ctypes.c_double * 1)()
        va, vv = ctypes.addressof(vr), ctypes.addressof(val)
        pc = time.perf_counter_ns

        def block(fn, c):
            samples = []
            for _ in range(n):
                a = pc()
                fn(c, va, 1, vv)
                samples.append(pc() - a)
            return statistics.median(samples) / 1000.0
        fronts, directs, diffs = [], [], []
        for _ in range(repeats):
            f, d = block(get_front, comp), block(get_direct, direct)
            fronts.append(f)
            directs.append(d)
            diffs.append(f - d)
        w["FreeInstance"](direct)
    finally:
        slave.close()
    return dict(getReal_front_end_us=statistics.median(fronts),
                getReal_wrapper_direct_us=statistics.median(directs),
                front_end_overhead_per_call_us=statistics.median(diffs),
                front_end_overhead_range_us=[min(diffs), max(diffs)], calls_per_block=n,
                repeats=repeats)


def whole_process(system_path, plots: bool, repeats=3):
    walls = []
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(repeats):
            args = [sys.executable, str(ROOT / "cosim" / "run.py"), "long", "--system",
                    str(system_path), "--out", tmp]
            if not plots:
                args.append("--no-plots")
            a = time.perf_counter()
            p = subprocess.run(args, capture_output=True, text=True,
                               env={**os.environ, "CI": "true"})
            walls.append(time.perf_counter() - a)
            if p.returncode != 0:
                raise SystemExit(f"bench_cosim: {' '.join(args)} failed: {p.stderr.strip()}")
            loop = json.loads((Path(tmp) / "metrics.json").read_text())["wall_time_s"]
    return statistics.median(walls), loop


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--system", default=str(ssp.DEFAULT_SSP))
    parser.add_argument("--json", default=str(ROOT / "out" / "bench" / "cosim.json"))
    parser.add_argument("--skip-process", action="store_true", help="skip measurement 4")
    args = parser.parse_args(argv)
    system_path = Path(args.system)
    if not system_path.exists():
        print(f"bench_cosim: {system_path} not found; build it with 'python -m cosim.core.ssp build'",
              file=sys.stderr)
        return 2
    repeats = max(5, args.repeats)
    co, co_python, mono, exp, compiled = side_by_side(system_path, repeats)
    sim = exp.stop_time - exp.start_time
    co_med, mono_med = statistics.median(co), statistics.median(mono)
    py_med = statistics.median(co_python)
    res = dict(repeats=repeats, simulated_s=sim, exchange_loop="compiled" if compiled
               else "python (cosim/core/libexoexchange.so not built)",
               cosim_loop_s=co, cosim_python_loop_s=co_python, monolithic_loop_s=mono,
               cosim_loop_median_s=co_med, cosim_python_loop_median_s=py_med,
               monolithic_loop_median_s=mono_med,
               real_time_factor_median=sim / co_med,
               monolithic_real_time_factor_median=sim / mono_med,
               ratio_cosim_over_monolithic=co_med / mono_med,
               ratio_cosim_python_loop_over_monolithic=py_med / mono_med,
               fmi_overhead_per_step_us=(co_med - mono_med) / exp.steps() * 1e6)
    res["call_median_us"] = call_breakdown(system_path)
    res["master_loop_overhead_per_step_us"] = master_overhead(system_path)
    res["master_python_loop_overhead_per_step_us"] = master_overhead(system_path, python=True)
    res["fmi_calls_per_step"] = len(res["call_median_us"]) + sum(
        1 for inst in default_master(system_path)[0]._other_outputs.values() for _ in inst)
    res["pythonfmu"] = pythonfmu_call_cost(system_path)
    res["front_end"] = frontend_call_cost(system_path)
    if not args.skip_process:
        for plots in (True, False):
            wall, loop = whole_process(system_path, plots)
            res[f"process_30s_{'with' if plots else 'without'}_plots"] = dict(
                wall_s=wall, real_time_factor=30.0 / wall, loop_s=loop)
    print(f"default (3 s at 1 ms, Gauss-Seidel), median of {repeats}:")
    print(f"  stepping loop      {co_med:.3f} s   real-time factor {sim / co_med:6.1f}x   "
          f"(target >= 10x: {'met' if sim / co_med >= 10 else 'NOT met'})")
    print(f"  monolithic loop    {mono_med:.3f} s   real-time factor {sim / mono_med:6.1f}x")
    ratio = co_med / mono_med
    print(f"  co-sim/monolithic  {ratio:.2f}    (target <= 1.5: "
          f"{'met' if ratio <= 1.5 else 'NOT met'}); FMI overhead "
          f"{res['fmi_overhead_per_step_us']:.1f} us per step; stepping loop: "
          f"{res['exchange_loop']}")
    print(f"  the same with the master's Python loop (EXO_COSIM_EXCHANGE=python): "
          f"{py_med:.3f} s, {py_med / mono_med:.2f} x the monolithic loop")
    print(f"  the master's own loop (FMI calls replaced by a C no-op): "
          f"{res['master_loop_overhead_per_step_us']:.2f} us per step (the Python loop "
          f"{res['master_python_loop_overhead_per_step_us']:.2f} us); "
          f"{res['fmi_calls_per_step']} FMI calls per step")
    print("  median cost per call of the exchange [us]:")
    for label, us in res["call_median_us"].items():
        print(f"    {label:45s} {us:7.2f}")
    p = res["pythonfmu"]
    print(f"  pythonfmu: fmi2GetReal(1 value) {p['fmi2GetReal_1_value_us']:.2f} us through the "
          f"FMU, {p['python_get_real_us']:.2f} us for the slave's get_real in Python, "
          f"{p['ctypes_c_noop_us']:.2f} us for a ctypes call of a C no-op (timer "
          f"{p['timer_us']:.2f} us)")
    fe = res["front_end"]
    print(f"  front-end (interop/fmu_frontend.c): fmi2GetReal(1 value) "
          f"{fe['getReal_front_end_us']:.3f} us through it, {fe['getReal_wrapper_direct_us']:.3f} "
          f"us on pythonfmu's wrapper directly: {fe['front_end_overhead_per_call_us']:.3f} us per "
          f"call (median of {fe['repeats']} x {fe['calls_per_block']} calls, range "
          f"{fe['front_end_overhead_range_us'][0]:.3f}..{fe['front_end_overhead_range_us'][1]:.3f}; "
          f"target <= 0.5: {'met' if fe['front_end_overhead_per_call_us'] <= 0.5 else 'NOT met'})")
    for plots in ("with", "without"):
        key = f"process_30s_{plots}_plots"
        if key in res:
            r = res[key]
            print(f"  whole process, 30 s simulated, {plots} plots: {r['wall_s']:.2f} s wall "
                  f"({r['real_time_factor']:.1f}x real time; loop {r['loop_s']:.2f} s; "
                  f"target >= 10x: {'met' if r['real_time_factor'] >= 10 else 'NOT met'})")
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
