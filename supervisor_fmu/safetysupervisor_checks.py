"""The supervisor's checks (README section 3) and their latch, in Python: the reference twin.

:class:`PythonSupervisor` runs S1-S11 over successive samples; the residuals of the
plausibility checks (Eqs. S9, S10) are pure functions here too, shared with the reaction and
written in the compiled core's order of operations (``safetysupervisor_core.c``).
"""
from __future__ import annotations

import math
from typing import List, Sequence, Tuple

__all__ = ["PythonSupervisor", "cell_torques", "torque_residuals", "armature_factors",
           "current_residuals", "canonical"]

try:                                    # in the package supervisor_fmu (the master)
    from .safetysupervisor_tables import (
        AGE, DQ1, DQ2, FORCE, FROZEN, FX, FY, I1, INPUTS, MOTOR_IMPLAUSIBLE, NON_FINITE, OPPOSES,
        Q1, Q2, RANGE, SAT_REL, SATURATED, SENSORS, SPEED, THM1, THM2, THM_IMPLAUSIBLE, TIME_EPS,
        TORQUE, TZ, U1, Outputs, SupervisorParameters, initial_outputs)
except ImportError:                     # as the FMU's top-level module
    from safetysupervisor_tables import (
        AGE, DQ1, DQ2, FORCE, FROZEN, FX, FY, I1, INPUTS, MOTOR_IMPLAUSIBLE, NON_FINITE, OPPOSES,
        Q1, Q2, RANGE, SAT_REL, SATURATED, SENSORS, SPEED, THM1, THM2, THM_IMPLAUSIBLE, TIME_EPS,
        TORQUE, TZ, U1, Outputs, SupervisorParameters, initial_outputs)


def canonical(v: float) -> float:
    """A value of the state as the twin keeps it: NaN as the one ``math.nan``."""
    return math.nan if v != v else v


class PythonSupervisor:
    """The checks of README section 3 over successive samples, and the latch: the Python
    twin of the compiled core (``safetysupervisor_core.c``, :class:`CoreSupervisor`) and the
    reference it is tested against (tests/test_supervisor_core.py). :class:`Supervisor`
    gives the core where it is built, this class elsewhere.

    ``sample(t, x)`` with ``x`` the inputs in the order of :data:`INPUTS` returns the
    :class:`Outputs` that hold from the next sample on (the same object while they do not
    change). The whole state is plain data (:meth:`to_json`, :meth:`from_json`) for the FMU's
    state and for tests.
    """

    __slots__ = ("p", "k", "t_prev", "prev", "frozen", "plaus", "motor", "changed_at",
                 "sat_since", "sat_sign", "opp", "sto_visible_prev", "out", "reset_seen",
                 "_a_cache")

    def __init__(self, p: SupervisorParameters):
        p.validate()
        self.p = p
        self.k = 0                        # samples taken
        self.t_prev = math.nan
        self.prev: List[float] = []       # the previous sample
        self.frozen = [0] * len(SENSORS)  # consecutive unchanged intervals per sensor
        self.plaus = [0, 0]               # consecutive implausible T_HM samples per joint
        self.motor = [0, 0]               # consecutive implausible currents per joint
        self.changed_at = [math.nan, math.nan]   # sample time of each command's last change
        self.sat_since = [math.nan, math.nan]    # start of the command's saturation
        self.sat_sign = [0.0, 0.0]
        self.opp = [0, 0]                 # consecutive samples a command opposes the wearer
        self.sto_visible_prev = 0.0       # a trip acted on over the last step (STO or fallback)
        self.out = initial_outputs()
        self.reset_seen = p.reset
        self._a_cache = (math.nan, 0.0, 0.0)

    def set_parameters(self, p: SupervisorParameters) -> None:
        """New (tunable) parameters from the next sample on; a changed ``reset`` is a reset
        request, acted on at that sample."""
        p.validate()
        self.p = p
        self._a_cache = (math.nan, 0.0, 0.0)

    # -------------------------------------------------------------------------- checks
    def violations(self, t: float, x: Sequence[float]) -> Tuple[int, int]:
        """``(reason, joint)`` of the first violation at sample ``(t, x)``, ``(0, 0)`` if none;
        the counters and timers advance by this sample (call once per sample)."""
        p = self.p
        isfinite = math.isfinite
        if not isfinite(sum(x)):           # (S1) immediate, first of all
            n = next((n for n, value in enumerate(x) if not isfinite(value)), None)
            if n is not None:
                self._advance_counters(t, x, finite=False)
                return (NON_FINITE, INPUTS[n][3])
            # every value finite, only their sum overflows (values near 1e308): the checks
            # below judge each value (such a force or torque is far beyond its limit)
        q1, q2 = x[Q1], x[Q2]
        found = (0, 0)
        # (S2) the wearer's force
        if math.hypot(x[FX], x[FY]) > p.F_max:
            found = (FORCE, 0)
        # (S3) joint torques
        elif abs(x[THM1]) > p.shoulder_THM_max:
            found = (TORQUE, 1)
        elif abs(x[THM2]) > p.elbow_THM_max:
            found = (TORQUE, 2)
        # (S4) soft range
        elif not p.shoulder_q_min <= q1 <= p.shoulder_q_max:
            found = (RANGE, 1)
        elif not p.elbow_q_min <= q2 <= p.elbow_q_max:
            found = (RANGE, 2)
        # (S5) joint speed
        elif abs(x[DQ1]) > p.shoulder_dq_max:
            found = (SPEED, 1)
        elif abs(x[DQ2]) > p.elbow_dq_max:
            found = (SPEED, 2)
        timed = self._advance_counters(t, x, finite=True)
        return found if found != (0, 0) else timed

    def _advance_counters(self, t, x, finite: bool):
        """Advance the counters and timers of (S6)-(S11) by sample ``(t, x)``; return the
        first of their violations, ``(0, 0)`` if none."""
        p = self.p
        prev = self.prev
        first = not prev
        # (S6) frozen sensors (the first len(SENSORS) inputs): unchanged to the bit
        if first:
            frozen = self.frozen = [0] * len(SENSORS)
        else:
            frozen = self.frozen = [f + 1 if a == b else 0
                                    for f, a, b in zip(self.frozen, x, prev)]
        # (S7), (S8): the commands' last change and their saturation
        limit = p.U_max * (1.0 - SAT_REL)
        saturated = [False, False]
        for j in (0, 1):
            u = x[U1 + j]
            if first or u != prev[U1 + j]:
                self.changed_at[j] = t
            if abs(u) >= limit:
                saturated[j] = True
                sign = math.copysign(1.0, u)
                if self.sat_sign[j] != sign:
                    self.sat_since[j] = t
                    self.sat_sign[j] = sign
                # (S11) the saturated command against the wearer's torque, which grows
                self.opp[j] = (self.opp[j] + 1 if not first and sign * x[THM1 + j] < -p.THM_opp
                               and sign * (x[THM1 + j] - prev[THM1 + j]) < 0.0 else 0)
            else:
                self.sat_sign[j] = 0.0
                self.sat_since[j] = math.nan
                self.opp[j] = 0
        if finite:
            self._plausibility(x)
            if not first and math.isfinite(sum(prev)) and self.sto_visible_prev < 0.5:
                self._motor(t - self.t_prev, x, prev)
            else:
                self.motor = [0, 0]
        else:
            self.plaus = [0, 0]
            self.motor = [0, 0]
        # the timed violations, in the order of their codes
        n = p.frozen_samples
        if n > 0 and max(frozen) >= n:
            return (FROZEN, INPUTS[SENSORS[next(k for k, c in enumerate(frozen) if c >= n)]][3])
        for j in (0, 1):
            if not saturated[j] and t - self.changed_at[j] > p.age_max + TIME_EPS:
                return (AGE, j + 1)
        for j in (0, 1):
            if saturated[j] and t - self.sat_since[j] > p.sat_time_max + TIME_EPS:
                return (SATURATED, j + 1)
        for counts, code in ((self.plaus, THM_IMPLAUSIBLE), (self.motor, MOTOR_IMPLAUSIBLE)):
            for j in (0, 1):
                if counts[j] >= p.plausibility_samples:
                    return (code, j + 1)
        n = p.opp_samples
        for j in (0, 1):
            if n > 0 and self.opp[j] >= n:
                return (OPPOSES, j + 1)
        return (0, 0)

    def _plausibility(self, x):
        for j, (residual, bound) in enumerate(torque_residuals(self.p, x)):
            self.plaus[j] = self.plaus[j] + 1 if abs(residual) > bound else 0

    def _motor(self, dt, x, prev):
        if not dt > 0.0:
            return
        cached_dt, a, beta = self._a_cache
        if dt != cached_dt:
            a, beta = armature_factors(self.p, dt)
            self._a_cache = (dt, a, beta)
        for j, (residual, bound) in enumerate(current_residuals(self.p, a, beta, prev, x)):
            self.motor[j] = self.motor[j] + 1 if abs(residual) > bound else 0

    # -------------------------------------------------------------------------- a sample
    def sample(self, t: float, x: Sequence[float]) -> Outputs:
        """Take the sample ``x`` (inputs in the order of :data:`INPUTS`) at ``t``; return the
        outputs from the next sample on. ``x`` is kept as the previous sample (not copied):
        give a fresh sequence each time."""
        reason, joint = self.violations(t, x)
        out = self.out
        reset = self.p.reset != self.reset_seen
        self.reset_seen = self.p.reset
        if out.reason == 0:
            if reason:
                out = Outputs(sto=1.0 if self.p.enforce else 0.0, tripped=1.0, trip_time=t,
                              reason=reason, reason_joint=joint)
        elif reset and not reason:
            out = initial_outputs()
        self.sto_visible_prev = self.out.sto    # what the plant holds from t on
        self.out = out
        self.prev = x
        self.t_prev = t
        self.k += 1
        return out

    # -------------------------------------------------------------------------- state
    def to_json(self) -> dict:
        o = self.out
        return dict(k=self.k, t_prev=self.t_prev, prev=list(self.prev), frozen=list(self.frozen),
                    plaus=list(self.plaus), motor=list(self.motor),
                    changed_at=list(self.changed_at), sat_since=list(self.sat_since),
                    sat_sign=list(self.sat_sign), opp=list(self.opp),
                    sto_visible_prev=self.sto_visible_prev,
                    out=[o.sto, o.tripped, o.trip_time, o.reason, o.reason_joint],
                    reset_seen=self.reset_seen)

    @classmethod
    def from_json(cls, p: SupervisorParameters, d: dict) -> "PythonSupervisor":
        s = cls(p)
        s.k = int(d["k"])
        s.t_prev = float(d["t_prev"])
        s.prev = [float(v) for v in d["prev"]]
        s.frozen = [int(v) for v in d["frozen"]]
        s.plaus = [int(v) for v in d["plaus"]]
        s.motor = [int(v) for v in d["motor"]]
        s.changed_at = [float(v) for v in d["changed_at"]]
        s.sat_since = [float(v) for v in d["sat_since"]]
        s.sat_sign = [float(v) for v in d["sat_sign"]]
        s.opp = [int(v) for v in d["opp"]]
        s.sto_visible_prev = float(d["sto_visible_prev"])
        sto, tripped, trip_time, reason, joint = d["out"]
        s.out = Outputs(float(sto), float(tripped), float(trip_time), int(reason), int(joint))
        s.reset_seen = int(d["reset_seen"])
        return s


# ------------------------------------------------------------------------------ residuals
def cell_torques(p: SupervisorParameters, x: Sequence[float]) -> Tuple[float, float]:
    """The joint torques the cuff load cell gives, ``J^T(q_M) (Fx, Fy, Tz)`` (paper Eq. 7),
    in the compiled core's order of operations."""
    q1, q12 = x[Q1], x[Q1] + x[Q2]
    c12, s12 = math.cos(q12), math.sin(q12)
    jx2, jy2 = p.l2 * c12, p.l2 * s12
    jx1, jy1 = p.l1 * math.cos(q1) + jx2, p.l1 * math.sin(q1) + jy2
    fx, fy, tz = x[FX], x[FY], x[TZ]
    return jx1 * fx + jy1 * fy + tz, jx2 * fx + jy2 * fy + tz


def torque_residuals(p: SupervisorParameters, x: Sequence[float]):
    """(S9) per joint ``(T_HM,j - J_j^T(q_M) F_HM, tolerance)``: the joint torque sensors and
    the cuff load cell (Fx, Fy, Tz) measure the same load (README Eq. S9)."""
    e1, e2 = cell_torques(p, x)
    return ((x[THM1] - e1, p.THM_tol + p.THM_tol_rel * abs(e1)),
            (x[THM2] - e2, p.THM_tol + p.THM_tol_rel * abs(e2)))


def armature_factors(p: SupervisorParameters, dt: float) -> Tuple[float, float]:
    """``(a, beta)`` of README Eq. S10 for an interval ``dt``: ``a = exp(-dt RA/LA)``,
    ``beta = 1 - (LA/RA)(1 - a)/dt``."""
    tau = p.LA / p.RA
    a = math.exp(-dt / tau)
    return a, 1.0 - tau * (1.0 - a) / dt


def current_residuals(p: SupervisorParameters, a: float, beta: float, prev: Sequence[float],
                      x: Sequence[float]):
    """(S10) per joint ``(i_k - i_predicted, tolerance)``: the exact solution of ``LA di/dt =
    U - RA i - Ke dq`` over the interval, the command ``U`` of the previous sample held and
    ``dq`` linear between the two samples (README Eq. S10). The tolerance adds to ``iA_tol +
    iA_tol_rel |i_k|`` the most a speed that changes monotonically but not linearly between
    the samples can move the current, ``(1 - a) (Ke/RA) |dq_k - dq_(k-1)|``."""
    g = 1.0 - a
    out = []
    for j in (0, 1):
        w0, w1 = prev[DQ1 + j], x[DQ1 + j]
        predicted = (a * prev[I1 + j]
                     + (g * prev[U1 + j] - p.Ke * (g * w0 + beta * (w1 - w0))) / p.RA)
        bound = p.iA_tol + p.iA_tol_rel * abs(x[I1 + j]) + g * p.Ke / p.RA * abs(w1 - w0)
        out.append((x[I1 + j] - predicted, bound))
    return out

