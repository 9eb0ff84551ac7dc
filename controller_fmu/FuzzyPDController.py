"""FuzzyPDController: FMI 2.0 co-simulation slave around ``fuzzypd_model`` (pythonfmu).

Only registration and bookkeeping live here; the law is ``fuzzypd_model`` (README Eqs. 1-7)
and the fuzzy scheduler ``fuzzypd_rules`` (README Eqs. F1-F9). Names, causalities and units
follow docs/MODEL.md section 4.

Timing (README "Timing"), that of a digital controller: ``doStep(t_k, h)`` samples the inputs
set at ``t_k``, evaluates the law on them, commits the step (PI integral with anti-windup,
previous ``T_HM`` for the backward difference, saturation counters) and outputs the result
from ``t_(k+1)`` on. No output depends directly on an input (ModelStructure says so), so every
master, whatever its exchange order, sees the same controller; before the first step the
outputs are the law at zero inputs (``U = 0``). The ``saturation_count`` outputs count
committed steps.

Bad input never becomes garbage: a NaN or infinite input turns the drive off (``U = 0``, the
gains NaN) and makes ``doStep`` fail (returns False) with a message at fmi2Error status naming
the variable; the instance then stays failed. An inadmissible tunable parameter fails the next
``doStep`` the same way (a fixed one set after initialization is refused by the FMU's
front-end before it gets here). An inadmissible parameter is refused when initialization
ends, as the plant does: logged at fmi2Error status, naming it and its bound, and every
``doStep`` then fails. Nothing is raised (pythonfmu 0.7 would return fmi2Fatal). The
front-end (interop/fmu_frontend.c) returns fmi2Error from the call that logged the error.
"""
import math

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Status

import fuzzypd_model as model

JOINTS = model.JOINTS

#: Outputs when the law cannot be evaluated (non-finite input, refused parameters): the drive
#: off (U = 0 V, so that whatever is stepped next fails for its own reason, not ours) and the
#: gains NaN; the next doStep fails and says why.
_NO_LAW = (0.0, 0.0, math.nan, math.nan, math.nan, math.nan)


def _output_values(ev):
    """The Real outputs of an evaluation, in value-reference order (model.OUTPUTS)."""
    return (ev.U[0], ev.U[1], ev.Kp1[0], ev.Kd1[0], ev.Kp1[1], ev.Kd1[1])


class FuzzyPDController(Fmi2Slave):
    """Direct force control per joint: fuzzy-PD outer loop on T_HM, PI inner loop on T_L."""

    author = "exo-cosim testbed"
    description = ("Direct force controller of a 2-DOF upper-limb exoskeleton: fuzzy adaptive PD "
                   "on the interaction torque, PI on the motor torque with anti-windup "
                   "(JVE 2018, doi 10.21595/jve.2017.18610, Eqs. 10-15)")
    version = "0.1.0"
    license = "MIT"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=3.0, step_size=1e-3)
        #: unit, min, max and dependencies per variable, read by tools/build_fmus.py
        self.meta = {}
        self._v = []              # value of every variable, by value reference
        self._param_vr = {}       # Real parameter name -> value reference
        defaults = model.ControllerParameters().flat()
        for name, info in model.PARAMETER_INFO.items():
            if name == "fuzzy":
                continue
            variability = (Fmi2Variability.tunable if info["variability"] == "tunable"
                           else Fmi2Variability.fixed)
            self._param_vr[name] = self._add_real(
                name, defaults[name], info["unit"], info["description"], Fmi2Causality.parameter,
                variability, minimum=info["min"])
        self._in_vr = [self._add_real(n, 0.0, u, d, Fmi2Causality.input,
                                      Fmi2Variability.continuous) for n, u, d in model.INPUTS]
        self._in_vr0 = self._in_vr[0]     # the inputs are contiguous: slices in the hot path
        self._out_vr0 = len(self._v)
        self._all_outputs = list(range(self._out_vr0, self._out_vr0 + len(model.OUTPUTS)))
        for n, u, d, deps in model.OUTPUTS:
            self._add_real(n, 0.0, u, d, Fmi2Causality.output, Fmi2Variability.continuous,
                           depends=deps)
        # Integer outputs: committed steps with a fuzzy input outside its universe (clipped)
        self._count_index = {}    # value reference -> joint of the Integer outputs
        for k, joint in enumerate(JOINTS):
            name = f"{joint}.saturation_count"
            self._v.append(None)
            self._count_index[len(self._v) - 1] = k
            self.register_variable(Integer(
                name, causality=Fmi2Causality.output, variability=Fmi2Variability.discrete,
                description=(f"{joint}: committed steps at which T_e or dT_e/dt lay outside its "
                             "universe and was clipped to it (Eq. F1); 0 when fuzzy = false"),
                getter=(lambda k=k: self._state.saturation_count[k])), nested=False)
            self.meta[name] = dict(unit=None, depends=())
        info = model.PARAMETER_INFO["fuzzy"]
        self._fuzzy = bool(defaults["fuzzy"])
        self._v.append(None)
        self._fuzzy_vr = len(self._v) - 1
        self.register_variable(Boolean(
            "fuzzy", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
            start=self._fuzzy, description=info["description"],
            getter=lambda: self._fuzzy, setter=self._set_fuzzy), nested=False)
        self.meta["fuzzy"] = dict(unit=None)
        self._par_set = frozenset(self._param_vr.values())
        self._tunable_vr = {r for n, r in self._param_vr.items()
                            if model.PARAMETER_INFO[n]["variability"] == "tunable"}
        self._state = model.initial_state()
        self._initialized = False
        self._failed = None
        self._stale = True        # outputs not yet computed (before the first doStep only)
        self._params_changed = False
        self._law = None

    # ---------------------------------------------------------------- registration
    def _add_real(self, name, start, unit, description, causality, variability, minimum=None,
                  depends=None):
        vr = len(self._v)
        self._v.append(float(start))
        kw = dict(causality=causality, variability=variability,
                  description=f"{description} [{unit}]",
                  getter=lambda: self._v[vr], setter=lambda value: self._v.__setitem__(vr, value))
        if causality != Fmi2Causality.output:
            kw["start"] = float(start)
        self.register_variable(Real(name, **kw), nested=False)
        self.meta[name] = dict(unit=unit, min=minimum, depends=depends)
        return vr

    def _set_fuzzy(self, value):
        if self._initialized:
            self._failed = "fixed parameter fuzzy was set after initialization"
            self.log("parameter fuzzy has variability 'fixed': it can only be set before "
                     "initialization ends; the value was not applied and the instance is now "
                     "failed", Fmi2Status.error)
            return
        self._fuzzy = bool(value)
        self._stale = True

    # ---------------------------------------------------------------- FMI callbacks
    def exit_initialization_mode(self):
        # A refusal is logged at fmi2Error here and fails every doStep (see _refuse), as the
        # plant does: raising would make pythonfmu return fmi2Fatal, which aborts some hosts
        # and after which pythonfmu 0.7 releases the slave twice on fmi2FreeInstance.
        self._state = model.initial_state()
        self._initialized = True
        self._stale = True
        try:
            self._law = model.make_law(self._read_parameters())
        except model.ParameterError as err:
            self._law = None
            self._refuse(str(err))

    def do_step(self, current_time, step_size):
        if self._failed is not None:
            return self._fail(f"the instance failed earlier and stays failed ({self._failed}); "
                              "reset or re-instantiate it")
        if not (step_size > 0.0 and math.isfinite(step_size)):
            return self._fail(f"communicationStepSize = {step_size!r} s must be > 0")
        if self._params_changed:
            try:
                self._law = model.make_law(self._read_parameters())
            except model.ParameterError as err:
                return self._fail(f"tunable parameter refused at t = {current_time:.6g} s: {err}")
            self._params_changed = False
        v = self._v
        i0 = self._in_vr0
        THM, TL = (v[i0], v[i0 + 1]), (v[i0 + 2], v[i0 + 3])
        o = self._out_vr0
        try:
            ev = self._law.evaluate(self._state, THM, TL)
        except model.NonFiniteInputError as err:
            v[o:o + 6] = _NO_LAW
            self._stale = False
            return self._fail(f"at t = {current_time:.6g} s: {err}; the step was rejected")
        self._state = self._law.commit(self._state, ev, THM, step_size)
        v[o:o + 6] = _output_values(ev)
        self._stale = False
        return True

    def get_real(self, vrs):
        if self._stale:
            self._update_outputs()
        v = self._v
        if vrs == self._all_outputs:       # what a master reads every step: one slice
            o = self._out_vr0
            return v[o:o + len(self._all_outputs)]
        return [v[r] for r in vrs]

    def get_integer(self, vrs):
        counts, index = self._state.saturation_count, self._count_index
        try:                       # the counters, read every step: no per-variable getter
            return [counts[index[r]] for r in vrs]
        except KeyError:
            return super().get_integer(vrs)

    def set_real(self, vrs, values):
        v = self._v
        if not self._initialized or self._par_set.isdisjoint(vrs):   # inputs: the hot path
            if not self._initialized:
                self._stale = True        # a parameter may have changed the first outputs
            for r, value in zip(vrs, values):
                v[r] = float(value)
            return
        for r, value in zip(vrs, values):
            if r in self._par_set:
                if r not in self._tunable_vr:
                    name = self.vars[r].name
                    self._failed = f"fixed parameter {name} was set after initialization"
                    self.log(f"parameter {name} has variability 'fixed': it can only be set "
                             "before initialization ends; the value was not applied and the "
                             "instance is now failed", Fmi2Status.error)
                    continue
                self._params_changed = True
            v[r] = float(value)

    # ---------------------------------------------------------------- FMU state
    def _get_fmu_state(self):
        return dict(v=list(self._v), fuzzy=self._fuzzy, state=self._state.to_json(),
                    failed=self._failed, initialized=self._initialized,
                    params_changed=self._params_changed, stale=self._stale)

    def _set_fmu_state(self, state):
        self._v = [None if value is None else float(value) for value in state["v"]]
        self._fuzzy = bool(state["fuzzy"])
        self._state = model.ControllerState.from_json(state["state"])
        self._failed = state["failed"]
        self._initialized = bool(state["initialized"])
        self._params_changed = bool(state["params_changed"])
        self._law = None
        if self._initialized and not self._params_changed:
            try:
                self._law = model.make_law(self._read_parameters())
            except model.ParameterError:
                pass                    # a refused instance: _failed says why
        self._stale = bool(state.get("stale", True))

    # ---------------------------------------------------------------- helpers
    def _read_parameters(self):
        values = {n: self._v[r] for n, r in self._param_vr.items()}
        values["fuzzy"] = self._fuzzy
        p = model.ControllerParameters.from_flat(values)
        p.validate()
        return p

    def _update_outputs(self):
        """The outputs before the first doStep: the law at zero inputs (``first_output``)."""
        try:
            law = self._law if self._law is not None else model.make_law(self._read_parameters())
            ev = model.first_output(law)
            out = _output_values(ev)
        except model.ParameterError:
            out = _NO_LAW
        o = self._out_vr0
        self._v[o:o + 6] = out
        self._stale = False

    def _refuse(self, message):
        """Refuse to run: logged now at fmi2Error, and every doStep fails with it."""
        self._failed = f"refused when initialization ended: {message}"
        self.log(f"{self.instance_name}: {self._failed}", Fmi2Status.error)

    def _fail(self, message):
        if self._failed is None:
            self._failed = message
        self.log(f"{self.instance_name}: {message}", Fmi2Status.error)
        return False
