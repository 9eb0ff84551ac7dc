"""Small command lines on the core: ``exo-cosim vars`` (a system's variables) and
``exo-cosim plot`` (results files), beside ``run``, ``sweep`` and ``tune``
(:mod:`cosim.entry`)."""
