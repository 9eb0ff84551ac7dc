"""What the small command lines share: a one-line-error parser and the system to read."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path


class Parser(argparse.ArgumentParser):
    """argparse with its errors as one line (exit status 2), naming the command."""

    def error(self, message):
        print(f"{self.prog}: error: {message} (see --help)", file=sys.stderr)
        sys.exit(2)


def read_system(ssp_path: str | None, controller: str | None = None):
    """The SSP (the testbed's fmus/ExoSystem.ssp by default), with ``controller`` swapped in."""
    from cosim.exo import system as exo
    system = exo.read(Path(ssp_path) if ssp_path else exo.DEFAULT_SSP)
    if controller:
        exo.replace_component(system, "controller", Path(controller))
    return system


def quiet_pipe(main):
    """Run ``main()``; a reader that closed the pipe early (``| head``) ends it quietly."""
    import os
    try:
        return main()
    except BrokenPipeError:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())    # no second error when Python flushes at exit
        return 0
