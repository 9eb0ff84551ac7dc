"""Wall-clock limits: the master stops a slow run between chunks of steps (rows kept); a
sweep's run stuck inside a call has its worker stopped by a watchdog, is recorded as failed
with the frame it was stuck in, is not retried, and the sweep goes on."""
import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim.studies import scenarios
from cosim.core import ssp
from cosim import testing
from cosim.core.errors import ConfigurationError, TimeLimitExceeded
from cosim.studies.executors import LocalExecutor, hang_frame
from cosim.core.master import Master

pytestmark = pytest.mark.fmu

ROOT = Path(__file__).resolve().parents[1]


def test_the_master_stops_a_run_over_its_time_limit_and_keeps_the_rows(monkeypatch):
    sc = scenarios.load("default").with_options(stop_time=30.0)
    system = ssp.read(sc.system)
    r = Master(system, sc.parameters, sc.experiment, progress=False, time_limit=1e-6).run()
    assert isinstance(r.failure, TimeLimitExceeded)
    rows = Master.CHUNK                     # checked after the first chunk
    assert len(r.data) == rows and r.steps == rows - 1
    assert r.data[-1, 0] == pytest.approx((rows - 1) * 1e-3)
    assert not np.isnan(r.data).any()
    assert str(r.failure) == (f"the run exceeded its wall-clock limit of 1e-06 s and was "
                              f"stopped after the row at t = {(rows - 1) * 1e-3:.6g} s "
                              f"({rows - 1} of 30000 steps recorded); give a larger limit, or "
                              "look for the FMU that is slow")
    # a limit the run does not reach: on a fake clock (1 us a reading), however slow the
    # machine, a 0.5 s run's few readings come nowhere near 60 s
    from cosim.core import master as master_module
    from fake_clock import FakeClock
    with monkeypatch.context() as m:
        m.setattr(master_module, "_time", FakeClock())
        ok = Master(system, sc.parameters, sc.experiment.__class__(stop_time=0.5),
                    progress=False, time_limit=60.0).run()
    assert ok.failure is None and len(ok.data) == 501
    # a run whose last doStep is done is not stopped before its last row (500 = one chunk)
    last = Master(system, sc.parameters, sc.experiment.__class__(stop_time=0.5),
                  progress=False, time_limit=1e-6).run()
    assert last.failure is None and len(last.data) == 501 and last.steps == 500


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), "5"])
def test_a_time_limit_must_be_positive_seconds(bad):
    system = ssp.read(scenarios.load("default").system)
    with pytest.raises(ConfigurationError, match=r"the time limit must be a number of seconds "
                                                 r"> 0, got"):
        Master(system, {}, time_limit=bad)


def test_run_py_time_limit_exit_status_1_rows_written(tmp_path):
    p = subprocess.run([sys.executable, str(ROOT / "cosim" / "run.py"), "default",
                        "--stop-time", "30", "--time-limit", "1e-6", "--no-plots",
                        "--out", str(tmp_path)], capture_output=True, text=True, timeout=120,
                       env=dict(os.environ, CI="true"))
    assert p.returncode == 1, p.stderr
    assert p.stderr.count("\n") == 1 and "Traceback" not in p.stderr
    assert "exceeded its wall-clock limit of 1e-06 s" in p.stderr
    assert f"the {Master.CHUNK} rows computed before it are in" in p.stderr
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["status"] == "failed" and m["rows"] == Master.CHUNK
    with open(tmp_path / "results.csv") as fh:
        assert sum(1 for _ in fh) == Master.CHUNK + 1


def test_a_stuck_run_is_stopped_recorded_with_its_frame_and_not_retried():
    items = [dict(key="a"), dict(key="stuck", hang=True), dict(key="b"), dict(key="c")]
    errors = []

    def on_error(item, message):
        errors.append((item["key"], message))
        return dict(key=item["key"], status="failed", message=message)

    with LocalExecutor(2, run_timeout=0.5) as ex:     # returns: the stuck run is stopped
        assert ex.watchdog_after() == 2.5
        got = dict(ex.map(testing.stuck_task, items, on_error=on_error))
    assert sorted(r["key"] for r in got.values()) == ["a", "b", "c", "stuck"]
    assert [got[i]["status"] for i in (0, 2, 3)] == ["ok", "ok", "ok"]
    stuck = got[1]
    assert stuck["status"] == "failed" and stuck["attempts"] == 1, stuck
    assert stuck["message"].startswith("the run did not finish within its time limit of 0.5 s "
                                       "(--run-timeout): its worker was stopped after 2.5 s "
                                       "while in testing.py:")
    assert "in stuck_task" in stuck["message"]
    assert [k for k, _ in errors] == ["stuck"], "only the stuck run fails, once"
    assert ex.restarts == 1


def test_runs_stuck_at_once_are_all_recorded_and_queued_runs_are_not_counted_lost():
    """Two stuck runs on the two workers: the first watchdog ends the pool; the other stuck
    run (past its limit) is recorded too, not retried; the queued runs start once, later."""
    items = [dict(key="h1", hang=True), dict(key="h2", hang=True), dict(key="b"),
             dict(key="c")]
    with LocalExecutor(2, run_timeout=0.5) as ex:     # returns: both stuck runs are stopped
        got = dict(ex.map(testing.stuck_task, items,
                          on_error=lambda item, m: dict(key=item["key"], status="failed",
                                                        message=m)))
    assert [got[i]["status"] for i in range(4)] == ["failed", "failed", "ok", "ok"]
    for i in (0, 1):
        assert got[i]["message"].startswith("the run did not finish within its time limit of "
                                            "0.5 s (--run-timeout): its worker was stopped")
    assert [got[i]["attempts"] for i in range(4)] == [1, 1, 1, 1]
    assert ex.restarts == 1


def test_the_watchdog_spares_a_run_that_finishes_in_time():
    with LocalExecutor(1, run_timeout=5.0) as ex:
        got = dict(ex.map(testing.stuck_task, [dict(key="a"), dict(key="b")]))
        assert ex.restarts == 0 and os.listdir(ex._dumps) == []
    assert [got[i]["status"] for i in (0, 1)] == ["ok", "ok"]


def test_hang_frame_reads_the_innermost_frame_of_a_dump():
    dump = ('Timeout (0:00:02)!\nThread 0x00007f (most recent call first):\n'
            '  File "/x/plant_fmu/ExoPlant.py", line 150 in do_step\n'
            '  File "/x/cosim/core/exchange.py", line 124 in __call__\n')
    assert hang_frame(dump) == "ExoPlant.py:150 in do_step"
    assert hang_frame("garbage") == "an unknown place (no Python frame in the dump)"


def test_sweep_run_timeout_records_slow_runs_and_refuses_bad_values(tmp_path):
    path = testing.fmus_ssp()
    if path is None:
        pytest.skip("fmus/*.fmu are not built: run 'make fmus'")
    spec = tmp_path / "slow.toml"
    spec.write_text(f'system = "{path}"\ncontrollers = ["pd"]\n[experiment]\nstop_time = 4.0\n'
                    '[grid]\n"plant.m_load" = [0.0, 5.0]\n')
    sweep = [sys.executable, str(ROOT / "cosim" / "sweep.py"), str(spec), "--no-plots"]
    env = dict(os.environ, CI="true")
    # in this process (--workers 0): only the master's limit, checked between chunks of
    # steps, applies; in a pool the watchdog (the limit + 2 s from the task's start) could
    # end a worker still starting on a loaded machine before the first check
    p = subprocess.run(sweep + ["--workers", "0", "--run-timeout", "0.01",
                                "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, timeout=120, env=env)
    assert p.returncode == 0, p.stderr
    assert "0 ok, 2 failed" in p.stdout
    with open(tmp_path / "o" / "runs.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 2
    for r in rows:
        assert r["status"] == "failed"
        assert "exceeded its wall-clock limit of 0.01 s" in r["message"]
        assert int(r["steps"]) == Master.CHUNK - 1
    p = subprocess.run(sweep + ["--run-timeout", "-1", "--out", str(tmp_path / "x")],
                       capture_output=True, text=True, timeout=60, env=env)
    assert p.returncode == 2 and "--run-timeout -1.0: give seconds >= 0 (0: no limit)" in \
        p.stderr and p.stderr.count("\n") == 1
