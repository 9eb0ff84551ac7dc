"""The same system without FMI: one loop over the pure model modules.

The reference the co-simulation is checked against (Gauss-Seidel must equal it to 1e-9 rad)
and the baseline of the FMI-overhead benchmark. Per communication point
``t_k = t0 + k*h`` (docs/MODEL.md sections 1-3):

    q_H, dq_H = humanmotion_model.sinusoid(A, f, t_k)                       (Eq. 9)
    F_HM, T_HM = exoplant_model.interaction(p, q_M, q_H);  T_L = Kt i      (Eqs. 3, 6-8)
    U = the controller's output at t_k                                       (Eqs. 10-15)
    STO = the supervisor's output at t_k (safetysupervisor_model)
    x  <- exoplant_model.Stepper(p).step(x, (U, q_H, dq_H, STO), h)          (U held, q_H linear)
    state <- controller.advance(params, state, T_HM, T_L, h)
    supervisor.sample(t_k, (F_HM, T_HM, q_M, dq_M, i_A, U))

in each controller's own timing: FuzzyPDController outputs at ``t_k`` the law of the samples
at ``t_(k-1)`` (its ``advance`` evaluates and commits), the stand-in has direct feedthrough.
The supervisor, when the system has one, outputs at ``t_k`` what its sample at ``t_(k-1)``
decided (``supervisor_fmu/README.md``).

The parameters are the start values of the system's model descriptions (read as XML, no
FMU is executed) with the same ``instance.variable`` overrides as the master, so both runs
use the same numbers. The pure modules are loaded from ``plant_fmu/``, ``human_fmu/`` and
``controller_fmu/`` under private module names: the FMUs' own copies (pythonfmu imports
them by their plain names into the same interpreter) are never shadowed.
"""
from __future__ import annotations

import importlib
import sys
import time as _time
from pathlib import Path
from typing import Dict, List

import numpy as np

from .errors import ConfigurationError
from .master import Experiment, RunResult, output_columns, resolve_settings
from .ssp import ROOT, SystemSpec

__all__ = ["simulate", "load_private", "controller_law"]

_PRIVATE: Dict[tuple, dict] = {}


def load_private(folder: Path, names: List[str]) -> dict:
    """Import the modules ``names`` from ``folder`` (their imports of each other resolved)
    and remove their plain names from ``sys.modules`` again; cached per folder."""
    key = (str(folder), tuple(names))
    if key not in _PRIVATE:
        saved = {n: sys.modules.pop(n) for n in names if n in sys.modules}
        sys.path.insert(0, str(folder))
        try:
            mods = {n: importlib.import_module(n) for n in names}
        finally:
            sys.path.remove(str(folder))
            for n in names:
                sys.modules.pop(n, None)
            sys.modules.update(saved)
        _PRIVATE[key] = mods
    return _PRIVATE[key]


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


class _FuzzyPD:
    """``controller_fmu/fuzzypd_model``: outputs U, Kp, Kd per joint, in the FMU's timing: the
    law of the samples at ``t_k`` is output from ``t_(k+1)`` (no direct feedthrough)."""

    def __init__(self, values):
        mods = load_private(ROOT / "controller_fmu", ["fuzzypd_rules", "fuzzypd_model"])
        self.m = m = mods["fuzzypd_model"]
        known = set(m.ControllerParameters().flat())
        self.p = m.ControllerParameters.from_flat({k: v for k, v in values.items() if k in known})
        self.law = m.make_law(self.p)        # the compiled law the FMU calls, once
        self.state = m.initial_state()
        self.ev = m.first_output(self.law)   # what the FMU outputs before its first step

    def output(self, THM, TL):
        ev = self.ev
        count = self.state.saturation_count
        return {"shoulder.U": ev.U[0], "elbow.U": ev.U[1], "shoulder.Kp": ev.Kp1[0],
                "shoulder.Kd": ev.Kd1[0], "elbow.Kp": ev.Kp1[1], "elbow.Kd": ev.Kd1[1],
                "shoulder.saturation_count": count[0], "elbow.saturation_count": count[1]}

    def advance(self, THM, TL, h):
        ev = self.law.evaluate(self.state, THM, TL)
        self.state = self.law.commit(self.state, ev, THM, h)
        self.ev = ev


class _StandIn:
    """``cosim/standin/cosim_standin_model``: the test stand-in (conventional PD + PI)."""

    def __init__(self, values):
        m = load_private(ROOT / "cosim" / "standin", ["cosim_standin_model"])["cosim_standin_model"]
        self.m = m
        self.p = m.StandInParameters(
            Kp_star=(values["shoulder.Kp_star"], values["elbow.Kp_star"]),
            Kd_star=(values["shoulder.Kd_star"], values["elbow.Kd_star"]),
            Kp2=values["Kp2"], Ki2=values["Ki2"], U_max=values["U_max"])
        self.state = m.initial_state()
        self.steps = 0

    def output(self, THM, TL):
        U = self.m.output(self.p, self.state, THM, TL)
        p = self.p
        return {"shoulder.U": U[0], "elbow.U": U[1], "shoulder.Kp": p.Kp_star[0],
                "shoulder.Kd": p.Kd_star[0], "elbow.Kp": p.Kp_star[1], "elbow.Kd": p.Kd_star[1],
                "steps": self.steps}

    def advance(self, THM, TL, h):
        self.state = self.m.advance(self.p, self.state, THM, TL, h)
        self.steps += 1


class _Supervisor:
    """``supervisor_fmu/safetysupervisor_model``: the FMU's outputs at ``t_k`` are what its
    sample at ``t_(k-1)`` decided (no direct feedthrough)."""

    NAMES = ("shoulder.STO", "elbow.STO", "tripped", "trip_time", "reason", "reason_joint")

    def __init__(self, values):
        m = load_private(ROOT / "supervisor_fmu",
                         ["safetysupervisor_model"])["safetysupervisor_model"]
        known = set(m.PARAMETER_INFO)
        self.s = m.Supervisor(m.SupervisorParameters.from_flat(
            {k: v for k, v in values.items() if k in known}))
        self.out = m.initial_outputs()

    def row(self):
        o = self.out
        return (*o.reals(), o.reason, o.reason_joint)

    def sample(self, t, x):
        self.out = self.s.sample(t, x)


#: controller FMU modelIdentifier -> pure law adapter
LAWS = {"FuzzyPDController": _FuzzyPD, "CosimStandInController": _StandIn}


def controller_law(model_identifier: str, values: dict):
    try:
        return LAWS[model_identifier](values)
    except KeyError:
        raise ConfigurationError(f"no pure module known for the controller FMU "
                                 f"{model_identifier!r}; the monolithic run knows "
                                 f"{', '.join(LAWS)}") from None


def simulate(system: SystemSpec, settings: Dict[str, object] | None = None,
             experiment: Experiment = Experiment()) -> RunResult:
    """Run the system's models monolithically; columns named as the co-simulation's."""
    if experiment.algorithm != "gauss-seidel":
        raise ConfigurationError("the monolithic loop is the Gauss-Seidel order by nature")
    n = experiment.steps()
    resolved = resolve_settings(system, settings or {})
    values = {inst: {**_start_values(a), **resolved[inst]}
              for inst, a in system.components.items()}
    plant_mod = load_private(ROOT / "plant_fmu", ["exoplant_model"])["exoplant_model"]
    human_mod = load_private(ROOT / "human_fmu", ["humanmotion_model"])["humanmotion_model"]
    known = {f for f in plant_mod.PARAMETER_INFO}
    p = plant_mod.PlantParameters(**{k: float(v) for k, v in values["plant"].items() if k in known})
    stepper = plant_mod.Stepper(p, folder=str(ROOT / "plant_fmu"))
    interaction = plant_mod.interaction
    if values["human"].get("recording"):
        raise ConfigurationError("the monolithic run replays the sinusoid only")
    A, f = float(values["human"]["amplitude"]), float(values["human"]["frequency"])
    sinusoid = human_mod.sinusoid
    law = controller_law(system.components["controller"].model_identifier, values["controller"])

    supervisor = _Supervisor(values["supervisor"]) if "supervisor" in system.components else None

    columns = ["time"] + [f"{inst}.{name}" for inst, name, _ in output_columns(system)]
    plant_names = ("shoulder.qM", "elbow.qM", "shoulder.dqM", "elbow.dqM", "shoulder.iA",
                   "elbow.iA", "shoulder.TL", "elbow.TL", "shoulder.THM", "elbow.THM", "Fx",
                   "Fy", "Tz")
    human_names = ("shoulder.qH", "elbow.qH", "shoulder.dqH", "elbow.dqH")
    ctrl_names = tuple(c.split(".", 1)[1] for c in columns if c.startswith("controller."))
    probe = controller_law(system.components["controller"].model_identifier,
                           values["controller"]).output((0.0, 0.0), (0.0, 0.0))
    unknown = [c for c in ctrl_names if c not in probe]
    if unknown:
        raise ConfigurationError(f"the monolithic controller law gives no "
                                 f"{', '.join(unknown)}")
    produced = (["time"] + [f"human.{c}" for c in human_names]
                + [f"plant.{c}" for c in plant_names] + [f"controller.{c}" for c in ctrl_names]
                + ([f"supervisor.{c}" for c in _Supervisor.NAMES] if supervisor else []))
    missing = [c for c in columns if c not in produced]
    if missing:
        raise ConfigurationError(f"the monolithic run does not compute {', '.join(missing)}")
    rows = []
    append = rows.append
    t0, h = experiment.start_time, experiment.step
    qH1, qH2, _, _ = sinusoid(A, f, t0)
    x = (qH1, qH2, 0.0, 0.0, 0.0, 0.0)            # docs/MODEL.md section 1: at the wearer's pose
    Kt = p.Kt
    start = _time.perf_counter()
    for k in range(n + 1):
        t = t0 + k * h                             # as the master: t0 + k*h
        qh = sinusoid(A, f, t if k == 0 else (t0 + (k - 1) * h) + h)
        q1, q2, dq1, dq2, i1, i2 = x
        (Fx, Fy, Tz), THM = interaction(p, (q1, q2), (qh[0], qh[1]))
        TL = (Kt * i1, Kt * i2)
        out = law.output(THM, TL)
        sto = supervisor.out.sto if supervisor else 0.0
        append((t, *qh, q1, q2, dq1, dq2, i1, i2, TL[0], TL[1], THM[0], THM[1], Fx, Fy, Tz,
                *[out[c] for c in ctrl_names], *(supervisor.row() if supervisor else ())))
        if k == n:
            break
        x = stepper.step(x, (out["shoulder.U"], out["elbow.U"], qh[0], qh[1], qh[2], qh[3],
                             sto, sto), h)
        law.advance(THM, TL, h)
        if supervisor:
            supervisor.sample(t, (Fx, Fy, Tz, THM[0], THM[1], q1, q2, dq1, dq2, i1, i2,
                                  out["shoulder.U"], out["elbow.U"]))
    wall = _time.perf_counter() - start
    data = np.array(rows)[:, [produced.index(c) for c in columns]]
    return RunResult(columns=columns, data=data, experiment=experiment, parameters=resolved,
                     steps=n, wall_time_s=wall)

