"""What the benchmarks share: the timing loop of a slave's ``do_step`` called in Python."""
from __future__ import annotations

import time


def slave_step_ns(slave, vin, rows, h: float) -> list:
    """Set each row into the inputs ``vin`` and time ``do_step(k h, h)`` alone, as
    pythonfmu's C++ layer calls it (no FMI in between); the times [ns]. Every step must
    succeed."""
    ts = []
    clock = time.perf_counter_ns
    set_real, do_step = slave.set_real, slave.do_step
    for k, row in enumerate(rows):
        set_real(vin, row)
        a = clock()
        ok = do_step(k * h, h)
        ts.append(clock() - a)
        assert ok, f"do_step failed at step {k}"
    return ts
