"""Plot result files: chosen variables against time, one panel each, other runs overlaid.

    exo-cosim plot out/default                              # the folder's results file
    exo-cosim plot out/default/results.csv plant.shoulder.qM human.shoulder.qH
    exo-cosim plot out/default 'plant.*.THM' --compare out/load10 --out thm.png

RESULTS is a results.csv or results.parquet (as ``run`` writes them), or a folder holding one.
VARIABLES are column names or shell-style patterns (default: the wearer's and the arm's joint
angles, the interaction torques and the voltages where the file has them, else its first six
columns). ``--compare`` (repeatable) draws the same variables of other result files on the
same panels; a variable a compared file lacks is said, not drawn. Units come from the results'
sidecar ``results.units.json`` where it exists. Writes a PNG (default: plot.png beside
RESULTS), and prints its path. Exit status 0, or 2 with one line (a missing or unreadable
file, a variable no file has).
"""
from __future__ import annotations

import argparse
import fnmatch
import json
import sys
from pathlib import Path

from cosim.core.output import UNITS_SIDECAR          # results.units.json

from .common import Parser

PROG = "exo-cosim plot"

#: the default panels where a file has them (the testbed's system)
DEFAULT = ("*.shoulder.qH", "*.shoulder.qM", "*.elbow.qH", "*.elbow.qM", "plant.*.THM",
           "controller.*.U")


class PlotError(ValueError):
    pass


def _parser():
    p = Parser(prog=PROG, description=__doc__.split("\n\n")[0],
               formatter_class=argparse.RawDescriptionHelpFormatter,
               epilog=__doc__.split("\n\n", 1)[1])
    p.add_argument("results", metavar="RESULTS", help="results file or the folder holding it")
    p.add_argument("variables", nargs="*", metavar="VARIABLE", help="columns or patterns")
    p.add_argument("--compare", action="append", default=[], metavar="OTHER",
                   help="another results file or folder to overlay (repeatable)")
    p.add_argument("--out", metavar="PNG", help="image to write (default: plot.png beside "
                                                "RESULTS)")
    return p


def results_file(path: str) -> Path:
    """The results file named, or the one in the folder named."""
    p = Path(path)
    if p.is_dir():
        found = [p / n for n in ("results.csv", "results.parquet") if (p / n).is_file()]
        if not found:
            raise PlotError(f"{p} holds no results.csv or results.parquet; give a results "
                            "file or the --out folder of a run")
        return found[0]
    if not p.is_file():
        raise PlotError(f"{p} not found; give a results file or the --out folder of a run")
    if p.suffix not in (".csv", ".parquet"):
        raise PlotError(f"{p} is not a .csv or .parquet results file")
    return p


def _header(path: Path):
    if path.suffix == ".parquet":
        import pyarrow.parquet as pq
        try:
            return list(pq.read_schema(str(path)).names)
        except Exception as err:          # pyarrow raises its own error types
            raise PlotError(f"{path}: not a readable Parquet file ({err})") from None
    with open(path, encoding="utf-8-sig") as fh:
        header = fh.readline().strip().split(",")
    if not header or header[0] != "time":
        raise PlotError(f"{path}: the first column is not 'time'; is it a results file?")
    return header


def units_of(path: Path) -> dict:
    side = path.parent / UNITS_SIDECAR
    try:
        return json.loads(side.read_text())["columns"] if side.is_file() else {}
    except (ValueError, KeyError, TypeError, OSError):
        return {}


def pick(header, patterns, strict=True):
    """The columns of ``header`` that the patterns name (in pattern order, each once)."""
    cols = [c for c in header if c != "time"]
    chosen = []
    for pat in patterns:
        hits = [c for c in cols if fnmatch.fnmatchcase(c, pat)]
        if not hits and strict:
            import difflib
            close = difflib.get_close_matches(pat, cols, n=3)
            shown = ", ".join(cols[:8]) + (", ..." if len(cols) > 8 else "")
            hint = (f"; did you mean {', '.join(close)}?" if close else
                    f"; the file has {shown} (names or patterns such as 'plant.*')")
            raise PlotError(f"no column matches {pat!r}{hint}")
        chosen += [c for c in hits if c not in chosen]
    return chosen


def plot(results, variables=(), compare=(), out=None) -> Path:
    from cosim.core.output import _pyplot, envelope, read_results
    files = [results_file(results)] + [results_file(c) for c in compare]
    headers = [_header(f) for f in files]
    cols = (pick(headers[0], variables) if variables else
            pick(headers[0], DEFAULT, strict=False) or [c for c in headers[0][1:7]])
    if not cols:
        raise PlotError(f"{files[0]} has no column but time")
    units = units_of(files[0])
    plt = _pyplot()
    fig, axes = plt.subplots(len(cols), 1, figsize=(10, 1.9 * len(cols) + 0.8), sharex=True,
                             squeeze=False)
    missing = []
    for f, header in zip(files, headers):
        have = [c for c in cols if c in header]
        missing += [f"{f}: {c}" for c in cols if c not in header]
        if not have:
            continue
        try:
            names, data = read_results(f, ["time"] + have)
        except (OSError, ValueError) as err:
            raise PlotError(f"{f}: cannot read it ({err})") from None
        label = f.parent.name or str(f)
        for c in have:
            ax = axes[cols.index(c), 0]
            t, y = envelope(data[:, 0], data[:, names.index(c)])
            ax.plot(t, y, lw=1.0, label=label, ls="-" if f is files[0] else "--")
    for ax, c in zip(axes[:, 0], cols):
        unit = units.get(c, "")
        ax.set_ylabel(f"{c}\n[{unit}]" if unit else c, fontsize=8)
        ax.grid(alpha=0.3)
        if len(files) > 1:
            ax.legend(fontsize=7, loc="upper right")
    axes[-1, 0].set_xlabel("time [s]")
    fig.tight_layout()
    path = Path(out) if out else files[0].parent / "plot.png"
    try:
        fig.savefig(path, dpi=100)
    except OSError as err:
        raise PlotError(f"cannot write {path} ({err.strerror or err}); give --out elsewhere") \
            from None
    finally:
        plt.close(fig)
    for line in missing:
        print(f"{PROG}: note: not in {line}", file=sys.stderr)
    return path


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    try:
        path = plot(args.results, args.variables, args.compare, args.out)
    except PlotError as err:
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0
