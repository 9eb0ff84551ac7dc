"""The variables of a system: every instance's model variables as one table (any FMUs).

:func:`variables` lists ``instance.variable`` with causality, variability, type, unit, start,
min, max and description, read from each FMU's model description (the unit from the variable
or its declared type); :func:`column_units` gives the unit of each recorded column. Used by
``exo-cosim vars``, ``exo-cosim plot`` (axis labels), the results' unit sidecar and the Python
API (:mod:`cosim.api`). Nothing here knows which FMUs the system holds.
"""
from __future__ import annotations

import fnmatch
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence

from .errors import ConfigurationError
from .ssp import SystemSpec

__all__ = ["Variable", "variables", "column_units", "FIELDS"]

#: the fields of a row, in the order the tables print them
FIELDS = ("name", "causality", "variability", "type", "unit", "start", "min", "max",
          "description")


@dataclass(frozen=True)
class Variable:
    """One model variable of one instance, as ``instance.variable``."""

    name: str
    causality: str
    variability: str
    type: str
    unit: str
    start: Optional[str]
    min: Optional[str]
    max: Optional[str]
    description: str
    connected: str = ""      # "from X" for a connected input, "to N" for an output read by N

    @property
    def instance(self) -> str:
        return self.name.split(".", 1)[0]


def _unit(v) -> str:
    unit = getattr(v, "unit", None)
    if not unit and getattr(v, "declaredType", None) is not None:
        unit = getattr(v.declaredType, "unit", None)
    return unit or ""


def _text(x) -> Optional[str]:
    return None if x is None else str(x)


def variables(system: SystemSpec, patterns: Sequence[str] = (),
              causality: Sequence[str] = ()) -> List[Variable]:
    """The variables of every instance (system order, model-description order) whose
    ``instance.variable`` matches one of the shell-style ``patterns`` (all without any; a
    pattern without a dot or wildcard is an instance name: ``plant`` lists ``plant.*``) and
    whose causality is one of ``causality`` (all without any). A pattern that matches nothing
    is refused, naming the close matches."""
    sources = {(c.end_element, c.end_connector): f"{c.start_element}.{c.start_connector}"
               for c in system.connections}
    readers: Dict[tuple, int] = {}
    for c in system.connections:
        key = (c.start_element, c.start_connector)
        readers[key] = readers.get(key, 0) + 1
    rows = []
    for inst, archive in system.components.items():
        for v in archive.md.modelVariables:
            key = (inst, v.name)
            link = (f"from {sources[key]}" if key in sources else
                    f"to {readers[key]} input(s)" if key in readers else "")
            rows.append(Variable(f"{inst}.{v.name}", v.causality, v.variability, v.type,
                                 _unit(v), _text(v.start), _text(v.min), _text(v.max),
                                 v.description or "", link))
    globs = [p if any(ch in p for ch in "*?[.") else f"{p}.*" for p in patterns]
    for pattern, glob in zip(patterns, globs):
        if not any(fnmatch.fnmatchcase(r.name, glob) for r in rows):
            import difflib
            close = difflib.get_close_matches(pattern, [r.name for r in rows]
                                              + list(system.components), n=3)
            hint = f"; did you mean {', '.join(close)}?" if close else ""
            first = next(iter(system.components), "INSTANCE")
            raise ConfigurationError(
                f"no variable matches {pattern!r}{hint} (instances: "
                f"{', '.join(system.components)}; patterns are shell-style, e.g. '{first}.*' "
                "or '*.NAME')")
    known = {"parameter", "calculatedParameter", "input", "output", "local", "independent"}
    unknown = [c for c in causality if c not in known]
    if unknown:
        raise ConfigurationError(f"unknown causality {', '.join(map(repr, unknown))}; choose "
                                 f"from {', '.join(sorted(known))}")
    return [r for r in rows
            if (not globs or any(fnmatch.fnmatchcase(r.name, g) for g in globs))
            and (not causality or r.causality in causality)]


def column_units(system: SystemSpec, columns: Sequence[str]) -> Dict[str, str]:
    """``column -> unit`` for recorded columns (``time`` in s; "" where the FMU gives none)."""
    units = {"time": "s"}
    for col in columns:
        if col == "time":
            continue
        inst, _, name = col.partition(".")
        archive = system.components.get(inst)
        v = archive.variables.get(name) if archive is not None else None
        units[col] = _unit(v) if v is not None else ""
    return units
