"""ExoPlant: FMI 2.0 co-simulation slave around ``exoplant_model`` (pythonfmu).

Only registration and bookkeeping live here; the physics is ``exoplant_model`` (README
Eqs. P1-P9). Variable names, causalities and units follow docs/MODEL.md section 4.

Bad input never becomes garbage: a NaN or infinite input, a diverging state or a refused
tunable parameter makes ``doStep`` fail (returns False) with a message at fmi2Error status
naming the variable; the instance then stays failed. A non-physical parameter is refused when
initialization ends: logged at fmi2Error status, naming the parameter and its bound, and every
``doStep`` then fails. Nothing is raised (pythonfmu 0.7 would return fmi2Fatal). The FMU's
front-end (interop/fmu_frontend.c) returns fmi2Error from the call during which an error was
logged: from ``fmi2DoStep`` or ``fmi2ExitInitializationMode``.
"""
import math

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status
from pythonfmu.default_experiment import DefaultExperiment

import exoplant_model as model

_isfinite = math.isfinite

JOINTS = ("shoulder", "elbow")

#: (name, unit, description) of the inputs, in value-reference order: the first six after the
#: parameters, the safe-torque-off flags (README Eq. P10) after the outputs, so that the value
#: references of the earlier variables did not move when they were added.
INPUTS = (
    ("shoulder.U", "V", "armature voltage of the shoulder motor (held over the step)"),
    ("elbow.U", "V", "armature voltage of the elbow motor (held over the step)"),
    ("shoulder.qH", "rad", "wearer's shoulder angle, from the downward vertical"),
    ("elbow.qH", "rad", "wearer's elbow angle, relative to the upper arm"),
    ("shoulder.dqH", "rad/s", "wearer's shoulder angular velocity"),
    ("elbow.dqH", "rad/s", "wearer's elbow angular velocity"),
    ("shoulder.STO", "1", "safe torque off, shoulder: 0 drive enabled, >= 0.5 power stage off "
     "and armature closed through R_brake (dynamic braking); held over the step"),
    ("elbow.STO", "1", "safe torque off, elbow: 0 drive enabled, >= 0.5 power stage off and "
     "armature closed through R_brake (dynamic braking); held over the step"),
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


class ExoPlant(Fmi2Slave):
    """2-DOF upper-limb exoskeleton, DC motors, point load and the wearer's spring."""

    author = "exo-cosim testbed"
    description = ("2-DOF upper-limb exoskeleton (shoulder, elbow) with DC motors, a point load "
                   "and a spring to the wearer (JVE 2018, doi 10.21595/jve.2017.18610, Eqs. 1-8)")
    version = "0.1.0"
    license = "MIT"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=3.0, step_size=1e-3)
        #: unit, min, max and dependencies per variable, read by tools/build_fmus.py
        self.meta = {}
        self._v = []            # value of every variable, by value reference
        self._param_vr = {}     # parameter name -> value reference
        first = [n for n in model.PARAMETER_INFO if n not in model.ADDED_PARAMETERS]
        for name in first:
            self._add_parameter(name)
        self._in_vr = [self._add(n, 0.0, u, d, Fmi2Causality.input, Fmi2Variability.continuous)
                       for n, u, d in INPUTS[:FIRST_INPUTS]]
        self._in_vr0 = self._in_vr[0]     # the inputs are contiguous: slices in the hot path
        self._out_vr0 = len(self._v)
        self._all_outputs = list(range(self._out_vr0, self._out_vr0 + len(OUTPUTS)))
        for n, u, d, deps in OUTPUTS:
            self._add(n, 0.0, u, d, Fmi2Causality.output, Fmi2Variability.continuous,
                      depends=deps)
        self._sto_vr0 = len(self._v)      # shoulder.STO, elbow.STO: contiguous too
        self._in_vr += [self._add(n, 0.0, u, d, Fmi2Causality.input, Fmi2Variability.continuous)
                        for n, u, d in INPUTS[FIRST_INPUTS:]]
        for name in model.ADDED_PARAMETERS:
            self._add_parameter(name)
        self._par_set = frozenset(self._param_vr.values())
        self._tunable_vr = {self._param_vr[n] for n in TUNABLE}
        self._fixed_vr = set(self._param_vr.values()) - self._tunable_vr
        self._x = (0.0,) * 6
        self._time = 0.0
        self._initialized = False
        self._failed = None
        self._stale = True        # outputs need recomputing from state and inputs
        self._params_changed = False
        self._params = None
        self._stepper = None

    # ---------------------------------------------------------------- registration
    def _add_parameter(self, name):
        info = model.PARAMETER_INFO[name]
        self._param_vr[name] = self._add(
            name, info["default"], info["unit"], info["description"], Fmi2Causality.parameter,
            Fmi2Variability.tunable if name in TUNABLE else Fmi2Variability.fixed,
            minimum=info["min"])

    def _add(self, name, start, unit, description, causality, variability, minimum=None,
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

    # ---------------------------------------------------------------- FMI callbacks
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._time = float(start_time)

    def exit_initialization_mode(self):
        # A refusal is logged at fmi2Error here and fails every doStep (see _refuse): raising
        # would make pythonfmu return fmi2Fatal, which aborts some hosts (libcosim) and after
        # which pythonfmu 0.7 releases the slave twice on fmi2FreeInstance.
        q1, q2 = self._v[self._in_vr[2]], self._v[self._in_vr[3]]
        self._initialized = True
        self._stale = True
        self._x = (q1, q2, 0.0, 0.0, 0.0, 0.0)
        try:
            self._params = self._read_parameters()
        except model.ParameterError as err:
            return self._refuse(str(err))
        self._stepper = model.Stepper(self._params, folder=self.resources)
        if not self._stepper.compiled:
            self.log("compiled core not available for this platform: running the Python "
                     "twin of the integrator (same results, slower)", Fmi2Status.warning)
        if not (math.isfinite(q1) and math.isfinite(q2)):
            return self._refuse("the initial human pose (shoulder.qH, elbow.qH) = "
                                f"({q1!r}, {q2!r}) rad is not finite; set finite angles "
                                "before initialization ends")
        # docs/MODEL.md section 1: the exoskeleton starts at the wearer's pose, at rest, no current.

    def do_step(self, current_time, step_size):
        if self._failed is not None:
            return self._fail(f"the instance failed earlier and stays failed ({self._failed}); "
                              "reset or re-instantiate it")
        if not step_size > 0.0:
            return self._fail(f"communicationStepSize = {step_size!r} s must be > 0")
        i0, s0 = self._in_vr0, self._sto_vr0
        inputs = self._v[i0:i0 + 6] + self._v[s0:s0 + 2]      # U, qH, dqH, STO
        if not _isfinite(sum(inputs)):       # one test in the common case; which one if not
            for (name, unit, _), value in zip(INPUTS, inputs):
                if not _isfinite(value):
                    return self._fail(f"input {name} = {value!r} {unit} is not finite at "
                                      f"t = {current_time:.6g} s; the step was rejected")
        if self._params_changed:
            try:
                self._params = self._read_parameters()
                self._stepper = model.Stepper(self._params, folder=self.resources)
            except model.ParameterError as err:
                return self._fail(f"tunable parameter refused at t = {current_time:.6g} s: {err}")
            self._params_changed = False
        try:
            self._x = self._stepper.step(self._x, inputs, step_size)
        except model.DivergenceError as err:
            return self._fail(f"at t = {current_time:.6g} s: {err}")
        self._time = current_time + step_size
        self._stale = True
        return True

    def get_real(self, vrs):
        if self._stale:
            self._update_outputs()
        v = self._v
        if vrs == self._all_outputs:       # what a master reads every step: one slice
            o = self._out_vr0
            return v[o:o + len(self._all_outputs)]
        return [v[r] for r in vrs]

    def set_real(self, vrs, values):
        v = self._v
        self._stale = True
        if not self._initialized or self._par_set.isdisjoint(vrs):   # inputs: the hot path
            for r, value in zip(vrs, values):
                v[r] = float(value)
            return
        for r, value in zip(vrs, values):
            if r in self._par_set:
                if r in self._fixed_vr:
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
        return dict(v=list(self._v), x=list(self._x), time=self._time, failed=self._failed,
                    initialized=self._initialized, params_changed=self._params_changed)

    def _set_fmu_state(self, state):
        self._v = [float(value) for value in state["v"]]
        self._x = tuple(float(value) for value in state["x"])
        self._time = float(state["time"])
        self._failed = state["failed"]
        self._initialized = bool(state["initialized"])
        self._params_changed = bool(state["params_changed"])
        if self._initialized and self._failed is None:
            self._params = self._read_parameters()
            self._stepper = model.Stepper(self._params, folder=self.resources)
        self._stale = True

    # ---------------------------------------------------------------- helpers
    def _read_parameters(self):
        p = model.PlantParameters(**{n: self._v[r] for n, r in self._param_vr.items()})
        p.validate()
        return p

    def _update_outputs(self):
        v = self._v
        j = self._in_vr0 + 2            # shoulder.qH, elbow.qH
        qH = (v[j], v[j + 1])
        if self._initialized:
            q1, q2, dq1, dq2, i1, i2 = self._x
        else:   # initialization mode: the state the arm will start from (at the wearer's pose)
            q1, q2, dq1, dq2, i1, i2 = qH[0], qH[1], 0.0, 0.0, 0.0, 0.0
        p = self._params or self._read_parameters_unchecked()
        if _isfinite(qH[0] + qH[1]) and _isfinite(q1 + q2):   # also no sin(inf) of a sum
            (Fx, Fy, Tz), (T1, T2) = model.interaction(p, (q1, q2), qH)
        else:   # a non-finite wearer pose has no interaction force: say so, do not crash
            Fx = Fy = Tz = T1 = T2 = math.nan
        o = self._out_vr0
        Kt = p.Kt
        v[o:o + 13] = q1, q2, dq1, dq2, i1, i2, Kt * i1, Kt * i2, T1, T2, Fx, Fy, Tz
        self._stale = False

    def _read_parameters_unchecked(self):
        return model.PlantParameters(**{n: self._v[r] for n, r in self._param_vr.items()})

    def _refuse(self, message):
        """Refuse to run: logged now at fmi2Error, and every doStep fails with it."""
        self._failed = f"refused when initialization ended: {message}"
        self.log(f"{self.instance_name}: {self._failed}", Fmi2Status.error)

    def _fail(self, message):
        if self._failed is None:
            self._failed = message
        self.log(f"{self.instance_name}: {message}", Fmi2Status.error)
        return False
