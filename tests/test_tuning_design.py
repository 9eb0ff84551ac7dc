"""The tuning's designs (cosim/studies/tuning/design.py), tier 1: the gain vectors as controller
parameters, the scheduler's gain box (Eq. 3) and the part of it the centroid reaches, the
``--report`` table, and the one monolithic loop's run of a case."""
import numpy as np
import pytest

from controller_fmu import fuzzypd_model as ctl
from controller_fmu import fuzzypd_rules as rules
from cosim.studies.tuning import design

G = (3.0, 0.02, 2.0, 0.01, 0.05, 0.02, 0.05, 0.03)


def base():
    return design.base_from(ctl.load_tuned_gains())


def test_pd_and_fuzzy_params_set_the_gains_of_each_joint():
    p = design.pd_params(base(), (10.0, 0.1, 8.0, 0.05))
    assert (p.fuzzy, p.shoulder.Kp_star, p.shoulder.Kd_star, p.elbow.Kp_star,
            p.elbow.Kd_star) == (False, 10.0, 0.1, 8.0, 0.05)
    f = design.fuzzy_params(base(), G, inputs=(1.0, 2.0, 3.0, 4.0))
    assert f.fuzzy
    assert (f.elbow.dKd_scale, f.shoulder.dTe_scale, f.elbow.Te_scale) == (0.03, 2.0, 3.0)


def test_the_fuzzy_box_is_eq_3_over_the_output_universes():
    box = design.fuzzy_box(G)
    s = rules.SHOULDER_FUZZY
    assert box[0] == pytest.approx((G[0] + G[4] * s.dKp[0], G[0] + G[4] * s.dKp[1]))
    reach = design.reachable_box(G)
    for (lo, hi), (rlo, rhi) in zip(box, reach):
        assert lo <= rlo < rhi <= hi, "the centroid never gives the universes' ends"


def test_the_report_table_names_every_case_and_design():
    r = dict(rms_position=[0.01, 0.02], rms_torque=[0.1, 0.2], saturation_count=[3, 0])
    rows = [dict(case=c, pd=r, fuzzy=r, common=r) for c in design.CASES]
    text = design.format_report(rows)
    assert text.splitlines()[0].endswith("PD re-tuned / fuzzy / common PD")
    assert all(c["name"] in text for c in design.CASES)
    assert "shoulder 0.10 %" in text            # 3 of 3000 steps clipped


def test_a_run_of_the_monolithic_loop_has_a_row_per_communication_point():
    run = design.simulate(base(), 0.0, 1 / 3, stop=0.05)
    n = round(0.05 / design.H) + 1
    assert run.time.shape == (n,) and run.qH.shape == run.qM.shape == (n, 2)
    np.testing.assert_allclose(run.time, np.arange(n) * design.H, rtol=0, atol=0,
                               err_msg="t_k = k h from the step count")
