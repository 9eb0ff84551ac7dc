"""The paper's tuning protocol as code, on the sweep's executors.

    python cosim/tune.py pd    [SPEC] [--iterations N] [--method rms|zn] [--gains FILE]
                               [--workers N | --scheduler tcp://HOST:PORT] --out DIR [--write-tuned]
    python cosim/tune.py fuzzy [SPEC] [--maxiter N] [--popsize N] [--seed S] [--scales]
                               [--no-robust] [--stop-time S] [--gains FILE]
                               [--workers N | --scheduler tcp://HOST:PORT] --out DIR [--write-tuned]
    python cosim/tune.py controller [--report] [--out F] [--reuse F] [--zn [--plant NAME=V]]

SPEC is a sweep spec (cosim/studies/sweeps/, default ``tune``): its grid of ``plant.m_load`` x
``human.frequency`` is the load x speed map, its ``[tune]`` table the weights and bounds.

**pd** -- the conventional PD re-tuned for every case of the map (the paper: per load and per
speed). ``--method rms`` (default) calls ``cosim.studies.tuning.tune_pd`` (the method of
``tools/tune_controller.py``) for each
case, as its author wrote it (a coarse grid, then Nelder-Mead on the case's position RMS,
subject to robust stability of the linearised sampled loop with a gain margin of 1.25 --
Ziegler-Nichols' own margin). ``--method zn`` is the classical Ziegler-Nichols rule on that
same linearised loop: the ultimate gain ``Ku`` (the smallest proportional gain, both joints
equal, Kd = 0, at which the worst spectral radius over the poses of the motion reaches 1) and
the ultimate period ``Tu`` from the angle of the critical eigenvalue, then ``Kp = 0.8 Ku``,
``Kd = Kp Tu / 8``; a case without an ultimate gain in [1e-3, 1e3] falls back to ``rms``
(said in the output). Each case is one task on the executor.

**fuzzy** -- one set of fuzzy initial gains (Kp*, Kd* per joint; with ``--scales`` also the
universes' scale factors Te_scale, dTe_scale, dKp_scale, dKd_scale per joint) for the whole
map, minimising the weighted RMS

    J = mean over the cells of sum_k w_k metric_k        (default: w = 1 on the position RMS
                                                          of both joints, Eq. 16)

with scipy's ``differential_evolution`` (the paper names genetic algorithms as future work):
seeded (``--seed``), ``polish = False``, ``vectorized``: one generation is one batch of
``population x cells`` co-simulations mapped on the executor (local pool or Dask), the
file's gains are a member of the first population (``x0``), the search is in log10 of the
gains. A run that fails costs ``1e3``; with robust checking (default) a candidate whose gain
box is not robustly stable (``cosim.studies.tuning.robust_radius`` of the gains the
scheduler can produce, at every load of the map) costs ``1e2 (1 + radius)`` without being
simulated. Budget: ``--maxiter`` generations after the first, ``--popsize`` x the number of
gains per generation.

Both write ``DIR/tuned_gains.toml`` (a complete gains file, usable as ``sweep.py --gains``),
``DIR/tune_<what>.json`` and ``DIR/summary.md``; **fuzzy** also runs the tuned design over the
map beside its scheduler frozen at the initial and at the run-mean gains (the ablation,
:mod:`cosim.studies.ablation`: the summary's "What the adaptation adds", ``DIR/ablation.csv``). controller_fmu/tuned_gains.toml is written
only with ``--write-tuned`` (the file's values for the tuned cases or the fuzzy PD replaced,
its leading comment block kept).

Exit status 0 done, 2 refused (as sweep.py), one line on stderr.

**controller** -- the controller's own design on the monolithic loop, what
``tools/tune_controller.py`` runs (:mod:`cosim.studies.tuning`; ``tune.py controller --help``).
"""
from __future__ import annotations

import copy
import math
import time as _time
from dataclasses import replace
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from cosim.core.ssp import ROOT
from cosim.core import progress as _progress
from cosim.studies import ablation, batch, report
from cosim.studies import sweep as sw
from cosim.studies.errors import SweepError
from cosim.studies.scenarios import check_keys
from cosim.studies import tuning

__all__ = ["tune_pd_map", "tune_fuzzy", "FuzzyObjective", "write_gains", "DEFAULT_BOUNDS",
           "merge_pd", "fuzzy_ablation", "tune_options", "as_json", "pd_summary", "fuzzy_summary", "map_cases", "TuneError"]

JOINTS = ("shoulder", "elbow")
#: log10 bounds of the searched gains (the spec's [tune] bounds override them)
DEFAULT_BOUNDS = {"Kp_star": (1.0, 200.0), "Kd_star": (1e-3, 2.0), "Te_scale": (1e-2, 1e2),
                  "dTe_scale": (1e-3, 1e2), "dKp_scale": (1e-3, 1.0), "dKd_scale": (1e-3, 1.0)}
DEFAULT_WEIGHTS = {"rms_pos_shoulder": 1.0, "rms_pos_elbow": 1.0, "rms_thm_shoulder": 0.0,
                   "rms_thm_elbow": 0.0}
FAILED_COST = 1e3
_TUNE_KEYS = {"weights", "bounds", "maxiter", "popsize", "seed", "scales", "robust",
              "iterations", "method"}


class TuneError(SweepError):
    """A tuning option or a [tune] table that cannot be used (exit status 2)."""


# ============================================================================ worker tasks
def pd_task(task: dict, shared=None) -> dict:
    """Re-tune the PD for one case (in a worker): ``{"gains", "note", "log"}``."""
    t0 = _time.perf_counter()
    tc = tuning
    base = tc.base_from(task["gains"])
    case = dict(name=task["name"], m_load=task["m_load"], frequency=task["frequency"])
    log: List[str] = []
    note = "rms"
    g = None
    if task["method"] == "zn":
        g, note = _ziegler_nichols(tc, base, case["m_load"])
    if g is None:
        g = tc.tune_pd(case, base, iterations=task["iterations"], log=log.append)
    run = tc.simulate(tc.pd_params(base, g), case["m_load"], case["frequency"])
    return dict(key=task["key"], status="ok", gains=[float(v) for v in g], note=note,
                log=log, rms_position=[float(v) for v in run.rms_position],
                rms_torque=[float(v) for v in run.rms_torque],
                seconds=_time.perf_counter() - t0)


def _ziegler_nichols(tc, base, m_load: float) -> Tuple[Optional[Tuple[float, ...]], str]:
    """Classical ZN on the linearised sampled loop (:func:`cosim.studies.tuning.ultimate_gain`)."""
    Kp2, Ki2 = tc.pi_gains(base)
    found = tc.ultimate_gain(m_load, Kp2, Ki2)
    if found is None:
        return None, ("rms (no Ziegler-Nichols: no ultimate gain between 1e-3 and 1e3, or a "
                      "real critical eigenvalue)")
    Ku, Tu, _ = found
    Kp, Kd = tc.zn_pd(Ku, Tu)
    return (Kp, Kd, Kp, Kd), f"zn (Ku = {Ku:.4g}, Tu = {Tu:.4g} s)"


def robust_task(task: dict, shared=None) -> dict:
    """Worst robust spectral radius of a fuzzy gain box over the map's loads (in a worker)."""
    tc = tuning
    base = tc.base_from(task["gains"])
    Kp2, Ki2 = tc.pi_gains(base)
    g = task["box_gains"]
    box = tc.fuzzy_box(g)
    radius = max(tc.robust_radius(m, box, Kp2, Ki2) for m in task["loads"])
    return dict(key=task["key"], status="ok", radius=float(radius))


def _task_error(task, message):
    return dict(key=task.get("key", ""), status="failed", message=" ".join(str(message).split()))


# ============================================================================ the map
def map_cases(spec) -> List[Tuple[float, float]]:
    """``[(m_load, frequency)]`` of the spec's grid (both axes required, nothing else)."""
    if spec.sample:
        raise TuneError(f"{spec.name}: tuning needs a [grid] of plant.m_load x human.frequency, "
                        "not a [sample]")
    others = [p for p in spec.grid if p not in (sw.LOAD, sw.FREQ)]
    if others:
        raise TuneError(f"{spec.name}: the tuning map is plant.m_load x human.frequency; remove "
                        f"{', '.join(others)} from its grid")
    for name in (sw.LOAD, sw.FREQ):
        for v in spec.grid.get(name, [spec.fixed.get(name, 0.0)]):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise TuneError(f"{spec.name}: {name} = {v!r} is not a finite number; the "
                                "tuning map needs numbers (or expressions such as \"1/3\")")
    loads = [float(v) for v in spec.grid.get(sw.LOAD, [spec.fixed.get(sw.LOAD, 0.0)])]
    freqs = [float(v) for v in spec.grid.get(sw.FREQ, [spec.fixed.get(sw.FREQ, 1.0 / 3.0)])]
    return [(m, f) for m in loads for f in freqs]


def tune_options(spec) -> dict:
    t = dict(spec.tune)
    check_keys(f"{spec.name} [tune]", t, _TUNE_KEYS, SweepError)
    weights = dict(DEFAULT_WEIGHTS)
    for k, v in dict(t.get("weights", {})).items():
        if k not in DEFAULT_WEIGHTS:
            raise TuneError(f"{spec.name}: [tune] weights: unknown metric {k!r} (known: "
                            f"{', '.join(DEFAULT_WEIGHTS)})")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or v < 0:
            raise TuneError(f"{spec.name}: [tune] weights.{k} must be a number >= 0")
        weights[k] = float(v)
    if not any(weights.values()):
        raise TuneError(f"{spec.name}: [tune] weights are all zero")
    bounds = dict(DEFAULT_BOUNDS)
    for k, v in dict(t.get("bounds", {})).items():
        if k not in DEFAULT_BOUNDS:
            raise TuneError(f"{spec.name}: [tune] bounds: unknown gain {k!r} (known: "
                            f"{', '.join(DEFAULT_BOUNDS)})")
        if not (isinstance(v, list) and len(v) == 2 and 0 < float(v[0]) < float(v[1])):
            raise TuneError(f"{spec.name}: [tune] bounds.{k} must be [low, high] with "
                            f"0 < low < high, got {v!r}")
        bounds[k] = (float(v[0]), float(v[1]))
    t["weights"], t["bounds"] = weights, bounds
    return t


# ============================================================================ gains files
def write_gains(path: Path, data: dict, header: Sequence[str]) -> Path:
    """A complete gains file (as controller_fmu/tuned_gains.toml): ``header`` as its comment
    block, the data as tomli-w writes it, checked to read back."""
    return report.write_toml(path, header, [((), data)])


# ============================================================================ pd
def tune_pd_map(spec, executor, gains: dict, iterations: int = 200, method: str = "rms",
                progress=None) -> List[dict]:
    """Re-tune the PD for every case of the map (one task per case)."""
    tasks = []
    for m, f in map_cases(spec):
        name = f"{m:g} kg, {f:.4g} Hz"
        tasks.append(dict(key=name, name=name, m_load=m, frequency=f, gains=gains,
                          iterations=int(iterations), method=method))
    out: List[Optional[dict]] = [None] * len(tasks)
    bar = _progress.bar(len(tasks), "pd cases", progress)
    try:
        for idx, res in batch.map_tasks(executor, pd_task, tasks, on_error=_task_error,
                                        bar=bar):
            res.update(m_load=tasks[idx]["m_load"], frequency=tasks[idx]["frequency"],
                       name=tasks[idx]["name"])
            out[idx] = res
    finally:
        if bar is not None:
            bar.close()
    return out


def merge_pd(gains: dict, results: List[dict]) -> dict:
    new = copy.deepcopy(gains)
    entries = [e for e in new.get("conventional_pd", [])
               if not any(abs(float(e["m_load"]) - r["m_load"]) < 1e-9 and
                          abs(float(e["frequency"]) - r["frequency"]) < 1e-9
                          for r in results if r.get("status") == "ok")]
    for r in results:
        if r.get("status") != "ok":
            continue
        g = r["gains"]
        entries.append(dict(case=r["name"], m_load=float(r["m_load"]),
                            frequency=float(r["frequency"]),
                            shoulder={"Kp": g[0], "Kd": g[1]}, elbow={"Kp": g[2], "Kd": g[3]},
                            method=r["note"]))
    entries.sort(key=lambda e: (float(e["m_load"]), float(e["frequency"])))
    new["conventional_pd"] = entries
    return new


# ============================================================================ fuzzy
class FuzzyObjective:
    """``J(x)`` for a population (``vectorized``): one executor batch per call."""

    def __init__(self, spec, system: batch.System, executor, gains: dict,
                 names: List[Tuple[str, str]], weights: Dict[str, float], robust: bool,
                 progress=None):
        self.spec = replace(spec, controllers=("fuzzy",))
        self.system = system
        self.executor = executor
        self.gains = gains
        self.names = names
        self.weights = weights
        self.robust = robust
        self.loads = sorted({m for m, _ in map_cases(spec)})
        self.cache: Dict[tuple, dict] = {}
        self.runs = 0
        self.robust_checks = 0
        self.robust_passed = 0
        self.first_population = None
        self.batches = 0
        self.bar = progress
        self.x0 = None               # the start (log10) and whether it is the file's value
        self.x0_exact: List[bool] = []

    def gains_of(self, x: Sequence[float]) -> dict:
        """The gains file with the candidate's values (log10); the start value itself where
        the candidate is exactly the start (10 ** log10(v) need not give v back)."""
        g = copy.deepcopy(self.gains)
        for i, ((joint, key), v) in enumerate(zip(self.names, x)):
            if self.x0 is not None and float(v) == float(self.x0[i]) and key in self.gains[
                    "fuzzy_pd"][joint] and self.x0_exact[i]:
                continue
            g["fuzzy_pd"][joint][key] = float(10.0 ** v)
        return g

    def _box(self, g: dict) -> List[float]:
        f = g["fuzzy_pd"]
        return [f["shoulder"]["Kp_star"], f["shoulder"]["Kd_star"], f["elbow"]["Kp_star"],
                f["elbow"]["Kd_star"], f["shoulder"].get("dKp_scale", 1.0),
                f["shoulder"].get("dKd_scale", 1.0), f["elbow"].get("dKp_scale", 1.0),
                f["elbow"].get("dKd_scale", 1.0)]

    def evaluate(self, xs: List[Sequence[float]], robust: Optional[bool] = None) -> List[dict]:
        """``{"J", "cells", "radius", "failed"}`` per candidate (cached by exact value)."""
        robust = self.robust if robust is None else robust
        keys = [tuple(float(v) for v in x) + (robust,) for x in xs]
        new = list(dict.fromkeys(k for k in keys if k not in self.cache))
        entries = {k: dict(J=math.nan, cells=None, radius=None, failed=[]) for k in new}
        sim = list(new)
        if robust and new:
            tasks = [dict(key=str(i), gains=self.gains_of(k[:-1]), loads=self.loads,
                          box_gains=self._box(self.gains_of(k[:-1]))) for i, k in enumerate(new)]
            for idx, res in batch.map_tasks(self.executor, robust_task, tasks,
                                            on_error=_task_error):
                e = entries[new[idx]]
                e["radius"] = res.get("radius", math.inf)
                self.robust_checks += 1
            sim = []
            for k in new:
                r = entries[k]["radius"]
                if r is None or not r < 1.0:
                    entries[k]["J"] = 1e2 * (1.0 + (r if r is not None and math.isfinite(r)
                                                    else 10.0))
                else:
                    sim.append(k)
                    self.robust_passed += 1
        runs, owner = [], {}
        for k in sim:           # one batch: every candidate x every cell of the map
            for run in sw.plan(self.spec, self.system.spec, self.gains_of(k[:-1])):
                owner[id(run)] = k
                runs.append(run)
            entries[k]["cells"] = {}
        for run, res in batch.execute(runs, self.system, self.executor, bar=self.bar):
            cell = (float(run.params.get(sw.LOAD, 0.0)), float(run.params.get(sw.FREQ, 0.0)))
            entries[owner[id(run)]]["cells"][cell] = res
            self.runs += 1
        for k in sim:
            e = entries[k]
            cells = e["cells"]
            bad = [c for c, r in cells.items() if r.get("status") != "ok"]
            e["failed"] = [f"{c[0]:g} kg, {c[1]:.4g} Hz: {cells[c].get('message', '')}"
                           for c in bad]
            if bad:
                e["J"] = FAILED_COST
            else:
                e["J"] = float(np.mean([sum(w * r[m] for m, w in self.weights.items() if w)
                                        for r in cells.values()]))
        self.cache.update(entries)
        self.batches += 1
        return [self.cache[k] for k in keys]

    def snap(self, x: np.ndarray) -> np.ndarray:
        """The start itself for DE's copy of it (which went through DE's [0, 1] scaling)."""
        if self.x0 is not None and np.max(np.abs(np.asarray(x) - self.x0)) < 1e-9:
            return self.x0
        return x

    def __call__(self, X: np.ndarray) -> np.ndarray:
        X = np.atleast_2d(np.asarray(X, dtype=float))
        xs = [self.snap(X[:, s]) for s in range(X.shape[1])]
        J = np.array([e["J"] for e in self.evaluate(xs)])
        if self.first_population is None:
            self.first_population = [dict(x=[float(10 ** v) for v in x], J=float(j))
                                     for x, j in zip(xs, J)]
        return J


def _fuzzy_names(scales: bool) -> List[Tuple[str, str]]:
    keys = ["Kp_star", "Kd_star"] + (["Te_scale", "dTe_scale", "dKp_scale", "dKd_scale"]
                                     if scales else [])
    return [(j, k) for j in JOINTS for k in keys]


def tune_fuzzy(spec, system: batch.System, executor, gains: dict, maxiter: int = 20,
               popsize: int = 6, seed: int = 1, scales: bool = False, robust: bool = True,
               weights: Optional[Dict[str, float]] = None,
               bounds: Optional[Dict[str, Tuple[float, float]]] = None,
               progress=None) -> dict:
    """Differential evolution over the fuzzy gains (module docstring); returns the record."""
    from scipy.optimize import differential_evolution

    names = _fuzzy_names(scales)
    bounds = bounds or DEFAULT_BOUNDS
    weights = weights or DEFAULT_WEIGHTS
    lb = np.array([math.log10(bounds[k][0]) for _, k in names])
    ub = np.array([math.log10(bounds[k][1]) for _, k in names])
    x0 = np.array([math.log10(max(float(gains["fuzzy_pd"][j].get(k, 1.0)), 1e-12))
                   for j, k in names])
    x0_raw = x0.copy()
    x0 = np.clip(x0, lb, ub)
    n_cells = len(map_cases(spec))
    pop = popsize * len(names)
    bar = _progress.bar(pop * n_cells * (maxiter + 1), "fuzzy tuning runs", progress)
    obj = FuzzyObjective(spec, system, executor, gains, names, weights, robust, bar)
    obj.x0 = x0
    obj.x0_exact = [lb[i] <= x0_raw[i] <= ub[i] for i in range(len(names))]
    history = []

    def callback(intermediate_result):
        history.append(dict(generation=len(history) + 1, best=float(intermediate_result.fun),
                            runs=obj.runs))

    t0 = _time.perf_counter()
    try:
        res = differential_evolution(obj, list(zip(lb, ub)), maxiter=maxiter, popsize=popsize,
                                     rng=np.random.default_rng(seed), polish=False,
                                     init="latinhypercube", x0=x0, vectorized=True,
                                     updating="deferred", callback=callback, tol=1e-6)
    finally:
        if bar is not None:
            bar.close()
    wall = _time.perf_counter() - t0
    x_best = obj.snap(res.x)
    start, best = obj.evaluate([x0, x_best], robust=False)
    start_r, best_r = obj.evaluate([x0, x_best], robust=True) if robust else (start, best)
    g_best = obj.gains_of(x_best)
    g_start = obj.gains_of(x0)
    return dict(names=[f"{j}.{k}" for j, k in names],
                x0=[float(g_start["fuzzy_pd"][j][k]) for j, k in names],
                x=[float(g_best["fuzzy_pd"][j][k]) for j, k in names], J0=start["J"], J=best["J"],
                J_de=float(res.fun), radius0=start_r.get("radius"), radius=best_r.get("radius"),
                cells0=start["cells"], cells=best["cells"], failed0=start["failed"],
                failed=best["failed"], gains=g_best, nit=int(res.nit), nfev=int(res.nfev),
                runs=obj.runs, robust_checks=obj.robust_checks,
                robust_passed=obj.robust_passed, history=history,
                first_population=obj.first_population,
                seed=seed, maxiter=maxiter, popsize=popsize, population=pop,
                scales=scales, robust=robust, weights=weights,
                bounds={k: list(v) for k, v in bounds.items()}, wall_time_s=wall,
                message=str(res.message))


def fuzzy_ablation(spec, system: batch.System, executor, gains: dict,
                   progress=None) -> Dict[tuple, dict]:
    """The tuned design over the map beside its scheduler frozen at the initial and at the
    run-mean gains (:mod:`cosim.studies.ablation`): ``{(reference, load, frequency):
    {metric: effect}}``."""
    runs = sw.plan(replace(spec, controllers=("fuzzy",)), system.spec, gains)
    rows: Dict[str, dict] = {}
    bar = _progress.bar(3 * len(runs), "ablation runs", progress)
    try:
        for run, res in batch.execute(runs + ablation.frozen_init_runs(runs), system, executor,
                                      bar=bar):
            rows[run.key] = res
        second = ablation.frozen_mean_runs(runs, rows)
        for run, res in batch.execute(second, system, executor, bar=bar):
            rows[run.key] = res
    finally:
        if bar is not None:
            bar.close()
    every = runs + ablation.frozen_init_runs(runs) + second
    return ablation.effects(ablation.cells_by_controller(every, rows, _cell_of))


def _cell_of(run) -> Tuple[float, float]:
    return (float(run.params.get(sw.LOAD, run.settings.get(sw.LOAD, 0.0))),
            float(run.params.get(sw.FREQ, run.settings.get(sw.FREQ, 0.0))))


def _cell_text(cell) -> List[str]:
    from cosim.studies.sweep_report import _label_f
    return [f"{cell[0]:g}", _label_f(cell[1])]


# ============================================================================ reports
_f = report.fmt_finite


def _r(x) -> str:
    return "—" if x is None or not math.isfinite(x) else f"{x:.9f}"


def pd_summary(out: Path, spec, results, command, gains_path, gains_sha, method, iterations,
               wall, executor_desc) -> Path:
    L = [f"# Conventional PD re-tuned per case (`{spec.name}` map)\n",
         "Produced by:\n", f"    {command}\n",
         f"- Method: `{method}` — " + ("tools/tune_controller.py `tune_pd`: coarse grid, then "
                                       "Nelder-Mead on the case's position RMS (shoulder + "
                                       "elbow), robust stability with gain margin 1.25"
                                       if method == "rms" else
                                       "Ziegler-Nichols on the linearised sampled loop "
                                       "(Kp = 0.8 Ku, Kd = Kp Tu / 8), tune_pd where no "
                                       "ultimate gain exists") + f"; {iterations} Nelder-Mead "
         "evaluations at most per case; monolithic loop, 3 s at 1 ms, A = π/3.",
         f"- Base gains (inner PI): `{sw_rel(gains_path)}` (sha256 {gains_sha}).",
         f"- {len(results)} cases on {executor_desc} in {wall:.1f} s.\n",
         "| case | method | shoulder Kp | shoulder Kd | elbow Kp | elbow Kd | RMS q_H − q_M "
         "shoulder / elbow [rad] | RMS T_HM shoulder / elbow [N·m] |",
         "|---|---|---|---|---|---|---|---|"]
    for r in results:
        if r.get("status") != "ok":
            L.append(f"| {r.get('name', r.get('key'))} | failed: {r.get('message', '')} "
                     "| | | | | | |")
            continue
        g = r["gains"]
        L.append(f"| {r['name']} | {r['note']} | {_f(g[0])} | {_f(g[1])} | {_f(g[2])} | "
                 f"{_f(g[3])} | {_f(r['rms_position'][0])} / {_f(r['rms_position'][1])} | "
                 f"{_f(r['rms_torque'][0])} / {_f(r['rms_torque'][1])} |")
    doc = report.Markdown()
    doc.extend(L)
    return doc.write(out / "summary.md")


def sw_rel(path) -> str:
    from cosim.studies.sweep_report import _rel
    return _rel(path)


def fuzzy_summary(out: Path, spec, rec: dict, command, gains_path, gains_sha,
                  executor_desc, abl: Optional[Dict[tuple, dict]] = None) -> Path:
    """The tuning's summary.md; with ``abl`` (:func:`fuzzy_ablation`) its section "What the
    adaptation adds" and ``ablation.csv``."""
    w = rec["weights"]
    objective = " + ".join(f"{v:g}·{k}" for k, v in w.items() if v)
    L = [f"# Fuzzy PD initial gains tuned over the `{spec.name}` map\n",
         "Produced by:\n", f"    {command}\n",
         f"- Objective: J = mean over the {len(map_cases(spec))} cells of ({objective}); "
         f"every run {spec.experiment.stop_time:g} s at {spec.experiment.step:g} s; a failed "
         f"run costs {FAILED_COST:g}" + ("; robust stability of the scheduler's gain box "
                                         "required (tools/tune_controller.py robust_radius "
                                         "< 1 at every load of the map)" if rec["robust"] else
                                         "") + ".",
         f"- scipy differential_evolution, seed {rec['seed']}, maxiter {rec['maxiter']}, "
         f"popsize {rec['popsize']} (population {rec['population']}), log10 search, polish "
         f"off: {rec['nit']} generations, {rec['runs']} co-simulations, "
         f"{rec['robust_checks']} robust checks ({rec.get('robust_passed', 0)} passed) on "
         f"{executor_desc} in "
         f"{rec['wall_time_s']:.1f} s ({rec['message']}).",
         f"- Start (a member of the first population): `{sw_rel(gains_path)}` "
         f"(sha256 {gains_sha}).\n",
         "| gain | start | tuned | bounds |", "|---|---|---|---|"]
    for name, a, b in zip(rec["names"], rec["x0"], rec["x"]):
        lo, hi = rec["bounds"][name.split(".", 1)[1]]
        L.append(f"| {name} | {_f(a)} | {_f(b)} | [{lo:g}, {hi:g}] |")
    L += ["", f"J: start {_f(rec['J0'])}, tuned {_f(rec['J'])}"
          + (f"; robust radius start {_r(rec['radius0'])}, tuned {_r(rec['radius'])}"
             if rec["robust"] else "") + ".\n"]
    if rec["cells0"] and rec["cells"]:
        L += ["| load [kg] | f [Hz] | RMS q_H − q_M shoulder start → tuned [rad] | elbow | "
              "RMS T_HM shoulder start → tuned [N·m] | elbow |", "|---|---|---|---|---|---|"]
        for cell in sorted(rec["cells"]):
            a, b = rec["cells0"].get(cell, {}), rec["cells"][cell]
            L.append(f"| {cell[0]:g} | {cell[1]:.4g} | " + " | ".join(
                f"{_f(a.get(m))} → {_f(b.get(m))}" for m in
                ("rms_pos_shoulder", "rms_pos_elbow", "rms_thm_shoulder", "rms_thm_elbow")) + " |")
    for label, failed in (("start", rec["failed0"]), ("tuned", rec["failed"])):
        if failed:
            L.append(f"\nRuns that failed ({label}): " + "; ".join(failed[:10]))
    if rec["history"]:
        L += ["", "Best J per generation: " + ", ".join(_f(h["best"]) for h in rec["history"])]
    doc = report.Markdown()
    doc.extend(L)
    if abl is not None:
        doc("")
        ablation.markdown(doc, abl, ["load [kg]", "f [Hz]"], _cell_text)
        ablation.write_csv(out / "ablation.csv", abl, lambda c: "; ".join(
            f"{n} = {v}" for n, v in zip((sw.LOAD, sw.FREQ), _cell_text(c))))
    return doc.write(out / "summary.md")


def as_json(x):
    return report.jsonable(x, key=lambda k: f"{k[0]:g} kg, {k[1]:.6g} Hz")
