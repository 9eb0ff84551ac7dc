"""Batch studies that keep what they finished: each run written as it ends, a rerun that
resumes, Ctrl-C and SIGTERM acted on with one line and no process left behind, runs tables
checked on resume, a broken system refused before the first run, a study whose every run
failed for one reason ending with exit 1 (cosim/studies/batch.py, stopping.py, executors.py).

The signal tests stop a study in a child process (tests/study_child.py: a small study whose
later runs wait on a gate file, so that it is still running when signalled), poll its runs
table for a finished row (an overall timeout only guards against a hang), signal it, then
rerun it and compare with an uninterrupted run."""
import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from cosim.core import ssp
from cosim.studies import batch, faults, stopping
from cosim.studies.executors import InlineExecutor, LocalExecutor
from cosim.studies.sweep import SweepError

ROOT = ssp.ROOT
CHILD = [sys.executable, str(ROOT / "tests" / "study_child.py")]
ENV = {k: v for k, v in os.environ.items() if k != "EXO_STUDY_GATE"}
ENV["CI"] = "true"
HANG_GUARD_S = 300


# ------------------------------------------------------------------ the runs table on resume
HEADER = "key,status,message,x\n"


def _table(tmp_path, text):
    path = tmp_path / "runs.csv"
    path.write_text(HEADER + text)
    return path


def _read(path, warn=None):
    return batch.read_runs(path, ("key", "status"), "a test", warn)


def test_an_unknown_status_is_refused_with_its_line_and_the_fix(tmp_path):
    path = _table(tmp_path, "a,ok,,1\nb,maybe,,2\n")
    with pytest.raises(SweepError, match=r"runs.csv, line 3: status 'maybe' is not ok or "
                                         r"failed; delete that line \(its run is then run "
                                         r"again\) or give another --out"):
        _read(path)
    assert path.read_text() == HEADER + "a,ok,,1\nb,maybe,,2\n"


@pytest.mark.parametrize("line, what", [("b,ok,,2,extra\n", "5 fields where the header has 4"),
                                        ("b,ok\n", "2 fields where the header has 4"),
                                        (",ok,,2\n", "no key")])
def test_a_malformed_row_is_refused_with_its_line(tmp_path, line, what):
    path = _table(tmp_path, "a,ok,,1\n" + line)
    with pytest.raises(SweepError, match=rf"runs.csv, line 3: {what}; delete that line"):
        _read(path)


def test_a_key_recorded_twice_keeps_its_last_row_and_says_so(tmp_path):
    said = []
    path = _table(tmp_path, "a,ok,,1\nb,failed,boom,2\nc,ok,,3\nb,ok,,4\na,ok,,5\n")
    cols, rows = _read(path, said.append)
    assert cols == ["key", "status", "message", "x"]
    assert [(r["key"], r["x"]) for r in rows] == [("c", "3"), ("b", "4"), ("a", "5")]
    # a failed run redone is what a resume does: no word; an ok one recorded twice is said
    assert said == [f"{path}: run a is recorded on lines 2 and 6; line 6 counts"]


def test_the_sweeps_table_is_checked_too(tmp_path):
    path = tmp_path / "runs.csv"
    path.write_text(",".join(batch.columns_for(["plant.m_load"])) + "\n"
                    + "k1,pd,0," + "maybe" + "," * (len(batch.RESULT_COLUMNS) - 1) + "\n")
    with pytest.raises(SweepError, match="line 2: status 'maybe'"):
        batch.read_runs(path)


# ------------------------------------------------------------------ records and resuming
def test_a_record_comes_back_bit_for_bit(tmp_path):
    rec = batch.Records(tmp_path / "records")
    data = np.random.default_rng(1).normal(size=(7, 3))
    record = dict(row=dict(peak=1 / 3, nan=math.nan, ok=True, reason=""), data=data,
                  nested=[dict(a=np.float64(0.1), b=np.int64(3))], time=[0.0, 0.001])
    rec.save("k", record)
    back = rec.load("k")
    np.testing.assert_array_equal(back["data"], data)
    assert back["row"]["peak"] == 1 / 3 and math.isnan(back["row"]["nan"])
    assert back["row"]["ok"] is True and back["nested"] == [dict(a=0.1, b=3)]
    assert back["time"] == [0.0, 0.001]
    assert rec.load("missing") is None
    rec.path("bad").write_bytes(b"not a zip")
    assert rec.load("bad") is None


def _square(item, shared=None):
    return dict(status="failed" if item < 0 else "ok", message="negative" if item < 0 else "",
                value=np.array([float(item) ** 2]))


class _Counting(InlineExecutor):
    def __init__(self):
        super().__init__()
        self.items = []

    def map(self, fn, items, shared=None, on_error=None):
        self.items += list(items)
        return super().map(fn, items, shared, on_error)


def _records(tmp_path, items, executor, said):
    table = batch.RunsTable(tmp_path / "runs.csv", columns=("key", "status", "message", "x"),
                            records=tmp_path / "records", what="a test")
    out = batch.run_records(executor, _square, items, [f"k{i}" for i in items], table,
                            lambda i, res: dict(status=res["status"], message=res["message"],
                                                x=items[i]),
                            warn=said.append, say=said.append, desc="test")
    return table, out


def test_a_rerun_reuses_the_finished_runs_and_runs_the_failed_ones_again(tmp_path):
    said = []
    first = _Counting()
    table, out = _records(tmp_path, [1, 2, -3], first, said)
    assert first.items == [1, 2, -3] and table.appended == 3 and table.reused == 0
    assert [float(r["value"][0]) for r in out] == [1.0, 4.0, 9.0]
    (tmp_path / "records" / "k2.npz").unlink()
    again = _Counting()
    table, out2 = _records(tmp_path, [1, 2, -3, 4], again, said)
    assert again.items == [2, -3, 4], "the finished runs are not run again"
    assert table.reused == 1 and table.kept == 4
    assert said == [f"{tmp_path / 'runs.csv'}: the record of run k2 "
                    f"({tmp_path / 'records' / 'k2.npz'}) is missing or unreadable; it is run "
                    "again", f"test: 1 of 4 runs reused from {tmp_path / 'runs.csv'}, 3 to run"]
    np.testing.assert_array_equal(out2[0]["value"], out[0]["value"])


def test_a_record_that_cannot_be_written_stops_the_study_with_one_line(tmp_path,
                                                                      monkeypatch):
    def full(self, key, record):
        raise OSError(28, "No space left on device")

    _records(tmp_path, [1], InlineExecutor(), [])
    monkeypatch.setattr(batch.Records, "save", full)
    with pytest.raises(batch.CosimError, match=r"writing run k2 into .*runs.csv failed \(No "
                                               r"space left on device\); the finished runs "
                                               r"before it \(1\) are kept there: free space "
                                               r"and rerun") as err:
        _records(tmp_path, [1, 2], InlineExecutor(), [])
    assert err.value.exit_status == 1


def test_a_table_of_other_columns_is_refused(tmp_path):
    (tmp_path / "runs.csv").write_text("key,status,message,y\n")
    with pytest.raises(SweepError, match="written by another version of a test"):
        _records(tmp_path, [1], InlineExecutor(), [])


def test_every_run_failed_for_one_reason():
    assert batch.common_failure([("failed", "x"), ("failed", "x")]) == "x"
    assert batch.common_failure([("failed", "x"), ("failed", "y")]) is None
    assert batch.common_failure([("failed", "x"), ("ok", "")]) is None
    assert batch.common_failure([]) is None


# ------------------------------------------------------------------ the pool ends its workers
def _forever(item, shared=None):
    if item:
        time.sleep(3600)
    return item


def test_the_local_pool_ends_its_workers_when_the_batch_stops():
    psutil = pytest.importorskip("psutil")
    with pytest.raises(KeyboardInterrupt):
        with LocalExecutor(2) as ex:
            ex.warm_up()
            workers = [psutil.Process(p) for p in ex.pids()]
            for _ in ex.map(_forever, [0, 1, 1]):
                raise KeyboardInterrupt         # the first run is back, two hang
    _, alive = psutil.wait_procs(workers, timeout=HANG_GUARD_S)
    assert len(workers) == 2 and not alive


def test_a_stopped_pool_is_not_woken_at_exit():
    """A pool ended by a stop leaves no exit-time wake-up behind: CPython 3.11's
    concurrent.futures writes to each pool's wake-up pipe at exit without the pool's lock, and
    one whose manager is still closing it (a loaded machine) printed an EBADF traceback after
    the study's last line (a fresh-clone CI run, Ctrl-C of paper --sensitivity)."""
    from concurrent.futures import process
    with pytest.raises(KeyboardInterrupt):
        with LocalExecutor(2) as ex:
            ex.warm_up()
            manager = ex._pool._executor_manager_thread
            assert manager in process._threads_wakeups
            for _ in ex.map(_forever, [0, 1, 1]):
                raise KeyboardInterrupt
    assert manager not in process._threads_wakeups


def test_a_run_in_this_process_is_not_interrupted_by_a_signal(tmp_path):
    done = []

    def run(item, shared=None):
        os.kill(os.getpid(), signal.SIGTERM)    # arrives while the run is under way
        done.append(item)
        return item

    with stopping.Signals():
        with pytest.raises(stopping.Stopped) as err:
            for _ in InlineExecutor().map(run, [1, 2]):
                pass
    assert done == [1] and err.value.signal == "SIGTERM"


# ------------------------------------------------------------------ refused before any run
def _one_line(capsys, status, got, match):
    err = capsys.readouterr().err
    assert got == status, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("run.py: "), err
    assert match in lines[0], lines[0]


@pytest.mark.parametrize("command", [["faults", "--short"], ["paper"]])
def test_a_truncated_system_is_refused_before_the_first_run(tmp_path, capsys, command):
    from cosim.cli import run as cli
    half = tmp_path / "half.ssp"
    half.write_bytes(b"PK\x03\x04" + bytes(300))
    got = cli.main(command + ["--system", str(half), "--out", str(tmp_path / "o")])
    _one_line(capsys, 2, got, f"{half} is not an SSP archive")
    assert not (tmp_path / "o" / "runs.csv").exists()


def test_the_sensitivity_study_refuses_a_system(tmp_path, capsys):
    from cosim.cli import run as cli
    got = cli.main(["paper", "--sensitivity", "--system", str(tmp_path / "x.ssp"), "--out",
                    str(tmp_path / "o")])
    _one_line(capsys, 2, got, "--system: paper --sensitivity runs the monolithic loop")


@pytest.mark.fmu
def test_a_campaign_whose_every_run_failed_for_one_reason_ends_with_exit_1(tmp_path, capsys,
                                                                           monkeypatch,
                                                                           ssp_path):
    from cosim.cli import run as cli
    monkeypatch.setattr(faults, "run_case",
                        lambda item, shared=None: faults._unrun(item[0], "failed: Boom: no"))
    got = cli.main(["faults", "--short", "--jobs", "0", "--system", str(ssp_path), "--out",
                    str(tmp_path)])
    _one_line(capsys, 1, got, "error: every one of the 74 runs of the fault campaign failed: "
                              "Boom: no")
    assert not (tmp_path / "report.md").exists() and not list(tmp_path.glob("*.png"))


# ------------------------------------------------------------------ stopped by a signal
def _child(args, gate=None):
    env = dict(ENV, EXO_STUDY_GATE=str(gate)) if gate else ENV
    return subprocess.Popen(CHILD + args, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env, cwd=ROOT,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _stop(args, table, sig, tmp_path):
    """Start the gated study, wait for a finished row, signal it: ``(status, stderr, rows
    of the table, the processes it had)``."""
    psutil = pytest.importorskip("psutil")
    proc = _child(args, gate=tmp_path / "never")
    try:
        deadline = time.monotonic() + HANG_GUARD_S
        while not (table.exists() and len(_rows(table)) >= 1):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the study wrote no row (hang guard)"
            time.sleep(0.05)
        kids = psutil.Process(proc.pid).children(recursive=True)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=HANG_GUARD_S)
    finally:
        if proc.poll() is None:
            proc.kill()
    _, alive = psutil.wait_procs(kids, timeout=HANG_GUARD_S)
    assert kids and not alive, f"left behind: {alive}"
    return proc.returncode, err, _rows(table)


def _finish(args):
    proc = _child(args)
    out, err = proc.communicate(timeout=HANG_GUARD_S)
    assert proc.returncode == 0, err
    return out, err


SIGNALS = [(signal.SIGINT, 130, "interrupted"), (signal.SIGTERM, 143, "terminated (SIGTERM)")]


@pytest.fixture(scope="module")
def sensitivity_ref(tmp_path_factory):
    """An uninterrupted sensitivity study (the stand-in tasks), with its progress bar."""
    ref = tmp_path_factory.mktemp("sensitivity") / "ref"
    stdout, err = _finish(["paper", "--sensitivity", "--jobs", "2", "--progress", "--out",
                           str(ref)])
    return ref, stdout, err


def test_the_sensitivity_study_shows_its_progress(sensitivity_ref):
    ref, stdout, err = sensitivity_ref
    assert "sensitivity tasks: 100%" in err and "40/40" in err
    assert stdout.strip() == f"paper --sensitivity: wrote {ref / 'sensitivity.md'}"


@pytest.mark.slow
@pytest.mark.parametrize("sig, status, verb", SIGNALS)
def test_a_stopped_sensitivity_study_keeps_its_tasks_and_resumes(tmp_path, sig, status, verb,
                                                                 sensitivity_ref):
    out = tmp_path / "o"
    args = ["paper", "--sensitivity", "--jobs", "2", "--out", str(out)]
    code, err, rows = _stop(args + ["--no-progress"], out / "tasks.csv", sig, tmp_path)
    assert code == status, err
    n = len(rows)
    assert err.splitlines() == [f"run.py: {verb}; {n} finished run{'s are' if n > 1 else ' is'}"
                                f" kept in {out / 'tasks.csv'}; rerun the same command to "
                                "resume"]
    assert 1 <= n <= 5 and all(r["status"] == "ok" for r in rows)
    # resumed: the kept tasks reused, the outputs those of an uninterrupted run
    _, err = _finish(args + ["--no-progress"])
    assert f"sensitivity tasks: {n} of 40 runs reused from {out / 'tasks.csv'}" in err
    ref = sensitivity_ref[0]
    assert (out / "sensitivity.csv").read_text() == (ref / "sensitivity.csv").read_text()
    assert (out / "runs.csv").read_text() == (ref / "runs.csv").read_text()
    results = [json.loads((d / "results.json").read_text())["results"] for d in (out, ref)]
    assert results[0] == results[1]


@pytest.mark.fmu
@pytest.mark.slow
def test_a_stopped_fault_campaign_keeps_its_runs_and_resumes(tmp_path, ssp_path):
    out = tmp_path / "o"
    args = ["faults", "--short", "--jobs", "2", "--system", str(ssp_path), "--out", str(out)]
    code, err, rows = _stop(args, out / "runs.csv", signal.SIGINT, tmp_path)
    assert code == 130, err
    n = len(rows)
    assert err.splitlines() == [f"run.py: interrupted; {n} finished run"
                                f"{'s are' if n > 1 else ' is'} kept in {out / 'runs.csv'}; "
                                "rerun the same command to resume"]
    assert 1 <= n <= 4 and {r["fault"] for r in rows} == {"THM_stuck"}
    assert not (out / "faults.csv").exists()
    _, err = _finish(args)
    assert f"fault campaign: {n} of 18 runs reused from {out / 'runs.csv'}, {18 - n} to run" \
        in err
    ref = tmp_path / "ref"
    _finish(args[:-1] + [str(ref)])
    assert (out / "faults.csv").read_text() == (ref / "faults.csv").read_text()
    assert len(_rows(out / "faults.csv")) == 16
    assert len(_rows(out / "runs.csv")) == len(_rows(ref / "runs.csv"))


@pytest.mark.fmu
@pytest.mark.slow
def test_a_sweep_stopped_by_sigterm_says_so_and_leaves_no_worker(tmp_path, ssp_path):
    out = tmp_path / "o"
    spec = tmp_path / "s.toml"
    spec.write_text(f'system = "{ssp_path}"\n[experiment]\nstop_time = 0.2\n'
                    '[grid]\n"plant.m_load" = [0.0, 5.0]\n')
    args = ["sweep", str(spec), "--workers", "2", "--no-plots", "--out", str(out)]
    code, err, rows = _stop(args, out / "runs.csv", signal.SIGTERM, tmp_path)
    assert code == 143, err
    assert err.splitlines() == ["sweep.py: terminated (SIGTERM); rerun the same command to "
                                "resume"]
    assert 1 <= len(rows) <= 2 and {r["controller"] for r in rows} == {"fuzzy"}
    stdout, _ = _finish(args)
    assert f"4 runs ({len(rows)} already in runs.csv, {4 - len(rows)} run now" in stdout
