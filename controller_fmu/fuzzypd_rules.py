"""Fuzzy gain scheduler of the outer loop: the scikit-fuzzy definition and its exact fast path.

Equation numbers are those of ``controller_fmu/README.md`` (docs/MODEL.md section 2, paper
section 3.2, Eqs. 14-15 and Table 1). No FMI in here.

Two implementations of one Mamdani system per joint:

* :func:`build_control_system` defines it with ``skfuzzy.control`` (Antecedent, Consequent,
  Rule), the form engineers recognise, and is the reference. Its ``compute`` costs about 10 ms.
* :func:`make_fast_inference` returns a scalar closure that gives the same number (to
  rounding, below 1e-12; the tests require 1e-9) in a few microseconds. It uses that the
  sets form a partition of unity (at most 4 rules fire) and computes skfuzzy's centroid in
  closed form, including skfuzzy's discretisation of the output universe (README Eqs. F6-F9).

The resolution of every universe is :data:`UNIVERSE_POINTS`, used by both.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Dict, Tuple

__all__ = [
    "TERMS", "TABLE_1", "DELTA_KP_RULES", "DELTA_KD_RULES", "UNIVERSE_POINTS",
    "FuzzySpec", "SHOULDER_FUZZY", "ELBOW_FUZZY", "FUZZY_SPECS",
    "build_control_system", "make_fast_inference", "continuous_centroid",
]

#: Linguistic terms of every variable, from the most negative to the most positive set.
TERMS: Tuple[str, ...] = ("NM", "NS", "ZO", "PS", "PM")

#: Table 1 of the paper as decoded in docs/MODEL.md section 2 (rows dT_e, columns T_e, cells
#: dKp / dKd). The dKd line of row PM, lost in print, repeats row PS (docs/MODEL.md).
TABLE_1 = """
dT_e \\ T_e | NM      | NS      | ZO      | PS      | PM
NM          | NM / NM | NM / NS | NS / ZO | ZO / PS | PS / PM
NS          | NM / NM | NS / NS | ZO / ZO | PS / PS | PM / PM
ZO          | NM / NM | NS / NS | ZO / ZO | PS / PS | PM / PM
PS          | NM / NS | NS / ZO | ZO / PS | PS / PM | PM / PM
PM          | NS / NS | ZO / ZO | PS / PS | PM / PM | PM / PM
"""


def _parse_table(text: str) -> Tuple[Tuple[Tuple[int, ...], ...], Tuple[Tuple[int, ...], ...]]:
    """Table 1 as two 5x5 tuples of term indices, ``[row dT_e][column T_e]``."""
    lines = [ln for ln in text.strip().splitlines()]
    header = [c.strip() for c in lines[0].split("|")[1:]]
    assert tuple(header) == TERMS, header
    kp, kd = [], []
    for row, line in zip(TERMS, lines[1:]):
        cells = [c.strip() for c in line.split("|")]
        assert cells[0] == row, (cells[0], row)
        pairs = [tuple(TERMS.index(s.strip()) for s in c.split("/")) for c in cells[1:]]
        kp.append(tuple(p[0] for p in pairs))
        kd.append(tuple(p[1] for p in pairs))
    assert len(kp) == 5
    return tuple(kp), tuple(kd)


#: ``DELTA_KP_RULES[j][i]``: index of the dKp term concluded by the rule
#: ``dT_e is TERMS[j] and T_e is TERMS[i]`` (the same for dKd).
DELTA_KP_RULES, DELTA_KD_RULES = _parse_table(TABLE_1)

#: Points of every discretised universe (inputs and outputs), ``numpy.linspace(lo, hi, N)``.
#: ``(N - 1)`` is a multiple of 8 so that the set peaks and the midpoints between them are
#: grid points (README "Fast path", condition of Eq. F8).
UNIVERSE_POINTS = 201


@dataclass(frozen=True)
class FuzzySpec:
    """Universes ``(lo, hi)`` of one joint's fuzzy system (docs/MODEL.md section 2, paper 3.2).

    ``T_e`` [N.m] and ``dT_e`` [N.m/s] are the inputs, ``dKp`` [1] and ``dKd`` [s] the outputs.
    """

    joint: str
    T_e: Tuple[float, float]
    dT_e: Tuple[float, float]
    dKp: Tuple[float, float]
    dKd: Tuple[float, float]


SHOULDER_FUZZY = FuzzySpec("shoulder", T_e=(-5.0, 5.0), dT_e=(-3.0, 3.0),
                           dKp=(0.0, 10.0), dKd=(0.0, 0.2))
ELBOW_FUZZY = FuzzySpec("elbow", T_e=(-2.0, 2.0), dT_e=(-1.0, 1.0),
                        dKp=(0.0, 10.0), dKd=(0.0, 0.5))
FUZZY_SPECS: Dict[str, FuzzySpec] = {"shoulder": SHOULDER_FUZZY, "elbow": ELBOW_FUZZY}


def _check_points(n: int) -> int:
    if n < 9 or (n - 1) % 8:
        raise ValueError(f"universe resolution {n} points: (points - 1) must be a positive "
                         f"multiple of 8 so that set peaks and midpoints are grid points")
    return n


# --------------------------------------------------------------------------------------
# Reference: scikit-fuzzy's own control system.
# --------------------------------------------------------------------------------------

def build_control_system(spec: FuzzySpec, points: int = UNIVERSE_POINTS):
    """The joint's Mamdani system in ``skfuzzy.control`` (README section 2).

    Five evenly spaced triangular sets per variable (``automf``: peaks at ``lo + k (hi-lo)/4``,
    feet at the neighbouring peaks, so the end sets are half triangles on the universe). AND is
    ``np.fmin``, accumulation ``np.fmax``, defuzzification ``'centroid'``. Inputs outside a
    universe are clipped by ``ControlSystemSimulation(clip_to_bounds=True)``: the end sets are
    "open". Returns ``(ControlSystem, variables)`` with ``variables`` keyed by label.
    """
    import numpy as np
    from skfuzzy import control as ctrl

    _check_points(points)
    T_e = ctrl.Antecedent(np.linspace(*spec.T_e, points), "T_e")
    dT_e = ctrl.Antecedent(np.linspace(*spec.dT_e, points), "dT_e")
    dKp = ctrl.Consequent(np.linspace(*spec.dKp, points), "delta_Kp", defuzzify_method="centroid")
    dKd = ctrl.Consequent(np.linspace(*spec.dKd, points), "delta_Kd", defuzzify_method="centroid")
    for var in (T_e, dT_e, dKp, dKd):
        var.automf(names=list(TERMS))
    rules = [ctrl.Rule(T_e[TERMS[i]] & dT_e[TERMS[j]],
                       (dKp[TERMS[DELTA_KP_RULES[j][i]]], dKd[TERMS[DELTA_KD_RULES[j][i]]]),
                       label=f"dTe_{TERMS[j]}_Te_{TERMS[i]}")
             for j in range(5) for i in range(5)]
    system = ctrl.ControlSystem(rules)
    return system, {"T_e": T_e, "dT_e": dT_e, "delta_Kp": dKp, "delta_Kd": dKd}


# --------------------------------------------------------------------------------------
# Fast path: the same inference in closed form (README Eqs. F6-F9).
# --------------------------------------------------------------------------------------

def _make_centroid(lo: float, hi: float, points: int) -> Callable:
    """Centroid of ``max_k min(c_k, mu_k(x))`` exactly as skfuzzy computes it (Eqs. F6-F9).

    On segment ``k`` between peaks ``m_k`` and ``m_{k+1}`` (``x = m_k + s t``, ``t`` in [0, 1])
    only sets ``k`` and ``k+1`` are non-zero: ``g(t) = max(min(a, 1-t), min(b, t))`` with
    ``a = c_k, b = c_{k+1}``. Its area and first moment are closed forms (Eq. F7, using
    ``max(p, q) = p + q - min(p, q)``). skfuzzy integrates the linear interpolant of ``g`` over
    its universe grid plus the points where each set crosses its own cut; that interpolant
    misses exactly one kink per segment (Eq. F8), whose chord adds a small triangle (Eq. F9).
    """
    s = (hi - lo) / 4.0
    M = (points - 1) // 4              # grid intervals per segment (even, see _check_points)
    inv_M = 1.0 / M
    floor = math.floor
    peaks = tuple(lo + k * s for k in range(4))

    def centroid(c0: float, c1: float, c2: float, c3: float, c4: float) -> float:
        cuts = (c0, c1, c2, c3, c4)
        area = 0.0
        moment = 0.0
        for k in range(4):
            a = cuts[k]
            b = cuts[k + 1]
            if a == 0.0 and b == 0.0:
                continue
            h = a if a < b else b
            if h > 0.5:
                h = 0.5
            tent = h - h * h                                  # area of min(a, b, t, 1 - t)
            ra = 1.0 - a
            A = a - 0.5 * a * a + b - 0.5 * b * b - tent      # Eq. F7, area in t
            T = (1.0 - ra * ra * ra) / 6.0 + 0.5 * b - b * b * b / 6.0 - 0.5 * tent  # moment
            # Eq. F8: the kink of g that skfuzzy's sample points miss, t* in (0, 1/2) or (1/2, 1)
            if a <= b:
                if 0.0 < a < 0.5:                             # plateau a meets rising edge t
                    ts = a
                    j = floor(ts * M)
                    tL = j * inv_M
                    tR = (j + 1) * inv_M
                    if tR > b:                                # b is a sample (cut crossing)
                        tR = b
                    dA = 0.5 * (ts - tL) * (tR - ts)          # Eq. F9
                    A += dA
                    T += dA * (tL + ts + tR) / 3.0
            elif 0.0 < b < 0.5:                               # falling edge 1-t meets plateau b
                ts = 1.0 - b
                j = floor(ts * M)
                tL = j * inv_M
                tR = (j + 1) * inv_M
                if tL < ra:                                   # 1 - a is a sample (cut crossing)
                    tL = ra
                dA = 0.5 * (ts - tL) * (tR - ts)              # Eq. F9
                A += dA
                T += dA * (tL + ts + tR) / 3.0
            area += A
            moment += peaks[k] * A + s * T
        return moment / area

    return centroid


def make_fast_inference(spec: FuzzySpec, points: int = UNIVERSE_POINTS) -> Callable:
    """Return ``infer(T_e, dT_e) -> (dKp, dKd, saturated)`` for one joint (Eqs. F1-F9).

    ``saturated`` is True when ``T_e`` or ``dT_e`` lay outside its universe and was clipped
    to it (Eq. F1, the same clip as skfuzzy's ``clip_to_bounds``). Inputs must be finite
    (the caller checks). Equal to skfuzzy's ``ControlSystemSimulation.compute`` on the
    system of :func:`build_control_system` with the same ``points`` (tests: 1e-9).
    """
    _check_points(points)
    e_lo, e_hi = spec.T_e
    d_lo, d_hi = spec.dT_e
    inv_e = 4.0 / (e_hi - e_lo)
    inv_d = 4.0 / (d_hi - d_lo)
    kp_rules = DELTA_KP_RULES
    kd_rules = DELTA_KD_RULES
    centroid_kp = _make_centroid(*spec.dKp, points)
    centroid_kd = _make_centroid(*spec.dKd, points)

    def infer(T_e: float, dT_e: float):
        saturated = False
        if T_e < e_lo:
            T_e, saturated = e_lo, True
        elif T_e > e_hi:
            T_e, saturated = e_hi, True
        if dT_e < d_lo:
            dT_e, saturated = d_lo, True
        elif dT_e > d_hi:
            dT_e, saturated = d_hi, True
        # Eq. F2: memberships of a partition of unity, sets i, i+1 and j, j+1 only
        p = (T_e - e_lo) * inv_e
        i = int(p)
        if i > 3:
            i = 3
        u = p - i
        q = (dT_e - d_lo) * inv_d
        j = int(q)
        if j > 3:
            j = 3
        v = q - j
        nu, nv = 1.0 - u, 1.0 - v
        # Eq. F3: firing strength (AND = min) of the four rules that can fire
        w00 = nu if nu < nv else nv        # T_e is set i,   dT_e is set j
        w10 = u if u < nv else nv          # T_e is set i+1, dT_e is set j
        w01 = nu if nu < v else v          # T_e is set i,   dT_e is set j+1
        w11 = u if u < v else v            # T_e is set i+1, dT_e is set j+1
        # Eq. F4: cut of each output set = max over the rules that conclude it
        ckp = [0.0, 0.0, 0.0, 0.0, 0.0]
        ckd = [0.0, 0.0, 0.0, 0.0, 0.0]
        rj, rj1 = kp_rules[j], kp_rules[j + 1]
        for t, w in ((rj[i], w00), (rj[i + 1], w10), (rj1[i], w01), (rj1[i + 1], w11)):
            if w > ckp[t]:
                ckp[t] = w
        rj, rj1 = kd_rules[j], kd_rules[j + 1]
        for t, w in ((rj[i], w00), (rj[i + 1], w10), (rj1[i], w01), (rj1[i + 1], w11)):
            if w > ckd[t]:
                ckd[t] = w
        return centroid_kp(*ckp), centroid_kd(*ckd), saturated

    return infer


def continuous_centroid(spec_out: Tuple[float, float], cuts) -> float:
    """Centroid of the aggregated output on the *continuous* universe (Eq. F7 without F9).

    Not used by the controller: it measures how far skfuzzy's discretisation
    (:data:`UNIVERSE_POINTS`) moves the answer from the ideal Mamdani centroid (README).
    """
    lo, hi = spec_out
    s = (hi - lo) / 4.0
    area = moment = 0.0
    for k in range(4):
        a, b = cuts[k], cuts[k + 1]
        h = min(a, b, 0.5)
        tent = h - h * h
        A = a - 0.5 * a * a + b - 0.5 * b * b - tent
        T = (1.0 - (1.0 - a) ** 3) / 6.0 + 0.5 * b - b ** 3 / 6.0 - 0.5 * tent
        area += A
        moment += (lo + k * s) * A + s * T
    return moment / area
