"""A Ctrl-C while a command starts: one line and exit status 130, never a traceback.

Importing numpy, FMPy, matplotlib takes a second or more, before any command's own handling
of Ctrl-C exists; an interrupt then was a ``KeyboardInterrupt`` traceback from somewhere in
an import (once numpy's "Importing the numpy C-extensions failed", which reads like a broken
install). Every command line (``cosim/run.py``, ``sweep.py``, ``tune.py``, ``exo-cosim``,
``hil/peer.py``, ``tools/*.py``) starts with::

    from cosim import startup
    startup.guard(__name__, "run.py")      # before the heavy imports
    ...
    if __name__ == "__main__":
        sys.exit(startup.run(main))

From :func:`guard` until :func:`run` calls ``main``, SIGINT writes
``run.py: interrupted while starting; nothing done`` and ends the process with status 130
(nothing has been written yet, so there is nothing to keep); :func:`run` then restores
Python's handler and turns a ``KeyboardInterrupt`` that ``main`` lets escape into one line
and 130 as well. Only in the main thread, and only where SIGINT has Python's default handler
(a background job of a non-interactive shell ignores SIGINT, and keeps ignoring it).

Tests stop a command at a chosen moment of its start: with ``EXO_COSIM_STARTUP_FIFO`` set to
a named pipe, :func:`guard` reads it to its end before returning (the start-up waits there).
"""
from __future__ import annotations

import os
import signal
import sys
import threading

__all__ = ["guard", "run", "starting"]

#: test hook: a FIFO that guard() reads before the command imports the rest
FIFO_ENV = "EXO_COSIM_STARTUP_FIFO"

_prog = None


def _on_sigint(signum, frame):
    os.write(2, f"{_prog}: interrupted while starting; nothing done\n".encode())
    os._exit(130)


def _installable() -> bool:
    return (threading.current_thread() is threading.main_thread()
            and signal.getsignal(signal.SIGINT) is signal.default_int_handler)


def guard(name: str, prog: str) -> None:
    """When ``name`` is ``"__main__"`` (the script is run, not imported): a Ctrl-C from now
    until :func:`run` is ``prog``'s one line and exit status 130."""
    global _prog
    if name != "__main__":
        return
    _prog = prog
    if _installable():
        signal.signal(signal.SIGINT, _on_sigint)
    fifo = os.environ.get(FIFO_ENV)
    if fifo:
        _wait_for(fifo)


def _wait_for(fifo: str) -> None:
    """Until the writer of ``fifo`` closes it. In short waits: a SIGINT that came just
    before a wait began interrupts nothing, and its handler runs between two waits."""
    import select
    fd = os.open(fifo, os.O_RDONLY)
    try:
        while True:
            if select.select([fd], [], [], 0.05)[0] and not os.read(fd, 4096):
                return
    finally:
        os.close(fd)


def _restore() -> None:
    if (threading.current_thread() is threading.main_thread()
            and signal.getsignal(signal.SIGINT) is _on_sigint):
        signal.signal(signal.SIGINT, signal.default_int_handler)


def run(main, *args) -> int:
    """``main(*args)`` with Python's Ctrl-C handling back; a ``KeyboardInterrupt`` it lets
    escape is one line and 130."""
    _restore()
    try:
        return main(*args)
    except KeyboardInterrupt:
        print(f"{_prog or os.path.basename(sys.argv[0])}: interrupted", file=sys.stderr)
        return 130


class starting:
    """``with starting(prog):`` the same as :func:`guard` for the block (``exo-cosim``
    importing its subcommand), Python's handler restored after it."""

    def __init__(self, prog: str):
        self.prog = prog

    def __enter__(self):
        guard("__main__", self.prog)
        return self

    def __exit__(self, *exc):
        _restore()
        return False
