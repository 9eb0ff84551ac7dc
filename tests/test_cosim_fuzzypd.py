"""The master with the real FMUs (FuzzyPDController): the scenarios, the monolithic check, the
paper's protocol end to end."""
import json

import numpy as np
import pytest

from cosim.core import ssp
from cosim.exo import monolithic
from cosim.studies import paper, paper_ablation, scenarios
from cosim.core.master import Experiment, Master

pytestmark = pytest.mark.fmu


@pytest.fixture(scope="module")
def default_run(ssp_path):
    return scenarios.default(plot=False, system=ssp_path)


def test_the_default_scenario_runs_as_a_function(ssp_path, default_run):
    r = default_run
    assert r.failure is None and r.data.shape[0] == 3001
    assert r.parameters["controller"] == {"fuzzy": True}
    assert r.parameters["plant"] == {"m_load": 0.0}
    assert not np.isnan(r.data).any()
    ctrl = ssp.read(ssp_path).components["controller"]
    kp_star = float(ctrl.variables["shoulder.Kp_star"].start)
    kp = r["controller.shoulder.Kp"]
    assert np.all((kp >= kp_star - 1e-12) & (kp <= kp_star + 10 + 1e-12)), \
        "Kp1 = Kp* + dKp with dKp in [0, 10] (docs/MODEL.md section 2)"
    assert np.ptp(kp) > 0, "the fuzzy PD must adapt its gain"


@pytest.mark.parametrize("settings", [
    {"human.amplitude": "pi/3", "human.frequency": "1/3", "plant.m_load": 0.0,
     "controller.fuzzy": True},
    {"human.amplitude": "3/pi", "human.frequency": "1/6", "plant.m_load": 10.0,
     "controller.fuzzy": False},
], ids=["default", "pd-10kg-slow"])
def test_gauss_seidel_equals_the_monolithic_loop_to_1e_9_rad(ssp_path, settings):
    system = ssp.read(ssp_path)
    co = Master(system, settings, Experiment()).run()
    mono = monolithic.simulate(system, settings, Experiment())
    assert co.failure is None and co.columns == mono.columns
    for col in ("plant.shoulder.qM", "plant.elbow.qM"):
        np.testing.assert_allclose(co[col], mono[col], rtol=0, atol=1e-9, err_msg=col)
    for col in ("plant.shoulder.THM", "plant.elbow.THM", "controller.shoulder.U",
                "controller.elbow.U"):
        np.testing.assert_allclose(co[col], mono[col], rtol=0, atol=1e-6, err_msg=col)
    np.testing.assert_array_equal(co["controller.shoulder.saturation_count"],
                                  mono["controller.shoulder.saturation_count"])


def test_the_default_scenario_is_bit_identical_run_to_run(ssp_path, default_run):
    again = scenarios.default(plot=False, system=ssp_path)
    assert np.array_equal(again.data, default_run.data)


def test_a_scenario_function_writes_its_files(ssp_path, tmp_path):
    r = scenarios.run("jacobi", out_dir=tmp_path, plot=False, system=ssp_path, stop_time=0.5)
    assert r.experiment.algorithm == "jacobi" and len(r.data) == 501
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["algorithm"] == "jacobi" and m["steps"] == 500
    assert (tmp_path / "results.csv").exists() and not (tmp_path / "plots.png").exists()


@pytest.mark.slow
def test_the_papers_protocol_writes_its_report(ssp_path, tmp_path):
    report = paper.run_protocol(tmp_path, jobs=2, progress=False, ssp=ssp_path)
    text = report.read_text()
    for title in ("Table 4", "Table 5", "Table 7", "Table 8", "Motion start",
                  "Jacobi against Gauss-Seidel", "Where we agree"):
        assert title in text, title
    for num in range(7, 13):
        for amp in paper.AMPLITUDES:
            assert (tmp_path / f"fig{num:02d}_{amp}.png").exists(), (num, amp)
    A = json.loads((tmp_path / "paper_metrics.json").read_text())["analysis"]
    assert A["monolithic"]["max_qM"] <= 1e-9, "GS must equal the monolithic loop"
    assert not A["failures"], A["failures"]
    # 5 cases x 2 readings x (2 PDs, the fuzzy PD, its scheduler frozen at the initial and at
    # the mean gains, the ZN-initialised fuzzy PD and that frozen at its mean gains)
    assert len(list((tmp_path / "runs").glob("*.csv"))) == 70
    for heading in ("Against PD (Ziegler–Nichols)", "Against PD (optimised)", "Ku = "):
        assert heading in text, heading
    import csv
    with open(tmp_path / "verdicts.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == list(paper.VERDICT_COLUMNS)
    assert rows[0]["baseline"] == "frozen_init", "the ablation's rows first"
    for baseline, design in (("zn", "fuzzy"), ("optimised", "fuzzy"), ("zn", "fuzzy_zn"),
                             ("frozen_init", "fuzzy"), ("frozen_mean", "fuzzy"),
                             ("frozen_init", "fuzzy_zn"), ("frozen_mean", "fuzzy_zn")):
        mine = [r for r in rows if (r["baseline"], r["design"]) == (baseline, design)
                and r["table"] != "peak_force"]
        assert len(mine) == 48, baseline        # 4 tables x 3 cases x 2 joints x 2 readings
        assert len({(r["amplitude"], r["table"], r["case"], r["joint"]) for r in mine}) == 48
    assert "## Verdicts" in text and text.index("## Verdicts") < text.index("Where we agree")
    assert "1. **What the adaptation adds**" in text
    assert "## Peak interaction force and safety" in text
    # the cells are the report's tables: the optimised PD's default-case cell is its run's RMS
    cell = next(r for r in rows if (r["baseline"], r["amplitude"], r["table"], r["case"],
                                    r["joint"]) == ("optimised", "pi3", "table4", "0kg", "elbow"))
    runs = json.loads((tmp_path / "paper_metrics.json").read_text())["runs"]
    m = runs["pi3/0kg/pd/gauss-seidel"]["metrics"]["rms_position_error"]["elbow"]
    assert float(cell["pd"]) == m
    # a rerun into the same folder resumes: the runs recorded there are reused (three lost,
    # as if it had been stopped) and the numbers are those of the whole run
    verdicts = (tmp_path / "verdicts.csv").read_text()
    lines = (tmp_path / "runs.csv").read_text().splitlines(keepends=True)
    first, _ = paper.plan(ssp_path)
    second = [r for r in first if r.label[2] in paper_ablation.DESIGNS and
              r.label[3] == "gauss-seidel" and r.kind == "cosim"]     # frozen at the mean
    assert len(lines) == 1 + len(first) + len(second)
    (tmp_path / "runs.csv").write_text("".join(lines[:-3]))   # three of the second stage lost
    said = []
    paper.run_protocol(tmp_path, jobs=2, progress=False, ssp=ssp_path, say=said.append)
    assert said == [f"paper runs: {len(first)} of {len(first)} runs reused from "
                    f"{tmp_path / 'runs.csv'}, 0 to run",
                    f"paper runs: {len(second) - 3} of {len(second)} runs reused from "
                    f"{tmp_path / 'runs.csv'}, 3 to run"], said
    assert (tmp_path / "verdicts.csv").read_text() == verdicts
    again = json.loads((tmp_path / "paper_metrics.json").read_text())["analysis"]
    assert again["claims"] == A["claims"] and again["jacobi"] == A["jacobi"]
