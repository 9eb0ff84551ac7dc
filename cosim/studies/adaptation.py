"""Can the adaptation pay? The best adaptive design against the best fixed PD, both robust over
0-10 kg and the load pick-up, tuned by the same optimiser under the same constraint.

    python cosim/run.py paper --adaptation [--out out/adaptation] [--jobs 2] [--write-tuned]

The situation where a gain schedule can pay: **one** design for every load, 0, 5 and 10 kg at
1/3 Hz and the load picked up mid-run (0 -> 5 kg at 1.5 s, the ``pickup`` scenario), A = pi/3,
3 s at 1 ms, in the monolithic loop (the FMUs' timing; the co-simulation equals it).

* **fixed**: the conventional PD, ``(Kp, Kd)`` per joint (4 numbers);
* **adaptive**: the paper's fuzzy PD within its rule structure (Table 1, ``e, de -> dKp,
  dKd``), its universes and the shipped input scalings: initial gains ``Kp*, Kd*`` and output
  scalings ``s_p, s_d`` per joint (8 numbers), searched as ``Kp*`` and the **authority**
  ``r = 10 s_p / Kp*`` (the reachable ``Kp`` spans ``Kp* .. (1 + r) Kp*``), ``r`` at least
  :data:`MIN_AUTHORITY`, so that the scheduled Kp can span 2 : 1 over a run; a candidate whose
  scheduled shoulder or elbow Kp spans less than :data:`MIN_SPAN` over the 0 kg run is
  penalised (:data:`SPAN_PENALTY` times the shortfall).

Objective of both: the mean over the four cells of the position RMS (Eq. 16) of both joints.
Constraint of both: every gain the design can reach robustly stable at 0, 5 and 10 kg
(:func:`cosim.studies.tuning.robust_radius`: the gain vector scaled by 1/1.25, 1, 1.25, at the
controller's delay and one step more); a candidate that is not costs ``1e2 (1 + radius)``
without being simulated. Optimiser of both: scipy's ``differential_evolution`` (seeded, log
search, ``polish = False``, one generation a batch of tasks on the executor:
:func:`cosim.studies.batch.map_tasks`), the budget :data:`BUDGET` (population x generations).

The "noise": the deterministic runs have none; what limits a comparison is the optimiser's
convergence, so the fixed design is tuned twice (seeds 1 and 2) and the spread of its best J
is the resolution of the comparison. The adaptation "pays" where it beats the fixed design by
more than that.
"""
from __future__ import annotations

import json
import math
import time as _time
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from cosim.studies import batch, report

JOINTS = ("shoulder", "elbow")
#: (name, m_load before, m_load after, time of the pick-up [s] or None)
CELLS = (("0 kg", 0.0, 0.0, None), ("5 kg", 5.0, 5.0, None), ("10 kg", 10.0, 10.0, None),
         ("pick-up 0 -> 5 kg at 1.5 s", 0.0, 5.0, 1.5))
LOADS = (0.0, 5.0, 10.0)
MIN_AUTHORITY = 1.4          # r = 10 s_p / Kp*: the reachable Kp spans at least 1 : 2.4
MIN_SPAN = 2.0               # the scheduled Kp over the 0 kg run, max / min, per joint
SPAN_PENALTY = 0.05          # J added per unit of span shortfall
#: DE budget per design: (popsize, maxiter); population = popsize x parameters
BUDGET = {"fixed": (6, 10), "adaptive": (5, 10)}
#: the adaptive design's start (a member of DE's first population): Kp*, Kd* per joint at the
#: least authority, the box of least worst robust radius (0.9982) that a Nelder-Mead on that
#: radius found from the shipped fuzzy design's gains (80 evaluations, by hand, once)
ADAPTIVE_START = {"shoulder": (0.6738, 0.02057), "elbow": (1.2729, 0.01478)}
#: log10 bounds
#: log10 bounds, around the thin robustly stable region (the delayed loop tolerates a Kd of
#: about 0.01-0.03 s over 0-10 kg with the gain margin; outside it no candidate is stable)
BOUNDS = {"Kp": (0.5, 12.0), "Kd": (5e-3, 0.05), "Kp_star": (0.3, 6.0), "Kd_star": (5e-3, 0.04),
          "authority": (MIN_AUTHORITY, 6.0), "dKd_scale": (1e-3, 0.2)}


# ================================================================================ designs
def _base():
    from cosim.studies import tuning as tc
    return tc.base_from(tc.ctl.load_tuned_gains())


def fixed_params(x: Sequence[float]):
    """``x`` = log10 (Kp, Kd) x 2 -> the conventional PD."""
    from cosim.studies import tuning as tc
    return tc.pd_params(_base(), [10.0 ** v for v in x])


def adaptive_gains(x: Sequence[float]) -> Tuple[float, ...]:
    """``x`` = log10 (Kp*, Kd*, authority, dKd_scale) x 2 -> the fuzzy gains
    ``(Kp*, Kd*) x 2, (dKp_scale, dKd_scale) x 2`` (:func:`tuning.fuzzy_params`)."""
    v = [10.0 ** e for e in x]
    s, e = v[:4], v[4:]
    return (s[0], s[1], e[0], e[1], s[2] * s[0] / 10.0, s[3], e[2] * e[0] / 10.0, e[3])


def adaptive_params(x: Sequence[float]):
    from cosim.studies import tuning as tc
    return tc.fuzzy_params(_base(), adaptive_gains(x))


def box_of(design: str, x: Sequence[float]):
    from cosim.studies import tuning as tc
    if design == "fixed":
        return tc.point_box([10.0 ** v for v in x])
    return tc.fuzzy_box(adaptive_gains(x))


def names(design: str) -> List[str]:
    if design == "fixed":
        return [f"{j}.{k}" for j in JOINTS for k in ("Kp", "Kd")]
    return [f"{j}.{k}" for j in JOINTS for k in ("Kp_star", "Kd_star", "authority",
                                                   "dKd_scale")]


def bounds(design: str) -> List[Tuple[float, float]]:
    keys = [n.split(".", 1)[1] for n in names(design)]
    return [(math.log10(BOUNDS[k][0]), math.log10(BOUNDS[k][1])) for k in keys]


# ================================================================================ a candidate
def simulate_cell(params, cell):
    """One cell in the monolithic loop (:func:`cosim.studies.tuning.simulate`, the pick-up
    with its load change)."""
    from cosim.studies import tuning as tc
    _, m0, m1, t_pick = cell
    if t_pick is None:
        return tc.simulate(params, m0)
    return tc.simulate(params, m0, pickup=(t_pick, m1))


def evaluate_task(task: dict, shared=None) -> dict:
    """One candidate (in a worker): the robust check, then the four cells."""
    from cosim.studies import tuning as tc
    design, x = task["design"], task["x"]
    base = _base()
    Kp2, Ki2 = tc.pi_gains(base)
    box = box_of(design, x)
    radius = 0.0
    for m in LOADS:                 # the loads in turn, each stopping at the first failure
        radius = max(radius, tc.robust_radius(m, box, Kp2, Ki2, stop_at=1.0))
        if radius >= 1.0:
            break
    out = dict(key=task["key"], status="ok", radius=float(radius), x=list(x))
    if not radius < 1.0:
        out["J"] = 1e2 * (1.0 + min(radius, 10.0))
        return out
    params = fixed_params(x) if design == "fixed" else adaptive_params(x)
    cells = []
    for cell in CELLS:
        try:
            run = simulate_cell(params, cell)
        except tc.plant.DivergenceError as err:
            out.update(J=1e3, message=f"{cell[0]}: {err}")
            return out
        F = np.hypot(run.F[:, 0], run.F[:, 1]) if run.F is not None else np.array([math.nan])
        cells.append(dict(cell=cell[0], position=run.rms_position.tolist(),
                          torque=run.rms_torque.tolist(), peak_force=float(np.max(F)),
                          span=[float(run.Kp[:, k].max() / run.Kp[:, k].min()) for k in (0, 1)],
                          saturated=float(np.mean(np.abs(run.U) >= params.U_max))))
    J = float(np.mean([sum(c["position"]) for c in cells]))
    shortfall = 0.0
    if design == "adaptive":
        shortfall = sum(max(0.0, MIN_SPAN - s) for s in cells[0]["span"])
    out.update(J=J + SPAN_PENALTY * shortfall, J_rms=J, cells=cells, shortfall=shortfall)
    return out


class Objective:
    """``J`` of a population (``vectorized``): one batch of tasks per generation."""

    def __init__(self, design: str, executor, bar=None):
        self.design, self.executor, self.bar = design, executor, bar
        self.records: List[dict] = []
        self.cache: Dict[tuple, dict] = {}

    def evaluate(self, xs: List[Sequence[float]]) -> List[dict]:
        keys = [tuple(float(v) for v in x) for x in xs]
        new = list(dict.fromkeys(k for k in keys if k not in self.cache))
        tasks = [dict(key=str(i), design=self.design, x=list(k)) for i, k in enumerate(new)]
        for idx, res in batch.map_tasks(self.executor, evaluate_task, tasks,
                                        on_error=lambda t, m: dict(key=t["key"], status="failed",
                                                                   J=1e3, message=m),
                                        bar=self.bar):
            self.cache[new[idx]] = res
            self.records.append(res)
        return [self.cache[k] for k in keys]

    def __call__(self, X):
        X = np.atleast_2d(np.asarray(X, float))
        return np.array([r["J"] for r in self.evaluate([X[:, s] for s in range(X.shape[1])])])


def start_point(design: str) -> np.ndarray:
    """The start DE gets as a member of its first population: the common PD of the tuned
    file (fixed), :data:`ADAPTIVE_START` with the least authority (adaptive)."""
    from cosim.studies import tuning as tc
    t = tc.ctl.load_tuned_gains()
    if design == "fixed":
        g = tc.entry_gains(t["common_pd"])
        return np.log10(g)
    x = []
    for j in JOINTS:
        x += [*ADAPTIVE_START[j], MIN_AUTHORITY, BOUNDS["dKd_scale"][0]]
    lb, ub = zip(*bounds(design))
    return np.clip(np.log10(x), lb, ub)


def tune(design: str, executor, seed: int = 1, progress=None) -> dict:
    """DE over one design; the record: best x, J, cells, evaluations, time."""
    from scipy.optimize import differential_evolution
    popsize, maxiter = BUDGET[design]
    b = bounds(design)
    n = popsize * len(b)
    bar = batch.progress_bar(n * (maxiter + 1), f"{design} design (seed {seed})", progress)
    obj = Objective(design, executor, bar)
    t0 = _time.perf_counter()
    try:
        res = differential_evolution(obj, b, maxiter=maxiter, popsize=popsize,
                                     rng=np.random.default_rng(seed), polish=False,
                                     init="latinhypercube", x0=start_point(design),
                                     vectorized=True, updating="deferred", tol=1e-6)
    finally:
        if bar is not None:
            bar.close()
    best = obj.evaluate([res.x])[0]
    return dict(design=design, seed=seed, names=names(design), x=[float(v) for v in res.x],
                gains=[float(10.0 ** v) for v in res.x], J=best["J"], J_rms=best.get("J_rms"),
                radius=best["radius"], cells=best.get("cells"), nfev=len(obj.records),
                passed=sum(r.get("radius", 2.0) < 1.0 for r in obj.records),
                wall_time_s=_time.perf_counter() - t0, popsize=popsize, maxiter=maxiter,
                population=n, message=str(res.message))


# ================================================================================ the study
def run_study(out_dir, jobs: int = 2, progress=None, write_tuned: bool = False) -> Path:
    """Both designs (the fixed one twice, for the optimiser's spread); adaptation.md,
    adaptation.json, adaptation.csv; with ``write_tuned`` the adaptive design into
    controller_fmu/tuned_gains.toml."""
    from cosim.studies.executors import make_executor
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = _time.perf_counter()
    with make_executor(jobs if jobs > 1 else 0) as ex:
        adaptive = tune("adaptive", ex, 1, progress)
        fixed = [tune("fixed", ex, seed, progress) for seed in (1, 2)]
        how = ex.describe()
    wall = _time.perf_counter() - t0
    rec = dict(adaptive=adaptive, fixed=fixed, wall_time_s=wall, executor=how,
               budget={k: dict(popsize=p, maxiter=m) for k, (p, m) in BUDGET.items()})
    rec.update(compare(adaptive, fixed))
    (out / "adaptation.json").write_text(json.dumps(rec, indent=1) + "\n")
    write_csv(out / "adaptation.csv", rec)
    path = write_summary(out / "adaptation.md", rec)
    if write_tuned:
        write_tuned_gains(rec)
    return path


def write_tuned_gains(rec: dict, path: Optional[Path] = None) -> Path:
    """The adaptive design as the shipped fuzzy PD: ``[fuzzy_pd]``'s ``Kp*, Kd*, dKp_scale,
    dKd_scale`` (the input scalings kept), its delay margins, and ``[adaptation]`` (the study's
    best fixed PD, both J, the budget); every other table (the common PD the supervisor's
    fallback law reads, the per-case PDs, the PI) and the leading comments kept."""
    import copy
    import datetime
    from cosim.studies import tuning as tc
    path = Path(path) if path is not None else Path(tc.ctl.TUNED_GAINS_FILE)
    old = tc.ctl.load_tuned_gains(path)
    new = copy.deepcopy(old)
    g = adaptive_gains(rec["adaptive"]["x"])
    for k, j in enumerate(JOINTS):
        new["fuzzy_pd"][j].update(Kp_star=float(g[2 * k]), Kd_star=float(g[2 * k + 1]),
                                  dKp_scale=float(g[4 + 2 * k]), dKd_scale=float(g[5 + 2 * k]))
    Kp2, Ki2 = tc.pi_gains(tc.base_from(new))
    box = tc.fuzzy_box(g)
    margins = [1e3 * tc.delay_margin(m, box, Kp2, Ki2) for m in LOADS]
    new.setdefault("delay_margin_ms", {})["fuzzy"] = margins
    best = next(r for r in rec["fixed"] if r["seed"] == rec["best_fixed_seed"])
    fixed = best["gains"]
    new["adaptation"] = dict(
        fixed_pd={"shoulder": {"Kp": fixed[0], "Kd": fixed[1]},
                  "elbow": {"Kp": fixed[2], "Kd": fixed[3]}},
        J_adaptive=float(rec["adaptive"]["J"]), J_fixed=float(best["J"]),
        noise=float(rec["noise"]), robust_radius_adaptive=float(rec["adaptive"]["radius"]),
        kp_span_default=[float(v) for v in (rec["adaptive"]["cells"] or [{}])[0].get(
            "span", [math.nan, math.nan])],
        budget={k: [int(p), int(m)] for k, (p, m) in BUDGET.items()})
    header = [f"[fuzzy_pd] Kp_star, Kd_star, dKp_scale, dKd_scale, [delay_margin_ms] fuzzy and "
              f"[adaptation] written by",
              "    .venv/bin/python cosim/run.py paper --adaptation --write-tuned",
              f"on {datetime.date.today().isoformat()} (cosim/studies/adaptation.py: one design "
              "robust over 0-10 kg and the load",
              "pick-up, with the authority to span its Kp 2 : 1; the best fixed PD tuned the same "
              "way in [adaptation]).",
              "Delay margins of that design: " + ", ".join(
                  f"{m:g} kg {v:.3f} ms" for m, v in zip(LOADS, margins))
              + " (goal >= 1 step = 1 ms).", ""]
    header += [ln for ln in report.leading_comments(path)]
    report.write_toml(path, header, [((), new)])
    # the per-case RMS the file records (tests reproduce them) of the new fuzzy design
    for entry, row in zip(new["conventional_pd"], tc.evaluate(path)):
        for kind, key in (("fuzzy", "fuzzy"), ("pd", "pd"), ("common", "common_pd")):
            if kind in row and "rms" in entry:
                entry["rms"][f"position_{key}"] = [float(v) for v in row[kind]["rms_position"]]
                entry["rms"][f"torque_{key}"] = [float(v) for v in row[kind]["rms_torque"]]
    return report.write_toml(path, header, [((), new)])


def compare(adaptive: dict, fixed: Sequence[dict]) -> dict:
    """The comparison: the best fixed design, the optimiser's spread (noise), the gain of
    the adaptation per cell (fixed / adaptive position RMS, both joints summed)."""
    best = min(fixed, key=lambda r: r["J"])
    Js = [r["J"] for r in fixed]
    noise = (max(Js) - min(Js)) / min(Js) if min(Js) > 0 else math.nan
    per_cell = []
    for a, f in zip(adaptive.get("cells") or [], best.get("cells") or []):
        pa, pf = sum(a["position"]), sum(f["position"])
        per_cell.append(dict(cell=a["cell"], adaptive=pa, fixed=pf, gain=pf / pa,
                             torque_gain=sum(f["torque"]) / sum(a["torque"])))
    pays = [c["cell"] for c in per_cell if c["gain"] > 1.0 + noise]
    return dict(best_fixed_seed=best["seed"], noise=noise, per_cell=per_cell, pays=pays,
                J_gain=best["J"] / adaptive["J"] if adaptive["J"] > 0 else math.nan)


def write_csv(path: Path, rec: dict) -> Path:
    import csv
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["cell", "design", "position_shoulder", "position_elbow", "torque_shoulder",
                    "torque_elbow", "peak_force_N", "Kp_span_shoulder", "Kp_span_elbow",
                    "saturated_share"])
        best = next(r for r in rec["fixed"] if r["seed"] == rec["best_fixed_seed"])
        for label, r in (("adaptive", rec["adaptive"]), ("fixed", best)):
            for c in r.get("cells") or []:
                w.writerow([c["cell"], label, *map(repr, c["position"]), *map(repr, c["torque"]),
                            repr(c["peak_force"]), *map(repr, c["span"]), repr(c["saturated"])])
    return path


_f = report.fmt_finite


def verdict(rec: dict) -> str:
    """The study's verdict in one sentence, from its numbers."""
    if rec["pays"]:
        return (f"the adaptation beats the best fixed PD by more than the optimiser's spread "
                f"({_f(100 * rec['noise'], 2)} %) in {', '.join(rec['pays'])}")
    return ("the adaptation does not beat the best fixed PD by more than the optimiser's "
            f"spread ({_f(100 * rec['noise'], 2)} % of J) in any cell: over 0–10 kg and the "
            "load pick-up, a fixed PD tuned the same way does as well or better")


def write_summary(path: Path, rec: dict) -> Path:
    a = rec["adaptive"]
    best = next(r for r in rec["fixed"] if r["seed"] == rec["best_fixed_seed"])
    L = ["# Can the adaptation pay? The best adaptive design against the best fixed PD\n",
         "Generated by `python cosim/run.py paper --adaptation` (`cosim/studies/adaptation.py`): "
         "one design for 0, 5 and 10 kg at 1/3 Hz and the load pick-up (0 → 5 kg at 1.5 s), "
         "A = π/3, 3 s at 1 ms, monolithic loop; both designs minimise the mean over the four "
         "cells of the position RMS of both joints, subject to robust stability of every gain "
         "they can reach at 0, 5 and 10 kg (gain margin 1.25, one step of extra delay), by "
         "seeded differential evolution in log gains.\n",
         f"- Budget: adaptive popsize {a['popsize']} × {len(a['names'])} parameters, "
         f"{a['maxiter']} generations ({a['nfev']} candidates, {a['passed']} robustly stable); "
         f"fixed popsize {best['popsize']} × {len(best['names'])}, {best['maxiter']} generations, "
         f"twice (seeds 1, 2: " + ", ".join(f"{r['nfev']} candidates" for r in rec["fixed"])
         + f"); {rec['wall_time_s']:.0f} s on {rec['executor']}.",
         f"- The adaptive design's authority: the reachable Kp spans at least "
         f"1 : {1 + MIN_AUTHORITY:g}; a scheduled Kp spanning less than {MIN_SPAN:g} : 1 over "
         f"the 0 kg run costs {SPAN_PENALTY:g} per unit short.",
         f"- Noise (the optimiser's spread): the fixed design's best J over two seeds differs "
         f"by {_f(100 * rec['noise'], 3)} %.\n",
         "| design | gains | J [rad] | worst robust radius |", "|---|---|---|---|"]
    for label, r in [("adaptive", a)] + [(f"fixed (seed {x['seed']})", x) for x in rec["fixed"]]:
        g = ", ".join(f"{n} {_f(v)}" for n, v in zip(r["names"], r["gains"]))
        L.append(f"| {label} | {g} | {_f(r['J'])} | {_f(r['radius'], 6)} |")
    L += ["", "Per cell, position RMS (shoulder + elbow) [rad], the adaptation's gain = fixed / "
          "adaptive (> 1: the adaptation pays), interaction torque likewise, the adaptive "
          "design's scheduled Kp span (max/min) and both peak forces:\n",
          "| cell | adaptive | fixed | gain (position) | gain (torque) | scheduled Kp span "
          "shoulder / elbow | peak force adaptive / fixed [N] |", "|---|---|---|---|---|---|---|"]
    for c, ca, cf in zip(rec["per_cell"], a.get("cells") or [], best.get("cells") or []):
        L.append(f"| {c['cell']} | {_f(c['adaptive'])} | {_f(c['fixed'])} | {_f(c['gain'], 3)} | "
                 f"{_f(c['torque_gain'], 3)} | {_f(ca['span'][0], 3)} / {_f(ca['span'][1], 3)} | "
                 f"{_f(ca['peak_force'])} / {_f(cf['peak_force'])} |")
    L += ["", f"**Verdict**: {verdict(rec)}.", ""]
    doc = report.Markdown()
    doc.extend(L)
    return doc.write(path)
