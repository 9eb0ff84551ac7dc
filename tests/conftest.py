"""Shared test set-up: import paths of the pure model modules, FMU paths, the built system.

The markers (``fmu``, ``slow``) are registered in ``pytest.ini`` (``--strict-markers``).

Three tiers: pure functions, slaves instantiated in-process, built FMUs driven
through FMPy (marked ``fmu``; ``make test`` builds the FMUs first).
"""
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FMU_DIR = ROOT / "fmus"
for folder in ("plant_fmu", "human_fmu", "controller_fmu"):
    if str(ROOT / folder) not in sys.path:
        sys.path.insert(0, str(ROOT / folder))
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def built_fmu(name: str) -> Path:
    """Path of ``fmus/<name>.fmu``; skip with the fix when it has not been built."""
    path = FMU_DIR / f"{name}.fmu"
    if not path.exists():
        pytest.skip(f"{path.relative_to(ROOT)} is not built: run 'make fmus'")
    return path


@pytest.fixture(scope="session")
def ssp_path() -> Path:
    """The system of the four FMUs of ``fmus/`` (``cosim.testing.fmus_ssp``); skip with the
    fix when they are not built."""
    from cosim import testing
    path = testing.fmus_ssp()
    if path is None:
        pytest.skip("fmus/*.fmu are not built: run 'make fmus'")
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
