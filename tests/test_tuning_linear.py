"""The tuning's linear analysis (cosim/studies/tuning/linear.py), tier 1: the inner PI meets the
two specifications it is designed to, the classic Ziegler-Nichols rule, a box's robust radius
is its worst corner's spectral radius, the poses of the motion."""
import math

import numpy as np
import pytest

from cosim.studies.tuning import linear
from plant_fmu import exoplant_model as plant


def test_the_inner_pi_meets_its_gain_and_phase_margins():
    pp = plant.PlantParameters()
    Kp2, Ki2 = linear.inner_loop_design(pp)
    gm, pm = linear.inner_loop_margins(pp, Kp2, Ki2)
    np.testing.assert_allclose((gm, pm), (linear.INNER_GAIN_MARGIN_DB,
                                          linear.INNER_PHASE_MARGIN_DEG), rtol=1e-6,
                               err_msg="step 1: 6 dB and 60 deg with the controller's delay")
    assert linear.inner_loop_radius(pp, Kp2, Ki2, 1) < 1.0


def test_ziegler_nichols_pd_rule():
    assert linear.zn_pd(10.0, 0.2) == pytest.approx((8.0, 8.0 * 0.2 / 8.0))


def test_the_poses_are_one_period_of_the_papers_motion():
    q = linear.poses()
    assert len(q) == linear.POSE_PHASES and q[0] == (0.0, 0.0)
    assert max(abs(s) for s, _ in q) <= linear.AMPLITUDE and all(e >= 0 for _, e in q)


def test_a_point_boxs_robust_radius_is_the_worst_of_its_scaled_gains_and_delays():
    pp = plant.PlantParameters()
    Kp2, Ki2 = linear.inner_loop_design(pp)
    g = (5.0, 0.02, 4.0, 0.015)
    r = linear.robust_radius(0.0, [(v, v) for v in g], (Kp2, Kp2), (Ki2, Ki2))
    each = [linear.spectral_radius(0.0, (s * g[0], s * g[2]), (s * g[1], s * g[3]), (Kp2, Kp2),
                                   (Ki2, Ki2), delay=(1 + extra) * linear.H)
            for s in (linear.GAIN_MARGIN, 1.0, 1.0 / linear.GAIN_MARGIN)
            for extra in (linear.EXTRA_DELAY_STEPS, 0)]
    assert r == max(each) and math.isfinite(r)
