"""The FMUs' front-end (fmu_common/fmu_frontend.c) as a careless FMPy host meets it.

Every case runs in a fresh interpreter that loads the FMU with FMPy, misuses it, frees it and
ends normally: the calls return fmi2Error with a logged message naming the call and the reason,
nothing reaches Python that could raise, and the process exits with status 0.
"""
import json
import subprocess
import sys

import pytest

from conftest import FMU_DIR, ROOT

pytestmark = pytest.mark.fmu

ALL = ("HumanMotion", "ExoPlant", "FuzzyPDController", "UdpBridge", "VoltageReplay")

MISUSE = """
import json, sys
from ctypes import byref, c_double, c_int, c_size_t, c_uint, c_void_p
sys.path.insert(0, sys.argv[3])
from fmi_helpers import Fmu, FmiLog, callbacks_for
from fmpy.fmi2 import FMU2Slave
fmu, case = Fmu(sys.argv[1]), sys.argv[2]
log = FmiLog()
out = dict(statuses=[])
if case == "wrong_guid":
    s = FMU2Slave(guid="{00000000-0000-0000-0000-000000000000}", unzipDirectory=fmu.dir,
                  modelIdentifier=fmu.md.coSimulation.modelIdentifier, instanceName="m")
    try:
        s.instantiate(callbacks=callbacks_for(log), loggingOn=True)
        out["instantiated"] = True
    except Exception as err:          # FMPy: "Failed to instantiate FMU"
        out["instantiated"] = False
    s.freeLibrary()
else:
    s = fmu.slave("m", log)
    c = s.component
    def raw(name, *argtypes):
        f = s.dll[name]              # a fresh function object: FMPy's checks stay out
        f.argtypes, f.restype = argtypes, c_int
        return f
    do_step = raw("fmi2DoStep", c_void_p, c_double, c_double, c_int)
    get_real = raw("fmi2GetReal", c_void_p, c_void_p, c_size_t, c_void_p)
    set_real = raw("fmi2SetReal", c_void_p, c_void_p, c_size_t, c_void_p)
    if case == "do_step_before_initialization":
        out["statuses"] = [do_step(c, 0.0, 1e-3, 1) for _ in range(3)]
    else:
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        kind, vr = case.split(":")
        vrs, value = (c_uint * 1)(int(vr)), (c_double * 1)(0.5)
        fn = get_real if kind == "get" else set_real
        out["statuses"] = [fn(c, vrs, 1, value) for _ in range(3)]
    # the instance stays usable: values can be read
    some = next(v.valueReference for v in fmu.md.modelVariables if v.type == "Real")
    buf = (c_double * 1)()
    out["after"] = get_real(c, (c_uint * 1)(some), 1, buf) if case != "do_step_before_initialization" else None
    s.freeInstance()
out["messages"] = [[st, m] for _, st, m in log.messages]
print(json.dumps(out))
"""

CASES = {
    "do_step_before_initialization": r"fmi2DoStep: not allowed in state instantiated \(call "
                                     r"fmi2EnterInitializationMode and "
                                     r"fmi2ExitInitializationMode first\)",
    "get:99999": r"fmi2GetReal: value reference 99999 is not a variable of this FMU",
    "get:4294967295": r"fmi2GetReal: value reference 4294967295 is not a variable of this FMU",
    "set:99999": r"fmi2SetReal: value reference 99999 is not a variable of this FMU",
    "set:4294967295": r"fmi2SetReal: value reference 4294967295 is not a variable of this FMU",
    "wrong_guid": r"fmi2Instantiate: GUID \{00000000-0000-0000-0000-000000000000\} is not this "
                  r"FMU's \(\{?[0-9a-f-]+\}?\)",
}


def run_case(name, case):
    path = FMU_DIR / f"{name}.fmu"
    if not path.exists():
        pytest.skip(f"fmus/{name}.fmu is not built: run 'make fmus'")
    run = subprocess.run([sys.executable, "-c", MISUSE, str(path), case, str(ROOT / "tests")],
                         capture_output=True, text=True, timeout=120)
    return run


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("name", ALL)
def test_misuse_is_fmi2error_with_a_message_and_the_process_exits_cleanly(name, case):
    import re
    run = run_case(name, case)
    assert run.returncode == 0, run.stdout + run.stderr[-3000:]
    out = json.loads(run.stdout.splitlines()[-1])
    errors = [m for st, m in out["messages"] if st == 3]
    if case == "wrong_guid":
        assert out["instantiated"] is False
        assert len(errors) == 1 and re.search(CASES[case], errors[0]), out["messages"]
        return
    assert out["statuses"] == [3, 3, 3], out
    assert len(errors) == 3 and all(re.search(CASES[case], m) for m in errors), out["messages"]
    if out["after"] is not None:
        assert out["after"] == 0, "a refused call must leave the instance usable"
    assert "Fatal py exception" not in run.stdout + run.stderr


SET_OUTPUT = """
import json, sys
sys.path.insert(0, sys.argv[2])
from fmi_helpers import Fmu, FmiLog
from fmpy.fmi1 import FMICallException
fmu = Fmu(sys.argv[1])
log = FmiLog()
s = fmu.slave("m", log)
s.setupExperiment(startTime=0.0)
s.enterInitializationMode()
results = {}
for v in fmu.md.modelVariables:
    if v.type == "Real" and v.causality == "output":
        try:
            s.setReal([v.valueReference], [1.0])
            results[v.name] = "ok"
        except FMICallException as err:
            results[v.name] = err.status
    if v.type in ("Integer", "Boolean", "String"):      # a Real set of another type's variable
        try:
            s.setReal([v.valueReference], [1.0])
            results[v.name] = "ok"
        except FMICallException as err:
            results[v.name] = err.status
s.freeInstance()
print(json.dumps(dict(results=results, messages=[m for _, st, m in log.messages if st == 3])))
"""


@pytest.mark.parametrize("name", ALL)
def test_setting_an_output_or_a_variable_of_another_type_is_refused(name):
    path = FMU_DIR / f"{name}.fmu"
    if not path.exists():
        pytest.skip(f"fmus/{name}.fmu is not built: run 'make fmus'")
    run = subprocess.run([sys.executable, "-c", SET_OUTPUT, str(path), str(ROOT / "tests")],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-3000:]
    out = json.loads(run.stdout.splitlines()[-1])
    assert out["results"] and set(out["results"].values()) == {3}, out
    assert any("is an output; nothing was set" in m for m in out["messages"]), out["messages"]
    assert all(m.startswith("fmi2SetReal: ") for m in out["messages"])


#: Loads every FMU, steps 200 steps with a refusal in two of them, frees all, ends normally.
ALL_FMUS_RUN = """
import math, sys, tempfile
sys.path.insert(0, sys.argv[2])
from fmi_helpers import Fmu, FmiLog, free_port
from fmpy.fmi1 import FMICallException
folder = sys.argv[1]
csv = tempfile.NamedTemporaryFile("w", suffix=".csv", delete=False)
csv.write("time,shoulder.U,elbow.U\\n0,1,2\\n1,3,4\\n")
csv.close()
events = []
for name in ("HumanMotion", "ExoPlant", "FuzzyPDController", "UdpBridge", "VoltageReplay"):
    fmu = Fmu(f"{folder}/{name}.fmu")
    s = fmu.slave(name, FmiLog())
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    if name == "UdpBridge":          # nobody listens: refused when initialization ends
        s.setInteger([fmu.vr["port"]], [free_port()])
        s.setReal([fmu.vr["connect_timeout"]], [0.05])
    if name == "VoltageReplay":
        s.setString([fmu.vr["file"]], [csv.name])
    try:
        s.exitInitializationMode()
        for k in range(200):
            if name == "ExoPlant" and k == 150:
                s.setReal([fmu.vr["shoulder.U"]], [math.nan])
            s.doStep(k * 1e-3, 1e-3)
        s.terminate()
        events.append(f"{name} ran")
    except FMICallException as err:
        events.append(f"{name} {err.function} {err.status}")
    s.freeInstance()
    fmu.cleanup()
print("; ".join(events))
"""


def test_ten_fresh_interpreters_load_step_refuse_free_and_exit_normally():
    """The script returns normally (no os._exit): pythonfmu's exit-time fault is gone."""
    if not all((FMU_DIR / f"{n}.fmu").exists() for n in ALL):
        pytest.skip("the FMUs are not built: run 'make fmus'")
    expected = ("HumanMotion ran; ExoPlant fmi2DoStep 3; FuzzyPDController ran; "
                "UdpBridge fmi2ExitInitializationMode 3; VoltageReplay ran")
    for k in range(10):
        run = subprocess.run([sys.executable, "-c", ALL_FMUS_RUN, str(FMU_DIR),
                              str(ROOT / "tests")], capture_output=True, text=True, timeout=120)
        assert run.returncode == 0, (k, run.returncode, run.stderr[-3000:])
        assert run.stdout.strip() == expected, (k, run.stdout)


HOST_ERRORS = """
import json, sys
from ctypes import c_double, c_int, c_void_p
sys.path.insert(0, sys.argv[2])
from fmi_helpers import Fmu, FmiLog
fmu = Fmu(sys.argv[1])
log = FmiLog()
s = fmu.slave("m", log)
c = s.component
step = s.dll["fmi2DoStep"]
step.argtypes, step.restype = (c_void_p, c_double, c_double, c_int), c_int
free = s.dll["fmi2FreeInstance"]
free.argtypes, free.restype = (c_void_p,), None
s.setupExperiment(startTime=0.0)
s.enterInitializationMode()
s.exitInitializationMode()
out = {}
out["skip"] = step(c, 0.5, 1e-3, 1)               # not the FMU's time (0)
out["first"] = step(c, 0.0, 1e-3, 1)
out["repeat"] = step(c, 0.0, 1e-3, 1)             # the step from 0 again
out["next"] = step(c, 1e-3, 1e-3, 1)
out["zero_step"] = step(c, 2e-3, 0.0, 1)
out["third"] = sum(step(c, k * 1e-3, 1e-3, 1) for k in range(2, 1000))   # t0 + k h: all OK
out["null"] = step(None, 0.0, 1e-3, 1)
free(c)
out["after_free"] = step(c, 0.0, 1e-3, 1)
free(c)                                           # a second free is ignored
out["messages"] = [m for _, st, m in log.messages if st == 3]
print(json.dumps(out))
"""


def test_wrong_communication_points_null_and_freed_handles_are_refused():
    path = FMU_DIR / "ExoPlant.fmu"
    if not path.exists():
        pytest.skip("fmus/ExoPlant.fmu is not built: run 'make fmus'")
    run = subprocess.run([sys.executable, "-c", HOST_ERRORS, str(path), str(ROOT / "tests")],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-3000:]
    out = json.loads(run.stdout.splitlines()[-1])
    assert (out["skip"], out["first"], out["repeat"], out["next"], out["zero_step"]) == \
        (3, 0, 3, 0, 3), out
    assert out["third"] == 0, "t0 + k*h must be accepted at every point"
    assert out["null"] == 3 and out["after_free"] == 3
    msgs = out["messages"]
    assert msgs[0] == ("fmi2DoStep: currentCommunicationPoint = 0.5 s is not the FMU's time 0 s "
                       "(the start time or the end of the last step): a step was skipped or "
                       "repeated"), msgs
    assert msgs[1].startswith("fmi2DoStep: currentCommunicationPoint = 0 s is not the FMU's "
                              "time 0.001"), msgs
    assert msgs[2] == "fmi2DoStep: communicationStepSize = 0 s must be > 0 and finite", msgs
    assert len(msgs) == 3, "a NULL or freed handle has nobody to log to"


FMPY_STATUSES = """
import json, math, sys
sys.path.insert(0, sys.argv[2])
from fmi_helpers import Fmu, FmiLog
from fmpy.fmi1 import FMICallException
folder, out = sys.argv[1], {}
for case, name, var, value in (("m_load", "ExoPlant", "m_load", -1.0),
                               ("nan_input", "ExoPlant", "shoulder.U", math.nan),
                               ("no_csv", "VoltageReplay", None, None)):
    fmu = Fmu(f"{folder}/{name}.fmu")
    log = FmiLog()
    s = fmu.slave(case, log)
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    if var is not None:
        s.setReal([fmu.vr[var]], [value])
    try:
        s.exitInitializationMode()
        s.doStep(0.0, 1e-3)
        out[case] = "ok"
    except FMICallException as err:
        out[case] = [err.function, err.status, [m for _, st, m in log.messages if st == 3]]
    s.freeInstance()
    fmu.cleanup()
print(json.dumps(out))
"""


def test_refusals_are_fmi2error_through_fmpy_then_free_and_exit_cleanly():
    if not all((FMU_DIR / f"{n}.fmu").exists() for n in ("ExoPlant", "VoltageReplay")):
        pytest.skip("the FMUs are not built: run 'make fmus'")
    run = subprocess.run([sys.executable, "-c", FMPY_STATUSES, str(FMU_DIR), str(ROOT / "tests")],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-3000:]
    out = json.loads(run.stdout.splitlines()[-1])
    fn, status, msgs = out["m_load"]
    assert (fn, status) == ("fmi2ExitInitializationMode", 3)
    assert "parameter m_load = -1.0 kg is not physical: it must be >= 0" in msgs[0]
    fn, status, msgs = out["nan_input"]
    assert (fn, status) == ("fmi2DoStep", 3)
    assert "input shoulder.U = nan V is not finite at t = 0 s" in msgs[0]
    fn, status, msgs = out["no_csv"]
    assert (fn, status) == ("fmi2ExitInitializationMode", 3)
    assert "parameter file is empty" in msgs[0]
