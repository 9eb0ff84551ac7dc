"""tools/supervisor_margins.py's table: the shipped controller's runs and the PD baselines'
apart, each with its trips (the limits must hold for the shipped controller; a baseline's
trip says the baseline exceeds a limit)."""
import sys

import numpy as np
import pytest

from conftest import ROOT

sys.path.insert(0, str(ROOT / "tools"))
import supervisor_margins as margins  # noqa: E402

from human_fmu import humanmotion_model as hm  # noqa: E402
from supervisor_fmu import safetysupervisor_model as sm  # noqa: E402

P = sm.SupervisorParameters()


def result(group, label, shipped, F, tripped=False, reason=0):
    r = dict(group=group, label=label, shipped=shipped, F=F, F_at=1.0, frozen=0,
             frozen_signal="Fx", tripped=tripped, reason=reason)
    for j in margins.JOINTS:
        r.update({f"{j}.THM": 1.0, f"{j}.q_min": 0.0, f"{j}.q_max": 0.0, f"{j}.dq": 1.0,
                  f"{j}.age": 0.001, f"{j}.saturated": 0.0, f"{j}.THM_residual": 0.0,
                  f"{j}.iA_residual": 0.0, f"{j}.opposes": 0})
    return r


def test_the_shipped_controller_is_the_fuzzy_pd():
    assert margins.shipped(dict(settings={"controller.fuzzy": True}))
    assert margins.shipped(dict(settings={}))                   # the FMU's default
    assert not margins.shipped(dict(settings={"controller.fuzzy": False}))
    assert not margins.shipped(dict(settings={"controller.fuzzy": True,     # a variant
                                              "controller.shoulder.Kp_star": 0.5}))
    from controller_fmu import fuzzypd_model
    own = fuzzypd_model.ControllerParameters().flat()["shoulder.Kp_star"]
    assert margins.shipped(dict(settings={"controller.fuzzy": True,         # its own, spelt
                                          "controller.shoulder.Kp_star": own}))


def test_the_table_puts_the_baselines_and_their_trips_apart():
    results = [result("paper", "pi3/10kg/fuzzy/gauss-seidel", True, 81.5),
               result("paper", "pi3/10kg/pd_zn/gauss-seidel", False, 445.5, True, sm.FORCE),
               result("map", "pd frequency=0.5", False, 140.0)]
    text = margins.table(results, P)
    ours, base = text.split("**The PD baselines and the fuzzy PD's variants")
    assert "81.5, 1.84x — pi3/10kg/fuzzy" in ours and "445.5" not in ours
    assert "tripped in 0 of 1 runs of the shipped controller" in ours
    assert "445.5, 0.337x EXCEEDED — pi3/10kg/pd_zn" in base
    assert ("tripped in 1 of 2 runs of the baselines: paper pi3/10kg/pd_zn/gauss-seidel "
            "(reason force)") in base


# ------------------------------------------------------------------ the nominal runs
def map_cell(ssp_path, m_load, frequency=0.5):
    """The robustness map's run of the shipped controller at ``m_load`` and ``frequency``: the
    fastest motion of the map, where the elbow's reversal pressed hardest."""
    for task in margins.map_tasks(str(ssp_path)):
        s = task["settings"]
        if margins.shipped(task) and (s["plant.m_load"], s["human.frequency"]) == (m_load,
                                                                                   frequency):
            return task
    raise AssertionError(f"no map run of the shipped controller at {m_load} kg, {frequency} Hz")


def peak_force_after_onset(task, **settings):
    """Peak |F_HM| of the run from the end of the onset (Eq. H4) on, monitoring only."""
    from cosim.core.master import Experiment, Master
    from cosim.core.ssp import read
    r = Master(read(task["ssp"]), {**task["settings"], **settings, "supervisor.enforce": False},
               Experiment(0.0, margins.STOP, margins.STEP, task["algorithm"])).run()
    assert r.failure is None, r.failure
    col = {c: k for k, c in enumerate(r.columns)}
    after = r.data[:, 0] >= hm.ONSET
    return float(np.hypot(r.data[after, col["plant.Fx"]], r.data[after, col["plant.Fy"]]).max())


@pytest.mark.fmu
@pytest.mark.parametrize("m_load", [8.0, 10.0])
def test_the_elbows_reversal_keeps_the_fastest_map_runs_within_the_force_limit(ssp_path, m_load):
    """The paper's |sin| (reversal 0) turns the elbow with a velocity step of 2 A w (6.6 rad/s
    at 1/2 Hz) and the arm pressed 155.3 N (8 kg) and 174.4 N (10 kg) into the wearer just
    after it; the default reversal (Eq. H5) keeps every run's force after the onset within
    ISO/TS 15066's 150 N."""
    task = map_cell(ssp_path, m_load)
    assert peak_force_after_onset(task, **{"human.reversal": 0.0}) > P.F_max, \
        "the step reversal exceeds the limit (what this test guards against)"
    assert peak_force_after_onset(task) <= P.F_max


@pytest.mark.fmu
@pytest.mark.parametrize("m_load", [8.0, 10.0])
def test_no_trip_in_the_fastest_map_runs_of_the_shipped_controller(ssp_path, m_load):
    r = margins._task(map_cell(ssp_path, m_load))
    assert "error" not in r, r
    assert not r["tripped"] and r["F"] <= P.F_max, (r["F"], r["F_at"], r["reason"])
