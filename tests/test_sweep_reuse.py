"""Warm runs (cosim/studies/reuse.py): FMU instances reset between runs give bit-identical results to
fresh instances, and a failure frees them (tier 3: the built FMUs through FMPy)."""
import numpy as np
import pytest

from cosim.core import ssp
from cosim.core.errors import ConfigurationError, CosimError, FMUCallError, FMUFailure
from cosim.core.master import Experiment, Master
from cosim.exo.tracking import metrics
from cosim.studies.reuse import WarmSystem, run_task

pytestmark = pytest.mark.fmu

EXP = Experiment(stop_time=0.5)
A = {"human.amplitude": "pi/3", "human.frequency": 0.5, "plant.m_load": 5.0,
     "controller.fuzzy": True}
B = {"human.amplitude": "pi/3", "human.frequency": 1 / 6, "plant.m_load": 0.0,
     "controller.fuzzy": False, "controller.shoulder.Kp_star": 12.0}
# an unstable loop the plant diverges in (the supervisor only monitoring: acting on its trip,
# its fallback law or torque off, it would take the drives before the state diverges)
DIVERGES = {"controller.fuzzy": False, "controller.shoulder.Kp_star": 3000.0,
            "controller.U_max": 1e6, "supervisor.enforce": False}


@pytest.fixture(scope="module")
def system(ssp_path):
    return ssp.read(ssp_path)


@pytest.fixture(scope="module")
def fresh(system):
    return {name: Master(system, s, EXP).run() for name, s in (("A", A), ("B", B))}


@pytest.fixture
def warm(system):
    """A WarmSystem of the system, closed after the test."""
    w = WarmSystem(system)
    yield w
    w.close()


def same(a, b, what):
    assert a.columns == b.columns
    assert a.data.shape == b.data.shape, what
    np.testing.assert_array_equal(a.data, b.data, err_msg=f"{what}: not bit-identical")


def test_reset_and_rerun_is_bit_identical_to_a_fresh_run(warm, fresh):
    r1 = warm.run(A, EXP)          # instantiates
    r2 = warm.run(B, EXP)          # fmi2Reset, other parameters
    r3 = warm.run(A, EXP)          # fmi2Reset, back to A
    assert warm.instantiations == 1 and warm.runs_on_instances == 3
    same(r1, fresh["A"], "first run on new instances")
    same(r2, fresh["B"], "run after a reset, other parameters")
    same(r3, fresh["A"], "run after two resets")
    # that a reset costs less than instantiating is a timing, which benchmarks/bench_sweep.py
    # measures; the counts above say the instances were reused


def test_a_refused_setting_keeps_the_instances(warm, fresh):
    warm.run(A, EXP)
    with pytest.raises(ConfigurationError, match=r"plant.m_load = -1 kg is out of range"):
        warm.run({**A, "plant.m_load": -1.0}, EXP)
    assert warm.instantiations == 1 and warm.slaves
    same(warm.run(B, EXP), fresh["B"], "run after a refused setting")


def test_an_fmu_failure_frees_the_instances_and_the_next_run_is_fresh(warm, fresh):
    warm.run(A, EXP)
    # the controller refuses U_max = 0 when initialization ends (raised) or at the first
    # doStep (a failed run): either way the instances are freed
    try:
        err = warm.run({**A, "controller.U_max": 0.0}, EXP).failure
    except FMUCallError as raised:
        err = raised
    assert err is not None and "U_max = 0.0 V is not admissible" in str(err)
    assert warm.slaves == {}, "instances are freed after an FMU error"
    r = warm.run(DIVERGES, EXP)
    assert isinstance(r.failure, FMUFailure) and "diverged" in str(r.failure)
    assert 0 < r.steps < EXP.steps()
    assert warm.slaves == {}, "instances are freed after a failed doStep"
    same(warm.run(A, EXP), fresh["A"], "run after failures")
    assert warm.instantiations == 3


def test_run_task_gives_the_runs_eq16_metrics(ssp_path, fresh):
    import hashlib
    ref = {"path": str(ssp_path), "sha256": hashlib.sha256(ssp_path.read_bytes()).hexdigest()}
    task = dict(key="k", settings=A, system=ref, experiment=(0.0, 0.5, 1e-3, "gauss-seidel"))
    res = run_task(task)
    again = run_task(task)
    m = metrics(fresh["A"])
    assert res["status"] == "ok" and again["warm"] is True
    for j in ("shoulder", "elbow"):
        assert res[f"rms_pos_{j}"] == m["rms_position_error"][j]
        assert res[f"rms_thm_{j}"] == m["rms_interaction_torque"][j]
        assert again[f"rms_pos_{j}"] == res[f"rms_pos_{j}"]
    assert res["steps"] == 500 and res["run_time_s"] > res["wall_time_s"] > 0
    bad = run_task({**task, "settings": {**A, "plant.m_load": -1.0}})
    assert bad["status"] == "failed" and "out of range" in bad["message"]
    wrong = {**task, "system": {**ref, "sha256": "0" * 64}}
    with pytest.raises(CosimError, match=r"cannot read .* with sha256 000000000000"):
        run_task(wrong)
