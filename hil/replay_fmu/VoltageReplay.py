"""VoltageReplay: a controller-contract FMU that plays recorded voltages from a CSV (pythonfmu).

Same interface as FuzzyPDController (docs/MODEL.md section 4): the four measured torques are
accepted as inputs (and ignored: the replay is open loop), ``shoulder.U`` and ``elbow.U`` are
the recording's voltages at the current communication point (zero-order hold,
``voltagereplay_model``). For replaying a real controller's logged commands on the plant.
"""
import math

import voltagereplay_model as model
import voltagereplay_slave_base as base
from pythonfmu import String

_INF = math.inf

INPUTS = tuple((name, "N.m", "accepted for the controller contract, not used by the replay")
               for name in ("shoulder.THM", "elbow.THM", "shoulder.TL", "elbow.TL"))
OUTPUTS = tuple((f"{joint}.U", "V", f"recorded {joint} motor voltage")
                for joint in ("shoulder", "elbow"))


class VoltageReplay(base.SlaveBase):
    """Open-loop replay of recorded motor voltages."""

    description = "Replays recorded motor voltages (CSV time, shoulder.U, elbow.U), zero-order hold"
    refusals = (model.ReplayError,)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.file = ""
        self._register(String(
            "file", start="", causality=base.PARAMETER, variability=base.FIXED,
            description="CSV with columns time [s], shoulder.U, elbow.U [V]"))
        self._U_max = self._add_real("U_max", 48.0, "V", "largest voltage the recording may "
                                     "hold", base.PARAMETER, base.FIXED, min=0.0)
        self._add_inputs(INPUTS)
        self._add_outputs(OUTPUTS)
        self._rec = None

    def _start(self):
        if not self.file:
            raise model.ReplayError("parameter file is empty: give the CSV of recorded "
                                    "voltages (columns time, shoulder.U, elbow.U)")
        self._rec = model.load(self.file, self._v[self._U_max])
        self._v[self._out_slice] = self._rec.sample(self._time)

    def do_step(self, current_time, step_size):
        if (self._failed is not None or self._params_changed
                or not 0.0 < step_size < _INF) and not self._may_step(current_time, step_size):
            return False
        self._time = current_time + step_size
        self._v[self._out_slice] = self._rec.sample(self._time)
        return True
