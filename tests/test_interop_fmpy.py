"""Our FMUs as an FMPy user runs them: ``simulate_fmu`` twice in one Python process.

``simulate_fmu`` extracts the FMU to a fresh temporary folder and removes it after the run.
All pythonfmu FMUs of a process share one interpreter and so one ``sys.modules``: the second
run's ``fmi2Instantiate`` gets the FMU's Python modules as the first run imported them, from the
first, now deleted, folder. An FMU must therefore find its files through the ``resources``
folder pythonfmu passes to each instance (``Fmi2Slave.resources``), never through its module's
``__file__``.
"""
import subprocess
import sys

import pytest

from conftest import FMU_DIR

pytestmark = pytest.mark.fmu

TWICE = """
import sys
from fmpy import simulate_fmu
for k in range(2):
    r = simulate_fmu(sys.argv[1], stop_time=0.01, step_size=1e-3, fmi_type="CoSimulation")
    print(f"run {k + 1}: {len(r)} rows")
"""

#: FMU file -> the fix, for FMUs known to fail (strict: the test fails once they are fixed)
KNOWN = {}

CONTRACT = ("HumanMotion.fmu", "ExoPlant.fmu", "FuzzyPDController.fmu", "SafetySupervisor.fmu")
PARAMS = [pytest.param(n, marks=[pytest.mark.xfail(strict=True, reason=KNOWN[n])]
                       if n in KNOWN else []) for n in CONTRACT]


@pytest.mark.parametrize("name", PARAMS)
def test_simulate_fmu_twice_in_one_process(name):
    path = FMU_DIR / name
    if not path.exists():
        pytest.skip(f"fmus/{name} is not built: run 'make fmus'")
    run = subprocess.run([sys.executable, "-c", TWICE, str(path)], capture_output=True,
                         text=True, timeout=120)
    assert run.returncode == 0 and "run 2: 11 rows" in run.stdout, (
        f"fmus/{name}: the second simulate_fmu in the same process failed:\n"
        f"{run.stdout}{run.stderr[-2000:]}")


REFUSED_THEN = """
import gc, sys
sys.path.insert(0, sys.argv[2])
from fmi_helpers import Fmu, FmiLog
from fmpy.fmi1 import FMICallException
plant = Fmu(sys.argv[1])
for k in range(3):
    log = FmiLog()
    s = plant.slave(f"p{k}", log)
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.setReal([plant.vr["LA"]], [0.0])          # refused when initialization ends
    try:
        s.exitInitializationMode()              # fmi2Error (not fmi2Fatal), logged
        raise SystemExit("a refused parameter did not fail fmi2ExitInitializationMode")
    except FMICallException as err:
        assert "status 3" in str(err), err
    assert any(st == 3 and "LA = 0.0 H" in m for _, st, m in log.messages), log.messages
    try:
        s.doStep(0.0, 1e-3)
        raise SystemExit("doStep after a refused parameter did not fail")
    except FMICallException as err:
        assert "status 3" in str(err), err
    s.freeInstance()                            # after fmi2Error: free (FMI 2.0)
from fmpy.validation import validate_fmu
for k in range(5):
    validate_fmu(sys.argv[1])
    gc.collect()
print("interpreter intact")
"""


def test_a_refused_parameter_is_not_fatal_and_the_instance_frees_cleanly():
    """pythonfmu 0.7's fatal path (``handle_py_exception``, any exception escaping a callback)
    releases the slave's Python objects, and ``fmi2FreeInstance`` releases them again: the
    interpreter (shared by every pythonfmu FMU and, in an FMPy host, the host's own) crashes at
    a later garbage collection. Our FMUs never raise out of a callback: a refused parameter is
    logged at fmi2Error and fmi2ExitInitializationMode returns fmi2Error (the front-end), and
    the host frees the instance as FMI 2.0 says (three times in one process here); the script
    then ends normally, with exit status 0."""
    path = FMU_DIR / "ExoPlant.fmu"
    if not path.exists():
        pytest.skip("fmus/ExoPlant.fmu is not built: run 'make fmus'")
    run = subprocess.run([sys.executable, "-c", REFUSED_THEN, str(path),
                          str(FMU_DIR.parent / "tests")], capture_output=True,
                         text=True, timeout=120)
    assert run.returncode == 0 and "interpreter intact" in run.stdout, (
        run.stdout + run.stderr[-2000:])
