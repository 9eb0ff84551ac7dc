"""The controller's own design as a command (cosim/cli/tune_controller.py: ``exo-cosim tune
controller``, ``tools/tune_controller.py``): its options refused in one line (exit status 2)
before any computation, the plant of ``--zn --plant``, and what it writes through the method's
modules (the file the gains module writes, the lines the design prints)."""
import subprocess
import sys

import pytest

from conftest import ROOT
from cosim.cli import tune_controller as cli
from cosim.studies import tuning


@pytest.mark.parametrize("argv, line", [
    (["--plant", "b=1"], "tune_controller.py: error: --plant goes with --zn (see --help)"),
    (["--zn", "--plant", "b"], "tune_controller.py: error: --plant 'b': expected NAME=VALUE with "
                               "NAME one of "),
    (["--zn", "--plant", "b=-1"], "tune_controller.py: error: "),
    (["--bogus"], "tune_controller.py: error: unrecognized arguments: --bogus (see --help)"),
])
def test_bad_options_are_one_line_and_exit_status_2(capsys, argv, line):
    with pytest.raises(SystemExit) as stop:
        cli.main(argv)
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith(line) and err.count("\n") == 1, err


def test_parse_plant_on_the_default_plant():
    pp = cli.parse_plant(["b=1", "Jr=0.001"])
    assert (pp.b, pp.Jr, pp.m_load) == (1.0, 0.001, tuning.plant.PlantParameters().m_load)


def test_zn_writes_the_file_the_gains_module_writes(monkeypatch, tmp_path, capsys):
    got = {}
    monkeypatch.setattr(cli, "tune_zn", lambda base, pp: got.setdefault("entries", ["e"]))
    monkeypatch.setattr(cli, "conditioning_table", lambda pp, base: ["c"])
    monkeypatch.setattr(cli, "write_zn", lambda out, entries, pp, base, cond: got.update(
        out=out, entries=entries, b=pp.b, cond=cond))
    assert cli.main(["--zn", "--plant", "b=0.5", "--out", str(tmp_path / "zn.toml")]) == 0
    assert got == dict(entries=["e"], out=tmp_path / "zn.toml", b=0.5, cond=["c"])
    assert capsys.readouterr().out.splitlines()[-1] == f"wrote {tmp_path / 'zn.toml'}"


def test_the_old_script_is_the_same_command():
    p = subprocess.run([sys.executable, str(ROOT / "tools" / "tune_controller.py"), "--plant",
                        "b=1"], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert (p.returncode, p.stderr) == (2, "tune_controller.py: error: --plant goes with --zn "
                                           "(see --help)\n")
