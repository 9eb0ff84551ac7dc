"""Robustness maps: many co-simulations over a grid of parameters, PD against fuzzy PD.

    python cosim/sweep.py [SPEC] [--grid INSTANCE.VARIABLE=V1,V2,... ...] [--set NAME=V ...]
                          [--controllers pd,fuzzy] [--stop-time S] [--step H] [--gains FILE]
                          [--workers N | --scheduler tcp://HOST:PORT] [--retry-failed]
                          [--run-timeout S] [--no-plots] [--progress | --no-progress] --out DIR

SPEC is a name in cosim/studies/sweeps/ (robustness, smoke, ...) or a .toml path (format below);
without SPEC and --grid, ``robustness``. Every run is one full co-simulation of the system
(fmus/ExoSystem.ssp; built into DIR from fmus/*.fmu when it is missing or older than them).

Writes into DIR:

* ``runs.csv``: one row a run, appended and flushed as each run ends: ``key`` (a stable hash
  of the run's controller, settings and experiment), ``controller``, one column per swept
  parameter, ``status`` (ok/failed) and ``message``, RMS position error ``q_H - q_M`` and
  RMS interaction torque ``T_HM`` per joint (Eq. 16 over all rows), ``steps``,
  ``wall_time_s`` (the stepping loop), ``run_time_s`` (the whole run in its worker),
  ``overhead_frac`` = (run_time_s - wall_time_s) / wall_time_s, ``warm`` (FMU instances reused
  via fmi2Reset), ``attempts`` (local pool: the times the run was started; Dask: 1 + the
  worker deaths the scheduler counts for the task, which includes a death while the task
  was only queued on that worker), ``worker``, and the outer-loop gains with where they came
  from (``gains``);
* ``heatmap_position.png``, ``heatmap_torque.png``: RMS over load x frequency, PD, fuzzy PD
  and their ratio, shoulder and elbow (when the sweep has ``plant.m_load`` and
  ``human.frequency``);
* ``summary.md``: the map as tables, who wins where, timing, failures, the command;
* with ``ablation`` (the spec's ``ablation = true``, or ``--ablation``): beside every fuzzy run
  the same controller with its scheduler frozen, ``fuzzy_init`` at its initial gains and
  ``fuzzy_mean`` at the mean of the gains the fuzzy run used (a second stage, planned from
  the fuzzy rows' ``mean_Kp_<joint>``, ``mean_Kd_<joint>``), rows of runs.csv too; the
  summary's section "What the adaptation adds" and ``ablation.csv``: per cell the ratio
  frozen / fuzzy and the difference of each RMS and of the peak cuff force
  (:mod:`cosim.studies.ablation`);
* ``sweep.json``: the resolved plan (for the summary and for a resumed run).

A rerun with the same DIR resumes: runs whose key is already in runs.csv are not redone
(``--retry-failed`` redoes the failed ones). A run that fails (a parameter refused, an FMU
error, a divergence) is a row with ``status = failed``; the sweep goes on. So is a run over
``--run-timeout`` (default 300 s of wall-clock time; 0: none): a slow one is stopped between
chunks of steps by the master; one stuck inside an FMU call has its worker process stopped by
a watchdog (local pool only; on Dask or with --workers 0 such a call still hangs; see
cosim/studies/executors.py), and its message names the frame it was stuck in; it is not retried.

**Controllers.** ``fuzzy``: the fuzzy PD with the fixed gains of the gains file
(``[fuzzy_pd]``: Kp*, Kd*, the universes' scale factors) for every case. ``pd``: the
conventional PD (``fuzzy = false``) with the gains re-tuned for the run's case
(``[[conventional_pd]]`` entry with the run's m_load and frequency); a case that was not
tuned takes the **nearest tuned case** (distance ``|dm|/10 kg + |ln(f/f_c)|/ln 3``, the
paper's ranges), said in the ``gains`` column. Both use the file's inner PI gains. The gains
file is controller_fmu/tuned_gains.toml unless ``--gains`` (e.g. the output of
``cosim/tune.py``). A ``controller.*`` gain in the grid overrides the file's.

**Spec** (TOML; every key optional)::

    description = "..."
    system = "fmus/ExoSystem.ssp"          # relative to the repository root
    controllers = ["pd", "fuzzy"]
    ablation = false                       # true: the fuzzy runs' scheduler frozen beside them
    gains = "controller_fmu/tuned_gains.toml"
    [experiment]                           # as a scenario's
    stop_time = 3.0
    step = 0.001
    algorithm = "gauss-seidel"
    [fixed]                                # set in every run
    "human.amplitude" = "pi/3"
    [grid]                                 # the Cartesian product of these lists ...
    "plant.m_load" = [0, 5, 10]
    "human.frequency" = ["1/6", "1/3", "1/2"]
    [sample]                               # ... or a seeded random sample instead
    n = 20
    seed = 1
    "plant.m_load" = [0, 10]               # uniform in [low, high]
    [tune]                                 # read by cosim/tune.py only

Exit status: 0 the sweep ran (failed runs are rows of runs.csv, counted on stdout);
2 refused before any run, in one pass over the options (malformed or non-UTF-8 spec, unknown
variable, bad --grid, the same variable in two --grid/--set options (both named), a grid
value or sample bound that is not a number or is outside the model description's min/max,
--workers < 0, --timeout outside (0, 3600] s, --run-timeout outside [0, a week], a step the
time base cannot represent, DIR a file or under one or in use by another command (its lock,
cosim/core/outdir.py), an empty --out, bad or unreachable scheduler, runs.csv
of another sweep in DIR, or a runs.csv that is not one: refused and left untouched; a line
of runs.csv with a status other than ok/failed, the wrong number of fields or no key: refused
naming the line), one line on stderr without a traceback; 130 Ctrl-C, 143 SIGTERM (the worker
processes ended; rerun the command to resume). A run recorded twice in runs.csv counts by its
last row (a warning, unless the earlier one failed and was retried). A step coarser
than 10 ms is warned about. A fixed value of the spec that the command line sweeps (--grid)
is replaced by the grid.
"""
from __future__ import annotations

import sys
from pathlib import Path

import argparse
import hashlib
import itertools
import json
import math
import os
import shlex
import time as _time
import tomllib
from dataclasses import dataclass, field, replace
from typing import Dict, List, Optional, Sequence, Tuple

from cosim.core import outdir, progress as _progress
from cosim.core.errors import ConfigurationError, CosimError, ScenarioError
from cosim.core.master import Experiment
from cosim.core.settings import parse_value, resolve_settings
from cosim.core.ssp import ROOT
from cosim.exo.system import COMPONENTS, DEFAULT_SSP
from cosim.studies import ablation, batch
from cosim.studies.scenarios import check_keys, experiment_options, toml_path
from cosim.studies.batch import COLUMNS, RESULT_COLUMNS, Run, read_runs, run_key

__all__ = ["SweepSpec", "SweepError", "Run", "load_spec", "plan", "run_sweep", "read_runs",
           "controller_settings", "pd_gains", "run_key", "SWEEP_DIR", "COLUMNS",
           "RESULT_COLUMNS", "main"]

SWEEP_DIR = Path(__file__).resolve().parent / "sweeps"
CONTROLLERS = ("pd", "fuzzy")
JOINTS = ("shoulder", "elbow")
LOAD, FREQ = "plant.m_load", "human.frequency"
DEFAULT_GAINS = ROOT / "controller_fmu" / "tuned_gains.toml"
PROG = "sweep.py"
#: local worker processes by default: both cores of the project's machines
DEFAULT_WORKERS = max(1, min(2, os.cpu_count() or 1))
#: wall-clock seconds a run may take (a run of the map takes well under one)
DEFAULT_RUN_TIMEOUT = 300.0

_TOP = {"description", "system", "controllers", "gains", "experiment", "fixed", "grid", "sample",
        "tune", "ablation"}

class SweepError(ScenarioError):
    """A sweep spec, a --grid or an output folder that cannot be used (exit status 2)."""


# ============================================================================ the spec
@dataclass(frozen=True)
class SweepSpec:
    name: str
    description: str = ""
    system: Optional[Path] = None             # None: fmus/ExoSystem.ssp (built if needed)
    controllers: Tuple[str, ...] = CONTROLLERS
    gains: Path = DEFAULT_GAINS
    experiment: Experiment = Experiment()
    fixed: Dict[str, object] = field(default_factory=dict)
    grid: Dict[str, List[object]] = field(default_factory=dict)
    sample: Optional[Dict[str, object]] = None     # {"n", "seed", "ranges": {name: (lo, hi)}}
    tune: Dict[str, object] = field(default_factory=dict)
    path: Optional[Path] = None
    #: beside every fuzzy run its scheduler frozen, at the initial and at the run-mean gains
    ablation: bool = False

    @property
    def parameters(self) -> List[str]:
        """The swept parameters (runs.csv columns), sorted."""
        names = self.sample["ranges"] if self.sample else self.grid
        return sorted(names)


def spec_names() -> List[str]:
    return sorted(p.stem for p in SWEEP_DIR.glob("*.toml"))


def _spec_path(name_or_path) -> Path:
    return toml_path(name_or_path, SWEEP_DIR, "sweep spec", "a name of cosim/studies/sweeps/",
                     spec_names(), SweepError, matches=2)


def _keys(where, table, allowed):
    check_keys(where, table, allowed, SweepError)


def _value(where: str, raw) -> object:
    if isinstance(raw, (dict, list)):
        raise SweepError(f"{where}: expected a number, true/false or an expression such as "
                         f"\"1/3\", got {raw!r}")
    v = parse_value(raw)
    return float(v) if isinstance(v, int) and not isinstance(v, bool) else v


def _controllers(where: str, raw) -> Tuple[str, ...]:
    items = [c.strip() for c in (raw.split(",") if isinstance(raw, str) else raw)]
    if not items or any(c not in CONTROLLERS for c in items) or len(set(items)) != len(items):
        raise SweepError(f"{where}: controllers must be some of {', '.join(CONTROLLERS)} (each "
                         f"once), got {raw!r}")
    return tuple(items)


def load_spec(name_or_path) -> SweepSpec:
    """Read a sweep spec by name (cosim/studies/sweeps/NAME.toml) or path; refuse what is malformed."""
    path = _spec_path(name_or_path)
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as err:
        raise SweepError(f"{path}: malformed TOML ({err}); fix the file") from None
    except (OSError, UnicodeDecodeError) as err:
        raise SweepError(f"cannot read sweep spec {path}: {err}") from None
    return spec_from_dict(data, path.stem, path)


def spec_from_dict(data: dict, name: str = "sweep", path: Optional[Path] = None) -> SweepSpec:
    where = str(path) if path else name
    _keys(where, data, _TOP)
    for table in ("experiment", "fixed", "grid", "sample", "tune"):
        if table in data and not isinstance(data[table], dict):
            raise SweepError(f"{where}: [{table}] must be a table")
    kw = experiment_options(where, data, SweepError)
    fixed = {str(k): _value(f"{where} [fixed] {k}", v) for k, v in data.get("fixed", {}).items()}
    grid = {}
    for k, values in data.get("grid", {}).items():
        if not isinstance(values, list) or not values:
            raise SweepError(f"{where}: [grid] {k} must be a non-empty list of values, got "
                             f"{values!r}")
        grid[str(k)] = [_value(f"{where} [grid] {k}", v) for v in values]
    sample = None
    if "sample" in data:
        s = dict(data["sample"])
        if grid:
            raise SweepError(f"{where}: give [grid] or [sample], not both")
        n, seed = s.pop("n", None), s.pop("seed", None)
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise SweepError(f"{where}: sample.n must be a whole number >= 1, got {n!r}")
        if isinstance(seed, bool) or not isinstance(seed, int):
            raise SweepError(f"{where}: sample.seed must be a whole number (the sample is "
                             f"reproducible), got {seed!r}")
        ranges = {}
        for k, r in s.items():
            if not (isinstance(r, list) and len(r) == 2):
                raise SweepError(f"{where}: sample {k} must be [low, high], got {r!r}")
            lo, hi = (_value(f"{where} [sample] {k}", v) for v in r)
            if not all(isinstance(v, float) and math.isfinite(v) for v in (lo, hi)) or hi < lo:
                raise SweepError(f"{where}: sample {k} = {r!r} is not a range [low, high] of "
                                 "finite numbers")
            ranges[str(k)] = (lo, hi)
        if not ranges:
            raise SweepError(f"{where}: [sample] names no parameter range")
        sample = dict(n=n, seed=seed, ranges=ranges)
    system = data.get("system")
    gains = data.get("gains")
    if not isinstance(data.get("ablation", False), bool):
        raise SweepError(f"{where}: ablation must be true or false, got "
                         f"{data['ablation']!r}")
    return SweepSpec(
        name=name, description=str(data.get("description", "")),
        system=(ROOT / system) if system else None,
        controllers=_controllers(f"{where}: controllers", data.get("controllers", CONTROLLERS)),
        gains=(ROOT / gains) if gains else DEFAULT_GAINS,
        experiment=Experiment(**kw), fixed=fixed, grid=grid, sample=sample,
        tune=dict(data.get("tune", {})), path=path, ablation=data.get("ablation", False))


def parse_grid_option(item: str) -> Tuple[str, List[object]]:
    """``--grid INSTANCE.VARIABLE=V1,V2,...``"""
    name, sep, values = item.partition("=")
    vals = [v.strip() for v in values.split(",")]
    if not sep or not name.strip() or "." not in name or not all(vals):
        raise SweepError(f"--grid {item!r}: expected INSTANCE.VARIABLE=V1,V2,... (e.g. --grid "
                         "plant.m_load=0,5,10)")
    return name.strip(), [_value("--grid", v) for v in vals]


def parse_set_option(item: str) -> Tuple[str, object]:
    name, sep, value = item.partition("=")
    if not sep or not name.strip() or not value.strip():
        raise SweepError(f"--set {item!r}: expected INSTANCE.VARIABLE=VALUE, e.g. --set "
                         "human.amplitude=3/pi")
    return name.strip(), _value("--set", value.strip())


# ============================================================================ gains
def load_gains(path: Path) -> dict:
    """The tuned-gains file (format of controller_fmu/tuned_gains.toml)."""
    try:
        data = tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise SweepError(f"gains file {path} not found; give --gains FILE or regenerate "
                         "controller_fmu/tuned_gains.toml (tools/tune_controller.py)") from None
    except (tomllib.TOMLDecodeError, OSError, UnicodeDecodeError) as err:
        raise SweepError(f"gains file {path}: cannot be read ({err})") from None
    try:
        for j in JOINTS:
            data["inner_loop"][j]["Kp2"], data["inner_loop"][j]["Ki2"]
            for k in ("Kp_star", "Kd_star"):
                data["fuzzy_pd"][j][k]
    except (KeyError, TypeError) as err:
        raise SweepError(f"gains file {path} lacks {err}; it must have [inner_loop.shoulder], "
                         "[inner_loop.elbow], [fuzzy_pd.shoulder], [fuzzy_pd.elbow] as "
                         "controller_fmu/tuned_gains.toml") from None
    return data


_FUZZY_KEYS = ("Kp_star", "Kd_star", "Te_scale", "dTe_scale", "dKp_scale", "dKd_scale")


def pd_gains(gains: dict, m_load: float, frequency: float) -> Tuple[Dict[str, float], str]:
    """``({"shoulder.Kp_star": ...}, note)``: the PD tuned for the case, or the nearest tuned
    case (``|dm|/10 kg + |ln(f/f_c)|/ln 3``), or the fuzzy initial gains if none is tuned."""
    cases = gains.get("conventional_pd") or []

    def dist(c):
        fc = float(c["frequency"])
        df = abs(math.log(frequency / fc)) if frequency > 0 and fc > 0 else math.inf
        return abs(float(c["m_load"]) - m_load) / 10.0 + df / math.log(3.0)

    if not cases:
        src = {j: {"Kp": gains["fuzzy_pd"][j]["Kp_star"], "Kd": gains["fuzzy_pd"][j]["Kd_star"]}
               for j in JOINTS}
        note = "initial gains (no tuned PD in the gains file)"
    else:
        best = min(cases, key=dist)
        src = best
        case = f"{float(best['m_load']):g} kg, {float(best['frequency']):.4g} Hz"
        note = "tuned" if dist(best) < 1e-9 else f"nearest tuned case ({case})"
    return ({f"{j}.{g}_star": float(src[j][g]) for j in JOINTS for g in ("Kp", "Kd")}, note)


def controller_settings(gains: dict, controller: str, m_load: float,
                        frequency: float) -> Tuple[Dict[str, object], str]:
    """The controller's settings for one run and where its outer-loop gains came from."""
    s: Dict[str, object] = {}
    for j in JOINTS:
        for k in ("Kp2", "Ki2"):
            s[f"controller.{j}.{k}"] = float(gains["inner_loop"][j][k])
    if controller == "fuzzy":
        s["controller.fuzzy"] = True
        for j in JOINTS:
            for k in _FUZZY_KEYS:
                if k in gains["fuzzy_pd"][j]:
                    s[f"controller.{j}.{k}"] = float(gains["fuzzy_pd"][j][k])
        return s, "fixed fuzzy gains"
    s["controller.fuzzy"] = False
    g, note = pd_gains(gains, m_load, frequency)
    s.update({f"controller.{k}": v for k, v in g.items()})
    return s, note


# ============================================================================ the plan
def points(spec: SweepSpec) -> List[Dict[str, object]]:
    """The parameter points: the grid's Cartesian product, or the seeded sample."""
    if spec.sample:
        import numpy as np
        rng = np.random.default_rng(spec.sample["seed"])
        names = sorted(spec.sample["ranges"])
        lo = np.array([spec.sample["ranges"][n][0] for n in names])
        hi = np.array([spec.sample["ranges"][n][1] for n in names])
        u = rng.random((spec.sample["n"], len(names)))
        return [{n: float(v) for n, v in zip(names, lo + (hi - lo) * row)} for row in u]
    names = sorted(spec.grid)
    return [dict(zip(names, combo)) for combo in itertools.product(*(spec.grid[n]
                                                                      for n in names))]


def _start(system, name: str):
    inst, _, var = name.partition(".")
    v = system.components[inst].variables.get(var) if inst in system.components else None
    return None if v is None or v.start is None else v.start


def check_names(system, names: Sequence[str]) -> None:
    """Refuse (ConfigurationError) a name the system cannot set; values are the runs'."""
    for name in names:
        if name == "controller.fuzzy":
            raise SweepError("controller.fuzzy is chosen by --controllers (pd = false, fuzzy = "
                             "true); do not sweep or set it")
        start = _start(system, name)
        resolve_settings(system, {name: start if start is not None else 0.0})


def check_values(spec: SweepSpec, system) -> None:
    """Every fixed value, grid value and sample bound parsed and checked against the model
    descriptions (type, ``min``/``max``) before any run: refused with the variable named."""
    for name, value in spec.fixed.items():
        resolve_settings(system, {name: value})
    for name, values in spec.grid.items():
        for value in values:
            try:
                resolve_settings(system, {name: value})
            except ConfigurationError as err:
                raise SweepError(f"grid value of {name}: {err}") from None
    for name, bounds in (spec.sample["ranges"].items() if spec.sample else ()):
        for value in bounds:
            try:
                resolve_settings(system, {name: value})
            except ConfigurationError as err:
                raise SweepError(f"sample range of {name}: {err}") from None


def plan(spec: SweepSpec, system, gains: dict) -> List[Run]:
    """Every run of the sweep: points x controllers, in that order (:func:`batch.plan`)."""
    check_names(system, list(spec.fixed) + spec.parameters)
    check_values(spec, system)

    def settings_for(ctrl, values):
        case = {}
        for name in (LOAD, FREQ):
            raw = values.get(name, _start(system, name))
            v = parse_value(raw) if raw is not None else math.nan
            case[name] = float(v) if isinstance(v, (int, float)) else math.nan
        s, note = controller_settings(gains, ctrl, case[LOAD], case[FREQ])
        grid_gains = [k for k in values if k.startswith("controller.")]
        if grid_gains:
            note += f"; {', '.join(grid_gains)} from the sweep"
        return s, note

    runs = batch.plan(points(spec), spec.controllers, spec.experiment, settings_for,
                      fixed=spec.fixed)
    keys = [r.key for r in runs]
    if len(set(keys)) != len(keys):
        raise SweepError("the sweep has the same run twice (repeated values in a grid list?)")
    return runs


# ============================================================================ runs.csv
def columns_for(spec: SweepSpec) -> List[str]:
    return batch.columns_for(spec.parameters)


# ============================================================================ the system
def system_path(spec: SweepSpec, out: Path) -> Path:
    """The SSP: the spec's, else fmus/ExoSystem.ssp if current, else built into ``out``."""
    from cosim.exo import system as ssp
    if spec.system is not None:
        return spec.system
    fmus = [ROOT / "fmus" / n for n in COMPONENTS.values()]
    if DEFAULT_SSP.exists() and all(f.exists() and f.stat().st_mtime <= DEFAULT_SSP.stat().st_mtime
                                    for f in fmus):
        return DEFAULT_SSP
    missing = [f for f in fmus if not f.exists()]
    if missing:
        from cosim.core.errors import FMUFileError
        raise FMUFileError(f"{missing[0].relative_to(ROOT)} is not built; run 'make fmus'")
    out.mkdir(parents=True, exist_ok=True)
    return ssp.build(out / "ExoSystem.ssp")


# ============================================================================ running
@dataclass
class SweepReport:
    out: Path
    runs: List[Run]
    rows: Dict[str, dict]              # key -> row (this sweep's runs only)
    ran: int
    skipped: int
    wall_time_s: float
    executor: str
    restarts: int
    files: Dict[str, Path]

    @property
    def failed(self) -> int:
        return sum(1 for r in self.rows.values() if r["status"] != "ok")


def run_sweep(spec: SweepSpec, out, workers: int = 2, scheduler: str | None = None,
              progress: bool | None = False, plots: bool = True, retry_failed: bool = False,
              executor=None, command: str | None = None, timeout: float = 10.0,
              run_timeout: float | None = DEFAULT_RUN_TIMEOUT, warn=None) -> SweepReport:
    """Run (or resume) a sweep into ``out``; see the module docstring. ``warn`` gets a line
    about runs.csv (a run recorded twice), by default printed on stderr."""
    from cosim.studies.executors import make_executor

    out = Path(out)
    spec.experiment.steps()                     # a bad step or stop time before any file
    gains = load_gains(spec.gains)
    gains_sha = hashlib.sha256(Path(spec.gains).read_bytes()).hexdigest()
    system = batch.System(system_path(spec, out))
    runs = plan(spec, system.spec, gains)
    if spec.ablation:               # beside each fuzzy run, its scheduler frozen at Kp*, Kd*
        runs += ablation.frozen_init_runs(runs)
    out.mkdir(parents=True, exist_ok=True)
    table = batch.RunsTable(out / "runs.csv", spec.parameters)
    csv_path, columns = table.path, table.columns
    old_cols, old_rows = table.existing(warn or _warn)
    if old_cols and old_cols != columns:
        raise SweepError(f"{csv_path} was written by a sweep over other parameters (columns "
                         f"{', '.join(c for c in old_cols if c not in COLUMNS) or 'none'}; this "
                         f"sweep: {', '.join(spec.parameters) or 'none'}); give another --out "
                         "or remove it")
    done = {r["key"]: r for r in old_rows}
    todo = [r for r in runs
            if r.key not in done or (retry_failed and done[r.key]["status"] != "ok")]
    # longest first (the fuzzy law costs more per step than the PD; longer runs first), so
    # that the last runs, which leave workers idle while they finish, are short ones
    cost = {"fuzzy": 1.25, "pd": 1.0}
    todo.sort(key=lambda r: -cost.get(r.controller, 1.0) * r.experiment.steps())
    meta = dict(spec=spec.name, spec_path=str(spec.path) if spec.path else None,
                description=spec.description, command=command,
                system=str(system.path), system_sha256=system.sha256, gains=str(spec.gains),
                gains_sha256=gains_sha,
                controllers=list(spec.controllers), parameters=spec.parameters,
                grid={k: v for k, v in spec.grid.items()}, sample=spec.sample,
                fixed=spec.fixed,
                experiment=dict(start_time=spec.experiment.start_time,
                                stop_time=spec.experiment.stop_time, step=spec.experiment.step,
                                algorithm=spec.experiment.algorithm))
    (out / "sweep.json").write_text(json.dumps(meta, indent=1, default=str) + "\n")
    own = executor is None
    t0 = _time.perf_counter()
    restarts = 0
    desc = "none needed"
    new_rows: Dict[str, dict] = {}

    def execute(todo, label):
        nonlocal executor, desc, restarts
        if not todo:
            return
        if executor is None:
            executor = make_executor(workers, scheduler, timeout, run_timeout=run_timeout)
        desc = executor.describe()
        bar = _progress.bar(len(todo), label, progress)
        try:
            with table:
                failed = 0
                for run, res in batch.execute(todo, system, executor, time_limit=run_timeout):
                    row = table.append(run, res)
                    new_rows[row["key"]] = row
                    failed += row["status"] != "ok"
                    if bar is not None:
                        bar.update(1)
                        bar.set_postfix(failed=failed, refresh=False)
            restarts = executor.restarts
        finally:
            if bar is not None:
                bar.close()

    try:
        execute(todo, f"sweep {spec.name}")
        if spec.ablation:       # the second stage: frozen at the fuzzy runs' mean gains
            second = ablation.frozen_mean_runs(runs, {**done, **new_rows})
            runs = runs + second
            more = [r for r in second if r.key not in done or (
                retry_failed and done[r.key]["status"] != "ok")]
            todo = todo + more
            execute(more, f"sweep {spec.name}: frozen at the mean gains")
    finally:
        if own and executor is not None:
            executor.close(abort=sys.exc_info()[0] is not None)
    wall = _time.perf_counter() - t0
    rows = {}
    for r in runs:
        row = new_rows.get(r.key) or done.get(r.key)
        if row is not None:
            rows[r.key] = row
    report = SweepReport(out=out, runs=runs, rows=rows, ran=len(todo),
                         skipped=len(runs) - len(todo), wall_time_s=wall, executor=desc,
                         restarts=restarts, files={"runs": csv_path})
    from cosim.studies import sweep_report
    if plots:
        report.files.update(sweep_report.heatmaps(spec, report))
    report.files["summary"] = sweep_report.write_summary(spec, report, meta)
    return report


# ============================================================================ command line
class _Parser(argparse.ArgumentParser):
    def error(self, message):               # one line, named after the program (tune.py too)
        print(f"{self.prog}: error: {message} (see --help)", file=sys.stderr)
        sys.exit(2)


def parser() -> argparse.ArgumentParser:
    doc = __doc__
    p = _Parser(prog=PROG, description=doc.split("\n\n")[0],
                formatter_class=argparse.RawDescriptionHelpFormatter,
                epilog=doc.split("\n\n", 1)[1])
    p.add_argument("spec", nargs="?", help="sweep spec: a name of cosim/studies/sweeps/ or a .toml file")
    p.add_argument("--grid", action="append", default=[], metavar="INSTANCE.VARIABLE=V1,V2,...",
                   help="sweep a parameter over these values (repeatable; replaces the spec's "
                        "list for that parameter)")
    p.add_argument("--set", action="append", default=[], metavar="INSTANCE.VARIABLE=VALUE",
                   help="set a parameter in every run (repeatable)")
    p.add_argument("--controllers", help="pd,fuzzy (default: the spec's, both)")
    p.add_argument("--ablation", action=argparse.BooleanOptionalAction, default=None,
                   help="beside every fuzzy run its scheduler frozen at the initial and at the "
                        "run-mean gains (default: the spec's ablation; robustness: on)")
    p.add_argument("--stop-time", type=float, metavar="S")
    p.add_argument("--step", type=float, metavar="H", help="communicationStepSize [s]")
    p.add_argument("--gains", help="tuned-gains file (default: the spec's, "
                                   "controller_fmu/tuned_gains.toml)")
    p.add_argument("--workers", type=int, default=None,
                   help="local worker processes (default: 2, both cores; 0 = in this process)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="run on this Dask distributed scheduler instead of the local pool")
    p.add_argument("--timeout", type=float, default=10.0, metavar="S",
                   help="seconds to wait for the Dask scheduler and its workers (default 10)")
    p.add_argument("--run-timeout", type=float, default=DEFAULT_RUN_TIMEOUT, metavar="S",
                   help="wall-clock seconds a run may take (default %(default)g; 0: no limit): "
                        "a slow run stops between chunks of steps, a run stuck inside an FMU "
                        "call has its worker stopped; either is recorded as failed")
    p.add_argument("--retry-failed", action="store_true",
                   help="redo the runs runs.csv records as failed")
    p.add_argument("--no-plots", action="store_true", help="skip the heatmaps")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar (default: in a terminal, never with CI=true)")
    p.add_argument("--out", help="output folder (default: out/sweeps/SPEC)")
    return p


def spec_from_args(args) -> SweepSpec:
    """The spec of the command line: SPEC (or robustness) with the options applied."""
    if args.spec:
        spec = load_spec(args.spec)
    elif args.grid:
        spec = SweepSpec(name="grid", description="sweep of the command line",
                         fixed={"human.amplitude": math.pi / 3})
    else:
        spec = load_spec("robustness")
    grid = dict(spec.grid)
    given: Dict[str, str] = {}              # variable -> the option that named it first
    for item in args.grid:
        name, values = parse_grid_option(item)
        if spec.sample:
            raise SweepError(f"--grid {name}: the spec {spec.name} samples at random; --grid "
                             "applies to a grid spec")
        if name in given:
            raise SweepError(f"{given[name]} and --grid {item} name the same variable {name}; "
                             "give it once")
        given[name] = f"--grid {item}"
        grid[name] = values
    fixed = dict(spec.fixed)
    for name in [n for n in fixed if n in given]:
        del fixed[name]                     # swept on the command line: the spec's value goes
    for item in args.set:
        name, value = parse_set_option(item)
        if name in given:
            raise SweepError(f"{given[name]} and --set {item} name the same variable {name}; "
                             "give it once")
        given[name] = f"--set {item}"
        fixed[name] = value
    swept = set(grid) | set(spec.sample["ranges"] if spec.sample else ())
    both = swept & set(fixed)
    if both:
        names = ", ".join(sorted(both))
        how = " and ".join(given[n] for n in sorted(both) if n in given)
        raise SweepError(f"{names} is both swept (the spec {spec.name}) and set ({how}); give "
                         "it once" if how else
                         f"{names} is both swept and fixed in the spec {spec.name}; give it "
                         "once")
    exp = spec.experiment
    if args.stop_time is not None:
        exp = replace(exp, stop_time=args.stop_time)
    if args.step is not None:
        exp = replace(exp, step=args.step)
    ctrls = (_controllers("--controllers", args.controllers) if args.controllers
             else spec.controllers)
    gains = Path(args.gains) if args.gains else spec.gains
    abl = spec.ablation if args.ablation is None else args.ablation
    return replace(spec, grid=grid, fixed=fixed, experiment=exp, controllers=ctrls, gains=gains,
                   ablation=abl)


def _run_timeout(value: float) -> float | None:
    from cosim.core.settings import MAX_TIME_LIMIT
    if not (math.isfinite(value) and 0 <= value <= MAX_TIME_LIMIT):
        raise SweepError(f"--run-timeout {value!r}: give seconds >= 0 (0: no limit) and at "
                         f"most a week ({MAX_TIME_LIMIT:g})")
    return None if value == 0 else float(value)


#: the longest wait for a Dask scheduler and its workers accepted [s]
MAX_CONNECT_TIMEOUT = 3600.0


def check_common(prog: str, workers, timeout: float, scheduler=None) -> None:
    """The options sweep.py and tune.py share, checked before any work."""
    if workers is not None and workers < 0:
        raise ConfigurationError(f"--workers {workers}: give a whole number of local worker "
                                 "processes >= 1, or 0 to run in this process")
    if not (math.isfinite(timeout) and 0 < timeout <= MAX_CONNECT_TIMEOUT):
        raise ConfigurationError(f"--timeout {timeout!r}: give seconds > 0 and at most "
                                 f"{MAX_CONNECT_TIMEOUT:g} to wait for the Dask scheduler")
    if scheduler and workers is not None:
        raise ConfigurationError("give --workers (local pool) or --scheduler (Dask), not both")


def check_out(out: Path) -> Path:
    """The output folder, created now (before any run) and locked for this command
    (:func:`cosim.core.outdir.lock`); a file or a path under one refused."""
    from cosim.cli import check_out as _check
    try:
        return _check(out)
    except ConfigurationError as err:
        raise SweepError(str(err)) from None


def out_option(value, default) -> Path:
    """``--out`` (``default`` when not given); ``--out ""`` refused."""
    from cosim.core.outdir import out_option as _out
    try:
        return _out(value, default)
    except ConfigurationError as err:
        raise SweepError(str(err)) from None


def step_warning(prog: str, experiment: Experiment) -> None:
    from cosim.exo.system import DESIGN_STEP
    if experiment.step > 10 * DESIGN_STEP:
        print(f"{prog}: warning: the step {experiment.step:g} s is "
              f"{experiment.step / DESIGN_STEP:g}x the design's {DESIGN_STEP * 1e3:g} ms; the "
              "controller and the stiff interaction spring are tuned for 1 ms: expect poor "
              "tracking", file=sys.stderr)


def _warn(line: str) -> None:
    print(f"{PROG}: warning: {line}", file=sys.stderr, flush=True)


def run_command(prog: str, body, interrupted: str = "interrupted") -> int:
    """A study command's body: what it refuses (CosimError) is one line on stderr and exit
    status 2, Ctrl-C one line and 130, SIGTERM the same line and 143 (sweep.py and tune.py;
    the worker processes are ended first, :mod:`cosim.studies.stopping`); the output folder's
    lock (taken by :func:`check_out`) released on every path."""
    from cosim.core import outdir
    from cosim.studies import stopping
    try:
        with outdir.session(), stopping.Signals():
            return body()
    except CosimError as err:
        print(f"{prog}: error: {' '.join(str(err).split())}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as err:
        sig = getattr(err, "signal", "SIGINT")
        verb = "interrupted" if sig == "SIGINT" else f"terminated ({sig})"
        print(f"{prog}: {interrupted.replace('interrupted', verb, 1)}", file=sys.stderr)
        return stopping.STATUS.get(sig, 130)


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    argv = sys.argv[1:] if argv is None else list(argv)
    # what reproduces it from anywhere: the folder it ran in, then the installed command
    command = (f"cd {shlex.quote(os.getcwd())} && exo-cosim sweep "
               + " ".join(shlex.quote(a) for a in argv))

    def body() -> int:
        check_common(PROG, args.workers, args.timeout, args.scheduler)
        run_timeout = _run_timeout(args.run_timeout)
        spec = spec_from_args(args)
        spec.experiment.steps()
        workers = DEFAULT_WORKERS if args.workers is None else args.workers
        out = check_out(out_option(args.out, outdir.default_root() / "sweeps" / spec.name))
        step_warning(PROG, spec.experiment)
        report = run_sweep(spec, out, workers=workers, scheduler=args.scheduler,
                           progress=args.progress, plots=not args.no_plots,
                           retry_failed=args.retry_failed, command=command,
                           timeout=args.timeout, run_timeout=run_timeout)
        ok = len(report.rows) - report.failed
        restart = (f"; the worker pool was restarted {report.restarts} time(s)"
                   if report.restarts else "")
        print(f"{spec.name}: {len(report.runs)} runs ({report.skipped} already in runs.csv, "
              f"{report.ran} run now on {report.executor}, {report.wall_time_s:.1f} s): {ok} "
              f"ok, {report.failed} failed{restart}; wrote "
              + ", ".join(str(p) for p in report.files.values()))
        return 0

    return run_command(PROG, body, "interrupted; rerun the same command to resume")


if __name__ == "__main__":
    sys.exit(main() or 0)
