"""Tiers 3: the built SafetySupervisor FMU through FMPy, and the default system with it: no
direct feedthrough, the digital timing, trip/latch/reset by parameter, a trip's reaction in the
closed loop, nominal runs bit-identical with and without the supervisor, no trip in them."""
import math
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest
from fmpy.validation import validate_fmu

from conftest import built_fmu, extracted_fmu
from fmi_helpers import FmiLog

from supervisor_fmu import safetysupervisor_model as sm

pytestmark = pytest.mark.fmu
H = 1e-3
INPUTS = [n for n, *_ in sm.INPUTS]
REALS = ["shoulder.STO", "elbow.STO", "tripped", "trip_time"]


fmu = extracted_fmu("SafetySupervisor")


#: the tests' inputs are constant: no frozen-signal or output-age checks for them; the
#: reaction safe torque off (safe_state = 0), whose outputs these tests read
STILL = dict(params={"age_max": 1e3}, ints={"frozen_samples": 0, "safe_state": 0})


class Run:
    """One supervisor instance, its parameters set in initialization (which ``exit`` ends)."""

    def __init__(self, fmu, params=None, ints=None, bools=None, log=None, exit=True):
        self.fmu, self.log = fmu, log or FmiLog()
        self.s = fmu.slave("supervisor", self.log)
        self.vin = [fmu.vr[n] for n in INPUTS]
        self.vout = [fmu.vr[n] for n in REALS]
        self.vint = [fmu.vr["reason"], fmu.vr["reason_joint"]]
        self.s.setupExperiment(startTime=0.0)
        self.s.enterInitializationMode()
        for setter, values in ((self.s.setReal, params), (self.s.setInteger, ints),
                               (self.s.setBoolean, bools)):
            for name, value in (values or {}).items():
                setter([fmu.vr[name]], [value])
        if exit:
            self.s.exitInitializationMode()
        self.k = 0

    def outputs(self):
        return self.s.getReal(self.vout) + self.s.getInteger(self.vint)

    def step(self, x):
        self.s.setReal(self.vin, list(x))
        self.s.doStep(self.k * H, H)
        self.k += 1

    def close(self):
        self.s.terminate()
        self.s.freeInstance()


def test_fmpy_validate_finds_no_problem():
    assert validate_fmu(str(built_fmu("SafetySupervisor"))) == []


def test_no_output_depends_directly_on_an_input(fmu):
    with zipfile.ZipFile(fmu.path) as zf:
        root = ET.fromstring(zf.read("modelDescription.xml"))
    unknowns = root.find("ModelStructure").find("Outputs").findall("Unknown")
    names = [sv.get("name") for sv in root.find("ModelVariables")]
    assert sorted(names[int(u.get("index")) - 1] for u in unknowns) == sorted(
        [n for n, *_ in sm.OUTPUTS] + ["reason", "reason_joint", "mode"])
    assert all(u.get("dependencies") == "" for u in unknowns)
    v = fmu.vars
    assert all(v[n].causality == "input" and v[n].type == "Real" for n in INPUTS)
    assert v["reason"].type == "Integer" and v["reset"].type == "Integer"
    assert v["reset"].variability == "tunable" and v["F_max"].variability == "tunable"
    assert v["enforce"].type == "Boolean" and v["enforce"].variability == "fixed"
    assert v["Fx"].unit == "N" and v["shoulder.U"].unit == "V" and v["trip_time"].unit == "s"


def nominal():
    """A healthy, consistent sample (the arm at rest at the wearer's pose, no load)."""
    x = [0.0] * len(INPUTS)
    x[sm.Q1], x[sm.Q2] = 0.3, 0.8
    return x


def test_a_violation_shows_from_the_next_communication_point_and_latches(fmu):
    run = Run(fmu, **STILL)
    try:
        assert run.outputs() == [0.0, 0.0, 0.0, -1.0, 0, 0]
        for _ in range(3):
            run.step(nominal())
        bad = nominal()
        bad[sm.FX] = 1e3
        run.s.setReal(run.vin, bad)                  # set at t_3: nothing changes before doStep
        assert run.outputs() == [0.0, 0.0, 0.0, -1.0, 0, 0]
        run.s.doStep(3 * H, H)
        run.k += 1
        assert run.outputs() == [1.0, 1.0, 1.0, 3 * H, sm.FORCE, 0]    # from t_4 on
        for _ in range(5):
            run.step(nominal())
        assert run.outputs() == [1.0, 1.0, 1.0, 3 * H, sm.FORCE, 0]    # latched
        run.s.setInteger([fmu.vr["reset"]], [1])                          # reset, healthy
        run.step(nominal())
        assert run.outputs() == [0.0, 0.0, 0.0, -1.0, 0, 0]
    finally:
        run.close()


def test_a_non_finite_input_trips_and_never_fails_the_step(fmu):
    log = FmiLog()
    run = Run(fmu, log=log, **STILL)
    try:
        run.step(nominal())
        bad = nominal()
        bad[sm.THM2] = math.nan
        run.step(bad)                      # FMPy raises on any status above fmi2Warning
        assert run.outputs() == [1.0, 1.0, 1.0, H, sm.NON_FINITE, 2]
        run.step([math.inf] * len(INPUTS))
        assert run.outputs()[4] == sm.NON_FINITE
    finally:
        run.close()
    assert not [m for m in log.messages if m[1] >= 3]


def test_monitor_only_and_a_fixed_enforce(fmu):
    run = Run(fmu, bools={"enforce": False})
    try:
        bad = nominal()
        bad[sm.Q2] = 5.0
        run.step(bad)
        assert run.outputs() == [0.0, 0.0, 1.0, 0.0, sm.RANGE, 2]     # reported, no STO
        with pytest.raises(Exception):
            run.s.setBoolean([fmu.vr["enforce"]], [True])   # fixed: refused after initialization
    finally:
        run.s.freeInstance()


def test_an_inadmissible_parameter_is_refused_when_initialization_ends(fmu):
    run = Run(fmu, params={"elbow.q_min": 3.0}, exit=False)
    try:
        with pytest.raises(Exception):
            run.s.exitInitializationMode()
    finally:
        run.s.freeInstance()
    assert "elbow.q_min = 3.0 rad and elbow.q_max" in run.log.text()


def test_the_fmu_state_round_trips(fmu):
    run = Run(fmu, **STILL)
    try:
        for _ in range(3):
            run.step(nominal())
        state = run.s.serializeFMUstate(run.s.getFMUstate())
        bad = nominal()
        bad[sm.DQ1] = 50.0
        run.step(bad)
        tripped = run.outputs()
        run.s.setFMUstate(run.s.deSerializeFMUstate(state))
        assert run.outputs() == [0.0, 0.0, 0.0, -1.0, 0, 0]
        run.k = 3
        run.step(bad)
        assert run.outputs() == tripped == [1.0, 1.0, 1.0, 3 * H, sm.SPEED, 1]
    finally:
        run.close()


def test_the_fmu_state_round_trips_while_the_fallback_law_drives(fmu):
    """The reaction's state (the law's integrators, the previous sample) is part of the FMU
    state: restored mid-fallback, the same inputs give the same fallback voltages to the bit."""
    params = dict(STILL["params"])
    run = Run(fmu, params=params, ints={"frozen_samples": 0})
    names = ["shoulder.fallback", "elbow.fallback", "shoulder.U_fallback", "elbow.U_fallback"]
    vrs = [fmu.vr[n] for n in names] + [fmu.vr["shoulder.STO"]]

    def sample(k):
        x = nominal()
        x[sm.FX], x[sm.FY] = 30.0 + k, -10.0 + 0.5 * k     # a load cell that moves
        x[sm.THM1], x[sm.THM2] = 0.1 * k, -0.05 * k
        x[sm.I1], x[sm.I2] = 0.2 * k, -0.1 * k
        return x
    try:
        for k in range(3):
            run.step(sample(k))
        bad = sample(3)
        bad[sm.DQ1] = 50.0                                  # S5: the reaction is the law
        run.step(bad)
        for k in range(4, 7):
            run.step(sample(k))
        assert run.s.getInteger([fmu.vr["mode"]]) == [sm.MODE_FALLBACK]
        state = run.s.serializeFMUstate(run.s.getFMUstate())
        after = []
        for k in range(7, 12):
            run.step(sample(k))
            after.append(run.s.getReal(vrs))
        run.s.setFMUstate(run.s.deSerializeFMUstate(state))
        run.k = 7
        again = []
        for k in range(7, 12):
            run.step(sample(k))
            again.append(run.s.getReal(vrs))
        assert again == after
        assert all(v[0] == v[1] == 1.0 and v[4] == 0.0 for v in after)
        assert len({v[2] for v in after}) > 1                # the law's voltage moves
    finally:
        run.close()


# ------------------------------------------------------------------------------ the system
@pytest.fixture(scope="module")
def systems(tmp_path_factory):
    from cosim.core import ssp
    from cosim.exo import system as exo
    for name in ("HumanMotion", "ExoPlant", "FuzzyPDController", "SafetySupervisor"):
        built_fmu(name)
    folder = tmp_path_factory.mktemp("systems")
    return (ssp.read(exo.build(folder / "with.ssp")),
            ssp.read(exo.build(folder / "without.ssp", supervisor=False)))


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("m_load", [0.0, 10.0])
def test_nominal_runs_are_bit_identical_with_and_without_the_supervisor(systems, algorithm,
                                                                        m_load):
    from cosim.core.master import Experiment, Master
    with_, without = systems
    settings = {"human.amplitude": "pi/3", "human.frequency": "1/3", "plant.m_load": m_load}
    a = Master(with_, settings, Experiment(algorithm=algorithm)).run()
    b = Master(without, settings, Experiment(algorithm=algorithm)).run()
    assert a.failure is None and b.failure is None
    assert set(b.columns) < set(a.columns)
    for c in b.columns:
        assert np.array_equal(a[c], b[c]), c
    assert not a["supervisor.tripped"].any() and (a["supervisor.trip_time"] == -1.0).all()


@pytest.mark.parametrize("safe_state, mode", [(1, sm.MODE_FALLBACK), (0, sm.MODE_TORQUE_OFF)])
def test_the_monolithic_loop_runs_the_supervisor_as_the_cosimulation_does(systems, safe_state,
                                                                         mode):
    """A trip during the onset (the force limit at 10 N, below the 17 N the first 0.5 s reach at
    5 kg), both reactions: the fallback law's voltages through the plant's selectors, or torque
    off, bit-identical in the two loops."""
    from cosim.exo import monolithic
    from cosim.core.master import Experiment, Master
    system = systems[0]
    settings = {"plant.m_load": 5.0, "supervisor.F_max": 10.0,
                "supervisor.safe_state": safe_state}
    gs = Master(system, settings, Experiment(stop_time=0.5)).run()
    mono = monolithic.simulate(system, settings, Experiment(stop_time=0.5))
    assert gs.columns == mono.columns
    assert gs["supervisor.tripped"].any() and gs["supervisor.mode"][-1] == mode
    np.testing.assert_array_equal(gs.data, mono.data)


@pytest.mark.parametrize("m_load", [0.0, 10.0])
def test_a_trip_in_the_loop_reaches_the_safe_state_within_5_ms_of_detection(systems, m_load):
    """The force limit set to half the run's peak, the reaction safe torque off: detected at
    the first sample above it (the arm and the wearer moving), STO at the plant from the next
    point, the currents decayed (or braking) within a step after that through the default 20
    Ohm (3 ms shorted): safe within 5 ms of detection (supervisor_fmu/README.md section 4)."""
    from cosim.core.master import Experiment, Master
    system = systems[0]
    base = Master(system, {"plant.m_load": m_load}, Experiment(stop_time=1.0)).run()
    F = np.hypot(base["plant.Fx"], base["plant.Fy"])
    t = base.time
    limit = 0.5 * F.max()
    k = int(np.flatnonzero(F > limit)[0])
    r = Master(system, {"plant.m_load": m_load, "supervisor.F_max": limit,
                        "supervisor.safe_state": 0}, Experiment(stop_time=1.0)).run()
    np.testing.assert_array_equal(r.data[:k + 1], base.data[:k + 1])
    assert r["supervisor.trip_time"][k + 1] == t[k] and r["supervisor.reason"][k + 1] == sm.FORCE
    assert r["supervisor.shoulder.STO"][k] == 0.0 and r["supervisor.shoulder.STO"][k + 1] == 1.0
    ts = sm.safe_state_time(r.time, (r["supervisor.shoulder.STO"], r["supervisor.elbow.STO"]),
                            (r["plant.shoulder.iA"], r["plant.elbow.iA"]),
                            (r["plant.shoulder.dqM"], r["plant.elbow.dqM"]))
    assert ts is not None and ts - t[k] <= 5e-3 + 1e-12
    assert r["supervisor.tripped"][k + 1:].all(), "latched to the end"
    assert (r["supervisor.mode"][k + 1:] == sm.MODE_TORQUE_OFF).all()
    assert not r["supervisor.shoulder.fallback"].any()


@pytest.mark.parametrize("m_load", [0.0, 10.0])
def test_the_fallback_law_takes_both_drives_one_step_after_the_trip(systems, m_load):
    """The default reaction (safe_state = 1) to the same trip: from the next point the plant's
    drives follow the supervisor's fallback law (both selectors set, U_fallback within
    +-U_max), the safe state reached right then, latched to the end; the wearer's force after
    the trip stays below what the torque-off reaction to the same trip gives."""
    from cosim.core.master import Experiment, Master
    system = systems[0]
    base = Master(system, {"plant.m_load": m_load}, Experiment(stop_time=1.0)).run()
    F = np.hypot(base["plant.Fx"], base["plant.Fy"])
    t = base.time
    k = int(np.flatnonzero(F > 0.5 * F.max())[0])
    r = Master(system, {"plant.m_load": m_load, "supervisor.F_max": 0.5 * F.max()},
               Experiment(stop_time=1.0)).run()
    assert r.failure is None
    np.testing.assert_array_equal(r.data[:k + 1], base.data[:k + 1])
    assert r["supervisor.trip_time"][k + 1] == t[k] and r["supervisor.reason"][k + 1] == sm.FORCE
    for j in ("shoulder", "elbow"):
        fb = r[f"supervisor.{j}.fallback"]
        assert fb[k] == 0.0 and (fb[k + 1:] == 1.0).all()
        assert (r[f"supervisor.{j}.STO"] == 0.0).all()
        U = r[f"supervisor.{j}.U_fallback"]
        assert (U[:k + 1] == 0.0).all() and np.abs(U).max() <= 48.0
        assert np.abs(U[k + 1:]).max() > 0.0
    assert (r["supervisor.mode"][k + 1:] == sm.MODE_FALLBACK).all()
    ts = sm.safe_state_time(r.time, (r["supervisor.shoulder.STO"], r["supervisor.elbow.STO"]),
                            (r["plant.shoulder.iA"], r["plant.elbow.iA"]),
                            (r["plant.shoulder.dqM"], r["plant.elbow.dqM"]),
                            fallback=(r["supervisor.shoulder.fallback"],
                                      r["supervisor.elbow.fallback"]))
    assert ts == t[k + 1]
    off = Master(system, {"plant.m_load": m_load, "supervisor.F_max": 0.5 * F.max(),
                          "supervisor.safe_state": 0}, Experiment(stop_time=1.0)).run()
    after = np.hypot(r["plant.Fx"], r["plant.Fy"])[k + 1:]
    after_off = np.hypot(off["plant.Fx"], off["plant.Fy"])[k + 1:]
    assert after.max() < after_off.max()


@pytest.mark.slow
def test_the_paper_runs_and_the_robustness_map_trip_the_supervisor_only_beyond_iso():
    """Every co-simulation run of the paper's protocol planned before its runs (60: the
    frozen-at-mean runs are planned from those) and of the robustness map (60), with the
    supervisor's defaults (enforce = true, F_max the ISO/TS 15066 limit): the shipped
    controller's runs of the paper's protocol never trip; a trip anywhere is the force limit
    (S2), a controller pressing more than 150 N into the wearer (the Ziegler-Nichols PD at 5
    and 10 kg; the corner of the map beyond the paper's cases), never another check."""
    from cosim.core.master import Master
    from cosim.exo.system import DEFAULT_SSP, read
    from cosim.studies import paper, sweep
    system = read(DEFAULT_SSP)
    spec = sweep.load_spec("robustness")
    runs = [("paper", r) for r in paper.plan(DEFAULT_SSP)[0] if r.kind == "cosim"]
    runs += [("map", r) for r in sweep.plan(spec, system, sweep.load_gains(spec.gains))]
    assert len(runs) == 120
    tripped = []
    for group, run in runs:
        r = Master(system, run.settings, run.experiment).run()
        assert r.failure is None, run.label or run.params
        if r["supervisor.tripped"].any():
            tripped.append((group, run.label or run.params, int(r["supervisor.reason"][-1]),
                            run.controller))
    assert all(reason == sm.FORCE for _, _, reason, _ in tripped), tripped
    # the shipped controller is "fuzzy" (fuzzy_zn, on the Ziegler-Nichols gains, is a baseline)
    assert not [t for t in tripped if t[0] == "paper" and t[3] == "fuzzy"], tripped


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["fuzzy", "pd", "pd_zn"])
def test_a_load_picked_up_mid_run_does_not_trip_the_supervisor(controller):
    """m_load 0 -> 5 kg at 1.5 s, the master's timed event on a tunable parameter: the plant
    follows it (the run differs from the unloaded one from then on), the supervisor does not
    trip. The PD baselines keep their gains of 0 kg."""
    from cosim.core.manipulators import Event
    from cosim.core.master import Experiment, Master
    from cosim.exo.system import DEFAULT_SSP, read
    from cosim.studies import paper
    system = read(DEFAULT_SSP)
    settings = {"human.amplitude": "pi/3", "human.frequency": "1/3", "plant.m_load": 0.0,
                "controller.fuzzy": True}
    if controller != "fuzzy":
        gains, _ = paper.tuned_pd(paper.CASES[0], "zn" if controller == "pd_zn" else "optimised")
        settings.update(gains)
    r = Master(system, settings, Experiment(), events=[Event.set(1.5, "plant.m_load", 5.0)]).run()
    assert r.failure is None
    plain = Master(system, settings, Experiment()).run()
    extra = "plant.m_load"                  # the value in force, a column after the outputs
    assert r.columns == plain.columns + [extra]
    columns, data = plain.columns, r.data[:, :len(plain.columns)]
    assert (r[extra][:1500] == 0.0).all() and (r[extra][1501:] == 5.0).all()
    k = 1500
    np.testing.assert_array_equal(data[:k + 1], plain.data[:k + 1])
    q = columns.index("plant.shoulder.qM")
    assert not np.array_equal(data[k + 2:, q], plain.data[k + 2:, q])
    assert not data[:, columns.index("supervisor.tripped")].any()
