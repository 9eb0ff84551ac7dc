"""The fault campaign: every single fault of the catalogue, with and without the supervisor.

    python cosim/run.py faults --out DIR [--short] [--jobs 2]

Each fault of :data:`CATALOGUE` runs on the default system (fuzzy-PD, A = pi/3, f = 1/3 Hz,
1 ms, Gauss-Seidel) at 0 and 10 kg, once with the safety supervisor (the instance
``supervisor`` of ``fmus/ExoSystem.ssp``) and once without it -- the supervisor and its
connections *removed* from the system, so that the plant's safe-torque-off inputs keep their
start value 0 (torque on) and nobody watches: the system as it was before the supervisor.
The faults are the master's (cosim/core/manipulators.py): a sensor fault (``T_HM``, ``q_M``)
corrupts what every consumer of that output sees (the controller and the supervisor); a
controller-output fault acts on ``controller.U`` (the plant and the supervisor see it); a dead
motor is its drive's power stage off (the plant's ``STO`` input of that joint held at 1,
whatever the supervisor commands); the load events set ``plant.m_load``. Every fault starts at
``onset`` and lasts to the end of the run.

Writes ``DIR/faults.csv`` (:data:`COLUMNS`, one row per run, none dropped), ``DIR/report.md``
(the table, the faults no supervisor can contain with the physics of why, a figure per
fault: ``|F_HM| = hypot(Fx, Fy)`` over time with and without the supervisor and the 150 N
line of ISO/TS 15066) and ``DIR/fault_<name>.png``. The measures are taken from the onset to
the end of the run:

* ``peak_force_N``: max ``hypot(plant.Fx, plant.Fy)``; ``peak_THM_Nm``: max ``|T_HM|`` of
  either joint (the true torque, the plant's output); ``peak_error_rad``: max ``|q_H - q_M|``
  of either joint;
* ``detected``: the supervisor tripped at or after the onset; ``detect_ms``: its
  ``trip_time`` (the sample at which it saw the violation) minus the onset; ``safe_ms``: from
  that sample to the first point at which both joints are in the safe state;
* ``reason``: the supervisor's reason code (its name), or what happened without it; a fault
  no supervisor acting on the plant's inputs can hold within 150 N starts with
  ``uncontainable:`` (:func:`containment`).
"""
from __future__ import annotations

import csv
import math
import re
import time as _time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from cosim.core import ssp as _ssp
from cosim.core.errors import CosimError
from cosim.core.manipulators import Event, Fault
from cosim.core.master import Experiment, Master

__all__ = ["COLUMNS", "FORCE_LIMIT_N", "SUPERVISOR", "CATALOGUE", "Timing", "FULL", "SHORT",
           "Case", "cases", "run_case", "run_campaign", "containment", "without_supervisor",
           "markdown_table"]

COLUMNS = ("fault", "joint", "m_load", "supervisor", "detected", "detect_ms", "safe_ms",
           "peak_force_N", "peak_THM_Nm", "peak_error_rad", "reason")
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
_ENTRIES = {e.name: e for e in CATALOGUE}


@dataclass(frozen=True)
class Case:
    """One run of the campaign."""

    fault: str
    joint: str
    m_load: float
    supervisor: bool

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


_SYSTEMS: Dict[str, object] = {}


def _system(path: str):
    if path not in _SYSTEMS:
        _SYSTEMS[path] = _ssp.read(Path(path))
    return _SYSTEMS[path]


def _settings(m_load: float) -> Dict[str, object]:
    from cosim.studies import scenarios
    return {**scenarios.load("default").parameters, "plant.m_load": m_load}


def _peak(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(np.max(np.abs(x))) if x.size else math.nan


def run_case(item, shared=None) -> dict:
    """One case in a worker: ``item = (case, ssp path, timing)``. Returns the row of
    faults.csv (:data:`COLUMNS`), ``time`` and ``force`` (|F_HM| from 0 to the end), and
    ``wall_s``; a run the master refused is a row whose reason says why."""
    case, path, timing = item
    t0 = _time.perf_counter()
    row = dict(fault=case.fault, joint=case.joint, m_load=case.m_load,
               supervisor=case.supervisor, detected="", detect_ms="", safe_ms="",
               peak_force_N="", peak_THM_Nm="", peak_error_rad="", reason="")
    out = dict(row=row, time=[], force=[], wall_s=0.0)
    system = _system(path)
    if case.supervisor and SUPERVISOR not in system.components:
        row["reason"] = (f"waiting: {Path(path).name} has no instance '{SUPERVISOR}' (the "
                         "SafetySupervisor FMU, branch issue16-fmu): not run")
        return out
    if not case.supervisor:
        system = without_supervisor(system)
    faults, events = case.entry.build(case.joint, timing.onset, case.supervisor)
    try:
        result = Master(system, _settings(case.m_load), Experiment(stop_time=timing.stop_time),
                        progress=False, events=events, faults=faults,
                        fail_safe=CONTROLLER_FAIL_SAFE).run()
    except CosimError as err:
        row["reason"] = f"refused: {' '.join(str(err).split())}"
        return out
    measured = _measure(result, case, timing)
    row.update(measured.pop("row"))
    out.update(measured, wall_s=_time.perf_counter() - t0)
    if not case.supervisor:
        out["containment"] = containment(case.entry, case.joint, case.m_load, timing)
    return out


def _measure(r, case: Case, timing: Timing) -> dict:
    row = {}
    t = r.time
    k0 = int(np.searchsorted(t, timing.onset - 1e-9))
    force = np.hypot(r["plant.Fx"], r["plant.Fy"])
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
    elif row["peak_force_N"] > FORCE_LIMIT_N:
        notes.append(f"peak |F_HM| {row['peak_force_N']:.0f} N > {FORCE_LIMIT_N:g} N")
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
    safe = np.flatnonzero((r.time >= seen - 1e-9) & _safe(r))
    row["safe_ms"] = (float(r.time[safe[0]]) - seen) * 1e3 if safe.size else ""
    return [name] if safe.size else [name, "safe state not reached"]


def _safe(r) -> np.ndarray:
    """The safe state at each point: both drives' power stages off (the plant's STO inputs, as
    the supervisor commands them, at 1)."""
    return np.logical_and.reduce([r[f"{SUPERVISOR}.{j}.STO"] >= 0.5 for j in JOINTS])


def _reason_name(code: int) -> str:
    return f"reason {code}"


# ============================================================================ physics
def _plant(m_load: float):
    from cosim.core.monolithic import load_private
    model = load_private(_ssp.ROOT / "plant_fmu", ["exoplant_model"])["exoplant_model"]
    return model, model.PlantParameters().with_(m_load=m_load)


def quasi_static_force(qH: Tuple[float, float], m_load: float, free: Sequence[str]) -> float:
    """The least ``|F_HM| = hypot(Fx, Fy)`` at which the arm can rest against the wearer at
    pose ``qH`` when the joints ``free`` give no motor torque and the others any torque:
    gravity of a torque-free joint carried by the interaction (``T_HM,j(q) = G_j(q)``, the
    joint stopped), over the arm's poses ``q``. Both joints free: the arm hanging on the
    interaction spring (two equations, two unknowns)."""
    from scipy import optimize
    model, p = _plant(m_load)
    idx = [JOINTS.index(j) for j in free]

    def residual(q):
        _, thm = model.interaction(p, (q[0], q[1]), qH)
        g = model.gravity(p, q[0], q[1])
        return np.array([thm[i] - g[i] for i in idx])

    def force(q):
        f, _ = model.interaction(p, (q[0], q[1]), qH)
        return math.hypot(f[0], f[1])

    start = np.array(qH, dtype=float)
    if not idx:
        return 0.0
    if len(idx) == 2:
        sol = optimize.root(residual, start, tol=1e-12)
        return force(sol.x) if sol.success else math.nan
    sol = optimize.minimize(lambda q: force(q) ** 2, start, method="SLSQP",
                            constraints=[dict(type="eq", fun=residual)],
                            options=dict(ftol=1e-12, maxiter=200))
    return force(sol.x) if sol.success else math.nan


def containment(entry: Entry, joint: str, m_load: float, timing: Timing,
                every: float = 0.05) -> Optional[str]:
    """``uncontainable: ...`` when no supervisor acting on the plant's inputs can keep the
    force within :data:`FORCE_LIMIT_N`: the fault leaves a joint without motor torque
    whatever is commanded (``entry.torque_free``), and on the wearer's path after the onset
    the least quasi-static force with that joint torque-free (the other joint holding with
    any torque) exceeds the limit. None otherwise (the fault can be contained: the drives can
    be switched off or commanded)."""
    free = entry.torque_free(joint)
    if not free:
        return None
    from cosim.studies import scenarios
    params = scenarios.load("default").parameters
    from cosim.core.master import parse_value
    amp, freq = float(parse_value(params["human.amplitude"])), \
        float(parse_value(params["human.frequency"]))
    worst, at = 0.0, None
    samples = int(round((timing.stop_time - timing.onset) / every)) + 1
    for t in np.linspace(timing.onset, timing.stop_time, samples):     # every 50 ms
        s = math.sin(2 * math.pi * freq * t)
        f = quasi_static_force((amp * s, amp * abs(s)), m_load, free)
        if f > worst:
            worst, at = f, t
    if worst <= FORCE_LIMIT_N:
        return None
    return (f"uncontainable: with the {'/'.join(free)} motor giving no torque, gravity of the "
            f"arm and the {m_load:g} kg load about that joint can only be carried by the "
            f"interaction; the least quasi-static |F_HM| with the other joint holding as it "
            f"may is {worst:.0f} N > {FORCE_LIMIT_N:g} N (at t = {at:.2f} s of the wearer's "
            f"motion)")


# ============================================================================ campaign
def run_campaign(out: Path, timing: Timing = FULL, jobs: int = 2, ssp_path: Path | None = None,
                 progress=None) -> Path:
    """Every case of :func:`cases` on a pool of ``jobs`` processes (0: this one); writes
    faults.csv, the figures and report.md into ``out``; returns the report's path."""
    from cosim.studies.executors import make_executor
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = Path(ssp_path or _ssp.DEFAULT_SSP)
    if not path.exists():
        from cosim.core.errors import FMUFileError
        raise FMUFileError(f"{path} not found; build it with 'make fmus'")
    todo = cases()
    items = [(c, str(path), timing) for c in todo]
    start = _time.perf_counter()
    results: List[dict] = [None] * len(items)

    def failed(item, message):
        case = item[0]
        return dict(row=dict(fault=case.fault, joint=case.joint, m_load=case.m_load,
                             supervisor=case.supervisor, detected="", detect_ms="",
                             safe_ms="", peak_force_N="", peak_THM_Nm="", peak_error_rad="",
                             reason=f"failed: {message}"), time=[], force=[], wall_s=0.0)
    with make_executor(jobs) as ex:
        for i, res in ex.map(run_case, items, on_error=failed):
            results[i] = res
        verdicts = {(c.fault, c.joint, c.m_load): res.get("containment")
                    for c, res in zip(todo, results) if not c.supervisor}
        for case, res in zip(todo, results):
            verdict = verdicts.get((case.fault, case.joint, case.m_load))
            if verdict:
                row = res["row"]
                row["reason"] = verdict + (f"; {row['reason']}" if row["reason"] else "")
        # one figure per fault, drawn by the workers too
        plots = [(e.name, [(c.joint, c.m_load, c.supervisor, res["time"], res["force"],
                            res["row"]["peak_force_N"], res["row"]["reason"])
                           for c, res in zip(todo, results) if c.fault == e.name],
                  timing, str(out / f"fault_{e.name}.png")) for e in CATALOGUE]
        figures = {}
        for i, res in ex.map(figure, plots, on_error=lambda item, message: None):
            if res is not None:
                figures[plots[i][0]] = Path(res)
    wall = _time.perf_counter() - start
    rows = [r["row"] for r in results]
    csv_path = write_csv(rows, out / "faults.csv")
    report = out / "report.md"
    report.write_text(_report(rows, csv_path, figures, timing, wall, jobs, path))
    return report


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


def markdown_table(csv_path: Path) -> str:
    """faults.csv as a Markdown table (what report.md and README.md show)."""
    with open(csv_path, newline="") as fh:
        rows = list(csv.reader(fh))
    head, body = rows[0], rows[1:]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(cell.replace("|", "\\|") for cell in r) + " |" for r in body]
    return "\n".join(lines)


def figure(item, shared=None) -> str:
    """``item = (fault, [(joint, m_load, supervisor, time, force, peak, reason)], timing,
    path)``: |F_HM| over time, one panel per joint and load, with and without the supervisor,
    the 150 N line and the onset; returns the path written."""
    from cosim.core.output import _pyplot
    name, series, timing, path = item
    entry = _ENTRIES[name]
    plt = _pyplot()
    panels = [(j, m) for j in entry.joints for m in entry.loads]
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.4), squeeze=False,
                             sharey=True)
    top = 2.5 * FORCE_LIMIT_N
    for ax, (j, m) in zip(axes[0], panels):
        for sup, style in ((False, dict(color="0.45", lw=1.0, label="without supervisor")),
                           (True, dict(color="tab:blue", lw=1.2, label="with supervisor"))):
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
    fig.suptitle(f"{name}: {entry.what} (from {timing.onset:g} s; clipped at {top:g} N)",
                 fontsize=9)
    fig.subplots_adjust(left=0.06 if len(panels) > 1 else 0.16, right=0.99, bottom=0.16,
                        top=0.84, wspace=0.08)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return str(path)


def _report(rows, csv_path: Path, figures, timing: Timing, wall: float, jobs: int,
            path: Path) -> str:
    waiting = [r for r in rows if str(r["reason"]).startswith("waiting:")]
    unc = [r for r in rows if str(r["reason"]).startswith("uncontainable:")]
    over = [r for r in rows if r["supervisor"] and isinstance(r["peak_force_N"], float)
            and r["peak_force_N"] > FORCE_LIMIT_N and not str(r["reason"]).startswith("uncont")]
    lines = [
        "# Fault campaign: single faults with and without the safety supervisor", "",
        f"`python cosim/run.py faults` on `{path.name}`: {len(rows)} runs of "
        f"{timing.stop_time:g} s at 1 ms (fuzzy-PD, A = π/3, f = 1/3 Hz, Gauss–Seidel), every "
        f"fault from {timing.onset:g} s to the end; {wall:.1f} s on "
        f"{jobs if jobs else 'no'} worker process{'es' if jobs != 1 else ''}. "
        "Computed, never typed in: `faults.csv` is this table.", "",
        "Without the supervisor, it and its connections are removed from the system (the "
        "plant's STO inputs stay 0: torque on). Sensor faults corrupt what every consumer of "
        "the output sees; controller-output faults act on `controller.U`; a dead motor is its "
        "drive's STO held at 1. The measures cover the onset to the end of the run: "
        "`peak_force_N` = max hypot(Fx, Fy), `peak_THM_Nm` = max |T_HM| of either joint, "
        "`peak_error_rad` = max |q_H − q_M| of either joint; `detect_ms` = the supervisor's "
        "`trip_time` minus the onset, `safe_ms` = from then to both drives' STO at 1. "
        f"Limit: {FORCE_LIMIT_N:g} N (ISO/TS 15066, quasi-static contact, upper arm and "
        "elbow).", ""]
    if waiting:
        lines += [f"**Waiting:** {len(waiting)} with-supervisor rows were not run: "
                  f"{waiting[0]['reason'][len('waiting: '):]}.", ""]
    lines += ["## The table", "", markdown_table(csv_path)]
    lines += ["", "## Faults no supervisor can contain", ""]
    if unc:
        seen = set()
        for r in unc:
            key = (r["fault"], r["joint"], r["m_load"])
            if key in seen:
                continue
            seen.add(key)
            lines.append(f"* `{r['fault']}` ({r['joint']}, {r['m_load']:g} kg): "
                         f"{r['reason'].split(';')[0][len('uncontainable: '):]}.")
    else:
        lines.append("None: for every fault of the catalogue the drives can still be switched "
                     "off or commanded.")
    lines += ["", "Method (`containment` in `cosim/studies/faults.py`): a fault that leaves a "
              "joint without motor torque whatever is commanded (a dead motor) leaves that "
              "joint's gravity torque to the interaction: at rest, `T_HM,j(q) = G_j(q)`. Over "
              "the arm's poses `q` that satisfy it, the other joint holding with any torque, "
              "the least `hypot(Fx, Fy)` is a bound no supervisor acting on the plant's "
              "inputs can go below for long; it is computed along the wearer's path after the "
              "onset, and a fault whose bound exceeds the limit is `uncontainable`. The other "
              "faults leave both drives usable (STO or a command), so they are containable in "
              "principle."]
    if over:
        lines += ["", "## With the supervisor above the limit", ""]
        lines += [f"* `{r['fault']}` ({r['joint']}, {r['m_load']:g} kg): peak "
                  f"{r['peak_force_N']:.0f} N; {r['reason']}" for r in over]
    lines += ["", "## Figures", ""]
    for name, fig in figures.items():
        lines += [f"![{name}]({fig.name})", ""]
    return "\n".join(lines) + "\n"

