"""Co-simulation of the exoskeleton system: FMI 2.0 master, SSP system, scenarios, the paper's
protocol. See cosim/README.md; the command line is ``python cosim/run.py``."""
