"""What the command lines share (cosim/cli/common.py): one parser whose errors are one line with
exit status 2, used by every command; the study commands' shared checks and their ending (a
refusal 2, Ctrl-C 130), the step warning."""
import pytest

from cosim.cli import common, plot, run, sweep, tune, tune_controller, vars as vars_
from cosim.core.errors import ConfigurationError
from cosim.core.master import Experiment


class _Parsed(Exception):
    pass


def test_every_command_parses_with_the_one_line_parser(monkeypatch):
    made = []

    def parse_args(self, argv=None):
        made.append(self)
        raise _Parsed

    monkeypatch.setattr(common.Parser, "parse_args", parse_args)
    for main in (run.main, sweep.main, tune.main, tune_controller.main, plot.main, vars_.main):
        with pytest.raises(_Parsed):
            main([])
    assert len(made) == 6 and all(isinstance(p, common.Parser) for p in made)


def test_a_parser_error_is_one_line_naming_the_command(capsys):
    p = common.Parser.from_doc("x.py", "First.\n\nThe rest.")
    assert (p.description, p.epilog) == ("First.", "The rest.")
    with pytest.raises(SystemExit) as stop:
        p.parse_args(["--nope"])
    assert stop.value.code == 2
    assert capsys.readouterr().err == "x.py: error: unrecognized arguments: --nope (see --help)\n"


@pytest.mark.parametrize("kw, match", [
    (dict(workers=-1, timeout=10.0), r"--workers -1: give a whole number"),
    (dict(workers=None, timeout=0.0), r"--timeout 0.0: give seconds > 0 and at most 3600"),
    (dict(workers=1, timeout=10.0, scheduler="tcp://h:1"), r"give --workers .* not both"),
])
def test_the_study_commands_shared_checks(kw, match):
    with pytest.raises(ConfigurationError, match=match):
        common.check_common("x.py", **kw)


def test_a_study_command_ends_in_one_line(capsys):
    def refused():
        raise ConfigurationError("a  refusal\n over two lines")

    def stopped():
        raise KeyboardInterrupt

    assert common.run_command("x.py", refused) == 2
    assert capsys.readouterr().err == "x.py: error: a refusal over two lines\n"
    assert common.run_command("x.py", stopped, "interrupted; rerun") == 130
    assert capsys.readouterr().err == "x.py: interrupted; rerun\n"
    assert common.run_command("x.py", lambda: 0) == 0


def test_a_coarse_step_is_warned_about(capsys):
    common.step_warning("x.py", Experiment(step=0.001))
    assert capsys.readouterr().err == ""
    common.step_warning("x.py", Experiment(step=0.05))
    assert capsys.readouterr().err.startswith("x.py: warning: the step 0.05 s is 50x the "
                                              "design's 1 ms")
