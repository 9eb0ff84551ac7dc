"""The ablation beside every fuzzy result of the batch studies (cosim/studies/ablation.py):
the frozen runs' settings, the second stage from the fuzzy runs' mean gains, the ratio and
difference per cell; in the robustness map (a sweep with ``ablation``) and in the fuzzy
tuning's report."""
import csv
import math
from dataclasses import replace

import numpy as np
import pytest

from cosim.core.master import Experiment
from cosim.studies import ablation, batch, reuse
from cosim.studies import sweep as sw

EXP = Experiment(0.0, 0.3, 1e-3)


def _run(ctrl, settings, params=None):
    s = dict(settings)
    return batch.Run(batch.run_key(ctrl, s, EXP), ctrl, dict(params or {}), s, "", EXP)


FUZZY = {"controller.fuzzy": True, "controller.shoulder.Kp_star": 2.0,
         "controller.shoulder.Kd_star": 0.02, "controller.elbow.Kp_star": 3.0,
         "controller.elbow.Kd_star": 0.015, "controller.shoulder.dKp_scale": 0.1,
         "plant.m_load": 5.0}


def test_frozen_runs_keep_the_fuzzy_runs_settings_with_the_scheduler_off():
    fz, pd = _run("fuzzy", FUZZY, {"plant.m_load": 5.0}), _run("pd", {"controller.fuzzy": False})
    (init,) = ablation.frozen_init_runs([fz, pd])
    assert init.controller == "fuzzy_init" and init.params == fz.params
    assert init.settings == {**FUZZY, "controller.fuzzy": False}, "Kp*, Kd* kept"
    rows = {fz.key: dict(status="ok", mean_Kp_shoulder="2.5", mean_Kd_shoulder="0.021",
                         mean_Kp_elbow="3.5", mean_Kd_elbow="0.016")}
    (mean,) = ablation.frozen_mean_runs([fz, pd], rows)
    assert mean.controller == "fuzzy_mean"
    assert mean.settings["controller.fuzzy"] is False
    assert (mean.settings["controller.shoulder.Kp_star"],
            mean.settings["controller.elbow.Kd_star"]) == (2.5, 0.016)
    assert mean.settings["controller.shoulder.dKp_scale"] == 0.1
    assert len({fz.key, init.key, mean.key}) == 3
    # a failed fuzzy run, or one without its mean gains (an older runs.csv), plans none
    assert ablation.frozen_mean_runs([fz], {fz.key: dict(rows[fz.key], status="failed")}) == []
    assert ablation.frozen_mean_runs([fz], {fz.key: dict(status="ok")}) == []


def test_effects_are_frozen_over_fuzzy_and_frozen_minus_fuzzy_per_cell():
    def row(p, f, status="ok"):
        return dict(status=status, rms_pos_shoulder=p, rms_pos_elbow=str(2 * p),
                    rms_thm_shoulder=1.0, rms_thm_elbow=1.0, peak_force=f)

    cells = {(0.0, 0.5): {"fuzzy": row(0.01, 50.0), "fuzzy_init": row(0.012, 40.0),
                          "fuzzy_mean": row(0.009, 50.0, "failed")},
             (5.0, 0.5): {"fuzzy": row(0.01, 50.0, "failed"), "fuzzy_init": row(0.01, 1.0)}}
    table = ablation.effects(cells)
    assert list(table) == [("fuzzy_init", 0.0, 0.5)], "only pairs of ok runs"
    e = table["fuzzy_init", 0.0, 0.5]
    assert e["rms_pos_shoulder"]["ratio"] == pytest.approx(1.2)
    assert e["rms_pos_elbow"]["difference"] == pytest.approx(0.004)
    assert e["peak_force"] == dict(fuzzy=50.0, frozen=40.0, ratio=0.8, difference=-10.0)
    assert math.isnan(ablation.effect(0.0, 1.0)["ratio"])


def test_a_sweep_spec_refuses_an_ablation_that_is_not_a_boolean():
    with pytest.raises(sw.SweepError, match=r"smoke: ablation must be true or false, got 'yes'"):
        sw.spec_from_dict({"ablation": "yes"}, "smoke")
    assert sw.spec_from_dict({}, "x").ablation is False
    assert sw.load_spec("robustness").ablation is True


def test_the_runs_metrics_hold_the_mean_gains_and_the_peak_force():
    class Result:
        columns = ["controller.shoulder.Kp", "controller.shoulder.Kd", "plant.Fx", "plant.Fy",
                   "human.shoulder.qH", "plant.shoulder.qM", "plant.shoulder.THM",
                   "human.elbow.qH", "plant.elbow.qM", "plant.elbow.THM"]
        data = np.array([[1.0, 0.01, 3.0, 4.0, 0, 0, 0, 0, 0, 0],
                         [3.0, 0.03, -6.0, 8.0, 0, 0, 0, 0, 0, 0]])

        def __getitem__(self, name):
            return self.data[:, self.columns.index(name)]

    m = reuse.metrics_of(Result())
    assert m["mean_Kp_shoulder"] == 2.0 and m["mean_Kd_shoulder"] == pytest.approx(0.02)
    assert m["peak_force"] == 10.0
    assert "mean_Kp_elbow" not in m, "no column, no mean"
    assert {"peak_force", "mean_Kp_shoulder"} <= set(batch.RESULT_COLUMNS)


@pytest.mark.fmu
def test_the_robustness_map_runs_the_ablation_beside_each_fuzzy_run_and_resumes(tmp_path,
                                                                                ssp_path):
    spec = replace(sw.load_spec("robustness"), system=ssp_path,
                   grid={"plant.m_load": [0.0, 10.0], "human.frequency": [1.0 / 3.0]},
                   experiment=Experiment(0.0, 0.6, 1e-3))
    out = tmp_path / "out"
    first = sw.run_sweep(spec, out, workers=1, plots=False)
    assert first.ran == 8 and first.failed == 0, "2 points x (pd, fuzzy, init, mean)"
    with open(out / "runs.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    by = {(r["controller"], float(r["plant.m_load"])): r for r in rows}
    for m in (0.0, 10.0):
        fz, mean, init = by["fuzzy", m], by["fuzzy_mean", m], by["fuzzy_init", m]
        assert float(mean["Kp_shoulder"]) == pytest.approx(float(fz["mean_Kp_shoulder"]),
                                                           rel=1e-12)
        assert float(mean["mean_Kp_shoulder"]) == pytest.approx(float(mean["Kp_shoulder"]))
        assert init["Kp_elbow"] == fz["Kp_elbow"], "frozen at the fuzzy run's own Kp*"
        assert float(fz["peak_force"]) > 0.0
    with open(out / "ablation.csv", newline="") as fh:
        abl = list(csv.DictReader(fh))
    assert len(abl) == 2 * 2 * len(ablation.METRICS)
    r = next(a for a in abl if a["reference"] == "fuzzy_mean" and a["metric"] == "peak_force"
             and a["cell"].startswith("plant.m_load = 10"))
    assert float(r["ratio"]) == pytest.approx(float(by["fuzzy_mean", 10.0]["peak_force"])
                                              / float(by["fuzzy", 10.0]["peak_force"]))
    summary = (out / "summary.md").read_text()
    assert "## What the adaptation adds (the scheduler frozen)" in summary
    assert "### scheduler frozen at the run-mean gains" in summary
    again = sw.run_sweep(spec, out, workers=1, plots=False)
    assert again.ran == 0 and again.skipped == 8, "the second stage planned from runs.csv"


@pytest.mark.fmu
def test_the_fuzzy_tunings_report_has_the_ablation(tmp_path, ssp_path):
    from cosim.studies import tune
    from cosim.studies.executors import make_executor
    spec = replace(sw.load_spec("tune"), system=ssp_path,
                   grid={"plant.m_load": [5.0], "human.frequency": [0.5]},
                   experiment=Experiment(0.0, 0.4, 1e-3))
    system = batch.System(ssp_path)
    gains = sw.load_gains(spec.gains)
    with make_executor(0) as ex:
        table = tune.fuzzy_ablation(spec, system, ex, gains)
    assert set(table) == {("fuzzy_init", 5.0, 0.5), ("fuzzy_mean", 5.0, 0.5)}
    e = table["fuzzy_mean", 5.0, 0.5]["rms_pos_elbow"]
    assert e["ratio"] == pytest.approx(e["frozen"] / e["fuzzy"])
    rec = dict(weights=tune.DEFAULT_WEIGHTS, robust=False, seed=1, maxiter=0, popsize=1,
               population=4, nit=0, runs=0, robust_checks=0, wall_time_s=0.0, message="",
               names=[], x0=[], x=[], bounds={}, J0=0.1, J=0.1, cells0=None, cells=None,
               failed0=[], failed=[], history=[])
    path = tune.fuzzy_summary(tmp_path, spec, rec, "cmd", spec.gains, "sha", "inline", table)
    assert "### scheduler frozen at the initial gains Kp*, Kd*" in path.read_text()
    assert (tmp_path / "ablation.csv").read_text().count("\n") == 1 + 2 * len(ablation.METRICS)
