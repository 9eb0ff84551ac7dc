"""Pure physics of the 2-DOF upper-limb exoskeleton with DC motors and the wearer's spring.

No FMI in here: the ``ExoPlant`` slave (``ExoPlant.py``) only registers variables and calls
this module. Equation numbers are those of ``plant_fmu/README.md`` (which follows
``docs/MODEL.md`` section 1 and the paper's Eqs. 1-8).

State ``x = (q1, q2, dq1, dq2, i1, i2)``: joint angles [rad], joint rates [rad/s] and armature
currents [A]; joint 1 is the shoulder, joint 2 the elbow, ``q1`` from the downward vertical,
``q2`` relative to link 1, counter-clockwise positive.

Within one communication step the inputs are: voltages ``U`` held constant, human pose moving
linearly, ``q_H(t_k + s) = q_H(t_k) + dq_H(t_k) s`` (README Eq. P9), and the safe-torque-off
flags held: ``STO_j >= 0.5`` switches joint j's power stage off and closes its armature through
``R_brake`` (default 20 Ohm; 0: shorted), ``LA di/dt = -(RA + R_brake) i - Ke dq`` (README Eq. P10). Beyond
``q_min``/``q_max`` a joint meets its mechanical stop, a one-sided spring-damper (Eq. P11).

The module is written in scalar Python floats (no numpy in the hot path): for a 6-state ODE
that is several times faster than numpy arrays, whose per-call overhead dominates.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Dict, NamedTuple, Tuple

try:                                    # as plant_fmu.exoplant_model (the master process)
    from .exoplant_model_common import check_bounds
except ImportError:                     # as the FMU's top-level module
    from exoplant_model_common import check_bounds

__all__ = [
    "PlantParameters", "ParameterError", "DivergenceError", "PARAMETER_INFO",
    "end_pose", "jacobian_transpose", "interaction", "mass_matrix", "coriolis",
    "gravity", "gravity_factors", "derivatives", "energy", "holding_current", "core_constants",
    "python_step", "Stepper", "load_core", "substeps", "SUBSTEPS_PER_MS", "CORE_CONSTANTS",
    "core_layout", "stop_torque", "ADDED_PARAMETERS", "STO_ON", "FALLBACK_ON", "selected_voltage",
    "MAX_SUBSTEP", "outputs", "OUTPUT_NAMES",
]


class ParameterError(ValueError):
    """A plant parameter is outside its physical range."""


class DivergenceError(ArithmeticError):
    """The integrated state left the range where the model is meaningful."""


def _p(default: float, unit: str, description: str, minimum: float | None = None,
       strict: bool = False, maximum: float | None = None):
    """One parameter: default, unit, meaning and physical bound (one home per parameter)."""
    return field(default=default, metadata=dict(
        unit=unit, description=description, min=minimum, strict=strict, max=maximum))


@dataclass(frozen=True)
class PlantParameters:
    """Parameters of docs/MODEL.md section 1 (defaults: a plausible adult arm, 48 V drive)."""

    l1: float = _p(0.30, "m", "length of link 1 (upper arm)", 0.0, True)
    l2: float = _p(0.28, "m", "length of link 2 (forearm), load point at its end", 0.0, True)
    m1: float = _p(2.0, "kg", "mass of link 1", 0.0)
    m2: float = _p(1.5, "kg", "mass of link 2", 0.0)
    lc1: float = _p(0.15, "m", "shoulder to centre of mass of link 1", 0.0)
    lc2: float = _p(0.14, "m", "elbow to centre of mass of link 2", 0.0)
    I1: float = _p(0.015, "kg.m2", "inertia of link 1 about its centre of mass", 0.0)
    I2: float = _p(0.0098, "kg.m2", "inertia of link 2 about its centre of mass", 0.0)
    g: float = _p(9.81, "m/s2", "gravitational acceleration", 0.0)
    m_load: float = _p(0.0, "kg", "external point load at the end of link 2", 0.0)
    Kt: float = _p(6.0, "N.m/A", "motor torque constant, joint side", 0.0)
    Ke: float = _p(6.0, "V.s/rad", "motor back-EMF constant, joint side", 0.0)
    RA: float = _p(1.0, "Ohm", "armature resistance", 0.0, True)
    LA: float = _p(1.0e-3, "H", "armature inductance", 0.0, True)
    Jr: float = _p(0.0, "kg.m2", "reflected rotor inertia per joint", 0.0)
    b: float = _p(0.0, "N.m.s/rad", "viscous joint friction", 0.0)
    Kf_x: float = _p(4000.0, "N/m", "interaction stiffness along x", 0.0)
    Kf_y: float = _p(8000.0, "N/m", "interaction stiffness along y", 0.0)
    Kf_z: float = _p(500.0, "N.m/rad", "interaction stiffness about z (orientation)", 0.0)
    # Eq. P11: mechanical joint stops; Eq. P10: the armature circuit under safe torque off.
    # Registered after the inputs and outputs (ADDED_PARAMETERS), so that the value references
    # of everything above stay where they were.
    q1_min: float = _p(-1.75, "rad", "shoulder's lower mechanical stop (joint range limit)")
    q1_max: float = _p(3.0, "rad", "shoulder's upper mechanical stop (joint range limit)")
    q2_min: float = _p(-0.5, "rad", "elbow's lower mechanical stop (joint range limit)")
    q2_max: float = _p(2.6, "rad", "elbow's upper mechanical stop (joint range limit)")
    K_stop: float = _p(2.0e5, "N.m/rad", "stiffness of the mechanical joint stops", 0.0)
    D_stop: float = _p(100.0, "N.m.s/rad", "damping of the mechanical joint stops (in contact "
                       "only, never pulling)", 0.0)
    R_brake: float = _p(20.0, "Ohm", "resistance the armature is closed through under safe "
                        "torque off (a braking resistor; 0: shorted, the strongest dynamic braking)", 0.0)

    def validate(self) -> None:
        """Raise :class:`ParameterError` naming the first non-physical parameter and its bound."""
        for f in fields(self):
            check_bounds(f.name, getattr(self, f.name), f.metadata, ParameterError)
        for j in (1, 2):
            lo, hi = getattr(self, f"q{j}_min"), getattr(self, f"q{j}_max")
            if not lo < hi:
                raise ParameterError(f"parameters q{j}_min = {lo!r} rad and q{j}_max = {hi!r} rad "
                                     f"are not a joint range: q{j}_min must be < q{j}_max")
        rate = (self.RA + self.R_brake) / self.LA
        if self.R_brake > 0.0 and rate * MAX_SUBSTEP > RK4_DECAY_LIMIT:
            top = RK4_DECAY_LIMIT * self.LA / MAX_SUBSTEP - self.RA    # the largest stable R_brake
            fix = (f"give R_brake <= {top:.6g} Ohm" if top >= 0.0 else
                   f"with LA = {self.LA!r} H only R_brake = 0 (shorted) is possible")
            raise ParameterError(
                f"parameter R_brake = {self.R_brake!r} Ohm is too large for the integrator: the "
                f"braked armature's rate (RA + R_brake)/LA = {rate:.6g} 1/s times the sub-step "
                f"{MAX_SUBSTEP:g} s must be <= {RK4_DECAY_LIMIT:g} (RK4 stability); {fix}")
        for name in ("lc1", "lc2"):
            link = "l1" if name == "lc1" else "l2"
            if getattr(self, name) > getattr(self, link):
                raise ParameterError(
                    f"parameter {name} = {getattr(self, name)!r} m is not physical: the centre "
                    f"of mass must lie on the link, {name} <= {link} = {getattr(self, link)!r} m")

    def with_(self, **changes: float) -> "PlantParameters":
        return replace(self, **changes)


#: name -> (unit, description, min, strict) for every parameter, for FMU registration and docs.
PARAMETER_INFO: Dict[str, dict] = {
    f.name: dict(default=f.default, **f.metadata) for f in fields(PlantParameters)
}

#: the parameters added with the joint stops and safe torque off: the FMU registers them after
#: its inputs and outputs, so that the earlier value references do not move
ADDED_PARAMETERS = ("q1_min", "q1_max", "q2_min", "q2_max", "K_stop", "D_stop", "R_brake")

#: Internal RK4 sub-steps per millisecond of communication step (README, "Integrator").
SUBSTEPS_PER_MS = 10
#: the longest sub-step :func:`substeps` makes [s]
MAX_SUBSTEP = 1e-3 / SUBSTEPS_PER_MS
#: |lambda dt| of a real eigenvalue the sub-step may reach (RK4's real-axis limit is 2.785)
RK4_DECAY_LIMIT = 2.5
#: a safe-torque-off input at or above this switches the joint's power stage off (Eq. P10)
STO_ON = 0.5
#: a command selector at or above this makes the drive apply U_fallback (Eq. P12)
FALLBACK_ON = 0.5


def selected_voltage(U: float, selector: float, U_fallback: float) -> float:
    """Eq. P12: the voltage a drive applies, ``U_fallback`` where its selector is set."""
    return U_fallback if selector >= FALLBACK_ON else U


# --------------------------------------------------------------------------------------
# Reference (readable) form of each equation. The stepper below inlines the same algebra.
# --------------------------------------------------------------------------------------

def end_pose(p: PlantParameters, q1: float, q2: float) -> Tuple[float, float, float]:
    """Eq. P4/P5: end pose ``[x, y, phi]`` of a 2-link chain at joint angles ``q``."""
    return (p.l1 * math.sin(q1) + p.l2 * math.sin(q1 + q2),
            -p.l1 * math.cos(q1) - p.l2 * math.cos(q1 + q2),
            q1 + q2)


def jacobian_transpose(p: PlantParameters, q1: float, q2: float):
    """Eq. P7 (paper Eq. 7): ``J^T(q)``, 2x3, rows = joints, columns = (x, y, phi)."""
    c1, s1 = math.cos(q1), math.sin(q1)
    c12, s12 = math.cos(q1 + q2), math.sin(q1 + q2)
    return ((p.l1 * c1 + p.l2 * c12, p.l1 * s1 + p.l2 * s12, 1.0),
            (p.l2 * c12, p.l2 * s12, 1.0))


def interaction(p: PlantParameters, qM: Tuple[float, float], qH: Tuple[float, float]):
    """Eqs. P3 and P6: ``F_HM = K_f (p_H - p_M)`` and ``T_HM = J^T(q_M) F_HM``.

    Returns ``(F_HM, T_HM)`` with ``F_HM = (Fx, Fy, Tz)`` and ``T_HM = (T_HM1, T_HM2)``.
    """
    xM, yM, phiM = end_pose(p, *qM)
    xH, yH, phiH = end_pose(p, *qH)
    F = (p.Kf_x * (xH - xM), p.Kf_y * (yH - yM), p.Kf_z * (phiH - phiM))
    JT = jacobian_transpose(p, *qM)
    T = tuple(sum(JT[j][k] * F[k] for k in range(3)) for j in range(2))
    return F, T


#: the plant's outputs in the order :func:`outputs` returns them (the slave's OUTPUTS)
OUTPUT_NAMES = ("q1", "q2", "dq1", "dq2", "i1", "i2", "T_L1", "T_L2", "T_HM1", "T_HM2",
                "Fx", "Fy", "Tz")


def outputs(p: PlantParameters, x, qH) -> Tuple[float, ...]:
    """The plant's outputs (:data:`OUTPUT_NAMES`) at state ``x`` and the wearer's pose ``qH``:
    the state, ``T_L = Kt i`` (Eq. P8), ``T_HM`` and ``F_HM`` (Eqs. P3, P6; NaN where either
    pose is not finite: no interaction force, and no sin of an infinite sum). The compiled
    twin is ``exoplant_outputs`` of exoplant_core.c (:meth:`Stepper.outputs`)."""
    q1, q2, dq1, dq2, i1, i2 = x
    if math.isfinite(qH[0] + qH[1]) and math.isfinite(q1 + q2):
        (Fx, Fy, Tz), (T1, T2) = interaction(p, (q1, q2), qH)
    else:
        Fx = Fy = Tz = T1 = T2 = math.nan
    Kt = p.Kt
    return (q1, q2, dq1, dq2, i1, i2, Kt * i1, Kt * i2, T1, T2, Fx, Fy, Tz)


def mass_matrix(p: PlantParameters, q2: float):
    """Eq. P1a: inertia matrix ``M(q)`` with the point load at the end of link 2."""
    c2 = math.cos(q2)
    mL = p.m_load
    M11 = (p.I1 + p.I2 + p.m1 * p.lc1 ** 2
           + p.m2 * (p.l1 ** 2 + p.lc2 ** 2 + 2 * p.l1 * p.lc2 * c2)
           + mL * (p.l1 ** 2 + p.l2 ** 2 + 2 * p.l1 * p.l2 * c2) + p.Jr)
    M12 = p.I2 + p.m2 * (p.lc2 ** 2 + p.l1 * p.lc2 * c2) + mL * (p.l2 ** 2 + p.l1 * p.l2 * c2)
    M22 = p.I2 + p.m2 * p.lc2 ** 2 + mL * p.l2 ** 2 + p.Jr
    return ((M11, M12), (M12, M22))


def coriolis(p: PlantParameters, q2: float, dq1: float, dq2: float):
    """Eq. P1b: centripetal and Coriolis torques ``C(q, dq)``."""
    h = (p.m2 * p.l1 * p.lc2 + p.m_load * p.l1 * p.l2) * math.sin(q2)
    return (-h * (2 * dq1 * dq2 + dq2 ** 2), h * dq1 ** 2)


def gravity_factors(p: PlantParameters) -> Tuple[float, float]:
    """Eq. P1c's two factors ``(a, c)``: ``G1 = a sin q1 + c sin(q1 + q2)``, ``G2 = c sin(q1 +
    q2)``, the potential ``V = -a cos q1 - c cos(q1 + q2)`` (the one place they are typed)."""
    return ((p.m1 * p.lc1 + (p.m2 + p.m_load) * p.l1) * p.g,
            (p.m2 * p.lc2 + p.m_load * p.l2) * p.g)


def gravity(p: PlantParameters, q1: float, q2: float):
    """Eq. P1c: gravity torques ``G(q)``."""
    a, c = gravity_factors(p)
    return (a * math.sin(q1) + c * math.sin(q1 + q2), c * math.sin(q1 + q2))


def stop_torque(q: float, dq: float, q_min: float, q_max: float, K: float, D: float) -> float:
    """Eq. P11: torque of a joint's mechanical stops, a one-sided spring-damper.

    Below ``q_min`` (penetration ``d = q_min - q > 0``): ``max(0, K d - D dq)``; above ``q_max``
    (``d = q - q_max > 0``): ``-max(0, K d + D dq)``; 0 inside the range. The damper acts only
    in contact and the stop only pushes (a joint leaving it faster than the spring relaxes
    loses contact instead of being pulled back)."""
    if q < q_min:
        return max(0.0, K * (q_min - q) - D * dq)
    if q > q_max:
        return -max(0.0, K * (q - q_max) + D * dq)
    return 0.0


def derivatives(p: PlantParameters, x, U, qH, STO=(0.0, 0.0)):
    """Right-hand side ``dx/dt`` (Eqs. P1, P2, P8, P10, P11) at state ``x``, voltages ``U``,
    human ``qH`` and safe-torque-off flags ``STO``."""
    q1, q2, dq1, dq2, i1, i2 = x
    _, (T1, T2) = interaction(p, (q1, q2), qH)
    (M11, M12), (_, M22) = mass_matrix(p, q2)
    C1, C2 = coriolis(p, q2, dq1, dq2)
    G1, G2 = gravity(p, q1, q2)
    S1 = stop_torque(q1, dq1, p.q1_min, p.q1_max, p.K_stop, p.D_stop)
    S2 = stop_torque(q2, dq2, p.q2_min, p.q2_max, p.K_stop, p.D_stop)
    r1 = p.Kt * i1 + T1 - C1 - G1 - p.b * dq1 + S1
    r2 = p.Kt * i2 + T2 - C2 - G2 - p.b * dq2 + S2
    det = M11 * M22 - M12 * M12
    ddq1 = (M22 * r1 - M12 * r2) / det
    ddq2 = (M11 * r2 - M12 * r1) / det
    di = []
    for u, i, dq, sto in ((U[0], i1, dq1, STO[0]), (U[1], i2, dq2, STO[1])):
        if sto >= STO_ON:     # Eq. P10: power stage off, armature closed through R_brake
            di.append((-(p.RA + p.R_brake) * i - p.Ke * dq) / p.LA)
        else:                 # Eq. P8
            di.append((u - p.RA * i - p.Ke * dq) / p.LA)
    return (dq1, dq2, ddq1, ddq2, di[0], di[1])


def energy(p: PlantParameters, x) -> float:
    """Mechanical energy ``1/2 dq^T M dq + V(q)`` (V = 0 with the arm horizontal at q1 = pi/2)."""
    q1, q2, dq1, dq2 = x[:4]
    (M11, M12), (_, M22) = mass_matrix(p, q2)
    kinetic = 0.5 * (M11 * dq1 * dq1 + 2 * M12 * dq1 * dq2 + M22 * dq2 * dq2)
    a, c = gravity_factors(p)
    return kinetic - a * math.cos(q1) - c * math.cos(q1 + q2)


def holding_current(p: PlantParameters, q1: float, q2: float) -> Tuple[float, float]:
    """Currents whose motor torque ``Kt i`` balances gravity at pose ``q`` (no wearer force)."""
    G1, G2 = gravity(p, q1, q2)
    return (G1 / p.Kt, G2 / p.Kt)


# --------------------------------------------------------------------------------------
# Fast stepper: the same equations with constants folded and everything in locals.
# --------------------------------------------------------------------------------------

#: Order of the folded constants shared with the compiled core (exoplant_core.c, enum).
CORE_CONSTANTS = ("l1", "l2", "Kf_x", "Kf_y", "Kf_z", "A11", "B11", "A12", "B12", "A22",
                  "H", "Ga", "Gc", "Kt", "b", "inv_LA", "RA_LA", "Ke_LA",
                  "q1_min", "q1_max", "q2_min", "q2_max", "K_stop", "D_stop", "RB_LA")


def core_layout() -> dict:
    """Every enumerator of ``exoplant_core.c`` -> (its value as :data:`CORE_CONSTANTS` makes
    it, the name it stands for): each constant in capitals without underscores at its
    position (``inv_LA`` is ``INVLA``), ``NPAR`` their number, and the FMU array's ``F_*``
    (:data:`F_X` ...). ``tools/build_fmus.py`` checks the C source against this, field by
    field, before it builds the core."""
    layout = {name.upper().replace("_", ""): (k, f"CORE_CONSTANTS[{k}] {name}")
              for k, name in enumerate(CORE_CONSTANTS)}
    layout["NPAR"] = (len(CORE_CONSTANTS), "len(CORE_CONSTANTS)")
    # the FMU's one array (enum F_*, the front-end's compiled step): the module's F_* names
    layout.update({name: (globals()[name], name) for name in _FMU_ARRAY})
    return layout


def core_constants(p: PlantParameters) -> Tuple[float, ...]:
    """Fold Eqs. P1a-c and P8 into the constants of :data:`CORE_CONSTANTS`.

    ``M11 = A11 + B11 cos q2``, ``M12 = A12 + B12 cos q2``, ``M22 = A22``, ``h = H sin q2``,
    ``G1 = Ga sin q1 + Gc sin(q1+q2)``, ``G2 = Gc sin(q1+q2)``; Eq. P10 ``RB_LA = (RA +
    R_brake)/LA``; Eq. P11 the stops as given.
    """
    l1, l2, mL = p.l1, p.l2, p.m_load
    A11 = (p.I1 + p.I2 + p.m1 * p.lc1 ** 2 + p.m2 * (l1 ** 2 + p.lc2 ** 2)
           + mL * (l1 ** 2 + l2 ** 2) + p.Jr)
    B11 = 2.0 * (p.m2 * l1 * p.lc2 + mL * l1 * l2)
    A12 = p.I2 + p.m2 * p.lc2 ** 2 + mL * l2 ** 2
    A22 = A12 + p.Jr
    inv_LA = 1.0 / p.LA
    return (l1, l2, p.Kf_x, p.Kf_y, p.Kf_z, A11, B11, A12, 0.5 * B11, A22, 0.5 * B11,
            *gravity_factors(p), p.Kt, p.b, inv_LA, p.RA * inv_LA, p.Ke * inv_LA,
            p.q1_min, p.q1_max, p.q2_min, p.q2_max, p.K_stop, p.D_stop,
            (p.RA + p.R_brake) * inv_LA)


def substeps(h: float) -> int:
    """Number of RK4 sub-steps for a communication step ``h`` [s]."""
    return max(1, math.ceil(h * 1000.0 * SUBSTEPS_PER_MS - 1e-9))


def python_step(c: Tuple[float, ...], x, inputs, h: float, n: int):
    """One communication step ``h`` by RK4 with ``n`` sub-steps, in Python floats.

    ``c`` from :func:`core_constants`, ``x`` the state, ``inputs = (u1, u2, qh1, qh2, dqh1,
    dqh2, sto1, sto2)``; ``U`` and the safe-torque-off flags are held and ``q_H`` moves
    linearly over the step (Eq. P9). A joint with ``sto >= STO_ON`` has its power stage off
    (Eq. P10); the stops act beyond their angles (Eq. P11). Inside the range and with the
    drives on, the arithmetic is that of the model without either, operation for operation.
    """
    sin, cos = math.sin, math.cos
    (l1, l2, Kfx, Kfy, Kfz, A11, B11, A12, B12, A22, H, Ga, Gc, Kt, b, inv_LA, RA_LA, Ke_LA,
     q1_min, q1_max, q2_min, q2_max, Ks, Ds, RB_LA) = c
    u1, u2, qh1, qh2, dqh1, dqh2, sto1, sto2 = inputs
    off1, off2 = sto1 >= STO_ON, sto2 >= STO_ON

    def f(q1, q2, dq1, dq2, i1, i2, qh1, qh2):
        s1, c1 = sin(q1), cos(q1)
        q12 = q1 + q2
        s12, c12 = sin(q12), cos(q12)
        s2, c2 = sin(q2), cos(q2)
        qh12 = qh1 + qh2
        # Eqs. P3-P5: F_HM = K_f (p_H - p_M)
        Jx2, Jy2 = l2 * c12, l2 * s12
        Jx1, Jy1 = l1 * c1 + Jx2, l1 * s1 + Jy2
        Fx = Kfx * (l1 * sin(qh1) + l2 * sin(qh12) - l1 * s1 - l2 * s12)
        Fy = Kfy * (l1 * (c1 - cos(qh1)) + l2 * (c12 - cos(qh12)))
        Tz = Kfz * (qh12 - q12)
        # Eqs. P6-P7: T_HM = J^T F_HM;  Eqs. P1-P2: M ddq = Kt i + T_HM - C - G - b dq
        hs = H * s2
        gs = Gc * s12
        r1 = (Kt * i1 + Jx1 * Fx + Jy1 * Fy + Tz + hs * (2.0 * dq1 + dq2) * dq2
              - Ga * s1 - gs - b * dq1)
        r2 = Kt * i2 + Jx2 * Fx + Jy2 * Fy + Tz - hs * dq1 * dq1 - gs - b * dq2
        # Eq. P11: the stops, one-sided spring-dampers beyond the range (no term inside it)
        if q1 < q1_min:
            r1 = r1 + max(0.0, Ks * (q1_min - q1) - Ds * dq1)
        elif q1 > q1_max:
            r1 = r1 - max(0.0, Ks * (q1 - q1_max) + Ds * dq1)
        if q2 < q2_min:
            r2 = r2 + max(0.0, Ks * (q2_min - q2) - Ds * dq2)
        elif q2 > q2_max:
            r2 = r2 - max(0.0, Ks * (q2 - q2_max) + Ds * dq2)
        M11 = A11 + B11 * c2
        M12 = A12 + B12 * c2
        inv_det = 1.0 / (M11 * A22 - M12 * M12)
        return (dq1, dq2,
                (A22 * r1 - M12 * r2) * inv_det,
                (M11 * r2 - M12 * r1) * inv_det,
                # Eq. P8, or Eq. P10 with the power stage off
                -RB_LA * i1 - Ke_LA * dq1 if off1 else u1 * inv_LA - RA_LA * i1 - Ke_LA * dq1,
                -RB_LA * i2 - Ke_LA * dq2 if off2 else u2 * inv_LA - RA_LA * i2 - Ke_LA * dq2)

    dt = h / n
    half = 0.5 * dt
    sixth = dt / 6.0
    q1, q2, w1, w2, i1, i2 = x
    for k in range(n):
        t0 = k * dt
        a1, a2 = qh1 + dqh1 * t0, qh2 + dqh2 * t0
        m1, m2 = a1 + dqh1 * half, a2 + dqh2 * half
        e1, e2 = a1 + dqh1 * dt, a2 + dqh2 * dt
        k1 = f(q1, q2, w1, w2, i1, i2, a1, a2)
        k2 = f(q1 + half * k1[0], q2 + half * k1[1], w1 + half * k1[2], w2 + half * k1[3],
               i1 + half * k1[4], i2 + half * k1[5], m1, m2)
        k3 = f(q1 + half * k2[0], q2 + half * k2[1], w1 + half * k2[2], w2 + half * k2[3],
               i1 + half * k2[4], i2 + half * k2[5], m1, m2)
        k4 = f(q1 + dt * k3[0], q2 + dt * k3[1], w1 + dt * k3[2], w2 + dt * k3[3],
               i1 + dt * k3[4], i2 + dt * k3[5], e1, e2)
        q1 += sixth * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0])
        q2 += sixth * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1])
        w1 += sixth * (k1[2] + 2.0 * (k2[2] + k3[2]) + k4[2])
        w2 += sixth * (k1[3] + 2.0 * (k2[3] + k3[3]) + k4[3])
        i1 += sixth * (k1[4] + 2.0 * (k2[4] + k3[4]) + k4[4])
        i2 += sixth * (k1[5] + 2.0 * (k2[5] + k3[5]) + k4[5])
    return (q1, q2, w1, w2, i1, i2)


#: File name of the compiled core next to this module (built by ``make fmus``).
CORE_LIBRARY = "libexoplant_core.so"


class Core(NamedTuple):
    """The compiled core's functions (exoplant_core.c)."""

    step: object            # exoplant_step(par, x, in, h, n)
    advance: object         # exoplant_advance(par, x, in, h, n, limits): step, limits checked
    outputs: object         # exoplant_outputs(par, x, qh, out)
    fmu_step: object        # exoplant_fmu_step(array)'s address, for the FMU's front-end
    fmu_outputs: object     # exoplant_fmu_outputs(array)'s address (both None: an older core)


#: the layout of the core's one array (exoplant_core.c, enum F_*): the constants, then
F_X = len(CORE_CONSTANTS)           # the state (6)
F_IN = F_X + 6                      # u1, u2, qh1, qh2, dqh1, dqh2, sto1, sto2
F_FB = F_IN + 8                     # fb1, fb2, U_fb1, U_fb2
F_H, F_HC, F_N = F_FB + 4, F_FB + 5, F_FB + 6    # h; the h whose sub-step count is F_N
F_LIMITS = F_N + 1                  # Stepper.LIMITS (6)
F_QH = F_LIMITS + 6                 # qh1, qh2 for the outputs
F_OUT = F_QH + 2                    # the 13 outputs
F_LEN = F_OUT + 13
_FMU_ARRAY = ("F_X", "F_IN", "F_FB", "F_H", "F_HC", "F_N", "F_LIMITS", "F_QH", "F_OUT", "F_LEN")


def load_core(folder: str | None = None):
    """Load the compiled core (:class:`Core`) from ``folder`` (default: this module's folder)
    or return None.

    The library is a plain C shared object (no Python ABI), built by ``tools/build_fmus.py``
    for the build machine's platform; elsewhere the Python twin runs instead.
    """
    import ctypes
    import os
    path = os.path.join(folder or os.path.dirname(os.path.abspath(__file__)), CORE_LIBRARY)
    if not os.path.exists(path):
        return None
    try:
        lib = ctypes.CDLL(path)
        core = Core(lib.exoplant_step, lib.exoplant_advance, lib.exoplant_outputs, None, None)
    except (OSError, AttributeError):   # not loadable, or built from an older source
        return None
    try:                # the FMU functions on one array (a core built before them: none)
        if lib.exoplant_fmu_len() == F_LEN:
            address = lambda fn: ctypes.cast(fn, ctypes.c_void_p).value     # noqa: E731
            core = core._replace(fmu_step=address(lib.exoplant_fmu_step),
                                 fmu_outputs=address(lib.exoplant_fmu_outputs))
    except AttributeError:
        pass
    dptr = ctypes.POINTER(ctypes.c_double)
    core.step.argtypes = [dptr, dptr, dptr, ctypes.c_double, ctypes.c_int]
    # advance and outputs are called by the Stepper with ctypes objects only (arrays,
    # c_double, c_int): without argtypes a call costs about half as much
    core.step.restype = core.advance.restype = ctypes.c_int
    core.outputs.restype = None
    return core


class Stepper:
    """Advance the plant state over one communication step, compiled core when available.

    ``Stepper(p).step(x, inputs, h)`` returns the new state tuple; both back ends run the
    same RK4 with :func:`substeps` sub-steps (README "Integrator"). ``inputs`` are ``(u1, u2,
    qh1, qh2, dqh1, dqh2)``, optionally followed by the safe-torque-off flags ``sto1, sto2``
    (default 0: the drives on).
    Raises :class:`DivergenceError` when the state is no longer finite or leaves its range.
    """

    #: beyond these the model is meaningless (rad, rad/s, A): the run is an error.
    LIMITS = (1.0e3, 1.0e3, 1.0e5, 1.0e5, 1.0e6, 1.0e6)

    def __init__(self, p: PlantParameters, use_core: bool | None = None, folder: str | None = None):
        import ctypes
        p.validate()
        self.params = p
        self.constants = core_constants(p)
        core = load_core(folder) if use_core in (None, True) else None
        if use_core and core is None:
            raise RuntimeError(f"compiled core {CORE_LIBRARY} not found or not loadable; "
                               "run 'make fmus' to build it")
        self._core = core
        self.compiled = core is not None
        self._h = self._n = self._h_n = None   # the last step size, its sub-steps (and as C)
        #: the state tuple the compiled core's ``_x`` holds (the last one returned)
        self._last = None
        if core is not None:     # one array (F_*), each part a view of it
            array = ctypes.c_double
            self._buf = (array * F_LEN)()
            view = lambda at, n: (array * n).from_buffer(self._buf, at * 8)   # noqa: E731
            self._c = view(0, len(self.constants))
            self._c[:] = self.constants
            self._x = view(F_X, 6)
            self._in = view(F_IN, 8)
            self._qh = view(F_QH, 2)
            self._out = view(F_OUT, len(OUTPUT_NAMES))
            self._limits = view(F_LIMITS, 6)
            self._limits[:] = self.LIMITS

    def step(self, x, inputs, h: float):
        """The state after the step from ``x`` (None: the state the compiled core holds,
        :meth:`state`) with ``inputs`` held, as a tuple."""
        if h != self._h:
            import ctypes
            self._h, self._n = h, substeps(h)
            self._h_n = (ctypes.c_double(h), ctypes.c_int(self._n))
            if self._core is not None:
                self._buf[F_HC], self._buf[F_N] = h, self._n
        n = self._n
        if len(inputs) == 6:
            inputs = (*inputs, 0.0, 0.0)
        if self._core is not None:
            if x is not self._last and x is not None:    # else the core holds x already
                self._x[:] = x
            self._last = None
            self._in[:] = inputs
            bad = self._core.advance(self._c, self._x, self._in, *self._h_n, self._limits)
            new = tuple(self._x)
        else:
            new = python_step(self.constants, x, inputs, h, n)
            bad = not all(map(math.isfinite, new)) or any(
                abs(v) > lim for v, lim in zip(new, self.LIMITS))
        if bad:
            names = ("q1", "q2", "dq1", "dq2", "i1", "i2")
            worst = ", ".join(f"{n_}={v:.6g}" for n_, v in zip(names, new))
            raise DivergenceError(f"the plant state diverged ({worst}); the step was "
                                  "rejected. Check the controller's gains and U_max, "
                                  "or the step size")
        self._last = new
        return new

    def outputs(self, x, qh1: float, qh2: float) -> list:
        """:func:`outputs` of this stepper's parameters at state ``x`` and the wearer's pose
        ``(qh1, qh2)``, as a list; the compiled core's ``exoplant_outputs`` when loaded (the
        same values to the bit)."""
        if self._core is None:
            return list(outputs(self.params, x, (qh1, qh2)))
        if x is not self._last and x is not None:
            self._x[:] = x
            self._last = x if type(x) is tuple else None
        qh = self._qh
        qh[0] = qh1
        qh[1] = qh2
        self._core.outputs(self._c, self._x, qh, self._out)
        return self._out[:]

    def state(self) -> tuple:
        """The state the compiled core holds (the last one it computed or was given)."""
        return tuple(self._x)

    def compiled_step(self):
        """The compiled core's array and its FMU functions (exoplant_core.c, enum F_*) for
        the FMU's front-end; None for the Python twin."""
        import ctypes
        if self._core is None or self._core.fmu_step is None:
            return None
        return dict(ctx=ctypes.addressof(self._buf), n_ctx=F_LEN, step=self._core.fmu_step,
                    outputs=self._core.fmu_outputs, in_at=F_IN, h_at=F_H, qh_at=F_QH,
                    out_at=F_OUT)
