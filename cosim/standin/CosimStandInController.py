"""CosimStandInController: a controller-contract FMU (docs/MODEL.md section 4) for testing the master.

Inputs ``shoulder.THM``, ``elbow.THM``, ``shoulder.TL``, ``elbow.TL`` [N.m]; outputs
``shoulder.U``, ``elbow.U`` [V] (direct feedthrough, Eqs. S1-S4 of ``cosim_standin_model``)
and the gains in use, and an Integer output ``steps`` (committed steps, to exercise the
master's recording of non-Real outputs). ``doStep`` commits the integrator and the previous T_HM (Eq. S5).

Fault injection for the master's tests: with ``nan_after >= 0`` the voltages become NaN from
that time on, so that the plant refuses its input mid-run; ``U_max <= 0`` *raises* in
``exit_initialization_mode`` on purpose (pythonfmu: fmi2Fatal), unlike the project's FMUs,
which refuse by an fmi2Error log, so that the master's handling of fmi2Fatal is tested.
"""
import math

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status

import cosim_standin_model as model

JOINTS = ("shoulder", "elbow")


class CosimStandInController(Fmi2Slave):
    """Conventional PD + PI direct force controller (stand-in for FuzzyPDController)."""

    author = "exo-cosim testbed"
    description = "Controller stand-in: PD outer loop on T_HM, PI inner loop on T_L"
    version = "0.1.0"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        d = model.StandInParameters()
        self.gains = {}
        for k, j in enumerate(JOINTS):
            for g in ("Kp_star", "Kd_star"):
                self.gains[f"{j}.{g}"] = getattr(d, g)[k]
        self.gains.update(Kp2=d.Kp2, Ki2=d.Ki2, U_max=d.U_max)
        for name, value in self.gains.items():
            self.register_variable(Real(
                name, start=value, causality=Fmi2Causality.parameter,
                variability=Fmi2Variability.fixed,
                getter=lambda n=name: self.gains[n],
                setter=lambda v, n=name: self.gains.__setitem__(n, v)), nested=False)
        self.nan_after = -1.0
        self.register_variable(Real("nan_after", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed,
                                    description="fault injection: U = NaN from this time on "
                                                "(< 0: never) [s]"))
        self.inputs = [0.0, 0.0, 0.0, 0.0]   # THM shoulder, elbow, TL shoulder, elbow
        names = [f"{j}.THM" for j in JOINTS] + [f"{j}.TL" for j in JOINTS]
        for k, name in enumerate(names):
            self.register_variable(Real(
                name, start=0.0, causality=Fmi2Causality.input,
                variability=Fmi2Variability.continuous,
                getter=lambda k=k: self.inputs[k],
                setter=lambda v, k=k: self._set_input(k, v)), nested=False)
        self.out = [0.0] * 6
        outs = [f"{j}.U" for j in JOINTS] + [f"{j}.{g}" for j in JOINTS for g in ("Kp", "Kd")]
        for k, name in enumerate(outs):
            self.register_variable(Real(
                name, causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                getter=lambda k=k: self._output(k)), nested=False)
        self.steps = 0
        self.register_variable(Integer("steps", causality=Fmi2Causality.output,
                                       variability=Fmi2Variability.discrete,
                                       description="committed doStep calls"))
        self.params = None
        self.state = model.initial_state()
        self.time = 0.0
        self.stale = True

    def _set_input(self, k, value):
        self.inputs[k] = value
        self.stale = True

    def _parameters(self):
        g = self.gains
        return model.StandInParameters(
            Kp_star=(g["shoulder.Kp_star"], g["elbow.Kp_star"]),
            Kd_star=(g["shoulder.Kd_star"], g["elbow.Kd_star"]),
            Kp2=g["Kp2"], Ki2=g["Ki2"], U_max=g["U_max"])

    def _output(self, k):
        if self.stale:
            p = self.params or self._parameters()
            THM, TL = self.inputs[:2], self.inputs[2:]
            U = model.output(p, self.state, THM, TL)
            if self.nan_after >= 0.0 and self.time >= self.nan_after - 1e-12:
                U = (math.nan, math.nan)
            self.out[:] = [U[0], U[1], p.Kp_star[0], p.Kd_star[0], p.Kp_star[1], p.Kd_star[1]]
            self.stale = False
        return self.out[k]

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self.time = float(start_time)

    def exit_initialization_mode(self):
        if not self.gains["U_max"] > 0.0:
            raise ValueError(f"parameter U_max = {self.gains['U_max']!r} V must be > 0")
        self.params = self._parameters()
        self.stale = True

    def do_step(self, current_time, step_size):
        if not step_size > 0.0:
            self.log(f"communicationStepSize = {step_size!r} s must be > 0", Fmi2Status.error)
            return False
        self.state = model.advance(self.params, self.state, self.inputs[:2], self.inputs[2:],
                                   step_size)
        self.time = current_time + step_size
        self.steps += 1
        self.stale = True
        return True
