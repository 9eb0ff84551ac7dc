"""Test helpers: systems built once per process into a temporary folder, the models' names.

* :func:`standin_ssp` — fmus/HumanMotion.fmu, fmus/ExoPlant.fmu, fmus/SafetySupervisor.fmu
  and the controller stand-in (``cosim/standin``, built here with pythonfmu) as an SSP;
* :func:`fmus_ssp` — the SSP of the built FMUs of ``fmus/`` with the real controller.

Both return None when an FMU they need is not built (tests skip with the fix).

* :func:`alias_models` — the FMUs' model modules also under the plain names their slaves
  import them by (``exoplant_model`` is ``plant_fmu.exoplant_model``), so that a slave
  instantiated in this process (a test, a benchmark) and the master's code share one module
  object per file;
* :func:`require_core`, :func:`needs_core` — the one rule for a test that needs a compiled
  core (a model's ``lib*_core.so``, the master's ``libexoexchange.so``): where it is not
  built, the test skips with the fix, except under ``CI=true``, where it fails;
* :func:`use_test_helpers` — that, and the test suite's helper modules (``tests/fmi_helpers.py``,
  ``tests/plant_reference.py``, ...) importable, for the tools and benchmarks that reuse them:
  with ``tools/build_fmus.py`` the only place outside the tests that edits ``sys.path``.
"""
from __future__ import annotations

import atexit
import functools
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from cosim import standin
from cosim.core import ssp
from cosim.exo import system as exo_system

_CACHE: dict = {}


def require_core(loaded: bool, library: str) -> None:
    """In a test that needs the compiled core ``library``: nothing if it is ``loaded``; else
    the test skips with the fix, or fails under ``CI=true`` (a CI machine builds every core:
    a missing one there is a broken build, not a machine without a compiler)."""
    if loaded:
        return
    import pytest
    reason = f"{library} is not built: run 'make fmus'"
    if os.environ.get("CI") == "true":
        pytest.fail(f"{reason} (CI=true: a missing compiled core fails the test)", pytrace=False)
    pytest.skip(reason)


def needs_core(loaded: bool, library: str):
    """:func:`require_core` as a decorator of a test (its fixtures and parameters kept)."""
    def decorate(test):
        if loaded:
            return test

        @functools.wraps(test)
        def without_core(*args, **kwargs):
            require_core(False, library)
        return without_core
    return decorate


def alias_models() -> None:
    """Register the model modules' packages under their plain names (see the docstring);
    :mod:`cosim.core.fmu` takes them out of ``sys.modules`` while a built FMU is
    instantiated, so an FMU still imports its own copies."""
    from controller_fmu import fuzzypd_core, fuzzypd_model, fuzzypd_rules
    from hil.bridge_fmu import exobridge_protocol
    from human_fmu import humanmotion_model
    from plant_fmu import exoplant_model
    from supervisor_fmu import (safetysupervisor_checks, safetysupervisor_core,
                                safetysupervisor_model, safetysupervisor_reaction,
                                safetysupervisor_tables)
    for module in (exoplant_model, humanmotion_model, fuzzypd_model, fuzzypd_rules,
                   fuzzypd_core, exobridge_protocol, safetysupervisor_model,
                   safetysupervisor_tables, safetysupervisor_checks, safetysupervisor_core,
                   safetysupervisor_reaction):
        sys.modules.setdefault(module.__name__.rpartition(".")[2], module)


def use_test_helpers() -> Path:
    """:func:`alias_models`, and ``tests/`` on ``sys.path``; returns that folder."""
    alias_models()
    tests = ssp.ROOT / "tests"
    if str(tests) not in sys.path:
        sys.path.insert(0, str(tests))
    return tests


def _tmp() -> Path:
    if "dir" not in _CACHE:
        _CACHE["dir"] = Path(tempfile.mkdtemp(prefix="cosim_test_"))
        atexit.register(shutil.rmtree, _CACHE["dir"], True)
    return _CACHE["dir"]


def _built(*names) -> bool:
    return all((ssp.ROOT / "fmus" / n).exists() for n in names)


def standin_fmu() -> Path:
    """Built in a subprocess: once an FMU has run in this process, ``import pythonfmu`` may
    resolve to the copy in that FMU's resources/ (pythonfmu puts the folder on sys.path),
    which has no binaries to ship."""
    if "standin" not in _CACHE:
        dest = _tmp() / "standin"
        subprocess.run([sys.executable, "-m", "cosim.standin", "--dest", str(dest)],
                       check=True, capture_output=True, cwd=ssp.ROOT)
        _CACHE["standin"] = dest / f"{standin.NAME}.fmu"
    return _CACHE["standin"]


def standin_ssp() -> Path | None:
    if not _built("HumanMotion.fmu", "ExoPlant.fmu", exo_system.COMPONENTS["supervisor"]):
        return None
    if "standin_ssp" not in _CACHE:
        _CACHE["standin_ssp"] = exo_system.build(_tmp() / "StandIn.ssp", controller=standin_fmu())
    return _CACHE["standin_ssp"]


def fmus_ssp() -> Path | None:
    """The four FMUs of ``fmus/``; a controller not built yet is built into the temporary
    folder with ``tools/build_fmus.py`` (in a subprocess: the build imports the slave)."""
    if not _built("HumanMotion.fmu", "ExoPlant.fmu", exo_system.COMPONENTS["supervisor"]):
        return None
    if "fmus_ssp" not in _CACHE:
        controller = ssp.ROOT / "fmus" / exo_system.COMPONENTS["controller"]
        if not controller.exists():
            if not (ssp.ROOT / "controller_fmu" / "fmu_spec.py").exists():
                return None
            dest = _tmp() / "controller"
            subprocess.run([sys.executable, str(ssp.ROOT / "tools" / "build_fmus.py"),
                            "--dest", str(dest), "FuzzyPDController"], check=True,
                           capture_output=True)
            controller = dest / exo_system.COMPONENTS["controller"]
        _CACHE["fmus_ssp"] = exo_system.build(_tmp() / "ExoSystem.ssp", controller=controller)
    return _CACHE["fmus_ssp"]


def stuck_task(item, shared=None):
    """A task for the executors' tests: ``{"key": k, "hang": True}`` blocks for an hour (as a
    call into an FMU that never returns would), any other item returns at once."""
    import os
    import time
    if item.get("hang"):
        time.sleep(3600)
    return dict(key=item["key"], status="ok", worker=str(os.getpid()))


def free_port() -> int:
    """A UDP port on loopback that nothing listens on (for a peer, or for nobody)."""
    import socket
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
