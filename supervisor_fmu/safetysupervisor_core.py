"""The supervisor's compiled core (``safetysupervisor_core.c``) through ctypes, and its layout.

:class:`CoreSupervisor` is :class:`PythonSupervisor` with the per-sample work in C; the one
array the core works on holds the parameters (the fields of ``SupervisorParameters``) and
then the state at the offsets ``S_*``; :func:`core_layout` gives every C enumerator's value
as these tables make it, which ``tools/build_fmus.py`` checks field by field against the C
source before it builds the core. :class:`Supervisor` gives the core where it is built and
the twin elsewhere.
"""
from __future__ import annotations

import math
from dataclasses import fields
from typing import Dict, List, Sequence

__all__ = ["CORE_LIBRARY", "N_PAR", "N_STATE", "core_layout", "load_core", "CoreSupervisor",
           "Supervisor"]

try:                                    # in the package supervisor_fmu (the master)
    from .safetysupervisor_tables import (
        CODE_NAMES, FX, FY, INPUTS, JOINTS, POSITION_NAMES, SENSORS, Outputs, SupervisorParameters,
        initial_outputs)
    from .safetysupervisor_checks import PythonSupervisor, canonical as _f
except ImportError:                     # as the FMU's top-level module
    from safetysupervisor_tables import (
        CODE_NAMES, FX, FY, INPUTS, JOINTS, POSITION_NAMES, SENSORS, Outputs, SupervisorParameters,
        initial_outputs)
    from safetysupervisor_checks import PythonSupervisor, canonical as _f


#: File name of the compiled core next to this module (built by ``make fmus``).
CORE_LIBRARY = "libsafetysupervisor_core.so"
#: layout of the core's one array (safetysupervisor_core.c): the parameters (the fields of
#: SupervisorParameters in order), then the state (enum S_*, offsets here from the array's
#: start)
_N_IN, _N_SENSORS = len(INPUTS), len(SENSORS)
N_PAR = len(fields(SupervisorParameters))
S_K, S_T_PREV, S_HAS_PREV, S_PREV = N_PAR, N_PAR + 1, N_PAR + 2, N_PAR + 3
S_FROZEN = S_PREV + _N_IN
S_PLAUS = S_FROZEN + _N_SENSORS
S_MOTOR = S_PLAUS + 2
S_CHANGED_AT = S_MOTOR + 2
S_SAT_SINCE = S_CHANGED_AT + 2
S_SAT_SIGN = S_SAT_SINCE + 2
S_STO_VISIBLE_PREV = S_SAT_SIGN + 2
S_OUT = S_STO_VISIBLE_PREV + 1
S_RESET_SEEN = S_OUT + 5
S_A_CACHE = S_RESET_SEEN + 1
S_OPP = S_A_CACHE + 3
S_X = S_OPP + 2
S_T = S_X + _N_IN
S_FORCE = S_T + 1
N_STATE = S_FORCE + 1 - N_PAR
#: the sample and its time, packed into the array at S_X in one call
_PACK_SAMPLE = __import__("struct").Struct(f"{_N_IN + 1}d").pack_into
#: the core's return codes besides 0 (unchanged) and 1 (the outputs changed): state untouched
_SUM_OVERFLOW, _FORCE_UNDECIDED = -1, -2
_CORES: Dict[str, object] = {}


def core_layout() -> Dict[str, tuple]:
    """Every enumerator of ``safetysupervisor_core.c`` -> (its value as these tables make it,
    the Python name it stands for): ``tools/build_fmus.py`` checks the C source against this,
    field by field, before it builds the core.

    The parameters ``P_*`` are the fields of :class:`SupervisorParameters` in order, in
    capitals, a joint's prefix as the suffix 1 (shoulder) or 2 (elbow): ``shoulder_THM_max``
    is ``P_THM_MAX1``; the inputs are those of :data:`INPUTS`; the state's ``S_*`` are the
    offsets above less ``N_PAR`` (the C enum counts from the state's start); the reason codes
    are :data:`CODE_NAMES` from 1."""
    layout: Dict[str, tuple] = {}
    for k, f in enumerate(fields(SupervisorParameters)):
        name = "P_" + f.name.upper()
        for j, joint in enumerate(JOINTS, 1):
            if f.name.startswith(joint + "_"):
                name = f"P_{f.name[len(joint) + 1:].upper()}{j}"
        layout[name] = (k, f"SupervisorParameters.{f.name}")
    layout["NPAR"] = (N_PAR, "len(fields(SupervisorParameters))")
    for k, (name, *_) in enumerate(INPUTS):
        layout[POSITION_NAMES[k]] = (k, f"INPUTS[{k}] {name}")
    layout["NIN"] = (_N_IN, "len(INPUTS)")
    layout["NSENSORS"] = (_N_SENSORS, "len(SENSORS)")
    for name, value in globals().items():
        if name.startswith("S_"):
            layout[name] = (value - N_PAR, f"safetysupervisor_core.{name} - N_PAR")
    layout["NSTATE"] = (N_STATE, "N_STATE")
    for code, name in enumerate(CODE_NAMES, 1):
        layout[name] = (code, f"reason code {name}")
    return layout


def load_core(folder: str | None = None):
    """The compiled core's ``safetysupervisor_sample`` from ``folder`` (default: this
    module's folder), or None where it is not built or not loadable (the Python twin runs
    then). A plain C shared object (no Python ABI) built by ``tools/build_fmus.py``; its
    layouts are checked against this module's."""
    import ctypes
    import os
    path = os.path.join(folder or os.path.dirname(os.path.abspath(__file__)), CORE_LIBRARY)
    if path in _CORES:
        return _CORES[path]
    fn = None
    if os.path.exists(path):
        try:            # PyDLL: the call keeps the GIL (a few hundred ns of pure C; releasing
            lib = ctypes.PyDLL(path)    # and taking it back would cost ~0.1 us a sample)
        except OSError:
            lib = None
        if (lib is not None and lib.safetysupervisor_nstate() == N_STATE
                and lib.safetysupervisor_npar() == N_PAR):
            fn = lib.safetysupervisor_sample
            fn.restype = ctypes.c_int
    _CORES[path] = fn
    return fn


def _core_parameters(p: SupervisorParameters) -> List[float]:
    """The parameters as the core reads them: the fields in order, booleans 1.0 / 0.0."""
    return [(1.0 if getattr(p, f.name) else 0.0) if f.metadata["kind"] == "Boolean"
            else float(getattr(p, f.name)) for f in fields(p)]


class CoreSupervisor:
    """:class:`PythonSupervisor` with its per-sample work in the compiled core: the same
    interface, decisions, outputs and state (tests/test_supervisor_core.py). The sample
    is copied into the core's state array, so ``x`` may be reused by the caller."""

    __slots__ = ("p", "out", "_fn", "_st")

    def __init__(self, p: SupervisorParameters, fn):
        import ctypes
        p.validate()
        self.p = p
        self.out = initial_outputs()
        self._fn = fn
        st = self._st = (ctypes.c_double * (N_PAR + N_STATE))()
        st[:N_PAR] = _core_parameters(p)
        st[S_T_PREV] = math.nan
        st[S_CHANGED_AT:S_SAT_SINCE + 2] = [math.nan] * 4
        st[S_OUT + 2] = -1.0
        st[S_RESET_SEEN] = p.reset
        st[S_A_CACHE] = math.nan
        st[S_FORCE] = -1.0

    def set_parameters(self, p: SupervisorParameters) -> None:
        """As :meth:`PythonSupervisor.set_parameters`."""
        p.validate()
        self.p = p
        self._st[:N_PAR] = _core_parameters(p)
        self._st[S_A_CACHE] = math.nan

    def sample(self, t: float, x: Sequence[float], _pack=_PACK_SAMPLE,
               _at=S_X * 8) -> Outputs:
        """As :meth:`PythonSupervisor.sample`."""
        _pack(self._st, _at, *x, t)
        r = self._fn(self._st)
        if r:
            self._changed(r, t, x)
        return self.out

    def _changed(self, r, t, x):
        """The outputs changed (r = 1), or the core left the sample to Python (r < 0, the
        state untouched)."""
        st = self._st
        if r == _FORCE_UNDECIDED:      # |F_HM| at F_max to rounding: math.hypot decides
            st[S_FORCE] = 1.0 if math.hypot(x[FX], x[FY]) > self.p.F_max else 0.0
            try:
                r = self._fn(st)
            finally:
                st[S_FORCE] = -1.0
        if r == _SUM_OVERFLOW:         # every input finite, their sum not: as the twin does
            twin = self.python_twin()
            self.out = twin.sample(t, x)
            self._load(twin.to_json())
            return
        if r:
            self.out = Outputs(st[S_OUT], st[S_OUT + 1], st[S_OUT + 2], int(st[S_OUT + 3]),
                               int(st[S_OUT + 4]))

    # -------------------------------------------------------------------------- state
    def to_json(self) -> dict:
        st = self._st
        o = self.out
        ints = lambda a, n: [int(v) for v in st[a:a + n]]    # noqa: E731
        floats = lambda a, n: [_f(v) for v in st[a:a + n]]  # noqa: E731
        return dict(k=int(st[S_K]), t_prev=_f(st[S_T_PREV]),
                    prev=floats(S_PREV, _N_IN) if st[S_HAS_PREV] else [],
                    frozen=ints(S_FROZEN, _N_SENSORS), plaus=ints(S_PLAUS, 2),
                    motor=ints(S_MOTOR, 2), changed_at=floats(S_CHANGED_AT, 2),
                    sat_since=floats(S_SAT_SINCE, 2), sat_sign=floats(S_SAT_SIGN, 2),
                    opp=ints(S_OPP, 2), sto_visible_prev=st[S_STO_VISIBLE_PREV],
                    out=[o.sto, o.tripped, o.trip_time, o.reason, o.reason_joint],
                    reset_seen=int(st[S_RESET_SEEN]))

    @classmethod
    def from_json(cls, p: SupervisorParameters, d: dict, fn=None) -> "CoreSupervisor":
        fn = fn or load_core()
        if fn is None:
            raise RuntimeError(f"compiled core {CORE_LIBRARY} not found or not loadable; "
                               "run 'make fmus' to build it")
        s = cls(p, fn)
        s._load(d)
        return s

    def _load(self, d: dict) -> None:
        st = self._st
        st[S_K] = int(d["k"])
        st[S_T_PREV] = float(d["t_prev"])
        prev = [float(v) for v in d["prev"]]
        st[S_HAS_PREV] = 1.0 if prev else 0.0
        if prev:
            st[S_PREV:S_PREV + _N_IN] = prev
        st[S_FROZEN:S_FROZEN + _N_SENSORS] = [float(int(v)) for v in d["frozen"]]
        for key, at in (("plaus", S_PLAUS), ("motor", S_MOTOR), ("opp", S_OPP)):
            st[at:at + 2] = [float(int(v)) for v in d[key]]
        for key, at in (("changed_at", S_CHANGED_AT), ("sat_since", S_SAT_SINCE),
                        ("sat_sign", S_SAT_SIGN)):
            st[at:at + 2] = [float(v) for v in d[key]]
        st[S_STO_VISIBLE_PREV] = float(d["sto_visible_prev"])
        sto, tripped, trip_time, reason, joint = d["out"]
        self.out = Outputs(float(sto), float(tripped), float(trip_time), int(reason), int(joint))
        st[S_OUT:S_OUT + 5] = [float(sto), float(tripped), float(trip_time), float(int(reason)),
                               float(int(joint))]
        st[S_RESET_SEEN] = int(d["reset_seen"])

    def python_twin(self) -> PythonSupervisor:
        """A :class:`PythonSupervisor` in this one's state."""
        return PythonSupervisor.from_json(self.p, self.to_json())


class Supervisor:
    """The supervisor: :class:`CoreSupervisor` where the compiled core is built, else
    :class:`PythonSupervisor` (``use_core``: None that choice, True the core or
    RuntimeError, False the twin). Both have the same interface and take the same
    decisions."""

    def __new__(cls, p: SupervisorParameters, use_core: bool | None = None,
                folder: str | None = None):
        fn = load_core(folder) if use_core in (None, True) else None
        if use_core and fn is None:
            raise RuntimeError(f"compiled core {CORE_LIBRARY} not found or not loadable; "
                               "run 'make fmus' to build it")
        return CoreSupervisor(p, fn) if fn is not None else PythonSupervisor(p)

    @classmethod
    def from_json(cls, p: SupervisorParameters, d: dict, use_core: bool | None = None,
                  folder: str | None = None):
        s = cls(p, use_core, folder)
        if isinstance(s, CoreSupervisor):
            s._load(d)
            return s
        return PythonSupervisor.from_json(p, d)

