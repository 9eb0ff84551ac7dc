"""Timed events and fault injection: the master's manipulators (libcosim's word for them).

What a run can be told, besides its parameters (``Master(..., events=..., faults=...)``, or
the ``[[event]]`` and ``[[fault]]`` tables of a scenario, cosim/README.md section 9):

* :class:`Event` ``set``: at a time, ``fmi2SetReal`` of a *tunable* Real parameter (the load
  picked up: ``plant.m_load`` 0 -> 5 kg at 1.5 s). Applied by the master at the first
  communication point ``t_k >= time``, before that point's exchange and so before the
  ``doStep`` from ``t_k``; the parameter's value in force is read back from the FMU at every
  point (``fmi2GetReal``) into a column of its own name (``plant.m_load``).
* :class:`Event` ``override``: from a time (to an optional ``end``), an input held at a value:
  what the input's consumer is set to instead of what its connection carries. Column
  ``override:INSTANCE.INPUT``.
* :class:`Fault`: over ``[start, stop)``, what one connection carries (``"plant.shoulder.THM
  -> controller.shoulder.THM"``) or what every consumer of a producer's output sees (a
  sensor fault, ``"plant.shoulder.THM"``), changed by a kind: ``stuck`` (hold the last value
  before the window), ``bias`` (add), ``gain`` (multiply), ``noise`` (add seeded Gaussian
  noise), ``dropout`` (samples lost -- all, or each with a seeded probability -- hold the
  last one delivered; resumes after the window), ``nan`` or ``value`` (a constant). Column
  ``fault:OUTPUT`` or ``fault:OUTPUT->INPUT``; the true value stays in the producer's column.

How: a manipulated value is a record column of its own. Right after the producer's
``fmi2GetReal`` the master calls a manipulator -- a ctypes callback with the signature of the
FMI get/set functions, ``(component, vr, n, double *row)``, given the row's start (column 0
is the time) -- that computes the manipulated column from the true one, and the consumer's
``fmi2SetReal`` reads the manipulated column. So the compiled loop (exchange.c) runs it
unchanged, the Python loop too, in either exchange order. A window is counted in
communication points: it holds at ``t_k`` for ``k_start <= k < k_stop``, each index that of
the first point at or after its time (so a window's effect is the same in both loops, both
orders and both time bases); the noise and dropout draws are made once per run from the seed
(numpy's PCG64), one per point of the window, so a run is reproducible bit for bit however
often a point is exchanged. This module plans the columns; the callbacks and their state at
run time are :mod:`cosim.core.manipulator_runtime`.

These are a feature of *our* master, as libcosim's manipulators are of libcosim: another
master running ``fmus/ExoSystem.ssp`` (libcosim, FMPy's ``simulate_ssp``) runs no event and
no fault of a scenario.
"""
from __future__ import annotations

import ctypes
import difflib
import math
from ctypes import c_int, c_size_t, c_void_p
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple

from .errors import ConfigurationError, ScenarioError, check_keys

__all__ = ["Event", "Fault", "FAULT_KINDS", "Plan", "ColumnSpec", "plan", "describe",
           "events_from_tables", "faults_from_tables", "CALLBACK"]

#: fault kind -> (required keys, optional keys with their defaults)
FAULT_KINDS: Dict[str, Tuple[Tuple[str, ...], Dict[str, object]]] = {
    "stuck": ((), {}),
    "bias": (("bias",), {}),
    "gain": (("gain",), {}),
    "noise": (("sigma",), {"seed": 0}),
    "dropout": ((), {"probability": 1.0, "seed": 0}),
    "nan": ((), {}),
    "value": (("value",), {}),
}
_FAULT_PARAMETERS = ("bias", "gain", "sigma", "value", "probability", "seed")
_MEANING = {"bias": "the offset added", "gain": "the factor", "sigma": "the standard deviation",
            "value": "the value", "probability": "of each sample being lost", "seed": "of the draws"}

#: the largest |bias|, |gain|, |value| and sigma of a fault: a sensor's fault, not an
#: overflow (any signal of the system below 1e200 stays finite through it; the noise's draws
#: too); what is still not finite at run time stops the run naming the fault
FAULT_PARAMETER_LIMIT = 1e100

#: the manipulators' signature: that of fmi2GetReal / fmi2SetReal (exchange.c's fmi2_values_fn)
CALLBACK = ctypes.CFUNCTYPE(c_int, c_void_p, c_void_p, c_size_t, c_void_p)


# ============================================================================ what is asked
@dataclass(frozen=True)
class Event:
    """At ``time`` [s]: ``set`` a tunable Real parameter to ``value``, or ``override`` an
    input with ``value`` until ``end`` (None: to the end of the run)."""

    time: float
    variable: str
    value: float
    action: str = "set"
    end: Optional[float] = None
    #: where it was written (``FILE [[event]] #N``), for messages; not part of its value
    origin: Optional[str] = field(default=None, compare=False, repr=False)

    @classmethod
    def set(cls, time: float, variable: str, value: float) -> "Event":
        return cls(time, variable, value, "set")

    @classmethod
    def override(cls, time: float, variable: str, value: float,
                 end: Optional[float] = None) -> "Event":
        return cls(time, variable, value, "override", end)

    def describe(self) -> str:
        until = f" until {self.end:g} s" if self.end is not None else ""
        return f"event at {self.time:g} s ({self.action} {self.variable} = {self.value!r}{until})"


@dataclass(frozen=True)
class Fault:
    """``kind`` on ``target`` (``"INSTANCE.OUTPUT"``: what every consumer sees, or
    ``"INSTANCE.OUTPUT -> INSTANCE.INPUT"``: one connection) over ``[start, stop)`` [s]
    (``stop`` None: to the end of the run). Parameters by kind: ``bias`` (added), ``gain``
    (factor), ``sigma`` and ``seed`` (noise), ``probability`` (of each sample being lost,
    default 1) and ``seed`` (dropout), ``value`` (value); stuck and nan take none."""

    kind: str
    target: str
    start: float
    stop: Optional[float] = None
    bias: Optional[float] = None
    gain: Optional[float] = None
    sigma: Optional[float] = None
    value: Optional[float] = None
    probability: Optional[float] = None
    seed: Optional[int] = None
    #: where it was written (``FILE [[fault]] #N``), for messages; not part of its value
    origin: Optional[str] = field(default=None, compare=False, repr=False)

    def parameters(self) -> Dict[str, object]:
        """The kind's parameters, defaults filled in."""
        required, optional = FAULT_KINDS.get(self.kind, ((), {}))
        out = dict(optional)
        for key in required + tuple(optional):
            if getattr(self, key) is not None:
                out[key] = getattr(self, key)
        return out

    def describe(self) -> str:
        params = "".join(f" {k} = {v!r}" for k, v in self.parameters().items())
        until = f" to {self.stop:g} s" if self.stop is not None else ""
        return f"fault {self.kind} on {self.target} from {self.start:g} s{until}{params}"


# ============================================================================ TOML tables
def _number(where: str, key: str, raw, integer: bool = False):
    if isinstance(raw, bool) or not isinstance(raw, (int, float)) or (
            integer and not isinstance(raw, int)):
        kind = "a whole number" if integer else "a number"
        raise ScenarioError(f"{where}: {key} must be {kind}, got {raw!r}")
    return int(raw) if integer else float(raw)


def _keys(where: str, table, allowed: Sequence[str]) -> None:
    if not isinstance(table, dict):
        raise ScenarioError(f"{where} must be a table (written [[event]] or [[fault]])")
    check_keys(where, table, allowed)


def events_from_tables(tables, where: str = "scenario") -> Tuple[Event, ...]:
    """``[[event]]`` tables: ``time``, then ``set = "INSTANCE.PARAMETER"`` or ``override =
    "INSTANCE.INPUT"`` (with an optional ``end``), and ``value``."""
    if not isinstance(tables, list):
        raise ScenarioError(f"{where}: event must be an array of tables, written [[event]]")
    out = []
    for i, table in enumerate(tables):
        at = f"{where} [[event]] #{i + 1}"
        _keys(at, table, ("time", "set", "override", "value", "end"))
        actions = [a for a in ("set", "override") if a in table]
        if len(actions) != 1:
            raise ScenarioError(f"{at}: give exactly one of set = \"INSTANCE.PARAMETER\" "
                                "(a tunable parameter) or override = \"INSTANCE.INPUT\"")
        action = actions[0]
        for key in ("time", "value"):
            if key not in table:
                raise ScenarioError(f"{at}: {key} is missing (e.g. time = 1.5, value = 5.0)")
        if "end" in table and action != "override":
            raise ScenarioError(f"{at}: end goes with override (a parameter set stays set; "
                                "add another event to change it back)")
        if not isinstance(table[action], str):
            raise ScenarioError(f"{at}: {action} must be a string \"INSTANCE.VARIABLE\"")
        out.append(Event(_number(at, "time", table["time"]), table[action],
                         _number(at, "value", table["value"]), action,
                         _number(at, "end", table["end"]) if "end" in table else None,
                         origin=at))
    return tuple(out)


def faults_from_tables(tables, where: str = "scenario") -> Tuple[Fault, ...]:
    """``[[fault]]`` tables: ``kind``, ``target``, ``start``, optional ``stop`` and the kind's
    parameters (:data:`FAULT_KINDS`)."""
    if not isinstance(tables, list):
        raise ScenarioError(f"{where}: fault must be an array of tables, written [[fault]]")
    out = []
    for i, table in enumerate(tables):
        at = f"{where} [[fault]] #{i + 1}"
        _keys(at, table, ("kind", "target", "start", "stop") + _FAULT_PARAMETERS)
        for key in ("kind", "target", "start"):
            if key not in table:
                raise ScenarioError(f"{at}: {key} is missing (e.g. kind = \"stuck\", target = "
                                    "\"INSTANCE.OUTPUT\", start = 1.0)")
        for key in ("kind", "target"):
            if not isinstance(table[key], str):
                raise ScenarioError(f"{at}: {key} must be a string")
        kw = {k: _number(at, k, table[k], integer=(k == "seed"))
              for k in ("start", "stop") + _FAULT_PARAMETERS if k in table}
        out.append(Fault(table["kind"], table["target"], **kw, origin=at))
    return tuple(out)


# ============================================================================ the plan
def _a(word: str) -> str:
    return f"{'an' if word[:1] in 'aeiou' else 'a'} {word}"


def _close(word: str, candidates) -> str:
    close = difflib.get_close_matches(word, list(candidates), n=3, cutoff=0.6)
    return f"; did you mean {' or '.join(close)}?" if close else ""


def _both(a: str, b: str) -> str:
    """``"FILE [[event]] #1 and #2"`` for two tables of one file, else ``"A and B"``."""
    head_a, sep, _ = a.rpartition(" #")
    head_b, _, tail_b = b.rpartition(" #")
    return f"{a} and #{tail_b}" if sep and head_a == head_b else f"{a} and {b}"


@dataclass
class _Window:
    """A stage of a manipulated column: ``kind`` over points ``ka <= k < kb``."""

    kind: str
    ka: int
    kb: int
    params: Dict[str, object]
    what: str                       # the Fault or Event it came from, described
    label: str = ""                 # where that was written (FILE [[fault]] #N, faults[i])


@dataclass
class ColumnSpec:
    """One manipulated column: computed from ``source`` (a record column; None: ``base``)
    through ``stages``, right after the ``get`` of ``producer``, or before the ``get`` of
    ``consumer`` when nothing produces it (an unconnected input)."""

    name: str
    column: int
    source: Optional[int]
    base: float = 0.0
    producer: Optional[str] = None
    consumer: Optional[Tuple[str, str]] = None       # the unconnected input it sets
    stages: List[_Window] = field(default_factory=list)


@dataclass
class Plan:
    """What the master does besides the exchange: the extra columns, where each consumer
    reads, the parameter events by communication point."""

    columns: List[str] = field(default_factory=list)
    specs: List[ColumnSpec] = field(default_factory=list)
    #: (consumer instance, input) -> the column it is set from, where manipulated
    reads: Dict[Tuple[str, str], int] = field(default_factory=dict)
    #: communication point -> [(instance, parameter, value, Event)]
    sets: Dict[int, List[Tuple[str, str, float, Event]]] = field(default_factory=dict)
    #: (instance, parameter, column) read back at every point
    recorded: List[Tuple[str, str, int]] = field(default_factory=list)
    #: what metrics.json says was asked, with the points it acts at
    described: List[dict] = field(default_factory=list)

    def __bool__(self) -> bool:
        return bool(self.specs or self.sets or self.recorded)

    def after_get(self, inst: str) -> List[ColumnSpec]:
        return [s for s in self.specs if s.producer == inst]

    def before_get(self, inst: str) -> List[ColumnSpec]:
        return [s for s in self.specs if s.consumer is not None and s.consumer[0] == inst]


class _Resolver:
    def __init__(self, system, experiment, n_steps, col, ncolumns, parameters, time_of):
        self.system, self.exp, self.n, self.col = system, experiment, n_steps, dict(col)
        self.next_col = ncolumns
        self.parameters = parameters
        self.time_of = time_of
        self.plan = Plan()
        #: id(Event or Fault) -> where it was written, for the refusals of two that collide
        self.labels: Dict[int, str] = {}
        self.by_name: Dict[str, ColumnSpec] = {}
        self.feeds = {(c.end_element, c.end_connector): c for c in system.connections}

    # --------------------------------------------------------------- times
    def index(self, t: float, what: str, key: str, allow_stop: bool = False) -> int:
        """The first communication point at or after ``t`` (1e-9 of a step of slack); one
        with a doStep from it unless ``allow_stop`` (the end of a window)."""
        exp = self.exp
        t_stop = exp.stop_time
        if not (isinstance(t, (int, float)) and math.isfinite(t)):
            raise ConfigurationError(f"{what}: {key} {t!r} is not a finite number of seconds")
        q = (t - exp.start_time) / exp.step              # inf for t = 1e308: past the run
        k = max(0, math.ceil(q - 1e-9)) if math.isfinite(q) else self.n + 1
        if t < exp.start_time - 1e-9 * exp.step or k > self.n or (not allow_stop and
                                                                   k >= self.n):
            span = (f"[{exp.start_time:g}, {t_stop:g}]" if allow_stop else
                    f"[{exp.start_time:g}, {t_stop:g})")
            why = ("" if allow_stop else
                   " (it acts before the doStep from its time, and there is none from the stop "
                   "time)")
            raise ConfigurationError(f"{what}: {key} {t:g} s is outside the run {span} s{why}; "
                                     f"give a time within it, or change the run's "
                                     "start/stop time")
        return k

    def window(self, what: str, start: float, stop: Optional[float], key: str = "stop"):
        ka = self.index(start, what, "start" if key == "stop" else "time")
        if stop is None:
            return ka, self.n + 1
        kb = self.index(stop, what, key, allow_stop=True)
        if stop <= start or kb <= ka:
            raise ConfigurationError(f"{what}: {key} {stop:g} s is not after its start "
                                     f"{start:g} s (by one step at least, {self.exp.step:g} s); "
                                     f"give a later {key}, or none (to the end of the run)")
        return ka, (self.n + 1 if kb > self.n else kb)

    # --------------------------------------------------------------- variables
    def variable(self, what: str, name: str, causality: str):
        inst, _, var = str(name).partition(".")
        comps = self.system.components
        if inst not in comps or not var:
            every = [f"{i}.{v.name}" for i, a in comps.items() for v in a.md.modelVariables
                     if v.causality == causality]
            raise ConfigurationError(f"{what}: unknown variable {name!r}: names are "
                                     f"INSTANCE.VARIABLE with INSTANCE one of "
                                     f"{', '.join(comps)}{_close(str(name), every)}")
        archive = comps[inst]
        v = archive.variables.get(var)
        own = [x.name for x in archive.md.modelVariables if x.causality == causality]
        if v is None:
            raise ConfigurationError(f"{what}: unknown variable {name!r}: {inst} "
                                     f"({archive.path.name}) has no variable {var!r}"
                                     f"{_close(name, [f'{inst}.{x}' for x in own])}")
        if v.type != "Real":
            raise ConfigurationError(f"{what}: {name} is {v.type}; events and faults act on "
                                     "Real variables")
        return inst, var, v

    def value(self, what: str, name: str, v, value: float) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigurationError(f"{what}: the value must be a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigurationError(f"{what}: the value {value!r} is not finite; give a finite "
                                     "value (a fault of kind nan injects NaN)")
        lo = float(v.min) if v.min is not None else -math.inf
        hi = float(v.max) if v.max is not None else math.inf
        if not lo <= value <= hi:
            unit = f" {v.unit}" if getattr(v, "unit", None) else ""
            raise ConfigurationError(f"{what}: {name} = {value:g}{unit} is out of range: the "
                                     f"model description allows [{lo:g}, {hi:g}]{unit}")
        return value

    # --------------------------------------------------------------- columns
    def column(self, name: str, **kw) -> ColumnSpec:
        spec = self.by_name.get(name)
        if spec is None:
            spec = ColumnSpec(name=name, column=self.next_col, **kw)
            self.next_col += 1
            self.by_name[name] = spec
            self.plan.specs.append(spec)
            self.plan.columns.append(name)
        return spec

    def source_of(self, src: str, out: str, dst: str, inp: str) -> int:
        """The column a consumer's input reads so far: true, output-faulted, connection-
        faulted."""
        for name in (f"fault:{src}.{out}->{dst}.{inp}", f"fault:{src}.{out}"):
            if name in self.by_name:
                return self.by_name[name].column
        return self.col[(src, out)]

    def stage(self, spec: ColumnSpec, w: _Window, target: str) -> None:
        """Add ``w`` to ``spec``'s stages, refusing one that would hide another where their
        windows overlap: a second hold of one input, or a fault of kind value or nan over an
        earlier fault of the same target. Other faults on one target compose in the order
        written (bias then gain: ``(x + bias) * gain``), which is legitimate."""
        if w.kind in ("value", "nan"):
            for other in spec.stages:
                lo, hi = max(other.ka, w.ka), min(other.kb, w.kb)
                if lo < hi:
                    held = spec.name.startswith("override:")
                    until = (f"{self.time_of(hi):g} s" if hi <= self.n else "the end")
                    raise ConfigurationError(
                        f"{_both(other.label, w.label)} both "
                        f"{'hold' if held else 'corrupt'} {target} from "
                        f"{self.time_of(lo):g} s to {until}: "
                        f"{'the later hold' if held else 'the ' + w.kind + ' fault'} would "
                        "silently hide the other there; end the first before the second "
                        f"starts (give it {'an end' if held else 'a stop'}), or drop one")
        spec.stages.append(w)

    # --------------------------------------------------------------- events
    def event(self, ev: Event) -> None:
        what = ev.describe()
        if ev.action not in ("set", "override"):
            raise ConfigurationError(f"{what}: unknown action {ev.action!r}; an event sets a "
                                     "tunable parameter (set) or holds an input (override)")
        causality = "parameter" if ev.action == "set" else "input"
        inst, var, v = self.variable(what, ev.variable, causality)
        if v.causality != causality:
            hint = ("override = ... holds an input" if v.causality == "input" else
                    "set = ... changes a tunable parameter" if v.causality == "parameter" else
                    "an output can be changed on its way to its consumers with a [[fault]] "
                    f"(kind value, target {ev.variable})")
            raise ConfigurationError(f"{what}: {ev.variable} is {_a(v.causality)}, not "
                                     f"{_a(causality)}; {hint}")
        value = self.value(what, ev.variable, v, ev.value)
        if ev.action == "set":
            if v.variability != "tunable":
                tunable = [x.name for x in self.system.components[inst].md.modelVariables
                           if x.causality == "parameter" and x.variability == "tunable"]
                which = (f" ({inst}'s tunable ones: {', '.join(tunable)})" if tunable else
                         f" ({inst} has no tunable parameter)")
                raise ConfigurationError(
                    f"{what}: {ev.variable} is a {v.variability} parameter: it cannot change "
                    f"during a run; set it before the run ([parameters] or --set "
                    f"{ev.variable}=...), or change a tunable parameter{which}")
            k = self.index(ev.time, what, "time")
            for other in self.plan.sets.get(k, ()):
                if other[:2] == (inst, var):
                    raise ConfigurationError(
                        f"{_both(self.labels[id(other[3])], self.labels[id(ev)])} both set "
                        f"{inst}.{var} at t = {self.time_of(k):g} s (communication point {k}):"
                        " one would silently win; give one event, or different times")
            self.plan.sets.setdefault(k, []).append((inst, var, value, ev))
            name = f"{inst}.{var}"
            if not any(r[0] == inst and r[1] == var for r in self.plan.recorded):
                self.plan.recorded.append((inst, var, self.next_col))
                self.plan.columns.append(name)
                self.next_col += 1
            self.plan.described.append(dict(
                event="set", variable=name, value=value, time=ev.time, step=k,
                time_applied=self.time_of(k), column=name))
            return
        ka, kb = self.window(what, ev.time, ev.end, key="end")
        name = f"override:{inst}.{var}"
        feed = self.feeds.get((inst, var))
        if feed is None:       # nobody sets it: the master does, at every point
            base = self.parameters.get(inst, {}).get(var, v.start)
            spec = self.column(name, source=None, base=float(base or 0.0),
                               consumer=(inst, var))
        else:
            src = self.source_of(feed.start_element, feed.start_connector, inst, var)
            spec = self.column(name, source=src, producer=feed.start_element)
            self.plan.reads[(inst, var)] = spec.column
        self.stage(spec, _Window("value", ka, kb, {"value": value}, what,
                                 self.labels[id(ev)]), f"{inst}.{var}")
        self.plan.described.append(dict(
            event="override", variable=f"{inst}.{var}", value=value, time=ev.time,
            end=ev.end, step=ka, time_applied=self.time_of(ka),
            end_applied=None if kb > self.n else self.time_of(kb), column=name,
            connection=str(feed) if feed is not None else None))

    # --------------------------------------------------------------- faults
    def fault(self, f: Fault) -> None:
        what = f.describe()
        if f.kind not in FAULT_KINDS:
            raise ConfigurationError(f"{what}: unknown kind {f.kind!r}{_close(f.kind, FAULT_KINDS)}"
                                     f" (kinds: {', '.join(FAULT_KINDS)})")
        required, optional = FAULT_KINDS[f.kind]
        for key in _FAULT_PARAMETERS:
            given = getattr(f, key) is not None
            if key in required and not given:
                raise ConfigurationError(f"{what}: a {f.kind} fault needs {key} = ... "
                                         f"({_MEANING[key]})")
            if given and key not in required and key not in optional:
                takes = ", ".join(required + tuple(optional)) or "no parameter"
                raise ConfigurationError(f"{what}: {key} does not go with kind {f.kind} (it "
                                         f"takes {takes})")
        params = f.parameters()
        for key in ("bias", "gain", "sigma", "value", "probability"):
            if key in params and (isinstance(params[key], bool) or
                                  not isinstance(params[key], (int, float))):
                raise ConfigurationError(f"{what}: {key} must be a number, got "
                                         f"{params[key]!r}")
        for key in ("bias", "gain", "sigma", "value"):
            if key in params and not math.isfinite(float(params[key])):
                raise ConfigurationError(f"{what}: {key} {params[key]!r} is not finite; give a "
                                         "finite number (kind nan injects NaN)")
            if key in params and abs(float(params[key])) > FAULT_PARAMETER_LIMIT:
                raise ConfigurationError(
                    f"{what}: {key} {params[key]!r} is beyond {FAULT_PARAMETER_LIMIT:g} in "
                    "magnitude: the corrupted signal would overflow to inf or NaN; give at "
                    f"most {FAULT_PARAMETER_LIMIT:g} (kind nan injects NaN)")
        if "sigma" in params and not params["sigma"] > 0:
            raise ConfigurationError(f"{what}: sigma {params['sigma']!r} must be > 0 (the "
                                     "noise's standard deviation)")
        if "probability" in params and not 0.0 < params["probability"] <= 1.0:
            raise ConfigurationError(f"{what}: probability {params['probability']!r} must be in "
                                     "(0, 1] (of each sample in the window being lost)")
        if "seed" in params and not (isinstance(params["seed"], int) and params["seed"] >= 0):
            raise ConfigurationError(f"{what}: seed {params['seed']!r} must be a whole number "
                                     ">= 0")
        src_name, arrow, dst_name = (x.strip() for x in str(f.target).partition("->"))
        src, out, vout = self.variable(what, src_name, "output")
        if vout.causality != "output":
            raise ConfigurationError(f"{what}: {src_name} is {_a(vout.causality)}, not an "
                                     "output; a fault acts on an output (every consumer) or on "
                                     "a connection OUTPUT -> INPUT")
        consumers = [c for c in self.system.connections
                     if (c.start_element, c.start_connector) == (src, out)]
        if arrow:
            dst, _, inp = dst_name.partition(".")
            match = [c for c in consumers if (c.end_element, c.end_connector) == (dst, inp)]
            if not match:
                have = ", ".join(str(c) for c in consumers) or "none"
                raise ConfigurationError(f"{what}: the system has no connection {src_name} -> "
                                         f"{dst_name} (the connections from {src_name}: {have})")
            name = f"fault:{src_name}->{dst_name}"
            spec = self.column(name, source=self.source_of(src, out, dst, inp), producer=src)
            self.plan.reads[(dst, inp)] = spec.column
            consumers = match
        else:
            name = f"fault:{src_name}"
            spec = self.column(name, source=self.col[(src, out)], producer=src)
            for c in consumers:
                self.plan.reads.setdefault((c.end_element, c.end_connector), spec.column)
        ka, kb = self.window(what, f.start, f.stop)
        self.stage(spec, _Window(f.kind, ka, kb, params, what, self.labels[id(f)]),
                   f.target)
        self.plan.described.append(dict(
            fault=f.kind, target=f.target, **params, start=f.start, stop=f.stop, step=ka,
            start_applied=self.time_of(ka), stop_applied=None if kb > self.n else
            self.time_of(kb), column=name, consumers=[str(c) for c in consumers]))


def plan(system, experiment, n_steps: int, col: Dict[Tuple[str, str], int], ncolumns: int,
         parameters: Dict[str, Dict[str, object]], time_of, events=(), faults=()) -> Plan:
    """Check ``events`` and ``faults`` against the system and the run (ConfigurationError,
    one line naming the problem and the fix) and lay out their columns after the
    ``ncolumns`` recorded ones. ``time_of(k)``: the time of communication point ``k``.

    Faults come first (in the order given: several on one target act one after the other),
    then the overrides, so that an override of an input holds whatever reaches it. Refused
    as ambiguous: two sets of one parameter at one communication point, two holds of one
    input that overlap, a value or nan fault overlapping an earlier fault of its target
    (:meth:`_Resolver.stage`)."""
    r = _Resolver(system, experiment, n_steps, col, ncolumns, parameters, time_of)
    faults, events = tuple(faults), tuple(events)       # read twice (a generator once)
    for name, items in (("faults", faults), ("events", events)):
        for i, item in enumerate(items):
            r.labels[id(item)] = getattr(item, "origin", None) or f"{name}[{i}]"
    # a fault on an output before one on a connection from it: the latter then acts on what
    # the former made (a sensor fault and a wiring fault together)
    faults = sorted(faults, key=lambda f: "->" in str(getattr(f, "target", "")))
    for f in faults:
        if not isinstance(f, Fault):
            raise ConfigurationError(f"faults must be cosim.core.manipulators.Fault, got "
                                     f"{type(f).__name__}")
        r.fault(f)
    for ev in sorted(events, key=lambda e: e.time if isinstance(e, Event) else 0.0):
        if not isinstance(ev, Event):
            raise ConfigurationError(f"events must be cosim.core.manipulators.Event, got "
                                     f"{type(ev).__name__}")
        r.event(ev)
    return r.plan


def describe(p: Plan) -> Tuple[List[dict], List[dict]]:
    """(events, faults) as metrics.json lists them."""
    events = [d for d in p.described if "event" in d]
    faults = [d for d in p.described if "fault" in d]
    return events, faults

