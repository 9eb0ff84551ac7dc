"""The closing lines of ``run`` (cosim/cli/run_results.py), from made-up results: no FMU."""
from pathlib import Path
from types import SimpleNamespace

from cosim.cli import run_results


class _Failure(Exception):
    exit_status = 1


def _writer(rows, written=None):
    return SimpleNamespace(stats=SimpleNamespace(count=rows), last_time=0.5,
                           rows_written=rows if written is None else written)


def _run(tmp_path, result, writer, m, columns=("time", "a.y", "b.y")):
    master = SimpleNamespace(columns=list(columns),
                             system=SimpleNamespace(components={"a": 0, "b": 1}))
    scenario = SimpleNamespace(name="demo", experiment=SimpleNamespace(algorithm="jacobi"),
                               system=Path("demo.ssp"))
    args = SimpleNamespace(realtime=None)
    files = {"results": tmp_path / "results.csv", "metrics": tmp_path / "metrics.json"}
    return run_results.report(master, result, writer, m, scenario, args, files, 1, "")


def test_a_failure_before_the_first_row_says_no_row_was_computed(tmp_path, capsys):
    result = SimpleNamespace(failure=_Failure("b: fmi2DoStep returned fmi2Error"))
    status = _run(tmp_path, result, _writer(0), {"ended": "failed"})
    err = capsys.readouterr().err
    assert status == 1
    assert err == (f"run.py: error: b: fmi2DoStep returned fmi2Error; no row was computed "
                   f"({tmp_path / 'results.csv'} holds no row)\n")


def test_a_failure_after_rows_names_the_rows_kept(tmp_path, capsys):
    result = SimpleNamespace(failure=_Failure("a: fmi2DoStep returned fmi2Discard"))
    assert _run(tmp_path, result, _writer(1), {"ended": "failed"}) == 1
    assert capsys.readouterr().err == (
        "run.py: error: a: fmi2DoStep returned fmi2Discard; the 1 row computed before it is "
        f"in {tmp_path / 'results.csv'}\n")


def test_another_system_gets_the_generic_summary(tmp_path, capsys):
    m = {"ended": "completed", "steps": 10, "wall_time_s": 0.25, "real_time_factor": 4.0}
    assert _run(tmp_path, SimpleNamespace(failure=None), _writer(11), m) == 0
    out = capsys.readouterr().out
    assert out == (f"demo: 10 steps (jacobi) in 0.250 s, 4.0x real time; 2 outputs of 2 "
                   f"instances recorded, 11 rows; wrote {tmp_path / 'results.csv'}, "
                   f"{tmp_path / 'metrics.json'}\n")
