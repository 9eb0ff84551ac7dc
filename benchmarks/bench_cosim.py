"""Speed of the co-simulation master.

    .venv/bin/python benchmarks/bench_cosim.py [--repeats 5] [--system fmus/ExoSystem.ssp]
                                               [--json out/bench/cosim.json]

1. Real-time factor of the ``default`` scenario's stepping loop (3 s at 1 ms, Gauss-Seidel),
   median over ``--repeats`` rounds; target >= 30 on a quiet machine. The 1-minute load
   average is printed beside it (the machine is shared: read the ratios, not the seconds).
2. The monolithic loop over the same model code (``cosim/exo/monolithic.py``), run in the
   same rounds as (1) so that both see the same machine; the ratio co-simulation / monolithic
   of each round, their median; target <= 1.3. The co-simulation runs the compiled stepping
   loop (``cosim/core/exchange.c``); beside it the same with skipping unchanged sets off
   (``Master(skip_unchanged=False)``) and with the master's Python loop.
3. Where the co-simulation's time goes: the FMI calls per step, counted, and the median cost
   of each FMI call of the exchange (an instrumented run of the Python loop's calls with a
   timer around each; a skipped set is counted, not timed), the master's own loop
   (the compiled one, and the Python fallback) with every FMI call replaced by a C no-op, and
   pythonfmu's per-call cost: ``fmi2GetReal`` of one variable through
   the FMU against the same slave method called in Python, and a ctypes call of a C no-op.
   The front-end's own cost per call: ``fmi2GetReal`` through ``binaries/linux64/<id>.so``
   against the same call on pythonfmu's wrapper directly (target <= 0.5 us; negative when the
   front-end's fast path serves it). ``EXO_FMU_FASTPATH=0`` measures everything without the
   fast path (fmu_common/fmu_fastpath.h), for the comparison.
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

from cosim.core import exchange, ssp
from cosim.exo import monolithic
from cosim.exo.system import DEFAULT_SSP
from cosim.core.fmu import Slave
from cosim.core.master import Master
from cosim.studies import scenarios

ROOT = Path(__file__).resolve().parents[1]


def default_master(system_path):
    sc = scenarios.load("default").with_options(system=system_path)
    return scenarios.prepare(sc, progress=False), sc


def load_average() -> float:
    """The 1-minute load average (the machine is shared: read ratios beside it)."""
    return os.getloadavg()[0]


def side_by_side(system_path, repeats):
    """Alternately: the co-simulation with the compiled loop (skipping unchanged sets, and
    with skipping off), with the Python loop, and the monolithic loop; wall times of the
    stepping loops, and the load average before each round."""
    master, sc = default_master(system_path)
    system = master.system
    co, co_noskip, co_python, mono, load = [], [], [], [], []
    compiled = exchange.available()
    for _ in range(repeats):
        load.append(load_average())
        r = Master(system, sc.parameters, sc.experiment, progress=False).run()
        assert r.failure is None, r.failure
        co.append(r.wall_time_s)
        r = Master(system, sc.parameters, sc.experiment, progress=False,
                   skip_unchanged=False).run()
        assert r.failure is None and r.inputs_skipped == 0, r.failure
        co_noskip.append(r.wall_time_s)
        os.environ[exchange.ENV] = "python"
        try:
            r = Master(system, sc.parameters, sc.experiment, progress=False).run()
        finally:
            del os.environ[exchange.ENV]
        assert r.failure is None and r.exchange == "python", r.failure
        co_python.append(r.wall_time_s)
        m = monolithic.simulate(system, sc.parameters, sc.experiment)
        mono.append(m.wall_time_s)
    load.append(load_average())
    return dict(co=co, co_noskip=co_noskip, co_python=co_python, mono=mono, load=load,
                experiment=sc.experiment, compiled=compiled)


def _label(master, op):
    """``fmi2SetReal plant <- supervisor (6 values)``: the call, its instance, its source."""
    if op.function != "fmi2SetReal":
        return f"{op.function} {op.slave.name} ({op.n} values)"
    sources = sorted({master.columns[c].split(".")[0].split(":")[-1]
                      for c in (op.columns or range(op.column, op.column + op.n))})
    return f"fmi2SetReal {op.slave.name} <- {'+'.join(sources)} ({op.n} inputs)"


def call_breakdown(system_path):
    """Median cost per call of each FMI call of the exchange and the calls made per step,
    counted, from one run of the master's Python loop (``exchange.PythonRows``, the same calls
    as the compiled one) with every FMI function wrapped in a timer; a set whose inputs are all
    unchanged is not made, so it is neither timed nor counted."""
    master, _ = default_master(system_path)
    pc = time.perf_counter_ns
    timed = []

    def wrap(op, label):
        samples, fn = [], op.fn

        def call(*args):
            a = pc()
            status = fn(*args)
            samples.append(pc() - a)
            return status
        timed.append((label, samples))
        return op._replace(fn=call)

    original = Master._loop

    def loop(self, ops, steps, record, slaves, result):
        ops = [wrap(op, _label(self, op)) if op.function.startswith("fmi2") else op
               for op in ops]
        self._others = [wrap(op, f"{op.function} {op.slave.name} ({op.n} values)")
                        for op in self._others]
        steps = [wrap(op, f"fmi2DoStep {op.slave.name}") for op in steps]
        return original(self, ops, steps, record, slaves, result)

    Master._loop = loop
    os.environ[exchange.ENV] = "python"
    try:
        r = master.run()
    finally:
        Master._loop = original
        del os.environ[exchange.ENV]
    assert r.failure is None and r.exchange == "python", r.failure
    n = master.n_steps
    costs = {label: dict(median_us=statistics.median(s) / 1000.0 if s else None,
                         calls_per_step=len(s) / n) for label, s in timed}
    costs["calls per step"] = sum(len(s) for _, s in timed) / n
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
    """The front-end's own cost per FMI call (fmu_common/fmu_frontend.c): ``fmi2GetReal`` of one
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
    parser.add_argument("--system", default=str(DEFAULT_SSP))
    parser.add_argument("--json", default=str(ROOT / "out" / "bench" / "cosim.json"))
    parser.add_argument("--skip-process", action="store_true", help="skip measurement 4")
    args = parser.parse_args(argv)
    system_path = Path(args.system)
    if not system_path.exists():
        print(f"bench_cosim: {system_path} not found; build it with 'python -m cosim.exo.system build'",
              file=sys.stderr)
        return 2
    repeats = max(5, args.repeats)
    sbs = side_by_side(system_path, repeats)
    co, co_noskip, co_python, mono = (sbs[k] for k in ("co", "co_noskip", "co_python", "mono"))
    exp, compiled, load = sbs["experiment"], sbs["compiled"], sbs["load"]
    sim = exp.stop_time - exp.start_time
    co_med, mono_med = statistics.median(co), statistics.median(mono)
    py_med, noskip_med = statistics.median(co_python), statistics.median(co_noskip)
    # the ratio of each round (the runs side by side), then their median: the machine is shared
    ratios = [c / m for c, m in zip(co, mono)]
    res = dict(repeats=repeats, simulated_s=sim, exchange_loop="compiled" if compiled
               else "python (cosim/core/libexoexchange.so not built)",
               load_average_1min=load,
               cosim_loop_s=co, cosim_no_skip_loop_s=co_noskip, cosim_python_loop_s=co_python,
               monolithic_loop_s=mono,
               cosim_loop_median_s=co_med, cosim_no_skip_loop_median_s=noskip_med,
               cosim_python_loop_median_s=py_med,
               monolithic_loop_median_s=mono_med,
               real_time_factor_median=sim / co_med,
               monolithic_real_time_factor_median=sim / mono_med,
               ratio_cosim_over_monolithic=co_med / mono_med,
               ratio_cosim_over_monolithic_per_round=ratios,
               ratio_cosim_over_monolithic_per_round_median=statistics.median(ratios),
               ratio_no_skip_over_skip_per_round_median=statistics.median(
                   [a / b for a, b in zip(co_noskip, co)]),
               ratio_cosim_python_loop_over_monolithic=py_med / mono_med,
               fmi_overhead_per_step_us=(co_med - mono_med) / exp.steps() * 1e6)
    calls = call_breakdown(system_path)
    res["fmi_calls_per_step"] = calls.pop("calls per step")
    res["call_median_us"] = calls
    res["master_loop_overhead_per_step_us"] = master_overhead(system_path)
    res["master_python_loop_overhead_per_step_us"] = master_overhead(system_path, python=True)
    res["pythonfmu"] = pythonfmu_call_cost(system_path)
    res["front_end"] = frontend_call_cost(system_path)
    if not args.skip_process:
        for plots in (True, False):
            wall, loop = whole_process(system_path, plots)
            res[f"process_30s_{'with' if plots else 'without'}_plots"] = dict(
                wall_s=wall, real_time_factor=30.0 / wall, loop_s=loop)
    ratio = statistics.median(ratios)
    res["front_end_fast_path"] = os.environ.get("EXO_FMU_FASTPATH") != "0"
    print(f"default (3 s at 1 ms, Gauss-Seidel), median of {repeats} rounds side by side, "
          f"load average {min(load):.2f}..{max(load):.2f} (1 min; read the ratios), the "
          f"front-end's fast path {'on' if res['front_end_fast_path'] else 'off'} "
          f"(EXO_FMU_FASTPATH=0: off):")
    print(f"  stepping loop      {co_med:.3f} s   real-time factor {sim / co_med:6.1f}x   "
          f"(target >= 30x on a quiet machine: {'met' if sim / co_med >= 30 else 'NOT met'})")
    print(f"  monolithic loop    {mono_med:.3f} s   real-time factor {sim / mono_med:6.1f}x")
    print(f"  co-sim/monolithic  {ratio:.2f} (median of the rounds' ratios, range "
          f"{min(ratios):.2f}..{max(ratios):.2f}; target <= 1.3: "
          f"{'met' if ratio <= 1.3 else 'NOT met'}); FMI overhead "
          f"{res['fmi_overhead_per_step_us']:.1f} us per step; stepping loop: "
          f"{res['exchange_loop']}")
    print(f"  skipping unchanged sets off (Master(skip_unchanged=False)): {noskip_med:.3f} s, "
          f"{res['ratio_no_skip_over_skip_per_round_median']:.3f} x the run with it on")
    print(f"  the same with the master's Python loop (EXO_COSIM_EXCHANGE=python): "
          f"{py_med:.3f} s, {py_med / mono_med:.2f} x the monolithic loop")
    print(f"  the master's own loop (FMI calls replaced by a C no-op): "
          f"{res['master_loop_overhead_per_step_us']:.2f} us per step (the Python loop "
          f"{res['master_python_loop_overhead_per_step_us']:.2f} us)")
    print(f"  FMI calls per step, counted: {res['fmi_calls_per_step']:.3f}; median cost per "
          f"call [us] and calls per step (an instrumented Python loop):")
    for label, c in res["call_median_us"].items():
        us = "skipped" if c["median_us"] is None else f"{c['median_us']:7.2f}"
        print(f"    {label:58s} {us:>7s}  {c['calls_per_step']:6.3f}")
    ctrl = res["call_median_us"].get("fmi2DoStep controller")
    if ctrl:
        print(f"  controller doStep {ctrl['median_us']:.2f} us (target <= 5: "
              f"{'met' if ctrl['median_us'] <= 5 else 'NOT met'})")
    p = res["pythonfmu"]
    print(f"  pythonfmu: fmi2GetReal(1 value) {p['fmi2GetReal_1_value_us']:.2f} us through the "
          f"FMU, {p['python_get_real_us']:.2f} us for the slave's get_real in Python, "
          f"{p['ctypes_c_noop_us']:.2f} us for a ctypes call of a C no-op (timer "
          f"{p['timer_us']:.2f} us)")
    fe = res["front_end"]
    print(f"  front-end (fmu_common/fmu_frontend.c): fmi2GetReal(1 value) "
          f"{fe['getReal_front_end_us']:.3f} us through it, {fe['getReal_wrapper_direct_us']:.3f} "
          f"us on pythonfmu's wrapper directly: {fe['front_end_overhead_per_call_us']:.3f} us per "
          f"call{' (served by the fast path, no Python)' if res['front_end_fast_path'] else ''} "
          f"(median of {fe['repeats']} x {fe['calls_per_block']} calls, range "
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
