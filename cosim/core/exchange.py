"""The master's stepping loop compiled: ``cosim/core/exchange.c`` through ctypes.

``Master._loop`` runs the exchange and the doSteps of each chunk of communication points
in one call of :func:`Rows.__call__` when the library is built (``make fmus`` runs
``python -m cosim.core.exchange build``), and in the generated Python function
(``Master._rows_function``) otherwise. Both make the same FMI calls in the same order with
the same time arithmetic: results are bit-identical (tests/test_cosim_exchange.py).

Why: per communication point the Python loop spends ~5 us on its own (ten ctypes calls,
argument conversion, the bytecode around them) and releases and retakes the GIL around each
call into a pythonfmu FMU; the compiled loop spends well under 1 us. When every instance
is a pythonfmu FMU it holds the GIL (``ctypes.PyDLL``), which pythonfmu then takes
recursively (``benchmarks/bench_cosim.py``); with any other FMU in the system it releases the
GIL for the chunk (``ctypes.CDLL``), so that a C FMU never blocks the process's other threads
(a Dask worker's heartbeat, a progress bar).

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

__all__ = ["SOURCE", "LIBRARY", "available", "build", "Rows"]

HERE = Path(__file__).resolve().parent
SOURCE = HERE / "exchange.c"
LIBRARY = HERE / "libexoexchange.so"

#: EXO_COSIM_EXCHANGE=python forces the Python loop (to compare, or to rule the C loop out)
ENV = "EXO_COSIM_EXCHANGE"


class _RealOp(ctypes.Structure):
    _fields_ = [("fn", c_void_p), ("component", c_void_p), ("vr", c_void_p), ("n", c_size_t),
                ("offset", c_size_t)]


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


class Rows:
    """The compiled loop bound to one run's calls.

    ``ops``: ``(fn, component, vr address, n, byte offset in row, ...)`` as
    ``Master._compile`` makes them; ``others``: ``(fn, component, vr address, n, buffer
    address, buffer, columns, ...)``; ``steps``: ``(fn, component, ...)``. ``hold_gil``:
    only when every FMU called is a pythonfmu FMU (see the module docstring).
    """

    def __init__(self, ops, others, steps, record, time_base: str, t0: float, h: float,
                 hold_gil: bool = True):
        self._fn = _function(hold_gil)
        if self._fn is None:
            raise RuntimeError(f"{LIBRARY.name} is not built; run 'python -m cosim.core.exchange "
                               "build' (make fmus does)")
        self._ops = (_RealOp * max(1, len(ops)))(*[
            _RealOp(_address(fn), comp, vr, m, off // 8) for fn, comp, vr, m, off, *_ in ops])
        self._cols = [(c_size_t * len(o[6]))(*o[6]) for o in others]
        self._others = (_IntOp * max(1, len(others)))(*[
            _IntOp(_address(fn), comp, vr, m, buf, ctypes.addressof(cols))
            for (fn, comp, vr, m, buf, *_), cols in zip(others, self._cols)])
        self._steps = (_Step * max(1, len(steps)))(*[
            _Step(_address(fn), comp) for fn, comp, *_ in steps])
        self._n_ops, self._n_others, self._n_steps = len(ops), len(others), len(steps)
        self._record = record                   # C-contiguous float64, rows x columns
        self._base = record.ctypes.data
        self._ncols = record.shape[1]
        self._ns = time_base == "ns"
        if self._ns:
            self._t0, self._h = 0.0, 0.0
            self._t0_ns, self._h_ns = round(t0 * 1e9), round(h * 1e9)
        else:
            self._t0, self._h = float(t0), float(h)
            self._t0_ns = self._h_ns = 0
        self.failure = _Failure()

    def __call__(self, k0: int, k1: int, n: int, kb: int = 0) -> int:
        """Rows ``k0 .. k1-1``: returns the next row, ``n + 1`` after the last, or -1 when a
        call failed (:attr:`failure`: kind, index, status, t, k as ``Master._loop`` wants).
        ``kb``: the row held in the record's first row (a streamed run reuses its buffer;
        the C loop addresses row k at ``record + k * ncols``, so the base is moved back)."""
        base = self._base - kb * self._ncols * 8
        return self._fn(self._ops, self._n_ops, self._others, self._n_others, self._steps,
                        self._n_steps, k0, k1, n, base, self._ncols, self._ns,
                        self._t0, self._h, self._t0_ns, self._h_ns,
                        ctypes.byref(self.failure))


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
