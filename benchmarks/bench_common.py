"""What the benchmarks share: the step-time benchmarks' command line, the timing loops of a
slave's ``do_step`` called in Python and of an FMU's communication point through FMPy, and
their medians in microseconds."""
from __future__ import annotations

import argparse
import statistics
import time


def step_time_parser(doc: str, repeats: int, fmu, json) -> argparse.ArgumentParser:
    """The command line of a step-time benchmark: ``--steps``, ``--repeats``, ``--fmu`` and
    ``--json`` with these defaults (:func:`check_step_time_args` checks them)."""
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000, help="steps per run (>= 1000)")
    parser.add_argument("--repeats", type=int, default=repeats, help="runs (>= 1)")
    parser.add_argument("--fmu", default=str(fmu))
    parser.add_argument("--json", default=str(json))
    return parser


def check_step_time_args(parser: argparse.ArgumentParser, args) -> None:
    """Exit 2 with the parser's one line when ``--steps`` or ``--repeats`` is too small."""
    if args.steps < 1000 or args.repeats < 1:
        parser.error("--steps must be >= 1000 and --repeats >= 1")


def median_us(ns) -> float:
    """The median of times in ns, in us."""
    return statistics.median(ns) / 1e3


def slave_step_ns(slave, vin, rows, h: float) -> list:
    """Set each row into the inputs ``vin`` and time ``do_step(k h, h)`` alone, as
    pythonfmu's C++ layer calls it (no FMI in between); the times [ns]. Every step must
    succeed."""
    ts = []
    clock = time.perf_counter_ns
    set_real, do_step = slave.set_real, slave.do_step
    for k, row in enumerate(rows):
        set_real(vin, row)
        a = clock()
        ok = do_step(k * h, h)
        ts.append(clock() - a)
        assert ok, f"do_step failed at step {k}"
    return ts


def fmpy_point_us(s, vin, rows, get, h: float, inputs: str, outputs: str) -> dict:
    """A master's communication points through FMPy on the initialized slave ``s``: per row
    ``fmi2SetReal`` of the row into ``vin``, ``get()`` (the outputs' getters) and
    ``fmi2DoStep(k h, h)``, each timed on its own and the three together; their medians [us],
    labelled ``FMPy fmi2SetReal (<inputs>)``, ``FMPy <outputs>``, ``FMPy fmi2DoStep`` and
    ``FMPy set + get + doStep``."""
    t_set, t_get, t_step, t_all = [], [], [], []
    clock = time.perf_counter_ns
    for k, row in enumerate(rows):
        a = clock()
        s.setReal(vin, row)
        b = clock()
        get()
        c = clock()
        s.doStep(k * h, h)
        d = clock()
        t_set.append(b - a)
        t_get.append(c - b)
        t_step.append(d - c)
        t_all.append(d - a)
    return {f"FMPy fmi2SetReal ({inputs})": median_us(t_set),
            f"FMPy {outputs}": median_us(t_get),
            "FMPy fmi2DoStep": median_us(t_step),
            "FMPy set + get + doStep": median_us(t_all)}
