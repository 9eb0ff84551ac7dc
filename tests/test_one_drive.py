"""The one-drive law's design (cosim/studies/one_drive.py, supervisor_fmu/README.md Eq. S13):
its linearised loop against the tuning's own LinearLoop, the shipped gains robustly stable
with one drive off, and the dead-motor run on the pure models."""
import numpy as np
import pytest

from cosim.studies import one_drive, tuning
from supervisor_fmu import safetysupervisor_model as sm

P = sm.SupervisorParameters()


@pytest.mark.parametrize("dead", [0, 1])
def test_the_one_drive_loop_is_the_tunings_loop_with_the_torques_mixed(dead):
    """With kappa_d = kappa and no outer integral, Eq. S13 is the controller's PD on the
    torque tau_i - kappa tau_d: LinearLoop.matrix (built independently) with that mixed
    measurement, the dead joint's gains 0 and its controller states dropped (they do not
    act on the plant), has the same eigenvalues."""
    Kp, Kd, kappa = 0.7, 0.02, 0.6
    i = 1 - dead
    for steps in (1, 2):
        loop = one_drive.loops(10.0, dead)[3]
        mine = one_drive.matrix(loop, dead, (Kp, Kd, 0.0, kappa, kappa), P.Kp2_fb, P.Ki2_fb,
                                P.Kt, steps)
        n = mine.shape[0]
        ours = np.sort_complex(np.linalg.eigvals(mine[:n - 1, :n - 1]))   # w: no feedback
        ref = tuning.LinearLoop(loop_plant(10.0), tuning.poses()[3],
                                sto=tuple(1.0 if j == dead else 0.0 for j in (0, 1)))
        mix = np.eye(2)
        mix[i, dead] = -kappa
        ref.Cs = mix @ ref.Cs
        A = ref.matrix(only(i, Kp), only(i, Kd), only(i, P.Kp2_fb), only(i, P.Ki2_fb), 0.0,
                       steps * tuning.H)
        drop = {6 + dead, 8 + dead, 10 + dead} | {12 + 2 * k + dead
                                                  for k in range((A.shape[0] - 12) // 2)}
        keep = [r for r in range(A.shape[0]) if r not in drop]
        theirs = np.sort_complex(np.linalg.eigvals(A[np.ix_(keep, keep)]))
        theirs = theirs[np.abs(theirs) > 1e-12]       # its filter state D_prev: 0 with T_f = 0
        assert len(ours) == len(theirs)
        np.testing.assert_allclose(np.abs(ours), np.abs(theirs), rtol=0, atol=1e-9,
                                   err_msg=f"dead {dead}, {steps} step(s) of delay")


def only(i, v):
    return tuple(v if j == i else 0.0 for j in (0, 1))


def loop_plant(m_load):
    from plant_fmu import exoplant_model as plant
    return plant.PlantParameters(m_load=m_load)


@pytest.mark.parametrize("healthy", [0, 1])
def test_the_shipped_gains_are_robustly_stable_with_one_drive_off(healthy):
    """Every eigenvalue inside the unit circle at 0-10 kg, every pose, the gains x1/1.25 ..
    1.25, with the controller's delay and one step more (the shoulder's shipped law; on the
    elbow, where torque off is shipped, the law found); the quasi-steady force optimum as the
    share (kappa = 1: the torques equal, the cuff carrying a pure torque) is not."""
    dead = 1 - healthy
    gains = one_drive.shipped(healthy)
    if healthy == 1:
        assert gains == one_drive.TORQUE_OFF
        gains = one_drive.ELBOW_FOUND
    assert one_drive.robust_radius(dead, gains) < 1.0
    Kp, Kd, Ki, _, _ = gains
    assert one_drive.robust_radius(dead, (2.0, 0.01, Ki, 1.0, 1.0), loads=(0.0,)) > 1.0 or \
        one_drive.robust_radius(dead, (Kp, Kd, Ki, 1.0, 1.0), loads=(0.0, 10.0)) > 1.0


@pytest.mark.slow
def test_the_dead_motor_run_hands_the_healthy_drive_to_the_law():
    """The campaign's dead elbow at 10 kg on the pure models: the supervisor's S10 trip
    switches it off, Eq. S13 drives the shoulder to the end, |F_HM| within ISO/TS 15066's
    150 N from the onset on (both drives off: 274 N)."""
    t, force, mode = one_drive.dead_motor_run(10.0, 1)
    after = t >= one_drive.ONSET
    assert (mode[t >= one_drive.ONSET + 0.02] == sm.MODE_ONE_DRIVE).all()
    assert (mode[t < one_drive.ONSET] == sm.MODE_CONTROLLER).all()
    assert force[after].max() < 150.0
