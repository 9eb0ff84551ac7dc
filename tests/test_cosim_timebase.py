"""The master's time base: t0 + k h (default) or whole nanoseconds as libcosim counts."""
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT

sys.path.insert(0, str(ROOT))
from cosim.studies import scenarios  # noqa: E402
from cosim.core.errors import ConfigurationError  # noqa: E402
from cosim.core.master import Experiment  # noqa: E402

pytestmark = pytest.mark.fmu


def test_the_time_bases_give_their_communication_points():
    floats = scenarios.run("default", stop_time=0.02)
    nanos = scenarios.run("default", stop_time=0.02, time_base="ns")
    k = np.arange(21)
    np.testing.assert_array_equal(floats["time"], 0.0 + k * 1e-3)
    np.testing.assert_array_equal(nanos["time"], (0 + k * 1_000_000) / 1e9)
    assert (floats["time"] != nanos["time"]).sum() >= 1     # k = 9: one ulp apart
    np.testing.assert_allclose(nanos["plant.shoulder.qM"], floats["plant.shoulder.qM"],
                               rtol=0, atol=1e-12)


def test_time_base_ns_needs_whole_nanoseconds():
    with pytest.raises(ConfigurationError, match=r"time base ns needs a start time and a step "
                                                 r"in whole nanoseconds, got 0.0 s and 1e-10 s"):
        Experiment(stop_time=1e-9, step=1e-10, time_base="ns").steps()
    with pytest.raises(ConfigurationError, match=r"unknown time base 'ms'; choose one of float, ns"):
        Experiment(time_base="ms").steps()


def test_the_command_line_takes_the_time_base(tmp_path):
    run = subprocess.run([sys.executable, str(ROOT / "cosim" / "run.py"), "default",
                          "--time-base", "seconds", "--out", str(tmp_path)],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 2 and "invalid choice: 'seconds'" in run.stderr
