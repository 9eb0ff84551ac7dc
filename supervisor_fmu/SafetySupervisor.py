"""SafetySupervisor: FMI 2.0 co-simulation slave around ``safetysupervisor_model`` (pythonfmu).

Only registration and bookkeeping live here; the checks and the latch are
``safetysupervisor_model`` (README sections 2-4). Names, causalities and units follow
docs/MODEL.md section 4: every input is named as the producer's output it is connected to.

Timing, that of a digital safety controller: ``doStep(t_k, h)`` samples the inputs set at
``t_k``, runs the checks and outputs the result from ``t_(k+1)`` on. No output depends
directly on an input (ModelStructure says so), so every master sees the same supervisor.

A NaN or infinite input is a violation like any other (it trips the supervisor, code 1); it
never fails the step: the safe state must stay reachable whatever the inputs are. A refused
parameter (when initialization ends, or a tunable one during the run) is logged at fmi2Error
status and fails the step, as the other FMUs of the project do; nothing is raised
(pythonfmu 0.7 would return fmi2Fatal).
"""
import math

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Status

import safetysupervisor_model as model


class SafetySupervisor(Fmi2Slave):
    """Watches the wearer's force, the joints and the controller; latches safe torque off."""

    author = "exo-cosim testbed"
    description = ("Safety supervisor of a 2-DOF upper-limb exoskeleton: interaction force and "
                   "torque limits, joint range and speed, non-finite and frozen signals, the "
                   "controller's output age and saturation, sensor and motor plausibility; "
                   "latched safe torque off with a reason code")
    version = "0.1.0"
    license = "MIT"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=3.0, step_size=1e-3)
        #: unit, min, max and dependencies per variable, read by tools/build_fmus.py
        self.meta = {}
        self._v = []              # value of every variable, by value reference
        self._param_vr = {}       # parameter name -> value reference (Real and Integer)
        self._int_vr = {}         # Integer parameter value reference -> name
        for name, info in model.PARAMETER_INFO.items():
            if info["kind"] == "Real":
                self._param_vr[name] = self._add_real(
                    name, info["default"], info["unit"], info["description"],
                    Fmi2Causality.parameter, Fmi2Variability.tunable, minimum=info["min"])
        self._in_vr0 = len(self._v)
        for name, unit, description, _ in model.INPUTS:
            self._add_real(name, 0.0, unit, description, Fmi2Causality.input,
                           Fmi2Variability.continuous)
        self._out_vr0 = len(self._v)
        self._all_outputs = list(range(self._out_vr0, self._out_vr0 + len(model.OUTPUTS)))
        for name, unit, description in model.OUTPUTS:
            self._add_real(name, 0.0, unit, description, Fmi2Causality.output,
                           Fmi2Variability.continuous, depends=())
        for name, info in model.PARAMETER_INFO.items():
            if info["kind"] == "Integer":
                vr = len(self._v)
                self._v.append(int(info["default"]))
                self._param_vr[name] = vr
                self._int_vr[vr] = name
                self.register_variable(Integer(
                    name, causality=Fmi2Causality.parameter,
                    variability=Fmi2Variability.tunable, start=int(info["default"]),
                    description=info["description"],
                    getter=lambda vr=vr: self._v[vr],
                    setter=lambda value, vr=vr: self._set_int(vr, value)), nested=False)
                self.meta[name] = dict(unit=None, min=info["min"])
        # Integer outputs: the latched reason and its joint
        self._reason_vr = len(self._v)
        for name, description, attr in (
                ("reason", "code of the latched violation, 0 = none (README section 3 "
                 "table)", "reason"),
                ("reason_joint", "joint of the latched violation: 0 none or not a joint's, "
                 "1 shoulder, 2 elbow", "reason_joint")):
            self._v.append(None)
            self.register_variable(Integer(
                name, causality=Fmi2Causality.output, variability=Fmi2Variability.discrete,
                description=description, getter=lambda attr=attr: getattr(self._out, attr)),
                nested=False)
            self.meta[name] = dict(unit=None, depends=())
        info = model.PARAMETER_INFO["enforce"]
        self._enforce = bool(info["default"])
        self._v.append(None)
        self.register_variable(Boolean(
            "enforce", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
            start=self._enforce, description=info["description"],
            getter=lambda: self._enforce, setter=self._set_enforce), nested=False)
        self.meta["enforce"] = dict(unit=None)
        self._par_set = frozenset(self._param_vr.values())
        self._sup = None
        self._out = model.initial_outputs()
        self._initialized = False
        self._failed = None
        self._params_changed = False
        self._v[self._out_vr0:self._out_vr0 + len(model.OUTPUTS)] = self._out.reals()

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

    def _set_int(self, vr, value):
        self._v[vr] = int(value)
        if self._initialized:
            self._params_changed = True

    def _set_enforce(self, value):
        if self._initialized:
            self._failed = "fixed parameter enforce was set after initialization"
            self.log("parameter enforce has variability 'fixed': it can only be set before "
                     "initialization ends; the value was not applied and the instance is now "
                     "failed", Fmi2Status.error)
            return
        self._enforce = bool(value)

    # ---------------------------------------------------------------- FMI callbacks
    def exit_initialization_mode(self):
        self._initialized = True
        try:
            self._sup = model.Supervisor(self._read_parameters())
        except model.ParameterError as err:
            self._sup = None
            self._failed = f"refused when initialization ended: {err}"
            self.log(f"{self.instance_name}: {self._failed}", Fmi2Status.error)

    def do_step(self, current_time, step_size):
        if self._failed is not None:
            return self._fail(f"the instance failed earlier and stays failed ({self._failed}); "
                              "reset or re-instantiate it")
        if not (step_size > 0.0 and math.isfinite(step_size)):
            return self._fail(f"communicationStepSize = {step_size!r} s must be > 0")
        if self._params_changed:
            try:
                self._sup.set_parameters(self._read_parameters())
            except model.ParameterError as err:
                return self._fail(f"tunable parameter refused at t = {current_time:.6g} s: {err}")
            self._params_changed = False
        i0 = self._in_vr0
        self._out = out = self._sup.sample(current_time, self._v[i0:i0 + len(model.INPUTS)])
        o = self._out_vr0
        self._v[o:o + 4] = out.sto, out.sto, out.tripped, out.trip_time
        return True

    def get_real(self, vrs):
        v = self._v
        if vrs == self._all_outputs:       # what a master reads every step: one slice
            o = self._out_vr0
            return v[o:o + len(self._all_outputs)]
        return [v[r] for r in vrs]

    def get_integer(self, vrs):
        r0, out = self._reason_vr, self._out
        if vrs == [r0, r0 + 1]:            # read every step: no per-variable getter
            return [out.reason, out.reason_joint]
        return super().get_integer(vrs)

    def set_real(self, vrs, values):
        v = self._v
        if self._initialized and not self._par_set.isdisjoint(vrs):
            self._params_changed = True
        for r, value in zip(vrs, values):
            v[r] = float(value)

    # ---------------------------------------------------------------- FMU state
    def _get_fmu_state(self):
        o = self._out
        return dict(v=list(self._v), enforce=self._enforce, failed=self._failed,
                    initialized=self._initialized, params_changed=self._params_changed,
                    out=[o.sto, o.tripped, o.trip_time, o.reason, o.reason_joint],
                    sup=None if self._sup is None else self._sup.to_json())

    def _set_fmu_state(self, state):
        self._v = list(state["v"])
        self._enforce = bool(state["enforce"])
        self._failed = state["failed"]
        self._initialized = bool(state["initialized"])
        self._params_changed = bool(state["params_changed"])
        sto, tripped, trip_time, reason, joint = state["out"]
        self._out = model.Outputs(float(sto), float(tripped), float(trip_time), int(reason),
                                  int(joint))
        self._sup = None
        if state["sup"] is not None:
            try:
                self._sup = model.Supervisor.from_json(self._read_parameters(), state["sup"])
            except model.ParameterError:
                pass                    # a refused instance: _failed says why

    # ---------------------------------------------------------------- helpers
    def _read_parameters(self):
        values = {n: self._v[r] for n, r in self._param_vr.items()}
        values["enforce"] = self._enforce
        return model.SupervisorParameters.from_flat(values)

    def _fail(self, message):
        if self._failed is None:
            self._failed = message
        self.log(f"{self.instance_name}: {message}", Fmi2Status.error)
        return False
