"""The master's pieces that need no FMU (cosim/core/master.py): settings values and the
experiment's checks."""
import math

import pytest

from cosim.core.errors import ConfigurationError
from cosim.core.master import Experiment, parse_value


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
