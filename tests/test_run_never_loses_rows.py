"""Runs that never lose what they computed, as users meet it, each case a subprocess: the output checked before the first
step, rows streamed and kept on every exit path (normal end, FMU failure, time limit, Ctrl-C,
SIGTERM), metrics.json saying how the run ended, every wait bounded, every bad input one line
(exit 2, no traceback), compact output for long runs."""
import csv
import json
import os
import re
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from cosim.studies import scenarios
from cosim import testing
from cosim.core.output import read_results
from cli_helpers import ENV, ROOT, RUN, SWEEP, TUNE, call, strict_json

pytestmark = pytest.mark.fmu


def one_line(p, status, prog, match):
    """Exit status, exactly one line on stderr beginning with the program's name, no
    traceback; returns the line."""
    assert p.returncode == status, (p.returncode, p.stdout, p.stderr)
    assert "Traceback" not in p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, f"expected one line on stderr, got:\n{p.stderr}"
    assert lines[0].startswith(f"{prog}: "), lines[0]
    assert re.search(match, lines[0]), f"{match!r} not in {lines[0]!r}"
    return lines[0]


def data_rows(path):
    with open(path) as fh:
        return sum(1 for _ in fh) - 1


def metrics(folder):
    """metrics.json, read as a strict JSON parser does (no NaN, no Infinity)."""
    return strict_json((Path(folder) / "metrics.json").read_text())


@pytest.fixture(scope="module")
def system():
    if testing.fmus_ssp() is None or not (ROOT / "fmus" / "ExoSystem.ssp").exists():
        pytest.skip("fmus/*.fmu are not built: run 'make fmus'")
    return ROOT / "fmus" / "ExoSystem.ssp"


# ------------------------------------------------------------------ output checked first
def _a_file(d):
    (d / "f").write_text("x")
    return d / "f"


def _under_a_file(d):
    return _a_file(d) / "sub"


def _results_a_folder(d):
    (d / "o" / "results.csv").mkdir(parents=True)
    return d / "o"


@pytest.mark.parametrize("make, match", [
    (_a_file, r"--out .*/f: is an existing file, not a folder; give a folder"),
    (_under_a_file, r"--out .*/f/sub: a part of the path is a file, not a folder"),
    (_results_a_folder, r"--out .*/o: .*/o/results.csv is a folder, where the run writes its "
                        r"results.csv; remove or rename it"),
])
def test_an_unusable_output_location_is_refused_before_the_first_step(system, tmp_path, make,
                                                                      match):
    out = make(tmp_path)
    p = call(RUN, "default", "--stop-time", "30", "--no-plots", "--out", out)
    one_line(p, 2, "run.py", r"^run.py: error: " + match)
    assert "steps" not in p.stdout


def test_sweep_and_tune_refuse_an_output_file(system, tmp_path):
    f = tmp_path / "f"
    f.write_text("x")
    one_line(call(SWEEP, "--grid", "plant.m_load=0", "--out", f), 2, "sweep.py",
             r"--out .*/f: is an existing file, not a folder")
    one_line(call(TUNE, "pd", "--out", f), 2, "tune.py", r"--out .*/f: is an existing file")
    assert f.read_text() == "x"


# ------------------------------------------------------------------ streamed, bit-identical
def test_streamed_results_are_bit_identical_to_the_rows_kept_in_memory(system, tmp_path):
    p = call(RUN, "default", "--stop-time", "1.2", "--no-plots", "--out", tmp_path)
    assert p.returncode == 0, p.stderr
    r = scenarios.default(stop_time=1.2)                 # in memory, as before streaming
    ref = tmp_path / "in_memory.csv"
    np.savetxt(ref, r.data, fmt="%.17g", delimiter=",", header=",".join(r.columns),
               comments="")
    assert (tmp_path / "results.csv").read_bytes() == ref.read_bytes()
    m = metrics(tmp_path)
    assert m["ended"] == "done" and m["rows"] == 1201 and m["rows_written"] == 1201
    from cosim.exo.tracking import metrics as in_memory
    old = in_memory(r)
    for key in ("rms_position_error", "rms_interaction_torque", "max_abs_position_error"):
        for j in ("shoulder", "elbow"):
            assert m[key][j] == pytest.approx(old[key][j], rel=1e-14, abs=0), (key, j)
    assert not [f for f in os.listdir(tmp_path) if f.endswith(".tmp")]


def test_the_python_loop_streams_the_same_bytes(system, tmp_path):
    a, b = tmp_path / "c", tmp_path / "py"
    assert call(RUN, "default", "--stop-time", "1.2", "--no-plots", "--out", a).returncode == 0
    p = subprocess.run(RUN + ["default", "--stop-time", "1.2", "--no-plots", "--out", str(b)],
                       capture_output=True, text=True, cwd=ROOT, timeout=180,
                       env={**ENV, "EXO_COSIM_EXCHANGE": "python"})
    assert p.returncode == 0, p.stderr
    assert metrics(b)["exchange_loop"] == "python" and metrics(a)["exchange_loop"] == "compiled"
    assert (a / "results.csv").read_bytes() == (b / "results.csv").read_bytes()


def test_output_interval_keeps_every_kth_row_and_the_metrics_of_all(system, tmp_path):
    full, dec = tmp_path / "full", tmp_path / "dec"
    assert call(RUN, "default", "--stop-time", "1", "--no-plots", "--out", full).returncode == 0
    p = call(RUN, "default", "--stop-time", "1", "--no-plots", "--out", dec,
             "--output-interval", "0.01")
    assert p.returncode == 0, p.stderr
    a = np.loadtxt(full / "results.csv", delimiter=",", skiprows=1)
    b = np.loadtxt(dec / "results.csv", delimiter=",", skiprows=1)
    assert b.shape == (101, a.shape[1])
    np.testing.assert_array_equal(b, a[::10])
    ma, mb = metrics(full), metrics(dec)
    assert mb["rms_position_error"] == ma["rms_position_error"]
    assert mb["rows"] == 1001 and mb["rows_written"] == 101 and mb["output_interval_s"] == 0.01
    one_line(call(RUN, "default", "--out", tmp_path / "x", "--output-interval", "0.0015"), 2,
             "run.py", r"--output-interval 0.0015 s is not a whole multiple of the step "
                       r"0.001 s; give e.g. 0.002")


def test_parquet_output_holds_the_same_rows_and_plots_read_it(system, tmp_path):
    csv_dir, pq_dir = tmp_path / "csv", tmp_path / "pq"
    assert call(RUN, "default", "--stop-time", "0.8", "--no-plots", "--out",
                csv_dir).returncode == 0
    p = call(RUN, "default", "--stop-time", "0.8", "--format", "parquet", "--out", pq_dir)
    assert p.returncode == 0, p.stderr
    assert (pq_dir / "results.parquet").exists() and not (pq_dir / "results.csv").exists()
    names_a, a = read_results(csv_dir / "results.csv")
    names_b, b = read_results(pq_dir / "results.parquet")
    assert names_a == names_b
    np.testing.assert_array_equal(a, b)
    assert (pq_dir / "plots.png").stat().st_size > 10_000
    assert metrics(pq_dir)["rms_position_error"] == metrics(csv_dir)["rms_position_error"]


# ------------------------------------------------------------------ every exit path
def test_an_fmu_failure_keeps_the_rows_and_metrics_say_failed(tmp_path):
    standin = testing.standin_ssp()
    if standin is None:
        pytest.skip("fmus/HumanMotion.fmu and fmus/ExoPlant.fmu are not built")
    scenario = tmp_path / "s.toml"
    scenario.write_text('[parameters]\n"human.amplitude" = "pi/3"\n')
    p = call(RUN, scenario, "--system", standin, "--no-plots", "--out", tmp_path / "o",
             "--set", "controller.nan_after=0.7")
    one_line(p, 1, "run.py", r"instance 'plant' failed at t = 0.7 s .*the 701 rows computed "
                             r"before it are in .*results.csv")
    assert data_rows(tmp_path / "o" / "results.csv") == 701
    m = metrics(tmp_path / "o")
    assert m["ended"] == "failed" and m["rows"] == 701


def test_a_time_limit_keeps_the_rows_and_metrics_say_time_limit(system, tmp_path):
    p = call(RUN, "default", "--stop-time", "30", "--time-limit", "1e-6", "--no-plots",
             "--out", tmp_path)
    one_line(p, 1, "run.py", r"exceeded its wall-clock limit of 1e-06 s")
    m = metrics(tmp_path)
    assert m["ended"] == "time-limit" and m["rows"] == data_rows(tmp_path / "results.csv") > 0


def _signal_mid_run(tmp_path, sig):
    """Start a long run, wait until rows are on disk, send ``sig``; a background child of a
    non-interactive shell inherits SIGINT ignored, so the child restores the default."""
    out = tmp_path / "o"
    proc = subprocess.Popen(RUN + ["default", "--stop-time", "600", "--no-plots", "--out",
                                   str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=ENV, cwd=ROOT,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    results = out / "results.csv"
    try:
        while not (results.exists() and results.stat().st_size > 200_000):
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.02)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    return proc.returncode, err, out


@pytest.mark.parametrize("sig, status, verb", [(signal.SIGINT, 130, "interrupted"),
                                               (signal.SIGTERM, 143, r"terminated \(SIGTERM\)")])
def test_a_signal_stops_the_run_with_one_line_and_the_rows_kept(system, tmp_path, sig, status,
                                                                verb):
    code, err, out = _signal_mid_run(tmp_path, sig)
    assert code == status, err
    assert "Traceback" not in err and "fmi2Fatal" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    m = re.fullmatch(rf"run.py: {verb} at t = ([0-9.]+) s; (\d+) rows written to (.*)", lines[0])
    assert m, lines[0]
    t, n, path = float(m.group(1)), int(m.group(2)), Path(m.group(3))
    assert path == out / "results.csv" and data_rows(path) == n
    rows = np.loadtxt(path, delimiter=",", skiprows=1)
    assert rows[-1, 0] == t and not np.isnan(rows).any()
    mm = metrics(out)
    assert mm["ended"] == "interrupted" and mm["rows"] == n and mm["status"] == "failed"
    # the rows are those of an uninterrupted run
    ref = scenarios.default(stop_time=round(t + 0.001, 3))
    np.testing.assert_array_equal(rows, ref.data[:n])


# ------------------------------------------------------------------ every wait bounded
@pytest.mark.parametrize("factor", ["1e-10", "1e-300", "5000"])
def test_a_real_time_factor_outside_the_sane_range_is_refused(system, tmp_path, factor):
    one_line(call(RUN, "default", "--realtime", factor, "--time-limit", "2", "--out",
                  tmp_path), 2, "run.py",
             rf"--realtime {re.escape(repr(float(factor)))}: give a factor in \[0.001, 1000\]")


@pytest.mark.parametrize("limit", ["1e9", "inf", "-1"])
def test_a_time_limit_outside_the_sane_range_is_refused(system, tmp_path, limit):
    one_line(call(RUN, "default", "--time-limit", limit, "--out", tmp_path), 2, "run.py",
             r"--time-limit .*: give seconds of wall-clock time > 0 and at most a week")


def test_the_time_limit_bounds_real_time_frames(system, tmp_path, monkeypatch, capsys):
    # factor 0.001: one frame a second; the limit ends the run before a frame starts past it.
    # The command in this process on a fake clock (its start, the master's limit and frames):
    # however long the start-up really takes, it costs the 1.5 s budget nothing
    from cosim.cli import run as cli
    from cosim.core import master as master_module, pacer as pacer_module
    from fake_clock import FakeClock
    clock = FakeClock()
    monkeypatch.setattr(cli, "time", clock)
    monkeypatch.setattr(master_module, "_time", clock)
    monkeypatch.setattr(pacer_module, "_time", clock)
    code = cli.main(["default", "--realtime", "0.001", "--rt-priority", "off", "--time-limit",
                     "1.5", "--no-plots", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    p = subprocess.CompletedProcess([], code, "", err)
    one_line(p, 1, "run.py", r"would pass its wall-clock limit of 1.5 s before its real-time frame 1 "
                             r"starts .*the 1 row computed before it is in")
    assert metrics(tmp_path)["ended"] == "time-limit" and data_rows(tmp_path / "results.csv") == 1
    assert len(clock.sleeps) == 1               # it waited for frame 0, not for frame 1


def test_the_bridge_handshake_ends_at_the_time_limit(system, tmp_path):
    from fmi_helpers import free_port
    p = call(RUN, "default", "--controller", ROOT / "fmus" / "UdpBridge.fmu",
             "--set", f"controller.port={free_port()}", "--set", "controller.connect_timeout=60",
             "--time-limit", "1", "--no-plots", "--out", tmp_path)
    one_line(p, 1, "run.py", r"reached its wall-clock limit of 1 s during initialization")
    m = metrics(tmp_path)
    assert m["ended"] == "time-limit" and m["rows"] == 0


def test_a_bridge_timeout_outside_its_range_is_refused(system, tmp_path):
    one_line(call(RUN, "default", "--controller", ROOT / "fmus" / "UdpBridge.fmu", "--set",
                  "controller.connect_timeout=1e9", "--out", tmp_path), 2, "run.py",
             r"controller.connect_timeout = 1e\+09 s is out of range: the model description "
             r"allows \[0.0, 60.0\] s")


# ------------------------------------------------------------------ one validation pass
def test_a_scenario_that_is_not_utf8_is_refused(system, tmp_path):
    bad = tmp_path / "latin.toml"
    bad.write_bytes('description = "d\xe9faut"\n'.encode("latin-1"))
    one_line(call(RUN, bad, "--out", tmp_path / "o"), 2, "run.py",
             r"latin.toml: not UTF-8 text \(byte 0xe9 at offset 16\); TOML files are UTF-8")


@pytest.mark.parametrize("args, match", [
    (["--set", "plant.m_load=1", "--set", "plant.m_load=2"],
     r"--set plant.m_load=1 and --set plant.m_load=2 name the same variable plant.m_load; "
     r"give it once"),
    (["--start-time", "1e12", "--stop-time", "1000000000003"],
     r"the time base float cannot represent a step of 0.001 s at t = 1e\+12 s: doubles there "
     r"are 0.000122 s apart"),
])
def test_run_py_refuses_before_any_work(system, tmp_path, args, match):
    one_line(call(RUN, "default", "--out", tmp_path, *args), 2, "run.py", match)
    assert not (tmp_path / "results.csv").exists()


def test_paper_jobs_must_be_positive(system, tmp_path):
    one_line(call(RUN, "paper", "--jobs", "-3", "--out", tmp_path), 2, "run.py",
             r"--jobs -3: give a whole number of worker processes >= 1")


def test_a_coarse_step_runs_with_a_warning(system, tmp_path):
    p = call(RUN, "default", "--step", "1", "--no-plots", "--out", tmp_path)
    assert p.returncode == 0
    assert p.stderr.strip() == ("run.py: warning: the step 1 s is 1000x the design's 1 ms; the "
                                "controller and the stiff interaction spring are tuned for 1 "
                                "ms: expect poor tracking")


@pytest.mark.parametrize("args, match", [
    (["--grid", "plant.m_load=a,b"], r"grid value of plant.m_load: plant.m_load is Real "
                                     r"\[kg\]; 'a' is not a number"),
    (["--grid", "plant.m_load=0,5", "--grid", "plant.m_load=1"],
     r"--grid plant.m_load=0,5 and --grid plant.m_load=1 name the same variable"),
    (["--grid", "plant.m_load=0", "--set", "plant.m_load=1"],
     r"--grid plant.m_load=0 and --set plant.m_load=1 name the same variable"),
    (["--grid", "plant.m_load=0", "--set", "human.frequency=0.5", "--set",
      "human.frequency=0.25"], r"--set human.frequency=0.5 and --set human.frequency=0.25 name"),
    (["--grid", "plant.m_load=0", "--workers", "-1"],
     r"--workers -1: give a whole number of local worker processes >= 1, or 0"),
    (["--grid", "plant.m_load=0", "--timeout", "0"], r"--timeout 0.0: give seconds > 0"),
])
def test_sweep_py_refuses_before_any_run(system, tmp_path, args, match):
    one_line(call(SWEEP, *args, "--no-plots", "--out", tmp_path), 2, "sweep.py", match)
    assert not (tmp_path / "runs.csv").exists() and not (tmp_path / "summary.md").exists()


def test_sweeping_the_amplitude_of_the_command_line_grid_is_not_a_conflict(system, tmp_path):
    p = call(SWEEP, "--grid", "human.amplitude=0.5,1", "--controllers", "pd", "--stop-time",
             "0.05", "--workers", "0", "--no-plots", "--out", tmp_path)
    assert p.returncode == 0, p.stderr
    with open(tmp_path / "runs.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert sorted(float(r["human.amplitude"]) for r in rows) == [0.5, 1.0]
    assert all(r["status"] == "ok" for r in rows)


def test_a_corrupted_runs_csv_is_refused_and_left_untouched(system, tmp_path):
    junk = bytes(range(256)) * 8
    (tmp_path / "runs.csv").write_bytes(junk)
    one_line(call(SWEEP, "--grid", "plant.m_load=0", "--stop-time", "0.05", "--workers", "0",
                  "--no-plots", "--out", tmp_path), 2, "sweep.py",
             r"runs.csv is not a runs.csv of a sweep .*it was left untouched: move it away")
    assert (tmp_path / "runs.csv").read_bytes() == junk


def test_a_resumed_sweep_appends_to_runs_csv(system, tmp_path):
    args = ["--controllers", "pd", "--stop-time", "0.05", "--workers", "0", "--no-plots",
            "--out", tmp_path]
    assert call(SWEEP, "--grid", "plant.m_load=0", *args).returncode == 0
    before = (tmp_path / "runs.csv").read_bytes()
    p = call(SWEEP, "--grid", "plant.m_load=0,5", *args)
    assert p.returncode == 0, p.stderr
    after = (tmp_path / "runs.csv").read_bytes()
    assert after.startswith(before) and after.count(b"\n") == before.count(b"\n") + 1
    assert "1 already in runs.csv" in p.stdout


def test_a_run_timeout_stops_a_short_run(system, tmp_path):
    p = call(SWEEP, "--grid", "plant.m_load=0", "--controllers", "pd", "--stop-time", "0.2",
             "--run-timeout", "0.001", "--workers", "0", "--no-plots", "--out", tmp_path)
    assert p.returncode == 0, p.stderr
    assert "0 ok, 1 failed" in p.stdout
    with open(tmp_path / "runs.csv", newline="") as fh:
        (row,) = list(csv.DictReader(fh))
    assert row["status"] == "failed"
    assert row["message"].startswith("the run exceeded its wall-clock limit of 0.001 s")
    assert int(row["steps"]) < 200


def test_tune_py_argument_errors_are_named_tune_py(system, tmp_path):
    one_line(call(TUNE, "pd", "--bogus"), 2, "tune.py",
             r"^tune.py: error: unrecognized arguments: --bogus")
    one_line(call(TUNE, "pd", "--workers", "-2", "--out", tmp_path), 2, "tune.py",
             r"--workers -2: give a whole number")


def test_the_bridge_handshake_waits_without_spinning_a_core(system, tmp_path):
    """No peer (ICMP port unreachable at once): the pings go out every 50 ms, the process
    sleeps in between (it used to resend at once and burn a core for connect_timeout)."""
    from fmi_helpers import free_port
    proc = subprocess.Popen(RUN + ["default", "--controller", str(ROOT / "fmus" / "UdpBridge.fmu"),
                                   "--set", f"controller.port={free_port()}", "--set",
                                   "controller.connect_timeout=3", "--no-plots", "--out",
                                   str(tmp_path)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, env=ENV, cwd=ROOT)
    _, status, usage = os.wait4(proc.pid, 0)
    assert os.waitstatus_to_exitcode(status) == 2
    assert b"within connect_timeout = 3 s" in proc.stderr.read()
    cpu = usage.ru_utime + usage.ru_stime
    assert cpu < 1.5, f"{cpu:.2f} s of CPU for a 3 s handshake"
