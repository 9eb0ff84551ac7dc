"""Real-time pacing of the stepping loop: communication point k is exchanged at wall time
``start + k frame`` (:class:`Pacer`); what the kernel gives the loop while it runs is
:mod:`cosim.core.rtsched`'s."""
from __future__ import annotations

import gc
import time as _time

import numpy as np

__all__ = ["Pacer"]


class Pacer:
    """Real-time mode: communication point k is exchanged at wall time ``start + k frame``
    (sleep, then spin the last :data:`SPIN_S`, at most a third of the frame, so that a
    real-time loop always leaves most of each frame to the other tasks; garbage collection
    paused). Records each point's lateness; a step whose exchange and doStep end after the
    next frame started is an overrun (``on_overrun(k, t, over_s, frame_s)`` is told)."""

    #: sleep until this close to a frame start, then spin (time.sleep overshoots ~0.1 ms)
    SPIN_S = 3e-4

    def __init__(self, frame: float, n: int, on_overrun=None):
        self.frame, self.n, self.on_overrun = frame, n, on_overrun
        self.spin = min(self.SPIN_S, frame / 3)
        self.late = np.zeros(n + 1)
        self.overruns = 0
        self._gc = gc.isenabled()

    def start(self) -> float:
        gc.disable()
        self.t_start = _time.perf_counter() + self.frame   # the first frame: one from now
        return self.t_start

    def wait(self, k: int) -> None:
        perf = _time.perf_counter
        self._target = target = self.t_start + k * self.frame
        ahead = target - perf()
        if ahead > self.spin:
            _time.sleep(ahead - self.spin)
        while perf() < target:     # ends by the target: at most self.spin after a sleep
            pass
        self.late[k] = perf() - target

    def done(self, k: int, t: float) -> None:
        if k < self.n:
            over = _time.perf_counter() - (self._target + self.frame)
            if over > 0.0:
                self.overruns += 1
                if self.on_overrun is not None:
                    self.on_overrun(k, t, over, self.frame)

    def stop(self) -> None:
        if self._gc:
            gc.enable()
