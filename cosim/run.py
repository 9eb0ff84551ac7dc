"""Run a scenario or the paper's protocol: the command line of :mod:`cosim.cli.run`.

    python cosim/run.py --help        (the same as: exo-cosim run --help)
"""
import sys

from cosim import startup

startup.guard(__name__, "run.py")   # a Ctrl-C while importing: one line, 130
from cosim.cli.run import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(startup.run(main))
