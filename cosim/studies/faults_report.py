"""The fault campaign's report: faults.csv, report.md, the figures and the README's table.

What :func:`cosim.studies.faults.run_campaign` writes from its runs, as
:mod:`cosim.studies.sweep_report` is the sweep's: :func:`write_csv` (faults.csv),
:func:`report_text` (report.md), :func:`figure` (one per fault), and :func:`update_readme`,
the campaign's table in docs/RESULTS.md between :data:`README_BEGIN` and :data:`README_END`
(``make readme``, tools/update_readme.py).
"""
from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Dict, List

import numpy as np

from cosim.studies.faults_catalogue import _ENTRIES, COLUMNS, SHORT, Timing
from cosim.studies.faults_physics import FORCE_LIMIT_N, braking

__all__ = ["headline", "write_csv", "README_BEGIN", "README_END", "update_readme",
           "markdown_table", "figure", "report_text"]


def headline(rows: List[dict]) -> str:
    """How many rows, with and without the supervisor, stay within :data:`FORCE_LIMIT_N` over
    the whole run (the start included), and after the onset alone."""
    parts = []
    for sup, name in ((True, "with the supervisor"), (False, "without it")):
        rs = [r for r in rows if r["supervisor"] == sup
              and isinstance(r["peak_force_run_N"], float)]
        run = sum(r["peak_force_run_N"] <= FORCE_LIMIT_N for r in rs)
        after = sum(r["peak_force_N"] <= FORCE_LIMIT_N for r in rs)
        parts.append(f"{name} {run} of {len(rs)} rows within {FORCE_LIMIT_N:g} N over the "
                     f"whole run ({after} after the onset alone)")
        if sup:
            unc = sum(str(r["reason"]).startswith("uncontainable:") for r in rs)
            parts[-1] += f", {unc} `uncontainable:`"
    return "**" + "; ".join(parts) + ".**"


def _cell(value) -> str:
    if value == "" or value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return "nan" if math.isnan(value) else f"{value:.4g}"
    return str(value)


def write_csv(rows: List[dict], path: Path) -> Path:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(COLUMNS)
        for row in rows:
            w.writerow([_cell(row[c]) for c in COLUMNS])
    return path


#: the lines that enclose the campaign's table in docs/RESULTS.md (make readme rewrites it)
README_BEGIN = "<!-- fault campaign table: written by make readme (tools/update_readme.py) from out/faults/faults.csv -->"
README_END = "<!-- end of the fault campaign table -->"


def update_readme(readme: Path, csv_path: Path) -> bool:
    """Replace the table between :data:`README_BEGIN` and :data:`README_END` in ``readme``
    with ``csv_path`` as Markdown; False (nothing written) when the markers are missing."""
    text = Path(readme).read_text()
    a, b = text.find(README_BEGIN), text.find(README_END)
    if a < 0 or b < a:
        return False
    new = text[:a + len(README_BEGIN)] + "\n" + markdown_table(csv_path) + "\n" + text[b:]
    if new != text:
        Path(readme).write_text(new)
    return True


def markdown_table(csv_path: Path) -> str:
    """faults.csv as a Markdown table (what report.md and README.md show)."""
    from cosim.studies.report import Markdown
    with open(csv_path, newline="") as fh:
        rows = list(csv.reader(fh))
    doc = Markdown()
    doc.table(rows[0], [[cell.replace("|", "\\|") for cell in r] for r in rows[1:]])
    return "\n".join(doc.lines)


def figure(spec: dict, shared=None) -> str:
    """``spec``: ``key`` (the fault), ``series`` (``[(joint, m_load, supervisor, time, force,
    peak, reason)]``), ``timing``, ``path``: |F_HM| over time, one panel per joint and load,
    with and without the supervisor, the 150 N line and the onset; returns the path written."""
    from cosim.core.output import _pyplot
    name, series, timing, path = spec["key"], spec["series"], spec["timing"], spec["path"]
    entry = _ENTRIES[name]
    plt = _pyplot()
    panels = [(j, m) for j in entry.joints for m in entry.loads]
    fig, axes = plt.subplots(1, len(panels), figsize=(max(7.0, 4.2 * len(panels)), 3.6),
                             squeeze=False, sharey=True)
    top = 2.5 * FORCE_LIMIT_N
    for ax, (j, m) in zip(axes[0], panels):
        for sup, style in ((False, dict(color="0.45", lw=2.2, label="without supervisor")),
                           (True, dict(color="tab:blue", lw=1.0, label="with supervisor"))):
            for joint, load, supervised, t, force, peak, reason in series:
                if (joint, load, supervised) != (j, m, sup):
                    continue
                at = dict(xy=(0.98, 0.92 - 0.08 * sup), xycoords="axes fraction", ha="right",
                          fontsize=7, color=style["color"])
                if t:
                    ax.plot(t, np.minimum(np.asarray(force), top), **style)
                    if isinstance(peak, float) and peak > top:
                        ax.annotate(f"peak {peak:.0f} N", **at)
                else:
                    ax.plot([], [], **style)
                    ax.annotate(f"{'with' if sup else 'without'}: {reason[:48]}", **at)
        ax.axhline(FORCE_LIMIT_N, color="tab:red", lw=0.8, ls="--", label="150 N (ISO/TS 15066)")
        ax.axvline(timing.onset, color="k", lw=0.6, ls=":")
        ax.set_title(f"{j}, {m:g} kg" if j != "-" else f"{m:g} kg at the start", fontsize=9)
        ax.set_xlabel("time [s]")
        ax.set_ylim(0, top * 1.02)
        ax.grid(True, lw=0.3)
    axes[0, 0].set_ylabel("|F_HM| [N]")
    axes[0, 0].legend(fontsize=7, loc="upper left")
    import textwrap
    fig.suptitle(textwrap.fill(f"{name}: {entry.what} (from {timing.onset:g} s; clipped at "
                               f"{top:g} N)", 40 * len(panels) if len(panels) > 1 else 90),
                 fontsize=9)
    fig.subplots_adjust(left=0.06 if len(panels) > 1 else 0.1, right=0.99, bottom=0.15,
                        top=0.8, wspace=0.08)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return str(path)


def report_text(rows, csv_path: Path, figures, physics_of, off_at_onset, verdicts,
            timing: Timing, wall: float, jobs: int, path: Path,
            tripped_at_onset: Dict[tuple, float] | None = None) -> str:
    """report.md: the settings, the table (faults.csv), the uncontainable faults with their
    physics, the rows where the supervisor's safe state is above the limit, the figures."""
    reason = {id(r): str(r["reason"]) for r in rows}
    waiting = [r for r in rows if reason[id(r)].startswith("waiting:")]
    unc = [r for r in rows if reason[id(r)].startswith("uncontainable:")]
    over = [r for r in rows if r["supervisor"] and isinstance(r["peak_force_run_N"], float)
            and r["peak_force_run_N"] > FORCE_LIMIT_N and not reason[id(r)].startswith("uncont")]
    c = braking()
    lines = [
        "# Fault campaign: single faults with and without the safety supervisor", "",
        f"`python cosim/run.py faults{' --short' if timing == SHORT else ''}` on `{path.name}`:"
        f" {len(rows)} runs of {timing.stop_time:g} s at 1 ms (fuzzy-PD, A = π/3, f = 1/3 Hz, "
        f"Gauss–Seidel), every fault from {timing.onset:g} s to the end; {wall:.1f} s on "
        f"{jobs if jobs else 'no'} worker process{'es' if jobs != 1 else ''}. Computed, never "
        "typed in: the table is `faults.csv`.", "",
        "Without the supervisor, it and its connections are removed from the system (the "
        "plant's STO and selector inputs stay 0: torque on, the controller's commands). The supervisor runs with its defaults "
        "(`supervisor_fmu/README.md` §3). Sensor faults (`T_HM`, `q_M`) corrupt what every "
        "consumer of the output sees (controller and supervisor); controller-output faults act "
        "on `controller.U` (plant and supervisor); a dead motor is its drive's STO held at 1 "
        "whatever the supervisor commands; a controller that refuses a NaN input (its own check) "
        "is dropped from the run with its drive at 0 V, as its README says it leaves it. The "
        "measures cover the onset to the end of the run, but `peak_force_run_N` = max "
        "hypot(Fx, Fy) over the whole run (the start included: what the wearer gets, and what "
        "the headline below counts); `peak_force_N` = max hypot(Fx, Fy), "
        "`peak_THM_Nm` = max |T_HM| of either joint, `peak_error_rad` = max |q_H − q_M| of "
        "either joint; `detect_ms` = the supervisor's `trip_time` minus the onset, `safe_ms` = "
        "from then to the safe state as the supervisor defines it (each joint driven by its "
        "fallback law, or its STO at the plant with the current at 5 % or braking; "
        "`safetysupervisor_model.safe_state_time`). The supervisor's reaction "
        "(`supervisor_fmu/README.md` §5): its own fallback force law on both drives, closed on "
        "a measurement the violation does not implicate; for a motor that disagrees with its "
        "armature model, that drive off and the one-drive law (Eq. S13) on the other; torque "
        "off where no law can run (both motors implausible, a suspect current sensor). Limit: "
        f"{FORCE_LIMIT_N:g} N (ISO/TS 15066, quasi-static contact, upper arm and elbow).", ""]
    if waiting:
        lines += [f"**Waiting:** {len(waiting)} with-supervisor rows were not run: "
                  f"{reason[id(waiting[0])][len('waiting: '):]}.", ""]
    lines += ["## The table", "", headline(rows), "", markdown_table(csv_path)]
    lines += ["", "## The physics: what switching the drives off costs the wearer", "",
              "The wearer is a prescribed motion (`HumanMotion`: a kinematic source that does "
              "not yield), joined to the arm by the stiff interaction spring. A drive switched "
              f"off brakes: its armature is closed through RA + R_brake, {c:.0f} N·m·s/rad per "
              "joint at the default R_brake. The force with which the wearer drags the arm "
              "along its motion after the onset, simulated (both STO held from the onset: the "
              "best-timed torque-off trip) and estimated (`following_force`: the "
              "torque-free joints' inertia, Coriolis, gravity and braking carried by the "
              "interaction, the arm following the wearer exactly, which overestimates it: the "
              "braked arm lags on the spring):", "",
              "| m_load [kg] | both drives off from the onset: peak F_HM, simulated [N] | "
              "quasi-steady estimate [N] |", "|---|---|---|"]
    for m in sorted({m for (_, _, m) in physics_of}):
        ph = next(v for (_, _, load), v in physics_of.items() if load == m)
        lines.append(f"| {m:g} | {_cell(off_at_onset.get(m, ''))} | {ph['safe_state_N']:.0f} |")
    dead = [(k, v) for k, v in physics_of.items() if "best_N" in v]
    if dead:
        lines += ["", "A drive that is dead (off whatever is commanded), the other commanded "
                  "at best (quasi-steady estimate, by the force alone: the cuff's torque `Tz` "
                  "carries the rest):", "",
                  "| fault | joint | m_load [kg] | least peak F_HM [N] | cuff torque Tz up to "
                  "[N·m] |", "|---|---|---|---|---|"]
        lines += [f"| {f} | {j} | {m:g} | {v['best_N']:.0f} | {v['best_Tz_Nm']:.0f} |"
                  for (f, j, m), v in dead]
    lines += ["", "## Faults this supervisor cannot contain", "",
              "A fault is `uncontainable` (`containment` in `cosim/studies/faults_physics.py`) when "
              "nothing tried here keeps the force within the limit: left running, the drives exceed it (the run without the supervisor); "
              "switched off at the very onset they exceed it too (the table above); and the "
              "supervisor made to trip at the very onset (its force limit set to ~0 there: its "
              "fallback law from the first sample, or torque off where that law cannot run) "
              "exceeds it as well -- for a dead motor, whose reaction is the one-drive law "
              "(the dead drive off, Eq. S13 on the other: `supervisor_fmu/README.md` §5), which "
              "a force trip would not give, the supervised run itself, detected within a few ms "
              "of the onset. For a dead motor the reason adds the computed quasi-steady bound "
              "of commanding the healthy drive as well as can be, by the force alone, with the "
              "cuff's torque carrying the rest. It leaves out the dynamics: the dead joint, "
              "braked by its armature alone, swings lightly damped on the cuff's stiff spring "
              "whenever the motion excites it -- the takeover, the wearer's elbow "
              "reversing at its kinks -- and a law robustly stable with one drive off "
              "(`cosim/studies/one_drive.py`) damps that swing only partly. Where the bound is "
              "below the limit a better law might do what this one does not, so the verdict is "
              "about the reactions measured, not a proof that no supervisor could.", ""]
    for (fault, joint, m), verdict in verdicts.items():
        if verdict:
            lines.append(f"* `{fault}` ({joint}, {m:g} kg): {verdict[len('uncontainable: '):]}.")
    if not unc:
        lines.append("None.")
    if over:
        at_onset = tripped_at_onset or {}
        lines += ["", "## With the supervisor above the limit, not uncontainable", "",
                  "Over the whole run; where it is so after the onset too, left running the "
                  "drives stay within the limit, or the supervisor tripped at the very onset "
                  "stays within it (so the detection came too late for this fault):", ""]
        for r in over:
            ref = at_onset.get((r["fault"], r["joint"], r["m_load"]))
            seen = (f", detected at {r['detect_ms']:.0f} ms" if isinstance(r["detect_ms"], float)
                    else "")
            lines.append(f"* `{r['fault']}` ({r['joint']}, {r['m_load']:g} kg): peak "
                         f"{r['peak_force_run_N']:.0f} N over the run, {r['peak_force_N']:.0f} N "
                         f"after the onset{seen}"
                         + (f"; tripped at the onset {ref:.0f} N" if isinstance(ref, float)
                            else "") + f"; {reason[id(r)]}")
    lines += ["", "## Figures", ""]
    for name, fig in figures.items():
        lines += [f"![{name}]({fig.name})", ""]
    return "\n".join(lines) + "\n"
