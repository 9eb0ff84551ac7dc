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
#: the reaction's Integer output (README section 5)
MODE_OUTPUT = ("mode", "what drives the joints: 0 the controller, 1 the supervisor's fallback "
               "law, 2 nobody (safe torque off)")


class SafetySupervisor(base.SlaveBase):
    """Watches the wearer's force, the joints and the controller; latches safe torque off."""

    description = ("Safety supervisor of a 2-DOF upper-limb exoskeleton: interaction force and "
                   "torque limits, joint range and speed, non-finite and frozen signals, the "
                   "controller's output age and saturation, sensor and motor plausibility; "
                   "a latched safe state with a reason code: its own fallback force law on "
                   "both drives, or safe torque off")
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
        self._register(Integer(MODE_OUTPUT[0], causality=base.OUTPUT, variability=base.DISCRETE,
                               description=MODE_OUTPUT[1], getter=lambda: self._cmd.mode),
                       depends=())
        self._sup = None
        self._reaction = None
        self._last = None                  # (t, x) of the previous sample, for the reaction
        self._out = model.initial_outputs()
        self._cmd = model.Commands()
        self._write_outputs()

    def _set_integer(self, vr, value):
        self._v[vr] = int(value)
        if self._initialized:
            self._params_changed = True

    # ---------------------------------------------------------------- life cycle
    def _start(self):
        p = self._read_parameters()
        self._sup = model.Supervisor(p)
        self._reaction = model.Reaction(p)
        self._last = None

    def _retune(self):
        p = self._read_parameters()
        self._sup.set_parameters(p)
        self._reaction.set_parameters(p)

    def _write_outputs(self):
        o, c = self._out, self._cmd
        self._v[self._out_slice] = (c.sto, c.sto, o.tripped, o.trip_time, c.fallback,
                                    c.fallback, c.U[0], c.U[1])

    def do_step(self, current_time, step_size):
        if (self._failed is not None or self._params_changed
                or not 0.0 < step_size < _INF) and not self._may_step(current_time, step_size):
            return False
        x = self._v[self._in_slice]
        out = self._sup.sample(current_time, x)
        if out is not self._out or self._cmd.mode:      # a trip, a reset, or reacting
            cmd = self._reaction.step(current_time, x, out, self._last)
            if out is not self._out or cmd is not self._cmd:
                self._out, self._cmd = out, cmd
                self._write_outputs()
        self._last = (current_time, x)                  # (the checks' outputs unchanged and
        return True                                     # the controller driving: nothing to do)

    def get_integer(self, vrs):
        r0, out = self._reason_vr, self._out
        if vrs == [r0, r0 + 1]:            # read every step: no per-variable getter
            return [out.reason, out.reason_joint]
        return super().get_integer(vrs)

    # ---------------------------------------------------------------- FMU state
    def _get_fmu_state(self):
        if self._reaction is not None and self._last is not None:
            self._reaction.t_last, self._reaction.last = self._last
        o = self._out
        return dict(super()._get_fmu_state(),
                    out=[o.sto, o.tripped, o.trip_time, o.reason, o.reason_joint],
                    sup=None if self._sup is None else self._sup.to_json(),
                    reaction=None if self._reaction is None else self._reaction.to_json())

    def _set_fmu_state(self, state):
        super()._set_fmu_state(state)
        self._v = [int(v) if isinstance(v, float) and r in self._ints() else v
                   for r, v in enumerate(self._v)]
        sto, tripped, trip_time, reason, joint = state["out"]
        self._out = model.Outputs(float(sto), float(tripped), float(trip_time), int(reason),
                                  int(joint))
        self._sup = self._reaction = None
        self._last = None
        self._cmd = model.Commands()
        if state["sup"] is not None and self._failed is None:
            p = self._read_parameters()
            self._sup = model.Supervisor.from_json(p, state["sup"])
            self._reaction = model.Reaction.from_json(p, state["reaction"])
            self._cmd = self._reaction.cmd
            r = self._reaction
            self._last = (r.t_last, r.last) if r.last else None
        self._write_outputs()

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
