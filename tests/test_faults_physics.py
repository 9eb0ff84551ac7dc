"""The fault campaign's physics (cosim/studies/faults_physics.py): the braking of a drive
switched off, the least force to follow the wearer with torque-free joints, and the verdict
``uncontainable``. Pure functions of the plant's model."""
import math

import pytest

from cosim.studies import faults
from cosim.studies import faults_physics as fp


def test_the_following_force_balances_the_torque_free_joints():
    at_rest = ((0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    assert fp.following_force(*at_rest, 10.0, ("shoulder", "elbow")) == pytest.approx(
        0.0, abs=1e-6), "the arm hanging at rest needs no force"
    horizontal = ((math.pi / 2, 0.0), (0.0, 0.0), (0.0, 0.0))
    held = fp.following_force(*horizontal, 10.0, ("shoulder", "elbow"))
    # the arm and 10 kg horizontal: about the weight of the load and most of the arm
    assert 100.0 < held < 200.0
    # the same pose, moving: the braking of both drives adds
    moving = fp.following_force((math.pi / 2, 0.0), (1.0, 0.0), (0.0, 0.0), 10.0,
                                    ("shoulder", "elbow"))
    assert moving > held
    # one joint free: the other may help, so it needs less
    assert fp.following_force(*horizontal, 10.0, ("elbow",)) < held


def test_torque_off_costs_the_moving_wearer_its_braking():
    """Both drives off (STO, armature closed through the 20 Ohm braking resistor: 36/21
    N.m.s/rad per joint) during the full run's motion: quasi-steadily the wearer drags the
    braked arm with some 40 N at 0 kg, and carries the 10 kg load's weight (98 N) and a part
    of the links' at 10 kg; one joint off, the other commanded at best, needs less, with the
    cuff's torque carrying the rest."""
    # Kt Ke / (RA + R_brake): 6 * 6 / (1 + 20) with the default braking resistor
    assert fp.braking() == pytest.approx(36.0 / 21.0)
    stuck = fp.physics(faults._ENTRIES["THM_stuck"], "shoulder", 0.0, faults.FULL)
    assert set(stuck) == {"safe_state_N"} and 20.0 < stuck["safe_state_N"] < 80.0
    dead = fp.physics(faults._ENTRIES["motor_dead"], "shoulder", 10.0, faults.FULL)
    assert 98.1 < dead["safe_state_N"] < 150.0 and dead["best_N"] < dead["safe_state_N"]
    assert dead["best_Tz_Nm"] > 10.0


def test_uncontainable_when_no_reaction_keeps_the_limit():
    phys = dict(safe_state_N=600.0)
    assert fp.containment(120.0, 500.0, phys, 300.0) is None, "left running it stays within"
    assert fp.containment(400.0, 100.0, phys, 300.0) is None, \
        "switched off at once it stays within"
    assert fp.containment(400.0, 500.0, phys, 140.0) is None, \
        "the supervisor tripped at the onset stays within"
    assert fp.containment(400.0, 500.0, phys) is None, \
        "no reference run: the supervised run stayed within"
    assert fp.containment("", 500.0, phys, 300.0) is None, "not run"
    verdict = fp.containment(400.0, 500.0, phys, 300.0)
    assert verdict == ("uncontainable: left running 400 N; both drives off from the onset 500 N "
                       f"(each brakes the wearer's motion at {fp.braking():.0f} N.m.s/rad; "
                       "quasi-steady 600 N); the supervisor tripped at the onset 300 N; "
                       "all > 150 N")
    verdict = fp.containment(400.0, 500.0, dict(safe_state_N=600.0, best_N=90.0,
                                                    best_Tz_Nm=40.0), 300.0)
    assert verdict.endswith("; computed bound: commanding the healthy drive could hold ~90 N "
                            "with the cuff carrying ~40 N.m quasi-steadily (the dead joint's "
                            "swing on the cuff's spring left out)")
    verdict = fp.containment(400.0, 500.0, dict(safe_state_N=600.0, best_N=90.0,
                                                    best_Tz_Nm=40.0), 178.0, fp.ONE_DRIVE)
    assert (f"; {fp.ONE_DRIVE} 178 N; all > 150 N; computed bound:") in verdict
    assert fp.ONE_DRIVE.startswith("the supervisor's own reaction (S10")
