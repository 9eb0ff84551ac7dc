"""A host that is not Python loads our FMUs: interop/c_host/host.c and loop_host.c (plain C).

Every run here is in a clean environment, ``env -i PATH=/usr/bin:/bin``: no LD_PRELOAD, no
PYTHONHOME, no PYTHONPATH. The FMUs' front-end (fmu_common/fmu_frontend.c) finds libpython and
the build's site-packages by itself (interop/README.md section 4). The FMUs are unzipped with
zipfile, the hosts compiled with the system's C compiler, and the results compared with FMPy
(a fresh interpreter) and with our master.
"""
import csv
import io
import json
import math
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest

from conftest import ROOT, built_fmu

pytestmark = pytest.mark.fmu

HOSTS = ROOT / "interop" / "c_host"
CLEAN_ENV = {"PATH": "/usr/bin:/bin"}         # env -i PATH=/usr/bin:/bin


def _compile(source: Path, out: Path) -> Path:
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler (cc or gcc) on PATH: apt-get install gcc")
    import fmpy
    headers = Path(fmpy.__file__).parent / "c-code"
    run = subprocess.run([cc, "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-I",
                          str(headers), str(source), "-o", str(out), "-ldl"],
                         capture_output=True, text=True)
    assert run.returncode == 0, f"compiling {source.name} failed:\n{run.stderr}"
    return out


@pytest.fixture(scope="module")
def host(tmp_path_factory):
    return _compile(HOSTS / "host.c", tmp_path_factory.mktemp("host") / "host")


@pytest.fixture(scope="module")
def loop_host(tmp_path_factory):
    return _compile(HOSTS / "loop_host.c", tmp_path_factory.mktemp("loop") / "loop_host")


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
        self.outputs = [sv.get("name") for sv in md.iter("ScalarVariable")
                        if sv.get("causality") == "output" and sv.find("Real") is not None]


def run_host(host, fmu: Unzipped, outputs, settings, stop, step, env=None):
    cmd = [str(host), "--stop", repr(stop), "--step", repr(step),
           "--out", ",".join(str(fmu.vr[n]) for n in outputs)]
    for name, value in settings.items():
        cmd += ["--set", f"{fmu.vr[name]}={value!r}"]
    cmd += [str(fmu.dir), fmu.model_identifier, fmu.guid]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=60,
                          env=env or CLEAN_ENV)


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
    """FMPy's ``simulate_fmu`` in a fresh interpreter (which then exits normally)."""
    arg = json.dumps([str(fmu.path), dict(settings), stop, step, list(outputs)])
    run = subprocess.run([sys.executable, "-c", FMPY_RUN, arg], capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 0, f"FMPy's run of {fmu.path.name} failed:\n{run.stderr}"
    res = json.loads(run.stdout.splitlines()[-1])
    return np.array(res["time"]), {n: np.array(res[n]) for n in outputs}


def compare(host_out, fmpy_out, atol=1e-12):
    (th, h), (tf, f) = host_out, fmpy_out
    np.testing.assert_allclose(th, tf, rtol=0, atol=1e-12, err_msg="communication points")
    print(f"max |C host - FMPy| over {len(h)} outputs: "
          f"{max(float(np.max(np.abs(h[n] - f[n]))) for n in h):.2g}")
    for name in h:
        np.testing.assert_allclose(h[name], f[name], rtol=0, atol=atol,
                                   err_msg=f"{name}: C host vs FMPy")


@pytest.mark.parametrize("name, settings, stop", [
    ("HumanMotion", {"amplitude": 0.5, "frequency": 0.5}, 0.5),
    ("ExoPlant", {"shoulder.qH": 0.3, "elbow.qH": 0.5, "shoulder.U": 2.0, "elbow.U": -1.0}, 0.2),
    ("FuzzyPDController", {"shoulder.THM": 1.0, "elbow.THM": 0.5, "shoulder.TL": 0.2,
                           "elbow.TL": -0.1}, 0.05),
])
def test_a_clean_c_host_runs_each_contract_fmu_as_fmpy_does(host, tmp_path, name, settings,
                                                            stop):
    """No Python in the host, nothing in its environment: every Real output equals FMPy's to
    1e-12 (FMPy passes step sizes as differences of communication points, the host a constant
    h: the last bits may differ)."""
    fmu = Unzipped(name, tmp_path)
    h = host_results(run_host(host, fmu, fmu.outputs, settings, stop, 1e-3), fmu.outputs)
    assert len(h[0]) == round(stop / 1e-3) + 1
    compare(h, fmpy_results(fmu, fmu.outputs, settings, stop, 1e-3))
    if name == "HumanMotion":
        assert h[1]["shoulder.qH"].max() == pytest.approx(0.5 * np.sin(2 * np.pi * 0.5 * 0.5),
                                                          abs=1e-12)
    if name == "ExoPlant":
        assert h[1]["shoulder.qM"][0] == 0.3, "the arm starts at the wearer's pose"
        assert np.ptp(h[1]["shoulder.iA"]) > 0.1, "the motors are driven"


MASTER_RUN = """
import json, sys
sys.path.insert(0, sys.argv[1])
from cosim.core import ssp
from cosim.core.master import Experiment, Master
system = ssp.read(sys.argv[2])
m = Master(system, {}, Experiment(stop_time=float(sys.argv[3])), progress=False)
r = m.run()
assert r.failure is None, r.failure
print(json.dumps(dict(order=[list(n) for n in m.order], columns=list(r.columns),
                      instances=list(system.components),
                      data=r.data.tolist(),
                      connections=[[c.start_element, c.start_connector, c.end_element,
                                    c.end_connector] for c in system.connections])))
"""


def test_a_clean_c_host_runs_the_ssp_closed_loop_as_our_master_does(loop_host, tmp_path):
    """fmus/ExoSystem.ssp's four FMUs and connections, in the master's Gauss-Seidel order,
    driven by loop_host.c in a clean environment: every column equals our master's (FMPy) run
    to 1e-12."""
    ssp_path = ROOT / "fmus" / "ExoSystem.ssp"
    if not ssp_path.exists():
        pytest.skip("fmus/ExoSystem.ssp is not built: run 'make fmus'")
    stop = 0.3
    run = subprocess.run([sys.executable, "-c", MASTER_RUN, str(ROOT), str(ssp_path),
                          repr(stop)], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    ref = json.loads(run.stdout.splitlines()[-1])
    fmus = {"human": Unzipped("HumanMotion", tmp_path), "plant": Unzipped("ExoPlant", tmp_path),
            "controller": Unzipped("FuzzyPDController", tmp_path),
            "supervisor": Unzipped("SafetySupervisor", tmp_path)}
    assert list(fmus) == list(ref["instances"])
    cmd = [str(loop_host), "--stop", repr(stop), "--step", "0.001"]
    for inst, f in fmus.items():
        cmd += ["--fmu", inst, str(f.dir), f.model_identifier, f.guid]
    for inst, f in fmus.items():
        cmd += ["--out", inst, ",".join(str(f.vr[n]) for n in f.outputs)]
    for src, out, dst, inp in ref["connections"]:
        cmd += ["--connect", src, str(fmus[src].vr[out]), dst, str(fmus[dst].vr[inp])]
    for node in ref["order"]:
        cmd += ["--op", ":".join(node)]
    c = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=CLEAN_ENV)
    assert c.returncode == 0, c.stderr
    rows = list(csv.reader(io.StringIO(c.stdout)))
    data = np.array([[float(x) for x in r] for r in rows[1:]])
    names = {f"{inst}.{f.vr[n]}": f"{inst}.{n}" for inst, f in fmus.items() for n in f.outputs}
    columns = [names.get(h, h) for h in rows[0]]
    master = np.array(ref["data"])
    assert data.shape[0] == master.shape[0] == round(stop / 1e-3) + 1
    compared, largest = 0, 0.0
    for k, col in enumerate(columns):
        if col in ref["columns"]:
            largest = max(largest, float(np.max(np.abs(
                data[:, k] - master[:, ref["columns"].index(col)]))))
            np.testing.assert_allclose(data[:, k], master[:, ref["columns"].index(col)],
                                       rtol=0, atol=1e-12, err_msg=f"{col}: C loop vs master")
            compared += 1
    print(f"max |loop_host - master| over {compared} columns: {largest:.2g}")
    assert compared >= 20, columns
    assert np.ptp(master[:, ref["columns"].index("plant.shoulder.qM")]) > 0.1, "the arm moves"


# ---------------------------------------------------------------------- truthful statuses
@pytest.mark.parametrize("name, settings, call, match", [
    ("ExoPlant", {"m_load": -1.0}, "fmi2ExitInitializationMode",
     r"parameter m_load = -1.0 kg is not physical"),
    ("ExoPlant", {"shoulder.U": math.nan}, "fmi2DoStep",
     r"input shoulder.U = nan V is not finite at t = 0 s"),
    ("FuzzyPDController", {"shoulder.THM": math.nan}, "fmi2DoStep",
     r"input shoulder.THM = nan N.m is not finite"),
    ("VoltageReplay", {}, "fmi2ExitInitializationMode", r"parameter file is empty"),
])
def test_a_clean_c_host_gets_fmi2error_then_frees_and_exits(host, tmp_path, name, settings,
                                                           call, match):
    """A refusal is fmi2Error from the call that refuses (not fmi2OK then fmi2Discard), the
    message is logged, and the host frees the instance and exits (status 1: the run failed)."""
    import re
    fmu = Unzipped(name, tmp_path)
    run = run_host(host, fmu, fmu.outputs[:1], settings, 0.01, 1e-3)
    assert run.returncode == 1, (run.returncode, run.stderr)
    assert f"host: {call} returned fmi2Error" in run.stderr, run.stderr
    assert re.search(r"\[host\] fmi2Error logStatusError: .*" + match, run.stderr), run.stderr
    assert run.stderr.rstrip().endswith("host: instance freed"), run.stderr


def test_a_python_home_that_is_not_one_is_a_clear_message(host, tmp_path):
    """EXO_FMU_PYTHONHOME overrides the recorded base prefix; a wrong one fails
    fmi2Instantiate with the reason, the process is not aborted."""
    fmu = Unzipped("HumanMotion", tmp_path)
    run = run_host(host, fmu, fmu.outputs[:1], {}, 0.01, 1e-3,
                   env=dict(CLEAN_ENV, EXO_FMU_PYTHONHOME=str(tmp_path / "nowhere")))
    assert run.returncode == 1, run.stderr
    assert "Python's standard library is not at " in run.stderr
    assert "set EXO_FMU_PYTHONHOME to the prefix of a CPython 3." in run.stderr
    assert "host: fmi2Instantiate returned NULL" in run.stderr


def test_bad_arguments_are_refused(host, loop_host):
    run = subprocess.run([str(host), "--out", "1"], capture_output=True, text=True)
    assert run.returncode == 2
    assert run.stderr.startswith("usage: host")
    run = subprocess.run([str(loop_host)], capture_output=True, text=True)
    assert run.returncode == 2
    assert run.stderr.startswith("usage: loop_host")


def test_host_requirements_lists_what_a_host_must_provide():
    """interop/host_requirements.py names the libpython, base prefix and site-packages the
    front-end records, and every third-party module an FMU's code imports is installed here."""
    import sysconfig
    libpython = Path(sysconfig.get_config_var("LIBDIR")) / sysconfig.get_config_var("LDLIBRARY")
    from interop.host_requirements import fmu_imports
    fmus = [built_fmu(n) for n in ("HumanMotion", "ExoPlant")]
    for fmu in fmus:
        imp = fmu_imports(fmu)
        assert "pythonfmu" in imp.shipped, imp
        assert all(d != "NOT INSTALLED" for d in imp.third_party.values()), imp.third_party
    run = subprocess.run([sys.executable, str(ROOT / "interop" / "host_requirements.py")]
                         + [str(f) for f in fmus], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stdout + run.stderr
    assert f"libpython   {libpython}" in run.stdout
    assert f"PYTHONHOME  {sys.base_prefix}" in run.stdout
    assert "ExoPlant.fmu:" in run.stdout and "HumanMotion.fmu:" in run.stdout


def test_no_write_to_freed_memory_at_exit(host, tmp_path):
    """pythonfmu 0.7's wrapper alone, at process exit: its static shared_ptr<PyState> is
    destroyed by the exit handlers, then its library destructor (finalizePythonInterpreter,
    from _dl_fini) assigns nullptr to the destroyed object, a read and write of freed memory
    (valgrind: "Invalid read ... in finalizePythonInterpreter", the root of "corrupted
    double-linked list" aborts). Through the front-end, whose exit handler empties the pointer
    first, valgrind finds no error at all."""
    valgrind = shutil.which("valgrind")
    if valgrind is None:
        pytest.skip("valgrind is not installed (apt-get install valgrind)")
    fmu = Unzipped("HumanMotion", tmp_path)
    cmd = [valgrind, "--num-callers=12", str(host), "--stop", "0.002", "--out", "3",
           str(fmu.dir), fmu.model_identifier, fmu.guid]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=CLEAN_ENV)
    assert run.returncode == 0, run.stderr[-3000:]
    assert "finalizePythonInterpreter" not in run.stderr, run.stderr[-3000:]
    assert "ERROR SUMMARY: 0 errors" in run.stderr, run.stderr[-3000:]
