"""Shared test set-up: the pure model modules under one name each, FMU paths, the built system.

The markers (``fmu``, ``slow``) are registered in ``pytest.ini`` (``--strict-markers``).

Three tiers: pure functions, slaves instantiated in-process, built FMUs driven
through FMPy (marked ``fmu``; ``make test`` builds the FMUs first).
"""
import subprocess
import sys
from pathlib import Path

import pytest

from cosim import testing

ROOT = Path(__file__).resolve().parents[1]
FMU_DIR = ROOT / "fmus"
# The slaves (ExoPlant.py, FuzzyPDController.py, ...) are instantiated in-process by some tests
# and import their models by the plain names they have inside an FMU; the packages (the master
# process's names for them: cosim.exo.monolithic and cosim.studies.tuning use those) are
# registered under the plain names too, so that one file is one module object in the tests
# (isinstance and dataclass identity hold across both names).
testing.alias_models()
for folder in ("plant_fmu", "human_fmu", "controller_fmu", "supervisor_fmu"):   # the slaves
    if str(ROOT / folder) not in sys.path:
        sys.path.insert(0, str(ROOT / folder))


def built_fmu(name: str) -> Path:
    """Path of ``fmus/<name>.fmu``; skip with the fix when it has not been built."""
    path = FMU_DIR / f"{name}.fmu"
    if not path.exists():
        pytest.skip(f"{path.relative_to(ROOT)} is not built: run 'make fmus'")
    return path


def extracted_fmu(name: str):
    """A module-scoped fixture: ``fmus/<name>.fmu`` extracted (``fmi_helpers.Fmu``), removed
    after the module; skipped with the fix when it is not built. In a test module:
    ``plant = extracted_fmu("ExoPlant")``."""
    @pytest.fixture(scope="module")
    def fixture():
        from fmi_helpers import Fmu
        fmu = Fmu(built_fmu(name))
        yield fmu
        fmu.cleanup()
    return fixture


@pytest.fixture(scope="session")
def ssp_path() -> Path:
    """The system of the four FMUs of ``fmus/`` (``cosim.testing.fmus_ssp``); skip with the
    fix when they are not built."""
    from cosim import testing
    path = testing.fmus_ssp()
    if path is None:
        pytest.skip("fmus/*.fmu are not built: run 'make fmus'")
    return path


@pytest.fixture(scope="session")
def standin_ssp() -> Path:
    """The system with the controller stand-in (``cosim.testing.standin_ssp``); skip with the
    fix when its FMUs are not built."""
    path = testing.standin_ssp()
    if path is None:
        pytest.skip("fmus/HumanMotion.fmu and fmus/ExoPlant.fmu are not built: run 'make fmus'")
    return path


def start_peer(*args):
    """hil/peer.py (the board stand-in) serving on a free loopback port: ``(port, process)``."""
    from fmi_helpers import free_port
    port = free_port()
    proc = subprocess.Popen([sys.executable, str(ROOT / "hil" / "peer.py"), "--port", str(port),
                             *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert "serving" in proc.stdout.readline()
    return port, proc


@pytest.fixture
def peer():
    port, proc = start_peer()
    yield port, proc
    proc.kill()
    proc.wait()
