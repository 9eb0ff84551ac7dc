"""Tune the direct force controller on the default plant; regenerate its tuned_gains.toml.

    .venv/bin/python tools/tune_controller.py             # tune, write the file (a few minutes)
    .venv/bin/python tools/tune_controller.py --report    # RMS of the values now in the file
    .venv/bin/python tools/tune_controller.py --out F     # write somewhere else
    .venv/bin/python tools/tune_controller.py --reuse F   # keep steps 1-2 of F, redo step 3
    .venv/bin/python tools/tune_controller.py --zn        # the Ziegler-Nichols PD: zn_gains.toml

The method and its simulations are the package's: :mod:`cosim.studies.tuning` (it runs on the
one monolithic loop, :func:`cosim.exo.monolithic.closed_loop`); this script is its command
line.
"""
import sys

from cosim import startup

startup.guard(__name__, "tune_controller.py")   # a Ctrl-C while importing: one line, 130
from cosim.studies.tuning import main

if __name__ == "__main__":
    sys.exit(startup.run(main))
