"""What the fuzzy adaptation adds, cell by cell, in the batch studies (the robustness map
:mod:`cosim.studies.sweep`, the tunings :mod:`cosim.studies.tune`), as the paper protocol's
ablation does (:mod:`cosim.studies.paper_ablation`).

Beside every fuzzy run the same controller runs with its scheduler frozen (``fuzzy = false``,
Eq. 3 with ``dKp = dKd = 0``):

* ``fuzzy_init``: at its **initial gains** ``Kp*, Kd*``, planned with the fuzzy runs;
* ``fuzzy_mean``: at its **run-mean gains**, ``Kp*, Kd*`` set to the mean over the fuzzy run of
  the gains it used (the run's ``mean_Kp_<joint>``, ``mean_Kd_<joint>`` metrics,
  :func:`cosim.studies.reuse.metrics_of`): the second stage, planned from the fuzzy runs'
  records (runs.csv keeps those columns, so a resumed study plans it again).

Per cell and metric (position RMS and interaction-torque RMS per joint, the peak cuff force
``max |F_HM|``): ``ratio = frozen / fuzzy`` (above 1: what the adaptation gains) and
``difference = frozen - fuzzy``.
"""
from __future__ import annotations

import math
from typing import Callable, Dict, List, Optional, Sequence, Tuple

from cosim.studies import batch, report

JOINTS = ("shoulder", "elbow")
#: the frozen references: controller -> what it is
FROZEN = {"fuzzy_init": "scheduler frozen at the initial gains Kp*, Kd*",
          "fuzzy_mean": "scheduler frozen at the run-mean gains"}
#: metric column of runs.csv -> (label, unit)
METRICS = {"rms_pos_shoulder": ("position RMS, shoulder", "rad"),
           "rms_pos_elbow": ("position RMS, elbow", "rad"),
           "rms_thm_shoulder": ("interaction-torque RMS, shoulder", "N·m"),
           "rms_thm_elbow": ("interaction-torque RMS, elbow", "N·m"),
           "peak_force": ("peak cuff force", "N")}


def frozen_settings(settings: Dict[str, object],
                    gains: Optional[Dict[str, float]] = None) -> Dict[str, object]:
    """A fuzzy run's settings with its scheduler frozen: at its own ``Kp*, Kd*``, or at
    ``gains`` (``{"shoulder.Kp": ..., "shoulder.Kd": ..., ...}``)."""
    out = dict(settings)
    out["controller.fuzzy"] = False
    for j in JOINTS:
        if gains is not None:
            out[f"controller.{j}.Kp_star"] = float(gains[f"{j}.Kp"])
            out[f"controller.{j}.Kd_star"] = float(gains[f"{j}.Kd"])
    return out


def mean_gains_of(row: dict) -> Optional[Dict[str, float]]:
    """The run-mean gains a fuzzy run's record (or runs.csv row) holds; None without them."""
    out = {}
    for j in JOINTS:
        for g in ("Kp", "Kd"):
            v = report.to_float(row.get(f"mean_{g}_{j}"))
            if not math.isfinite(v):
                return None
            out[f"{j}.{g}"] = v
    return out


def _frozen_run(run: batch.Run, name: str, settings: Dict[str, object]) -> batch.Run:
    return batch.Run(batch.run_key(name, settings, run.experiment), name, dict(run.params),
                     settings, FROZEN[name], run.experiment, run.kind, run.label)


def frozen_init_runs(runs: Sequence[batch.Run]) -> List[batch.Run]:
    """``fuzzy_init`` beside every ``fuzzy`` run."""
    return [_frozen_run(r, "fuzzy_init", frozen_settings(r.settings)) for r in runs
            if r.controller == "fuzzy"]


def frozen_mean_runs(runs: Sequence[batch.Run], rows: Dict[str, dict]) -> List[batch.Run]:
    """``fuzzy_mean`` beside every ``fuzzy`` run whose record ``rows[run.key]`` is ok and has
    its run-mean gains."""
    out = []
    for r in runs:
        row = rows.get(r.key)
        if r.controller != "fuzzy" or not row or row.get("status") != "ok":
            continue
        g = mean_gains_of(row)
        if g is not None:
            out.append(_frozen_run(r, "fuzzy_mean", frozen_settings(r.settings, g)))
    return out


def effect(fuzzy: float, frozen: float) -> dict:
    """``frozen / fuzzy`` and ``frozen - fuzzy`` of one metric."""
    ok = math.isfinite(fuzzy) and math.isfinite(frozen)
    return dict(fuzzy=fuzzy, frozen=frozen,
                ratio=frozen / fuzzy if ok and fuzzy > 0 else math.nan,
                difference=frozen - fuzzy if ok else math.nan)


def effects(cells: Dict[tuple, Dict[str, dict]]) -> Dict[tuple, dict]:
    """``{(reference, *cell): {metric: effect}}`` from ``{cell: {controller: row}}`` (rows
    of runs.csv or records: numbers or their text), where both runs are ok."""
    out = {}
    for cell, by in cells.items():
        fz = by.get("fuzzy")
        if not fz or fz.get("status") != "ok":
            continue
        for ref in FROZEN:
            fr = by.get(ref)
            if not fr or fr.get("status") != "ok":
                continue
            out[(ref, *cell)] = {m: effect(report.to_float(fz.get(m)), report.to_float(fr.get(m)))
                                 for m in METRICS}
    return out


CSV_COLUMNS = ("reference", "cell", "metric", "unit", "fuzzy", "frozen", "ratio", "difference")


def write_csv(path, table: Dict[tuple, dict], cell_name: Callable[[tuple], str]):
    """``ablation.csv``: one row per reference, cell and metric."""
    import csv
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(CSV_COLUMNS)
        for (ref, *cell), e in table.items():
            for m, v in e.items():
                w.writerow([ref, cell_name(tuple(cell)), m, METRICS[m][1],
                            *(repr(float(v[k])) for k in ("fuzzy", "frozen", "ratio",
                                                          "difference"))])
    return path


def markdown(doc, table: Dict[tuple, dict], cell_head: Sequence[str],
             cell_text: Callable[[tuple], Sequence[str]]) -> None:
    """The ablation's section: per reference a table of the cells, each metric's ratio
    frozen / fuzzy and difference frozen − fuzzy; then how many cells the adaptation helps."""
    f = report.fmt_finite
    doc("## What the adaptation adds (the scheduler frozen)\n")
    doc("Beside every fuzzy run the same controller with its scheduler frozen (`fuzzy = "
        "false`): at its initial gains Kp*, Kd* and at the mean of the gains the fuzzy run "
        "used. Each cell: ratio frozen / fuzzy (> 1: the adaptation gains) and, in brackets, "
        "the difference frozen − fuzzy; `ablation.csv` has every value.\n")
    for ref, label in FROZEN.items():
        cells = [(c, e) for (r, *c), e in table.items() if r == ref]
        if not cells:
            continue
        doc(f"### {label}\n")
        doc.table(list(cell_head) + [f"{METRICS[m][0]} [{METRICS[m][1]}]" for m in METRICS],
                  [[*cell_text(tuple(c))] + [f"{f(e[m]['ratio'], 4)} ({f(e[m]['difference'], 3)})"
                                            for m in METRICS] for c, e in cells])
        doc("")
        for m in METRICS:
            r = [e[m]["ratio"] for _, e in cells if math.isfinite(e[m]["ratio"])]
            if r:
                doc(f"- {METRICS[m][0]}: the adaptation helps (ratio > 1) in {sum(v > 1 for v in r)}"
                    f" of {len(r)} cells; ratios {f(min(r), 4)} – {f(max(r), 4)}.")
        doc("")


def cells_by_controller(runs: Sequence[batch.Run], rows: Dict[str, dict],
                        cell_of: Callable[[batch.Run], tuple]) -> Dict[tuple, Dict[str, dict]]:
    """``{cell: {controller: row}}`` of the runs that have a row."""
    out: Dict[tuple, Dict[str, dict]] = {}
    for r in runs:
        if r.key in rows:
            out.setdefault(cell_of(r), {})[r.controller] = rows[r.key]
    return out
