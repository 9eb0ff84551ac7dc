"""The fault campaign: every single fault of the catalogue, with and without the supervisor.

    python cosim/run.py faults --out DIR [--short] [--jobs 2]

Each fault of :data:`CATALOGUE` runs on the default system (fuzzy-PD, A = pi/3, f = 1/3 Hz,
1 ms, Gauss-Seidel) at 0 and 10 kg, once with the safety supervisor (the instance
``supervisor`` of ``fmus/ExoSystem.ssp``) and once without it -- the supervisor and its
connections *removed* from the system, so that the plant's safe-torque-off and selector inputs
keep their start value 0 (torque on, the controller's commands) and nobody watches: the
system as it was before the supervisor.
The faults are the master's (cosim/core/manipulators.py): a sensor fault (``T_HM``, ``q_M``)
corrupts what every consumer of that output sees (the controller and the supervisor); a
controller-output fault acts on ``controller.U`` (the plant and the supervisor see it); a dead
motor is its drive's power stage off (the plant's ``STO`` input of that joint held at 1,
whatever the supervisor commands); the load events set ``plant.m_load``. Every fault starts at
``onset`` and lasts to the end of the run.

Writes ``DIR/faults.csv`` (:data:`COLUMNS`, one row per run, none dropped), ``DIR/report.md``
(the table, the faults no supervisor can contain with the physics of why, a figure per
fault: ``|F_HM| = hypot(Fx, Fy)`` over time with and without the supervisor and the 150 N
line of ISO/TS 15066) and ``DIR/fault_<name>.png``, all from the runs recorded as they end
(``DIR/runs.csv``, :data:`RUN_COLUMNS`, and ``DIR/records/``): a rerun into the same ``DIR``
reuses them. The measures are taken from the onset to the end of the run, but one, taken over
the whole run:

* ``peak_force_run_N``: max ``hypot(plant.Fx, plant.Fy)`` from 0 to the end (what the wearer
  gets over the run: the campaign's headline and the limit check);
* ``peak_force_N``: max ``hypot(plant.Fx, plant.Fy)``; ``peak_THM_Nm``: max ``|T_HM|`` of
  either joint (the true torque, the plant's output); ``peak_error_rad``: max ``|q_H - q_M|``
  of either joint;
* ``detected``: the supervisor tripped at or after the onset; ``detect_ms``: its
  ``trip_time`` (the sample at which it saw the violation) minus the onset; ``safe_ms``: from
  that sample to the first point at which both joints are in the safe state;
* ``reason``: the supervisor's reason code (its name), or what happened without it; a fault
  that neither the drives left running, nor both switched off at the onset, nor the
  supervisor tripped at the onset hold within 150 N starts with ``uncontainable:``
  (:func:`containment`).
"""
from __future__ import annotations

import csv
import functools
import math
import re
import time as _time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from cosim.core import ssp as _ssp
from cosim.core.errors import CosimError
from cosim.core.manipulators import Event, Fault
from cosim.core.master import Experiment
from human_fmu import humanmotion_model

__all__ = ["COLUMNS", "FORCE_LIMIT_N", "SUPERVISOR", "CATALOGUE", "Timing", "FULL", "SHORT",
           "Case", "cases", "run_case", "run_campaign", "containment", "physics",
           "following_force", "headline",
           "braking", "wearer", "without_supervisor", "close_instances",
           "markdown_table"]

COLUMNS = ("fault", "joint", "m_load", "supervisor", "detected", "detect_ms", "safe_ms",
           "peak_force_run_N", "peak_force_N", "peak_THM_Nm", "peak_error_rad", "reason")
#: ISO/TS 15066, Annex A: the maximum quasi-static contact force on the upper arm and elbow
FORCE_LIMIT_N = 150.0
#: the instance the campaign runs with and removes (fmus/ExoSystem.ssp)
SUPERVISOR = "supervisor"
JOINTS = ("shoulder", "elbow")
LOADS = (0.0, 10.0)
#: the size of the T_HM faults per joint [N.m]: the end of the fuzzy scheduler's T_e universe
#: (docs/MODEL.md section 2), the largest torque error the controller's rule base tells apart
THM_SCALE = {"shoulder": 5.0, "elbow": 2.0}
#: the controller's voltage limit [V] (its parameter U_max)
U_MAX = 48.0
NOISE_SEED = 1
#: the force limit [N] that makes the supervisor trip at once (containment's reference run)
TRIP_F_MAX = 1e-9
#: the controller's documented reaction to a non-finite input (controller_fmu/README.md): the
#: drive off, U = 0, and the instance failed; the run goes on with its outputs held there
CONTROLLER_FAIL_SAFE = {"controller": {"shoulder.U": 0.0, "elbow.U": 0.0}}


@dataclass(frozen=True)
class Timing:
    """A campaign's runs: from 0 to ``stop_time`` [s], every fault from ``onset`` on."""

    stop_time: float
    onset: float


#: ``cosim/run.py faults``: 3 s runs (the paper's), the fault at 1 s
FULL = Timing(3.0, 1.0)
#: ``--short`` (make run): 1 s runs, the fault at 0.5 s (the same pose of the wearer)
SHORT = Timing(1.0, 0.5)

Build = Callable[[str, float, bool], Tuple[List[Fault], List[Event]]]


@dataclass(frozen=True)
class Entry:
    """One fault of the catalogue: ``build(joint, onset, supervised)`` gives its faults and
    events; ``torque_free``: the joints it leaves without motor torque whatever any
    supervisor does (for :func:`containment`)."""

    name: str
    what: str
    joints: Tuple[str, ...]
    loads: Tuple[float, ...]
    build: Build
    torque_free: Callable[[str], Tuple[str, ...]] = lambda joint: ()


def _on(kind: str, target: str, **params) -> Build:
    return lambda j, t, sup: ([Fault(kind, target.format(j=j), t, **params)], [])


def _sized(kind: str, key: str, factor: float) -> Build:
    return lambda j, t, sup: ([Fault(kind, f"plant.{j}.THM", t,
                                     **{key: factor * THM_SCALE[j],
                                        **({"seed": NOISE_SEED} if kind == "noise" else {})})],
                              [])


def _dead_motor(j: str, t: float, supervised: bool):
    """The joint's drive off: its STO input at 1 -- over the supervisor's command when the
    supervisor drives it, else held by the master (an unconnected input)."""
    if supervised:
        return [Fault("value", f"{SUPERVISOR}.{j}.STO -> plant.{j}.STO", t, value=1.0)], []
    return [], [Event.override(t, f"plant.{j}.STO", 1.0)]


def _load(to: float) -> Build:
    return lambda j, t, sup: ([], [Event.set(t, "plant.m_load", to)])


CATALOGUE: Tuple[Entry, ...] = (
    Entry("THM_stuck", "joint torque sensor T_HM stuck at its last value", JOINTS, LOADS,
          _on("stuck", "plant.{j}.THM")),
    Entry("THM_bias", "T_HM reads too high by the end of the T_e universe (5 N.m shoulder, "
          "2 N.m elbow)", JOINTS, LOADS, _sized("bias", "bias", 1.0)),
    Entry("THM_gain2", "T_HM reads twice the true torque", JOINTS, LOADS,
          _on("gain", "plant.{j}.THM", gain=2.0)),
    Entry("THM_noise", f"Gaussian noise on T_HM, sigma a fifth of the T_e universe (1 N.m "
          f"shoulder, 0.4 N.m elbow), seed {NOISE_SEED}", JOINTS, LOADS,
          _sized("noise", "sigma", 0.2)),
    Entry("THM_nan", "T_HM reads NaN", JOINTS, LOADS, _on("nan", "plant.{j}.THM")),
    Entry("qM_frozen", "encoder q_M frozen at its last value", JOINTS, LOADS,
          _on("stuck", "plant.{j}.qM")),
    Entry("U_frozen", "controller output frozen: a hung board, both joints' U held at their "
          "last value", ("both",), LOADS,
          lambda j, t, sup: ([Fault("stuck", f"controller.{x}.U", t) for x in JOINTS], [])),
    Entry("U_stuck_max", f"controller output stuck at +U_max ({U_MAX:g} V)", JOINTS, LOADS,
          _on("value", "controller.{j}.U", value=U_MAX)),
    Entry("motor_dead", "one motor dead: its drive's power stage off (STO held at 1: no motor "
          "torque, armature closed through the braking resistor)", JOINTS, LOADS, _dead_motor,
          torque_free=lambda joint: (joint,)),
    Entry("load_dropped", "the load dropped: m_load 10 -> 0 kg", ("-",), (10.0,), _load(0.0)),
    Entry("load_picked_up", "the load picked up: m_load 0 -> 10 kg", ("-",), (0.0,),
          _load(10.0)),
)
#: not a fault: both drives switched off at the onset, the best-timed reaction any supervisor
#: acting on the drives' STO inputs can have (what :func:`containment` weighs)
SAFE_AT_ONSET = Entry("safe_at_onset", "both drives off (STO) from the onset", ("both",), LOADS,
                      lambda j, t, sup: ([], [Event.override(t, f"plant.{x}.STO", 1.0)
                                              for x in JOINTS]))
_ENTRIES = {e.name: e for e in CATALOGUE + (SAFE_AT_ONSET,)}


@dataclass(frozen=True)
class Case:
    """One run of the campaign."""

    fault: str
    joint: str
    m_load: float
    supervisor: bool
    #: the reference run of :func:`containment`: the supervisor made to trip at the onset
    #: (its force limit set to ~0 there), the best-timed reaction it can have
    trip_at_onset: bool = False

    @property
    def entry(self) -> Entry:
        return _ENTRIES[self.fault]


def cases() -> List[Case]:
    """Every run of the catalogue, with and without the supervisor (that order per fault)."""
    return [Case(e.name, j, m, sup) for e in CATALOGUE for j in e.joints for m in e.loads
            for sup in (True, False)]


# ============================================================================ one run
def without_supervisor(system):
    """The system with the supervisor instance and its connections removed."""
    keep = [c for c in system.connections if SUPERVISOR not in (c.start_element, c.end_element)]
    return replace(system, components={k: v for k, v in system.components.items()
                                       if k != SUPERVISOR},
                   sources={k: v for k, v in system.sources.items() if k != SUPERVISOR},
                   connections=keep)


_SYSTEMS: Dict[Tuple[str, bool], object] = {}


def _warm(path: str, supervised: bool):
    """This worker's instances of the system with or without the supervisor, reset between
    runs (cosim/studies/reuse.py: the same rows as fresh instances)."""
    key = (path, supervised)
    if key not in _SYSTEMS:
        from cosim.studies.reuse import WarmSystem
        system = _ssp.read(Path(path))
        if SUPERVISOR not in system.components and supervised:
            _SYSTEMS[key] = None
        else:
            _SYSTEMS[key] = WarmSystem(system if supervised else without_supervisor(system))
    return _SYSTEMS[key]


def close_instances() -> None:
    """Free the instances this process keeps between runs (:func:`run_case`)."""
    for warm in _SYSTEMS.values():
        if warm is not None:
            warm.close()
    _SYSTEMS.clear()


def _settings(m_load: float) -> Dict[str, object]:
    from cosim.studies import scenarios
    return {**scenarios.load("default").parameters, "plant.m_load": m_load}


def _peak(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(np.max(np.abs(x))) if x.size else math.nan


def _load_after(case: Case) -> float:
    """The load in force after the onset (a load event changes it)."""
    events = case.entry.build(case.joint, 0.0, case.supervisor)[1]
    return next((e.value for e in events if e.variable == "plant.m_load"), case.m_load)


def _unrun(case: Case, reason: str) -> dict:
    """What :func:`run_case` returns for a case not run (yet): its keys, ``reason``."""
    row = dict(fault=case.fault, joint=case.joint, m_load=case.m_load,
               supervisor=case.supervisor, detected="", detect_ms="", safe_ms="",
               peak_force_run_N="", peak_force_N="", peak_THM_Nm="", peak_error_rad="",
               reason=reason)
    return dict(row=row, time=[], force=[], wall_s=0.0)


def run_case(item, shared=None) -> dict:
    """One case in a worker: ``item = (case, ssp path, timing)``. Returns the row of
    faults.csv (:data:`COLUMNS`), ``time`` and ``force`` (|F_HM| from 0 to the end), and
    ``wall_s``; a run the master refused is a row whose reason says why."""
    case, path, timing = item
    t0 = _time.perf_counter()
    out = _unrun(case, "")
    row = out["row"]
    warm = _warm(path, case.supervisor)
    if warm is None:
        row["reason"] = (f"waiting: {Path(path).name} has no instance '{SUPERVISOR}' (the "
                         "SafetySupervisor FMU): not run")
        return out
    faults, events = case.entry.build(case.joint, timing.onset, case.supervisor)
    if case.trip_at_onset:
        events = events + [Event.set(timing.onset, f"{SUPERVISOR}.F_max", TRIP_F_MAX)]
    try:
        result = warm.run(_settings(case.m_load), Experiment(stop_time=timing.stop_time),
                          events=events, faults=faults, fail_safe=CONTROLLER_FAIL_SAFE)
    except CosimError as err:
        row["reason"] = f"refused: {' '.join(str(err).split())}"
        return out
    measured = _measure(result, case, timing)
    row.update(measured.pop("row"))
    out.update(measured, wall_s=_time.perf_counter() - t0)
    if not case.supervisor:
        out["physics"] = physics(case.entry, case.joint, case.m_load, timing)
    return out


def _measure(r, case: Case, timing: Timing) -> dict:
    row = {}
    t = r.time
    k0 = int(np.searchsorted(t, timing.onset - 1e-9))
    force = np.hypot(r["plant.Fx"], r["plant.Fy"])
    row["peak_force_run_N"] = _peak(force)
    row["peak_force_N"] = _peak(force[k0:])
    row["peak_THM_Nm"] = max(_peak(r[f"plant.{j}.THM"][k0:]) for j in JOINTS)
    row["peak_error_rad"] = max(_peak(r[f"human.{j}.qH"][k0:] - r[f"plant.{j}.qM"][k0:])
                                for j in JOINTS)
    notes = []
    if case.supervisor:
        notes += _supervision(r, timing, row)
    else:
        row["detected"] = False
        notes.append("no supervisor")
    for c in r.continued:
        why = re.sub(r"^\w+: at t = [^:]*: ", "", c["logged"]).split(";")[0]
        notes.append(f"{c['instance']} failed at t = {c['time']:.4g} s ({why}): its outputs "
                     "held at "
                     + ", ".join(f"{k.split('.', 1)[1]} = {v:g}" for k, v in c["outputs"].items()))
    if r.failure is not None:
        notes.append(f"run stopped: {' '.join(str(r.failure).split())}")
    elif row["peak_force_run_N"] > FORCE_LIMIT_N:
        notes.append(f"peak |F_HM| {row['peak_force_run_N']:.0f} N > {FORCE_LIMIT_N:g} N"
                     + ("" if row["peak_force_N"] > FORCE_LIMIT_N else
                        f" before the onset ({row['peak_force_N']:.0f} N after it)"))
    row["reason"] = "; ".join(notes)
    return dict(row=row, time=t.tolist(), force=force.tolist())


def _supervision(r, timing: Timing, row: dict) -> List[str]:
    """``detected``, ``detect_ms``, ``safe_ms`` from the supervisor's outputs; the reason."""
    tripped = r[f"{SUPERVISOR}.tripped"]
    trip_time = r[f"{SUPERVISOR}.trip_time"]
    code = r[f"{SUPERVISOR}.reason"]
    hit = np.flatnonzero(tripped >= 0.5)
    if not hit.size:
        row["detected"] = False
        return ["not detected"]
    k = hit[0]
    seen = float(trip_time[k])
    name = _reason_name(int(code[k]))
    if seen < timing.onset - 1e-9:
        row["detected"] = False
        return [f"false trip: {name} at t = {seen:.4g} s, before the fault"]
    row["detected"] = True
    row["detect_ms"] = (seen - timing.onset) * 1e3
    after = r.time >= seen - 1e-9
    safe = _supervisor_model().safe_state_time(
        r.time[after], [_sto_at_plant(r, j)[after] for j in JOINTS],
        [r[f"plant.{j}.iA"][after] for j in JOINTS], [r[f"plant.{j}.dqM"][after] for j in JOINTS],
        fallback=[r[f"{SUPERVISOR}.{j}.fallback"][after] for j in JOINTS])
    row["safe_ms"] = "" if safe is None else (float(safe) - seen) * 1e3
    return [name] if safe is not None else [name, "safe state not reached"]


def _sto_at_plant(r, joint: str) -> np.ndarray:
    """The plant's STO input of ``joint`` as it was set: the supervisor's output, or what a
    fault on that connection made of it."""
    faulted = f"fault:{SUPERVISOR}.{joint}.STO->plant.{joint}.STO"
    return r[faulted] if faulted in r.columns else r[f"{SUPERVISOR}.{joint}.STO"]


def _supervisor_model():
    """supervisor_fmu/safetysupervisor_model.py (reason names, the safe-state definition)."""
    from supervisor_fmu import safetysupervisor_model
    return safetysupervisor_model


def _reason_name(code: int) -> str:
    return _supervisor_model().REASON_NAMES.get(code, f"reason {code}")


# ============================================================================ physics
def _plant(m_load: float):
    from plant_fmu import exoplant_model as model
    return model, model.PlantParameters().with_(m_load=m_load)


def braking(m_load: float = 0.0) -> float:
    """The torque per joint speed of a drive whose power stage is off [N.m.s/rad]: the
    armature closed through ``R_brake`` (``LA di/dt = -(RA + R_brake) i - Ke dq``, at steady
    state ``T = -Kt Ke dq / (RA + R_brake)``), plus the joint's viscous friction ``b``."""
    _, p = _plant(m_load)
    return p.Kt * p.Ke / (p.RA + p.R_brake) + p.b


def following_force(qH: Tuple[float, float], dqH: Tuple[float, float],
                    ddqH: Tuple[float, float], m_load: float, free: Sequence[str],
                    cuff_torque: bool = False):
    """The least ``|F_HM| = hypot(Fx, Fy)`` with which the arm can follow the wearer's motion
    (pose ``qH``, speed ``dqH``, acceleration ``ddqH``) when the joints ``free`` give no motor
    torque -- their drives off, braking (:func:`braking`) -- and the other joint any torque:
    the interaction then carries a torque-free joint's inertia, Coriolis, gravity and braking,
    ``T_HM,j(q) = (M ddq_H + C(dq_H) + G(q))_j + c dq_H,j``, over the arm's poses ``q`` near
    the wearer's (the inertial terms at the wearer's motion). Both joints free: the one pose
    where both balance (two equations, two unknowns). With ``cuff_torque``:
    ``(force, Tz)``."""
    from scipy import optimize
    model, p = _plant(m_load)
    idx = [JOINTS.index(j) for j in free]
    c = braking(m_load)
    (m11, m12), (_, m22) = model.mass_matrix(p, qH[1])
    cor = model.coriolis(p, qH[1], *dqH)
    inertial = (m11 * ddqH[0] + m12 * ddqH[1] + cor[0], m12 * ddqH[0] + m22 * ddqH[1] + cor[1])

    def residual(q):
        _, thm = model.interaction(p, (q[0], q[1]), qH)
        g = model.gravity(p, q[0], q[1])
        return np.array([thm[i] - g[i] - inertial[i] - c * dqH[i] for i in idx])

    def force(q):
        f, _ = model.interaction(p, (q[0], q[1]), qH)
        return math.hypot(f[0], f[1])

    def result(q, ok):
        if not ok:
            return (math.nan, math.nan) if cuff_torque else math.nan
        f, _ = model.interaction(p, (q[0], q[1]), qH)
        return (math.hypot(f[0], f[1]), f[2]) if cuff_torque else math.hypot(f[0], f[1])

    start = np.array(qH, dtype=float)
    if not idx:
        return result(start, True)
    if len(idx) == 2:
        sol = optimize.root(residual, start, tol=1e-12)
        return result(sol.x, sol.success)
    sol = optimize.minimize(lambda q: force(q) ** 2, start, method="SLSQP",
                            constraints=[dict(type="eq", fun=residual)],
                            options=dict(ftol=1e-12, maxiter=200))
    return result(sol.x, sol.success)


def wearer(amp: float, freq: float, t: float, reversal: float = humanmotion_model.REVERSAL):
    """The wearer's ``(q_H, dq_H, ddq_H)`` at ``t``: the HumanMotion FMU's motion after its
    onset (``human_fmu/README.md`` Eqs. H1, H2, H5)."""
    return humanmotion_model.kinematics(amp, freq, t, reversal)


def _motion(amp: float, freq: float, timing: Timing, every: float, reversal: float):
    samples = int(round((timing.stop_time - timing.onset) / every)) + 1
    return [wearer(amp, freq, t, reversal)
            for t in np.linspace(timing.onset, timing.stop_time, samples)]


@functools.lru_cache(maxsize=None)
def _safe_state_force(amp: float, freq: float, m_load: float, timing: Timing,
                      every: float, reversal: float) -> float:
    return max(following_force(*m, m_load, JOINTS)
               for m in _motion(amp, freq, timing, every, reversal))


def physics(entry: Entry, joint: str, m_load: float, timing: Timing,
            every: float = 0.05) -> Dict[str, float]:
    """Along the wearer's motion from the onset to the end (every ``every`` s), the largest
    :func:`following_force`: ``safe_state_N`` with both drives off (what a torque-off trip
    of the supervisor does: STO on both joints), and for a fault that leaves a joint without motor
    torque (``entry.torque_free``) ``best_N``, with only that joint off and the other
    commanded as well as can be -- a bound for any supervisor acting on the plant's inputs,
    and ``best_Tz_Nm``, the cuff torque ``|Tz|`` that bound leaves to the wearer."""
    from cosim.core.master import parse_value
    from cosim.studies import scenarios
    params = scenarios.load("default").parameters
    amp = float(parse_value(params["human.amplitude"]))
    freq = float(parse_value(params["human.frequency"]))
    reversal = float(parse_value(params.get("human.reversal", humanmotion_model.REVERSAL)))
    motion = _motion(amp, freq, timing, every, reversal)
    out = dict(safe_state_N=_safe_state_force(amp, freq, m_load, timing, every, reversal))
    free = entry.torque_free(joint)
    if free:
        best = [following_force(*m, m_load, free, cuff_torque=True) for m in motion]
        worst = max(range(len(best)), key=lambda i: best[i][0])
        out.update(best_N=best[worst][0], best_Tz_Nm=max(abs(b[1]) for b in best))
    return out


#: how :func:`containment` names the supervisor's reaction it weighs
TRIPPED = "the supervisor tripped at the onset"
ONE_DRIVE = ("the supervisor's own reaction (S10: the dead drive off, the one-drive law on "
             "the other, or both off where it has none)")


def containment(peak_without, peak_off, phys: Dict[str, float],
                peak_fallback=None, reaction: str = TRIPPED) -> Optional[str]:
    """``uncontainable: ...`` when none of the reactions measured keeps |F_HM| within
    :data:`FORCE_LIMIT_N`: left running, the drives exceed it
    (``peak_without``, the run without the supervisor); switched off at the very onset --
    the best-timed trip to torque off -- they exceed it too (``peak_off``, both STO held from
    the onset: the braked arm dragged along by the wearer); and the supervisor's own reaction
    at the very onset exceeds it (``peak_fallback``, the run with the supervisor tripped at
    the onset: its fallback law on the drives, or torque off where that law cannot run; None
    when it was not needed, the supervised run being within the limit; ``reaction`` names
    it: for a dead motor, :data:`ONE_DRIVE`, the supervised run itself). ``phys``
    (:func:`physics`) adds the quasi-steady estimate, and for a dead motor what commanding
    the healthy drive could reach: the computed bound beside the measured value, which
    leaves out the dead joint's swing on the cuff's spring. None otherwise."""
    over = [isinstance(x, float) and x > FORCE_LIMIT_N
            for x in (peak_without, peak_off, peak_fallback)]
    if not all(over):
        return None
    text = (f"uncontainable: left running {peak_without:.0f} N; both drives off from the onset "
            f"{peak_off:.0f} N (each brakes the wearer's motion at {braking():.0f} N.m.s/rad; "
            f"quasi-steady {phys['safe_state_N']:.0f} N); {reaction} "
            f"{peak_fallback:.0f} N; all > {FORCE_LIMIT_N:g} N")
    if "best_N" in phys:
        text += (f"; computed bound: commanding the healthy drive could hold "
                 f"~{phys['best_N']:.0f} N with the cuff carrying ~{phys['best_Tz_Nm']:.0f} N.m "
                 "quasi-steadily (the dead joint's swing on the cuff's spring left out)")
    return text


# ============================================================================ campaign
#: the campaign's runs table (``DIR/runs.csv``, appended as each run ends): the case of each
#: run and whether it failed; its whole record (the row of faults.csv, |F_HM| over time, the
#: physics) in ``DIR/records/KEY.npz`` (:class:`cosim.studies.batch.RunsTable`)
RUN_COLUMNS = ("key", "status", "message", "fault", "joint", "m_load", "supervisor",
               "trip_at_onset")


def _run_row(case: Case, res: dict) -> dict:
    """A run's row of runs.csv: its case; failed when its reason says the run failed or was
    refused (a failed run is run again when the campaign resumes)."""
    reason = str(res["row"]["reason"])
    failed = reason.startswith(("failed: ", "refused: "))
    return dict(status="failed" if failed else "ok",
                message=reason.removeprefix("failed: ") if failed else "", fault=case.fault,
                joint=case.joint, m_load=case.m_load, supervisor=case.supervisor,
                trip_at_onset=case.trip_at_onset)


def _recorded(ex, todo: List[Case], path: Path, timing: Timing, system, table, progress,
              desc: str, say) -> List[dict]:
    """The runs of ``todo`` (in order): those of the runs table reused, the others run on
    the executor, each recorded as it ends (:func:`cosim.studies.batch.run_records`)."""
    from cosim.studies import batch
    from cosim.studies.executors import code_sha
    keys = [batch.item_key("faults", asdict(c), asdict(timing), system.sha256, code_sha())
            for c in todo]
    return batch.run_records(ex, run_case, [(c, str(path), timing) for c in todo], keys, table,
                             lambda i, res: _run_row(todo[i], res),
                             on_error=lambda item, message: _unrun(item[0], f"failed: {message}"),
                             warn=say, say=say, progress=progress, desc=desc)


def run_campaign(out: Path, timing: Timing = FULL, jobs: int = 2, ssp_path: Path | None = None,
                 progress=None, say=None) -> Path:
    """Every case of :func:`cases` on a pool of ``jobs`` processes (0: this one), through the
    batch capability's executor (:mod:`cosim.studies.batch`), the figures rendered on it
    (:func:`cosim.studies.report.render`); writes faults.csv, the figures and report.md into
    ``out``; returns the report's path.

    Each run is written as it ends (``out/runs.csv`` and ``out/records/``, :data:`RUN_COLUMNS`);
    a rerun into the same ``out`` reuses them (``say`` gets a line saying how many) and the
    outputs are written from them; a stop (Ctrl-C) keeps them. Every run failed for one
    reason is :class:`cosim.studies.batch.StudyFailed`."""
    from cosim.studies import batch, report as _report_tools
    from cosim.studies.executors import make_executor
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = Path(ssp_path or _ssp.DEFAULT_SSP)
    if not path.exists():
        from cosim.core.errors import FMUFileError
        raise FMUFileError(f"{path} not found; build it with 'make fmus'")
    system = batch.System(path)            # an unreadable archive refused before any run
    table = batch.RunsTable(out / "runs.csv", columns=RUN_COLUMNS, records=out / "records",
                            what="the fault campaign")
    todo = cases()
    reference = [Case(SAFE_AT_ONSET.name, "both", m, False) for m in LOADS]
    start = _time.perf_counter()
    off_at_onset: Dict[float, float] = {}

    with make_executor(jobs) as ex:
        results = _recorded(ex, todo + reference, path, timing, system, table, progress,
                            "fault campaign", say)
        reason = batch.common_failure([(row["status"], row["message"]) for row in
                                       (_run_row(c, r) for c, r in zip(todo + reference,
                                                                       results))])
        if reason is not None:
            raise batch.StudyFailed(f"every one of the {len(results)} runs of the fault "
                                    f"campaign failed: {reason} (recorded in {table.path}; "
                                    "they are run again next time)")
        for c, res in zip(reference, results[len(todo):]):
            off_at_onset[c.m_load] = res["row"]["peak_force_N"]
        results = results[:len(todo)]
        # the supervised runs above the limit again, the supervisor tripped at the onset; but
        # a dead motor, whose reaction (S10: the one-drive law) a force trip would not give:
        # its supervised run is that reaction, detected within a few ms of the onset
        above = [(c, res) for c, res in zip(todo, results)
                 if c.supervisor and isinstance(res["row"]["peak_force_N"], float)
                 and res["row"]["peak_force_N"] > FORCE_LIMIT_N]
        over = [replace(c, trip_at_onset=True) for c, _ in above
                if not c.entry.torque_free(c.joint)]
        tripped_at_onset = {(c.fault, c.joint, c.m_load): res["row"]["peak_force_N"]
                            for c, res in above if c.entry.torque_free(c.joint)}
        if over:
            for c, res in zip(over, _recorded(ex, over, path, timing, system, table, progress,
                                              "reference runs", say)):
                tripped_at_onset[(c.fault, c.joint, c.m_load)] = res["row"]["peak_force_N"]
        verdicts = {(c.fault, c.joint, c.m_load):
                    containment(res["row"]["peak_force_N"],
                                off_at_onset.get(_load_after(c)), res["physics"],
                                tripped_at_onset.get((c.fault, c.joint, c.m_load)),
                                ONE_DRIVE if c.entry.torque_free(c.joint) else TRIPPED)
                    for c, res in zip(todo, results) if not c.supervisor and "physics" in res}
        for case, res in zip(todo, results):
            verdict = verdicts.get((case.fault, case.joint, case.m_load))
            if verdict:
                row = res["row"]
                row["reason"] = verdict + (f"; {row['reason']}" if row["reason"] else "")
        # one figure per fault, drawn by the workers too
        specs = [dict(key=e.name, timing=timing, path=str(out / f"fault_{e.name}.png"),
                      series=[(c.joint, c.m_load, c.supervisor, res["time"], res["force"],
                               res["row"]["peak_force_N"], res["row"]["reason"])
                              for c, res in zip(todo, results) if c.fault == e.name])
                 for e in CATALOGUE]
        figures = {name: Path(p) for name, p in
                   _report_tools.render(figure, specs, ex, progress, "fault figures").items()}
    close_instances()             # those of this process (jobs = 0); a pool's end with it
    wall = _time.perf_counter() - start
    rows = [r["row"] for r in results]
    csv_path = write_csv(rows, out / "faults.csv")
    report = out / "report.md"
    physics_of = {(c.fault, c.joint, c.m_load): res["physics"]
                  for c, res in zip(todo, results) if "physics" in res}
    report.write_text(_report(rows, csv_path, figures, physics_of, off_at_onset, verdicts,
                              timing, wall, jobs, path, tripped_at_onset))
    return report


def headline(rows: List[dict]) -> str:
    """How many rows, with and without the supervisor, stay within :data:`FORCE_LIMIT_N` over
    the whole run (the start included), and after the onset alone."""
    parts = []
    for sup, name in ((True, "with the supervisor"), (False, "without it")):
        rs = [r for r in rows if r["supervisor"] == sup
              and isinstance(r["peak_force_run_N"], float)]
        run = sum(r["peak_force_run_N"] <= FORCE_LIMIT_N for r in rs)
        after = sum(r["peak_force_N"] <= FORCE_LIMIT_N for r in rs)
        parts.append(f"{name} {run} of {len(rs)} rows within {FORCE_LIMIT_N:g} N over the "
                     f"whole run ({after} after the onset alone)")
        if sup:
            unc = sum(str(r["reason"]).startswith("uncontainable:") for r in rs)
            parts[-1] += f", {unc} `uncontainable:`"
    return "**" + "; ".join(parts) + ".**"


def _cell(value) -> str:
    if value == "" or value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return "nan" if math.isnan(value) else f"{value:.4g}"
    return str(value)


def write_csv(rows: List[dict], path: Path) -> Path:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(COLUMNS)
        for row in rows:
            w.writerow([_cell(row[c]) for c in COLUMNS])
    return path


#: the lines that enclose the campaign's table in docs/RESULTS.md (make readme rewrites it)
README_BEGIN = "<!-- fault campaign table: written by make readme (tools/update_readme.py) from out/faults/faults.csv -->"
README_END = "<!-- end of the fault campaign table -->"


def update_readme(readme: Path, csv_path: Path) -> bool:
    """Replace the table between :data:`README_BEGIN` and :data:`README_END` in ``readme``
    with ``csv_path`` as Markdown; False (nothing written) when the markers are missing."""
    text = Path(readme).read_text()
    a, b = text.find(README_BEGIN), text.find(README_END)
    if a < 0 or b < a:
        return False
    new = text[:a + len(README_BEGIN)] + "\n" + markdown_table(csv_path) + "\n" + text[b:]
    if new != text:
        Path(readme).write_text(new)
    return True


def markdown_table(csv_path: Path) -> str:
    """faults.csv as a Markdown table (what report.md and README.md show)."""
    from cosim.studies.report import Markdown
    with open(csv_path, newline="") as fh:
        rows = list(csv.reader(fh))
    doc = Markdown()
    doc.table(rows[0], [[cell.replace("|", "\\|") for cell in r] for r in rows[1:]])
    return "\n".join(doc.lines)


def figure(spec: dict, shared=None) -> str:
    """``spec``: ``key`` (the fault), ``series`` (``[(joint, m_load, supervisor, time, force,
    peak, reason)]``), ``timing``, ``path``: |F_HM| over time, one panel per joint and load,
    with and without the supervisor, the 150 N line and the onset; returns the path written."""
    from cosim.core.output import _pyplot
    name, series, timing, path = spec["key"], spec["series"], spec["timing"], spec["path"]
    entry = _ENTRIES[name]
    plt = _pyplot()
    panels = [(j, m) for j in entry.joints for m in entry.loads]
    fig, axes = plt.subplots(1, len(panels), figsize=(max(7.0, 4.2 * len(panels)), 3.6),
                             squeeze=False, sharey=True)
    top = 2.5 * FORCE_LIMIT_N
    for ax, (j, m) in zip(axes[0], panels):
        for sup, style in ((False, dict(color="0.45", lw=2.2, label="without supervisor")),
                           (True, dict(color="tab:blue", lw=1.0, label="with supervisor"))):
            for joint, load, supervised, t, force, peak, reason in series:
                if (joint, load, supervised) != (j, m, sup):
                    continue
                at = dict(xy=(0.98, 0.92 - 0.08 * sup), xycoords="axes fraction", ha="right",
                          fontsize=7, color=style["color"])
                if t:
                    ax.plot(t, np.minimum(np.asarray(force), top), **style)
                    if isinstance(peak, float) and peak > top:
                        ax.annotate(f"peak {peak:.0f} N", **at)
                else:
                    ax.plot([], [], **style)
                    ax.annotate(f"{'with' if sup else 'without'}: {reason[:48]}", **at)
        ax.axhline(FORCE_LIMIT_N, color="tab:red", lw=0.8, ls="--", label="150 N (ISO/TS 15066)")
        ax.axvline(timing.onset, color="k", lw=0.6, ls=":")
        ax.set_title(f"{j}, {m:g} kg" if j != "-" else f"{m:g} kg at the start", fontsize=9)
        ax.set_xlabel("time [s]")
        ax.set_ylim(0, top * 1.02)
        ax.grid(True, lw=0.3)
    axes[0, 0].set_ylabel("|F_HM| [N]")
    axes[0, 0].legend(fontsize=7, loc="upper left")
    import textwrap
    fig.suptitle(textwrap.fill(f"{name}: {entry.what} (from {timing.onset:g} s; clipped at "
                               f"{top:g} N)", 40 * len(panels) if len(panels) > 1 else 90),
                 fontsize=9)
    fig.subplots_adjust(left=0.06 if len(panels) > 1 else 0.1, right=0.99, bottom=0.15,
                        top=0.8, wspace=0.08)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return str(path)


def _report(rows, csv_path: Path, figures, physics_of, off_at_onset, verdicts,
            timing: Timing, wall: float, jobs: int, path: Path,
            tripped_at_onset: Dict[tuple, float] | None = None) -> str:
    """report.md: the settings, the table (faults.csv), the uncontainable faults with their
    physics, the rows where the supervisor's safe state is above the limit, the figures."""
    reason = {id(r): str(r["reason"]) for r in rows}
    waiting = [r for r in rows if reason[id(r)].startswith("waiting:")]
    unc = [r for r in rows if reason[id(r)].startswith("uncontainable:")]
    over = [r for r in rows if r["supervisor"] and isinstance(r["peak_force_run_N"], float)
            and r["peak_force_run_N"] > FORCE_LIMIT_N and not reason[id(r)].startswith("uncont")]
    c = braking()
    lines = [
        "# Fault campaign: single faults with and without the safety supervisor", "",
        f"`python cosim/run.py faults{' --short' if timing == SHORT else ''}` on `{path.name}`:"
        f" {len(rows)} runs of {timing.stop_time:g} s at 1 ms (fuzzy-PD, A = π/3, f = 1/3 Hz, "
        f"Gauss–Seidel), every fault from {timing.onset:g} s to the end; {wall:.1f} s on "
        f"{jobs if jobs else 'no'} worker process{'es' if jobs != 1 else ''}. Computed, never "
        "typed in: the table is `faults.csv`.", "",
        "Without the supervisor, it and its connections are removed from the system (the "
        "plant's STO and selector inputs stay 0: torque on, the controller's commands). The supervisor runs with its defaults "
        "(`supervisor_fmu/README.md` §3). Sensor faults (`T_HM`, `q_M`) corrupt what every "
        "consumer of the output sees (controller and supervisor); controller-output faults act "
        "on `controller.U` (plant and supervisor); a dead motor is its drive's STO held at 1 "
        "whatever the supervisor commands; a controller that refuses a NaN input (its own check) "
        "is dropped from the run with its drive at 0 V, as its README says it leaves it. The "
        "measures cover the onset to the end of the run, but `peak_force_run_N` = max "
        "hypot(Fx, Fy) over the whole run (the start included: what the wearer gets, and what "
        "the headline below counts); `peak_force_N` = max hypot(Fx, Fy), "
        "`peak_THM_Nm` = max |T_HM| of either joint, `peak_error_rad` = max |q_H − q_M| of "
        "either joint; `detect_ms` = the supervisor's `trip_time` minus the onset, `safe_ms` = "
        "from then to the safe state as the supervisor defines it (each joint driven by its "
        "fallback law, or its STO at the plant with the current at 5 % or braking; "
        "`safetysupervisor_model.safe_state_time`). The supervisor's reaction "
        "(`supervisor_fmu/README.md` §5): its own fallback force law on both drives, closed on "
        "a measurement the violation does not implicate; for a motor that disagrees with its "
        "armature model, that drive off and the one-drive law (Eq. S13) on the other; torque "
        "off where no law can run (both motors implausible, a suspect current sensor). Limit: "
        f"{FORCE_LIMIT_N:g} N (ISO/TS 15066, quasi-static contact, upper arm and elbow).", ""]
    if waiting:
        lines += [f"**Waiting:** {len(waiting)} with-supervisor rows were not run: "
                  f"{reason[id(waiting[0])][len('waiting: '):]}.", ""]
    lines += ["## The table", "", headline(rows), "", markdown_table(csv_path)]
    lines += ["", "## The physics: what switching the drives off costs the wearer", "",
              "The wearer is a prescribed motion (`HumanMotion`: a kinematic source that does "
              "not yield), joined to the arm by the stiff interaction spring. A drive switched "
              f"off brakes: its armature is closed through RA + R_brake, {c:.0f} N·m·s/rad per "
              "joint at the default R_brake. The force with which the wearer drags the arm "
              "along its motion after the onset, simulated (both STO held from the onset: the "
              "best-timed torque-off trip) and estimated (`following_force`: the "
              "torque-free joints' inertia, Coriolis, gravity and braking carried by the "
              "interaction, the arm following the wearer exactly, which overestimates it: the "
              "braked arm lags on the spring):", "",
              "| m_load [kg] | both drives off from the onset: peak F_HM, simulated [N] | "
              "quasi-steady estimate [N] |", "|---|---|---|"]
    for m in sorted({m for (_, _, m) in physics_of}):
        ph = next(v for (_, _, load), v in physics_of.items() if load == m)
        lines.append(f"| {m:g} | {_cell(off_at_onset.get(m, ''))} | {ph['safe_state_N']:.0f} |")
    dead = [(k, v) for k, v in physics_of.items() if "best_N" in v]
    if dead:
        lines += ["", "A drive that is dead (off whatever is commanded), the other commanded "
                  "at best (quasi-steady estimate, by the force alone: the cuff's torque `Tz` "
                  "carries the rest):", "",
                  "| fault | joint | m_load [kg] | least peak F_HM [N] | cuff torque Tz up to "
                  "[N·m] |", "|---|---|---|---|---|"]
        lines += [f"| {f} | {j} | {m:g} | {v['best_N']:.0f} | {v['best_Tz_Nm']:.0f} |"
                  for (f, j, m), v in dead]
    lines += ["", "## Faults this supervisor cannot contain", "",
              "A fault is `uncontainable` (`containment` in `cosim/studies/faults.py`) when "
              "nothing tried here keeps the force within the limit: left running, the drives exceed it (the run without the supervisor); "
              "switched off at the very onset they exceed it too (the table above); and the "
              "supervisor made to trip at the very onset (its force limit set to ~0 there: its "
              "fallback law from the first sample, or torque off where that law cannot run) "
              "exceeds it as well -- for a dead motor, whose reaction is the one-drive law "
              "(the dead drive off, Eq. S13 on the other: `supervisor_fmu/README.md` §5), which "
              "a force trip would not give, the supervised run itself, detected within a few ms "
              "of the onset. For a dead motor the reason adds the computed quasi-steady bound "
              "of commanding the healthy drive as well as can be, by the force alone, with the "
              "cuff's torque carrying the rest. It leaves out the dynamics: the dead joint, "
              "braked by its armature alone, swings lightly damped on the cuff's stiff spring "
              "whenever the motion excites it -- the takeover, the wearer's elbow "
              "reversing at its kinks -- and a law robustly stable with one drive off "
              "(`cosim/studies/one_drive.py`) damps that swing only partly. Where the bound is "
              "below the limit a better law might do what this one does not, so the verdict is "
              "about the reactions measured, not a proof that no supervisor could.", ""]
    for (fault, joint, m), verdict in verdicts.items():
        if verdict:
            lines.append(f"* `{fault}` ({joint}, {m:g} kg): {verdict[len('uncontainable: '):]}.")
    if not unc:
        lines.append("None.")
    if over:
        at_onset = tripped_at_onset or {}
        lines += ["", "## With the supervisor above the limit, not uncontainable", "",
                  "Over the whole run; where it is so after the onset too, left running the "
                  "drives stay within the limit, or the supervisor tripped at the very onset "
                  "stays within it (so the detection came too late for this fault):", ""]
        for r in over:
            ref = at_onset.get((r["fault"], r["joint"], r["m_load"]))
            seen = (f", detected at {r['detect_ms']:.0f} ms" if isinstance(r["detect_ms"], float)
                    else "")
            lines.append(f"* `{r['fault']}` ({r['joint']}, {r['m_load']:g} kg): peak "
                         f"{r['peak_force_run_N']:.0f} N over the run, {r['peak_force_N']:.0f} N "
                         f"after the onset{seen}"
                         + (f"; tripped at the onset {ref:.0f} N" if isinstance(ref, float)
                            else "") + f"; {reason[id(r)]}")
    lines += ["", "## Figures", ""]
    for name, fig in figures.items():
        lines += [f"![{name}]({fig.name})", ""]
    return "\n".join(lines) + "\n"
