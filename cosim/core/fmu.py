"""FMU archives and slave instances on FMPy's ``FMU2Slave`` API (``fmpy.fmi2``).

* :class:`FmuArchive` reads the model description and extracts the FMU **once per process**
  (cached by path, size and modification time; the folders are removed at exit).
* :class:`Slave` is one instance: instantiated with ``loggingOn=True`` and a logger callback
  that collects the messages of this instance only (pythonfmu forwards its ``log()`` calls
  only when logging is on). Every failed call raises :class:`~cosim.core.errors.FMUCallError`
  naming the instance, the FMI function, the status and the message the FMU logged.
  FMPy raises ``FMICallException`` for fmi2Discard as well as fmi2Error/fmi2Fatal. Our FMUs'
  front-end returns fmi2Error for every refusal (interop/README.md section 4); a raw pythonfmu
  FMU returns fmi2Discard when ``do_step`` returns False and fmi2Fatal when a Python exception
  escapes.
* :meth:`Slave.fast_functions` gives raw ctypes pointers to ``fmi2GetReal``, ``fmi2SetReal``
  and ``fmi2DoStep`` whose arguments are plain addresses: the master's stepping loop calls
  them with preallocated arrays and checks the returned status itself (FMPy's
  ``FMU2Slave.getReal`` builds two ctypes arrays and a list per call).
"""
from __future__ import annotations

import atexit
import contextlib
import itertools
import re
import shutil
import sys
import tempfile
import zipfile
from ctypes import c_double, c_int, c_size_t, c_void_p
from pathlib import Path
from typing import Dict, List, Tuple

from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, calloc, free, fmi2CallbackAllocateMemoryTYPE,
                       fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions,
                       fmi2CallbackLoggerTYPE, fmi2StepFinishedTYPE)

from .errors import FMUCallError, FMUFileError

__all__ = ["FmuArchive", "Slave", "clean_message", "STATUS_NAMES"]

STATUS_NAMES = FMUCallError.STATUS

_ARCHIVES: Dict[Tuple[str, int, int], "FmuArchive"] = {}
_TMP_ROOT: List[str] = []


def _tmp_root() -> str:
    if not _TMP_ROOT:
        _TMP_ROOT.append(tempfile.mkdtemp(prefix="exo_cosim_"))
        atexit.register(shutil.rmtree, _TMP_ROOT[0], True)
    return _TMP_ROOT[0]


def archive_key(path: Path, missing: str, not_zip: str) -> tuple:
    """The cache key of a zip archive on disk (path, size, modification time); FMUFileError
    with ``missing`` when it does not exist, ``not_zip`` when it is not a zip file."""
    try:
        st = path.stat()
    except OSError:
        raise FMUFileError(missing) from None
    if not zipfile.is_zipfile(path):
        raise FMUFileError(not_zip)
    return (str(path.resolve()), st.st_size, st.st_mtime_ns)


class FmuArchive:
    """One FMU file: its model description and the folder it was extracted to (once)."""

    def __init__(self, path: Path, md, unzip_dir: str):
        self.path = path
        self.md = md
        self.unzip_dir = unzip_dir
        self.variables = {v.name: v for v in md.modelVariables}
        self.model_identifier = md.coSimulation.modelIdentifier
        self.outputs = [v for v in md.modelVariables if v.causality == "output"]
        self.inputs = [v for v in md.modelVariables if v.causality == "input"]
        #: built by pythonfmu: its binary runs Python and takes the GIL itself on every call
        self.is_pythonfmu = (Path(unzip_dir) / "resources" / "slavemodule.txt").exists()
        deps = {u.variable.name: u.dependencies for u in md.outputs}
        #: output name -> names of the inputs it depends on directly (ModelStructure/Outputs;
        #: a missing ``dependencies`` attribute means "all inputs", FMI 2.0 section 2.2.8)
        self.feedthrough: Dict[str, List[str]] = {}
        for v in self.outputs:
            d = deps.get(v.name)
            names = [i.name for i in self.inputs] if d is None else [
                x.name for x in d if x.causality == "input"]
            self.feedthrough[v.name] = names

    @classmethod
    def load(cls, path) -> "FmuArchive":
        path = Path(path)
        key = archive_key(path, f"FMU {path} not found; build it with 'make fmus' or give the "
                                "path of an existing .fmu file",
                          f"{path} is not an FMU (not a zip archive); give the path of an FMI "
                          "2.0 co-simulation .fmu file")
        archive = _ARCHIVES.get(key)
        if archive is None:
            try:
                md = read_model_description(str(path), validate=False)
            except Exception as err:   # fmpy raises bare Exception for a bad description
                raise FMUFileError(f"{path}: cannot read modelDescription.xml ({err}); rebuild "
                                   "the FMU") from None
            if md.fmiVersion != "2.0" or md.coSimulation is None:
                raise FMUFileError(f"{path} is not an FMI 2.0 co-simulation FMU (fmiVersion "
                                   f"{md.fmiVersion}); the master drives FMI 2.0 CS only")
            try:
                unzip_dir = extract(str(path), unzipdir=tempfile.mkdtemp(dir=_tmp_root()))
            except (zipfile.BadZipFile, OSError, EOFError) as err:
                raise FMUFileError(f"cannot extract {path} ({err}); rebuild the FMU "
                                   "('make fmus')") from None
            archive = cls(path, md, unzip_dir)
            _ARCHIVES[key] = archive
        return archive


_FATAL_RE = re.compile(r"^Fatal py exception encountered: \[(\w+)\][^\n]*\n(?P<exc>.*)$", re.S)
_EXC_RE = re.compile(r"^(?P<type>\w+)\((?P<q>['\"])(?P<text>.*)(?P=q),?\)$", re.S)


def clean_message(text: str) -> str:
    """One line from what an FMU logged: pythonfmu's ``Fatal py exception ...`` wrapper and
    the exception's repr are reduced to ``Type: text``."""
    text = text.strip()
    m = _FATAL_RE.match(text)
    if m:
        exc = m.group("exc").strip()
        e = _EXC_RE.match(exc)
        text = f"{e.group('type')}: {e.group('text')}" if e else exc
        text = text.replace("\\'", "'").replace('\\"', '"')
    return " | ".join(line.strip() for line in text.splitlines() if line.strip())


@contextlib.contextmanager
def _own_modules(resources: Path):
    """Let a pythonfmu FMU import its *own* modules while it is instantiated.

    pythonfmu imports the slave module (named in ``resources/slavemodule.txt``) and what it
    imports by their plain names into the one interpreter of the process: a module of the
    same name imported before (by another FMU, or by a test from the source folder) would
    silently be used instead of the FMU's copy. So the FMU's top-level modules are taken out
    of ``sys.modules`` for the instantiation and the previous entries put back afterwards;
    the FMU keeps references to its own copies.
    """
    if not (resources / "slavemodule.txt").exists():
        yield
        return
    names = {p.stem for p in resources.glob("*.py")}
    here = str(resources.resolve())
    saved = {}
    for name in names:
        mod = sys.modules.get(name)
        if mod is not None and not str(Path(getattr(mod, "__file__", "") or "").resolve()
                                       ).startswith(here):
            saved[name] = sys.modules.pop(name)
    try:
        yield
    finally:
        for name in names:
            if name in saved:
                sys.modules[name] = saved[name]
            elif name in sys.modules and str(Path(getattr(sys.modules[name], "__file__", "")
                                                  or "").resolve()).startswith(here):
                del sys.modules[name]       # nobody had it before: leave no trace


def _dispatch(env, instance_name, status, category, message):
    slave = _REGISTRY.get(env)
    if slave is None:      # an FMU that does not pass componentEnvironment back
        name = instance_name.decode("utf-8", "replace") if instance_name else ""
        slave = next((s for s in reversed(list(_REGISTRY.values())) if s.name == name), None)
    if slave is not None:
        slave._log(status, category, message)


_LOGGER = fmi2CallbackLoggerTYPE(_dispatch)
_REGISTRY: Dict[int, "Slave"] = {}
_ENV_IDS = itertools.count(1)


def _binary_problem(archive: FmuArchive, name: str, err: Exception) -> str:
    """The one line of an FMU whose binary for this platform is missing or does not load."""
    from fmpy import platform, sharedLibraryExtension
    lib = f"binaries/{platform}/{archive.model_identifier}{sharedLibraryExtension}"
    fix = (f"give an FMU built for {platform} (the project's: rebuild them with 'make fmus')")
    if not (Path(archive.unzip_dir) / lib).is_file():
        return (f"{archive.path}: the FMU has no {lib}, the binary of this platform, for "
                f"instance '{name}'; {fix}")
    why = str(err).replace(str(archive.unzip_dir), "").strip().rstrip(".")
    why = why.rsplit(": ", 1)[-1] if ": " in why else why
    return (f"{archive.path}: its {lib} cannot be loaded for instance '{name}' ({why}); "
            f"{fix}")


class Slave:
    """One FMI 2.0 co-simulation instance of an :class:`FmuArchive`."""

    def __init__(self, name: str, archive: FmuArchive):
        self.name = name
        self.archive = archive
        #: (status, category, message) logged by this instance, in order
        self.messages: List[Tuple[int, str, str]] = []
        self._seen = 0
        self.time: float | None = None     # the communication point being worked on
        self.phase = "loaded"
        self.during = ""                   # e.g. " during initialization", for messages
        self.failed_status = 0
        try:
            self.fmu = FMU2Slave(guid=archive.md.guid, unzipDirectory=archive.unzip_dir,
                                 modelIdentifier=archive.model_identifier, instanceName=name)
        except Exception as err:    # FMPy: "Cannot find shared library ..." (bare Exception)
            raise FMUFileError(_binary_problem(archive, name, err)) from None
        # One Python logger for the process; the instance is told apart by the
        # componentEnvironment. FMPy's addLoggerProxy is not used: its C proxy keeps one
        # process-wide pointer to the last Python callback registered (a dangling one once
        # that callback's owner is freed), and formats the message with vsnprintf although
        # pythonfmu passes the message itself as the format (a "%" in it would be read as a
        # conversion). The message arrives as the FMU passed it.
        self._env_id = next(_ENV_IDS)
        _REGISTRY[self._env_id] = self
        cb = fmi2CallbackFunctions()
        cb.logger = _LOGGER
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        cb.stepFinished = fmi2StepFinishedTYPE()
        cb.componentEnvironment = self._env_id
        self._callbacks = cb

    # ------------------------------------------------------------------ logging
    def _log(self, status, category, message):
        # The message is a printf format with no arguments: our FMUs' front-end doubles a
        # "%" in the text (fmu_common/fmu_frontend.c), which is undone here.
        text = message.decode("utf-8", "replace").replace("%%", "%") if message else ""
        cat = category.decode("utf-8", "replace") if category else ""
        self.messages.append((int(status), cat, text))

    def new_messages(self) -> List[Tuple[int, str, str]]:
        new = self.messages[self._seen:]
        self._seen = len(self.messages)
        return new

    def last_problem(self) -> str:
        """The most relevant logged message: the last at error level or above, else the last."""
        bad = [m for m in self.messages if m[0] >= 2]
        pick = (bad or self.messages or [(0, "", "")])[-1]
        return clean_message(pick[2])

    # ------------------------------------------------------------------ calls
    def fail(self, function: str, status: int, during: str | None = None, cls=FMUCallError):
        """Record a failed call and return the error to raise."""
        self.failed_status = max(self.failed_status, int(status))
        return cls(self.name, function, status, self.time, self.last_problem(),
                   self.during if during is None else during)

    def call(self, function: str, *args, **kwargs):
        """Call an ``FMU2Slave`` method; a status above fmi2Warning raises FMUCallError."""
        try:
            return getattr(self.fmu, function)(*args, **kwargs)
        except FMICallException as err:
            raise self.fail(err.function, err.status) from None

    def instantiate(self) -> None:
        with _own_modules(Path(self.archive.unzip_dir) / "resources"):
            self._instantiate()

    def _instantiate(self) -> None:
        try:
            self.fmu.instantiate(visible=False, callbacks=self._callbacks, loggingOn=True)
        except FMICallException as err:
            raise self.fail(err.function, err.status) from None
        except Exception as err:   # FMPy: "Failed to instantiate model"
            raise FMUCallError(self.name, "fmi2Instantiate", 4, None,
                               self.last_problem() or str(err)) from None
        self.phase = "instantiated"

    def set_values(self, values: Dict[str, object]) -> None:
        """Set variables by name, each with the FMI type of its model description."""
        by_type: Dict[str, Tuple[List[int], List[object]]] = {}
        for name, value in values.items():
            v = self.archive.variables[name]
            vrs, vals = by_type.setdefault(v.type, ([], []))
            vrs.append(v.valueReference)
            vals.append(value)
        for typ, (vrs, vals) in by_type.items():
            if typ == "Real":
                self.call("setReal", vrs, [float(x) for x in vals])
            elif typ in ("Integer", "Enumeration"):
                self.call("setInteger", vrs, [int(x) for x in vals])
            elif typ == "Boolean":
                self.call("setBoolean", vrs, [bool(x) for x in vals])
            elif typ == "String":
                self.call("setString", vrs, [str(x) for x in vals])

    def get_values(self, names: List[str]) -> List[float]:
        """Values of variables by name, as floats (Boolean as 0/1), in one call per type."""
        out: List[float] = [0.0] * len(names)
        by_type: Dict[str, Tuple[List[int], List[int]]] = {}
        for k, name in enumerate(names):
            v = self.archive.variables[name]
            idx, vrs = by_type.setdefault(v.type, ([], []))
            idx.append(k)
            vrs.append(v.valueReference)
        getter = {"Real": "getReal", "Integer": "getInteger", "Enumeration": "getInteger",
                  "Boolean": "getBoolean"}
        for typ, (idx, vrs) in by_type.items():
            values = self.call(getter[typ], vrs)
            for k, value in zip(idx, values):
                out[k] = float(value)
        return out

    def fast_functions(self):
        """``(component, getReal, setReal, doStep)`` as raw ctypes functions taking addresses.

        Fresh function objects (``dll[name]``), so FMPy's own prototypes are untouched.
        """
        dll = self.fmu.dll
        get, set_, step = dll["fmi2GetReal"], dll["fmi2SetReal"], dll["fmi2DoStep"]
        for fn in (get, set_):
            fn.argtypes = (c_void_p, c_void_p, c_size_t, c_void_p)
            fn.restype = c_int
        step.argtypes = (c_void_p, c_double, c_double, c_int)
        step.restype = c_int
        return self.fmu.component, get, set_, step

    def fast_getter(self, fmi_type: str):
        """Raw ``fmi2GetInteger`` or ``fmi2GetBoolean`` (both fill ``int`` arrays)."""
        name = {"Integer": "fmi2GetInteger", "Enumeration": "fmi2GetInteger",
                "Boolean": "fmi2GetBoolean"}[fmi_type]
        fn = self.fmu.dll[name]
        fn.argtypes = (c_void_p, c_void_p, c_size_t, c_void_p)
        fn.restype = c_int
        return fn, name

    def close(self) -> None:
        """Terminate (unless the instance reported fmi2Error/fmi2Fatal) and free; never raises.

        After fmi2Error FMI 2.0 allows only fmi2FreeInstance (and fmi2Reset). After
        **fmi2Fatal the instance is not freed**: pythonfmu 0.7 turns an escaping Python
        exception into fmi2Fatal in ``handle_py_exception``, which already releases the
        instance's Python objects (``cleanPyObject``: the slave class, the slave and its log
        queue, with ``Py_XDECREF`` and without clearing the pointers); ``fmi2FreeInstance``
        runs ``cleanPyObject`` again, and the second release corrupts the interpreter shared
        by every pythonfmu FMU of the process (a later garbage collection crashes). The
        instance is leaked instead; FMI 2.0 regards it as unusable after fmi2Fatal anyway.
        """
        if self.phase in ("initialization", "initialized") and self.failed_status < 3:
            try:
                self.fmu.terminate()
            except Exception:   # noqa: BLE001 - a failing terminate must not hide the cause
                pass
        if self.phase != "loaded" and self.failed_status < 4:
            try:
                self.fmu.fmi2FreeInstance(self.fmu.component)
            except Exception:   # noqa: BLE001
                pass
        # Unload the library now (FMPy's freeInstance does the same). A pythonfmu 0.7 library
        # still loaded when the process exits writes to freed memory: its static
        # ``shared_ptr<PyState>`` is destroyed by the exit handlers before the library's
        # ``__attribute__((destructor))`` assigns nullptr to it (valgrind: invalid read in
        # finalizePythonInterpreter), and glibc aborts the exit ("corrupted double-linked
        # list", exit status -6). On dlclose the destructor runs first and all is well.
        try:
            self.fmu.freeLibrary()
        except Exception:       # noqa: BLE001
            pass
        self.phase = "freed"
        _REGISTRY.pop(self._env_id, None)


def status_of(value: int) -> str:
    return STATUS_NAMES.get(int(value), f"status {value}")

