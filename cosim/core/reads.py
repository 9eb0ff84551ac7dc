"""What the stepping loop reads: the recorded variables (``record=``) and the outputs the
exchange gets.

``Master(record=PATTERNS)`` records ``time`` and the columns matching the shell-style
``PATTERNS`` (``plant.*.qM``, ``supervisor.tripped``; ``cosim/run.py --record``, a scenario's
``record = [...]``, ``api.Simulation.run(record=...)``); without it every output is recorded,
as before. An output is then *got* (``fmi2GetReal`` / ``fmi2GetInteger`` /
``fmi2GetBoolean`` in the stepping loop and in initialization) only when something reads it:

* a connection (it is the source of one),
* the recorder (it is recorded),
* a fault (it is the output a fault acts on; a fault on a connection reads its source, which
  is connected anyway),
* the caller's ``reads=`` (patterns): what the run's summary and story read (RMS of
  q_H - q_M and T_HM, the supervisor's trip, the peak |F_HM|, a bridge's counters;
  :data:`cosim.studies.scenarios.SUMMARY_READS`) and, with ``--live``, the live view.

Every other output is *skipped*: not got, and not a column of the run's rows
(``RunResult.columns``). A get of an instance whose every output is skipped is not made. The
parameters events change are read back as before (``plan.recorded``). Skipping reads changes
no value that is got: an FMU's outputs do not depend on being read (FMI 2.0), so the
recorded columns are bit-identical with skipping on and off (tests/test_cosim_reads.py).
``skip_reads=False`` (or ``EXO_COSIM_SKIP_READS=0``) gets every output, to compare.
"""
from __future__ import annotations

import fnmatch
import os
from typing import Iterable, List, Sequence, Set, Tuple

from .errors import ConfigurationError

__all__ = ["SKIP_READS_ENV", "skip_reads_default", "patterns", "outputs_needed", "recorded"]

#: EXO_COSIM_SKIP_READS=0 gets every output by default (to compare)
SKIP_READS_ENV = "EXO_COSIM_SKIP_READS"

_LIST = "list the names with 'exo-cosim vars --causality output'"


def skip_reads_default() -> bool:
    """``Master(skip_reads=None)``: on, unless the environment says ``0``/``off``/``no``."""
    return os.environ.get(SKIP_READS_ENV, "1").strip().lower() not in ("0", "off", "no",
                                                                       "false")


def patterns(record) -> Tuple[str, ...] | None:
    """``record`` as a tuple of patterns: None (record everything), a string of
    comma-separated patterns or a sequence of strings; refused when empty or not strings."""
    if record is None:
        return None
    items = record.split(",") if isinstance(record, str) else record
    if not isinstance(items, (list, tuple)) or not all(isinstance(p, str) for p in items):
        raise ConfigurationError(f"record {record!r}: give names or shell-style patterns of "
                                 "outputs as strings, e.g. 'INSTANCE.*.OUTPUT,INSTANCE.OUTPUT'")
    out = tuple(p.strip() for p in items)
    if not out or any(not p for p in out):
        raise ConfigurationError(f"record {record!r}: an empty name; give names or shell-style "
                                 f"patterns of outputs separated by commas, e.g. "
                                 f"'INSTANCE.*.OUTPUT,INSTANCE.OUTPUT' ({_LIST})")
    return out


def _match(names: Iterable[str], globs: Sequence[str]) -> List[str]:
    return [n for n in names if any(fnmatch.fnmatchcase(n, g) for g in globs)]


def outputs_needed(system, outputs: Sequence[Tuple[str, str]], record, reads=(),
                   faults=()) -> Set[Tuple[str, str]]:
    """The ``(instance, output)`` of ``outputs`` the exchange gets when ``record`` (patterns,
    or None: all) is recorded: the connections' sources, the recorded outputs, the outputs
    faults act on and those matching ``reads`` (patterns; matching nothing is fine)."""
    if record is None:
        return set(outputs)
    names = {f"{i}.{v}": (i, v) for i, v in outputs}
    need = {(c.start_element, c.start_connector) for c in system.connections}
    need |= {names[n] for n in _match(names, tuple(record) + tuple(reads))}
    for f in faults:
        src = str(getattr(f, "target", "")).partition("->")[0].strip()
        if src in names:
            need.add(names[src])
    return need & set(outputs)


def recorded(system, columns: Sequence[str], record) -> List[str]:
    """``time`` and the ``columns`` (the run's, after ``time``) matching ``record``
    (patterns; None: all of them), in the columns' order. A pattern matching none is refused
    in one line: an unknown name (with close matches), or a variable that is not an output."""
    if record is None:
        return list(columns)
    columns = list(columns)
    for p in record:
        if _match(columns[1:], [p]) or p == "time":
            continue
        known = {f"{i}.{v.name}": v for i, a in system.components.items()
                 for v in a.md.modelVariables}
        what = _match(known, [p])
        if what:
            v = known[what[0]]
            article = "an" if v.causality[0] in "aeiou" else "a"
            raise ConfigurationError(f"record {p!r}: {what[0]} is {article} {v.causality}, "
                                     f"not an output; only outputs are recorded ({_LIST})")
        import difflib
        close = difflib.get_close_matches(p, [c for c in columns[1:]], n=3)
        hint = f"; did you mean {', '.join(close)}?" if close else ""
        raise ConfigurationError(f"record {p!r}: no output of the system matches it{hint} "
                                 f"({_LIST}; patterns are shell-style, e.g. 'INSTANCE.*.OUTPUT')")
    return ["time"] + _match(columns[1:], record)
