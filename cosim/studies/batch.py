"""One batch experiment: cases x controllers x settings of one system, run on one executor,
recorded in one runs table.

Every study is a batch or a map of batches over this module:

* the robustness sweep (:mod:`cosim.studies.sweep`): the grid's points x ``pd``/``fuzzy``;
* the paper's protocol (:mod:`cosim.studies.paper`): its five cases x three controllers x
  both amplitudes and exchange orders, the rows of every run kept for the analysis;
* the fuzzy tuning (:mod:`cosim.studies.tune`): its objective maps one batch (the
  population's candidates x the map's cells) per generation;
* the PD tuning and the sensitivity study map tasks of the tuning method
  (:mod:`cosim.studies.tuning`, on the monolithic loop) with :func:`map_tasks`.

The API::

    runs = plan(points, controllers, experiment, settings_for)     # [Run], keys stable
    system = System(path)                                          # the SSP, its sha256, bytes
    for run, result in execute(runs, system, executor): ...        # on the executor
    table = RunsTable(path, parameters); table.append(run, result)  # runs.csv

A :class:`Run` is one co-simulation (or, ``kind="monolithic"``, the same system without FMI):
its settings, its experiment and a key that hashes both. :func:`execute` sends each run to a
worker as a task (:func:`cosim.studies.reuse.run_task`: warm FMU instances, reset between
runs) with the SSP archive as the shared data a remote cluster gets once per worker.
"""
from __future__ import annotations

import csv
import hashlib
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Dict, Iterator, List, Optional, Sequence, Tuple

from cosim.core import progress as _progress
from cosim.core.master import Experiment

__all__ = ["Run", "run_key", "plan", "System", "execute", "map_tasks", "RunsTable",
           "read_runs", "COLUMNS", "RESULT_COLUMNS", "JOINTS"]

JOINTS = ("shoulder", "elbow")

#: runs.csv: these, with the swept parameters after ``controller``
RESULT_COLUMNS = ("status", "message", "rms_pos_shoulder", "rms_pos_elbow", "rms_thm_shoulder",
                  "rms_thm_elbow", "saturated_shoulder", "saturated_elbow", "steps",
                  "wall_time_s", "run_time_s", "init_time_s", "overhead_frac", "warm",
                  "attempts", "worker", "gains", "Kp_shoulder", "Kd_shoulder", "Kp_elbow",
                  "Kd_elbow", "stop_time", "step", "algorithm")
COLUMNS = ("key", "controller") + RESULT_COLUMNS       # parameters go after "controller"


# ============================================================================ runs
@dataclass(frozen=True)
class Run:
    key: str
    controller: str
    params: Dict[str, object]          # the case's values (the swept ones)
    settings: Dict[str, object]        # everything sent to the FMUs
    gains_note: str
    experiment: Experiment
    kind: str = "cosim"                # or "monolithic": the same system without FMI
    label: object = None               # the study's own name for the run (the paper's tuples)

    def task(self, system_ref: dict, time_limit: float | None = None, rows: bool = False,
             csv_path: str | None = None) -> dict:
        """What a worker gets (:func:`cosim.studies.reuse.run_task`): ``rows`` asks for the
        run's rows and the output module's metrics back, ``csv_path`` for its results.csv
        written by the worker."""
        e = self.experiment
        task = dict(key=self.key, settings=self.settings, system=system_ref,
                    experiment=(e.start_time, e.stop_time, e.step, e.algorithm),
                    time_limit=time_limit)
        if self.kind != "cosim":
            task["kind"] = self.kind
        if rows:
            task["rows"] = True
        if csv_path:
            task["csv"] = csv_path
        return task


def _canon(v):
    if isinstance(v, bool) or isinstance(v, str):
        return v
    if isinstance(v, (int, float)):
        return repr(float(v))
    return str(v)


def run_key(controller: str, settings: Dict[str, object], experiment: Experiment) -> str:
    """A stable hash of what defines a run: controller, every setting, the experiment."""
    doc = dict(controller=controller, settings={k: _canon(v) for k, v in sorted(settings.items())},
               experiment=[repr(float(experiment.start_time)), repr(float(experiment.stop_time)),
                           repr(float(experiment.step)), experiment.algorithm])
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:16]


SettingsFor = Callable[[str, Dict[str, object]], Tuple[Dict[str, object], str]]


def plan(points: Sequence[Dict[str, object]], controllers: Sequence[str],
         experiment: Experiment, settings_for: SettingsFor,
         fixed: Optional[Dict[str, object]] = None, kind: str = "cosim",
         label: Optional[Callable[[Dict[str, object], str], object]] = None) -> List[Run]:
    """Every run of the batch: ``points`` x ``controllers``, in that order. A run's settings
    are ``settings_for(controller, values)`` (the controller's, and where its gains came
    from), then ``fixed`` and the point's own values (``values`` = ``fixed`` + the point)."""
    runs = []
    for point in points:
        values = dict(fixed or {})
        values.update(point)
        for ctrl in controllers:
            s, note = settings_for(ctrl, values)
            s = dict(s)
            s.update(values)
            runs.append(Run(run_key(ctrl, s, experiment), ctrl, dict(point), s, note,
                            experiment, kind, label(point, ctrl) if label else None))
    return runs


# ============================================================================ the system
class System:
    """The SSP a batch runs: its path, its sha256 and its bytes (what a remote cluster is
    sent), and the parsed :class:`SystemSpec`."""

    def __init__(self, path):
        from cosim.core import ssp
        self.path = Path(path).resolve()
        self.spec = ssp.read(self.path)
        self.blob = self.path.read_bytes()
        self.sha256 = hashlib.sha256(self.blob).hexdigest()

    @property
    def ref(self) -> dict:
        return dict(path=str(self.path), sha256=self.sha256)


# ============================================================================ execution
def map_tasks(executor, fn, items: Sequence[object], shared=None, on_error=None,
              bar=None) -> Iterator[Tuple[int, dict]]:
    """``fn(item, shared)`` for every item on the executor, ``(index, result)`` as they end;
    ``bar`` (a progress bar or None) counts them."""
    for idx, res in executor.map(fn, list(items), shared, on_error=on_error):
        if bar is not None:
            bar.update(1)
        yield idx, res


def execute(runs: Sequence[Run], system: System, executor, *,
            time_limit: float | None = None, rows: bool = False,
            csv_for: Optional[Callable[[Run], Optional[str]]] = None,
            bar=None) -> Iterator[Tuple[Run, dict]]:
    """Run the batch on the executor: ``(run, result)`` as each run ends (any order).

    ``result`` is :func:`cosim.studies.reuse.run_task`'s record (``status``, ``message``, the
    metrics, timing, ``worker``); with ``rows`` also the run's ``columns``, ``data``,
    ``output_metrics`` (:func:`cosim.core.output.metrics`) and ``failure``. A run that never
    produced a result (its worker died too often) is a failed record."""
    from cosim.studies.reuse import failed_result, run_task
    runs = list(runs)
    tasks = [r.task(system.ref, time_limit, rows, csv_for(r) if csv_for else None)
             for r in runs]
    shared = system.blob if executor.ships_data else None
    for idx, res in map_tasks(executor, run_task, tasks, shared,
                              on_error=lambda t, m: failed_result(t, m), bar=bar):
        yield runs[idx], res


def progress_bar(total: int, desc: str, progress: bool | None):
    """The studies' progress bar (:func:`cosim.core.progress.bar`)."""
    return _progress.bar(total, desc, progress)


# ============================================================================ runs.csv
def columns_for(parameters: Sequence[str]) -> List[str]:
    return list(COLUMNS[:2]) + list(parameters) + list(RESULT_COLUMNS)


def read_runs(path: Path) -> Tuple[List[str], List[dict]]:
    """``(columns, rows)`` of a runs.csv; a torn last line (a run killed mid-write) is cut."""
    from cosim.studies.sweep import SweepError
    path = Path(path)
    if not path.exists() or path.stat().st_size == 0:
        return [], []
    if path.is_dir():
        raise SweepError(f"{path} is a folder, where the sweep keeps its runs; remove or "
                         "rename it, or give another --out")
    raw = path.read_bytes()
    # a file that is not a runs.csv is refused and left as it is (never cut, never overwritten)
    first = raw.split(b"\n", 1)[0]
    try:
        raw.decode("utf-8")
        header = next(csv.reader([first.decode("utf-8")]), [])
    except (UnicodeDecodeError, csv.Error):
        header = []
    if header[:2] != list(COLUMNS[:2]) or "status" not in header:
        raise SweepError(f"{path} is not a runs.csv of a sweep (its first line is not a header "
                         f"beginning {','.join(COLUMNS[:2])}); it was left untouched: move it "
                         "away, or give another --out")
    if not raw.endswith(b"\n"):
        cut = raw.rfind(b"\n") + 1
        with open(path, "r+b") as fh:
            fh.truncate(cut)
        raw = raw[:cut]
    lines = raw.decode("utf-8").splitlines(keepends=True)
    reader = csv.DictReader(lines)
    cols = list(reader.fieldnames or [])
    rows = [r for r in reader if r.get("key") and None not in r]
    return cols, rows


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "" if math.isnan(v) else repr(v)
    return str(v)


def table_row(run: Run, res: dict, columns: List[str]) -> dict:
    """A run's row of runs.csv (every cell as text)."""
    row = {c: "" for c in columns}
    row.update(key=run.key, controller=run.controller, gains=run.gains_note,
               stop_time=run.experiment.stop_time, step=run.experiment.step,
               algorithm=run.experiment.algorithm)
    for k, v in run.params.items():
        row[k] = v
    for j in JOINTS:
        row[f"Kp_{j}"] = run.settings.get(f"controller.{j}.Kp_star", "")
        row[f"Kd_{j}"] = run.settings.get(f"controller.{j}.Kd_star", "")
    for k in RESULT_COLUMNS:
        if k in res:
            row[k] = res[k]
    wall, total = res.get("wall_time_s", math.nan), res.get("run_time_s", math.nan)
    if isinstance(wall, float) and wall > 0 and math.isfinite(total):
        row["overhead_frac"] = (total - wall) / wall
    return {c: _cell(row[c]) for c in columns}


class RunsTable:
    """The batch's runs.csv: one row a run, appended and flushed (fsync) as each run ends, so
    that a rerun resumes (:meth:`done`: the rows already there, by key)."""

    def __init__(self, path, parameters: Sequence[str]):
        self.path = Path(path)
        self.parameters = list(parameters)
        self.columns = columns_for(parameters)
        self._fh = None
        self._writer = None

    def existing(self) -> Tuple[List[str], List[dict]]:
        return read_runs(self.path)

    def __enter__(self) -> "RunsTable":
        new_file = not self.path.exists() or self.path.stat().st_size == 0
        self._fh = open(self.path, "a", newline="")
        self._writer = csv.DictWriter(self._fh, fieldnames=self.columns)
        if new_file:
            self._writer.writeheader()
            self._fh.flush()
        return self

    def append(self, run: Run, res: dict) -> dict:
        row = table_row(run, res, self.columns)
        self._writer.writerow(row)
        self._fh.flush()
        os.fsync(self._fh.fileno())
        return row

    def __exit__(self, *exc) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None
