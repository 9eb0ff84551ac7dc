"""What the FMUs' pure models share (no FMI in here): parameter bounds, recorded series and the
wearer's motion signals.

Shipped into each FMU whose model uses it under a name unique to that FMU, as
``slave_base.py`` is (``plant_fmu/exoplant_model_common.py`` is a symbolic link to this file;
``fmu_common/README.md``):

* :func:`check_bounds`: a parameter against the bounds its dataclass field declares
  (finite, ``min`` with ``strict``, ``max``), raising the model's own error;
* :func:`read_series`: the columns of a CSV time series (a header naming them, one sample a
  row, UTF-8 with or without a byte-order mark), read row by row into ``array('d')`` with
  each refusal naming the file and the line;
* :func:`check_series`: the same rules for columns given directly (equal lengths, enough
  samples, finite values, strictly increasing time);
* :data:`WEARER_MOTION`: the wearer's joint motion, HumanMotion's outputs and the plant's
  inputs they are connected to, described once.
"""
from __future__ import annotations

import csv
import math
from array import array
from itertools import islice
from operator import lt

_isfinite = math.isfinite

#: (name, unit, description) of the wearer's joint motion, in value-reference order: the
#: outputs of HumanMotion and the inputs of the plant they drive
WEARER_MOTION = (
    ("shoulder.qH", "rad", "wearer's shoulder angle, from the downward vertical"),
    ("elbow.qH", "rad", "wearer's elbow angle, relative to the upper arm"),
    ("shoulder.dqH", "rad/s", "wearer's shoulder angular velocity"),
    ("elbow.dqH", "rad/s", "wearer's elbow angular velocity"),
)


def check_bounds(name, value, info, error, word="physical"):
    """Raise ``error`` naming ``name`` and its bound unless ``value`` is a finite number
    within ``info``'s ``min`` (exclusive when ``strict``) and ``max``."""
    if not (isinstance(value, (int, float)) and _isfinite(value)):
        raise error(f"parameter {name} = {value!r} is not finite; give a finite value in "
                    f"{info['unit']}")
    lo, hi = info.get("min"), info.get("max")
    if lo is not None and (value <= lo if info.get("strict") else value < lo):
        rel = ">" if info.get("strict") else ">="
        raise error(f"parameter {name} = {value!r} {info['unit']} is not {word}: it must be "
                    f"{rel} {lo:g} ({info['description']})")
    if hi is not None and value > hi:
        raise error(f"parameter {name} = {value!r} {info['unit']} is not {word}: it must be "
                    f"<= {hi:g} ({info['description']})")


def read_series(path, columns, error, what, min_samples=1, check_row=None):
    """The ``columns`` of the CSV at ``path`` (the first one time, strictly increasing) as
    ``array('d')`` each; other columns are ignored, blank lines skipped. ``check_row(line,
    values)`` may refuse a row by raising. Every refusal is ``error`` naming the file (and
    the line); ``what`` names the recording in the message when the file cannot be read."""
    try:       # utf-8-sig: a byte-order mark (as spreadsheet programs write) is accepted
        with open(path, newline="", encoding="utf-8-sig") as fh:
            return _read(csv.reader(fh), path, columns, error, min_samples, check_row)
    except OSError as err:
        raise error(f"cannot read the {what} {path!r}: {err.strerror}; give the path of a CSV "
                    f"file with columns {', '.join(columns)} (absolute, or relative to the "
                    "working directory)") from None
    except UnicodeDecodeError as err:
        raise error(f"{path}: not UTF-8 text (byte {err.object[err.start]:#04x} at "
                    f"offset {err.start}); save the recording as UTF-8 CSV") from None


def _read(reader, path, columns, error, min_samples, check_row):
    first = next(reader, None)
    if first is None:
        raise error(f"{path}: the file is empty; it needs a header {','.join(columns)} and at "
                    f"least {min_samples} row{'s' if min_samples > 1 else ''}")
    header = [h.strip() for h in first]
    missing = [c for c in columns if c not in header]
    if missing:
        raise error(f"{path}: missing column(s) {', '.join(missing)} (found "
                    f"{', '.join(map(repr, header))}); the header must name "
                    f"{', '.join(columns)}")
    idx = [header.index(c) for c in columns]
    cols = tuple(array("d") for _ in columns)
    time = cols[0]
    for line, row in enumerate(reader, start=2):
        if not row or all(not cell.strip() for cell in row):
            continue
        try:
            values = [float(row[i]) for i in idx]
        except (ValueError, IndexError):
            raise error(f"{path}, line {line}: expected numbers in columns "
                        f"{', '.join(columns)}, got {row}") from None
        if not all(map(_isfinite, values)):
            raise error(f"{path}, line {line}: a value is not finite: {values}")
        if check_row is not None:
            check_row(line, values)
        if time and not values[0] > time[-1]:
            raise error(f"{path}: time must increase strictly, but sample {len(time) + 1} "
                        f"(t = {values[0]!r} s) follows t = {time[-1]!r} s")
        for col, value in zip(cols, values):
            col.append(value)
    return cols


def check_series(source, error, time, *values, min_samples=1):
    """Raise ``error`` naming ``source`` unless ``time`` and the ``values`` columns have
    equal lengths, at least ``min_samples`` samples, finite values and strictly increasing
    times."""
    n = len(time)
    if any(len(col) != n for col in values):
        raise error(f"{source}: columns have different lengths")
    if n < min_samples:
        raise error(f"{source}: needs at least {min_samples} sample"
                    f"{'s' if min_samples > 1 else ''}, has {n}")
    for col in (time, *values):
        if not all(map(_isfinite, col)):
            k = next(k for k in range(n) if not all(_isfinite(c[k]) for c in (time, *values)))
            raise error(f"{source}: sample {k + 1} has a value that is not finite: "
                        f"{tuple(c[k] for c in (time, *values))}")
    if not all(map(lt, time, islice(time, 1, None))):
        k = next(k for k in range(1, n) if not time[k] > time[k - 1])
        raise error(f"{source}: time must increase strictly, but sample {k + 1} "
                    f"(t = {time[k]!r} s) follows t = {time[k - 1]!r} s")
