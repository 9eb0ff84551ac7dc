"""A host that is not Python loads our FMUs: interop/c_host/host.c (dlopen + the FMI 2.0 C API).

The FMUs are unzipped with zipfile, host.c is compiled with the system's C compiler, run, and
its outputs are compared with FMPy's ``simulate_fmu`` of the same FMU with the same settings.

A pythonfmu FMU's library does not link libpython: it expects the Python C API in the global
symbol scope of the host process. A C host therefore preloads ``libpython3.11.so`` (LD_PRELOAD,
or dlopen with RTLD_GLOBAL before the FMU), and gives the embedded interpreter PYTHONHOME (the
base installation) and PYTHONPATH (the venv's site-packages) for anything the FMU's Python
code imports beyond its own resources/.
"""
import csv
import io
import json
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest

from conftest import ROOT, built_fmu

pytestmark = pytest.mark.fmu

HOST_C = ROOT / "interop" / "c_host" / "host.c"


def libpython() -> Path:
    if not sysconfig.get_config_var("Py_ENABLE_SHARED"):
        pytest.skip(f"this Python ({sys.base_prefix}) was built without --enable-shared: there "
                    "is no libpython a C host could preload for pythonfmu FMUs")
    lib = Path(sysconfig.get_config_var("LIBDIR")) / sysconfig.get_config_var("LDLIBRARY")
    if not lib.exists():
        pytest.skip(f"{lib} not found (LIBDIR/LDLIBRARY of sysconfig)")
    return lib


def host_env(preload_env: bool) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME",
                                                             "LD_PRELOAD")}
    env["PYTHONHOME"] = sys.base_prefix
    env["PYTHONPATH"] = sysconfig.get_paths()["purelib"]
    if preload_env:
        env["LD_PRELOAD"] = str(libpython())
    return env


@pytest.fixture(scope="module")
def host(tmp_path_factory):
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler (cc or gcc) on PATH: apt-get install gcc")
    import fmpy
    headers = Path(fmpy.__file__).parent / "c-code"
    out = tmp_path_factory.mktemp("host") / "host"
    run = subprocess.run([cc, "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-I",
                          str(headers), str(HOST_C), "-o", str(out), "-ldl"],
                         capture_output=True, text=True)
    assert run.returncode == 0, f"compiling host.c failed:\n{run.stderr}"
    return out


class Unzipped:
    def __init__(self, name: str, folder: Path):
        self.path = built_fmu(name)
        self.dir = folder / name
        with zipfile.ZipFile(self.path) as zf:
            zf.extractall(self.dir)
        md = ET.parse(self.dir / "modelDescription.xml").getroot()
        self.guid = md.get("guid")
        self.model_identifier = md.find("CoSimulation").get("modelIdentifier")
        self.vr = {sv.get("name"): int(sv.get("valueReference"))
                   for sv in md.iter("ScalarVariable")}


def run_host(host, fmu: Unzipped, outputs, settings, stop, step, preload="option"):
    cmd = [str(host), "--stop", repr(stop), "--step", repr(step),
           "--out", ",".join(str(fmu.vr[n]) for n in outputs)]
    for name, value in settings.items():
        cmd += ["--set", f"{fmu.vr[name]}={value!r}"]
    if preload == "option":
        cmd += ["--preload", str(libpython())]
    cmd += [str(fmu.dir), fmu.model_identifier, fmu.guid]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=60,
                          env=host_env(preload_env=preload == "env"))


def host_results(run, outputs):
    assert run.returncode == 0, f"host failed ({run.returncode}):\n{run.stderr}"
    rows = list(csv.reader(io.StringIO(run.stdout)))
    data = np.array([[float(x) for x in r] for r in rows[1:]])
    return data[:, 0], {n: data[:, k + 1] for k, n in enumerate(outputs)}


FMPY_RUN = """
import json, sys
from fmpy import simulate_fmu
path, settings, stop, step, outputs = json.loads(sys.argv[1])
res = simulate_fmu(path, start_values=settings, stop_time=stop, step_size=step,
                   output_interval=step, output=outputs, fmi_type="CoSimulation")
print(json.dumps({n: res[n].tolist() for n in ["time"] + outputs}))
"""


def fmpy_results(fmu: Unzipped, outputs, settings, stop, step):
    """FMPy's ``simulate_fmu`` in a fresh interpreter: in this one, earlier tests may have
    imported other versions of the FMU's Python modules (one interpreter, one sys.modules)."""
    arg = json.dumps([str(fmu.path), dict(settings), stop, step, list(outputs)])
    run = subprocess.run([sys.executable, "-c", FMPY_RUN, arg], capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 0, f"FMPy's run of {fmu.path.name} failed:\n{run.stderr}"
    res = json.loads(run.stdout.splitlines()[-1])
    return np.array(res["time"]), {n: np.array(res[n]) for n in outputs}


def compare(host_out, fmpy_out, tolerances):
    (th, h), (tf, f) = host_out, fmpy_out
    np.testing.assert_allclose(th, tf, rtol=0, atol=1e-12, err_msg="communication points")
    for name, tol in tolerances.items():
        np.testing.assert_allclose(h[name], f[name], rtol=0, atol=tol,
                                   err_msg=f"{name}: C host vs FMPy")


def test_human_motion_in_a_c_host_with_ld_preload(host, tmp_path):
    fmu = Unzipped("HumanMotion", tmp_path)
    outputs = ["shoulder.qH", "elbow.qH", "shoulder.dqH", "elbow.dqH"]
    settings = {"amplitude": 0.5, "frequency": 0.5}
    h = host_results(run_host(host, fmu, outputs, settings, 0.5, 1e-3, preload="env"), outputs)
    assert len(h[0]) == 501
    compare(h, fmpy_results(fmu, outputs, settings, 0.5, 1e-3),
            {"shoulder.qH": 1e-12, "elbow.qH": 1e-12, "shoulder.dqH": 1e-11,
             "elbow.dqH": 1e-11})
    assert h[1]["shoulder.qH"].max() == pytest.approx(0.5 * np.sin(2 * np.pi * 0.5 * 0.5),
                                                      abs=1e-12)


def test_exo_plant_in_a_c_host_with_rtld_global_preload(host, tmp_path):
    fmu = Unzipped("ExoPlant", tmp_path)
    outputs = ["shoulder.qM", "elbow.qM", "shoulder.iA", "elbow.iA", "shoulder.THM", "Fx"]
    settings = {"shoulder.qH": 0.3, "elbow.qH": 0.5, "shoulder.U": 2.0, "elbow.U": -1.0}
    h = host_results(run_host(host, fmu, outputs, settings, 0.2, 1e-3), outputs)
    compare(h, fmpy_results(fmu, outputs, settings, 0.2, 1e-3),
            {"shoulder.qM": 1e-12, "elbow.qM": 1e-12, "shoulder.iA": 1e-9, "elbow.iA": 1e-9,
             "shoulder.THM": 1e-8, "Fx": 1e-8})
    assert h[1]["shoulder.qM"][0] == 0.3, "the arm starts at the wearer's pose"
    assert np.ptp(h[1]["shoulder.iA"]) > 0.1, "the motors are driven"


def test_controller_in_a_c_host(host, tmp_path):
    fmu = Unzipped("FuzzyPDController", tmp_path)
    outputs = ["shoulder.U", "elbow.U", "shoulder.Kp", "elbow.Kd"]
    settings = {"shoulder.THM": 1.0, "elbow.THM": 0.5, "shoulder.TL": 0.2, "elbow.TL": -0.1}
    h = host_results(run_host(host, fmu, outputs, settings, 0.05, 1e-3), outputs)
    compare(h, fmpy_results(fmu, outputs, settings, 0.05, 1e-3),
            {"shoulder.U": 1e-9, "elbow.U": 1e-9, "shoulder.Kp": 1e-9, "elbow.Kd": 1e-12})


def test_without_libpython_the_fmu_cannot_be_loaded(host, tmp_path):
    """What a host sees when it forgets the preload: dlopen names the missing CPython symbol."""
    fmu = Unzipped("HumanMotion", tmp_path)
    run = run_host(host, fmu, ["shoulder.qH"], {}, 0.01, 1e-3, preload="none")
    assert run.returncode == 3, run.stdout + run.stderr
    assert re.search(r"cannot load .*HumanMotion\.so: .*undefined symbol: _?Py\w+", run.stderr), \
        run.stderr


def test_bad_arguments_are_refused(host):
    run = subprocess.run([str(host), "--out", "1"], capture_output=True, text=True)
    assert run.returncode == 2
    assert run.stderr.startswith("usage: host")


def test_host_requirements_lists_what_a_host_must_provide():
    """interop/host_requirements.py names libpython, PYTHONHOME, PYTHONPATH, and every
    third-party module an FMU's code imports is installed here (so that PYTHONPATH suffices)."""
    from interop.host_requirements import fmu_imports
    fmus = [built_fmu(n) for n in ("HumanMotion", "ExoPlant")]
    for fmu in fmus:
        imp = fmu_imports(fmu)
        assert "pythonfmu" in imp.shipped, imp
        assert all(d != "NOT INSTALLED" for d in imp.third_party.values()), imp.third_party
    run = subprocess.run([sys.executable, str(ROOT / "interop" / "host_requirements.py")]
                         + [str(f) for f in fmus], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stdout + run.stderr
    assert f"libpython   {libpython()}" in run.stdout
    assert f"PYTHONHOME  {sys.base_prefix}" in run.stdout
    assert "ExoPlant.fmu:" in run.stdout and "HumanMotion.fmu:" in run.stdout
