"""List a system's instances and variables: causality, variability, type, unit, start, range.

    exo-cosim vars                         # every variable of fmus/ExoSystem.ssp
    exo-cosim vars plant                   # one instance
    exo-cosim vars '*.m_load' 'supervisor.F_*'
    exo-cosim vars --causality parameter   # what --set can change (and its range)
    exo-cosim vars --system my.ssp --format csv > variables.csv

PATTERNS are shell-style on ``instance.variable`` (a bare name is an instance). Parameters
are what ``--set INSTANCE.VARIABLE=VALUE`` changes (``tunable`` ones also by a timed
``[[event]]``); an input that no connection drives can be set too. ``connected`` says where
an input comes from, or how many inputs an output feeds. Exit status 0, or 2 with one line
(an unknown pattern or causality, an unreadable SSP).
"""
from __future__ import annotations

import csv
import json
import shutil
import sys

from .common import Parser, quiet_pipe, read_system

PROG = "exo-cosim vars"


def _parser():
    p = Parser(prog=PROG, description=__doc__.split("\n\n")[0],
               formatter_class=__import__("argparse").RawDescriptionHelpFormatter,
               epilog=__doc__.split("\n\n", 1)[1])
    p.add_argument("patterns", nargs="*", metavar="PATTERN",
                   help="instance or instance.variable patterns (default: all)")
    p.add_argument("--system", metavar="SSP", help="SSP archive (default: fmus/ExoSystem.ssp)")
    p.add_argument("--controller", metavar="FMU", help="controller FMU replacing the system's")
    p.add_argument("--causality", action="append", default=[],
                   help="parameter, input, output, ... (repeatable)")
    p.add_argument("--format", choices=("table", "csv", "json"), default="table")
    return p


def _range(r) -> str:
    if r.min is None and r.max is None:
        return ""
    return f"[{r.min if r.min is not None else '-inf'}, {r.max if r.max is not None else 'inf'}]"


def _table(system, rows, out) -> None:
    for inst, src in system.sources.items():
        print(f"{inst}: {src}", file=out)
    print(file=out)
    head = ("variable", "causality", "variability", "type", "unit", "start", "range",
            "connected", "description")
    cells = [(r.name, r.causality, r.variability, r.type, r.unit,
              "" if r.start is None else r.start, _range(r), r.connected, r.description)
             for r in rows]
    widths = [max([len(h)] + [len(c[i]) for c in cells]) for i, h in enumerate(head[:-1])]
    width = shutil.get_terminal_size((160, 24)).columns
    lead = sum(widths) + 2 * len(widths)
    for c in [head] + cells:
        line = "  ".join(x.ljust(w) for x, w in zip(c[:-1], widths)) + "  "
        desc = c[-1]
        room = max(20, width - lead)
        print(line + (desc if len(desc) <= room else desc[:room - 1] + "…"), file=out)
    print(f"\n{len(rows)} variable(s)", file=out)


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    from cosim.core.errors import CosimError
    from cosim.core.variables import variables
    try:
        system = read_system(args.system, args.controller)
        rows = variables(system, args.patterns, args.causality)
    except CosimError as err:
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return 2
    return quiet_pipe(lambda: _print(system, rows, args.format))


def _print(system, rows, fmt) -> int:
    from cosim.core.variables import FIELDS
    out = sys.stdout
    if fmt == "table":
        _table(system, rows, out)
    elif fmt == "csv":
        w = csv.writer(out, lineterminator="\n")
        w.writerow(FIELDS + ("connected",))
        w.writerows([[getattr(r, f) if getattr(r, f) is not None else "" for f in FIELDS]
                     + [r.connected] for r in rows])
    else:
        json.dump([{f: getattr(r, f) for f in FIELDS + ("connected",)} for r in rows], out,
                  indent=1)
        out.write("\n")
    return 0
