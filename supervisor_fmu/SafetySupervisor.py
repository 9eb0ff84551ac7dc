"""SafetySupervisor: FMI 2.0 co-simulation slave around ``safetysupervisor_model`` (pythonfmu).

Only the supervisor's tables and life cycle live here, on the slave base
(``safetysupervisor_slave_base``, fmu_common/slave_base.py: registration, values, failure
handling); the checks, the latch and the reaction are ``safetysupervisor_model`` (README
sections 2-3: the checks; 5: the reaction; 7: the latch).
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
    """Watches the wearer's force, the joints and the controller; latches a safe state: its
    fallback law on both drives, or safe torque off (README section 5)."""

    description = ("Safety supervisor of a 2-DOF upper-limb exoskeleton: interaction force and "
                   "torque limits, joint range and speed, non-finite and frozen signals, the "
                   "controller's output age and saturation, a command driving the arm into "
                   "the wearer, sensor and motor plausibility; "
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
        self._register(Integer(MODE_OUTPUT[0], causality=base.OUTPUT, variability=base.DISCRETE,
                               description=MODE_OUTPUT[1], getter=lambda: self._cmd.mode),
                       depends=())      # right after reason_joint: the three read in one call
        self._add_flag("enforce", info["enforce"]["default"], info["enforce"]["description"])
        # (checks, reaction) once initialized: one attribute, as the slave keeps at most 29
        # (fmu_common/README.md, tests/test_slave_base.py)
        self._safety = None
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
        self._safety = (model.Supervisor(p), model.Reaction(p))

    def _retune(self):
        p = self._read_parameters()
        for part in self._safety:
            part.set_parameters(p)

    def _write_outputs(self):
        self._v[self._out_slice] = model.real_outputs(self._out, self._cmd)

    def do_step(self, current_time, step_size):
        if (self._failed is not None or self._params_changed
                or not 0.0 < step_size < _INF) and not self._may_step(current_time, step_size):
            return False
        x = self._v[self._in_slice]
        sup, reaction = self._safety
        out = sup.sample(current_time, x)
        if out is not self._out or self._cmd.mode:      # a trip, a reset, or reacting
            cmd = reaction.step(current_time, x, out)
            if out is not self._out or cmd is not self._cmd:
                self._out, self._cmd = out, cmd
                self._write_outputs()
        else:       # the checks' outputs unchanged, the controller driving: the sample kept
            reaction.last, reaction.t_last = x, current_time    # for a takeover at the next
        return True

    def get_integer(self, vrs):
        r0, out = self._reason_vr, self._out
        if vrs == [r0, r0 + 1, r0 + 2]:    # read every step: no per-variable getter
            return [out.reason, out.reason_joint, self._cmd.mode]
        if vrs == [r0, r0 + 1]:
            return [out.reason, out.reason_joint]
        return super().get_integer(vrs)

    # ---------------------------------------------------------------- FMU state
    def _get_fmu_state(self):
        o = self._out
        return dict(super()._get_fmu_state(),
                    out=[o.sto, o.tripped, o.trip_time, o.reason, o.reason_joint],
                    sup=None if self._safety is None else self._safety[0].to_json(),
                    reaction=None if self._safety is None else self._safety[1].to_json())

    def _set_fmu_state(self, state):
        super()._set_fmu_state(state)
        self._v = [int(v) if isinstance(v, float) and r in self._ints() else v
                   for r, v in enumerate(self._v)]
        sto, tripped, trip_time, reason, joint = state["out"]
        self._out = model.Outputs(float(sto), float(tripped), float(trip_time), int(reason),
                                  int(joint))
        self._safety = None
        self._cmd = model.Commands()
        if state["sup"] is not None and self._failed is None:
            p = self._read_parameters()
            self._safety = (model.Supervisor.from_json(p, state["sup"]),
                            model.Reaction.from_json(p, state["reaction"]))
            self._cmd = self._safety[1].cmd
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
