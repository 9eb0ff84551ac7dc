"""Leave a process that has loaded pythonfmu FMUs without running C-level exit handlers.

pythonfmu 0.7's library writes to freed memory when the process exits with the library still
loaded: its static ``std::shared_ptr<PyState>`` is destroyed by the exit handlers
(``__cxa_atexit``) before the library's ``__attribute__((destructor))`` assigns ``nullptr``
to it (valgrind: invalid read in ``finalizePythonInterpreter``). Unloading the library first
would avoid it, but the first pythonfmu library of a process cannot be unloaded (its C++
runtime exports ``STB_GNU_UNIQUE`` symbols, which make glibc mark it NODELETE). Depending on
the heap, glibc then aborts the exit ("corrupted double-linked list", status -6) after all
results were written.

:func:`exit` runs the Python-level clean-up (``atexit`` handlers: temporary folders), flushes
the standard streams and ends the process with ``os._exit``, which keeps the exit status.
"""
from __future__ import annotations

import atexit
import os
import sys

__all__ = ["exit", "at_worker_exit"]


def exit(status: int) -> None:      # noqa: A001 - the point is to replace sys.exit
    try:
        atexit._run_exitfuncs()
    finally:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except Exception:       # noqa: BLE001 - a closed pipe must not change the status
                pass
        os._exit(int(status))


def _last_handler() -> None:
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except Exception:           # noqa: BLE001
            pass
    os._exit(0)


def at_worker_exit() -> None:
    """For pool workers (``ProcessPoolExecutor(initializer=...)``): registered first, the
    handler runs last of the atexit handlers and ends the worker with ``os._exit(0)``."""
    atexit.register(_last_handler)
