"""Recorded motor voltages for replay (no FMI): a CSV ``time, shoulder.U, elbow.U`` [s, V].

Zero-order hold: ``U(t)`` is the last sample at or before ``t`` (a drive applies a command
until the next one); before the first sample the first value, after the last the last value.
"""
from __future__ import annotations

import bisect
from array import array

try:                                    # as a package module
    from .voltagereplay_model_common import check_series, read_series
except ImportError:                     # as the FMU's top-level module
    from voltagereplay_model_common import check_series, read_series

COLUMNS = ("time", "shoulder.U", "elbow.U")


class ReplayError(ValueError):
    """The voltage recording is unusable."""


class VoltageRecording:
    """The samples as three ``array('d')`` (8 bytes a value: 1e6 rows take 24 MB; a list of
    floats takes 32 bytes a value)."""

    def __init__(self, time, U1, U2, source="recording"):
        check_series(source, ReplayError, time, U1, U2)
        self.time, self.U1, self.U2 = (v if isinstance(v, array) else array("d", v)
                                       for v in (time, U1, U2))

    def sample(self, t: float):
        k = bisect.bisect_right(self.time, t + 1e-12) - 1
        k = min(max(k, 0), len(self.time) - 1)
        return self.U1[k], self.U2[k]


def load(path: str, U_max: float) -> VoltageRecording:
    """Read the CSV row by row (never the whole file at once); a UTF-8 byte-order mark
    (as spreadsheet programs write) is accepted."""
    def within_U_max(line, values):
        if abs(values[1]) > U_max or abs(values[2]) > U_max:
            raise ReplayError(f"{path}, line {line}: voltage beyond U_max = {U_max:g} V: "
                              f"{values[1:]}")

    return VoltageRecording(*read_series(path, COLUMNS, ReplayError, "voltage recording",
                                         check_row=within_U_max), source=path)
