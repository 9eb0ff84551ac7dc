"""Can the adaptation pay? The best adaptive design against the best fixed PD, both robust over
0-10 kg and the load pick-up, safe for the wearer, tuned by the same optimiser under the same
constraints.

    python cosim/run.py paper --adaptation [--out out/adaptation] [--jobs 2] [--write-tuned]

The situation where a gain schedule can pay: **one** design for every load, 0, 5 and 10 kg at
1/3 Hz and the load picked up mid-run (0 -> 5 kg at 1.5 s, the ``pickup`` scenario), A = pi/3,
3 s at 1 ms, in the monolithic loop (the FMUs' timing; the co-simulation equals it), the
wearer's motion with its smooth onset (``human_fmu/README.md`` Eq. H4).

* **fixed**: the conventional PD, ``(Kp, Kd)`` per joint (4 numbers);
* **adaptive**: the paper's fuzzy PD with its inference as it is (Table 1, five triangular
  sets, the centroid: ``controller_fmu/fuzzypd_rules.py``), only its parameters searched: per
  joint the **box of the gains it can reach** (:func:`cosim.studies.tuning.reachable_box`),
  given by its upper corner ``(Kp_hi, Kd_hi)`` and its ratios ``Kp_ratio = Kp_hi / Kp_lo``
  (the scheduler's **authority**: the scheduled Kp can span at most this over a run) and
  ``Kd_ratio``, and an input scale ``c`` (both inputs scaled by ``c`` times the reference
  that maps the best fixed PD's 95th percentile of ``|T_HM|`` and ``|dT_HM/dt|`` over the
  0 kg run onto the universe's end; 10 numbers). The upper corner is searched near the best
  fixed PD (:data:`CORNER_BOUNDS`, relative to it): the robustly stable region is a thin band
  in Kd, and at 10 kg the shoulder's Kp may not exceed the elbow's by much.

Objective of both: the mean over the four cells of the position RMS (Eq. 16) of both joints.
Constraints of both, in this order (a candidate that fails one is not simulated further and
costs the tier of the first it fails, so that the search ranks what fails by how far):

1. robust stability of every gain the design can reach at 0, 5 and 10 kg
   (:func:`cosim.studies.tuning.robust_radius`: the gain vector scaled by 1/1.25, 1, 1.25, at
   the controller's delay and one step more): else ``UNSTABLE + radius``;
2. the wearer safe: the peak cuff force ``|F_HM|`` over the whole run (the onset included) at
   most :data:`F_LIMIT` in every cell (ISO/TS 15066's 150 N for the upper arm, the
   supervisor's default ``F_max``, over its margin of 1.25: a nominal run must not come near a
   trip), and at most the limit itself in the :data:`SAFETY_CELLS` (the robustness map's
   fastest motion at 8 and 10 kg: no trip there either); the 10 kg cell runs first: else
   ``UNSAFE + peak / F_LIMIT``;
3. (adaptive) the authority used: the scheduled Kp spans at least :data:`MIN_SPAN` over the
   0 kg run at both joints: else ``SHORT + shortfall + J / 10`` (``shortfall = MIN_SPAN -``
   the smaller span of the two), so that, if no design reaches it with the rest, the search
   ends at the largest span both joints reach (ties to the better tracking).

Optimiser of both: scipy's ``differential_evolution`` (seeded, log search, ``polish =
False``, one generation one batch of tasks on the executor: :func:`cosim.studies.batch.map_tasks`)
from a **first population of the best points of a screening** (a Latin hypercube of
:data:`BUDGET` ``screen`` points and the design's start, the best ``population`` of them by
the tiers above: feasible points where the screening found them), ``generations``
generations. The budget (candidates, CPU seconds, wall time) is in the study's output.

The "noise": the deterministic runs have none; what limits a comparison is the optimiser's
convergence, so the fixed design is tuned twice (seeds 1 and 2) and the spread of its best J
is the resolution of the comparison. The adaptation "pays" where it beats the fixed design by
more than that.

The cells, limits, cost tiers, budget and bounds are :mod:`cosim.studies.adaptation_spec`
(which the report imports too, not this module); the outputs
:mod:`cosim.studies.adaptation_report`.
"""
from __future__ import annotations

import json
import math
import sys
import time as _time
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from cosim.studies import batch, report
# (SUPERVISOR_MARGIN too, so that adaptation.SUPERVISOR_MARGIN goes on working)
from cosim.studies.adaptation_spec import (ADAPTIVE_KEYS, BOUNDS, BUDGET, CELLS,
                                           CORNER_BOUNDS, EVAL_ORDER, F_LIMIT, ISO_F_MAX,
                                           JOINTS, LOADS, MIN_SPAN, SAFETY_CELLS, SHORT,
                                           SUPERVISOR_MARGIN, UNSAFE, UNSTABLE)


# ================================================================================ designs
def _base():
    from cosim.studies import tuning as tc
    return tc.base_from(tc.ctl.load_tuned_gains())


def fixed_params(x: Sequence[float]):
    """``x`` = log10 (Kp, Kd) x 2 -> the conventional PD."""
    from cosim.studies import tuning as tc
    return tc.pd_params(_base(), [10.0 ** v for v in x])


def adaptive_gains(x: Sequence[float], ref: Sequence[float]
                   ) -> Tuple[Tuple[float, ...], Tuple[float, ...]]:
    """``x`` = log10 (Kp_hi, Kp_ratio, Kd_hi, Kd_ratio, c) x 2, ``ref`` the reference input
    scalings ``(Te_scale, dTe_scale) x 2`` -> the fuzzy gains ``(Kp*, Kd*) x 2, (dKp_scale,
    dKd_scale) x 2`` (:func:`tuning.fuzzy_params`) and the input scalings (``c`` x ``ref``).

    The reachable Kp is ``Kp* + dKp_scale [dKp_lo, dKp_hi]`` (:func:`tuning.output_reach`);
    ``Kp_hi`` is its top, ``Kp_hi / Kp_ratio`` its bottom (the same for Kd)."""
    from cosim.studies import tuning as tc
    from controller_fmu import fuzzypd_rules as rules
    v = [10.0 ** e for e in x]
    g, inputs = [0.0] * 8, []
    for k, spec in enumerate((rules.SHOULDER_FUZZY, rules.ELBOW_FUZZY)):
        kp_hi, kp_ratio, kd_hi, kd_ratio, c = v[5 * k:5 * k + 5]
        (p_lo, p_hi), (d_lo, d_hi) = tc.output_reach(spec)
        s_p = kp_hi * (1.0 - 1.0 / kp_ratio) / (p_hi - p_lo)
        s_d = kd_hi * (1.0 - 1.0 / kd_ratio) / (d_hi - d_lo)
        g[2 * k], g[2 * k + 1] = kp_hi / kp_ratio - s_p * p_lo, kd_hi / kd_ratio - s_d * d_lo
        g[4 + 2 * k], g[5 + 2 * k] = s_p, s_d
        inputs += [c * ref[2 * k], c * ref[2 * k + 1]]
    return tuple(g), tuple(inputs)


def adaptive_params(x: Sequence[float], ref: Sequence[float]):
    from cosim.studies import tuning as tc
    g, inputs = adaptive_gains(x, ref)
    return tc.fuzzy_params(_base(), g, inputs)


def box_of(design: str, x: Sequence[float], ref: Sequence[float] = (1.0,) * 4):
    from cosim.studies import tuning as tc
    if design == "fixed":
        return tc.point_box([10.0 ** v for v in x])
    return tc.reachable_box(adaptive_gains(x, ref)[0])


def names(design: str) -> List[str]:
    keys = ("Kp", "Kd") if design == "fixed" else ADAPTIVE_KEYS
    return [f"{j}.{k}" for j in JOINTS for k in keys]


def bounds(design: str, corner: Optional[Sequence[float]] = None) -> List[Tuple[float, float]]:
    """log10 bounds; the adaptive design's upper corner relative to ``corner``, the best
    fixed PD's ``(Kp, Kd) x 2``."""
    if design == "fixed":
        return [(math.log10(BOUNDS[k][0]), math.log10(BOUNDS[k][1]))
                for _ in JOINTS for k in ("Kp", "Kd")]
    out = []
    for k, _ in enumerate(JOINTS):
        for key in ADAPTIVE_KEYS:
            if key in CORNER_BOUNDS:
                c = corner[2 * k + (0 if key == "Kp_hi" else 1)]
                lo, hi = (c * f for f in CORNER_BOUNDS[key])
            else:
                lo, hi = BOUNDS[key]
            out.append((math.log10(lo), math.log10(hi)))
    return out


def input_reference(run) -> Tuple[float, ...]:
    """The input scalings ``(Te_scale, dTe_scale) x 2`` mapping the 95th percentile of
    ``|T_HM|`` and ``|dT_HM/dt|`` (backward difference) of ``run`` onto each universe's end."""
    from controller_fmu import fuzzypd_rules as rules
    from cosim.studies import tuning as tc
    D = np.abs(np.diff(run.THM, axis=0)) / tc.H
    out = []
    for k, spec in enumerate((rules.SHOULDER_FUZZY, rules.ELBOW_FUZZY)):
        out.append(spec.T_e[1] / float(np.percentile(np.abs(run.THM[:, k]), 95.0)))
        out.append(spec.dT_e[1] / float(np.percentile(D[:, k], 95.0)))
    return tuple(out)


# ================================================================================ a candidate
def simulate_cell(params, cell):
    """One cell in the monolithic loop (:func:`cosim.studies.tuning.simulate`, the pick-up
    with its load change)."""
    from cosim.studies import tuning as tc
    _, m0, m1, t_pick, *frequency = cell
    f = frequency[0] if frequency else 1.0 / 3.0
    if t_pick is None:
        return tc.simulate(params, m0, frequency=f)
    return tc.simulate(params, m0, frequency=f, pickup=(t_pick, m1))


def peak_force(run) -> float:
    """The largest cuff force ``|F_HM| = hypot(Fx, Fy)`` over every row of a run [N]."""
    return float(np.max(np.hypot(run.F[:, 0], run.F[:, 1])))


def cell_record(cell, run, params) -> dict:
    return dict(cell=cell[0], position=run.rms_position.tolist(),
                torque=run.rms_torque.tolist(), peak_force=peak_force(run),
                span=[float(run.Kp[:, k].max() / run.Kp[:, k].min()) for k in (0, 1)],
                saturated=float(np.mean(np.abs(run.U) >= params.U_max)))


def evaluate_task(task: dict, shared=None) -> dict:
    """One candidate (in a worker): the robust check, then the cells (:data:`EVAL_ORDER`),
    each constraint ending the evaluation at its first failure (the module's tiers)."""
    from cosim.studies import tuning as tc
    cpu0 = _time.process_time()
    design, x = task["design"], task["x"]
    ref = task.get("ref", (1.0,) * 4)
    base = _base()
    Kp2, Ki2 = tc.pi_gains(base)
    box = box_of(design, x, ref)
    radius = 0.0
    for m in LOADS:                 # the loads in turn, each stopping at the first failure
        radius = max(radius, tc.robust_radius(m, box, Kp2, Ki2, stop_at=1.0))
        if radius >= 1.0:
            break
    out = dict(key=task["key"], status="ok", radius=float(radius), x=list(x), stable=False,
               safe=False, authority=[float(hi / lo) for lo, hi in box[0::2]])

    def done(**kw):
        out.update(kw, cpu_s=_time.process_time() - cpu0)
        return out

    if not radius < 1.0:
        return done(J=UNSTABLE + min(radius, 10.0))
    out["stable"] = True
    params = fixed_params(x) if design == "fixed" else adaptive_params(x, ref)
    cells: Dict[int, dict] = {}
    for i in EVAL_ORDER:
        try:
            run = simulate_cell(params, CELLS[i])
        except tc.plant.DivergenceError as err:
            return done(J=UNSAFE + 10.0, message=f"{CELLS[i][0]}: {err}")
        cells[i] = cell_record(CELLS[i], run, params)
        if cells[i]["peak_force"] > F_LIMIT:
            return done(J=UNSAFE + min(cells[i]["peak_force"] / F_LIMIT, 9.99),
                        unsafe_cell=CELLS[i][0], peak_force=cells[i]["peak_force"],
                        span=cells.get(0, {}).get("span"))
        if i == 0 and design == "fixed":
            out["input_reference"] = list(input_reference(run))
        if i == EVAL_ORDER[0] and task.get("map_corner"):   # force-only, after the heaviest
            for safety in SAFETY_CELLS:
                name = safety[0]
                try:
                    peak = peak_force(simulate_cell(params, safety))
                except tc.plant.DivergenceError as err:
                    return done(J=UNSAFE + 10.0, message=f"{name}: {err}")
                out.setdefault("safety_cells", {})[name] = peak
                if peak > ISO_F_MAX:
                    return done(J=UNSAFE + min(peak / F_LIMIT, 9.99), unsafe_cell=name,
                                peak_force=peak)
    out["safe"] = True
    cells = [cells[i] for i in range(len(CELLS))]
    J = float(np.mean([sum(c["position"]) for c in cells]))
    shortfall = 0.0
    if design == "adaptive":
        shortfall = max(0.0, MIN_SPAN - min(cells[0]["span"]))
    return done(J=J if shortfall == 0.0 else SHORT + shortfall + 0.1 * J, J_rms=J, cells=cells,
                shortfall=shortfall, peak_force=max(c["peak_force"] for c in cells),
                span=cells[0]["span"])


class Objective:
    """``J`` of a population (``vectorized``): one batch of tasks per generation; every
    candidate's record kept (``records``), each evaluated once (``cache``)."""

    def __init__(self, design: str, executor, bar=None, ref: Sequence[float] = (1.0,) * 4,
                 map_corner: bool = False):
        self.design, self.executor, self.bar, self.ref = design, executor, bar, list(ref)
        self.map_corner = map_corner
        self.records: List[dict] = []
        self.cache: Dict[tuple, dict] = {}

    def evaluate(self, xs: List[Sequence[float]]) -> List[dict]:
        keys = [tuple(float(v) for v in x) for x in xs]
        new = list(dict.fromkeys(k for k in keys if k not in self.cache))
        tasks = [dict(key=str(i), design=self.design, x=list(k), ref=self.ref,
                      map_corner=self.map_corner) for i, k in enumerate(new)]
        for idx, res in batch.map_tasks(self.executor, evaluate_task, tasks,
                                        on_error=lambda t, m: dict(key=t["key"], status="failed",
                                                                   J=2 * UNSTABLE, message=m,
                                                                   x=t["x"]),
                                        bar=self.bar):
            self.cache[new[idx]] = res
            self.records.append(res)
        return [self.cache[k] for k in keys]

    def __call__(self, X):
        X = np.atleast_2d(np.asarray(X, float))
        return np.array([r["J"] for r in self.evaluate([X[:, s] for s in range(X.shape[1])])])


def start_point(design: str, corner: Optional[Sequence[float]] = None) -> np.ndarray:
    """The design's start, a member of the screening: the common PD of the tuned file
    (fixed); the upper corner at the best fixed PD ``corner``, the least authority that can
    span :data:`MIN_SPAN`, a narrow Kd box, the reference input scale (adaptive)."""
    from cosim.studies import tuning as tc
    if design == "fixed":
        return np.log10(tc.entry_gains(tc.ctl.load_tuned_gains()["common_pd"]))
    x = []
    for k, _ in enumerate(JOINTS):
        x += [corner[2 * k], 1.01 * MIN_SPAN, corner[2 * k + 1], 1.2, 1.0]
    lb, ub = zip(*bounds(design, corner))
    return np.clip(np.log10(x), lb, ub)


def screening(obj: Objective, b: Sequence[Tuple[float, float]], starts: Sequence[np.ndarray],
              n: int, keep: int, seed: int) -> np.ndarray:
    """DE's first population: the ``keep`` best (by J, the tiers) of ``starts`` and a Latin
    hypercube of ``n`` points in the bounds ``b``, evaluated as one batch."""
    from scipy.stats import qmc
    lo, hi = np.array(b).T
    pts = qmc.scale(qmc.LatinHypercube(d=len(b), rng=np.random.default_rng(seed)).random(n),
                    lo, hi)
    xs = [np.asarray(s, float) for s in starts] + list(pts)
    J = [r["J"] for r in obj.evaluate(xs)]
    order = np.argsort(J, kind="stable")[:keep]
    return np.array([xs[i] for i in order])


def tune(design: str, executor, seed: int = 1, progress=None,
         corner: Optional[Sequence[float]] = None,
         ref: Sequence[float] = (1.0,) * 4, map_corner: bool = False) -> dict:
    """Screening, then DE over one design; the record: best x, J, cells, the best J after
    each generation, the candidates (how many stable, safe), CPU seconds and wall time."""
    from scipy.optimize import differential_evolution
    bud = BUDGET[design]
    b = bounds(design, corner)
    total = bud["screen"] + 1 + bud["population"] * bud["generations"]
    bar = batch.progress_bar(total, f"{design} design (seed {seed})", progress)
    obj = Objective(design, executor, bar, ref, map_corner)
    history: List[float] = []
    t0 = _time.perf_counter()
    try:
        init = screening(obj, b, [start_point(design, corner)], bud["screen"],
                         bud["population"], seed)
        history.append(float(min(obj.cache[tuple(float(v) for v in x)]["J"] for x in init)))

        def generation(intermediate_result):
            history.append(float(intermediate_result.fun))

        res = differential_evolution(obj, b, maxiter=bud["generations"], init=init,
                                     rng=np.random.default_rng(seed), polish=False,
                                     vectorized=True, updating="deferred", tol=0.0,
                                     callback=generation)
    finally:
        if bar is not None:
            bar.close()
    best = obj.evaluate([res.x])[0]
    recs = obj.records
    return dict(design=design, seed=seed, names=names(design), x=[float(v) for v in res.x],
                gains=[float(10.0 ** v) for v in res.x], J=best["J"], J_rms=best.get("J_rms"),
                radius=best.get("radius", math.inf), cells=best.get("cells"), span=best.get("span"),
                peak_force=best.get("peak_force"), ref=list(ref),
                input_reference=best.get("input_reference"), history=history,
                nfev=len(recs), stable=sum(bool(r.get("stable")) for r in recs),
                safe=sum(bool(r.get("safe")) for r in recs),
                spanning=sum(bool(r.get("safe")) and r.get("shortfall", 0.0) == 0.0
                             for r in recs),
                least_force=_least_force(recs), cpu_s=float(sum(r.get("cpu_s", 0.0)
                                                                for r in recs)),
                wall_time_s=_time.perf_counter() - t0, population=bud["population"],
                generations=bud["generations"], screen=bud["screen"],
                message=str(res.message))


def _least_force(records: Sequence[dict]) -> Optional[dict]:
    """Of the robustly stable candidates with the authority to span :data:`MIN_SPAN` at both
    joints (their reachable Kp's max / min), the one of least peak force (the largest of the
    cells it ran): why the span is not reached together with the force limit, when it is not."""
    able = [r for r in records if r.get("stable") and r.get("peak_force") is not None
            and min(r.get("authority") or [0.0]) >= MIN_SPAN]
    if not able:
        return None
    r = min(able, key=lambda r: r["peak_force"])
    return dict(n=len(able), peak_force=r["peak_force"], cell=r.get("unsafe_cell"),
                safe=bool(r.get("safe")), authority=r["authority"], span=r.get("span"),
                x=r["x"])


# ================================================================================ the study
def corner_peaks(design: str, x: Sequence[float], ref=(1.0,) * 4) -> Dict[str, float]:
    """A design's peak cuff force [N] in each of :data:`SAFETY_CELLS`."""
    params = fixed_params(x) if design == "fixed" else adaptive_params(x, ref)
    return {c[0]: peak_force(simulate_cell(params, c)) for c in SAFETY_CELLS}


def run_study(out_dir, jobs: int = 2, progress=None, write_tuned: bool = False,
              map_corner: bool = False) -> Path:
    """The fixed design twice (seeds 1, 2: the optimiser's spread), then the adaptive design
    around the best of them; adaptation.md, adaptation.json, adaptation.csv; with
    ``write_tuned`` the adaptive design into controller_fmu/tuned_gains.toml; with
    ``map_corner`` the :data:`SAFETY_CELLS` in both designs' force constraint."""
    from cosim.studies.executors import make_executor
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = _time.perf_counter()
    with make_executor(jobs if jobs > 1 else 0) as ex:
        fixed = [tune("fixed", ex, seed, progress, map_corner=map_corner) for seed in (1, 2)]
        best = min(fixed, key=lambda r: r["J"])
        if best.get("input_reference") is None:
            raise ValueError("no fixed PD met the constraints; nothing to compare with")
        adaptive = tune("adaptive", ex, 1, progress, corner=best["gains"],
                        ref=best["input_reference"], map_corner=map_corner)
        how = ex.describe()
    for r in [*fixed, adaptive]:
        r["corner_peaks"] = corner_peaks(r["design"], r["x"], r.get("ref") or
                                         best["input_reference"])
    wall = _time.perf_counter() - t0
    rec = dict(adaptive=adaptive, fixed=fixed, wall_time_s=wall, executor=how, jobs=jobs,
               cpu_s=adaptive["cpu_s"] + sum(r["cpu_s"] for r in fixed), F_limit=F_LIMIT,
               budget=BUDGET, map_corner=map_corner)
    rec.update(compare(adaptive, fixed))
    (out / "adaptation.json").write_text(json.dumps(report.jsonable(rec), indent=1) + "\n")
    from cosim.studies import adaptation_report
    adaptation_report.write_csv(out / "adaptation.csv", rec)
    path = adaptation_report.write_summary(out / "adaptation.md", rec)
    if write_tuned:
        write_tuned_gains(rec)
    return path


def write_tuned_gains(rec: dict, path: Optional[Path] = None) -> Path:
    """The adaptive design as the shipped fuzzy PD: ``[fuzzy_pd]``'s ``Kp*, Kd*, dKp_scale,
    dKd_scale, Te_scale, dTe_scale``, its delay margins (the reachable box), and
    ``[adaptation]`` (the study's best fixed PD, both J, the peak forces, the budget); every
    other table (the common PD the supervisor's fallback law reads, the per-case PDs, the PI)
    and the leading comments kept, the per-case RMS figures regenerated."""
    import copy
    import datetime
    from cosim.studies import tuning as tc
    path = Path(path) if path is not None else Path(tc.ctl.TUNED_GAINS_FILE)
    old = tc.ctl.load_tuned_gains(path)
    new = copy.deepcopy(old)
    a = rec["adaptive"]
    g, inputs = adaptive_gains(a["x"], a["ref"])
    for k, j in enumerate(JOINTS):
        new["fuzzy_pd"][j].update(Kp_star=float(g[2 * k]), Kd_star=float(g[2 * k + 1]),
                                  dKp_scale=float(g[4 + 2 * k]), dKd_scale=float(g[5 + 2 * k]),
                                  Te_scale=float(inputs[2 * k]),
                                  dTe_scale=float(inputs[2 * k + 1]))
    Kp2, Ki2 = tc.pi_gains(tc.base_from(new))
    box = tc.reachable_box(g)
    margins = [1e3 * tc.delay_margin(m, box, Kp2, Ki2) for m in LOADS]
    new.setdefault("delay_margin_ms", {})["fuzzy"] = margins
    best = next(r for r in rec["fixed"] if r["seed"] == rec["best_fixed_seed"])
    fixed = best["gains"]
    cells = a.get("cells") or []
    new["adaptation"] = dict(
        fixed_pd={"shoulder": {"Kp": fixed[0], "Kd": fixed[1]},
                  "elbow": {"Kp": fixed[2], "Kd": fixed[3]}},
        J_adaptive=float(a.get("J_rms") or a["J"]), J_fixed=float(best.get("J_rms")
                                                                    or best["J"]),
        noise=float(rec["noise"]), robust_radius_adaptive=float(a["radius"]),
        kp_reach={j: [float(box[2 * k][0]), float(box[2 * k][1])]
                  for k, j in enumerate(JOINTS)},
        kp_span_default=[float(v) for v in (a.get("span") or [math.nan, math.nan])],
        peak_force_N=[float(c["peak_force"]) for c in cells],
        cells=[c["cell"] for c in cells], F_limit_N=float(F_LIMIT),
        budget={k: [int(v["screen"]), int(v["population"]), int(v["generations"])]
                for k, v in BUDGET.items()})
    span = new["adaptation"]["kp_span_default"]
    header = [f"[fuzzy_pd] (all six per joint), [delay_margin_ms] fuzzy and [adaptation] "
              f"written by",
              "    .venv/bin/python cosim/run.py paper --adaptation --write-tuned",
              f"on {datetime.date.today().isoformat()} (cosim/studies/adaptation.py): one design "
              "robust over 0-10 kg and the load pick-up,",
              f"its peak cuff force <= {F_LIMIT:g} N in each; its scheduled Kp spans "
              f"{span[0]:.3g} : 1 (shoulder) and {span[1]:.3g} : 1 (elbow)",
              f"over the 0 kg run ({MIN_SPAN:g} : 1 asked); the best fixed PD tuned the same way "
              "in [adaptation]. The robust",
              "check is over the reachable gains (cosim/studies/tuning/ reachable_box: the "
              "centroid's range,",
              "1/12 to 11/12 of each output universe).",
              "Delay margins of that design: " + ", ".join(
                  f"{m:g} kg {v:.3f} ms" for m, v in zip(LOADS, margins))
              + " (goal >= 1 step = 1 ms).", ""]
    header += _tuner_header(path)
    report.write_toml(path, header, [((), new)])
    # the per-case RMS the file records (tests reproduce them) of the new fuzzy design
    for entry, row in zip(new["conventional_pd"], tc.evaluate(path)):
        for kind, key in (("fuzzy", "fuzzy"), ("pd", "pd"), ("common", "common_pd")):
            if kind in row and "rms" in entry:
                entry["rms"][f"position_{key}"] = [float(v) for v in row[kind]["rms_position"]]
                entry["rms"][f"torque_{key}"] = [float(v) for v in row[kind]["rms_torque"]]
    return report.write_toml(path, header, [((), new)])


#: the first line of the header tools/tune_controller.py writes: an earlier header of this
#: study above it is replaced
TUNER_HEADER = "Tuned gains of the FuzzyPDController"


def _tuner_header(path) -> List[str]:
    lines = report.leading_comments(path)
    k = next((i for i, ln in enumerate(lines) if ln.startswith(TUNER_HEADER)), 0)
    return lines[k:]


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
    J_a = adaptive.get("J_rms") or adaptive["J"]
    J_f = best.get("J_rms") or best["J"]
    return dict(best_fixed_seed=best["seed"], noise=noise, per_cell=per_cell, pays=pays,
                J_gain=J_f / J_a if J_a > 0 else math.nan)


# ================================================================================ the READMEs' command
def main(argv=None) -> int:
    """``python -m cosim.studies.adaptation --readme [adaptation.json]``: the READMEs' blocks
    from the study's record."""
    import argparse
    from cosim.core.ssp import ROOT
    from cosim.studies.adaptation_report import update_readme
    p = argparse.ArgumentParser(prog="python -m cosim.studies.adaptation",
                                description=main.__doc__.splitlines()[0])
    p.add_argument("--readme", action="store_true", required=True,
                   help="rewrite the adaptation blocks of README.md and controller_fmu/README.md")
    p.add_argument("record", nargs="?", default=str(ROOT / "out" / "adaptation" /
                                                    "adaptation.json"))
    args = p.parse_args(argv)
    try:
        rec = json.loads(Path(args.record).read_text())
    except (OSError, ValueError) as err:
        print(f"{p.prog}: error: {args.record}: {err}; run 'python cosim/run.py paper "
              "--adaptation' first", file=sys.stderr)
        return 2
    for readme in (ROOT / "README.md", ROOT / "controller_fmu" / "README.md"):
        print(f"{readme}: {'updated' if update_readme(readme, rec) else 'no adaptation block'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
