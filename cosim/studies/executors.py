"""Where the runs of a sweep or a tuning batch execute: a local process pool (default), a
Dask distributed cluster (``--scheduler tcp://HOST:PORT``), or this process (``--workers 0``).

Every executor has one method that matters, :meth:`Executor.map`: run ``fn(item, shared)``
for every item and yield ``(index, result)`` as the results arrive (any order). ``shared`` is
one blob every call needs (the SSP archive): a Dask cluster gets it once per worker
(``Client.scatter(..., broadcast=True)``), the local pool reads the files itself.

**A worker that dies** (killed, out of memory, a crash inside an FMU):

* local pool: ``concurrent.futures.ProcessPoolExecutor`` breaks (``BrokenProcessPool``) and
  every run in flight is lost. The pool is recreated and the lost runs are resubmitted first;
  a run lost twice is then run alone (so a run that crashes its worker is told apart from
  the runs that happened to share the pool with it), and a run lost
  :attr:`LocalExecutor.max_attempts` times is recorded as failed, the sweep goes on;
* Dask: the scheduler reschedules the tasks of a dead worker by itself (up to its
  ``distributed.scheduler.allowed-failures``, then ``KilledWorker``, recorded as failed).

**A run that hangs** (an FMU call that never returns): with ``run_timeout`` the local pool
arms a watchdog in the worker for each run (``faulthandler.dump_traceback_later(...,
exit=True)``, a C thread that needs no GIL) at the run's limit plus a grace; it writes the
worker's Python stack to a file and ends the worker. The run is then recorded as failed with
the frame it was stuck in, and not retried; so is a run that had been running longer than
its limit when another one's watchdog ended the pool. The runs that merely shared the pool
are retried (a run still queued, never started, is not counted as lost). The master's own
limit (``task["time_limit"]``, counted from the task's start) stops a run that is merely slow
between two chunks of steps, before the watchdog fires. On Dask and in this process
(``--workers 0``) only the master's limit applies: a call that never returns hangs there.

Worker processes keep their FMU instances between runs (:mod:`cosim.studies.reuse`): one worker
thread per process (``dask worker --nthreads 1``), since the instances of one process are
used by one run at a time.
"""
from __future__ import annotations

import functools
import os
import re
import shutil
import tempfile
import time as _time
import uuid
from collections import deque
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from multiprocessing import get_context
from pathlib import Path
from typing import Callable, Iterator, List, Optional, Tuple

from cosim.core.errors import CosimError

__all__ = ["ExecutorError", "Executor", "InlineExecutor", "LocalExecutor", "DaskExecutor",
           "make_executor", "SCHEDULER_RE"]

#: what --scheduler accepts: a Dask scheduler address with its protocol
SCHEDULER_RE = re.compile(r"^(tcp|tls)://(\[[0-9a-fA-F:]+\]|[A-Za-z0-9_.-]+):(\d{1,5})$")

ErrorFn = Callable[[object, str], dict]


def forget_wakeup(manager) -> None:
    """Take a stopped pool's manager thread out of the exit-time wake-ups of
    ``concurrent.futures``: CPython 3.11 wakes every pool's manager when the interpreter exits
    without the pool's lock, and a manager still closing its wake-up pipe then (a pool
    terminated under load) makes that write fail with EBADF: a traceback after the command's
    last line. The thread itself is still joined at exit, as every non-daemon thread is; its
    workers are already gone, so it ends without the wake-up."""
    from concurrent.futures import process
    process._threads_wakeups.pop(manager, None)

class ExecutorError(CosimError, ConnectionError):
    """The executor cannot be used: a bad or unreachable scheduler, no workers, no dask."""


def _ignore_sigint() -> None:
    """Worker initializer: Ctrl-C stops the sweep in the main process, which then lets the
    runs in flight finish (a worker killed by it would only print a traceback)."""
    import signal
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _ping(delay: float = 0.0) -> int:
    """Started in each local worker before timing: imports the run module, returns the pid."""
    import os
    from . import reuse  # noqa: F401  (the import is the warm-up)
    _time.sleep(delay)
    return os.getpid()


def _guarded(fn, item, shared, limit: float, dump: str):
    """In a worker: ``fn(item, shared)`` under a watchdog that, after ``limit`` seconds,
    writes every thread's Python stack to ``dump`` and ends the process (status 1). The file
    starts with the wall-clock time the run started (the pool tells a run that was stuck
    apart from one that only went down with the pool by it)."""
    import faulthandler
    with open(dump, "w") as fh:
        fh.write(f"started {_time.time()!r}\n")
        fh.flush()
        faulthandler.dump_traceback_later(limit, exit=True, file=fh)
        try:
            return fn(item, shared)
        finally:
            faulthandler.cancel_dump_traceback_later()
            fh.close()
            os.remove(dump)


def hang_frame(dump_text: str) -> str:
    """The innermost frame of a faulthandler dump: ``file.py:LINE in function``."""
    for line in dump_text.splitlines():
        line = line.strip()
        m = re.match(r'File "(.+)", line (\d+) in (\S+)', line)
        if m:
            return f"{os.path.basename(m.group(1))}:{m.group(2)} in {m.group(3)}"
    return "an unknown place (no Python frame in the dump)"


class Executor:
    """Base: ``map``, ``close``, a context manager. ``restarts`` counts pool recreations."""

    name = "executor"
    #: True when ``shared`` must be sent (the workers may not see this machine's files)
    ships_data = False

    def __init__(self):
        self.n_workers = 1
        self.restarts = 0
        self.lost_runs = 0

    def map(self, fn, items: List[object], shared=None,
            on_error: Optional[ErrorFn] = None) -> Iterator[Tuple[int, dict]]:
        raise NotImplementedError

    def warm_up(self) -> None:
        """Start the workers (so a benchmark does not time process start-up)."""

    def describe(self) -> str:
        return self.name

    def close(self, abort: bool = False) -> None:
        """Release the workers: after the runs in flight, or at once (``abort``: the batch
        stopped on an exception or a signal)."""

    def __enter__(self):
        return self

    def __exit__(self, exc_type, *exc):
        self.close(abort=exc_type is not None)


def _error(on_error, item, message) -> dict:
    if on_error is None:
        raise RuntimeError(message)
    return on_error(item, message)


class InlineExecutor(Executor):
    """Everything in this process, one item after the other (debugging, tests)."""

    name = "inline"

    def map(self, fn, items, shared=None, on_error=None):
        from cosim.studies import stopping
        for k, item in enumerate(items):
            stopping.check()
            with stopping.held(raise_after=False):   # a signal acts after the run
                try:
                    res = fn(item, shared)
                except Exception as err:   # noqa: BLE001 - recorded, the batch goes on
                    res = _error(on_error, item, f"{type(err).__name__}: {err}")
            yield k, res

    def describe(self):
        return "this process (--workers 0)"


class LocalExecutor(Executor):
    """A pool of ``n_workers`` spawned processes that survives the death of a worker."""

    name = "local"
    #: a run lost with its worker this many times is recorded as failed
    max_attempts = 3
    #: runs queued beyond one per worker, so that no worker waits for the main process
    #: (writing runs.csv) between two runs
    prefetch = 1

    def __init__(self, n_workers: int = 2, run_timeout: Optional[float] = None):
        super().__init__()
        if n_workers < 1:
            raise ExecutorError(f"--workers {n_workers}: give 1 or more worker processes "
                                "(0 runs everything in this process)")
        self.n_workers = int(n_workers)
        self._pool: Optional[ProcessPoolExecutor] = None
        #: wall-clock seconds a run may take; its worker is stopped after a grace beyond it
        self.run_timeout = run_timeout
        self._dumps: Optional[str] = None       # folder of the watchdogs' stack dumps

    def watchdog_after(self) -> Optional[float]:
        """Seconds after which a run's worker is stopped: the limit and a grace, so that the
        master's own check (between chunks of steps) stops a slow run first."""
        if self.run_timeout is None:
            return None
        return self.run_timeout + max(2.0, 0.25 * self.run_timeout)

    def _dump(self, token: str, idx: int) -> str:
        if self._dumps is None:
            self._dumps = tempfile.mkdtemp(prefix="exo_sweep_watchdog_")
        return os.path.join(self._dumps, f"{token}-{idx}.txt")

    def _lost_how(self, token: str, idx: int, broke_at: float) -> Tuple[str, str]:
        """What became of run ``idx`` when the pool broke at ``broke_at`` (wall clock):
        ``("hung", message)`` (its watchdog fired, or it had run past its limit and went down
        with the pool), ``("queued", "")`` (it never started), ``("lost", "")`` otherwise.
        Without ``run_timeout`` there is no dump file and every run in flight is "lost"."""
        if self.run_timeout is None:
            return "lost", ""
        path = self._dump(token, idx)
        try:
            with open(path) as fh:
                text = fh.read()
            os.remove(path)
        except OSError:
            return "queued", ""
        m = re.match(r"started (\S+)\n", text)
        started = float(m.group(1)) if m else broke_at
        limit = f"the run did not finish within its time limit of {self.run_timeout:g} s " \
                "(--run-timeout): its worker was stopped"
        if 'File "' in text[m.end() if m else 0:]:
            return "hung", f"{limit} after {self.watchdog_after():g} s while in {hang_frame(text)}"
        if broke_at - started >= self.run_timeout:
            return "hung", (f"{limit} after {broke_at - started:.3g} s, when the watchdog of "
                            "another stuck run ended the pool")
        return "lost", ""

    def _ensure(self) -> ProcessPoolExecutor:
        if self._pool is None:
            self._pool = ProcessPoolExecutor(max_workers=self.n_workers,
                                             mp_context=get_context("spawn"),
                                             initializer=_ignore_sigint)
        return self._pool

    def _restart(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
        self._pool = None
        self.restarts += 1

    def pids(self) -> List[int]:
        """The worker processes' ids (for tests and the benchmark)."""
        procs = getattr(self._pool, "_processes", None) or {}
        return sorted(procs)

    def warm_up(self) -> None:
        pool = self._ensure()
        for _ in range(3):
            pids = {f.result() for f in [pool.submit(_ping, 0.3) for _ in range(self.n_workers)]}
            if len(pids) >= self.n_workers:
                return

    def describe(self):
        return f"local pool of {self.n_workers} process{'es' if self.n_workers > 1 else ''}"

    def _fill(self, pool, queue, inflight, lost, fn, items, shared, token) -> bool:
        """Submit from ``queue`` up to the window; True if the pool turned out broken."""
        window = self.n_workers + self.prefetch
        while queue and len(inflight) < window:
            if any(lost[i] >= 2 for i in inflight.values()) or (lost[queue[0]] >= 2
                                                                 and inflight):
                break                     # a run lost twice runs alone
            idx = queue.popleft()
            try:
                if self.run_timeout is None:
                    fut = pool.submit(fn, items[idx], shared)
                else:
                    fut = pool.submit(_guarded, fn, items[idx], shared, self.watchdog_after(),
                                      self._dump(token, idx))
                inflight[fut] = idx
            except BrokenProcessPool:
                queue.appendleft(idx)
                return True
        return False

    def map(self, fn, items, shared=None, on_error=None):
        n = len(items)
        token = uuid.uuid4().hex[:8]      # this map's dump files
        queue = deque(range(n))
        lost = [0] * n                    # times each item was lost with its worker
        inflight = {}                     # future -> index
        while queue or inflight:
            pool = self._ensure()
            broken = self._fill(pool, queue, inflight, lost, fn, items, shared, token)
            if not broken:
                done, _ = wait(list(inflight), return_when=FIRST_COMPLETED)
                finished = []
                for fut in done:
                    if isinstance(fut.exception(), BrokenProcessPool):
                        broken = True
                        continue
                    idx = inflight.pop(fut)
                    finished.append((idx, self._tag(self._result(fut, items[idx], on_error),
                                                    lost[idx])))
                if not broken:            # the workers get their next run first
                    broken = self._fill(pool, queue, inflight, lost, fn, items, shared, token)
                yield from finished
            if broken:
                # every run in flight went down with the pool, except those that finished
                broke_at = _time.time()
                wait(list(inflight), timeout=60)
                dead = []
                for fut, idx in list(inflight.items()):
                    if fut.done() and not isinstance(fut.exception(), BrokenProcessPool):
                        yield idx, self._tag(self._result(fut, items[idx], on_error), lost[idx])
                    else:
                        dead.append(idx)
                inflight.clear()
                self._restart()
                for idx in reversed(dead):
                    how, hung = self._lost_how(token, idx, broke_at)
                    if how == "queued":          # never started: nothing was lost
                        queue.appendleft(idx)
                        continue
                    lost[idx] += 1
                    self.lost_runs += 1
                    if how == "hung":            # it would hang again: recorded, not retried
                        yield idx, self._tag(_error(on_error, items[idx], hung), lost[idx] - 1)
                    elif lost[idx] >= self.max_attempts:
                        yield idx, self._tag(_error(on_error, items[idx], (
                            f"the worker process died {lost[idx]} times while running this "
                            "run (killed or crashed); the last time it ran alone")),
                            lost[idx] - 1)
                    else:
                        queue.appendleft(idx)

    #: seconds a worker is given to end on SIGTERM before SIGKILL
    grace = 1.0

    def _terminate(self) -> None:
        pool = self._pool
        procs = list((getattr(pool, "_processes", None) or {}).values())
        # (taken before shutdown, which drops the pool's reference to it)
        manager = getattr(pool, "_executor_manager_thread", None)
        pool.shutdown(wait=False, cancel_futures=True)
        for p in procs:
            if p.is_alive():
                p.terminate()
        deadline = _time.monotonic() + self.grace
        for p in procs:
            p.join(max(0.0, deadline - _time.monotonic()))
            if p.is_alive():
                p.kill()
                p.join()
        if manager is not None:
            manager.join(self.grace)
            forget_wakeup(manager)

    @staticmethod
    def _tag(res, lost: int):
        if isinstance(res, dict):
            res.setdefault("attempts", lost + 1)
        return res

    @staticmethod
    def _result(fut, item, on_error):
        err = fut.exception()
        if err is None:
            return fut.result()
        return _error(on_error, item, f"{type(err).__name__}: {err}")

    def close(self, abort: bool = False):
        """Shut the pool down after the runs in flight; with ``abort`` end its worker
        processes now (SIGTERM, then SIGKILL after :attr:`grace` s), so that none outlives
        a batch stopped by an exception or a signal."""
        if self._pool is not None:
            if abort:
                self._terminate()
            else:
                self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
        if self._dumps is not None:
            shutil.rmtree(self._dumps, ignore_errors=True)
            self._dumps = None


_PROBE = '''
def probe(names):
    import importlib, os, socket
    for name in names:
        try:
            importlib.import_module(name)
        except Exception as err:
            return f"{socket.gethostname()}:{os.getpid()} cannot import {name} ({err})"
    return ""
'''

#: what a cluster's scheduler and workers need installed (the pinned requirements): the
#: project's own code is shipped to them (:func:`code_archive`)
CLUSTER_NEEDS = {"scheduler": ("numpy",), "workers": ("numpy", "fmpy", "pythonfmu")}
#: the packages shipped to a Dask cluster (the FMUs travel inside the SSP, with each task)
SHIPPED_PACKAGES = ("cosim", "plant_fmu", "human_fmu", "controller_fmu", "hil")


def code_files(packages=SHIPPED_PACKAGES) -> List[Tuple[str, bytes]]:
    """``(path, bytes)`` of the modules and TOML files of this project's ``packages``, sorted."""
    from cosim.core.ssp import ROOT
    files = []
    for package in packages:
        for path in sorted((ROOT / package).rglob("*")):
            rel = path.relative_to(ROOT)
            if path.is_file() and "__pycache__" not in rel.parts and path.suffix in (
                    ".py", ".toml") and all((ROOT / Path(*rel.parts[:k]) / "__init__.py").exists()
                                            for k in range(1, len(rel.parts))):
                files.append((rel.as_posix(), path.read_bytes()))
    return files


@functools.lru_cache(maxsize=1)
def code_sha() -> str:
    """The sha256 of every package's :func:`code_files` (the studies' run keys hash it, so
    that changed code runs afresh instead of reusing what older code recorded)."""
    import hashlib
    h = hashlib.sha256()
    for name, data in code_files(SHIPPED_PACKAGES + ("supervisor_fmu", "fmu_common")):
        h.update(f"{name}\0{len(data)}\0".encode())
        h.update(data)
    return h.hexdigest()


def code_archive() -> Tuple[str, bytes]:
    """``(file name, zip bytes)`` of this project's Python packages as they are here, for a
    Dask cluster that has only the pinned requirements (``Client.upload_file``: the scheduler
    and every worker, also one that joins later, import them from it). Deterministic: the
    name carries the content's sha256, so a cluster gets each version once."""
    import hashlib
    import io
    import zipfile
    files = code_files()
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in files:
            z.writestr(zipfile.ZipInfo(name, date_time=(2000, 1, 1, 0, 0, 0)), data)
    blob = buf.getvalue()
    return f"exo_cosim_code_{hashlib.sha256(blob).hexdigest()[:16]}.zip", blob


def _suspicious(dask_scheduler=None, keys=()):
    """On the Dask scheduler: how many worker deaths each task was involved in
    (``TaskState.suspicious``), for the ``attempts`` column."""
    tasks = dask_scheduler.tasks
    return {k: int(getattr(tasks.get(k), "suspicious", 0) or 0) for k in keys}


def _probe_fn():
    """A function pickled by value (defined in ``__main__``'s name), so that it runs on a
    worker that cannot import cosim -- and says so."""
    ns = {"__name__": "__main__"}
    exec(_PROBE, ns)
    return ns["probe"]


class DaskExecutor(Executor):
    """An existing Dask distributed cluster; its scheduler retries the runs of dead workers.

    The cluster needs only the pinned requirements (:data:`CLUSTER_NEEDS`), in any folder:
    the project's code is shipped to it when connecting (:func:`code_archive`,
    ``Client.upload_file``), the system (the SSP with its FMUs) with the tasks (the shared
    data, once per worker), extracted on the worker (:func:`cosim.studies.reuse.system_for`)."""

    name = "dask"
    ships_data = True

    def __init__(self, address: str, timeout: float = 10.0):
        super().__init__()
        if not SCHEDULER_RE.match(str(address)):
            raise ExecutorError(f"--scheduler {address!r}: expected tcp://HOST:PORT (a Dask "
                                "scheduler address, e.g. tcp://127.0.0.1:8786)")
        try:
            from distributed import Client
        except ImportError:
            raise ExecutorError("--scheduler needs dask distributed: install the pinned "
                                "requirements (pip install -r requirements.txt)") from None
        self.address = address
        try:
            self.client = Client(address, timeout=timeout, set_as_default=False)
        except (OSError, TimeoutError) as err:
            text = " ".join(str(err).split())[:200]
            raise ExecutorError(f"cannot reach a Dask scheduler at {address} within "
                                f"{timeout:g} s ({type(err).__name__}: {text}); start one "
                                "with 'dask scheduler' and workers with 'dask worker "
                                f"{address} --nthreads 1', or drop --scheduler for the local "
                                "pool") from None
        try:
            problem = self.client.run_on_scheduler(_probe_fn(), CLUSTER_NEEDS["scheduler"])
            if problem:
                raise ExecutorError(f"the Dask scheduler at {problem}; start it (dask scheduler)"
                                    " in a Python with the pinned requirements (pip install -r "
                                    "requirements.txt)")
            try:
                self.client.wait_for_workers(1, timeout=timeout)
            except (TimeoutError, OSError):
                raise ExecutorError(f"the Dask scheduler at {address} has no workers (waited "
                                    f"{timeout:g} s); start some with 'dask worker {address} "
                                    "--nthreads 1'") from None
            problems = [p for p in self.client.run(_probe_fn(), CLUSTER_NEEDS["workers"]
                                                   ).values() if p]
            if problems:
                raise ExecutorError(f"Dask worker {problems[0]}; start the workers in a Python "
                                    "with the pinned requirements (pip install -r "
                                    "requirements.txt)")
            self._ship_code()
        except ExecutorError:
            self.client.close()
            raise
        info = self.client.scheduler_info()
        self.n_workers = sum(w.get("nthreads", 1) for w in info["workers"].values())
        self._scattered = {}          # sha256 of a shared blob -> its future on the cluster

    def _ship_code(self) -> None:
        """This project's code to the scheduler and the workers (:func:`code_archive`), and
        a check that both import it from there."""
        name, blob = code_archive()
        folder = tempfile.mkdtemp(prefix="exo_cosim_ship_")
        try:
            path = os.path.join(folder, name)
            with open(path, "wb") as fh:
                fh.write(blob)
            self.client.upload_file(path)
        except Exception as err:   # noqa: BLE001 - one line for whatever the cluster said
            raise ExecutorError(f"cannot ship the project's code to the Dask cluster at "
                                f"{self.address} ({type(err).__name__}: "
                                f"{' '.join(str(err).split())[:200]})") from None
        finally:
            shutil.rmtree(folder, ignore_errors=True)
        where = [self.client.run_on_scheduler(_probe_fn(), ("cosim.studies.reuse",))]
        where += list(self.client.run(_probe_fn(), ("cosim.studies.reuse",)).values())
        problems = [p for p in where if p]
        if problems:
            raise ExecutorError(f"shipped the project's code to the Dask cluster at "
                                f"{self.address}, but {problems[0]}")

    def _share(self, shared):
        import hashlib
        key = hashlib.sha256(shared).hexdigest() if isinstance(shared, bytes) else id(shared)
        if key not in self._scattered:
            self._scattered[key] = self.client.scatter(shared, broadcast=True, hash=False)
        return self._scattered[key]

    def describe(self):
        return f"Dask cluster at {self.address} ({self.n_workers} worker threads)"

    def _attempts(self, key) -> object:
        """1 + the worker deaths the task went through (asked while our future still holds
        the task on the scheduler); empty when the scheduler cannot tell."""
        try:
            return 1 + self.client.run_on_scheduler(_suspicious, keys=[key])[key]
        except Exception:          # noqa: BLE001 - the column is informative only
            return ""

    def map(self, fn, items, shared=None, on_error=None):
        from distributed import as_completed
        try:
            from distributed.scheduler import KilledWorker
        except ImportError:           # pragma: no cover - older layouts
            from distributed import KilledWorker
        blob = self._share(shared) if shared is not None else None
        tag = uuid.uuid4().hex[:8]
        futures = {self.client.submit(fn, item, blob, pure=False,
                                      key=f"{getattr(fn, '__name__', 'task')}-{tag}-{k}"): k
                   for k, item in enumerate(items)}
        try:
            for fut in as_completed(futures, loop=self.client.loop):
                idx = futures[fut]
                try:
                    res = fut.result()
                    if isinstance(res, dict):
                        res.setdefault("attempts", self._attempts(fut.key))
                except KilledWorker as err:
                    res = _error(on_error, items[idx], (
                        f"the Dask workers running this run died too often (KilledWorker: "
                        f"{err})"))
                except Exception as err:   # noqa: BLE001 - recorded, the batch goes on
                    res = _error(on_error, items[idx], f"{type(err).__name__}: {err}")
                fut.release()
                yield idx, res
        finally:
            for fut in futures:
                if not fut.done():
                    fut.cancel()

    def close(self, abort: bool = False):
        for fut in self._scattered.values():
            fut.release()
        self._scattered = {}
        self.client.close()


def make_executor(workers: int = 2, scheduler: str | None = None,
                  timeout: float = 10.0, run_timeout: float | None = None) -> Executor:
    """``--scheduler`` if given, else a local pool of ``workers`` (0: this process);
    ``run_timeout`` arms the local pool's watchdog (see the module docstring)."""
    if scheduler:
        return DaskExecutor(scheduler, timeout)
    if workers == 0:
        return InlineExecutor()
    return LocalExecutor(workers, run_timeout=run_timeout)
