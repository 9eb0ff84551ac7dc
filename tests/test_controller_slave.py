"""Tier 2: the FuzzyPDController slave instantiated in-process (no FMI binary in between)."""
import math

import numpy as np
from pythonfmu.enums import Fmi2Causality, Fmi2Status, Fmi2Variability

import fuzzypd_model as m
from conftest import ROOT
from FuzzyPDController import FuzzyPDController

H = 1e-3
INPUTS = ("shoulder.THM", "elbow.THM", "shoulder.TL", "elbow.TL")
OUTPUTS = ("shoulder.U", "elbow.U", "shoulder.Kp", "shoulder.Kd", "elbow.Kp", "elbow.Kd")


class Slave:
    """The slave as pythonfmu's C++ layer drives it: by value references."""

    def __init__(self, name="controller", resources=ROOT / "controller_fmu", **params):
        self.s = FuzzyPDController(instance_name=name, resources=str(resources))
        self.vr = {v.name: vr for vr, v in self.s.vars.items()}
        self.vin = [self.vr[n] for n in INPUTS]
        self.vout = [self.vr[n] for n in OUTPUTS]
        self.s.setup_experiment(0.0, None, None)
        self.s.enter_initialization_mode()
        for name_, value in params.items():
            if name_ == "fuzzy":
                self.s.set_boolean([self.vr["fuzzy"]], [value])
            else:
                self.s.set_real([self.vr[name_]], [value])
        self.s.exit_initialization_mode()
        self.k = 0

    def output(self, inputs):
        """Set the inputs at t_k and read the outputs (those of the samples at t_(k-1))."""
        self.s.set_real(self.vin, list(inputs))
        return self.s.get_real(self.vout)

    def outputs(self):
        return self.s.get_real(self.vout)

    def step(self):
        ok = self.s.do_step(self.k * H, H)
        self.k += 1
        return ok

    def counts(self):
        return self.s.get_integer([self.vr["shoulder.saturation_count"],
                                   self.vr["elbow.saturation_count"]])

    def errors(self):
        return [msg.msg for msg in self.s.log_queue if msg.status == Fmi2Status.error]


def random_inputs(n, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * H
    THM = np.stack([3 * np.sin(7 * t) + rng.normal(0, 0.3, n),
                    1.5 * np.cos(5 * t) + rng.normal(0, 0.1, n)], axis=1)
    TL = rng.normal(0, 5, (n, 2))
    return np.concatenate([THM, TL], axis=1)


def test_interface_is_model_md_section_4():
    s = Slave().s
    by_name = {v.name: v for v in s.vars.values()}
    for name in INPUTS:
        assert by_name[name].causality == Fmi2Causality.input
    for name in OUTPUTS + ("shoulder.saturation_count", "elbow.saturation_count"):
        assert by_name[name].causality == Fmi2Causality.output
    for name in ("fuzzy", "U_max", "shoulder.Kp_star", "shoulder.Kd_star", "elbow.Kp_star",
                 "elbow.Kd_star", "shoulder.Kp2", "shoulder.Ki2", "elbow.Kp2", "elbow.Ki2"):
        assert by_name[name].causality == Fmi2Causality.parameter
        assert by_name[name].variability in (Fmi2Variability.fixed, Fmi2Variability.tunable)
    assert by_name["fuzzy"].variability == Fmi2Variability.fixed
    assert s.meta["shoulder.U"] == dict(unit="V", min=None, max=None, depends=())
    assert all(s.meta[name]["depends"] == () for name in OUTPUTS)
    assert s.meta["shoulder.saturation_count"]["depends"] == ()


def test_slave_reproduces_the_pure_law_step_by_step():
    for fuzzy in (True, False):
        slave = Slave(fuzzy=fuzzy)
        p = m.ControllerParameters.from_flat({"fuzzy": fuzzy})
        state = m.initial_state()
        ev = m.first_output(m.make_law(p))
        for row in random_inputs(300):
            out = slave.output(row)          # the law one step late: of the previous samples
            assert out == [ev.U[0], ev.U[1], ev.Kp1[0], ev.Kd1[0], ev.Kp1[1], ev.Kd1[1]]
            assert slave.step()
            ev = m.output(p, state, tuple(row[:2]), tuple(row[2:]))
            state = m.advance(p, state, tuple(row[:2]), tuple(row[2:]), H)
            assert slave.outputs() == [ev.U[0], ev.U[1], ev.Kp1[0], ev.Kd1[0], ev.Kp1[1],
                                       ev.Kd1[1]]
        assert slave.counts() == list(state.saturation_count)
        assert (state.saturation_count[0] > 0) == fuzzy


def test_without_its_compiled_core_the_slave_warns_and_steps_the_python_twin(tmp_path):
    """resources/ without libfuzzypd_core.so (the FMU on a platform it was not built for):
    one warning when initialization ends, and the same outputs and counters to the bit."""
    core_ = Slave("compiled")
    twin = Slave("twin", resources=tmp_path)
    assert type(core_.s._law).__name__ == "CoreStepper", "make fmus builds the core"
    assert type(twin.s._law).__name__ == "TwinStepper"
    warnings = [(q.status, q.msg) for q in twin.s.log_queue]
    assert warnings == [(Fmi2Status.warning, "compiled core not available for this platform: "
                         "running the Python twin of the control law (same results, slower)")]
    assert not core_.s.log_queue
    for row in random_inputs(500, seed=6):
        assert core_.output(row) == twin.output(row)
        assert core_.step() and twin.step()
        assert core_.counts() == twin.counts()
    assert core_.counts()[0] > 0


def test_outputs_do_not_follow_inputs_set_again_at_the_same_point():
    slave = Slave()
    a = slave.output((1.0, 0.2, 0.0, 0.0))
    b = slave.output((2.0, 0.2, 0.0, 0.0))
    assert a == b and a[:2] == [0.0, 0.0]
    assert slave.step()               # the last inputs set are the samples of this point
    ev = m.output(m.ControllerParameters(), m.initial_state(), (2.0, 0.2), (0.0, 0.0))
    assert slave.outputs()[:2] == list(ev.U) and ev.U[0] != 0.0


def test_fmu_state_holds_integrators_previous_error_and_counters():
    slave = Slave()
    rows = random_inputs(200, seed=3)
    for row in rows[:100]:
        slave.output(row)
        slave.step()
    saved = slave.s._get_fmu_state()
    blob = FuzzyPDController._fmu_state_to_bytes(saved)
    first = []
    for row in rows[100:]:
        first.append(slave.output(row))
        slave.step()
    counts = slave.counts()
    saved["state"][2][0] = 1e9            # the slave must have deep-copied what it saved
    for restored in (FuzzyPDController._fmu_state_from_bytes(blob),):
        slave.s._set_fmu_state(restored)
        slave.k = 100
        again = []
        for row in rows[100:]:
            again.append(slave.output(row))
            slave.step()
        assert again == first and slave.counts() == counts


def test_non_finite_input_fails_the_step_with_the_variable_named():
    slave = Slave()
    slave.output((1.0, 0.0, 0.0, 0.0))
    assert slave.step()
    held = slave.outputs()
    assert slave.output((0.5, math.nan, 0.0, 0.0)) == held      # sampled at doStep only
    assert slave.step() is False
    out = slave.outputs()
    assert out[:2] == [0.0, 0.0] and all(math.isnan(v) for v in out[2:])   # drive off
    assert any("at t = 0.001 s: input elbow.THM = nan N.m is not finite" in e
               for e in slave.errors())
    slave.output((0.5, 0.0, 0.0, 0.0))
    assert slave.step() is False                     # stays failed
    assert "stays failed" in slave.errors()[-1]


def test_inputs_that_overflow_the_law_fail_the_step_with_the_inputs_named():
    """Issue 24, case 12: finite inputs near 1e306 N.m (a gain fault of 1e305) made dT_HM/dt
    infinite, then NaN, and the fuzzy inference raised ValueError('cannot convert float NaN
    to integer') out of doStep; now the step fails with the documented error."""
    slave = Slave()
    slave.output((0.0, 0.0, 0.0, 0.0))
    assert slave.step()
    slave.output((1e306, 0.0, 0.0, 0.0))
    assert slave.step() is False                 # D = 1e306 / (T_f + h) overflows
    out = slave.outputs()
    assert out[:2] == [0.0, 0.0] and all(math.isnan(v) for v in out[2:])   # drive off
    assert slave.errors() == [
        "controller: at t = 0.001 s: the inputs shoulder.THM = 1e+306 N.m, elbow.THM = 0.0 "
        "N.m, shoulder.TL = 0.0 N.m, elbow.TL = 0.0 N.m overflow the law (U or dT_HM/dt is not "
        "finite): no torque of the system is this large; check what feeds them; the step was "
        "rejected"]
    slave.output((-1e306, 0.0, 0.0, 0.0))
    assert slave.step() is False                 # stays failed, raises nothing
    assert "stays failed" in slave.errors()[-1]


def test_fixed_parameter_after_initialization_fails_the_instance():
    slave = Slave()
    slave.s.set_real([slave.vr["U_max"]], [24.0])
    slave.output((0.0, 0.0, 0.0, 0.0))
    assert slave.step() is False
    assert any("parameter U_max has variability 'fixed'" in e for e in slave.errors())
    other = Slave()
    other.s.set_boolean([other.vr["fuzzy"]], [False])
    assert other.step() is False
    assert any("parameter fuzzy has variability 'fixed'" in e for e in other.errors())


def test_tunable_gain_applies_at_once_and_a_bad_one_fails_the_step():
    slave = Slave(fuzzy=False)
    slave.s.set_real([slave.vr["shoulder.Kp_star"]], [12.5])
    slave.output((1.0, 0.0, 0.0, 0.0))
    assert slave.step()
    assert slave.outputs()[2] == 12.5         # the step computed with the new gain
    slave.s.set_real([slave.vr["elbow.Kd_star"]], [-0.1])
    slave.output((1.0, 0.0, 0.0, 0.0))
    assert slave.step() is False
    assert any("elbow.Kd_star = -0.1 s is not admissible" in e for e in slave.errors())


def test_inadmissible_parameter_is_refused_when_initialization_ends():
    slave = Slave(**{"shoulder.Ki2": -1.0})          # exit_initialization_mode does not raise
    out = slave.output((1.0, 1.0, 0.0, 0.0))
    assert out[:2] == [0.0, 0.0] and all(math.isnan(v) for v in out[2:])   # drive off
    assert slave.outputs() == out
    errors = slave.errors()
    assert len(errors) == 1 and "refused when initialization ended" in errors[0]
    assert "shoulder.Ki2 = -1.0 V/(N.m.s) is not admissible: it must be >= 0" in errors[0]
    assert slave.step() is False
    assert "shoulder.Ki2 = -1.0" in slave.errors()[-1], "doStep must repeat the reason"


def test_two_instances_are_independent():
    a, b = Slave("a"), Slave("b", fuzzy=False)
    rows = random_inputs(50)
    for row in rows:
        a.output(row)
        a.step()
    ref = Slave("ref")
    for row in rows:
        b.output(row[::-1])
        b.step()
        ref.output(row)
        ref.step()
    assert a.outputs() == ref.outputs() and a.outputs() != b.outputs()
