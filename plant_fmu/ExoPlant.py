"""ExoPlant: FMI 2.0 co-simulation slave around ``exoplant_model`` (pythonfmu).

Only the plant's tables and life cycle live here, on the slave base (``exoplant_slave_base``,
fmu_common/slave_base.py: registration, values, failure handling); the physics is
``exoplant_model`` (README Eqs. P1-P12; P12, the command selector, is applied in do_step
before the stepper, with ``exoplant_model.selected_voltage``). Variable names, causalities and units follow
docs/MODEL.md section 4.

Bad input never becomes garbage: a NaN or infinite input, a diverging state or a refused
tunable parameter makes ``doStep`` fail (returns False) with a message at fmi2Error status
naming the variable; the instance then stays failed. A non-physical parameter is refused when
initialization ends: logged at fmi2Error status, naming the parameter and its bound, and every
``doStep`` then fails. Nothing is raised (pythonfmu 0.7 would return fmi2Fatal). The FMU's
front-end (fmu_common/fmu_frontend.c) returns fmi2Error from the call during which an error was
logged: from ``fmi2DoStep`` or ``fmi2ExitInitializationMode``.
"""
import math

import exoplant_model as model
import exoplant_slave_base as base
from exoplant_model_common import WEARER_MOTION
from pythonfmu.enums import Fmi2Status

_INF = math.inf
_isfinite = math.isfinite

JOINTS = ("shoulder", "elbow")

#: (name, unit, description) of the inputs, in value-reference order: the first six after the
#: parameters, the safe-torque-off flags (README Eq. P10) after the outputs, so that the value
#: references of the earlier variables did not move when they were added.
INPUTS = (
    ("shoulder.U", "V", "armature voltage of the shoulder motor (held over the step)"),
    ("elbow.U", "V", "armature voltage of the elbow motor (held over the step)"),
    *WEARER_MOTION,            # from HumanMotion
    ("shoulder.STO", "1", "safe torque off, shoulder: 0 drive enabled, >= 0.5 power stage off "
     "and armature closed through R_brake (dynamic braking); held over the step"),
    ("elbow.STO", "1", "safe torque off, elbow: 0 drive enabled, >= 0.5 power stage off and "
     "armature closed through R_brake (dynamic braking); held over the step"),
)
#: the drives' second command input (README Eq. P12), after the parameters added with STO:
#: the selector and the voltage a safety supervisor's fallback law commands
FALLBACK_INPUTS = (
    ("shoulder.fallback", "1", "command selector, shoulder: 0 the drive applies shoulder.U, "
     ">= 0.5 it applies shoulder.U_fallback; held over the step"),
    ("elbow.fallback", "1", "command selector, elbow: 0 the drive applies elbow.U, >= 0.5 it "
     "applies elbow.U_fallback; held over the step"),
    ("shoulder.U_fallback", "V", "armature voltage of the shoulder motor while "
     "shoulder.fallback is set (a safety supervisor's fallback law)"),
    ("elbow.U_fallback", "V", "armature voltage of the elbow motor while elbow.fallback is set"),
)
#: how many of INPUTS come right after the parameters
FIRST_INPUTS = 6

#: (name, unit, description, direct feedthrough from these inputs)
OUTPUTS = (
    ("shoulder.qM", "rad", "exoskeleton shoulder angle q1", ()),
    ("elbow.qM", "rad", "exoskeleton elbow angle q2", ()),
    ("shoulder.dqM", "rad/s", "exoskeleton shoulder angular velocity", ()),
    ("elbow.dqM", "rad/s", "exoskeleton elbow angular velocity", ()),
    ("shoulder.iA", "A", "shoulder armature current", ()),
    ("elbow.iA", "A", "elbow armature current", ()),
    ("shoulder.TL", "N.m", "shoulder motor torque T_L = Kt i (Eq. P8)", ()),
    ("elbow.TL", "N.m", "elbow motor torque T_L = Kt i (Eq. P8)", ()),
    ("shoulder.THM", "N.m", "interaction torque on the shoulder, T_HM = J^T F_HM (Eq. P6)",
     ("shoulder.qH", "elbow.qH")),
    ("elbow.THM", "N.m", "interaction torque on the elbow, T_HM = J^T F_HM (Eq. P6)",
     ("shoulder.qH", "elbow.qH")),
    ("Fx", "N", "interaction force along x, F_HM = K_f (p_H - p_M) (Eq. P3)",
     ("shoulder.qH", "elbow.qH")),
    ("Fy", "N", "interaction force along y (Eq. P3)", ("shoulder.qH", "elbow.qH")),
    ("Tz", "N.m", "interaction torque about z (Eq. P3)", ("shoulder.qH", "elbow.qH")),
)

#: parameters that may change during a run (the load picked up or put down).
TUNABLE = frozenset({"m_load"})


class ExoPlant(base.SlaveBase):
    """2-DOF upper-limb exoskeleton, DC motors, point load and the wearer's spring."""

    description = ("2-DOF upper-limb exoskeleton (shoulder, elbow) with DC motors, a point load "
                   "and a spring to the wearer (JVE 2018, doi 10.21595/jve.2017.18610, Eqs. 1-8)")
    feedthrough = True            # T_HM, F_HM follow q_H at once (Eqs. P3, P6)
    refusals = (model.ParameterError,)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        info = model.PARAMETER_INFO
        self._add_parameters({n: i for n, i in info.items() if n not in model.ADDED_PARAMETERS},
                             tunable=TUNABLE)
        self._add_inputs(INPUTS[:FIRST_INPUTS])
        self._add_outputs(OUTPUTS)
        sto = [self._add_real(n, 0.0, u, d, base.INPUT, base.CONTINUOUS)
               for n, u, d in INPUTS[FIRST_INPUTS:]]
        self._add_parameters({n: info[n] for n in model.ADDED_PARAMETERS}, tunable=TUNABLE)
        fb = [self._add_real(n, 0.0, u, d, base.INPUT, base.CONTINUOUS)
              for n, u, d in FALLBACK_INPUTS]
        # the drives' inputs after U: shoulder.STO, elbow.STO; the selectors and U_fallback
        # (each group contiguous; one attribute: the slave keeps at most 29, tests/test_slave_base)
        self._drive = (slice(sto[0], sto[-1] + 1), slice(fb[0], fb[-1] + 1))
        self._x = (0.0,) * 6
        self._stale = True        # outputs need recomputing from state and inputs
        self._params = None
        self._stepper = None

    # ---------------------------------------------------------------- life cycle
    def _start(self):
        j = self._in_slice.start + 2    # shoulder.qH, elbow.qH
        q1, q2 = self._v[j], self._v[j + 1]
        self._x = (q1, q2, 0.0, 0.0, 0.0, 0.0)
        self._params = self._read_parameters()
        self._stepper = model.Stepper(self._params, folder=self.resources)
        if not self._stepper.compiled:
            self.log("compiled core not available for this platform: running the Python "
                     "twin of the integrator (same results, slower)", Fmi2Status.warning)
        if not (math.isfinite(q1) and math.isfinite(q2)):
            raise base.Refused("the initial human pose (shoulder.qH, elbow.qH) = "
                               f"({q1!r}, {q2!r}) rad is not finite; set finite angles "
                               "before initialization ends")
        # docs/MODEL.md section 1: the exoskeleton starts at the wearer's pose, at rest, no current.

    def _retune(self):
        self._params = self._read_parameters()
        self._x = self._state()         # the new stepper starts from the old one's state
        self._stepper = model.Stepper(self._params, folder=self.resources)

    def do_step(self, current_time, step_size):
        if (self._failed is not None or self._params_changed
                or not 0.0 < step_size < _INF) and not self._may_step(current_time, step_size):
            return False
        sto, fb = self._drive
        inputs = self._v[self._in_slice] + self._v[sto]                 # U, qH, dqH, STO
        if not (_isfinite(sum(inputs))       # one test in the common case; which one if not
                or self._inputs_finite(INPUTS, inputs, current_time)):
            return False
        fb = self._v[fb]
        if fb[0] != 0.0 or fb[1] != 0.0:     # a selector set (Eq. P12): which voltage is applied
            inputs = self._select(inputs, fb, current_time)
            if inputs is None:
                return False
        x0 = self._state()
        try:
            x = self._stepper.step(x0, inputs, step_size)
        except model.DivergenceError as err:
            self._x = x0                # a rejected step leaves the state as it was
            return self._fail(f"at t = {current_time:.6g} s: {err}")
        self._x = None if self._stepper.compiled else x     # None: the core holds it
        self._time = current_time + step_size
        self._stale = True
        return True

    def _select(self, inputs, fb, current_time):
        """Eq. P12: each joint's voltage from U or, where its selector is set, U_fallback;
        None (the step failed, naming the input) for a non-finite selector or a non-finite
        voltage it selects."""
        if not self._inputs_finite(FALLBACK_INPUTS[:2], fb[:2], current_time):
            return None
        for j in (0, 1):
            if fb[j] >= model.FALLBACK_ON and not self._inputs_finite(
                    FALLBACK_INPUTS[2 + j:3 + j], fb[2 + j:3 + j], current_time):
                return None
            inputs[j] = model.selected_voltage(inputs[j], fb[j], fb[2 + j])
        return inputs

    # ---------------------------------------------------------------- FMU state
    def _get_fmu_state(self):
        return dict(super()._get_fmu_state(), x=list(self._state()))

    def _set_fmu_state(self, state):
        super()._set_fmu_state(state)
        self._x = tuple(float(value) for value in state["x"])
        if self._initialized and self._failed is None:
            self._params = self._read_parameters()
            self._stepper = model.Stepper(self._params, folder=self.resources)
        self._stale = True

    # ---------------------------------------------------------------- fast path
    def _fast_step(self):
        """The compiled core's step and outputs for the front-end (fmu_common/fmu_fastpath.h):
        ``do_step`` while the core holds the state (``_x`` None) and no selector is set (the
        core gives anything else back to ``do_step``), ``_update_outputs`` once initialized.
        None with the Python twin."""
        st = self._stepper
        c = st.compiled_step() if st is not None and self._x is None else None
        if c is None:
            return None
        sto, fb = self._drive
        span = lambda s: tuple(range(s.start, s.stop))       # noqa: E731
        owner = (("_stepper", st), ("_x", None))
        step = (c["step"], owner + (("_failed", None), ("_params_changed", False)),
                span(self._in_slice) + span(sto) + span(fb), c["in_at"], (), c["out_at"],
                c["h_at"], -1, (("_stale", True),), "_time")
        j = self._in_slice.start + 2    # shoulder.qH, elbow.qH
        outputs = (c["outputs"], owner + (("_initialized", True),), (j, j + 1), c["qh_at"],
                   span(self._out_slice), c["out_at"], -1, -1, (("_stale", False),), None)
        return (c["ctx"], c["n_ctx"], step, outputs, None)

    # ---------------------------------------------------------------- helpers
    def _state(self):
        """The state as a tuple: ``_x``, or the compiled core's when it holds it."""
        return self._x if self._x is not None else self._stepper.state()

    def _read_parameters(self):
        p = model.PlantParameters(**self._parameter_values())
        p.validate()
        return p

    def _update_outputs(self):
        """The 13 outputs from the state and the wearer's pose (``exoplant_model.outputs``):
        once per step, by the compiled core when the stepper has it, into the output slice
        that ``get_real`` hands over as one list."""
        v = self._v
        j = self._in_slice.start + 2    # shoulder.qH, elbow.qH
        if self._initialized and self._stepper is not None:
            v[self._out_slice] = self._stepper.outputs(self._x, v[j], v[j + 1])
        else:   # before initialization ends (or refused): the pose the arm starts from
            qH = (v[j], v[j + 1])
            x = self._x if self._initialized else (qH[0], qH[1], 0.0, 0.0, 0.0, 0.0)
            p = self._params or self._read_parameters_unchecked()
            v[self._out_slice] = model.outputs(p, x, qH)
        self._stale = False

    def _read_parameters_unchecked(self):
        return model.PlantParameters(**self._parameter_values())
