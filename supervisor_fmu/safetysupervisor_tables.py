"""The safety supervisor's tables: its inputs and outputs, the reason codes, the parameters.

No logic here beyond the parameters' own validation; the checks are
``safetysupervisor_checks``, the compiled core ``safetysupervisor_core``, the reaction
``safetysupervisor_reaction`` (``safetysupervisor_model`` gathers them). Numbers are those of
``supervisor_fmu/README.md``.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Dict, Tuple

__all__ = ["JOINTS", "ParameterError", "INPUTS", "POSITION_NAMES", "FX", "FY", "TZ", "THM1",
           "THM2", "Q1", "Q2", "DQ1", "DQ2", "I1", "I2", "U1", "U2", "SENSORS", "OUTPUTS",
           "REASONS", "REASON_NAMES", "CODE_NAMES", "NON_FINITE", "FORCE", "TORQUE", "RANGE",
           "SPEED", "FROZEN", "AGE", "SATURATED", "THM_IMPLAUSIBLE", "MOTOR_IMPLAUSIBLE",
           "OPPOSES", "TIME_EPS", "SAT_REL", "TUNED_GAINS_FILE", "SupervisorParameters",
           "fmi_name", "PARAMETER_INFO", "Outputs", "initial_outputs"]

try:                                    # in the package supervisor_fmu (the master)
    from .safetysupervisor_model_common import check_bounds
except ImportError:                     # as the FMU's top-level module
    from safetysupervisor_model_common import check_bounds


JOINTS = ("shoulder", "elbow")


class ParameterError(ValueError):
    """A supervisor parameter is not admissible."""


def _per_joint(name: str, unit: str, description: str, with_joint: bool = True) -> tuple:
    """The shoulder's and the elbow's row of one signal: ``{j}`` in name and description is
    the joint; with ``with_joint`` the row ends with the joint's number (1, 2)."""
    return tuple((f"{j}.{name}", unit, description.format(j=j)) + ((k,) if with_joint else ())
                 for k, j in enumerate(JOINTS, start=1))


#: (name, unit, description, joint: 0 none, 1 shoulder, 2 elbow) of the inputs, in value-
#: reference order; each is named as the output of the producer it is connected to
#: (plant.X -> supervisor.X, controller.X -> supervisor.X).
INPUTS = (
    ("Fx", "N", "cuff load cell, interaction force along x (plant.Fx)", 0),
    ("Fy", "N", "cuff load cell, interaction force along y (plant.Fy)", 0),
    ("Tz", "N.m", "cuff load cell, interaction torque about z (plant.Tz)", 0),
    *_per_joint("THM", "N.m", "{j} joint torque sensor, T_HM (plant.{j}.THM)"),
    *_per_joint("qM", "rad", "{j} encoder, q_M (plant.{j}.qM)"),
    *_per_joint("dqM", "rad/s", "{j} joint speed (plant.{j}.dqM)"),
    *_per_joint("iA", "A", "{j} armature current (plant.{j}.iA)"),
    *_per_joint("U", "V", "{j} voltage command of the controller (controller.{j}.U)"),
)
#: positions in a sample (the order of INPUTS), and their names (those of the C core's enum)
POSITION_NAMES = ("FX", "FY", "TZ", "THM1", "THM2", "Q1", "Q2", "DQ1", "DQ2", "I1", "I2", "U1",
                  "U2")
FX, FY, TZ, THM1, THM2, Q1, Q2, DQ1, DQ2, I1, I2, U1, U2 = range(len(INPUTS))
#: the sensor signals checked for freezing (all inputs but the controller's commands)
SENSORS = tuple(range(U1))

#: (name, unit, description) of the Real outputs; ``reason`` and ``reason_joint`` are Integer
OUTPUTS = (
    *_per_joint("STO", "1", "safe torque off to the {j} drive: 1 when the reaction to the trip "
                "is torque off, else 0", with_joint=False),
    ("tripped", "1", "1 while the safe state is latched (also with enforce = false), else 0"),
    ("trip_time", "s", "sample time t_k at which the latched violation was seen; -1 before a "
     "trip"),
    *_per_joint("fallback", "1", "to the plant: 1 while the {j} drive follows {j}.U_fallback "
                "instead of the controller's command, else 0", with_joint=False),
    *_per_joint("U_fallback", "V", "the fallback law's {j} voltage (0 while not in use)",
                with_joint=False),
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
#: the reason codes by their names in the code (those of the C core's enum), and as names
CODE_NAMES = ("NON_FINITE", "FORCE", "TORQUE", "RANGE", "SPEED", "FROZEN", "AGE", "SATURATED",
              "THM_IMPLAUSIBLE", "MOTOR_IMPLAUSIBLE", "OPPOSES")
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

