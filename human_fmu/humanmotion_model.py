"""Pure model of the wearer's motion (docs/MODEL.md section 3, paper Eq. 9), no FMI in here.

Two sources of the joint angles ``q_H`` and velocities ``dq_H``:

* the paper's test motion (Eq. H1):  ``q_H1 = A sin(2 pi f t)``, ``q_H2 = A |sin(2 pi f t)|``,
  with the velocities as exact derivatives (Eq. H2). At the kinks of ``|sin|`` (``sin = 0``)
  the right-hand derivative is taken: the elbow starts every half period moving up. The kink
  is found from ``2 f t`` being whole (to 1e-9), not from the sign of a rounded ``sin``, whose
  ``sin(pi) = 1.2e-16`` would otherwise send the elbow the wrong way for a whole step;
* the elbow's reversal (Eq. H5): with ``reversal = T_r > 0`` the kinks of ``|sin|`` at
  ``t_k = k / (2 f)``, ``k = 1, 2, ...`` are rounded: within ``T_r / 2`` of each reversal the
  elbow follows the even quartic that meets ``A |sin|`` with its angle, velocity and
  acceleration at the window's ends, so that it turns with a bounded acceleration instead of a
  velocity step of ``2 A w``; outside those windows it is Eq. H1 bit for bit. The kink at
  ``t = 0`` is the motion's start, not a turn (the onset starts it from rest, at full extension
  as in the paper); ``T_r = 0`` is the paper's ``|sin|``;
* a recording (Eq. H3): a CSV with columns ``time``, ``shoulder.qH``, ``elbow.qH`` [s, rad],
  interpolated linearly; the velocity is the slope of the segment that starts at ``t``, so a
  plant that moves ``q_H`` linearly over a step that matches the samples lands exactly on the
  next sample. Before the first sample and after the last, the pose is held at zero velocity;
* either source seen through a smooth onset (Eq. H4): from the run's start time ``t0`` the
  motion is faded in from the pose it has at ``t0``, at rest, by a quintic smoothstep over
  ``onset`` seconds, so that the wearer starts at rest where the arm starts (docs/MODEL.md
  section 3); after the onset it is the source's motion, bit for bit.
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

__all__ = ["MotionError", "sinusoid", "acceleration", "kinematics", "Recording",
           "load_recording", "CSV_COLUMNS", "PARAMETER_INFO", "ONSET", "REVERSAL", "envelope",
           "Onset", "paper_motion", "check_reversal"]

CSV_COLUMNS = ("time", "shoulder.qH", "elbow.qH")

#: the default duration of the onset (Eq. H4) [s]: long enough that the 10 kg arm follows the
#: wearer without the start's force peak (human_fmu/README.md, H4), short enough to end before
#: the fault campaign's onset at 1 s
ONSET = 0.5

#: the default duration of the elbow's reversal (Eq. H5) [s]: the turn's acceleration rises from
#: about 0 to its peak over the first half and falls back over the second, and so must the net
#: torque of the wearer's elbow muscles; a muscle's tension takes ~100 ms to rise to its
#: maximum (and no less to relax), so a turn takes at least ~2 x 100 ms (human_fmu/README.md,
#: H5). It leaves the paper's |sin| unchanged on 80 % or more of every half period of the
#: studied motions (1 s at 1/2 Hz)
REVERSAL = 0.2

#: the FMU's parameters: name -> default, unit, description, min (the one home of their defaults)
PARAMETER_INFO = {
    "amplitude": dict(default=math.pi / 3.0, unit="rad", min=None,
                      description="motion amplitude A of Eq. 9 [rad] (the paper prints 3/pi; "
                                  "pi/3 is the likelier intent and the default)"),
    "frequency": dict(default=1.0 / 3.0, unit="Hz", min=0.0,
                      description="motion frequency f of Eq. 9 [Hz]"),
    "onset": dict(default=ONSET, unit="s", min=0.0,
                  description="duration of the smooth onset from rest at the start (Eq. H4) [s]; "
                              "0 for the paper's motion from the first instant"),
    "reversal": dict(default=REVERSAL, unit="s", min=0.0,
                     description="duration of the elbow's reversal, its turn at A |sin| = 0 "
                                 "with a bounded acceleration (Eq. H5) [s], at most half the "
                                 "period 1/(2 frequency); 0 for the paper's |sin| with its "
                                 "velocity step"),
}


class MotionError(ValueError):
    """The motion's parameters or its recording are unusable."""


def sinusoid(amplitude: float, frequency: float, t: float,
             reversal: float = 0.0) -> Tuple[float, float, float, float]:
    """Eqs. H1-H2: ``(q_H1, q_H2, dq_H1, dq_H2)`` of the paper's motion at time ``t``; with
    ``reversal > 0`` (checked by :func:`check_reversal`) the elbow turns by Eq. H5."""
    w = 2.0 * math.pi * frequency
    s, c = math.sin(w * t), math.cos(w * t)
    dq1 = amplitude * w * c
    u = 2.0 * frequency * t              # |sin| has a kink where u is a whole number
    if reversal > 0.0 and frequency > 0.0 and round(u) >= 1:
        d = t - round(u) / (2.0 * frequency)         # the time from the nearest reversal
        if abs(d) < 0.5 * reversal:
            q2, dq2, _ = _turn(amplitude, w, 0.5 * reversal, d)
            return amplitude * s, q2, dq1, dq2
    if abs(u - round(u)) <= 1e-9 * max(1.0, abs(u)):
        dq2 = abs(dq1)                   # at a kink (decided on u, not on a rounded sin)
    elif s > 0.0:
        dq2 = dq1
    else:
        dq2 = -dq1
    return amplitude * s, amplitude * abs(s), dq1, dq2


def _turn(amplitude: float, w: float, half: float, d: float) -> Tuple[float, float, float]:
    """Eq. H5: the elbow's ``(q, dq, ddq)`` at ``d`` seconds from a reversal, ``|d| < half``:
    ``q = b0 + b2 v^2 + b4 v^4``, ``v = d / half``, the even quartic that meets ``A |sin w t|``
    at ``|d| = half`` with its value, slope and curvature (``x = w half``)."""
    x = w * half
    sx, cx = math.sin(x), math.cos(x)
    b4 = -amplitude * x * (x * sx + cx) / 8.0
    b2 = amplitude * x * (3.0 * cx + x * sx) / 4.0
    b0 = amplitude * (sx - x * (5.0 * cx + x * sx) / 8.0)
    v = d / half
    v2 = v * v
    return (b0 + v2 * (b2 + v2 * b4), v * (2.0 * b2 + 4.0 * b4 * v2) / half,
            (2.0 * b2 + 12.0 * b4 * v2) / (half * half))


def acceleration(amplitude: float, frequency: float, t: float,
                 reversal: float = 0.0) -> Tuple[float, float]:
    """``(ddq_H1, ddq_H2)`` of :func:`sinusoid`'s motion at ``t``: ``-A w^2 sin wt``,
    ``-A w^2 |sin wt|`` (Eq. H2's derivatives; for ``reversal = 0`` the impulse at the elbow's
    kinks is left out), within a reversal's window Eq. H5's."""
    w = 2.0 * math.pi * frequency
    s = math.sin(w * t)
    k = round(2.0 * frequency * t)
    if reversal > 0.0 and frequency > 0.0 and k >= 1:
        d = t - k / (2.0 * frequency)
        if abs(d) < 0.5 * reversal:
            return -amplitude * w * w * s, _turn(amplitude, w, 0.5 * reversal, d)[2]
    return -amplitude * w * w * s, -amplitude * w * w * abs(s)


def kinematics(amplitude: float, frequency: float, t: float, reversal: float = 0.0):
    """``((q_H1, q_H2), (dq_H1, dq_H2), (ddq_H1, ddq_H2))`` of :func:`sinusoid`'s motion at
    ``t`` (without the onset), for the models that need the wearer's acceleration."""
    q1, q2, d1, d2 = sinusoid(amplitude, frequency, t, reversal)
    return (q1, q2), (d1, d2), acceleration(amplitude, frequency, t, reversal)


def check_reversal(reversal: float, frequency: float) -> float:
    """``reversal`` if Eq. H5 can use it at ``frequency``, else :class:`MotionError`."""
    if not (math.isfinite(reversal) and reversal >= 0.0):
        raise MotionError(f"parameter reversal = {reversal!r} s is not usable: it must be "
                          "finite and >= 0 (0 for the paper's |sin|)")
    if frequency > 0.0 and reversal > 0.5 / frequency:
        raise MotionError(f"parameter reversal = {reversal!r} s is longer than half the "
                          f"period at frequency = {frequency:g} Hz ({0.5 / frequency:g} s): "
                          "the elbow's turns would overlap; make it at most "
                          f"{0.5 / frequency:g} s, or 0 for the paper's |sin|")
    return reversal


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


def envelope(onset: float, s: float) -> Tuple[float, float]:
    """Eq. H4's fade ``(r, dr/ds)`` at ``s`` seconds after the start: the quintic smoothstep
    ``r = 10 x^3 - 15 x^4 + 6 x^5``, ``x = s / onset``, 0 before the start and 1 from ``onset``
    on (``r``, ``r'`` and ``r''`` are 0 at the start and ``r' = r'' = 0`` at the end)."""
    if s >= onset:
        return 1.0, 0.0
    if s <= 0.0:
        return 0.0, 0.0
    x = s / onset
    return x * x * x * (10.0 + x * (-15.0 + 6.0 * x)), 30.0 * x * x * (1.0 - x) * (1.0 - x) / onset


def check_onset(onset: float) -> float:
    if not (math.isfinite(onset) and onset >= 0.0):
        raise MotionError(f"parameter onset = {onset!r} s is not usable: it must be finite and "
                          ">= 0 (0 for no onset)")
    return onset


class Onset:
    """Eq. H4: ``source`` (a function of ``t`` giving ``(q_H1, q_H2, dq_H1, dq_H2)``) faded in
    from its pose at ``t0``, at rest::

        q_H(t)  = q0 + r(t - t0) (q_src(t) - q0),   q0 = q_src(t0)
        dq_H(t) = r(t - t0) dq_src(t) + r'(t - t0) (q_src(t) - q0)

    From ``t0 + onset`` on (and for ``onset = 0``) it returns ``source(t)`` itself."""

    def __init__(self, source, onset: float, t0: float = 0.0):
        self.source, self.onset, self.t0 = source, check_onset(onset), t0
        self.end = t0 + onset
        self.q0 = source(t0)[:2]

    def __call__(self, t: float) -> Tuple[float, float, float, float]:
        q1, q2, d1, d2 = sample = self.source(t)
        if t >= self.end:
            return sample
        r, dr = envelope(self.onset, t - self.t0)
        a1, a2 = self.q0
        e1, e2 = q1 - a1, q2 - a2
        return a1 + r * e1, a2 + r * e2, r * d1 + dr * e1, r * d2 + dr * e2


def paper_motion(amplitude: float, frequency: float, onset: float = ONSET, t0: float = 0.0,
                 reversal: float = REVERSAL):
    """The paper's motion (Eqs. H1-H2) with the elbow's reversal (Eq. H5) through the onset
    (Eq. H4): a function of ``t``, as the HumanMotion FMU computes it for a run that starts at
    ``t0``."""
    check_reversal(reversal, frequency)
    return Onset(lambda t: sinusoid(amplitude, frequency, t, reversal), onset, t0)
