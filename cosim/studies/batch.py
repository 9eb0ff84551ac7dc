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
    records = run_records(executor, fn, items, keys, table, row_for)  # a study: resumable

A study whose runs are more than a sweep's row (the paper's rows, the fault campaign's force
curves) keeps each finished run's whole record beside its row (:class:`Records`,
``DIR/records/KEY.npz``) and runs only what its runs table does not hold yet
(:func:`run_records`); its report is written from those records.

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
from cosim.core.errors import CosimError
from cosim.core.master import Experiment
from cosim.studies.errors import SweepError

__all__ = ["Run", "run_key", "item_key", "plan", "System", "execute", "execute_recorded",
           "map_tasks",
           "RunsTable", "Records", "run_records", "common_failure", "StudyFailed",
           "read_runs", "STATUSES", "COLUMNS", "RESULT_COLUMNS", "JOINTS"]

JOINTS = ("shoulder", "elbow")

#: runs.csv: these, with the swept parameters after ``controller``
RESULT_COLUMNS = ("status", "message", "rms_pos_shoulder", "rms_pos_elbow", "rms_thm_shoulder",
                  "rms_thm_elbow", "saturated_shoulder", "saturated_elbow", "steps",
                  "wall_time_s", "run_time_s", "init_time_s", "overhead_frac", "warm",
                  "attempts", "worker", "gains", "Kp_shoulder", "Kd_shoulder", "Kp_elbow",
                  "Kd_elbow", "stop_time", "step", "algorithm", "peak_force",
                  "mean_Kp_shoulder", "mean_Kd_shoulder", "mean_Kp_elbow", "mean_Kd_elbow")
COLUMNS = ("key", "controller") + RESULT_COLUMNS       # parameters go after "controller"
#: what a runs table's ``status`` may say
STATUSES = ("ok", "failed")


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


def run_key(controller: str, settings: Dict[str, object], experiment: Experiment,
            system: str = "") -> str:
    """A stable hash of what defines a run: controller, every setting, the experiment (and
    ``system``, when given: the system's and the code's sha256)."""
    doc = dict(controller=controller, settings={k: _canon(v) for k, v in sorted(settings.items())},
               experiment=[repr(float(experiment.start_time)), repr(float(experiment.stop_time)),
                           repr(float(experiment.step)), experiment.algorithm])
    if system:
        doc["system"] = system
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:16]


def item_key(*parts) -> str:
    """A stable hash of what defines one run of a study (JSON-able parts: its case, its
    timing, the system's and the code's sha256)."""
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()
                          ).hexdigest()[:16]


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
    ``output_metrics`` (:func:`cosim.exo.tracking.metrics`) and ``failure``. A run that never
    produced a result (its worker died too often) is a failed record."""
    from cosim.studies.reuse import failed_result, run_task
    runs = list(runs)
    tasks = _tasks(runs, system, time_limit, rows, csv_for)
    shared = system.blob if executor.ships_data else None
    for idx, res in map_tasks(executor, run_task, tasks, shared,
                              on_error=lambda t, m: failed_result(t, m), bar=bar):
        yield runs[idx], res


def _tasks(runs: Sequence[Run], system: System, time_limit, rows, csv_for) -> List[dict]:
    return [r.task(system.ref, time_limit, rows, csv_for(r) if csv_for else None)
            for r in runs]


def execute_recorded(runs: Sequence[Run], system: System, executor, table: "RunsTable", *,
                     time_limit: float | None = None, rows: bool = False,
                     csv_for: Optional[Callable[[Run], Optional[str]]] = None,
                     **options) -> List[dict]:
    """:func:`execute` with every run recorded in ``table`` (which keeps records) as it ends,
    and the runs the table holds already reused: the records, in the order of ``runs``
    (:func:`run_records`; ``options`` are its ``warn``, ``say``, ``progress``, ``desc``)."""
    from cosim.studies.reuse import failed_result, run_task
    runs = list(runs)
    return run_records(executor, run_task, _tasks(runs, system, time_limit, rows, csv_for),
                       [r.key for r in runs], table,
                       lambda i, res: table_row(runs[i], res, table.columns),
                       on_error=failed_result,
                       shared=system.blob if executor.ships_data else None, **options)


def progress_bar(total: int, desc: str, progress: bool | None):
    """The studies' progress bar (:func:`cosim.core.progress.bar`)."""
    return _progress.bar(total, desc, progress)


# ============================================================================ runs.csv
def columns_for(parameters: Sequence[str]) -> List[str]:
    return list(COLUMNS[:2]) + list(parameters) + list(RESULT_COLUMNS)


def _refuse(message: str):
    return SweepError(message)


def read_runs(path: Path, first: Sequence[str] = COLUMNS[:2], what: str = "a sweep",
              warn: Optional[Callable[[str], None]] = None) -> Tuple[List[str], List[dict]]:
    """``(columns, rows)`` of a runs table whose header begins with ``first``; a torn last
    line (a run killed mid-write) is cut.

    Every other line is checked: one with more or fewer fields than the header, no key, or
    a status other than :data:`STATUSES` is refused (the line named, nothing changed); a key
    recorded twice keeps its last row (``rows`` holds each key once, where it was last
    written), said through ``warn`` unless the earlier row was a failed run being redone."""
    path = Path(path)
    if not path.exists() or path.stat().st_size == 0:
        return [], []
    if path.is_dir():
        raise _refuse(f"{path} is a folder, where the {what.split(' ', 1)[-1]} keeps its runs; "
                      "remove or rename it, or give another --out")
    raw = path.read_bytes()
    # a file that is not a runs.csv is refused and left as it is (never cut, never overwritten)
    head = raw.split(b"\n", 1)[0]
    try:
        raw.decode("utf-8")
        header = next(csv.reader([head.decode("utf-8")]), [])
    except (UnicodeDecodeError, csv.Error):
        header = []
    if header[:len(first)] != list(first) or "status" not in header:
        raise _refuse(f"{path} is not a runs.csv of {what} (its first line is not a header "
                      f"beginning {','.join(first)}); it was left untouched: move it away, or "
                      "give another --out")
    if not raw.endswith(b"\n"):
        cut = raw.rfind(b"\n") + 1
        with open(path, "r+b") as fh:
            fh.truncate(cut)
        raw = raw[:cut]
    fix = ("delete that line (its run is then run again) or give another --out; the file was "
           "left as it is")
    reader = csv.reader(raw.decode("utf-8").splitlines(keepends=True))
    cols = next(reader)
    at_status = cols.index("status")
    by_key: Dict[str, dict] = {}
    line_of: Dict[str, int] = {}
    line = reader.line_num
    for cells in reader:
        start, line = line + 1, reader.line_num
        if not cells:
            continue                      # a blank line holds no run
        if len(cells) != len(cols):
            raise _refuse(f"{path}, line {start}: {len(cells)} fields where the header has "
                          f"{len(cols)}; {fix}")
        if not cells[0]:
            raise _refuse(f"{path}, line {start}: no key; {fix}")
        if cells[at_status] not in STATUSES:
            raise _refuse(f"{path}, line {start}: status {cells[at_status]!r} is not "
                          f"{' or '.join(STATUSES)}; {fix}")
        row = dict(zip(cols, cells))
        key = row["key"]
        if key in by_key:
            if by_key[key]["status"] != "failed" and warn is not None:
                warn(f"{path}: run {key} is recorded on lines {line_of[key]} and {start}; "
                     f"line {start} counts")
            del by_key[key]               # the last row counts, in its place
        by_key[key], line_of[key] = row, start
    return cols, list(by_key.values())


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


class Records:
    """Each finished run's whole record, one file a run: ``folder/KEY.npz`` holds the record
    as JSON (``__record__``) and its numpy arrays beside it (bit for bit), written to a
    temporary file and renamed, so a file is either whole or absent."""

    def __init__(self, folder):
        self.folder = Path(folder)

    def path(self, key: str) -> Path:
        return self.folder / f"{key}.npz"

    def save(self, key: str, record: dict) -> None:
        import numpy as np
        arrays: Dict[str, object] = {}

        def encode(v):
            if isinstance(v, np.ndarray):
                name = f"a{len(arrays)}"
                arrays[name] = v
                return {"__array__": name}
            if isinstance(v, dict):
                return {str(k): encode(x) for k, x in v.items()}
            if isinstance(v, (list, tuple)):
                return [encode(x) for x in v]
            if isinstance(v, np.generic):
                return v.item()
            return v

        doc = json.dumps(encode(record)).encode()
        self.folder.mkdir(parents=True, exist_ok=True)
        path = self.path(key)
        tmp = path.with_name(path.name + ".tmp")
        with open(tmp, "wb") as fh:
            np.savez(fh, __record__=np.frombuffer(doc, dtype=np.uint8), **arrays)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)

    def load(self, key: str) -> Optional[dict]:
        """The record of ``key``; None when its file is missing or unreadable."""
        import zipfile
        import numpy as np
        try:
            with np.load(self.path(key), allow_pickle=False) as z:
                doc = json.loads(z["__record__"].tobytes().decode())
                arrays = {n: z[n] for n in z.files if n != "__record__"}
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
            return None

        def decode(v):
            if isinstance(v, dict):
                if set(v) == {"__array__"}:
                    return arrays[v["__array__"]]
                return {k: decode(x) for k, x in v.items()}
            if isinstance(v, list):
                return [decode(x) for x in v]
            return v

        try:
            return decode(doc)
        except KeyError:
            return None


class RunsTable:
    """A batch's runs table: one row a run, appended and flushed (fsync) as each run ends, so
    that a rerun resumes (:meth:`resume`: the runs already there, by key).

    ``parameters``: the sweep's columns (:func:`columns_for`); or ``columns``, a study's own
    (``key``, ``status``, ``message`` first). With ``records`` (a folder), each row's whole
    record is kept there (:class:`Records`), written before its row."""

    def __init__(self, path, parameters: Sequence[str] = (), columns: Sequence[str] = (),
                 records=None, what: str = "a sweep"):
        self.path = Path(path)
        self.parameters = list(parameters)
        self.columns = list(columns) if columns else columns_for(parameters)
        self.records = Records(records) if records is not None else None
        self.what = what
        self.reused = 0        # runs taken from the table by resume()
        self.appended = 0      # rows written by this process
        self._fh = None
        self._writer = None

    @property
    def kept(self) -> int:
        """The finished runs the table holds for this study: reused and written now."""
        return self.reused + self.appended

    def existing(self, warn=None) -> Tuple[List[str], List[dict]]:
        return read_runs(self.path, self.columns[:2], self.what, warn)

    def resume(self, keys: Sequence[str], warn=None) -> Dict[str, dict]:
        """The records of ``keys`` the table already holds, by key: the rows with status ok
        whose record is readable (a failed run is run again; a row whose record is missing,
        with a word, too). A table with other columns is refused."""
        cols, rows = self.existing(warn)
        if cols and cols != self.columns:
            raise _refuse(f"{self.path} was written by another version of {self.what} (its "
                          "columns differ); move it away, or give another --out")
        last = {r["key"]: r for r in rows}
        done: Dict[str, dict] = {}
        for key in keys:
            row = last.get(key)
            if row is None or row["status"] != "ok":
                continue
            record = self.records.load(key) if self.records is not None else row
            if record is None:
                if warn is not None:
                    warn(f"{self.path}: the record of run {key} "
                         f"({self.records.path(key)}) is missing or unreadable; it is run "
                         "again")
                continue
            done[key] = record
        self.reused += len(done)
        return done

    def __enter__(self) -> "RunsTable":
        if self._fh is not None:
            return self
        new_file = not self.path.exists() or self.path.stat().st_size == 0
        self._fh = open(self.path, "a", newline="")
        self._writer = csv.DictWriter(self._fh, fieldnames=self.columns)
        if new_file:
            self._writer.writeheader()
            self._fh.flush()
        return self

    def append(self, run: Run, res: dict, record: Optional[dict] = None) -> dict:
        return self.append_row(table_row(run, res, self.columns), record)

    def append_row(self, row: dict, record: Optional[dict] = None) -> dict:
        """Write one row (``record`` first, when the table keeps records), flushed; a signal
        acts after it (:func:`cosim.studies.stopping.held`)."""
        from cosim.studies import stopping
        row = {c: _cell(row.get(c, "")) for c in self.columns}
        with stopping.held():
            try:
                if record is not None and self.records is not None:
                    self.records.save(row["key"], record)
                self._writer.writerow(row)
                self._fh.flush()
                os.fsync(self._fh.fileno())
            except OSError as err:
                failed = CosimError(f"writing run {row['key']} into {self.path} failed "
                                    f"({err.strerror or err}); the finished runs before it "
                                    f"({self.kept}) are kept there: free space and rerun the "
                                    "same command to resume")
                failed.exit_status = 1
                raise failed from None
            self.appended += 1
        return row

    def __exit__(self, *exc) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None


# ============================================================================ studies
class StudyFailed(CosimError):
    """Every run of a study failed, for one reason (exit 1): nothing to report."""

    exit_status = 1


def run_records(executor, fn, items: Sequence[object], keys: Sequence[str], table: RunsTable,
                row_for: Callable[[int, dict], dict], on_error=None, shared=None, warn=None,
                say=None, progress: bool | None = False, desc: str = "runs") -> List[dict]:
    """Every item's record, in order: those ``table`` holds already (:meth:`RunsTable.resume`)
    reused (``say`` gets a line with how many), the others run as ``fn(item, shared)`` on the
    executor with a progress bar, each written as it ends (its row ``row_for(index, record)``
    with the record, :meth:`RunsTable.append_row`); then all read back from the records
    (what the study's report is written from)."""
    if len(set(keys)) != len(keys):
        raise ValueError("two runs of the study have the same key")
    from cosim.studies import stopping
    stopping.track(table)
    done = table.resume(keys, warn)
    todo = [i for i, k in enumerate(keys) if k not in done]
    if done and say is not None:
        say(f"{desc}: {len(done)} of {len(keys)} runs reused from {table.path}, "
            f"{len(todo)} to run")
    if todo:
        bar = progress_bar(len(todo), desc, progress)
        try:
            with table:
                for j, res in map_tasks(executor, fn, [items[i] for i in todo], shared,
                                        on_error, bar):
                    i = todo[j]
                    table.append_row(dict(row_for(i, res), key=keys[i]), res)
        finally:
            if bar is not None:
                bar.close()
    out = []
    for k in keys:
        record = table.records.load(k)
        if record is None:
            raise OSError(f"cannot read back the record of run {k} ({table.records.path(k)})")
        out.append(record)
    return out


def common_failure(statuses: Sequence[Tuple[str, str]]) -> Optional[str]:
    """The one message when every ``(status, message)`` is a failure with the same message."""
    if statuses and all(s == "failed" for s, _ in statuses) and len({m for _, m in statuses}) == 1:
        return statuses[0][1]
    return None
