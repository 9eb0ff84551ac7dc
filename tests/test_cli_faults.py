"""``run.py faults`` (cosim/cli/faults.py): the campaign called in its opened folder, the short
or the full catalogue, the line of what it wrote."""
from pathlib import Path

import pytest

from cosim.cli import faults as cli
from cosim.cli import run
from cosim.core import outdir
from cosim.core.errors import ConfigurationError


def args(*argv):
    return run._parser().parse_args([str(a) for a in argv])


@pytest.mark.parametrize("short", [False, True])
def test_the_campaign_gets_the_catalogue_asked(monkeypatch, tmp_path, capsys, short):
    from cosim.studies import faults
    got = {}

    def run_campaign(out, which, jobs, progress, ssp_path, say):
        got.update(out=out, which=which, jobs=jobs, ssp_path=ssp_path)
        return Path(out) / "report.md"

    monkeypatch.setattr(faults, "run_campaign", run_campaign)
    argv = ["faults", "--jobs", 0, "--system", "x.ssp", "--out", tmp_path] + (
        ["--short"] if short else [])
    with outdir.session():
        assert cli.campaign(args(*argv), "run.py") == 0
    assert got == dict(out=tmp_path, which=faults.SHORT if short else faults.FULL, jobs=0,
                       ssp_path=Path("x.ssp"))
    assert capsys.readouterr().out == (f"faults: wrote {tmp_path / 'report.md'} and "
                                       f"{tmp_path / 'faults.csv'}\n")


def test_a_folder_where_the_campaign_writes_a_file_is_refused(tmp_path):
    (tmp_path / "faults.csv").mkdir()
    with outdir.session(), pytest.raises(ConfigurationError, match=r"faults\.csv is a folder"):
        cli.campaign(args("faults", "--out", tmp_path), "run.py")
