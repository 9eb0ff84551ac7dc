"""The manipulators at run time (cosim/core/manipulator_runtime.py): one column's callback
on a made-up row, as the stepping loops call it (no FMU)."""
import ctypes
import math

import pytest

from cosim.core.errors import FMUFailure
from cosim.core.manipulator_runtime import Held, NotFinite, Runtime
from cosim.core.manipulators import ColumnSpec, Plan, _Window

T0, H = 0.0, 0.1


def _call(column, t, x):
    """Call ``column``'s callback on the row ``(t, x, out)``; ``(status, out)``."""
    row = (ctypes.c_double * 3)(t, x, -1.0)
    status = column.callback(None, None, 0, ctypes.addressof(row))
    return status, row[2]


def _column(kind, ka=2, kb=4, **params):
    spec = ColumnSpec(name="fault:a.y", column=2, source=1,
                      stages=[_Window(kind, ka, kb, params, f"fault {kind} on a.y")])
    plan = Plan(specs=[spec])
    return Runtime(plan, type("E", (), {"start_time": T0, "step": H})()).columns["fault:a.y"]


def test_a_stuck_window_holds_the_last_value_before_it_and_lets_go_after():
    col = _column("stuck")
    seen = [_call(col, k * H, float(k))[1] for k in range(6)]
    assert seen == [0.0, 1.0, 1.0, 1.0, 4.0, 5.0]


def test_a_gain_that_makes_inf_fails_the_callback_naming_the_fault():
    col = _column("gain", ka=0, kb=9, gain=1e308)
    assert _call(col, 0.0, 10.0)[0] == 3                     # fmi2Error, never an exception
    assert isinstance(col.error, NotFinite)
    err = col.fail("manipulator fault:a.y", 3)
    assert isinstance(err, FMUFailure)
    with pytest.raises(FMUFailure, match=r"fault gain on a\.y made inf of 10\.0 at t = 0 s; "
                                         r"give a smaller parameter"):
        raise err


def test_a_held_column_writes_its_constant_whatever_the_row_holds():
    held = Held("b.y (fail-safe)", 2, math.pi)
    assert _call(held, 0.3, 7.0) == (0, math.pi)
