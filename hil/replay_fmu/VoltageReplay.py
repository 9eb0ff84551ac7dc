"""VoltageReplay: a controller-contract FMU that plays recorded voltages from a CSV (pythonfmu).

Same interface as FuzzyPDController (docs/MODEL.md section 4): the four measured torques are
accepted as inputs (and ignored: the replay is open loop), ``shoulder.U`` and ``elbow.U`` are
the recording's voltages at the current communication point (zero-order hold,
``voltagereplay_model``). For replaying a real controller's logged commands on the plant.
"""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real, String
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Status

import voltagereplay_model as model

INPUTS = ("shoulder.THM", "elbow.THM", "shoulder.TL", "elbow.TL")


class VoltageReplay(Fmi2Slave):
    """Open-loop replay of recorded motor voltages."""

    author = "exo-cosim testbed"
    description = "Replays recorded motor voltages (CSV time, shoulder.U, elbow.U), zero-order hold"
    version = "0.1.0"
    license = "MIT"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=3.0, step_size=1e-3)
        self.meta = {}
        self.file = ""
        self.U_max = 48.0
        self.register_variable(String(
            "file", start="", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
            description="CSV with columns time [s], shoulder.U, elbow.U [V]"))
        self.register_variable(Real(
            "U_max", start=self.U_max, causality=Fmi2Causality.parameter,
            variability=Fmi2Variability.fixed,
            description="largest voltage the recording may hold [V]"))
        self.meta["U_max"] = dict(unit="V", min=0.0)
        self._in = [0.0] * 4
        for k, name in enumerate(INPUTS):
            self.register_variable(Real(
                name, start=0.0, causality=Fmi2Causality.input,
                variability=Fmi2Variability.continuous,
                description="accepted for the controller contract, not used by the replay [N.m]",
                getter=lambda k=k: self._in[k],
                setter=lambda v, k=k: self._in.__setitem__(k, v)), nested=False)
            self.meta[name] = dict(unit="N.m")
        self._U = [0.0, 0.0]
        for k, joint in enumerate(("shoulder", "elbow")):
            self.register_variable(Real(
                f"{joint}.U", causality=Fmi2Causality.output,
                variability=Fmi2Variability.continuous,
                description=f"recorded {joint} motor voltage [V]",
                getter=lambda k=k: self._U[k]), nested=False)
            self.meta[f"{joint}.U"] = dict(unit="V", depends=())
        self._time = 0.0
        self._rec = None
        self._failed = None

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._time = float(start_time)

    def exit_initialization_mode(self):
        # refusals are logged at fmi2Error and fail every doStep (raising would be fmi2Fatal)
        try:
            if not self.file:
                raise model.ReplayError("parameter file is empty: give the CSV of recorded "
                                        "voltages (columns time, shoulder.U, elbow.U)")
            self._rec = model.load(self.file, self.U_max)
        except model.ReplayError as err:
            self._failed = f"refused when initialization ended: {err}"
            self.log(f"{self.instance_name}: {self._failed}", Fmi2Status.error)
            return
        self._U[:] = self._rec.sample(self._time)

    def do_step(self, current_time, step_size):
        if self._failed is not None:
            self.log(f"{self.instance_name}: the instance stays failed ({self._failed})",
                     Fmi2Status.error)
            return False
        if not step_size > 0.0:
            self.log(f"communicationStepSize = {step_size!r} s must be > 0", Fmi2Status.error)
            return False
        self._time = current_time + step_size
        self._U[:] = self._rec.sample(self._time)
        return True

    def _get_fmu_state(self):
        return dict(time=self._time, U=list(self._U), inputs=list(self._in))

    def _set_fmu_state(self, state):
        self._time = float(state["time"])
        self._U[:] = state["U"]
        self._in[:] = state["inputs"]
