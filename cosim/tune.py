"""PD and fuzzy tuning at scale: the command line of :mod:`cosim.studies.tune`.

    python cosim/tune.py --help       (the same as: exo-cosim tune --help)
"""
import sys

from cosim.studies.tune import main

if __name__ == "__main__":
    sys.exit(main())
