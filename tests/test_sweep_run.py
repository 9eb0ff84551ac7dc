"""Sweeps on the local pool (tier 3): failed runs are rows and the sweep goes on, a sweep
resumes from its folder, a worker killed with SIGKILL has its runs retried, the command line
refuses bad input with one line and exit status 2."""
import csv
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest

from cosim.studies import sweep as sw
pytestmark = pytest.mark.fmu

ROOT = Path(__file__).resolve().parents[1]
SWEEP = [sys.executable, str(ROOT / "cosim" / "sweep.py")]
METRICS = ("rms_pos_shoulder", "rms_pos_elbow", "rms_thm_shoulder", "rms_thm_elbow")


def cli(*args, timeout=120):
    env = dict(os.environ, CI="true")
    return subprocess.run(SWEEP + [str(a) for a in args], capture_output=True, text=True,
                          timeout=timeout, env=env, cwd=ROOT)


def rows_of(folder):
    with open(Path(folder) / "runs.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def test_a_grid_value_outside_the_model_description_is_refused_before_any_run(tmp_path,
                                                                             ssp_path):
    spec_file = tmp_path / "fail.toml"
    spec_file.write_text(f'system = "{ssp_path}"\ncontrollers = ["pd"]\n'
                         '[experiment]\nstop_time = 0.3\n'
                         '[grid]\n"plant.m_load" = [-1.0, 0.0]\n')
    p = cli(spec_file, "--out", tmp_path / "out", "--no-plots")
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert p.stderr.strip() == ("sweep.py: error: grid value of plant.m_load: plant.m_load = -1 "
                                "kg is out of range: the model description allows [0.0, inf] "
                                "kg (external point load at the end of link 2 [kg])")
    assert not (tmp_path / "out" / "runs.csv").exists()


def test_failed_runs_are_recorded_and_the_sweep_goes_on(tmp_path, ssp_path):
    # a parameter the controller FMU refuses when initialization ends (U_max = 0; within the
    # model description's bounds, so not refused before the runs), and one that makes the
    # plant diverge mid-run (the supervisor only monitoring: acting on its trip it would take
    # the drives from the controller before the state diverges)
    spec_file = tmp_path / "fail.toml"
    spec_file.write_text(f'system = "{ssp_path}"\ncontrollers = ["pd"]\n'
                         '[experiment]\nstop_time = 0.3\n'
                         '[grid]\n"plant.m_load" = [0.0]\n'
                         '"controller.U_max" = [0.0, 48.0, 1e6]\n'
                         '[fixed]\n"controller.shoulder.Kp_star" = 3000.0\n'
                         '"supervisor.enforce" = false\n')
    p = cli(spec_file, "--out", tmp_path / "out", "--no-plots")
    assert p.returncode == 0, p.stderr
    assert "3 runs" in p.stdout and "1 ok, 2 failed" in p.stdout
    rows = {(float(r["plant.m_load"]), float(r["controller.U_max"])): r
            for r in rows_of(tmp_path / "out")}
    assert len(rows) == 3
    r = rows[(0.0, 0.0)]
    assert r["status"] == "failed"
    # the controller refuses it when initialization ends or at the first doStep (its choice)
    assert "instance 'controller' failed at t = 0 s" in r["message"]
    assert "U_max = 0.0 V is not admissible" in r["message"]
    r = rows[(0.0, 1e6)]
    assert r["status"] == "failed" and "diverged" in r["message"] and 0 < int(r["steps"]) < 300
    assert r["rms_pos_shoulder"] == ""
    ok = rows[(0.0, 48.0)]
    assert ok["status"] == "ok" and float(ok["rms_pos_shoulder"]) > 0 and ok["steps"] == "300"
    summary = (tmp_path / "out" / "summary.md").read_text()
    assert "## Failed runs" in summary and "diverged" in summary


def test_sweep_writes_the_map_and_resumes_without_redoing_runs(tmp_path, ssp_path):
    spec = replace(sw.load_spec("smoke"), system=ssp_path,
                   experiment=replace(sw.load_spec("smoke").experiment, stop_time=0.3))
    out = tmp_path / "out"
    first = sw.run_sweep(spec, out, workers=2)
    assert first.ran == 8 and first.skipped == 0 and first.failed == 0
    for name in ("runs.csv", "summary.md", "heatmap_position.png", "heatmap_torque.png",
                 "sweep.json"):
        assert (out / name).stat().st_size > 0, name
    summary = (out / "summary.md").read_text()
    assert "## RMS of q_H − q_M, shoulder [rad]" in summary and "| 10 |" in summary
    full = (out / "runs.csv").read_text().splitlines(keepends=True)
    assert len(full) == 9
    # interrupted after three runs, the fourth torn mid-line
    (out / "runs.csv").write_text("".join(full[:4]) + full[4][:25])
    second = sw.run_sweep(spec, out, workers=2, plots=False)
    assert second.skipped == 3 and second.ran == 5
    lines = (out / "runs.csv").read_text().splitlines(keepends=True)
    assert lines[:4] == full[:4], "finished rows are kept as they were"
    rows = rows_of(out)
    assert len(rows) == 8 and len({r["key"] for r in rows}) == 8
    before = {r["key"]: r for r in csv.DictReader(full)}
    for r in rows:
        for m in METRICS:
            assert r[m] == before[r["key"]][m], f"{m} of {r['key']} changed on the rerun"
    third = sw.run_sweep(spec, out, workers=2, plots=False)
    assert third.ran == 0 and third.skipped == 8
    assert len(rows_of(out)) == 8


def test_resume_refuses_the_folder_of_another_sweep(tmp_path, ssp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "runs.csv").write_text("key,controller,plant.Kf_x,status\n")
    p = cli("smoke", "--stop-time", "0.3", "--out", out)
    assert p.returncode == 2
    assert p.stderr.count("\n") == 1 and "Traceback" not in p.stderr
    assert "written by a sweep over other parameters" in p.stderr


def _workers_of(pid):
    psutil = pytest.importorskip("psutil")
    kids = psutil.Process(pid).children()
    return [k for k in kids if "resource_tracker" not in " ".join(k.cmdline())]


def test_a_worker_killed_mid_sweep_has_its_runs_retried(tmp_path, ssp_path):
    out = tmp_path / "out"
    spec_file = tmp_path / "kill.toml"
    spec_file.write_text(f'system = "{ssp_path}"\ncontrollers = ["pd", "fuzzy"]\n'
                         '[experiment]\nstop_time = 4.0\n'
                         '[grid]\n"plant.m_load" = [0.0, 5.0, 10.0]\n'
                         '"human.frequency" = [0.25, 0.5]\n')
    env = dict(os.environ, CI="true")
    proc = subprocess.Popen(SWEEP + [str(spec_file), "--workers", "2", "--out", str(out),
                                     "--no-plots"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT)
    try:
        killed = None
        while proc.poll() is None:       # until 2 runs are done, or the sweep ended first
            csv_path = out / "runs.csv"
            if csv_path.exists() and csv_path.read_text().count("\n") >= 3:   # 2 runs done
                workers = _workers_of(proc.pid)
                if workers:
                    killed = workers[0].pid
                    os.kill(killed, signal.SIGKILL)
                    break
            time.sleep(0.02)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert killed is not None, "the sweep ended before a worker could be killed"
    assert proc.returncode == 0, stderr
    assert "12 ok, 0 failed" in stdout and "restarted 1 time" in stdout
    rows = rows_of(out)
    assert len(rows) == 12 and len({r["key"] for r in rows}) == 12
    assert all(r["status"] == "ok" for r in rows)
    assert any(r["attempts"] == "2" for r in rows), "the lost runs ran a second time"
    assert not any(r["worker"].endswith(f":{killed}") and r["attempts"] == "2" for r in rows)


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("args, match", [
    (["--grid", "plant.m_lod=0,5"], r"unknown variable 'plant.m_lod'.*did you mean plant.m_load"),
    (["--grid", "plant.m_load=0,5", "--grid", "plant.shoulder.qM=1,2"],
     r"plant.shoulder.qM cannot be set: its causality is output"),
    (["--grid", "controller.fuzzy=0,1"], r"controller.fuzzy is chosen by --controllers"),
    (["--grid", "plant.m_load"], r"--grid 'plant.m_load': expected INSTANCE.VARIABLE=V1,V2"),
    (["--controllers", "pd,lqr", "--grid", "plant.m_load=0"], r"controllers must be some of"),
    (["--scheduler", "localhost:8786", "--grid", "plant.m_load=0"],
     r"--scheduler 'localhost:8786': expected tcp://HOST:PORT"),
    (["--grid", "plant.m_load=0", "--stop-time", "-1"], r"stop time -1.0 s is not after"),
    (["nosuchspec"], r"unknown sweep spec 'nosuchspec'"),
    (["--gains", "/nonexistent/g.toml", "--grid", "plant.m_load=0"],
     r"gains file /nonexistent/g.toml not found"),
])
def test_command_line_errors_are_one_line_with_exit_status_2(tmp_path, ssp_path, args, match):
    import re
    p = cli(*args, "--out", tmp_path / "out")
    assert p.returncode == 2, (p.stdout, p.stderr)
    assert p.stderr.count("\n") == 1 and "Traceback" not in p.stderr, p.stderr
    assert p.stderr.startswith("sweep.py: error: ")
    assert re.search(match, p.stderr), p.stderr


def test_malformed_spec_file(tmp_path, ssp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[grid]\n\"plant.m_load\" = [0, 5\n")
    p = cli(bad, "--out", tmp_path / "out")
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "Traceback" not in p.stderr
    assert f"sweep.py: error: {bad}: malformed TOML" in p.stderr


def test_unreachable_scheduler(tmp_path, ssp_path):
    pytest.importorskip("distributed")
    port = _free_port()
    p = cli("smoke", "--scheduler", f"tcp://127.0.0.1:{port}", "--timeout", "2",
            "--out", tmp_path / "out2")
    assert p.returncode == 2, p.stderr
    assert p.stderr.count("\n") == 1 and "Traceback" not in p.stderr, p.stderr
    assert f"cannot reach a Dask scheduler at tcp://127.0.0.1:{port}" in p.stderr
