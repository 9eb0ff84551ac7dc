"""Stopping a batch study on a signal: Ctrl-C (SIGINT) or SIGTERM ends it at once, its
finished runs kept, with one line and exit status 130 or 143.

A study command holds :class:`Signals` while it runs (:func:`run_study`). The first SIGINT or
SIGTERM raises :class:`Stopped` (a ``KeyboardInterrupt``) in the main thread, which only
waits for the workers' results there; the executor then ends its worker processes
(:meth:`cosim.studies.executors.LocalExecutor.close`), and the command says how many runs the
study's runs table (:func:`track`) keeps (:class:`StudyStopped`). A signal that arrives
while a run's row is being written (:func:`held`) acts right after the row; a run in this
process (``--jobs 0``) is never interrupted inside an FMU: the signal acts when that run
ends. Further signals while stopping are ignored, so that the cleanup finishes.
"""
from __future__ import annotations

import signal
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Optional

from cosim.core.errors import CosimError

__all__ = ["Stopped", "StudyStopped", "Signals", "held", "check", "track", "run_study",
           "STATUS"]

#: the exit status of each signal (128 + its number)
STATUS = {"SIGINT": 130, "SIGTERM": 143}

_ACTIVE: list = []          # the Signals held now (innermost last)


class Stopped(KeyboardInterrupt):
    """A study stopped by SIGINT or SIGTERM (raised in the main thread by :class:`Signals`)."""

    def __init__(self, signal_name: str = "SIGINT"):
        super().__init__(signal_name)
        self.signal = signal_name


class StudyStopped(CosimError):
    """A stopped study with its finished runs kept: the line says how many and where."""

    def __init__(self, signal_name: str, kept: int, where: Path):
        self.signal = signal_name
        self.exit_status = STATUS.get(signal_name, 130)
        verb = "interrupted" if signal_name == "SIGINT" else f"terminated ({signal_name})"
        runs = "run is" if kept == 1 else "runs are"
        super().__init__(f"{verb}; {kept} finished {runs} kept in {where}; rerun the same "
                         "command to resume")


class Signals:
    """SIGINT and SIGTERM raise :class:`Stopped` once (outside :func:`held`); restored on
    exit."""

    def __init__(self):
        self.caught: Optional[str] = None
        self.table = None                 # the study's runs table (track)
        self._held = 0
        self._old = {}

    def __enter__(self) -> "Signals":
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._old[sig] = signal.signal(sig, self._handler)
        _ACTIVE.append(self)
        return self

    def _handler(self, signum, frame):
        if self.caught is not None:
            return                        # already stopping: let the cleanup finish
        self.caught = signal.Signals(signum).name
        if not self._held:
            raise Stopped(self.caught)

    def __exit__(self, *exc):
        _ACTIVE.remove(self)
        for sig, old in self._old.items():
            signal.signal(sig, old)
        return False


@contextmanager
def held(raise_after: bool = True):
    """A block a signal does not interrupt (a row being written, a run in this process); the
    signal acts at its end (``raise_after``) or at the next :func:`check`."""
    active = _ACTIVE[-1] if _ACTIVE else None
    if active is None:
        yield
        return
    active._held += 1
    try:
        yield
    finally:
        active._held -= 1
    if raise_after:
        check()


def check() -> None:
    """Raise :class:`Stopped` if a signal arrived while held."""
    active = _ACTIVE[-1] if _ACTIVE else None
    if active is not None and active.caught is not None and not active._held:
        raise Stopped(active.caught)


def track(table) -> None:
    """Name the runs table of the study now running (its ``kept`` and ``path`` make the
    line of a stop); nothing without :class:`Signals`."""
    if _ACTIVE:
        _ACTIVE[-1].table = table


def run_study(prog: str, body: Callable[[Callable[[str], None]], str]) -> int:
    """A study command: ``body(say)`` under :class:`Signals` returns its last line (printed,
    exit 0); ``say`` prints a line on stderr. A stop is its line and 130/143; a
    :class:`CosimError` propagates (the caller's one line)."""
    def say(line: str) -> None:
        print(f"{prog}: {line}", file=sys.stderr, flush=True)

    with Signals() as signals:
        try:
            line = body(say)
        except KeyboardInterrupt as err:
            sig = getattr(err, "signal", "SIGINT")
            if signals.table is None:
                say(f"{'interrupted' if sig == 'SIGINT' else f'terminated ({sig})'} before "
                    "the first run; nothing written")
                return STATUS.get(sig, 130)
            stop = StudyStopped(sig, signals.table.kept, signals.table.path)
            say(str(stop))
            return stop.exit_status
    print(line, flush=True)
    return 0
