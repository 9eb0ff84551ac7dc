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

import hashlib
import json
import sys
import time as _time
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List

from cosim.core import progress as _progress
from cosim.studies import ablation, batch
from cosim.studies.batch import COLUMNS, RESULT_COLUMNS, Run, read_runs, run_key
from cosim.studies.errors import SweepError
# the spec and the plan, as this module has always offered them
from cosim.studies.sweep_plan import (check_names, check_values, columns_for, plan, points,
                                      system_path)
from cosim.studies.sweep_spec import (CONTROLLERS, DEFAULT_GAINS, FREQ, JOINTS, LOAD, SWEEP_DIR,
                                      SweepSpec, controller_settings, load_gains, load_spec,
                                      parse_grid_option, parse_set_option, pd_gains,
                                      spec_from_dict, spec_names)

__all__ = ["SweepSpec", "SweepError", "Run", "load_spec", "plan", "run_sweep", "read_runs",
           "controller_settings", "pd_gains", "run_key", "SWEEP_DIR", "COLUMNS",
           "RESULT_COLUMNS", "SweepReport", "points", "system_path", "load_gains",
           "spec_from_dict", "spec_names", "parse_grid_option", "parse_set_option",
           "check_names", "check_values", "columns_for", "CONTROLLERS", "DEFAULT_GAINS",
           "FREQ", "JOINTS", "LOAD"]

#: what a warning of :func:`run_sweep` is prefixed with (the command line passes its own)
PROG = "sweep.py"
#: wall-clock seconds a run may take (a run of the map takes well under one)
DEFAULT_RUN_TIMEOUT = 300.0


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


def _warn(line: str) -> None:
    print(f"{PROG}: warning: {line}", file=sys.stderr, flush=True)
