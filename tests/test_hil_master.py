"""Swapping the controller in the master: foreign FMUs, the contract check, the UDP bridge
against the peer, the voltage replay, and real-time pacing."""
import json
import os
import shutil
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

import fmi_helpers
import unprivileged
from conftest import ROOT, built_fmu
from fake_clock import patient

sys.path.insert(0, str(ROOT))
from cosim.core import rtsched  # noqa: E402
from cosim.studies import scenarios  # noqa: E402

pytestmark = pytest.mark.fmu
FOREIGN = Path(__file__).parent / "foreign_fmu"
RUN = [sys.executable, str(ROOT / "cosim" / "run.py")]


def make_foreign_fmu(dest: Path, edit_xml=None) -> Path:
    """Compile tests/foreign_fmu/ForeignPD.c (plain C, FMI 2.0 CS) into an FMU."""
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler to build the foreign controller FMU")
    import fmpy
    headers = Path(fmpy.__file__).parent / "c-code"
    lib = dest / "ForeignPD.so"
    subprocess.run([cc, "-O2", "-shared", "-fPIC", "-ffp-contract=off", f"-I{headers}",
                    "-o", str(lib), str(FOREIGN / "ForeignPD.c"), "-lm"], check=True)
    xml = (FOREIGN / "modelDescription.xml").read_text()
    if edit_xml:
        xml = edit_xml(xml)
    path = dest / "ForeignPD.fmu"
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("modelDescription.xml", xml)
        z.write(lib, "binaries/linux64/ForeignPD.so")
    return path


def plant_columns(result):
    cols = [c for c in result.columns if c.startswith("plant.")]
    return np.column_stack([result[c] for c in cols])


PD_GAINS = {"controller.shoulder.Kp_star": 36.59, "controller.shoulder.Kd_star": 0.0609,
            "controller.elbow.Kp_star": 13.33, "controller.elbow.Kd_star": 0.0371}


def test_a_foreign_controller_fmu_runs_and_matches_our_conventional_pd(tmp_path):
    import fuzzypd_model as law
    p = law.ControllerParameters()
    gains = dict(PD_GAINS)
    for j in ("shoulder", "elbow"):
        gains[f"controller.{j}.Kp2"] = getattr(p, j).Kp2
        gains[f"controller.{j}.Ki2"] = getattr(p, j).Ki2
    foreign = make_foreign_fmu(tmp_path)
    theirs = scenarios.run("default", controller=foreign, settings=gains, stop_time=1.0)
    # a C FMU in the system: the compiled loop runs it with the GIL released
    assert theirs.exchange == "compiled, GIL released"
    ours = scenarios.run("default", settings={**gains, "controller.fuzzy": False},
                         stop_time=1.0)
    assert theirs.failure is None and theirs.steps == 1000
    diff = np.abs(plant_columns(theirs) - plant_columns(ours)).max()
    assert diff <= 1e-9, f"foreign C PD and our PD differ by {diff}"
    assert np.abs(theirs["plant.shoulder.qM"] - theirs["human.shoulder.qH"]).max() < 0.05


def test_a_wrong_controller_is_refused_listing_every_missing_port():
    run = subprocess.run(RUN + ["default", "--controller", str(built_fmu("HumanMotion")),
                                "--out", "/tmp/never"], capture_output=True, text=True,
                         timeout=60)
    assert run.returncode == 2
    err = run.stderr.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    for port in ("input shoulder.THM (Real, N.m)", "input elbow.THM (Real, N.m)",
                 "input shoulder.TL (Real, N.m)", "input elbow.TL (Real, N.m)",
                 "output shoulder.U (Real, V)", "output elbow.U (Real, V)"):
        assert f"missing {port}" in err, err


def test_wrong_causality_type_and_unit_are_each_named(tmp_path):
    def spoil(xml):
        xml = xml.replace('causality="input" variability="continuous" description="motor '
                          'torque"><Real start="0" unit="N.m"/></ScalarVariable>\n    '
                          '<ScalarVariable name="shoulder.U"',
                          'causality="input" variability="discrete" description="motor '
                          'torque"><Integer start="0"/></ScalarVariable>\n    '
                          '<ScalarVariable name="shoulder.U"')
        xml = xml.replace('name="shoulder.THM" valueReference="0" causality="input"',
                          'name="shoulder.THM" valueReference="0" causality="output"')
        return xml.replace('<Real unit="V"/></ScalarVariable>\n    <ScalarVariable '
                           'name="elbow.U"', '<Real unit="N.m"/></ScalarVariable>\n    '
                           '<ScalarVariable name="elbow.U"', 1)
    bad = make_foreign_fmu(tmp_path, spoil)
    run = subprocess.run(RUN + ["default", "--controller", str(bad), "--out", str(tmp_path)],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 2, run.stderr
    assert "elbow.TL: type Integer, expected Real" in run.stderr
    assert "shoulder.U: unit N.m, expected V" in run.stderr
    assert "shoulder.THM: causality output, expected input" in run.stderr
    assert "elbow.U" not in run.stderr.split("A controller needs")[0].split("shoulder.U:")[1]


def test_the_bridge_against_the_peer_gives_the_in_process_trajectory(peer, monkeypatch):
    port, _ = peer
    patient(monkeypatch)                  # no answer misses its deadline under load
    bridged = scenarios.run("default", controller=built_fmu("UdpBridge"), stop_time=1.0,
                            settings={"controller.port": port, "controller.deadline": 0.5})
    inproc = scenarios.run("default", stop_time=1.0)
    assert bridged.failure is None
    np.testing.assert_array_equal(plant_columns(bridged), plant_columns(inproc))
    np.testing.assert_array_equal(bridged["controller.shoulder.U"], inproc["controller.shoulder.U"])
    for counter in ("missed_deadlines", "stale_packets", "malformed_packets"):
        assert bridged[f"controller.{counter}"][-1] == 0


def test_a_peer_dying_mid_run_ends_it_with_a_clear_message_and_the_rows_kept(tmp_path):
    """The peer closes its port after answering 600 requests (``--die-after``: at a known
    step, however loaded the machine is)."""
    from fmi_helpers import free_port
    port = free_port()
    proc = subprocess.Popen([sys.executable, str(ROOT / "hil" / "peer.py"), "--port", str(port),
                             "--die-after", "600"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    assert "serving" in proc.stdout.readline()
    out = tmp_path / "run"
    try:
        run = subprocess.run(RUN + ["default", "--controller", str(built_fmu("UdpBridge")),
                                    "--set", f"controller.port={port}",
                                    "--set", "controller.deadline=0.2",
                                    "--realtime", "--no-plots", "--out", str(out)],
                             capture_output=True, text=True, timeout=60)
    finally:
        proc.kill()
        proc.wait()
    assert run.returncode == 1, run.stderr
    assert "instance 'controller' failed at t =" in run.stderr
    assert "is gone" in run.stderr and "Traceback" not in run.stderr
    rows = np.loadtxt(out / "results.csv", delimiter=",", skiprows=1)
    assert 300 < len(rows) < 3001, "the rows computed before the failure must be written"
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "failed"


def test_replayed_voltages_reproduce_the_closed_loop_exactly(tmp_path):
    closed = scenarios.run("default", stop_time=0.5)
    csv = tmp_path / "U.csv"
    t = closed["time"]
    np.savetxt(csv, np.column_stack([t, closed["controller.shoulder.U"],
                                     closed["controller.elbow.U"]]),
               delimiter=",", header="time,shoulder.U,elbow.U", comments="", fmt="%.17g")
    replay = scenarios.run("default", controller=built_fmu("VoltageReplay"), stop_time=0.5,
                           settings={"controller.file": str(csv)})
    assert replay.failure is None
    np.testing.assert_array_equal(plant_columns(replay), plant_columns(closed))


def test_real_time_mode_paces_and_reports_lateness(tmp_path):
    run = subprocess.run(RUN + ["default", "--realtime", "--stop-time", "0.4", "--no-plots",
                                "--out", str(tmp_path)], capture_output=True, text=True,
                         timeout=60)
    assert run.returncode == 0, run.stderr
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert set(m["lateness_ms"]) == {"median", "p99", "max"}
    assert isinstance(m["overruns"], int) and m["realtime_factor_target"] == 1.0
    # paced: point k starts no earlier than k frames after the first (no upper bound: a busy
    # machine may be late; the pacer's accounting is tested on a fake clock in test_rtsched)
    assert m["wall_time_s"] >= 0.4, m["wall_time_s"]
    assert 0.0 <= m["lateness_ms"]["median"] <= m["lateness_ms"]["p99"] <= m["lateness_ms"]["max"]
    sched = m["scheduling"]
    assert sched["requested"] == dict(policy="SCHED_FIFO", priority=50, cpus=None,
                                      lock_memory=True)
    if sched["refused"]:        # an unprivileged test run: refused, said once, at normal priority
        assert sched["policy"] == "SCHED_OTHER"
        assert run.stderr.count("real-time scheduling refused") == 1
    else:
        assert sched["policy"] == "SCHED_FIFO" and sched["priority"] == 50
        assert sched["memory_locked_kb"] > 0 and "refused" not in run.stderr
    assert f"real time x1 ({rtsched.describe(sched)}): lateness median" in run.stderr


def test_a_real_time_factor_must_be_positive(tmp_path):
    run = subprocess.run(RUN + ["default", "--realtime", "0", "--out", str(tmp_path)],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 2
    assert "the real-time factor must be a number > 0, got 0.0" in run.stderr


# ------------------------------------------------------------------ real-time scheduling
def _spy_loop(monkeypatch, raise_inside=None):
    """Master._loop wrapped: the calling thread's policy and priority as the kernel reports
    them while the loop steps (a test hook without production code)."""
    from cosim.core.master import Master
    seen = []
    loop = Master._loop

    def spy(self, *args):
        seen.append((os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK,
                     os.sched_getparam(0).sched_priority))
        if raise_inside is not None:
            raise raise_inside
        return loop(self, *args)
    monkeypatch.setattr(Master, "_loop", spy)
    return seen


needs_rt = fmi_helpers.needs_rt()


def _prepare(**options):
    return scenarios.prepare(scenarios.load("default").with_options(stop_time=0.05),
                             realtime=1.0, **options)


@needs_rt
def test_a_real_time_run_steps_at_the_priority_asked_for_and_drops_it_after(monkeypatch):
    from cosim.exo.tracking import metrics
    seen = _spy_loop(monkeypatch)
    warnings = []
    result = _prepare(scheduling=rtsched.Request(priority=41),
                      on_scheduling_refused=warnings.append).run()
    assert result.failure is None and len(result.data) == 51
    assert seen == [(os.SCHED_FIFO, 41)]
    assert os.sched_getscheduler(0) == os.SCHED_OTHER and os.sched_getparam(0).sched_priority == 0
    assert rtsched.current()["memory_locked_kb"] == 0
    m = metrics(result)["scheduling"]
    assert (m["policy"], m["priority"], m["refused"]) == ("SCHED_FIFO", 41, [])
    assert m["memory_locked_kb"] > 0 and warnings == []
    # off: normal scheduling while stepping, recorded as such
    seen.clear()
    off = _prepare(scheduling=rtsched.OFF).run()
    assert seen == [(os.SCHED_OTHER, 0)]
    assert metrics(off)["scheduling"]["policy"] == "SCHED_OTHER"
    assert metrics(off)["scheduling"]["requested"]["policy"] == "off"
    # no real time: no scheduling asked for, none recorded
    seen.clear()
    plain = scenarios.prepare(scenarios.load("default").with_options(stop_time=0.05)).run()
    assert seen == [(os.SCHED_OTHER, 0)] and "scheduling" not in metrics(plain)


@needs_rt
def test_the_real_time_class_is_dropped_when_the_run_stops_on_its_time_limit(monkeypatch):
    from cosim.core.errors import TimeLimitExceeded
    seen = _spy_loop(monkeypatch)
    result = scenarios.prepare(scenarios.load("default").with_options(stop_time=1.0),
                               realtime=1.0, time_limit=0.02,
                               scheduling=rtsched.Request(priority=33)).run()
    assert isinstance(result.failure, TimeLimitExceeded)
    assert seen == [(os.SCHED_FIFO, 33)]
    assert os.sched_getscheduler(0) == os.SCHED_OTHER
    assert rtsched.current()["memory_locked_kb"] == 0


@needs_rt
@pytest.mark.parametrize("exc", [KeyboardInterrupt(), RuntimeError("boom")])
def test_the_real_time_class_is_dropped_when_the_loop_raises(monkeypatch, exc):
    seen = _spy_loop(monkeypatch, raise_inside=exc)
    with pytest.raises(type(exc)):
        _prepare(scheduling=rtsched.Request(priority=22)).run()
    assert seen == [(os.SCHED_FIFO, 22)]
    assert os.sched_getscheduler(0) == os.SCHED_OTHER
    assert rtsched.current()["memory_locked_kb"] == 0


@pytest.mark.parametrize("args, match", [
    (["--realtime", "--rt-priority", "0"], r"--rt-priority 0: a real-time priority is a whole "
                                           r"number 1\.\.99 \(higher runs first\), or 'off'"),
    (["--realtime", "--rt-priority", "100"], r"--rt-priority 100: a real-time priority is a "
                                             r"whole number 1\.\.99"),
    (["--realtime", "--cpu", "BEYOND"], r"--cpu BEYOND: CPU BEYOND is not one this process "
                                        r"may run on \(CPUs here: "),
    (["--rt-priority", "50"], r"--rt-priority: only for a real-time run; add --realtime"),
    (["--cpu", "0", "--no-mlock"], r"--cpu, --no-mlock: only for a real-time run; add "
                                   r"--realtime"),
])
def test_bad_real_time_options_are_refused_in_one_line(tmp_path, args, match):
    beyond = str(max(os.sched_getaffinity(0)) + 1)      # --cpu 7 on a 2-core machine
    args = [a.replace("BEYOND", beyond) for a in args]
    run = subprocess.run(RUN + ["default", "--stop-time", "0.01", "--out", str(tmp_path)] + args,
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 2, run.stderr
    lines = run.stderr.splitlines()
    assert len(lines) == 1, run.stderr
    import re
    assert re.search(match.replace("BEYOND", beyond), lines[0]), lines[0]
    assert not (tmp_path / "metrics.json").exists()




def test_refused_real_time_scheduling_warns_once_and_the_run_goes_on(tmp_path):
    """In a child that may not have it (tests/test_rtsched.py checks that it really is
    refused there): exit 0, all rows, one warning line, metrics say what it had."""
    run = subprocess.run(unprivileged.command(*RUN, "default", "--realtime", "--stop-time", "0.2",
                                              "--no-plots", "--out", tmp_path),
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    warnings = [ln for ln in run.stderr.splitlines() if "real-time scheduling" in ln]
    assert len(warnings) == 1, run.stderr
    assert warnings[0].startswith("run.py: warning: real-time scheduling refused: mlockall (")
    assert "SCHED_FIFO priority 50 (Operation not permitted; RLIMIT_RTPRIO 0" in warnings[0]
    assert "Going on at SCHED_OTHER (normal priority), memory not locked" in warnings[0]
    for hint in ("/etc/security/limits.conf", "setcap cap_sys_nice,cap_ipc_lock+ep",
                 "or run as root"):
        assert hint in warnings[0]
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["status"] == "ok" and m["rows"] == 201
    s = m["scheduling"]
    assert (s["policy"], s["priority"], s["memory_locked_kb"]) == ("SCHED_OTHER", 0, 0)
    assert s["requested"]["policy"] == "SCHED_FIFO" and len(s["refused"]) == 2
    assert "real time x1 (SCHED_OTHER (normal priority), memory not locked" in run.stderr


@needs_rt
def test_bridge_and_peer_at_real_time_priority_give_the_in_process_trajectory(peer):
    port, proc = peer
    assert os.sched_getscheduler(proc.pid) & ~os.SCHED_RESET_ON_FORK == os.SCHED_FIFO, \
        "the peer serves at real-time priority by default"
    bridged = scenarios.prepare(scenarios.load("default").with_options(
        controller=built_fmu("UdpBridge"), stop_time=1.0,
        settings={"controller.port": port, "controller.deadline": 0.5}), realtime=1.0,
        scheduling=rtsched.Request()).run()
    inproc = scenarios.run("default", stop_time=1.0)
    assert bridged.failure is None and bridged.scheduling["policy"] == "SCHED_FIFO"
    assert bridged["controller.missed_deadlines"][-1] == 0
    np.testing.assert_array_equal(plant_columns(bridged), plant_columns(inproc))
    np.testing.assert_array_equal(bridged["controller.shoulder.U"], inproc["controller.shoulder.U"])
    assert os.sched_getscheduler(0) == os.SCHED_OTHER


def test_ctrl_c_during_the_bridge_handshake_stops_the_run_at_once(tmp_path):
    """Issue 24, case 6: Ctrl-C while the UdpBridge waits for the peer's pong (inside
    fmi2ExitInitializationMode, connect_timeout = 60 s) was ignored until the timeout, then
    the run said "no answer" (exit 2). A stand-in peer here reads the first ping (the bridge
    is then waiting), the test sends SIGINT, and from then on the stand-in answers every
    ping: a bridge that went on waiting would get its pong and step, so only a wait ended
    by the signal gives the interrupted line before the first step (no timing involved)."""
    import signal
    import socket
    from hil.bridge_fmu import exobridge_protocol as proto
    board = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    board.bind(("127.0.0.1", 0))
    board.settimeout(120.0)                   # a hang guard only
    out = tmp_path / "run"
    proc = subprocess.Popen(
        RUN + ["default", "--controller", str(built_fmu("UdpBridge")),
               "--set", f"controller.port={board.getsockname()[1]}",
               "--set", "controller.connect_timeout=60", "--no-plots", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        # a background job of a non-interactive shell inherits SIGINT ignored: Ctrl-C's
        # disposition is restored, as a terminal gives it
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        data, addr = board.recvfrom(256)
        assert proto.unpack_request(data)[0] == proto.PING
        proc.send_signal(signal.SIGINT)
        board.settimeout(0.05)
        while proc.poll() is None:            # pong every ping that still comes
            try:
                data, addr = board.recvfrom(256)
            except socket.timeout:
                continue
            if proto.unpack_request(data)[0] == proto.PING:
                board.sendto(proto.pack_reply(0, 0.0, 0.0, kind=proto.PONG), addr)
        _, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
        proc.wait()
        board.close()
    assert proc.returncode == 130, err
    assert err == (f"run.py: interrupted before the first step; 0 rows written to "
                   f"{out / 'results.csv'}\n")
    assert json.loads((out / "metrics.json").read_text())["ended"] == "interrupted"


@pytest.mark.parametrize("setting, match", [
    ("controller.port=70000", r"controller.port = 70000 is out of range: the model description "
                              r"allows \[1, 65535\] \(UDP port of the external controller\)$"),
    ("controller.port=1e10", r"controller.port = 10000000000 is out of range"),   # not wrapped
    ("controller.max_consecutive_misses=0", r"controller.max_consecutive_misses = 0 is out of "
                                            r"range: the model description allows "
                                            r"\[1, 2147483647\]"),
])
def test_bridge_parameters_out_of_range_are_refused_in_one_line(tmp_path, setting, match):
    """Issue 24, case 10 on the master's side: whole-number parameters are checked against
    the model description (and fmi2Integer's 32 bits) before any FMU is loaded."""
    import re
    run = subprocess.run(RUN + ["default", "--controller", str(built_fmu("UdpBridge")),
                                "--set", setting, "--out", str(tmp_path / "run")],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 2
    lines = run.stderr.splitlines()
    assert len(lines) == 1 and re.match(r"run\.py: error: " + match, lines[0]), run.stderr
