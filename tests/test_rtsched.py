"""Real-time scheduling of the paced loops (cosim/core/rtsched.py; the pacer itself:
tests/test_pacer.py).

Tier 1: option parsing, the persistent-overrun watch (no wall-clock windows anywhere), the
scheduling requested and dropped as the kernel reports it
(``os.sched_getscheduler``), and the refusal path in a child process that really may not
have real-time scheduling (no CAP_SYS_NICE / CAP_IPC_LOCK, RLIMIT_RTPRIO 0).
"""
import os
import subprocess
import sys
import textwrap

import pytest

import fmi_helpers
import unprivileged
from conftest import ROOT
from cosim.core import rtsched
from cosim.core.errors import ConfigurationError

RESET = os.SCHED_RESET_ON_FORK


def policy():
    return os.sched_getscheduler(0) & ~RESET


needs_rt = fmi_helpers.needs_rt()


# ------------------------------------------------------------------ options
@pytest.mark.parametrize("text, value", [("off", None), ("OFF", None), ("1", 1), ("50", 50),
                                         ("99", 99)])
def test_a_priority_is_1_to_99_or_off(text, value):
    assert rtsched.parse_priority(text) == value


@pytest.mark.parametrize("text", ["0", "100", "-5", "fifty", "5.5", ""])
def test_a_bad_priority_is_refused_saying_what_is_allowed(text):
    with pytest.raises(ConfigurationError, match=rf"^--rt-priority {text}: a real-time "
                                                 r"priority is a whole number 1\.\.99 "
                                                 r"\(higher runs first\), or 'off'$"):
        rtsched.parse_priority(text)


def test_cpu_sets_are_parsed_and_checked_against_the_cpus_this_process_may_use():
    mine = sorted(os.sched_getaffinity(0))
    assert rtsched.parse_cpus(str(mine[0])) == (mine[0],)
    assert rtsched.parse_cpus(",".join(map(str, mine))) == tuple(mine)
    beyond = max(mine) + 5
    here = rtsched.format_cpus(mine)
    with pytest.raises(ConfigurationError, match=rf"^--cpu {beyond}: CPU {beyond} is not one "
                                                 rf"this process may run on \(CPUs here: "
                                                 rf"{here}\)$"):
        rtsched.parse_cpus(str(beyond))
    with pytest.raises(ConfigurationError, match=r"^--cpu one: expected a CPU number, a list "
                                                 r"or a range"):
        rtsched.parse_cpus("one")
    with pytest.raises(ConfigurationError, match=r"expected a CPU number"):
        rtsched.parse_cpus("3-1")
    with pytest.raises(ConfigurationError, match=rf"^--cpu 0-99999999999: a range of more than "
                                                 rf"1024 CPUs \(CPUs here: {here}\)$"):
        rtsched.parse_cpus("0-99999999999")      # issue 24: not a set of 10^11 numbers


def test_cpu_lists_are_formatted_as_ranges():
    assert rtsched.format_cpus([5, 0, 1, 2]) == "0-2,5"
    assert rtsched.format_cpus([1]) == "1"
    assert rtsched.format_cpus([0, 2, 3]) == "0,2-3"


def test_a_request_checks_its_fields():
    with pytest.raises(ConfigurationError, match=r"real-time policy 'deadline': expected one "
                                                 r"of fifo, rr"):
        rtsched.Request(policy="deadline")
    with pytest.raises(ConfigurationError, match=r"priority 0: a real-time priority is"):
        rtsched.Request(priority=0)
    assert rtsched.OFF.describe() == dict(policy="off", priority=None, cpus=None,
                                          lock_memory=False)
    mine = tuple(sorted(os.sched_getaffinity(0)))
    assert rtsched.Request(cpus=mine[::-1] + mine).cpus == mine       # sorted, once each


# ------------------------------------------------------------------ persistent overruns
def test_persistent_overruns_are_reported_once_at_ten_percent_of_a_second():
    lines = []
    watch = rtsched.OverrunWatch(lines.append)          # 1 ms frames: 1000 in a second
    for k in range(0, 5000, 20):                        # 5 % of the frames, for 5 s: quiet
        watch(k, k * 1e-3, 1e-4, 1e-3)
    assert lines == []
    watch = rtsched.OverrunWatch(lines.append)
    ks = list(range(10000, 11000, 10))                  # 10 %: the 100th overrun in 1 s
    for k in ks[:99]:
        watch(k, k * 1e-3, 1e-4, 1e-3)
    assert lines == []
    watch(ks[99], ks[99] * 1e-3, 1e-4, 1e-3)
    assert lines == [f"persistent overruns: 100 of the 1000 frames up to t = {ks[99] * 1e-3:.6g}"
                     " s (1 s of wall time) overran their 1 ms frame; this machine does not keep"
                     " real time for this run (real-time priority refused or off, or the cores "
                     "busy: see README, 'Hardware in the loop')"]
    for k in range(11000, 13000):                       # every frame now: still one line
        watch(k, k * 1e-3, 1e-4, 1e-3)
    assert len(lines) == 1


def test_old_overruns_leave_the_window():
    lines = []
    watch = rtsched.OverrunWatch(lines.append, window_s=0.1)     # 100 frames of 1 ms
    for k in range(0, 1000, 12):                        # 8-9 in every 100 frames: < 10 %
        watch(k, k * 1e-3, 1e-4, 1e-3)
    assert lines == []


# ------------------------------------------------------------------ requested and dropped
@needs_rt
def test_the_real_time_class_is_held_inside_the_block_and_dropped_after():
    assert policy() == os.SCHED_OTHER
    warnings = []
    cpu = max(os.sched_getaffinity(0))
    before = os.sched_getaffinity(0)
    with rtsched.Hold(rtsched.Request(priority=37, cpus=(cpu,)), warnings.append) as got:
        assert policy() == os.SCHED_FIFO
        assert os.sched_getscheduler(0) & RESET, "children must not inherit the class"
        assert os.sched_getparam(0).sched_priority == 37
        assert os.sched_getaffinity(0) == {cpu}
        assert rtsched.current()["memory_locked_kb"] > 0
    assert got["policy"] == "SCHED_FIFO" and got["priority"] == 37 and got["cpus"] == [cpu]
    assert got["memory_locked_kb"] > 0 and got["refused"] == []
    assert got["requested"] == dict(policy="SCHED_FIFO", priority=37, cpus=[cpu],
                                    lock_memory=True)
    assert warnings == []
    assert policy() == os.SCHED_OTHER and os.sched_getparam(0).sched_priority == 0
    assert os.sched_getaffinity(0) == before
    assert rtsched.current()["memory_locked_kb"] == 0


@needs_rt
@pytest.mark.parametrize("exc", [RuntimeError, KeyboardInterrupt])
def test_the_real_time_class_is_dropped_when_the_block_raises(exc):
    with pytest.raises(exc):
        with rtsched.Hold(rtsched.Request(policy="rr", priority=12)):
            assert policy() == os.SCHED_RR
            raise exc("stop")
    assert policy() == os.SCHED_OTHER
    assert rtsched.current()["memory_locked_kb"] == 0


def test_off_changes_nothing_and_says_nothing():
    warnings = []
    with rtsched.Hold(rtsched.OFF, warnings.append) as got:
        assert policy() == os.SCHED_OTHER
    assert got["policy"] == "SCHED_OTHER" and got["refused"] == [] and warnings == []
    assert got["memory_locked_kb"] == 0


# ------------------------------------------------------------------ the refusal path
def test_the_child_really_may_not_have_real_time_scheduling():
    """The refusal tests (here, test_hil_master, test_hil_bridge) run in such a child:
    check that it is really refused there."""
    probe = textwrap.dedent("""
        import ctypes, os
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
            print("fifo granted")
        except PermissionError:
            print("fifo refused")
        libc = ctypes.CDLL(None, use_errno=True)
        print("mlockall refused" if libc.mlockall(3) else "mlockall granted")
    """)
    out = subprocess.run(unprivileged.command(sys.executable, "-c", probe),
                         capture_output=True, text=True, timeout=30)
    assert out.stdout.split("\n")[:2] == ["fifo refused", "mlockall refused"], out


def test_refused_in_the_child_the_hold_warns_once_and_records_normal_priority():
    code = textwrap.dedent(f"""
        import json, sys
        sys.path.insert(0, {str(ROOT)!r})
        from cosim.core import rtsched
        with rtsched.Hold(rtsched.Request(priority=50), prefix="child") as got:
            pass
        print(json.dumps(got))
    """)
    out = subprocess.run(unprivileged.command(sys.executable, "-c", code),
                         capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stderr
    import json
    got = json.loads(out.stdout)
    assert got["policy"] == "SCHED_OTHER" and got["priority"] == 0
    assert got["memory_locked_kb"] == 0
    assert [r.split(" (")[0] for r in got["refused"]] == ["mlockall", "SCHED_FIFO priority 50"]
    lines = out.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("child: warning: real-time scheduling "
                                                   "refused: mlockall (")
    for hint in ("RLIMIT_RTPRIO 0", "RLIMIT_MEMLOCK 1 MiB", "/etc/security/limits.conf",
                 "setcap cap_sys_nice,cap_ipc_lock+ep", "or run as root",
                 "Going on at SCHED_OTHER (normal priority), memory not locked"):
        assert hint in lines[0], lines[0]



def test_run_py_warns_of_the_first_overruns_and_once_of_persistent_ones(capsys):
    from cosim.cli import run as cli
    warn = cli._OverrunWarnings()
    for k in range(2000):                      # every frame of 2 s overran
        warn(k, k * 1e-3, 2e-4, 1e-3)
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == cli._OverrunWarnings.LINES + 1
    assert lines[0] == "run.py: warning: step 0 (t = 0 s) overran its 1 ms frame by 0.200 ms"
    assert lines[4].endswith("; further overruns are only counted")
    assert lines[5].startswith("run.py: warning: persistent overruns: 100 of the 1000 frames up "
                               "to t = 0.099 s (1 s of wall time) overran their 1 ms frame")
