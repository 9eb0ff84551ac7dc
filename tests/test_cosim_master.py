"""The master driving built FMUs (tier 3), with the controller stand-in of ``cosim/standin``.

Timing semantics (Gauss-Seidel against Jacobi, read off the recorded rows), equality with the
monolithic loop, communication points, recording, failures mid-run and at initialization,
settings checks, reproducibility.
"""
import math

import numpy as np
import pytest

from cosim.core import fmu, ssp
from cosim.exo import monolithic
from cosim import testing
from cosim.core.errors import ConfigurationError, FMUCallError, FMUFailure
from cosim.core.master import Experiment, Master
from cosim.core.result import output_columns

pytestmark = pytest.mark.fmu

SETTINGS = {"human.amplitude": "pi/3", "human.frequency": "1/3", "plant.m_load": 5.0}


@pytest.fixture(scope="module")
def system():
    path = testing.standin_ssp()
    if path is None:
        pytest.skip("fmus/HumanMotion.fmu and fmus/ExoPlant.fmu are not built: run 'make fmus'")
    return ssp.read(path)


@pytest.fixture(scope="module")
def gs(system):
    return Master(system, SETTINGS, Experiment()).run()


@pytest.fixture(scope="module")
def jacobi(system):
    return Master(system, SETTINGS, Experiment(algorithm="jacobi")).run()


@pytest.fixture(scope="module")
def plant_model():
    from plant_fmu import exoplant_model
    return exoplant_model


def test_one_row_per_communication_point_both_ends_included(gs):
    assert gs.failure is None
    assert gs.data.shape[0] == 3001 and gs.steps == 3000
    t = gs.time
    assert t[0] == 0.0 and t[-1] == 3.0
    np.testing.assert_array_equal(t, 0.0 + np.arange(3001) * 1e-3,
                                  err_msg="communication points must be t0 + k*h exactly")


def test_every_output_of_every_instance_is_recorded(system, gs):
    want = ["time"] + [f"{i}.{v.name}" for i, a in system.components.items() for v in a.outputs]
    assert sorted(gs.columns) == sorted(want)
    assert gs.columns[:5] == ["time", "human.shoulder.qH", "human.elbow.qH",
                              "human.shoulder.dqH", "human.elbow.dqH"]
    # the stand-in's Integer output (committed steps) is recorded too: k at row k
    np.testing.assert_array_equal(gs["controller.steps"], np.arange(3001))
    assert not np.isnan(gs.data).any()


def test_gauss_seidel_order_follows_the_model_structure(system):
    m = Master(system, {}, Experiment())
    assert m.describe_order() == (
        "get human -> get supervisor -> set plant <- human -> get plant -> set plant <- "
        "supervisor -> set controller <- plant -> get controller -> set plant <- controller -> "
        "set supervisor <- plant -> set supervisor <- controller -> doStep human, plant, "
        "controller, supervisor")
    plant = system.components["plant"]
    assert plant.feedthrough["shoulder.THM"] == ["shoulder.qH", "elbow.qH"]
    assert plant.feedthrough["shoulder.qM"] == []


def test_gauss_seidel_values_are_consistent_at_each_point(gs, plant_model):
    """T_HM at t_k is computed from q_M(t_k) and q_H(t_k): no delay."""
    p = plant_model.PlantParameters(m_load=5.0)
    for k in (0, 1, 500, 1777, 3000):
        _, T = plant_model.interaction(p, (gs["plant.shoulder.qM"][k], gs["plant.elbow.qM"][k]),
                                       (gs["human.shoulder.qH"][k], gs["human.elbow.qH"][k]))
        np.testing.assert_allclose(T, (gs["plant.shoulder.THM"][k], gs["plant.elbow.THM"][k]),
                                   rtol=0, atol=1e-12, err_msg=f"T_HM at row {k}")


def test_jacobi_delays_each_feedthrough_edge_by_one_step(jacobi, plant_model):
    """Jacobi reads the plant's T_HM at t_k before q_H(t_k) is set: it uses q_H(t_k-1)."""
    p = plant_model.PlantParameters(m_load=5.0)
    for k in (1, 2, 500, 1777, 3000):
        _, T = plant_model.interaction(
            p, (jacobi["plant.shoulder.qM"][k], jacobi["plant.elbow.qM"][k]),
            (jacobi["human.shoulder.qH"][k - 1], jacobi["human.elbow.qH"][k - 1]))
        np.testing.assert_allclose(T, (jacobi["plant.shoulder.THM"][k],
                                       jacobi["plant.elbow.THM"][k]),
                                   rtol=0, atol=1e-12, err_msg=f"Jacobi T_HM at row {k}")


def test_jacobi_and_gauss_seidel_agree_at_the_start_then_differ(gs, jacobi):
    np.testing.assert_array_equal(jacobi.data[0], gs.data[0],
                                  err_msg="initialization settles the inputs the same way")
    assert np.abs(jacobi["plant.shoulder.qM"] - gs["plant.shoulder.qM"]).max() > 1e-6


def test_gauss_seidel_equals_the_monolithic_loop(system, gs):
    mono = monolithic.simulate(system, SETTINGS, Experiment())
    assert mono.columns == gs.columns
    for col in ("plant.shoulder.qM", "plant.elbow.qM"):
        np.testing.assert_allclose(gs[col], mono[col], rtol=0, atol=1e-9, err_msg=col)
    for col in ("plant.shoulder.THM", "plant.elbow.THM"):
        np.testing.assert_allclose(gs[col], mono[col], rtol=0, atol=1e-6, err_msg=col)
    for col in ("controller.shoulder.U", "controller.elbow.U"):
        np.testing.assert_allclose(gs[col], mono[col], rtol=0, atol=1e-6, err_msg=col)


def test_runs_are_bit_identical(system, gs):
    again = Master(system, SETTINGS, Experiment()).run()
    assert again.columns == gs.columns
    assert np.array_equal(again.data, gs.data), "two runs of the same scenario differ"


def test_a_step_refused_mid_run_keeps_the_rows_and_names_who_when_why(system):
    r = Master(system, {**SETTINGS, "controller.nan_after": 1.5}, Experiment()).run()
    assert isinstance(r.failure, FMUFailure)
    assert (r.failure.instance, r.failure.function, r.failure.status) == ("plant", "fmi2DoStep", 3)
    assert r.failure.time == pytest.approx(1.5, abs=1e-12)
    assert str(r.failure).startswith("instance 'plant' failed at t = 1.5 s (doStep from 1.5 s "
                                     "to 1.501 s): fmi2DoStep returned fmi2Error: ")
    assert "input shoulder.U = nan V is not finite" in str(r.failure)
    assert len(r.data) == 1501 and r.steps == 1500
    others = [k for k, c in enumerate(r.columns) if not c.startswith("controller.")]
    assert r.data[-1, 0] == 1.5 and not np.isnan(r.data[:, others]).any()
    assert any("shoulder.U = nan" in text for _, _, text in r.messages["plant"])
    assert not any("nan" in text for _, _, text in r.messages["human"])
    assert not fmu._REGISTRY, "every instance must be freed after a failure"


def test_a_parameter_refused_at_exit_initialization_is_reported(system):
    """The plant refuses without an exception: fmi2Error logged and returned (front-end)."""
    with pytest.raises(FMUCallError, match=r"instance 'plant' failed at t = 0 s during "
                                           r"initialization: fmi2ExitInitializationMode returned "
                                           r"fmi2Error: plant: refused when initialization "
                                           r"ended: parameter lc1 = 0.5 m is not physical"):
        Master(system, {"plant.lc1": 0.5}, Experiment()).run()
    assert not fmu._REGISTRY, "every instance must be freed after a refused initialization"


def test_an_exception_in_an_fmu_is_an_error_and_does_not_corrupt_the_process(system):
    """The stand-in raises in exit_initialization_mode: pythonfmu returns fmi2Fatal after
    releasing the slave's objects; the front-end returns fmi2Error with the exception and frees
    the instance without handing it back to pythonfmu (which would release them again)."""
    with pytest.raises(FMUCallError, match=r"instance 'controller' failed at t = 0 s during "
                                           r"initialization: fmi2ExitInitializationMode returned "
                                           r"fmi2Error: fmi2ExitInitializationMode: the slave "
                                           r"raised ValueError\('parameter U_max = -1.0 V must "
                                           r"be > 0'\); the instance cannot continue"):
        Master(system, {**SETTINGS, "controller.U_max": -1.0}, Experiment()).run()
    import gc
    for _ in range(3):       # a double release would crash a full collection
        gc.collect()
        r = Master(system, SETTINGS, Experiment(stop_time=0.1)).run()
        assert r.failure is None and len(r.data) == 101


@pytest.mark.parametrize("settings, match", [
    ({"plant.m_lod": 1}, r"unknown variable 'plant.m_lod': plant \(ExoPlant.fmu\) has no "
                         r"variable 'm_lod'; did you mean plant.m_load\?"),
    ({"plnt.m_load": 1}, r"unknown variable 'plnt.m_load': names are INSTANCE.VARIABLE with "
                         r"INSTANCE one of human, plant, controller, supervisor; did you mean "
                         r"plant.m_load"),
    ({"plant.m_load": -1}, r"plant.m_load = -1 kg is out of range: the model description "
                           r"allows \[0.0, inf\] kg"),
    ({"plant.m_load": "heavy"}, r"plant.m_load is Real \[kg\]; 'heavy' is not a number"),
    ({"plant.LA": "nan"}, r"plant.LA = nan is not finite"),
    ({"plant.shoulder.qH": 0.1}, r"plant.shoulder.qH cannot be set: it is driven by a "
                                 r"connection"),
    ({"plant.shoulder.qM": 0.1}, r"plant.shoulder.qM cannot be set: its causality is output"),
])
def test_settings_are_checked_against_the_model_description(system, settings, match):
    with pytest.raises(ConfigurationError, match=match):
        Master(system, settings, Experiment())


def test_output_columns_put_other_types_after_the_reals(system):
    cols = output_columns(system)
    assert cols[-4:] == [("controller", "steps", "Integer"), ("supervisor", "reason", "Integer"),
                         ("supervisor", "reason_joint", "Integer"), ("supervisor", "mode", "Integer")]
    assert all(t == "Real" for _, _, t in cols[:-4])


def test_a_shorter_run_at_another_step(system):
    r = Master(system, SETTINGS, Experiment(0.5, 1.0, 5e-4)).run()
    assert r.failure is None and len(r.data) == 1001
    np.testing.assert_array_equal(r.time, 0.5 + np.arange(1001) * 5e-4)
    assert math.isfinite(r.real_time_factor) and r.real_time_factor > 0


def test_a_run_on_given_instances_keeps_them_for_the_next(system):
    """``run(slaves=..., keep=True)``: a caller (a sweep) reuses instances via fmi2Reset."""
    exp = Experiment(stop_time=0.2)
    slaves = {i: fmu.Slave(i, system.components[i]) for i in system.components}
    for s in slaves.values():
        s.instantiate()
    try:
        a = Master(system, SETTINGS, exp).run(slaves=slaves, keep=True)
        assert all(s.phase == "terminated" for s in slaves.values())
        for s in slaves.values():
            s.call("reset")
            s.phase = "instantiated"
        b = Master(system, SETTINGS, exp).run(slaves=slaves, keep=True)
    finally:
        for s in slaves.values():
            s.close()
    fresh = Master(system, SETTINGS, exp).run()
    np.testing.assert_array_equal(a.data, fresh.data, err_msg="given instances, first run")
    np.testing.assert_array_equal(b.data, fresh.data, err_msg="after fmi2Reset")
    assert not fmu._REGISTRY
