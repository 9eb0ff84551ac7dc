"""HumanMotion: FMI 2.0 co-simulation source of the wearer's joint motion (pythonfmu).

The model is ``humanmotion_model`` (README Eqs. H1-H5): the paper's sinusoid (Eq. 9) with
``amplitude`` and ``frequency``, the elbow turning over ``reversal`` seconds (Eq. H5), or the replay of a recorded CSV named by ``recording``, faded
in from rest over ``onset`` seconds from the start time (Eq. H4). Outputs at a communication
point ``t`` are the motion at ``t``.
"""
import functools
import math

import humanmotion_model as model
import humanmotion_slave_base as base
from humanmotion_model_common import WEARER_MOTION
from pythonfmu import String

_INF = math.inf
_sinusoid = model.sinusoid
PARAMETER_INFO = model.PARAMETER_INFO
#: registered after the outputs (value references of earlier variables unchanged)
LATER_PARAMETERS = ("onset", "reversal")

#: (name, unit, description) of the outputs (none depends directly on an input: there are none)
OUTPUTS = WEARER_MOTION



class HumanMotion(base.SlaveBase):
    """The wearer: the paper's sinusoidal test motion or a recorded one, faded in from rest."""

    description = ("Wearer's shoulder and elbow motion: q_H1 = A sin(2 pi f t), "
                   "q_H2 = A |sin(2 pi f t)| (paper Eq. 9) with the elbow's reversal rounded, or "
                   "a recorded CSV, faded in from rest over the onset")
    refusals = (model.MotionError,)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._add_parameters({n: i for n, i in PARAMETER_INFO.items()
                              if n not in LATER_PARAMETERS}, tunable=())
        self.recording = ""
        self._register(String(
            "recording", start=self.recording, causality=base.PARAMETER,
            variability=base.FIXED,
            description="CSV file (columns time, shoulder.qH, elbow.qH) to replay instead of "
                        "the sinusoid; empty for the sinusoid"))
        self._add_outputs(OUTPUTS)
        self._add_parameters({n: PARAMETER_INFO[n] for n in LATER_PARAMETERS}, tunable=())
        # the recording once loaded; the source's motion as a function of t (Eqs. H1-H3);
        # the motion through its onset (Eq. H4), used until its end (self._motion.end)
        self._source = None
        self._wave, self._motion = self._motion_from(0.0)

    def enter_initialization_mode(self):
        self._evaluate()

    def _start(self):
        p = self._parameter_values()
        if not math.isfinite(p["amplitude"]):
            raise model.MotionError(f"parameter amplitude = {p['amplitude']!r} rad is not finite")
        if not (math.isfinite(p["frequency"]) and p["frequency"] >= 0.0):
            raise model.MotionError(f"parameter frequency = {p['frequency']!r} Hz is not "
                                    "physical: it must be finite and >= 0")
        model.check_onset(p["onset"])
        model.check_reversal(p["reversal"], p["frequency"])
        self._source = model.load_recording(self.recording) if self.recording else None
        self._wave, self._motion = self._motion_from(self._time)
        self._evaluate()

    def do_step(self, current_time, step_size):
        if (self._failed is not None or self._params_changed
                or not 0.0 < step_size < _INF) and not self._may_step(current_time, step_size):
            return False
        self._time = t = current_time + step_size
        motion = self._motion
        self._v[self._out_slice] = motion(t) if t < motion.end else self._wave(t)
        return True

    def _motion_from(self, t0):
        """The source's motion and the motion through the onset from ``t0`` (Eq. H4), from the
        current parameters; in initialization mode an unusable onset or reversal counts as 0
        (it is refused when initialization ends)."""
        p = self._parameter_values()
        reversal = p["reversal"]
        try:
            model.check_reversal(reversal, p["frequency"])
        except model.MotionError:
            reversal = 0.0
        wave = (self._source.sample if self._source is not None else
                functools.partial(_sinusoid, p["amplitude"], p["frequency"], reversal=reversal))
        onset = p["onset"]
        if not (math.isfinite(onset) and onset >= 0.0):
            onset = 0.0
        return wave, model.Onset(wave, onset, t0)

    def _evaluate(self):
        """The outputs at the current time, from the current parameters."""
        if not self._initialized:
            self._wave, self._motion = self._motion_from(self._time)
        self._v[self._out_slice] = self._motion(self._time)

    def _get_fmu_state(self):
        return dict(super()._get_fmu_state(), recording=self.recording,
                    loaded=self._source is not None, t0=self._motion.t0)

    def _set_fmu_state(self, state):
        super()._set_fmu_state(state)
        if state["recording"] != self.recording or bool(state["loaded"]) != (self._source is not None):
            self.recording = state["recording"]
            self._source = model.load_recording(self.recording) if state["loaded"] else None
        self._wave, self._motion = self._motion_from(float(state["t0"]))
