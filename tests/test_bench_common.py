"""The benchmarks' shared timing loops (benchmarks/bench_common.py) on a fake clock: what
they call, in which order, and the medians they report."""
import importlib.util
from pathlib import Path

import pytest

_spec = importlib.util.spec_from_file_location(
    "bench_common", Path(__file__).resolve().parents[1] / "benchmarks" / "bench_common.py")
bench_common = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bench_common)


class Clock:
    """``perf_counter_ns`` that only advances when a fake call does its work."""

    def __init__(self):
        self.now = 0

    def perf_counter_ns(self):
        return self.now


class FakeFmpySlave:
    """setReal takes 3 us, doStep 7 us (11 us at t = 0.5: the median passes over it); the
    calls in order."""

    def __init__(self, clock):
        self.clock, self.calls = clock, []

    def setReal(self, vr, values):
        self.calls.append(("setReal", vr, values))
        self.clock.now += 3000

    def doStep(self, t, h):
        self.calls.append(("doStep", t, h))
        self.clock.now += 11000 if t == 0.5 else 7000


def test_fmpy_point_us_times_set_get_and_step_of_each_point(monkeypatch):
    clock = Clock()
    monkeypatch.setattr(bench_common, "time", clock)
    s = FakeFmpySlave(clock)

    def get():
        s.calls.append(("get",))
        clock.now += 5000

    out = bench_common.fmpy_point_us(s, [1, 2], [(0.1, 0.2), (0.3, 0.4), (0.5, 0.6)], get,
                                     0.5, "2 inputs", "fmi2GetReal (1 output)")
    assert s.calls == [("setReal", [1, 2], (0.1, 0.2)), ("get",), ("doStep", 0.0, 0.5),
                       ("setReal", [1, 2], (0.3, 0.4)), ("get",), ("doStep", 0.5, 0.5),
                       ("setReal", [1, 2], (0.5, 0.6)), ("get",), ("doStep", 1.0, 0.5)]
    assert out == {"FMPy fmi2SetReal (2 inputs)": 3.0, "FMPy fmi2GetReal (1 output)": 5.0,
                   "FMPy fmi2DoStep": 7.0, "FMPy set + get + doStep": 15.0}


class FakePythonSlave:
    def __init__(self, clock, fail_at=None):
        self.clock, self.fail_at, self.calls = clock, fail_at, []

    def set_real(self, vr, values):
        self.calls.append(("set_real", vr, values))
        self.clock.now += 100000          # not timed

    def do_step(self, t, h):
        self.calls.append(("do_step", t, h))
        self.clock.now += 2000 + int(t * 1000)
        return t != self.fail_at


def test_slave_step_ns_times_do_step_alone_and_refuses_a_failed_step(monkeypatch):
    clock = Clock()
    monkeypatch.setattr(bench_common, "time", clock)
    s = FakePythonSlave(clock)
    assert bench_common.slave_step_ns(s, [7], [(1.0,), (2.0,)], 1.0) == [2000, 3000]
    assert s.calls == [("set_real", [7], (1.0,)), ("do_step", 0.0, 1.0),
                       ("set_real", [7], (2.0,)), ("do_step", 1.0, 1.0)]
    assert bench_common.median_us([2000, 3000, 9000]) == 3.0
    with pytest.raises(AssertionError, match=r"do_step failed at step 1"):
        bench_common.slave_step_ns(FakePythonSlave(clock, fail_at=1.0), [7], [(1.0,)] * 3, 1.0)


def test_the_step_time_command_line_has_its_defaults_and_refuses_short_runs(capsys):
    parser = bench_common.step_time_parser("Step time of X.\n\nmore", 3, Path("f/X.fmu"),
                                           Path("out/x.json"))
    args = parser.parse_args([])
    assert (args.steps, args.repeats, args.fmu, args.json) == (5000, 3, "f/X.fmu", "out/x.json")
    assert parser.description == "Step time of X."
    bench_common.check_step_time_args(parser, args)            # accepted: nothing happens
    for argv in (["--steps", "999"], ["--repeats", "0"]):
        with pytest.raises(SystemExit) as exit_:
            bench_common.check_step_time_args(parser, parser.parse_args(argv))
        assert exit_.value.code == 2
        assert capsys.readouterr().err.splitlines()[-1].endswith(
            "error: --steps must be >= 1000 and --repeats >= 1")
