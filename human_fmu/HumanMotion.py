"""HumanMotion: FMI 2.0 co-simulation source of the wearer's joint motion (pythonfmu).

The model is ``humanmotion_model`` (README Eqs. H1-H3): the paper's sinusoid (Eq. 9) with
``amplitude`` and ``frequency``, or the replay of a recorded CSV named by ``recording``.
Outputs at a communication point ``t`` are the motion at ``t``.
"""
import math

import humanmotion_model as model
import humanmotion_slave_base as base
from pythonfmu import String

_INF = math.inf
_sinusoid = model.sinusoid

#: (name, unit, description) of the outputs (none depends directly on an input: there are none)
OUTPUTS = (
    ("shoulder.qH", "rad", "wearer's shoulder angle, from the downward vertical"),
    ("elbow.qH", "rad", "wearer's elbow angle, relative to the upper arm"),
    ("shoulder.dqH", "rad/s", "wearer's shoulder angular velocity"),
    ("elbow.dqH", "rad/s", "wearer's elbow angular velocity"),
)

#: the parameters: name -> default, unit, description, min (a table as a model's PARAMETER_INFO)
PARAMETER_INFO = {
    "amplitude": dict(default=math.pi / 3.0, unit="rad", min=None,
                      description="motion amplitude A of Eq. 9 [rad] (the paper prints 3/pi; "
                                  "pi/3 is the likelier intent and the default)"),
    "frequency": dict(default=1.0 / 3.0, unit="Hz", min=0.0,
                      description="motion frequency f of Eq. 9 [Hz]"),
}


class HumanMotion(base.SlaveBase):
    """The wearer: the paper's sinusoidal test motion or a recorded one."""

    description = ("Wearer's shoulder and elbow motion: q_H1 = A sin(2 pi f t), "
                   "q_H2 = A |sin(2 pi f t)| (paper Eq. 9), or a recorded CSV")
    refusals = (model.MotionError,)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._add_parameters(PARAMETER_INFO, tunable=())
        self.recording = ""
        self._register(String(
            "recording", start=self.recording, causality=base.PARAMETER,
            variability=base.FIXED,
            description="CSV file (columns time, shoulder.qH, elbow.qH) to replay instead of "
                        "the sinusoid; empty for the sinusoid"))
        self._add_outputs(OUTPUTS)
        self._source = None
        # the fixed parameters of the sinusoid, read when initialization ends
        self._amplitude, self._frequency = self._amplitude_frequency()

    def enter_initialization_mode(self):
        self._evaluate()

    def _start(self):
        self._amplitude, self._frequency = amplitude, frequency = self._amplitude_frequency()
        if not math.isfinite(amplitude):
            raise model.MotionError(f"parameter amplitude = {amplitude!r} rad is not finite")
        if not (math.isfinite(frequency) and frequency >= 0.0):
            raise model.MotionError(f"parameter frequency = {frequency!r} Hz is not "
                                    "physical: it must be finite and >= 0")
        self._source = model.load_recording(self.recording) if self.recording else None
        self._evaluate()

    def do_step(self, current_time, step_size):
        if (self._failed is not None or self._params_changed
                or not 0.0 < step_size < _INF) and not self._may_step(current_time, step_size):
            return False
        self._time = t = current_time + step_size
        if self._source is None:            # the sinusoid (every step)
            self._v[self._out_slice] = _sinusoid(self._amplitude, self._frequency, t)
        else:
            self._v[self._out_slice] = self._source.sample(t)
        return True

    def _evaluate(self):
        """The outputs at the current time, from the current parameters."""
        self._v[self._out_slice] = (self._source.sample(self._time) if self._source is not None
                                    else _sinusoid(*self._amplitude_frequency(), self._time))

    def _amplitude_frequency(self):
        p = self._parameter_values()
        return p["amplitude"], p["frequency"]

    def _get_fmu_state(self):
        return dict(super()._get_fmu_state(), recording=self.recording,
                    loaded=self._source is not None)

    def _set_fmu_state(self, state):
        super()._set_fmu_state(state)
        if state["recording"] != self.recording or bool(state["loaded"]) != (self._source is not None):
            self.recording = state["recording"]
            self._source = model.load_recording(self.recording) if state["loaded"] else None
        self._amplitude, self._frequency = self._amplitude_frequency()
