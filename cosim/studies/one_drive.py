"""The one-drive law's design (supervisor_fmu/README.md Eq. S13): robust stability with one
drive off, and the gains.

    python -m cosim.studies.one_drive            # the shipped gains: robust radius, peaks
    python -m cosim.studies.one_drive --design   # the search that gave them (~10 min)

When a joint's drive is off (STO: its armature braking through ``R_brake``), the supervisor
drives the other joint with Eq. S13 (``safetysupervisor_onedrive.OneDriveLaw``). Its loop is
linearised as the controller's is (:class:`cosim.studies.tuning.LinearLoop`, the plant with
that drive's STO set: no holding current, its command without effect) at the poses of the
motion, and the sampled law closed around it with the controller's timing (computed at
``t_k``, applied over ``[t_(k+1), t_(k+2)]``) or one communication step later. Robustly
stable: every closed-loop eigenvalue inside the unit circle at 0, 2.5, 5, 7.5 and 10 kg, at
every pose, with the law's gains (``Kp``, ``Kd``, ``Ki``) scaled by 1/1.25, 1 and 1.25, at
both delays (:func:`robust_radius`) -- the project's criterion (``tuning.robust_radius``). The
dead joint swings on the cuff's spring braked only by its armature (damping ratio ~0.01), so
the margin is small: the radius stays close to 1 whatever the law.

The gains (:func:`design`) minimise the largest peak ``|F_HM|`` (:func:`worst_peak`) of the
fault campaign's dead-motor run (``cosim/studies/faults.py``: the default scenario, the motor
dead at 1 s, the run to 3 s) and of a runaway drive (+U_max until the supervisor switches it
off, as ``tools/supervisor_reaction.py``) at 0 and 10 kg, simulated on the pure models with
the supervisor's own checks and reaction (:func:`dead_motor_run`), under that robust
stability (Nelder-Mead in log gains from a few starts). ``kappa`` is a design variable, not
the quasi-steady optimum of the force (0.8-1.2): at that share the healthy joint's own torque
barely moves the error and the loop loses stability; the search trades it against the
damping term ``kappa_d``. The shoulder's law is shipped (a dead elbow); on the elbow the best
law found (:data:`ELBOW_FOUND`) is not: torque off keeps a runaway shoulder drive within the
limit where it does not (supervisor_fmu/README.md section 5).
"""
from __future__ import annotations

import argparse
import dataclasses
import functools
import math
import sys
from typing import List, Sequence, Tuple

import numpy as np

from cosim.studies import tuning
from plant_fmu import exoplant_model as plant

H = tuning.H
#: the loads the robust stability is checked at [kg]
LOADS = (0.0, 2.5, 5.0, 7.5, 10.0)
#: the fault campaign's dead-motor timing (faults.FULL): the fault at 1 s, runs to 3 s
ONSET, STOP = 1.0, 3.0
JOINTS = ("shoulder", "elbow")
#: the law's gains in the order of OneDriveLaw.gains
NAMES = ("Kp", "Kd", "Ki", "kappa", "kappa_d")
#: the best law :func:`design` found on the elbow for a dead shoulder, not shipped: lower
#: than torque off for a dead shoulder at 10 kg, above the limit after a runaway shoulder
#: drive where torque off stays within it (``python -m cosim.studies.one_drive``, README
#: section 5)
ELBOW_FOUND = (0.7044, 0.01879, 0.9997, 0.688, 0.6563)
#: no law on that joint: torque off on both drives (Reaction, README section 5)
TORQUE_OFF = (0.0, 0.0, 0.0, 0.0, 0.0)


def _model():
    from supervisor_fmu import safetysupervisor_model
    return safetysupervisor_model


def shipped(i: int) -> Tuple[float, ...]:
    """The default gains of Eq. S13 on joint ``i`` (0 shoulder, 1 elbow)."""
    m = _model()
    return m.OneDriveLaw.gains(m.SupervisorParameters(), i)


@functools.lru_cache(maxsize=None)
def loops(m_load: float, dead: int) -> List[tuning.LinearLoop]:
    """The loop linearised at the poses of the motion with joint ``dead``'s drive off."""
    sto = tuple(1.0 if j == dead else 0.0 for j in (0, 1))
    pp = plant.PlantParameters(m_load=m_load)
    return [tuning.LinearLoop(pp, q, sto=sto) for q in tuning.poses()]


def matrix(loop: tuning.LinearLoop, dead: int, gains: Sequence[float], Kp2: float, Ki2: float,
           Kt: float, delay_steps: int = 1) -> np.ndarray:
    """The closed-loop transition matrix of Eq. S13 on the healthy joint, state ``[x (6), z,
    s_(k-1), c_(k-1) .. c_(k-m), w]``: the plant, the inner integrator, the damping signal's
    last sample, the commands held (``m = delay_steps``), the outer integral."""
    Kp, Kd, Ki, kappa, kappa_d = gains
    i, m = 1 - dead, int(delay_steps)
    Phi, G = loop.zoh(H)
    Cs = loop.Cs
    n = 6 + 2 + m + 1
    e = Cs[i] - kappa * Cs[dead]                     # S13a on the state
    s = Cs[i] - kappa_d * Cs[dead]                   # S13b
    Ti = np.zeros(n)                                 # T_u - Kt i_A, S13c
    Ti[:6] = Kp * e + (Kd / H) * s
    Ti[4 + i] -= Kt
    Ti[7] = -Kd / H
    Ti[n - 1] = Ki
    c = Kp2 * Ti
    c[6] += 1.0                                      # the command: Kp2 T_i + z
    A = np.zeros((n, n))
    A[:6, :6] = Phi
    A[:6, 8 + m - 1] += G[:, i]                      # the oldest command held drives
    A[6] = H * Ki2 * Ti
    A[6, 6] += 1.0
    A[7, :6] = s
    A[8] = c
    for j in range(1, m):
        A[8 + j, 7 + j] = 1.0
    A[n - 1, :6] = H * e                             # S13d
    A[n - 1, n - 1] = 1.0
    return A


def robust_radius(dead: int, gains: Sequence[float], loads: Sequence[float] = LOADS,
                  margin: float = tuning.GAIN_MARGIN, p=None) -> float:
    """The largest |eigenvalue| of :func:`matrix` over ``loads``, the poses, the gains
    ``Kp``, ``Kd``, ``Ki`` scaled by 1/margin, 1, margin, and one and two steps of delay."""
    p = p or _model().SupervisorParameters()
    Kp, Kd, Ki, kappa, kappa_d = gains
    worst = 0.0
    for m_load in loads:
        for loop in loops(float(m_load), dead):
            for s in (1.0 / margin, 1.0, margin):
                for steps in (1, 1 + tuning.EXTRA_DELAY_STEPS):
                    A = matrix(loop, dead, (s * Kp, s * Kd, s * Ki, kappa, kappa_d),
                               p.Kp2_fb, p.Ki2_fb, p.Kt, steps)
                    worst = max(worst, float(np.max(np.abs(np.linalg.eigvals(A)))))
    return worst


def least_damping(dead: int, gains: Sequence[float], loads: Sequence[float] = LOADS,
                  p=None) -> Tuple[float, float, float]:
    """``(damping ratio, frequency [Hz], load [kg])`` of the least-damped oscillating mode of
    :func:`matrix` (the nominal gains and delay) over ``loads`` and the poses."""
    p = p or _model().SupervisorParameters()
    worst = (math.inf, math.nan, math.nan)
    for m_load in loads:
        for loop in loops(float(m_load), dead):
            A = matrix(loop, dead, gains, p.Kp2_fb, p.Ki2_fb, p.Kt, 1)
            for lam in np.linalg.eigvals(A):
                s = np.log(complex(lam)) / H
                if abs(s.imag) > 1.0 and -s.real / abs(s) < worst[0]:
                    worst = (-s.real / abs(s), abs(s.imag) / (2 * math.pi), float(m_load))
    return worst


def dead_motor_run(m_load: float, dead: int, gains: Sequence[float] | None = None,
                   onset: float = ONSET, stop: float = STOP, runaway: bool = False):
    """The fault campaign's dead-motor run on the pure models (plant, fuzzy PD, the
    supervisor's checks and reaction, the wearer's motion with its onset): joint ``dead``'s
    drive off from ``onset`` (``runaway``: instead it applies +U_max whatever it is told,
    until the supervisor's STO); ``gains`` of Eq. S13 on the other joint (default: the
    shipped), all 0 for torque off on both.
    Returns ``(time, |F_HM|, mode)`` arrays from 0 to ``stop``."""
    from controller_fmu import fuzzypd_model as ctl
    from cosim.exo.monolithic import FuzzyPDLaw
    from cosim.core.settings import parse_value
    from cosim.studies import scenarios
    from human_fmu import humanmotion_model as human
    m = _model()
    params = scenarios.load("default").parameters
    amp = float(parse_value(params["human.amplitude"]))
    freq = float(parse_value(params["human.frequency"]))
    motion = human.paper_motion(amp, freq)
    p = m.SupervisorParameters()
    if gains is not None:
        j = JOINTS[1 - dead]
        p = dataclasses.replace(p, **{f"{j}_{n}_one": float(v) for n, v in zip(NAMES, gains)})
    pp = plant.PlantParameters(m_load=m_load)
    stepper = plant.Stepper(pp)
    law = FuzzyPDLaw(ctl.ControllerParameters())
    checks, reaction = m.Supervisor(p), m.Reaction(p)
    out, cmd = m.initial_outputs(), m.Commands()
    n, k_on = int(round(stop / H)), int(round(onset / H))
    qh = motion(0.0)
    x = (qh[0], qh[1], 0.0, 0.0, 0.0, 0.0)
    time, force, mode = [], [], []
    for k in range(n + 1):
        t = k * H
        qh = motion(t)
        q1, q2, dq1, dq2, i1, i2 = x
        (Fx, Fy, Tz), THM = plant.interaction(pp, (q1, q2), qh[:2])
        time.append(t)
        force.append(math.hypot(Fx, Fy))
        mode.append(cmd.mode)
        if k == n:
            break
        TL = (pp.Kt * i1, pp.Kt * i2)
        U = law.output(THM, TL)
        sto1, sto2, _, _, fb1, fb2, uf1, uf2 = m.real_outputs(out, cmd)
        sto = [sto1, sto2]
        u = [plant.selected_voltage(U[0], fb1, uf1), plant.selected_voltage(U[1], fb2, uf2)]
        if k >= k_on and runaway:
            u[dead] = p.U_max                        # the drive applies +U_max, STO aside
        elif k >= k_on:
            sto[dead] = 1.0                          # the dead drive, whatever is commanded
        u1, u2 = u
        x = stepper.step(x, (u1, u2, qh[0], qh[1], qh[2], qh[3], sto[0], sto[1]), H)
        law.advance(THM, TL, H)
        sample = (Fx, Fy, Tz, THM[0], THM[1], q1, q2, dq1, dq2, i1, i2, U[0], U[1])
        out = checks.sample(t, sample)               # from t_(k+1) on
        cmd = reaction.step(t, sample, out)
    return np.asarray(time), np.asarray(force), np.asarray(mode)


def dead_motor_peak(m_load: float, dead: int, gains: Sequence[float] | None = None,
                    runaway: bool = False, stop: float = STOP) -> float:
    """Peak |F_HM| of :func:`dead_motor_run` from the onset on (inf if the plant diverges)."""
    try:
        t, force, _ = dead_motor_run(m_load, dead, gains, stop=stop, runaway=runaway)
    except plant.DivergenceError:
        return math.inf
    return float(force[t >= ONSET - 1e-9].max())


def worst_peak(dead: int, gains: Sequence[float], loads: Sequence[float] = (0.0, 10.0)):
    """The peaks |F_HM| :func:`design` weighs: the dead-motor run and the runaway drive (+U_max
    until the supervisor switches it off; to 0.3 s after the onset, as
    tools/supervisor_reaction.py) at each load."""
    return ([dead_motor_peak(m, dead, gains) for m in loads]
            + [dead_motor_peak(m, dead, gains, runaway=True, stop=ONSET + 0.3) for m in loads])


def design(dead: int, starts: Sequence[Sequence[float]], iterations: int = 90,
           loads: Sequence[float] = (0.0, 10.0), limit: float = 0.9999, log=print):
    """Eq. S13's gains on the healthy joint (``1 - dead``): the least of the largest
    :func:`worst_peak` over ``loads``, with :func:`robust_radius` below ``limit``
    (Nelder-Mead over ``(log Kp, log Kd, kappa_d, log Ki, kappa)`` from each start, a gain
    vector in the order of :data:`NAMES`). Returns ``(gains, peak, radius)``."""
    from scipy.optimize import minimize

    def unpack(v):
        return (math.exp(v[0]), math.exp(v[1]), math.exp(v[3]), v[4], v[2])

    def cost(v):
        gains = unpack(v)
        r = robust_radius(dead, gains)
        if r >= limit:
            return 1e4 + 1e5 * (r - limit)
        return max(worst_peak(dead, gains, loads))

    best = None
    for g in starts:
        Kp, Kd, Ki, kappa, kappa_d = g
        res = minimize(cost, [math.log(Kp), math.log(Kd), kappa_d, math.log(Ki), kappa],
                       method="Nelder-Mead", options=dict(maxiter=iterations, xatol=1e-2,
                                                          fatol=0.5))
        log(f"  from {tuple(g)}: {res.fun:.1f} N at {unpack(res.x)}")
        if best is None or res.fun < best.fun:
            best = res
    gains = unpack(best.x)
    return gains, best.fun, robust_radius(dead, gains)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="The one-drive law (supervisor_fmu/README.md "
                                     "Eq. S13): robust stability and peaks of its gains")
    parser.add_argument("--design", action="store_true", help="search the gains again from "
                        "the shipped ones (about 10 minutes)")
    args = parser.parse_args(argv)
    for dead in (0, 1):
        i = 1 - dead
        gains = shipped(i)
        if args.design:
            gains, _, _ = design(dead, [gains if any(gains) else ELBOW_FOUND])
        candidates = [("shipped", gains)] if any(gains) else [("shipped: torque off", gains),
                                                              ("found, not shipped",
                                                               ELBOW_FOUND)]
        for name, g in candidates:
            print(f"{JOINTS[dead]} dead, {name}: {describe(dead, g)}")
    return 0


def describe(dead: int, gains: Sequence[float]) -> str:
    """One line: the gains, their robust radius and least-damped mode (none for torque off),
    the peaks :func:`worst_peak` weighs and the dead-motor peaks at every load."""
    text = ""
    if any(gains):
        zeta, freq, load = least_damping(dead, gains)
        text = (f"Eq. S13 on the {JOINTS[1 - dead]}, "
                + ", ".join(f"{n} = {v:.4g}" for n, v in zip(NAMES, gains))
                + f"; robust radius {robust_radius(dead, gains):.6f} (< 1: robustly stable at "
                f"{', '.join(f'{m:g}' for m in LOADS)} kg, gains x1/1.25..1.25, +1 step of "
                f"delay); least-damped mode: damping ratio {zeta:.3g} at {freq:.3g} Hz "
                f"({load:g} kg); ")
    dead0, dead10, run0, run10 = worst_peak(dead, gains)
    peaks = ", ".join(f"{m:g} kg {dead_motor_peak(m, dead, gains):.1f} N" for m in LOADS)
    return (text + f"peak |F_HM| from the onset: dead motor {peaks}; runaway drive (to 0.3 s "
            f"after) 0 kg {run0:.1f} N, 10 kg {run10:.1f} N")


if __name__ == "__main__":
    sys.exit(main())
