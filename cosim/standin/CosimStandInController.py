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

import cosim_standin_model as model
import cosim_standin_slave_base as base
from pythonfmu import Integer

_INF = math.inf
JOINTS = ("shoulder", "elbow")
INPUTS = tuple((f"{j}.{x}", None, None) for x in ("THM", "TL") for j in JOINTS)
OUTPUTS = tuple((name, None, None) for name in [f"{j}.U" for j in JOINTS]
                + [f"{j}.{g}" for j in JOINTS for g in ("Kp", "Kd")])


class CosimStandInController(base.SlaveBase):
    """Conventional PD + PI direct force controller (stand-in for FuzzyPDController)."""

    description = "Controller stand-in: PD outer loop on T_HM, PI inner loop on T_L"
    license = None
    default_experiment = None
    feedthrough = True

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        d = model.StandInParameters()
        gains = {f"{j}.{g}": getattr(d, g)[k] for k, j in enumerate(JOINTS)
                 for g in ("Kp_star", "Kd_star")}
        gains.update(Kp2=d.Kp2, Ki2=d.Ki2, U_max=d.U_max)
        self._add_parameters({n: dict(default=value, unit=None, description=None)
                              for n, value in gains.items()}, tunable=())
        self._nan_after = self._add_real("nan_after", -1.0, None, "fault injection: U = NaN "
                                         "from this time on (< 0: never) [s]", base.PARAMETER,
                                         base.FIXED)
        self._add_inputs(INPUTS)
        self._add_outputs(OUTPUTS)
        self.steps = 0
        self._register(Integer("steps", causality=base.OUTPUT, variability=base.DISCRETE,
                               description="committed doStep calls"))
        self._params = None
        self._state = model.initial_state()
        self._stale = True

    def _parameters(self):
        g = self._parameter_values()
        return model.StandInParameters(
            Kp_star=(g["shoulder.Kp_star"], g["elbow.Kp_star"]),
            Kd_star=(g["shoulder.Kd_star"], g["elbow.Kd_star"]),
            Kp2=g["Kp2"], Ki2=g["Ki2"], U_max=g["U_max"])

    def _update_outputs(self):
        v, i0 = self._v, self._in_slice.start
        p = self._params or self._parameters()
        U = model.output(p, self._state, v[i0:i0 + 2], v[i0 + 2:i0 + 4])
        nan_after = v[self._nan_after]
        if nan_after >= 0.0 and self._time >= nan_after - 1e-12:
            U = (math.nan, math.nan)
        v[self._out_slice] = [U[0], U[1], p.Kp_star[0], p.Kd_star[0], p.Kp_star[1], p.Kd_star[1]]
        self._stale = False

    def exit_initialization_mode(self):
        U_max = self._v[self._param_vr["U_max"]]
        if not U_max > 0.0:       # raised on purpose (see above): the master's fmi2Fatal path
            raise ValueError(f"parameter U_max = {U_max!r} V must be > 0")
        super().exit_initialization_mode()

    def _start(self):
        self._params = self._parameters()

    def do_step(self, current_time, step_size):
        if (self._failed is not None or self._params_changed
                or not 0.0 < step_size < _INF) and not self._may_step(current_time, step_size):
            return False
        v, i0 = self._v, self._in_slice.start
        self._state = model.advance(self._params, self._state, v[i0:i0 + 2], v[i0 + 2:i0 + 4],
                                    step_size)
        self._time = current_time + step_size
        self.steps += 1
        self._stale = True
        return True
