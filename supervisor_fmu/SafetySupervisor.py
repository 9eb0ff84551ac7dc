"""SafetySupervisor: FMI 2.0 co-simulation slave around ``safetysupervisor_model`` (pythonfmu).

Only the supervisor's tables and life cycle live here, on the slave base
(``safetysupervisor_slave_base``, fmu_common/slave_base.py: registration, values, failure
handling); the checks and the latch are ``safetysupervisor_model`` (README sections 2-4).
Names, causalities and units follow docs/MODEL.md section 4: every input is named as the
producer's output it is connected to.

Timing, that of a digital safety controller: ``doStep(t_k, h)`` samples the inputs set at
``t_k``, runs the checks and outputs the result from ``t_(k+1)`` on. No output depends
directly on an input (ModelStructure says so), so every master sees the same supervisor.

A NaN or infinite input is a violation like any other (it trips the supervisor, code 1); it
never fails the step: the safe state must stay reachable whatever the inputs are. A refused
parameter (when initialization ends, or a tunable one during the run) is logged at fmi2Error
status and fails the step, as the other FMUs of the project do; nothing is raised.
"""
import math

import safetysupervisor_model as model
import safetysupervisor_slave_base as base
from pythonfmu import Integer

_INF = math.inf

#: the Integer outputs: name, description, attribute of model.Outputs
INTEGER_OUTPUTS = (
    ("reason", "code of the latched violation, 0 = none (README section 3 table)", "reason"),
    ("reason_joint", "joint of the latched violation: 0 none or not a joint's, 1 shoulder, "
     "2 elbow", "reason_joint"),
)


class SafetySupervisor(base.SlaveBase):
    """Watches the wearer's force, the joints and the controller; latches safe torque off."""

    description = ("Safety supervisor of a 2-DOF upper-limb exoskeleton: interaction force and "
                   "torque limits, joint range and speed, non-finite and frozen signals, the "
                   "controller's output age and saturation, sensor and motor plausibility; "
                   "latched safe torque off with a reason code")
    refusals = (model.ParameterError,)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        info = model.PARAMETER_INFO
        self._add_parameters({n: i for n, i in info.items() if i["kind"] == "Real"})
        self._add_inputs(model.INPUTS)
        self._add_outputs(model.OUTPUTS)
        for name, item in info.items():
            if item["kind"] == "Integer":
                vr = self._register(Integer(
                    name, causality=base.PARAMETER, variability=base.TUNABLE,
                    start=int(item["default"]), description=item["description"],
                    getter=lambda vr=len(self._v): self._v[vr],
                    setter=lambda value, vr=len(self._v): self._set_integer(vr, value)),
                    min=item["min"])
                self._v[vr] = int(item["default"])
        self._reason_vr = len(self._v)
        for name, description, attr in INTEGER_OUTPUTS:
            self._register(Integer(name, causality=base.OUTPUT, variability=base.DISCRETE,
                                   description=description,
                                   getter=lambda attr=attr: getattr(self._out, attr)),
                           depends=())
        self._add_flag("enforce", info["enforce"]["default"], info["enforce"]["description"])
        self._sup = None
        self._out = model.initial_outputs()
        self._v[self._out_slice] = self._out.reals()

    def _set_integer(self, vr, value):
        self._v[vr] = int(value)
        if self._initialized:
            self._params_changed = True

    # ---------------------------------------------------------------- life cycle
    def _start(self):
        self._sup = model.Supervisor(self._read_parameters())

    def _retune(self):
        self._sup.set_parameters(self._read_parameters())

    def do_step(self, current_time, step_size):
        if (self._failed is not None or self._params_changed
                or not 0.0 < step_size < _INF) and not self._may_step(current_time, step_size):
            return False
        out = self._sup.sample(current_time, self._v[self._in_slice])
        if out is not self._out:           # the same object while the outputs do not change
            self._out = out
            self._v[self._out_slice] = out.sto, out.sto, out.tripped, out.trip_time
        return True

    def get_integer(self, vrs):
        r0, out = self._reason_vr, self._out
        if vrs == [r0, r0 + 1]:            # read every step: no per-variable getter
            return [out.reason, out.reason_joint]
        return super().get_integer(vrs)

    # ---------------------------------------------------------------- FMU state
    def _get_fmu_state(self):
        o = self._out
        return dict(super()._get_fmu_state(),
                    out=[o.sto, o.tripped, o.trip_time, o.reason, o.reason_joint],
                    sup=None if self._sup is None else self._sup.to_json())

    def _set_fmu_state(self, state):
        super()._set_fmu_state(state)
        self._v = [int(v) if isinstance(v, float) and r in self._ints() else v
                   for r, v in enumerate(self._v)]
        sto, tripped, trip_time, reason, joint = state["out"]
        self._out = model.Outputs(float(sto), float(tripped), float(trip_time), int(reason),
                                  int(joint))
        self._sup = None
        if state["sup"] is not None and self._failed is None:
            self._sup = model.Supervisor.from_json(self._read_parameters(), state["sup"])

    # ---------------------------------------------------------------- helpers
    def _ints(self):
        """Value references of the Integer parameters."""
        return {vr for vr, var in self.vars.items()
                if type(var).__name__ == "Integer" and var.causality == base.PARAMETER}

    def _read_parameters(self):
        values = self._parameter_values()
        for vr, var in self.vars.items():
            if var.causality == base.PARAMETER and vr not in self._par_set:
                values[var.name] = self._v[vr]          # the Integers and enforce
        return model.SupervisorParameters.from_flat(values)
