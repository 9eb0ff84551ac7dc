"""The exoskeleton system's figure of a run (``plots.png``): tracking (q_H and q_M), position
error q_H - q_M and interaction torque T_HM over time, shoulder and elbow, as in the paper's
Figs. 7-12 (matplotlib, Agg; a line of more than 4000 samples is drawn as its min/max
envelope, :func:`cosim.core.output.envelope`), and what a run of the system writes
(:func:`write_all`)."""
from __future__ import annotations

from pathlib import Path
from typing import Dict

from cosim.core import output
from cosim.core.master import RunResult
from cosim.core.output import _pyplot, envelope, mark_axes
from cosim.exo import tracking
from cosim.exo.system import JOINTS

__all__ = ["plot_runs", "plot_run", "plot_results_file", "write_all", "COLUMNS"]

#: the columns the figure draws
COLUMNS = ["time", *tracking.SUMMARY_COLUMNS]


def plot_runs(runs: Dict[str, RunResult], path: Path, title: str = "", marks=()) -> Path:
    """Tracking, position error and interaction torque (rows) for shoulder and elbow
    (columns), one line per run in ``runs`` (label -> result), as in the paper's Figs. 7-12;
    ``marks`` (:func:`cosim.core.output.mark_axes`) drawn on every panel."""
    plt = _pyplot()
    fig, axes = plt.subplots(3, 2, figsize=(11, 8.5), sharex=True)
    styles = ["-", "--", "-.", ":"]
    first = next(iter(runs.values()))
    for c, joint in enumerate(JOINTS):
        ax = axes[0, c]
        ax.plot(*envelope(first.time, first[f"human.{joint}.qH"]), color="k", lw=1.0,
                label="human q_H")
        for k, (label, r) in enumerate(runs.items()):
            ax.plot(*envelope(r.time, r[f"plant.{joint}.qM"]), ls=styles[k % 4], lw=1.0,
                    label=f"exoskeleton q_M ({label})")
            axes[1, c].plot(*envelope(r.time, tracking.position_error(r, joint)),
                            ls=styles[k % 4], lw=1.0, label=label)
            axes[2, c].plot(*envelope(r.time, r[f"plant.{joint}.THM"]), ls=styles[k % 4],
                            lw=1.0, label=label)
        ax.set_title(f"{joint}")
        axes[0, c].set_ylabel("angle [rad]")
        axes[1, c].set_ylabel("q_H − q_M [rad]")
        axes[2, c].set_ylabel("T_HM [N·m]")
        axes[2, c].set_xlabel("time [s]")
        for ax in axes[:, c]:
            ax.grid(True, lw=0.3)
    if marks:
        mark_axes(axes.ravel(), marks)
    for c in range(len(JOINTS)):
        axes[0, c].legend(fontsize=7, loc="best")
        axes[1, c].legend(fontsize=7, loc="best")
    if title:
        fig.suptitle(title, fontsize=10)
    # fixed margins: tight_layout costs as much as drawing the lines
    fig.subplots_adjust(left=0.07, right=0.985, bottom=0.065, top=0.93, wspace=0.2, hspace=0.12)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def plot_run(result: RunResult, path: Path, title: str = "", marks=()) -> Path:
    return plot_runs({result.experiment.algorithm: result}, path, title, marks)


def plot_results_file(results_path: Path, path: Path, experiment, parameters, title: str = "",
                      marks=()) -> Path:
    """:func:`plot_run` of a streamed run, from the columns it draws of its results file."""
    names, data = output.read_results(results_path, COLUMNS)
    shown = RunResult(columns=names, data=data, experiment=experiment, parameters=parameters)
    return plot_run(shown, path, title, marks)


def write_all(result: RunResult, out_dir: Path, plot: bool = True, title: str = "",
              m: Dict[str, object] | None = None, marks=()) -> dict:
    """Write results.csv, metrics.json (``m``, or the run's :func:`cosim.exo.tracking.metrics`)
    and (with ``plot``, for a run of this system) plots.png with ``marks`` into ``out_dir``."""
    m = tracking.metrics(result) if m is None else m
    draw = None
    if plot and "rms_position_error" in m:
        def draw(r, path):
            return plot_run(r, path, title, marks)
    return output.write_all(result, out_dir, m, draw)
