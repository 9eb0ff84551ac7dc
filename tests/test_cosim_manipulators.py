"""Timed events and fault injection (cosim/core/manipulators.py) on the built system.

Exact timing at communication points, every event and fault kind, seeded noise, the held
values of stuck and dropout, the compiled loop against the Python loop with manipulators in
both exchange orders, and the refusals (one line naming the problem and the fix).
"""
import dataclasses
import json
import re
import subprocess
import sys

import numpy as np
import pytest

from cosim.core import exchange, manipulator_runtime, ssp
from cosim.core.errors import ConfigurationError, FMUFailure, ScenarioError
from cosim.core.manipulators import Event, Fault
from cosim.core.master import Experiment, Master
from cosim.studies import scenarios
from cosim.studies.faults import without_supervisor

pytestmark = pytest.mark.fmu

SETTINGS = {"human.amplitude": "pi/3", "human.frequency": "1/3", "plant.m_load": 0.0,
            "controller.fuzzy": True}
EXP = Experiment(stop_time=0.4)          # 400 steps at 1 ms
K = 150                                  # the communication point of t = 0.15 s


@pytest.fixture(scope="module")
def full(ssp_path):
    """The system as built (with the safety supervisor)."""
    return ssp.read(ssp_path)


@pytest.fixture(scope="module")
def system(full):
    """The control loop without the supervisor: what these tests look at is the master's
    manipulators, not the supervisor's trips (a test below runs the full system)."""
    return without_supervisor(full)


def run(system, events=(), faults=(), experiment=EXP, settings=SETTINGS, python=False,
        monkeypatch=None):
    if python:
        monkeypatch.setenv(exchange.ENV, "python")
    try:
        r = Master(system, settings, experiment, progress=False, events=events,
                   faults=faults).run()
    finally:
        if python:
            monkeypatch.delenv(exchange.ENV)
    assert r.exchange == ("python" if python else "compiled")
    return r


@pytest.fixture(scope="module")
def baseline(system):
    return run(system)


def same(a, b):
    return np.array_equal(a, b, equal_nan=True)


def assert_rows_equal_until(result, base, k, columns):
    """Rows 0 .. k-1 (and no more) identical to the baseline in every one of ``columns``."""
    for c in columns:
        assert same(result[c][:k], base[c][:k]), c


def test_no_manipulator_adds_no_column(baseline, system):
    assert baseline.columns == Master(system, SETTINGS, EXP).columns
    assert not any(":" in c for c in baseline.columns)
    assert baseline.events == [] and baseline.faults == []


# ------------------------------------------------------------------ events
def test_a_parameter_event_acts_at_its_point_before_the_step_from_it(system, baseline):
    r = run(system, events=[Event.set(K / 1000, "plant.m_load", 5.0)])
    load = r["plant.m_load"]                  # the value in force, read back from the plant
    assert (load[:K] == 0.0).all() and (load[K:] == 5.0).all()
    outputs = [c for c in baseline.columns if c != "time"]
    # the plant's outputs at t_k are its state's: row K is still the baseline's ...
    assert_rows_equal_until(r, baseline, K + 1, outputs)
    # ... and the doStep from t_K already carried the load
    assert not same(r["plant.shoulder.qM"][K + 1], baseline["plant.shoulder.qM"][K + 1])
    assert r.events == [dict(event="set", variable="plant.m_load", value=5.0, time=0.15,
                             step=K, time_applied=0.15, column="plant.m_load", applied=True)]


def test_an_event_between_points_acts_at_the_next_one(system):
    r = run(system, events=[Event.set(0.1234, "plant.m_load", 2.0)])
    load = r["plant.m_load"]
    assert load[123] == 0.0 and load[124] == 2.0
    assert r.events[0]["step"] == 124 and r.events[0]["time_applied"] == r.time[124]


def test_events_in_sequence_and_in_both_orders(system, monkeypatch):
    events = [Event.set(0.3, "plant.m_load", 0.0), Event.set(0.1, "plant.m_load", 10.0)]
    for algorithm in ("gauss-seidel", "jacobi"):
        exp = dataclasses.replace(EXP, algorithm=algorithm)
        a = run(system, events=events, experiment=exp)
        load = a["plant.m_load"]
        assert (load[:100] == 0).all() and (load[100:300] == 10).all() and (load[300:] == 0).all()
        b = run(system, events=events, experiment=exp, python=True, monkeypatch=monkeypatch)
        assert a.columns == b.columns and same(a.data, b.data)


def test_an_input_override_holds_the_input_and_is_released_at_its_end(system, baseline):
    r = run(system, events=[Event.override(K / 1000, "plant.elbow.U", 0.0, end=0.2)])
    held, true = r["override:plant.elbow.U"], r["controller.elbow.U"]
    assert same(held[:K], true[:K]) and (held[K:200] == 0.0).all()
    assert same(held[200:], true[200:]) and not (held[200:] == 0).all()
    # the plant got 0 V from t_K: its current differs from the step after on
    assert_rows_equal_until(r, baseline, K + 1, ["plant.elbow.iA", "controller.elbow.U"])
    assert r["plant.elbow.iA"][K + 1] != baseline["plant.elbow.iA"][K + 1]
    (ev,) = r.events
    assert (ev["event"], ev["step"], ev["time_applied"], ev["end_applied"], ev["connection"]) == \
        ("override", K, 0.15, 0.2, "controller.elbow.U -> plant.elbow.U")


def test_an_override_of_an_unconnected_input_is_set_by_the_master(system, monkeypatch):
    cut = [c for c in system.connections if str(c) != "controller.elbow.U -> plant.elbow.U"]
    open_loop = dataclasses.replace(system, connections=cut)
    settings = {**SETTINGS, "plant.elbow.U": 2.0}          # an unconnected input: a setting
    events = [Event.override(0.1, "plant.elbow.U", -3.0, end=0.2)]
    a = run(open_loop, events=events, settings=settings)
    held = a["override:plant.elbow.U"]
    assert (held[:100] == 2.0).all() and (held[100:200] == -3.0).all() and \
        (held[200:] == 2.0).all()
    # against the same open loop at 2 V throughout: the same until the doStep from 0.1 s,
    # then 5 V less drive makes less current
    steady = run(open_loop, settings=settings)
    di = a["plant.elbow.iA"] - steady["plant.elbow.iA"]
    assert (di[:101] == 0).all() and di[101] < 0 and di[200] < 0
    for algorithm in ("gauss-seidel", "jacobi"):
        exp = dataclasses.replace(EXP, algorithm=algorithm)
        b = run(open_loop, events=events, settings=settings, experiment=exp)
        c = run(open_loop, events=events, settings=settings, experiment=exp, python=True,
                monkeypatch=monkeypatch)
        assert same(b.data, c.data)


# ------------------------------------------------------------------ faults
def window(r, column, ka, kb):
    return r[column][ka:kb]


@pytest.mark.parametrize("target, column", [
    ("plant.shoulder.THM", "fault:plant.shoulder.THM"),
    ("plant.shoulder.THM -> controller.shoulder.THM",
     "fault:plant.shoulder.THM->controller.shoulder.THM")])
def test_bias_gain_value_nan_act_exactly_over_their_window(system, baseline, target, column):
    true = "plant.shoulder.THM"
    for fault, expect in [
            (Fault("bias", target, 0.15, 0.25, bias=0.5), lambda x: x + 0.5),
            (Fault("gain", target, 0.15, 0.25, gain=2.0), lambda x: x * 2.0),
            (Fault("value", target, 0.15, 0.25, value=-1.25), lambda x: np.full_like(x, -1.25))]:
        r = run(system, faults=[fault])
        f, x = r[column], r[true]
        assert same(f[:K], x[:K]) and same(f[250:], x[250:])
        assert same(f[K:250], expect(x[K:250]))
        # the controller is digital: U at t_(K+1) is the law of the samples at t_K
        assert_rows_equal_until(r, baseline, K + 1, ["controller.shoulder.U", true])
        assert r["controller.shoulder.U"][K + 1] != baseline["controller.shoulder.U"][K + 1]
        (d,) = r.faults
        assert (d["fault"], d["step"], d["start_applied"], d["stop_applied"], d["column"]) == \
            (fault.kind, K, 0.15, 0.25, column)
        assert d["consumers"] == ["plant.shoulder.THM -> controller.shoulder.THM"]


def test_a_gain_of_one_leaves_the_run_bit_identical(system, baseline):
    r = run(system, faults=[Fault("gain", "plant.elbow.THM", 0.0, gain=1.0)])
    assert same(r.data[:, :len(baseline.columns)], baseline.data)
    assert same(r["fault:plant.elbow.THM"], baseline["plant.elbow.THM"])


def test_nan_reaches_the_controller_which_refuses_it(system):
    """The FuzzyPDController turns its drive off and fails the step on a NaN input: the run
    stops at the fault's first point, naming the input (controller_fmu/README.md)."""
    r = run(system, faults=[Fault("nan", "plant.elbow.THM", 0.15)])
    assert np.isnan(r["fault:plant.elbow.THM"][K]) and len(r.data) == K + 1
    assert isinstance(r.failure, FMUFailure) and r.failure.instance == "controller"
    assert "elbow.THM = nan" in str(r.failure)


def test_stuck_holds_the_last_value_before_its_window(system, baseline):
    r = run(system, faults=[Fault("stuck", "plant.shoulder.THM", 0.15, 0.25)])
    f, x = r["fault:plant.shoulder.THM"], r["plant.shoulder.THM"]
    assert (f[K:250] == x[K - 1]).all() and f[K - 1] == x[K - 1]
    assert same(f[250:], x[250:]), "it resumes after its window"
    assert x[K] != x[K - 1]


def test_stuck_from_the_start_holds_the_first_value(system):
    r = run(system, faults=[Fault("stuck", "controller.shoulder.U", 0.0)])
    f = r["fault:controller.shoulder.U"]
    assert (f == r["controller.shoulder.U"][0]).all()


def test_dropout_holds_the_last_delivered_value_and_resumes(system):
    r = run(system, faults=[Fault("dropout", "plant.elbow.THM", 0.15, 0.2)])
    f, x = r["fault:plant.elbow.THM"], r["plant.elbow.THM"]
    assert (f[K:200] == x[K - 1]).all() and same(f[200:], x[200:])
    # with a probability, each sample of the window is lost or delivered (seeded)
    r = run(system, faults=[Fault("dropout", "plant.elbow.THM", 0.15, 0.3, probability=0.5,
                                  seed=4)])
    f, x = r["fault:plant.elbow.THM"], r["plant.elbow.THM"]
    delivered = f[K:300] == x[K:300]
    assert 40 < delivered.sum() < 110          # about half of 150
    for k in range(K, 300):                    # a lost sample holds the last delivered one
        if not delivered[k - K]:
            last = max(j for j in range(K - 1, k) if j < K or delivered[j - K])
            assert f[k] == x[last]
    again = run(system, faults=[Fault("dropout", "plant.elbow.THM", 0.15, 0.3,
                                      probability=0.5, seed=4)])
    assert same(again.data, r.data)


def test_noise_is_seeded_reproducible_and_different_with_another_seed(system, baseline):
    def noisy(seed):
        return run(system, faults=[Fault("noise", "plant.shoulder.THM", 0.15, 0.35,
                                         sigma=0.2, seed=seed)])
    a, b, c = noisy(7), noisy(7), noisy(8)
    assert same(a.data, b.data)
    n_a = a["fault:plant.shoulder.THM"] - a["plant.shoulder.THM"]
    n_c = c["fault:plant.shoulder.THM"] - c["plant.shoulder.THM"]
    assert (n_a[:K] == 0).all() and (n_a[350:] == 0).all()
    assert not same(n_a[K:350], n_c[K:350])
    # the draws are numpy's PCG64 from the seed, one per point of the window
    expect = 0.2 * np.random.default_rng(7).standard_normal(200)
    assert np.allclose(n_a[K:350], expect, rtol=0, atol=1e-12)
    assert 0.15 < np.std(n_a[K:350]) < 0.25


def test_output_and_connection_faults_reach_the_consumers_they_name(full, monkeypatch):
    """A fault on an output reaches every consumer, one on a connection only that one: in the
    full system plant.shoulder.THM feeds the controller and the supervisor."""
    if "supervisor" not in full.components:
        pytest.skip("the built system has no supervisor")
    m = Master(full, SETTINGS, EXP, faults=[Fault("bias", "plant.shoulder.THM", 0.1, bias=1.0)])
    col = m.columns.index("fault:plant.shoulder.THM")
    assert m.plan.reads == {("controller", "shoulder.THM"): col,
                            ("supervisor", "shoulder.THM"): col}
    faults = [Fault("bias", "plant.shoulder.THM", 0.1, bias=1.0),
              Fault("gain", "plant.shoulder.THM -> supervisor.shoulder.THM", 0.2, gain=3.0)]
    m = Master(full, SETTINGS, EXP, faults=faults)
    both = m.columns.index("fault:plant.shoulder.THM->supervisor.shoulder.THM")
    assert m.plan.reads == {("controller", "shoulder.THM"): col,
                            ("supervisor", "shoulder.THM"): both}
    r = m.run()
    x, f1, f2 = (r[c] for c in ("plant.shoulder.THM", "fault:plant.shoulder.THM",
                                "fault:plant.shoulder.THM->supervisor.shoulder.THM"))
    # the connection's fault acts on what the output's fault made
    assert same(f1[100:], x[100:] + 1.0) and same(f2[200:], (x[200:] + 1.0) * 3.0)
    assert same(f2[100:200], f1[100:200])
    assert [d["consumers"] for d in r.faults] == [
        ["plant.shoulder.THM -> controller.shoulder.THM",
         "plant.shoulder.THM -> supervisor.shoulder.THM"],
        ["plant.shoulder.THM -> supervisor.shoulder.THM"]]
    # the supervisor sees T_HM disagree with J^T F of the load cell in two consecutive
    # samples (its plausibility_samples): it trips at the sample of 0.101 s
    assert r["supervisor.trip_time"][-1] == pytest.approx(0.101, abs=1e-12)
    monkeypatch.setenv(exchange.ENV, "python")
    p = Master(full, SETTINGS, EXP, faults=faults).run()
    assert p.exchange == "python" and same(p.data, r.data)


EVERY_KIND = [Fault("stuck", "plant.shoulder.THM", 0.05, 0.1),
              Fault("bias", "plant.elbow.THM", 0.1, 0.15, bias=-0.3),
              Fault("gain", "plant.shoulder.TL -> controller.shoulder.TL", 0.12, 0.2, gain=1.5),
              Fault("noise", "human.elbow.qH", 0.0, sigma=1e-3, seed=11),
              Fault("dropout", "plant.elbow.TL", 0.2, 0.3, probability=0.3, seed=2),
              Fault("value", "controller.shoulder.U", 0.3, 0.31, value=10.0)]


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("time_base", ["float", "ns"])
def test_compiled_and_python_loops_agree_with_every_kind(system, monkeypatch, algorithm,
                                                         time_base):
    exp = Experiment(start_time=0.25, stop_time=0.65, algorithm=algorithm, time_base=time_base)
    faults = [dataclasses.replace(f, start=f.start + 0.25,
                                  stop=None if f.stop is None else f.stop + 0.25)
              for f in EVERY_KIND] + [Fault("nan", "controller.shoulder.Kp", 0.3)]  # unread
    events = [Event.set(0.4, "plant.m_load", 3.0), Event.override(0.5, "plant.elbow.U", 1.0)]
    a = run(system, events, faults, exp)
    b = run(system, events, faults, exp, python=True, monkeypatch=monkeypatch)
    assert a.failure is None and b.failure is None
    assert a.columns == b.columns and same(a.data, b.data)
    assert a.faults == b.faults and a.events == b.events
    kp = next(d for d in a.faults if d["target"] == "controller.shoulder.Kp")
    assert np.isnan(a["fault:controller.shoulder.Kp"][50:]).all() and kp["consumers"] == []


def test_streamed_rows_equal_the_kept_ones_with_manipulators(system):
    faults = EVERY_KIND
    events = [Event.set(0.2, "plant.m_load", 1.0)]
    kept = run(system, events, faults)
    blocks = []
    m = Master(system, SETTINGS, EXP, progress=False, events=events, faults=faults)
    m.SINK_ROWS = m.CHUNK = 64                # many chunks, an event inside one of them
    streamed = m.run(sink=lambda block, k0: blocks.append((k0, block.copy())))
    rows = np.concatenate([b for _, b in blocks])
    assert [k for k, _ in blocks][:3] == [0, 64, 128] and streamed.rows == len(rows)
    assert same(rows, kept.data)


def test_a_failing_manipulator_stops_the_run_with_its_name(system, monkeypatch):
    """An exception never crosses the C frame: the callback returns fmi2Error, and the run
    stops there as for a failed FMI call, with the rows before it."""
    works = manipulator_runtime._Stage.__call__

    def broken(self, k, x):
        if k >= 100:
            raise ZeroDivisionError("boom")
        return works(self, k, x)
    monkeypatch.setattr(manipulator_runtime._Stage, "__call__", broken)
    for python in (False, True):
        r = run(system, faults=[Fault("bias", "plant.elbow.THM", 0.1, bias=1.0)],
                python=python, monkeypatch=monkeypatch)
        assert isinstance(r.failure, FMUFailure)
        assert str(r.failure).startswith("instance 'master' failed at t = 0.1 s: manipulator "
                                         "fault:plant.elbow.THM returned fmi2Error: "
                                         "ZeroDivisionError: boom")
        assert len(r.data) == 100


def test_a_fault_that_makes_a_value_not_finite_stops_the_run_naming_it(system, monkeypatch):
    """Issue 24, case 12: four gains of 1e100 (each within the limit) on one target make
    inf; the run stops at that point naming the fault and its target, not with the
    controller's ValueError of a NaN."""
    gains = [Fault("gain", "plant.elbow.THM", 0.1, gain=1e100) for _ in range(4)]
    for python in (False, True):
        r = run(system, faults=gains, python=python, monkeypatch=monkeypatch)
        assert isinstance(r.failure, FMUFailure)
        assert re.match(r"instance 'master' failed at t = 0\.1 s: manipulator "
                        r"fault:plant\.elbow\.THM returned fmi2Error: fault gain on "
                        r"plant\.elbow\.THM from 0\.1 s gain = 1e\+100 made -?inf of "
                        r"-?[0-9.e+]+ at t = 0\.1 s; give a smaller parameter \(kind nan "
                        r"injects NaN\)", str(r.failure)), str(r.failure)
        assert len(r.data) == 100


def test_events_and_faults_that_compose_are_accepted(system):
    """What is legitimate (cosim/README.md section 9): one parameter set at two times, two
    holds of one input one after the other, a bias and a gain on one target together (in
    the order written)."""
    events = [Event.set(0.1, "plant.m_load", 2.0), Event.set(0.2, "plant.m_load", 4.0),
              Event.override(0.1, "plant.elbow.U", 0.0, end=0.2),
              Event.override(0.2, "plant.elbow.U", 1.0, end=0.3)]
    r = run(system, events=events, faults=[Fault("bias", "plant.shoulder.THM", 0.1, 0.3, bias=0.5),
                                           Fault("gain", "plant.shoulder.THM", 0.2, gain=2.0)])
    assert r.failure is None
    x, y = r["plant.shoulder.THM"], r["fault:plant.shoulder.THM"]
    assert same(y[250], (x[250] + 0.5) * 2.0) and same(y[350], x[350] * 2.0)
    U = r["override:plant.elbow.U"]
    assert (U[100:200] == 0.0).all() and (U[200:300] == 1.0).all()


# ------------------------------------------------------------------ refusals
@pytest.mark.parametrize("kw, match", [
    (dict(faults=[Fault("gain", "plant.Fx", 0.1, gain=1e308)]),     # issue 24, case 12
     r"^fault gain on plant.Fx from 0.1 s gain = 1e\+308: gain 1e\+308 is beyond 1e\+100 in "
     r"magnitude: the corrupted signal would overflow to inf or NaN; give at most 1e\+100"),
    (dict(faults=[Fault("noise", "plant.Fx", 0.1, sigma=1e300)]), r"sigma 1e\+300 is beyond"),
    (dict(faults=[Fault("bias", "plant.Fx", 0.1, bias=-1e101)]), r"bias -1e\+101 is beyond"),
    (dict(faults=[Fault("value", "plant.Fx", 0.1, value=1e200)]), r"value 1e\+200 is beyond"),
    # issue 24, case 14: what would silently hide another is refused
    (dict(events=[Event.set(0.1001, "plant.m_load", 2.0), Event.set(0.1004, "plant.m_load", 4.0)]),
     r"^events\[0\] and events\[1\] both set plant.m_load at t = 0.101 s \(communication "
     r"point 101\): one would silently win; give one event, or different times$"),
    (dict(events=[Event.override(0.1, "plant.elbow.U", 0.0),
                  Event.override(0.2, "plant.elbow.U", 1.0, end=0.3)]),
     r"^events\[0\] and events\[1\] both hold plant.elbow.U from 0.2 s to 0.3 s: the later "
     r"hold would silently hide the other there; end the first before the second starts "
     r"\(give it an end\), or drop one$"),
    (dict(faults=[Fault("bias", "plant.Fx", 0.1, bias=1.0),
                  Fault("nan", "plant.Fx", 0.2, 0.3)]),
     r"^faults\[0\] and faults\[1\] both corrupt plant.Fx from 0.2 s to 0.3 s: the nan fault "
     r"would silently hide the other there; end the first before the second starts \(give it "
     r"a stop\), or drop one$"),
    (dict(events=[Event.set(0.1, "plant.Kt", 5.0)]),
     r"plant.Kt is a fixed parameter: it cannot change during a run; set it before the run "
     r"\(\[parameters\] or --set plant.Kt=...\), or change a tunable parameter \(plant's "
     r"tunable ones: m_load\)"),
    (dict(events=[Event.set(0.1, "plant.m_lod", 5.0)]),
     r"unknown variable 'plant.m_lod': plant \(ExoPlant.fmu\) has no variable 'm_lod'; did you "
     r"mean plant.m_load"),
    (dict(events=[Event.set(0.1, "arm.m_load", 5.0)]),
     r"unknown variable 'arm.m_load': names are INSTANCE.VARIABLE with INSTANCE one of human, "
     r"plant, controller"),
    (dict(events=[Event.set(0.4, "plant.m_load", 5.0)]),
     r"time 0.4 s is outside the run \[0, 0.4\) s \(it acts before the doStep from its time"),
    (dict(events=[Event.set(-0.1, "plant.m_load", 5.0)]), r"time -0.1 s is outside the run"),
    (dict(events=[Event.set(1e308, "plant.m_load", 5.0)]),           # was an OverflowError
     r"time 1e\+308 s is outside the run \[0, 0.4\) s"),
    (dict(events=[Event.set(0.1, "plant.m_load", "heavy")]),         # these were TypeErrors
     r"set plant.m_load = 'heavy'\): the value must be a number, got 'heavy'$"),
    (dict(faults=[Fault("gain", "plant.Fx", 0.1, gain="2")]), r"gain must be a number, got '2'"),
    (dict(events=[Event.set(0.1, "plant.m_load", -1.0)]),
     r"plant.m_load = -1 kg is out of range: the model description allows \[0, inf\] kg"),
    (dict(events=[Event.set(0.1, "plant.shoulder.U", 1.0)]),
     r"plant.shoulder.U is an input, not a parameter; override = ... holds an input"),
    (dict(events=[Event.override(0.1, "plant.m_load", 1.0)]),
     r"plant.m_load is a parameter, not an input; set = ... changes a tunable parameter"),
    (dict(events=[Event.override(0.1, "plant.Fx", 1.0)]),
     r"plant.Fx is an output, not an input; an output can be changed on its way to its "
     r"consumers with a \[\[fault\]\] \(kind value, target plant.Fx\)"),
    (dict(events=[Event.override(0.1, "plant.elbow.U", 1.0, end=0.05)]),
     r"end 0.05 s is not after its start 0.1 s"),
    (dict(events=[Event.override(0.1, "plant.elbow.U", 1.0, end=0.5)]),
     r"end 0.5 s is outside the run \[0, 0.4\] s"),
    (dict(faults=[Fault("stuk", "plant.Fx", 0.1)]), r"unknown kind 'stuk'; did you mean stuck\?"),
    (dict(faults=[Fault("bias", "plant.Fx", 0.1)]),
     r"a bias fault needs bias = ... \(the offset added\)"),
    (dict(faults=[Fault("stuck", "plant.Fx", 0.1, gain=2.0)]),
     r"gain does not go with kind stuck \(it takes no parameter\)"),
    (dict(faults=[Fault("noise", "plant.Fx", 0.1, sigma=-1.0)]), r"sigma -1.0 must be > 0"),
    (dict(faults=[Fault("dropout", "plant.Fx", 0.1, probability=0.0)]),
     r"probability 0.0 must be in \(0, 1\]"),
    (dict(faults=[Fault("stuck", "plant.shoulder.U", 0.1)]),
     r"plant.shoulder.U is an input, not an output; a fault acts on an output"),
    (dict(faults=[Fault("stuck", "plant.shoulder.THM -> controller.elbow.THM", 0.1)]),
     r"the system has no connection plant.shoulder.THM -> controller.elbow.THM \(the "
     r"connections from plant.shoulder.THM: plant.shoulder.THM -> controller.shoulder.THM\)"),
    (dict(faults=[Fault("stuck", "plant.Fx", 0.2, 0.1)]), r"stop 0.1 s is not after its start"),
    (dict(faults=[Fault("stuck", "controller.shoulder.saturation_count", 0.1)]),
     r"controller.shoulder.saturation_count is Integer; events and faults act on Real"),
])
def test_refusals_name_the_problem_and_the_fix(system, kw, match):
    with pytest.raises(ConfigurationError, match=match):
        Master(system, SETTINGS, EXP, **kw)


@pytest.mark.parametrize("text, match", [
    ('[[event]]\ntime = 1\nvalue = 2\n', r"give exactly one of set = \"INSTANCE.PARAMETER\""),
    ('[[event]]\ntime = 1\nset = "plant.m_load"\n', r"value is missing"),
    ('[[event]]\ntime = 1\nset = "plant.m_load"\nvalue = 1\nend = 2\n', r"end goes with override"),
    ('[[event]]\ntme = 1\nset = "plant.m_load"\nvalue = 1\n',
     r"unknown key 'tme'; did you mean time\?"),
    ('[[fault]]\nkind = "stuck"\nstart = 1\n', r"target is missing"),
    ('[[fault]]\nkind = "noise"\ntarget = "plant.Fx"\nstart = 1\nsigma = 1\nseed = 0.5\n',
     r"seed must be a whole number, got 0.5"),
    ('event = 3\n', r"event must be an array of tables, written \[\[event\]\]"),
    # issue 24's spirit: these were TypeError tracebacks
    ('system = 5\n', r"bad.toml: system must be a path in quotes, e.g. \"fmus/ExoSystem.ssp\", "
                    r"got 5$"),
    ('[components]\ncontroller = 5\n', r"components.controller must be a path in quotes, e.g. "
                                       r"\"fmus/FuzzyPDController.fmu\", got 5$"),
])
def test_malformed_tables_are_refused(tmp_path, text, match):
    path = tmp_path / "bad.toml"
    path.write_text('description = "x"\n' + text)
    with pytest.raises(ScenarioError, match=match):
        scenarios.load(path)


def test_two_tables_setting_one_parameter_at_one_time_are_refused_naming_both(tmp_path):
    """Issue 24, case 14: the last one won without a word."""
    path = tmp_path / "twice.toml"
    path.write_text('[experiment]\nstop_time = 0.1\n'
                    '[[event]]\ntime = 0.05\nset = "plant.m_load"\nvalue = 5.0\n'
                    '[[event]]\ntime = 0.02\noverride = "plant.elbow.U"\nvalue = 0.0\n'
                    '[[event]]\ntime = 0.05\nset = "plant.m_load"\nvalue = 2.0\n')
    p = subprocess.run([sys.executable, str(ssp.ROOT / "cosim" / "run.py"), str(path),
                        "--out", str(tmp_path / "out")], capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 2, p.stderr
    assert p.stderr == (f"run.py: error: {path} [[event]] #1 and #3 both set plant.m_load at "
                        "t = 0.05 s (communication point 50): one would silently win; give one "
                        "event, or different times\n")


def test_the_command_line_refuses_with_one_line_and_exit_2(tmp_path):
    path = tmp_path / "fixed.toml"
    path.write_text('[experiment]\nstop_time = 0.1\n[[event]]\ntime = 0.05\nset = "plant.Kt"\n'
                    'value = 5.0\n')
    p = subprocess.run([sys.executable, str(ssp.ROOT / "cosim" / "run.py"), str(path),
                        "--out", str(tmp_path / "out")], capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1
    assert p.stderr.startswith("run.py: error: event at 0.05 s (set plant.Kt = 5.0): plant.Kt "
                               "is a fixed parameter")


def test_the_pickup_scenario_says_what_happened_when(tmp_path):
    sc = scenarios.load("pickup")
    assert sc.events == (Event.set(1.5, "plant.m_load", 5.0),)
    p = subprocess.run([sys.executable, str(ssp.ROOT / "cosim" / "run.py"), "pickup",
                        "--stop-time", "1.6", "--no-plots", "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["events"] == [dict(event="set", variable="plant.m_load", value=5.0, time=1.5,
                                step=1500, time_applied=1.5, column="plant.m_load",
                                applied=True)]
    assert m["faults"] == []
    data = np.genfromtxt(tmp_path / "results.csv", delimiter=",", names=True)
    load = data["plantm_load"]
    assert (load[data["time"] < 1.5] == 0).all() and (load[data["time"] >= 1.5] == 5).all()


# ------------------------------------------------------------------ going on without an instance
FAIL_SAFE = {"controller": {"shoulder.U": 0.0, "elbow.U": 0.0}}


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_the_run_goes_on_without_a_failed_instance_holding_its_fail_safe_outputs(
        system, monkeypatch, algorithm):
    """The controller refuses the NaN at t_K (its doStep fails); with ``fail_safe`` the run
    goes on: the plant and the human step from t_K, and from t_(K+1) on the controller's U
    columns hold 0 V (what its drive does: controller_fmu/README.md), its other columns NaN."""
    exp = dataclasses.replace(EXP, algorithm=algorithm)
    faults = [Fault("nan", "plant.elbow.THM", K / 1000)]
    a = Master(system, SETTINGS, exp, faults=faults, fail_safe=FAIL_SAFE).run()
    assert a.failure is None and len(a.data) == 401 and a.steps == 400
    (c,) = a.continued
    assert (c["instance"], c["time"], c["step"]) == ("controller", 0.15, K)
    assert "input elbow.THM = nan N.m is not finite" in c["logged"]
    assert c["outputs"] == {"controller.shoulder.U": 0.0, "controller.elbow.U": 0.0}
    u = a["controller.shoulder.U"]
    assert u[K] != 0 and (u[K + 1:] == 0).all()
    assert np.isnan(a["controller.shoulder.Kp"][K + 1:]).all()
    assert np.isnan(a["controller.elbow.saturation_count"][K + 1:]).all()
    # up to the failed step the run is the one that stops there
    stopped = run(system, faults=faults, experiment=exp)
    assert stopped.failure is not None and same(a.data[:K + 1], stopped.data)
    # the plant goes on stepping: its current decays with the drive at 0 V
    assert np.isfinite(a["plant.shoulder.qM"]).all()
    b = run(system, faults=faults, experiment=exp, python=True, monkeypatch=monkeypatch)
    assert b.failure is not None          # without fail_safe the python loop stops too
    monkeypatch.setenv(exchange.ENV, "python")
    c2 = Master(system, SETTINGS, exp, faults=faults, fail_safe=FAIL_SAFE).run()
    assert c2.exchange == "python" and same(a.data, c2.data)


@pytest.mark.parametrize("fail_safe, match", [
    ({"board": {"shoulder.U": 0.0}}, r"fail_safe: no instance 'board' in the system"),
    ({"controller": {"shoulder.THM": 0.0}}, r"fail_safe: controller.shoulder.THM is not a Real "
                                            r"output of controller"),
    ({"controller": {"shoulder.U": float("nan")}}, r"fail_safe: controller.shoulder.U = nan is "
                                                   r"not finite"),
])
def test_fail_safe_refusals(system, fail_safe, match):
    with pytest.raises(ConfigurationError, match=match):
        Master(system, SETTINGS, EXP, fail_safe=fail_safe)
