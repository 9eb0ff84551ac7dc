"""The fault campaign (cosim/studies/faults.py): its catalogue, its physics bound, one run of
each kind of case, and the whole short campaign through the command line."""
import csv
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from cosim.core import ssp
from cosim.studies import faults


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


def test_the_following_force_balances_the_torque_free_joints():
    model, p = faults._plant(10.0)
    at_rest = ((0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    assert faults.following_force(*at_rest, 10.0, ("shoulder", "elbow")) == pytest.approx(
        0.0, abs=1e-6), "the arm hanging at rest needs no force"
    horizontal = ((math.pi / 2, 0.0), (0.0, 0.0), (0.0, 0.0))
    held = faults.following_force(*horizontal, 10.0, ("shoulder", "elbow"))
    # the arm and 10 kg horizontal: about the weight of the load and most of the arm
    assert 100.0 < held < 200.0
    # the same pose, moving: the braking of both drives adds
    moving = faults.following_force((math.pi / 2, 0.0), (1.0, 0.0), (0.0, 0.0), 10.0,
                                    ("shoulder", "elbow"))
    assert moving > held
    # one joint free: the other may help, so it needs less
    assert faults.following_force(*horizontal, 10.0, ("elbow",)) < held


def test_torque_off_costs_the_moving_wearer_its_braking():
    """Both drives off (STO, armature closed through the 20 Ohm braking resistor: 36/21
    N.m.s/rad per joint) during the full run's motion: quasi-steadily the wearer drags the
    braked arm with some 40 N at 0 kg, and carries the 10 kg load's weight (98 N) and a part
    of the links' at 10 kg; one joint off, the other commanded at best, needs less, with the
    cuff's torque carrying the rest."""
    # Kt Ke / (RA + R_brake): 6 * 6 / (1 + 20) with the default braking resistor
    assert faults.braking() == pytest.approx(36.0 / 21.0)
    stuck = faults.physics(faults._ENTRIES["THM_stuck"], "shoulder", 0.0, faults.FULL)
    assert set(stuck) == {"safe_state_N"} and 20.0 < stuck["safe_state_N"] < 80.0
    dead = faults.physics(faults._ENTRIES["motor_dead"], "shoulder", 10.0, faults.FULL)
    assert 98.1 < dead["safe_state_N"] < 150.0 and dead["best_N"] < dead["safe_state_N"]
    assert dead["best_Tz_Nm"] > 10.0


def test_uncontainable_when_no_reaction_keeps_the_limit():
    phys = dict(safe_state_N=600.0)
    assert faults.containment(120.0, 500.0, phys, 300.0) is None, "left running it stays within"
    assert faults.containment(400.0, 100.0, phys, 300.0) is None, \
        "switched off at once it stays within"
    assert faults.containment(400.0, 500.0, phys, 140.0) is None, \
        "the supervisor tripped at the onset stays within"
    assert faults.containment(400.0, 500.0, phys) is None, \
        "no reference run: the supervised run stayed within"
    assert faults.containment("", 500.0, phys, 300.0) is None, "not run"
    verdict = faults.containment(400.0, 500.0, phys, 300.0)
    assert verdict == ("uncontainable: left running 400 N; both drives off from the onset 500 N "
                       f"(each brakes the wearer's motion at {faults.braking():.0f} N.m.s/rad; "
                       "quasi-steady 600 N); the supervisor tripped at the onset 300 N; "
                       "all > 150 N")
    verdict = faults.containment(400.0, 500.0, dict(safe_state_N=600.0, best_N=90.0,
                                                    best_Tz_Nm=40.0), 300.0)
    assert verdict.endswith("; computed bound: commanding the healthy drive could hold ~90 N "
                            "with the cuff carrying ~40 N.m quasi-steadily (the dead joint's "
                            "swing on the cuff's spring left out)")
    verdict = faults.containment(400.0, 500.0, dict(safe_state_N=600.0, best_N=90.0,
                                                    best_Tz_Nm=40.0), 178.0, faults.ONE_DRIVE)
    assert (f"; {faults.ONE_DRIVE} 178 N; all > 150 N; computed bound:") in verdict
    assert faults.ONE_DRIVE.startswith("the supervisor's own reaction (S10")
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


def test_the_headline_counts_the_whole_run_beside_the_onset_on():
    def row(sup, run, after, reason=""):
        return dict(supervisor=sup, peak_force_run_N=run, peak_force_N=after, reason=reason)
    rows = [row(True, 151.0, 80.0), row(True, 150.0, 150.0), row(True, 200.0, 200.0,
                                                                   "uncontainable: x"),
            row(True, "", "", "refused: y"), row(False, 120.0, 20.0), row(False, 400.0, 400.0)]
    assert faults.headline(rows) == (
        "**with the supervisor 1 of 3 rows within 150 N over the whole run (2 after the onset "
        "alone), 1 `uncontainable:`; without it 1 of 2 rows within 150 N over the whole run "
        "(1 after the onset alone).**")


def test_the_readme_table_is_written_between_its_markers(tmp_path):
    table = tmp_path / "faults.csv"
    faults.write_csv([dict(fault="THM_stuck", joint="elbow", m_load=10.0, supervisor=True,
                           detected=True, detect_ms=1.0, safe_ms=1.0, peak_force_run_N=151.25,
                           peak_force_N=12.345678, peak_THM_Nm=1.0, peak_error_rad=0.5,
                           reason="torque")], table)
    assert table.read_text().splitlines() == [
        ",".join(faults.COLUMNS), "THM_stuck,elbow,10,true,true,1,1,151.2,12.35,1,0.5,torque"]
    readme = tmp_path / "README.md"
    readme.write_text(f"a\n{faults.README_BEGIN}\nold\n{faults.README_END}\nb\n")
    assert faults.update_readme(readme, table)
    text = readme.read_text()
    assert "old" not in text and "| THM_stuck | elbow | 10 | true |" in text
    assert text.startswith("a\n") and text.endswith(f"{faults.README_END}\nb\n")
    other = tmp_path / "other.md"
    other.write_text("no markers\n")
    assert not faults.update_readme(other, table) and other.read_text() == "no markers\n"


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
    assert faults.markdown_table(tmp_path / "faults.csv") in report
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
