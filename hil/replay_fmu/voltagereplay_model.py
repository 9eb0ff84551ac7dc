"""Recorded motor voltages for replay (no FMI): a CSV ``time, shoulder.U, elbow.U`` [s, V].

Zero-order hold: ``U(t)`` is the last sample at or before ``t`` (a drive applies a command
until the next one); before the first sample the first value, after the last the last value.
"""
from __future__ import annotations

import bisect
import csv
import math
from array import array

COLUMNS = ("time", "shoulder.U", "elbow.U")


class ReplayError(ValueError):
    """The voltage recording is unusable."""


class VoltageRecording:
    """The samples as three ``array('d')`` (8 bytes a value: 1e6 rows take 24 MB; a list of
    floats takes 32 bytes a value)."""

    def __init__(self, time, U1, U2, source="recording"):
        if len(time) < 1:
            raise ReplayError(f"{source}: no samples; it needs a header "
                              f"{','.join(COLUMNS)} and at least one row")
        for k in range(1, len(time)):
            if not time[k] > time[k - 1]:
                raise ReplayError(f"{source}: time must increase strictly, but sample {k + 1} "
                                  f"(t = {time[k]!r} s) follows t = {time[k - 1]!r} s")
        self.time, self.U1, self.U2 = (v if isinstance(v, array) else array("d", v)
                                       for v in (time, U1, U2))

    def sample(self, t: float):
        k = bisect.bisect_right(self.time, t + 1e-12) - 1
        k = min(max(k, 0), len(self.time) - 1)
        return self.U1[k], self.U2[k]


def load(path: str, U_max: float) -> VoltageRecording:
    """Read the CSV row by row (never the whole file at once); a UTF-8 byte-order mark
    (as spreadsheet programs write) is accepted."""
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            return _read(csv.reader(fh), path, U_max)
    except OSError as err:
        raise ReplayError(f"cannot read the voltage recording {path!r}: {err.strerror}; give "
                          "the path of a CSV file with columns time, shoulder.U, elbow.U") from None
    except UnicodeDecodeError as err:
        raise ReplayError(f"{path}: not UTF-8 text (byte {err.object[err.start]:#04x} at "
                          f"offset {err.start}); save the recording as UTF-8 CSV") from None


def _read(reader, path, U_max) -> VoltageRecording:
    first = next(reader, None)
    if first is None:
        raise ReplayError(f"{path}: the file is empty")
    header = [h.strip() for h in first]
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise ReplayError(f"{path}: missing column(s) {', '.join(missing)} (found "
                          f"{', '.join(map(repr, header))})")
    i0, i1, i2 = (header.index(c) for c in COLUMNS)
    cols = (array("d"), array("d"), array("d"))
    t_col, u1_col, u2_col = cols
    isfinite = math.isfinite
    for line, row in enumerate(reader, start=2):
        if not row or all(not c.strip() for c in row):
            continue
        try:
            t, u1, u2 = float(row[i0]), float(row[i1]), float(row[i2])
        except (ValueError, IndexError):
            raise ReplayError(f"{path}, line {line}: expected numbers in columns "
                              f"{', '.join(COLUMNS)}, got {row}") from None
        if not (isfinite(t) and isfinite(u1) and isfinite(u2)):
            raise ReplayError(f"{path}, line {line}: a value is not finite: {[t, u1, u2]}")
        if abs(u1) > U_max or abs(u2) > U_max:
            raise ReplayError(f"{path}, line {line}: voltage beyond U_max = {U_max:g} V: "
                              f"{[u1, u2]}")
        if t_col and not t > t_col[-1]:
            raise ReplayError(f"{path}: time must increase strictly, but sample {len(t_col) + 1} "
                              f"(t = {t!r} s) follows t = {t_col[-1]!r} s")
        t_col.append(t)
        u1_col.append(u1)
        u2_col.append(u2)
    return VoltageRecording(*cols, source=path)
