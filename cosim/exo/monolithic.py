"""The same system without FMI: one loop over the pure model modules.

The reference the co-simulation is checked against (Gauss-Seidel must equal it to 1e-9 rad),
the baseline of the FMI-overhead benchmark, and the loop the controller is tuned in
(:mod:`cosim.studies.tuning`). Per communication point ``t_k = t0 + k*h`` (docs/MODEL.md
sections 1-3), :func:`closed_loop`:

    q_H, dq_H = the wearer's motion at step k                                (Eq. 9)
    F_HM, T_HM, T_L = exoplant_model.outputs(p, x, q_H)  (Eqs. 3, 6-8; the FMU's compiled twin)
    U = the controller's output at t_k                                       (Eqs. 10-15)
    STO, fallback, U_fallback = the supervisor's outputs at t_k (when the system has one)
    x  <- exoplant_model.Stepper(p).step(x, (U or U_fallback, q_H, dq_H[, STO]), h)  (held)
    state <- controller.advance(T_HM, T_L, h)
    supervisor.sample(t_k, (F_HM, T_HM, q_M, dq_M, i_A, U))

in each controller's own timing: FuzzyPDController outputs at ``t_k`` the law of the samples
at ``t_(k-1)`` (:class:`FuzzyPDLaw`: its ``advance`` evaluates and commits), the stand-in has
direct feedthrough (:class:`StandInLaw`). The supervisor (:class:`SupervisorModel`) outputs at
``t_k`` what its sample at ``t_(k-1)`` decided (``supervisor_fmu/README.md``).

:func:`simulate` runs a system (an SSP): the parameters are the start values of its model
descriptions (read as XML, no FMU is executed) with the same ``instance.variable`` overrides as
the master, so both runs use the same numbers; the wearer's time is
``currentCommunicationPoint + communicationStepSize``, as the HumanMotion FMU computes it. The
pure modules are imported by their package-qualified names (``plant_fmu.exoplant_model``, ...),
which never collide with the plain names the FMUs' own copies have inside pythonfmu's one
interpreter.
"""
from __future__ import annotations

import itertools
import time as _time
from typing import Callable, Dict, Optional, Sequence, Tuple

import numpy as np

from cosim.core.errors import ConfigurationError
from cosim.core.master import Experiment, RunResult
from cosim.core.result import output_columns
from cosim.core.settings import resolve_settings
from cosim.core.ssp import SystemSpec

__all__ = ["simulate", "closed_loop", "FuzzyPDLaw", "StandInLaw", "SupervisorModel",
           "controller_law", "LOOP_COLUMNS"]

#: the columns of :func:`closed_loop`'s rows before the controller's outputs
LOOP_COLUMNS = ("time", "human.shoulder.qH", "human.elbow.qH", "human.shoulder.dqH",
                "human.elbow.dqH", "plant.shoulder.qM", "plant.elbow.qM", "plant.shoulder.dqM",
                "plant.elbow.dqM", "plant.shoulder.iA", "plant.elbow.iA", "plant.shoulder.TL",
                "plant.elbow.TL", "plant.shoulder.THM", "plant.elbow.THM", "plant.Fx", "plant.Fy",
                "plant.Tz")


def _start_values(archive) -> Dict[str, object]:
    out = {}
    for v in archive.md.modelVariables:
        if v.causality != "parameter" or v.start is None:
            continue
        if v.type == "Real":
            out[v.name] = float(v.start)
        elif v.type == "Boolean":
            out[v.name] = str(v.start).lower() in ("true", "1")
        elif v.type in ("Integer", "Enumeration"):
            out[v.name] = int(v.start)
        else:
            out[v.name] = v.start
    return out


class FuzzyPDLaw:
    """``controller_fmu/fuzzypd_model``: outputs U, Kp, Kd per joint, in the FMU's timing: the
    law of the samples at ``t_k`` is output from ``t_(k+1)`` (no direct feedthrough).

    ``state`` and ``first`` (an ``Evaluation``: what is output before the first sample) default
    to the FMU's: the initial state and :func:`fuzzypd_model.first_output`. Stepped as the FMU
    steps it (``fuzzypd_core``: the compiled core where built, else the Python twin; the same
    bits either way)."""

    columns = ("shoulder.U", "elbow.U", "shoulder.Kp", "shoulder.Kd", "elbow.Kp", "elbow.Kd",
               "shoulder.saturation_count", "elbow.saturation_count")

    def __init__(self, params, state=None, first=None):
        from controller_fmu import fuzzypd_core
        from controller_fmu import fuzzypd_model as m
        self.m = m
        self.p = params
        self.law = m.make_law(params)        # the compiled law the FMU calls, once
        self.stepper = fuzzypd_core.stepper(self.law, state)
        ev = m.first_output(self.law) if first is None else first
        self.out = (ev.U[0], ev.U[1], ev.Kp1[0], ev.Kd1[0], ev.Kp1[1], ev.Kd1[1])

    @property
    def state(self):
        """The law's ``ControllerState`` now."""
        return self.stepper.state

    @classmethod
    def from_values(cls, values: dict) -> "FuzzyPDLaw":
        """From the FMU's parameter values (``{"shoulder.Kp_star": ...}``)."""
        from controller_fmu import fuzzypd_model as m
        known = set(m.ControllerParameters().flat())
        return cls(m.ControllerParameters.from_flat({k: v for k, v in values.items()
                                                      if k in known}))

    def output(self, THM, TL) -> tuple:
        count = self.stepper.saturation_count
        return (*self.out, count[0], count[1])

    def advance(self, THM, TL, h):
        self.out = self.stepper.step(THM[0], THM[1], TL[0], TL[1], h)


class StandInLaw:
    """``cosim/standin/cosim_standin_model``: the test stand-in (conventional PD + PI)."""

    columns = ("shoulder.U", "elbow.U", "shoulder.Kp", "shoulder.Kd", "elbow.Kp", "elbow.Kd",
               "steps")

    def __init__(self, params):
        from cosim.standin import cosim_standin_model as m
        self.m = m
        self.p = params
        self.state = m.initial_state()
        self.steps = 0

    @classmethod
    def from_values(cls, values: dict) -> "StandInLaw":
        from cosim.standin import cosim_standin_model as m
        return cls(m.StandInParameters(
            Kp_star=(values["shoulder.Kp_star"], values["elbow.Kp_star"]),
            Kd_star=(values["shoulder.Kd_star"], values["elbow.Kd_star"]),
            Kp2=values["Kp2"], Ki2=values["Ki2"], U_max=values["U_max"]))

    def output(self, THM, TL) -> tuple:
        U = self.m.output(self.p, self.state, THM, TL)
        p = self.p
        return (U[0], U[1], p.Kp_star[0], p.Kd_star[0], p.Kp_star[1], p.Kd_star[1], self.steps)

    def advance(self, THM, TL, h):
        self.state = self.m.advance(self.p, self.state, THM, TL, h)
        self.steps += 1


class SupervisorModel:
    """``supervisor_fmu/safetysupervisor_model``: the FMU's outputs at ``t_k`` are what its
    sample at ``t_(k-1)`` decided (no direct feedthrough)."""

    columns = ("shoulder.STO", "elbow.STO", "tripped", "trip_time", "shoulder.fallback",
               "elbow.fallback", "shoulder.U_fallback", "elbow.U_fallback", "reason",
               "reason_joint", "mode")

    def __init__(self, values: dict):
        from supervisor_fmu import safetysupervisor_model as m
        known = set(m.PARAMETER_INFO)
        p = m.SupervisorParameters.from_flat({k: v for k, v in values.items() if k in known})
        from plant_fmu import exoplant_model
        self.m, self.selected = m, exoplant_model.selected_voltage
        self.s = m.Supervisor(p)
        self.reaction = m.Reaction(p)
        self.out = m.initial_outputs()
        self.cmd = m.Commands()

    def row(self) -> tuple:
        o, c = self.out, self.cmd
        return (*self.m.real_outputs(o, c), o.reason, o.reason_joint, c.mode)

    def drive(self, U) -> tuple:
        """The plant's drive inputs: each joint's voltage (the fallback law's where it
        drives) and STO flag (plant_fmu/README.md Eqs. P10, P12), as the FMU's outputs."""
        sto1, sto2, _, _, fb1, fb2, uf1, uf2 = self.m.real_outputs(self.out, self.cmd)
        selected = self.selected
        return selected(U[0], fb1, uf1), selected(U[1], fb2, uf2), sto1, sto2

    def sample(self, t, x):
        self.out = self.s.sample(t, x)
        self.cmd = self.reaction.step(t, x, self.out)


#: controller FMU modelIdentifier -> pure law adapter
LAWS = {"FuzzyPDController": FuzzyPDLaw, "CosimStandInController": StandInLaw}


def controller_law(model_identifier: str, values: dict):
    """The pure law of a controller FMU, from its parameter values."""
    try:
        cls = LAWS[model_identifier]
    except KeyError:
        raise ConfigurationError(f"no pure module known for the controller FMU "
                                 f"{model_identifier!r}; the monolithic run knows "
                                 f"{', '.join(LAWS)}") from None
    return cls.from_values(values)


def closed_loop(plant, law, motion: Callable[[int], Sequence[float]], n: int, h: float,
                t0: float = 0.0, x0: Optional[Tuple[float, ...]] = None,
                stepper=None, supervisor: Optional[SupervisorModel] = None,
                sto: Optional[Callable[[float], Tuple[float, float]]] = None,
                drive: Optional[Callable[[float, Tuple[float, float]], Sequence[float]]] = None
                ) -> np.ndarray:
    """The loop itself: ``n`` steps of ``h`` from ``t0``, ``n + 1`` rows (both ends).

    ``plant``: ``exoplant_model.PlantParameters``; ``law``: an object with ``columns``,
    ``output(THM, TL)`` (a tuple, the voltages first) and ``advance(THM, TL, h)``
    (:class:`FuzzyPDLaw`, :class:`StandInLaw`); ``motion(k)``: the wearer's ``(q_H1, q_H2,
    dq_H1, dq_H2)`` at step ``k``; ``x0``: the plant's start (default: at the wearer's pose
    of step 0, at rest, no current); ``supervisor``: a :class:`SupervisorModel` in the loop
    (its STO to the plant, and while its fallback law drives, its ``U_fallback`` instead of the
    controller's ``U``), or none; ``sto(t)``, without a supervisor: the plant's per-joint
    safe-torque-off flags ``(STO_1, STO_2)`` over the step from ``t`` (Eq. P10); ``drive(t,
    (U_1, U_2))``: the voltages the drives apply over that step given the ones commanded (a
    dead drive: its 0). Columns: :data:`LOOP_COLUMNS`, then ``law.columns``, then
    ``supervisor.columns``. Raises ``exoplant_model.DivergenceError`` if the plant diverges.
    """
    from plant_fmu import exoplant_model
    if sto is not None and supervisor is not None:
        raise ConfigurationError("closed_loop: sto and a supervisor both set the plant's STO; "
                                 "give one of them")
    stepper = stepper if stepper is not None else exoplant_model.Stepper(plant)
    step, plant_outputs = stepper.step, stepper.outputs     # the FMU's own (compiled) code
    output, advance = law.output, law.advance
    if x0 is None:
        qh = motion(0)
        x0 = (qh[0], qh[1], 0.0, 0.0, 0.0, 0.0)       # docs/MODEL.md section 1
    x = x0
    rows = []
    append = rows.append
    for k in range(n + 1):
        t = t0 + k * h                                 # as the master: t0 + k*h
        qh = motion(k)
        y = plant_outputs(x, qh[0], qh[1])
        q1, q2, dq1, dq2, i1, i2, TL1, TL2, THM1, THM2, Fx, Fy, Tz = y
        THM, TL = (THM1, THM2), (TL1, TL2)
        out = output(THM, TL)
        row = (t, *qh, *y, *out)
        append(row if supervisor is None else (*row, *supervisor.row()))
        if k == n:
            break
        if supervisor is None and sto is None and drive is None:
            x = step(x, (out[0], out[1], qh[0], qh[1], qh[2], qh[3]), h)
        else:
            u1, u2, sto1, sto2 = (supervisor.drive(out) if supervisor is not None
                                  else (out[0], out[1], *(sto(t) if sto else (0.0, 0.0))))
            if drive is not None:
                u1, u2 = drive(t, (u1, u2))
            x = step(x, (u1, u2, qh[0], qh[1], qh[2], qh[3], sto1, sto2), h)
        advance(THM, TL, h)
        if supervisor is not None:      # its sample at t_k, output from t_(k+1) on
            supervisor.sample(t, (Fx, Fy, Tz, THM[0], THM[1], q1, q2, dq1, dq2, i1, i2, out[0],
                                  out[1]))
    width = len(rows[0])
    return np.fromiter(itertools.chain.from_iterable(rows), float,
                       count=len(rows) * width).reshape(len(rows), width)


def simulate(system: SystemSpec, settings: Dict[str, object] | None = None,
             experiment: Experiment = Experiment()) -> RunResult:
    """Run the system's models monolithically; columns named as the co-simulation's."""
    from human_fmu import humanmotion_model
    from plant_fmu import exoplant_model

    if experiment.algorithm != "gauss-seidel":
        raise ConfigurationError("the monolithic loop is the Gauss-Seidel order by nature")
    n = experiment.steps()
    resolved = resolve_settings(system, settings or {})
    values = {inst: {**_start_values(a), **resolved[inst]}
              for inst, a in system.components.items()}
    known = {f for f in exoplant_model.PARAMETER_INFO}
    p = exoplant_model.PlantParameters(**{k: float(v) for k, v in values["plant"].items()
                                          if k in known})
    if values["human"].get("recording"):
        raise ConfigurationError("the monolithic run replays the sinusoid only")
    A, f = float(values["human"]["amplitude"]), float(values["human"]["frequency"])
    t0, h = experiment.start_time, experiment.step
    wearer = humanmotion_model.paper_motion(A, f, float(values["human"].get("onset", 0.0)), t0,
                                            float(values["human"].get("reversal", 0.0)))
    model = system.components["controller"].model_identifier
    law = controller_law(model, values["controller"])
    supervisor = (SupervisorModel(values["supervisor"]) if "supervisor" in system.components
                  else None)

    columns = ["time"] + [f"{inst}.{name}" for inst, name, _ in output_columns(system)]
    ctrl_names = tuple(c.split(".", 1)[1] for c in columns if c.startswith("controller."))
    unknown = [c for c in ctrl_names if c not in law.columns]
    if unknown:
        raise ConfigurationError(f"the monolithic controller law gives no "
                                 f"{', '.join(unknown)}")
    produced = (list(LOOP_COLUMNS) + [f"controller.{c}" for c in law.columns]
                + ([f"supervisor.{c}" for c in SupervisorModel.columns] if supervisor else []))
    missing = [c for c in columns if c not in produced]
    if missing:
        raise ConfigurationError(f"the monolithic run does not compute {', '.join(missing)}")

    def motion(k):         # the HumanMotion FMU's time: currentCommunicationPoint + step
        return wearer(t0 if k == 0 else (t0 + (k - 1) * h) + h)

    stepper = exoplant_model.Stepper(p)
    start = _time.perf_counter()
    rows = closed_loop(p, law, motion, n, h, t0, stepper=stepper, supervisor=supervisor)
    wall = _time.perf_counter() - start
    data = rows[:, [produced.index(c) for c in columns]]
    return RunResult(columns=columns, data=data, experiment=experiment, parameters=resolved,
                     steps=n, wall_time_s=wall)
