"""The Python API (cosim/api.py, the README's example executed as written), ``exo-cosim vars``,
``exo-cosim plot`` and ``--version``."""
import csv
import io
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim import api
from cosim.cli import plot as plotcmd
from cosim.cli import vars as varscmd
from cosim.core.errors import ConfigurationError

ROOT = Path(__file__).resolve().parents[1]
EXO = [sys.executable, "-m", "cosim.cli"]


def readme_python_example() -> str:
    text = (ROOT / "README.md").read_text()
    section = text.split("## From Python, and the tools around a run", 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def exo(*args, cwd=None):
    return subprocess.run(EXO + [str(a) for a in args], capture_output=True, text=True,
                          cwd=cwd or ROOT, timeout=120)


@pytest.mark.fmu
def test_the_readme_python_example_runs_as_written(ssp_path, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)            # its result.save("out/api") lands here
    namespace = {}
    exec(compile(readme_python_example(), "README.md", "exec"), namespace)
    out = capsys.readouterr().out
    assert "plant.m_load" in out and "'kg'" in out
    result = namespace["result"]
    assert result.failure is None and result.columns[0] == "time"
    assert len(result["plant.shoulder.qM"]) == 1001
    saved = json.loads((tmp_path / "out" / "api" / "metrics.json").read_text())
    assert saved["ended"] == "done"
    assert saved["parameters"]["plant.m_load"] == 5.0
    assert saved["rms_position_error"] == pytest.approx(result.metrics["rms_position_error"])
    for name in ("results.csv", "plots.png"):
        assert (tmp_path / "out" / "api" / name).stat().st_size > 0


@pytest.mark.fmu
def test_the_api_refuses_a_bad_setting_at_once(ssp_path):
    sim = api.load()
    with pytest.raises(ConfigurationError, match=r"unknown variable 'plant\.m_lod'.*did you "
                                                 r"mean plant\.m_load"):
        sim.set("plant.m_lod", 1.0)
    with pytest.raises(ConfigurationError, match=r"plant\.m_load = -1 kg is out of range"):
        sim.set("plant.m_load", -1)
    assert "plant.m_load" not in sim.settings


@pytest.mark.fmu
def test_the_api_runs_a_scenario_with_its_events(ssp_path):
    sim = api.load("pickup")
    result = sim.run(stop_time=2.0)
    load = result["plant.m_load"]
    assert load[0] == 0.0 and load[-1] == 5.0, "the timed event of the scenario acted"
    assert result.metrics["events"][0]["applied"]


@pytest.mark.fmu
def test_vars_lists_parameters_with_units_ranges_and_starts(ssp_path, capsys):
    assert varscmd.main(["plant", "--causality", "parameter"]) == 0
    out = capsys.readouterr().out
    line = next(l for l in out.splitlines() if l.startswith("plant.m_load "))
    assert re.search(r"parameter\s+tunable\s+Real\s+kg\s+0\.0\s+\[0, inf\]", line), line
    assert "plant.shoulder.qM" not in out, "outputs are left out by --causality parameter"
    assert varscmd.main(["*.onset", "--format", "csv"]) == 0
    rows = list(csv.DictReader(io.StringIO(capsys.readouterr().out)))
    assert [r["name"] for r in rows] == ["human.onset"]
    assert rows[0]["unit"] == "s" and rows[0]["start"] == "0.5" and rows[0]["min"] == "0"
    assert varscmd.main(["controller.*.U", "--format", "json"]) == 0
    got = json.loads(capsys.readouterr().out)
    assert {r["name"] for r in got} == {"controller.shoulder.U", "controller.elbow.U"}
    assert all(r["unit"] == "V" and r["causality"] == "output" and r["connected"] for r in got)


@pytest.mark.fmu
@pytest.mark.parametrize("args, match", [
    (["*.m_lod"], r"no variable matches '\*\.m_lod'; did you mean plant\.m_load\?"),
    (["--causality", "outptu"], r"unknown causality 'outptu'"),
    (["--system", "nothere.ssp"], r"nothere\.ssp"),
])
def test_vars_refuses_with_one_line(ssp_path, args, match):
    p = exo("vars", *args)
    assert p.returncode == 2, p
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("exo-cosim vars: error: "), p.stderr
    assert re.search(match, lines[0]), lines[0]


def write_results(folder: Path, t, cols: dict, units=None) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "results.csv"
    names = ["time"] + list(cols)
    data = np.column_stack([t] + [cols[c] for c in cols])
    np.savetxt(path, data, delimiter=",", header=",".join(names), comments="")
    if units:
        (folder / plotcmd.UNITS_SIDECAR).write_text(json.dumps({"columns": units}))
    return path


def test_plot_draws_the_chosen_columns_and_a_comparison(tmp_path, capsys):
    t = np.linspace(0, 1, 101)
    a = write_results(tmp_path / "a", t, {"plant.shoulder.qM": np.sin(t),
                                          "plant.shoulder.THM": t}, units={"plant.shoulder.qM": "rad"})
    write_results(tmp_path / "b", t, {"plant.shoulder.qM": np.cos(t)})
    assert plotcmd.main([str(a.parent), "plant.*", "--compare", str(tmp_path / "b"),
                         "--out", str(tmp_path / "x.png")]) == 0
    out, err = capsys.readouterr()
    assert out.strip() == f"wrote {tmp_path / 'x.png'}"
    assert "not in" in err and "plant.shoulder.THM" in err, "a column b lacks is said"
    assert (tmp_path / "x.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert plotcmd.units_of(a) == {"plant.shoulder.qM": "rad"}
    assert plotcmd.main([str(a)]) == 0, "default panels: what the file has of them"
    assert (a.parent / "plot.png").stat().st_size > 0


@pytest.mark.parametrize("setup, args, match", [
    (lambda d: None, ["{d}/missing"], r"missing not found"),
    (lambda d: d.mkdir(), ["{d}"], r"holds no results\.csv or results\.parquet"),
    (lambda d: write_results(d, np.arange(3.0), {"y": np.arange(3.0)}), ["{d}", "z"],
     r"no column matches 'z'; the file has y \(names or patterns"),
    (lambda d: write_results(d, np.arange(3.0), {"plant.qM": np.arange(3.0)}), ["{d}", "plant.qm"],
     r"no column matches 'plant\.qm'; did you mean plant\.qM\?"),
    (lambda d: (d.mkdir(), (d / "r.txt").write_text("x")), ["{d}/r.txt"],
     r"not a \.csv or \.parquet results file"),
])
def test_plot_refuses_with_one_line(tmp_path, setup, args, match):
    d = tmp_path / "run"
    setup(d)
    p = exo("plot", *[a.format(d=d) for a in args])
    assert p.returncode == 2, p
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("exo-cosim plot: error: "), p.stderr
    assert re.search(match, lines[0]), lines[0]


def test_version_is_the_packages():
    import tomllib
    want = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    p = exo("--version")
    assert p.returncode == 0 and p.stdout.strip() == f"exo-cosim {want}"
    p = subprocess.run([sys.executable, str(ROOT / "cosim" / "run.py"), "--version"],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 0 and p.stdout.strip() == f"run.py {want}"


@pytest.mark.fmu
def test_a_run_without_out_writes_under_the_current_folder_and_never_replaces(ssp_path,
                                                                            tmp_path):
    def run_here(*extra):
        return exo("run", "default", "--stop-time", "0.05", "--no-plots", *extra, cwd=tmp_path)
    first = run_here()
    assert first.returncode == 0, first.stderr
    assert (tmp_path / "out" / "default" / "metrics.json").is_file()
    before = (tmp_path / "out" / "default" / "results.csv").read_bytes()
    second = run_here()
    assert second.returncode == 0, second.stderr
    assert (f"note: {tmp_path / 'out' / 'default'} holds an earlier run; writing to "
            f"{tmp_path / 'out' / 'default-2'}") in second.stderr
    assert (tmp_path / "out" / "default" / "results.csv").read_bytes() == before
    assert (tmp_path / "out" / "default-2" / "metrics.json").is_file()
    third = run_here("--out", str(tmp_path / "out" / "default"))
    assert third.returncode == 0
    assert f"note: replacing the earlier run in {tmp_path / 'out' / 'default'}" in third.stderr


def test_update_readme_refuses_without_make_runs_outputs(tmp_path):
    p = subprocess.run([sys.executable, str(ROOT / "tools" / "update_readme.py"), "--out",
                        str(tmp_path), "--docs", str(tmp_path / "README.md")],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    assert p.stderr.strip().endswith("not found; run 'make run' first"), p.stderr
    assert not (tmp_path / "README.md").exists()


@pytest.mark.fmu
def test_a_run_writes_its_columns_units_beside_its_results(ssp_path, tmp_path):
    p = exo("run", "default", "--stop-time", "0.01", "--no-plots", "--out", tmp_path)
    assert p.returncode == 0, p.stderr
    units = json.loads((tmp_path / "results.units.json").read_text())["columns"]
    with open(tmp_path / "results.csv") as fh:
        header = fh.readline().strip().split(",")
    assert list(units) == header, "one unit a column, in the file's order"
    assert units["time"] == "s" and units["plant.shoulder.qM"] == "rad"
    assert units["plant.Fx"] == "N" and units["controller.shoulder.U"] == "V"
    assert plotcmd.units_of(tmp_path / "results.csv") == units


def test_make_readme_copies_a_studys_table_between_its_markers(tmp_path):
    from cosim.studies import report
    study = "# x\n\ntext\n\n| cell | a |\n|---|---|\n| 0 kg | 1 |\n\n**Verdict**: fine.\n"
    assert report.markdown_table(study, "| cell") == "| cell | a |\n|---|---|\n| 0 kg | 1 |\n"
    assert report.markdown_table(study, "| none") == ""
    doc = tmp_path / "doc.md"
    doc.write_text("a\n<!-- begin -->\nold\n<!-- end -->\nb\n")
    assert report.replace_block(doc, "<!-- begin -->", "<!-- end -->", "new\n")
    assert doc.read_text() == "a\n<!-- begin -->\nnew\n<!-- end -->\nb\n"
    other = tmp_path / "other.md"
    other.write_text("no markers\n")
    assert not report.replace_block(other, "<!-- begin -->", "<!-- end -->", "new")
    assert other.read_text() == "no markers\n"


def test_update_readme_writes_every_block_from_the_outputs(tmp_path):
    """make readme with each study's output present: the paper's verdicts, the short
    campaign's table and the adaptation study's paragraph land between their markers (each
    block through the module that owns it now: paper_report, faults_report, adaptation_report)."""
    import json as _json

    from test_adaptation_report import _study_record
    from cosim.studies import adaptation_report, faults_report, paper_report
    from cosim.studies.faults_catalogue import COLUMNS
    from cosim.studies.paper_verdicts import VERDICT_COLUMNS
    out = tmp_path / "out"
    (out / "paper").mkdir(parents=True)
    (out / "faults").mkdir()
    (out / "adaptation").mkdir()
    (out / "paper" / "verdicts.csv").write_text(",".join(VERDICT_COLUMNS) + "\n")
    (out / "paper" / "paper_metrics.json").write_text('{"analysis": {"f_max": 150.0}}')
    (out / "faults" / "faults.csv").write_text(",".join(COLUMNS) + "\n")
    (out / "adaptation" / "adaptation.json").write_text(_json.dumps(_study_record()))
    (out / "adaptation" / "adaptation.md").write_text("no table\n")
    doc = tmp_path / "RESULTS.md"
    doc.write_text("\n".join([paper_report.README_BEGIN, "old", paper_report.README_END,
                              faults_report.README_BEGIN, "old", faults_report.README_END,
                              adaptation_report.README_BEGIN, "old",
                              adaptation_report.README_END, ""]))
    tracked = {path: path.read_bytes() for path in (ROOT / "README.md",
                                                    ROOT / "controller_fmu" / "README.md")}
    p = subprocess.run([sys.executable, str(ROOT / "tools" / "update_readme.py"), "--out",
                        str(out), "--docs", str(doc)], capture_output=True, text=True)
    for path, before in tracked.items():      # only the --docs given are written
        assert path.read_bytes() == before, f"{path} was rewritten from made-up outputs"
    assert p.returncode == 0, p.stderr
    assert "Traceback" not in p.stderr
    for what in ("the paper's verdicts", "the short fault campaign's table",
                 "the adaptation study's paragraph"):
        assert f"wrote {what} into {doc}" in p.stdout, p.stdout
    assert "old" not in doc.read_text()
