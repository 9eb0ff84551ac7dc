"""The manipulators at run time (:mod:`cosim.core.manipulators` plans them): one callback
per manipulated column, with its state (the value held, the seeded draws), called by the
stepping loops with the row's address; and :class:`Held`, a column the master holds at a
constant (a failed instance's fail-safe output).
"""
from __future__ import annotations

import math
from ctypes import c_double
from typing import Optional

import numpy as np

from .errors import FMUFailure
from .manipulators import CALLBACK, ColumnSpec, Plan, _Window

__all__ = ["NotFinite", "Held", "Runtime"]


class _Stage:
    """One window of a column, with its state (the value held, the draws)."""

    def __init__(self, w: _Window):
        self.kind, self.ka, self.kb, p = w.kind, w.ka, w.kb, w.params
        self.what = w.what
        self.last: Optional[float] = None       # the last value before the window / delivered
        self.held: Optional[float] = None
        self.constant = {"nan": math.nan, "value": p.get("value")}.get(w.kind)
        self.bias, self.gain = p.get("bias"), p.get("gain")
        draws = max(0, self.kb - self.ka)
        rng = np.random.default_rng(p["seed"]) if "seed" in p else None
        self.noise = (float(p["sigma"]) * rng.standard_normal(draws)).tolist() \
            if w.kind == "noise" else None
        prob = float(p.get("probability", 1.0))
        self.lost = ([True] * draws if prob >= 1.0 else (rng.random(draws) < prob).tolist()) \
            if w.kind == "dropout" else None

    def __call__(self, k: int, x: float) -> float:
        if k < self.ka or k >= self.kb:
            if k < self.ka:
                self.last = x
            return x
        kind = self.kind
        if kind == "stuck":
            if self.held is None:       # a window from the run's start holds its first value
                self.held = x if self.last is None else self.last
            return self.held
        if kind == "dropout":
            if self.lost[k - self.ka] and self.last is not None:
                return self.last
            self.last = x
            return x
        if kind == "bias":
            return x + self.bias
        if kind == "gain":
            return x * self.gain
        if kind == "noise":
            return x + self.noise[k - self.ka]
        return self.constant             # nan, value (and an override)


_isfinite = math.isfinite


class NotFinite(ArithmeticError):
    """A fault's stage made a finite value inf or NaN (its message names the fault)."""


class _Column:
    """The manipulator of one column: ``callback`` is what the loops call."""

    def __init__(self, spec: ColumnSpec, t0: float, h: float):
        self.spec = spec
        self.name = spec.name
        self.function = f"manipulator {spec.name}"
        self.stages = [_Stage(w) for w in spec.stages]
        self.t0, self.h = t0, h
        self.src = None if spec.source is None else spec.source * 8
        self.dst = spec.column * 8
        self.base = spec.base
        self.error: Optional[BaseException] = None
        self.time: Optional[float] = None
        self.callback = CALLBACK(self._call)

    def _call(self, component, vr, n, row) -> int:
        try:
            t = c_double.from_address(row).value
            k = round((t - self.t0) / self.h)
            x = self.base if self.src is None else c_double.from_address(row + self.src).value
            for stage in self.stages:
                y = stage(k, x)
                if not _isfinite(y) and _isfinite(x) and stage.kind != "nan":
                    raise NotFinite(f"{stage.what} made {y!r} of {x!r} at t = {t:.6g} s; give "
                                    "a smaller parameter (kind nan injects NaN)")
                x = y
            c_double.from_address(row + self.dst).value = x
            return 0
        except BaseException as err:     # noqa: BLE001 - never across the C frame
            self.error = err
            return 3

    def fail(self, function: str, status: int, during=None, cls=FMUFailure):
        """As :meth:`cosim.core.fmu.Slave.fail`: the error to raise (``cls``)."""
        why = (str(self.error) if isinstance(self.error, NotFinite) else
               f"{type(self.error).__name__}: {self.error}" if self.error else "no reason given")
        return cls("master", function, status, self.time, why, during or "")


class Held(_Column):
    """A column the master holds at a constant (a failed instance's fail-safe output)."""

    def __init__(self, name: str, column: int, value: float):
        super().__init__(ColumnSpec(name=name, column=column, source=None, base=value), 0.0, 1.0)


class Runtime:
    """The manipulators of one run, one per column, with fresh state (their state -- held
    values, draws -- is the run's)."""

    def __init__(self, plan_: Plan, experiment):
        self.plan = plan_
        self.columns = {s.name: _Column(s, experiment.start_time, experiment.step)
                        for s in plan_.specs}
