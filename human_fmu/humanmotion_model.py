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
import math
from array import array
from typing import Sequence, Tuple

try:                                    # as human_fmu.humanmotion_model (the master process)
    from .humanmotion_model_common import check_series, read_series
except ImportError:                     # as the FMU's top-level module
    from humanmotion_model_common import check_series, read_series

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
    """A recorded motion: strictly increasing times and the two joint angles (Eq. H3), as
    ``array('d')`` (8 bytes a value)."""

    def __init__(self, time: Sequence[float], q1: Sequence[float], q2: Sequence[float],
                 source: str = "recording"):
        check_series(source, MotionError, time, q1, q2, min_samples=2)
        self.time, self.q1, self.q2 = (v if isinstance(v, array) else array("d", v)
                                       for v in (time, q1, q2))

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
    """Read a CSV with a header holding :data:`CSV_COLUMNS` (other columns are ignored), row
    by row; a UTF-8 byte-order mark (as spreadsheet programs write) is accepted."""
    return Recording(*read_series(path, CSV_COLUMNS, MotionError, "motion recording",
                                  min_samples=2), source=path)
