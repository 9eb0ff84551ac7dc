"""Pure model of the wearer's motion (docs/MODEL.md section 3, paper Eq. 9), no FMI in here.

Two sources of the joint angles ``q_H`` and velocities ``dq_H``:

* the paper's test motion (Eq. H1):  ``q_H1 = A sin(2 pi f t)``, ``q_H2 = A |sin(2 pi f t)|``,
  with the velocities as exact derivatives (Eq. H2). At the kinks of ``|sin|`` (``sin = 0``)
  the right-hand derivative is taken: the elbow starts every half period moving up. The kink
  is found from ``2 f t`` being whole (to 1e-9), not from the sign of a rounded ``sin``, whose
  ``sin(pi) = 1.2e-16`` would otherwise send the elbow the wrong way for a whole step;
* a recording (Eq. H3): a CSV with columns ``time``, ``shoulder.qH``, ``elbow.qH`` [s, rad],
  interpolated linearly; the velocity is the slope of the segment that starts at ``t``, so a
  plant that moves ``q_H`` linearly over a step that matches the samples lands exactly on the
  next sample. Before the first sample and after the last, the pose is held at zero velocity.
"""
from __future__ import annotations

import bisect
import csv
import math
from typing import List, Sequence, Tuple

__all__ = ["MotionError", "sinusoid", "Recording", "load_recording", "CSV_COLUMNS"]

CSV_COLUMNS = ("time", "shoulder.qH", "elbow.qH")


class MotionError(ValueError):
    """The motion's parameters or its recording are unusable."""


def sinusoid(amplitude: float, frequency: float, t: float) -> Tuple[float, float, float, float]:
    """Eqs. H1-H2: ``(q_H1, q_H2, dq_H1, dq_H2)`` of the paper's motion at time ``t``."""
    w = 2.0 * math.pi * frequency
    s, c = math.sin(w * t), math.cos(w * t)
    dq1 = amplitude * w * c
    u = 2.0 * frequency * t              # |sin| has a kink where u is a whole number
    if abs(u - round(u)) <= 1e-9 * max(1.0, abs(u)):
        dq2 = abs(dq1)                   # at a kink (decided on u, not on a rounded sin)
    elif s > 0.0:
        dq2 = dq1
    else:
        dq2 = -dq1
    return amplitude * s, amplitude * abs(s), dq1, dq2


class Recording:
    """A recorded motion: strictly increasing times and the two joint angles (Eq. H3)."""

    def __init__(self, time: Sequence[float], q1: Sequence[float], q2: Sequence[float],
                 source: str = "recording"):
        if not (len(time) == len(q1) == len(q2)):
            raise MotionError(f"{source}: columns have different lengths")
        if len(time) < 2:
            raise MotionError(f"{source}: needs at least 2 samples, has {len(time)}")
        for k, values in enumerate(zip(time, q1, q2)):
            if not all(math.isfinite(v) for v in values):
                raise MotionError(f"{source}: sample {k + 1} has a value that is not finite: "
                                  f"{values}")
        for k in range(1, len(time)):
            if not time[k] > time[k - 1]:
                raise MotionError(f"{source}: time must increase strictly, but sample {k + 1} "
                                  f"(t = {time[k]!r} s) follows t = {time[k - 1]!r} s")
        self.time: List[float] = [float(v) for v in time]
        self.q1: List[float] = [float(v) for v in q1]
        self.q2: List[float] = [float(v) for v in q2]

    def sample(self, t: float) -> Tuple[float, float, float, float]:
        """``(q_H1, q_H2, dq_H1, dq_H2)`` at ``t``: linear interpolation, segment slope."""
        tt = self.time
        if t < tt[0]:
            return self.q1[0], self.q2[0], 0.0, 0.0
        k = bisect.bisect_right(tt, t) - 1
        if k >= len(tt) - 1:
            return self.q1[-1], self.q2[-1], 0.0, 0.0
        dt = tt[k + 1] - tt[k]
        d1 = (self.q1[k + 1] - self.q1[k]) / dt
        d2 = (self.q2[k + 1] - self.q2[k]) / dt
        s = t - tt[k]
        return self.q1[k] + d1 * s, self.q2[k] + d2 * s, d1, d2


def load_recording(path: str) -> Recording:
    """Read a CSV with a header holding :data:`CSV_COLUMNS` (other columns are ignored)."""
    try:       # utf-8-sig: a byte-order mark (as spreadsheet programs write) is accepted
        with open(path, newline="", encoding="utf-8-sig") as fh:
            rows = list(csv.reader(fh))
    except OSError as err:
        raise MotionError(f"cannot read the motion recording {path!r}: {err.strerror}; "
                          "give the path of a CSV file (absolute, or relative to the "
                          "working directory)") from None
    except UnicodeDecodeError as err:
        raise MotionError(f"{path}: not UTF-8 text (byte {err.object[err.start]:#04x} at "
                          f"offset {err.start}); save the recording as UTF-8 CSV") from None
    if not rows:
        raise MotionError(f"{path}: the file is empty; it needs a header "
                          f"{','.join(CSV_COLUMNS)} and at least 2 rows")
    header = [h.strip() for h in rows[0]]
    missing = [c for c in CSV_COLUMNS if c not in header]
    if missing:
        raise MotionError(f"{path}: missing column(s) {', '.join(missing)}; the header must "
                          f"name {', '.join(CSV_COLUMNS)} (found {', '.join(map(repr, header))})")
    idx = [header.index(c) for c in CSV_COLUMNS]
    cols: List[List[float]] = [[], [], []]
    for line, row in enumerate(rows[1:], start=2):
        if not row or all(not cell.strip() for cell in row):
            continue
        try:
            for col, i in zip(cols, idx):
                col.append(float(row[i]))
        except (ValueError, IndexError):
            raise MotionError(f"{path}, line {line}: expected numbers in columns "
                              f"{', '.join(CSV_COLUMNS)}, got {row}") from None
    return Recording(*cols, source=path)
