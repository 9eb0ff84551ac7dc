"""The compiled stepping loop (cosim/core/exchange.c) against the master's Python loop.

Both must make the same FMI calls in the same order with the same time arithmetic: the
records are compared bit for bit, over both algorithms, both time bases, a start time that
is not zero, Integer outputs, a failure mid-run and real-time pacing.
"""
import json
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT

sys.path.insert(0, str(ROOT))
from cosim.core import exchange, fmu, ssp  # noqa: E402
from cosim.studies import scenarios  # noqa: E402
from cosim import testing  # noqa: E402
from cosim.core.errors import FMUFailure  # noqa: E402
from cosim.core.master import Experiment, Master  # noqa: E402

pytestmark = pytest.mark.fmu


@pytest.fixture(autouse=True)
def _built():
    testing.require_core(exchange.available(), "cosim/core/libexoexchange.so")


def both(monkeypatch, make_master):
    """Run ``make_master()`` with the compiled loop, then with the Python loop."""
    compiled = make_master().run()
    monkeypatch.setenv(exchange.ENV, "python")
    try:
        python = make_master().run()
    finally:
        monkeypatch.delenv(exchange.ENV)
    assert (compiled.exchange, python.exchange) == ("compiled", "python")
    return compiled, python


def assert_same(a, b):
    assert a.columns == b.columns
    assert a.data.shape == b.data.shape
    same = (a.data == b.data) | (np.isnan(a.data) & np.isnan(b.data))
    assert same.all(), f"columns differ: {[c for c, s in zip(a.columns, same.all(0)) if not s]}"
    assert a.steps == b.steps


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("time_base", ["float", "ns"])
def test_compiled_and_python_loops_are_bit_identical(monkeypatch, algorithm, time_base):
    sc = scenarios.load("default").with_options(algorithm=algorithm, time_base=time_base,
                                                start_time=0.25, stop_time=0.75)
    system = ssp.read(sc.system)
    a, b = both(monkeypatch, lambda: Master(system, sc.parameters, sc.experiment,
                                            progress=False))
    assert a.failure is None and b.failure is None
    assert len(a.data) == 501 and a.data[0, 0] == 0.25 and a.data[-1, 0] == 0.75
    # the fuzzy PD's Integer outputs are read after the exchange, as doubles
    assert "controller.shoulder.saturation_count" in a.columns
    assert_same(a, b)


def test_a_failure_mid_run_is_the_same_in_both_loops(monkeypatch):
    path = testing.standin_ssp()
    if path is None:
        pytest.skip("the stand-in system is not built: run 'make fmus'")
    system = ssp.read(path)
    settings = {"human.amplitude": "pi/3", "controller.nan_after": 0.2}
    a, b = both(monkeypatch, lambda: Master(system, settings, Experiment(stop_time=0.5),
                                            progress=False))
    for r in (a, b):
        assert isinstance(r.failure, FMUFailure)
        assert (r.failure.instance, r.failure.function, r.failure.status) == \
            ("plant", "fmi2DoStep", 3)
        assert len(r.data) == 201 and r.steps == 200
    assert str(a.failure) == str(b.failure)
    assert "input shoulder.U = nan V is not finite" in str(a.failure)
    assert_same(a, b)
    assert not fmu._REGISTRY, "every instance must be freed after a failure"


def test_real_time_pacing_runs_the_compiled_loop_one_point_per_frame(monkeypatch):
    sc = scenarios.load("default").with_options(stop_time=0.05)
    system = ssp.read(sc.system)
    a, b = both(monkeypatch, lambda: Master(system, sc.parameters, sc.experiment,
                                            progress=False, realtime=1.0))
    assert len(a.lateness) == 51
    assert_same(a, b)


def test_metrics_say_which_loop_ran(tmp_path):
    run = subprocess.run([sys.executable, str(ROOT / "cosim" / "run.py"), "default",
                          "--stop-time", "0.01", "--no-plots", "--out", str(tmp_path)],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    assert json.loads((tmp_path / "metrics.json").read_text())["exchange_loop"] == "compiled"


def test_the_loop_refuses_to_bind_without_the_library(monkeypatch):
    monkeypatch.setenv(exchange.ENV, "python")
    assert not exchange.available()
    with pytest.raises(RuntimeError, match=r"libexoexchange.so is not built; run 'python -m "
                                           r"cosim.core.exchange build'"):
        exchange.Rows([], [], [], np.zeros((1, 1)), "float", 0.0, 1e-3)
