"""The exchange moves only what changed: a set skipped while its values are those the input
holds (cosim/README.md section 3, ``Master(skip_unchanged=...)``).

Two tiers: the loops themselves (compiled and Python) on fake FMI functions that log every
call, for the rule -- the first point sets everything, a set is skipped only when its values
equal the last ones set to the bit (-0.0 is not 0.0, a NaN is only its own payload), a call
that did not return fmi2OK is made again, gathered columns arrive in the order of their value
references --; and the built system, whose records are bit-identical with skipping on and
off in both orders and both loops, with events (a tunable parameter, an override), faults and
a supervisor trip.
"""
import ctypes
import os
import struct
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT
from fmi_helpers import log_master_calls

sys.path.insert(0, str(ROOT))
from cosim import testing  # noqa: E402
from cosim.core import exchange, ssp  # noqa: E402
from cosim.core.exchange import RealOp, StepOp  # noqa: E402
from cosim.core.manipulators import CALLBACK, Event, Fault  # noqa: E402
from cosim.core.master import SKIP_ENV, Master  # noqa: E402
from cosim.studies import scenarios  # noqa: E402

STEP = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_double, ctypes.c_double,
                        ctypes.c_int)
NAN = struct.unpack("<d", struct.pack("<Q", 0x7FF8000000000000))[0]
NAN2 = struct.unpack("<d", struct.pack("<Q", 0x7FF8000000000123))[0]     # another payload
H = 0.5

#: what the fake get writes into columns 1..3 at each point, and what the gathered set of
#: columns (3, 1) -- value references (30, 10) -- sends then
SCRIPT = [
    ((1.0, 2.0, 0.0), [(30, 0.0), (10, 1.0)]),      # the first point: every input
    ((1.0, 2.0, 0.0), []),                          # nothing changed: no call
    ((1.0, 2.0, -0.0), [(30, -0.0)]),               # -0.0 is not 0.0
    ((1.0, 2.0, -0.0), []),
    ((NAN, 2.0, -0.0), [(10, NAN)]),
    ((NAN, 2.0, -0.0), []),                         # the same NaN
    ((NAN2, 2.0, -0.0), [(10, NAN2)]),              # another NaN
    ((NAN2, 3.0, 0.0), [(30, 0.0)]),                # (this call returns fmi2Warning)
    ((NAN2, 3.0, 0.0), [(30, 0.0), (10, NAN2)]),    # after a warning: every input again
    ((NAN2, 3.0, 0.0), []),
]
WARN_AT = 7                             # the gathered set returns fmi2Warning at this point


def bits(values):
    return tuple(struct.pack("<d", v) for v in values)


def sent(pairs):
    return [(vr, struct.pack("<d", v)) for vr, v in pairs]


def fake_system():
    """Ops on fake functions: a get writing SCRIPT, a gathered skipping set of columns (3, 1),
    a run of columns 1..2 that never skips, a skipping run of column 2; the calls they log."""
    log = []
    keep = []

    @CALLBACK
    def get(component, vr, n, values):
        t = ctypes.c_double.from_address(values - 8).value        # column 0 of the row
        for j, v in enumerate(SCRIPT[round(t / H)][0]):
            ctypes.c_double.from_address(values + 8 * j).value = v
        return 0

    def setter(name, warn_at=None):
        @CALLBACK
        def set_(component, vr, n, values):
            k = round(ctypes.c_double.from_address(log_time[0]).value / H)
            vrs = ctypes.cast(vr, ctypes.POINTER(ctypes.c_uint))[:n]
            log.append((name, k, [(r, ctypes.string_at(values + 8 * j, 8))
                                  for j, r in enumerate(vrs)]))
            return 1 if k == warn_at else 0
        return set_

    def vr_array(*vrs):
        array = (ctypes.c_uint * len(vrs))(*vrs)
        keep.append(array)
        return ctypes.addressof(array)

    @STEP
    def step(component, t, h, flag):
        return 0

    log_time = [0]
    functions = [get, setter("gathered", WARN_AT), setter("run"), setter("single"), step]
    keep.extend(functions)
    ops = [RealOp(get, 0, 0, 3, 1, None, "get"),
           RealOp(functions[1], 0, vr_array(30, 10), 2, 3, "slave", "fmi2SetReal", (3, 1),
                  True),
           RealOp(functions[2], 0, vr_array(10, 20), 2, 1, "slave", "fmi2SetReal"),
           RealOp(functions[3], 0, vr_array(20), 1, 2, "slave", "fmi2SetReal", (), True)]
    return ops, [StepOp(step, 0, "slave")], log, log_time, keep


def run_loop(kind):
    ops, steps, log, log_time, keep = fake_system()
    n = len(SCRIPT) - 1
    record = np.full((n + 1, 4), np.nan)
    loop_cls = exchange.Rows if kind == "compiled" else exchange.PythonRows
    loop = loop_cls(ops, [], steps, record, "float", 0.0, H)
    done = 0
    for k in range(n + 1):      # one point per chunk: the fake sets read row k's time
        log_time[0] = record.ctypes.data + k * 4 * 8
        done = loop(k, k + 1, n)
        assert done >= 0, loop.failure
    assert done == n + 1
    return log, loop.skipped(), record


@pytest.mark.parametrize("kind", ["compiled", "python"])
def test_a_set_sends_only_the_inputs_whose_values_changed_to_the_bit(kind):
    if kind == "compiled":
        testing.require_core(exchange.available(), "cosim/core/libexoexchange.so")
    log, skipped, record = run_loop(kind)
    gathered = {k: pairs for name, k, pairs in log if name == "gathered"}
    assert gathered == {k: sent(want) for k, (_, want) in enumerate(SCRIPT) if want}
    # without skip: every input at every point
    assert [(k, pairs) for name, k, pairs in log if name == "run"] == [
        (k, sent([(10, c[0]), (20, c[1])])) for k, (c, _) in enumerate(SCRIPT)]
    # column 2 alone: 2.0 until point 7, then 3.0 (the first point sets it, as every input)
    assert [(k, pairs) for name, k, pairs in log if name == "single"] == [
        (0, sent([(20, 2.0)])), (7, sent([(20, 3.0)]))]
    not_sent = sum(2 - len(want) for _, want in SCRIPT) + (len(SCRIPT) - 2)
    assert skipped == not_sent == 20
    np.testing.assert_array_equal(record[:, 0], np.arange(len(SCRIPT)) * H)


@testing.needs_core(exchange.available(), "cosim/core/libexoexchange.so")
def test_both_loops_make_the_same_calls():
    compiled, python = run_loop("compiled"), run_loop("python")
    assert compiled[0] == python[0]
    assert compiled[1] == python[1]
    assert compiled[2].tobytes() == python[2].tobytes()


# ============================================================================ built system
def _master(sc, system, skip, **kw):
    return Master(system, sc.parameters, sc.experiment, progress=False, skip_unchanged=skip,
                  **kw)


CASES = {
    "nominal": dict(),
    # a tunable parameter by an event, an input override on a drive input the supervisor
    # holds constant (set, then released), a fault on the supervisor's STO and one on T_HM
    "events and faults": dict(
        events=[Event.set(0.4, "plant.m_load", 5.0),
                Event.override(0.3, "plant.shoulder.fallback", 1.0, end=0.35),
                Event.override(0.5, "plant.elbow.U_fallback", -2.0, end=0.6)],
        faults=[Fault("value", "supervisor.elbow.STO", 0.2, 0.25, value=1.0),
                Fault("bias", "plant.shoulder.THM -> controller.shoulder.THM", 0.45, 0.55,
                      bias=0.5)]),
    # a fault the supervisor trips on: from then on its drive outputs change
    "supervisor trip": dict(faults=[Fault("value", "plant.shoulder.iA", 0.3, value=1e3)]),
}


@pytest.fixture(scope="module")
def default_system():
    sc = scenarios.load("default").with_options(stop_time=0.8)
    return sc, ssp.read(sc.system)


def every_case(test):
    """Run ``test`` for every case of :data:`CASES`, both orders and both loops."""
    for name, values in (("case", list(CASES)), ("algorithm", ["gauss-seidel", "jacobi"]),
                         ("loop", ["compiled", "python"])):
        test = pytest.mark.parametrize(name, values)(test)
    return pytest.mark.fmu(test)


def case_setup(monkeypatch, default_system, algorithm, loop):
    """``(scenario, system)`` of one case, in ``algorithm``'s order, the ``loop`` chosen."""
    sc, system = default_system
    if loop == "python":
        monkeypatch.setenv(exchange.ENV, "python")
    else:
        testing.require_core(exchange.available(), "cosim/core/libexoexchange.so")
    return sc.with_options(algorithm=algorithm), system


@every_case
def test_records_are_bit_identical_with_skipping_on_and_off(monkeypatch, default_system,
                                                            case, algorithm, loop):
    sc, system = case_setup(monkeypatch, default_system, algorithm, loop)
    on = _master(sc, system, True, **CASES[case]).run()
    off = _master(sc, system, False, **CASES[case]).run()
    assert on.exchange == off.exchange == ("python" if loop == "python" else "compiled")
    assert on.failure is None and off.failure is None, (on.failure, off.failure)
    assert on.columns == off.columns
    assert on.data.tobytes() == off.data.tobytes(), [
        c for c, a, b in zip(on.columns, on.data.T, off.data.T) if a.tobytes() != b.tobytes()]
    assert off.inputs_skipped == 0
    assert on.inputs_skipped >= 6 * (len(on.data) - 50)   # the supervisor's drive outputs
    if case == "supervisor trip":
        assert on["supervisor.tripped"][-1] == 1.0
        assert on["supervisor.shoulder.fallback"][-1] + on["supervisor.shoulder.STO"][-1] > 0


@pytest.mark.fmu
def test_the_first_point_sets_every_input_and_later_points_only_changed_ones(default_system,
                                                                             monkeypatch):
    """Every fmi2SetReal the master makes, logged through wrapped FMU functions: at the
    first point after initialization each connected input is set; afterwards the
    supervisor's drive outputs to the plant (constant without a trip) are not, the wearer's
    pose is at every point; with skipping off every input is set at every point. The
    consecutive sets of one destination are one call."""
    sc, system = default_system
    sc = sc.with_options(stop_time=0.01)
    log = []
    log_master_calls(monkeypatch, log)
    loop = Master._loop

    def marked_loop(self, *args):           # the stepping loop starts: initialization is over
        log.append(("master", "loop"))
        return loop(self, *args)
    monkeypatch.setattr(Master, "_loop", marked_loop)
    plant = system.components["plant"].variables
    drive = {plant[f"{j}.{v}"].valueReference for j in ("shoulder", "elbow")
             for v in ("STO", "fallback", "U_fallback")}
    wearer = {plant[f"{j}.{v}"].valueReference for j in ("shoulder", "elbow")
              for v in ("qH", "dqH")}
    connected = {}
    for c in system.connections:
        connected.setdefault(c.end_element, set()).add(
            system.components[c.end_element].variables[c.end_connector].valueReference)

    def points():
        """The inputs set at each communication point of the stepping loop; the number of
        fmi2SetReal calls to the supervisor at each."""
        out, current, calls = [], {}, [0]
        for inst, what in log[log.index(("master", "loop")) + 1:]:
            if what == "doStep":
                if inst == "supervisor":         # the last instance to step
                    out.append(current)
                    current = {}
                    calls.append(0)
                continue
            current.setdefault(inst, set()).update(what)
            calls[-1] += inst == "supervisor"
        return out + [current], calls

    for skip in (True, False):
        log.clear()
        r = _master(sc, system, skip).run()
        assert r.failure is None
        by_point, supervisor_calls = points()
        assert len(by_point) == len(r.data) == 11
        # its inputs from the plant (two runs of columns) and the controller: one call
        assert supervisor_calls == [1] * 11
        assert by_point[0] == connected, "the first point must set every connected input"
        for k, sets in enumerate(by_point[1:], 1):
            if skip:
                assert not sets["plant"] & drive, k        # unchanged: not set again
                assert wearer <= sets["plant"], k          # the wearer moves: set
            else:
                assert sets == connected, k


@pytest.mark.fmu
def test_skipping_can_be_turned_off_by_the_environment(monkeypatch, default_system):
    sc, system = default_system
    monkeypatch.setenv(SKIP_ENV, "0")
    assert Master(system, sc.parameters, sc.experiment, progress=False).skip_unchanged is False
    monkeypatch.setenv(SKIP_ENV, "1")
    assert Master(system, sc.parameters, sc.experiment, progress=False).skip_unchanged is True
    monkeypatch.delenv(SKIP_ENV)
    assert Master(system, sc.parameters, sc.experiment, progress=False).skip_unchanged is True


@pytest.mark.fmu
@pytest.mark.slow
def test_run_py_default_results_are_byte_identical_with_skipping_on_and_off(tmp_path):
    """``cosim/run.py default``'s results.csv, skipping on (the default) and off
    (EXO_COSIM_SKIP_UNCHANGED=0): the same bytes."""
    import os
    import subprocess
    out = {}
    for skip in ("1", "0"):
        folder = tmp_path / f"skip{skip}"
        p = subprocess.run([sys.executable, str(ROOT / "cosim" / "run.py"), "default",
                            "--no-plots", "--out", str(folder)], capture_output=True, text=True,
                           env={**os.environ, SKIP_ENV: skip, "CI": "true"}, timeout=300)
        assert p.returncode == 0, p.stderr
        out[skip] = (folder / "results.csv").read_bytes()
    assert len(out["1"]) > 1_000_000 and out["1"] == out["0"]
