"""The FMI core: systems (SSP), FMU slaves, the master and its compiled exchange, the
interface contract, errors, result output and the monolithic reference loop.

Nothing here knows of scenarios, the paper's protocol, sweeps or tunings: those are
:mod:`cosim.studies`, built on this layer.
"""
