"""The testbed's command lines, one module per command, all of one shape: a parser whose
errors are one line (exit status 2, :class:`cosim.cli.common.Parser`), then the study called.

* :mod:`cosim.cli.entry`: ``exo-cosim SUBCOMMAND`` (pyproject.toml's console script);
* :mod:`cosim.cli.run`: ``run`` (``python cosim/run.py``): a scenario, or the protocols
  ``paper`` (:mod:`cosim.cli.paper`, with ``--sensitivity`` and ``--adaptation``) and
  ``faults`` (:mod:`cosim.cli.faults`);
* :mod:`cosim.cli.sweep`: ``sweep`` (``python cosim/sweep.py``);
* :mod:`cosim.cli.tune`: ``tune {pd,fuzzy,controller}`` (``python cosim/tune.py``);
  ``tune controller`` (:mod:`cosim.cli.tune_controller`) is the controller's own design
  (``python tools/tune_controller.py``);
* :mod:`cosim.cli.vars`, :mod:`cosim.cli.plot`: ``vars`` (a system's variables) and ``plot``
  (result files).

The studies (:mod:`cosim.studies`) hold the computation; nothing here computes a result.
"""
