"""The fault campaign (cosim/studies/faults.py): its catalogue, one run of each kind of case,
and the whole short campaign through the command line (its physics: test_faults_physics.py,
its report: test_faults_report.py)."""
import csv
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from cosim.core import ssp
from cosim.studies import faults, faults_report


@pytest.fixture(autouse=True)
def _instances_freed():
    """run_case keeps its instances between runs: free them after each test."""
    yield
    faults.close_instances()


def test_the_catalogue_runs_every_fault_with_and_without_the_supervisor():
    cases = faults.cases()
    names = [e.name for e in faults.CATALOGUE]
    assert names == ["THM_stuck", "THM_bias", "THM_gain2", "THM_noise", "THM_nan", "qM_frozen",
                     "U_frozen", "U_stuck_max", "motor_dead", "load_dropped", "load_picked_up"]
    assert len(cases) == 72 and len(set(cases)) == 72
    for e in faults.CATALOGUE[:9]:
        if e.name == "U_frozen":
            assert e.joints == ("both",)
        else:
            assert e.joints == ("shoulder", "elbow")
        assert e.loads == (0.0, 10.0)
    by = {(c.fault, c.joint, c.m_load, c.supervisor) for c in cases}
    assert ("load_dropped", "-", 10.0, True) in by and ("load_picked_up", "-", 0.0, False) in by
    assert faults.COLUMNS == ("fault", "joint", "m_load", "supervisor", "detected", "detect_ms",
                              "safe_ms", "peak_force_run_N", "peak_force_N", "peak_THM_Nm",
                              "peak_error_rad", "reason")


def test_sensor_faults_reach_every_consumer_and_output_faults_the_controllers_output():
    f, e = faults._ENTRIES["THM_stuck"].build("elbow", 1.0, True)
    assert [(x.kind, x.target, x.start) for x in f] == [("stuck", "plant.elbow.THM", 1.0)]
    f, e = faults._ENTRIES["U_frozen"].build("both", 1.0, True)
    assert [x.target for x in f] == ["controller.shoulder.U", "controller.elbow.U"]
    f, e = faults._ENTRIES["U_stuck_max"].build("shoulder", 1.0, False)
    assert (f[0].kind, f[0].target, f[0].value) == ("value", "controller.shoulder.U", 48.0)
    f, e = faults._ENTRIES["THM_noise"].build("shoulder", 1.0, False)
    assert (f[0].sigma, f[0].seed) == (1.0, 1)
    f, e = faults._ENTRIES["motor_dead"].build("elbow", 1.0, True)
    assert (f[0].kind, f[0].target, f[0].value) == ("value", "supervisor.elbow.STO -> "
                                                    "plant.elbow.STO", 1.0)
    f, e = faults._ENTRIES["motor_dead"].build("elbow", 1.0, False)
    assert f == [] and (e[0].action, e[0].variable, e[0].value) == ("override", "plant.elbow.STO",
                                                                    1.0)
    f, e = faults._ENTRIES["load_dropped"].build("-", 1.0, True)
    assert f == [] and (e[0].variable, e[0].value) == ("plant.m_load", 0.0)


def test_the_load_after_a_case_is_the_load_its_events_leave():
    assert faults._load_after(faults.Case("load_picked_up", "-", 0.0, True)) == 10.0
    assert faults._load_after(faults.Case("THM_stuck", "elbow", 10.0, True)) == 10.0


@pytest.mark.fmu
def test_one_case_measures_from_the_onset(ssp_path):
    case = faults.Case("U_stuck_max", "shoulder", 0.0, False)
    out = faults.run_case((case, str(ssp_path), faults.Timing(0.6, 0.3)))
    row = out["row"]
    assert set(row) == set(faults.COLUMNS)
    t, force = np.asarray(out["time"]), np.asarray(out["force"])
    assert len(t) == 601 and row["peak_force_N"] == pytest.approx(force[t >= 0.3].max())
    assert row["peak_force_run_N"] == pytest.approx(force.max())
    assert row["peak_force_N"] > faults.FORCE_LIMIT_N and row["detected"] is False
    assert row["reason"].startswith("no supervisor; peak |F_HM|")


@pytest.mark.fmu
def test_a_nan_sensor_leaves_the_controller_failed_and_the_run_going(ssp_path):
    case = faults.Case("THM_nan", "elbow", 0.0, False)
    row = faults.run_case((case, str(ssp_path), faults.Timing(0.6, 0.3)))["row"]
    assert "controller failed at t = 0.3 s (input elbow.THM = nan N.m is not finite" in \
        row["reason"]
    assert "its outputs held at shoulder.U = 0, elbow.U = 0" in row["reason"]
    assert math.isfinite(row["peak_force_N"])


@pytest.mark.slow
@pytest.mark.fmu
def test_the_short_campaign_writes_every_row_the_report_and_a_figure_per_fault(tmp_path,
                                                                               ssp_path):
    p = subprocess.run([sys.executable, str(ssp.ROOT / "cosim" / "run.py"), "faults", "--short",
                        "--system", str(ssp_path), "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    with open(tmp_path / "faults.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert tuple(rows[0]) == faults.COLUMNS and len(rows) == 72
    assert [(r["fault"], r["joint"], float(r["m_load"]), r["supervisor"] == "true")
            for r in rows] == [(c.fault, c.joint, c.m_load, c.supervisor)
                               for c in faults.cases()]
    for r in rows:
        assert r["reason"], r
        if r["supervisor"] == "false":
            assert r["detected"] == "false" and float(r["peak_force_N"]) >= 0
    report = (tmp_path / "report.md").read_text()
    assert faults_report.markdown_table(tmp_path / "faults.csv") in report
    for e in faults.CATALOGUE:
        assert (tmp_path / f"fault_{e.name}.png").stat().st_size > 10000
        assert f"![{e.name}](fault_{e.name}.png)" in report
    json.dumps(rows)


@pytest.mark.fmu
def test_runs_on_reset_instances_are_the_fresh_ones(ssp_path):
    """run_case keeps each worker's instances and resets them between runs (reuse.WarmSystem);
    after a run that went on without a failed controller they are made afresh."""
    timing = faults.Timing(0.4, 0.2)
    stuck = faults.Case("THM_stuck", "shoulder", 10.0, True)
    nan = faults.Case("THM_nan", "shoulder", 0.0, True)
    first = faults.run_case((stuck, str(ssp_path), timing))
    warm = faults._warm(str(ssp_path), True)
    assert warm.runs_on_instances == 1
    again = faults.run_case((stuck, str(ssp_path), timing))
    assert warm.runs_on_instances == 2 and again["row"] == first["row"]
    assert again["force"] == first["force"]
    faults.run_case((nan, str(ssp_path), timing))
    assert warm.runs_on_instances == 0, "the failed controller's instances were freed"
    after = faults.run_case((stuck, str(ssp_path), timing))
    assert after["row"] == first["row"] and after["force"] == first["force"]
