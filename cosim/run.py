"""Run a scenario or the paper's protocol: the command line of :mod:`cosim.cli`.

    python cosim/run.py --help        (the same as: exo-cosim run --help)
"""
import sys

from cosim.cli import main

if __name__ == "__main__":
    sys.exit(main())
