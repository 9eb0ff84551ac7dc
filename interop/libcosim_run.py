"""Run our system in DNV's libcosim (the Open Simulation Platform's engine) through libcosimpy.

    .venv/bin/python interop/libcosim_run.py [--ssp fmus/ExoSystem.ssp] [--stop-time 3]
                                             [--step 0.001] [--set INSTANCE.VARIABLE=VALUE ...]
                                             --out DIR
    .venv/bin/python interop/libcosim_run.py --describe [--ssp SSP]

libcosim is a C++ co-simulation library with its own FMI importer (FMI Library): no FMPy and
none of our master's code takes part. The SSP archive is loaded by libcosim's SSP parser
(``cosim_ssp_fixed_step_execution_create``); our FMUs' pythonfmu slaves run on this process's
interpreter, called from libcosim's worker threads (pythonfmu takes the GIL).

Writes ``DIR/results.csv`` in the format of ``cosim/run.py`` (docs/MODEL.md section 4): a column
``time``, then ``<instance>.<variable>`` for every Real output of every instance, one row per
communication point from the start to the stop time, both included. Row ``k`` is libcosim's
time-series sample of step ``k``: the outputs read right after the ``doStep`` that ended at
``t_k`` (row 0: right after ``fmi2ExitInitializationMode``). The algorithm and what it exchanges
when are written down in ``interop/README.md`` ("What libcosim's fixed-step algorithm does").

``--describe`` prints, as JSON, what libcosim reports of each instance's variables (name,
value reference, type, causality, variability: libcosimpy 0.0.6 exposes nothing else).

Exit status 0 done, 1 the simulation failed (also when libcosim aborts: the work runs in a
child process, see :func:`supervise`), 2 bad arguments or a missing file.
"""
from __future__ import annotations

import argparse
import csv
import ctypes
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Dict, List, Optional, Tuple

from cosim.core import expr

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_SSP = ROOT / "fmus" / "ExoSystem.ssp"
NS = 1_000_000_000          # libcosim counts time in integer nanoseconds


class LibcosimError(RuntimeError):
    """libcosim refused the system or failed during the run; the message has libcosim's reason."""


class UsageError(ValueError):
    """A bad argument: an unknown instance or variable, a value that is not a number."""


def _lib():
    try:
        from libcosimpy import _internal
    except ImportError:
        raise UsageError("libcosimpy is not installed: .venv/bin/pip install libcosimpy==0.0.6 "
                         "(see interop/README.md)") from None
    return _internal


def last_error() -> str:
    return _lib().get_last_error_message()


def libcosim_version() -> str:
    lib = _lib().libcosimc()

    class Version(ctypes.Structure):
        _fields_ = [("major", ctypes.c_int), ("minor", ctypes.c_int), ("patch", ctypes.c_int)]

    fn = lib.cosim_libcosim_version
    fn.restype = Version
    v = fn()
    return f"{v.major}.{v.minor}.{v.patch}"


def quiet(level: str = "WARNING") -> None:
    """libcosim logs every FMI Library action at debug level by default."""
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    log_output_level(CosimLogLevel[level])


# ------------------------------------------------------------------ values from the command line
def parse_number(text: str) -> float:
    """A float literal or an arithmetic expression of numbers, ``pi``, ``nan`` and ``inf``
    (``pi/3``, ``1/3``, ``-inf``): the master's reading (cosim/core/expr.py)."""
    try:
        return expr.evaluate(text)
    except ValueError:
        raise UsageError(expr.too_long(text) or f"{expr.shown(text)} is not a number (a float, "
                         "or an expression of numbers and pi such as pi/3)") from None


# ------------------------------------------------------------------ the execution
class LibcosimSystem:
    """An SSP loaded by libcosim's SSP parser, at a fixed step of ``step`` seconds."""

    def __init__(self, ssp: Path = DEFAULT_SSP, step: float = 1e-3):
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimEnums import CosimVariableCausality, CosimVariableType

        ssp = Path(ssp)
        if not ssp.exists():
            raise FileNotFoundError(f"{ssp} not found: run 'make fmus' (it builds "
                                    "fmus/ExoSystem.ssp) or give --ssp")
        self.step_ns = round(step * NS)
        if self.step_ns <= 0 or abs(self.step_ns - step * NS) > 1e-6 * step * NS:
            raise UsageError(f"step {step!r} s is not a positive whole number of nanoseconds")
        try:
            self.execution = CosimExecution.from_ssp_file(str(ssp), step_size=self.step_ns)
        except AssertionError:
            raise LibcosimError(f"libcosim cannot load {ssp}: {last_error()}") from None
        self.instances: Dict[str, int] = {
            info.name.decode(): info.index for info in self.execution.slave_infos()}
        self.variables: Dict[str, Dict[str, object]] = {}
        for inst, index in self.instances.items():
            self.variables[inst] = {v.name.decode(): v
                                    for v in self.execution.slave_variables(index)}
        self._types = CosimVariableType
        self._causality = CosimVariableCausality

    def ordered_instances(self, order: Optional[List[str]] = None) -> List[str]:
        """Instance names in ``order`` first (default human, plant, controller), then the rest
        in libcosim's slave-index order."""
        order = order or ["human", "plant", "controller"]
        by_index = sorted(self.instances, key=self.instances.get)
        return [i for i in order if i in self.instances] + [i for i in by_index if i not in order]

    def outputs(self, instance: str) -> List[Tuple[str, int]]:
        """``(name, value reference)`` of the Real outputs, in value-reference order (the order
        of the model description for pythonfmu FMUs)."""
        out = [(n, v.reference) for n, v in self.variables[instance].items()
               if v.causality == self._causality.OUTPUT.value and v.type == self._types.REAL.value]
        return sorted(out, key=lambda x: x[1])

    def set_initial(self, name: str, text: str) -> None:
        """``instance.variable = value`` before the run (libcosim's initial values)."""
        inst, _, var = name.partition(".")
        if inst not in self.instances:
            raise UsageError(f"--set {name}: no instance {inst!r} (instances: "
                             f"{', '.join(self.instances)})")
        v = self.variables[inst].get(var)
        if v is None:
            raise UsageError(f"--set {name}: instance {inst!r} has no variable {var!r}")
        index, t = self.instances[inst], v.type
        ex = self.execution
        if t == self._types.REAL.value:
            ok = ex.real_initial_value(index, v.reference, parse_number(text))
        elif t == self._types.BOOLEAN.value:
            word = text.strip().lower()
            if word not in ("true", "false", "1", "0"):
                raise UsageError(f"--set {name}={text}: a Boolean is true or false")
            ok = ex.boolean_initial_value(index, v.reference, word in ("true", "1"))
        elif t == self._types.INTEGER.value:
            ok = ex.integer_initial_value(index, v.reference, int(parse_number(text)))
        else:
            ok = ex.string_initial_value(index, v.reference, text)
        if not ok:
            raise LibcosimError(f"libcosim refused the initial value {name}={text}: {last_error()}")

    def describe(self) -> Dict[str, List[dict]]:
        from libcosimpy.CosimEnums import CosimVariableVariability
        out = {}
        for inst in self.ordered_instances():
            out[inst] = [dict(name=n, reference=v.reference,
                              type=self._types(v.type).name.lower(),
                              causality=self._causality(v.causality).name.lower(),
                              variability=CosimVariableVariability(v.variability).name.lower())
                         for n, v in self.variables[inst].items()]
        return out

    def run(self, stop_time: float) -> Tuple[List[str], List[List[float]], float]:
        """Simulate from 0 to ``stop_time``; ``(columns, rows, wall time of the stepping [s])``."""
        from libcosimpy.CosimObserver import CosimObserver
        from libcosimpy._internal import libcosimc

        n_steps = round(stop_time * NS / self.step_ns)
        if n_steps < 1 or abs(n_steps * self.step_ns - stop_time * NS) > 1.0:
            raise UsageError(f"stop time {stop_time!r} s is not a positive whole number of steps "
                             f"of {self.step_ns / NS!r} s")
        observer = CosimObserver.create_time_series(buffer_size=n_steps + 16)
        if not self.execution.add_observer(observer):
            raise LibcosimError(f"libcosim refused the observer: {last_error()}")
        columns = ["time"]
        series = []
        for inst in self.ordered_instances():
            for name, vr in self.outputs(inst):
                if not observer.start_time_series(self.instances[inst], vr, self._types.REAL):
                    raise LibcosimError(f"cannot observe {inst}.{name}: {last_error()}")
                columns.append(f"{inst}.{name}")
                series.append((self.instances[inst], vr))
        t0 = time.perf_counter()
        ok = self.execution.simulate_until(n_steps * self.step_ns)
        wall = time.perf_counter() - t0
        if not ok:
            raise LibcosimError(f"libcosim stopped at t = {self.execution.status().current_time / NS:g}"
                                f" s: {last_error()}")
        fn = libcosimc().cosim_observer_slave_get_real_samples
        fn.restype = ctypes.c_int64
        fn.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_uint32, ctypes.c_int64,
                       ctypes.c_size_t, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
        m = n_steps + 1
        values = (ctypes.c_double * m)()
        steps = (ctypes.c_int64 * m)()
        times = (ctypes.c_int64 * m)()
        cols = []
        for slave, vr in series:
            got = fn(ctypes.cast(observer.ptr(), ctypes.c_void_p), slave, vr, 0, m,
                     values, steps, times)
            if got != m or list(steps) != list(range(m)):
                raise LibcosimError(f"libcosim's time-series observer returned {got} samples of "
                                    f"slave {slave}, value reference {vr} (expected {m})")
            cols.append(list(values))
        t = [x / NS for x in times]          # libcosim's own time points
        rows = [[t[k]] + [c[k] for c in cols] for k in range(m)]
        self._observer = observer             # keep alive as long as the execution
        return columns, rows, wall


def write_csv(path: Path, columns: List[str], rows: List[List[float]]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(columns)
        for r in rows:
            w.writerow([repr(float(x)) for x in r])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="interop/libcosim_run.py", description=__doc__.split("\n\n")[0])
    p.add_argument("--ssp", default=str(DEFAULT_SSP), help="SSP archive (default fmus/ExoSystem.ssp)")
    p.add_argument("--out", help="output folder for results.csv")
    p.add_argument("--stop-time", type=float, default=3.0, metavar="S")
    p.add_argument("--step", type=float, default=1e-3, metavar="H", help="communication step [s]")
    p.add_argument("--set", action="append", default=[], metavar="INSTANCE.VARIABLE=VALUE")
    p.add_argument("--describe", action="store_true", help="print the variables libcosim reports")
    p.add_argument("--log-level", default="WARNING",
                   choices=("TRACE", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL"))
    args = p.parse_args(argv)
    if not args.describe and not args.out:
        p.error("--out DIR is required (or --describe)")
    try:
        quiet(args.log_level)
        system = LibcosimSystem(Path(args.ssp), args.step)
        if args.describe:
            print(json.dumps(dict(libcosim=libcosim_version(), instances=system.describe()),
                             indent=1))
            return 0
        for item in args.set:
            name, sep, value = item.partition("=")
            if not sep:
                raise UsageError(f"--set {item!r}: expected INSTANCE.VARIABLE=VALUE")
            system.set_initial(name.strip(), value)
        columns, rows, wall = system.run(args.stop_time)
        out = Path(args.out)
        write_csv(out / "results.csv", columns, rows)
        (out / "libcosim.json").write_text(json.dumps(dict(
            libcosim=libcosim_version(), ssp=str(args.ssp), steps=len(rows) - 1,
            step=args.step, wall_time_s=wall, settings=args.set), indent=1) + "\n")
        print(f"libcosim {libcosim_version()}: {len(rows) - 1} steps in {wall:.2f} s -> "
              f"{out / 'results.csv'}")
        return 0
    except (UsageError, FileNotFoundError) as err:
        print(f"libcosim_run.py: error: {err}", file=sys.stderr)
        return 2
    except LibcosimError as err:
        print(f"libcosim_run.py: error: {err}", file=sys.stderr)
        return 1


def supervise(argv) -> int:
    """Run :func:`main` in a child process and report a child killed by a signal.

    libcosim 0.11.2 runs ``fmi2ExitInitializationMode`` (and the steps) on its worker pool and
    does not catch the ``cosim::error`` it throws there when an FMU returns fmi2Error: the
    process ends in ``std::terminate`` (SIGABRT). Our FMUs return fmi2Error for a refused
    parameter (their status tells the truth), so this happens for a plain bad setting; the
    parent then says so, with the FMU's own message already in the log, and exits 1.
    """
    import os
    import signal
    env = dict(os.environ, EXO_LIBCOSIM_CHILD="1")
    child = subprocess.run([sys.executable, str(Path(__file__).resolve()), *argv], env=env)
    if child.returncode >= 0:
        return child.returncode
    try:
        name = signal.Signals(-child.returncode).name
    except ValueError:
        name = f"signal {-child.returncode}"
    print(f"libcosim_run.py: error: libcosim aborted the simulation ({name}): libcosim 0.11.2 "
          "does not catch an FMU's fmi2Error on its worker threads (e.g. a parameter refused "
          "by fmi2ExitInitializationMode); the FMU's message is in the log above",
          file=sys.stderr)
    return 1


if __name__ == "__main__":
    import os
    if os.environ.get("EXO_LIBCOSIM_CHILD") == "1":
        sys.exit(main())
    sys.exit(supervise(sys.argv[1:]))
