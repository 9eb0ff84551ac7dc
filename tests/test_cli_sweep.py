"""The sweep's command line (cosim/cli/sweep.py) in-process: the spec the options make, what is
refused before any run (one line, exit status 2), the study called with what was asked."""
import math

import pytest

from cosim.cli import sweep as cli
from cosim.studies import sweep as study
from cosim.studies.errors import SweepError


def args(*argv):
    return cli.parser().parse_args([str(a) for a in argv])


def test_grid_and_set_make_the_spec():
    spec = cli.spec_from_args(args("--grid", "plant.m_load=0,5", "--set", "human.amplitude=1",
                                   "--stop-time", 0.5, "--controllers", "pd"))
    assert spec.name == "grid" and spec.grid == {"plant.m_load": [0.0, 5.0]}
    assert spec.fixed == {"human.amplitude": 1.0}
    assert spec.experiment.stop_time == 0.5 and spec.controllers == ("pd",)


def test_a_spec_value_swept_on_the_command_line_is_replaced():
    spec = cli.spec_from_args(args("smoke", "--grid", "human.amplitude=0.5,1"))
    assert spec.grid["human.amplitude"] == [0.5, 1.0] and "human.amplitude" not in spec.fixed


@pytest.mark.parametrize("argv, match", [
    (["--grid", "plant.m_load=0,5", "--set", "plant.m_load=1"],
     r"--grid plant.m_load=0,5 and --set plant.m_load=1 name the same variable plant.m_load"),
    (["--grid", "plant.m_load=0", "--grid", "plant.m_load=1"], r"name the same variable"),
    (["--controllers", "pd,pid"], r"controllers must be some of pd, fuzzy"),
])
def test_what_the_options_cannot_make_is_refused(argv, match):
    with pytest.raises(SweepError, match=match):
        cli.spec_from_args(args(*argv))


@pytest.mark.parametrize("value, expected", [(0.0, None), (2.5, 2.5)])
def test_run_timeout_zero_is_no_limit(value, expected):
    assert cli._run_timeout(value) == expected


@pytest.mark.parametrize("value", [-1.0, math.inf, math.nan, 1e9])
def test_run_timeout_out_of_range_is_refused(value):
    with pytest.raises(SweepError, match=r"--run-timeout .*: give seconds >= 0"):
        cli._run_timeout(value)


def test_a_refusal_is_one_line_and_exit_status_2(capsys, tmp_path):
    assert cli.main(["smoke", "--workers", "-1", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err == ("sweep.py: error: --workers -1: give a whole number of local worker "
                   "processes >= 1, or 0 to run in this process\n")
    assert not (tmp_path / "o").exists()


def test_the_study_gets_what_was_asked_and_the_line_says_what_it_did(monkeypatch, capsys,
                                                                     tmp_path):
    got = {}

    def run_sweep(spec, out, **kw):
        got.update(kw, spec=spec, out=out)
        kw["warn"]("a run recorded twice")
        return study.SweepReport(out=out, runs=[], rows={}, ran=0, skipped=0, wall_time_s=0.0,
                                 executor="none", restarts=0, files={"runs": out / "runs.csv"})

    monkeypatch.setattr(study, "run_sweep", run_sweep)
    assert cli.main(["smoke", "--workers", "0", "--no-plots", "--out", str(tmp_path)]) == 0
    assert got["spec"].name == "smoke" and got["out"] == tmp_path and got["workers"] == 0
    assert got["plots"] is False and got["run_timeout"] == study.DEFAULT_RUN_TIMEOUT
    assert got["command"].endswith("exo-cosim sweep smoke --workers 0 --no-plots --out "
                                   + str(tmp_path))
    out = capsys.readouterr()
    assert out.err == "sweep.py: warning: a run recorded twice\n"
    assert out.out.startswith("smoke: 0 runs (0 already in runs.csv, 0 run now on none")


def test_the_help_is_the_studys_docstring_as_written():
    p = cli.parser()
    assert p.description + "\n\n" + p.epilog == study.__doc__
