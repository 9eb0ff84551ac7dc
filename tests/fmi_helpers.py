"""Drive built FMUs through FMPy exactly as users do, with the FMU's log captured."""
from __future__ import annotations

import shutil
from ctypes import byref
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, calloc, free, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, \
    fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE
from fmpy.logging import addLoggerProxy

from cosim.testing import free_port  # noqa: F401  (re-exported for the tests)


def may_run_fifo() -> bool:
    """Whether this process may switch to SCHED_FIFO (it switches back at once)."""
    import os
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, os.sched_param(1))
    except OSError:
        return False
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    return True


def needs_rt():
    """pytest mark: skip where this process may not use SCHED_FIFO."""
    import pytest
    return pytest.mark.skipif(not may_run_fifo(), reason="this process may not use SCHED_FIFO "
                              "(run as root or with an rtprio limit)")


class FmiLog:
    """Collects what FMUs log through the FMI logger callback: (instance, status, message)."""

    def __init__(self):
        self.messages = []

    def __call__(self, component_environment, instance_name, status, category, message):
        self.messages.append((instance_name.decode(), int(status), message.decode()))

    def text(self) -> str:
        return "\n".join(m for _, _, m in self.messages)


def callbacks_for(log: FmiLog) -> fmi2CallbackFunctions:
    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(log)
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    addLoggerProxy(byref(cb))
    cb._log = log      # keep the Python callable alive as long as the structure
    return cb


class Fmu:
    """An extracted FMU with its model description: instantiate as many slaves as needed."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.md = read_model_description(str(self.path))
        self.dir = extract(str(self.path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.vars = {v.name: v for v in self.md.modelVariables}

    def slave(self, instance_name: str, log: FmiLog | None = None) -> FMU2Slave:
        s = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir,
                      modelIdentifier=self.md.coSimulation.modelIdentifier,
                      instanceName=instance_name)
        s.instantiate(callbacks=callbacks_for(log or FmiLog()), loggingOn=True)
        return s

    def cleanup(self):
        shutil.rmtree(self.dir, ignore_errors=True)




def log_master_calls(monkeypatch, log: list, what=("set", "step")) -> None:
    """Wrap the FMI functions the master's stepping loop calls (``Slave.fast_functions``):
    each fmi2GetReal (``"get"``) and fmi2SetReal (``"set"``) appends ``(instance, value
    references)`` to ``log``, each fmi2DoStep (``"step"``) ``(instance, "doStep")``."""
    import ctypes

    from cosim.core import fmu
    from cosim.core.manipulators import CALLBACK
    step_type = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_double,
                                 ctypes.c_double, ctypes.c_int)
    original = fmu.Slave.fast_functions
    keep = []

    def values(name, fn):
        @CALLBACK
        def logged(component, vr, n, data):
            log.append((name, tuple(ctypes.cast(vr, ctypes.POINTER(ctypes.c_uint))[:n])))
            return fn(component, vr, n, data)
        keep.append(logged)
        return logged

    def fast_functions(self):
        comp, get, set_, step = original(self)
        name = self.name

        @step_type
        def logged_step(component, t, h, flag):
            log.append((name, "doStep"))
            return step(component, t, h, flag)
        keep.append(logged_step)
        return (comp, values(name, get) if "get" in what else get,
                values(name, set_) if "set" in what else set_,
                logged_step if "step" in what else step)

    monkeypatch.setattr(fmu.Slave, "fast_functions", fast_functions)


class SlaveRun:
    """One instance of an extracted :class:`Fmu` driven step by step as a master would:
    ``s`` (FMPy's slave, logging to ``log``), the value references ``vin`` and ``vout`` of
    ``inputs`` and ``outputs``, the step counter ``k``; :meth:`close` ends it."""

    def __init__(self, fmu: Fmu, name: str, log: FmiLog | None = None, inputs=(), outputs=()):
        self.fmu, self.log = fmu, log or FmiLog()
        self.s = fmu.slave(name, self.log)
        self.vin = [fmu.vr[n] for n in inputs]
        self.vout = [fmu.vr[n] for n in outputs]
        self.k = 0

    def close(self):
        """fmi2Terminate and fmi2FreeInstance; after an fmi2Error FMI 2.0 allows only freeing
        (or a reset), so a refused terminate is passed over."""
        try:
            self.s.terminate()
        except FMICallException:
            pass
        self.s.freeInstance()


