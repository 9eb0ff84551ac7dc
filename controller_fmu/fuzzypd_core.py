"""The controller's step with its state: the compiled core (``fuzzypd_core.c``) or its twin.

One step is ``Law.evaluate`` then ``Law.commit`` on the samples of ``t_k`` (README Eqs. 1-7,
F1-F9, "Timing"). Two steppers give it with one interface:

* :class:`TwinStepper`, the Python law of ``fuzzypd_model`` and its ``ControllerState``: the
  reference, and what runs where the core is not built (no C compiler);
* :class:`CoreStepper`, the same step in ``libfuzzypd_core.so`` (built by ``make fmus``,
  shipped in the FMU), called through ctypes with one array per call that holds the
  parameters, the state, the samples and the evaluation. Bit-identical to the twin
  (tests/test_controller_core.py); every number it uses (gains, scalings, universes,
  resolution, Table 1) is written into the array from the :class:`fuzzypd_model.Law`. Steps
  it cannot take exactly as the twin (an input or the step size not finite, a NaN reaching
  the fuzzy inference) it leaves to the twin, which raises what it always raised.

:func:`stepper` picks the core where it is built. No FMI in here.
"""
from __future__ import annotations

import math
import os
import struct
from typing import Dict, List

try:                                    # as controller_fmu.fuzzypd_core (the master process)
    from . import fuzzypd_model as model
    from . import fuzzypd_rules as rules
except ImportError:                     # as the FMU's top-level module, beside the law
    import fuzzypd_model as model
    import fuzzypd_rules as rules

__all__ = ["CORE_LIBRARY", "load_core", "core_parameters", "core_layout", "TwinStepper",
           "CoreStepper", "stepper"]

#: File name of the compiled core next to this module (built by ``make fmus``).
CORE_LIBRARY = "libfuzzypd_core.so"

#: layout of the core's one array (fuzzypd_core.c, enums P_*, J_*, X_*, S_*, I_*, O_*;
#: checked field by field against the C source by tools/build_fmus.py, :func:`core_layout`)
P_FUZZY, P_U_MAX, P_T_F, P_KP_RULES = 0, 1, 2, 3
P_KD_RULES = P_KP_RULES + 25
P_JOINT = P_KD_RULES + 25
#: a joint's numbers (enum J_*, from P_JOINT + k * N_JOINT) in order: gains and scalings (8),
#: the universes (lo, hi) of T_e, dT_e, dKp, dKd (8), their resolution (:func:`_joint`)
JOINT_FIELDS = ("KP_STAR", "KD_STAR", "KP2", "KI2", "TE_SCALE", "DTE_SCALE", "DKP_SCALE",
                "DKD_SCALE", "E_LO", "E_HI", "D_LO", "D_HI", "KP_LO", "KP_HI", "KD_LO", "KD_HI",
                "POINTS")
N_JOINT = len(JOINT_FIELDS)
N_PAR = P_JOINT + 2 * N_JOINT
#: per joint, written by the core's fuzzypd_prepare (enum X_*) as the twin derives them once
#: (rules.make_fast_inference): 4 / (hi - lo) of T_e and dT_e, (hi - lo) / 4 of dKp and dKd,
#: M = (points - 1) // 4 and 1 / M
DERIVED_FIELDS = ("INV_E", "INV_D", "S_KP", "S_KD", "M", "INV_M")
N_DERIVED = len(DERIVED_FIELDS)
S_STEPS = N_PAR + 2 * N_DERIVED
S_H_PREV, S_Z = S_STEPS + 1, S_STEPS + 2
S_THM_PREV = S_Z + 2
S_D_PREV = S_THM_PREV + 2
S_COUNT = S_D_PREV + 2
I_THM = S_COUNT + 2             # THM0, THM1, TL0, TL1, h: the slave's inputs, then the step
I_TL = I_THM + 2
I_H = I_TL + 2
O_OUT = I_H + 1                 # U0, U1, Kp1_0, Kd1_0, Kp1_1, Kd1_1: the FMU's output order
O_D = O_OUT + 6
O_TU, O_TI, O_V, O_SAT = O_D + 2, O_D + 4, O_D + 6, O_D + 8
O_OVERFLOW = O_SAT + 2          # 1.0: the last step's U0 + U1 + D0 + D1 is not finite
N_BUF = O_OVERFLOW + 1
#: the samples and the step size, packed into the array at I_THM in one call
_PACK_STEP = struct.Struct("5d").pack_into
_CORES: Dict[str, object] = {}


def core_layout() -> Dict[str, tuple]:
    """Every enumerator and layout macro of ``fuzzypd_core.c`` -> (its value as these tables
    make it, the Python name it stands for): ``tools/build_fmus.py`` checks the C source
    against this, field by field, before it builds the core. A joint's ``J_*`` are
    :data:`JOINT_FIELDS`, the derived ``X_*`` :data:`DERIVED_FIELDS`, both counted from the
    joint's start; the rest are this module's offsets of the same name (``NPAR`` is
    :data:`N_PAR`, ``NBUF`` :data:`N_BUF`)."""
    g = globals()
    layout = {name: (g[name], name) for name in ("P_FUZZY", "P_U_MAX", "P_T_F", "P_KP_RULES",
                                                 "P_KD_RULES", "P_JOINT")}
    layout.update({f"J_{n}": (k, f"JOINT_FIELDS[{k}]") for k, n in enumerate(JOINT_FIELDS)})
    layout["NJ"] = (N_JOINT, "N_JOINT")
    layout["NPAR"] = (N_PAR, "N_PAR")
    layout.update({f"X_{n}": (k, f"DERIVED_FIELDS[{k}]") for k, n in enumerate(DERIVED_FIELDS)})
    layout["NX"] = (N_DERIVED, "N_DERIVED")
    layout["P_DERIVED"] = (N_PAR, "N_PAR (the derived constants after the parameters)")
    layout.update({name: (value, name) for name, value in g.items()
                   if name[:2] in ("S_", "I_", "O_") and isinstance(value, int)})
    layout["NBUF"] = (N_BUF, "N_BUF")
    return layout


def load_core(folder: str | None = None):
    """The compiled core's ``(fuzzypd_step, fuzzypd_prepare)`` from ``folder`` (default: this
    module's folder), or None where it is not built or not loadable (the twin runs then). A plain C shared
    object (no Python ABI) built by ``tools/build_fmus.py``; its layout is checked against
    this module's."""
    import ctypes
    path = os.path.join(folder or os.path.dirname(os.path.abspath(__file__)), CORE_LIBRARY)
    if path in _CORES:
        return _CORES[path]
    fn = None
    if os.path.exists(path):
        try:            # PyDLL: the call keeps the GIL (a few hundred ns of pure C)
            lib = ctypes.PyDLL(path)
        except OSError:
            lib = None
        if (lib is not None and lib.fuzzypd_npar() == N_PAR
                and lib.fuzzypd_nbuf() == N_BUF):
            fn = (lib.fuzzypd_step, lib.fuzzypd_prepare)
            fn[0].restype = ctypes.c_int
            fn[1].restype = None
    _CORES[path] = fn
    return fn


def core_parameters(law: "model.Law") -> List[float]:
    """The law's numbers as the core reads them (enum P_*, J_*): ``fuzzy`` 1.0 / 0.0,
    ``U_max``, ``T_f``, Table 1 (term indices), then per joint its gains, scalings, universes
    ``(lo, hi)`` of ``T_e, dT_e, dKp, dKd`` and their resolution."""
    p = law.params
    out = [1.0 if law.fuzzy else 0.0, float(p.U_max), float(p.T_f)]
    for table in (rules.DELTA_KP_RULES, rules.DELTA_KD_RULES):
        out += [float(t) for row in table for t in row]
    for g, spec in zip(law.gains, law.specs):
        joint = _joint(law, g, spec)
        out += [float(joint[name]) for name in JOINT_FIELDS]
    assert len(out) == N_PAR
    return out


def _joint(law, g, spec) -> Dict[str, float]:
    """One joint's numbers by their names in :data:`JOINT_FIELDS` (the C enum's J_*)."""
    (e_lo, e_hi), (d_lo, d_hi), (kp_lo, kp_hi), (kd_lo, kd_hi) = (spec.T_e, spec.dT_e,
                                                                  spec.dKp, spec.dKd)
    joint = dict(KP_STAR=g.Kp_star, KD_STAR=g.Kd_star, KP2=g.Kp2, KI2=g.Ki2,
                 TE_SCALE=g.Te_scale, DTE_SCALE=g.dTe_scale, DKP_SCALE=g.dKp_scale,
                 DKD_SCALE=g.dKd_scale, E_LO=e_lo, E_HI=e_hi, D_LO=d_lo, D_HI=d_hi,
                 KP_LO=kp_lo, KP_HI=kp_hi, KD_LO=kd_lo, KD_HI=kd_hi, POINTS=law.points)
    assert tuple(joint) == JOINT_FIELDS
    return joint


def _outputs(ev) -> List[float]:
    """The FMU's outputs of an evaluation, in its order (U, then Kp1, Kd1 per joint)."""
    return [ev.U[0], ev.U[1], ev.Kp1[0], ev.Kd1[0], ev.Kp1[1], ev.Kd1[1]]


class TwinStepper:
    """The step in Python: ``Law.evaluate`` and ``Law.commit`` on a ``ControllerState``.

    ``law`` may be None until :meth:`retune` gives one (a slave whose parameters are not
    read yet); ``state`` defaults to the initial state."""

    __slots__ = ("law", "state", "ev")
    compiled = False

    def __init__(self, law, state=None):
        self.law = law
        self.state = model.initial_state() if state is None else state
        self.ev = None

    def retune(self, law) -> None:
        """Other parameters from the next step on; the state stays."""
        self.law = law

    def step(self, THM0, THM1, TL0, TL1, h) -> List[float]:
        """Evaluate the law on the samples of ``t_k`` and commit the step ``h``; the outputs
        ``[U0, U1, Kp1_0, Kd1_0, Kp1_1, Kd1_1]``. Raises what the law raises
        (``NonFiniteInputError``, ``ValueError``), the state then untouched."""
        law = self.law
        THM = (THM0, THM1)
        ev = law.evaluate(self.state, THM, (TL0, TL1))
        self.state = law.commit(self.state, ev, THM, h)
        self.ev = ev
        return _outputs(ev)

    @property
    def saturation_count(self):
        return self.state.saturation_count

    def evaluation(self):
        """The ``Evaluation`` of the last step (None before the first)."""
        return self.ev

    def overflowed(self) -> bool:
        """Whether the last step's law overflowed: ``U`` or ``dT_HM/dt`` of a joint not finite
        (``U0 + U1 + D0 + D1``), from finite inputs near 1e306 N.m (the slave refuses them)."""
        ev = self.ev
        return ev is not None and not math.isfinite(ev.U[0] + ev.U[1] + ev.dTHM[0] + ev.dTHM[1])


class CoreStepper:
    """:class:`TwinStepper` with the step in the compiled core: the same interface, outputs
    and state, to the bit (tests/test_controller_core.py)."""

    __slots__ = ("law", "_fn", "_prepare", "_buf", "_out", "_stepped")
    compiled = True

    def __init__(self, law, fn, state=None):
        import ctypes
        self._fn, self._prepare = fn
        self._buf = (ctypes.c_double * N_BUF)()
        self._out = memoryview(self._buf).cast("B").cast("d")[O_OUT:O_OUT + 6]   # the outputs
        self._stepped = False
        self.law = None
        if law is not None:
            self.retune(law)
        self.state = model.initial_state() if state is None else state

    def retune(self, law) -> None:
        self.law = law
        self._buf[:N_PAR] = core_parameters(law)
        self._prepare(self._buf)

    def step(self, THM0, THM1, TL0, TL1, h, _pack=_PACK_STEP, _at=I_THM * 8) -> List[float]:
        buf = self._buf
        _pack(buf, _at, THM0, THM1, TL0, TL1, h)
        if self._fn(buf):
            return self._twin_step(THM0, THM1, TL0, TL1, h)
        self._stepped = True
        return self._out.tolist()

    def compiled_step(self):
        """What the FMU's front-end needs to take :meth:`step` itself (interop/
        fmu_fastpath.h): the core's step function and its array as addresses, the array's
        length, where the samples (THM0, THM1, TL0, TL1), the step size, the six outputs, the
        overflow flag and the saturation counts are; None before the first step (the
        evaluation of a stepper that never stepped is None, which the front-end would not
        keep)."""
        import ctypes
        if not self._stepped:
            return None
        return dict(fn=ctypes.cast(self._fn, ctypes.c_void_p).value,
                    ctx=ctypes.addressof(self._buf), n_ctx=N_BUF, in_at=I_THM, h_at=I_H,
                    out_at=O_OUT, flag_at=O_OVERFLOW, counts_at=(S_COUNT, S_COUNT + 1))

    def _twin_step(self, THM0, THM1, TL0, TL1, h) -> List[float]:
        """A step the core left to the twin: the twin takes it (or raises) from this state."""
        twin = TwinStepper(self.law, self.state)
        out = twin.step(THM0, THM1, TL0, TL1, h)
        self.state = twin.state
        ev, buf = twin.ev, self._buf
        buf[O_OUT:O_OUT + 6] = out
        for at, pair in ((O_D, ev.dTHM), (O_TU, ev.T_u), (O_TI, ev.T_i), (O_V, ev.v),
                         (O_SAT, ev.saturated)):
            buf[at:at + 2] = [float(pair[0]), float(pair[1])]
        buf[O_OVERFLOW] = 1.0 if twin.overflowed() else 0.0
        self._stepped = True
        return out

    @property
    def state(self):
        b = self._buf
        return model.ControllerState(
            int(b[S_STEPS]), b[S_H_PREV], (b[S_Z], b[S_Z + 1]),
            (b[S_THM_PREV], b[S_THM_PREV + 1]), (b[S_D_PREV], b[S_D_PREV + 1]),
            (int(b[S_COUNT]), int(b[S_COUNT + 1])))

    @state.setter
    def state(self, s) -> None:
        b = self._buf
        b[S_STEPS], b[S_H_PREV] = float(s.steps), float(s.h_prev)
        b[S_Z:S_Z + 2] = [float(v) for v in s.z]
        b[S_THM_PREV:S_THM_PREV + 2] = [float(v) for v in s.THM_prev]
        b[S_D_PREV:S_D_PREV + 2] = [float(v) for v in s.dTHM_prev]
        b[S_COUNT:S_COUNT + 2] = [float(int(v)) for v in s.saturation_count]

    @property
    def saturation_count(self):
        b = self._buf
        return (int(b[S_COUNT]), int(b[S_COUNT + 1]))

    def overflowed(self) -> bool:
        return self._buf[O_OVERFLOW] != 0.0

    def evaluation(self):
        if not self._stepped:
            return None
        b = self._buf
        pair = lambda at: (b[at], b[at + 1])        # noqa: E731
        return model.Evaluation(U=pair(O_OUT), Kp1=(b[O_OUT + 2], b[O_OUT + 4]),
                                Kd1=(b[O_OUT + 3], b[O_OUT + 5]), T_u=pair(O_TU),
                                T_i=pair(O_TI), v=pair(O_V), dTHM=pair(O_D),
                                saturated=(b[O_SAT] != 0.0, b[O_SAT + 1] != 0.0))


def stepper(law, state=None, use_core: bool | None = None, folder: str | None = None):
    """The step of ``law`` from ``state``: :class:`CoreStepper` where the compiled core is
    built (in ``folder``, default this module's), else :class:`TwinStepper`; ``use_core``
    None that choice, True the core or RuntimeError, False the twin."""
    fn = load_core(folder) if use_core in (None, True) else None
    if use_core and fn is None:
        raise RuntimeError(f"compiled core {CORE_LIBRARY} not found or not loadable; "
                           "run 'make fmus' to build it")
    return CoreStepper(law, fn, state) if fn is not None else TwinStepper(law, state)
