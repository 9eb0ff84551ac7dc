"""Studies on the FMI core (:mod:`cosim.core`): scenarios, the paper's protocol and its
sensitivity study, parameter sweeps on a local pool or Dask, and the controller tunings.
"""
