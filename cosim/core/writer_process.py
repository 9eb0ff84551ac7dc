"""The results file written off the stepping loop: a sink for :meth:`Master.run` that copies
each block of rows into a buffer of a fixed pool of shared memory and hands it to a writer
*process*, which calls the real writer (:class:`cosim.core.output.ResultWriter`).

Why: the master hands its sink a block of :data:`Master.SINK_ROWS` rows at once; formatting and
writing 500 rows (``np.savetxt``, a flush) takes 10-20 ms, which in a paced run (``--realtime``,
1 ms frames) overran 10-20 frames at every 500th step. A writer *thread* does not cure it: the
FMUs are Python, so the stepping loop needs the interpreter lock for every step, and a writer
thread that holds it (at normal priority, preempted by any other process while holding it)
delays the real-time loop by milliseconds (measured: p99 lateness 0.6-2 ms, 29-173 overruns in
3000 steps, against 0 ms and 0-7 without writing, cosim/README.md section 8). A process shares
no lock with the loop: the loop's part is a ``memcpy`` into the pool and an 24-byte ``write``
on a pipe.

* **Bounded, lossless.** The pool has ``buffers`` blocks; when every one is still with the
  writer the loop waits for the next free one (counted in :attr:`waits`) rather than drop rows
  or grow without bound.
* **Every exit path.** :meth:`drain` waits until every block handed over is written;
  :meth:`close` drains, has the writer closed (the CSV flushed, the Parquet footer written)
  and waits for the process (call it in a ``finally``). If this process dies, the writer
  process sees its pipe close and closes the file itself: a killed run keeps its rows and
  leaves no process behind. The writer process ignores SIGINT and SIGTERM (a Ctrl-C reaches
  the whole process group): this process stops it.
* **Errors as before.** The writer's constructor runs in the writer process; its exception
  (an ``OSError``: the file cannot be opened) is raised by the constructor here. An exception
  of the writer later (a full disk) is raised here by the next call, :meth:`drain` or
  :meth:`close` (once), so that the caller reports it as it reports a writer in its own
  process; the blocks after it are not written.

The writer's ``attributes`` (``stats``, ``rows_written``, ``last_time``) are read through this
object, as they were after the last :meth:`drain` or :meth:`close`. Linux and macOS
(``os.fork``): the writer process is forked before the FMUs are instantiated.
"""
from __future__ import annotations

import mmap
import os
import pickle
import select
import signal
import struct

import numpy as np

__all__ = ["WriterProcess", "close_other_fds", "read_exactly"]

_TASK = struct.Struct("qqq")         # slot (or _CLOSE, _SYNC), rows, k0
_REPLY = struct.Struct("qq")         # kind, slot or payload length
_CLOSE, _SYNC = -1, -2
_FREED, _STATE, _ERROR = 0, 1, 2


def read_exactly(fd: int, n: int) -> bytes:
    """``n`` bytes from ``fd`` (EOFError when it closes first)."""
    out = b""
    while len(out) < n:
        part = os.read(fd, n - len(out))
        if not part:
            raise EOFError
        out += part
    return out


def close_other_fds(keep) -> None:
    """In a forked child: close every descriptor but stdin, stdout, stderr and ``keep`` (the
    parent's pipes to its other children among them, so that those see the parent go)."""
    try:
        fds = [int(fd) for fd in os.listdir("/proc/self/fd")]
    except OSError:
        fds = range(3, 1024)
    for fd in fds:
        if fd > 2 and fd not in keep:
            try:
                os.close(fd)
            except OSError:
                pass


class WriterProcess:
    """``sink(block, k0)`` for :meth:`cosim.core.master.Master.run`: ``factory()`` (called in
    the writer process) makes the writer, called there as ``writer(block, k0)`` and closed by
    ``writer.close()``.

    ``rows``, ``columns``: the largest block and its width (the pool is allocated here, before
    the run, so that the stepping loop allocates nothing); a larger block is handed over in
    pieces. ``buffers``: blocks that may wait for the disk at once. ``attributes``: the
    writer's attributes to read back here."""

    def __init__(self, factory, rows: int, columns: int, buffers: int = 16,
                 attributes=("stats", "rows_written", "last_time")):
        if rows < 1 or columns < 1 or buffers < 1:
            raise ValueError(f"rows {rows}, columns {columns} and buffers {buffers} must be >= 1")
        self.rows, self.columns, self.attributes = int(rows), int(columns), tuple(attributes)
        #: times the stepping loop found every buffer still with the writer
        self.waits = 0
        self._state: dict = {}
        self._error: BaseException | None = None     # to raise on the next call
        self._failed = self._dead = self._closed = False
        self._mem = mmap.mmap(-1, buffers * self.rows * self.columns * 8)   # shared on fork
        self._pool = np.frombuffer(self._mem, dtype=np.float64).reshape(
            buffers, self.rows, self.columns)
        self._free = list(range(buffers))
        task_r, self._task_w = os.pipe()
        self._reply_r, reply_w = os.pipe()
        self._pid = os.fork()
        if self._pid == 0:                                       # the writer process
            status = 1
            try:
                close_other_fds((task_r, reply_w))
                status = self._serve(factory, task_r, reply_w)
            finally:
                os._exit(status)
        os.close(task_r)
        os.close(reply_w)
        kind, payload = self._reply(block=True)
        if kind == _ERROR:                    # the writer could not be made: nothing to close
            self._closed = True
            os.close(self._task_w)
            os.close(self._reply_r)
            self._wait()
            raise payload[0]
        self._state = payload

    # ------------------------------------------------------------------ the stepping loop
    def __call__(self, block, k0: int) -> None:
        self._collect(block=False)
        self._raise()
        if self._closed:
            raise ValueError("WriterProcess: a block after close()")
        if self._dead:                    # reported once; nothing can write the rows now
            return
        for i in range(0, len(block), self.rows):
            part = block[i:i + self.rows]
            if not self._free:
                self.waits += 1
                while not self._free and not self._dead:
                    self._collect(block=True)
                self._raise()
                if self._dead:
                    return
            slot = self._free.pop()
            self._pool[slot, :len(part)] = part
            os.write(self._task_w, _TASK.pack(slot, len(part), k0 + i))

    def drain(self) -> None:
        """Wait until every block handed over is written (the writer's error is raised)."""
        if not self._closed and not self._dead:
            os.write(self._task_w, _TASK.pack(_SYNC, 0, 0))
            self._until_state()
        self._raise()

    def close(self) -> None:
        """Drain, have the writer closed, wait for the writer process; the writer's error,
        if it was not raised yet, is raised here."""
        if not self._closed:
            self._closed = True
            try:
                if not self._dead:
                    os.write(self._task_w, _TASK.pack(_CLOSE, 0, 0))
                    self._until_state()
            finally:
                os.close(self._task_w)
                os.close(self._reply_r)
                self._wait()
        self._raise()

    def __getattr__(self, name):
        if name.startswith("_") or name not in self.attributes:
            raise AttributeError(name)
        return self._state.get(name)

    # ------------------------------------------------------------------ replies
    def _reply(self, block: bool):
        """``(kind, value)`` of one reply of the writer process, or None when ``block`` is
        false and none is there; the writer process gone is an error (and ``_dead``)."""
        fd = self._reply_r
        if not block and not select.select([fd], [], [], 0)[0]:
            return None
        try:
            kind, value = _REPLY.unpack(read_exactly(fd, _REPLY.size))
            if kind == _FREED:
                return kind, value
            return kind, pickle.loads(read_exactly(fd, value))
        except EOFError:
            self._dead = True
            return _ERROR, (OSError("the results writer process ended unexpectedly"), {})

    def _collect(self, block: bool) -> None:
        """Take the replies there are (``block``: wait for one)."""
        while not self._dead:
            got = self._reply(block)
            if got is None:
                return
            self._take(*got)
            if block:
                return

    def _take(self, kind, value) -> None:
        if kind == _FREED:
            self._free.append(value)
        elif kind == _STATE:
            self._state = value
        else:
            err, state = value
            self._state.update(state)
            if not self._failed:          # the first error only: what the caller reports
                self._failed = True
                self._error = err

    def _until_state(self) -> None:
        while not self._dead:
            kind, value = self._reply(block=True)
            self._take(kind, value)
            if kind == _STATE:
                return

    def _raise(self) -> None:
        if self._error is not None:
            err, self._error = self._error, None
            raise err

    def _wait(self) -> None:
        try:
            os.waitpid(self._pid, 0)
        except ChildProcessError:
            pass

    # ------------------------------------------------------------------ the writer process
    def _serve(self, factory, task_r: int, reply_w: int) -> int:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_IGN)

        def reply(data):              # the stepping process may be gone: write what is left
            try:
                os.write(reply_w, data)
            except OSError:
                pass

        def send(kind, obj):
            data = pickle.dumps(obj)
            reply(_REPLY.pack(kind, len(data)) + data)

        def attributes():
            return {a: getattr(writer, a, None) for a in self.attributes}

        def state():
            send(_STATE, attributes())

        def error(err):               # with the writer's attributes at the error
            try:
                pickle.dumps(err)
            except Exception:                       # an exception that does not pickle
                err = OSError(str(err))
            send(_ERROR, (err, attributes() if writer is not None else {}))

        writer = None
        try:
            writer = factory()
        except BaseException as err:
            error(err)
            return 0
        state()
        failed = False
        closing = False
        try:
            while True:
                try:
                    slot, n, k0 = _TASK.unpack(read_exactly(task_r, _TASK.size))
                except EOFError:          # the stepping process is gone: close the file
                    closing = True
                    break
                if slot == _CLOSE:
                    closing = True
                    break
                if slot == _SYNC:
                    state()
                    continue
                if not failed:
                    try:
                        writer(self._pool[slot, :n], k0)
                    except BaseException as err:
                        failed = True
                        error(err)
                reply(_REPLY.pack(_FREED, slot))
        finally:
            if closing:
                try:
                    writer.close()
                except BaseException as err:
                    if not failed:
                        error(err)
                state()
        return 0
