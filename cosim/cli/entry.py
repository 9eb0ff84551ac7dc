"""``exo-cosim``: one console command for the testbed's command lines.

    exo-cosim run SCENARIO [OPTIONS]      # what python cosim/run.py does (scenarios, paper)
    exo-cosim sweep [SPEC] [OPTIONS]      # what python cosim/sweep.py does
    exo-cosim tune {pd,fuzzy} [OPTIONS]   # what python cosim/tune.py does
    exo-cosim tune controller [OPTIONS]   # the controller's own design (tools/tune_controller.py)
    exo-cosim vars [PATTERN ...]          # the system's instances and variables, units, ranges
    exo-cosim plot RESULTS [VARIABLE ...] [--compare OTHER]   # plot result files
    exo-cosim --version

Installed by ``make`` (``pip install -e .``, ``pyproject.toml``); it works from any folder:
the scenarios, the FMUs (``fmus/``) and the default outputs (``out/``) are those of the
repository it was installed from. ``exo-cosim SUBCOMMAND --help`` gives every option.
"""
from __future__ import annotations

import sys

SUBCOMMANDS = {
    "run": ("cosim.cli.run", "run a scenario or the paper's protocol (cosim/run.py)"),
    "sweep": ("cosim.cli.sweep", "sweeps over parameters, on a local pool or Dask (cosim/sweep.py)"),
    "tune": ("cosim.cli.tune", "PD and fuzzy tuning at scale, the controller's own design "
                                "(cosim/tune.py)"),
    "vars": ("cosim.cli.vars", "list the system's instances and variables: causality, "
                                    "unit, start, range"),
    "plot": ("cosim.cli.plot", "plot result files, other runs overlaid"),
}


def version() -> str:
    """The installed package's version (pyproject.toml), or the source tree's."""
    try:
        from importlib.metadata import version as _v
        return _v("exo-cosim")
    except Exception:                     # not installed: read pyproject.toml
        import re
        from pathlib import Path
        text = (Path(__file__).resolve().parents[2] / "pyproject.toml").read_text()
        return re.search(r'^version = "([^"]+)"', text, re.M).group(1)


def _usage() -> str:
    lines = [__doc__.split("\n\n")[0].strip(), "", "usage: exo-cosim SUBCOMMAND [OPTIONS]", ""]
    lines += [f"  {name:6s} {text}" for name, (_, text) in SUBCOMMANDS.items()]
    return "\n".join(lines)


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(_usage())
        return 0 if argv else 2
    if argv[0] in ("-V", "--version"):
        print(f"exo-cosim {version()}")
        return 0
    name, rest = argv[0], argv[1:]
    if name not in SUBCOMMANDS:
        import difflib
        close = difflib.get_close_matches(name, SUBCOMMANDS, n=1)
        hint = f"; did you mean {close[0]}?" if close else ""
        print(f"exo-cosim: error: unknown subcommand {name!r}{hint} (one of "
              f"{', '.join(SUBCOMMANDS)}; see exo-cosim --help)", file=sys.stderr)
        return 2
    import importlib
    from cosim import startup
    with startup.starting(f"exo-cosim {name}"):      # a Ctrl-C while importing: one line
        module = importlib.import_module(SUBCOMMANDS[name][0])
    module.PROG = f"exo-cosim {name}"      # messages and --help name the command typed
    return int(startup.run(module.main, rest) or 0)


if __name__ == "__main__":
    sys.exit(main())
