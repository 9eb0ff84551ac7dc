"""Warm runs: one system's FMU instances kept across runs, ``fmi2Reset`` between them.

A sweep runs hundreds of short co-simulations of the same system. :class:`Master` (the
issue-4 master) instantiates every FMU for each run and frees it afterwards; here the
instances live as long as the worker process and a run is

1. ``fmi2Reset`` on every instance (pythonfmu re-creates the Python slave object; the
   instance, its shared library and its extracted files stay), skipped for the first run;
2. ``fmi2SetupExperiment``, the run's parameters, ``fmi2EnterInitializationMode``, the
   Gauss-Seidel initial exchange, ``fmi2ExitInitializationMode`` -- the master's order;
3. the master's own stepping loop (the same compiled exchange, so a warm run and a fresh
   :meth:`Master.run` give bit-identical rows; ``tests/test_sweep_reuse.py``);
4. ``fmi2Terminate``.

After any failure (a parameter refused, an FMU error or fatal, a divergence) the instances
are freed and the next run instantiates afresh: FMI 2.0 allows only ``fmi2Reset`` or
``fmi2FreeInstance`` after ``fmi2Error`` and only the latter after ``fmi2Fatal``, and a
fresh instance is the unambiguous choice.

Steps 2 to 4 are :meth:`cosim.core.master.Master.run` itself, given the instances
(``slaves=...``) and told to leave them alive (``keep=True``): the same life cycle, the same
refusal check at initialization, the same compiled stepping loop.

:func:`run_task` is what an executor's worker calls: one run of a sweep, its metrics as a
plain dict, never an exception for a failed run.
"""
from __future__ import annotations

import hashlib
import math
import os
import socket
import tempfile
import threading
import time as _time
from pathlib import Path
from typing import Dict, Optional

import numpy as np

from cosim.core.errors import CosimError
from cosim.core.fmu import Slave
from cosim.core.master import Experiment, Master, RunResult
from cosim.core.ssp import SystemSpec

__all__ = ["WarmSystem", "run_task", "failed_result", "system_for", "metrics_of", "JOINTS",
           "METRICS"]

JOINTS = ("shoulder", "elbow")

#: the per-run metrics a task returns (Eq. 16 per joint), in runs.csv order
METRICS = ("rms_pos_shoulder", "rms_pos_elbow", "rms_thm_shoulder", "rms_thm_elbow")

class WarmSystem:
    """The instances of one :class:`SystemSpec`, reset and re-initialised for every run."""

    def __init__(self, system: SystemSpec):
        self.system = system
        self.slaves: Dict[str, Slave] = {}
        #: runs done on the current instances (0: the next run instantiates them)
        self.runs_on_instances = 0
        self.instantiations = 0

    # ------------------------------------------------------------------ life cycle
    def _fresh(self, master: Master) -> None:
        self.close()
        for inst in master.instances:
            s = Slave(inst, self.system.components[inst])
            self.slaves[inst] = s          # registered first: close() frees what was made
            s.during = " during initialization"
            s.instantiate()
        self.instantiations += 1
        self.runs_on_instances = 0

    def _reset(self) -> None:
        for s in self.slaves.values():
            s.time = None
            s.during = " during initialization"
            s.failed_status = 0
            s.messages.clear()            # a run's messages are its own (RunResult.messages)
            s._seen = 0
            s.call("reset")
            s.phase = "instantiated"

    def close(self) -> None:
        """Free every instance (terminated first where FMI allows it)."""
        for s in self.slaves.values():
            s.close()
        self.slaves = {}
        self.runs_on_instances = 0

    # ------------------------------------------------------------------ one run
    def run(self, settings: Dict[str, object], experiment: Experiment,
            time_limit: Optional[float] = None, since: Optional[float] = None,
            **options) -> RunResult:
        """One run; ``settings`` as :class:`Master`'s (``{"instance.variable": value}``),
        ``options`` the Master's others (``events``, ``faults``, ``fail_safe``).

        Raises what :class:`Master` raises before the first ``doStep`` (ConfigurationError,
        FMUCallError); a failure during the stepping loop is ``result.failure``. Either way
        the instances are freed after a failure, also after one the run went on without
        (``fail_safe``).
        """
        master = Master(self.system, settings, experiment, progress=False,
                        time_limit=time_limit, time_limit_since=since, **options)
        t_prepare = _time.perf_counter()
        ok = False
        try:
            if self.slaves and self.runs_on_instances > 0:
                self._reset()
            else:
                self._fresh(master)
            prepare_s = _time.perf_counter() - t_prepare
            result = master.run(slaves=self.slaves, keep=True)
            result.init_time_s += prepare_s        # reset or instantiation included
            ok = result.failure is None and not result.continued
        finally:
            if ok:
                self.runs_on_instances += 1
            else:
                self.close()
        return result


# ============================================================================ worker side
_LOCAL = threading.local()          # one cache per thread: FMU instances are not shared
_SSP_DIR: list = []


def _sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def system_for(ref: dict, ssp_bytes: Optional[bytes] = None) -> WarmSystem:
    """The warm system of ``ref = {"path", "sha256"}`` in this worker (made on first use).

    With ``ssp_bytes`` (a Dask cluster ships the archive) the SSP is written to this
    worker's temporary folder, so workers need no shared file system; otherwise ``path``
    is read and must have the given sha256."""
    from cosim.core.ssp import read
    cache = getattr(_LOCAL, "systems", None)
    if cache is None:
        cache = _LOCAL.systems = {}
    sha = ref["sha256"]
    if sha not in cache:
        path = Path(ref["path"])
        if ssp_bytes is not None:
            if hashlib.sha256(ssp_bytes).hexdigest() != sha:
                raise CosimError("the SSP archive shipped to the worker does not match its "
                                 "sha256; resubmit the sweep")
            if not _SSP_DIR:
                _SSP_DIR.append(tempfile.mkdtemp(prefix="exo_sweep_ssp_"))
            path = Path(_SSP_DIR[0]) / f"{sha[:16]}.ssp"
            if not path.exists():
                tmp = path.with_suffix(f".{os.getpid()}.tmp")
                tmp.write_bytes(ssp_bytes)
                tmp.replace(path)
        elif not path.exists() or _sha256(path) != sha:
            raise CosimError(f"the worker on {socket.gethostname()} cannot read {path} with "
                             f"sha256 {sha[:12]}: run the workers on the same files, or use "
                             "--scheduler (which ships the archive)")
        cache[sha] = WarmSystem(read(path))
    return cache[sha]


def _rms(x: np.ndarray) -> float:
    x = np.asarray(x, dtype=float)
    return float(np.sqrt(np.mean(x * x))) if x.size else math.nan


def metrics_of(result: RunResult) -> Dict[str, float]:
    """RMS position error ``q_H - q_M`` and RMS ``T_HM`` per joint (Eq. 16, all rows); the
    fuzzy inputs' clipped steps, the run-mean of the gains the controller used and the peak
    cuff force ``max |F_HM|`` over every row, where the run has their columns."""
    out = {}
    for j in JOINTS:
        out[f"rms_pos_{j}"] = _rms(result[f"human.{j}.qH"] - result[f"plant.{j}.qM"])
        out[f"rms_thm_{j}"] = _rms(result[f"plant.{j}.THM"])
    for j in JOINTS:
        col = f"controller.{j}.saturation_count"
        if col in result.columns and len(result.data):
            out[f"saturated_{j}"] = float(result[col][-1])
        for g in ("Kp", "Kd"):          # the gains the controller used, their mean (ablation)
            col = f"controller.{j}.{g}"
            if col in result.columns and len(result.data):
                out[f"mean_{g}_{j}"] = float(np.mean(result[col]))
    if "plant.Fx" in result.columns and "plant.Fy" in result.columns and len(result.data):
        out["peak_force"] = float(np.max(np.hypot(result["plant.Fx"], result["plant.Fy"])))
    return out


def run_task(task: dict, ssp_bytes: Optional[bytes] = None) -> dict:
    """One run of a batch in a worker: ``task`` holds ``key``, ``settings``, ``experiment``
    (start, stop, step, algorithm), ``system`` (path, sha256) and optionally ``time_limit``
    (wall-clock seconds for the stepping loop: the run stops between chunks), ``kind``
    (``"monolithic"``: the same system without FMI, :func:`cosim.exo.monolithic.simulate`),
    ``rows`` (return the rows too) and ``csv`` (write the run's results.csv there). Returns
    ``key``, ``status`` ("ok" or "failed"), ``message``, the metrics, ``steps``,
    ``wall_time_s`` (the stepping loop), ``run_time_s`` (this whole call), ``init_time_s``,
    ``warm`` and ``worker``; with ``rows`` also ``columns``, ``data``, ``output_metrics``
    (:func:`cosim.exo.tracking.metrics`) and ``failure`` (the run's failure or None). A
    refused parameter, an FMU error or a divergence is ``status = failed`` with its one-line
    message; only a system that cannot be loaded raises."""
    t0 = _time.perf_counter()
    warm = system_for(task["system"], ssp_bytes)
    exp = Experiment(*task["experiment"])
    reused = warm.runs_on_instances > 0
    out = dict(key=task["key"], status="ok", message="", steps=0, wall_time_s=math.nan,
               init_time_s=math.nan, warm=reused,
               worker=f"{socket.gethostname()}:{os.getpid()}")
    try:
        if task.get("kind") == "monolithic":
            from cosim.exo import monolithic
            result = monolithic.simulate(warm.system, task["settings"], exp)
            out["warm"] = False
        else:
            # the limit counts from the task's start, as the pool's watchdog does
            result = warm.run(task["settings"], exp, task.get("time_limit"), since=t0)
    except CosimError as err:
        out.update(status="failed", message=" ".join(str(err).split()))
    else:
        out.update(steps=result.steps, wall_time_s=result.wall_time_s,
                   init_time_s=result.init_time_s)
        if result.failure is not None:
            out.update(status="failed", message=" ".join(str(result.failure).split()))
        else:
            m = metrics_of(result)
            bad = [k for k in METRICS if not math.isfinite(m[k])]
            if bad:
                out.update(status="failed", message=f"non-finite {', '.join(bad)}")
            out.update(m)
        if task.get("rows"):
            from cosim.exo.tracking import metrics
            out.update(columns=result.columns, data=result.data,
                       output_metrics=metrics(result),
                       failure=str(result.failure) if result.failure else None)
        if task.get("csv"):
            from cosim.core.output import write_results
            write_results(result, Path(task["csv"]))
    out["run_time_s"] = _time.perf_counter() - t0
    return out


def failed_result(task: dict, message: str, **extra) -> dict:
    """The record of a run that never produced a result (worker died, task error)."""
    out = dict(key=task["key"], status="failed", message=" ".join(str(message).split()),
               steps=0, wall_time_s=math.nan, init_time_s=math.nan, run_time_s=math.nan,
               warm=False, worker="")
    out.update(extra)
    return out
