"""Co-simulation of the exoskeleton system, in two layers (cosim/README.md):

* :mod:`cosim.core` — the FMI core: SSP system, FMU slaves, master and compiled exchange,
  contract, errors, output, monolithic reference;
* :mod:`cosim.studies` — studies on it: scenarios, the paper's protocol, sweeps, tunings.

The command lines are ``python cosim/run.py``, ``cosim/sweep.py``, ``cosim/tune.py``, or
``exo-cosim run|sweep|tune``.
"""
