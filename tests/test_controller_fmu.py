"""Tier 3: the built FuzzyPDController FMU driven through FMPy, as a master drives it."""
import math

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

import fuzzypd_model as m
from conftest import built_fmu, extracted_fmu
from fmi_helpers import FmiLog, Fmu, SlaveRun

H = 1e-3
INPUTS = ("shoulder.THM", "elbow.THM", "shoulder.TL", "elbow.TL")
OUTPUTS = ("shoulder.U", "elbow.U", "shoulder.Kp", "shoulder.Kd", "elbow.Kp", "elbow.Kd")
COUNTS = ("shoulder.saturation_count", "elbow.saturation_count")

pytestmark = pytest.mark.fmu


controller = extracted_fmu("FuzzyPDController")


class ControllerRun(SlaveRun):
    """One controller instance: set inputs and read outputs at t_k, then doStep(t_k, h)."""

    def __init__(self, fmu, name="controller", params=None, log=None):
        super().__init__(fmu, name, log, INPUTS, OUTPUTS)
        self.vcount = [fmu.vr[n] for n in COUNTS]
        self.init(params)

    def init(self, params=None):
        self.s.setupExperiment(startTime=0.0)
        self.s.enterInitializationMode()
        for name, value in (params or {}).items():
            if name == "fuzzy":
                self.s.setBoolean([self.fmu.vr[name]], [value])
            else:
                self.s.setReal([self.fmu.vr[name]], [value])
        self.s.exitInitializationMode()
        self.k = 0

    def output(self, inputs):
        self.s.setReal(self.vin, [float(v) for v in inputs])
        return self.s.getReal(self.vout)

    def step(self):
        self.s.doStep(self.k * H, H)
        self.k += 1

    def counts(self):
        return self.s.getInteger(self.vcount)

    def outputs_over(self, rows):
        """For each row: its inputs set, the outputs read, one step; the outputs."""
        out = []
        for row in rows:
            out.append(self.output(row))
            self.step()
        return out


def inputs(n, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * H
    THM = np.stack([3 * np.sin(7 * t) + rng.normal(0, 0.3, n),
                    1.5 * np.cos(5 * t) + rng.normal(0, 0.1, n)], axis=1)
    return np.concatenate([THM, rng.normal(0, 5, (n, 2))], axis=1)


def law_trajectory(params, rows):
    """What the FMU outputs at each t_k: the law of the samples at t_(k-1), first_output at t_0."""
    state, out = m.initial_state(), []
    ev = m.first_output(m.make_law(params))
    for row in rows:
        out.append([ev.U[0], ev.U[1], ev.Kp1[0], ev.Kd1[0], ev.Kp1[1], ev.Kd1[1]])
        ev_k = m.output(params, state, tuple(row[:2]), tuple(row[2:]))
        state = m.commit(params, state, ev_k, tuple(row[:2]), H)
        ev = ev_k
    return np.array(out), state


# ------------------------------------------------------------------ model description
def test_fmpy_validate_finds_no_problem():
    assert validate_fmu(str(built_fmu("FuzzyPDController"))) == []


def test_contract_names_units_and_no_direct_dependencies(controller):
    v = controller.vars
    for name in INPUTS:
        assert (v[name].causality, v[name].unit) == ("input", "N.m"), name
    for name, unit in zip(OUTPUTS, ("V", "V", "1", "s", "1", "s")):
        assert (v[name].causality, v[name].unit) == ("output", unit), name
    for name in COUNTS:
        assert (v[name].causality, v[name].type, v[name].variability) == \
            ("output", "Integer", "discrete")
    assert v["fuzzy"].type == "Boolean" and v["fuzzy"].variability == "fixed"
    defaults = m.ControllerParameters().flat()
    for name, info in m.PARAMETER_INFO.items():
        assert v[name].causality == "parameter" and v[name].variability == info["variability"]
        if name != "fuzzy":
            assert float(v[name].start) == defaults[name], name
            assert v[name].unit == info["unit"], name
    deps = {o.variable.name: sorted(d.name for d in o.dependencies)
            for o in controller.md.outputs}
    # a digital controller: the output at t_(k+1) is the law of the samples at t_k
    assert all(deps[name] == [] for name in OUTPUTS + COUNTS), deps
    assert {u.variable.name for u in controller.md.initialUnknowns} >= set(OUTPUTS)


# ------------------------------------------------------------------ behaviour through FMPy
@pytest.mark.parametrize("fuzzy", [True, False])
def test_fmu_outputs_the_pure_law_one_step_later(controller, fuzzy):
    rows = inputs(400, seed=1)
    ref, state = law_trajectory(m.ControllerParameters.from_flat({"fuzzy": fuzzy}), rows)
    run = ControllerRun(controller, params={"fuzzy": fuzzy})
    try:
        got = run.outputs_over(rows)
        counts = run.counts()
    finally:
        run.close()
    np.testing.assert_array_equal(np.array(got), ref, err_msg="FMU vs fuzzypd_model")
    assert counts == list(state.saturation_count)


def test_outputs_do_not_depend_on_inputs_set_after_the_step(controller):
    """What a Jacobi master sees (outputs read before the new inputs) is what a Gauss-Seidel
    master sees (outputs read after them): no output follows an input until doStep."""
    rows = inputs(50, seed=3)
    run = ControllerRun(controller)
    try:
        first = m.first_output(m.make_law(m.ControllerParameters()))
        before = run.s.getReal(run.vout)
        assert before == [first.U[0], first.U[1], first.Kp1[0], first.Kd1[0], first.Kp1[1],
                          first.Kd1[1]]
        assert before[:2] == [0.0, 0.0]
        for row in rows:
            before = run.s.getReal(run.vout)
            after = run.output(row)
            assert run.output(-2.0 * row) == after == before
            run.output(row)
            run.step()
            assert run.s.getReal(run.vout) != before
    finally:
        run.close()


def test_get_set_and_serialized_state_replay_the_same_steps(controller):
    rows = inputs(300, seed=2)
    run = ControllerRun(controller)
    try:
        run.outputs_over(rows[:150])
        state = run.s.getFMUstate()
        blob = run.s.serializeFMUstate(state)
        first = run.outputs_over(rows[150:])
        counts = run.counts()
        for restore in ("memory", "bytes"):
            if restore == "memory":
                run.s.setFMUstate(state)
            else:
                run.s.setFMUstate(run.s.deSerializeFMUstate(blob))
            run.k = 150
            again = run.outputs_over(rows[150:])
            assert again == first, restore
            assert run.counts() == counts, restore
        run.s.freeFMUstate(state)
    finally:
        run.close()


def test_reset_returns_to_the_initial_state(controller):
    rows = inputs(200, seed=4)
    run = ControllerRun(controller)
    try:
        first = run.outputs_over(rows)
        run.s.reset()
        run.init()
        assert run.counts() == [0, 0]
        again = run.outputs_over(rows)
        assert again == first
    finally:
        run.close()


def test_several_instances_in_one_process_are_independent(controller):
    rows = inputs(200, seed=5)
    runs = [ControllerRun(controller, "c1"), ControllerRun(controller, "c2", {"fuzzy": False}),
            ControllerRun(controller, "c3", {"shoulder.Kp_star": 3.0})]
    try:
        got = [[], [], []]
        for row in rows:
            for k, run in enumerate(runs):
                got[k].append(run.output(row if k != 1 else row[::-1]))
                run.step()
    finally:
        for run in runs:
            run.close()
    ref, _ = law_trajectory(m.ControllerParameters(), rows)
    np.testing.assert_array_equal(np.array(got[0]), ref)
    ref3, _ = law_trajectory(m.ControllerParameters.from_flat({"shoulder.Kp_star": 3.0}), rows)
    np.testing.assert_array_equal(np.array(got[2]), ref3)


def test_non_finite_input_fails_the_step_and_names_the_variable(controller):
    log = FmiLog()
    run = ControllerRun(controller, log=log)
    try:
        run.output((0.5, 0.1, 0.0, 0.0))
        run.step()
        held = run.s.getReal(run.vout)
        assert run.output((0.5, 0.1, math.inf, 0.0)) == held     # sampled at doStep only
        with pytest.raises(FMICallException, match=r"fmi2DoStep failed with status 3 \(error\)"):
            run.step()
        out = run.s.getReal(run.vout)
        assert out[:2] == [0.0, 0.0] and all(math.isnan(v) for v in out[2:])   # drive off
        assert "at t = 0.001 s: input shoulder.TL = inf N.m is not finite" in log.text()
        assert any(status == 3 for _, status, _ in log.messages)      # fmi2Error
        with pytest.raises(FMICallException, match="status 3"):       # the instance failed
            run.step()
        assert "fmi2DoStep: not allowed in state error" in log.messages[-1][2]
    finally:
        run.close()


def test_inadmissible_parameter_is_refused_at_initialization(controller):
    """Logged at fmi2Error when initialization ends, which returns fmi2Error (no fmi2Fatal);
    the instance is then in FMI's error state: a doStep is refused, freeing is clean."""
    log = FmiLog()
    s = controller.slave("bad", log)
    try:
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.setReal([controller.vr["U_max"]], [-1.0])
        with pytest.raises(FMICallException,
                           match=r"fmi2ExitInitializationMode failed with status 3 \(error\)"):
            s.exitInitializationMode()
        refusal = [(st, msg) for _, st, msg in log.messages if "U_max = -1.0 V" in msg]
        assert refusal and refusal[0][0] == 3, log.text()
        assert "refused when initialization ended" in refusal[0][1]
        assert "is not admissible" in refusal[0][1]
        with pytest.raises(FMICallException, match="fmi2DoStep failed with status 3"):
            s.doStep(0.0, H)
        assert "fmi2DoStep: not allowed in state error" in log.messages[-1][2]
    finally:
        s.freeInstance()


def test_the_fmu_steps_in_its_compiled_core_and_without_it_in_the_python_twin(controller):
    """The built FMU ships libfuzzypd_core.so and steps in it (no warning); the same FMU
    without the library (a platform it was not built for) logs a warning and runs the
    Python twin: the same outputs and counters to the bit, and a state saved by the one
    restores in the other."""
    import os
    rows = inputs(400, seed=8)
    bare = Fmu(controller.path)
    os.remove(os.path.join(bare.dir, "resources", "libfuzzypd_core.so"))
    logs = (FmiLog(), FmiLog())
    runs = (ControllerRun(controller, "compiled", log=logs[0]), ControllerRun(bare, "twin",
                                                                             log=logs[1]))
    try:
        got = ([], [])
        for k, row in enumerate(rows):
            for run, out in zip(runs, got):
                out.append(run.output(row) + run.counts())
                run.step()
            if k == 200:
                blob = runs[0].s.serializeFMUstate(runs[0].s.getFMUstate())
                after = [run.output(row) for run in runs]
        assert got[0] == got[1]
        assert got[0][-1][6:] != [0, 0], "the inputs must saturate the scheduler"
        warning = "compiled core not available for this platform: running the Python twin"
        assert warning not in logs[0].text()
        assert [(s, warning in msg) for _, s, msg in logs[1].messages] == [(1, True)]
        ref, _ = law_trajectory(m.ControllerParameters(), rows)
        np.testing.assert_array_equal(np.array(got[0])[:, :6], ref)
        # the compiled instance's state at k = 201, restored into the twin
        runs[1].s.setFMUstate(runs[1].s.deSerializeFMUstate(blob))
        assert runs[1].s.getReal(runs[1].vout) == after[0]
        runs[1].k = 201
        again = []
        for row in rows[201:]:
            again.append(runs[1].output(row) + runs[1].counts())
            runs[1].step()
        assert again == got[0][201:]
    finally:
        for run in runs:
            run.close()
        bare.cleanup()
