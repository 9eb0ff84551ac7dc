"""Pure logic of the safety supervisor: a sampled digital safety controller, no FMI in here.

The ``SafetySupervisor`` slave (``SafetySupervisor.py``) registers the variables and calls
this module; ``cosim/exo/monolithic.py`` calls it too. Equation and check numbers are those of
``supervisor_fmu/README.md``.

Timing, that of a digital controller (README section 2): :meth:`Supervisor.sample` takes the
inputs sampled at ``t_k``, runs every check on them and returns the outputs that hold from
``t_(k+1)`` on; no output depends directly on an input. On the first violation the checks
latch the trip: ``reason`` the code of the violation (:data:`REASONS`), ``reason_joint`` the
joint, ``trip_time`` the sample time at which it was seen; :class:`Reaction` then drives both
joints with the fallback law -- or, for a drive that disagrees with its armature model, that
drive off and the other on the one-drive law (Eq. S13, ``safetysupervisor_onedrive``) -- or
switches them off (STO) where no law can run or ``safe_state = 0`` (README section 5). Only a reset (a new value of the ``reset`` parameter)
at a sample where every check passes clears the latch.

Written in scalar Python floats, like the plant's and the controller's models: this runs
every communication step. :class:`PythonSupervisor` is the reference; its compiled twin
(``safetysupervisor_core.c``, :class:`CoreSupervisor`, loaded with ctypes like the plant's
core) takes the same decisions on the same bits and keeps the same state
(tests/test_supervisor_core.py), several times faster (benchmarks/bench_supervisor.py);
:class:`Supervisor` gives the core where it is built (``make fmus``; it ships in the FMU's
resources) and the twin elsewhere.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Dict, List, Sequence, Tuple

try:                                    # as supervisor_fmu.safetysupervisor_model (the master)
    from .safetysupervisor_model_common import check_bounds
    from .safetysupervisor_onedrive import OneDriveLaw, bumpless_z, clamp as _clamp, inner_pi
except ImportError:                     # as the FMU's top-level module
    from safetysupervisor_model_common import check_bounds
    from safetysupervisor_onedrive import OneDriveLaw, bumpless_z, clamp as _clamp, inner_pi

__all__ = ["JOINTS", "INPUTS", "SENSORS", "OUTPUTS", "REASONS", "REASON_NAMES",
           "SupervisorParameters", "ParameterError", "PARAMETER_INFO", "Supervisor",
           "PythonSupervisor", "CoreSupervisor", "load_core", "CORE_LIBRARY", "Outputs", "initial_outputs", "safe_state_time", "SAFE_FRACTION",
           "Commands", "Reaction", "real_outputs", "MODE_NAMES", "MODE_CONTROLLER", "MODE_FALLBACK",
           "MODE_TORQUE_OFF", "MODE_ONE_DRIVE"]

JOINTS = ("shoulder", "elbow")


class ParameterError(ValueError):
    """A supervisor parameter is not admissible."""


#: (name, unit, description, joint: 0 none, 1 shoulder, 2 elbow) of the inputs, in value-
#: reference order; each is named as the output of the producer it is connected to
#: (plant.X -> supervisor.X, controller.X -> supervisor.X).
INPUTS = (
    ("Fx", "N", "cuff load cell, interaction force along x (plant.Fx)", 0),
    ("Fy", "N", "cuff load cell, interaction force along y (plant.Fy)", 0),
    ("Tz", "N.m", "cuff load cell, interaction torque about z (plant.Tz)", 0),
    ("shoulder.THM", "N.m", "shoulder joint torque sensor, T_HM (plant.shoulder.THM)", 1),
    ("elbow.THM", "N.m", "elbow joint torque sensor, T_HM (plant.elbow.THM)", 2),
    ("shoulder.qM", "rad", "shoulder encoder, q_M (plant.shoulder.qM)", 1),
    ("elbow.qM", "rad", "elbow encoder, q_M (plant.elbow.qM)", 2),
    ("shoulder.dqM", "rad/s", "shoulder joint speed (plant.shoulder.dqM)", 1),
    ("elbow.dqM", "rad/s", "elbow joint speed (plant.elbow.dqM)", 2),
    ("shoulder.iA", "A", "shoulder armature current (plant.shoulder.iA)", 1),
    ("elbow.iA", "A", "elbow armature current (plant.elbow.iA)", 2),
    ("shoulder.U", "V", "shoulder voltage command of the controller (controller.shoulder.U)", 1),
    ("elbow.U", "V", "elbow voltage command of the controller (controller.elbow.U)", 2),
)
#: positions in a sample (the order of INPUTS)
FX, FY, TZ, THM1, THM2, Q1, Q2, DQ1, DQ2, I1, I2, U1, U2 = range(len(INPUTS))
#: the sensor signals checked for freezing (all inputs but the controller's commands)
SENSORS = tuple(range(U1))

#: (name, unit, description) of the Real outputs; ``reason`` and ``reason_joint`` are Integer
OUTPUTS = (
    ("shoulder.STO", "1", "safe torque off to the shoulder drive: 1 when the reaction to the "
     "trip is torque off, else 0"),
    ("elbow.STO", "1", "safe torque off to the elbow drive: 1 when the reaction to the trip is "
     "torque off, else 0"),
    ("tripped", "1", "1 while the safe state is latched (also with enforce = false), else 0"),
    ("trip_time", "s", "sample time t_k at which the latched violation was seen; -1 before a "
     "trip"),
    ("shoulder.fallback", "1", "to the plant: 1 while the shoulder drive follows "
     "shoulder.U_fallback instead of the controller's command, else 0"),
    ("elbow.fallback", "1", "to the plant: 1 while the elbow drive follows elbow.U_fallback "
     "instead of the controller's command, else 0"),
    ("shoulder.U_fallback", "V", "the fallback law's shoulder voltage (0 while not in use)"),
    ("elbow.U_fallback", "V", "the fallback law's elbow voltage (0 while not in use)"),
)

#: reason code -> (name, what was violated); the first violation is latched, and of several at
#: the same sample the lowest code
REASONS = {
    0: ("none", "no violation: the supervisor is not tripped"),
    1: ("non_finite", "an input is NaN or infinite"),
    2: ("force", "|F_HM| = hypot(Fx, Fy) > F_max"),
    3: ("torque", "|T_HM| of a joint > THM_max"),
    4: ("range", "a joint angle q_M outside [q_min, q_max] (the soft range)"),
    5: ("speed", "|dq_M| of a joint > dq_max"),
    6: ("sensor_frozen", "a sensor signal bit-identical for frozen_samples sampling intervals"),
    7: ("output_age", "a controller command unchanged for longer than age_max, not saturated"),
    8: ("output_saturated", "a controller command at +-U_max for longer than sat_time_max"),
    9: ("torque_implausible", "T_HM differs from J^T(q_M) F_HM of the cuff load cell by more "
                              "than THM_tol + THM_tol_rel |J^T F_HM| for plausibility_samples"),
    10: ("motor_implausible", "the armature current differs from the armature model "
                             "LA di/dt = U - RA i - Ke dq by more than iA_tol + iA_tol_rel |i| "
                             "for plausibility_samples"),
    11: ("output_opposes", "a controller command at +-U_max pushes against the wearer: "
                           "sign(U) T_HM < -THM_opp and growing for opp_samples consecutive "
                           "samples"),
}
REASON_NAMES = {code: name for code, (name, _) in REASONS.items()}
NON_FINITE, FORCE, TORQUE, RANGE, SPEED, FROZEN, AGE, SATURATED, THM_IMPLAUSIBLE, \
    MOTOR_IMPLAUSIBLE, OPPOSES = range(1, 12)

#: comparisons of times against time limits allow this much round-off [s]
TIME_EPS = 1e-9
#: a command counts as saturated at |U| >= U_max (1 - SAT_REL)
SAT_REL = 1e-9


#: the tuned values the fallback law's defaults come from: the controller's file (a link to
#: controller_fmu/tuned_gains.toml beside this module, shipped in the FMU's resources)
TUNED_GAINS_FILE = "safetysupervisor_tuned_gains.toml"


def _fallback_defaults() -> dict:
    """The common PD (one PD robustly stable with a step of extra delay at 0, 5 and 10 kg,
    tools/tune_controller.py) and the controller's inner PI: the fallback law's defaults."""
    import os
    import tomllib
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), TUNED_GAINS_FILE)
    with open(path, "rb") as fh:
        tuned = tomllib.load(fh)
    inner = tuned["inner_loop"]
    if inner["shoulder"] != inner["elbow"]:
        raise ValueError(f"{path}: the fallback law has one inner PI for both joints; the "
                         "tuned inner loops differ")
    return dict(shoulder=tuned["common_pd"]["shoulder"], elbow=tuned["common_pd"]["elbow"],
                Kp2=inner["shoulder"]["Kp2"], Ki2=inner["shoulder"]["Ki2"])


_FALLBACK = _fallback_defaults()

#: Eq. S13's defaults, per healthy drive (the other one off): designed by
#: cosim/studies/one_drive.py (least peak |F_HM| of a dead and of a runaway drive at 0 and
#: 10 kg, robustly stable with one drive off at 0-10 kg with a step of extra delay); none on
#: the elbow (gains 0: a dead shoulder gets torque off, which keeps more cases within the
#: limit than the best law found: README section 5)
_ONE = dict(shoulder=dict(Kp=0.2972, Kd=0.08173, Ki=1.054, kappa=2.496, kappa_d=1.285),
            elbow=dict(Kp=0.0, Kd=0.0, Ki=0.0, kappa=0.0, kappa_d=0.0))


def _p(default, unit: str, description: str, minimum=None, strict: bool = False,
       kind: str = "Real", variability: str = "tunable"):
    return field(default=default, metadata=dict(unit=unit, description=description,
                                                min=minimum, strict=strict, kind=kind,
                                                variability=variability))


@dataclass(frozen=True)
class SupervisorParameters:
    """Limits and reactions (README section 3: each default and the measurement behind it).

    Attribute names use ``_`` where the FMI name has a joint prefix: ``shoulder_q_min`` is
    ``shoulder.q_min`` (:meth:`flat`, :meth:`from_flat`)."""

    F_max: float = _p(150.0, "N", "limit of |F_HM| = hypot(Fx, Fy): ISO/TS 15066 Table A.2, "
                      "quasi-static contact, upper arm and elbow joint (README section 3; set "
                      "another body region's value with the cuff elsewhere)", 0.0, True)
    shoulder_THM_max: float = _p(260.0, "N.m", "limit of |T_HM| at the shoulder", 0.0, True)
    elbow_THM_max: float = _p(160.0, "N.m", "limit of |T_HM| at the elbow", 0.0, True)
    shoulder_q_min: float = _p(-1.45, "rad", "soft range of the shoulder, lower end")
    shoulder_q_max: float = _p(1.45, "rad", "soft range of the shoulder, upper end")
    elbow_q_min: float = _p(-0.3, "rad", "soft range of the elbow, lower end")
    elbow_q_max: float = _p(1.6, "rad", "soft range of the elbow, upper end")
    shoulder_dq_max: float = _p(12.0, "rad/s", "limit of |dq_M| at the shoulder", 0.0, True)
    elbow_dq_max: float = _p(12.0, "rad/s", "limit of |dq_M| at the elbow", 0.0, True)
    frozen_samples: int = _p(5, "samples", "a sensor bit-identical over this many consecutive "
                             "sampling intervals is frozen (0: check off)", 0, kind="Integer")
    age_max: float = _p(0.005, "s", "longest a controller command may stay unchanged while "
                        "not saturated", 0.0, True)
    U_max: float = _p(48.0, "V", "the controller's voltage limit (its U_max)", 0.0, True)
    sat_time_max: float = _p(0.1, "s", "longest a controller command may stay at +-U_max",
                             0.0, True)
    THM_tol: float = _p(0.5, "N.m", "T_HM plausibility: absolute tolerance", 0.0, True)
    THM_tol_rel: float = _p(0.05, "1", "T_HM plausibility: tolerance relative to |J^T F_HM|",
                            0.0)
    iA_tol: float = _p(1.0, "A", "motor plausibility: absolute tolerance on the current", 0.0,
                       True)
    iA_tol_rel: float = _p(0.05, "1", "motor plausibility: tolerance relative to |i_A|", 0.0)
    plausibility_samples: int = _p(2, "samples", "consecutive samples a plausibility "
                                   "residual must exceed its tolerance to count", 1,
                                   kind="Integer")
    l1: float = _p(0.30, "m", "link 1 length for J^T(q_M) (the plant's l1)", 0.0, True)
    l2: float = _p(0.28, "m", "link 2 length for J^T(q_M) (the plant's l2)", 0.0, True)
    RA: float = _p(1.0, "Ohm", "armature resistance of the motor model (the plant's RA)", 0.0,
                   True)
    LA: float = _p(1.0e-3, "H", "armature inductance of the motor model (the plant's LA)", 0.0,
                   True)
    Ke: float = _p(6.0, "V.s/rad", "back-EMF constant of the motor model (the plant's Ke)", 0.0)
    enforce: bool = _p(True, "", "true: a trip is acted on (the fallback law or STO, README "
                       "section 5); false: monitor only (the trip is reported, the drives stay "
                       "the controller's)", kind="Boolean", variability="fixed")
    reset: int = _p(0, "", "a new value clears the latched safe state at the next sample at "
                    "which every check passes", kind="Integer")
    THM_opp: float = _p(0.5, "N.m", "(S11) a saturated command opposes the wearer when "
                        "sign(U) T_HM < -THM_opp and that torque grew since the last sample",
                        0.0)
    opp_samples: int = _p(4, "samples", "(S11) consecutive samples a saturated command may "
                          "oppose the wearer (0: check off)", 0, kind="Integer")
    safe_state: int = _p(1, "", "the reaction to a trip: 1 the fallback law drives both joints "
                         "(torque off where it cannot, README section 5), 0 safe torque off on "
                         "both drives", 0, kind="Integer")
    Kt: float = _p(6.0, "N.m/A", "torque constant of the motor model, T_L = Kt i_A (the "
                   "plant's Kt)", 0.0, True)
    shoulder_Kp_fb: float = _p(_FALLBACK["shoulder"]["Kp"], "1", "fallback law, shoulder "
                               "outer-loop gain (default: the common PD)", 0.0)
    shoulder_Kd_fb: float = _p(_FALLBACK["shoulder"]["Kd"], "s", "fallback law, shoulder "
                               "outer-loop derivative gain", 0.0)
    elbow_Kp_fb: float = _p(_FALLBACK["elbow"]["Kp"], "1", "fallback law, elbow outer-loop "
                            "gain (default: the common PD)", 0.0)
    elbow_Kd_fb: float = _p(_FALLBACK["elbow"]["Kd"], "s", "fallback law, elbow outer-loop "
                            "derivative gain", 0.0)
    Kp2_fb: float = _p(_FALLBACK["Kp2"], "V/(N.m)", "fallback law, inner PI proportional "
                       "gain (both joints)", 0.0)
    Ki2_fb: float = _p(_FALLBACK["Ki2"], "V/(N.m.s)", "fallback law, inner PI integral gain "
                       "(both joints)", 0.0)
    stop_time_max: float = _p(0.05, "s", "after an S11 trip, longest the fallback law brakes "
                              "the runaway joint at full reverse voltage (0: no such stop)",
                              0.0)
    # Eq. S13: the one-drive law, on a joint's drive when the other joint's drive is off (its
    # motor implausible, S10); defaults from cosim/studies/one_drive.py (README section 5)
    shoulder_Kp_one: float = _p(_ONE["shoulder"]["Kp"], "1", "one-drive law on the shoulder "
                                "(the elbow's drive off): gain on T_e = tau_s - kappa tau_e",
                                0.0)
    shoulder_Kd_one: float = _p(_ONE["shoulder"]["Kd"], "s", "one-drive law on the shoulder: "
                                "derivative gain on tau_s - kappa_d tau_e", 0.0)
    shoulder_Ki_one: float = _p(_ONE["shoulder"]["Ki"], "1/s", "one-drive law on the shoulder: "
                                "integral gain on T_e", 0.0)
    shoulder_kappa_one: float = _p(_ONE["shoulder"]["kappa"], "1", "one-drive law on the "
                                   "shoulder: share kappa of the dead elbow's torque the "
                                   "shoulder's is held to")
    shoulder_kappa_d_one: float = _p(_ONE["shoulder"]["kappa_d"], "1", "one-drive law on the "
                                     "shoulder: share kappa_d of the dead elbow's torque in "
                                     "the derivative term (its damping)")
    elbow_Kp_one: float = _p(_ONE["elbow"]["Kp"], "1", "one-drive law on the elbow (the "
                             "shoulder's drive off): gain on T_e = tau_e - kappa tau_s", 0.0)
    elbow_Kd_one: float = _p(_ONE["elbow"]["Kd"], "s", "one-drive law on the elbow: derivative "
                             "gain on tau_e - kappa_d tau_s", 0.0)
    elbow_Ki_one: float = _p(_ONE["elbow"]["Ki"], "1/s", "one-drive law on the elbow: integral "
                             "gain on T_e", 0.0)
    elbow_kappa_one: float = _p(_ONE["elbow"]["kappa"], "1", "one-drive law on the elbow: share "
                                "kappa of the dead shoulder's torque the elbow's is held to")
    elbow_kappa_d_one: float = _p(_ONE["elbow"]["kappa_d"], "1", "one-drive law on the elbow: "
                                  "share kappa_d of the dead shoulder's torque in the "
                                  "derivative term (its damping)")

    def validate(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.metadata["kind"] == "Boolean":
                continue
            if f.metadata["kind"] == "Integer" and (isinstance(value, bool)
                                                    or int(value) != value):
                raise ParameterError(f"parameter {fmi_name(f.name)} = {value!r} is not a whole "
                                     "number")
            check_bounds(fmi_name(f.name), value, f.metadata, ParameterError, "admissible")
        for j in JOINTS:
            lo, hi = getattr(self, f"{j}_q_min"), getattr(self, f"{j}_q_max")
            if not lo < hi:
                raise ParameterError(f"parameters {j}.q_min = {lo!r} rad and {j}.q_max = "
                                     f"{hi!r} rad are not a range: {j}.q_min must be < "
                                     f"{j}.q_max")
        if self.safe_state not in (0, 1):
            raise ParameterError(f"parameter safe_state = {self.safe_state!r} is not a reaction: "
                                 "1 (the fallback law) or 0 (safe torque off)")

    def flat(self) -> Dict[str, object]:
        """FMI name -> value."""
        return {fmi_name(f.name): getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_flat(cls, values: Dict[str, object]) -> "SupervisorParameters":
        """From FMI names (unknown names refused)."""
        names = {fmi_name(f.name): f.name for f in fields(cls)}
        unknown = [k for k in values if k not in names]
        if unknown:
            raise ParameterError(f"unknown supervisor parameter(s) {', '.join(unknown)}")
        return cls(**{names[k]: v for k, v in values.items()})


def fmi_name(attribute: str) -> str:
    for j in JOINTS:
        if attribute.startswith(j + "_"):
            return j + "." + attribute[len(j) + 1:]
    return attribute


#: FMI name -> default, unit, description, min, strict, kind, variability
PARAMETER_INFO: Dict[str, dict] = {
    fmi_name(f.name): dict(default=f.default, **f.metadata) for f in fields(SupervisorParameters)
}


@dataclass
class Outputs:
    """What the supervisor outputs (from the sample after the one that produced it)."""

    sto: float = 0.0          # a trip acted on (enforce): the Reaction makes it STO or fallback
    tripped: float = 0.0
    trip_time: float = -1.0
    reason: int = 0
    reason_joint: int = 0

    def reals(self) -> Tuple[float, float, float, float]:
        """The checks' four Real values, as the first four of :data:`OUTPUTS` read before
        :class:`Reaction` (its STO flag for both joints, ``tripped``, ``trip_time``)."""
        return (self.sto, self.sto, self.tripped, self.trip_time)


def initial_outputs() -> Outputs:
    """The outputs before the first sample: drives enabled, not tripped."""
    return Outputs()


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


# ------------------------------------------------------------------------------ compiled core
#: File name of the compiled core next to this module (built by ``make fmus``).
CORE_LIBRARY = "libsafetysupervisor_core.so"
#: layout of the core's one array (safetysupervisor_core.c): the parameters (the fields of
#: SupervisorParameters in order), then the state (enum S_*, offsets here from the array's
#: start)
_N_IN, _N_SENSORS = len(INPUTS), len(SENSORS)
N_PAR = len(fields(SupervisorParameters))
S_K, S_T_PREV, S_HAS_PREV, S_PREV = N_PAR, N_PAR + 1, N_PAR + 2, N_PAR + 3
S_FROZEN = S_PREV + _N_IN
S_PLAUS = S_FROZEN + _N_SENSORS
S_MOTOR = S_PLAUS + 2
S_CHANGED_AT = S_MOTOR + 2
S_SAT_SINCE = S_CHANGED_AT + 2
S_SAT_SIGN = S_SAT_SINCE + 2
S_STO_VISIBLE_PREV = S_SAT_SIGN + 2
S_OUT = S_STO_VISIBLE_PREV + 1
S_RESET_SEEN = S_OUT + 5
S_A_CACHE = S_RESET_SEEN + 1
S_OPP = S_A_CACHE + 3
S_X = S_OPP + 2
S_T = S_X + _N_IN
S_FORCE = S_T + 1
N_STATE = S_FORCE + 1 - N_PAR
#: the sample and its time, packed into the array at S_X in one call
_PACK_SAMPLE = __import__("struct").Struct(f"{_N_IN + 1}d").pack_into
#: the core's return codes besides 0 (unchanged) and 1 (the outputs changed): state untouched
_SUM_OVERFLOW, _FORCE_UNDECIDED = -1, -2
_CORES: Dict[str, object] = {}


def load_core(folder: str | None = None):
    """The compiled core's ``safetysupervisor_sample`` from ``folder`` (default: this
    module's folder), or None where it is not built or not loadable (the Python twin runs
    then). A plain C shared object (no Python ABI) built by ``tools/build_fmus.py``; its
    layouts are checked against this module's."""
    import ctypes
    import os
    path = os.path.join(folder or os.path.dirname(os.path.abspath(__file__)), CORE_LIBRARY)
    if path in _CORES:
        return _CORES[path]
    fn = None
    if os.path.exists(path):
        try:            # PyDLL: the call keeps the GIL (a few hundred ns of pure C; releasing
            lib = ctypes.PyDLL(path)    # and taking it back would cost ~0.1 us a sample)
        except OSError:
            lib = None
        if (lib is not None and lib.safetysupervisor_nstate() == N_STATE
                and lib.safetysupervisor_npar() == N_PAR):
            fn = lib.safetysupervisor_sample
            fn.restype = ctypes.c_int
    _CORES[path] = fn
    return fn


def _core_parameters(p: SupervisorParameters) -> List[float]:
    """The parameters as the core reads them: the fields in order, booleans 1.0 / 0.0."""
    return [(1.0 if getattr(p, f.name) else 0.0) if f.metadata["kind"] == "Boolean"
            else float(getattr(p, f.name)) for f in fields(p)]


def _f(v: float) -> float:
    """A value of the state as the twin keeps it: NaN as the one ``math.nan``."""
    return math.nan if v != v else v


class CoreSupervisor:
    """:class:`PythonSupervisor` with its per-sample work in the compiled core: the same
    interface, decisions, outputs and state (tests/test_supervisor_core.py). The sample
    is copied into the core's state array, so ``x`` may be reused by the caller."""

    __slots__ = ("p", "out", "_fn", "_st")

    def __init__(self, p: SupervisorParameters, fn):
        import ctypes
        p.validate()
        self.p = p
        self.out = initial_outputs()
        self._fn = fn
        st = self._st = (ctypes.c_double * (N_PAR + N_STATE))()
        st[:N_PAR] = _core_parameters(p)
        st[S_T_PREV] = math.nan
        st[S_CHANGED_AT:S_SAT_SINCE + 2] = [math.nan] * 4
        st[S_OUT + 2] = -1.0
        st[S_RESET_SEEN] = p.reset
        st[S_A_CACHE] = math.nan
        st[S_FORCE] = -1.0

    def set_parameters(self, p: SupervisorParameters) -> None:
        """As :meth:`PythonSupervisor.set_parameters`."""
        p.validate()
        self.p = p
        self._st[:N_PAR] = _core_parameters(p)
        self._st[S_A_CACHE] = math.nan

    def sample(self, t: float, x: Sequence[float], _pack=_PACK_SAMPLE,
               _at=S_X * 8) -> Outputs:
        """As :meth:`PythonSupervisor.sample`."""
        _pack(self._st, _at, *x, t)
        r = self._fn(self._st)
        if r:
            self._changed(r, t, x)
        return self.out

    def _changed(self, r, t, x):
        """The outputs changed (r = 1), or the core left the sample to Python (r < 0, the
        state untouched)."""
        st = self._st
        if r == _FORCE_UNDECIDED:      # |F_HM| at F_max to rounding: math.hypot decides
            st[S_FORCE] = 1.0 if math.hypot(x[FX], x[FY]) > self.p.F_max else 0.0
            try:
                r = self._fn(st)
            finally:
                st[S_FORCE] = -1.0
        if r == _SUM_OVERFLOW:         # every input finite, their sum not: as the twin does
            twin = self.python_twin()
            self.out = twin.sample(t, x)
            self._load(twin.to_json())
            return
        if r:
            self.out = Outputs(st[S_OUT], st[S_OUT + 1], st[S_OUT + 2], int(st[S_OUT + 3]),
                               int(st[S_OUT + 4]))

    # -------------------------------------------------------------------------- state
    def to_json(self) -> dict:
        st = self._st
        o = self.out
        ints = lambda a, n: [int(v) for v in st[a:a + n]]    # noqa: E731
        floats = lambda a, n: [_f(v) for v in st[a:a + n]]  # noqa: E731
        return dict(k=int(st[S_K]), t_prev=_f(st[S_T_PREV]),
                    prev=floats(S_PREV, _N_IN) if st[S_HAS_PREV] else [],
                    frozen=ints(S_FROZEN, _N_SENSORS), plaus=ints(S_PLAUS, 2),
                    motor=ints(S_MOTOR, 2), changed_at=floats(S_CHANGED_AT, 2),
                    sat_since=floats(S_SAT_SINCE, 2), sat_sign=floats(S_SAT_SIGN, 2),
                    opp=ints(S_OPP, 2), sto_visible_prev=st[S_STO_VISIBLE_PREV],
                    out=[o.sto, o.tripped, o.trip_time, o.reason, o.reason_joint],
                    reset_seen=int(st[S_RESET_SEEN]))

    @classmethod
    def from_json(cls, p: SupervisorParameters, d: dict, fn=None) -> "CoreSupervisor":
        fn = fn or load_core()
        if fn is None:
            raise RuntimeError(f"compiled core {CORE_LIBRARY} not found or not loadable; "
                               "run 'make fmus' to build it")
        s = cls(p, fn)
        s._load(d)
        return s

    def _load(self, d: dict) -> None:
        st = self._st
        st[S_K] = int(d["k"])
        st[S_T_PREV] = float(d["t_prev"])
        prev = [float(v) for v in d["prev"]]
        st[S_HAS_PREV] = 1.0 if prev else 0.0
        if prev:
            st[S_PREV:S_PREV + _N_IN] = prev
        st[S_FROZEN:S_FROZEN + _N_SENSORS] = [float(int(v)) for v in d["frozen"]]
        for key, at in (("plaus", S_PLAUS), ("motor", S_MOTOR), ("opp", S_OPP)):
            st[at:at + 2] = [float(int(v)) for v in d[key]]
        for key, at in (("changed_at", S_CHANGED_AT), ("sat_since", S_SAT_SINCE),
                        ("sat_sign", S_SAT_SIGN)):
            st[at:at + 2] = [float(v) for v in d[key]]
        st[S_STO_VISIBLE_PREV] = float(d["sto_visible_prev"])
        sto, tripped, trip_time, reason, joint = d["out"]
        self.out = Outputs(float(sto), float(tripped), float(trip_time), int(reason), int(joint))
        st[S_OUT:S_OUT + 5] = [float(sto), float(tripped), float(trip_time), float(int(reason)),
                               float(int(joint))]
        st[S_RESET_SEEN] = int(d["reset_seen"])

    def python_twin(self) -> PythonSupervisor:
        """A :class:`PythonSupervisor` in this one's state."""
        return PythonSupervisor.from_json(self.p, self.to_json())


class Supervisor:
    """The supervisor: :class:`CoreSupervisor` where the compiled core is built, else
    :class:`PythonSupervisor` (``use_core``: None that choice, True the core or
    RuntimeError, False the twin). Both have the same interface and take the same
    decisions."""

    def __new__(cls, p: SupervisorParameters, use_core: bool | None = None,
                folder: str | None = None):
        fn = load_core(folder) if use_core in (None, True) else None
        if use_core and fn is None:
            raise RuntimeError(f"compiled core {CORE_LIBRARY} not found or not loadable; "
                               "run 'make fmus' to build it")
        return CoreSupervisor(p, fn) if fn is not None else PythonSupervisor(p)

    @classmethod
    def from_json(cls, p: SupervisorParameters, d: dict, use_core: bool | None = None,
                  folder: str | None = None):
        s = cls(p, use_core, folder)
        if isinstance(s, CoreSupervisor):
            s._load(d)
            return s
        return PythonSupervisor.from_json(p, d)


# ------------------------------------------------------------------------------ the reaction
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
