"""closed_loop's per-joint STO and drive hooks (cosim/exo/monolithic.py): the loop
tools/sto_physics.py runs its tables in, instead of a second closed loop of its own.

Pure tier: the plant's stepper and the fuzzy PD's law, no FMI.
"""
import math

import numpy as np
import pytest

from controller_fmu import fuzzypd_model
from cosim.exo import monolithic
from cosim.core.errors import ConfigurationError
from human_fmu import humanmotion_model
from plant_fmu import exoplant_model as em

H = 1e-3
N = 1000
WEARER = humanmotion_model.paper_motion(math.pi / 3, 1.0 / 3.0)
I1, I2 = (monolithic.LOOP_COLUMNS.index(f"plant.{j}.iA") for j in ("shoulder", "elbow"))
X = slice(monolithic.LOOP_COLUMNS.index("plant.shoulder.qM"), I2 + 1)   # q, dq, i_A
U1 = len(monolithic.LOOP_COLUMNS)       # the controller's columns follow: shoulder.U first


def loop(p=None, **hooks):
    law = monolithic.FuzzyPDLaw(fuzzypd_model.ControllerParameters())
    return monolithic.closed_loop(p or em.PlantParameters(), law, lambda k: WEARER(k * H), N, H,
                                  **hooks)


def test_hooks_that_change_nothing_give_the_same_bits():
    nominal = loop()
    same = loop(sto=lambda t: (0.0, 0.0), drive=lambda t, u: u)
    assert nominal.tobytes() == same.tobytes()


def test_one_joints_sto_acts_from_its_step_on_that_joint_only():
    """STO on the elbow from 0.5 s: nothing changes up to the point 0.5 s; every step from
    there is the plant's step with the elbow's power stage off (Eq. P10) and the shoulder's
    on the controller's voltage."""
    p = em.PlantParameters(R_brake=5.0)
    k_off = 500
    seen = []

    def sto(t):
        seen.append(t)
        return (0.0, 1.0) if t >= k_off * H - 1e-12 else (0.0, 0.0)

    nominal, off = loop(p), loop(p, sto=sto)
    assert seen == [k * H for k in range(N)]           # once a step, at t_k
    assert nominal[:k_off + 1].tobytes() == off[:k_off + 1].tobytes()
    assert not np.array_equal(nominal[k_off + 1:, I2], off[k_off + 1:, I2])
    stepper = em.Stepper(p)
    for k in (k_off, k_off + 1, N - 1):
        row = off[k]
        x = tuple(row[X])
        inputs = (row[U1], row[U1 + 1], *row[1:5], 0.0, 1.0)
        assert stepper.step(x, inputs, H) == tuple(off[k + 1, X]), k


def test_the_drive_hook_gets_the_commanded_voltages_and_sets_the_applied_ones():
    calls = []

    def dead_shoulder(t, u):
        calls.append((t, *u))
        return (0.0, u[1]) if t >= 0.5 - 1e-12 else u

    rows = loop(drive=dead_shoulder)
    commanded = rows[:N, [0, U1, U1 + 1]]
    np.testing.assert_array_equal(np.array(calls), commanded,
                                  err_msg="drive(t_k, U) with the controller's U at t_k")
    nominal = loop()
    assert rows[:501].tobytes() == nominal[:501].tobytes()
    assert not np.array_equal(rows[502:, I1], nominal[502:, I1])


def test_sto_and_a_supervisor_together_are_refused():
    class Supervisor:       # never reached: refused before the first step
        pass

    with pytest.raises(ConfigurationError, match=r"^closed_loop: sto and a supervisor both set "
                                                 r"the plant's STO; give one of them$"):
        loop(sto=lambda t: (1.0, 1.0), supervisor=Supervisor())
