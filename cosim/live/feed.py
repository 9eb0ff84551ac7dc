"""The stepping side of the live view: every ``every``-th row of the blocks the master hands
its sink, the signals the page shows, into a ring of shared memory that the server process
reads (:class:`Ring`). It never blocks and never raises into the loop: a full ring overwrites
its oldest samples (the page may miss samples, the results file never does), an error
disables the feed (counted in :attr:`LiveFeed.errors`).

Per sample: time, q_H and q_M of both joints, the cuff force components, the controller's and
the fallback law's voltages, the supervisor's latch (tripped, reason, reason_joint, mode,
trip_time), the bridge's missed deadlines (where the controller is the bridge), and, in a real-time
run, the largest lateness of the ``every`` frames the sample stands for and the overruns so
far. A column the system does not have is NaN.
"""
from __future__ import annotations

import mmap

import numpy as np

__all__ = ["SIGNALS", "Ring", "LiveFeed", "Tee"]

#: (name on the page, column of results.csv); ``late_ms`` and ``overruns`` come from the pacer
SIGNALS = (
    ("t", "time"),
    ("qH_shoulder", "human.shoulder.qH"), ("qH_elbow", "human.elbow.qH"),
    ("qM_shoulder", "plant.shoulder.qM"), ("qM_elbow", "plant.elbow.qM"),
    ("Fx", "plant.Fx"), ("Fy", "plant.Fy"),
    ("U_shoulder", "controller.shoulder.U"), ("U_elbow", "controller.elbow.U"),
    ("Ufb_shoulder", "supervisor.shoulder.U_fallback"),
    ("Ufb_elbow", "supervisor.elbow.U_fallback"),
    ("tripped", "supervisor.tripped"), ("reason", "supervisor.reason"),
    ("reason_joint", "supervisor.reason_joint"), ("mode", "supervisor.mode"),
    ("trip_time", "supervisor.trip_time"),
    ("missed", "controller.missed_deadlines"),
    ("late_ms", None), ("overruns", None),
)
NAMES = tuple(n for n, _ in SIGNALS)


class Ring:
    """``capacity`` samples of ``width`` floats in anonymous shared memory (shared with a
    process forked after it), one writer, any readers: the writer stores the samples, then the
    count; a reader copies, then checks that the count did not lap what it copied."""

    def __init__(self, width: int, capacity: int = 1 << 16):
        self.width, self.capacity = int(width), int(capacity)
        self._mem = mmap.mmap(-1, 8 * (1 + self.capacity * self.width))
        self._count = np.frombuffer(self._mem, dtype=np.int64, count=1)
        self._data = np.frombuffer(self._mem, dtype=np.float64, offset=8).reshape(
            self.capacity, self.width)

    @property
    def count(self) -> int:
        return int(self._count[0])

    def write(self, rows: np.ndarray) -> None:
        n, c = len(rows), int(self._count[0])
        if not n:
            return
        if n > self.capacity:
            rows, c = rows[-self.capacity:], c + n - self.capacity
            n = self.capacity
        i = np.arange(c, c + n) % self.capacity
        self._data[i] = rows
        self._count[0] = c + n

    def read(self, since: int):
        """``(first, rows)``: the samples from number ``since`` on that are still there
        (``first`` >= ``since``: the older ones were overwritten)."""
        c = int(self._count[0])
        first = max(since, c - self.capacity)
        rows = self._data[np.arange(first, c) % self.capacity].copy()
        lapped = int(self._count[0]) - self.capacity     # overwritten while copying
        if lapped > first:
            rows, first = rows[lapped - first:], lapped
        return first, rows


class LiveFeed:
    """A sink (``feed(block, k0)``) that keeps row ``k`` when ``k % every == 0``. ``pacer()``:
    the master's pacer while it steps, or None (``lateness``, ``overruns`` then NaN)."""

    def __init__(self, columns, every: int = 10, ring: Ring | None = None, pacer=None,
                 overruns=None):
        columns = list(columns)
        self.every = int(every)
        self.ring = ring or Ring(len(SIGNALS))
        self._cols = [columns.index(c) if c in columns else -1 for _, c in SIGNALS[:-2]]
        self._have = np.array([c >= 0 for c in self._cols])
        self._take = np.array([max(c, 0) for c in self._cols])
        self._pacer, self._overruns = pacer, overruns
        #: exceptions of the feed (the first one disables it; the loop never sees one)
        self.errors = 0

    def __call__(self, block, k0: int) -> None:
        if self.errors:
            return
        try:
            self._feed(block, k0)
        except Exception:              # the live view must never cost the run anything
            self.errors += 1

    def _feed(self, block, k0: int) -> None:
        first = (-k0) % self.every
        rows = block[first::self.every]
        if not len(rows):
            return
        out = np.full((len(rows), len(SIGNALS)), np.nan)
        out[:, :-2] = np.where(self._have, rows[:, self._take], np.nan)
        pacer = self._pacer() if self._pacer is not None else None
        if pacer is not None:            # the worst frame of the `every` each sample stands for
            late = pacer.late
            for i in range(len(rows)):
                k = k0 + first + i * self.every
                out[i, -2] = 1e3 * float(late[max(k - self.every + 1, 0):k + 1].max())
        if self._overruns is not None:
            out[:, -1] = self._overruns()
        self.ring.write(out)


class Tee:
    """One sink handing each block to several (the results writer first)."""

    def __init__(self, *sinks):
        self.sinks = sinks

    def __call__(self, block, k0: int) -> None:
        for sink in self.sinks:
            sink(block, k0)
