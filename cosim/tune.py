"""PD and fuzzy tuning at scale: the command line of :mod:`cosim.studies.tune`.

    python cosim/tune.py --help       (the same as: exo-cosim tune --help)
"""
import sys

from cosim import startup

startup.guard(__name__, "tune.py")   # a Ctrl-C while importing: one line, 130
from cosim.studies.tune import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(startup.run(main))
