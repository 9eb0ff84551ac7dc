"""What one run produced (:class:`RunResult`: its rows, how it ended, what it measured) and
which columns a system's run records (:func:`output_columns`)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Tuple

import numpy as np

from .errors import CosimError
from .settings import Experiment, _close
from .ssp import SystemSpec

__all__ = ["RunResult", "output_columns"]


@dataclass
class RunResult:
    """What one run produced. ``data`` holds the complete rows (all of them, or those before
    the failure); ``failure`` is the :class:`FMUFailure` that stopped the run, if any."""

    columns: List[str]
    data: np.ndarray
    experiment: Experiment
    parameters: Dict[str, Dict[str, object]]
    steps: int = 0
    wall_time_s: float = 0.0
    init_time_s: float = 0.0
    failure: Optional[CosimError] = None      # FMUFailure or TimeLimitExceeded
    messages: Dict[str, List[Tuple[int, str, str]]] = field(default_factory=dict)
    sources: Dict[str, str] = field(default_factory=dict)
    #: real-time mode: the pacing factor, and per communication point the lateness [s] of
    #: its exchange against its frame start ``start + k h / factor``; overrun steps
    realtime: Optional[float] = None
    lateness: Optional[np.ndarray] = None
    overruns: int = 0
    #: real-time mode: the scheduling the stepping loop really had (:mod:`cosim.core.rtsched`:
    #: policy, priority, CPUs, memory locked, what was requested and refused)
    scheduling: Optional[dict] = None
    #: which stepping loop ran: "compiled" (cosim/core/exchange.c; "compiled, GIL released" when
    #: an FMU is not a pythonfmu FMU) or "python" (the fallback)
    exchange: str = ""
    #: inputs not set because they held those values already (``Master(skip_unchanged=True)``),
    #: over the stepping loop
    inputs_skipped: int = 0
    #: complete rows computed (``len(data)`` unless the rows were streamed to a sink)
    rows: int = 0
    #: the columns a results file holds (``Master(record=...)``); empty: all of ``columns``
    recorded: List[str] = field(default_factory=list)
    #: the timed events and the faults of the run (cosim/core/manipulators.py), as
    #: metrics.json lists them: each with the communication point it acts at and ``applied``
    events: List[dict] = field(default_factory=list)
    faults: List[dict] = field(default_factory=list)
    #: instances the run went on without (``Master(fail_safe=...)``): instance, time, step,
    #: their failure, the outputs held
    continued: List[dict] = field(default_factory=list)

    @property
    def time(self) -> np.ndarray:
        return self.data[:, 0]

    def __getitem__(self, column: str) -> np.ndarray:
        try:
            return self.data[:, self.columns.index(column)]
        except ValueError:
            raise KeyError(f"no column {column!r}{_close(column, self.columns)}") from None

    @property
    def real_time_factor(self) -> float:
        simulated = self.steps * self.experiment.step
        return simulated / self.wall_time_s if self.wall_time_s > 0 else math.inf


def output_columns(system: SystemSpec) -> List[Tuple[str, str, str]]:
    """``(instance, variable, FMI type)`` of the recorded columns after ``time``: every Real
    output of every instance (system order, model-description order), then the Integer and
    Boolean outputs (recorded as floats)."""
    real = [(i, v.name, v.type) for i, a in system.components.items() for v in a.outputs
            if v.type == "Real"]
    other = [(i, v.name, v.type) for i, a in system.components.items() for v in a.outputs
             if v.type in ("Integer", "Enumeration", "Boolean")]
    return real + other
