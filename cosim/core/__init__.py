"""The generic FMI 2.0 co-simulation core: systems of any FMUs (SSP), FMU slaves, the master
and its compiled exchange, manipulators (events, faults), errors, result output (and its
writer process), variables and real-time scheduling.

Nothing here knows of the exoskeleton system (its FMUs, variables, contract, monolithic
reference and run summary: :mod:`cosim.exo`) or of scenarios, the paper's protocol, sweeps or
tunings (:mod:`cosim.studies`); ``tests/test_core_is_generic.py`` checks it.
"""
