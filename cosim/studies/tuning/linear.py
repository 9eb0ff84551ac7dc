"""The tuning's linear analysis: the controller's loop, with its step of computation delay,
linearised and sampled (the method's step 1 and its robust-stability test; the package
docstring, :mod:`cosim.studies.tuning`, gives the method).

* the inner PI torque loop on the exact zero-order-hold armature (margins, the design by two
  specifications, the largest pole);
* :class:`LinearLoop`: the whole loop linearised at a pose of the motion, its spectral radius
  over a box of gains (robust stability, with the gain margin and one step more of delay), the
  delay margin;
* Ziegler-Nichols on the linearised loop: the ultimate gain and period, growth rates and
  damping (how well the experiment is conditioned), the classic PD rule; the scale of the
  fuzzy outputs that keeps every reachable gain robustly stable is the design's
  (:func:`cosim.studies.tuning.design.stable_output_scale`).

No simulation here (:mod:`cosim.studies.tuning.design` has those).
"""
from __future__ import annotations

import math
from typing import Dict, List, Sequence, Tuple

import numpy as np

from plant_fmu import exoplant_model as plant

__all__ = ["H", "STOP", "AMPLITUDE", "GAIN_MARGIN", "EXTRA_DELAY_STEPS", "INNER_GAIN_MARGIN_DB",
           "INNER_PHASE_MARGIN_DEG", "POSE_PHASES", "inner_loop_margins", "inner_loop_design",
           "inner_loop_radius", "LinearLoop", "poses", "plant_of", "linear_loops",
           "spectral_radius", "robust_radius", "delay_margin", "ultimate_gain", "growth_rate",
           "least_damping", "conditioning", "zn_pd"]

H = 1.0e-3                      # communication step [s] (docs/MODEL.md: fs = 1000 Hz)
STOP = 3.0                      # run length [s] (paper Eq. 9)
AMPLITUDE = math.pi / 3         # docs/MODEL.md section 3
GAIN_MARGIN = 1.25              # robust-stability box, Ziegler-Nichols' PD margin (1 / 0.8)
EXTRA_DELAY_STEPS = 1           # robust stability also with this many steps of extra delay
INNER_GAIN_MARGIN_DB = 6.0      # PI torque loop, with the controller's own step of delay
INNER_PHASE_MARGIN_DEG = 60.0
POSE_PHASES = 12                # poses along the motion for the linearised check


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


def zn_pd(Ku: float, Tu: float) -> Tuple[float, float]:
    """The classic Ziegler-Nichols PD rule: ``Kp = 0.8 Ku``, ``Kd = Kp Tu / 8``."""
    Kp = 0.8 * Ku
    return Kp, Kp * Tu / 8.0
