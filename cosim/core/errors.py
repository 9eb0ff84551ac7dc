"""Errors of the co-simulation master: each one a specific subclass of a built-in error.

The command line (``cosim/run.py``) turns every :class:`CosimError` into one line on stderr:
exit status 2 when the run was refused before the first ``doStep`` (bad scenario, bad
``--set``, missing FMU, bad step or stop time, a parameter an FMU refused at
``exitInitializationMode``), exit status 1 when an FMU failed during the run or the run
exceeded its time limit (the rows computed until then are written), 128 + the signal's
number when a signal stopped it (:class:`Interrupted`: 130 for Ctrl-C, 143 for SIGTERM).
"""
from __future__ import annotations

__all__ = ["CosimError", "ScenarioError", "ConfigurationError", "FMUFileError",
           "SystemStructureError", "FMUCallError", "FMUFailure", "TimeLimitExceeded",
           "Interrupted", "OutputWriteError", "check_keys"]


class CosimError(Exception):
    """Base class: a problem the user can fix, reported as one line without a traceback."""

    exit_status = 2


class ScenarioError(CosimError, ValueError):
    """The scenario is unknown, or its TOML file is malformed or incomplete."""


class ConfigurationError(CosimError, ValueError):
    """A setting is invalid: unknown variable, value out of range, step <= 0, stop < start."""


class FMUFileError(CosimError, FileNotFoundError):
    """An FMU or the SSP archive is missing or unreadable."""


class SystemStructureError(CosimError, ValueError):
    """The SSP system structure does not fit the FMUs (unknown connector, wrong direction)."""


class FMUCallError(CosimError, RuntimeError):
    """An FMI call returned fmi2Discard, fmi2Error or fmi2Fatal.

    Carries the instance name, the FMI function, the status, the communication point and the
    messages the FMU logged, so that the one-line report says who failed, when and why.
    """

    STATUS = {0: "fmi2OK", 1: "fmi2Warning", 2: "fmi2Discard", 3: "fmi2Error",
              4: "fmi2Fatal", 5: "fmi2Pending"}

    def __init__(self, instance: str, function: str, status: int, time: float | None,
                 logged: str = "", during: str = "", verb: str = "returned"):
        self.instance = instance
        self.function = function
        self.status = int(status)
        self.time = time
        self.logged = logged
        self.during = during
        label = self.STATUS.get(self.status, f"status {self.status}")
        when = f" at t = {time:.6g} s" if time is not None else ""
        why = f": {logged}" if logged else " (the FMU logged no message)"
        super().__init__(f"instance '{instance}' failed{when}{during}: {function} {verb} "
                         f"{label}{why}")


class FMUFailure(FMUCallError):
    """An FMU failed after the first ``doStep``: the run stopped, partial results exist."""

    exit_status = 1


class TimeLimitExceeded(CosimError, TimeoutError):
    """The run took longer than its wall-clock limit (``--time-limit``, a sweep's
    ``--run-timeout``) and was stopped between two chunks of steps; partial results exist.

    Has the attributes of :class:`FMUCallError` that a report reads (no instance failed)."""

    exit_status = 1
    STATUS = FMUCallError.STATUS

    def __init__(self, limit: float, time: float, steps: int, n_steps: int, during: str = ""):
        self.instance = self.function = self.status = None
        self.time, self.limit, self.steps, self.logged = time, limit, steps, ""
        if during == " during initialization":
            super().__init__(f"the run reached its wall-clock limit of {limit:g} s during "
                             "initialization, before the first step (an FMU waited for it: "
                             "a HIL peer that does not answer?); give a larger limit, or "
                             "start the peer")
        elif during:
            after = ("before its first row" if time is None else
                     f"after the row at t = {time:.6g} s ({steps} of {n_steps} steps recorded)")
            super().__init__(f"the run would pass its wall-clock limit of {limit:g} s{during} "
                             f"starts and was stopped {after}; give a larger limit or a "
                             "larger real-time factor")
        else:
            super().__init__(f"the run exceeded its wall-clock limit of {limit:g} s and was "
                             f"stopped after the row at t = {time:.6g} s ({steps} of "
                             f"{n_steps} steps recorded); give a larger limit, or look for "
                             "the FMU that is slow")


class Interrupted(CosimError, InterruptedError):
    """The run was stopped by a signal (Ctrl-C: SIGINT, or SIGTERM) between two chunks of
    steps; partial results exist. Exit status 128 + the signal's number (130, 143)."""

    STATUS = FMUCallError.STATUS
    NUMBERS = {"SIGINT": 2, "SIGTERM": 15}

    def __init__(self, signal_name: str, time: float, steps: int, n_steps: int):
        self.instance = self.function = self.status = None
        self.signal = str(signal_name)
        self.time, self.steps, self.logged = time, steps, ""
        self.exit_status = 128 + self.NUMBERS.get(self.signal, 2)
        super().__init__(f"interrupted ({self.signal}) at t = {time:.6g} s ({steps} of "
                         f"{n_steps} steps recorded)")


class OutputWriteError(CosimError, OSError):
    """A results file could not be written to the end (a full disk): the whole rows it
    holds are kept and counted (exit status 1)."""

    exit_status = 1


def check_keys(where: str, table: dict, allowed, error=ScenarioError) -> None:
    """Refuse (``error``) a key of a TOML table that is not ``allowed``, with the close
    matches and the allowed keys."""
    import difflib
    for key in table:
        if key not in allowed:
            close = difflib.get_close_matches(key, sorted(allowed), n=2, cutoff=0.6)
            hint = f"; did you mean {' or '.join(close)}?" if close else ""
            raise error(f"{where}: unknown key {key!r}{hint} (allowed: "
                        f"{', '.join(sorted(allowed))})")
