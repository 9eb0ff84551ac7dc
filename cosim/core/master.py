"""Fixed-step co-simulation master for FMI 2.0 co-simulation FMUs (FMPy's ``FMU2Slave``).

Life cycle of one run (:meth:`Master.run`), every instance terminated and freed on every
path (``try``/``finally``):

1. ``fmi2Instantiate`` (``loggingOn=True``, one logger per instance), ``fmi2SetupExperiment``
   (``startTime``, ``stopTime``);
2. parameters set in the *instantiated* state, before ``fmi2EnterInitializationMode``
   (FMPy's order: an FMU that evaluates its outputs on entering initialization, as
   HumanMotion does, already sees them);
3. ``fmi2EnterInitializationMode``; one exchange in Gauss-Seidel order so that every input
   is settled (the plant starts at the wearer's pose, docs/MODEL.md section 1);
   ``fmi2ExitInitializationMode`` in the same order;
4. for ``k = 0 .. N``: ``currentCommunicationPoint = t0 + k*h`` (never ``t += h``): the
   exchange below, the row ``k`` recorded, then ``doStep(currentCommunicationPoint,
   communicationStepSize)`` on every instance (not after the last point);
5. ``fmi2Terminate`` and ``fmi2FreeInstance``.

**Order of the exchange**, derived from the ``ModelStructure`` of the built model
descriptions (an output depends directly on an input when ``dependencies`` lists it):

* ``gauss-seidel`` (default): a topological order of "read the outputs of X" and "set the
  inputs of X from Y", where reading X waits for the inputs of X its outputs depend on. For
  this system: get human, controller U (no direct feedthrough: the law of the samples at
  ``t_{k-1}``) and supervisor STO, fallback, U_fallback (likewise) -> set plant qH, dqH ->
  get plant (T_HM has direct feedthrough from qH) -> set plant U, STO, fallback, U_fallback
  -> set controller THM, TL -> set supervisor
  (plant outputs, U) -> doStep human, plant, controller, supervisor. Every value at ``t_k``
  is consistent: this equals the monolithic loop of :mod:`cosim.exo.monolithic`.
* ``jacobi``: every output is read at ``t_k`` before any input at ``t_k`` is set, then all
  inputs are set, then all step. Each direct-feedthrough edge adds a delay of one
  communication step; for this system the only one is the plant's T_HM at ``t_k``, computed
  with ``q_H(t_{k-1})``. The recorded row holds the values that were exchanged. An algebraic
  loop (a cycle through direct feedthrough) can only run with ``jacobi``.

**The stepping loop** runs on raw ctypes ``fmi2GetReal`` / ``fmi2SetReal`` / ``fmi2DoStep``
with precomputed value-reference arrays: outputs are read straight into the row of a
preallocated numpy record and inputs are set from it, one call for the consecutive sets of one
destination (straight from the row when their columns are consecutive, else gathered). Status
codes are checked inline. The exchange is a list of named records (:mod:`cosim.core.exchange`)
run by the compiled loop or, as its fallback, by the same loop in plain Python.
``skip_unchanged`` (default on): a set sends only the inputs whose values are not, bit for bit,
those its last successful call left them at, and is not made when none changed (FMI 2.0 inputs
keep their values; cosim/README.md section 3).

**Events and faults** (``events=``, ``faults=``; :mod:`cosim.core.manipulators`): a parameter
event is an ``fmi2SetReal`` between two chunks of the loop, a chunk starting at its point; a
fault or an input override is a manipulator op right after the producer's get that writes a
column of its own, which the consumers' sets read. ``fail_safe=`` lets a run go on without an
instance whose ``doStep`` failed, its outputs held at given values (cosim/README.md section 9).
"""
from __future__ import annotations

import ctypes
import difflib
import gc
import math
import os
import sys
import time as _time
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Tuple

import numpy as np

from . import exchange as _exchange
from . import expr as _expr
from . import progress as _progress
from . import manipulators, rtsched
from .exchange import IntOp, RealOp, StepOp
from .errors import (ConfigurationError, CosimError, FMUCallError, FMUFailure, Interrupted,
                     SystemStructureError, TimeLimitExceeded)
from .fmu import Slave
from .ssp import SystemSpec

__all__ = ["Experiment", "RunResult", "Master", "ALGORITHMS", "resolve_settings",
           "parse_value", "run_system", "WALL_DEADLINE", "SKIP_ENV", "skip_unchanged_default"]

ALGORITHMS = ("gauss-seidel", "jacobi")
#: a parameter an FMU may have (the UdpBridge does): the ``time.monotonic()`` value at which
#: its own waits must end; the master sets it from the run's time limit
WALL_DEADLINE = "wall_deadline"
TIME_BASES = ("float", "ns")
#: the largest spacing of doubles at the run's times, as a fraction of the step, that still
#: counts as representing the step (1e12 s at 1 ms: 1.2e-4 s, the steps alternate)
STEP_RESOLUTION = 1e-6
#: the range of real-time factors accepted (1e-3: a 1 ms step lasts 1 s; 1e3: 1 us)
REALTIME_RANGE = (1e-3, 1e3)
#: the largest wall-clock limit accepted [s] (a week)
MAX_TIME_LIMIT = 7 * 86400.0
#: the design's communication step [s]; a step coarser by more than 10x is warned about
DESIGN_STEP = 1e-3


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


# ============================================================================ settings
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


# ============================================================================ results
@dataclass
class RunResult:
    """What one run produced. ``data`` holds the complete rows (all of them, or those before
    the failure); ``failure`` is the :class:`FMUFailure` that stopped the run, if any."""

    columns: List[str]
    data: np.ndarray
    experiment: Experiment
    parameters: Dict[str, Dict[str, object]]
    steps: int = 0
    wall_time_s: float = 0.0
    init_time_s: float = 0.0
    failure: Optional[CosimError] = None      # FMUFailure or TimeLimitExceeded
    messages: Dict[str, List[Tuple[int, str, str]]] = field(default_factory=dict)
    sources: Dict[str, str] = field(default_factory=dict)
    #: real-time mode: the pacing factor, and per communication point the lateness [s] of
    #: its exchange against its frame start ``start + k h / factor``; overrun steps
    realtime: Optional[float] = None
    lateness: Optional[np.ndarray] = None
    overruns: int = 0
    #: real-time mode: the scheduling the stepping loop really had (:mod:`cosim.core.rtsched`:
    #: policy, priority, CPUs, memory locked, what was requested and refused)
    scheduling: Optional[dict] = None
    #: which stepping loop ran: "compiled" (cosim/core/exchange.c; "compiled, GIL released" when
    #: an FMU is not a pythonfmu FMU) or "python" (the fallback)
    exchange: str = ""
    #: inputs not set because they held those values already (``Master(skip_unchanged=True)``),
    #: over the stepping loop
    inputs_skipped: int = 0
    #: complete rows computed (``len(data)`` unless the rows were streamed to a sink)
    rows: int = 0
    #: the timed events and the faults of the run (cosim/core/manipulators.py), as
    #: metrics.json lists them: each with the communication point it acts at and ``applied``
    events: List[dict] = field(default_factory=list)
    faults: List[dict] = field(default_factory=list)
    #: instances the run went on without (``Master(fail_safe=...)``): instance, time, step,
    #: their failure, the outputs held
    continued: List[dict] = field(default_factory=list)

    @property
    def time(self) -> np.ndarray:
        return self.data[:, 0]

    def __getitem__(self, column: str) -> np.ndarray:
        try:
            return self.data[:, self.columns.index(column)]
        except ValueError:
            raise KeyError(f"no column {column!r}{_close(column, self.columns)}") from None

    @property
    def real_time_factor(self) -> float:
        simulated = self.steps * self.experiment.step
        return simulated / self.wall_time_s if self.wall_time_s > 0 else math.inf


# ============================================================================ master
_GS_ERRORS = "the Gauss-Seidel order needs an acyclic direct-feedthrough graph"


#: EXO_COSIM_SKIP_UNCHANGED=0 turns the skipping of unchanged sets off by default (to compare)
SKIP_ENV = "EXO_COSIM_SKIP_UNCHANGED"


def skip_unchanged_default() -> bool:
    """``Master(skip_unchanged=None)``: on, unless the environment says ``0``/``off``/``no``."""
    return os.environ.get(SKIP_ENV, "1").strip().lower() not in ("0", "off", "no", "false")


def output_columns(system: SystemSpec) -> List[Tuple[str, str, str]]:
    """``(instance, variable, FMI type)`` of the recorded columns after ``time``: every Real
    output of every instance (system order, model-description order), then the Integer and
    Boolean outputs (recorded as floats)."""
    real = [(i, v.name, v.type) for i, a in system.components.items() for v in a.outputs
            if v.type == "Real"]
    other = [(i, v.name, v.type) for i, a in system.components.items() for v in a.outputs
             if v.type in ("Integer", "Enumeration", "Boolean")]
    return real + other


class Master:
    """Co-simulate an :class:`~cosim.core.ssp.SystemSpec` at a fixed communication step."""

    #: steps per progress-bar update (the bar costs nothing inside a chunk)
    CHUNK = 500

    def __init__(self, system: SystemSpec, settings: Dict[str, object] | None = None,
                 experiment: Experiment = Experiment(), progress: bool | None = None,
                 realtime: float | None = None, on_overrun=None,
                 time_limit: float | None = None, time_limit_since: float | None = None,
                 scheduling: rtsched.Request = rtsched.OFF, on_scheduling_refused=None,
                 should_stop=None, events=(), faults=(), fail_safe=None,
                 skip_unchanged: bool | None = None):
        self.realtime = check_realtime(realtime)
        time_limit = check_time_limit(time_limit)
        #: called between chunks of steps; a true value (e.g. "SIGINT") stops the run there
        #: with :class:`~cosim.core.errors.Interrupted` (the rows so far kept); also when an
        #: FMU fails to leave initialization (a wait inside it ended by the signal): then
        #: raised, as a time limit during initialization is
        self.should_stop = should_stop
        #: wall-clock seconds the stepping loop may take; checked between chunks of steps
        self.time_limit = None if time_limit is None else float(time_limit)
        #: ``time.perf_counter()`` value the limit counts from (None: the loop's start)
        self.time_limit_since = time_limit_since
        #: called as ``on_overrun(k, t, late_s, frame_s)`` when step k overruns its frame
        self.on_overrun = on_overrun
        #: real-time mode: what the paced stepping loop asks the kernel for, held only while
        #: it steps (:class:`cosim.core.rtsched.Hold`); ``on_scheduling_refused(line)`` is told
        #: once if any of it is refused (default: a warning line on stderr)
        if not isinstance(scheduling, rtsched.Request):
            raise ConfigurationError(f"scheduling must be a cosim.core.rtsched.Request, got "
                                     f"{type(scheduling).__name__}")
        self.scheduling = scheduling
        self.on_scheduling_refused = on_scheduling_refused
        #: set only the inputs whose values are not, bit for bit, those they already hold
        #: (cosim/README.md section 3); None: on unless EXO_COSIM_SKIP_UNCHANGED=0
        self.skip_unchanged = skip_unchanged_default() if skip_unchanged is None \
            else bool(skip_unchanged)
        self.system = system
        self.experiment = experiment
        self.n_steps = experiment.steps()
        self.parameters = resolve_settings(system, settings or {})
        # by default a bar on long runs only (cosim.core.progress decides the rest)
        self.progress = (_progress.wanted() and self.n_steps >= 5000) if progress is None \
            else progress
        self.instances = list(system.components)
        # ---- record layout: time, then every Real output of every instance
        self.columns = ["time"]
        self._col: Dict[Tuple[str, str], int] = {}
        self._out_vrs: Dict[str, List[int]] = {}
        self._first_col: Dict[str, int] = {}
        #: instance -> [(FMI type, [value references], [columns])] of non-Real outputs
        self._other_outputs: Dict[str, List[Tuple[str, List[int], List[int]]]] = {}
        for inst, archive in system.components.items():
            vrs = []
            self._first_col[inst] = len(self.columns)
            for v in archive.outputs:
                if v.type != "Real":
                    continue
                self._col[(inst, v.name)] = len(self.columns)
                self.columns.append(f"{inst}.{v.name}")
                vrs.append(v.valueReference)
            self._out_vrs[inst] = vrs
        for inst, archive in system.components.items():
            by_type: Dict[str, Tuple[List[int], List[int]]] = {}
            for v in archive.outputs:
                if v.type in ("Integer", "Enumeration", "Boolean"):
                    kind = "Boolean" if v.type == "Boolean" else "Integer"
                    vrs_, cols = by_type.setdefault(kind, ([], []))
                    vrs_.append(v.valueReference)
                    cols.append(len(self.columns))
                    self._col[(inst, v.name)] = len(self.columns)
                    self.columns.append(f"{inst}.{v.name}")
            self._other_outputs[inst] = [(k, a, b) for k, (a, b) in by_type.items()]
        self.order = self._exchange_order(experiment.algorithm)
        # ---- timed events and faults (cosim/core/manipulators.py): their columns after these
        self.events = tuple(events or ())
        self.faults = tuple(faults or ())
        self.plan = manipulators.plan(system, experiment, self.n_steps, self._col,
                                      len(self.columns), self.parameters, self.time_of,
                                      self.events, self.faults)
        self.columns += self.plan.columns
        self.fail_safe = self._check_fail_safe(fail_safe or {})

    def _check_fail_safe(self, fail_safe) -> Dict[str, Dict[str, float]]:
        """``{instance: {output: value}}``: an instance whose doStep fails is dropped from the
        run instead of stopping it, its outputs held at these values from then on."""
        out = {}
        for inst, values in dict(fail_safe).items():
            if inst not in self.system.components:
                raise ConfigurationError(f"fail_safe: no instance {inst!r} in the system (it has "
                                         f"{', '.join(self.instances)})")
            out[inst] = {}
            for name, value in dict(values).items():
                v = self.system.components[inst].variables.get(name)
                if v is None or v.causality != "output" or v.type != "Real":
                    raise ConfigurationError(f"fail_safe: {inst}.{name} is not a Real output "
                                             f"of {inst}")
                if not math.isfinite(float(value)):
                    raise ConfigurationError(f"fail_safe: {inst}.{name} = {value!r} is not "
                                             "finite; give the value the hardware behind it "
                                             "holds when it stops (e.g. 0 V)")
                out[inst][name] = float(value)
        return out

    def time_of(self, k: int) -> float:
        """Communication point ``k``'s time, as the stepping loops compute it."""
        exp = self.experiment
        if exp.time_base == "ns":
            return (round(exp.start_time * 1e9) + k * round(exp.step * 1e9)) / 1e9
        return exp.start_time + k * exp.step

    # ------------------------------------------------------------------ ordering
    def _groups(self):
        """``{(dst, src): [(dst_input, src_output), ...]}`` from the connections."""
        groups: Dict[Tuple[str, str], List[Tuple[str, str]]] = {}
        for c in self.system.connections:
            groups.setdefault((c.end_element, c.start_element), []).append(
                (c.end_connector, c.start_connector))
        return groups

    def _exchange_order(self, algorithm: str) -> List[tuple]:
        """Nodes ``("get", X)`` and ``("set", X, Y)`` in the order of the exchange."""
        groups = self._groups()
        gets = [("get", x) for x in self.instances]
        sets = [("set", dst, src) for (dst, src) in sorted(
            groups, key=lambda g: (self.instances.index(g[0]), self.instances.index(g[1])))]
        if algorithm == "jacobi":
            return gets + sets
        deps: Dict[tuple, set] = {n: set() for n in gets + sets}
        for (dst, src), pairs in groups.items():
            deps[("set", dst, src)].add(("get", src))
            feed = set()
            for names in self.system.components[dst].feedthrough.values():
                feed.update(names)
            if any(d in feed for d, _ in pairs):
                deps[("get", dst)].add(("set", dst, src))
        rank = {n: k for k, n in enumerate(gets + sets)}
        order, done = [], set()
        while len(order) < len(deps):
            ready = [n for n in deps if n not in done and deps[n] <= done]
            if not ready:
                loop = [n for n in deps if n not in done]
                raise SystemStructureError(
                    f"algebraic loop through direct feedthrough ({', '.join(map(str, loop))}): "
                    f"{_GS_ERRORS}; run with --algorithm jacobi")
            # outputs first as soon as they can be read, then in system order
            n = min(ready, key=lambda x: (x[0] != "get", rank[x]))
            order.append(n)
            done.add(n)
        return order

    def describe_order(self) -> str:
        parts = []
        for n in self.order:
            parts.append(f"get {n[1]}" if n[0] == "get" else f"set {n[1]} <- {n[2]}")
        return " -> ".join(parts + [f"doStep {', '.join(self.instances)}"])

    # ------------------------------------------------------------------ run
    #: rows of the buffer a streamed run (``sink``) records into before handing them over
    SINK_ROWS = CHUNK
    #: real-time mode, while it steps: the pacer (``pacer.late[k]``: lateness of point k [s])
    pacer = None

    def deadline(self) -> float | None:
        """The ``time.perf_counter()`` value at which the time limit ends, once known."""
        if self.time_limit is None or self.time_limit_since is None:
            return None
        return self.time_limit_since + self.time_limit

    def run(self, slaves: Dict[str, Slave] | None = None, keep: bool = False,
            sink=None) -> RunResult:
        """One run. By default every instance is instantiated here and freed at the end.

        ``slaves`` -- instances to use instead (instantiated or ``fmi2Reset`` by the caller,
        e.g. a sweep reusing them); ``keep`` -- leave them alive: terminated after a run that
        completed, untouched after a failure (the caller frees them). Messages, the refusal
        check and ``result.messages`` only consider what was logged during this run.

        ``sink`` -- stream the rows instead of keeping them: ``sink(block, k0)`` is called
        with consecutive blocks of complete rows (``block[i]`` is row ``k0 + i``, a view of
        a buffer of :data:`SINK_ROWS` rows that is reused afterwards), also for the rows
        before a failure, a time limit or an interruption; ``result.data`` then holds no
        rows and ``result.rows`` counts them. Memory stays the buffer's, however long the run.
        """
        exp = self.experiment
        n = self.n_steps
        ncols = len(self.columns)
        record = np.full((n + 1 if sink is None else min(n + 1, self.SINK_ROWS), ncols), np.nan)
        self._sink = sink
        own = slaves is None
        slaves = {} if own else slaves
        first: Dict[str, int] = {}
        result = RunResult(columns=list(self.columns), data=record[:0], experiment=exp,
                           parameters=self.parameters, sources=dict(self.system.sources))
        #: this run's manipulators (fresh state: held values, draws)
        self._manip = self.plan.runtime(exp)
        record[0, 0] = exp.start_time          # manipulators read the time from column 0
        t_init = _time.perf_counter()
        try:
            if own:
                for inst in self.instances:
                    slaves[inst] = Slave(inst, self.system.components[inst])
                    slaves[inst].during = " during initialization"
                    slaves[inst].instantiate()
            first = {inst: len(s.messages) for inst, s in slaves.items()}
            for s in slaves.values():
                s.during = " during initialization"
                s.time = exp.start_time
                s.call("setupExperiment", startTime=exp.start_time, stopTime=exp.stop_time)
            for inst, values in self.parameters.items():
                if values:
                    slaves[inst].set_values(values)
            end = self.deadline()
            for inst, s in slaves.items():     # waits inside an FMU end at the time limit
                v = self.system.components[inst].variables.get(WALL_DEADLINE)
                if end is not None and v is not None and v.causality == "parameter":
                    s.set_values({WALL_DEADLINE: _time.monotonic() + (end - _time.perf_counter())})
            for s in slaves.values():
                s.call("enterInitializationMode")
                s.phase = "initialization"
            ops, steps = self._compile(slaves, record, self._init_algorithm())
            self._exchange(ops, record, 0, slaves)
            for inst in self._init_order():
                try:
                    slaves[inst].call("exitInitializationMode")
                    slaves[inst].phase = "initialized"
                    self._refused(slaves[inst], first[inst])
                except FMUCallError:
                    if end is not None and _time.perf_counter() >= end:
                        raise TimeLimitExceeded(self.time_limit, exp.start_time, 0, n,
                                                during=" during initialization") from None
                    why = self.should_stop() if self.should_stop is not None else None
                    if why:        # a wait inside the FMU ended by Ctrl-C (the UdpBridge's)
                        raise Interrupted(why, exp.start_time, 0, n) from None
                    raise
            for s in slaves.values():
                s.during = ""
            ops, steps = self._compile(slaves, record, exp.algorithm)
            result.init_time_s = _time.perf_counter() - t_init
            if self.realtime is None:
                result.wall_time_s = self._loop(ops, steps, record, slaves, result)
            else:     # the real-time class only while stepping, dropped on every path
                with rtsched.Hold(self.scheduling, self.on_scheduling_refused) as obtained:
                    result.scheduling = obtained
                    result.wall_time_s = self._loop(ops, steps, record, slaves, result)
            if keep and result.failure is None:
                for s in slaves.values():
                    if s.failed_status >= 3:     # failed, and the run went on without it
                        continue
                    s.call("terminate")
                    s.phase = "terminated"
        finally:
            if not keep:
                for s in slaves.values():
                    s.close()
            result.messages = {inst: list(s.messages[first.get(inst, 0):])
                               for inst, s in slaves.items()}
        return result

    @staticmethod
    def _refused(slave: Slave, since: int = 0) -> None:
        """An FMU that refuses its parameters without an exception logs at fmi2Error and
        returns fmi2OK (the project's FMUs do: a Python exception becomes fmi2Fatal in
        pythonfmu 0.7, see :meth:`cosim.core.fmu.Slave.close`); the run is refused then, before
        the first doStep, as it would be for a failed call."""
        bad = [m for m in slave.messages[since:] if m[0] >= 3]
        if bad:
            from .fmu import clean_message
            raise FMUCallError(slave.name, "fmi2ExitInitializationMode", bad[-1][0],
                               slave.time, clean_message(bad[-1][2]), slave.during,
                               verb="logged")

    def _init_algorithm(self) -> str:
        """Gauss-Seidel settles the inputs in initialization; with an algebraic loop (a
        Jacobi-only system) the Jacobi order is used there too."""
        try:
            self._exchange_order("gauss-seidel")
            return "gauss-seidel"
        except SystemStructureError:
            return "jacobi"

    def _init_order(self) -> List[str]:
        seen = []
        for node in self._exchange_order(self._init_algorithm()):
            if node[0] == "get" and node[1] not in seen:
                seen.append(node[1])
        return seen + [i for i in self.instances if i not in seen]

    # ------------------------------------------------------------------ the exchange's records
    def _compile(self, slaves, record, algorithm):
        """The exchange of one communication point as records, in the order of
        ``algorithm``: :class:`~cosim.core.exchange.RealOp` gets and sets (the connections of
        one source sorted into runs of consecutive columns), and the ``doStep`` calls
        (:class:`~cosim.core.exchange.StepOp`); the Integer/Boolean outputs
        (:class:`~cosim.core.exchange.IntOp`) go to ``self._others``.

        The run's manipulators (:mod:`cosim.core.manipulators`) are ops of their own: each
        right after the get of the output it manipulates, and the consumers' sets read their
        columns; an unconnected input the master holds is set before its instance's get
        (Gauss-Seidel) or with the other sets (Jacobi); the parameters that events change are
        read back after the exchange."""
        self._keep = keep = []     # ctypes arrays must outlive the loop
        fast = {inst: s.fast_functions() for inst, s in slaves.items()}
        plan, manip = self.plan, self._manip.columns
        skip = self.skip_unchanged

        def vr_array(vrs):
            arr = (ctypes.c_uint * len(vrs))(*vrs)
            keep.append(arr)
            return ctypes.addressof(arr)

        def manipulator(spec):
            col = manip[spec.name]
            return RealOp(col.callback, 0, 0, 0, 0, col, col.function)

        def held_inputs(inst):
            """Unconnected inputs of ``inst`` the master holds: the value, then its set."""
            comp, _, set_, _ = fast[inst]
            for spec in plan.before_get(inst):
                vr = self.system.components[inst].variables[spec.consumer[1]].valueReference
                ops.append(manipulator(spec))
                ops.append(RealOp(set_, comp, vr_array([vr]), 1, spec.column, slaves[inst],
                                  "fmi2SetReal", (), skip))

        ops: List[RealOp] = []
        groups = self._groups()
        order = self.order if algorithm == self.experiment.algorithm else \
            self._exchange_order(algorithm)
        jacobi_sets = algorithm == "jacobi"
        pending: List[Tuple[str, List[Tuple[int, int]]]] = []   # the sets not yet made

        def flush():
            """One fmi2SetReal for consecutive sets of one destination (the connections from
            several sources): a run of consecutive columns as it is, any other columns
            gathered (exchange.RealOp.columns)."""
            if not pending:
                return
            dst, pairs = pending[0][0], sorted(p for _, ps in pending for p in ps)
            pending.clear()
            comp, _, set_, _ = fast[dst]
            cols = [col for col, _ in pairs]
            run = cols == list(range(cols[0], cols[0] + len(cols)))
            ops.append(RealOp(set_, comp, vr_array([vr for _, vr in pairs]), len(pairs),
                              cols[0], slaves[dst], "fmi2SetReal", () if run else tuple(cols),
                              skip))

        for node in order:
            if node[0] == "get":
                flush()
                inst = node[1]
                if not jacobi_sets:
                    held_inputs(inst)
                vrs = self._out_vrs[inst]
                if not vrs:
                    continue
                comp, get, _, _ = fast[inst]
                ops.append(RealOp(get, comp, vr_array(vrs), len(vrs), self._first_col[inst],
                                  slaves[inst], "fmi2GetReal"))
                ops.extend(manipulator(spec) for spec in plan.after_get(inst))
            else:
                if jacobi_sets:           # every get is done: now the held inputs too
                    for inst in self.instances:
                        held_inputs(inst)
                    jacobi_sets = False
                _, dst, src = node
                if pending and pending[0][0] != dst:
                    flush()
                dvars = self.system.components[dst].variables
                pending.append((dst, [(plan.reads.get((dst, di), self._col[(src, so)]),
                                       dvars[di].valueReference)
                                      for di, so in groups[(dst, src)]]))
        flush()
        if jacobi_sets:                   # a system without connections
            for inst in self.instances:
                held_inputs(inst)
        for inst, var, col in plan.recorded:      # the parameters events change, in force
            comp, get, _, _ = fast[inst]
            vr = self.system.components[inst].variables[var].valueReference
            ops.append(RealOp(get, comp, vr_array([vr]), 1, col, slaves[inst], "fmi2GetReal"))
        steps = [StepOp(fast[inst][3], fast[inst][0], slaves[inst]) for inst in self.instances]
        # Integer/Boolean outputs (e.g. a bridge's counters): read after the exchange
        self._others = others = []
        for inst in self.instances:
            for kind, vrs, cols in self._other_outputs[inst]:
                fn, name = slaves[inst].fast_getter(kind)
                buf = (ctypes.c_int * len(vrs))()
                keep.append(buf)
                others.append(IntOp(fn, fast[inst][0], vr_array(vrs), len(vrs), buf,
                                    tuple(cols), slaves[inst], name))
        return ops, steps

    def _exchange(self, ops, record, k, slaves):
        """The exchange of row ``k`` in initialization mode: every op called (no skip)."""
        row = record.ctypes.data + k * record.shape[1] * 8
        for op in ops:
            values = np.ascontiguousarray(record[k, list(op.columns)]) if op.columns else None
            status = op.fn(op.component, op.vr, op.n,
                           row + op.column * 8 if values is None else values.ctypes.data)
            if status:
                self._check(status, op.slave, op.function, during=None)

    @staticmethod
    def _check(status, slave, function, during=None, cls=FMUCallError):
        if status == 1:          # fmi2Warning: keep going, the message is in the log
            return
        raise slave.fail(function, status, during=during, cls=cls)

    def _without(self, failed, ops, others, steps, result):
        """Go on without the instance whose doStep failed (``fail_safe``): the instances
        after it take their doStep from ``t_k``, and from ``t_(k+1)`` on its columns hold its
        fail-safe values (NaN where none is given) and it is not called again. Returns the
        new records ``(ops, others, steps)``."""
        op, t, k = failed.op, failed.t, failed.k
        dead = op.slave
        dead.time = t
        err = dead.fail(op.function, failed.status, during=f" (doStep from {t:.6g} s)",
                        cls=FMUFailure)
        hd = self.time_of(k + 1) - t if self.experiment.time_base == "ns" else \
            self.experiment.step
        for later in steps[steps.index(op) + 1:]:
            status = later.fn(later.component, t, hd, 1)
            if status and status != 1:
                self._complete = k + 1
                later.slave.time = t
                self._check(status, later.slave, "fmi2DoStep", cls=FMUFailure,
                            during=f" (doStep from {t:.6g} s to {t + hd:.6g} s)")
        held = self.fail_safe[dead.name]
        names = [c for c in self.columns if c.startswith(f"{dead.name}.") and
                 (dead.name, c.split(".", 1)[1]) in self._col]
        writers = [manipulators.Held(f"{name} (fail-safe)", self.columns.index(name),
                                     held.get(name.split(".", 1)[1], math.nan))
                   for name in names]
        self._keep.append(writers)
        new_ops = []
        for o in ops:
            if o.slave is not dead:
                new_ops.append(o)
            elif o.function == "fmi2GetReal" and o.column == self._first_col[dead.name]:
                new_ops += [RealOp(w.callback, 0, 0, 0, 0, w, w.function) for w in writers]
        if not any(isinstance(o.slave, manipulators.Held) for o in new_ops):
            new_ops = [RealOp(w.callback, 0, 0, 0, 0, w, w.function) for w in writers] + new_ops
        result.continued.append(dict(instance=dead.name, time=t, step=k,
                                     message=" ".join(str(err).split()), logged=err.logged,
                                     outputs={f"{dead.name}.{n}": v for n, v in held.items()}))
        return (new_ops, [o for o in others if o.slave is not dead],
                [o for o in steps if o.slave is not dead])

    def _set_events(self, k: int, slaves) -> None:
        """The parameter events of point ``k``: ``fmi2SetReal`` before its exchange; an FMU
        refusing one fails the run there (rows ``0 .. k-1`` complete)."""
        for inst, var, value, ev in self.plan.sets[k]:
            try:
                slaves[inst].set_values({var: value})
            except FMUCallError as err:
                self._complete = k
                raise FMUFailure(err.instance, err.function, err.status, self.time_of(k),
                                 err.logged, f" (applying the {ev.describe()})") from None

    def _manipulated(self, rows: int):
        """What metrics.json lists: the events and faults, each with the communication point
        it acts at (``time_applied``, ``start_applied``) and whether the run got there."""
        events, faults = manipulators.describe(self.plan)
        return ([dict(e, applied=e["step"] < rows) for e in events],
                [dict(f, applied=f["step"] < rows) for f in faults])

    def _loop(self, ops, steps, record, slaves, result):
        exp = self.experiment
        t0, h, n = exp.start_time, exp.step, self.n_steps
        hold = all(s.archive.is_pythonfmu for s in slaves.values())

        def bind(ops, others, steps):
            if _exchange.available():       # the same calls in C (cosim/core/exchange.c)
                result.exchange = "compiled" if hold else "compiled, GIL released"
                return _exchange.Rows(ops, others, steps, record, exp.time_base, t0, h,
                                      hold_gil=hold)
            result.exchange = "python"
            return _exchange.PythonRows(ops, others, steps, record, exp.time_base, t0, h)

        loop = [bind(ops, self._others, steps), ops, self._others, steps]
        skipped_before = [0]          # by the loops bound before a fail-safe continuation

        def rows(k0, k1, kb):
            while True:
                done = loop[0](k0, k1, n, kb)
                if done >= 0:
                    return done
                failed = loop[0].failure
                if not (isinstance(failed.op, StepOp) and failed.op.slave.name in self.fail_safe):
                    fail(failed)                  # raises FMUFailure
                loop[1:] = self._without(failed, *loop[1:], result)
                skipped_before[0] += loop[0].skipped()
                loop[0] = bind(*loop[1:])
                k0 = failed.k + 1                 # row k is complete, its doSteps done
                if k0 >= k1:
                    return k0

        def fail(failed: _exchange.Failed):
            """The rows complete at a failed call: those before it, and its own row after
            a doStep (the row was recorded before the step)."""
            op, t = failed.op, failed.t
            if isinstance(op, StepOp):
                during = f" (doStep from {t:.6g} s to {t + h:.6g} s)"
                self._complete = failed.k + 1
            else:
                during = None
                self._complete = failed.k
            op.slave.time = t
            self._check(failed.status, op.slave, op.function, during=during, cls=FMUFailure)

        pacer = None if self.realtime is None else _Pacer(h / self.realtime, n, self.on_overrun)
        self.pacer = pacer          # a sink may read the lateness of the rows it is handed
        bar = None
        if self.progress and pacer is None:
            from tqdm import tqdm
            bar = tqdm(total=n, unit="step", desc="co-simulation", leave=False,
                       file=sys.stderr, mininterval=0.25)
        complete = 0
        perf = _time.perf_counter
        chunk = self.CHUNK if pacer is None else 1       # real time: one point per frame
        limit = self.time_limit
        if limit is not None and self.time_limit_since is not None and pacer is None:
            # the limit counts from before the loop (a sweep's task, the command line): check
            # it at least 8 times, so that a short run is stopped too
            chunk = max(1, min(chunk, n // 8))
        sink = self._sink
        chunk = min(chunk, len(record))  # a chunk never runs past the record's buffer
        kb = 0                          # row of the record's first row (streamed runs)
        start = perf() if pacer is None else pacer.start()
        since = start if self.time_limit_since is None else self.time_limit_since
        should_stop = self.should_stop
        try:
            for k0, k1 in _chunks(n, chunk, self.plan.sets):
                if sink is not None and k1 - kb > len(record):
                    sink(record[:k0 - kb], kb)          # rows kb .. k0-1 are complete
                    kb = k0
                if pacer is not None:
                    if limit is not None and pacer.t_start + k0 * pacer.frame > since + limit:
                        self._complete = complete       # the frame starts after the limit
                        raise TimeLimitExceeded(limit, t0 + (k0 - 1) * h if k0 else None,
                                                max(k0 - 1, 0), n,
                                                during=f" before its real-time frame {k0}")
                    pacer.wait(k0)
                if k0 in self.plan.sets:       # timed events: before the exchange of t_k0
                    self._set_events(k0, slaves)
                complete = rows(k0, k1, kb)
                if pacer is not None:
                    pacer.done(k0, t0 + k0 * h)
                if bar is not None:
                    bar.update(min(k1, n) - bar.n)
                if k1 < n:
                    if limit is not None and perf() - since > limit:
                        self._complete = complete  # rows 0 .. k1-1: k1-1 steps between them
                        raise TimeLimitExceeded(limit, t0 + (k1 - 1) * h, k1 - 1, n)
                    if should_stop is not None:
                        why = should_stop()
                        if why:
                            self._complete = complete
                            raise Interrupted(why, t0 + (k1 - 1) * h, k1 - 1, n)
            result.steps = n
        except (FMUFailure, TimeLimitExceeded, Interrupted) as err:
            complete = self._complete
            result.failure = err
            result.steps = max(complete - 1, 0)
        finally:
            wall = perf() - start
            result.inputs_skipped = skipped_before[0] + loop[0].skipped()
            if bar is not None:
                bar.close()
            result.rows = complete
            result.events, result.faults = self._manipulated(complete)
            if sink is None:
                result.data = record[:complete]
            else:
                if complete > kb:
                    sink(record[:complete - kb], kb)
                result.data = record[:0]
            if pacer is not None:
                pacer.stop()
                result.realtime = self.realtime
                result.lateness = pacer.late[:complete]
                result.overruns = pacer.overruns
        return wall


def _chunks(n: int, chunk: int, marks=()):
    """``(k0, k1)``: the communication points ``0 .. n`` in chunks of at most ``chunk``, a
    chunk starting at every point of ``marks`` (where events act)."""
    marks = sorted(k for k in marks if 0 < k <= n)
    k0, m = 0, 0
    while k0 <= n:
        k1 = min(k0 + chunk, n + 1)
        while m < len(marks) and marks[m] <= k0:
            m += 1
        if m < len(marks) and marks[m] < k1:
            k1 = marks[m]
        yield k0, k1
        k0 = k1


class _Pacer:
    """Real-time mode: communication point k is exchanged at wall time ``start + k frame``
    (sleep, then spin the last :data:`SPIN_S`, at most a third of the frame, so that a
    real-time loop always leaves most of each frame to the other tasks; garbage collection
    paused). Records each point's lateness; a step whose exchange and doStep end after the
    next frame started is an overrun (``on_overrun(k, t, over_s, frame_s)`` is told)."""

    #: sleep until this close to a frame start, then spin (time.sleep overshoots ~0.1 ms)
    SPIN_S = 3e-4

    def __init__(self, frame: float, n: int, on_overrun=None):
        self.frame, self.n, self.on_overrun = frame, n, on_overrun
        self.spin = min(self.SPIN_S, frame / 3)
        self.late = np.zeros(n + 1)
        self.overruns = 0
        self._gc = gc.isenabled()

    def start(self) -> float:
        gc.disable()
        self.t_start = _time.perf_counter() + self.frame   # the first frame: one from now
        return self.t_start

    def wait(self, k: int) -> None:
        perf = _time.perf_counter
        self._target = target = self.t_start + k * self.frame
        ahead = target - perf()
        if ahead > self.spin:
            _time.sleep(ahead - self.spin)
        while perf() < target:     # ends by the target: at most self.spin after a sleep
            pass
        self.late[k] = perf() - target

    def done(self, k: int, t: float) -> None:
        if k < self.n:
            over = _time.perf_counter() - (self._target + self.frame)
            if over > 0.0:
                self.overruns += 1
                if self.on_overrun is not None:
                    self.on_overrun(k, t, over, self.frame)

    def stop(self) -> None:
        if self._gc:
            gc.enable()


def run_system(system: SystemSpec, settings=None, experiment: Experiment = Experiment(),
               progress: bool | None = False) -> RunResult:
    """Convenience: build a :class:`Master` and run it."""
    return Master(system, settings, experiment, progress).run()

