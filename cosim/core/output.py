"""What a run writes: ``results.csv``, ``metrics.json`` and the plots (docs/MODEL.md section 4).

* ``results.csv``: ``time``, then ``<instance>.<variable>`` for every output of every
  instance, one row per communication point from start to stop (both included; on a failure,
  the rows completed before it). Numbers in ``%.17g``, which reads back bit for bit. The
  command line streams it (:class:`ResultWriter`, the same bytes), or ``results.parquet``
  (float64 columns, zstd), optionally every k-th row; :func:`read_results` reads either.
* ``metrics.json`` (written atomically; ``ended``: done, failed, time-limit or
  interrupted): Eq. 16 over all rows (streamed runs: compensated running sums over every
  row, also the rows an ``--output-interval`` leaves out),
  ``RMS = sqrt(mean((q_H - q_M)^2))`` per joint
  [rad] and the same of ``T_HM`` [N.m]; ``steps``, ``wall_time_s`` (the stepping loop),
  ``real_time_factor`` (simulated time / wall_time_s), ``exchange_loop`` (``compiled``:
  cosim/core/exchange.c, ``compiled, GIL released`` with an FMU that is not a pythonfmu FMU, or
  ``python``: the fallback) and the settings of the run; in real-time mode ``lateness_ms``,
  ``overruns`` and ``scheduling`` (policy, priority, CPUs, memory locked, as the kernel
  reported them while stepping; what was requested and refused: cosim/core/rtsched.py);
  ``events`` and ``faults`` (cosim/core/manipulators.py: what was asked, the communication
  point it acted at, whether the run got there).
* ``plots.png``: tracking (q_H and q_M), position error q_H - q_M and interaction torque
  T_HM over time, shoulder and elbow, as in the paper's Figs. 7-12 (matplotlib, Agg; a line
  of more than 4000 samples is drawn as its min/max envelope).
"""
from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Dict

import numpy as np

from .master import RunResult

__all__ = ["JOINTS", "rms", "metrics", "write_results", "write_metrics", "plot_run", "write_all"]

JOINTS = ("shoulder", "elbow")


def rms(x: np.ndarray) -> float:
    """Eq. 16 of the paper: ``sqrt(mean(x^2))`` over all samples."""
    x = np.asarray(x, dtype=float)
    return float(np.sqrt(np.mean(x * x))) if x.size else math.nan


def position_error(result: RunResult, joint: str) -> np.ndarray:
    return result[f"human.{joint}.qH"] - result[f"plant.{joint}.qM"]


def ended(result: RunResult) -> str:
    """How a run ended: done, failed (an FMU), time-limit or interrupted (a signal)."""
    from .errors import Interrupted, TimeLimitExceeded
    f = result.failure
    return ("done" if f is None else "time-limit" if isinstance(f, TimeLimitExceeded) else
            "interrupted" if isinstance(f, Interrupted) else "failed")


def metrics(result: RunResult, stats: "RunningStats | None" = None) -> Dict[str, object]:
    """The metrics of one run (Eq. 16 per joint, timing, settings, failure if any); from
    ``stats`` (a :class:`RunningStats` over the streamed rows) when the rows were streamed."""
    m: Dict[str, object] = {}
    cols = set(result.columns)
    if stats is not None:
        m.update(stats.metrics())
    elif all(f"human.{j}.qH" in cols and f"plant.{j}.qM" in cols for j in JOINTS):
        m["rms_position_error"] = {j: rms(position_error(result, j)) for j in JOINTS}
        m["max_abs_position_error"] = {j: float(np.max(np.abs(position_error(result, j))))
                                       if len(result.data) else math.nan for j in JOINTS}
    if stats is None and all(f"plant.{j}.THM" in cols for j in JOINTS):
        m["rms_interaction_torque"] = {j: rms(result[f"plant.{j}.THM"]) for j in JOINTS}
        m["max_abs_interaction_torque"] = {
            j: float(np.max(np.abs(result[f"plant.{j}.THM"]))) if len(result.data) else math.nan
            for j in JOINTS}
    exp = result.experiment
    m.update(
        status="ok" if result.failure is None else "failed",
        ended=ended(result),
        steps=result.steps,
        rows=int(len(result.data)) if stats is None else int(stats.count),
        wall_time_s=result.wall_time_s,
        real_time_factor=result.real_time_factor,
        exchange_loop=result.exchange,
        init_time_s=result.init_time_s,
        algorithm=exp.algorithm,
        start_time=exp.start_time,
        stop_time=exp.stop_time,
        communication_step_size=exp.step,
        parameters={f"{i}.{k}": v for i, vals in result.parameters.items()
                    for k, v in vals.items()},
        sources=result.sources,
        events=result.events,
        faults=result.faults,
    )
    if result.realtime is not None:
        late_ms = np.asarray(result.lateness) * 1e3
        m["realtime_factor_target"] = result.realtime
        m["lateness_ms"] = (dict(median=float(np.median(late_ms)),
                                 p99=float(np.percentile(late_ms, 99)),
                                 max=float(np.max(late_ms))) if len(late_ms) else
                            dict(median=math.nan, p99=math.nan, max=math.nan))
        m["overruns"] = int(result.overruns)
        if result.scheduling is not None:   # what the stepping loop really had (rtsched)
            m["scheduling"] = result.scheduling
    if result.continued:                  # instances the run went on without (fail_safe)
        m["continued"] = result.continued
    if result.failure is not None:
        f = result.failure
        m["failure"] = dict(instance=f.instance, function=f.function,
                            status=f.STATUS.get(f.status, f.status), time=f.time,
                            message=f.logged, text=str(f))
    warnings = [f"{inst}: {text}" for inst, msgs in result.messages.items()
                for status, _, text in msgs if status == 1]
    if warnings:
        m["warnings"] = warnings
    return m


def write_results(result: RunResult, path: Path) -> Path:
    path = Path(path)
    np.savetxt(path, result.data, fmt="%.17g", delimiter=",", header=",".join(result.columns),
               comments="")
    return path


def _json_default(x):
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def write_metrics(m: Dict[str, object], path: Path) -> Path:
    """Atomically: a reader sees the old file or the whole new one, never a part."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "w") as fh:
            fh.write(json.dumps(m, indent=2, default=_json_default, allow_nan=True) + "\n")
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


# ============================================================================ streaming
#: output formats: results.csv (text, %.17g) or results.parquet (Apache Parquet, float64,
#: zstd; through pyarrow)
FORMATS = ("csv", "parquet")


class RunningStats:
    """Eq. 16 and the largest magnitudes of q_H - q_M and T_HM per joint over every row,
    accumulated block by block (compensated sums: memory does not grow with the run)."""

    def __init__(self, columns):
        cols = list(columns)
        self.count = 0
        self._pos = self._trq = None
        if all(f"human.{j}.qH" in cols and f"plant.{j}.qM" in cols for j in JOINTS):
            self._pos = {j: (cols.index(f"human.{j}.qH"), cols.index(f"plant.{j}.qM"))
                         for j in JOINTS}
        if all(f"plant.{j}.THM" in cols for j in JOINTS):
            self._trq = {j: cols.index(f"plant.{j}.THM") for j in JOINTS}
        self._sum = {}          # name -> [sum, compensation]
        self._max = {}

    def _add(self, name, x):
        ss = float(np.dot(x, x))
        acc = self._sum.setdefault(name, [0.0, 0.0])
        t = acc[0] + ss                       # Neumaier's compensated summation
        acc[1] += (acc[0] - t) + ss if abs(acc[0]) >= abs(ss) else (ss - t) + acc[0]
        acc[0] = t
        m = float(np.max(np.abs(x)))
        self._max[name] = max(self._max.get(name, m), m)

    def update(self, block: np.ndarray) -> None:
        if not len(block):
            return
        self.count += len(block)
        if self._pos:
            for j, (a, b) in self._pos.items():
                self._add(("pos", j), block[:, a] - block[:, b])
        if self._trq:
            for j, c in self._trq.items():
                self._add(("trq", j), block[:, c])

    def metrics(self) -> Dict[str, object]:
        m: Dict[str, object] = {}
        for kind, rms_key, max_key, have in (
                ("pos", "rms_position_error", "max_abs_position_error", self._pos),
                ("trq", "rms_interaction_torque", "max_abs_interaction_torque", self._trq)):
            if not have:
                continue
            if self.count:
                m[rms_key] = {j: math.sqrt(sum(self._sum[(kind, j)]) / self.count)
                              for j in JOINTS}
                m[max_key] = {j: self._max[(kind, j)] for j in JOINTS}
            else:
                m[rms_key] = {j: math.nan for j in JOINTS}
                m[max_key] = {j: math.nan for j in JOINTS}
        return m


class ResultWriter:
    """Rows streamed to ``path`` as they are computed (``writer(block, k0)``, the
    ``sink`` of :meth:`cosim.core.master.Master.run`), every ``every``-th row kept (row k when
    ``k % every == 0``), the statistics of *every* row kept in :attr:`stats`.

    CSV: the header, then ``%.17g`` rows, byte for byte what :func:`write_results` writes,
    flushed after each block; Parquet: row groups of :data:`GROUP_ROWS` rows, the footer
    written by :meth:`close` (call it on every path: a killed process leaves no footer)."""

    GROUP_ROWS = 65536

    def __init__(self, path: Path, columns, fmt: str = "csv", every: int = 1):
        if fmt not in FORMATS:
            raise ValueError(f"unknown format {fmt!r}")
        self.path, self.columns, self.format, self.every = Path(path), list(columns), fmt, every
        self.stats = RunningStats(self.columns)
        self.rows_written = 0
        self.last_time = math.nan
        self._pending = []
        self._pending_rows = 0
        if fmt == "csv":
            self._fh = open(self.path, "w")
            self._fh.write(",".join(self.columns) + "\n")
            self._fh.flush()
        else:
            import pyarrow as pa
            import pyarrow.parquet as pq
            self._pa = pa
            self._schema = pa.schema([(c, pa.float64()) for c in self.columns])
            self._fh = pq.ParquetWriter(str(self.path), self._schema, compression="zstd")

    def __call__(self, block: np.ndarray, k0: int) -> None:
        self.stats.update(block)
        if len(block):
            self.last_time = float(block[-1, 0])
        if self.every > 1:
            block = block[(-k0) % self.every::self.every]
        if not len(block):
            return
        self.rows_written += len(block)
        if self.format == "csv":
            np.savetxt(self._fh, block, fmt="%.17g", delimiter=",")
            self._fh.flush()
        else:
            self._pending.append(np.array(block))
            self._pending_rows += len(block)
            if self._pending_rows >= self.GROUP_ROWS:
                self._write_group()

    def _write_group(self):
        if not self._pending:
            return
        data = np.concatenate(self._pending)
        self._pending, self._pending_rows = [], 0
        pa = self._pa
        self._fh.write_table(pa.Table.from_arrays([pa.array(data[:, i]) for i in
                                                   range(data.shape[1])], schema=self._schema))

    def close(self) -> None:
        if self._fh is None:
            return
        try:
            if self.format == "parquet":
                self._write_group()
        finally:
            self._fh.close()
            self._fh = None


def read_results(path: Path, columns=None):
    """``(columns, data)`` of a results.csv or results.parquet (by the extension), only
    ``columns`` when given (the others are not read)."""
    path = Path(path)
    if path.suffix == ".parquet":
        import pyarrow.parquet as pq
        table = pq.read_table(str(path), columns=list(columns) if columns else None)
        names = list(table.column_names)
        data = (np.column_stack([table.column(c).to_numpy() for c in names])
                if table.num_rows else np.zeros((0, len(names))))
        return names, data
    with open(path, encoding="utf-8-sig") as fh:
        header = fh.readline().strip().split(",")
    names = list(columns) if columns else header
    idx = [header.index(c) for c in names]
    data = np.loadtxt(path, delimiter=",", skiprows=1, usecols=idx, ndmin=2)
    if data.size == 0:
        data = np.zeros((0, len(names)))
    return names, data


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


#: lines longer than this are drawn from their min/max per bucket (see :func:`envelope`)
MAX_PLOT_POINTS = 4000


def envelope(t: np.ndarray, y: np.ndarray, max_points: int = MAX_PLOT_POINTS):
    """``(t, y)`` reduced to at most ~``max_points`` points that keep the extremes: per bucket
    of ``k`` samples its minimum and maximum, in time order. A 1200-pixel-wide figure cannot
    show more; the drawn envelope is the exact one, and results.csv keeps every row."""
    n = len(y)
    if n <= max_points:
        return t, y
    k = int(math.ceil(n / (max_points / 2)))
    m = n // k * k
    tb, yb = t[:m].reshape(-1, k), y[:m].reshape(-1, k)
    rows = np.arange(len(yb))
    imin, imax = yb.argmin(axis=1), yb.argmax(axis=1)
    first, second = np.minimum(imin, imax), np.maximum(imin, imax)
    tt = np.column_stack([tb[rows, first], tb[rows, second]]).ravel()
    yy = np.column_stack([yb[rows, first], yb[rows, second]]).ravel()
    return np.concatenate([tt, t[m:]]), np.concatenate([yy, y[m:]])


def plot_runs(runs: Dict[str, RunResult], path: Path, title: str = "") -> Path:
    """Tracking, position error and interaction torque (rows) for shoulder and elbow
    (columns), one line per run in ``runs`` (label -> result), as in the paper's Figs. 7-12."""
    plt = _pyplot()
    fig, axes = plt.subplots(3, 2, figsize=(11, 8.5), sharex=True)
    styles = ["-", "--", "-.", ":"]
    first = next(iter(runs.values()))
    for c, joint in enumerate(JOINTS):
        ax = axes[0, c]
        ax.plot(*envelope(first.time, first[f"human.{joint}.qH"]), color="k", lw=1.0,
                label="human q_H")
        for k, (label, r) in enumerate(runs.items()):
            ax.plot(*envelope(r.time, r[f"plant.{joint}.qM"]), ls=styles[k % 4], lw=1.0,
                    label=f"exoskeleton q_M ({label})")
            axes[1, c].plot(*envelope(r.time, position_error(r, joint)), ls=styles[k % 4],
                            lw=1.0, label=label)
            axes[2, c].plot(*envelope(r.time, r[f"plant.{joint}.THM"]), ls=styles[k % 4],
                            lw=1.0, label=label)
        ax.set_title(f"{joint}")
        axes[0, c].set_ylabel("angle [rad]")
        axes[1, c].set_ylabel("q_H − q_M [rad]")
        axes[2, c].set_ylabel("T_HM [N·m]")
        axes[2, c].set_xlabel("time [s]")
        for ax in axes[:, c]:
            ax.grid(True, lw=0.3)
        axes[0, c].legend(fontsize=7, loc="best")
        axes[1, c].legend(fontsize=7, loc="best")
    if title:
        fig.suptitle(title, fontsize=10)
    # fixed margins: tight_layout costs as much as drawing the lines
    fig.subplots_adjust(left=0.07, right=0.985, bottom=0.065, top=0.93, wspace=0.2, hspace=0.12)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def plot_run(result: RunResult, path: Path, title: str = "") -> Path:
    return plot_runs({result.experiment.algorithm: result}, path, title)


def write_all(result: RunResult, out_dir: Path, plot: bool = True, title: str = "") -> dict:
    """Write results.csv, metrics.json and (with ``plot``) plots.png into ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    files = {"results": write_results(result, out_dir / "results.csv")}
    m = metrics(result)
    files["metrics"] = write_metrics(m, out_dir / "metrics.json")
    if plot and len(result.data) > 1 and "rms_position_error" in m:
        files["plots"] = plot_run(result, out_dir / "plots.png", title)
    return dict(files=files, metrics=m)
