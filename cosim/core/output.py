"""What a run writes: ``results.csv``, ``metrics.json`` and the plots (docs/MODEL.md section 4).

* ``results.csv``: ``time``, then ``<instance>.<variable>`` for every output of every
  instance, one row per communication point from start to stop (both included; on a failure,
  the rows completed before it). Numbers in ``%.17g``, which reads back bit for bit. The
  command line streams it (:class:`ResultWriter`, the same bytes), or ``results.parquet``
  (float64 columns, zstd), optionally every k-th row; :func:`read_results` reads either.
* ``metrics.json`` (written atomically; ``ended``: done, failed, time-limit or
  interrupted): what the observers of the rows tell (a system on top of the core adds its
  figures so, e.g. :mod:`cosim.exo.tracking`; streamed runs: over every row, also the rows
  an ``--output-interval`` leaves out); ``steps``, ``wall_time_s`` (the stepping loop),
  ``real_time_factor`` (simulated time / wall_time_s), ``exchange_loop`` (``compiled``:
  cosim/core/exchange.c, ``compiled, GIL released`` with an FMU that is not a pythonfmu FMU, or
  ``python``: the fallback) and the settings of the run; in real-time mode ``lateness_ms``,
  ``overruns`` and ``scheduling`` (policy, priority, CPUs, memory locked, as the kernel
  reported them while stepping; what was requested and refused: cosim/core/rtsched.py);
  ``events`` and ``faults`` (cosim/core/manipulators.py: what was asked, the communication
  point it acted at, whether the run got there).
* ``plots.png``: drawn by the system's own plot (:func:`write_all`'s ``plot``); the helpers
  here: a line of more than 4000 samples drawn as its min/max envelope, marks of events,
  faults and trips.
"""
from __future__ import annotations

import contextlib
import errno
import io
import json
import math
import os
from pathlib import Path
from typing import Dict

import numpy as np

from .result import RunResult

__all__ = ["rms", "metrics", "write_results", "write_metrics", "write_all", "RunningStats",
           "ResultWriter", "read_results", "envelope", "mark_axes"]


def rms(x: np.ndarray) -> float:
    """Eq. 16 of the paper: ``sqrt(mean(x^2))`` over all samples."""
    x = np.asarray(x, dtype=float)
    return float(np.sqrt(np.mean(x * x))) if x.size else math.nan


def ended(result: RunResult) -> str:
    """How a run ended: done, failed (an FMU), time-limit or interrupted (a signal)."""
    from .errors import Interrupted, TimeLimitExceeded
    f = result.failure
    return ("done" if f is None else "time-limit" if isinstance(f, TimeLimitExceeded) else
            "interrupted" if isinstance(f, Interrupted) else "failed")


def metrics(result: RunResult, stats: "RunningStats | None" = None,
            observers=()) -> Dict[str, object]:
    """The metrics of one run (what its observers tell, timing, settings, failure if any);
    from ``stats`` (a :class:`RunningStats` over the streamed rows, with its observers) when
    the rows were streamed, else from the result's rows (and ``observers`` told them)."""
    m: Dict[str, object] = {}
    if stats is None and observers:
        for o in observers:
            o.update(result.data)
            m.update(o.metrics())
    if stats is not None:
        m.update(stats.metrics())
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
        status = getattr(f, "status", None)     # a refusal (FMUFileError, ...) has none
        m["failure"] = dict(instance=getattr(f, "instance", None),
                            function=getattr(f, "function", None),
                            status=getattr(f, "STATUS", {}).get(status, status),
                            time=getattr(f, "time", None), message=getattr(f, "logged", ""),
                            text=str(f))
    warnings = [f"{inst}: {text}" for inst, msgs in result.messages.items()
                for status, _, text in msgs if status == 1]
    if warnings:
        m["warnings"] = warnings
    return m


def write_results(result: RunResult, path: Path) -> Path:
    """results.csv: the recorded columns (``result.recorded``; all when empty)."""
    path = Path(path)
    names, data = list(result.columns), result.data
    recorded = list(getattr(result, "recorded", None) or names)   # any object with rows
    if recorded != names:
        data = data[:, [names.index(c) for c in recorded]]
        names = recorded
    np.savetxt(path, data, fmt="%.17g", delimiter=",", header=",".join(names),
               comments="")
    return path


def _json_default(x):
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def strict_json(m: Dict[str, object]) -> Dict[str, object]:
    """``m`` with every non-finite number (NaN, inf) replaced by null, so that any JSON
    parser reads it; what each null stood for is listed under ``"not_finite"`` (e.g.
    ``{"rms.y": "nan"}``: a run without rows has no RMS)."""
    found: Dict[str, str] = {}

    def clean(x, where):
        if isinstance(x, (np.floating, np.integer)):
            x = x.item()
        if isinstance(x, float) and not math.isfinite(x):
            found[where] = repr(x)
            return None
        if isinstance(x, dict):
            return {k: clean(v, f"{where}.{k}" if where else str(k)) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [clean(v, f"{where}[{i}]") for i, v in enumerate(x)]
        return x

    out = clean(dict(m), "")
    if found:
        out["not_finite"] = found
    return out


def write_metrics(m: Dict[str, object], path: Path) -> Path:
    """Atomically: a reader sees the old file or the whole new one, never a part. Strict
    JSON (:func:`strict_json`). When the disk is full, the file is written over the running
    marker instead (cosim.core.outdir.mark_running: space kept for it), if it fits there;
    else OSError."""
    path = Path(path)
    data = (json.dumps(strict_json(m), indent=2, default=_json_default, allow_nan=False)
            + "\n").encode()
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as err:
        if err.errno not in (errno.ENOSPC, errno.EDQUOT):
            raise
        tmp.unlink(missing_ok=True)
        _write_in_place(path, data, err)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def _write_in_place(path: Path, data: bytes, err: OSError) -> None:
    """Over the blocks of an existing, large enough file (no new space needed)."""
    try:
        size = path.stat().st_size
    except OSError:
        raise err from None
    if size < len(data):
        raise err
    fd = os.open(path, os.O_WRONLY)
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        _write_all(fd, data)
        os.ftruncate(fd, len(data))
        os.fsync(fd)
    finally:
        os.close(fd)


# ============================================================================ streaming
#: output formats: results.csv (text, %.17g) or results.parquet (Apache Parquet, float64,
#: zstd; through pyarrow)
FORMATS = ("csv", "parquet")

#: the units of a results file's columns, beside it (``exo-cosim plot`` reads it)
UNITS_SIDECAR = "results.units.json"


def write_units(units: Dict[str, str], folder: Path) -> Path:
    """``folder/results.units.json``: ``{"columns": {column: unit}}`` (a results CSV keeps one
    header row of names, as FMPy's and numpy's readers want; the units go beside it)."""
    path = Path(folder) / UNITS_SIDECAR
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps({"columns": units}, indent=1) + "\n")
    os.replace(tmp, path)
    return path


class RunningStats:
    """The rows of a run, counted block by block and told to its observers (``update(block)``,
    ``metrics() -> dict``: what a system on top of the core tells about a run, e.g.
    :class:`cosim.exo.tracking.Tracking`, :class:`cosim.exo.story.Story`); memory does not
    grow with the run."""

    def __init__(self, columns, observers=()):
        self.columns = list(columns)
        self.count = 0
        self.observers = list(observers)

    def update(self, block: np.ndarray) -> None:
        if not len(block):
            return
        self.count += len(block)
        for o in self.observers:
            o.update(block)

    def metrics(self) -> Dict[str, object]:
        m: Dict[str, object] = {}
        for o in self.observers:
            m.update(o.metrics())
        return m


#: the one call that puts bytes of a results file on disk (tests inject a full disk here)
_write = os.write


def _write_all(fd: int, data) -> int:
    """All of ``data`` to ``fd``; on an error, the OSError carries ``written``, the bytes
    that did reach the file."""
    view = memoryview(data).cast("B")
    done = 0
    while done < len(view):
        try:
            n = _write(fd, view[done:])
        except OSError as err:
            err.written = done
            raise
        if n == 0:                       # never: a full disk raises ENOSPC
            err = OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            err.written = done
            raise err
        done += n
    return done


class _Sink:
    """The file object the Parquet writers write to: ``fd`` (None: bytes only counted, or
    kept in :attr:`kept` once that is a bytearray). After :attr:`broken` is set, writes
    are dropped (an abandoned writer's last words)."""

    def __init__(self, fd=None):
        self.fd, self.pos, self.kept, self.broken, self.closed = fd, 0, None, False, False

    def write(self, data):
        n = len(memoryview(data).cast("B"))
        if self.broken:
            return n
        if self.fd is not None:
            _write_all(self.fd, data)
        elif self.kept is not None:
            self.kept += bytes(data)
        self.pos += n
        return n

    def tell(self):
        return self.pos

    def flush(self):
        pass

    def close(self):
        self.closed = True

    def writable(self):
        return True

    def seekable(self):
        return False


class ResultWriter:
    """Rows streamed to ``path`` as they are computed (``writer(block, k0)``, the
    ``sink`` of :meth:`cosim.core.master.Master.run`), every ``every``-th row kept (row k when
    ``k % every == 0``), the statistics of *every* row kept in :attr:`stats`.

    CSV: the header, then ``%.17g`` rows, byte for byte what :func:`write_results` writes,
    each block written straight to the file (no buffer to flush); Parquet: row groups of
    :data:`GROUP_ROWS` rows written as they fill, the footer by :meth:`close` (call it on
    every path: a killed process leaves no footer).

    A write that fails (a full disk) raises its OSError, which is kept in :attr:`failure`;
    the file then holds whole rows only and :attr:`rows_written` counts them: a CSV is cut
    after its last complete line, a Parquet file after its last complete row group and
    given its footer (space for it is kept in a reserve file beside it,
    ``.results.parquet.reserve``, removed by :meth:`close`; :attr:`footer_error` says if it
    could not be written all the same). Later blocks are ignored. Usable from any thread.

    ``recorded``: the columns written (a selection of ``columns``, ``Master.recorded``); the
    statistics and observers see every column all the same."""

    GROUP_ROWS = 65536
    #: reserve for the Parquet footer: a base, and bytes per column and row group
    RESERVE_BASE, RESERVE_PER_CHUNK = 16384, 256

    def __init__(self, path: Path, columns, fmt: str = "csv", every: int = 1, observers=(),
                 recorded=None):
        if fmt not in FORMATS:
            raise ValueError(f"unknown format {fmt!r}")
        columns = list(columns)
        self.stats = RunningStats(columns, observers)
        #: the indices of the recorded columns in the blocks, None: every column
        self._pick = None if recorded is None or list(recorded) == columns else \
            [columns.index(c) for c in recorded]
        if self._pick is not None:
            columns = list(recorded)
        self.path, self.columns, self.format, self.every = Path(path), columns, fmt, every
        self.rows_written = 0
        self.last_time = math.nan
        #: the time of the last row :attr:`rows_written` counts
        self.written_until = self._groups_until = math.nan
        self.failure: OSError | None = None
        self.footer_error: OSError | None = None
        self._pending = []
        self._pending_rows = 0
        self._fd = None
        self._reserve = self._reserve_fd = None
        self._reserved = self._groups = 0
        fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC, 0o644)
        try:
            if fmt == "csv":
                _write_all(fd, (",".join(self.columns) + "\n").encode())
            else:
                import pyarrow as pa
                import pyarrow.parquet as pq
                self._pa = pa
                self._schema = pa.schema([(c, pa.float64()) for c in self.columns])
                self._reserve = self.path.with_name(f".{self.path.name}.reserve")
                self._reserve_fd = os.open(self._reserve, os.O_WRONLY | os.O_CREAT |
                                           os.O_TRUNC | os.O_CLOEXEC, 0o644)
                self._grow_reserve(1)
                self._sink, self._shadow_sink = _Sink(fd), _Sink()
                self._pq = pq.ParquetWriter(self._sink, self._schema, compression="zstd")
                # the same row groups, only counted: its footer is the one of the groups
                # on disk when the disk fills in the middle of the next
                self._shadow = pq.ParquetWriter(self._shadow_sink, self._schema,
                                                compression="zstd")
        except BaseException:
            os.close(fd)
            with contextlib.suppress(OSError):
                self.path.unlink()
            self._drop_reserve()
            raise
        self._fd = fd
        self._size = os.lseek(fd, 0, os.SEEK_CUR)

    def __call__(self, block: np.ndarray, k0: int) -> None:
        if self.failure is not None or self._fd is None:
            return                 # the disk was full: the file keeps its whole rows
        self.stats.update(block)
        if len(block):
            self.last_time = float(block[-1, 0])
        if self._pick is not None:
            block = block[:, self._pick]
        if self.every > 1:
            block = block[(-k0) % self.every::self.every]
        if not len(block):
            return
        if self.format == "csv":
            buf = io.BytesIO()
            np.savetxt(buf, block, fmt="%.17g", delimiter=",")
            data = buf.getvalue()
            try:
                _write_all(self._fd, data)
            except OSError as err:
                done = getattr(err, "written", 0)
                cut = data.rfind(b"\n", 0, done) + 1        # after the last whole line
                whole = data.count(b"\n", 0, cut)
                self.rows_written += whole
                if whole:
                    self.written_until = float(block[whole - 1, 0])
                self._size += cut
                with contextlib.suppress(OSError):
                    os.ftruncate(self._fd, self._size)
                self.failure = err
                raise
            self._size += len(data)
            self.rows_written += len(block)
            self.written_until = float(block[-1, 0])
        else:
            self._pending.append(np.array(block))
            self._pending_rows += len(block)
            self.rows_written += len(block)
            self.written_until = float(block[-1, 0])
            if self._pending_rows >= self.GROUP_ROWS:
                self._write_group()

    # ------------------------------------------------------------------ Parquet
    def _grow_reserve(self, groups: int) -> None:
        want = self.RESERVE_BASE + groups * len(self.columns) * self.RESERVE_PER_CHUNK
        if want > self._reserved:
            _write_all(self._reserve_fd, bytes(want - self._reserved))
            self._reserved = want

    def _drop_reserve(self) -> None:
        if self._reserve_fd is not None:
            os.close(self._reserve_fd)
            self._reserve_fd = None
            with contextlib.suppress(OSError):
                self._reserve.unlink()

    def _write_group(self):
        if not self._pending:
            return
        data = np.concatenate(self._pending)
        self._pending, self._pending_rows = [], 0
        pa = self._pa
        table = pa.Table.from_arrays([pa.array(data[:, i]) for i in range(data.shape[1])],
                                     schema=self._schema)
        try:
            self._grow_reserve(self._groups + 2)   # room for the footer after this group
            self._pq.write_table(table)
        except OSError as err:
            self.rows_written -= len(data)
            self.written_until = self._groups_until
            self.failure = err
            self._end_at_last_group()
            raise
        self._shadow.write_table(table)
        self._groups += 1
        self._groups_until = float(data[-1, 0])

    def _end_at_last_group(self) -> None:
        """The disk is full: cut the file after its last complete row group and write the
        footer of the groups before it (the shadow writer's), in the space of the reserve."""
        self._sink.broken = True
        with contextlib.suppress(Exception):
            self._pq.close()                  # its writes are dropped
        self._pending, self._pending_rows = [], 0
        self._drop_reserve()
        start = self._shadow_sink.pos
        self._shadow_sink.kept = bytearray()
        self._shadow.close()
        try:
            os.ftruncate(self._fd, start)
            os.lseek(self._fd, start, os.SEEK_SET)
            _write_all(self._fd, self._shadow_sink.kept)
        except OSError as err:
            self.footer_error = err
            self.rows_written, self.written_until = 0, math.nan

    def close(self) -> None:
        if self._fd is None:
            return
        try:
            if self.format == "parquet" and self.failure is None:
                try:
                    self._write_group()
                except OSError:
                    pass                      # kept in self.failure: the caller reports it
                if self.failure is None:
                    try:
                        self._pq.close()
                    except OSError as err:    # the footer did not fit: the shadow's, in
                        self.failure = err    # the reserve's space
                        self._end_at_last_group()
        finally:
            if self.format == "parquet":
                self._drop_reserve()
            os.close(self._fd)
            self._fd = None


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


#: how :func:`mark_axes` draws a mark of each kind
MARK_STYLE = {"event": dict(color="tab:green", ls="--"), "fault": dict(color="tab:orange"),
              "trip": dict(color="tab:red", ls="-")}


def mark_axes(axes, marks) -> None:
    """Draw ``marks`` (``{"kind", "start", "stop", "label"}``: timed events, fault windows, a
    trip) on every axis: a line at the start, a shaded window to the stop; each labelled once
    (on the first axis' legend)."""
    for i, ax in enumerate(axes):
        lo, hi = ax.get_xlim()
        for mk in marks:
            style = MARK_STYLE.get(mk["kind"], dict(color="grey"))
            label = mk["label"] if i == 0 else None
            stop = mk.get("stop")
            if stop is None and mk["kind"] == "fault":    # a fault to the end of the run
                stop = hi
            if stop is not None and stop > mk["start"]:
                ax.axvspan(mk["start"], stop, alpha=0.12, color=style["color"], label=label)
            else:
                ax.axvline(mk["start"], lw=1.0, alpha=0.8, label=label, **style)
        ax.set_xlim(lo, hi)


def write_all(result: RunResult, out_dir: Path, m: Dict[str, object] | None = None,
              plot=None) -> dict:
    """Write results.csv, metrics.json (``m``, or the run's :func:`metrics`) and, with
    ``plot`` (``plot(result, path)``, the system's own figure) and more than one row,
    plots.png into ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    files = {"results": write_results(result, out_dir / "results.csv")}
    m = metrics(result) if m is None else m
    files["metrics"] = write_metrics(m, out_dir / "metrics.json")
    if plot is not None and len(result.data) > 1:
        files["plots"] = plot(result, out_dir / "plots.png")
    return dict(files=files, metrics=m)
