"""The physics of the fault campaign: what the wearer feels when the drives are off.

The torque a drive switched off brakes with (:func:`braking`), the least force with which the
arm can follow the wearer's motion with some joints torque-free (:func:`following_force`),
those along the motion from a fault's onset (:func:`physics`) and the verdict they and the
measured runs give (:func:`containment`: ``uncontainable: ...``). Pure functions of the plant's
model (``plant_fmu/exoplant_model.py``); :mod:`cosim.studies.faults` runs the campaign.
"""
from __future__ import annotations

import functools
import math
from typing import Dict, Optional, Sequence, Tuple

import numpy as np

from human_fmu import humanmotion_model

__all__ = ["FORCE_LIMIT_N", "JOINTS", "braking", "following_force", "wearer", "physics",
           "containment", "TRIPPED", "ONE_DRIVE"]

#: ISO/TS 15066, Annex A: the maximum quasi-static contact force on the upper arm and elbow
FORCE_LIMIT_N = 150.0
JOINTS = ("shoulder", "elbow")


def _plant(m_load: float):
    from plant_fmu import exoplant_model as model
    return model, model.PlantParameters().with_(m_load=m_load)


def braking(m_load: float = 0.0) -> float:
    """The torque per joint speed of a drive whose power stage is off [N.m.s/rad]: the
    armature closed through ``R_brake`` (``LA di/dt = -(RA + R_brake) i - Ke dq``, at steady
    state ``T = -Kt Ke dq / (RA + R_brake)``), plus the joint's viscous friction ``b``."""
    _, p = _plant(m_load)
    return p.Kt * p.Ke / (p.RA + p.R_brake) + p.b


def following_force(qH: Tuple[float, float], dqH: Tuple[float, float],
                    ddqH: Tuple[float, float], m_load: float, free: Sequence[str],
                    cuff_torque: bool = False):
    """The least ``|F_HM| = hypot(Fx, Fy)`` with which the arm can follow the wearer's motion
    (pose ``qH``, speed ``dqH``, acceleration ``ddqH``) when the joints ``free`` give no motor
    torque -- their drives off, braking (:func:`braking`) -- and the other joint any torque:
    the interaction then carries a torque-free joint's inertia, Coriolis, gravity and braking,
    ``T_HM,j(q) = (M ddq_H + C(dq_H) + G(q))_j + c dq_H,j``, over the arm's poses ``q`` near
    the wearer's (the inertial terms at the wearer's motion). Both joints free: the one pose
    where both balance (two equations, two unknowns). With ``cuff_torque``:
    ``(force, Tz)``."""
    from scipy import optimize
    model, p = _plant(m_load)
    idx = [JOINTS.index(j) for j in free]
    c = braking(m_load)
    (m11, m12), (_, m22) = model.mass_matrix(p, qH[1])
    cor = model.coriolis(p, qH[1], *dqH)
    inertial = (m11 * ddqH[0] + m12 * ddqH[1] + cor[0], m12 * ddqH[0] + m22 * ddqH[1] + cor[1])

    def residual(q):
        _, thm = model.interaction(p, (q[0], q[1]), qH)
        g = model.gravity(p, q[0], q[1])
        return np.array([thm[i] - g[i] - inertial[i] - c * dqH[i] for i in idx])

    def force(q):
        f, _ = model.interaction(p, (q[0], q[1]), qH)
        return math.hypot(f[0], f[1])

    def result(q, ok):
        if not ok:
            return (math.nan, math.nan) if cuff_torque else math.nan
        f, _ = model.interaction(p, (q[0], q[1]), qH)
        return (math.hypot(f[0], f[1]), f[2]) if cuff_torque else math.hypot(f[0], f[1])

    start = np.array(qH, dtype=float)
    if not idx:
        return result(start, True)
    if len(idx) == 2:
        sol = optimize.root(residual, start, tol=1e-12)
        return result(sol.x, sol.success)
    sol = optimize.minimize(lambda q: force(q) ** 2, start, method="SLSQP",
                            constraints=[dict(type="eq", fun=residual)],
                            options=dict(ftol=1e-12, maxiter=200))
    return result(sol.x, sol.success)


def wearer(amp: float, freq: float, t: float, reversal: float = humanmotion_model.REVERSAL):
    """The wearer's ``(q_H, dq_H, ddq_H)`` at ``t``: the HumanMotion FMU's motion after its
    onset (``human_fmu/README.md`` Eqs. H1, H2, H5)."""
    return humanmotion_model.kinematics(amp, freq, t, reversal)


def _motion(amp: float, freq: float, timing, every: float, reversal: float):
    samples = int(round((timing.stop_time - timing.onset) / every)) + 1
    return [wearer(amp, freq, t, reversal)
            for t in np.linspace(timing.onset, timing.stop_time, samples)]


@functools.lru_cache(maxsize=None)
def _safe_state_force(amp: float, freq: float, m_load: float, timing,
                      every: float, reversal: float) -> float:
    return max(following_force(*m, m_load, JOINTS)
               for m in _motion(amp, freq, timing, every, reversal))


def physics(entry, joint: str, m_load: float, timing,
            every: float = 0.05) -> Dict[str, float]:
    """Along the wearer's motion from the onset to the end (every ``every`` s), the largest
    :func:`following_force`: ``safe_state_N`` with both drives off (what a torque-off trip
    of the supervisor does: STO on both joints), and for a fault that leaves a joint without motor
    torque (``entry.torque_free``) ``best_N``, with only that joint off and the other
    commanded as well as can be -- a bound for any supervisor acting on the plant's inputs,
    and ``best_Tz_Nm``, the cuff torque ``|Tz|`` that bound leaves to the wearer."""
    from cosim.core.settings import parse_value
    from cosim.studies import scenarios
    params = scenarios.load("default").parameters
    amp = float(parse_value(params["human.amplitude"]))
    freq = float(parse_value(params["human.frequency"]))
    reversal = float(parse_value(params.get("human.reversal", humanmotion_model.REVERSAL)))
    motion = _motion(amp, freq, timing, every, reversal)
    out = dict(safe_state_N=_safe_state_force(amp, freq, m_load, timing, every, reversal))
    free = entry.torque_free(joint)
    if free:
        best = [following_force(*m, m_load, free, cuff_torque=True) for m in motion]
        worst = max(range(len(best)), key=lambda i: best[i][0])
        out.update(best_N=best[worst][0], best_Tz_Nm=max(abs(b[1]) for b in best))
    return out


#: how :func:`containment` names the supervisor's reaction it weighs
TRIPPED = "the supervisor tripped at the onset"
ONE_DRIVE = ("the supervisor's own reaction (S10: the dead drive off, the one-drive law on "
             "the other, or both off where it has none)")


def containment(peak_without, peak_off, phys: Dict[str, float],
                peak_fallback=None, reaction: str = TRIPPED) -> Optional[str]:
    """``uncontainable: ...`` when none of the reactions measured keeps |F_HM| within
    :data:`FORCE_LIMIT_N`: left running, the drives exceed it
    (``peak_without``, the run without the supervisor); switched off at the very onset --
    the best-timed trip to torque off -- they exceed it too (``peak_off``, both STO held from
    the onset: the braked arm dragged along by the wearer); and the supervisor's own reaction
    at the very onset exceeds it (``peak_fallback``, the run with the supervisor tripped at
    the onset: its fallback law on the drives, or torque off where that law cannot run; None
    when it was not needed, the supervised run being within the limit; ``reaction`` names
    it: for a dead motor, :data:`ONE_DRIVE`, the supervised run itself). ``phys``
    (:func:`physics`) adds the quasi-steady estimate, and for a dead motor what commanding
    the healthy drive could reach: the computed bound beside the measured value, which
    leaves out the dead joint's swing on the cuff's spring. None otherwise."""
    over = [isinstance(x, float) and x > FORCE_LIMIT_N
            for x in (peak_without, peak_off, peak_fallback)]
    if not all(over):
        return None
    text = (f"uncontainable: left running {peak_without:.0f} N; both drives off from the onset "
            f"{peak_off:.0f} N (each brakes the wearer's motion at {braking():.0f} N.m.s/rad; "
            f"quasi-steady {phys['safe_state_N']:.0f} N); {reaction} "
            f"{peak_fallback:.0f} N; all > {FORCE_LIMIT_N:g} N")
    if "best_N" in phys:
        text += (f"; computed bound: commanding the healthy drive could hold "
                 f"~{phys['best_N']:.0f} N with the cuff carrying ~{phys['best_Tz_Nm']:.0f} N.m "
                 "quasi-steadily (the dead joint's swing on the cuff's spring left out)")
    return text
