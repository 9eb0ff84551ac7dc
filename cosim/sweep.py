"""Sweeps over parameters on a local pool or Dask: the command line of :mod:`cosim.cli.sweep`.

    python cosim/sweep.py --help      (the same as: exo-cosim sweep --help)
"""
import sys

from cosim import startup

startup.guard(__name__, "sweep.py")   # a Ctrl-C while importing: one line, 130
from cosim.cli.sweep import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(startup.run(main))
