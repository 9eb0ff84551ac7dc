"""The sensitivity study of the paper's verdict (cosim/studies/sensitivity.py): one task end to end on
a plant with friction, and the counting and outputs on known results."""
import csv

import pytest

from cosim.studies import sensitivity as sens
from cosim.studies import tuning as tc


@pytest.mark.slow
def test_one_task_tunes_both_baselines_on_its_own_plant():
    case = tc.CASES[0]
    r = sens.sensitivity_task(dict(key="k", b=1.0, Jr=0.01, case=case, iterations=12))
    assert r["status"] == "ok", r
    base = tc.base_from(tc.ctl.load_tuned_gains())
    Kp2, Ki2 = tc.pi_gains(base)
    pp = tc.plant.PlantParameters(b=1.0, Jr=0.01)
    Ku, Tu, _ = tc.ultimate_gain(pp, Kp2, Ki2)
    assert (r["Ku"], r["Tu"]) == (Ku, Tu)          # ZN on the task's plant, not the default
    kp, kd = tc.zn_pd(Ku, Tu)
    assert r["zn"]["gains"] == [kp, kd, kp, kd]
    g = r["optimised"]["gains"]
    assert tc.robust_radius(pp, tc.point_box(g), Kp2, Ki2) < 1.0
    run = tc.simulate(tc.pd_params(base, g), 0.0, case["frequency"], sens.AMPLITUDE,
                      plant_params=pp)
    assert r["optimised"]["position"] == [float(v) for v in run.rms_position]
    fz = tc.simulate(tc.ctl.ControllerParameters.from_flat({"fuzzy": True}, base), 0.0,
                     case["frequency"], sens.AMPLITUDE, plant_params=pp)
    assert r["fuzzy"]["torque"] == [float(v) for v in fz.rms_torque]
    # the ablation: the scheduler frozen at the initial gains and at the run's mean gains
    init = tc.simulate(tc.ctl.ControllerParameters.from_flat({"fuzzy": False}, base), 0.0,
                       case["frequency"], sens.AMPLITUDE, plant_params=pp)
    assert r["fuzzy_init"]["position"] == [float(v) for v in init.rms_position]
    mean = [float(v) for j in (0, 1) for v in (fz.Kp[:, j].mean(), fz.Kd[:, j].mean())]
    assert r["fuzzy_mean"]["gains"] == mean


def _fake(b, jr, name, zn, opt):
    """The fuzzy PD at RMS 1; the baselines at the given RMS."""
    return dict(status="ok", b=b, Jr=jr, case=name, Ku=1.0, Tu=0.05,
                zn=dict(position=[zn, zn], torque=[zn, zn], gains=[1, 1, 1, 1]),
                optimised=dict(position=[opt, opt], torque=[opt, opt], gains=[2, 2, 2, 2]),
                fuzzy=dict(position=[1.0, 1.0], torque=[1.0, 1.0], gains=[]),
                fuzzy_init=dict(position=[1.1, 1.1], torque=[1.0, 1.0], gains=[]),
                fuzzy_mean=dict(position=[0.9, 0.9], torque=[1.0, 1.0], gains=[1, 1, 1, 1]))


def test_counts_and_outputs(tmp_path):
    names = {n for _, (_, ns) in sens.TABLES.items() for n in ns}
    results = [_fake(b, jr, n, 2.0 if b > 0 else 0.5, 0.5) for b in sens.B for jr in sens.JR
               for n in sorted(names)]
    rows = sens.counts(results)
    assert len(rows) == len(sens.B) * len(sens.JR) * 2 * 4
    for r in rows:
        assert r["cells"] == 6
        want = 6 if (r["baseline"] == "zn" and r["b"] > 0) else 0
        assert r["fuzzy_better"] == want, r
    results.append(dict(key="b=9,x", status="failed", message="diverged"))
    report = sens.write_outputs(results, tmp_path, 1.0, "test")
    with open(tmp_path / "sensitivity.csv") as fh:
        got = list(csv.DictReader(fh))
    assert list(got[0]) == ["b", "Jr", "baseline", "table", "cells", "fuzzy_better"]
    assert len(got) == len(rows)
    text = report.read_text()
    assert "Failed: b=9,x: diverged" in text
    assert "| 1 | 0 | 20 of 20 | 0 of 20 | 1.1 | 0.9 |" in text, "distinct cells, the ablation"
    with open(tmp_path / "runs.csv") as fh:
        assert {r["controller"] for r in csv.DictReader(fh) if r["status"] == "ok"} == \
            set(sens.CONTROLLERS)
    assert (tmp_path / "heatmap_sensitivity.png").stat().st_size > 1000


def test_sensitivity_goes_with_paper_only(capsys):
    from cosim.cli import run as cli
    assert cli.main(["default", "--sensitivity"]) == 2
    assert "--sensitivity and --scheduler go with 'paper'" in capsys.readouterr().err
