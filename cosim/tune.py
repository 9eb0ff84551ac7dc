"""PD and fuzzy tuning at scale, and the controller's own design: the command line of
:mod:`cosim.cli.tune`.

    python cosim/tune.py --help       (the same as: exo-cosim tune --help)
"""
import sys

from cosim import startup

startup.guard(__name__, "tune.py")   # a Ctrl-C while importing: one line, 130
from cosim.cli.tune import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(startup.run(main))
