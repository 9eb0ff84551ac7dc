"""Run a command without the privilege real-time scheduling needs, even as root:

    python tests/unprivileged.py PROGRAM [ARG ...]

Root ignores RLIMIT_RTPRIO, so CAP_SYS_NICE and CAP_IPC_LOCK are first taken out of the
capability bounding set (what an exec'd root process may have; PR_CAPBSET_DROP, refused and
not needed when not root), then RLIMIT_RTPRIO is set to 0 and RLIMIT_MEMLOCK to 1 MiB, and the
program is exec'd. ``tests/test_rtsched.py`` checks that SCHED_FIFO and mlockall really are
refused there.
"""
import ctypes
import os
import resource
import sys
from pathlib import Path

PR_CAPBSET_DROP, CAP_IPC_LOCK, CAP_SYS_NICE = 24, 14, 23


def command(*args) -> list:
    """``[python, this file, *args]``: e.g. ``command(sys.executable, "-c", code)``."""
    return [sys.executable, str(Path(__file__).resolve())] + [str(a) for a in args]


def drop() -> None:
    libc = ctypes.CDLL(None, use_errno=True)
    for cap in (CAP_SYS_NICE, CAP_IPC_LOCK):
        libc.prctl(PR_CAPBSET_DROP, cap, 0, 0, 0)
    resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))
    resource.setrlimit(resource.RLIMIT_MEMLOCK, (1 << 20, 1 << 20))


if __name__ == "__main__":
    drop()
    os.execv(sys.argv[1], sys.argv[1:])
