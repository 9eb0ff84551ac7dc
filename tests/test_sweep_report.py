"""A sweep's report (cosim/studies/sweep_report.py) on its own, from a made-up 2 x 2 grid of
runs (no FMU): the cells, the Markdown summary's tables, wins, timing and failed runs to the
letter, a random sample's run table, the heatmaps' specs and files."""
import math

import numpy as np
import pytest

from cosim.core.master import Experiment
from cosim.studies import batch, sweep_report
from cosim.studies.sweep import SweepReport, SweepSpec

EXP = Experiment(0.0, 2.0, 1e-3)
LOADS, FREQS = (0.0, 5.0), (1 / 3, 0.5)
META = dict(system="/x/ExoSystem.ssp", system_sha256="0123456789abcdef",
            gains_sha256="fedcba9876543210", command="sweep.py tiny")


def _settings_for(ctrl, values):
    s = {f"controller.{j}.{k}": v for j in ("shoulder", "elbow")
         for k, v in (("Kp_star", 2.0 if ctrl == "pd" else 1.0), ("Kd_star", 0.25),
                      ("Kp2", 0.5), ("Ki2", 0.5))}
    return s, ("tuned for the case" if ctrl == "pd" else "fixed")


def _row(run):
    """PD twice the fuzzy PD's errors but at (0 kg, 1/2 Hz) on the shoulder, where it is half;
    the PD at (5 kg, 1/2 Hz) failed."""
    m, f = run.params["plant.m_load"], run.params["human.frequency"]
    pd = run.controller == "pd"
    params = {k: repr(v) for k, v in run.params.items()}       # as runs.csv holds them
    if pd and (m, f) == (5.0, 0.5):
        return dict(params, status="failed", message="plant: diverged | at 1 s",
                    wall_time_s="", run_time_s="", overhead_frac="", warm="false")
    scale = 2.0 if pd else 1.0
    shoulder = (0.5 if pd else 2.0) if (m, f) == (0.0, 0.5) else scale
    return dict(params, status="ok", message="",
                rms_pos_shoulder=str(shoulder * 0.01 * (1 + m)),
                rms_pos_elbow=str(scale * 0.02), rms_thm_shoulder=str(scale * 0.1),
                rms_thm_elbow=str(scale * 0.2 * (1 + f)),
                wall_time_s="1.0" if pd else "2.0", run_time_s="1.5" if pd else "2.2",
                overhead_frac="0.5" if pd else "0.1", warm="false" if pd else "true")


@pytest.fixture
def grid(tmp_path):
    gains = tmp_path / "gains.toml"
    gains.write_text("# PD re-tuned per case\nx = 1\n")
    spec = SweepSpec(name="tiny", description="A 2 x 2 grid.", controllers=("pd", "fuzzy"),
                     gains=gains, experiment=EXP, fixed={"human.amplitude": 0.5},
                     grid={"plant.m_load": list(LOADS), "human.frequency": list(FREQS)})
    points = [{"plant.m_load": m, "human.frequency": f} for m in LOADS for f in FREQS]
    runs = batch.plan(points, spec.controllers, EXP, _settings_for, fixed=spec.fixed)
    report = SweepReport(out=tmp_path, runs=runs, rows={r.key: _row(r) for r in runs}, ran=6,
                         skipped=2, wall_time_s=12.34, executor="2 local workers",
                         restarts=1, files={})
    return spec, report


def test_cells_group_the_rows_by_controller_load_and_frequency(grid):
    spec, report = grid
    groups = sweep_report.cells(spec, report)
    assert list(groups) == [()]                      # no third parameter: one group
    table = groups[()]
    assert sorted(table) == sorted((c, m, f) for c in ("pd", "fuzzy") for m in LOADS
                                   for f in FREQS)
    assert table[("pd", 5.0, 0.5)]["status"] == "failed"
    assert sweep_report.cells(SweepSpec(name="x", grid={"plant.m_load": [0.0]}), report) is None


def test_the_summary_tables_wins_timing_and_failures(grid):
    spec, report = grid
    text = sweep_report.write_summary(spec, report, META).read_text()
    assert (report.out / "summary.md").read_text() == text
    assert text.startswith("# Sweep `tiny`: conventional PD against fuzzy PD\n\nA 2 x 2 grid.\n"
                           "\nProduced by:\n\n    sweep.py tiny\n\n## Set-up\n\n")
    expected = [
        "- System `/x/ExoSystem.ssp` (sha256 0123456789ab); every run 2 s at a communication "
        "step of 0.001 s, gauss-seidel; RMS as Eq. 16 over all rows.",
        f"- Gains `{spec.gains}` (sha256 fedcba987654) — its header: *PD re-tuned per case*.",
        "  - pd, 4 run(s): tuned for the case",
        "- Set in every run: `human.amplitude` = 0.5",
        "- Grid: `human.frequency` ∈ {0.3333, 0.5}; `plant.m_load` ∈ {0, 5}",
        "- Result: 7 of 8 runs ok, 1 failed.",
        "## RMS of q_H − q_M, shoulder [rad]\n\nCells: PD / fuzzy (PD ÷ fuzzy); rows load [kg], "
        "columns motion frequency [Hz].\n\n| load \\ f | 0.3333 | 0.5 |\n|---|---|---|\n"
        "| 0 | 0.02 / 0.01 (2.00) | 0.005 / 0.02 (0.25) |\n| 5 | 0.12 / 0.06 (2.00) | — / 0.06 |",
        "| 0 | 0.5333 / 0.2667 (2.00) | 0.6 / 0.3 (2.00) |",
        "- RMS of q_H − q_M, shoulder: fuzzy lower in 2 of 3 cells; median PD/fuzzy ratio 2 "
        "(range 0.25 – 2).",
        "- RMS of T_HM, elbow: fuzzy lower in 3 of 3 cells; median PD/fuzzy ratio 2 (range 2 – 2).",
        "Fuzzy PD (the same for every run): shoulder: Kp_star 1, Kd_star 0.25; elbow: Kp_star 1, "
        "Kd_star 0.25. Inner PI: shoulder Kp2 0.5, Ki2 0.5; elbow Kp2 0.5, Ki2 0.5.",
        "| 5 | 0.5 | 2 / 0.25 | 2 / 0.25 | tuned for the case |",
        "- Runs: 8 in this sweep; 6 run by this invocation on 2 local workers in 12.3 s, 2 taken "
        "from runs.csv (resumed); the local pool was restarted 1 time(s) after a worker died.",
        "- Per run (median over the ok runs): stepping loop 2 s, whole run in its worker 2.2 s; "
        "overhead (run − loop) / loop 10 % for the 4 runs on reset instances (fmi2Reset), 50 % "
        "for the 3 runs that instantiated the FMUs.",
        "## Failed runs\n\n| key | controller | parameters | message |\n|---|---|---|---|\n"
        f"| {report.runs[6].key} | pd | plant.m_load = 5, human.frequency = 0.5 | "
        "plant: diverged \\| at 1 s |\n",
    ]
    for part in expected:
        assert part in text, part
    assert "## Heatmaps" not in text and "## Ablation" not in text


def test_a_random_sample_gets_a_table_of_its_runs(grid):
    spec, report = grid
    sample = SweepSpec(name="sampled", controllers=("pd", "fuzzy"), gains=spec.gains,
                       experiment=EXP, sample={"n": 4, "seed": 7, "ranges": {
                           "plant.m_load": (0.0, 5.0), "human.frequency": (0.25, 0.5)}})
    text = sweep_report.write_summary(sample, report, META).read_text()
    assert ("- Random sample: 4 points, seed 7, uniform in `plant.m_load` ∈ [0, 5], "
            "`human.frequency` ∈ [0.25, 0.5]") in text
    assert ("## Runs\n\n| controller | human.frequency | plant.m_load | status | RMS pos "
            "shoulder | RMS pos elbow | RMS T_HM shoulder | RMS T_HM elbow |\n"
            "|---|---|---|---|---|---|---|---|\n"
            "| pd | 0.3333 | 0 | ok | 0.02 | 0.04 | 0.2 | 0.5333 |\n") in text
    assert "| pd | 0.5 | 5 | failed | — | — | — | — |\n" in text


def test_frequency_labels_and_file_suffixes():
    assert [sweep_report._label_f(f) for f in (1 / 3, 0.5, 1.0, 0.3, 1 / 7, 0.35)] == [
        "1/3", "1/2", "1", "3/10", "1/7", "0.35"]
    spec = SweepSpec(name="x", grid={"plant.m_load": [0.0], "human.frequency": [0.5],
                                     "plant.b": [0.25], "controller.mode": ["a b"]})
    assert sweep_report._suffix(spec, ()) == ""
    assert sweep_report._suffix(spec, ("a b", 0.25)) == "_controller.mode=a-b_b=0.25"


def test_the_heatmaps_specs_hold_the_cells(grid):
    spec, report = grid
    specs = sweep_report.heatmap_specs(spec, report)
    assert [s["key"] for s in specs] == ["heatmap_position", "heatmap_torque"]
    s = specs[0]
    assert (s["loads"], s["freqs"], s["controllers"]) == (list(LOADS), list(FREQS),
                                                          ["pd", "fuzzy"])
    np.testing.assert_array_equal(s["vals"]["shoulder"]["pd"], [[0.02, 0.005], [0.12, np.nan]])
    np.testing.assert_array_equal(s["vals"]["elbow"]["fuzzy"], [[0.02, 0.02], [0.02, 0.02]])
    assert s["suptitle"] == ("tiny: RMS of q_H − q_M [rad] over load × frequency; 2 s at "
                             "0.001 s")
    assert math.isnan(sweep_report._value(None, "rms_pos_shoulder"))


@pytest.mark.slow
def test_the_heatmaps_are_drawn_to_their_files(grid):
    spec, report = grid
    files = sweep_report.heatmaps(spec, report)
    assert files == {k: report.out / f"{k}.png" for k in ("heatmap_position", "heatmap_torque")}
    for path in files.values():
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
