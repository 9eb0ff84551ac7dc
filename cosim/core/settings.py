"""The settings of a run and their checks, shared by the master and the command lines: the
experiment (:class:`Experiment`: start, stop, step, algorithm, time base), the values of
``INSTANCE.VARIABLE`` settings (:func:`parse_value`, checked against the model descriptions
by :func:`resolve_settings`) and the one range check of the real-time factor and of the
wall-clock limit (:func:`check_realtime`, :func:`check_time_limit`; a command line passes the
option's name for its message). Needs no FMU instance, only the model descriptions.
"""
from __future__ import annotations

import difflib
import math
from dataclasses import dataclass
from typing import Dict

from . import expr as _expr
from .errors import ConfigurationError
from .ssp import SystemSpec

__all__ = ["Experiment", "ALGORITHMS", "TIME_BASES", "REALTIME_RANGE", "MAX_TIME_LIMIT",
           "check_realtime", "check_time_limit", "parse_value", "resolve_settings"]

ALGORITHMS = ("gauss-seidel", "jacobi")
TIME_BASES = ("float", "ns")
#: the largest spacing of doubles at the run's times, as a fraction of the step, that still
#: counts as representing the step (1e12 s at 1 ms: 1.2e-4 s, the steps alternate)
STEP_RESOLUTION = 1e-6
#: the range of real-time factors accepted (1e-3: a 1 ms step lasts 1 s; 1e3: 1 us)
REALTIME_RANGE = (1e-3, 1e3)
#: the largest wall-clock limit accepted [s] (a week)
MAX_TIME_LIMIT = 7 * 86400.0


def _number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and \
        math.isfinite(value)


def check_realtime(value, option: str | None = None) -> float | None:
    """The real-time factor, None or a number in :data:`REALTIME_RANGE` (the one check of it:
    the master's and the command line's, whose message names ``option``)."""
    if value is None:
        return None
    label = f"{option} {value!r}: " if option else ""
    if not (_number(value) and value > 0):
        raise ConfigurationError(f"{label}the real-time factor must be a number > 0, got "
                                 f"{value!r} (1 = wall-clock pace, 2 = twice as fast)")
    lo, hi = REALTIME_RANGE
    if not lo <= value <= hi:
        raise ConfigurationError(f"{label or f'the real-time factor {value!r}: '}give a factor "
                                 f"in [{lo:g}, {hi:g}] (1 = wall-clock pace, 2 = twice as fast; "
                                 f"{lo:g}: a 1 ms step lasts 1 s)")
    return float(value)


def check_time_limit(value, option: str | None = None) -> float | None:
    """The wall-clock limit, None or seconds in (0, :data:`MAX_TIME_LIMIT`] (the one check of
    it: the master's and the command line's, whose message names ``option``)."""
    if value is None:
        return None
    label = f"{option} {value!r}: " if option else ""
    fix = (f"give seconds of wall-clock time > 0 and at most a week ({MAX_TIME_LIMIT:g} s), "
           "or none")
    if not (_number(value) and value > 0):
        raise ConfigurationError(f"{label}the time limit must be a number of seconds > 0, got "
                                 f"{value!r}: {fix}")
    if value > MAX_TIME_LIMIT:
        raise ConfigurationError(f"{label}the time limit {value:g} s is more than a week: {fix}")
    return float(value)


@dataclass(frozen=True)
class Experiment:
    """Fixed-step experiment: ``currentCommunicationPoint = start_time + k * step``.

    ``time_base = "ns"`` counts the communication points in whole nanoseconds instead,
    ``t_k = (t0_ns + k h_ns) / 1e9`` and ``communicationStepSize = t_{k+1} - t_k`` (in
    doubles), as DNV's libcosim does: the two then hand the FMUs the same times to the last
    bit (the default float form differs from it by one ulp at some points, e.g. 399 of 3001
    communication points at 1 ms).
    """

    start_time: float = 0.0
    stop_time: float = 3.0
    step: float = 1.0e-3
    algorithm: str = "gauss-seidel"
    time_base: str = "float"

    def steps(self) -> int:
        """Number of ``doStep`` calls; refuses a bad step, stop time or algorithm."""
        t0, t1, h = self.start_time, self.stop_time, self.step
        for name, value in (("start time", t0), ("stop time", t1), ("step", h)):
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ConfigurationError(f"the {name} must be a finite number of seconds, "
                                         f"got {value!r}")
        if not h > 0.0:
            raise ConfigurationError(f"the communication step must be > 0 s, got {h!r} s; "
                                     "use e.g. --step 0.001")
        if not t1 > t0:
            raise ConfigurationError(f"the stop time {t1!r} s is not after the start time "
                                     f"{t0!r} s; give --stop-time greater than {t0!r}")
        if self.algorithm not in ALGORITHMS:
            raise ConfigurationError(f"unknown algorithm {self.algorithm!r}; choose one of "
                                     f"{', '.join(ALGORITHMS)}")
        if self.time_base not in TIME_BASES:
            raise ConfigurationError(f"unknown time base {self.time_base!r}; choose one of "
                                     f"{', '.join(TIME_BASES)}")
        if self.time_base == "ns" and (abs(h * 1e9 - round(h * 1e9)) > 1e-6 or
                                       abs(t0 * 1e9 - round(t0 * 1e9)) > 1e-6):
            raise ConfigurationError(f"time base ns needs a start time and a step in whole "
                                     f"nanoseconds, got {t0!r} s and {h!r} s")
        if self.time_base == "ns" and max(abs(t0), abs(t1)) * 1e9 >= 2.0 ** 62:
            raise ConfigurationError(f"time base ns counts in 64-bit nanoseconds, which end "
                                     f"at about 4.6e9 s; {max(abs(t0), abs(t1))!r} s is beyond "
                                     "them: start the run nearer 0 s")
        far = max(abs(t0), abs(t1))
        if math.ulp(far) > STEP_RESOLUTION * h:
            raise ConfigurationError(
                f"the time base {self.time_base} cannot represent a step of {h!r} s at "
                f"t = {far:g} s: doubles there are {math.ulp(far):.3g} s apart (more than "
                f"{STEP_RESOLUTION:g} of the step), so the communication points would not be "
                "evenly spaced; start the run nearer 0 s (--start-time); --time-base ns "
                "counts whole nanoseconds but hands the FMUs the same doubles")
        n = round((t1 - t0) / h)
        if n < 1 or abs(t0 + n * h - t1) > 1e-9 * max(1.0, abs(t1)):
            raise ConfigurationError(
                f"the run from {t0!r} s to {t1!r} s is not a whole number of steps of {h!r} s "
                f"({(t1 - t0) / h:.6g} steps); choose a step that divides the duration")
        return n


def parse_value(text: str):
    """A value from the command line or a scenario: ``true``/``false``, a number or a small
    arithmetic expression of numbers and ``pi`` (``pi/3``, ``3/pi``, ``1/3``)."""
    if isinstance(text, (bool, int, float)):
        return text
    s = str(text).strip()
    if s.lower() in ("true", "false"):
        return s.lower() == "true"
    try:
        return _expr.evaluate(s)
    except ValueError:
        return s          # a string parameter (checked against the variable's type later)


def _close(word: str, candidates) -> str:
    close = difflib.get_close_matches(word, list(candidates), n=3, cutoff=0.6)
    return f"; did you mean {' or '.join(close)}?" if close else ""


def _not_a(raw, what: str) -> str:
    """Why ``raw`` is not ``what`` (a number, a whole number), the text cut if it is long."""
    return _expr.too_long(raw) or f"{_expr.shown(raw)} is not a {what}"


def resolve_settings(system: SystemSpec, settings: Dict[str, object]) -> Dict[str, Dict[str, object]]:
    """Check ``{"instance.variable": value}`` against the model descriptions.

    Returns ``{instance: {variable: typed value}}``. Refuses (ConfigurationError) an unknown
    instance or variable (with the close matches), a variable that is not a parameter or an
    unconnected input, a value of the wrong type, and a Real outside its ``min``/``max``.
    """
    connected = {(c.end_element, c.end_connector) for c in system.connections}
    out: Dict[str, Dict[str, object]] = {inst: {} for inst in system.components}
    settable = {}
    for inst, archive in system.components.items():
        for v in archive.md.modelVariables:
            if (v.causality == "parameter" and v.variability != "constant") or (
                    v.causality == "input" and (inst, v.name) not in connected):
                settable[f"{inst}.{v.name}"] = v
    for key, raw in settings.items():
        inst, _, name = str(key).partition(".")
        if inst not in system.components or not name:
            raise ConfigurationError(
                f"unknown variable {key!r}: names are INSTANCE.VARIABLE with INSTANCE one of "
                f"{', '.join(system.components)}{_close(str(key), settable)}")
        archive = system.components[inst]
        v = archive.variables.get(name)
        if v is None:
            own = [k.split(".", 1)[1] for k in settable if k.split(".", 1)[0] == inst]
            close = difflib.get_close_matches(name, own, n=3, cutoff=0.6)
            hint = (f"; did you mean {' or '.join(inst + '.' + c for c in close)}?" if close
                    else f"; its parameters are {', '.join(own)}" if len(own) <= 12 else "")
            raise ConfigurationError(f"unknown variable {key!r}: {inst} ({archive.path.name}) "
                                     f"has no variable {name!r}{hint}")
        if key not in settable:
            why = ("it is driven by a connection" if (inst, name) in connected
                   else f"its causality is {v.causality}")
            raise ConfigurationError(f"{key} cannot be set: {why}; set a parameter "
                                     f"instead{_close(str(key), settable)}")
        value = parse_value(raw)
        unit = f" {v.unit}" if getattr(v, "unit", None) else ""
        if v.type == "Real":
            if isinstance(value, bool) or not isinstance(value, float | int):
                raise ConfigurationError(f"{key} is Real{unit and ' [' + unit.strip() + ']'}; "
                                         f"{_not_a(raw, 'number')}")
            value = float(value)
            if not math.isfinite(value):
                raise ConfigurationError(f"{key} = {value!r} is not finite; give a finite "
                                         f"value in{unit or ' its unit'}")
            lo = float(v.min) if v.min is not None else None
            hi = float(v.max) if v.max is not None else None
            if (lo is not None and value < lo) or (hi is not None and value > hi):
                bounds = f"[{lo if lo is not None else '-inf'}, {hi if hi is not None else 'inf'}]"
                raise ConfigurationError(
                    f"{key} = {value:g}{unit} is out of range: the model description allows "
                    f"{bounds}{unit} ({(v.description or '').strip()})")
        elif v.type == "Boolean":
            if isinstance(value, float) and value in (0.0, 1.0):
                value = bool(value)
            if not isinstance(value, bool):
                raise ConfigurationError(f"{key} is Boolean; give true or false, not {raw!r}")
        elif v.type in ("Integer", "Enumeration"):
            if isinstance(value, bool) or not isinstance(value, float | int) or \
                    not math.isfinite(value) or value != int(value):
                raise ConfigurationError(f"{key} is {v.type}; {_not_a(raw, 'whole number')}")
            value = int(value)
            lo = int(v.min) if v.min is not None else -2 ** 31     # fmi2Integer is 32-bit
            hi = int(v.max) if v.max is not None else 2 ** 31 - 1
            if not max(lo, -2 ** 31) <= value <= min(hi, 2 ** 31 - 1):
                raise ConfigurationError(
                    f"{key} = {value} is out of range: the model description allows "
                    f"[{lo}, {hi}] ({(v.description or '').strip()})")
        elif v.type == "String":
            value = str(raw)
        out[inst][name] = value
    return out
