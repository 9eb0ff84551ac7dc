"""What happened in a run of the exoskeleton system, told by name: the supervisor's trip (time,
reason, joint, the safe state it chose), the HIL bridge's missed deadlines and dropped packets,
the peak interaction force and when it came.

:class:`Story` watches the recorded rows block by block (an observer of
:class:`cosim.core.output.RunningStats`: it runs where the rows are written, in the writer
process of a paced run, so the stepping loop pays nothing) and gives ``metrics.json`` its
``supervisor``, ``hil`` and ``peak_interaction_force`` entries; :func:`summary_parts` the
phrases of the run's summary line; :func:`plot_marks` what the plots mark (events, fault
windows, the trip). Columns the system does not have are simply not told (any system runs).
"""
from __future__ import annotations

import math
from typing import Dict, List, Sequence

import numpy as np

from cosim.exo import decode

__all__ = ["Story", "observers", "summary_parts", "plot_marks", "BRIDGE_COUNTERS", "READS"]

#: the UdpBridge's counters (hil/bridge_fmu/UdpBridge.py), cumulative outputs
BRIDGE_COUNTERS = ("missed_deadlines", "stale_packets", "malformed_packets")
_SUP = ("tripped", "reason", "reason_joint", "mode", "trip_time")
#: the columns a :class:`Story` reads, as patterns (a bridge's instance is any)
READS = tuple(f"supervisor.{k}" for k in _SUP) + ("plant.Fx", "plant.Fy") + tuple(
    f"*.{k}" for k in BRIDGE_COUNTERS)


class Story:
    """The first trip of the supervisor, the bridge's counters at the last row, the peak
    |F_HM| = hypot(Fx, Fy) and its time, over every row given to :meth:`update`."""

    def __init__(self, columns: Sequence[str]):
        cols = list(columns)
        idx = {c: i for i, c in enumerate(cols)}
        self._t = idx.get("time")
        self._sup = ({k: idx[f"supervisor.{k}"] for k in _SUP}
                     if all(f"supervisor.{k}" in idx for k in _SUP) else None)
        inst = next((c.split(".", 1)[0] for c in cols if c.endswith(".missed_deadlines")), None)
        self._bridge = ({k: idx[f"{inst}.{k}"] for k in BRIDGE_COUNTERS if f"{inst}.{k}" in idx}
                        if inst else {})
        self._bridge_instance = inst
        self._force = ((idx["plant.Fx"], idx["plant.Fy"])
                       if "plant.Fx" in idx and "plant.Fy" in idx else None)
        self.trip: Dict[str, object] | None = None
        self.mode_end = None
        self.counters: Dict[str, float] = {}
        self.peak = (-math.inf, math.nan)

    def update(self, block: np.ndarray) -> None:
        if not len(block) or self._t is None:
            return
        t = block[:, self._t]
        if self._sup is not None:
            s = self._sup
            if self.trip is None:
                hit = np.flatnonzero(block[:, s["tripped"]] >= 0.5)
                if len(hit):
                    row = block[hit[0]]
                    when = float(row[s["trip_time"]])
                    self.trip = dict(time=when if when >= 0.0 else float(t[hit[0]]),
                                     reason=decode.reason_name(row[s["reason"]]),
                                     joint=decode.joint_name(row[s["reason_joint"]]),
                                     reason_code=int(row[s["reason"]]))
            self.mode_end = block[-1, s["mode"]]
        for k, c in self._bridge.items():
            self.counters[k] = float(block[-1, c])
        if self._force is not None:
            f = np.hypot(block[:, self._force[0]], block[:, self._force[1]])
            if np.isfinite(f).any():
                i = int(np.nanargmax(f))
                if f[i] > self.peak[0]:
                    self.peak = (float(f[i]), float(t[i]))

    def metrics(self) -> Dict[str, object]:
        m: Dict[str, object] = {}
        if self._sup is not None:
            sup: Dict[str, object] = dict(tripped=self.trip is not None)
            if self.trip is not None:
                sup.update(self.trip)
            if self.mode_end is not None:
                sup["mode_at_end"] = decode.mode_name(self.mode_end)
            m["supervisor"] = sup
        if self._bridge:
            m["hil"] = dict(instance=self._bridge_instance,
                            **{k: int(v) for k, v in self.counters.items() if math.isfinite(v)})
        if self._force is not None and math.isfinite(self.peak[0]):
            m["peak_interaction_force"] = dict(N=self.peak[0], time=self.peak[1])
        return m


def observers(columns: Sequence[str]) -> list:
    """The observers a streamed run of these columns gets: the tracking figures
    (:class:`cosim.exo.tracking.Tracking`) and one :class:`Story`."""
    from cosim.exo.tracking import Tracking
    return [Tracking(columns), Story(columns)]


def summary_parts(m: dict) -> List[str]:
    """Phrases for the summary line: the tracking (Eq. 16), the trip, missed deadlines and
    overruns, the peak force."""
    parts = []
    pos, trq = m.get("rms_position_error"), m.get("rms_interaction_torque")
    if pos:
        parts.append(f"RMS q_H - q_M shoulder {pos['shoulder']:.4g} rad, elbow "
                     f"{pos['elbow']:.4g} rad")
    if trq:
        parts.append(f"RMS T_HM shoulder {trq['shoulder']:.4g} N.m, elbow "
                     f"{trq['elbow']:.4g} N.m")
    sup = m.get("supervisor")
    if sup and sup.get("tripped"):
        joint = f" ({sup['joint']})" if sup.get("joint") else ""
        parts.append(f"SUPERVISOR TRIPPED at t = {sup['time']:.6g} s: {sup['reason']}{joint}, "
                     f"{sup.get('mode_at_end', 'safe state')}")
    hil = m.get("hil")
    if hil and hil.get("missed_deadlines"):
        parts.append(f"{hil['missed_deadlines']} missed deadline(s) at the bridge")
    if m.get("overruns"):
        parts.append(f"{m['overruns']} overrun frame(s)")
    peak = m.get("peak_interaction_force")
    if peak:
        parts.append(f"peak |F_HM| {peak['N']:.4g} N at t = {peak['time']:.4g} s")
    return parts


def plot_marks(m: dict) -> List[dict]:
    """What the plots mark: ``{"kind": "event"|"fault"|"trip", "start", "stop", "label"}``
    from metrics.json's ``events`` and ``faults`` (the communication points they acted at)
    and the supervisor's trip."""
    def first(d, *keys):
        return next((float(d[k]) for k in keys if d.get(k) is not None), None)

    marks = []
    for e in m.get("events", []) or []:
        start = first(e, "time_applied", "time")
        if start is not None and e.get("applied", True):
            verb = "=" if e.get("event") == "set" else "held at"
            marks.append(dict(kind="event", start=start, stop=first(e, "end_applied", "end"),
                              label=f"{e.get('variable')} {verb} {e.get('value'):g}"))
    for f in m.get("faults", []) or []:
        start = first(f, "start_applied", "start")
        if start is not None and f.get("applied", True):
            marks.append(dict(kind="fault", start=start, stop=first(f, "stop_applied", "stop"),
                              label=f"{f.get('fault')} on {f.get('target')}"))
    sup = m.get("supervisor")
    if sup and sup.get("tripped"):
        joint = f" ({sup['joint']})" if sup.get("joint") else ""
        marks.append(dict(kind="trip", start=float(sup["time"]), stop=None,
                          label=f"supervisor trip: {sup['reason']}{joint}"))
    return marks
