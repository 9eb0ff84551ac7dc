"""The method:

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

import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Dict, List, Sequence, Tuple

import numpy as np

from controller_fmu import fuzzypd_model as ctl
from controller_fmu import fuzzypd_rules as rules
from cosim.exo.monolithic import FuzzyPDLaw, closed_loop
from human_fmu import humanmotion_model as human
from plant_fmu import exoplant_model as plant

from .linear import (AMPLITUDE, H, STOP, conditioning, plant_of, poses, robust_radius,
                     ultimate_gain, zn_pd)

__all__ = ["CASES", "CONDITIONING_B", "Run", "simulate", "rms_cost", "oscillation_experiment",
           "pd_params", "fuzzy_params", "input_scalings", "fuzzy_box", "output_reach",
           "reachable_box", "pi_gains", "point_box", "tune_pd", "tune_common_pd", "tune_fuzzy",
           "evaluate", "entry_gains", "base_from", "format_report", "stable_output_scale",
           "tune_zn", "conditioning_table"]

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
