"""Sweeps over parameters on a local pool or Dask: the command line of :mod:`cosim.studies.sweep`.

    python cosim/sweep.py --help      (the same as: exo-cosim sweep --help)
"""
import sys

from cosim.studies.sweep import main

if __name__ == "__main__":
    sys.exit(main())
