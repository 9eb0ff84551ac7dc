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
reuses them. The catalogue, the timings and the columns are
:mod:`cosim.studies.faults_catalogue`, the physics of why (:func:`containment`)
:mod:`cosim.studies.faults_physics`, the writing of faults.csv, report.md and the figures
:mod:`cosim.studies.faults_report` (which imports the catalogue, not this module). The measures
are taken from the onset to the end of the run, but one, taken over the whole run:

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

import math
import re
import time as _time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Dict, List, Tuple

import numpy as np

from cosim.exo import system as _ssp
from cosim.core.errors import CosimError
from cosim.core.manipulators import Event
from cosim.core.master import Experiment
from cosim.studies.faults_catalogue import (_ENTRIES, CATALOGUE, COLUMNS, FULL, LOADS,
                                            SAFE_AT_ONSET, SHORT, SUPERVISOR, Entry, Timing)
from cosim.studies.faults_physics import (FORCE_LIMIT_N, JOINTS, ONE_DRIVE, TRIPPED,
                                          braking, containment, following_force, physics,
                                          wearer)

__all__ = ["COLUMNS", "FORCE_LIMIT_N", "SUPERVISOR", "CATALOGUE", "Timing", "FULL", "SHORT",
           "Case", "cases", "run_case", "run_campaign", "containment", "physics",
           "following_force", "braking", "wearer", "without_supervisor", "close_instances"]

#: the force limit [N] that makes the supervisor trip at once (containment's reference run)
TRIP_F_MAX = 1e-9
#: the controller's documented reaction to a non-finite input (controller_fmu/README.md): the
#: drive off, U = 0, and the instance failed; the run goes on with its outputs held there
CONTROLLER_FAIL_SAFE = {"controller": {"shoulder.U": 0.0, "elbow.U": 0.0}}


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
    from cosim.studies.faults_report import figure, report_text, write_csv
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
    report.write_text(report_text(rows, csv_path, figures, physics_of, off_at_onset, verdicts,
                                  timing, wall, jobs, path, tripped_at_onset))
    return report
