"""``run.py paper`` and its variants (cosim/cli/paper.py): what each refuses before any run and
the study each calls, with the output folder opened (created, locked) first."""
from pathlib import Path

import pytest

from cosim.cli import paper as cli
from cosim.cli import run
from cosim.core import outdir
from cosim.core.errors import ConfigurationError


def args(*argv):
    return run._parser().parse_args([str(a) for a in argv])


@pytest.mark.parametrize("argv, match", [
    (["faults", "--adaptation"], r"--adaptation goes with 'paper' \(not with --sensitivity\)"),
    (["paper", "--write-tuned"], r"--write-tuned and --map-corner with --adaptation"),
    (["paper", "--adaptation", "--jobs", 0], r"--jobs 0: give at least 1 worker"),
    (["default", "--sensitivity"], r"--sensitivity and --scheduler go with 'paper'"),
    (["paper", "--sensitivity", "--jobs", 0], r"--jobs 0: give at least 1 worker"),
    (["paper", "--sensitivity", "--system", "x.ssp"], r"--system: paper --sensitivity runs the "
                                                      r"monolithic loop"),
])
def test_what_a_variant_refuses(tmp_path, argv, match):
    with outdir.session(), pytest.raises(ConfigurationError, match=match):
        cli.variant(args(*argv, "--out", tmp_path / "o"), "run.py")
    assert not (tmp_path / "o").exists()


def test_the_protocol_runs_in_its_folder_and_says_what_it_wrote(monkeypatch, tmp_path, capsys):
    from cosim.studies import paper
    got = {}

    def run_protocol(out, jobs, progress, ssp, say):
        got.update(out=out, jobs=jobs, ssp=ssp, locked=(out / outdir.LOCK_NAME).exists())
        return out / "report.md"

    monkeypatch.setattr(paper, "run_protocol", run_protocol)
    with outdir.session():
        assert cli.protocol(args("paper", "--jobs", 1, "--out", tmp_path / "p"), "run.py") == 0
    assert got == dict(out=tmp_path / "p", jobs=1, ssp=paper.DEFAULT_SSP, locked=True)
    assert capsys.readouterr().out == f"paper: wrote {tmp_path / 'p' / 'report.md'}\n"


def test_adaptation_gets_its_options(monkeypatch, tmp_path, capsys):
    from cosim.studies import adaptation
    got = {}
    monkeypatch.setattr(adaptation, "run_study", lambda out, **kw: got.update(kw, out=out) or
                        Path(out) / "adaptation.md")
    with outdir.session():
        assert cli.variant(args("paper", "--adaptation", "--map-corner", "--out", tmp_path),
                           "run.py") == 0
    assert got == dict(out=tmp_path, jobs=2, progress=None, write_tuned=False, map_corner=True)
    assert capsys.readouterr().out == f"paper --adaptation: wrote {tmp_path / 'adaptation.md'}\n"
