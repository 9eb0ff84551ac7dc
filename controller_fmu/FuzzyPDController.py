"""FuzzyPDController: FMI 2.0 co-simulation slave around ``fuzzypd_model`` (pythonfmu).

Only the controller's tables and life cycle live here, on the slave base (``fuzzypd_slave_base``,
fmu_common/slave_base.py: registration, values, failure handling); the law is
``fuzzypd_model`` (README Eqs. 1-7)
and the fuzzy scheduler ``fuzzypd_rules`` (README Eqs. F1-F9), stepped with its state by
``fuzzypd_core``: the compiled core shipped in ``resources/``, or where it cannot be loaded the
Python twin (same results, slower; a warning is logged when initialization ends). Names,
causalities and units follow docs/MODEL.md section 4.

Timing (README "Timing"), that of a digital controller: ``doStep(t_k, h)`` samples the inputs
set at ``t_k``, evaluates the law on them, commits the step (PI integral with anti-windup,
previous ``T_HM`` for the backward difference, saturation counters) and outputs the result
from ``t_(k+1)`` on. No output depends directly on an input (ModelStructure says so), so every
master, whatever its exchange order, sees the same controller; before the first step the
outputs are the law at zero inputs (``U = 0``). The ``saturation_count`` outputs count
committed steps.

Bad input never becomes garbage: a NaN or infinite input turns the drive off (``U = 0``, the
gains NaN) and makes ``doStep`` fail (returns False) with a message at fmi2Error status naming
the variable; the instance then stays failed. So do finite inputs so large that the law
overflows (``U`` or ``dT_HM/dt`` not finite: ``|T_HM|`` near 1e305 N.m), the message naming
the four inputs. An inadmissible tunable parameter fails the next
``doStep`` the same way (a fixed one set after initialization is refused by the FMU's
front-end before it gets here). An inadmissible parameter is refused when initialization
ends, as the plant does: logged at fmi2Error status, naming it and its bound, and every
``doStep`` then fails. Nothing is raised (pythonfmu 0.7 would return fmi2Fatal). The
front-end (fmu_common/fmu_frontend.c) returns fmi2Error from the call that logged the error.
"""
import math

import fuzzypd_core as core
import fuzzypd_model as model
import fuzzypd_slave_base as base
from pythonfmu import Integer
from pythonfmu.enums import Fmi2Status

_INF = math.inf
JOINTS = model.JOINTS

#: Outputs when the law cannot be evaluated (non-finite input, refused parameters): the drive
#: off (U = 0 V, so that whatever is stepped next fails for its own reason, not ours) and the
#: gains NaN; the next doStep fails and says why.
_NO_LAW = (0.0, 0.0, math.nan, math.nan, math.nan, math.nan)


def _output_values(ev):
    """The Real outputs of an evaluation, in value-reference order (model.OUTPUTS)."""
    return (ev.U[0], ev.U[1], ev.Kp1[0], ev.Kd1[0], ev.Kp1[1], ev.Kd1[1])


class FuzzyPDController(base.SlaveBase):
    """Direct force control per joint: fuzzy-PD outer loop on T_HM, PI inner loop on T_L."""

    description = ("Direct force controller of a 2-DOF upper-limb exoskeleton: fuzzy adaptive PD "
                   "on the interaction torque, PI on the motor torque with anti-windup "
                   "(JVE 2018, doi 10.21595/jve.2017.18610, Eqs. 10-15)")
    refusals = (model.ParameterError,)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        defaults = model.ControllerParameters().flat()
        self._add_parameters(model.PARAMETER_INFO, defaults)     # the Real ones
        self._add_inputs(model.INPUTS)
        self._add_outputs(model.OUTPUTS)
        # Integer outputs: committed steps with a fuzzy input outside its universe (clipped)
        self._count_index = {}    # value reference -> joint of the Integer outputs
        for k, joint in enumerate(JOINTS):
            vr = self._register(Integer(
                f"{joint}.saturation_count", causality=base.OUTPUT, variability=base.DISCRETE,
                description=(f"{joint}: committed steps at which T_e or dT_e/dt lay outside its "
                             "universe and was clipped to it (Eq. F1); 0 when fuzzy = false"),
                getter=(lambda k=k: self._law.saturation_count[k])), depends=())
            self._count_index[vr] = k
        self._fuzzy_vr = self._add_flag("fuzzy", defaults["fuzzy"],
                                        model.PARAMETER_INFO["fuzzy"]["description"])
        self._stale = True        # outputs not yet computed (before the first doStep only)
        # the law with its state (fuzzypd_core); no law until the parameters are read
        self._law = core.TwinStepper(None)

    # ---------------------------------------------------------------- life cycle
    def _start(self):
        self._law = core.stepper(None, folder=self.resources)
        if not self._law.compiled:
            self.log("compiled core not available for this platform: running the Python "
                     "twin of the control law (same results, slower)", Fmi2Status.warning)
        self._law.retune(model.make_law(self._read_parameters()))

    def _retune(self):
        self._law.retune(model.make_law(self._read_parameters()))

    def do_step(self, current_time, step_size):
        if (self._failed is not None or self._params_changed
                or not 0.0 < step_size < _INF) and not self._may_step(current_time, step_size):
            return False
        v = self._v
        THM0, THM1, TL0, TL1 = v[self._in_slice]
        try:               # evaluates and commits (fuzzypd_core), the state untouched if raised
            out = self._law.step(THM0, THM1, TL0, TL1, step_size)
        except model.NonFiniteInputError as err:
            return self._no_law(current_time, str(err))
        except ValueError:                # the fuzzy inference given the NaN of an overflow
            out = None
        if out is None or self._law.overflowed():
            sent = self._values_text(model.INPUTS, (THM0, THM1, TL0, TL1))
            return self._no_law(current_time, f"the inputs {sent} overflow the law (U or "
                                "dT_HM/dt is not finite): no torque of the system is this "
                                "large; check what feeds them")
        v[self._out_slice] = out
        self._stale = False
        return True

    def _no_law(self, current_time, why):
        """Fail the step on inputs the law cannot take: the drive off (``_NO_LAW``)."""
        self._v[self._out_slice] = _NO_LAW
        self._stale = False
        return self._fail(f"at t = {current_time:.6g} s: {why}; the step was rejected")

    def _fast_step(self):
        """The core's step for the front-end (fmu_common/fmu_fastpath.h): ``do_step`` of a
        compiled law, from the inputs (THM0, THM1, TL0, TL1 in value-reference order) to the
        outputs, and the saturation counts; a step the core leaves to the twin or whose law
        overflowed comes back to ``do_step``. None with the twin."""
        law = self._law
        c = law.compiled_step() if law.compiled else None
        if c is None:
            return None
        s, o = self._in_slice, self._out_slice
        owner = (("_law", law),)
        step = (c["fn"], owner + (("_failed", None), ("_params_changed", False)),
                tuple(range(s.start, s.stop)), c["in_at"], tuple(range(o.start, o.stop)),
                c["out_at"], c["h_at"], c["flag_at"], (("_stale", False),), None)
        counts = tuple((vr, c["counts_at"][k]) for vr, k in self._count_index.items())
        return (c["ctx"], c["n_ctx"], step, None, (owner, counts))

    def get_integer(self, vrs):
        counts, index = self._law.saturation_count, self._count_index
        try:                       # the counters, read every step: no per-variable getter
            return [counts[index[r]] for r in vrs]
        except KeyError:
            return super().get_integer(vrs)

    # ---------------------------------------------------------------- FMU state
    def _get_fmu_state(self):
        return dict(super()._get_fmu_state(), state=self._law.state.to_json())

    def _set_fmu_state(self, state):
        super()._set_fmu_state(state)
        self._law = core.stepper(None, model.ControllerState.from_json(state["state"]),
                                 folder=self.resources)
        if self._initialized and not self._params_changed:
            try:
                self._law.retune(model.make_law(self._read_parameters()))
            except model.ParameterError:
                pass                    # a refused instance: _failed says why

    # ---------------------------------------------------------------- helpers
    def _read_parameters(self):
        values = self._parameter_values()
        values["fuzzy"] = self._v[self._fuzzy_vr]
        p = model.ControllerParameters.from_flat(values)
        p.validate()
        return p

    def _update_outputs(self):
        """The outputs before the first doStep: the law at zero inputs (``first_output``)."""
        try:
            law = self._law.law or model.make_law(self._read_parameters())
            ev = model.first_output(law)
            out = _output_values(ev)
        except model.ParameterError:
            out = _NO_LAW
        self._v[self._out_slice] = out
        self._stale = False
