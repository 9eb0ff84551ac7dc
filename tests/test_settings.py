"""The settings of a run (cosim/core/settings.py), tier 1: values, the experiment, the one
range check of the real-time factor and of the time limit, the settings checked against model
descriptions (here: fake ones, no FMU)."""
import math
from types import SimpleNamespace

import pytest

from cosim.core.errors import ConfigurationError
from cosim.core.settings import (MAX_TIME_LIMIT, REALTIME_RANGE, Experiment, check_realtime,
                                 check_time_limit, parse_value, resolve_settings)
from cosim.core.ssp import Connection


# ----------------------------------------------------------------------------- values
def test_parse_value_reads_both_amplitude_readings_exactly():
    assert parse_value("pi/3") == math.pi / 3
    assert parse_value("3/pi") == 3 / math.pi
    assert parse_value("1/3") == 1 / 3
    assert parse_value(" -2.5e-3 ") == -2.5e-3
    assert parse_value("true") is True and parse_value("False") is False
    assert parse_value("some/file.csv") == "some/file.csv"     # a String parameter
    assert parse_value(5) == 5


# ----------------------------------------------------------------------------- experiment
def test_experiment_counts_the_steps_from_the_duration():
    assert Experiment(0.0, 3.0, 1e-3).steps() == 3000
    assert Experiment(1.0, 31.0, 1e-3).steps() == 30000
    assert Experiment(0.0, 0.01, 1e-3).steps() == 10


@pytest.mark.parametrize("exp, match", [
    (Experiment(step=0.0), r"communication step must be > 0 s, got 0.0 s"),
    (Experiment(step=-1e-3), r"communication step must be > 0 s, got -0.001 s"),
    (Experiment(stop_time=-1.0), r"stop time -1.0 s is not after the start time 0.0 s"),
    (Experiment(stop_time=0.0), r"stop time 0.0 s is not after the start time"),
    (Experiment(step=7e-4), r"not a whole number of steps of 0.0007 s"),
    (Experiment(algorithm="newton"), r"unknown algorithm 'newton'; choose one of gauss-seidel"),
    (Experiment(step=math.nan), r"step must be a finite number"),
])
def test_experiment_refuses_bad_settings(exp, match):
    with pytest.raises(ConfigurationError, match=match):
        exp.steps()


# ----------------------------------------------------------------------------- ranges
@pytest.mark.parametrize("value", [None, 1, 0.5, REALTIME_RANGE[0], REALTIME_RANGE[1]])
def test_a_real_time_factor_in_range_is_kept(value):
    assert check_realtime(value) == (None if value is None else float(value))


@pytest.mark.parametrize("value, option, match", [
    (0, None, r"^the real-time factor must be a number > 0, got 0 \(1 = wall-clock pace"),
    (True, None, r"^the real-time factor must be a number > 0, got True"),
    (math.inf, "--realtime", r"^--realtime inf: the real-time factor must be a number > 0"),
    (1e4, None, r"^the real-time factor 10000.0: give a factor in \[0.001, 1000\]"),
    (1e-4, "--realtime", r"^--realtime 0.0001: give a factor in \[0.001, 1000\]"),
])
def test_a_real_time_factor_out_of_range_is_refused_naming_the_option(value, option, match):
    with pytest.raises(ConfigurationError, match=match):
        check_realtime(value, option)


@pytest.mark.parametrize("value", [None, 1e-3, 1.5, MAX_TIME_LIMIT])
def test_a_time_limit_in_range_is_kept(value):
    assert check_time_limit(value) == (None if value is None else float(value))


@pytest.mark.parametrize("value, option, match", [
    (0, None, r"^the time limit must be a number of seconds > 0, got 0: give seconds"),
    (math.nan, "--time-limit", r"^--time-limit nan: the time limit must be a number"),
    (MAX_TIME_LIMIT * 2, "--time-limit", r"^--time-limit 1209600.0: the time limit 1.2096e\+06 "
                                         r"s is more than a week: give seconds"),
])
def test_a_time_limit_out_of_range_is_refused_naming_the_option(value, option, match):
    with pytest.raises(ConfigurationError, match=match):
        check_time_limit(value, option)


# ----------------------------------------------------------------------------- settings
def var(name, causality="parameter", type="Real", **kw):
    return SimpleNamespace(name=name, causality=causality, type=type,
                           variability=kw.pop("variability", "tunable"), unit=kw.pop("unit", None),
                           min=kw.pop("min", None), max=kw.pop("max", None),
                           description=kw.pop("description", ""), **kw)


def system():
    """A fake system: ``osc`` (mu in [0, 10], n Integer, on Boolean, a constant) driving
    ``gain`` (k, its input u connected, w not)."""
    def archive(fname, *vs):
        return SimpleNamespace(path=SimpleNamespace(name=fname), md=SimpleNamespace(
            modelVariables=list(vs)), variables={v.name: v for v in vs})
    osc = archive("Osc.fmu", var("mu", min="0", max="10", unit="1", description="damping"),
                  var("n", type="Integer"), var("on", type="Boolean"),
                  var("c", variability="constant"), var("x", causality="output"))
    gain = archive("Gain.fmu", var("k"), var("u", causality="input"), var("w", causality="input"),
                   var("y", causality="output"))
    return SimpleNamespace(components={"osc": osc, "gain": gain},
                           connections=[Connection("osc", "x", "gain", "u")])


def test_settings_are_typed_per_instance():
    got = resolve_settings(system(), {"osc.mu": "pi/3", "osc.n": "4", "osc.on": "true",
                                      "gain.w": 2})
    assert got == {"osc": {"mu": math.pi / 3, "n": 4, "on": True}, "gain": {"w": 2.0}}


@pytest.mark.parametrize("key, value, match", [
    ("osx.mu", 1, r"unknown variable 'osx.mu': names are INSTANCE.VARIABLE with INSTANCE one "
                  r"of osc, gain; did you mean osc.mu\?"),
    ("osc.mux", 1, r"unknown variable 'osc.mux': osc \(Osc.fmu\) has no variable 'mux'; did "
                   r"you mean osc.mu\?"),
    ("gain.u", 1, r"gain.u cannot be set: it is driven by a connection"),
    ("osc.x", 1, r"osc.x cannot be set: its causality is output"),
    ("osc.c", 1, r"osc.c cannot be set: its causality is parameter"),
    ("osc.mu", 11, r"osc.mu = 11 1 is out of range: the model description allows \[0.0, 10.0\] "
                   r"1 \(damping\)"),
    ("osc.mu", "fast", r"osc.mu is Real \[1\]; 'fast' is not a number"),
    ("osc.n", 2.5, r"osc.n is Integer; '2.5' is not a whole number"),
    ("osc.on", "maybe", r"osc.on is Boolean; give true or false, not 'maybe'"),
])
def test_a_bad_setting_is_refused_with_what_to_do(key, value, match):
    with pytest.raises(ConfigurationError, match=match):
        resolve_settings(system(), {key: value})
