"""The tuning's command line (cosim/cli/tune.py) in-process: ``pd``/``fuzzy`` refused before any
run (one line, exit status 2), ``controller`` handed to the controller's own design under the
name typed, the --help the study's docstring."""
import pytest

from cosim.cli import entry
from cosim.cli import tune as cli
from cosim.cli import tune_controller
from cosim.studies import tune as study


def test_the_help_is_the_studys_docstring_as_written():
    p = cli.parser()
    assert p.description + "\n\n" + p.epilog == study.__doc__
    assert "python cosim/tune.py controller" in p.epilog


@pytest.mark.parametrize("argv, line", [
    (["pd", "--iterations", "0"], "tune.py: error: --iterations 0: give a whole number >= 1"),
    (["fuzzy", "--maxiter", "-1"], "tune.py: error: --maxiter -1: give a whole number >= 0"),
    (["pd", "--workers", "1", "--scheduler", "tcp://127.0.0.1:1"],
     "tune.py: error: give --workers (local pool) or --scheduler (Dask), not both"),
])
def test_a_refusal_is_one_line_and_exit_status_2(capsys, tmp_path, argv, line):
    assert cli.main(argv + ["--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err == line + "\n"
    assert not (tmp_path / "o").exists()


def test_controller_is_the_controllers_own_design(monkeypatch):
    got = []
    monkeypatch.setattr(tune_controller, "main", lambda argv, prog: got.append((argv, prog)) or 0)
    assert cli.main(["controller", "--report"]) == 0
    assert got == [(["--report"], "tune.py controller")]


def test_controller_under_exo_cosim_names_the_command_typed(capsys, monkeypatch):
    monkeypatch.setattr(cli, "PROG", cli.PROG)           # entry renames it: restored after
    with pytest.raises(SystemExit) as stop:
        entry.main(["tune", "controller", "--plant", "b=1"])
    assert stop.value.code == 2
    assert capsys.readouterr().err == ("exo-cosim tune controller: error: --plant goes with "
                                       "--zn (see --help)\n")


def test_the_map_parser_does_not_take_controller():
    with pytest.raises(SystemExit):                        # only as the first word
        cli.parser().parse_args(["--workers", "1", "controller"])
