"""The nominal peak of every quantity the safety supervisor checks, and its margin to the limit.

    .venv/bin/python tools/supervisor_margins.py [--jobs 2] [--out out/supervisor_margins]
                                                 [--no-sensitivity | --no-retune]
                                                 [--iterations 160]

Every run is the default system (``fmus/ExoSystem.ssp``, the supervisor in it with its
default parameters), 3 s at 1 ms:

* ``paper``: every co-simulation run of the paper's protocol (``cosim/studies/paper.py``
  ``jobs_for``): 5 cases x {PD optimised, PD Ziegler-Nichols, fuzzy PD} x {A = pi/3, 3/pi} in
  Gauss-Seidel order, the pi/3 runs of the optimised PD and the fuzzy PD also in Jacobi order
  (40 runs);
* ``map``: the robustness map (``cosim/studies/sweeps/robustness.toml``, 60 runs);
* ``sensitivity``: the plants of ``cosim/studies/sensitivity.py`` (b in {0, 0.5, 1, 2} N.m.s/rad x
  Jr in {0, 0.01} kg.m2) x the paper's 5 cases x {Ziegler-Nichols and optimised PD re-tuned
  on the plant, the fixed fuzzy PD} (120 runs; the re-tuning is most of the time, ~15 min
  on two workers; its gains are kept in ``OUT/sensitivity_gains.json`` and reused);
* ``pickup``: the default motion with the load picked up mid-run, ``plant.m_load`` 0 -> 5 kg
  at 1.5 s (the master's timed event, ``Event.set``), fuzzy PD, optimised PD (0 kg gains) and
  Ziegler-Nichols PD (0 kg gains).

The supervisor runs with ``enforce = false`` (it reports a trip but does not act on it), so that
every trajectory is the nominal one to its end and the table also says in which runs the
default limits would have tripped. Each recorded run is replayed through the supervisor's own
residual functions to measure,
per check, the quantity it compares (README section 3): peak |F_HM|, |T_HM|, the q_M range,
|dq_M|, the longest bit-identical run of each sensor, the controller commands' longest age
(not saturated) and longest saturation, the largest plausibility residual as a fraction of
its tolerance, and the longest saturation against the wearer's growing torque (S11). Prints one table (also ``OUT/margins.md``, ``OUT/margins.json``) with the
worst run of each group, the threshold and the margin, and whether the supervisor FMU
tripped in any run. The shipped controller (the fuzzy PD) and the PD baselines get a table
each: the limits are set for the shipped controller, with no trip in its runs; a baseline's
trip says that baseline exceeds a limit (ISO/TS 15066's force at 10 kg, the
Ziegler-Nichols PD), which the paper report calls unsafe, not a reason to raise the limit.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time as _time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path
from typing import Dict, List, Sequence

from cosim import startup

startup.guard(__name__, "supervisor_margins.py")   # a Ctrl-C while importing: one line, 130
import numpy as np

from cosim.core.ssp import ROOT
from supervisor_fmu import safetysupervisor_model

JOINTS = ("shoulder", "elbow")
STEP = 1e-3
STOP = 3.0


# ------------------------------------------------------------------------------ one run
def measure(columns: List[str], data: np.ndarray, params=None) -> dict:
    """Per check, the quantity the supervisor compares, over every row of one run."""
    m = safetysupervisor_model
    p = params or m.SupervisorParameters()
    col = {c: k for k, c in enumerate(columns)}
    names = [("controller." if n.endswith(".U") else "plant.") + n for n, *_ in m.INPUTS]
    X = data[:, [col[n] for n in names]]
    t = data[:, 0]
    F = np.hypot(X[:, m.FX], X[:, m.FY])
    out = dict(F=float(F.max()), F_at=float(t[F.argmax()]))
    for j, joint in enumerate(JOINTS):
        out[f"{joint}.THM"] = float(np.abs(X[:, m.THM1 + j]).max())
        out[f"{joint}.q_min"] = float(X[:, m.Q1 + j].min())
        out[f"{joint}.q_max"] = float(X[:, m.Q1 + j].max())
        out[f"{joint}.dq"] = float(np.abs(X[:, m.DQ1 + j]).max())
    # (S6) the longest bit-identical run of any sensor, in sampling intervals
    same = X[1:, list(m.SENSORS)] == X[:-1, list(m.SENSORS)]
    longest = np.zeros(same.shape[1], dtype=int)
    run = np.zeros(same.shape[1], dtype=int)
    for row in same:
        run = np.where(row, run + 1, 0)
        longest = np.maximum(longest, run)
    out["frozen"] = int(longest.max())
    out["frozen_signal"] = m.INPUTS[m.SENSORS[int(longest.argmax())]][0]
    # (S7), (S8) the commands' age (not saturated) and saturation
    sat_limit = p.U_max * (1.0 - m.SAT_REL)
    for j, joint in enumerate(JOINTS):
        u = X[:, m.U1 + j]
        age = sat = 0.0
        changed, since, sign = t[0], math.nan, 0.0
        for k in range(len(t)):
            if k == 0 or u[k] != u[k - 1]:
                changed = t[k]
            if abs(u[k]) >= sat_limit:
                if sign != math.copysign(1.0, u[k]):
                    since, sign = t[k], math.copysign(1.0, u[k])
                sat = max(sat, t[k] - since)
            else:
                since, sign = math.nan, 0.0
                age = max(age, t[k] - changed)
        out[f"{joint}.age"] = age
        out[f"{joint}.saturated"] = sat
        # (S11) the longest run of samples saturated against the wearer's torque, growing
        thm = X[:, m.THM1 + j]
        grows = np.concatenate([[False], np.sign(u[1:]) * (thm[1:] - thm[:-1]) < 0.0])
        opposing = (np.abs(u) >= sat_limit) & (np.sign(u) * thm < -p.THM_opp) & grows
        longest_opp = streak = 0
        for bad in opposing:
            streak = streak + 1 if bad else 0
            longest_opp = max(longest_opp, streak)
        out[f"{joint}.opposes"] = longest_opp
    # (S9), (S10) plausibility residuals as a fraction of their tolerance
    thm = [0.0, 0.0]
    cur = [0.0, 0.0]
    sto = data[:, col["supervisor.shoulder.STO"]] if "supervisor.shoulder.STO" in col else \
        np.zeros(len(t))
    for k in range(len(t)):
        for j, (r, b) in enumerate(m.torque_residuals(p, X[k])):
            thm[j] = max(thm[j], abs(r) / b)
        if k and sto[k - 1] < 0.5:
            a, beta = m.armature_factors(p, t[k] - t[k - 1])
            for j, (r, b) in enumerate(m.current_residuals(p, a, beta, X[k - 1], X[k])):
                cur[j] = max(cur[j], abs(r) / b)
    for j, joint in enumerate(JOINTS):
        out[f"{joint}.THM_residual"] = thm[j]
        out[f"{joint}.iA_residual"] = cur[j]
    if "supervisor.tripped" in col:
        tripped = data[:, col["supervisor.tripped"]]
        out["tripped"] = bool(tripped.max() > 0.5)
        out["reason"] = int(data[-1, col["supervisor.reason"]])
    return out


# ------------------------------------------------------------------------------ the runs
def _task(task: dict) -> dict:
    """One run (in a worker); never raises."""
    from cosim.core.errors import CosimError
    from cosim.core.manipulators import Event
    from cosim.core.master import Experiment, Master
    from cosim.core.ssp import read
    settings = {**task["settings"], "supervisor.enforce": False}    # nominal to the end
    try:
        system = read(task["ssp"])
        events = [Event.set(*e) for e in task.get("events", ())]
        r = Master(system, settings,
                   Experiment(0.0, STOP, STEP, task.get("algorithm", "gauss-seidel")),
                   events=events).run()
        if r.failure is not None:
            return dict(group=task["group"], label=task["label"], shipped=shipped(task),
                        error=str(r.failure))
        columns, data = r.columns, r.data
    except CosimError as err:
        return dict(group=task["group"], label=task["label"], shipped=shipped(task),
                    error=str(err))
    return dict(group=task["group"], label=task["label"], shipped=shipped(task),
                **measure(columns, data))


def shipped(task: dict) -> bool:
    """The run is of the shipped controller -- the fuzzy PD with its own gains
    (``controller.fuzzy`` true, the FMU's default, and every other controller setting its
    default, the tuned value) -- not of
    a PD baseline or a variant of the fuzzy PD on other gains: the limits must hold for it
    with no trip."""
    from controller_fmu import fuzzypd_model
    default = fuzzypd_model.ControllerParameters().flat()
    settings = {k.split(".", 1)[1]: v for k, v in task["settings"].items()
                if k.startswith("controller.")}
    return settings.get("fuzzy", True) not in (False, "false", 0) and all(
        k == "fuzzy" or (k in default and v == default[k]) for k, v in settings.items())


def paper_tasks(ssp: str) -> List[dict]:
    from cosim.studies import paper
    runs, _ = paper.plan(Path(ssp))
    return [dict(group="paper", label="/".join(r.label), ssp=ssp, settings=r.settings,
                 algorithm=r.experiment.algorithm) for r in runs if r.kind == "cosim"]


def map_tasks(ssp: str) -> List[dict]:
    from cosim.studies import sweep
    from cosim.core.ssp import read
    spec = sweep.load_spec("robustness")
    runs = sweep.plan(spec, read(ssp), sweep.load_gains(spec.gains))
    return [dict(group="map", label=f"{r.controller} " + ", ".join(
        f"{k.split('.')[-1]}={v:.4g}" for k, v in sorted(r.params.items())), ssp=ssp,
        settings=r.settings, algorithm=r.experiment.algorithm) for r in runs]


def _pd_settings(gains: Sequence[float]) -> Dict[str, object]:
    s: Dict[str, object] = {"controller.fuzzy": False}
    for j, joint in enumerate(JOINTS):
        s[f"controller.{joint}.Kp_star"] = float(gains[2 * j])
        s[f"controller.{joint}.Kd_star"] = float(gains[2 * j + 1])
    return s


def _gains_task(task: dict) -> dict:
    from cosim.studies.sensitivity import sensitivity_task
    res = sensitivity_task(dict(task, iterations=task["iterations"]))
    return dict(key=task["key"], status=res["status"], message=res.get("message", ""),
                gains={k: res[k]["gains"] for k in ("zn", "optimised")}
                if res["status"] == "ok" else None)


def sensitivity_gains(out: Path, pool, iterations: int) -> Dict[str, dict]:
    """``{task key: {"zn": gains, "optimised": gains}}``, re-tuned on each plant (cached)."""
    from cosim.studies import sensitivity
    cache = out / "sensitivity_gains.json"
    known = json.loads(cache.read_text()) if cache.exists() else {}
    todo = [dict(t, iterations=iterations) for t in sensitivity.tasks() if t["key"] not in known]
    if todo:
        print(f"re-tuning the PD baselines on {len(todo)} (plant, case) pairs ...", flush=True)
        for res in pool.map(_gains_task, todo):
            if res["status"] == "ok":
                known[res["key"]] = res["gains"]
            else:
                print(f"  {res['key']}: {res['message']}", flush=True)
            cache.write_text(json.dumps(known, indent=1) + "\n")
    return known


def sensitivity_tasks(ssp: str, gains: Dict[str, dict]) -> List[dict]:
    from cosim.studies import sensitivity
    tasks = []
    for t in sensitivity.tasks():
        case = t["case"]
        base = {"human.amplitude": sensitivity.AMPLITUDE, "human.frequency": case["frequency"],
                "plant.m_load": case["m_load"], "plant.b": t["b"], "plant.Jr": t["Jr"]}
        runs = {"fuzzy": {"controller.fuzzy": True}}
        for name, g in (gains.get(t["key"]) or {}).items():
            runs[name] = _pd_settings(g)
        for name, s in runs.items():
            tasks.append(dict(group="sensitivity", label=f"{t['key']} {name}", ssp=ssp,
                              settings={**base, **s}))
    return tasks


def pickup_tasks(ssp: str) -> List[dict]:
    from cosim.studies import paper
    case = paper.CASES[0]                       # 0 kg, 1/3 Hz: the load comes on top
    base = {"human.amplitude": "pi/3", "human.frequency": "1/3", "plant.m_load": 0.0}
    runs = {"fuzzy": {"controller.fuzzy": True}}
    for baseline in ("optimised", "zn"):
        s, _ = paper.tuned_pd(case, baseline)
        if s is not None:
            runs[f"PD {baseline} (0 kg gains)"] = s
    return [dict(group="pickup", label=f"{name}, m_load 0 -> 5 kg at 1.5 s", ssp=ssp,
                 settings={**base, **s}, events=[(1.5, "plant.m_load", 5.0)])
            for name, s in runs.items()]


# ------------------------------------------------------------------------------ the table
#: (quantity key, label, threshold from the parameters, kind: "upper" peak <= limit, "lower"
#: value >= limit, "ratio" fraction of the tolerance)
def checks(p) -> List[tuple]:
    rows = [("F", "S2 \\|F_HM\\| [N]", p.F_max, "upper")]
    for j in JOINTS:
        rows.append((f"{j}.THM", f"S3 \\|T_HM\\| {j} [N.m]", getattr(p, f"{j}_THM_max"),
                     "upper"))
    for j in JOINTS:
        rows.append((f"{j}.q_min", f"S4 q_M {j} lowest [rad]", getattr(p, f"{j}_q_min"), "lower"))
        rows.append((f"{j}.q_max", f"S4 q_M {j} highest [rad]", getattr(p, f"{j}_q_max"),
                     "upper"))
    for j in JOINTS:
        rows.append((f"{j}.dq", f"S5 \\|dq_M\\| {j} [rad/s]", getattr(p, f"{j}_dq_max"), "upper"))
    rows.append(("frozen", "S6 longest bit-identical sensor run [intervals]", p.frozen_samples,
                 "below"))
    for j in JOINTS:
        rows.append((f"{j}.age", f"S7 command age, not saturated, {j} [s]", p.age_max, "upper"))
    for j in JOINTS:
        rows.append((f"{j}.saturated", f"S8 command at +-U_max, {j} [s]", p.sat_time_max,
                     "upper"))
    for j in JOINTS:
        rows.append((f"{j}.THM_residual", f"S9 T_HM residual / tolerance, {j}", 1.0, "upper"))
    for j in JOINTS:
        rows.append((f"{j}.iA_residual", f"S10 current residual / tolerance, {j}", 1.0,
                     "upper"))
    for j in JOINTS:
        rows.append((f"{j}.opposes", f"S11 longest saturation against the wearer's growing "
                     f"torque (sign(U) T_HM < -{p.THM_opp:g} N.m), {j} [samples]",
                     p.opp_samples, "below"))
    return rows


def _reason(code: int) -> str:
    return safetysupervisor_model.REASON_NAMES.get(code, str(code))


def margin(value: float, limit: float, kind: str) -> str:
    if kind == "lower":
        return f"{value - limit:+.3g} (inside by {value - limit:.3g})"
    if kind == "below":
        return f"{limit - value:g} intervals to spare" if value < limit else "REACHED"
    if value == 0.0:
        return "inf"
    return f"{limit / value:.3g}x" + ("" if value <= limit else " EXCEEDED")


def table(results: List[dict], p) -> str:
    """The margins of the shipped controller's runs (the fuzzy PD: the limits are set for
    them, with no trip), then the same for the PD baselines (a trip there says the baseline
    exceeds a limit: ISO/TS 15066's force, for one), each with the runs that tripped."""
    ours = [r for r in results if r.get("shipped", True)]
    base = [r for r in results if not r.get("shipped", True)]
    text = ("**The shipped controller (fuzzy PD)**\n\n" + _table(ours, p, "of the shipped "
                                                                 "controller"))
    if base:
        text += ("\n\n**The PD baselines and the fuzzy PD's variants on other gains (not "
                 "the shipped controller)**\n\n" + _table(base, p, "of the baselines"))
    return text


def _table(results: List[dict], p, whose: str) -> str:
    groups = [g for g in ("paper", "map", "sensitivity", "pickup")
              if any(r["group"] == g for r in results)]
    ok = {g: [r for r in results if r["group"] == g and "error" not in r] for g in groups}
    lines = ["| check | limit | " + " | ".join(f"{g} ({len(ok[g])} runs): worst, margin"
                                                for g in groups) + " |",
             "|---|---|" + "---|" * len(groups)]
    for key, label, limit, kind in checks(p):
        cells = []
        for g in groups:
            rs = ok[g]
            if not rs:
                cells.append("–")
                continue
            pick = min if kind == "lower" else max
            worst = pick(rs, key=lambda r: r[key])
            value = worst[key]
            where = worst["label"] + (f" at {worst['F_at']:.3f} s" if key == "F" else "")
            extra = f" ({worst['frozen_signal']})" if key == "frozen" else ""
            cells.append(f"{value:.4g}{extra}, {margin(value, limit, kind)} — {where}")
        lines.append(f"| {label} | {limit:g} | " + " | ".join(cells) + " |")
    tripped = [r for r in results if r.get("tripped")]
    failed = [r for r in results if "error" in r]
    lines += ["", f"the supervisor FMU (monitoring) tripped in {len(tripped)} of {len(results)} "
              f"runs {whose}"
              + (": " + "; ".join(f"{r['group']} {r['label']} (reason {_reason(r['reason'])})"
                                  for r in tripped) if tripped else "")]
    if failed:
        lines.append(f"{len(failed)} runs failed: " + "; ".join(
            f"{r['group']} {r['label']}: {r['error']}" for r in failed))
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--out", default=str(ROOT / "out" / "supervisor_margins"))
    parser.add_argument("--ssp", default=str(ROOT / "fmus" / "ExoSystem.ssp"))
    parser.add_argument("--no-sensitivity", action="store_true",
                        help="leave out the sensitivity plants (their re-tuning is slow)")
    parser.add_argument("--no-retune", action="store_true",
                        help="the sensitivity plants with the shipped controller only: no PD "
                        "baseline re-tuned on them (the re-tuning is most of the time)")
    parser.add_argument("--iterations", type=int, default=160,
                        help="Nelder-Mead evaluations per re-tuned PD (as cosim/studies/"
                        "sensitivity.py)")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    start = _time.perf_counter()
    with ProcessPoolExecutor(max_workers=max(1, args.jobs),
                             mp_context=get_context("spawn")) as pool:
        tasks = paper_tasks(args.ssp) + map_tasks(args.ssp) + pickup_tasks(args.ssp)
        if not args.no_sensitivity:
            gains = {} if args.no_retune else sensitivity_gains(out, pool, args.iterations)
            tasks += sensitivity_tasks(args.ssp, gains)
        print(f"{len(tasks)} runs ...", flush=True)
        results = list(pool.map(_task, tasks, chunksize=1))
    p = safetysupervisor_model.SupervisorParameters()
    text = table(results, p)
    wall = _time.perf_counter() - start
    head = (f"Generated by `python tools/supervisor_margins.py` in {wall:.0f} s: the nominal "
            "peak of each supervised quantity against the supervisor's default limit "
            "(supervisor_fmu/README.md section 3).\n\n")
    (out / "margins.md").write_text(head + text + "\n")
    (out / "margins.json").write_text(json.dumps(results, indent=1) + "\n")
    print(text)
    print(f"wrote {out / 'margins.md'}, {out / 'margins.json'} ({wall:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(startup.run(main))
