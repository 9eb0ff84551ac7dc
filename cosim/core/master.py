"""Fixed-step co-simulation master for FMI 2.0 co-simulation FMUs (FMPy's ``FMU2Slave``).

Life cycle of one run (:meth:`Master.run`), every instance terminated and freed on every
path (``try``/``finally``):

1. ``fmi2Instantiate`` (``loggingOn=True``, one logger per instance), ``fmi2SetupExperiment``
   (``startTime``, ``stopTime``);
2. parameters set in the *instantiated* state, before ``fmi2EnterInitializationMode``
   (FMPy's order: an FMU that evaluates its outputs on entering initialization already
   sees them);
3. ``fmi2EnterInitializationMode``; one exchange in Gauss-Seidel order so that every input
   is settled (e.g. a plant starts at the pose its inputs give it);
   ``fmi2ExitInitializationMode`` in the same order;
4. for ``k = 0 .. N``: ``currentCommunicationPoint = t0 + k*h`` (never ``t += h``): the
   exchange below, the row ``k`` recorded, then ``doStep(currentCommunicationPoint,
   communicationStepSize)`` on every instance (not after the last point);
5. ``fmi2Terminate`` and ``fmi2FreeInstance``.

**Order of the exchange** (:mod:`cosim.core.order`, from the ``ModelStructure`` of the
model descriptions): ``gauss-seidel`` (default) a topological order of the gets and sets in
which reading X waits for the inputs its outputs depend on directly, so that every value at
``t_k`` is consistent; ``jacobi`` every output read before any input is set (each
direct-feedthrough edge then adds a delay of one communication step; the only order for an
algebraic loop). The recorded row holds the values that were exchanged. The settings and
the experiment: :mod:`cosim.core.settings`; the row layout and :class:`RunResult`:
:mod:`cosim.core.result`; real-time pacing: :mod:`cosim.core.pacer`.

**The stepping loop** runs on raw ctypes ``fmi2GetReal`` / ``fmi2SetReal`` / ``fmi2DoStep``
with precomputed value-reference arrays: outputs are read straight into the row of a
preallocated numpy record and inputs are set from it, one call for the consecutive sets of one
destination (straight from the row when their columns are consecutive, else gathered). Status
codes are checked inline. The exchange is a list of named records (:mod:`cosim.core.exchange`)
run by the compiled loop or, as its fallback, by the same loop in plain Python.
``skip_unchanged`` (default on): a set sends only the inputs whose values are not, bit for bit,
those its last successful call left them at, and is not made when none changed (FMI 2.0 inputs
keep their values; cosim/README.md section 3). ``record`` (patterns of the recorded outputs;
default all): only the outputs a connection, the recorder, a fault or ``reads`` read are got
and are columns (:mod:`cosim.core.reads`, ``skip_reads``).

**Events and faults** (``events=``, ``faults=``; :mod:`cosim.core.manipulators`): a parameter
event is an ``fmi2SetReal`` between two chunks of the loop, a chunk starting at its point; a
fault or an input override is a manipulator op right after the producer's get that writes a
column of its own, which the consumers' sets read. ``fail_safe=`` lets a run go on without an
instance whose ``doStep`` failed, its outputs held at given values (cosim/README.md section 9).
"""
from __future__ import annotations

import math
import os
import sys
import time as _time
from typing import Dict, List, Tuple

import numpy as np

from . import exchange as _exchange
from . import exchange_compile as _compile
from . import order as _order
from . import pacer as _pacer
from . import progress as _progress
from . import manipulators, rtsched
from . import reads as _reads
from .exchange import RealOp, StepOp
from .errors import (ConfigurationError, CosimError, FMUCallError, FMUFailure, Interrupted,
                     SystemStructureError, TimeLimitExceeded)
from .fmu import Slave
from .manipulator_runtime import Held, Runtime
from .result import RunResult
from .settings import Experiment, check_realtime, check_time_limit, resolve_settings
from .ssp import SystemSpec

__all__ = ["Experiment", "RunResult", "Master", "run_system",
           "WALL_DEADLINE", "SKIP_ENV", "skip_unchanged_default"]

#: a parameter an FMU may have (the UdpBridge does): the ``time.monotonic()`` value at which
#: its own waits must end; the master sets it from the run's time limit
WALL_DEADLINE = "wall_deadline"


# ============================================================================ master
#: EXO_COSIM_SKIP_UNCHANGED=0 turns the skipping of unchanged sets off by default (to compare)
SKIP_ENV = "EXO_COSIM_SKIP_UNCHANGED"


def skip_unchanged_default() -> bool:
    """``Master(skip_unchanged=None)``: on, unless the environment says ``0``/``off``/``no``."""
    return os.environ.get(SKIP_ENV, "1").strip().lower() not in ("0", "off", "no", "false")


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
                 skip_unchanged: bool | None = None, record=None, reads=(),
                 skip_reads: bool | None = None):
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
        #: get only the outputs something reads (cosim/core/reads.py); None: on unless
        #: EXO_COSIM_SKIP_READS=0
        self.skip_reads = _reads.skip_reads_default() if skip_reads is None else \
            bool(skip_reads)
        record, faults = _reads.patterns(record), tuple(faults or ())   # (read twice)
        every = [(i, v.name) for i, a in system.components.items() for v in a.outputs]
        got = _reads.outputs_needed(system, every, record if self.skip_reads else None,
                                    tuple(reads), faults)
        # ---- record layout: time, then every Real output of every instance that is got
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
                if v.type != "Real" or (inst, v.name) not in got:
                    continue
                self._col[(inst, v.name)] = len(self.columns)
                self.columns.append(f"{inst}.{v.name}")
                vrs.append(v.valueReference)
            self._out_vrs[inst] = vrs
        for inst, archive in system.components.items():
            by_type: Dict[str, Tuple[List[int], List[int]]] = {}
            for v in archive.outputs:
                if v.type in ("Integer", "Enumeration", "Boolean") and (inst, v.name) in got:
                    kind = "Boolean" if v.type == "Boolean" else "Integer"
                    vrs_, cols = by_type.setdefault(kind, ([], []))
                    vrs_.append(v.valueReference)
                    cols.append(len(self.columns))
                    self._col[(inst, v.name)] = len(self.columns)
                    self.columns.append(f"{inst}.{v.name}")
            self._other_outputs[inst] = [(k, a, b) for k, (a, b) in by_type.items()]
        #: instance -> {output: the inputs it depends on directly} (ModelStructure)
        self._feedthrough = {inst: a.feedthrough for inst, a in system.components.items()}
        self.order = self._exchange_order(experiment.algorithm)
        # ---- timed events and faults (cosim/core/manipulators.py): their columns after these
        self.events = tuple(events or ())
        self.faults = tuple(faults or ())
        self.plan = manipulators.plan(system, experiment, self.n_steps, self._col,
                                      len(self.columns), self.parameters, self.time_of,
                                      self.events, self.faults)
        self.columns += self.plan.columns
        #: the columns the recorder writes (``record=``: time and those matching it)
        self.recorded = _reads.recorded(system, self.columns, record)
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
        return _order.groups(self.system.connections)

    def _exchange_order(self, algorithm: str) -> List[tuple]:
        """Nodes ``("get", X)`` and ``("set", X, Y)`` in the order of the exchange
        (:func:`cosim.core.order.exchange_order`)."""
        return _order.exchange_order(self.instances, self.system.connections,
                                     self._feedthrough, algorithm)

    def describe_order(self) -> str:
        return _order.describe(self.order, self.instances)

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
                           parameters=self.parameters, sources=dict(self.system.sources),
                           recorded=list(self.recorded))
        #: this run's manipulators (fresh state: held values, draws)
        self._manip = Runtime(self.plan, exp)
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
        """The order of the exchange in initialization (:func:`cosim.core.order.init_algorithm`)."""
        return _order.init_algorithm(self.instances, self.system.connections, self._feedthrough)

    def _init_order(self) -> List[str]:
        return _order.init_order(self.instances, self.system.connections, self._feedthrough)

    # ------------------------------------------------------------------ the exchange's records
    def _compile(self, slaves, record, algorithm):
        """The exchange of one communication point as records
        (:func:`cosim.core.exchange_compile.compile_exchange`); the ctypes arrays they point
        into are kept in ``self._keep``, the Integer/Boolean outputs in ``self._others``."""
        ops, steps, self._others, self._keep = _compile.compile_exchange(self, slaves, algorithm)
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
        writers = [Held(f"{name} (fail-safe)", self.columns.index(name),
                                     held.get(name.split(".", 1)[1], math.nan))
                   for name in names]
        self._keep.append(writers)
        new_ops = []
        for o in ops:
            if o.slave is not dead:
                new_ops.append(o)
            elif o.function == "fmi2GetReal" and o.column == self._first_col[dead.name]:
                new_ops += [RealOp(w.callback, 0, 0, 0, 0, w, w.function) for w in writers]
        if not any(isinstance(o.slave, Held) for o in new_ops):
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

        pacer = None if self.realtime is None else _pacer.Pacer(h / self.realtime, n, self.on_overrun)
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


def run_system(system: SystemSpec, settings=None, experiment: Experiment = Experiment(),
               progress: bool | None = False) -> RunResult:
    """Convenience: build a :class:`Master` and run it."""
    return Master(system, settings, experiment, progress).run()

