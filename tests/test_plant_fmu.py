"""Tiers 2 and 3: the ExoPlant slave in-process and the built FMU driven through FMPy."""
import json
import math
import re
import zipfile

import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

import exoplant_model as em
import plant_reference as ref
from conftest import ROOT, built_fmu, extracted_fmu
from fmi_helpers import FmiLog, Fmu, SlaveRun
from test_plant_model import load_reference

H = 1e-3
INPUTS = ("shoulder.U", "elbow.U", "shoulder.qH", "elbow.qH", "shoulder.dqH", "elbow.dqH")
OUTPUTS = ("shoulder.qM", "elbow.qM", "shoulder.dqM", "elbow.dqM", "shoulder.iA", "elbow.iA",
           "shoulder.TL", "elbow.TL", "shoulder.THM", "elbow.THM", "Fx", "Fy", "Tz")

pytestmark = pytest.mark.fmu


plant = extracted_fmu("ExoPlant")


class PlantRun(SlaveRun):
    """One ExoPlant instance driven step by step, as a master would."""

    def __init__(self, fmu, name="plant", params=None, q0=(0.0, 0.0), log=None):
        super().__init__(fmu, name, log, INPUTS, OUTPUTS)
        self.s.setupExperiment(startTime=0.0)
        self.s.enterInitializationMode()
        for name_, value in (params or {}).items():
            self.s.setReal([fmu.vr[name_]], [value])
        self.s.setReal(self.vin[2:4], list(q0))
        self.s.exitInitializationMode()

    def step(self, inputs):
        self.s.setReal(self.vin, list(inputs))
        self.s.doStep(self.k * H, H)
        self.k += 1
        return self.s.getReal(self.vout)

    def outputs(self):
        return self.s.getReal(self.vout)


# ------------------------------------------------------------------ model description
@pytest.mark.parametrize("name", ["ExoPlant", "HumanMotion"])
def test_fmpy_validate_finds_no_problem(name):
    assert validate_fmu(str(built_fmu(name))) == []


@pytest.mark.parametrize("name", ["ExoPlant", "HumanMotion"])
def test_model_description_carries_units_descriptions_starts_and_experiment(name):
    fmu = Fmu(built_fmu(name))
    try:
        md = fmu.md
        assert float(md.defaultExperiment.stepSize) == pytest.approx(1e-3)
        units = {u.name for u in md.unitDefinitions}
        assert units, "no UnitDefinitions"
        for v in md.modelVariables:
            assert v.description, f"{v.name} has no description"
            if v.type == "Real":
                assert v.unit in units, f"{v.name}: unit {v.unit!r} not defined"
            if v.causality in ("parameter", "input"):
                assert v.start is not None, f"{v.name} has no start value"
                assert v.variability in ("fixed", "tunable", "continuous", "discrete")
    finally:
        fmu.cleanup()


def test_contract_names_and_units(plant):
    """docs/MODEL.md section 4: names, causalities and units of ExoPlant."""
    want = {**{n: ("input", u) for n, u in zip(INPUTS, ("V", "V", "rad", "rad", "rad/s", "rad/s"))},
            **{n: ("output", u) for n, u in zip(OUTPUTS, ("rad", "rad", "rad/s", "rad/s", "A", "A",
                                                         "N.m", "N.m", "N.m", "N.m", "N", "N", "N.m"))}}
    for name, (causality, unit) in want.items():
        v = plant.vars[name]
        assert (v.causality, v.unit) == (causality, unit), name
    for name, info in em.PARAMETER_INFO.items():
        v = plant.vars[name]
        assert v.causality == "parameter" and v.unit == info["unit"]
        assert float(v.start) == info["default"]
    assert plant.vars["m_load"].variability == "tunable"
    assert plant.vars["m_load"].min == "0"


def test_fmpy_simulate_runs_each_fmu_standalone():
    res = simulate_fmu(str(built_fmu("ExoPlant")), stop_time=0.5, start_values={"m_load": 2.0})
    assert len(res) > 10 and np.all(np.isfinite(res["shoulder.qM"]))
    # hanging arm at rest with no voltage and the wearer at the same pose stays down
    assert np.abs(res["shoulder.qM"]).max() < 1e-12
    res = simulate_fmu(str(built_fmu("HumanMotion")), stop_time=1.0)
    assert res["shoulder.qH"][-1] == pytest.approx(math.pi / 3 * math.sin(2 * math.pi / 3), abs=1e-12)


def test_fmus_ship_uniquely_named_modules():
    """pythonfmu FMUs share one interpreter: their Python modules must not share names."""
    seen = {}
    for path in sorted((ROOT / "fmus").glob("*.fmu")):
        with zipfile.ZipFile(path) as z:
            names = {n.split("/")[1] for n in z.namelist()
                     if n.startswith("resources/") and n.count("/") >= 1
                     and not n.startswith("resources/pythonfmu/")
                     and (n.endswith(".py") or n.count("/") > 1)}
        for n in names:
            assert n not in seen, f"{n} is shipped by both {seen[n]} and {path.name}"
            seen[n] = path.name
    assert len(seen) >= 4


# ------------------------------------------------------------------ physics through FMPy
@pytest.mark.parametrize("m_load", [0.0, 5.0, 10.0])
def test_fmu_agrees_with_independent_reference(plant, m_load):
    U, q_ref = load_reference()[m_load]
    _, qH, dqH = ref.seed_motion(len(U), H)
    run = PlantRun(plant, params={"m_load": m_load}, q0=qH[0])
    try:
        q = [run.outputs()[:2]]
        for k in range(len(U)):
            q.append(run.step((U[k, 0], U[k, 1], qH[k, 0], qH[k, 1], dqH[k, 0], dqH[k, 1]))[:2])
    finally:
        run.close()
    err = np.abs(np.array(q) - q_ref).max(axis=0)
    assert err.max() <= 1e-6, f"max |q - q_ref| = {err} rad at {m_load} kg"


def test_fmu_conserves_energy_without_motors_spring_and_friction(plant):
    # the free arm swings through every pose: no stops either (K_stop = D_stop = 0)
    off = dict(Kt=0.0, Ke=0.0, Kf_x=0.0, Kf_y=0.0, Kf_z=0.0, b=0.0, m_load=3.0, K_stop=0.0,
               D_stop=0.0)
    run = PlantRun(plant, params=off, q0=(1.3, 0.4))
    p = em.PlantParameters(**off)
    try:
        e0 = ref.potential(dict(ref.DEFAULTS, **off), np.array([1.3, 0.4]))
        drift = 0.0
        for _ in range(10000):
            y = run.step((0, 0, 1.3, 0.4, 0, 0))
            q, dq = np.array(y[:2]), np.array(y[2:4])
            M = ref.mass_matrix(dict(ref.DEFAULTS, **off), q)
            e = 0.5 * dq @ M @ dq + ref.potential(dict(ref.DEFAULTS, **off), q)
            drift = max(drift, abs(e - e0))
    finally:
        run.close()
    scale = abs(e0) + abs(em.gravity(p, math.pi / 2, 0.0)[0])
    assert drift / scale <= 1e-6, f"relative energy drift {drift / scale:.3g} over 10 s"


def test_fmu_free_speed_and_outputs_are_consistent(plant):
    params = dict(g=0.0, Kf_x=0.0, Kf_y=0.0, Kf_z=0.0, Ke=4.0, Kt=5.0, m2=0.0,  # constant M
                  K_stop=0.0, D_stop=0.0)      # a free rotor: it turns through 6 rad, no stops
    run = PlantRun(plant, params=params)
    try:
        for _ in range(3000):
            y = dict(zip(OUTPUTS, run.step((8.0, 2.0, 0, 0, 0, 0))))
    finally:
        run.close()
    assert y["shoulder.dqM"] == pytest.approx(2.0, rel=1e-9)
    assert y["elbow.dqM"] == pytest.approx(0.5, rel=1e-9)
    assert y["shoulder.TL"] == pytest.approx(5.0 * y["shoulder.iA"], rel=1e-15)


def test_interaction_outputs_follow_the_wearer_inputs_directly(plant):
    """T_HM, F_HM have direct feedthrough from q_H: set inputs, read outputs, no step."""
    run = PlantRun(plant, q0=(0.2, 0.3))
    try:
        assert run.outputs()[8:] == [0.0] * 5
        run.s.setReal(run.vin[2:4], [0.25, 0.3])
        y = run.outputs()
        F, T = em.interaction(em.PlantParameters(), (0.2, 0.3), (0.25, 0.3))
        assert y[8:10] == list(T) and y[10:] == list(F)
        assert y[8] > 0, "the wearer ahead of the arm must pull it forward"
    finally:
        run.close()


def test_load_can_change_between_and_during_runs_without_rebuilding(plant):
    finals = []
    for m_load in (0.0, 10.0):
        run = PlantRun(plant, params={"m_load": m_load}, q0=(1.0, 0.0))
        try:
            for _ in range(200):
                y = run.step((0, 0, 1.0, 0.0, 0, 0))
            finals.append(y[0])
        finally:
            run.close()
    assert finals[1] < finals[0] - 1e-3, "a heavier load must sag the shoulder further"
    run = PlantRun(plant, q0=(1.0, 0.0))                # picking the load up mid-run
    try:
        for _ in range(100):
            run.step((0, 0, 1.0, 0.0, 0, 0))
        run.s.setReal([plant.vr["m_load"]], [10.0])
        for _ in range(100):
            y2 = run.step((0, 0, 1.0, 0.0, 0, 0))
    finally:
        run.close()
    assert y2[0] < finals[0] - 1e-4


# ------------------------------------------------------------------ FMU state, reset, instances
def drive(run, n, k0=0):
    rng = np.random.default_rng(k0)
    rows = []
    for _ in range(n):
        rows.append(run.step((*rng.uniform(-10, 10, 2), 0.3, 0.5, 0.1, -0.1)))
    return rows


def test_fmu_state_captures_the_whole_state(plant):
    run = PlantRun(plant, params={"m_load": 4.0}, q0=(0.3, 0.5))
    try:
        drive(run, 300, k0=1)
        state = run.s.getFMUState()
        k = run.k
        first = drive(run, 300, k0=2)
        run.s.setFMUState(state)
        run.k = k
        again = drive(run, 300, k0=2)
        assert again == first, "restored run is not bit-identical"
        blob = run.s.serializeFMUState(state)
        run.s.freeFMUState(state)
        json.loads(bytes(blob).decode())                    # a documented, portable format
        restored = run.s.deSerializeFMUstate(blob)
        run.s.setFMUState(restored)
        run.k = k
        assert drive(run, 300, k0=2) == first, "deserialized state is not bit-identical"
        run.s.freeFMUState(restored)
    finally:
        run.close()


def test_reset_returns_to_the_initial_state(plant):
    fresh = PlantRun(plant, q0=(0.3, 0.5))
    try:
        ref_rows = drive(fresh, 200, k0=3)
    finally:
        fresh.close()
    run = PlantRun(plant, params={"m_load": 8.0}, q0=(0.9, 0.1))
    try:
        drive(run, 100, k0=4)
        run.s.reset()
        run.k = 0
        run.s.setupExperiment(startTime=0.0)
        run.s.enterInitializationMode()
        run.s.setReal(run.vin[2:4], [0.3, 0.5])
        run.s.exitInitializationMode()
        assert drive(run, 200, k0=3) == ref_rows
    finally:
        run.close()


def test_two_instances_in_one_process_stay_independent(plant):
    alone = []
    for m_load in (0.0, 9.0):
        run = PlantRun(plant, name=f"alone{m_load}", params={"m_load": m_load}, q0=(0.3, 0.5))
        try:
            alone.append(drive(run, 200, k0=5))
        finally:
            run.close()
    a = PlantRun(plant, name="a", params={"m_load": 0.0}, q0=(0.3, 0.5))
    b = PlantRun(plant, name="b", params={"m_load": 9.0}, q0=(0.3, 0.5))
    try:
        rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
        ra, rb = [], []
        for _ in range(200):
            ra.append(a.step((*rng_a.uniform(-10, 10, 2), 0.3, 0.5, 0.1, -0.1)))
            rb.append(b.step((*rng_b.uniform(-10, 10, 2), 0.3, 0.5, 0.1, -0.1)))
    finally:
        a.close()
        b.close()
    assert ra == alone[0] and rb == alone[1]


# ------------------------------------------------------------------ bad input
@pytest.mark.parametrize("index, value", [(0, math.nan), (3, math.inf), (5, -math.inf)])
def test_non_finite_input_fails_the_step_naming_the_variable(plant, index, value):
    log = FmiLog()
    run = PlantRun(plant, log=log)
    try:
        run.step((1, 1, 0, 0, 0, 0))
        before = run.outputs()
        inputs = [1.0, 1.0, 0.0, 0.0, 0.0, 0.0]
        inputs[index] = value
        with pytest.raises(FMICallException, match=r"fmi2DoStep failed with status 3 \(error\)"):
            run.step(inputs)
        assert f"input {INPUTS[index]} = {value!r}" in log.text()
        assert any(status == 3 for _, status, _ in log.messages), "not logged as fmi2Error"
        assert run.outputs()[:8] == before[:8], "a rejected step must not change the state"
        with pytest.raises(FMICallException, match="status 3"):
            run.step((1, 1, 0, 0, 0, 0))                  # the instance failed
        assert "not allowed in state error" in log.messages[-1][2]
    finally:
        run.close()


@pytest.mark.parametrize("name, value, match", [
    ("m2", -1.5, r"m2 = -1.5 kg is not physical: it must be >= 0"),
    ("LA", 0.0, r"LA = 0.0 H is not physical: it must be > 0"),
    ("l1", -0.3, r"l1 = -0.3 m is not physical: it must be > 0"),
])
def test_non_physical_parameter_is_refused_when_initialization_ends(plant, name, value, match):
    log = FmiLog()
    s = plant.slave("plant", log)
    try:
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.setReal([plant.vr[name]], [value])
        with pytest.raises(FMICallException,
                           match=r"fmi2ExitInitializationMode failed with status 3 \(error\)"):
            s.exitInitializationMode()      # refused: logged at fmi2Error, returns fmi2Error
        assert [(st, m) for _, st, m in log.messages if re.search(match, m)][0][0] == 3
        assert "refused when initialization ended" in log.text()
        with pytest.raises(FMICallException, match="fmi2DoStep failed with status 3"):
            s.doStep(0.0, H)
        assert "fmi2DoStep: not allowed in state error" in log.messages[-1][2]
    finally:
        s.freeInstance()


def test_a_diverging_state_fails_the_step(plant):
    log = FmiLog()
    run = PlantRun(plant, params={"LA": 1e-9, "R_brake": 0.0}, log=log)
    try:
        with pytest.raises(FMICallException):
            for _ in range(100):
                run.step((10, 10, 0, 0, 0, 0))
        assert "the plant state diverged" in log.text()
        assert run.k < 100
    finally:
        run.close()


def test_setting_a_fixed_parameter_after_initialization_is_refused(plant):
    """The front-end refuses the set (FMI 2.0: after initialization only inputs and tunable
    parameters); nothing is applied and the instance runs on."""
    log = FmiLog()
    run = PlantRun(plant, log=log)
    try:
        with pytest.raises(FMICallException, match="fmi2SetReal failed with status 3"):
            run.s.setReal([plant.vr["l1"]], [0.5])
        assert re.search(r"fmi2SetReal: variable 'l1' \(value reference \d+, causality "
                         r"parameter, variability fixed\) is a fixed parameter: it can only be "
                         r"set before fmi2ExitInitializationMode", log.text()), log.text()
        assert run.s.getReal([plant.vr["l1"]]) == [0.3]
        run.step((0, 0, 0, 0, 0, 0))
    finally:
        run.close()


def test_tunable_load_refused_mid_run_when_negative(plant):
    log = FmiLog()
    run = PlantRun(plant, log=log)
    try:
        run.step((0, 0, 0, 0, 0, 0))
        run.s.setReal([plant.vr["m_load"]], [-2.0])
        with pytest.raises(FMICallException):
            run.step((0, 0, 0, 0, 0, 0))
        assert "m_load = -2.0 kg is not physical" in log.text()
    finally:
        run.close()
