"""The supervisor's reaction to a latched trip (README section 5) and the safe state (section 4).

:class:`Reaction` is the simplex switch: the controller, the fallback law on both drives,
the one-drive law (Eq. S13, ``safetysupervisor_onedrive``) or safe torque off;
:func:`safe_state_time` judges when a run reached the safe state.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence, Tuple

__all__ = ["MODE_CONTROLLER", "MODE_FALLBACK", "MODE_TORQUE_OFF", "MODE_ONE_DRIVE",
           "MODE_NAMES", "CHANNEL_NONE", "CHANNEL_LOAD_CELL", "CHANNEL_JOINT_SENSORS",
           "Commands", "real_outputs", "Reaction", "SAFE_FRACTION", "safe_state_time"]

try:                                    # in the package supervisor_fmu (the master)
    from .safetysupervisor_tables import (
        DQ1, DQ2, FORCE, FROZEN, FX, FY, I1, I2, MOTOR_IMPLAUSIBLE, OPPOSES, Q1, Q2, RANGE, SENSORS,
        SPEED, THM1, THM2, TIME_EPS, TORQUE, TZ, U1, Outputs, SupervisorParameters)
    from .safetysupervisor_checks import (armature_factors, canonical as _f, cell_torques,
                                          current_residuals)
    from .safetysupervisor_onedrive import OneDriveLaw, bumpless_z, inner_pi
except ImportError:                     # as the FMU's top-level module
    from safetysupervisor_tables import (
        DQ1, DQ2, FORCE, FROZEN, FX, FY, I1, I2, MOTOR_IMPLAUSIBLE, OPPOSES, Q1, Q2, RANGE, SENSORS,
        SPEED, THM1, THM2, TIME_EPS, TORQUE, TZ, U1, Outputs, SupervisorParameters)
    from safetysupervisor_checks import (armature_factors, canonical as _f, cell_torques,
                                         current_residuals)
    from safetysupervisor_onedrive import OneDriveLaw, bumpless_z, inner_pi


#: what drives the joints (the Integer output ``mode``): the controller, the supervisor's
#: fallback law, nobody (safe torque off), the one-drive law on one joint with the other's
#: drive off (Eq. S13)
MODE_CONTROLLER, MODE_FALLBACK, MODE_TORQUE_OFF, MODE_ONE_DRIVE = 0, 1, 2, 3
MODE_NAMES = {MODE_CONTROLLER: "controller", MODE_FALLBACK: "fallback",
              MODE_TORQUE_OFF: "torque_off", MODE_ONE_DRIVE: "one_drive"}
#: the interaction torque the fallback law is closed on: the cuff load cell through
#: J^T(q_M), or the joint torque sensors T_HM
CHANNEL_NONE, CHANNEL_LOAD_CELL, CHANNEL_JOINT_SENSORS = 0, 1, 2
#: the inputs each channel needs
_CELL_INPUTS = frozenset((FX, FY, TZ, Q1, Q2))
_JOINT_INPUTS = frozenset((THM1, THM2))
_CURRENTS = frozenset((I1, I2))
#: the inputs a limit check (S2-S5) implicates: the force's both components, else the
#: (shoulder, elbow) pair of which the violating joint's
_LIMITED = {FORCE: (FX, FY), TORQUE: (THM1, THM2), RANGE: (Q1, Q2), SPEED: (DQ1, DQ2)}


@dataclass(frozen=True)
class Commands:
    """What the supervisor commands the plant's drives, from the next sample on (README
    section 5): ``sto`` both drives' safe torque off, ``fallback`` both drives on the
    fallback law's voltages ``U`` (shoulder, elbow) instead of the controller's; ``mode``
    what drives the joints, ``channel`` the fallback law's measurement; ``off`` the joint (1
    shoulder, 2 elbow) whose drive alone is off (its STO set, its selector not) while the
    one-drive law drives the other, 0 none."""

    sto: float = 0.0
    fallback: float = 0.0
    U: Tuple[float, float] = (0.0, 0.0)
    mode: int = MODE_CONTROLLER
    channel: int = CHANNEL_NONE
    off: int = 0


def real_outputs(out: Outputs, cmd: Commands) -> Tuple[float, ...]:
    """The supervisor's Real outputs in the order of :data:`OUTPUTS`, from the checks'
    ``out`` and the reaction's ``cmd`` (the FMU and the monolithic loop both write these)."""
    if cmd.off:                 # one drive off, the one-drive law on the other
        sto = (1.0, 0.0) if cmd.off == 1 else (0.0, 1.0)
        return (*sto, out.tripped, out.trip_time, 1.0 - sto[0], 1.0 - sto[1], cmd.U[0],
                cmd.U[1])
    return (cmd.sto, cmd.sto, out.tripped, out.trip_time, cmd.fallback, cmd.fallback,
            cmd.U[0], cmd.U[1])


_CONTROLLER = Commands()
_TORQUE_OFF = Commands(sto=1.0, mode=MODE_TORQUE_OFF)


class Reaction:
    """The reaction to a latched trip (README section 5): a simplex architecture's switch.

    While the checks are not tripped (or only monitor, ``enforce = false``) the controller
    drives the joints. On a trip with ``safe_state = 1`` the supervisor's own fallback law
    takes both drives from the next sample on: the common PD and the controller's inner PI
    (the controller's Eqs. 2-7 with fixed gains), closed on an interaction torque the
    violation does not implicate -- the cuff load cell through ``J^T(q_M)`` unless the load
    cell or an encoder is suspect (non-finite, frozen, out of range), then the joint torque
    sensors. A motor that disagrees with its armature model (S10) has its drive switched
    off alone, and the one-drive law (Eq. S13, :class:`OneDriveLaw`) drives the other joint
    -- unless the other motor disagrees with its model at that sample too. Safe torque off
    on both instead (``safe_state = 0``, or where no law can run): both motors implausible,
    a suspect current sensor, both channels suspect, or, once a law drives, a non-finite
    value it needs (latched until a reset). A reset of the checks gives the joints back to
    the controller.

    ``step(t, x, latched)`` after the checks' ``sample(t, x)`` returned ``latched``; returns
    the :class:`Commands` that hold from the next sample on.
    """

    __slots__ = ("p", "cmd", "last", "t_last", "z", "tau_prev", "stop", "stop_since", "one")

    def __init__(self, p: SupervisorParameters):
        self.p = p
        self.cmd = _CONTROLLER
        self.last: Sequence[float] = ()   # the previous sample
        self.t_last = math.nan
        self.z = [0.0, 0.0]               # the inner PI's integrators [V]
        self.tau_prev = [0.0, 0.0]        # the measured torques of the previous sample
        self.stop = [0.0, 0.0]            # per joint: the sign of a runaway command braked
        self.stop_since = math.nan
        self.one: OneDriveLaw | None = None   # Eq. S13, while one drive is off

    def set_parameters(self, p: SupervisorParameters) -> None:
        self.p = p

    def step(self, t: float, x: Sequence[float], latched: Outputs) -> Commands:
        """A caller may skip the samples at which the checks' outputs did not change and the
        controller drives, setting ``last`` and ``t_last`` to the sample instead (the FMU's
        slave does, to save the call)."""
        if latched.sto < 0.5:                       # not tripped, or monitoring only
            self.cmd = _CONTROLLER
        elif self.cmd.mode == MODE_CONTROLLER:      # the trip: take over at this sample
            self.cmd = self._take_over(t, x, latched)
        elif self.cmd.mode == MODE_FALLBACK:
            self.cmd = self._law(t, x, self.cmd.channel, False)
        elif self.cmd.mode == MODE_ONE_DRIVE:
            self.cmd = self._one_drive(t, x, self.cmd.channel, self.cmd.off)
        self.last, self.t_last = x, t
        return self.cmd

    def suspects(self, x: Sequence[float], latched: Outputs) -> frozenset:
        """The inputs the violation implicates: the non-finite ones, a frozen sensor (one
        bit-identical to the previous sample at the trip), the signal beyond its limit (the
        load cell's force, a joint torque, the encoders out of their range, a joint speed)."""
        bad = {i for i, v in enumerate(x) if not math.isfinite(v)}
        reason = latched.reason
        if reason == FROZEN and self.last:
            bad |= {i for i in SENSORS if x[i] == self.last[i]}
        if reason == FORCE:
            bad |= set(_LIMITED[FORCE])
        elif reason in _LIMITED:
            bad.add(_LIMITED[reason][latched.reason_joint - 1])
        return frozenset(bad)

    def _take_over(self, t, x, latched: Outputs) -> Commands:
        if self.p.safe_state == 0:
            return _TORQUE_OFF
        dead = latched.reason_joint if latched.reason == MOTOR_IMPLAUSIBLE else 0
        if dead and (not self.last or self._implausible(t, x, 2 - dead)
                     or not any(OneDriveLaw.gains(self.p, 2 - dead)[:3])):
            return _TORQUE_OFF          # the other motor disagrees with its model too, or no
                                        # one-drive law on it (its gains 0)
        bad = self.suspects(x, latched)
        if bad & _CURRENTS:
            return _TORQUE_OFF
        if not bad & _CELL_INPUTS:
            channel = CHANNEL_LOAD_CELL
        elif not bad & _JOINT_INPUTS:
            channel = CHANNEL_JOINT_SENSORS
        else:
            return _TORQUE_OFF
        self.stop = [0.0, 0.0]
        if latched.reason == OPPOSES and self.p.stop_time_max > 0.0:   # a runaway: brake it
            j = latched.reason_joint - 1
            self.stop[j] = math.copysign(1.0, x[U1 + j])
            self.stop_since = t
        prev = self.measured(self.last, channel) if self.last else None
        self.tau_prev = list(prev) if prev is not None and all(map(math.isfinite, prev)) \
            else list(self.measured(x, channel))
        if dead:                        # that drive off, Eq. S13 on the other
            i = 2 - dead
            tau = self.measured(x, channel)
            if not math.isfinite(tau[0] + tau[1] + x[I1 + i]):
                return _TORQUE_OFF
            self.one = OneDriveLaw(i)
            self.one.start(self.p, self.tau_prev, tau, x[I1 + i], self._speeds(t, x, bad)[i],
                           t - self.t_last)
            return self._one_drive(t, x, channel, dead)
        return self._law(t, x, channel, True, self._speeds(t, x, bad))

    def _implausible(self, t, x, j: int) -> bool:
        """Joint ``j``'s current against its armature model over the last interval (S10's
        residual) beyond its tolerance."""
        dt = t - self.t_last
        if not dt > 0.0 or not math.isfinite(sum(self.last)):
            return True
        a, beta = armature_factors(self.p, dt)
        residual, bound = current_residuals(self.p, a, beta, self.last, x)[j]
        return not abs(residual) <= bound

    def _one_drive(self, t, x, channel: int, off: int) -> Commands:
        """One sample of Eq. S13 on the joint whose drive is on; joint ``off`` (1, 2) off."""
        i = 2 - off
        tau = self.measured(x, channel)
        if not math.isfinite(tau[0] + tau[1] + x[I1 + i]):
            return _TORQUE_OFF                      # the law cannot run: latched off
        U = self.one.step(self.p, tau, x[I1 + i], t - self.t_last if self.last else 0.0)
        return Commands(fallback=1.0, U=(U, 0.0) if i == 0 else (0.0, U),
                        mode=MODE_ONE_DRIVE, channel=channel, off=off)

    def _speeds(self, t, x, bad) -> Tuple[float, float]:
        """The joint speeds the law starts from: the speed sensors, or where they are suspect
        the encoders' difference over the last interval, or 0."""
        dt = t - self.t_last if self.last else 0.0
        out = []
        for j in (0, 1):
            w = x[DQ1 + j]
            if DQ1 + j in bad or not math.isfinite(w):
                w = (x[Q1 + j] - self.last[Q1 + j]) / dt if dt > 0.0 else 0.0
                if Q1 + j in bad or not math.isfinite(w):
                    w = 0.0
            out.append(w)
        return out[0], out[1]

    def measured(self, x: Sequence[float], channel: int) -> Tuple[float, float]:
        """The interaction torques (shoulder, elbow) the law is closed on [N.m]."""
        if channel == CHANNEL_JOINT_SENSORS:
            return (x[THM1], x[THM2])
        return cell_torques(self.p, x)

    def _law(self, t, x, channel: int, first: bool, speeds=(0.0, 0.0)) -> Commands:
        """One sample of the fallback law (the controller's Eqs. 2, 4-7, T_f = 0); on the
        ``first`` its integrators start at the voltage that makes T_u at ``speeds``."""
        p = self.p
        tau = self.measured(x, channel)
        if not math.isfinite(tau[0] + tau[1] + x[I1] + x[I2]):
            return _TORQUE_OFF                      # the law cannot run: latched off
        dt = t - self.t_last if self.last else 0.0
        U_max = p.U_max
        out = []
        for j, (Kp, Kd) in enumerate(((p.shoulder_Kp_fb, p.shoulder_Kd_fb),
                                      (p.elbow_Kp_fb, p.elbow_Kd_fb))):
            D = (tau[j] - self.tau_prev[j]) / dt if dt > 0.0 else 0.0
            T_u = Kp * tau[j] + Kd * D
            sign = self.stop[j]
            if sign or first:   # the integrator where the armature makes T_u at this speed
                w = x[DQ1 + j] if sign and math.isfinite(x[DQ1 + j]) else speeds[j]
                self.z[j] = bumpless_z(p, T_u, x[I1 + j], w)
            if sign:        # the stop phase: full reverse while the joint still runs away
                if (first or sign * (x[THM1 + j] - self.last[THM1 + j]) < 0.0) \
                        and sign * w > 0.0 and t - self.stop_since <= p.stop_time_max + TIME_EPS:
                    out.append(-sign * U_max)
                    continue
                self.stop[j] = 0.0          # ended: the law from here, started bumpless
            U, self.z[j] = inner_pi(p, self.z[j], T_u, x[I1 + j], dt)
            out.append(U)
        self.tau_prev = [tau[0], tau[1]]
        return Commands(fallback=1.0, U=(out[0], out[1]), mode=MODE_FALLBACK, channel=channel)

    # -------------------------------------------------------------------------- state
    def to_json(self) -> dict:
        c = self.cmd
        return dict(cmd=[c.sto, c.fallback, c.U[0], c.U[1], c.mode, c.channel, c.off],
                    last=[_f(v) for v in self.last], t_last=_f(self.t_last), z=list(self.z),
                    tau_prev=list(self.tau_prev), stop=list(self.stop),
                    stop_since=_f(self.stop_since),
                    one=None if self.one is None else self.one.to_json())

    @classmethod
    def from_json(cls, p: SupervisorParameters, d: dict) -> "Reaction":
        r = cls(p)
        sto, fb, u1, u2, mode, channel, off = d["cmd"]
        r.cmd = Commands(float(sto), float(fb), (float(u1), float(u2)), int(mode), int(channel),
                         int(off))
        r.one = None if d.get("one") is None else OneDriveLaw.from_json(d["one"])
        r.last = [float(v) for v in d["last"]]
        r.t_last = float(d["t_last"])
        r.z = [float(v) for v in d["z"]]
        r.tau_prev = [float(v) for v in d["tau_prev"]]
        r.stop = [float(v) for v in d["stop"]]
        r.stop_since = float(d["stop_since"])
        return r


# ------------------------------------------------------------------------------ safe state
#: the safe state needs each joint's current down to this fraction of its value when STO
#: reached the plant (README section 4), unless the motor is braking
SAFE_FRACTION = 0.05


def safe_state_time(time: Sequence[float], sto: Sequence[Sequence[float]],
                    iA: Sequence[Sequence[float]], dqM: Sequence[Sequence[float]],
                    fraction: float = SAFE_FRACTION,
                    fallback: Sequence[Sequence[float]] | None = None):
    """The first communication point at which the safe state is reached (README section 4),
    or None.

    ``time`` the communication points; ``sto``, ``iA``, ``dqM`` per joint (shoulder, elbow)
    the plant's STO inputs (the supervisor's STO outputs as the plant received them at each
    point, held over the following step), armature currents and joint speeds at those points;
    ``fallback`` per joint the plant's selector inputs (``fallback``), or None (never set).
    Reached at the first ``t_s`` at which each joint is safe: driven by the fallback law
    (its selector set at ``t_s``), or with STO asserted since a point ``t_0 <= t_s`` and
    ``|i_A(t_s)| <= fraction |i_A(t_0)|`` or the motor braking, ``i_A(t_s) dq_M(t_s) <= 0``.
    """
    since = [None, None]
    for k, t in enumerate(time):
        safe = True
        for j in (0, 1):
            if fallback is not None and fallback[j][k] >= 0.5:
                since[j] = None
                continue
            if sto[j][k] < 0.5:
                since[j] = None
                safe = False
                continue
            if since[j] is None:
                since[j] = k
            t0 = since[j]
            if not (abs(iA[j][k]) <= fraction * abs(iA[j][t0]) or iA[j][k] * dqM[j][k] <= 0.0):
                safe = False
        if safe:
            return t
    return None
