"""One run per output folder, and a folder that says a run is in it.

* :func:`lock`: an exclusive ``fcntl.flock`` on ``DIR/.cosim.lock``, taken when a command
  opens its output folder (:func:`check_out`: ``run``, ``paper``, ``faults``,
  ``paper --sensitivity``, sweeps and tunings) and held until the command ends
  (:func:`session`) or the process dies: the kernel drops a dead process's lock, so a lock
  is never stale. The file keeps the holder's pid and command line, which a refused second
  command names. The file itself stays (removing it would let two processes lock two files
  of the same name).
* :func:`mark_running`: before the first step a run replaces ``metrics.json`` by
  ``{"ended": "running", ...}`` and removes an earlier ``plots.png``, so a run killed with
  SIGKILL never leaves an earlier run's summary beside its rows. The marker is padded with
  spaces (still JSON) to :data:`MARKER_BYTES`: space the final ``metrics.json`` can be
  written into when the disk is full (``cosim.core.output.write_metrics``).
* :func:`default_root`, :func:`fresh`: without ``--out`` a command writes under ``out/`` of
  the current folder, and a single run that would land in a folder holding an earlier run
  takes the next free ``NAME-2``, ``NAME-3``, ... instead (said on stderr).
"""
from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import shlex
import sys
import threading
import time
from pathlib import Path

from .errors import ConfigurationError

__all__ = ["LOCK_NAME", "FolderBusy", "lock", "release", "session", "mark_running",
           "MARKER_BYTES", "out_option", "check_out", "default_root", "holds_run", "fresh"]

LOCK_NAME = ".cosim.lock"
#: the size of the running marker: room for the final metrics.json on a full disk
MARKER_BYTES = 16384

_held: dict = {}                  # realpath -> [fd, depth]
_guard = threading.Lock()


class FolderBusy(ConfigurationError):
    """Another process holds the output folder's lock (exit status 2)."""


def _command(most: int = 300) -> str:
    """This process's command line, on one line, at most ``most`` characters."""
    text = " ".join(shlex.join(getattr(sys, "orig_argv", None) or
                               [sys.executable] + sys.argv).split())
    return text if len(text) <= most else text[:most - 3] + "..."


def _holder(fd: int) -> str:
    try:
        text = os.pread(fd, 4096, 0).decode("utf-8", "replace").strip()
    except OSError:
        text = ""
    pid, _, command = text.partition("\n")
    command = " ".join(command.split())
    if not pid:
        return "another run (it has just started)"
    return f"another run (pid {pid}: {command})" if command else f"another run (pid {pid})"


def lock(folder, option: str = "--out") -> Path:
    """Take the lock of ``folder`` (an existing folder) for this process, or refuse with
    :class:`FolderBusy` naming the holder. Re-entrant within the process."""
    folder = Path(folder)
    key = os.path.realpath(folder)
    with _guard:
        if key in _held:
            _held[key][1] += 1
            return folder
        try:
            fd = os.open(folder / LOCK_NAME, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except OSError as err:
            raise ConfigurationError(f"{option} {folder}: cannot create its lock file "
                                     f"{LOCK_NAME} ({err.strerror}); give another folder"
                                     ) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            who = _holder(fd) if err.errno in (errno.EWOULDBLOCK, errno.EAGAIN) else None
            os.close(fd)
            if who is None:
                raise ConfigurationError(f"{option} {folder}: cannot lock {LOCK_NAME} "
                                         f"({err.strerror}); give another folder") from None
            raise FolderBusy(f"{option} {folder}: {who} is writing into this folder; wait "
                             f"for it to end or give another {option}") from None
        try:                      # who holds it; a full disk leaves it empty, still locked
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n{_command()}\n".encode(), 0)
        except OSError:
            pass
        _held[key] = [fd, 1]
    return folder


def release(folder, force: bool = False) -> None:
    """Release this process's lock of ``folder`` (the last of its re-entrant holds, or all
    with ``force``)."""
    key = os.path.realpath(folder)
    with _guard:
        entry = _held.get(key)
        if entry is None:
            return
        entry[1] -= 1
        if entry[1] > 0 and not force:
            return
        del _held[key]
        fd = entry[0]
    try:                          # LOCK_UN releases it even if a child shares the descriptor
        fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


def held() -> list:
    """The folders this process holds (real paths)."""
    with _guard:
        return sorted(_held)


@contextlib.contextmanager
def session():
    """Release, on every way out, the locks taken inside the block (a command's body)."""
    before = set(held())
    try:
        yield
    finally:
        for key in set(held()) - before:
            release(key, force=True)


def mark_running(folder, results_file, remove=("plots.png",)) -> Path:
    """Replace ``folder/metrics.json`` by the running marker and remove the earlier run's
    ``remove`` files, before the first step. Raises OSError when the folder cannot take it
    (a full disk): the earlier metrics.json is removed all the same."""
    folder = Path(folder)
    path = folder / "metrics.json"
    for name in ("metrics.json",) + tuple(remove):
        with contextlib.suppress(FileNotFoundError):
            (folder / name).unlink()
    text = json.dumps(dict(status="running", ended="running", pid=os.getpid(),
                           command=_command(), results_file=str(results_file),
                           started=time.strftime("%Y-%m-%dT%H:%M:%S%z")), indent=2)
    data = (text + "\n").encode()
    data += b" " * max(0, MARKER_BYTES - len(data) - 1) + b"\n"
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
    return path


def out_option(value, default, option: str = "--out") -> Path:
    """The folder an ``--out`` option names, ``default`` when it is not given; an empty
    one (``--out ""``: an unset shell variable) is refused, not taken as the default."""
    if value is None:
        return Path(default)
    if not str(value).strip():
        raise ConfigurationError(f"{option} {str(value)!r}: an empty folder name (an unset "
                                 f"shell variable?); give a folder, or leave {option} out to "
                                 f"write into {default}")
    return Path(value)


#: the files that say a folder holds a run's results
RUN_FILES = ("metrics.json", "results.csv", "results.parquet")


def check_out(out: Path, names=()) -> Path:
    """Create the output folder ``out`` (and its parents) now, before any step; refuse a
    path that is a file, under a file, not writable, or whose ``names`` are folders; take
    its lock (:func:`cosim.core.outdir.lock`: one command per folder, refused naming the
    other), held until the command ends."""
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise ConfigurationError(f"--out {out}: is an existing file, not a folder; give a "
                                 "folder (it is created if missing)") from None
    except NotADirectoryError:
        raise ConfigurationError(f"--out {out}: a part of the path is a file, not a folder; "
                                 "give another folder") from None
    except OSError as err:
        raise ConfigurationError(f"--out {out}: cannot create the folder "
                                 f"({err.strerror}); give another folder") from None
    for name in names:
        if (out / name).is_dir():
            raise ConfigurationError(f"--out {out}: {out / name} is a folder, where the run "
                                     f"writes its {name}; remove or rename it, or give "
                                     "another --out")
    if not os.access(out, os.W_OK | os.X_OK):
        raise ConfigurationError(f"--out {out}: the folder is not writable; give another "
                                 "folder")
    return lock(out)


def default_root() -> Path:
    """Where outputs go when no ``--out`` is given: ``out/`` under the current folder (the
    user's, not the installed package's)."""
    return Path.cwd() / "out"


def holds_run(folder) -> bool:
    folder = Path(folder)
    return any((folder / name).is_file() for name in RUN_FILES)


def fresh(folder, most: int = 10000) -> Path:
    """``folder`` if it holds no run yet, else the first of ``folder-2``, ``folder-3``, ...
    that does not: a run without ``--out`` never replaces an earlier one."""
    folder = Path(folder)
    if not holds_run(folder):
        return folder
    for k in range(2, most):
        other = folder.with_name(f"{folder.name}-{k}")
        if not holds_run(other):
            return other
    raise ConfigurationError(f"{folder}-2 to -{most - 1} all hold runs; give --out")
