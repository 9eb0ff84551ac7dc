"""How the paper's verdict depends on the plant: the protocol on plants with joint friction and
reflected rotor inertia, each baseline re-tuned by its own method.

    python cosim/run.py paper --sensitivity [--out out/paper_sensitivity] [--jobs 2]
                              [--scheduler tcp://HOST:PORT]

For every plant of ``B`` x ``JR`` (joint friction ``b`` [N.m.s/rad] x reflected rotor inertia
``Jr`` [kg.m2]; the other parameters the default ones) and every case of the paper (0/5/10 kg
at 1/3 Hz, 1/2 and 1/6 Hz at 0 kg, A = pi/3):

* the Ziegler-Nichols PD (``zn``): ``Ku``, ``Tu`` of the P-only loop linearised on that plant,
  ``Kp = 0.8 Ku``, ``Kd = Kp Tu / 8`` (``cosim.studies.tuning.ultimate_gain``);
* the optimised PD (``optimised``): ``tune_pd`` on that plant, least position RMS under the
  gain margin and one step of extra delay;
* the fuzzy PD with its fixed gains (the controller's defaults, tuned on the default plant);

run in the monolithic loop (the FMUs' timing; the co-simulation equals it). Each (plant, case)
is one task on the local pool or a Dask cluster (``cosim.studies.executors``). Writes
``DIR/sensitivity.csv`` (``b,Jr,baseline,table,cells,fuzzy_better``: Tables 4, 5, 7, 8, six
cells each), ``DIR/runs.csv`` (every case's gains and RMS), ``DIR/results.json`` (the same,
as the tasks returned it), ``DIR/sensitivity.md`` and
``DIR/heatmap_sensitivity.png`` (distinct cells the fuzzy PD wins out of 20, per baseline;
the fuzzy PD's ablation, its scheduler frozen at the initial and at the mean gains, in
``sensitivity.md`` and ``runs.csv``), all from the tasks recorded as they end
(``DIR/tasks.csv``, ``DIR/records/``): a rerun into the same ``DIR`` reuses them. About 5
minutes on two workers.
"""
from __future__ import annotations

import csv
import json
import math
import time as _time
from pathlib import Path
from typing import List

from cosim.core.errors import CosimError
from cosim.studies import batch, report

B = (0.0, 0.5, 1.0, 2.0)
JR = (0.0, 0.01)
AMPLITUDE = math.pi / 3
JOINTS = ("shoulder", "elbow")

#: table -> (metric, case names)
TABLES = {"table4": ("position", ("0 kg, 1/3 Hz", "5 kg, 1/3 Hz", "10 kg, 1/3 Hz")),
          "table5": ("torque", ("0 kg, 1/3 Hz", "5 kg, 1/3 Hz", "10 kg, 1/3 Hz")),
          "table7": ("position", ("0 kg, 1/2 Hz", "0 kg, 1/3 Hz", "0 kg, 1/6 Hz")),
          "table8": ("torque", ("0 kg, 1/2 Hz", "0 kg, 1/3 Hz", "0 kg, 1/6 Hz"))}


def tasks() -> List[dict]:
    from . import tuning
    return [dict(key=f"b={b:g},Jr={jr:g},{case['name']}", b=b, Jr=jr, case=case)
            for b in B for jr in JR for case in tuning.CASES]


def sensitivity_task(task: dict, shared=None) -> dict:
    """One plant and case (in a worker): both baselines tuned, the three controllers run."""
    from . import tuning as tc
    t0 = _time.perf_counter()
    case = task["case"]
    base = tc.base_from(tc.ctl.load_tuned_gains())
    Kp2, Ki2 = tc.pi_gains(base)
    pp = tc.plant.PlantParameters(m_load=case["m_load"], b=task["b"], Jr=task["Jr"])
    found = tc.ultimate_gain(pp, Kp2, Ki2)
    if found is None:
        return dict(key=task["key"], status="failed",
                    message="no ultimate gain of the P-only loop between 1e-3 and 1e3")
    Ku, Tu, _ = found
    kp, kd = tc.zn_pd(Ku, Tu)
    gains = {"zn": (kp, kd, kp, kd),
             "optimised": tc.tune_pd(case, base, iterations=task.get("iterations", 160),
                                     log=lambda *_: None, pp=pp)}
    out = dict(key=task["key"], status="ok", b=task["b"], Jr=task["Jr"], case=case["name"],
               Ku=Ku, Tu=Tu)
    runs = {name: tc.pd_params(base, g) for name, g in gains.items()}
    runs["fuzzy"] = tc.ctl.ControllerParameters.from_flat({"fuzzy": True}, base)
    # the ablation: the fuzzy PD's scheduler frozen at its initial gains, then at the mean of
    # the gains its run used (planned from that run)
    runs["fuzzy_init"] = tc.ctl.ControllerParameters.from_flat({"fuzzy": False}, base)
    runs["fuzzy_mean"] = None
    for name in list(runs):
        params = runs[name]
        if name == "fuzzy_mean":
            gains[name] = tuple(float(v) for j in (0, 1) for v in (mean_kp[j], mean_kd[j]))
            params = tc.pd_params(base, gains[name])
        try:
            run = tc.simulate(params, case["m_load"], case["frequency"], AMPLITUDE,
                              plant_params=pp)
        except tc.plant.DivergenceError as err:
            return dict(key=task["key"], status="failed", message=f"{name}: {err}")
        if name == "fuzzy":
            mean_kp, mean_kd = run.Kp.mean(axis=0), run.Kd.mean(axis=0)
        out[name] = dict(position=[float(v) for v in run.rms_position],
                         torque=[float(v) for v in run.rms_torque],
                         gains=[float(v) for v in gains.get(name, ())])
    out["seconds"] = _time.perf_counter() - t0
    return out


def _error(task, message):
    return dict(key=task.get("key", ""), status="failed", message=" ".join(str(message).split()))


def counts(results: List[dict]) -> List[dict]:
    """``b, Jr, baseline, table, cells, fuzzy_better`` per plant, baseline and table."""
    by = {(r["b"], r["Jr"], r["case"]): r for r in results if r.get("status") == "ok"}
    rows = []
    for b in B:
        for jr in JR:
            for baseline in ("zn", "optimised"):
                for table, (metric, names) in TABLES.items():
                    cells = wins = 0
                    for name in names:
                        r = by.get((b, jr, name))
                        if r is None:
                            continue
                        for j in range(2):
                            cells += 1
                            wins += r["fuzzy"][metric][j] < r[baseline][metric][j]
                    rows.append(dict(b=b, Jr=jr, baseline=baseline, table=table, cells=cells,
                                     fuzzy_better=wins))
    return rows


#: the controllers of each task: the baselines, the fuzzy PD and its ablation
CONTROLLERS = ("zn", "optimised", "fuzzy", "fuzzy_init", "fuzzy_mean")


def distinct_wins(results: List[dict], reference: str) -> dict:
    """``(b, Jr) -> (cells where the fuzzy PD is lower, cells)`` over the distinct cells of
    Tables 4, 5, 7, 8 (the 0 kg, 1/3 Hz case once: 10 position + 10 torque cells)."""
    out = {}
    for r in results:
        if r.get("status") != "ok" or reference not in r:
            continue
        won, n = out.get((r["b"], r["Jr"]), (0, 0))
        for metric in ("position", "torque"):
            for j in range(2):
                n += 1
                won += r["fuzzy"][metric][j] < r[reference][metric][j]
        out[(r["b"], r["Jr"])] = (won, n)
    return out


def ablation_ratio(results: List[dict], b: float, jr: float, reference: str) -> float:
    """Median over the plant's cases and joints of ``reference / fuzzy`` position RMS."""
    import numpy as np
    v = [r[reference]["position"][j] / r["fuzzy"]["position"][j] for r in results
         if r.get("status") == "ok" and (r["b"], r["Jr"]) == (b, jr) and reference in r
         for j in range(2)]
    return float(np.median(v)) if v else math.nan


def write_outputs(results: List[dict], out: Path, wall: float, executor: str) -> Path:
    rows = counts(results)
    with open(out / "sensitivity.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=["b", "Jr", "baseline", "table", "cells",
                                           "fuzzy_better"])
        w.writeheader()
        w.writerows(rows)
    with open(out / "runs.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["b", "Jr", "case", "status", "Ku", "Tu", "controller", "gains",
                    "position_shoulder", "position_elbow", "torque_shoulder", "torque_elbow",
                    "message"])
        for r in results:
            if r.get("status") != "ok":
                w.writerow(["", "", r.get("key"), "failed", "", "", "", "", "", "", "", "",
                            r.get("message", "")])
                continue
            for name in (c for c in CONTROLLERS if c in r):
                e = r[name]
                w.writerow([r["b"], r["Jr"], r["case"], "ok", repr(r["Ku"]), repr(r["Tu"]), name,
                            " ".join(repr(g) for g in e["gains"]), *map(repr, e["position"]),
                            *map(repr, e["torque"]), ""])
    total = {(r["b"], r["Jr"], r["baseline"]): 0 for r in rows}
    cells = dict(total)
    for ref in ("zn", "optimised"):      # distinct cells (the tables share 0 kg, 1/3 Hz)
        for (b, jr), (won, n) in distinct_wins(results, ref).items():
            total[(b, jr, ref)], cells[(b, jr, ref)] = won, n
    report.render(_heatmap_job, [dict(key="heatmap_sensitivity", total=total,
                                      path=str(out / "heatmap_sensitivity.png"))], None, False)
    failed = [r for r in results if r.get("status") != "ok"]
    doc = report.Markdown()
    L = doc.lines
    L += ["# How the verdict depends on the plant\n",
         "Generated by `python cosim/run.py paper --sensitivity`: each plant (joint friction b, "
         "reflected rotor inertia Jr, the other parameters the default ones) with both "
         "baselines re-tuned by their own method on it — Ziegler–Nichols (`zn`, the paper's "
         "protocol) and the optimisation (`optimised`) — and the fuzzy PD with its fixed "
         "gains (tuned on the default plant). The paper's five cases at A = π/3, monolithic "
         "loop. Cells: Tables 4 (position, by load), 5 (torque, by load), 7 (position, by "
         "frequency), 8 (torque, by frequency), six each.\n",
         f"{len(results) - len(failed)} of {len(results)} case runs ok, {wall:.0f} s on "
         f"{executor}." + (" Failed: " + "; ".join(f"{r['key']}: {r.get('message')}"
                                                    for r in failed) if failed else "") + "\n",
         "![fuzzy-PD wins](heatmap_sensitivity.png)\n",
         "Distinct cells where the fuzzy PD has the lower RMS (Tables 4, 5, 7, 8: 20 cells, "
         "the 0 kg, 1/3 Hz case once), and what its adaptation adds: the median over the "
         "plant's cells of the position RMS of the same controller with its scheduler frozen "
         "at the initial gains, and at the run-mean gains, over the fuzzy PD's (> 1: the "
         "adaptation helps):\n",
         "| b [N·m·s/rad] | Jr [kg·m²] | against ZN PD | against optimised PD | frozen at Kp*, "
         "Kd* / fuzzy | frozen at mean / fuzzy | Ku at 0 / 5 / 10 kg |",
         "|---|---|---|---|---|---|---|"]
    ku = {(r["b"], r["Jr"], r["case"]): r["Ku"] for r in results if r.get("status") == "ok"}
    wins = {ref: distinct_wins(results, ref) for ref in ("zn", "optimised")}
    for b in B:
        for jr in JR:
            kus = " / ".join(f"{ku[(b, jr, n)]:.3g}" if (b, jr, n) in ku else "–"
                             for n in TABLES["table4"][1])
            won = {ref: "{} of {}".format(*wins[ref].get((b, jr), (0, 0))) for ref in wins}
            L.append(f"| {b:g} | {jr:g} | {won['zn']} | {won['optimised']} | "
                     f"{ablation_ratio(results, b, jr, 'fuzzy_init'):.3g} | "
                     f"{ablation_ratio(results, b, jr, 'fuzzy_mean'):.3g} | {kus} |")
    L += ["", "## Under which conditions the paper's claim holds\n", _paragraph(total, cells, ku, results),
          "", "Per table (`sensitivity.csv`):\n",
          "| b | Jr | baseline | Table 4 | Table 5 | Table 7 | Table 8 |", "|---|---|---|---|---|---|---|"]
    for b in B:
        for jr in JR:
            for baseline in ("zn", "optimised"):
                t = {r["table"]: r for r in rows if (r["b"], r["Jr"], r["baseline"]) ==
                     (b, jr, baseline)}
                L.append(f"| {b:g} | {jr:g} | {baseline} | " + " | ".join(
                    f"{t[k]['fuzzy_better']}/{t[k]['cells']}" for k in TABLES) + " |")
    return doc.write(out / "sensitivity.md")


def _paragraph(total, cells, ku, results=()) -> str:
    """The verdict in words, from the counts."""
    def share(key):
        return total[key] / cells[key] if cells[key] else math.nan

    zn = [share((b, jr, "zn")) for b in B for jr in JR]
    opt = [share((b, jr, "optimised")) for b in B for jr in JR]
    zn_all = [(b, jr) for b in B for jr in JR if total[(b, jr, "zn")] == cells[(b, jr, "zn")]]
    opt_best = max(((b, jr) for b in B for jr in JR), key=lambda k: total[(k[0], k[1], "optimised")])
    spread = (f"every cell on every one of the {len(zn)} plants" if min(zn) == 1.0 else
              f"{min(zn):.0%}–{max(zn):.0%} of the cells over these plants"
              + (f", all of them on {len(zn_all)} of {len(zn)} plants" if zn_all else ""))
    txt = (f"Against the Ziegler–Nichols PD — the paper's protocol — the fuzzy PD wins {spread}"
           + f". Against the PD optimised for each case it wins {min(opt):.0%}–{max(opt):.0%} "
           f"(most on b = {opt_best[0]:g}, Jr = {opt_best[1]:g}: "
           f"{total[(opt_best[0], opt_best[1], 'optimised')]} of "
           f"{cells[(opt_best[0], opt_best[1], 'optimised')]}). ")
    ks = sorted(ku.values())
    if ks:
        ratios = [r["optimised"]["gains"][k] / r["zn"]["gains"][k] for r in results
                  if r.get("status") == "ok" for k in (0, 2)]
        txt += (f"Ziegler–Nichols sets the PD from the ultimate gain of the P-only loop, "
                f"{ks[0]:.3g}–{ks[-1]:.3g} over these plants and loads"
                + (f"; the optimised PD's Kp is {min(ratios):.3g}–{max(ratios):.3g} times the "
                   "Ziegler–Nichols one" if ratios else "") + ". ")
    holds = all(v == 1.0 for v in zn)
    fails = all(v < 0.5 for v in opt)
    if holds and fails:
        txt += ("The paper's claim holds against the baseline it used on every plant here and "
                "fails against a well-tuned PD on every plant here: friction and rotor inertia "
                "move neither verdict. ")
    else:
        txt += (f"The claim holds in full against Ziegler–Nichols on {len(zn_all)} of "
                f"{len(zn)} plants; against the optimised PD the fuzzy PD wins at least half "
                f"the cells on {sum(v >= 0.5 for v in opt)} of {len(opt)}. ")
    if ks:
        txt += ("Our fuzzy design is "
                "itself close to a fixed well-tuned PD (its scheduler's range is small, "
                "`controller_fmu/README.md` §4), so what the margin against Ziegler–Nichols "
                "measures is mostly the gap between a Ziegler–Nichols PD and a well-tuned one.")
    return txt


def _heatmap_job(fig_spec: dict, shared=None) -> str:
    """Cells the fuzzy PD wins per plant, one panel per baseline (the figure pipeline's job)."""
    total, path = fig_spec["total"], Path(fig_spec["path"])
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6), constrained_layout=True)
    for ax, baseline in zip(axes, ("zn", "optimised")):
        M = np.array([[total[(b, jr, baseline)] for b in B] for jr in JR], dtype=float)
        im = ax.imshow(M, vmin=0, vmax=20, cmap="viridis", origin="lower", aspect="auto")
        ax.set_xticks(range(len(B)), [f"{b:g}" for b in B])
        ax.set_yticks(range(len(JR)), [f"{j:g}" for j in JR])
        ax.set_xlabel("joint friction b [N·m·s/rad]")
        ax.set_ylabel("reflected inertia Jr [kg·m²]")
        ax.set_title(f"fuzzy-PD wins against the {'Ziegler–Nichols' if baseline == 'zn' else 'optimised'} PD")
        for i in range(len(JR)):
            for k in range(len(B)):
                ax.text(k, i, f"{int(M[i, k])}", ha="center", va="center", color="w")
    fig.colorbar(im, ax=axes, label="distinct cells of 20")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path.name


#: the study's runs table (``DIR/tasks.csv``, appended as each task ends); each task's
#: whole record in ``DIR/records/KEY.npz`` (:class:`cosim.studies.batch.RunsTable`)
TASK_COLUMNS = ("key", "status", "message", "task")


def run_sensitivity(out_dir, workers: int = 2, scheduler: str | None = None,
                    progress: bool | None = None, say=None) -> Path:
    """Every (plant, case) task on the executor, then the outputs; returns sensitivity.md.

    Each task is written as it ends (``DIR/tasks.csv``, ``DIR/records/``); a rerun into the
    same folder reuses them (``say`` gets a line saying how many) and the outputs are written
    from them; a signal stops the study with them kept."""
    from .executors import make_executor
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise CosimError(f"--out {out} is a file; give a folder")
    out.mkdir(parents=True, exist_ok=True)
    items = tasks()
    from .executors import code_sha
    keys = [batch.item_key("sensitivity", t, code_sha()) for t in items]
    table = batch.RunsTable(out / "tasks.csv", columns=TASK_COLUMNS, records=out / "records",
                            what="the sensitivity study")
    start = _time.perf_counter()
    with make_executor(workers, scheduler) as ex:
        results = batch.run_records(
            ex, sensitivity_task, items, keys, table,
            lambda i, res: dict(status=res.get("status", "failed"), message=res.get("message", ""),
                                task=items[i]["key"]),
            on_error=_error, warn=say, say=say, progress=progress, desc="sensitivity tasks")
        how = ex.describe()
    reason = batch.common_failure([(r.get("status"), r.get("message", "")) for r in results])
    if reason is not None:
        raise batch.StudyFailed(f"every one of the {len(results)} tasks of the sensitivity "
                                f"study failed: {reason} (recorded in {table.path}; they are "
                                "run again next time)")
    wall = _time.perf_counter() - start
    (out / "results.json").write_text(json.dumps(dict(results=results, wall_s=wall,
                                                      executor=how), indent=1) + "\n")
    return write_outputs(results, out, wall, how)

