"""The exoskeleton system on top of the generic FMI core (:mod:`cosim.core`): its SSP
(instances, connections, builder: :mod:`cosim.exo.system`), the controller's contract
(:mod:`cosim.exo.contract`), the monolithic reference of its four models
(:mod:`cosim.exo.monolithic`), its tracking figures (:mod:`cosim.exo.tracking`) and plots
(:mod:`cosim.exo.plots`), and how a run of it is told to a person (:mod:`cosim.exo.story`;
the supervisor's codes by name, :mod:`cosim.exo.decode`)."""
