"""Our system runs unchanged in DNV's libcosim (libcosimpy), and agrees with our master.

libcosim runs in subprocesses (``interop/libcosim_run.py``): all pythonfmu FMUs of one process
share one interpreter, and libcosim logs to stdout. What libcosim's fixed-step algorithm does,
call by call, is recorded with the trace shim (``interop/fmitrace.py``) and compared with our
master's calls; the comparison of results is then apples to apples:

* human + plant (no controller), 3 s at 1 ms: joint angles agree to round-off;
* the full system on a grid whose points are exact in both engines' time arithmetic
  (h = 1/128 s): every column bit-identical;
* the default scenario (3 s at 1 ms, fuzzy-PD, no load, f = 1/3 Hz, A = pi/3) against
  ``cosim/run.py default --algorithm jacobi``: joint angles within 1e-6 rad.
"""
import importlib.util
import json
import os
import re
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import pytest

from conftest import FMU_DIR, ROOT, built_fmu
from interop import compare_libcosim as cmp
from interop import fmitrace
from interop.sspmin import HUMAN_TO_PLANT, write_ssp

pytestmark = pytest.mark.fmu

SSP = FMU_DIR / "ExoSystem.ssp"
JOINT_TOL = 1e-6          # rad, the bound for the default scenario
ROUND_OFF = 1e-12         # rad, human + plant: nothing in the loop amplifies round-off


def _need_libcosim():
    if importlib.util.find_spec("libcosimpy") is None:
        pytest.skip("libcosimpy is not installed: .venv/bin/pip install libcosimpy==0.0.6 "
                    "(interop/README.md)")


def _need_master():
    if not (ROOT / "cosim" / "run.py").exists():
        pytest.skip("cosim/run.py (our master) does not exist yet")


def _need_ssp() -> Path:
    if not SSP.exists():
        pytest.skip("fmus/ExoSystem.ssp not built: run make fmus")
    return SSP


def _scenario(tmp_path, name, step=1e-3, stop=3.0, parameters=""):
    p = tmp_path / f"{name}.toml"
    p.write_text(f'description = "interop test"\nsystem = "fmus/ExoSystem.ssp"\n'
                 f"[experiment]\nstop_time = {stop!r}\nstep = {step!r}\n"
                 f'algorithm = "jacobi"\n[parameters]\n{parameters}')
    return p


@pytest.fixture(scope="module")
def human_plant_ssp(tmp_path_factory):
    _need_libcosim()
    folder = tmp_path_factory.mktemp("hp")
    return write_ssp(folder / "HumanPlant.ssp", {"human": built_fmu("HumanMotion"),
                                                 "plant": built_fmu("ExoPlant")}, HUMAN_TO_PLANT)


# ---------------------------------------------------------------------- results
def test_human_plant_agrees_with_master_jacobi(human_plant_ssp, tmp_path):
    _need_master()
    scen = _scenario(tmp_path, "hp")
    lc = cmp.run_libcosim(human_plant_ssp, [], tmp_path / "lc", 3.0, 1e-3)
    ma = cmp.run_master(human_plant_ssp, scen, tmp_path / "m", "jacobi")
    d = cmp.differences(ma, lc)
    assert len(cmp.read_results(lc)[1]) == 3001
    # the README's figure (pytest -s shows it)
    print("\nlibcosim vs master Jacobi, human + plant, 1 ms: max |dq| "
          + " / ".join(f"{joint} {d[joint]:.2g} rad" for joint in cmp.JOINTS))
    for joint in cmp.JOINTS:
        assert d[joint] <= ROUND_OFF, (f"{joint}: libcosim and master Jacobi differ by "
                                       f"{d[joint]:.3e} rad (> {ROUND_OFF:g})")
    for col in ("plant.shoulder.THM", "plant.elbow.THM"):
        assert d[col] <= 1e-9, f"{col}: differ by {d[col]:.3e} N.m"


def test_full_system_bit_identical_on_an_exact_time_grid(tmp_path):
    """The default scenario at h = 1/128 s = 7812500 ns: ``k*h`` (our master) and
    ``k*7812500/1e9`` (libcosim's integer nanoseconds) are the same double, so any difference
    would come from the exchange itself. Same as
    ``interop/compare_libcosim.py --step 0.0078125``."""
    _need_libcosim()
    _need_master()
    ssp = _need_ssp()
    report = cmp.compare(ssp, "default", tmp_path, step=0.0078125)
    d = report["jacobi"]
    header, rows = cmp.read_results(tmp_path / "libcosim" / "results.csv")
    assert len(rows) == 385 and set(d) == set(header), sorted(set(header) ^ set(d))
    nonzero = {c: v for c, v in d.items() if v != 0.0}
    assert not nonzero, f"libcosim and master Jacobi are not bit-identical: {nonzero}"


def test_default_scenario_agrees_with_master_jacobi(tmp_path):
    """The default scenario (3 s at 1 ms, the whole system) in libcosim and in
    ``cosim/run.py default --algorithm jacobi --time-base ns``: the same communication points
    (whole nanoseconds, step = t_{k+1} - t_k, as libcosim computes them), hence the same
    calls with the same values: every column bit-identical, joints well within 1e-6 rad."""
    _need_libcosim()
    _need_master()
    ssp = _need_ssp()
    report = cmp.compare(ssp, "default", tmp_path)
    assert report["time_base"] == "ns"
    d = {j: report["jacobi"][j] for j in cmp.JOINTS}
    assert max(d.values()) <= JOINT_TOL, f"libcosim vs master Jacobi: {d}"
    nonzero = {c: v for c, v in report["jacobi"].items() if v != 0.0}
    assert not nonzero, f"libcosim and master Jacobi (ns time base) differ: {nonzero}"


def test_compare_command_prints_the_agreement(human_plant_ssp, tmp_path):
    _need_master()
    scen = _scenario(tmp_path, "hp", stop=0.5)
    run = subprocess.run([sys.executable, str(ROOT / "interop" / "compare_libcosim.py"),
                          "--ssp", str(human_plant_ssp), "--scenario", str(scen),
                          "--out", str(tmp_path / "out")], capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 0, run.stdout + run.stderr
    assert re.search(r"master Jacobi\s+max \|diff\| shoulder.qM \S+ rad, elbow.qM \S+ rad",
                     run.stdout), run.stdout
    assert "agreement: joint angles within 1e-06 rad" in run.stdout
    report = json.loads((tmp_path / "out" / "comparison.json").read_text())
    assert report["libcosim"] == "0.11.2"


def test_missing_ssp_is_reported(tmp_path):
    _need_libcosim()
    run = subprocess.run([sys.executable, str(ROOT / "interop" / "libcosim_run.py"), "--ssp",
                          str(tmp_path / "none.ssp"), "--out", str(tmp_path)],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 2
    assert re.search(r"none.ssp not found: run 'make fmus'", run.stderr), run.stderr


def test_unknown_variable_is_reported(human_plant_ssp, tmp_path):
    run = subprocess.run([sys.executable, str(ROOT / "interop" / "libcosim_run.py"), "--ssp",
                          str(human_plant_ssp), "--out", str(tmp_path), "--set",
                          "plant.mass=3"], capture_output=True, text=True, timeout=60)
    assert run.returncode == 2
    assert re.search(r"instance 'plant' has no variable 'mass'", run.stderr), run.stderr


def test_a_failing_step_stops_libcosim_with_the_fmus_message(human_plant_ssp, tmp_path):
    """A doStep that fails (the plant refuses a NaN voltage: fmi2Error) ends the run with
    libcosim's error, which carries the FMU's own message (also in libcosim's log)."""
    run = subprocess.run([sys.executable, str(ROOT / "interop" / "libcosim_run.py"), "--ssp",
                          str(human_plant_ssp), "--out", str(tmp_path), "--stop-time", "0.01",
                          "--set", "plant.shoulder.U=nan"], capture_output=True, text=True,
                         timeout=60)
    assert run.returncode == 1, run.stdout + run.stderr
    assert re.search(r"libcosim stopped at t = 0 s: .*plant: Model error: plant: input "
                     r"shoulder.U = nan V is not finite", run.stderr), run.stderr
    assert "input shoulder.U = nan V is not finite" in run.stdout, run.stdout


def test_a_parameter_refused_at_initialization_is_reported_although_libcosim_aborts(
        human_plant_ssp, tmp_path):
    """Our FMUs refuse a non-physical parameter with fmi2Error from
    fmi2ExitInitializationMode. libcosim 0.11.2 runs that call on its worker pool and does not
    catch the error it throws for it: its process aborts (std::terminate, SIGABRT).
    libcosim_run.py runs libcosim in a child process and reports that, exit status 1, with the
    FMU's reason in the log."""
    run = subprocess.run([sys.executable, str(ROOT / "interop" / "libcosim_run.py"), "--ssp",
                          str(human_plant_ssp), "--out", str(tmp_path), "--stop-time", "0.01",
                          "--set", "plant.LA=0"], capture_output=True, text=True, timeout=60)
    assert run.returncode == 1, (run.returncode, run.stdout + run.stderr)
    assert re.search(r"libcosim aborted the simulation \(SIGABRT\): libcosim 0.11.2 does not "
                     r"catch an FMU's fmi2Error", run.stderr), run.stderr
    assert "refused when initialization ended: parameter LA = 0.0 H is not physical" in \
        run.stdout, run.stdout


# ---------------------------------------------------------------------- what libcosim calls
def _events(path: Path):
    """Trace lines as ``(function, ((vr, value), ...))``, consecutive fmi2SetReal merged,
    value references sorted (libcosim's order of a call's references is a hash order)."""
    out = []
    for c in fmitrace.read_trace(path):
        if c.function in ("fmi2GetReal", "fmi2SetReal"):
            pairs = tuple(sorted(zip(map(int, c.args.split(",")), c.values)))
            if c.function == "fmi2SetReal" and out and out[-1][0] == "fmi2SetReal":
                pairs = tuple(sorted(out.pop()[1] + pairs))
            out.append((c.function, pairs))
        elif c.function == "fmi2DoStep":
            out.append((c.function, tuple(c.args.split())))
        else:
            out.append((c.function, (c.args,)))
    return out


def _model_description(name: str) -> ET.Element:
    with zipfile.ZipFile(built_fmu(name)) as zf:
        return ET.fromstring(zf.read("modelDescription.xml"))


def _value_references(name: str) -> dict:
    return {sv.get("name"): int(sv.get("valueReference"))
            for sv in _model_description(name).iter("ScalarVariable")}


def _names(events):
    return [e[0] for e in events]


@pytest.fixture(scope="module")
def traces(human_plant_ssp, tmp_path_factory):
    """Traces of 5 steps of human + plant, in libcosim and in our master (Jacobi)."""
    _need_master()
    if fmitrace.compiler() is None:
        pytest.skip("no C compiler (cc/gcc) to build the FMI trace shim: apt-get install gcc")
    folder = tmp_path_factory.mktemp("trace")
    traced = fmitrace.traced_ssp(human_plant_ssp, folder / "traced.ssp")
    out = {}
    for engine in ("libcosim", "master"):
        d = folder / engine
        d.mkdir()
        env = dict(os.environ, FMI_TRACE_DIR=str(d))
        if engine == "libcosim":
            cmd = [sys.executable, str(ROOT / "interop" / "libcosim_run.py"), "--ssp",
                   str(traced), "--out", str(folder / "lc"), "--stop-time", "0.005", "--set",
                   "plant.m_load=0"]
        else:
            cmd = [sys.executable, str(ROOT / "cosim" / "run.py"),
                   str(_scenario(folder, "t", stop=0.005, parameters='"plant.m_load" = 0.0\n')),
                   "--system", str(traced), "--out", str(folder / "m"), "--no-plots"]
        run = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=120)
        assert run.returncode == 0, run.stdout + run.stderr
        out[engine] = {inst: _events(d / f"{inst}.trace") for inst in ("human", "plant")}
    return out


def test_libcosim_initialization_sequence(traces):
    """Instantiate; initial values set in the instantiated state (before SetupExperiment);
    SetupExperiment without a stop time; EnterInitializationMode; one GetReal; then N = 2
    (the number of slaves) iterations of {set the connected inputs and initial values, GetReal};
    set the inputs; ExitInitializationMode; GetReal."""
    plant = traces["libcosim"]["plant"]
    names = _names(plant)
    assert names[:4] == ["fmi2Instantiate", "fmi2SetReal", "fmi2SetupExperiment",
                         "fmi2EnterInitializationMode"], names[:6]
    assert "stop=(none)" in plant[2][1][0], plant[2]
    exit_at = names.index("fmi2ExitInitializationMode")
    assert names[4:exit_at] == ["fmi2GetReal", "fmi2SetReal", "fmi2GetReal", "fmi2SetReal",
                                "fmi2GetReal", "fmi2SetReal"], names[4:exit_at]
    assert names[exit_at + 1] == "fmi2GetReal"
    human = _names(traces["libcosim"]["human"])
    h_exit = human.index("fmi2ExitInitializationMode")
    assert human[:h_exit] == ["fmi2Instantiate", "fmi2SetupExperiment",
                              "fmi2EnterInitializationMode"] + ["fmi2GetReal"] * 3, human


def test_master_initialization_sequence(traces):
    """Our master: parameters set before EnterInitializationMode, SetupExperiment with the stop
    time, one Gauss-Seidel exchange in initialization mode."""
    plant = traces["master"]["plant"]
    names = _names(plant)
    assert names[:5] == ["fmi2Instantiate", "fmi2SetupExperiment", "fmi2SetReal",
                         "fmi2EnterInitializationMode", "fmi2SetReal"], names[:6]
    assert "stop=0.005" in plant[1][1][0], plant[1]


def test_stepping_is_the_same_jacobi_exchange_bit_for_bit(traces):
    """After ExitInitializationMode both engines make the same calls with the same values:
    GetReal(outputs at t_k), then SetReal(inputs from the outputs at t_k), DoStep(t_k, h)."""
    for inst in ("human", "plant"):
        phases = {}
        for engine, events in traces.items():
            ev = events[inst]
            names = _names(ev)
            start = names.index("fmi2ExitInitializationMode") + 1
            end = names.index("fmi2Terminate")
            phase = ev[start:end]
            if engine == "master" and phase and phase[-1][0] == "fmi2SetReal":
                phase = phase[:-1]     # the master also sets the inputs at the stop time
            phases[engine] = phase
        assert _names(phases["libcosim"]).count("fmi2DoStep") == 5
        assert phases["libcosim"] == phases["master"], (
            f"{inst}: the stepping calls differ\nlibcosim: {phases['libcosim'][:4]}\n"
            f"master:   {phases['master'][:4]}")


def test_inputs_at_each_step_are_the_outputs_read_after_the_previous_step(traces):
    """Jacobi: the plant's qH set before DoStep(t_k) equals the human's output read after its
    DoStep to t_k -- libcosim does not re-read outputs after inputs change (no feedthrough
    handling), so the plant's T_HM read at t_k was computed with q_H(t_(k-1))."""
    lc = traces["libcosim"]
    human_gets = [dict(e[1]) for e in lc["human"] if e[0] == "fmi2GetReal"]
    plant_sets = [dict(e[1]) for e in lc["plant"] if e[0] == "fmi2SetReal"]
    h_vr = _value_references("HumanMotion")
    p_vr = _value_references("ExoPlant")
    # the last 5 sets precede the 5 DoSteps; the last 6 human gets follow ExitInit and the steps
    for k, (hg, ps) in enumerate(zip(human_gets[-6:-1], plant_sets[-5:])):
        for name in ("shoulder.qH", "elbow.qH", "shoulder.dqH", "elbow.dqH"):
            assert ps[p_vr[name]] == hg[h_vr[name]], (k, name)


# ---------------------------------------------------------------------- what libcosim shows
def _describe(ssp):
    run = subprocess.run([sys.executable, str(ROOT / "interop" / "libcosim_run.py"), "--ssp",
                          str(ssp), "--describe"], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stdout + run.stderr
    return json.loads(run.stdout)


def test_libcosim_reports_names_causality_variability_as_declared(human_plant_ssp):
    """libcosimpy 0.0.6 exposes name, value reference, type, causality and variability of each
    variable; structured names arrive verbatim. Units, descriptions and min/max are parsed by
    libcosim's FMI Library but not exposed by its C API (cosim_variable_description)."""
    from libcosimpy.CosimSlave import CosimSlaveVariableDescription
    assert [f[0] for f in CosimSlaveVariableDescription._fields_] == [
        "name", "reference", "type", "causality", "variability"]
    desc = _describe(human_plant_ssp)
    assert desc["libcosim"] == "0.11.2"
    for inst, fmu in (("human", "HumanMotion"), ("plant", "ExoPlant")):
        md = _model_description(fmu)
        declared = {sv.get("name"): (int(sv.get("valueReference")),
                                     next(c.tag for c in sv if c.tag != "Annotations").lower(),
                                     sv.get("causality", "local"),
                                     sv.get("variability", "continuous"))
                    for sv in md.iter("ScalarVariable")}
        seen = {v["name"]: (v["reference"], v["type"],
                            v["causality"].replace("calculated_parameter", "calculatedParameter"),
                            v["variability"]) for v in desc["instances"][inst]}
        assert seen == declared, f"{inst}: {set(seen.items()) ^ set(declared.items())}"
        assert any("." in n for n in seen), "structured names such as shoulder.qH"


def test_fmi_library_reports_no_warning_on_our_fmus(human_plant_ssp, tmp_path):
    """libcosim's FMI Library parses and runs our FMUs without a warning or an error."""
    run = subprocess.run([sys.executable, str(ROOT / "interop" / "libcosim_run.py"), "--ssp",
                          str(human_plant_ssp), "--out", str(tmp_path), "--stop-time", "0.01",
                          "--log-level", "INFO"], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stdout + run.stderr
    log = run.stdout + run.stderr
    assert "[FMI Library" in log, "expected FMI Library's log at INFO level"
    bad = [line for line in log.splitlines() if re.search(r"\[(warning|error|fatal)\]", line)]
    assert not bad, "\n".join(bad)


def test_full_system_description(tmp_path):
    """The four instances of fmus/ExoSystem.ssp, with the controller's contract variables and
    the supervisor's outputs to the plant's drives (STO and the command selector)."""
    _need_libcosim()
    desc = _describe(_need_ssp())["instances"]
    assert set(desc) == {"human", "plant", "controller", "supervisor"}
    ctrl = {v["name"]: v["causality"] for v in desc["controller"]}
    for name in ("shoulder.THM", "elbow.THM", "shoulder.TL", "elbow.TL"):
        assert ctrl.get(name) == "input", name
    for name in ("shoulder.U", "elbow.U"):
        assert ctrl.get(name) == "output", name
    sup = {v["name"]: v["causality"] for v in desc["supervisor"]}
    plant = {v["name"]: v["causality"] for v in desc["plant"]}
    for name in ("shoulder.STO", "elbow.STO", "shoulder.fallback", "elbow.fallback",
                 "shoulder.U_fallback", "elbow.U_fallback"):
        assert sup.get(name) == "output" and plant.get(name) == "input", name
