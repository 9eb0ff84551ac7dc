"""How well the exoskeleton followed its wearer in a run: Eq. 16 of the paper,
``RMS = sqrt(mean((q_H - q_M)^2))`` per joint [rad], the same of ``T_HM`` [N.m], and the
largest magnitudes of both, as ``metrics.json`` gives them (``rms_position_error``,
``max_abs_position_error``, ``rms_interaction_torque``, ``max_abs_interaction_torque``).

From a run's rows in memory (:func:`metrics`, on top of :func:`cosim.core.output.metrics`) or
streamed (:class:`Tracking`, an observer of :class:`cosim.core.output.RunningStats`:
compensated running sums over every row, also those an ``--output-interval`` leaves out). A
system without the wearer's and the arm's columns gets none of these.
"""
from __future__ import annotations

import math
from typing import Dict, Sequence

import numpy as np

from cosim.core import output
from cosim.core.output import rms
from cosim.exo.system import JOINTS

__all__ = ["JOINTS", "SUMMARY_COLUMNS", "position_error", "tracking_metrics", "metrics",
           "Tracking"]

#: the columns :func:`metrics` and :class:`Tracking` read (q_H - q_M, T_HM per joint)
SUMMARY_COLUMNS = tuple(f"{i}.{j}.{v}" for j in JOINTS
                        for i, v in (("human", "qH"), ("plant", "qM"), ("plant", "THM")))


def position_error(result, joint: str) -> np.ndarray:
    return result[f"human.{joint}.qH"] - result[f"plant.{joint}.qM"]


def tracking_metrics(result) -> Dict[str, object]:
    """Eq. 16 and the largest magnitudes per joint from the run's rows (those it has)."""
    m: Dict[str, object] = {}
    cols = set(result.columns)
    if all(f"human.{j}.qH" in cols and f"plant.{j}.qM" in cols for j in JOINTS):
        m["rms_position_error"] = {j: rms(position_error(result, j)) for j in JOINTS}
        m["max_abs_position_error"] = {j: float(np.max(np.abs(position_error(result, j))))
                                       if len(result.data) else math.nan for j in JOINTS}
    if all(f"plant.{j}.THM" in cols for j in JOINTS):
        m["rms_interaction_torque"] = {j: rms(result[f"plant.{j}.THM"]) for j in JOINTS}
        m["max_abs_interaction_torque"] = {
            j: float(np.max(np.abs(result[f"plant.{j}.THM"]))) if len(result.data) else math.nan
            for j in JOINTS}
    return m


def metrics(result, stats=None, observers=()) -> Dict[str, object]:
    """:func:`cosim.core.output.metrics` of a run of the exoskeleton system: with ``stats``
    (streamed rows) the tracking figures come from its :class:`Tracking` observer, else from
    the rows (:func:`tracking_metrics`) and ``observers`` are told them."""
    if stats is not None:
        return output.metrics(result, stats)
    m = {}
    if observers:
        for o in observers:
            o.update(result.data)
            m.update(o.metrics())
    m.update(tracking_metrics(result))
    m.update(output.metrics(result))
    return m


class Tracking:
    """Eq. 16 and the largest magnitudes of q_H - q_M and T_HM per joint over every row
    given to :meth:`update`, accumulated block by block (compensated sums: memory does not
    grow with the run)."""

    def __init__(self, columns: Sequence[str]):
        cols = list(columns)
        self.count = 0
        self._pos = self._trq = None
        if all(f"human.{j}.qH" in cols and f"plant.{j}.qM" in cols for j in JOINTS):
            self._pos = {j: (cols.index(f"human.{j}.qH"), cols.index(f"plant.{j}.qM"))
                         for j in JOINTS}
        if all(f"plant.{j}.THM" in cols for j in JOINTS):
            self._trq = {j: cols.index(f"plant.{j}.THM") for j in JOINTS}
        self._sum = {}          # name -> [sum, compensation]
        self._max = {}

    def _add(self, name, x):
        ss = float(np.dot(x, x))
        acc = self._sum.setdefault(name, [0.0, 0.0])
        t = acc[0] + ss                       # Neumaier's compensated summation
        acc[1] += (acc[0] - t) + ss if abs(acc[0]) >= abs(ss) else (ss - t) + acc[0]
        acc[0] = t
        m = float(np.max(np.abs(x)))
        self._max[name] = max(self._max.get(name, m), m)

    def update(self, block: np.ndarray) -> None:
        if not len(block):
            return
        self.count += len(block)
        if self._pos:
            for j, (a, b) in self._pos.items():
                self._add(("pos", j), block[:, a] - block[:, b])
        if self._trq:
            for j, c in self._trq.items():
                self._add(("trq", j), block[:, c])

    def metrics(self) -> Dict[str, object]:
        m: Dict[str, object] = {}
        for kind, rms_key, max_key, have in (
                ("pos", "rms_position_error", "max_abs_position_error", self._pos),
                ("trq", "rms_interaction_torque", "max_abs_interaction_torque", self._trq)):
            if not have:
                continue
            if self.count:
                m[rms_key] = {j: math.sqrt(sum(self._sum[(kind, j)]) / self.count)
                              for j in JOINTS}
                m[max_key] = {j: self._max[(kind, j)] for j in JOINTS}
            else:
                m[rms_key] = {j: math.nan for j in JOINTS}
                m[max_key] = {j: math.nan for j in JOINTS}
        return m
