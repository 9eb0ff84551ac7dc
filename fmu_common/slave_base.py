"""The one slave base of the project's pythonfmu FMUs: registration, life cycle, failures.

Source of truth for every FMU. Each FMU ships its own copy under a name unique to it
(``resources/exoplant_slave_base.py``, ``resources/fuzzypd_slave_base.py``, ...): all
pythonfmu FMUs of a process share one interpreter and one ``sys.modules``, so with one name
per FMU no FMU can load another's copy (an FMU built from an older base keeps its own). The
FMU's source folder holds that name as a symbolic link to this file (``plant_fmu/
exoplant_slave_base.py -> ../fmu_common/slave_base.py``), and the build spec ships the link
(pythonfmu copies the file it points to), so the slave's import, ``import exoplant_slave_base
as base``, is the same from the source folder (tests) and inside the built FMU. How a new FMU
adopts the base: ``fmu_common/README.md``.

What a slave gets by deriving from :class:`SlaveBase`:

* **Registration.** ``_add_parameters(PARAMETER_INFO)`` (a model's parameter dataclass
  fields: default, unit, description, min, max, variability), ``_add_inputs(INPUTS)`` and
  ``_add_outputs(OUTPUTS)`` (tables of ``(name, unit, description[, depends])``),
  ``_add_real`` and ``_add_flag`` for one Real or Boolean, ``_register`` for any other
  pythonfmu variable. Every Real's value is ``self._v[vr]``; the inputs and outputs are
  contiguous (``self._v[self._in_slice]``, ``self._v[self._out_slice]``: slices in the hot
  path). ``self.meta`` holds ``{name: {unit, min, max, depends}}``, which
  tools/build_fmus.py writes into modelDescription.xml (pythonfmu 0.7 writes no units,
  bounds or ModelStructure).
* **Values.** ``get_real`` returns one slice for the outputs a master reads every step and
  first calls ``_update_outputs`` when ``_stale``; ``set_real`` stores inputs (the hot path)
  and, after initialization, refuses a fixed parameter (the instance fails) and marks a
  tunable one (``_params_changed``: ``_retune`` runs before the next step).
* **Life cycle.** ``exit_initialization_mode`` runs the slave's ``_start``. The slave writes
  ``do_step``, starting with the guard of :meth:`SlaveBase._may_step` (inline: one test in
  the hot path; a call to a base ``do_step`` would cost every step), which fails a step of
  a failed instance or of a step size not positive and finite, and runs ``_retune`` first
  when a tunable parameter changed. ``_get_fmu_state``/``_set_fmu_state`` keep the values
  and the bookkeeping; a slave adds its own state with ``super()``.
* **Failures, never raised.** pythonfmu 0.7 returns fmi2Fatal for an exception escaping a
  callback, which aborts some hosts (libcosim), and then releases the slave's Python objects
  twice on fmi2FreeInstance. So a refusal when initialization ends (``_start`` raising
  :class:`Refused` or one of the slave's ``refusals``) is logged at fmi2Error and every
  ``doStep`` then fails with it; a failed step (``_fail``) logs at fmi2Error, returns False
  and the instance stays failed. The FMU's front-end (fmu_common/fmu_frontend.c) returns
  fmi2Error from the call during which an error was logged. An unexpected exception in
  ``_start`` is a refusal too, naming the exception (one escaping ``do_step`` is turned into
  fmi2Error by the front-end, and the instance can then only be freed).

* **Fast path.** When initialization ends the slave hands itself to the FMU's front-end
  (``exo_frontend_attach``, fmu_common/fmu_fastpath.h) with its Real inputs and outputs: from
  then on the front-end serves ``fmi2GetReal``/``fmi2SetReal`` of those from ``self._v`` in
  C, doing what :meth:`get_real`/:meth:`set_real` do (a slave that overrides either does not
  attach), and after a step that succeeded asks :meth:`_fast_step` once for a compiled step
  it may take in place of ``do_step`` (None here; the plant and the controller have one).
  Outside an FMU (tests instantiating the slave) there is nothing to attach to.

FMI glue only: the models stay pure (``fmu_common/model_common.py`` is their shared part).
"""
import ctypes
import math
import os

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Status

PARAMETER, INPUT, OUTPUT = Fmi2Causality.parameter, Fmi2Causality.input, Fmi2Causality.output
FIXED, TUNABLE = Fmi2Variability.fixed, Fmi2Variability.tunable
CONTINUOUS, DISCRETE = Fmi2Variability.continuous, Fmi2Variability.discrete

_INF = math.inf
_isfinite = math.isfinite


class Refused(ValueError):
    """Raised by a slave's ``_start``: the run is refused with this message."""


class SlaveBase(Fmi2Slave):
    """Base of the project's slaves; see the module's docstring for what it does."""

    author = "exo-cosim testbed"
    version = "0.1.0"
    license = "MIT"
    #: written into modelDescription.xml (None: no DefaultExperiment)
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=3.0, step_size=1e-3)
    #: an input set after initialization changes the outputs (direct feedthrough):
    #: ``_update_outputs`` runs before the next ``get_real``
    feedthrough = False
    #: the model's exceptions that refuse the run (``_start``) or a tunable value (``_retune``)
    refusals = ()

    def __init__(self, **kwargs):
        # Few instance attributes on purpose: CPython 3.11 reads the attributes of an instance
        # with at most 29 of them from a shared-key table, ~35 ns faster each than from a
        # dict; pythonfmu sets 13, the base 12, which leaves a hot slave 4
        # (tests/test_slave_base.py checks the budget).
        super().__init__(**kwargs)
        #: unit, min, max and dependencies per variable, read by tools/build_fmus.py
        self.meta = {}
        self._v = []              # the value of every Real (None for other types), by vr
        self._param_vr = {}       # Real parameter name -> value reference
        self._par_set = frozenset()
        self._in_slice = self._out_slice = None   # self._v[...]: the inputs, the outputs
        self._all_outputs = []
        self._time = 0.0
        self._initialized = False
        self._failed = None       # why the instance failed (it then stays failed)
        self._stale = False       # the outputs need _update_outputs before they are read
        self._params_changed = False

    # ---------------------------------------------------------------- registration
    def _register(self, var, unit=None, min=None, max=None, depends=None):
        """Register any pythonfmu variable, its value where its getter keeps it; its vr."""
        vr = len(self._v)
        self._v.append(None)
        self.register_variable(var, nested=False)
        self.meta[var.name] = dict(unit=unit, min=min, max=max, depends=depends)
        return vr

    def _add_real(self, name, start, unit, description, causality, variability, min=None,
                  max=None, depends=None):
        """A Real kept in ``self._v``; `` [unit]`` ends its description unless already in it.
        Outputs have no start value (pythonfmu: initial calculated)."""
        vr = len(self._v)
        if description is not None and unit is not None and f"[{unit}]" not in description:
            description = f"{description} [{unit}]"
        kw = dict(causality=causality, variability=variability, description=description,
                  getter=lambda: self._v[vr], setter=lambda value: self._v.__setitem__(vr, value))
        if causality != OUTPUT:
            kw["start"] = float(start)
        self._register(Real(name, **kw), unit, min, max, depends)
        self._v[vr] = float(start)
        return vr

    def _add_flag(self, name, start, description):
        """A fixed Boolean parameter kept in ``self._v``; set after initialization, refused."""
        vr = len(self._v)
        self._register(Boolean(name, causality=PARAMETER, variability=FIXED, start=bool(start),
                               description=description, getter=lambda: self._v[vr],
                               setter=lambda value: self._set_flag(vr, value)))
        self._v[vr] = bool(start)
        return vr

    def _add_parameters(self, info, defaults=None, tunable=None):
        """A Real parameter per entry of a model's parameter table ``info`` (name -> unit,
        description, min, max and ``default`` or ``defaults[name]``); booleans are left to
        :meth:`_add_flag`. Tunable: the names in ``tunable``, else the entries whose
        ``variability`` is ``"tunable"``; the others are fixed."""
        for name, item in info.items():
            start = item["default"] if defaults is None else defaults[name]
            if isinstance(start, bool):
                continue
            tune = name in tunable if tunable is not None else item.get("variability") == "tunable"
            self._param_vr[name] = self._add_real(
                name, start, item["unit"], item["description"], PARAMETER,
                TUNABLE if tune else FIXED, min=item.get("min"), max=item.get("max"))
        self._par_set = frozenset(self._param_vr.values())
        return self._param_vr

    def _add_inputs(self, table):
        """Real inputs from rows ``(name, unit, description)``, start 0, contiguous; their
        value references."""
        vrs = [self._add_real(row[0], 0.0, row[1], row[2], INPUT, CONTINUOUS) for row in table]
        self._in_slice = slice(vrs[0], vrs[-1] + 1)
        return vrs

    def _add_outputs(self, table):
        """Real outputs from rows ``(name, unit, description[, depends])`` (the inputs each
        depends on directly; none when left out), contiguous: ``_all_outputs`` is what
        :meth:`get_real` serves as one slice."""
        vrs = [self._add_real(row[0], 0.0, row[1], row[2], OUTPUT, CONTINUOUS,
                              depends=tuple(row[3]) if len(row) > 3 else ())
               for row in table]
        self._out_slice = slice(vrs[0], vrs[-1] + 1)
        self._all_outputs = vrs
        return vrs

    def _parameter_values(self):
        """Real parameter name -> current value."""
        v = self._v
        return {n: v[r] for n, r in self._param_vr.items()}

    # ---------------------------------------------------------------- values
    def get_real(self, vrs):
        if self._stale:
            self._update_outputs()
        if vrs == self._all_outputs:       # what a master reads every step: one slice
            return self._v[self._out_slice]
        v = self._v
        return [v[r] for r in vrs]

    def set_real(self, vrs, values):
        v = self._v
        if self.feedthrough or not self._initialized:
            self._stale = True
        if not self._initialized or self._par_set.isdisjoint(vrs):   # inputs: the hot path
            for r, value in zip(vrs, values):
                v[r] = float(value)
            return
        for r, value in zip(vrs, values):
            if r in self._par_set:
                if self.vars[r].variability != TUNABLE:
                    self._fixed_set_late(self.vars[r].name)
                    continue
                self._params_changed = True
            v[r] = float(value)

    def _set_flag(self, vr, value):
        if self._initialized:
            self._fixed_set_late(self.vars[vr].name)
            return
        self._v[vr] = bool(value)
        self._stale = True

    def _update_outputs(self):
        """Bring the outputs up to date (a slave with ``feedthrough`` or lazily computed
        outputs overrides this)."""
        self._stale = False

    # ---------------------------------------------------------------- life cycle
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._time = float(start_time)

    def exit_initialization_mode(self):
        self._initialized = True
        self._stale = True
        try:
            self._start()
        except (Refused, *self.refusals) as err:
            self._refuse(str(err))
        except Exception as err:          # a bug: refused all the same, never raised
            self._refuse(f"{type(err).__name__}: {err}")
        _attach_fast_path(self)

    def _start(self):
        """When initialization ends: read the parameters, set the state up; raise
        :class:`Refused` (or one of ``refusals``) to refuse the run."""

    def _may_step(self, current_time, step_size):
        """The slow path of every slave's ``do_step``, which starts with::

            if (self._failed is not None or self._params_changed
                    or not 0.0 < step_size < _INF) and not self._may_step(current_time, step_size):
                return False

        (inline, not a call: the hot path stays as fast as it was). Fails the step if the
        instance failed earlier or the step size is not positive and finite; applies a changed
        tunable parameter (``_retune``) or fails the step if it is refused. True: step."""
        if self._failed is not None:
            return self._fail(f"the instance failed earlier and stays failed ({self._failed}); "
                              "reset or re-instantiate it")
        if not 0.0 < step_size < _INF:
            return self._fail(f"communicationStepSize = {step_size!r} s must be > 0 and finite")
        if self._params_changed:
            try:
                self._retune()
            except self.refusals as err:
                return self._fail(f"tunable parameter refused at t = {current_time:.6g} s: {err}")
            self._params_changed = False
        return True

    def _retune(self):
        """A tunable parameter was set: apply it before the step (raise one of
        ``refusals`` to refuse it)."""

    def _fast_step(self):
        """The compiled step the FMU's front-end may take in place of ``do_step``
        (fmu_common/fmu_fastpath.h says what the tuple holds), asked once after a step that
        succeeded; None (here): every step runs ``do_step``."""
        return None

    # ---------------------------------------------------------------- failures
    def _refuse(self, message):
        """Refuse to run: logged now at fmi2Error, and every doStep fails with it."""
        self._failed = f"refused when initialization ended: {message}"
        self.log(f"{self.instance_name}: {self._failed}", Fmi2Status.error)

    def _fail(self, message):
        """Fail the step: logged at fmi2Error; the instance stays failed. Returns False."""
        if self._failed is None:
            self._failed = message
        self.log(f"{self.instance_name}: {message}", Fmi2Status.error)
        return False

    def _inputs_finite(self, table, values, current_time):
        """Whether every input is finite; if not, the step fails naming the first one that
        is not (rows of ``table``: name, unit, ...). The hot path tests ``sum(values)``
        first and calls this only when the sum is not finite."""
        for row, value in zip(table, values):
            if not _isfinite(value):
                self._fail(f"input {row[0]} = {value!r} {row[1]} is not finite at "
                           f"t = {current_time:.6g} s; the step was rejected")
                return False
        return True

    @staticmethod
    def _values_text(table, values):
        """``"name = value unit, ..."`` for rows ``(name, unit, ...)`` of ``table`` (a
        message naming the inputs a step was given)."""
        return ", ".join(f"{row[0]} = {value!r} {row[1]}" for row, value in zip(table, values))

    def _fixed_set_late(self, name):
        self._failed = f"fixed parameter {name} was set after initialization"
        self.log(f"parameter {name} has variability 'fixed': it can only be set before "
                 "initialization ends; the value was not applied and the instance is now "
                 "failed", Fmi2Status.error)

    # ---------------------------------------------------------------- FMU state
    def _get_fmu_state(self):
        return dict(v=list(self._v), time=self._time, failed=self._failed,
                    initialized=self._initialized, params_changed=self._params_changed,
                    stale=self._stale)

    def _set_fmu_state(self, state):
        self._v = [value if value is None or isinstance(value, bool) else float(value)
                   for value in state["v"]]
        self._time = float(state["time"])
        self._failed = state["failed"]
        self._initialized = bool(state["initialized"])
        self._params_changed = bool(state["params_changed"])
        self._stale = bool(state.get("stale", True))


# ---------------------------------------------------------------- fast path
def _attach_fast_path(slave):
    """Hand ``slave`` to its FMU's front-end (fmu_common/fmu_fastpath.h): a mask per value
    reference, 1 for a Real input, 2 for a Real output (:meth:`SlaveBase.get_real` and
    :meth:`SlaveBase.set_real` keep every Real in ``slave._v[vr]``, whatever its getter).
    Nothing happens outside an FMU, for a slave whose ``get_real``/``set_real`` are its
    own, or with ``EXO_FMU_FASTPATH=0``."""
    cls = type(slave)
    if (slave.resources is None or cls.get_real is not SlaveBase.get_real
            or cls.set_real is not SlaveBase.set_real):
        return False
    path = os.path.join(slave.resources, os.pardir, "binaries", "linux64", f"{cls.__name__}.so")
    # the library running this call, already loaded (dlopen finds it); not cached: the same
    # path may hold another FMU's library later
    try:
        attach = ctypes.PyDLL(path).exo_frontend_attach     # PyDLL: called with the GIL
        attach.argtypes = (ctypes.py_object, ctypes.c_char_p, ctypes.c_size_t, ctypes.c_int)
        attach.restype = ctypes.c_int
    except (OSError, AttributeError):       # no front-end, or one without a fast path
        return False
    kinds = {INPUT: 1, OUTPUT: 2}
    mask = bytes(kinds.get(slave.vars[vr].causality, 0) if isinstance(slave.vars.get(vr), Real)
                 else 0 for vr in range(len(slave._v)))
    return bool(attach(slave, mask, len(mask), int(bool(cls.feedthrough))))
