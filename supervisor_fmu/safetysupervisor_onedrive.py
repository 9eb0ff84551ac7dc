"""Eq. S13 of supervisor_fmu/README.md: the one-drive law, no FMI in here.

When one joint's drive is off (its motor disagrees with its armature model, S10: a dead or
runaway drive, switched off by the supervisor), the wearer carries that joint through the
cuff; the other drive can only choose how. Quasi-steadily the cuff's force is least when the
healthy joint's interaction torque is a fixed share of the dead joint's (the cuff then carries
the dead joint's load mostly as a torque, ``Tz``, instead of a force), and the dead joint
swings on the cuff's spring, braked only by its armature, unless the healthy joint damps it
through the coupling. Per sample, with ``tau_i``, ``tau_d`` the healthy and the dead joint's
interaction torques (the channel's, as the fallback law's), sampled like the controller
(computed at ``t_k``, applied from ``t_(k+1)``)::

    e_k   = tau_i,k - kappa tau_d,k                     the torque share (S13a)
    s_k   = tau_i,k - kappa_d tau_d,k                   the damping signal (S13b)
    T_u   = Kp e_k + Kd (s_k - s_(k-1)) / dt + Ki w_k   (S13c)
    w_(k+1) = w_k + dt e_k                              (S13d; no increment that pushes a
                                                         saturated command further)

and ``T_u`` through the fallback law's inner PI (Eq. S12). At the takeover the outer
integrator starts where ``T_u`` is the motor torque the drive had (``Kt i_A``), the inner one
where the armature makes that ``T_u`` at the joint's speed: no jump in the motor torque. The
gains are designed (and their robust stability shown) by ``cosim/studies/one_drive.py``.
"""
from __future__ import annotations

from typing import Tuple

__all__ = ["OneDriveLaw", "clamp", "inner_pi", "bumpless_z"]


def clamp(v: float, limit: float) -> float:
    return limit if v > limit else (-limit if v < -limit else v)


def inner_pi(p, z: float, T_u: float, i_A: float, dt: float) -> Tuple[float, float]:
    """Eq. S12's inner PI for one joint: ``(U, z_next)`` from the torque ``T_u`` asked for,
    the armature current ``i_A`` and the integrator ``z`` (conditional integration: no
    increment that pushes a saturated command further)."""
    U_max = p.U_max
    T_i = T_u - p.Kt * i_A
    v = p.Kp2_fb * T_i + z
    inc = dt * p.Ki2_fb * T_i
    if (v >= U_max and inc > 0.0) or (v <= -U_max and inc < 0.0):
        inc = 0.0
    return clamp(v, U_max), clamp(z + inc, U_max)


def bumpless_z(p, T_u: float, i_A: float, w: float) -> float:
    """The inner integrator at which the armature makes ``T_u`` at joint speed ``w``:
    ``U = RA T_u / Kt + Ke w`` (Eq. S12's start)."""
    return clamp(p.RA * T_u / p.Kt + p.Ke * w - p.Kp2_fb * (T_u - p.Kt * i_A), p.U_max)


class OneDriveLaw:
    """Eq. S13 on joint ``i`` (0 shoulder, 1 elbow), the other joint's drive off. Gains from
    the parameters ``<joint>.Kp_one``, ``Kd_one``, ``Ki_one``, ``kappa_one``,
    ``kappa_d_one`` of the healthy joint; the inner PI is the fallback law's."""

    __slots__ = ("i", "z", "w", "s_prev")

    def __init__(self, i: int):
        self.i = i
        self.z = 0.0          # the inner PI's integrator [V]
        self.w = 0.0          # the outer integral of e [N.m.s]
        self.s_prev = 0.0     # the damping signal of the previous sample [N.m]

    @staticmethod
    def gains(p, i: int) -> Tuple[float, float, float, float, float]:
        j = ("shoulder", "elbow")[i]
        return tuple(getattr(p, f"{j}_{name}_one")
                     for name in ("Kp", "Kd", "Ki", "kappa", "kappa_d"))

    def start(self, p, tau_prev: Tuple[float, float], tau: Tuple[float, float], i_A: float,
              w: float, dt: float) -> None:
        """The takeover at a sample with torques ``tau`` (those of the previous sample
        ``tau_prev``), healthy current ``i_A`` and speed ``w``: no jump in the motor torque."""
        i, d = self.i, 1 - self.i
        Kp, Kd, Ki, kappa, kappa_d = self.gains(p, i)
        self.s_prev = tau_prev[i] - kappa_d * tau_prev[d]
        e = tau[i] - kappa * tau[d]
        D = ((tau[i] - kappa_d * tau[d]) - self.s_prev) / dt if dt > 0.0 else 0.0
        held = p.Kt * i_A                        # the motor torque the drive had
        self.w = (held - Kp * e - Kd * D) / Ki if Ki > 0.0 else 0.0
        self.z = bumpless_z(p, held, i_A, w)

    def step(self, p, tau: Tuple[float, float], i_A: float, dt: float) -> float:
        """One sample: the healthy drive's voltage [V]."""
        i, d = self.i, 1 - self.i
        Kp, Kd, Ki, kappa, kappa_d = self.gains(p, i)
        e = tau[i] - kappa * tau[d]
        s = tau[i] - kappa_d * tau[d]
        D = (s - self.s_prev) / dt if dt > 0.0 else 0.0
        T_u = Kp * e + Kd * D + Ki * self.w
        U, self.z = inner_pi(p, self.z, T_u, i_A, dt)
        inc = dt * e
        if (U >= p.U_max and inc * Ki > 0.0) or (U <= -p.U_max and inc * Ki < 0.0):
            inc = 0.0                            # saturated: no windup of the outer integral
        self.w += inc
        self.s_prev = s
        return U

    def to_json(self) -> list:
        return [self.i, self.z, self.w, self.s_prev]

    @classmethod
    def from_json(cls, d) -> "OneDriveLaw":
        law = cls(int(d[0]))
        law.z, law.w, law.s_prev = float(d[1]), float(d[2]), float(d[3])
        return law
