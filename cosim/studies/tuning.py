"""The controller's tuning method: the delayed loop linearised, robust stability, delay
margins, Ziegler-Nichols, the PD and fuzzy-PD tunings, and its tuned-gains files.

    python tools/tune_controller.py [--report] [--out F] [--reuse F] [--zn [--plant NAME=V]]

Every simulation runs on the one monolithic loop of the project
(:func:`cosim.exo.monolithic.closed_loop`): the plant's pure stepper
(``plant_fmu.exoplant_model``) and the controller's pure law (``controller_fmu.fuzzypd_model``)
called exactly as the FMUs are called by any master (the law evaluated on the samples at
``t_k`` and applied from ``t_(k+1)``: the controller's one step of computation delay), the
wearer's motion from ``human_fmu.humanmotion_model`` at ``t_k = k h``. No FMI.

The method:

Every design is in the loop with its delay: the controller's own step, and robustly stable
also with one communication step more (a late board, a master that adds a step). The delay
margin of each design (the extra delay it tolerates, in ms) is printed with it.

1. Inner PI loop (both joints, same motors): on the exact zero-order-hold discretisation of
   the armature, ``T_L(k+1) = a T_L(k) + b U(k)`` with ``a = exp(-h RA/LA)``,
   ``b = Kt (1 - a)/RA`` (back-EMF treated as a disturbance, rejected by the integrator), and
   the controller's step of delay: the loop ``z^-1 (Kp2 + h Ki2/(z - 1)) b/(z - a)`` gets a
   gain margin of 6 dB and a phase margin of 60 deg (two specifications, two gains).
2. Conventional PD, re-tuned for each case (0/5/10 kg at 1/3 Hz, 1/2 and 1/6 Hz at 0 kg):
   minimise the case's position RMS (Eq. 16, shoulder + elbow) over ``(Kp, Kd)`` of both
   joints (coarse grid with equal gains, then Nelder-Mead in log gains), subject to robust
   stability: the loop linearised at 12 poses along the motion (arm at rest, holding
   current) stays stable with the gain vector scaled by 1/GM, 1 and GM, ``GM = 1.25`` the
   gain margin that Ziegler-Nichols' PD rule ``Kp = 0.8 Ku`` leaves, at the nominal delay and
   at one step more.
3. Fuzzy PD, one design for every case. (a) Input scalings (the paper: T_e and dT_e/dt "are
   scaled to the interval"): the 95th percentile of |T_e| and |dT_e/dt| over all rows of the
   five cases, run with the common PD below, is mapped onto the end of each universe.
   (b) Both output universes must shrink (Kp1 = Kp* + s_p dKp, Kd1 = Kd* + s_d dKd): as
   printed, dKp alone spans 10 and dKd 0.5 s, several times the gains the delayed loop
   tolerates. Initial gains ``Kp*, Kd*`` and ``s_p, s_d`` per joint minimise the mean over
   the five cases of the same RMS, subject to the same robust stability for every gain vector
   the scheduler can produce (corners of ``[Kp*, Kp* + s_p dKp_max] x [Kd*, Kd* + s_d
   dKd_max]`` per joint, each scaled by 1/GM, 1, GM, at both delays) at 0, 5 and 10 kg
   (Nelder-Mead from a robustly stable start found by minimising the worst spectral radius).
   Reference, not in the paper: the "common PD", one PD for every case, tuned like (b).

The robust-stability test is on frozen gains (a scheduled gain varies in time; frozen-gain
stability is the usual engineering check, not a proof). Run time: about 10 minutes on 1 core.
"""
from __future__ import annotations

import argparse
import datetime
import math
import time
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Dict, List, Sequence, Tuple

import numpy as np

from controller_fmu import fuzzypd_model as ctl
from controller_fmu import fuzzypd_rules as rules
from cosim.exo.monolithic import FuzzyPDLaw, closed_loop
from cosim.studies import report
from human_fmu import humanmotion_model as human
from plant_fmu import exoplant_model as plant

H = 1.0e-3                      # communication step [s] (docs/MODEL.md: fs = 1000 Hz)
STOP = 3.0                      # run length [s] (paper Eq. 9)
AMPLITUDE = math.pi / 3         # docs/MODEL.md section 3
GAIN_MARGIN = 1.25              # robust-stability box, Ziegler-Nichols' PD margin (1 / 0.8)
EXTRA_DELAY_STEPS = 1           # robust stability also with this many steps of extra delay
INNER_GAIN_MARGIN_DB = 6.0      # PI torque loop, with the controller's own step of delay
INNER_PHASE_MARGIN_DEG = 60.0
POSE_PHASES = 12                # poses along the motion for the linearised check

#: what tools/tune_controller.py does (its --help)
DESCRIPTION = ("Tune the direct force controller on the default plant; regenerate its "
               "tuned_gains.toml.")

#: The paper's cases: loads at 1/3 Hz (Tables 4-5), speeds at 0 kg (Tables 6-8).
CASES = (
    dict(name="0 kg, 1/3 Hz", m_load=0.0, frequency=1.0 / 3.0),
    dict(name="5 kg, 1/3 Hz", m_load=5.0, frequency=1.0 / 3.0),
    dict(name="10 kg, 1/3 Hz", m_load=10.0, frequency=1.0 / 3.0),
    dict(name="0 kg, 1/2 Hz", m_load=0.0, frequency=1.0 / 2.0),
    dict(name="0 kg, 1/6 Hz", m_load=0.0, frequency=1.0 / 6.0),
)


# --------------------------------------------------------------------------------------
# Monolithic closed loop
# --------------------------------------------------------------------------------------

@dataclass
class Run:
    """One closed-loop run: rows at every communication point ``t_k = k h``, both ends."""

    time: np.ndarray          # [s]
    qH: np.ndarray            # (n, 2) wearer [rad]
    qM: np.ndarray            # (n, 2) exoskeleton [rad]
    THM: np.ndarray           # (n, 2) interaction torque [N.m]
    TL: np.ndarray            # (n, 2) motor torque [N.m]
    U: np.ndarray             # (n, 2) voltage [V]
    Kp: np.ndarray            # (n, 2) gain in use [1]
    Kd: np.ndarray            # (n, 2) [s]
    state: ctl.ControllerState
    F: np.ndarray | None = None   # (n, 2) the cuff force (Fx, Fy) [N]

    @property
    def rms_position(self) -> np.ndarray:
        """Eq. 16 per joint over all rows [rad]."""
        return np.sqrt(np.mean((self.qH - self.qM) ** 2, axis=0))

    @property
    def rms_torque(self) -> np.ndarray:
        """RMS of T_HM per joint [N.m]."""
        return np.sqrt(np.mean(self.THM ** 2, axis=0))


def simulate(params: ctl.ControllerParameters, m_load: float = 0.0, frequency: float = 1.0 / 3.0,
             amplitude: float = AMPLITUDE, stop: float = STOP, h: float = H,
             plant_params: plant.PlantParameters | None = None,
             onset: float = human.ONSET,
             pickup: Tuple[float, float] | None = None) -> Run:
    """Run the monolithic loop; raises ``plant.DivergenceError`` if the plant diverges.
    ``pickup = (t, m)``: the load becomes ``m`` [kg] at ``t`` (the ``pickup`` scenario's
    timed event: the plant's parameter changes before the step from ``t``).

    The controller's timing model (``controller_fmu/README.md`` "Timing"): at ``t_k`` the plant's
    outputs (``T_HM`` from the state and ``q_H(t_k)``, ``T_L = Kt i``) are sampled, the law is
    evaluated on them and committed, and its voltage is applied from ``t_(k+1)`` on; over
    ``[t_k, t_(k+1)]`` the plant gets the voltage computed at ``t_(k-1)`` (0 V before the
    first sample: :func:`fuzzypd_model.first_output`).
    """
    pp = plant_params if plant_params is not None else plant.PlantParameters(m_load=m_load)
    law = FuzzyPDLaw(params)
    wearer = human.paper_motion(amplitude, frequency, onset)

    def motion(k):
        return wearer(k * h)

    n = round(stop / h)
    if pickup is None:
        rows = closed_loop(pp, law, motion, n, h)
    else:                       # two segments: the state and the law carry over at t_pick
        k_pick = round(pickup[0] / h)
        first = closed_loop(pp, law, motion, k_pick, h)
        rows = np.vstack([first[:-1], closed_loop(
            pp.with_(m_load=pickup[1]), law, lambda k: motion(k + k_pick), n - k_pick, h,
            t0=k_pick * h, x0=tuple(first[-1, 5:11]))])
        rows[:, 0] = np.arange(n + 1) * h       # the time from the step count, as before
    # time, q_H, q_M, T_HM, T_L, then the controller's U, Kp, Kd (closed_loop's columns)
    return Run(rows[:, 0], rows[:, 1:3], rows[:, 5:7], rows[:, 13:15], rows[:, 11:13],
               rows[:, 18:20], rows[:, [20, 22]], rows[:, [21, 23]], law.state, rows[:, 15:17])


def rms_cost(params: ctl.ControllerParameters, case: dict,
             plant_params: plant.PlantParameters | None = None) -> float:
    """Sum over both joints of the position RMS (Eq. 16) [rad]; inf if the plant diverges.
    ``plant_params``: another plant than the default one with the case's load."""
    try:
        run = simulate(params, case["m_load"], case["frequency"], plant_params=plant_params)
    except plant.DivergenceError:
        return math.inf
    return float(run.rms_position.sum())


# --------------------------------------------------------------------------------------
# Step 1: inner PI loop by pole placement
# --------------------------------------------------------------------------------------

def _armature(pp: plant.PlantParameters, h: float):
    a = math.exp(-h * pp.RA / pp.LA)
    return a, pp.Kt * (1.0 - a) / pp.RA


def _loop_gain(pp: plant.PlantParameters, Kp2: float, Ki2: float, w, h: float = H):
    """``L(e^{jw}) = z^-1 C(z) P(z)``: the PI torque loop with the controller's one-step delay."""
    a, b = _armature(pp, h)
    z = np.exp(1j * np.asarray(w, float))
    return (Kp2 + h * Ki2 / (z - 1.0)) * b / (z - a) / z


def inner_loop_margins(pp: plant.PlantParameters, Kp2: float, Ki2: float, h: float = H):
    """Gain margin [dB] and phase margin [deg] of the delayed PI torque loop (exact crossings:
    a fine scan of ``(0, pi]`` brackets them, Brent's method refines them)."""
    from scipy.optimize import brentq

    def phase(w):
        return float(np.angle(_loop_gain(pp, Kp2, Ki2, w, h) * -1.0))   # 0 at -180 deg

    def logmag(w):
        return float(np.log(np.abs(_loop_gain(pp, Kp2, Ki2, w, h))))

    w = np.linspace(1e-4, math.pi, 20001)
    L = _loop_gain(pp, Kp2, Ki2, w, h)
    ph = np.unwrap(np.angle(L))
    gm = pm = math.inf
    k = np.nonzero(np.diff(np.sign(ph + math.pi)))[0]
    if k.size:
        w180 = brentq(phase, w[k[0]], w[k[0] + 1], xtol=1e-14)
        gm = -20.0 * math.log10(abs(_loop_gain(pp, Kp2, Ki2, w180, h)))
    k = np.nonzero(np.diff(np.sign(np.log(np.abs(L)))))[0]
    if k.size:
        wc = brentq(logmag, w[k[0]], w[k[0] + 1], xtol=1e-14)
        pm = 180.0 + math.degrees(float(np.angle(_loop_gain(pp, Kp2, Ki2, wc, h))))
        pm = (pm + 180.0) % 360.0 - 180.0
    return gm, pm


def inner_loop_design(pp: plant.PlantParameters, gain_margin_db: float = INNER_GAIN_MARGIN_DB,
                      phase_margin_deg: float = INNER_PHASE_MARGIN_DEG, h: float = H):
    """``(Kp2, Ki2)`` giving the delayed PI torque loop the gain and phase margins asked for.

    The loop ``z^-1 C(z) P(z)``, ``P(z) = b/(z - a)`` the zero-order-hold armature
    (``a = exp(-h RA/LA)``, ``b = Kt (1 - a)/RA``), ``C(z) = Kp2 + h Ki2/(z - 1)``, ``z^-1``
    the controller's own step: two specifications, two gains, solved by Newton's method.
    """
    from scipy.optimize import fsolve

    def residual(v):
        gm, pm = inner_loop_margins(pp, v[0], v[1], h)
        return [gm - gain_margin_db, (pm - phase_margin_deg) / 10.0]

    a, b = _armature(pp, h)
    x0 = [0.5 * (1.0 - a) / b, 0.05 / h]      # a tenth of the undelayed loop's speed
    sol, info, ok, msg = fsolve(residual, x0, full_output=True, xtol=1e-12)
    if ok != 1 or max(abs(r) for r in residual(sol)) > 1e-6:
        raise RuntimeError(f"inner-loop design did not converge ({msg})")
    return float(sol[0]), float(sol[1])


def inner_loop_radius(pp: plant.PlantParameters, Kp2: float, Ki2: float, delay_steps: int,
                      h: float = H) -> float:
    """Largest |pole| of the PI torque loop with ``delay_steps`` samples of delay (1: nominal)."""
    a, b = _armature(pp, h)
    poly = np.polymul(np.r_[1.0, np.zeros(delay_steps)], np.polymul([1.0, -1.0], [1.0, -a]))
    poly[-2:] += (b * Kp2, b * (h * Ki2 - Kp2))
    return float(np.max(np.abs(np.roots(poly))))


# --------------------------------------------------------------------------------------
# Linearised sampled loop (robust stability)
# --------------------------------------------------------------------------------------

class LinearLoop:
    """The closed loop linearised at one pose (arm at rest, holding current), any PD gains;
    ``sto``: the drives' safe-torque-off inputs (a drive off brakes, its command has no
    effect: ``B``'s column 0).

    Plant: ``dx/dt = A x + B u``, ``T_HM = Cs x``, ``T_L = CL x`` by central differences of the
    plant's own right-hand side and interaction, ``x = [q1 q2 dq1 dq2 i1 i2]``. Controller:
    Eqs. 2-7 without the limits, sampled at ``t_k``; its command ``c_k`` (computed from the
    samples at ``t_k``) reaches the plant after ``delay`` seconds of wall time, as a zero-order
    hold: ``delay = h`` is the controller's own timing (``c_k`` applied over
    ``[t_(k+1), t_(k+2)]``), ``delay = 2h`` one communication step more, a fraction of ``h``
    splits the step into the part held at the older and at the newer command (exact through
    the matrix exponential). State ``[x, z (2), T_HM,prev (2), D_prev (2), c_(k-1) .. c_(k-m)]``.
    """

    def __init__(self, pp: plant.PlantParameters, pose: Tuple[float, float], h: float = H,
                 sto: Tuple[float, float] = (0.0, 0.0)):
        self.h = h
        G = plant.gravity(pp, *pose)
        on = [s < plant.STO_ON for s in sto]          # a drive off (Eq. P10) holds nothing
        x0 = np.array([pose[0], pose[1], 0.0, 0.0, on[0] * G[0] / pp.Kt, on[1] * G[1] / pp.Kt])
        u0 = np.array(G) * pp.RA / pp.Kt

        def rhs(x, u):
            return np.array(plant.derivatives(pp, tuple(x), tuple(u), pose, sto))

        def thm(x):
            return np.array(plant.interaction(pp, (x[0], x[1]), pose)[1])

        self.A = np.zeros((6, 6))
        self.Cs = np.zeros((2, 6))
        for j in range(6):
            d = np.zeros(6)
            d[j] = 1e-6 * max(1.0, abs(x0[j]))
            self.A[:, j] = (rhs(x0 + d, u0) - rhs(x0 - d, u0)) / (2 * d[j])
            self.Cs[:, j] = (thm(x0 + d) - thm(x0 - d)) / (2 * d[j])
        self.B = np.zeros((6, 2))
        for j in range(2):
            d = np.zeros(2)
            d[j] = 1e-4
            self.B[:, j] = (rhs(x0, u0 + d) - rhs(x0, u0 - d)) / (2e-4)
        self.CL = np.zeros((2, 6))
        self.CL[0, 4] = self.CL[1, 5] = pp.Kt
        self._zoh: Dict[int, Tuple[np.ndarray, np.ndarray]] = {}

    def zoh(self, t: float) -> Tuple[np.ndarray, np.ndarray]:
        """``(exp(A t), int_0^t exp(A s) ds B)``."""
        key = round(t * 1e12)
        if key not in self._zoh:
            from scipy.linalg import expm
            M = np.zeros((8, 8))
            M[:6, :6], M[:6, 6:] = self.A, self.B
            E = expm(M * t)
            self._zoh[key] = (E[:6, :6], E[:6, 6:])
        return self._zoh[key]

    def matrix(self, Kp, Kd, Kp2, Ki2, T_f: float = 0.0, delay: float | None = None) -> np.ndarray:
        """Closed-loop transition matrix for per-joint gain pairs (shoulder, elbow).

        ``delay`` [s] from a sample to the plant input; default ``h``, the controller's timing.
        """
        h = self.h
        delay = h if delay is None else float(delay)
        d = int(math.floor(delay / h + 1e-9))
        frac = delay - d * h
        frac = 0.0 if frac < 1e-12 * h else frac
        m = d + (1 if frac > 0.0 else 0)          # commands held in the state
        n = 12 + 2 * m
        aD, bD = 1.0 / (T_f + h), T_f / (T_f + h)
        Kp, Kd, Kp2, Ki2 = (np.diag(np.asarray(g, float)) for g in (Kp, Kd, Kp2, Ki2))
        I2 = np.eye(2)
        # T_i = Tx x + Tsp T_HM,prev + TDp D_prev;  c = Kp2 T_i + z
        Ti = np.zeros((2, n))
        Ti[:, 0:6] = Kp @ self.Cs + aD * Kd @ self.Cs - self.CL
        Ti[:, 8:10] = -aD * Kd
        Ti[:, 10:12] = bD * Kd
        C = Kp2 @ Ti
        C[:, 6:8] += I2

        def command(j):                              # c_(k-j) as a row map of the state
            if j == 0:
                return C
            R = np.zeros((2, n))
            R[:, 12 + 2 * (j - 1):12 + 2 * j] = I2
            return R

        Phi, G_all = self.zoh(h)
        G_new = self.zoh(h - frac)[1] if frac > 0.0 else G_all    # the later part of the step
        A = np.zeros((n, n))
        A[0:6, 0:6] = Phi
        A[0:6] += G_new @ command(d)
        if frac > 0.0:
            A[0:6] += (G_all - G_new) @ command(d + 1)
        A[6:8] = h * Ki2 @ Ti
        A[6:8, 6:8] += I2
        A[8:10, 0:6] = self.Cs
        A[10:12, 0:6] = aD * self.Cs
        A[10:12, 8:10] = -aD * I2
        A[10:12, 10:12] = bD * I2
        if m:
            A[12:14] = C
            for j in range(2, m + 1):
                A[12 + 2 * (j - 1):12 + 2 * j, 12 + 2 * (j - 2):12 + 2 * (j - 1)] = I2
        return A


def poses(amplitude: float = AMPLITUDE, n: int = POSE_PHASES) -> List[Tuple[float, float]]:
    """Poses of the paper's motion at ``n`` phases of one period (frequency-independent)."""
    return [(amplitude * math.sin(phi), amplitude * abs(math.sin(phi)))
            for phi in np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)]


_LOOPS: Dict[plant.PlantParameters, List[LinearLoop]] = {}


def plant_of(p: "float | plant.PlantParameters") -> plant.PlantParameters:
    """A plant: the parameters themselves, or the default plant with the load ``p`` [kg]."""
    return p if isinstance(p, plant.PlantParameters) else plant.PlantParameters(m_load=float(p))


def linear_loops(p: "float | plant.PlantParameters") -> List[LinearLoop]:
    """The loop linearised at the poses of the motion, for a load on the default plant or a
    given plant (cached per plant)."""
    pp = plant_of(p)
    if pp not in _LOOPS:
        _LOOPS[pp] = [LinearLoop(pp, q) for q in poses()]
    return _LOOPS[pp]


def spectral_radius(m_load, Kp, Kd, Kp2, Ki2, T_f: float = 0.0,
                    delay: float | None = None) -> float:
    """Largest |eigenvalue| over the poses of the motion, gains frozen; ``delay`` as
    :meth:`LinearLoop.matrix` (default: the controller's own one step)."""
    return max(float(np.max(np.abs(np.linalg.eigvals(
        loop.matrix(Kp, Kd, Kp2, Ki2, T_f, delay))))) for loop in linear_loops(m_load))


def _corners(box):
    return sorted({(a, b, c, d) for a in box[0] for b in box[1] for c in box[2] for d in box[3]})


def robust_radius(m_load: float, box: Sequence[Tuple[float, float]], Kp2, Ki2,
                  margin: float = GAIN_MARGIN, stop_at: float = math.inf) -> float:
    """Worst spectral radius over the corners of a gain box, each scaled by 1/GM, 1 and GM,
    at the controller's own delay and at ``EXTRA_DELAY_STEPS`` communication steps more.

    ``box = ((Kp_s lo, hi), (Kd_s lo, hi), (Kp_e lo, hi), (Kd_e lo, hi))``: the gains the
    controller can use (a point for a PD, lo = hi). Every corner is a gain vector the fuzzy
    scheduler can produce; the gain margin scales the whole vector (all four gains), as a loop
    gain uncertainty does. ``stop_at``: return as soon as the worst radius reaches it (a
    search that only needs to know whether the box is robustly stable passes 1).
    """
    worst = 0.0
    for s in (margin, 1.0, 1.0 / margin):            # the likeliest to fail first
        for extra in (EXTRA_DELAY_STEPS, 0):
            for kps, kds, kpe, kde in _corners(box):
                worst = max(worst, spectral_radius(m_load, (s * kps, s * kpe),
                                                   (s * kds, s * kde), Kp2, Ki2,
                                                   delay=(1 + extra) * H))
                if worst >= stop_at:
                    return worst
    return worst


def delay_margin(m_load: float, box: Sequence[Tuple[float, float]], Kp2, Ki2,
                 limit: float = 5 * H, tol: float = 1e-6) -> float:
    """Delay margin [s]: the least extra delay (beyond the controller's own step) at which some
    gain vector of ``box`` (its corners, unscaled) loses stability; ``inf`` beyond ``limit``,
    0 when unstable already. A scan in steps of h/4, then bisection to ``tol``."""
    def worst(extra):
        return max(spectral_radius(m_load, (kps, kpe), (kds, kde), Kp2, Ki2, delay=H + extra)
                   for kps, kds, kpe, kde in _corners(box))

    if worst(0.0) >= 1.0:
        return 0.0
    lo = 0.0
    for hi in np.arange(0.25 * H, limit + 1e-12, 0.25 * H):
        if worst(hi) >= 1.0:
            while hi - lo > tol:
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if worst(mid) < 1.0 else (lo, mid)
            return lo
        lo = hi
    return math.inf


# --------------------------------------------------------------------------------------
# Ziegler-Nichols, the paper's protocol
# --------------------------------------------------------------------------------------

def ultimate_gain(p, Kp2, Ki2, lo: float = 1e-3, hi: float = 1e3):
    """``(Ku, Tu, pose)`` of the outer loop proportional only (equal gains on both joints,
    Kd = 0, the controller's own delay) on the linearised loop: the least gain at which the
    worst spectral radius over the poses reaches 1 (a log scan, then bisection to 1e-12
    relative), the period ``2 pi h / angle`` of the critical eigenvalue there [s] and the
    index of the pose it belongs to. ``None`` when the loop is unstable already at ``lo`` or
    stable up to ``hi``, or when the critical eigenvalue is real (no oscillation)."""
    loops = linear_loops(p)

    def radius(k):
        return spectral_radius(p, (k, k), (0.0, 0.0), Kp2, Ki2)

    if radius(lo) >= 1.0 or radius(hi) < 1.0:
        return None
    k_prev = lo
    for k in np.logspace(math.log10(lo), math.log10(hi), 61)[1:]:
        if radius(k) >= 1.0:
            lo, hi = k_prev, k
            break
        k_prev = k
    while hi / lo - 1.0 > 1e-12:
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if radius(mid) < 1.0 else (lo, mid)
    Ku = hi
    worst, angle, pose = 0.0, 0.0, 0
    for i, loop in enumerate(loops):
        ev = np.linalg.eigvals(loop.matrix((Ku, Ku), (0.0, 0.0), Kp2, Ki2))
        k = int(np.argmax(np.abs(ev)))
        if abs(ev[k]) > worst:
            worst, angle, pose = float(abs(ev[k])), abs(float(np.angle(ev[k]))), i
    if angle <= 0.0:
        return None
    return Ku, 2.0 * math.pi * H / angle, pose


def growth_rate(p, Kp: float, Kp2, Ki2) -> float:
    """``ln(rho) / h`` [1/s] of the P-only loop (equal gains, Kd = 0, the controller's delay),
    ``rho`` its worst spectral radius over the poses: > 0 the oscillation grows, < 0 it dies."""
    return math.log(spectral_radius(p, (Kp, Kp), (0.0, 0.0), Kp2, Ki2)) / H


def least_damping(p, Kp: float, Kp2, Ki2) -> float:
    """The damping ratio of the least damped oscillatory mode of the P-only loop over the
    poses: ``zeta = -Re(s) / |s|`` of ``s = ln(lambda) / h`` over the eigenvalues with an
    imaginary part."""
    zeta = math.inf
    for loop in linear_loops(p):
        for lam in np.linalg.eigvals(loop.matrix((Kp, Kp), (0.0, 0.0), Kp2, Ki2)):
            if abs(lam.imag) > 1e-9 and abs(lam) > 0.0:
                s = np.log(lam) / H
                zeta = min(zeta, float(-s.real / abs(s)))
    return zeta


def conditioning(p, Kp2, Ki2, spread: float = 0.04) -> dict | None:
    """How well the ZN experiment is conditioned on plant ``p``: ``Ku``, ``Tu``, the growth
    rate at ``(1 -+ spread) Ku`` and the least damping ratio with the outer gain at zero (the
    P-only loop's own damping); None without an ultimate gain."""
    found = ultimate_gain(p, Kp2, Ki2)
    if found is None:
        return None
    Ku, Tu, _ = found
    return dict(Ku=Ku, Tu=Tu, growth_below=growth_rate(p, (1.0 - spread) * Ku, Kp2, Ki2),
                growth_above=growth_rate(p, (1.0 + spread) * Ku, Kp2, Ki2),
                zeta_zero=least_damping(p, 0.0, Kp2, Ki2))


def stable_output_scale(p, Kp: Sequence[float], Kd: Sequence[float], Kp2, Ki2,
                        tol: float = 0.02) -> float:
    """The largest ``s <= 1`` (to ``tol`` relative) such that the fuzzy PD with initial gains
    ``Kp, Kd`` (per joint) and both output universes scaled by ``s`` (``dKp_scale =
    dKd_scale = s``) is robustly stable (:func:`robust_radius` of every gain it can reach <
    1); 0 when not even the initial gains are."""
    def ok(s):
        g = (Kp[0], Kd[0], Kp[1], Kd[1], s, s, s, s)
        return robust_radius(p, fuzzy_box(g), Kp2, Ki2) < 1.0

    if ok(1.0):
        return 1.0
    if not ok(0.0):
        return 0.0
    lo, hi = 1e-6, 1.0
    if not ok(lo):
        return 0.0
    while hi / lo - 1.0 > tol:
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def zn_pd(Ku: float, Tu: float) -> Tuple[float, float]:
    """The classic Ziegler-Nichols PD rule: ``Kp = 0.8 Ku``, ``Kd = Kp Tu / 8``."""
    Kp = 0.8 * Ku
    return Kp, Kp * Tu / 8.0


def oscillation_experiment(p, Kp: float, pose: Tuple[float, float], Kp2, Ki2,
                           stop: float = 3.0, h: float = H, offset: float = 1e-4):
    """The classic experiment by simulation: the wearer held at ``pose``, the arm started
    ``offset`` rad away from it (holding current and voltage), P-only outer loop with gain
    ``Kp`` on both joints, in the monolithic loop (the FMUs' timing).

    Returns ``(period [s], growth)``: the mean period of the shoulder's ``T_HM`` over the
    second half of the run (zero crossings after removing a cubic trend), and the ratio of its
    RMS in the last quarter to the third quarter (> 1: the oscillation grows)."""
    pp = plant_of(p)
    shoulder, elbow = (ctl.JointGains(Kp_star=Kp, Kd_star=0.0, Kp2=Kp2[k], Ki2=Ki2[k],
                                      Te_scale=1.0, dTe_scale=1.0, dKp_scale=1.0,
                                      dKd_scale=1.0) for k in range(2))
    params = ctl.ControllerParameters(fuzzy=False, shoulder=shoulder, elbow=elbow)
    G = plant.gravity(pp, *pose)
    i0 = (G[0] / pp.Kt, G[1] / pp.Kt)
    u0 = (pp.RA * i0[0], pp.RA * i0[1])
    x = (pose[0] + offset, pose[1] + offset, 0.0, 0.0, i0[0], i0[1])
    zero = (0.0, 0.0)
    held = ctl.Evaluation(U=u0, Kp1=zero, Kd1=zero, T_u=zero, T_i=zero, v=u0, dTHM=zero,
                          saturated=(False, False))        # the holding voltage, applied first
    law = FuzzyPDLaw(params, state=ctl.initial_state()._replace(z=u0), first=held)
    n = round(stop / h)
    wearer = (pose[0], pose[1], 0.0, 0.0)
    y = closed_loop(pp, law, lambda k: wearer, n, h, x0=x)[:n, 13]      # the shoulder's T_HM
    t = np.arange(n) * h
    half = t >= 0.5 * stop
    tt, yy = t[half], y[half]
    yy = yy - np.polyval(np.polyfit(tt, yy, 3), tt)
    s = np.signbit(yy)
    idx = np.nonzero(s[1:] != s[:-1])[0]
    cross = tt[idx] - yy[idx] * (tt[idx + 1] - tt[idx]) / (yy[idx + 1] - yy[idx])
    period = 2.0 * float(np.mean(np.diff(cross))) if len(cross) > 2 else math.nan
    q = len(yy) // 2
    growth = float(np.sqrt(np.mean(yy[q:] ** 2)) / np.sqrt(np.mean(yy[:q] ** 2)))
    return period, growth


# --------------------------------------------------------------------------------------
# Steps 2 and 3: the outer loop
# --------------------------------------------------------------------------------------

def pd_params(base: ctl.ControllerParameters, g: Sequence[float]) -> ctl.ControllerParameters:
    return ctl.ControllerParameters.from_flat(
        {"fuzzy": False, "shoulder.Kp_star": g[0], "shoulder.Kd_star": g[1],
         "elbow.Kp_star": g[2], "elbow.Kd_star": g[3]}, base)


def fuzzy_params(base: ctl.ControllerParameters, g: Sequence[float],
                 inputs: Sequence[float] | None = None) -> ctl.ControllerParameters:
    """Fuzzy PD: ``g = (Kp*, Kd*) x 2, (dKp_scale, dKd_scale) x 2``; ``inputs`` the input
    scalings ``(Te_scale, dTe_scale) x 2`` (default: those of ``base``)."""
    values = {"fuzzy": True, "shoulder.Kp_star": g[0], "shoulder.Kd_star": g[1],
              "elbow.Kp_star": g[2], "elbow.Kd_star": g[3],
              "shoulder.dKp_scale": g[4], "shoulder.dKd_scale": g[5],
              "elbow.dKp_scale": g[6], "elbow.dKd_scale": g[7]}
    if inputs is not None:
        values.update({"shoulder.Te_scale": inputs[0], "shoulder.dTe_scale": inputs[1],
                       "elbow.Te_scale": inputs[2], "elbow.dTe_scale": inputs[3]})
    return ctl.ControllerParameters.from_flat(values, base)


def input_scalings(base: ctl.ControllerParameters, common: Sequence[float],
                   percentile: float = 95.0) -> Tuple[float, float, float, float]:
    """Step 3a: ``(Te_scale, dTe_scale) x 2`` mapping the 95th percentile of ``|T_e|`` and
    ``|dT_e/dt|`` (all rows of the five cases, common PD) onto the end of each universe."""
    T, D = [], []
    for case in CASES:
        run = simulate(pd_params(base, common), case["m_load"], case["frequency"])
        T.append(np.abs(run.THM))
        D.append(np.abs(np.diff(run.THM, axis=0)) / H)
    T, D = np.concatenate(T), np.concatenate(D)
    out = []
    for k, spec in enumerate((rules.SHOULDER_FUZZY, rules.ELBOW_FUZZY)):
        out.append(spec.T_e[1] / float(np.percentile(T[:, k], percentile)))
        out.append(spec.dT_e[1] / float(np.percentile(D[:, k], percentile)))
    return tuple(out)


def fuzzy_box(g: Sequence[float]):
    """Range of the gains the scheduler can produce (Eq. 3 with dKp, dKd over their universes)."""
    s, e = rules.SHOULDER_FUZZY, rules.ELBOW_FUZZY
    return ((g[0] + g[4] * s.dKp[0], g[0] + g[4] * s.dKp[1]),
            (g[1] + g[5] * s.dKd[0], g[1] + g[5] * s.dKd[1]),
            (g[2] + g[6] * e.dKp[0], g[2] + g[6] * e.dKp[1]),
            (g[3] + g[7] * e.dKd[0], g[3] + g[7] * e.dKd[1]))


@lru_cache(maxsize=None)
def output_reach(spec: rules.FuzzySpec) -> Tuple[Tuple[float, float], Tuple[float, float]]:
    """The range of the scheduler's answers ``(dKp lo, hi), (dKd lo, hi)``: the least and the
    largest centroid the fast path gives. Both are attained where one rule alone fires at full
    strength and concludes an end set (the inputs at set peaks; README Eqs. F2-F9): the
    centroid of a half triangle, 1/12 and 11/12 of the universe. Any other aggregation puts
    mass nearer the middle (tests: a dense scan of the inputs never leaves this range)."""
    infer = rules.make_fast_inference(spec)
    answers = [infer(a, b)[:2] for a in np.linspace(*spec.T_e, 5)
               for b in np.linspace(*spec.dT_e, 5)]
    kp, kd = zip(*answers)
    return (min(kp), max(kp)), (min(kd), max(kd))


def reachable_box(g: Sequence[float]):
    """The gains the scheduler can reach (Eq. 3 with dKp, dKd over :func:`output_reach`): the
    box of :func:`fuzzy_box` without the universes' ends, which the centroid never gives."""
    out = []
    for k, spec in enumerate((rules.SHOULDER_FUZZY, rules.ELBOW_FUZZY)):
        (p_lo, p_hi), (d_lo, d_hi) = output_reach(spec)
        kp, kd, s_p, s_d = g[2 * k], g[2 * k + 1], g[4 + 2 * k], g[5 + 2 * k]
        out += [(kp + s_p * p_lo, kp + s_p * p_hi), (kd + s_d * d_lo, kd + s_d * d_hi)]
    return tuple(out)


def _nelder_mead(f, x0, scale, iterations: int, log) -> np.ndarray:
    from scipy.optimize import minimize
    n = len(x0)
    simplex = [np.asarray(x0, float)]
    for j in range(n):
        v = np.array(x0, float)
        v[j] += scale[j]
        simplex.append(v)
    res = minimize(f, x0, method="Nelder-Mead",
                   options=dict(initial_simplex=np.array(simplex), maxfev=iterations,
                                xatol=1e-3, fatol=1e-6))
    log(f"    Nelder-Mead: {res.nfev} evaluations, cost {res.fun:.6g}")
    return res.x


def pi_gains(base):
    return (base.shoulder.Kp2, base.elbow.Kp2), (base.shoulder.Ki2, base.elbow.Ki2)


def point_box(g):
    return [(g[0], g[0]), (g[1], g[1]), (g[2], g[2]), (g[3], g[3])]


def _grid_starts(cost, log, label, keep: int = 2):
    """The ``keep`` best equal-gain points ``(Kp, Kd, Kp, Kd)`` of a coarse grid."""
    scored = []
    for kp in (0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 40.0):
        for kd in (0.005, 0.01, 0.02, 0.04, 0.1, 0.2):
            scored.append((cost((kp, kd, kp, kd)), (kp, kd, kp, kd)))
    scored.sort()
    log(f"  {label}: grid starts " + ", ".join(f"Kp = {g[0]:g}, Kd = {g[1]:g} ({c:.6g})"
                                              for c, g in scored[:keep]))
    return [g for _, g in scored[:keep]]


def _best_of(cost, starts, iterations, log):
    best_c, best_g = math.inf, None
    for g0 in starts:
        x = _nelder_mead(lambda v: cost(np.exp(v)), np.log(g0), [0.3] * len(g0), iterations, log)
        c = cost(np.exp(x))
        if c < best_c:
            best_c, best_g = c, np.exp(x)
    return tuple(float(v) for v in best_g)


def tune_pd(case: dict, base: ctl.ControllerParameters, iterations: int = 160, log=print,
            pp: plant.PlantParameters | None = None):
    """Step 2 for one case: the robustly stable PD gains with the least position RMS (on the
    default plant with the case's load, or on ``pp`` with it)."""
    Kp2, Ki2 = pi_gains(base)
    p_case = pp.with_(m_load=case["m_load"]) if pp is not None else None
    m = p_case if p_case is not None else case["m_load"]

    def cost(g):
        if min(g) <= 0.0:
            return 1e3
        radius = robust_radius(m, point_box(g), Kp2, Ki2)
        if radius >= 1.0:
            return 1e2 * (1.0 + radius)
        return rms_cost(pd_params(base, g), case, p_case)

    return _best_of(cost, _grid_starts(cost, log, case["name"]), iterations, log)


def tune_common_pd(base: ctl.ControllerParameters, iterations: int = 160, log=print):
    """Reference (not in the paper): one PD for every case, same cost and constraint as step 3."""
    Kp2, Ki2 = pi_gains(base)

    def cost(g):
        if min(g) <= 0.0:
            return 1e3
        radius = max(robust_radius(m, point_box(g), Kp2, Ki2) for m in (0.0, 5.0, 10.0))
        if radius >= 1.0:
            return 1e2 * (1.0 + radius)
        p = pd_params(base, g)
        return float(np.mean([rms_cost(p, c) for c in CASES]))

    return _best_of(cost, _grid_starts(cost, log, "common PD"), iterations, log)


def tune_fuzzy(base: ctl.ControllerParameters, inputs: Sequence[float], iterations: int = 400,
               log=print):
    """Step 3b: one set of fuzzy initial gains and output scalings for every case.

    First a robustly stable start: Nelder-Mead on the worst spectral radius from the best of a
    small grid; then Nelder-Mead on the mean RMS over ``(Kp*, Kd*) x 2`` and
    ``(dKp_scale, dKd_scale) x 2`` (each scaling at most 1: Table 1's universe as printed).
    """
    Kp2, Ki2 = pi_gains(base)

    def full(v):
        g = np.exp(v)
        return [g[0], g[1], g[2], g[3], min(g[4], 1.0), min(g[5], 1.0), min(g[6], 1.0),
                min(g[7], 1.0)]

    def radius(v):
        box = fuzzy_box(full(v))
        return max(robust_radius(m, box, Kp2, Ki2) for m in (0.0, 5.0, 10.0))

    def cost(v):
        r = radius(v)
        if r >= 1.0:
            return 1e2 * (1.0 + r)
        p = fuzzy_params(base, full(v), inputs)
        return float(np.mean([rms_cost(p, c) for c in CASES]))

    grid = [np.log([kps, kds, kpe, kde, 0.05, 0.02, 0.05, 0.02])
            for kps, kpe in ((1.0, 1.0), (2.0, 2.0), (3.0, 2.0), (4.0, 3.0))
            for kds, kde in ((0.01, 0.01), (0.02, 0.02), (0.04, 0.03))]
    x0 = min(grid, key=radius)
    if radius(x0) >= 1.0:
        from scipy.optimize import minimize
        x0 = minimize(radius, x0, method="Nelder-Mead", options=dict(maxfev=150)).x
    log(f"  robustly stable start {np.round(full(x0), 5).tolist()}, worst radius "
        f"{radius(x0):.5f}, cost {cost(x0):.6g}")
    x = _nelder_mead(cost, x0, [0.3] * 4 + [0.7] * 4, iterations, log)
    return tuple(float(v) for v in full(x))


# --------------------------------------------------------------------------------------
# Report and the tuned-gains file
# --------------------------------------------------------------------------------------

def evaluate(tuned_path: Path | None = None) -> List[dict]:
    """RMS per case: the PD re-tuned for it, the common PD (reference) and the fuzzy PD."""
    tuned = ctl.load_tuned_gains(tuned_path)
    base = base_from(tuned)
    common = tuned.get("common_pd")
    rows = []
    for case in CASES:
        entry = next(c for c in tuned["conventional_pd"]
                     if abs(c["m_load"] - case["m_load"]) < 1e-9
                     and abs(c["frequency"] - case["frequency"]) < 1e-9)
        setups = [("pd", pd_params(base, entry_gains(entry))),
                  ("fuzzy", ctl.ControllerParameters.from_flat({"fuzzy": True}, base))]
        if common is not None:
            setups.append(("common", pd_params(base, entry_gains(common))))
        row = dict(case=case)
        for label, p in setups:
            run = simulate(p, case["m_load"], case["frequency"])
            row[label] = dict(rms_position=run.rms_position.tolist(),
                              rms_torque=run.rms_torque.tolist(),
                              saturation_count=list(run.state.saturation_count))
        rows.append(row)
    return rows


def entry_gains(entry: dict) -> Tuple[float, float, float, float]:
    return (entry["shoulder"]["Kp"], entry["shoulder"]["Kd"], entry["elbow"]["Kp"],
            entry["elbow"]["Kd"])


def base_from(tuned: dict) -> ctl.ControllerParameters:
    joints = {}
    for j in ctl.JOINTS:
        f, pi = tuned["fuzzy_pd"][j], tuned["inner_loop"][j]
        joints[j] = ctl.JointGains(Kp_star=f["Kp_star"], Kd_star=f["Kd_star"], Kp2=pi["Kp2"],
                                   Ki2=pi["Ki2"], Te_scale=f["Te_scale"],
                                   dTe_scale=f["dTe_scale"], dKp_scale=f["dKp_scale"],
                                   dKd_scale=f["dKd_scale"])
    return ctl.ControllerParameters(**joints)


def format_report(rows: List[dict]) -> str:
    labels = [k for k in ("pd", "fuzzy", "common") if k in rows[0]]
    head = " / ".join({"pd": "PD re-tuned", "fuzzy": "fuzzy", "common": "common PD"}[k]
                      for k in labels)
    lines = [f"position RMS [rad] and interaction-torque RMS [N.m], each {head}"]
    for quantity, fmt in (("rms_position", "{:.5f}"), ("rms_torque", "{:.4f}")):
        lines.append(f"{quantity}:")
        for r in rows:
            cells = []
            for j, joint in enumerate(ctl.JOINTS):
                cells.append(f"{joint} " + " / ".join(fmt.format(r[k][quantity][j])
                                                      for k in labels))
            lines.append(f"  {r['case']['name']:14s} " + "   ".join(cells))
    if "fuzzy" in rows[0]:
        lines.append("share of the fuzzy PD's steps with a fuzzy input clipped (saturation_count "
                     "/ steps):")
        for r in rows:
            steps = round(STOP / H)
            lines.append(f"  {r['case']['name']:14s} " + "   ".join(
                f"{joint} {100 * r['fuzzy']['saturation_count'][j] / steps:.2f} %"
                for j, joint in enumerate(ctl.JOINTS)))
    return "\n".join(lines)


def design_delay_margins(tuned: dict) -> dict:
    """Delay margin [ms] of every design in a tuned-gains dict: the fuzzy box at 0/5/10 kg,
    the common PD at 0/5/10 kg and each re-tuned PD at its own load."""
    base = base_from(tuned)
    Kp2, Ki2 = pi_gains(base)
    f = tuned["fuzzy_pd"]
    g = [f["shoulder"]["Kp_star"], f["shoulder"]["Kd_star"], f["elbow"]["Kp_star"],
         f["elbow"]["Kd_star"], f["shoulder"]["dKp_scale"], f["shoulder"]["dKd_scale"],
         f["elbow"]["dKp_scale"], f["elbow"]["dKd_scale"]]
    out = {"fuzzy": {m: 1e3 * delay_margin(m, fuzzy_box(g), Kp2, Ki2) for m in (0.0, 5.0, 10.0)}}
    if "common_pd" in tuned:
        box = point_box(entry_gains(tuned["common_pd"]))
        out["common_pd"] = {m: 1e3 * delay_margin(m, box, Kp2, Ki2) for m in (0.0, 5.0, 10.0)}
    out["conventional_pd"] = {
        c["case"]: 1e3 * delay_margin(c["m_load"], point_box(entry_gains(c)), Kp2, Ki2)
        for c in tuned["conventional_pd"]}
    return out


def _ms(v: float) -> str:
    return "inf" if math.isinf(v) else f"{v:.3f}"


def write_tuned(path: Path, pi: Tuple[float, float], margins, pd: Dict[str, Tuple[float, ...]],
                common: Tuple[float, ...], fz: Tuple[float, ...], inputs: Sequence[float],
                rows: List[dict] | None,
                p_only: Dict[float, Tuple[float, float]], dm: dict | None = None) -> None:
    """The tuned-gains file: the method and the checks as comments, the values (tomli-w)."""
    doc = __doc__.split("\n\n", 3)[3]           # the method, from this module's docstring
    header = [
        "Tuned gains of the FuzzyPDController: the single home of these values.",
        "Generated by tools/tune_controller.py (do not edit by hand; rerun the script):",
        "    .venv/bin/python tools/tune_controller.py",
        f"on {datetime.date.today().isoformat()}, default plant (plant_fmu "
        "exoplant_model.PlantParameters),",
        f"h = {H * 1e3:g} ms, A = pi/3, {STOP:g} s, monolithic loop (no FMI).",
        "",
        "How they were found (tools/tune_controller.py, controller_fmu/README.md \"Tuning\"):",
        "",
        *[ln.rstrip() for ln in doc.strip().splitlines()],
        "",
        "Ziegler-Nichols check, outer loop proportional only (equal gains, Kd = 0): worst",
        "spectral radius of the linearised loop over the poses, Kp = 1 and 10:",
    ]
    for m, (r1, r10) in p_only.items():
        header.append(f"    {m:g} kg: {r1:.5f}, {r10:.5f}  (> 1 = unstable)")
    if dm is not None:
        header += ["",
                   "Delay margins: the extra delay beyond the controller's own step that each design",
                   "tolerates (linearised loop, the worst gain vector the design can produce):",
                   "    fuzzy PD: " + ", ".join(f"{m:g} kg {_ms(v)} ms" for m, v in dm["fuzzy"].items())]
        if "common_pd" in dm:
            header.append("    common PD: " + ", ".join(f"{m:g} kg {_ms(v)} ms"
                                                      for m, v in dm["common_pd"].items()))
        for name, v in dm["conventional_pd"].items():
            header.append(f"    PD re-tuned for {name}: {_ms(v)} ms")
    sections = [([], {"method": dict(
        communication_step=float(H), controller_delay_steps=1,
        extra_delay_steps=EXTRA_DELAY_STEPS, inner_gain_margin_db=float(INNER_GAIN_MARGIN_DB),
        inner_phase_margin_deg=float(INNER_PHASE_MARGIN_DEG), gain_margin=float(GAIN_MARGIN),
        pose_phases=POSE_PHASES, universe_points=rules.UNIVERSE_POINTS)})]
    if dm is not None:
        table = {"fuzzy": _floats(dm["fuzzy"].values())}
        if "common_pd" in dm:
            table["common_pd"] = _floats(dm["common_pd"].values())
        sections.append((["extra delay each design tolerates (header); loads 0, 5, 10 kg"],
                         {"delay_margin_ms": table}))
    for j in ctl.JOINTS:
        sections.append(([f"step 1: gain margin {margins[0]:.2f} dB, phase margin "
                          f"{margins[1]:.1f} deg, with the controller's step of delay"],
                         {"inner_loop": {j: dict(Kp2=float(pi[0]), Ki2=float(pi[1]))}}))
    for k, j in enumerate(ctl.JOINTS):
        sections.append((["step 3: fixed for every case"], {"fuzzy_pd": {j: dict(
            Kp_star=float(fz[2 * k]), Kd_star=float(fz[2 * k + 1]),
            Te_scale=float(inputs[2 * k]), dTe_scale=float(inputs[2 * k + 1]),
            dKp_scale=float(fz[4 + 2 * k]), dKd_scale=float(fz[5 + 2 * k]))}}))
    sections.append((["reference, not in the paper: one PD for every case (as step 3)"],
                     {"common_pd": _joints(common)}))
    for k, case in enumerate(CASES):
        entry = dict(case=case["name"], m_load=float(case["m_load"]),
                     frequency=float(case["frequency"]), **_joints(pd[case["name"]]))
        if dm is not None:
            entry["delay_margin_ms"] = float(dm["conventional_pd"][case["name"]])
        if rows is not None:
            r = rows[k]
            entry["rms"] = {
                "position_pd": _floats(r["pd"]["rms_position"]),
                "position_fuzzy": _floats(r["fuzzy"]["rms_position"]),
                "position_common_pd": _floats(r["common"]["rms_position"]),
                "torque_pd": _floats(r["pd"]["rms_torque"]),
                "torque_fuzzy": _floats(r["fuzzy"]["rms_torque"]),
                "torque_common_pd": _floats(r["common"]["rms_torque"])}
        sections.append((["step 2: re-tuned for this case"
                          + ("; rms: (shoulder, elbow) from these values, by the script"
                             if rows is not None else "")], {"conventional_pd": [entry]}))
    report.write_toml(path, header, sections)


def _floats(values) -> List[float]:
    return [float(v) for v in values]


def _joints(g: Sequence[float]) -> dict:
    """``(Kp, Kd) x 2`` as the file's ``shoulder``/``elbow`` tables."""
    return {"shoulder": {"Kp": float(g[0]), "Kd": float(g[1])},
            "elbow": {"Kp": float(g[2]), "Kd": float(g[3])}}


def tune_zn(base: ctl.ControllerParameters, pp: plant.PlantParameters | None = None,
            log=print) -> List[dict]:
    """Ziegler-Nichols per case of the paper: ``Ku, Tu`` of the P-only outer loop on the
    linearised loop of the case's load (:func:`ultimate_gain`), cross-checked by the classic
    experiment in simulation (:func:`oscillation_experiment` at ``Ku``: its period), and the
    classic PD rule (:func:`zn_pd`). ``Ku`` depends on the plant only, so the cases at one
    load share their gains."""
    pp = pp if pp is not None else plant.PlantParameters()
    Kp2, Ki2 = pi_gains(base)
    by_load: Dict[float, dict] = {}
    out = []
    for case in CASES:
        m = case["m_load"]
        if m not in by_load:
            p_case = pp.with_(m_load=m)
            found = ultimate_gain(p_case, Kp2, Ki2)
            if found is None:
                raise RuntimeError(f"{case['name']}: the P-only loop has no ultimate gain "
                                   f"between 1e-3 and 1e3 (plant {p_case})")
            Ku, Tu, pose = found
            sim_Tu, _ = oscillation_experiment(p_case, Ku, poses()[pose], Kp2, Ki2,
                                               stop=max(3.0, 30.0 * Tu))
            Kp, Kd = zn_pd(Ku, Tu)
            scale = stable_output_scale(p_case, (Kp, Kp), (Kd, Kd), Kp2, Ki2)
            by_load[m] = dict(Ku=Ku, Tu=Tu, Tu_simulated=sim_Tu, pose=poses()[pose], Kp=Kp, Kd=Kd,
                              fuzzy_output_scale=scale)
            log(f"  {m:g} kg: Ku = {Ku:.6g}, Tu = {1e3 * Tu:.5g} ms (simulated {1e3 * sim_Tu:.5g} "
                f"ms) -> Kp = {Kp:.6g}, Kd = {Kd:.6g}; the ZN-initialised fuzzy PD's output "
                f"universes scaled by {scale:.4g}")
        out.append(dict(case=case, **by_load[m]))
    return out


#: joint frictions [N.m.s/rad] at which zn_gains.toml records how well ZN is conditioned
#: (those of the sensitivity study, cosim/studies/sensitivity.py)
CONDITIONING_B = (0.0, 0.5, 1.0, 2.0)


def conditioning_table(pp: plant.PlantParameters, base: ctl.ControllerParameters,
                       log=print) -> List[dict]:
    """:func:`conditioning` at 0, 5, 10 kg on ``pp`` with each joint friction of
    :data:`CONDITIONING_B`."""
    Kp2, Ki2 = pi_gains(base)
    out = []
    for b in CONDITIONING_B:
        for m in (0.0, 5.0, 10.0):
            c = conditioning(pp.with_(m_load=m, b=b), Kp2, Ki2)
            if c is None:
                continue
            out.append(dict(b=b, m_load=m, **c))
            log(f"  b = {b:g}, {m:g} kg: Ku = {c['Ku']:.4g}, Tu = {1e3 * c['Tu']:.4g} ms, growth "
                f"rate {c['growth_below']:.3g} / {c['growth_above']:.3g} 1/s at Ku -/+ 4 %, "
                f"damping ratio at Kp = 0: {c['zeta_zero']:.3g}")
    return out


def write_zn(path: Path, entries: List[dict], pp: plant.PlantParameters,
             base: ctl.ControllerParameters, cond: Sequence[dict] = ()) -> None:
    """The Ziegler-Nichols baseline in the tuned-gains layout (``[[conventional_pd]]``), the
    ZN-initialised fuzzy PD's output scaling per case and, with ``cond``, how well the
    experiment is conditioned (``[[conditioning]]``)."""
    Kp2, Ki2 = pi_gains(base)
    defaults = plant.PlantParameters()
    changed = {k: v for k, v in vars(pp).items() if k != "m_load" and v != getattr(defaults, k)}
    header = [
        "Conventional PD tuned by Ziegler-Nichols, the paper's protocol (the baseline `zn` of the",
        "paper report). Generated by tools/tune_controller.py --zn (do not edit by hand):",
        f"    .venv/bin/python tools/tune_controller.py --zn  (on {datetime.date.today()})",
        "",
        "Method: the ultimate gain Ku and period Tu of the outer loop proportional only (equal",
        "gains on both joints, Kd = 0, fuzzy off; the inner PI and the controller's one step of",
        "delay as in tuned_gains.toml) from the loop linearised at the 12 poses of the motion: the",
        "least Kp at which the worst spectral radius reaches 1, and Tu = 2 pi h / angle of the",
        "critical eigenvalue. Cross-checked by the classic experiment in simulation: the wearer",
        "held at the critical pose, P-only at Ku, the period of the sustained oscillation",
        "(Tu_simulated). Then the classic ZN PD rule: Kp = 0.8 Ku, Kd = Kp Tu / 8, both joints.",
        "Ku depends on the plant, not on the motion: the paper's per-frequency PD gains cannot",
        "come from ZN, so the cases at 0 kg (1/2, 1/3, 1/6 Hz) share the gains of 0 kg.",
        f"Plant: the default parameters{' with ' + ', '.join(f'{k} = {v:g}' for k, v in changed.items()) if changed else ''}; "
        f"PI Kp2 = {Kp2[0]:.6g}, Ki2 = {Ki2[0]:.6g}.",
        "",
        "fuzzy_output_scale: the paper's protocol as printed (its section 3.2.2) takes the fuzzy",
        "PD's initial gains from the same experiment: Kp* = Kp, Kd* = Kd of the case; both output",
        "universes (dKp, dKd) are then scaled by the largest factor s <= 1 at which every gain",
        "the scheduler can reach is robustly stable (gain margin 1.25, one step of extra delay),",
        "the paper report's ZN-initialised fuzzy PD.",
        "conditioning: Ku, Tu with the joint friction b, the growth rate ln(rho)/h of the P-only",
        "loop at Ku -/+ 4 % [1/s] and the least damping ratio of its oscillatory modes with the",
        "outer gain at zero (tools/tune_controller.py --zn; the paper report quotes them).",
    ]
    sections = [([], {"method": {"rule": "ziegler-nichols PD: Kp = 0.8 Ku, Kd = Kp Tu / 8",
                                 "communication_step": float(H)},
                      "plant": {k: float(v) for k, v in changed.items()}})]
    for e in entries:
        c = e["case"]
        sections.append(([], {"conventional_pd": [dict(
            case=c["name"], m_load=float(c["m_load"]), frequency=float(c["frequency"]),
            Ku=float(e["Ku"]), Tu=float(e["Tu"]), Tu_simulated=float(e["Tu_simulated"]),
            fuzzy_output_scale=float(e["fuzzy_output_scale"]),
            **_joints((e["Kp"], e["Kd"], e["Kp"], e["Kd"])))]}))
    if cond:
        sections.append((["how well the experiment is conditioned (header)"], {"conditioning": [
            {k: float(v) for k, v in c.items()} for c in cond]}))
    report.write_toml(path, header, sections)


def parse_plant(items: Sequence[str]) -> plant.PlantParameters:
    """``NAME=VALUE`` plant parameters (e.g. ``b=1``) on the default plant."""
    values = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or name not in plant.PARAMETER_INFO:
            raise ValueError(f"--plant {item!r}: expected NAME=VALUE with NAME one of "
                             f"{', '.join(plant.PARAMETER_INFO)}")
        values[name] = float(value)
    pp = plant.PlantParameters(**values)
    pp.validate()
    return pp


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="tune_controller.py", description=DESCRIPTION)
    parser.add_argument("--report", action="store_true",
                        help="only print the RMS table of the values in the file")
    parser.add_argument("--out", default=None, help="file to write (default: "
                        "controller_fmu/tuned_gains.toml, with --zn zn_gains.toml)")
    parser.add_argument("--zn", action="store_true",
                        help="tune the Ziegler-Nichols PD baseline instead (writes "
                             "controller_fmu/zn_gains.toml unless --out)")
    parser.add_argument("--plant", action="append", default=[], metavar="NAME=VALUE",
                        help="with --zn: a plant parameter other than the default, e.g. b=1")
    parser.add_argument("--reuse", metavar="FILE", default=None,
                        help="take steps 1-2 and the common PD from FILE, redo step 3 only")
    args = parser.parse_args(argv)
    if args.zn:
        try:
            pp = parse_plant(args.plant)
        except (ValueError, plant.ParameterError) as err:
            parser.error(str(err))
        base = base_from(ctl.load_tuned_gains())
        print("Ziegler-Nichols PD per case")
        entries = tune_zn(base, pp)
        print("how well Ziegler-Nichols is conditioned, with joint friction")
        cond = conditioning_table(pp, base)
        out = Path(args.out or ctl.ZN_GAINS_FILE)
        write_zn(out, entries, pp, base, cond)
        print(f"wrote {out}")
        return 0
    if args.plant:
        parser.error("--plant goes with --zn")
    args.out = args.out or str(ctl.TUNED_GAINS_FILE)
    if args.report:
        print(format_report(evaluate(Path(args.out))))
        return 0
    t0 = time.perf_counter()
    pp = plant.PlantParameters()
    Kp2, Ki2 = inner_loop_design(pp)
    margins = inner_loop_margins(pp, Kp2, Ki2)
    radii = [inner_loop_radius(pp, Kp2, Ki2, d) for d in (1, 1 + EXTRA_DELAY_STEPS)]
    print(f"step 1, inner PI: Kp2 = {Kp2:.6g} V/(N.m), Ki2 = {Ki2:.6g} V/(N.m.s); "
          f"gain margin {margins[0]:.2f} dB, phase margin {margins[1]:.1f} deg; largest pole "
          f"{radii[0]:.4f}, {radii[1]:.4f} with one step more")
    joint = ctl.JointGains(Kp_star=1.0, Kd_star=0.01, Kp2=Kp2, Ki2=Ki2, Te_scale=1.0,
                           dTe_scale=1.0, dKp_scale=1.0, dKd_scale=1.0)
    base = ctl.ControllerParameters(shoulder=joint, elbow=joint)
    p_only = {m: (spectral_radius(m, (1.0, 1.0), (0.0, 0.0), (Kp2, Kp2), (Ki2, Ki2)),
                  spectral_radius(m, (10.0, 10.0), (0.0, 0.0), (Kp2, Kp2), (Ki2, Ki2)))
              for m in (0.0, 5.0, 10.0)}
    for m, (r1, r10) in p_only.items():
        print(f"Ziegler-Nichols check, P only: {m:g} kg: spectral radius {r1:.5f} (Kp = 1), "
              f"{r10:.5f} (Kp = 10)")
    if args.reuse:
        old = ctl.load_tuned_gains(Path(args.reuse))
        pd = {c["case"]: entry_gains(c) for c in old["conventional_pd"]}
        common = entry_gains(old["common_pd"])
        print(f"steps 2 and common PD taken from {args.reuse}")
    else:
        print("step 2, conventional PD per case")
        pd = {}
        for case in CASES:
            pd[case["name"]] = tune_pd(case, base)
            print(f"    -> {np.round(pd[case['name']], 5).tolist()}")
        print("reference: one PD for all cases")
        common = tune_common_pd(base)
        print(f"    -> {np.round(common, 5).tolist()}")
    print("step 3a, fuzzy input scalings (95th percentile onto the universe ends)")
    inputs = input_scalings(base, common)
    print(f"    -> {np.round(inputs, 6).tolist()}")
    print("step 3b, fuzzy PD (fixed for all cases)")
    fz = tune_fuzzy(base, inputs)
    print(f"    -> {np.round(fz, 5).tolist()}")
    out = Path(args.out)
    # provisional file so that evaluate() reads the new values, then the final one with RMS
    write_tuned(out, (Kp2, Ki2), margins, pd, common, fz, inputs, None, p_only)  # read back
    rows = evaluate(out)
    dm = design_delay_margins(ctl.load_tuned_gains(out))
    write_tuned(out, (Kp2, Ki2), margins, pd, common, fz, inputs, rows, p_only, dm)
    print(format_report(rows))
    print(f"wrote {out} in {time.perf_counter() - t0:.0f} s")
    return 0

