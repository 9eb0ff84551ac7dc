"""What the command lines share: a one-line-error parser, the system to read, and the options
and the ending of the study commands (sweep.py, tune.py)."""
from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from cosim.core import outdir
from cosim.core.errors import ConfigurationError, CosimError
from cosim.studies.errors import SweepError

if TYPE_CHECKING:
    from cosim.core.master import Experiment

#: local worker processes by default: both cores of the project's machines
DEFAULT_WORKERS = max(1, min(2, os.cpu_count() or 1))


class Parser(argparse.ArgumentParser):
    """argparse with its errors as one line (exit status 2), naming the command."""

    def error(self, message):
        print(f"{self.prog}: error: {message} (see --help)", file=sys.stderr)
        sys.exit(2)

    @classmethod
    def from_doc(cls, prog: str, doc: str) -> "Parser":
        """The parser of a command whose --help is ``doc``: its first paragraph the
        description, the rest the epilog, as written."""
        return cls(prog=prog, description=doc.split("\n\n")[0],
                   formatter_class=argparse.RawDescriptionHelpFormatter,
                   epilog=doc.split("\n\n", 1)[1])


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


#: the longest wait for a Dask scheduler and its workers accepted [s]
MAX_CONNECT_TIMEOUT = 3600.0


def check_common(prog: str, workers, timeout: float, scheduler=None) -> None:
    """The options sweep.py and tune.py share, checked before any work."""
    if workers is not None and workers < 0:
        raise ConfigurationError(f"--workers {workers}: give a whole number of local worker "
                                 "processes >= 1, or 0 to run in this process")
    if not (math.isfinite(timeout) and 0 < timeout <= MAX_CONNECT_TIMEOUT):
        raise ConfigurationError(f"--timeout {timeout!r}: give seconds > 0 and at most "
                                 f"{MAX_CONNECT_TIMEOUT:g} to wait for the Dask scheduler")
    if scheduler and workers is not None:
        raise ConfigurationError("give --workers (local pool) or --scheduler (Dask), not both")


def check_out(out: Path) -> Path:
    """The output folder, created now (before any run) and locked for this command
    (:func:`cosim.core.outdir.lock`); a file or a path under one refused."""
    try:
        return outdir.check_out(out)
    except ConfigurationError as err:
        raise SweepError(str(err)) from None


def out_option(value, default) -> Path:
    """``--out`` (``default`` when not given); ``--out ""`` refused."""
    try:
        return outdir.out_option(value, default)
    except ConfigurationError as err:
        raise SweepError(str(err)) from None


def step_warning(prog: str, experiment: "Experiment") -> None:
    """A step coarser than 10 ms (the design's 1 ms x 10) is warned about."""
    from cosim.exo.system import DESIGN_STEP
    if experiment.step > 10 * DESIGN_STEP:
        print(f"{prog}: warning: the step {experiment.step:g} s is "
              f"{experiment.step / DESIGN_STEP:g}x the design's {DESIGN_STEP * 1e3:g} ms; the "
              "controller and the stiff interaction spring are tuned for 1 ms: expect poor "
              "tracking", file=sys.stderr)


def run_command(prog: str, body, interrupted: str = "interrupted") -> int:
    """A study command's body: what it refuses (CosimError) is one line on stderr and exit
    status 2, Ctrl-C one line and 130, SIGTERM the same line and 143 (sweep.py and tune.py;
    the worker processes are ended first, :mod:`cosim.studies.stopping`); the output folder's
    lock (taken by :func:`check_out`) released on every path."""
    from cosim.studies import stopping
    try:
        with outdir.session(), stopping.Signals():
            return body()
    except CosimError as err:
        print(f"{prog}: error: {' '.join(str(err).split())}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as err:
        sig = getattr(err, "signal", "SIGINT")
        verb = "interrupted" if sig == "SIGINT" else f"terminated ({sig})"
        print(f"{prog}: {interrupted.replace('interrupted', verb, 1)}", file=sys.stderr)
        return stopping.STATUS.get(sig, 130)
