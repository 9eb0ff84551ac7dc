"""Real-time scheduling for the paced loops: the master's ``--realtime`` stepping and the board
stand-in (``hil/peer.py``).

What a paced loop asks the kernel for (:class:`Request`), held only while it runs
(:class:`Hold`, a context manager):

* a real-time class for the calling thread: ``SCHED_FIFO`` (or ``SCHED_RR``) at a priority
  1..99 (default :data:`DEFAULT_PRIORITY`), with ``SCHED_RESET_ON_FORK`` so that nothing the
  loop starts inherits it;
* ``mlockall(MCL_CURRENT | MCL_FUTURE)`` (through ctypes), so that no page of the process is
  paged out or faulted in from disk while it steps;
* optionally a CPU set (``sched_setaffinity``), e.g. a core isolated with ``isolcpus=``.

Where the process may not have them (no ``CAP_SYS_NICE`` / ``CAP_IPC_LOCK``, an
``RLIMIT_RTPRIO`` of 0, a small ``RLIMIT_MEMLOCK``), the loop goes on at normal priority and
:class:`Hold` says so in **one** warning line: what was refused and how to allow it. It never
raises for a refusal. What was really obtained is read back from the kernel
(``sched_getscheduler``, ``sched_getparam``, ``sched_getaffinity``, ``VmLck`` of
``/proc/self/status``) and returned as a dict for ``metrics.json``.

Safety: the previous policy, priority, CPU set and memory lock are restored when the ``with``
block ends, on every path (return, exception, ``KeyboardInterrupt``). The kernel's real-time
throttling (``/proc/sys/kernel/sched_rt_runtime_us``) is never touched: a real-time loop that
ran away still leaves the other tasks 5 % of each CPU.

:class:`OverrunWatch` reports a run that overruns persistently (by default 10 % of the frames
within one second) once, while it runs.
"""
from __future__ import annotations

import collections
import ctypes
import ctypes.util
import os
import resource
import sys
from dataclasses import dataclass
from typing import Callable, Dict, Iterable, Optional, Tuple

from .errors import ConfigurationError

__all__ = ["Request", "OFF", "DEFAULT_PRIORITY", "POLICIES", "Hold", "parse_priority",
           "parse_cpus", "format_cpus", "current", "OverrunWatch", "describe"]

#: the priority ``--realtime`` asks for: the middle of 1..99, above every normal task, equal to
#: the kernel's threaded interrupt handlers (which then still run whenever the loop waits)
DEFAULT_PRIORITY = 50
POLICIES = {"fifo": os.SCHED_FIFO, "rr": os.SCHED_RR}
_NAMES = {os.SCHED_OTHER: "SCHED_OTHER", os.SCHED_FIFO: "SCHED_FIFO", os.SCHED_RR: "SCHED_RR",
          os.SCHED_BATCH: "SCHED_BATCH", os.SCHED_IDLE: "SCHED_IDLE"}
_RESET_ON_FORK = getattr(os, "SCHED_RESET_ON_FORK", 0x40000000)
MCL_CURRENT, MCL_FUTURE = 1, 2


@dataclass(frozen=True)
class Request:
    """What a paced loop asks for. ``priority`` None: no real-time class (and no memory lock)."""

    priority: Optional[int] = DEFAULT_PRIORITY
    policy: str = "fifo"
    cpus: Optional[Tuple[int, ...]] = None
    lock_memory: bool = True

    def __post_init__(self):
        if self.priority is not None:
            _check_priority(self.priority, f"priority {self.priority!r}")
        if self.policy not in POLICIES:
            raise ConfigurationError(f"real-time policy {self.policy!r}: expected one of "
                                     f"{', '.join(POLICIES)}")
        if self.cpus is not None:
            object.__setattr__(self, "cpus", tuple(sorted(set(self.cpus))))
            _check_cpus(self.cpus, f"CPU set {format_cpus(self.cpus)}")

    def describe(self) -> Dict[str, object]:
        return dict(policy=_NAMES[POLICIES[self.policy]] if self.priority else "off",
                    priority=self.priority,
                    cpus=list(self.cpus) if self.cpus else None,
                    lock_memory=bool(self.lock_memory and self.priority))


#: no real-time class, no memory lock, no CPU set: the run's scheduling is only recorded
OFF = Request(priority=None, lock_memory=False)


def _check_priority(p, what):
    lo, hi = os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)
    if isinstance(p, bool) or not isinstance(p, int) or not lo <= p <= hi:
        raise ConfigurationError(f"{what}: a real-time priority is a whole number {lo}..{hi} "
                                 f"(higher runs first), or 'off'")


def _check_cpus(cpus, what):
    allowed = os.sched_getaffinity(0)
    bad = [c for c in cpus if c not in allowed]
    if not cpus or bad:
        why = f"CPU {format_cpus(bad)} is not one this process may run on" if bad else \
            "no CPU given"
        raise ConfigurationError(f"{what}: {why} (CPUs here: {format_cpus(allowed)})")


def parse_priority(text: str, option: str = "--rt-priority") -> Optional[int]:
    """``"off"`` -> None; ``"1"`` .. ``"99"`` -> int; anything else: ConfigurationError."""
    text = str(text).strip()
    if text.lower() == "off":
        return None
    try:
        p = int(text)
    except ValueError:
        p = text
    _check_priority(p, f"{option} {text}")
    return p


#: more CPUs than any machine this runs on has (Linux's default CPU_SETSIZE)
MAX_CPUS = 1024


def parse_cpus(text: str, option: str = "--cpu") -> Tuple[int, ...]:
    """``"1"``, ``"0,1"`` or ``"0-1"`` -> the CPU numbers, each one this process may run on."""
    cpus = set()
    try:
        for part in str(text).split(","):
            a, sep, b = part.strip().partition("-")
            lo, hi = int(a), int(b) if sep else int(a)
            if lo < 0 or hi < lo:
                raise ValueError
            if hi - lo >= MAX_CPUS:       # 0-99999999999: not a set of 10^11 numbers
                raise OverflowError
            cpus.update(range(lo, hi + 1))
    except OverflowError:
        raise ConfigurationError(f"{option} {text}: a range of more than {MAX_CPUS} CPUs (CPUs "
                                 f"here: {format_cpus(os.sched_getaffinity(0))})") from None
    except ValueError:
        raise ConfigurationError(f"{option} {text}: expected a CPU number, a list or a range "
                                 f"(e.g. 1, 0,1 or 0-1; CPUs here: "
                                 f"{format_cpus(os.sched_getaffinity(0))})") from None
    _check_cpus(sorted(cpus), f"{option} {text}")
    return tuple(sorted(cpus))


def format_cpus(cpus: Iterable[int]) -> str:
    """``[0, 1, 2, 5]`` -> ``"0-2,5"``."""
    cpus = sorted(set(cpus))
    parts, i = [], 0
    while i < len(cpus):
        j = i
        while j + 1 < len(cpus) and cpus[j + 1] == cpus[j] + 1:
            j += 1
        parts.append(str(cpus[i]) if i == j else f"{cpus[i]}-{cpus[j]}")
        i = j + 1
    return ",".join(parts)


def _locked_kb() -> int:
    """``VmLck`` of this process [kB] (0 where /proc is not there)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmLck:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return 0


def current() -> Dict[str, object]:
    """The calling thread's scheduling as the kernel reports it."""
    policy = os.sched_getscheduler(0) & ~_RESET_ON_FORK
    return dict(policy=_NAMES.get(policy, str(policy)),
                priority=os.sched_getparam(0).sched_priority,
                cpus=sorted(os.sched_getaffinity(0)),
                memory_locked_kb=_locked_kb())


def describe(obtained: Dict[str, object]) -> str:
    """``SCHED_FIFO 50, memory locked, CPUs 0-1`` for a status line."""
    pol = obtained["policy"]
    text = f"{pol} {obtained['priority']}" if obtained["priority"] else f"{pol} (normal priority)"
    text += ", memory locked" if obtained["memory_locked_kb"] else ", memory not locked"
    return text + f", CPUs {format_cpus(obtained['cpus'])}"


CAP_IPC_LOCK, CAP_SYS_NICE = 14, 23


def _has_cap(cap: int) -> bool:
    """Whether the capability is in this thread's effective set (/proc/self/status)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("CapEff:"):
                    return bool(int(line.split()[1], 16) >> cap & 1)
    except OSError:
        pass
    return False


def _why(cap: int, name: str, limit: str) -> str:
    if _has_cap(cap):   # e.g. a cgroup (v1) without real-time runtime, a container's policy
        return f"{limit}, although {name} is held"
    return f"{limit}, no {name}"


def _libc():
    lib = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    lib.mlockall.argtypes = [ctypes.c_int]
    lib.munlockall.argtypes = []
    return lib


def _limit(res, unit=1) -> str:
    soft = resource.getrlimit(res)[0]
    if soft == resource.RLIM_INFINITY:
        return "unlimited"
    return f"{soft // unit}" + (" MiB" if unit > 1 else "")


def how_to_allow() -> str:
    python = os.path.realpath(sys.executable)
    return ("to allow it, give your user rtprio and memlock limits in "
            "/etc/security/limits.conf (e.g. '@realtime - rtprio 95' and '@realtime - memlock "
            "unlimited', then log in again), or 'sudo setcap cap_sys_nice,cap_ipc_lock+ep "
            f"{python}', or run as root")


class Hold:
    """``with Hold(request, warn) as obtained:`` -- the request applied to the calling thread
    for the block's duration, everything restored after it.

    ``warn(line)`` is called once when part of the request is refused (default: print it on
    stderr prefixed ``prefix: warning:``). ``obtained`` is :func:`current` read back after the
    request, with ``requested`` and ``refused`` (a list of what the kernel refused).
    """

    def __init__(self, request: Request = OFF, warn: Optional[Callable[[str], None]] = None,
                 prefix: str = "cosim"):
        if not isinstance(request, Request):
            raise ConfigurationError(f"scheduling must be a cosim.core.rtsched.Request, got "
                                     f"{type(request).__name__}")
        self.request = request
        self.warn = warn if warn is not None else (
            lambda line: print(f"{prefix}: warning: {line}", file=sys.stderr, flush=True))
        self.obtained: Optional[Dict[str, object]] = None
        self._undo = []

    def __enter__(self) -> Dict[str, object]:
        try:
            return self.acquire()
        except BaseException:
            self.release()
            raise

    def __exit__(self, *exc) -> None:
        self.release()

    def acquire(self) -> Dict[str, object]:
        req = self.request
        refused = []
        if req.cpus:
            saved = os.sched_getaffinity(0)
            try:
                os.sched_setaffinity(0, req.cpus)
                self._undo.append(lambda: os.sched_setaffinity(0, saved))
            except OSError as err:
                refused.append(f"CPU set {format_cpus(req.cpus)} ({err.strerror})")
        if req.priority is not None and req.lock_memory:
            if _locked_kb() == 0:          # already locked by our caller: leave it to them
                libc = _libc()
                # at normal priority: MCL_CURRENT faults every mapped page in
                if libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0:
                    self._undo.append(libc.munlockall)
                else:
                    e = ctypes.get_errno()
                    limit = f"RLIMIT_MEMLOCK {_limit(resource.RLIMIT_MEMLOCK, 1 << 20)}"
                    refused.append(f"mlockall ({os.strerror(e)}; "
                                   f"{_why(CAP_IPC_LOCK, 'CAP_IPC_LOCK', limit)})")
        if req.priority is not None:
            policy = os.sched_getscheduler(0)
            param = os.sched_getparam(0)
            try:
                os.sched_setscheduler(0, POLICIES[req.policy] | _RESET_ON_FORK,
                                      os.sched_param(req.priority))
                self._undo.append(lambda: _set_policy(policy, param))
            except OSError as err:
                limit = f"RLIMIT_RTPRIO {_limit(resource.RLIMIT_RTPRIO)}"
                refused.append(f"{_NAMES[POLICIES[req.policy]]} priority {req.priority} "
                               f"({err.strerror}; {_why(CAP_SYS_NICE, 'CAP_SYS_NICE', limit)})")
        self.obtained = dict(current(), requested=req.describe(), refused=refused)
        if refused:
            self.warn(f"real-time scheduling refused: {'; '.join(refused)}. Going on at "
                      f"{describe(self.obtained)}; {how_to_allow()}")
        return self.obtained

    def release(self) -> None:
        """Undo in reverse order: the real-time class first, then the lock, the CPU set."""
        while self._undo:
            undo = self._undo.pop()
            try:
                undo()
            except OSError:
                pass


def _set_policy(policy, param):
    try:
        os.sched_setscheduler(0, policy, param)
    except OSError:                  # never stay real-time: at least back to normal
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


class OverrunWatch:
    """``on_overrun(k, t, over_s, frame_s)`` that calls ``report(line)`` once when at least
    ``fraction`` of the frames within ``window_s`` of wall time overran."""

    def __init__(self, report: Callable[[str], None], window_s: float = 1.0,
                 fraction: float = 0.1):
        self.report, self.window_s, self.fraction = report, window_s, fraction
        self._ks = collections.deque()
        self.reported = False

    def __call__(self, k: int, t: float, over_s: float, frame_s: float) -> None:
        if self.reported:
            return
        w = max(1, round(self.window_s / frame_s))
        ks = self._ks
        ks.append(k)
        while ks[0] <= k - w:
            ks.popleft()
        if len(ks) >= self.fraction * w:
            self.reported = True
            self.report(f"persistent overruns: {len(ks)} of the {w} frames up to t = {t:.6g} s "
                        f"({self.window_s:g} s of wall time) overran their "
                        f"{frame_s * 1e3:g} ms frame; this machine does not keep real time for "
                        "this run (real-time priority refused or off, or the cores busy: see "
                        "README, 'Hardware in the loop')")
