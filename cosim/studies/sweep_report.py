"""The heatmaps and the Markdown summary of a sweep (:mod:`cosim.studies.sweep`).

Heatmaps (matplotlib, Agg): one figure per quantity (RMS position error ``q_H - q_M``, RMS
interaction torque ``T_HM``), rows shoulder and elbow, columns PD, fuzzy PD and the ratio
PD / fuzzy (> 1: the fuzzy PD is better), over load (y) x motion frequency (x). PD and fuzzy
share one logarithmic colour scale per joint; a failed run is a grey cell marked "failed".
A swept parameter other than load and frequency gives one figure per value of it; a random
sample is drawn as coloured points instead of cells.
"""
from __future__ import annotations

import math
import re
import statistics
from pathlib import Path
from typing import Dict, List, Optional, Tuple

from cosim.studies import report as _report

__all__ = ["heatmaps", "write_summary", "cells"]

JOINTS = ("shoulder", "elbow")
LOAD, FREQ = "plant.m_load", "human.frequency"
QUANTITIES = (("position", "rms_pos", "RMS of q_H − q_M", "rad"),
              ("torque", "rms_thm", "RMS of T_HM", "N·m"))


_f = _report.to_float


def _fmt(x: float, digits: int = 3) -> str:
    return _report.fmt_finite(x, digits)


def _others(spec) -> List[str]:
    return [p for p in spec.parameters if p not in (LOAD, FREQ)]


def cells(spec, report) -> Optional[Dict[tuple, Dict[tuple, dict]]]:
    """``{other values: {(controller, load, frequency): row}}``, or None without both axes."""
    if LOAD not in spec.parameters or FREQ not in spec.parameters:
        return None
    others = _others(spec)
    runs = {r.key: r for r in report.runs}
    groups: Dict[tuple, Dict[tuple, dict]] = {}
    for key, row in report.rows.items():
        run = runs[key]
        g = tuple(run.params[o] for o in others)
        groups.setdefault(g, {})[(run.controller, float(run.params[LOAD]),
                                  float(run.params[FREQ]))] = row
    return dict(sorted(groups.items()))


def _value(row: Optional[dict], column: str) -> float:
    if row is None or row.get("status") != "ok":
        return math.nan
    return _f(row.get(column))


def _suffix(spec, g: tuple) -> str:
    if not g:
        return ""
    text = "_".join(f"{n.split('.')[-1]}={v:g}" if isinstance(v, float) else f"{n}={v}"
                    for n, v in zip(_others(spec), g))
    return "_" + re.sub(r"[^A-Za-z0-9_.=-]", "-", text)


def _label_f(f: float) -> str:
    for num in range(1, 13):
        den = num / f if f > 0 else 0
        if den and abs(den - round(den)) < 1e-9 and round(den) <= 12:
            return f"{num}/{round(den)}" if round(den) != 1 else f"{num}"
    return f"{f:.3g}"


def _ink(cmap, norm, v) -> str:
    """Black or white text, whichever reads on the cell's colour."""
    if norm is None or not math.isfinite(v) or v <= 0:
        return "k"
    r, g, b, _ = cmap(norm(v))
    return "k" if 0.299 * r + 0.587 * g + 0.114 * b > 0.5 else "w"


def heatmap_specs(spec, report) -> List[dict]:
    """One figure spec per quantity (and value of a third swept parameter): the cells' values
    as plain arrays, the labels, the file; rendered by :func:`_heatmap_job`."""
    groups = cells(spec, report)
    if not groups:
        return []
    import numpy as np
    ctrls = list(spec.controllers)
    specs = []
    for g, table in groups.items():
        loads = sorted({k[1] for k in table})
        freqs = sorted({k[2] for k in table})
        for qname, prefix, title, unit in QUANTITIES:
            vals = {joint: {c: np.array([[_value(table.get((c, m, f)), f"{prefix}_{joint}")
                                          for f in freqs] for m in loads]) for c in ctrls}
                    for joint in JOINTS}
            sub = ", ".join(f"{n} = {v:g}" for n, v in zip(_others(spec), g)) if g else ""
            name = f"heatmap_{qname}{_suffix(spec, g)}"
            specs.append(dict(
                key=name, path=str(report.out / f"{name}.png"), vals=vals, loads=loads,
                freqs=freqs, controllers=ctrls, sampled=bool(spec.sample), title=title,
                unit=unit, suptitle=(f"{spec.name}: {title} [{unit}] over load × frequency"
                                     + (f" ({sub})" if sub else "")
                                     + f"; {spec.experiment.stop_time:g} s at "
                                     f"{spec.experiment.step:g} s")))
    return specs


def _heatmap_job(fig_spec: dict, shared=None) -> str:
    """Draw one heatmap figure (PD, fuzzy PD and their ratio per joint) and save it."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.colors import LogNorm

    ctrls, loads, freqs = fig_spec["controllers"], fig_spec["loads"], fig_spec["freqs"]
    title, unit, sampled = fig_spec["title"], fig_spec["unit"], fig_spec["sampled"]
    panels = ctrls + (["ratio"] if len(ctrls) == 2 else [])
    fig, axes = plt.subplots(2, len(panels), figsize=(4.6 * len(panels) + 0.6, 7.4),
                             squeeze=False)
    for r, joint in enumerate(JOINTS):
        vals = fig_spec["vals"][joint]
        finite = np.concatenate([v[np.isfinite(v) & (v > 0)] for v in vals.values()])
        norm = (LogNorm(vmin=float(finite.min()), vmax=float(finite.max()) * 1.0001)
                if finite.size else None)
        for c_idx, panel in enumerate(panels):
            ax = axes[r, c_idx]
            if panel == "ratio":
                z = vals["pd"] / vals["fuzzy"]
                ok = z[np.isfinite(z) & (z > 0)]
                span = float(np.max(np.abs(np.log10(ok)))) if ok.size else 1.0
                span = max(span, 0.05)
                pnorm = LogNorm(vmin=10 ** -span, vmax=10 ** span)
                cmap, label = "RdBu", "PD / fuzzy (> 1: fuzzy better)"
            else:
                z, pnorm, cmap = vals[panel], norm, "viridis"
                label = f"{title} [{unit}]"
            cm = plt.get_cmap(cmap).with_extremes(bad="0.8")
            zz = np.ma.masked_invalid(np.where(z > 0, z, np.nan))
            if sampled:
                mm, ff = np.meshgrid(loads, freqs, indexing="ij")
                pts = np.isfinite(zz.filled(np.nan))
                im = ax.scatter(ff[pts], mm[pts], c=zz[pts], cmap=cm, norm=pnorm, s=60,
                                edgecolors="k", linewidths=0.3)
                ax.set_xlabel("frequency [Hz]")
                ax.set_ylabel("load [kg]")
            else:
                im = ax.pcolormesh(np.arange(len(freqs) + 1), np.arange(len(loads) + 1),
                                   zz, cmap=cm, norm=pnorm, shading="flat")
                for i, m in enumerate(loads):
                    for k, f in enumerate(freqs):
                        v = z[i, k]
                        digits = 2 if panel == "ratio" else 3
                        text = "failed" if not math.isfinite(v) else _fmt(v, digits)
                        ax.text(k + 0.5, i + 0.5, text, ha="center", va="center",
                                fontsize=7, color=_ink(cm, pnorm, v))
                ax.set_xticks(np.arange(len(freqs)) + 0.5, [_label_f(f) for f in freqs])
                ax.set_yticks(np.arange(len(loads)) + 0.5, [f"{m:g}" for m in loads])
                ax.set_xlabel("motion frequency f [Hz]")
                ax.set_ylabel("load m_load [kg]")
            name = {"pd": "PD (re-tuned)", "fuzzy": "fuzzy PD (fixed gains)",
                    "ratio": "PD / fuzzy"}[panel]
            ax.set_title(f"{joint}: {name}", fontsize=9)
            if im is not None and (pnorm is not None):
                fig.colorbar(im, ax=ax, shrink=0.85).set_label(label, fontsize=7)
    fig.suptitle(fig_spec["suptitle"], fontsize=10)
    fig.subplots_adjust(left=0.06, right=0.96, bottom=0.08, top=0.9, wspace=0.45, hspace=0.35)
    fig.savefig(fig_spec["path"], dpi=100)
    plt.close(fig)
    return Path(fig_spec["path"]).name


def heatmaps(spec, report, executor=None) -> Dict[str, Path]:
    """The heatmaps of a sweep, rendered through the studies' figure pipeline
    (:func:`cosim.studies.report.render`; on ``executor``, else in this process)."""
    specs = heatmap_specs(spec, report)
    names = _report.render(_heatmap_job, specs, executor, False, "heatmaps")
    return {key: report.out / name for key, name in names.items()}


# ============================================================================ summary
def _rel(path) -> str:
    from cosim.core.ssp import ROOT
    p = Path(path)
    try:
        return str(p.resolve().relative_to(ROOT))
    except ValueError:
        return str(p)


def _timing(report) -> Tuple[List[str], dict]:
    rows = [r for r in report.rows.values() if r.get("status") == "ok"]
    loop = [_f(r["wall_time_s"]) for r in rows]
    total = [_f(r["run_time_s"]) for r in rows]
    warm = [_f(r["overhead_frac"]) for r in rows if r.get("warm") == "true"]
    cold = [_f(r["overhead_frac"]) for r in rows if r.get("warm") != "true"]
    t = dict(loop=statistics.median(loop) if loop else math.nan,
             run=statistics.median(total) if total else math.nan,
             warm=statistics.median(warm) if warm else math.nan,
             cold=statistics.median(cold) if cold else math.nan, n_warm=len(warm),
             n_cold=len(cold))
    lines = [
        f"- Runs: {len(report.runs)} in this sweep; {report.ran} run by this invocation on "
        f"{report.executor} in {report.wall_time_s:.1f} s, {report.skipped} taken from "
        f"runs.csv (resumed)" + (f"; the local pool was restarted {report.restarts} time(s) "
                                 "after a worker died" if report.restarts else "") + ".",
        f"- Per run (median over the ok runs): stepping loop {_fmt(t['loop'])} s, whole run in "
        f"its worker {_fmt(t['run'])} s; overhead (run − loop) / loop {_fmt(100 * t['warm'])} % "
        f"for the {t['n_warm']} runs on reset instances (fmi2Reset), "
        f"{_fmt(100 * t['cold'])} % for the {t['n_cold']} runs that instantiated the FMUs.",
    ]
    return lines, t


def _gains_section(w, spec, report) -> None:
    """The outer-loop gains the runs used: the fuzzy PD's (one set) and the PD's per case."""
    runs = [r for r in report.runs if r.key in report.rows]
    fz = next((r for r in runs if r.controller == "fuzzy"), None)
    pd = [r for r in runs if r.controller == "pd"]
    if not fz and not pd:
        return
    w("## Gains used\n")
    if fz:
        keys = ("Kp_star", "Kd_star", "Te_scale", "dTe_scale", "dKp_scale", "dKd_scale")
        w("Fuzzy PD (the same for every run): " + "; ".join(
            f"{j}: " + ", ".join(f"{k} {fz.settings[f'controller.{j}.{k}']:.5g}" for k in keys
                                 if f"controller.{j}.{k}" in fz.settings) for j in JOINTS)
          + ". Inner PI: " + "; ".join(
              f"{j} Kp2 {fz.settings[f'controller.{j}.Kp2']:.5g}, Ki2 "
              f"{fz.settings[f'controller.{j}.Ki2']:.5g}" for j in JOINTS) + ".\n")
    if pd:
        seen = {}
        for r in pd:
            case = (float(r.params.get(LOAD, math.nan)), float(r.params.get(FREQ, math.nan)))
            seen.setdefault(case, r)
        w("Conventional PD per case (Kp* / Kd* per joint, and where they came from):\n")
        w("| load [kg] | f [Hz] | shoulder Kp / Kd | elbow Kp / Kd | gains |")
        w("|---|---|---|---|---|")
        for (m, f), r in sorted(seen.items()):
            s = r.settings
            w(f"| {m:g} | {f:.4g} | {s['controller.shoulder.Kp_star']:.4g} / "
              f"{s['controller.shoulder.Kd_star']:.4g} | {s['controller.elbow.Kp_star']:.4g} / "
              f"{s['controller.elbow.Kd_star']:.4g} | {r.gains_note} |")
        w("")


def _ablation_section(w, spec, report) -> None:
    """What the adaptation adds per cell (:mod:`cosim.studies.ablation`), and ablation.csv."""
    from cosim.studies import ablation
    others = _others(spec)

    def cell_of(run):
        return (float(run.params[LOAD]), float(run.params[FREQ]),
                *(run.params[o] for o in others))

    def text(cell):
        return [f"{cell[0]:g}", _label_f(cell[1]), *(f"{v:g}" if isinstance(v, float) else
                                                     str(v) for v in cell[2:])]

    table = ablation.effects(ablation.cells_by_controller(report.runs, report.rows, cell_of))
    report.files["ablation"] = ablation.write_csv(
        report.out / "ablation.csv", table,
        lambda c: "; ".join(f"{n} = {v}" for n, v in zip([LOAD, FREQ, *others], text(c))))
    ablation.markdown(w, table, ["load [kg]", "f [Hz]", *others], text)


def write_summary(spec, report, meta: dict) -> Path:
    w = _report.Markdown()
    L = w.lines
    ok = sum(1 for r in report.rows.values() if r.get("status") == "ok")
    w(f"# Sweep `{spec.name}`: conventional PD against fuzzy PD\n")
    if spec.description:
        w(f"{spec.description}\n")
    if meta.get("command"):
        w("Produced by:\n")
        w(f"    {meta['command']}\n")
    e = spec.experiment
    gh = _report.first_comment(spec.gains)
    w("## Set-up\n")
    w(f"- System `{_rel(meta['system'])}` (sha256 {meta['system_sha256'][:12]}); every run "
      f"{e.stop_time - e.start_time:g} s at a communication step of {e.step:g} s, "
      f"{e.algorithm}; RMS as Eq. 16 over all rows.")
    w(f"- Gains `{_rel(spec.gains)}` (sha256 {meta.get('gains_sha256', '?')[:12]})"
      + (f" — its header: *{gh}*" if gh else "") + ".")
    w(f"- Controllers: {', '.join(spec.controllers)}. fuzzy: the fixed gains of the file for "
      "every case; pd: the PD re-tuned for the case where the file has it, else the nearest "
      "tuned case (the `gains` column of runs.csv says which).")
    notes: Dict[str, int] = {}
    runs = {r.key: r for r in report.runs}
    for key in report.rows:
        if runs[key].controller == "pd":
            notes[runs[key].gains_note] = notes.get(runs[key].gains_note, 0) + 1
    for note, n in sorted(notes.items()):
        w(f"  - pd, {n} run(s): {note}")
    if spec.fixed:
        w("- Set in every run: " + ", ".join(f"`{k}` = {v:g}" if isinstance(v, float) else
                                             f"`{k}` = {v}" for k, v in spec.fixed.items()))
    if spec.sample:
        w(f"- Random sample: {spec.sample['n']} points, seed {spec.sample['seed']}, uniform in "
          + ", ".join(f"`{k}` ∈ [{lo:g}, {hi:g}]"
                      for k, (lo, hi) in spec.sample["ranges"].items()))
    else:
        def values(vals):
            return ", ".join(f"{v:.4g}" if isinstance(v, float) else str(v) for v in vals)
        w("- Grid: " + "; ".join(f"`{k}` ∈ {{{values(vals)}}}"
                                 for k, vals in sorted(spec.grid.items())))
    w(f"- Result: {ok} of {len(report.rows)} runs ok, {len(report.rows) - ok} failed.\n")
    groups = cells(spec, report)
    if groups and not spec.sample:
        for g, table in groups.items():
            loads = sorted({k[1] for k in table})
            freqs = sorted({k[2] for k in table})
            sub = ", ".join(f"{n} = {v:g}" for n, v in zip(_others(spec), g)) if g else ""
            for qname, prefix, title, unit in QUANTITIES:
                for joint in JOINTS:
                    col = f"{prefix}_{joint}"
                    w(f"## {title}, {joint} [{unit}]" + (f" ({sub})" if sub else "") + "\n")
                    both = set(spec.controllers) == {"pd", "fuzzy"}
                    cell_doc = "PD / fuzzy (PD ÷ fuzzy)" if both else spec.controllers[0]
                    w(f"Cells: {cell_doc}; rows load [kg], columns motion frequency [Hz].\n")
                    w("| load \\ f | " + " | ".join(f"{f:.4g}" for f in freqs) + " |")
                    w("|---|" + "---|" * len(freqs))
                    for m in loads:
                        cellsx = []
                        for f in freqs:
                            vs = [_value(table.get((c, m, f)), col) for c in spec.controllers]
                            text = " / ".join(_fmt(v, 4) for v in vs)
                            if both and all(math.isfinite(v) and v > 0 for v in vs):
                                text += f" ({vs[0] / vs[1]:.2f})"
                            cellsx.append(text)
                        w(f"| {m:g} | " + " | ".join(cellsx) + " |")
                    w("")
        if set(spec.controllers) == {"pd", "fuzzy"}:
            w("## Where the fuzzy PD is better\n")
            for qname, prefix, title, unit in QUANTITIES:
                for joint in JOINTS:
                    col = f"{prefix}_{joint}"
                    pairs = [(_value(t.get(("pd", m, f)), col), _value(t.get(("fuzzy", m, f)), col))
                             for t in groups.values() for (c, m, f) in t if c == "pd"]
                    pairs = [(a, b) for a, b in pairs if math.isfinite(a) and math.isfinite(b)]
                    wins = sum(1 for a, b in pairs if b < a)
                    ratios = [a / b for a, b in pairs if b > 0]
                    med = statistics.median(ratios) if ratios else math.nan
                    w(f"- {title}, {joint}: fuzzy lower in {wins} of {len(pairs)} cells; median "
                      f"PD/fuzzy ratio {_fmt(med)}" + (f" (range {_fmt(min(ratios))} – "
                                                        f"{_fmt(max(ratios))})" if ratios else "")
                      + ".")
            w("")
        if spec.ablation:
            _ablation_section(w, spec, report)
        figs = [p for k, p in report.files.items() if k.startswith("heatmap_")]
        if figs:
            w("## Heatmaps\n")
            for p in figs:
                w(f"![{p.stem}]({p.name})\n")
    else:
        w("## Runs\n")
        w("| controller | " + " | ".join(spec.parameters) + " | status | RMS pos shoulder | "
          "RMS pos elbow | RMS T_HM shoulder | RMS T_HM elbow |")
        w("|---|" + "---|" * (len(spec.parameters) + 5))
        for r in report.runs:
            row = report.rows.get(r.key)
            if row is None:
                continue
            w(f"| {r.controller} | " + " | ".join(_fmt(_f(row[p]), 4) for p in spec.parameters)
              + f" | {row['status']} | " + " | ".join(_fmt(_value(row, c), 4) for c in (
                  "rms_pos_shoulder", "rms_pos_elbow", "rms_thm_shoulder", "rms_thm_elbow"))
              + " |")
        w("")
        figs = [p for k, p in report.files.items() if k.startswith("heatmap_")]
        for p in figs:
            w(f"![{p.stem}]({p.name})\n")
    _gains_section(w, spec, report)
    w("## Timing\n")
    lines, _ = _timing(report)
    L.extend(lines)
    w("")
    bad = [(runs[k], r) for k, r in report.rows.items() if r.get("status") != "ok"]
    if bad:
        w("## Failed runs\n")
        w("| key | controller | parameters | message |")
        w("|---|---|---|---|")
        for run, row in bad[:50]:
            params = ", ".join(f"{k} = {v:g}" if isinstance(v, float) else f"{k} = {v}"
                               for k, v in run.params.items())
            msg = row.get("message", "").replace("|", "\\|")
            w(f"| {run.key} | {run.controller} | {params} | {msg} |")
        if len(bad) > 50:
            w(f"\n… and {len(bad) - 50} more (runs.csv).")
        w("")
    return w.write(report.out / "summary.md")
