"""Tune the direct force controller on the default plant; regenerate its tuned_gains.toml.

    .venv/bin/python tools/tune_controller.py             # tune, write the file (a few minutes)
    .venv/bin/python tools/tune_controller.py --report    # RMS of the values now in the file
    .venv/bin/python tools/tune_controller.py --out F     # write somewhere else
    .venv/bin/python tools/tune_controller.py --reuse F   # keep steps 1-2 of F, redo step 3

Everything runs in the monolithic loop: the plant's pure stepper (``plant_fmu/exoplant_model``)
and the controller's pure law (``controller_fmu/fuzzypd_model``) called exactly as the FMUs are
called by the master (controller output with direct feedthrough at ``t_k``, then both commit
the step), the wearer's motion from ``human_fmu/humanmotion_model``. No FMI.

The method:

1. Inner PI loop (both joints, same motors): pole placement on the exact zero-order-hold
   discretisation of the armature, ``T_L(k+1) = a T_L(k) + b U(k)`` with ``a = exp(-h RA/LA)``,
   ``b = Kt (1 - a)/RA`` (back-EMF treated as a disturbance, rejected by the integrator). With
   ``U = Kp2 e + z``, ``z+ = z + h Ki2 e`` the characteristic polynomial is
   ``z^2 - (1 + a - b Kp2) z + (a - b Kp2 + b h Ki2)``; both poles are placed at ``z = p_c``.
2. Conventional PD, re-tuned for each case (0/5/10 kg at 1/3 Hz, 1/2 and 1/6 Hz at 0 kg): the
   paper uses Ziegler-Nichols, but its ultimate-gain experiment does not exist on this plant:
   with the outer loop proportional only, the sampled loop is unstable at every gain for 5 and
   10 kg (the script prints the spectral radius). Instead: minimise the case's position RMS
   (Eq. 16, shoulder + elbow) over ``(Kp, Kd)`` of both joints (coarse grid with equal gains,
   then Nelder-Mead in log gains), subject to robust stability: the loop linearised at 12
   poses along the motion (arm at rest, holding current) stays stable with the gain vector
   scaled by 1/GM, 1 and GM, ``GM = 1.25`` the gain margin that Ziegler-Nichols' PD rule
   ``Kp = 0.8 Ku`` leaves.
3. Fuzzy PD, one design for every case. (a) Input scalings (the paper: T_e and dT_e/dt "are
   scaled to the interval"): the 95th percentile of |T_e| and |dT_e/dt| over all rows of the
   five cases, run with the common PD below, is mapped onto the end of each universe.
   (b) The dKp universe is kept as printed (Kp1 = Kp* + dKp); the dKd universe must shrink
   (Kd1 = Kd* + s_d dKd): as printed, its centre alone (0.25 s at the elbow) makes the loop
   unstable at 0 kg. Initial gains ``Kp*, Kd*`` and ``s_d`` per joint minimise the mean over
   the five cases of the same RMS, subject to the same robust stability for every gain vector
   the scheduler can produce (corners of ``[Kp*, Kp* + 10] x [Kd*, Kd* + s_d dKd_max]`` per
   joint, each scaled by 1/GM, 1, GM) at 0, 5 and 10 kg (Nelder-Mead from a robustly stable
   start found by minimising the worst spectral radius).
   Reference, not in the paper: the "common PD", one PD for every case, tuned like (b).

The robust-stability test is on frozen gains (a scheduled gain varies in time; frozen-gain
stability is the usual engineering check, not a proof). Run time: about 5 minutes on 1 core.
"""
from __future__ import annotations

import argparse
import datetime
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Sequence, Tuple

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
for _folder in ("controller_fmu", "plant_fmu", "human_fmu"):
    if str(ROOT / _folder) not in sys.path:
        sys.path.insert(0, str(ROOT / _folder))

import exoplant_model as plant                       # noqa: E402
import fuzzypd_model as ctl                          # noqa: E402
import fuzzypd_rules as rules                        # noqa: E402
import humanmotion_model as human                    # noqa: E402

H = 1.0e-3                      # communication step [s] (MODEL.md: fs = 1000 Hz)
STOP = 3.0                      # run length [s] (paper Eq. 9)
AMPLITUDE = math.pi / 3         # MODEL.md section 3
GAIN_MARGIN = 1.25              # robust-stability box, Ziegler-Nichols' PD margin (1 / 0.8)
INNER_POLE = 0.2                # double closed-loop pole of the PI loop, z-plane
POSE_PHASES = 12                # poses along the motion for the linearised check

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
             plant_params: plant.PlantParameters | None = None) -> Run:
    """Run the monolithic loop; raises ``plant.DivergenceError`` if the plant diverges.

    At ``t_k``: the plant's outputs (``T_HM`` from the state and ``q_H(t_k)``, ``T_L = Kt i``),
    the controller's ``U_k = law(inputs_k, state_k)``, then both commit ``[t_k, t_k + h]``.
    """
    pp = plant_params if plant_params is not None else plant.PlantParameters(m_load=m_load)
    stepper = plant.Stepper(pp)
    law = ctl.make_law(params)
    n = round(stop / h)
    q1, q2, dq1, dq2 = human.sinusoid(amplitude, frequency, 0.0)
    x = (q1, q2, 0.0, 0.0, 0.0, 0.0)          # MODEL.md 1: at the wearer's pose, at rest
    state = ctl.initial_state()
    out = np.empty((n + 1, 15))
    Kt = pp.Kt
    for k in range(n + 1):
        t = k * h
        q1, q2, dq1, dq2 = human.sinusoid(amplitude, frequency, t)
        _, THM = plant.interaction(pp, (x[0], x[1]), (q1, q2))
        TL = (Kt * x[4], Kt * x[5])
        ev = law.evaluate(state, THM, TL)
        out[k] = (t, q1, q2, x[0], x[1], THM[0], THM[1], TL[0], TL[1], ev.U[0], ev.U[1],
                  ev.Kp1[0], ev.Kp1[1], ev.Kd1[0], ev.Kd1[1])
        if k == n:
            break
        state = law.commit(state, ev, THM, h)
        x = stepper.step(x, (ev.U[0], ev.U[1], q1, q2, dq1, dq2), h)
    return Run(out[:, 0], out[:, 1:3], out[:, 3:5], out[:, 5:7], out[:, 7:9], out[:, 9:11],
               out[:, 11:13], out[:, 13:15], state)


def rms_cost(params: ctl.ControllerParameters, case: dict) -> float:
    """Sum over both joints of the position RMS (Eq. 16) [rad]; inf if the plant diverges."""
    try:
        run = simulate(params, case["m_load"], case["frequency"])
    except plant.DivergenceError:
        return math.inf
    return float(run.rms_position.sum())


# --------------------------------------------------------------------------------------
# Step 1: inner PI loop by pole placement
# --------------------------------------------------------------------------------------

def inner_loop_design(pp: plant.PlantParameters, pole: float = INNER_POLE, h: float = H):
    """``(Kp2, Ki2)`` placing both poles of the sampled PI current loop at ``z = pole``."""
    a = math.exp(-h * pp.RA / pp.LA)
    b = pp.Kt * (1.0 - a) / pp.RA
    Kp2 = (1.0 + a - 2.0 * pole) / b
    Ki2 = (pole * pole - a + b * Kp2) / (b * h)
    return Kp2, Ki2


def inner_loop_margins(pp: plant.PlantParameters, Kp2: float, Ki2: float, h: float = H):
    """Gain margin [dB] and phase margin [deg] of the sampled PI loop ``C(z) P(z)``."""
    a = math.exp(-h * pp.RA / pp.LA)
    b = pp.Kt * (1.0 - a) / pp.RA
    w = np.linspace(1e-3, math.pi, 200001)
    z = np.exp(1j * w)
    L = (Kp2 + h * Ki2 / (z - 1.0)) * b / (z - a)
    phase = np.unwrap(np.angle(L))
    k180 = np.argmin(np.abs(phase + math.pi))
    gm = -20.0 * math.log10(abs(L[k180]))
    mag = np.abs(L)
    kc = np.argmin(np.abs(mag - 1.0))
    pm = 180.0 + math.degrees(phase[kc]) if abs(mag[kc] - 1.0) < 1e-2 else math.inf
    return gm, pm


# --------------------------------------------------------------------------------------
# Linearised sampled loop (robust stability)
# --------------------------------------------------------------------------------------

class LinearLoop:
    """The closed loop linearised at one pose (arm at rest, holding current), any PD gains.

    State ``X = [q1 q2 dq1 dq2 i1 i2, z1 z2, T_HM,prev (2), D_prev (2)]``; the plant part
    ``x+ = Phi x + Gamma U`` and ``T_HM = Cs x`` come from central differences of the plant's
    own stepper and interaction; the law (Eqs. 2-7 without the limits) is assembled exactly.
    """

    def __init__(self, pp: plant.PlantParameters, pose: Tuple[float, float], h: float = H):
        self.h = h
        stepper = plant.Stepper(pp)
        G = plant.gravity(pp, *pose)
        x0 = np.array([pose[0], pose[1], 0.0, 0.0, G[0] / pp.Kt, G[1] / pp.Kt])
        u0 = np.array(G) * pp.RA / pp.Kt

        def step(x, u):
            return np.array(stepper.step(tuple(x), (u[0], u[1], pose[0], pose[1], 0.0, 0.0), h))

        def thm(x):
            return np.array(plant.interaction(pp, (x[0], x[1]), pose)[1])

        self.Phi = np.zeros((6, 6))
        self.Cs = np.zeros((2, 6))
        for j in range(6):
            d = np.zeros(6)
            d[j] = 1e-6 * max(1.0, abs(x0[j]))
            self.Phi[:, j] = (step(x0 + d, u0) - step(x0 - d, u0)) / (2 * d[j])
            self.Cs[:, j] = (thm(x0 + d) - thm(x0 - d)) / (2 * d[j])
        self.Gamma = np.zeros((6, 2))
        for j in range(2):
            d = np.zeros(2)
            d[j] = 1e-4
            self.Gamma[:, j] = (step(x0, u0 + d) - step(x0, u0 - d)) / (2e-4)
        self.CL = np.zeros((2, 6))
        self.CL[0, 4] = self.CL[1, 5] = pp.Kt

    def matrix(self, Kp, Kd, Kp2, Ki2, T_f: float = 0.0) -> np.ndarray:
        """Closed-loop transition matrix for per-joint gain pairs (shoulder, elbow)."""
        h = self.h
        aD, bD = 1.0 / (T_f + h), T_f / (T_f + h)
        Kp, Kd, Kp2, Ki2 = (np.diag(np.asarray(g, float)) for g in (Kp, Kd, Kp2, Ki2))
        I2 = np.eye(2)
        Tx = Kp @ self.Cs + aD * Kd @ self.Cs - self.CL        # T_i = Tx x + Tsp sp + TDp Dp
        Tsp = -aD * Kd
        TDp = bD * Kd
        A = np.zeros((12, 12))
        G = self.Gamma
        A[0:6, 0:6] = self.Phi + G @ Kp2 @ Tx
        A[0:6, 6:8] = G
        A[0:6, 8:10] = G @ Kp2 @ Tsp
        A[0:6, 10:12] = G @ Kp2 @ TDp
        A[6:8, 0:6] = h * Ki2 @ Tx
        A[6:8, 6:8] = I2
        A[6:8, 8:10] = h * Ki2 @ Tsp
        A[6:8, 10:12] = h * Ki2 @ TDp
        A[8:10, 0:6] = self.Cs
        A[10:12, 0:6] = aD * self.Cs
        A[10:12, 8:10] = -aD * I2
        A[10:12, 10:12] = bD * I2
        return A


def poses(amplitude: float = AMPLITUDE, n: int = POSE_PHASES) -> List[Tuple[float, float]]:
    """Poses of the paper's motion at ``n`` phases of one period (frequency-independent)."""
    return [(amplitude * math.sin(phi), amplitude * abs(math.sin(phi)))
            for phi in np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)]


_LOOPS: Dict[float, List[LinearLoop]] = {}


def linear_loops(m_load: float) -> List[LinearLoop]:
    if m_load not in _LOOPS:
        pp = plant.PlantParameters(m_load=m_load)
        _LOOPS[m_load] = [LinearLoop(pp, q) for q in poses()]
    return _LOOPS[m_load]


def spectral_radius(m_load: float, Kp, Kd, Kp2, Ki2, T_f: float = 0.0) -> float:
    """Largest |eigenvalue| over the poses of the motion, gains frozen."""
    return max(float(np.max(np.abs(np.linalg.eigvals(loop.matrix(Kp, Kd, Kp2, Ki2, T_f)))))
               for loop in linear_loops(m_load))


def robust_radius(m_load: float, box: Sequence[Tuple[float, float]], Kp2, Ki2,
                  margin: float = GAIN_MARGIN) -> float:
    """Worst spectral radius over the corners of a gain box, each scaled by 1/GM, 1 and GM.

    ``box = ((Kp_s lo, hi), (Kd_s lo, hi), (Kp_e lo, hi), (Kd_e lo, hi))``: the gains the
    controller can use (a point for a PD, lo = hi). Every corner is a gain vector the fuzzy
    scheduler can produce; the gain margin scales the whole vector (all four gains), as a loop
    gain uncertainty does.
    """
    corners = {(a, b, c, d) for a in box[0] for b in box[1] for c in box[2] for d in box[3]}
    worst = 0.0
    for kps, kds, kpe, kde in corners:
        for s in (1.0 / margin, 1.0, margin):
            worst = max(worst, spectral_radius(m_load, (s * kps, s * kpe), (s * kds, s * kde),
                                               Kp2, Ki2))
    return worst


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


def _pi(base):
    return (base.shoulder.Kp2, base.elbow.Kp2), (base.shoulder.Ki2, base.elbow.Ki2)


def _point(g):
    return [(g[0], g[0]), (g[1], g[1]), (g[2], g[2]), (g[3], g[3])]


def _grid_starts(cost, log, label, keep: int = 2):
    """The ``keep`` best equal-gain points ``(Kp, Kd, Kp, Kd)`` of a coarse grid."""
    scored = []
    for kp in (2.0, 5.0, 10.0, 20.0, 40.0, 80.0):
        for kd in (0.01, 0.02, 0.04, 0.1, 0.2):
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


def tune_pd(case: dict, base: ctl.ControllerParameters, iterations: int = 160, log=print):
    """Step 2 for one case: the robustly stable PD gains with the least position RMS."""
    Kp2, Ki2 = _pi(base)
    m = case["m_load"]

    def cost(g):
        if min(g) <= 0.0:
            return 1e3
        radius = robust_radius(m, _point(g), Kp2, Ki2)
        if radius >= 1.0:
            return 1e2 * (1.0 + radius)
        return rms_cost(pd_params(base, g), case)

    return _best_of(cost, _grid_starts(cost, log, case["name"]), iterations, log)


def tune_common_pd(base: ctl.ControllerParameters, iterations: int = 160, log=print):
    """Reference (not in the paper): one PD for every case, same cost and constraint as step 3."""
    Kp2, Ki2 = _pi(base)

    def cost(g):
        if min(g) <= 0.0:
            return 1e3
        radius = max(robust_radius(m, _point(g), Kp2, Ki2) for m in (0.0, 5.0, 10.0))
        if radius >= 1.0:
            return 1e2 * (1.0 + radius)
        p = pd_params(base, g)
        return float(np.mean([rms_cost(p, c) for c in CASES]))

    return _best_of(cost, _grid_starts(cost, log, "common PD"), iterations, log)


def tune_fuzzy(base: ctl.ControllerParameters, inputs: Sequence[float], iterations: int = 300,
               log=print):
    """Step 3b: one set of fuzzy initial gains and dKd scalings for every case.

    ``dKp_scale = 1`` (Table 1's dKp universe as printed). First a robustly stable start:
    Nelder-Mead on the worst spectral radius from the best of a small grid; then Nelder-Mead
    on the mean RMS over ``(Kp*, Kd*) x 2, dKd_scale x 2``.
    """
    Kp2, Ki2 = _pi(base)

    def full(v):
        g = np.exp(v)
        return [g[0], g[1], g[2], g[3], 1.0, min(g[4], 1.0), 1.0, min(g[5], 1.0)]

    def radius(v):
        box = fuzzy_box(full(v))
        return max(robust_radius(m, box, Kp2, Ki2) for m in (0.0, 5.0, 10.0))

    def cost(v):
        r = radius(v)
        if r >= 1.0:
            return 1e2 * (1.0 + r)
        p = fuzzy_params(base, full(v), inputs)
        return float(np.mean([rms_cost(p, c) for c in CASES]))

    grid = [np.log([kps, kds, kpe, kde, 0.02, 0.02])
            for kps, kpe in ((2.0, 8.0), (5.0, 10.0), (10.0, 15.0), (5.0, 5.0))
            for kds, kde in ((0.04, 0.03), (0.03, 0.02), (0.06, 0.04))]
    x0 = min(grid, key=radius)
    if radius(x0) >= 1.0:
        from scipy.optimize import minimize
        x0 = minimize(radius, x0, method="Nelder-Mead", options=dict(maxfev=150)).x
    log(f"  robustly stable start {np.round(full(x0), 5).tolist()}, worst radius "
        f"{radius(x0):.5f}, cost {cost(x0):.6g}")
    x = _nelder_mead(cost, x0, [0.3] * 4 + [0.7] * 2, iterations, log)
    return tuple(float(v) for v in full(x))


# --------------------------------------------------------------------------------------
# Report and the tuned-gains file
# --------------------------------------------------------------------------------------

def evaluate(tuned_path: Path | None = None) -> List[dict]:
    """RMS per case: the PD re-tuned for it, the common PD (reference) and the fuzzy PD."""
    tuned = ctl.load_tuned_gains(tuned_path)
    base = _base_from(tuned)
    common = tuned.get("common_pd")
    rows = []
    for case in CASES:
        entry = next(c for c in tuned["conventional_pd"]
                     if abs(c["m_load"] - case["m_load"]) < 1e-9
                     and abs(c["frequency"] - case["frequency"]) < 1e-9)
        setups = [("pd", pd_params(base, _gains(entry))),
                  ("fuzzy", ctl.ControllerParameters.from_flat({"fuzzy": True}, base))]
        if common is not None:
            setups.append(("common", pd_params(base, _gains(common))))
        row = dict(case=case)
        for label, p in setups:
            run = simulate(p, case["m_load"], case["frequency"])
            row[label] = dict(rms_position=run.rms_position.tolist(),
                              rms_torque=run.rms_torque.tolist(),
                              saturation_count=list(run.state.saturation_count))
        rows.append(row)
    return rows


def _gains(entry: dict) -> Tuple[float, float, float, float]:
    return (entry["shoulder"]["Kp"], entry["shoulder"]["Kd"], entry["elbow"]["Kp"],
            entry["elbow"]["Kd"])


def _base_from(tuned: dict) -> ctl.ControllerParameters:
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
    return "\n".join(lines)


def _f(v: float) -> str:
    return repr(float(v))


def _vec(v) -> str:
    return "[{!r}, {!r}]".format(*(float(x) for x in v))


def write_tuned(path: Path, pi: Tuple[float, float], margins, pd: Dict[str, Tuple[float, ...]],
                common: Tuple[float, ...], fz: Tuple[float, ...], inputs: Sequence[float],
                rows: List[dict] | None,
                p_only: Dict[float, Tuple[float, float]]) -> None:
    doc = __doc__.split("\n\n", 3)[3]           # the method, from this script's docstring
    doc = "\n".join(("# " + ln.rstrip()).rstrip() for ln in doc.strip().splitlines())
    lines = [
        "# Tuned gains of the FuzzyPDController: the single home of these values.",
        "# Generated by tools/tune_controller.py (do not edit by hand; rerun the script):",
        "#     .venv/bin/python tools/tune_controller.py",
        f"# on {datetime.date.today().isoformat()}, default plant (plant_fmu "
        "exoplant_model.PlantParameters),",
        f"# h = {H * 1e3:g} ms, A = pi/3, {STOP:g} s, monolithic loop (no FMI).",
        "#",
        "# How they were found (tools/tune_controller.py, controller_fmu/README.md \"Tuning\"):",
        "#",
        doc,
        "#",
        "# Ziegler-Nichols check, outer loop proportional only (equal gains, Kd = 0): worst",
        "# spectral radius of the linearised loop over the poses, Kp = 1 and 10:",
    ]
    for m, (r1, r10) in p_only.items():
        lines.append(f"#     {m:g} kg: {r1:.5f}, {r10:.5f}  (> 1 = unstable)")
    lines += [
        "",
        "[method]",
        f"communication_step = {_f(H)}",
        f"inner_pole = {_f(INNER_POLE)}",
        f"gain_margin = {_f(GAIN_MARGIN)}",
        f"pose_phases = {POSE_PHASES}",
        f"universe_points = {rules.UNIVERSE_POINTS}",
        "",
    ]
    for j in ctl.JOINTS:
        lines += [f"[inner_loop.{j}]   # step 1: double pole at z = {INNER_POLE:g}; gain margin "
                  f"{margins[0]:.2f} dB, phase margin {margins[1]:.1f} deg",
                  f"Kp2 = {_f(pi[0])}", f"Ki2 = {_f(pi[1])}", ""]
    for k, j in enumerate(ctl.JOINTS):
        lines += [f"[fuzzy_pd.{j}]   # step 3: fixed for every case",
                  f"Kp_star = {_f(fz[2 * k])}", f"Kd_star = {_f(fz[2 * k + 1])}",
                  f"Te_scale = {_f(inputs[2 * k])}", f"dTe_scale = {_f(inputs[2 * k + 1])}",
                  f"dKp_scale = {_f(fz[4 + 2 * k])}", f"dKd_scale = {_f(fz[5 + 2 * k])}", ""]
    lines += ["[common_pd]   # reference, not in the paper: one PD for every case (as step 3)",
              f"shoulder = {{ Kp = {_f(common[0])}, Kd = {_f(common[1])} }}",
              f"elbow = {{ Kp = {_f(common[2])}, Kd = {_f(common[3])} }}", ""]
    for k, case in enumerate(CASES):
        g = pd[case["name"]]
        lines += [
            "[[conventional_pd]]   # step 2: re-tuned for this case",
            f'case = "{case["name"]}"',
            f"m_load = {_f(case['m_load'])}",
            f"frequency = {_f(case['frequency'])}",
            f"shoulder = {{ Kp = {_f(g[0])}, Kd = {_f(g[1])} }}",
            f"elbow = {{ Kp = {_f(g[2])}, Kd = {_f(g[3])} }}",
        ]
        if rows is not None:
            r = rows[k]
            lines += [
                "[conventional_pd.rms]   # (shoulder, elbow) from these values, by the script",
                f"position_pd = {_vec(r['pd']['rms_position'])}",
                f"position_fuzzy = {_vec(r['fuzzy']['rms_position'])}",
                f"position_common_pd = {_vec(r['common']['rms_position'])}",
                f"torque_pd = {_vec(r['pd']['rms_torque'])}",
                f"torque_fuzzy = {_vec(r['fuzzy']['rms_torque'])}",
                f"torque_common_pd = {_vec(r['common']['rms_torque'])}",
            ]
        lines.append("")
    path.write_text("\n".join(lines))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--report", action="store_true",
                        help="only print the RMS table of the values in the file")
    parser.add_argument("--out", default=str(ctl.TUNED_GAINS_FILE), help="file to write")
    parser.add_argument("--reuse", metavar="FILE", default=None,
                        help="take steps 1-2 and the common PD from FILE, redo step 3 only")
    args = parser.parse_args(argv)
    if args.report:
        print(format_report(evaluate(Path(args.out))))
        return 0
    t0 = time.perf_counter()
    pp = plant.PlantParameters()
    Kp2, Ki2 = inner_loop_design(pp)
    margins = inner_loop_margins(pp, Kp2, Ki2)
    print(f"step 1, inner PI: Kp2 = {Kp2:.6g} V/(N.m), Ki2 = {Ki2:.6g} V/(N.m.s); "
          f"gain margin {margins[0]:.2f} dB, phase margin {margins[1]:.1f} deg")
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
        pd = {c["case"]: _gains(c) for c in old["conventional_pd"]}
        common = _gains(old["common_pd"])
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
    write_tuned(out, (Kp2, Ki2), margins, pd, common, fz, inputs, rows, p_only)
    print(format_report(rows))
    print(f"wrote {out} in {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
