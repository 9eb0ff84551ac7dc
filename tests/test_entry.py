"""The console command ``exo-cosim`` (pyproject.toml, installed by make), run as users run
it: from another folder, as a subprocess."""
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import ROOT


@pytest.fixture(scope="module")
def exo():
    path = Path(sys.executable).with_name("exo-cosim")
    if not path.exists():
        found = shutil.which("exo-cosim")
        if found is None:
            pytest.skip("exo-cosim is not installed: run 'make' (pip install -e .)")
        path = Path(found)
    return str(path)


@pytest.mark.fmu
def test_run_works_from_any_folder(exo, tmp_path):
    if not (ROOT / "fmus" / "ExoSystem.ssp").exists():
        pytest.skip("fmus/ExoSystem.ssp is not built: run 'make fmus'")
    p = subprocess.run([exo, "run", "default", "--stop-time", "0.2", "--no-plots", "--out", "o"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout.startswith("default: 200 steps (gauss-seidel)")
    rows = (tmp_path / "o" / "results.csv").read_text().splitlines()
    assert len(rows) == 202 and rows[0].startswith("time,")


@pytest.mark.parametrize("sub, prog", [("run", "exo-cosim run"), ("sweep", "exo-cosim sweep"),
                                       ("tune", "exo-cosim tune")])
def test_each_subcommand_is_the_script_under_its_own_name(exo, tmp_path, sub, prog):
    p = subprocess.run([exo, sub, "--help"], cwd=tmp_path, capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 0, p.stderr
    assert p.stdout.startswith(f"usage: {prog} ")


def test_an_unknown_subcommand_is_one_line_with_the_close_match(exo, tmp_path):
    p = subprocess.run([exo, "swep"], cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert p.returncode == 2
    assert p.stderr.splitlines() == ["exo-cosim: error: unknown subcommand 'swep'; did you mean "
                                     "sweep? (one of run, sweep, tune, vars, plot; see exo-cosim --help)"]
    p = subprocess.run([exo], cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "usage: exo-cosim SUBCOMMAND" in p.stdout
