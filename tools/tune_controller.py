"""Tune the direct force controller on the default plant; regenerate its tuned_gains.toml.

    .venv/bin/python tools/tune_controller.py             # tune, write the file (a few minutes)
    .venv/bin/python tools/tune_controller.py --report    # RMS of the values now in the file
    .venv/bin/python tools/tune_controller.py --out F     # write somewhere else
    .venv/bin/python tools/tune_controller.py --reuse F   # keep steps 1-2 of F, redo step 3
    .venv/bin/python tools/tune_controller.py --zn        # the Ziegler-Nichols PD: zn_gains.toml

The same command as ``exo-cosim tune controller`` (:mod:`cosim.cli.tune_controller`); this
path stays because the gains files it writes name it. The method and its simulations are
:mod:`cosim.studies.tuning` (on the one monolithic loop, :func:`cosim.exo.monolithic.closed_loop`).
"""
import sys

from cosim import startup

startup.guard(__name__, "tune_controller.py")   # a Ctrl-C while importing: one line, 130
from cosim.cli.tune_controller import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(startup.run(main))
