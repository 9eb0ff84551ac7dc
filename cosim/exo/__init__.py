"""What the exoskeleton system adds on top of the generic FMI core (:mod:`cosim.core`): how a
run of it is told to a person (:mod:`cosim.exo.story`; the supervisor's codes by name,
:mod:`cosim.exo.decode`)."""
