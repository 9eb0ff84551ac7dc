"""Pure model of the controller stand-in: conventional PD outer loop, PI inner loop (no FMI).

It implements the controller contract of docs/MODEL.md section 4 with the laws of section 2 and
``ΔKp = ΔKd = 0`` (no fuzzy scheduling), per joint ``j``:

    (S1)  dT_HM = (T_HM - T_HM_prev) / h_prev      (0 at the first sample)
    (S2)  T_u   = Kp_star T_HM + Kd_star dT_HM       (working sign, docs/MODEL.md section 2)
    (S3)  T_i   = T_u - T_L
    (S4)  U     = sat(Kp2 T_i + Ki2 I, ±U_max)
    (S5)  I    += T_i h   unless U is saturated and T_i pushes further into saturation

``output`` is (S1)-(S4) at the current communication point (direct feedthrough from T_HM
and T_L); ``advance`` commits the step ``h`` (S5 and the previous T_HM). The module name is
unique on purpose: all pythonfmu FMUs of one process share one interpreter.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Tuple

__all__ = ["StandInParameters", "initial_state", "output", "advance"]


@dataclass(frozen=True)
class StandInParameters:
    """Gains per joint (shoulder, elbow); the starting point of docs/MODEL.md section 2."""

    Kp_star: Tuple[float, float] = (30.0, 9.0)      # 1 (N.m/N.m)
    Kd_star: Tuple[float, float] = (0.4, 0.1)       # s
    Kp2: float = 0.2                                 # V/(N.m)
    Ki2: float = 20.0                                # V/(N.m.s)
    U_max: float = 48.0                              # V


def initial_state():
    """``(T_HM_prev, I, h_prev)``: nothing seen yet."""
    return ((0.0, 0.0), (0.0, 0.0), 0.0)


def _law(p: StandInParameters, state, THM, TL):
    THM_prev, I, h_prev = state
    U, Ti = [0.0, 0.0], [0.0, 0.0]
    for j in range(2):
        dT = (THM[j] - THM_prev[j]) / h_prev if h_prev > 0.0 else 0.0       # S1
        Tu = p.Kp_star[j] * THM[j] + p.Kd_star[j] * dT                      # S2
        Ti[j] = Tu - TL[j]                                                   # S3
        u = p.Kp2 * Ti[j] + p.Ki2 * I[j]                                     # S4
        U[j] = max(-p.U_max, min(p.U_max, u))
    return U, Ti


def output(p: StandInParameters, state, THM, TL):
    """Eqs. S1-S4: the voltages ``(U_shoulder, U_elbow)`` at the current point."""
    U, _ = _law(p, state, THM, TL)
    return U[0], U[1]


def advance(p: StandInParameters, state, THM, TL, h: float):
    """Eq. S5: the state after a step ``h`` taken with inputs ``THM``, ``TL``."""
    U, Ti = _law(p, state, THM, TL)
    I = list(state[1])
    for j in range(2):
        saturated = abs(U[j]) >= p.U_max and U[j] * Ti[j] > 0.0
        if not saturated:
            I[j] += Ti[j] * h
    return ((float(THM[0]), float(THM[1])), (I[0], I[1]), float(h))
