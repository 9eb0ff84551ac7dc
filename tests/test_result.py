"""What one run produced (cosim/core/result.py), tier 1: columns by name, the real-time
factor, the recorded columns of a system (a fake one: no FMU)."""
import math
from types import SimpleNamespace

import numpy as np
import pytest

from cosim.core.result import RunResult, output_columns
from cosim.core.settings import Experiment


def result(**kw):
    data = np.array([[0.0, 1.0, 2.0], [0.001, 3.0, 4.0]])
    return RunResult(columns=["time", "osc.x1", "osc.x2"], data=data,
                     experiment=Experiment(step=1e-3), parameters={}, **kw)


def test_a_column_by_name_and_the_time():
    r = result()
    np.testing.assert_array_equal(r["osc.x2"], [2.0, 4.0])
    np.testing.assert_array_equal(r.time, [0.0, 0.001])


def test_an_unknown_column_names_the_close_match():
    with pytest.raises(KeyError, match=r"no column 'osc.x3'; did you mean osc.x2 or osc.x1\?"):
        result()["osc.x3"]


def test_the_real_time_factor_is_simulated_over_wall_time():
    assert result(steps=1000, wall_time_s=0.5).real_time_factor == pytest.approx(2.0)
    assert result(steps=1000).real_time_factor == math.inf      # no wall time measured


def test_the_recorded_columns_are_the_real_outputs_then_the_integer_and_boolean_ones():
    def out(name, type):
        return SimpleNamespace(name=name, type=type)
    system = SimpleNamespace(components={
        "a": SimpleNamespace(outputs=[out("n", "Integer"), out("y", "Real")]),
        "b": SimpleNamespace(outputs=[out("on", "Boolean"), out("z", "Real"),
                                      out("s", "String")])})
    assert output_columns(system) == [("a", "y", "Real"), ("b", "z", "Real"),
                                      ("a", "n", "Integer"), ("b", "on", "Boolean")]
