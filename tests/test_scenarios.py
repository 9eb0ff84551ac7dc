"""Scenario files (cosim/studies/scenarios): the shipped ones load, their content is checked,
command-line options override them."""
import math

import pytest

from cosim.studies import scenarios
from cosim.core.errors import ScenarioError
from cosim.core.master import Experiment
from cosim.core.settings import parse_value


# ----------------------------------------------------------------------------- scenarios
def test_every_shipped_scenario_loads():
    names = scenarios.names()
    assert {"default", "jacobi", "pd", "load10", "long"} <= set(names)
    for name in names:
        s = scenarios.load(name)
        assert s.experiment.steps() > 0, name
        assert callable(getattr(scenarios, name)), f"scenario {name} has no function"



def test_each_scenario_function_runs_its_file(monkeypatch):
    calls = []
    monkeypatch.setattr(scenarios, "run", lambda *a, **kw: calls.append((a, kw)) or "result")
    for name in scenarios.names():
        fn = getattr(scenarios, name)
        assert fn.__name__ == name and fn.__doc__, name
        assert fn("out", stop_time=1.0) == "result"
    assert calls == [((name, "out", False), {"stop_time": 1.0}) for name in scenarios.names()]
    assert scenarios.default.__doc__ == ("Fuzzy-PD, no load, f = 1/3 Hz, A = pi/3, 3 s at 1 ms "
                                         "(docs/MODEL.md section 4).")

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
