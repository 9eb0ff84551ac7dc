"""Recorded motor voltages for replay (no FMI): a CSV ``time, shoulder.U, elbow.U`` [s, V].

Zero-order hold: ``U(t)`` is the last sample at or before ``t`` (a drive applies a command
until the next one); before the first sample the first value, after the last the last value.
"""
from __future__ import annotations

import bisect
import csv
import math

COLUMNS = ("time", "shoulder.U", "elbow.U")


class ReplayError(ValueError):
    """The voltage recording is unusable."""


class VoltageRecording:
    def __init__(self, time, U1, U2, source="recording"):
        if len(time) < 1:
            raise ReplayError(f"{source}: no samples; it needs a header "
                              f"{','.join(COLUMNS)} and at least one row")
        for k in range(1, len(time)):
            if not time[k] > time[k - 1]:
                raise ReplayError(f"{source}: time must increase strictly, but sample {k + 1} "
                                  f"(t = {time[k]!r} s) follows t = {time[k - 1]!r} s")
        self.time, self.U1, self.U2 = list(time), list(U1), list(U2)

    def sample(self, t: float):
        k = bisect.bisect_right(self.time, t + 1e-12) - 1
        k = min(max(k, 0), len(self.time) - 1)
        return self.U1[k], self.U2[k]


def load(path: str, U_max: float) -> VoltageRecording:
    try:
        with open(path, newline="") as fh:
            rows = list(csv.reader(fh))
    except OSError as err:
        raise ReplayError(f"cannot read the voltage recording {path!r}: {err.strerror}; give "
                          "the path of a CSV file with columns time, shoulder.U, elbow.U") from None
    if not rows:
        raise ReplayError(f"{path}: the file is empty")
    header = [h.strip() for h in rows[0]]
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise ReplayError(f"{path}: missing column(s) {', '.join(missing)} (found "
                          f"{', '.join(header)})")
    idx = [header.index(c) for c in COLUMNS]
    cols = ([], [], [])
    for line, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        try:
            values = [float(row[i]) for i in idx]
        except (ValueError, IndexError):
            raise ReplayError(f"{path}, line {line}: expected numbers in columns "
                              f"{', '.join(COLUMNS)}, got {row}") from None
        if not all(math.isfinite(v) for v in values):
            raise ReplayError(f"{path}, line {line}: a value is not finite: {values}")
        if abs(values[1]) > U_max or abs(values[2]) > U_max:
            raise ReplayError(f"{path}, line {line}: voltage beyond U_max = {U_max:g} V: "
                              f"{values[1:]}")
        for col, v in zip(cols, values):
            col.append(v)
    return VoltageRecording(*cols, source=path)
