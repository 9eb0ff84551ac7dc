"""The master's stepping loop: its records, the compiled loop and the plain Python one.

``Master._compile`` describes one run's exchange as named records -- :class:`RealOp`
(``fmi2GetReal`` / ``fmi2SetReal`` of a run of consecutive record columns, or a master
manipulator with the same signature: :mod:`cosim.core.manipulators`), :class:`IntOp`
(``fmi2GetInteger`` / ``fmi2GetBoolean`` copied to columns) and :class:`StepOp`
(``fmi2DoStep``) -- and ``Master._loop`` runs the exchange and the doSteps of each chunk of
communication points in one call of a loop bound to them: :class:`Rows`,
``cosim/core/exchange.c`` through ctypes, when the library is built (``make fmus`` runs
``python -m cosim.core.exchange build``), and :class:`PythonRows`, the same loop in plain
Python, otherwise. Both make the same FMI calls in the same order with the same time
arithmetic: results are bit-identical (tests/test_cosim_exchange.py).

Why compiled: per communication point the Python loop spends several microseconds on its own
(ten ctypes calls, argument conversion, the bytecode around them) and releases and retakes
the GIL around each call into a pythonfmu FMU; the compiled loop spends well under 1 us.
When every instance is a pythonfmu FMU it holds the GIL (``ctypes.PyDLL``), which pythonfmu
then takes recursively (``benchmarks/bench_cosim.py``); with any other FMU in the system it
releases the GIL for the chunk (``ctypes.CDLL``), so that a C FMU never blocks the process's
other threads (a Dask worker's heartbeat, a progress bar).

    python -m cosim.core.exchange build      # cc -O2 -ffp-contract=off -> cosim/core/libexoexchange.so
"""
from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
import sys
from ctypes import POINTER, c_double, c_int, c_int64, c_size_t, c_void_p
from pathlib import Path
from typing import Any, NamedTuple, Optional, Tuple

__all__ = ["SOURCE", "LIBRARY", "available", "build", "RealOp", "IntOp", "StepOp", "Failed",
           "Rows", "PythonRows"]

HERE = Path(__file__).resolve().parent
SOURCE = HERE / "exchange.c"
LIBRARY = HERE / "libexoexchange.so"

#: EXO_COSIM_EXCHANGE=python forces the Python loop (to compare, or to rule the C loop out)
ENV = "EXO_COSIM_EXCHANGE"


# ============================================================================ records
class RealOp(NamedTuple):
    """``fn(component, vr, n, row + column)``: ``fmi2GetReal`` / ``fmi2SetReal`` of ``n``
    consecutive record columns from ``column`` (their value references at address ``vr``),
    or a master manipulator with that signature (``slave`` None).

    A set may instead name its ``columns`` (any ``n``, in the order of its value references):
    they are gathered into a buffer and set in one call. With ``skip`` it sends only the
    inputs whose values differ, byte for byte, from those its last call that returned fmi2OK
    left them at, and is not made when none does."""

    fn: Any                 # ctypes function (void *, const unsigned *, size_t, double *) -> int
    component: int          # the fmi2Component's address
    vr: int                 # address of the value-reference array
    n: int
    column: int             # first column of the run, in the row
    slave: Any              # the Slave called (None: a manipulator of the master)
    function: str           # "fmi2GetReal", "fmi2SetReal" or the manipulator's name
    columns: Tuple[int, ...] = ()     # a set of scattered columns (gathered); () a run
    skip: bool = False      # a set sends only the inputs whose values changed


class IntOp(NamedTuple):
    """``fmi2GetInteger`` / ``fmi2GetBoolean`` (both fill ``int`` arrays) into ``buffer``,
    copied to the record ``columns`` as doubles."""

    fn: Any
    component: int
    vr: int
    n: int
    buffer: Any             # ctypes c_int array of n
    columns: Tuple[int, ...]
    slave: Any
    function: str


class StepOp(NamedTuple):
    """``fmi2DoStep(component, t_k, h_k, fmi2True)``."""

    fn: Any
    component: int
    slave: Any
    function: str = "fmi2DoStep"


class Failed(NamedTuple):
    """A call that returned neither fmi2OK nor fmi2Warning: the record, its status, the
    communication point and the row index."""

    op: Any                 # RealOp, IntOp or StepOp
    status: int
    t: float
    k: int


# ============================================================================ compiled
class _RealOp(ctypes.Structure):
    _fields_ = [("fn", c_void_p), ("component", c_void_p), ("vr", c_void_p), ("n", c_size_t),
                ("offset", c_size_t), ("columns", c_void_p), ("values", c_void_p),
                ("last", c_void_p), ("sent_vr", c_void_p), ("sent", c_void_p),
                ("primed", c_int64), ("skipped", c_int64)]


class _IntOp(ctypes.Structure):
    _fields_ = [("fn", c_void_p), ("component", c_void_p), ("vr", c_void_p), ("n", c_size_t),
                ("buffer", c_void_p), ("columns", c_void_p)]


class _Step(ctypes.Structure):
    _fields_ = [("fn", c_void_p), ("component", c_void_p)]


class _Failure(ctypes.Structure):
    _fields_ = [("kind", c_int), ("index", c_int), ("status", c_int), ("pad", c_int),
                ("t", c_double), ("k", c_int64)]


_FN: dict = {}


def _function(hold_gil: bool = True):
    """``exo_rows`` from the built library, or None (not built, not loadable, or disabled);
    ``hold_gil``: through ``ctypes.PyDLL`` (the GIL stays held), else ``ctypes.CDLL``."""
    if os.environ.get(ENV, "").lower() == "python":
        return None
    if hold_gil not in _FN:
        fn = None
        if LIBRARY.exists():
            try:
                dll = ctypes.PyDLL if hold_gil else ctypes.CDLL
                fn = dll(str(LIBRARY)).exo_rows
            except OSError:
                fn = None
        if fn is not None:
            fn.argtypes = [c_void_p, c_int, c_void_p, c_int, c_void_p, c_int, c_int64, c_int64,
                           c_int64, c_void_p, c_size_t, c_int, c_double, c_double, c_int64,
                           c_int64, POINTER(_Failure)]
            fn.restype = c_int64
        _FN[hold_gil] = fn
    return _FN[hold_gil]


def available() -> bool:
    return _function() is not None


def _address(fn) -> int:
    """The entry point of a ctypes function object (what the C loop calls)."""
    return ctypes.cast(fn, c_void_p).value


def _times(time_base: str, t0: float, h: float):
    """``(t0, h)`` as the loops count: seconds, or whole nanoseconds (``time_base`` ns)."""
    if time_base == "ns":
        return round(t0 * 1e9), round(h * 1e9)
    return float(t0), float(h)


class Rows:
    """The compiled loop (``exo_rows`` of exchange.c) bound to one run's records: ``ops``
    (:class:`RealOp`), ``others`` (:class:`IntOp`), ``steps`` (:class:`StepOp`).
    ``hold_gil``: only when every FMU called is a pythonfmu FMU (see the module docstring).
    """

    def __init__(self, ops, others, steps, record, time_base: str, t0: float, h: float,
                 hold_gil: bool = True):
        self._fn = _function(hold_gil)
        if self._fn is None:
            raise RuntimeError(f"{LIBRARY.name} is not built; run 'python -m cosim.core.exchange "
                               "build' (make fmus does)")
        # exo_failure.kind: 0 a real op, 1 a doStep, 2 an integer op (exchange.c)
        self._records = (list(ops), list(steps), list(others))
        self._buffers = []          # the gathers' columns and values, the skips' last values

        def buffer(kind, values):
            array = (kind * max(1, len(values)))(*values)
            self._buffers.append(array)
            return ctypes.addressof(array)

        def real_op(op):
            gather = (buffer(c_size_t, op.columns), buffer(c_double, [0.0] * op.n)) \
                if op.columns else (None, None)
            skip = (buffer(c_double, [0.0] * op.n), buffer(ctypes.c_uint, [0] * op.n),
                    buffer(c_double, [0.0] * op.n)) if op.skip else (None, None, None)
            return _RealOp(_address(op.fn), op.component, op.vr, op.n, op.column, *gather,
                           *skip)

        self._ops = (_RealOp * max(1, len(ops)))(*[real_op(op) for op in ops])
        self._cols = [(c_size_t * len(op.columns))(*op.columns) for op in others]
        self._others = (_IntOp * max(1, len(others)))(*[
            _IntOp(_address(op.fn), op.component, op.vr, op.n, ctypes.addressof(op.buffer),
                   ctypes.addressof(cols)) for op, cols in zip(others, self._cols)])
        self._steps = (_Step * max(1, len(steps)))(*[
            _Step(_address(op.fn), op.component) for op in steps])
        self._n_ops, self._n_others, self._n_steps = len(ops), len(others), len(steps)
        self._record = record                   # C-contiguous float64, rows x columns
        self._base = record.ctypes.data
        self._ncols = record.shape[1]
        self._ns = time_base == "ns"
        t, step = _times(time_base, t0, h)
        self._t0, self._h = (0.0, 0.0) if self._ns else (t, step)
        self._t0_ns, self._h_ns = (t, step) if self._ns else (0, 0)
        self._failure = _Failure()
        #: the call that failed (:class:`Failed`) after a call returned -1
        self.failure: Optional[Failed] = None

    def __call__(self, k0: int, k1: int, n: int, kb: int = 0) -> int:
        """Rows ``k0 .. k1-1``: returns the next row, ``n + 1`` after the last, or -1 when a
        call failed (:attr:`failure` says which). ``kb``: the row held in the record's first
        row (a streamed run reuses its buffer; the C loop addresses row k at ``record + k *
        ncols``, so the base is moved back)."""
        base = self._base - kb * self._ncols * 8
        done = self._fn(self._ops, self._n_ops, self._others, self._n_others, self._steps,
                        self._n_steps, k0, k1, n, base, self._ncols, self._ns,
                        self._t0, self._h, self._t0_ns, self._h_ns,
                        ctypes.byref(self._failure))
        if done < 0:
            f = self._failure
            self.failure = Failed(self._records[f.kind][f.index], f.status, f.t, f.k)
        return done

    def skipped(self) -> int:
        """The inputs not set so far, their values unchanged (of the ops with ``skip``)."""
        return sum(self._ops[i].skipped for i in range(self._n_ops))


# ============================================================================ Python
class PythonRows:
    """The same loop as :class:`Rows`, in plain Python: the fallback where the library is
    not built (or ``EXO_COSIM_EXCHANGE=python``). The same calls in the same order, the same
    time arithmetic (exchange.c is compiled with ``-ffp-contract=off``), the same return
    values; a failed call stops the chunk (:attr:`failure`).

    The ctypes arguments of every call are converted once, here (ctypes objects convert
    faster than Python ints; only the row address changes per point)."""

    def __init__(self, ops, others, steps, record, time_base: str, t0: float, h: float):
        def args(op):
            return ctypes.c_void_p(op.component), ctypes.c_void_p(op.vr), ctypes.c_size_t(op.n)

        #: per op: the plain call's arguments, then None (a run, always called) or, for a
        #: gathered or skipped set, [values address, the gathered (destination, source)
        #: byte offsets, the bytes last set or None, inputs skipped, the value references,
        #: the sent value references' and values' buffers, the buffers]
        self._ops = [(op.fn, *args(op), op.column * 8, op, self._special(op)) for op in ops]
        self._others = [(op.fn, *args(op), ctypes.c_void_p(ctypes.addressof(op.buffer)),
                         op.buffer, tuple(enumerate(op.columns)), op) for op in others]
        self._steps = [(op.fn, ctypes.c_void_p(op.component), op) for op in steps]
        self._base = record.ctypes.data
        self._ncols = record.shape[1]
        self._flat = (ctypes.c_double * record.size).from_address(self._base)
        self._ns = time_base == "ns"
        self._t0, self._h = _times(time_base, t0, h)
        self.failure: Optional[Failed] = None

    def __call__(self, k0: int, k1: int, n: int, kb: int = 0) -> int:
        """As :meth:`Rows.__call__`."""
        ops, others, steps, flat = self._ops, self._others, self._steps, self._flat
        memmove, string_at, addressof = ctypes.memmove, ctypes.string_at, ctypes.addressof
        ncols, rowbytes, t0, h, ns = self._ncols, self._ncols * 8, self._t0, self._h, self._ns
        base = self._base - kb * rowbytes
        for k in range(k0, k1):
            if ns:            # whole nanoseconds, steps t_{k+1} - t_k (libcosim's)
                t = (t0 + k * h) / 1e9
                hd = (t0 + (k + 1) * h) / 1e9 - t
            else:
                t = t0 + k * h
                hd = h
            row = base + k * rowbytes
            first = (k - kb) * ncols
            flat[first] = t
            for fn, component, vr, m, offset, op, special in ops:
                if special is None:
                    status = fn(component, vr, m, row + offset)
                else:
                    address, gather = special[0], special[1]
                    if gather:
                        for dst, src in gather:
                            memmove(address + dst, row + src, 8)
                    else:
                        address = row + offset
                    if not op.skip:
                        status = fn(component, vr, m, address)
                    else:
                        values, last = string_at(address, 8 * op.n), special[2]
                        if last is None:            # not primed: every input
                            status = fn(component, vr, m, address)
                        elif values == last:
                            special[3] += op.n
                            continue
                        else:                       # only the inputs that changed
                            vrs, sent_vr, sent = special[4], special[5], special[6]
                            j = 0
                            for i in range(op.n):
                                if values[8 * i:8 * i + 8] != last[8 * i:8 * i + 8]:
                                    sent_vr[j] = vrs[i]
                                    memmove(addressof(sent) + 8 * j, address + 8 * i, 8)
                                    j += 1
                            special[3] += op.n - j
                            status = fn(component, c_void_p(addressof(sent_vr)), c_size_t(j),
                                        addressof(sent))
                        special[2] = values if status == 0 else None
                if status and status != 1:
                    return self._failed(op, status, t, k)
            for fn, component, vr, m, buffer_address, buffer, columns, op in others:
                status = fn(component, vr, m, buffer_address)
                if status and status != 1:
                    return self._failed(op, status, t, k)
                for j, column in columns:
                    flat[first + column] = buffer[j]
            if k == n:
                return k + 1
            for fn, component, op in steps:
                status = fn(component, t, hd, 1)
                if status and status != 1:
                    return self._failed(op, status, t, k)
        return k1

    @staticmethod
    def _special(op):
        if not (op.columns or op.skip):
            return None
        n = max(1, op.n)
        buffer = (c_double * n)()
        gather = tuple((8 * j, 8 * c) for j, c in enumerate(op.columns))
        vrs = list((ctypes.c_uint * op.n).from_address(op.vr)) if op.skip and op.n else []
        return [ctypes.addressof(buffer), gather, None, 0, vrs, (ctypes.c_uint * n)(),
                (c_double * n)(), buffer]

    def skipped(self) -> int:
        """As :meth:`Rows.skipped`."""
        return sum(special[3] for *_, special in self._ops if special is not None)

    def _failed(self, op, status: int, t: float, k: int) -> int:
        self.failure = Failed(op, status, t, k)
        return -1


def build(force: bool = False) -> Path:
    """Compile :data:`SOURCE` to :data:`LIBRARY` (skipped when the library is newer)."""
    if not force and LIBRARY.exists() and LIBRARY.stat().st_mtime >= SOURCE.stat().st_mtime:
        return LIBRARY
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise SystemExit(f"cosim.core.exchange: no C compiler (cc/gcc) found to build {LIBRARY.name}; "
                         "install gcc, or run without it (the master then uses its Python loop)")
    subprocess.run([cc, "-O2", "-fPIC", "-shared", "-ffp-contract=off", "-o", str(LIBRARY),
                    str(SOURCE)], check=True)
    return LIBRARY


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] != ["build"]:
        print("usage: python -m cosim.core.exchange build [--force]", file=sys.stderr)
        return 2
    print(f"built {build(force='--force' in argv).relative_to(HERE.parent)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
