"""The paper's protocol (docs/MODEL.md section 5) on the co-simulation, and its report.

    python cosim/run.py paper [--out out/paper] [--jobs 2]

Cases: loads 0, 5, 10 kg at f = 1/3 Hz (Tables 4, 5; Figs. 7-9) and f = 1/2, 1/3, 1/6 Hz at
0 kg (Tables 7, 8; Figs. 10-12), each with

* two baselines, the conventional PD (``fuzzy = false``) tuned for the case: by
  Ziegler-Nichols, the paper's protocol (``zn``, ``controller_fmu/zn_gains.toml``), and by the
  documented optimisation (``optimised``, the controller's tuned-values file), both read
  through ``fuzzypd_model.conventional_pd_parameters``;
* the fuzzy PD with its fixed initial gains (the controller's defaults);

and both readings of the amplitude, ``A = pi/3`` and ``A = 3/pi`` (the same tuned gains for
both: the tuned file keys them by load and frequency). Every run is 3 s at 1 ms in
Gauss-Seidel order; the pi/3 runs are repeated in Jacobi order to quantify its delay, and the
default case is checked against the monolithic loop. The runs are one batch
(:mod:`cosim.studies.batch`) on a local pool of ``jobs`` processes (spawned; each keeps the
SSP's FMU instances across its runs), which renders the figures too. Each run is recorded as
it ends (``runs.csv`` and ``records/``); a rerun into the same folder reuses the runs there.

The report (``report.md`` + PNG) puts our numbers beside the paper's and states, from the
numbers computed here, where we agree with the paper's claim and where not.

The cases, baselines, the paper's tables and each case's gains are
:mod:`cosim.studies.paper_cases`, verdicts.csv :mod:`cosim.studies.paper_verdicts`, the words
:mod:`cosim.studies.paper_report`: each imports those below it, none this module.
"""
from __future__ import annotations

import json
import math
import time as _time
from pathlib import Path
from typing import Dict, List, Optional, Tuple

import numpy as np

from cosim.core.errors import ScenarioError
from cosim.core.master import Experiment, RunResult
from cosim.exo.system import DEFAULT_SSP
from cosim.studies import batch, paper_ablation, report
from cosim.studies.paper_cases import (AMPLITUDES, BASELINES, CASES, CONTROLLER_LABELS,
                                       EVENT_WINDOW, FIGURES, JOINTS, PAPER_TABLES, TABLES, Case,
                                       case_label, delay_margin_lines, tuned_file_status,
                                       tuned_pd, zn_lines)
from cosim.studies.paper_verdicts import VERDICT_COLUMNS, verdict_rows, write_verdicts

__all__ = ["Case", "CASES", "AMPLITUDES", "PAPER_TABLES", "plan", "run_batch",
           "analyse", "run_protocol",
           # the protocol's data and gains (paper_cases), verdicts.csv (paper_verdicts)
           "JOINTS", "BASELINES", "CONTROLLER_LABELS", "TABLES", "FIGURES", "EVENT_WINDOW",
           "case_label", "tuned_pd", "tuned_file_status", "delay_margin_lines", "zn_lines",
           "VERDICT_COLUMNS", "verdict_rows", "write_verdicts"]

#: the baselines, the fuzzy PD, and the ablation's controllers (:mod:`.paper_ablation`: the
#: scheduler frozen at the initial and at the run-mean gains, the ZN-initialised fuzzy PD)
CONTROLLERS = ("pd", "pd_zn", "fuzzy") + paper_ablation.CONTROLLERS
EXPERIMENT = Experiment(start_time=0.0, stop_time=3.0, step=1e-3)
#: the case's values of each run (the columns of runs.csv after ``controller``)
PARAMETERS = ("human.amplitude", "human.frequency", "plant.m_load")


# =============================================================================== jobs
def plan(ssp: Path = DEFAULT_SSP, version: str = "") -> Tuple[List[batch.Run], Dict[str, str]]:
    """Every run of the protocol (a batch: the cases x the controllers x both amplitudes and
    exchange orders; each run's ``label`` is ``(amplitude, case, controller, algorithm)``;
    its key hashes ``version`` too, when given: the system's and the code's sha256), and
    the PD tuning note per (baseline, case)."""
    runs, notes = [], {}
    pd_settings = {}
    for baseline, (ctrl, _, _) in BASELINES.items():
        for case in CASES:
            s, note = tuned_pd(case, baseline)
            notes[(baseline, case.key)] = note
            if s is None:   # not tuned: the PD keeps the initial gains (said in the report)
                s = {"controller.fuzzy": False}
            pd_settings[(ctrl, case.key)] = s
    for case in CASES:
        pd_settings[("fuzzy", case.key)] = {"controller.fuzzy": True}
        pd_settings[("fuzzy_init", case.key)] = {"controller.fuzzy": False}
        s, note = paper_ablation.zn_fuzzy_settings(case.m_load, case.frequency)
        notes[("fuzzy_zn", case.key)] = note
        pd_settings[("fuzzy_zn", case.key)] = s     # None: not run (said in the report)

    def run(label, settings, algo, kind="cosim"):
        exp = Experiment(EXPERIMENT.start_time, EXPERIMENT.stop_time, EXPERIMENT.step, algo)
        ctrl = label[2] if kind == "cosim" else f"{label[2]} ({kind})"
        return batch.Run(batch.run_key(ctrl, settings, exp, version), ctrl,
                         {k: settings[k] for k in PARAMETERS}, settings, "", exp, kind, label)

    for amp_key, (amp, _) in AMPLITUDES.items():
        for case in CASES:
            for ctrl in CONTROLLERS:
                settings = {"human.amplitude": amp, "human.frequency": case.frequency,
                            "plant.m_load": case.m_load}
                if ctrl in paper_ablation.SECOND_STAGE or pd_settings[(ctrl, case.key)] is None:
                    continue                    # after the fuzzy runs (frozen_mean_runs)
                else:
                    settings.update(pd_settings[(ctrl, case.key)])
                algos = (("gauss-seidel", "jacobi") if amp_key == "pi3" and ctrl in ("pd", "fuzzy")
                         else ("gauss-seidel",))
                for algo in algos:
                    runs.append(run((amp_key, case.key, ctrl, algo), settings, algo))
                if amp_key == "pi3" and case.key == "0kg" and ctrl == "fuzzy":
                    runs.append(run((amp_key, case.key, ctrl, "monolithic"), settings,
                                    "gauss-seidel", "monolithic"))
    return runs, notes


def frozen_mean_runs(runs: List[batch.Run], results: Dict[tuple, dict],
                     version: str = "") -> List[batch.Run]:
    """The second stage of the protocol: each fuzzy design's Gauss-Seidel run frozen at the
    mean of the gains it used (:func:`paper_ablation.frozen_mean_settings`), labelled
    ``(amplitude, case, "<design>_mean", "gauss-seidel")``; keys hashing ``version`` as
    :func:`plan`'s do."""
    out = []
    for run in runs:
        amp, case, ctrl, algo = run.label
        if ctrl not in paper_ablation.DESIGNS or algo != "gauss-seidel" or run.kind != "cosim":
            continue
        res = results.get(run.label)
        if not res or res.get("error") or res.get("failure"):
            continue
        settings = paper_ablation.frozen_mean_settings(run.settings, res["columns"],
                                                       res["data"])
        name = f"{ctrl}_mean"
        out.append(batch.Run(batch.run_key(name, settings, run.experiment, version), name,
                             {k: settings[k] for k in PARAMETERS}, settings, "",
                             run.experiment, "cosim", (amp, case, name, algo)))
    return out


def _as_result(run: batch.Run, res: dict) -> dict:
    """A run's record as the analysis reads it: ``columns``, ``data``, the output module's
    ``metrics``, ``failure``, ``wall_time_s``; or ``error`` when it never ran."""
    if "columns" not in res:
        return dict(key=run.label, error=res.get("message", "the run did not run"))
    return dict(key=run.label, columns=res["columns"], data=res["data"],
                metrics=res["output_metrics"], failure=res.get("failure"),
                wall_time_s=res["wall_time_s"])


def _figure_job(spec: dict, shared=None) -> str:
    """Render one comparison figure (in a worker process)."""
    from cosim.exo.plots import plot_runs
    runs = {label: RunResult(columns=cols, data=data, experiment=EXPERIMENT, parameters={})
            for label, (cols, data) in spec["runs"].items()}
    plot_runs(runs, Path(spec["path"]), spec["title"])
    return Path(spec["path"]).name


def run_batch(runs: List[batch.Run], system: batch.System, executor, table: batch.RunsTable,
              progress: bool | None = None, csv_for=None, say=None) -> Dict[tuple, dict]:
    """Run the protocol's batch on the executor, each run a row of ``table`` (the batch's
    runs.csv, with the runs' records) as it ends, those it holds already reused; the records
    by label, in the plan's order."""
    records = batch.execute_recorded(runs, system, executor, table, rows=True, csv_for=csv_for,
                                     warn=say, say=say, progress=progress, desc="paper runs")
    return {run.label: _as_result(run, res) for run, res in zip(runs, records)}


# =============================================================================== analysis
def _result(res: dict) -> RunResult:
    return RunResult(columns=res["columns"], data=res["data"], experiment=EXPERIMENT,
                     parameters={})


def event_times(case: Case, joint: str, t_end: float) -> List[float]:
    """Motion start and direction changes of the wearer's joint (Eq. 9): the shoulder turns
    where ``cos(2 pi f t) = 0``; the elbow (``A |sin|``) also at every ``sin = 0``."""
    f = case.frequency
    times = [0.0]
    n = 0
    while (0.25 + 0.5 * n) / f <= t_end + 1e-12:
        times.append((0.25 + 0.5 * n) / f)
        n += 1
    if joint == "elbow":
        n = 1
        while n * 0.5 / f <= t_end + 1e-12:
            times.append(n * 0.5 / f)
            n += 1
    return sorted(times)


def event_mask(t: np.ndarray, case: Case, joint: str) -> np.ndarray:
    mask = np.zeros(t.shape, dtype=bool)
    for te in event_times(case, joint, float(t[-1])):
        mask |= np.abs(t - te) <= EVENT_WINDOW
    return mask


def _rms(x):
    return float(np.sqrt(np.mean(np.square(x)))) if len(x) else math.nan


def _claims(A: dict, baseline: str, pd_key: str, amp: str, m, cases,
            design: str = "fuzzy") -> None:
    """Tables 4, 5, 7, 8 of one baseline and amplitude, and the verdict per table (keyed
    ``(baseline, amp, table)`` for the shipped design, with the design appended otherwise)."""
    for tkey, (_, metric, _, rows, _) in TABLES.items():
        table = {}
        for case in rows:
            table[case] = tuple(m(amp, case, ctrl, metric, j) for j in JOINTS
                                for ctrl in (pd_key, design))
        key = (baseline, amp, tkey) if design == "fuzzy" else (baseline, amp, tkey, design)
        A["tables"][key] = table
        cells = [(case, j) for case in rows for j in range(2)]
        wins = [(c, j) for c, j in cells if table[c][2 * j + 1] < table[c][2 * j]]
        ratios = [table[c][2 * j] / table[c][2 * j + 1] for c, j in cells
                  if table[c][2 * j + 1] > 0]
        paper = PAPER_TABLES[tkey]
        pratios = ([paper[c][2 * j] / paper[c][2 * j + 1] for c, j in cells]
                   if paper else [])
        mag = ([table[c][k] / paper[c][k] for c in rows for k in range(4)
                if paper and paper[c][k] > 0 and table[c][k] > 0])
        A["claims"][key] = dict(
            cells=len(cells), fuzzy_better=len(wins),
            exceptions=[f"{case_label(cases[c])} {JOINTS[j]}" for c, j in cells
                        if (c, j) not in wins],
            ratio_median=float(np.median(ratios)) if ratios else math.nan,
            paper_ratio_median=float(np.median(pratios)) if pratios else math.nan,
            magnitude_median=float(np.median(mag)) if mag else math.nan,
            log_distance=float(np.mean(np.abs(np.log(mag)))) if mag else math.nan)


def _events(A: dict, baseline: str, pd_key: str, amp: str, results, cases) -> None:
    """Position RMS near the motion start and direction changes, and elsewhere."""
    for case in CASES:
        pd_res, fz_res = (results.get((amp, case.key, c, "gauss-seidel"))
                          for c in (pd_key, "fuzzy"))
        if not pd_res or not fz_res or any(r.get("error") or r.get("failure")
                                           for r in (pd_res, fz_res)):
            continue
        rp, rf = _result(pd_res), _result(fz_res)
        for joint in JOINTS:
            mask = event_mask(rp.time, cases[case.key], joint)
            ep = rp[f"human.{joint}.qH"] - rp[f"plant.{joint}.qM"]
            ef = rf[f"human.{joint}.qH"] - rf[f"plant.{joint}.qM"]
            ev = (_rms(ep[mask]), _rms(ef[mask]))
            sm = (_rms(ep[~mask]), _rms(ef[~mask]))
            A["events"][(baseline, amp, case.key, joint)] = dict(
                pd_events=ev[0], fuzzy_events=ev[1], pd_smooth=sm[0], fuzzy_smooth=sm[1],
                ratio_events=ev[0] / ev[1] if ev[1] > 0 else math.nan,
                ratio_smooth=sm[0] / sm[1] if sm[1] > 0 else math.nan,
                share_events=float(mask.mean()))


def analyse(results: Dict[tuple, dict], notes: Dict[str, str],
            f_max: Optional[float] = None) -> dict:
    """All numbers of the report, computed from the runs; ``f_max`` the system's force limit
    [N] (the supervisor's ``F_max``) the runs' peak forces are judged by."""
    cases = {c.key: c for c in CASES}
    A: dict = dict(tables={}, claims={}, events={}, jacobi={}, failures=[], notes=notes,
                   f_max=f_max)
    for key, res in results.items():
        if res.get("error") or res.get("failure"):
            A["failures"].append(f"{'/'.join(key)}: {res.get('error') or res.get('failure')}")

    def m(amp, case, ctrl, metric, joint, algo="gauss-seidel"):
        res = results.get((amp, case, ctrl, algo))
        if not res or res.get("error") or res.get("failure"):
            return math.nan
        return float(res["metrics"][metric][joint])

    for baseline, (pd_key, _, _) in BASELINES.items():
        for amp in AMPLITUDES:
            _claims(A, baseline, pd_key, amp, m, cases)
            _events(A, baseline, pd_key, amp, results, cases)
    for amp in AMPLITUDES:      # the paper's protocol as printed: the ZN-initialised fuzzy PD
        if any((amp, c.key, "fuzzy_zn", "gauss-seidel") in results for c in CASES):
            _claims(A, "zn", "pd_zn", amp, m, cases, design="fuzzy_zn")
    A["safety"] = paper_ablation.safety(results, f_max)
    A["ablation"] = paper_ablation.analyse(results, AMPLITUDES, [c.key for c in CASES],
                                           A["safety"])
    # Jacobi against Gauss-Seidel (pi/3 runs)
    for case in CASES:
        for ctrl in ("pd", "fuzzy"):
            gs = results.get(("pi3", case.key, ctrl, "gauss-seidel"))
            ja = results.get(("pi3", case.key, ctrl, "jacobi"))
            if not gs or not ja or any(r.get("error") for r in (gs, ja)):
                continue
            rg, rj = _result(gs), _result(ja)
            n = min(len(rg.data), len(rj.data))
            entry = dict(failed=ja.get("failure"))
            for j in JOINTS:
                for metric, col in (("pos", f"plant.{j}.qM"), ("trq", f"plant.{j}.THM")):
                    d = rj[col][:n] - rg[col][:n]
                    entry[f"max_{metric}_{j}"] = float(np.max(np.abs(d))) if n else math.nan
                entry[f"rms_pos_gs_{j}"] = gs["metrics"]["rms_position_error"][j]
                entry[f"rms_pos_ja_{j}"] = ja["metrics"]["rms_position_error"][j]
                entry[f"rms_trq_gs_{j}"] = gs["metrics"]["rms_interaction_torque"][j]
                entry[f"rms_trq_ja_{j}"] = ja["metrics"]["rms_interaction_torque"][j]
            A["jacobi"][(case.key, ctrl)] = entry
    mono = results.get(("pi3", "0kg", "fuzzy", "monolithic"))
    gs = results.get(("pi3", "0kg", "fuzzy", "gauss-seidel"))
    if mono and gs and not mono.get("error") and not gs.get("error"):
        cols = [c for c in gs["columns"] if c in mono["columns"] and c != "time"]
        a = np.column_stack([_result(gs)[c] for c in cols])
        b = np.column_stack([_result(mono)[c] for c in cols])
        d = np.abs(a - b).max(axis=0)
        k = int(np.argmax(d))
        qcols = [i for i, c in enumerate(cols) if c.endswith(".qM")]
        A["monolithic"] = dict(max_all=float(d[k]), worst=cols[k],
                               max_qM=float(d[qcols].max()) if qcols else math.nan,
                               wall_mono=mono["wall_time_s"], wall_cosim=gs["wall_time_s"])
    rtf = [r["metrics"]["real_time_factor"] for r in results.values()
           if not r.get("error") and r["key"][3] != "monolithic"]
    A["rtf_median"] = float(np.median(rtf)) if rtf else math.nan
    A["runs"] = len(results)
    return A


# =============================================================================== figures
def figure_specs(results, out: Path) -> List[dict]:
    """The comparison figures (Figs. 7-12 per amplitude reading, Jacobi against GS)."""
    specs = []
    cases = {c.key: c for c in CASES}

    def data(res):
        return (res["columns"], res["data"])

    for amp, (_, label) in AMPLITUDES.items():
        for num, (case, title) in FIGURES.items():
            runs = {}
            for ctrl, name in ((BASELINES["zn"][0], BASELINES["zn"][1]),
                               (BASELINES["optimised"][0], BASELINES["optimised"][1]),
                               ("fuzzy", "fuzzy PD")):
                r = results.get((amp, case, ctrl, "gauss-seidel"))
                if r and not r.get("error") and len(r["data"]) > 1:
                    runs[name] = data(r)
            if not runs:
                continue
            c = cases[case]
            specs.append(dict(key=(amp, num), runs=runs, path=str(out / f"fig{num:02d}_{amp}.png"),
                              title=f"Fig. {num} (ours): {title}, m_load = {c.m_load:g} kg, "
                                    f"f = {c.frequency:.3g} Hz, {label}"))
    gs = results.get(("pi3", "0kg", "fuzzy", "gauss-seidel"))
    ja = results.get(("pi3", "0kg", "fuzzy", "jacobi"))
    if gs and ja and not gs.get("error") and not ja.get("error") and len(ja["data"]) > 1:
        specs.append(dict(key=("pi3", "jacobi"), runs={"Gauss-Seidel": data(gs),
                                                        "Jacobi": data(ja)},
                          path=str(out / "jacobi_vs_gauss_seidel.png"),
                          title="default case (fuzzy PD, 0 kg, 1/3 Hz, π/3): Jacobi against "
                                "Gauss-Seidel"))
    return specs


def run_protocol(out_dir, jobs: int = 2, progress: bool | None = None,
                 ssp: Path = DEFAULT_SSP, say=None) -> Path:
    """Run every case, write report.md, the figures, paper_metrics.json, runs.csv (the batch's
    runs table: one row a run, its metrics, appended as each run ends; each run's rows and
    metrics in ``records/``) and the CSVs; the runs and the figures on a local pool of
    ``jobs`` processes (1: in this process). A rerun into the same folder reuses the runs
    recorded there (``say`` gets a line saying how many); a signal stops it with them kept."""
    from cosim.studies.executors import make_executor
    out = Path(out_dir)
    if not Path(ssp).exists():
        from cosim.core.errors import FMUFileError
        raise FMUFileError(f"system structure {ssp} not found; build it with 'python -m "
                           "cosim.exo.system build' (make fmus/ExoSystem.ssp)")
    system = batch.System(ssp)        # refuse a broken SSP before starting workers
    from cosim.studies.executors import code_sha
    version = system.sha256 + code_sha()
    runs, notes = plan(Path(ssp), version)
    if not runs:
        raise ScenarioError("the protocol has no runs")
    out.mkdir(parents=True, exist_ok=True)
    csv_dir = out / "runs"
    csv_dir.mkdir(exist_ok=True)

    def csv_for(run):
        if run.experiment.algorithm == "gauss-seidel" and run.kind == "cosim":
            return str(csv_dir / ("_".join(k.replace("/", "") for k in run.label[:3]) + ".csv"))
        return None

    table = batch.RunsTable(out / "runs.csv", PARAMETERS, records=out / "records",
                            what="the paper's protocol")
    start = _time.perf_counter()
    with make_executor(jobs if jobs > 1 else 0) as executor:
        results = run_batch(runs, system, executor, table, progress, csv_for, say)
        results.update(run_batch(frozen_mean_runs(runs, results, version), system, executor,
                                 table, progress, csv_for, say))
        reason = batch.common_failure([("failed", r["error"] if "error" in r else r["failure"])
                                       if r.get("error") or r.get("failure") else ("ok", "")
                                       for r in results.values()])
        if reason is not None:
            raise batch.StudyFailed(f"every one of the {len(results)} runs of the paper's "
                                    f"protocol failed: {reason} (recorded in {table.path}; "
                                    "they are run again next time)")
        A = analyse(results, notes, paper_ablation.force_limit(system.spec))
        figs = report.render(_figure_job, figure_specs(results, out), executor, progress,
                             "paper figures")
    wall = _time.perf_counter() - start
    (out / "paper_metrics.json").write_text(json.dumps(dict(
        analysis=report.jsonable(A),
        runs={"/".join(k): dict(metrics=r.get("metrics"), error=r.get("error"),
                                failure=r.get("failure")) for k, r in results.items()}),
        indent=1, default=float) + "\n")
    write_verdicts(A, out / "verdicts.csv")
    from cosim.studies import paper_report
    return paper_report.write_report(results, A, out, Path(ssp), wall, figs)
