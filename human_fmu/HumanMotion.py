"""HumanMotion: FMI 2.0 co-simulation source of the wearer's joint motion (pythonfmu).

The model is ``humanmotion_model`` (README Eqs. H1-H3): the paper's sinusoid (Eq. 9) with
``amplitude`` and ``frequency``, or the replay of a recorded CSV named by ``recording``.
Outputs at a communication point ``t`` are the motion at ``t``.
"""
import math

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real, String
from pythonfmu.enums import Fmi2Status
from pythonfmu.default_experiment import DefaultExperiment

import humanmotion_model as model

_sinusoid = model.sinusoid

OUTPUTS = (
    ("shoulder.qH", "rad", "wearer's shoulder angle, from the downward vertical"),
    ("elbow.qH", "rad", "wearer's elbow angle, relative to the upper arm"),
    ("shoulder.dqH", "rad/s", "wearer's shoulder angular velocity"),
    ("elbow.dqH", "rad/s", "wearer's elbow angular velocity"),
)


class HumanMotion(Fmi2Slave):
    """The wearer: the paper's sinusoidal test motion or a recorded one."""

    author = "exo-cosim testbed"
    description = ("Wearer's shoulder and elbow motion: q_H1 = A sin(2 pi f t), "
                   "q_H2 = A |sin(2 pi f t)| (paper Eq. 9), or a recorded CSV")
    version = "0.1.0"
    license = "MIT"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=3.0, step_size=1e-3)
        self.meta = {}
        self.amplitude = math.pi / 3.0
        self.frequency = 1.0 / 3.0
        self.recording = ""
        self._out = [0.0, 0.0, 0.0, 0.0]
        self.register_variable(Real(
            "amplitude", start=self.amplitude, causality=Fmi2Causality.parameter,
            variability=Fmi2Variability.fixed,
            description="motion amplitude A of Eq. 9 [rad] (the paper prints 3/pi; pi/3 is "
                        "the likelier intent and the default)"))
        self.meta["amplitude"] = dict(unit="rad")
        self.register_variable(Real(
            "frequency", start=self.frequency, causality=Fmi2Causality.parameter,
            variability=Fmi2Variability.fixed,
            description="motion frequency f of Eq. 9 [Hz]"))
        self.meta["frequency"] = dict(unit="Hz", min=0.0)
        self.register_variable(String(
            "recording", start=self.recording, causality=Fmi2Causality.parameter,
            variability=Fmi2Variability.fixed,
            description="CSV file (columns time, shoulder.qH, elbow.qH) to replay instead of "
                        "the sinusoid; empty for the sinusoid"))
        self._vr0 = len(self.vars)
        self._all_outputs = list(range(self._vr0, self._vr0 + len(OUTPUTS)))
        for k, (name, unit, text) in enumerate(OUTPUTS):
            self.register_variable(Real(
                name, causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                description=f"{text} [{unit}]", getter=lambda k=k: self._out[k]), nested=False)
            self.meta[name] = dict(unit=unit, depends=())
        self._time = 0.0
        self._source = None
        self._failed = None

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._time = float(start_time)

    def enter_initialization_mode(self):
        self._evaluate()

    def exit_initialization_mode(self):
        # refusals are logged at fmi2Error and fail every doStep (see ExoPlant: raising here
        # would be fmi2Fatal, which aborts some hosts)
        try:
            if not math.isfinite(self.amplitude):
                raise model.MotionError(f"parameter amplitude = {self.amplitude!r} rad is not "
                                        "finite")
            if not (math.isfinite(self.frequency) and self.frequency >= 0.0):
                raise model.MotionError(f"parameter frequency = {self.frequency!r} Hz is not "
                                        "physical: it must be finite and >= 0")
            self._source = model.load_recording(self.recording) if self.recording else None
        except model.MotionError as err:
            self._failed = f"refused when initialization ended: {err}"
            self.log(f"{self.instance_name}: {self._failed}", Fmi2Status.error)
            return
        self._evaluate()

    def do_step(self, current_time, step_size):
        if self._failed is not None:
            self.log(f"{self.instance_name}: the instance stays failed ({self._failed})",
                     Fmi2Status.error)
            return False
        if not step_size > 0.0:
            self.log(f"communicationStepSize = {step_size!r} s must be > 0", Fmi2Status.error)
            return False
        self._time = t = current_time + step_size
        if self._source is None:            # the sinusoid: _evaluate inlined (every step)
            self._out[:] = _sinusoid(self.amplitude, self.frequency, t)
        else:
            self._out[:] = self._source.sample(t)
        return True

    def get_real(self, vrs):
        if vrs == self._all_outputs:        # what a master reads every step
            return self._out[:]
        out, vr0 = self._out, self._vr0
        return [out[r - vr0] if r >= vr0 else float(self.vars[r].getter()) for r in vrs]

    def _evaluate(self):
        if self._source is not None:
            self._out[:] = self._source.sample(self._time)
        else:
            self._out[:] = model.sinusoid(self.amplitude, self.frequency, self._time)

    def _get_fmu_state(self):
        return dict(amplitude=self.amplitude, frequency=self.frequency,
                    recording=self.recording, time=self._time, out=list(self._out),
                    loaded=self._source is not None, failed=self._failed)

    def _set_fmu_state(self, state):
        self.amplitude = float(state["amplitude"])
        self.frequency = float(state["frequency"])
        if state["recording"] != self.recording or bool(state["loaded"]) != (self._source is not None):
            self.recording = state["recording"]
            self._source = model.load_recording(self.recording) if state["loaded"] else None
        self._time = float(state["time"])
        self._out[:] = [float(v) for v in state["out"]]
        self._failed = state["failed"]
