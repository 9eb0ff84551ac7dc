"""A system of third-party FMUs (not ours: plain pythonfmu, no front-end, other variables)
runs through ``cosim/run.py --system`` as a user would run it: a generic summary line (no
exoskeleton figures), and results that match an independent integration and FMPy's own
``simulate_fmu``.

The two FMUs are built here: a Van der Pol oscillator (x1, x2 outputs; mu a tunable
parameter) and a gain with direct feedthrough (y = k u), joined osc.x1 -> gain.u by an SSP
written with the generic writer of the core (cosim.core.ssp.write). Their module names are
unique to them: all pythonfmu FMUs in one process share one interpreter."""
import json
import re
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from cosim.core import ssp
from cosim.core.output import read_results
from tests.cli_helpers import ENV, ROOT, RUN, call

pytestmark = pytest.mark.fmu

MU, K, STEP, STOP, SUBSTEPS = 1.5, 2.0, 1e-3, 2.0, 10

OSCILLATOR = f'''
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class ThirdPartyVanDerPol(Fmi2Slave):
    """x1' = x2, x2' = mu (1 - x1^2) x2 - x1; explicit Euler, {SUBSTEPS} substeps a step."""

    author = "a third party"
    description = "Van der Pol oscillator"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.x1, self.x2, self.mu = 2.0, 0.0, 1.0
        self.register_variable(Real("x1", causality=Fmi2Causality.output))
        self.register_variable(Real("x2", causality=Fmi2Causality.output))
        self.register_variable(Real("mu", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable))

    def do_step(self, current_time, step_size):
        h = step_size / {SUBSTEPS}
        for _ in range({SUBSTEPS}):
            x1, x2 = self.x1, self.x2
            self.x1, self.x2 = x1 + h * x2, x2 + h * (self.mu * (1 - x1 * x1) * x2 - x1)
        return True
'''

GAIN = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class ThirdPartyGain(Fmi2Slave):
    """y = k u (direct feedthrough)."""

    author = "a third party"
    description = "gain"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u, self.k = 0.0, 1.0
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output,
                                    getter=lambda: self.k * self.u))
        self.register_variable(Real("k", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable))

    def do_step(self, current_time, step_size):
        return True
'''


@pytest.fixture(scope="module")
def system(tmp_path_factory):
    """The two FMUs built with pythonfmu (in a subprocess, as their author would) and the SSP."""
    folder = tmp_path_factory.mktemp("third_party")
    fmus = {}
    for inst, name, source in (("osc", "ThirdPartyVanDerPol", OSCILLATOR),
                               ("gain", "ThirdPartyGain", GAIN)):
        (folder / f"{name}.py").write_text(textwrap.dedent(source))
        subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", f"{name}.py",
                        "-d", str(folder)], cwd=folder, check=True, capture_output=True)
        fmus[inst] = folder / f"{name}.fmu"
    path = ssp.write(folder / "ThirdParty.ssp", fmus, [ssp.Connection("osc", "x1", "gain", "u")],
                     "ThirdParty", "a Van der Pol oscillator driving a gain",
                     start_time=0.0, stop_time=STOP)
    return path, fmus


@pytest.fixture(scope="module")
def run(system, tmp_path_factory):
    out = tmp_path_factory.mktemp("third_party_run") / "out"
    p = call(RUN, "--system", system[0], "--set", f"osc.mu={MU}", "--set", f"gain.k={K}",
             "--out", out)
    return p, out


def euler(mu, n):
    """The oscillator's own scheme, integrated independently: x at t_k = k * STEP."""
    x = np.empty((n + 1, 2))
    x[0] = (2.0, 0.0)
    h = STEP / SUBSTEPS
    x1, x2 = x[0]
    for k in range(n):
        for _ in range(SUBSTEPS):
            x1, x2 = x1 + h * x2, x2 + h * (mu * (1 - x1 * x1) * x2 - x1)
        x[k + 1] = (x1, x2)
    return x


def test_the_run_gives_the_generic_summary_line(run):
    p, out = run
    assert p.returncode == 0, p.stderr
    assert p.stderr == ""
    n = round(STOP / STEP)
    want = (rf"^ThirdParty: {n} steps \(gauss-seidel\) in [0-9.]+ s, [0-9.]+x real time; "
            rf"3 outputs of 2 instances recorded, {n + 1} rows; wrote {re.escape(str(out))}"
            r"/results.csv, " + re.escape(str(out)) + r"/metrics.json$")
    assert re.match(want, p.stdout.strip()), p.stdout
    assert "RMS" not in p.stdout and "nan" not in p.stdout
    assert not (out / "plots.png").exists(), "the exoskeleton's figure needs its columns"


def test_the_metrics_hold_no_exoskeleton_figures(run):
    p, out = run
    m = json.loads((out / "metrics.json").read_text())
    assert m["ended"] == "done" and m["steps"] == round(STOP / STEP) and m["rows"] == 2001
    assert m["parameters"] == {"osc.mu": MU, "gain.k": K}
    assert not [k for k in m if "position" in k or "interaction" in k or k == "supervisor"]


def test_the_results_match_an_independent_integration_and_fmpy(run, system):
    from fmpy import simulate_fmu
    p, out = run
    cols, data = read_results(out / "results.csv")
    assert cols == ["time", "osc.x1", "osc.x2", "gain.y"]
    n = round(STOP / STEP)
    np.testing.assert_array_equal(data[:, 0], np.arange(n + 1) * STEP,
                                  err_msg="communication points t0 + k h")
    ref = euler(MU, n)
    np.testing.assert_array_equal(data[:, 1:3], ref,
                                  err_msg="the oscillator against its own scheme in numpy "
                                          "(the master passes communicationStepSize h itself)")
    np.testing.assert_array_equal(data[:, 3], K * data[:, 1],
                                  err_msg="the gain's output: k times what the oscillator "
                                          "gave it at the same communication point")
    fm = simulate_fmu(str(system[1]["osc"]), fmi_type="CoSimulation", start_time=0.0,
                      stop_time=STOP, step_size=STEP, output_interval=STEP,
                      start_values={"mu": MU}, output=["x1", "x2"])
    # FMPy steps by the difference of its communication points (t0 + (k+1) h - t_k), which
    # differs from h in the last bits: equal to rounding, not bit for bit
    for name in ("x1", "x2"):
        np.testing.assert_allclose(data[:, cols.index(f"osc.{name}")], fm[name], rtol=0,
                                   atol=1e-12, err_msg=f"FMPy's simulate_fmu, {name}")


def test_a_scenario_s_settings_that_the_system_lacks_are_refused_in_one_line(system, tmp_path):
    """The exoskeleton's scenario on a third-party system: its settings name variables the
    system does not have (exit 2 before the first step, one line)."""
    p = call(RUN, "default", "--system", system[0], "--out", tmp_path / "out")
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert p.stderr.strip().splitlines() == [
        "run.py: error: unknown variable 'human.amplitude': names are INSTANCE.VARIABLE with "
        "INSTANCE one of osc, gain"]


def test_a_coarse_step_is_not_warned_about_for_another_system(system, tmp_path):
    """The exoskeleton's design step (1 ms) is not this system's: a 50 ms step runs without
    the exoskeleton's warning, and every communication point is t0 + k h."""
    out = tmp_path / "out"
    p = call(RUN, "--system", system[0], "--step", "0.05", "--out", out)
    assert p.returncode == 0 and p.stderr == "", p.stderr
    assert "40 steps (gauss-seidel)" in p.stdout and "41 rows" in p.stdout
    cols, data = read_results(out / "results.csv")
    np.testing.assert_array_equal(data[:, 0], np.arange(41) * 0.05)
