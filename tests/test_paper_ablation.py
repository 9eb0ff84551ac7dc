"""The paper protocol's ablation (the scheduler frozen at the initial and at the run-mean
gains), its ZN-initialised fuzzy reading, the unsafe runs and the verdict sentences: on
made-up runs (pure), the system's force limit and the ZN file (built FMUs / tuning)."""
import csv
import math

import numpy as np
import pytest

from cosim.studies import paper, paper_ablation, paper_report

COLUMNS = ["time", "human.shoulder.qH", "human.elbow.qH", "plant.shoulder.qM", "plant.elbow.qM",
           "plant.shoulder.THM", "plant.elbow.THM", "plant.Fx", "plant.Fy",
           "controller.shoulder.Kp", "controller.shoulder.Kd", "controller.elbow.Kp",
           "controller.elbow.Kd"]


def _run(error, force, kp=(3.0, 5.0), key=None):
    """A made-up run: position error ``error`` (constant), |F_HM| peaking at ``force``,
    the scheduled shoulder Kp ramping over ``kp`` (elbow: constant 2)."""
    n = 3001
    t = np.arange(n) * 1e-3
    e = np.full(n, error)
    fx = np.linspace(0.0, force, n)
    data = np.column_stack([t, t, t, t - e, t - e, 10 * e, 10 * e, fx, np.zeros(n),
                            np.linspace(*kp, n), np.full(n, 0.02), np.full(n, 2.0),
                            np.full(n, 0.01)])
    m = {"rms_position_error": {j: error for j in paper.JOINTS},
         "rms_interaction_torque": {j: 10 * error for j in paper.JOINTS},
         "real_time_factor": 20.0}
    return dict(key=key, columns=COLUMNS, data=data, metrics=m, failure=None, wall_time_s=0.1)


@pytest.fixture(scope="module")
def analysis():
    """The ZN PD twice the fuzzy PD's error and over the force limit at 10 kg; the shipped
    fuzzy PD's scheduler frozen at its initial gains 1.1 times its error, at its mean gains
    0.9 times; the ZN-initialised design 1.5 (its initial gains: the ZN PD) and 1.0."""
    scale = {"pd_zn": 2.0, "pd": 0.5, "fuzzy": 1.0, "fuzzy_init": 1.1, "fuzzy_mean": 0.9,
             "fuzzy_zn": 4 / 3, "fuzzy_zn_mean": 4 / 3}
    results = {}
    for amp in paper.AMPLITUDES:
        for case in paper.CASES:
            for ctrl, s in scale.items():
                force = 400.0 if (ctrl == "pd_zn" and case.key == "10kg") else 50.0 * s
                key = (amp, case.key, ctrl, "gauss-seidel")
                results[key] = _run(0.01 * s, force, key=key)
    notes = {(b, c.key): "tuned" for b in paper.BASELINES for c in paper.CASES}
    return paper.analyse(results, notes, f_max=150.0)


def test_the_ablation_compares_each_fuzzy_design_with_its_frozen_scheduler(analysis):
    A = analysis
    e = A["ablation"][("fuzzy", "frozen_init", "pi3", "5kg", "elbow")]
    assert e["position"]["ratio"] == pytest.approx(1.1, rel=1e-12)
    assert e["position"]["difference"] == pytest.approx(0.001, rel=1e-9)
    assert e["torque"]["ratio"] == pytest.approx(1.1, rel=1e-12)
    assert e["span"] == (2.0, 2.0), "the scheduled Kp's range over the fuzzy run"
    assert A["ablation"][("fuzzy", "frozen_init", "pi3", "5kg", "shoulder")]["span"] == (3.0, 5.0)
    m = A["ablation"][("fuzzy", "frozen_mean", "pi3", "5kg", "elbow")]
    assert m["position"]["ratio"] == pytest.approx(0.9, rel=1e-12)
    # the ZN design's frozen-at-initial-gains reference is the ZN PD itself
    z = A["ablation"][("fuzzy_zn", "frozen_init", "3pi", "0kg", "shoulder")]
    assert z["position"]["ratio"] == pytest.approx(1.5, rel=1e-12)
    cuff = A["ablation"][("fuzzy", "frozen_init", "pi3", "0kg", "cuff")]
    assert cuff["peak"]["ratio"] == pytest.approx(1.1, rel=1e-12)


def test_verdicts_lead_with_the_ablation_rows_and_flag_the_unsafe_runs(analysis):
    rows = paper_report.as_dicts(paper.verdict_rows(analysis))
    assert rows[0]["baseline"] in ("frozen_init", "frozen_mean"), "the ablation comes first"
    kinds = {(r["baseline"], r["design"]) for r in rows}
    assert kinds == {("frozen_init", "fuzzy"), ("frozen_mean", "fuzzy"),
                     ("frozen_init", "fuzzy_zn"), ("frozen_mean", "fuzzy_zn"),
                     ("zn", "fuzzy_zn"), ("zn", "fuzzy"), ("optimised", "fuzzy")}
    for kind in kinds:           # 4 tables x 3 cases x 2 joints x 2 readings, 5 peaks x 2
        mine = [r for r in rows if (r["baseline"], r["design"]) == kind]
        assert len([r for r in mine if r["table"] != "peak_force"]) == 48, kind
        assert len([r for r in mine if r["table"] == "peak_force"]) == 10, kind
    zn10 = [r for r in rows if r["baseline"] == "zn" and r["case"] == "10kg"]
    assert zn10 and all(r["pd_unsafe"] and not r["fuzzy_unsafe"] for r in zn10)
    assert not any(r["pd_unsafe"] for r in rows if r["case"] != "10kg")
    cell = next(r for r in rows if (r["baseline"], r["design"], r["amplitude"], r["table"],
                                    r["case"], r["joint"]) ==
                ("frozen_mean", "fuzzy", "pi3", "table4", "0kg", "elbow"))
    assert cell["ratio"] == pytest.approx(0.9) and cell["pd"] == pytest.approx(0.009)


def test_verdicts_csv_has_the_columns_and_reads_back(analysis, tmp_path):
    path = paper.write_verdicts(analysis, tmp_path / "verdicts.csv")
    with open(path) as fh:
        raw = list(csv.DictReader(fh))
    assert list(raw[0]) == list(paper.VERDICT_COLUMNS)
    back = paper_report.read_verdicts(path)
    assert back == paper_report.as_dicts(paper.verdict_rows(analysis))


def test_the_first_verdict_is_the_adaptations_and_the_unsafe_line_names_the_run(analysis):
    rows = paper_report.as_dicts(paper.verdict_rows(analysis))
    s = paper_report.verdict_sentences(rows, 150.0)
    assert s[0].startswith("**What the adaptation adds**")
    assert "against its scheduler frozen at the initial gains Kp*, Kd*: position ratio 1.1 " \
        "(median; 1.1–1.1" in s[0]
    assert "the fuzzy PD lower in 10 of 10" in s[0], "10 distinct cells, 0 kg counted once"
    assert "a fixed PD at the gains the scheduler used on average does as well" in s[0]
    assert s[-1].startswith("**Unsafe** (peak |F_HM| over the supervisor's force limit "
                            "F_max = 150 N")
    assert "the Ziegler–Nichols PD at 10 kg, A = π/3 (400 N)" in s[-1]
    assert "the Ziegler–Nichols PD at 10 kg, A = 3/π (400 N)" in s[-1]
    assert paper_report.safety_sentence(rows, None).startswith("**Safety**: the system has no "
                                                               "supervisor")
    zn = next(x for x in s if x.startswith("**The paper's protocol as printed"))
    assert "position ratio 1.5 (median" in zn and "holds." in zn


def test_an_adaptation_that_beats_its_mean_gains_is_said_so():
    rows = [dict(baseline="frozen_mean", design="fuzzy", amplitude="pi3", table=t, case=c,
                 joint=j, pd=1.2, fuzzy=1.0, ratio=1.2, difference=0.2, pd_unsafe=False,
                 fuzzy_unsafe=False)
            for t in ("table4", "table5") for c in ("0kg", "5kg") for j in paper.JOINTS]
    s = paper_report.adaptation_sentence(rows, "fuzzy")
    assert "the scheduler does better than a fixed PD at its own mean gains" in s


def test_the_frozen_mean_stage_freezes_each_fuzzy_run_at_its_own_mean_gains():
    runs, _ = paper.plan()
    assert not [r for r in runs if r.controller in paper_ablation.SECOND_STAGE]
    fuzzy = [r for r in runs if r.controller in ("fuzzy", "fuzzy_zn")
             and r.experiment.algorithm == "gauss-seidel" and r.kind == "cosim"]
    results = {r.label: _run(0.01, 50.0) for r in fuzzy}
    more = paper.frozen_mean_runs(runs, results)
    assert len(more) == len(fuzzy) == 20     # 5 cases x 2 designs x 2 readings
    m = more[0]
    assert m.label[2] == m.controller == f"{fuzzy[0].controller}_mean"
    assert m.settings["controller.fuzzy"] is False
    assert m.settings["controller.shoulder.Kp_star"] == pytest.approx(4.0)   # mean of 3 -> 5
    assert m.settings["controller.elbow.Kd_star"] == pytest.approx(0.01)
    assert m.settings["plant.m_load"] == fuzzy[0].settings["plant.m_load"]
    assert "controller.shoulder.dKp_scale" not in m.settings


def test_the_zn_initialised_fuzzy_pd_takes_the_zn_pds_gains_and_its_scaling():
    from controller_fmu import fuzzypd_model as ctl
    zn = ctl.load_tuned_gains(ctl.ZN_GAINS_FILE)
    for c in zn["conventional_pd"]:
        s, note = paper_ablation.zn_fuzzy_settings(c["m_load"], c["frequency"])
        assert note == "tuned" and s["controller.fuzzy"] is True
        assert 0.0 < c["fuzzy_output_scale"] <= 1.0
        for j in paper.JOINTS:
            assert s[f"controller.{j}.Kp_star"] == c[j]["Kp"]
            assert s[f"controller.{j}.dKp_scale"] == s[f"controller.{j}.dKd_scale"] == \
                c["fuzzy_output_scale"]
    s, note = paper_ablation.zn_fuzzy_settings(3.0, 0.25)
    assert s is None and note == "zn_gains.toml has no case 3 kg, 0.25 Hz"


@pytest.mark.fmu
def test_the_force_limit_is_the_systems_supervisor_default(ssp_path):
    from cosim.core import ssp
    from supervisor_fmu import safetysupervisor_model as sm
    system = ssp.read(ssp_path)
    assert paper_ablation.force_limit(system) == sm.SupervisorParameters().F_max
    del system.components["supervisor"]
    assert paper_ablation.force_limit(system) is None


def test_the_readme_block_is_written_between_its_markers(analysis, tmp_path):
    csv_path = paper.write_verdicts(analysis, tmp_path / "verdicts.csv")
    readme = tmp_path / "README.md"
    readme.write_text(f"intro\n{paper_report.README_BEGIN}\nold text\n"
                      f"{paper_report.README_END}\nrest\n")
    assert paper_report.update_readme(readme, csv_path, 150.0)
    text = readme.read_text()
    assert "old text" not in text and text.startswith("intro\n") and text.endswith("rest\n")
    body = text.split(paper_report.README_BEGIN)[1].split(paper_report.README_END)[0]
    assert body.strip().startswith("* **What the adaptation adds**")
    assert paper_report.update_readme(readme, csv_path, 150.0)     # idempotent
    assert readme.read_text() == text
    (tmp_path / "plain.md").write_text("no markers\n")
    assert not paper_report.update_readme(tmp_path / "plain.md", csv_path, 150.0)


def test_conditioning_brackets_the_ultimate_gain():
    from cosim.studies import tuning as tc
    base = tc.base_from(tc.ctl.load_tuned_gains())
    Kp2, Ki2 = tc.pi_gains(base)
    c = tc.conditioning(10.0, Kp2, Ki2)
    assert c["growth_below"] < 0.0 < c["growth_above"], "decays below Ku, grows above"
    assert abs(c["growth_above"]) < 0.05, "the default plant: Ku is ill-conditioned at 10 kg"
    assert 0.0 < c["zeta_zero"] < 0.01
    assert tc.growth_rate(10.0, c["Ku"], Kp2, Ki2) == pytest.approx(0.0, abs=1e-6)


@pytest.mark.slow
def test_the_stable_output_scale_is_the_largest_robustly_stable_one():
    from cosim.studies import tuning as tc
    base = tc.base_from(tc.ctl.load_tuned_gains())
    Kp2, Ki2 = tc.pi_gains(base)
    kp, kd = 0.5433123324627601, 0.003154505815211622        # the ZN PD at 0 kg
    s = tc.stable_output_scale(0.0, (kp, kp), (kd, kd), Kp2, Ki2)
    assert 0.0 < s < 1.0

    def radius(x):
        return tc.robust_radius(0.0, tc.fuzzy_box((kp, kd, kp, kd, x, x, x, x)), Kp2, Ki2)

    assert radius(s) < 1.0 <= radius(1.03 * s)
    assert math.isclose(s, tc.ctl.load_tuned_gains(tc.ctl.ZN_GAINS_FILE)["conventional_pd"][0][
        "fuzzy_output_scale"], rel_tol=1e-12)
