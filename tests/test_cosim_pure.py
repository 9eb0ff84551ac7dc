"""Co-simulation master, tier 1: the pieces that need no FMU.

Scenario files, the paper's event windows and claim counting, Eq. 16, the cleaning of
pythonfmu's messages (the settings and experiment checks: tests/test_settings.py; the order of
the exchange: tests/test_order.py).
"""
import math

import numpy as np
import pytest

from cosim.studies import paper, scenarios
from cosim.core.errors import ConfigurationError, FMUCallError, ScenarioError
from cosim.core.fmu import clean_message
from cosim.core.master import Experiment
from cosim.core.settings import parse_value
from cosim.core.output import rms


# ----------------------------------------------------------------------------- scenarios
def test_every_shipped_scenario_loads():
    names = scenarios.names()
    assert {"default", "jacobi", "pd", "load10", "long"} <= set(names)
    for name in names:
        s = scenarios.load(name)
        assert s.experiment.steps() > 0, name
        assert callable(getattr(scenarios, name)), f"scenario {name} has no function"


def test_default_scenario_is_the_one_of_model_md():
    s = scenarios.load("default")
    assert s.experiment == Experiment(0.0, 3.0, 1e-3, "gauss-seidel")
    p = {k: parse_value(v) for k, v in s.parameters.items()}
    assert p == {"human.amplitude": math.pi / 3, "human.frequency": 1 / 3,
                 "plant.m_load": 0.0, "controller.fuzzy": True}
    assert s.system.name == "ExoSystem.ssp"


def test_unknown_scenario_names_the_close_match():
    with pytest.raises(ScenarioError, match=r"unknown scenario 'defualt'; did you mean default\?"):
        scenarios.load("defualt")


def test_missing_scenario_file_is_refused(tmp_path):
    with pytest.raises(ScenarioError, match=r"scenario file .*nope.toml not found"):
        scenarios.load(tmp_path / "nope.toml")


def test_malformed_toml_is_refused(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[experiment\nstop_time = 3\n")
    with pytest.raises(ScenarioError, match=r"bad.toml: malformed TOML \(.*line 1"):
        scenarios.load(bad)


@pytest.mark.parametrize("text, match", [
    ("[experiment]\nstop = 3.0\n", r"unknown key 'stop'; did you mean step or stop_time\?"),
    ("[experiment]\nstep = 'fast'\n", r"experiment.step must be a number of seconds"),
    ("[experiment]\nalgorithm = 'jakobi'\n", r"experiment.algorithm = 'jakobi'; choose one of"),
    ("stop_time = 3.0\n", r"unknown key 'stop_time'"),
    ("[parameters]\nplant.m_load = 5\n", r"parameter names must be quoted"),
])
def test_scenario_content_is_checked(tmp_path, text, match):
    path = tmp_path / "s.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError, match=match):
        scenarios.load(path)


def test_command_line_options_override_the_scenario():
    s = scenarios.load("default").with_options(stop_time=1.0, step=5e-4, algorithm="jacobi",
                                               settings={"plant.m_load": "5"})
    assert s.experiment == Experiment(0.0, 1.0, 5e-4, "jacobi")
    assert s.parameters["plant.m_load"] == "5"
    assert s.parameters["human.amplitude"] == "pi/3"


# ----------------------------------------------------------------------------- metrics
def test_rms_is_eq_16():
    t = np.linspace(0.0, 1.0, 100001)
    np.testing.assert_allclose(rms(np.sin(2 * np.pi * t)), 1 / math.sqrt(2), rtol=1e-4,
                               err_msg="RMS of a full sine period")
    assert rms(np.full(7, -3.0)) == 3.0


def test_event_times_are_the_wearers_direction_changes():
    case = paper.Case("x", 0.0, 1 / 3)
    np.testing.assert_allclose(paper.event_times(case, "shoulder", 3.0), [0.0, 0.75, 2.25],
                               err_msg="shoulder turns where cos(2 pi f t) = 0")
    np.testing.assert_allclose(paper.event_times(case, "elbow", 3.0),
                               [0.0, 0.75, 1.5, 2.25, 3.0],
                               err_msg="elbow also reverses at sin(2 pi f t) = 0")


def _fake(error_scale, torque_scale, case):
    t = np.arange(3001) * 1e-3
    qh = np.sin(2 * np.pi * case.frequency * t)
    e = error_scale * (0.01 + 0.05 * np.exp(-t / 0.05))
    cols = ["time", "human.shoulder.qH", "human.elbow.qH", "plant.shoulder.qM",
            "plant.elbow.qM", "plant.shoulder.THM", "plant.elbow.THM"]
    data = np.column_stack([t, qh, qh, qh - e, qh - e, torque_scale * e, torque_scale * e])
    m = {"rms_position_error": {j: rms(e) for j in paper.JOINTS},
         "rms_interaction_torque": {j: rms(torque_scale * e) for j in paper.JOINTS},
         "real_time_factor": 20.0}
    return dict(columns=cols, data=data, metrics=m, failure=None, wall_time_s=0.1)


def test_analysis_counts_the_cells_where_the_fuzzy_pd_wins_per_baseline():
    results = {}
    for amp in paper.AMPLITUDES:
        for case in paper.CASES:
            # the ZN PD twice the fuzzy PD's error, the optimised PD half of it
            for ctrl, scale in (("pd_zn", 2.0), ("pd", 0.5), ("fuzzy", 1.0)):
                r = _fake(scale, 10.0, case)
                r["key"] = (amp, case.key, ctrl, "gauss-seidel")
                results[r["key"]] = r
    A = paper.analyse(results, {(b, c.key): "tuned" for b in paper.BASELINES
                                for c in paper.CASES})
    for amp in paper.AMPLITUDES:
        for table in paper.TABLES:
            c = A["claims"][("zn", amp, table)]
            assert (c["fuzzy_better"], c["cells"]) == (6, 6), (amp, table)
            assert c["ratio_median"] == pytest.approx(2.0, rel=1e-12)
            c = A["claims"][("optimised", amp, table)]
            assert (c["fuzzy_better"], c["cells"]) == (0, 6), (amp, table)
            assert c["ratio_median"] == pytest.approx(0.5, rel=1e-12)
    e = A["events"][("zn", "pi3", "0kg", "shoulder")]
    assert e["ratio_events"] == pytest.approx(2.0) and e["ratio_smooth"] == pytest.approx(2.0)
    rows = [r for r in paper.verdict_rows(A) if r[2] != "peak_force"]
    assert len(rows) == 96 and {r[0] for r in rows} == {"zn", "optimised"}
    zn = next(r for r in rows if r[:5] == ("zn", "pi3", "table4", "5kg", "elbow"))
    assert zn[5] == pytest.approx(2.0 * zn[6], rel=1e-12)


# ----------------------------------------------------------------------------- messages
def test_pythonfmus_fatal_wrapper_is_reduced_to_one_line():
    raw = ("Fatal py exception encountered: [exitInitializationMode] PyObject_CallMethod\n"
           "ParameterError('parameter m_load = -1.0 kg is not physical: it must be >= 0')")
    assert clean_message(raw) == ("ParameterError: parameter m_load = -1.0 kg is not "
                                  "physical: it must be >= 0")
    assert clean_message("plant: input shoulder.U = nan V is not finite") == \
        "plant: input shoulder.U = nan V is not finite"


def test_fmu_call_error_says_who_when_and_why():
    err = FMUCallError("plant", "fmi2DoStep", 2, 1.5, "input shoulder.U = nan V",
                       " (doStep from 1.5 s to 1.501 s)")
    assert str(err) == ("instance 'plant' failed at t = 1.5 s (doStep from 1.5 s to 1.501 s): "
                        "fmi2DoStep returned fmi2Discard: input shoulder.U = nan V")
