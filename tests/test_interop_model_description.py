"""Every FMU in fmus/ passes three independent checks of its model description.

1. ``fmpy validate`` (FMPy's own checks);
2. ``interop/mdcheck.py``: lxml's XMLSchema on the FMI 2.0 XSDs, then rules R1-R15 that the XSD
   cannot express, and this project's policy (units, descriptions);
3. ``fmutool -check`` of the FMU Manipulation Toolbox (a maintained checker from PyPI: the
   ``xmlschema`` package on its own copy of the XSDs, then its semantic checks).

The rule checker itself is tested against model descriptions broken on purpose.
"""
import json
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import pytest
from fmpy import read_model_description

from conftest import FMU_DIR, ROOT, built_fmu
from interop.mdcheck import (ModelDescriptionError, STRUCTURED_NAME, assert_valid, check_file,
                             rule_problems, schema_problems)

CONTRACT_FMUS = ("HumanMotion", "ExoPlant", "FuzzyPDController", "SafetySupervisor")
ALL_FMUS = sorted(p.name for p in FMU_DIR.glob("*.fmu"))


def _fmu(name: str) -> Path:
    """``fmus/<name>``; skip with the fix when there is none (``"(none)"``: fmus/ is empty)."""
    if name == "(none)":
        pytest.skip("no FMU in fmus/: run 'make fmus'")
    path = FMU_DIR / name
    if not path.exists():
        pytest.skip(f"fmus/{name} is no longer there (rebuilt or removed): run 'make fmus'")
    return path


# ---------------------------------------------------------------------- the three checks
@pytest.mark.fmu
@pytest.mark.parametrize("name", CONTRACT_FMUS)
def test_contract_fmus_are_built(name):
    """The four FMUs of docs/MODEL.md section 4 are built, are among those checked below, and
    carry the model identifier and the front-end binary the contract and hosts expect."""
    path = built_fmu(name)
    assert path.name in ALL_FMUS, f"{path.name} is not among the FMUs the checks below run on"
    md = read_model_description(str(path))
    assert md.modelName == name and md.coSimulation.modelIdentifier == name
    with zipfile.ZipFile(path) as z:
        assert f"binaries/linux64/{name}.so" in z.namelist()


@pytest.mark.fmu
@pytest.mark.parametrize("name", ALL_FMUS or ["(none)"])
def test_fmpy_validate_finds_no_problem(name):
    path = _fmu(name)
    from fmpy.validation import validate_fmu
    problems = validate_fmu(str(path))
    assert problems == [], f"fmpy validate fmus/{name}:\n" + "\n".join(problems)


@pytest.mark.fmu
@pytest.mark.parametrize("name", ALL_FMUS or ["(none)"])
def test_xsd_rules_and_policy(name):
    problems = check_file(_fmu(name), policy=True)
    assert problems == [], f"interop/mdcheck.py --policy fmus/{name}:\n" + "\n".join(problems)


@pytest.mark.fmu
@pytest.mark.parametrize("name", ALL_FMUS or ["(none)"])
def test_fmu_manipulation_toolbox_check(name):
    path = _fmu(name)
    fmutool = shutil.which("fmutool", path=str(Path(sys.executable).parent))
    if fmutool is None:
        pytest.skip("fmutool not installed: pip install fmu-manipulation-toolbox==2.0 "
                    "(interop/README.md)")
    run = subprocess.run([fmutool, "-input", str(path), "-check"], capture_output=True,
                         text=True, timeout=60)
    log = run.stdout + run.stderr
    assert run.returncode == 0, f"fmutool -input fmus/{name} -check failed:\n{log}"
    assert "compliant with FMI-2.0" in log, log
    assert "No semantic error against the FMI-2 standard" in log, log
    assert not re.search(r"^(ERROR|FATAL)", log, re.M), log


# ---------------------------------------------------------------------- the checker itself
def _md(variables: str, structure: str, units: str = "", extra_root: str = "",
        naming: str = "structured") -> bytes:
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="M" guid="{{0}}" {extra_root}
    variableNamingConvention="{naming}">
  <CoSimulation modelIdentifier="M"/>
  <UnitDefinitions><Unit name="rad"><BaseUnit rad="1"/></Unit>{units}</UnitDefinitions>
  <DefaultExperiment startTime="0" stopTime="3" stepSize="0.001"/>
  <ModelVariables>{variables}</ModelVariables>
  <ModelStructure>{structure}</ModelStructure>
</fmiModelDescription>""".encode()


GOOD_VARS = """
    <ScalarVariable name="k" valueReference="0" causality="parameter" variability="fixed">
      <Real start="1" min="0" max="10"/></ScalarVariable>
    <ScalarVariable name="shoulder.qH" valueReference="1" causality="input" variability="continuous">
      <Real start="0" unit="rad"/></ScalarVariable>
    <ScalarVariable name="shoulder.qM" valueReference="2" causality="output" variability="continuous">
      <Real unit="rad"/></ScalarVariable>
    <ScalarVariable name="shoulder.THM" valueReference="3" causality="output" variability="continuous">
      <Real/></ScalarVariable>"""
GOOD_STRUCTURE = """<Outputs><Unknown index="3" dependencies=""/><Unknown index="4" dependencies="2"/>
    </Outputs><InitialUnknowns><Unknown index="3"/><Unknown index="4"/></InitialUnknowns>"""


def _rules(xml: bytes):
    problems = schema_problems(xml) + rule_problems(xml, ["modelDescription.xml",
                                                         "binaries/linux64/M.so"])
    if problems:
        raise ModelDescriptionError("test", problems)


def test_the_reference_description_is_valid():
    _rules(_md(GOOD_VARS, GOOD_STRUCTURE))


BROKEN = [
    ("R1 name 'shoulder.qM' is used by variables 3 and 4",
     GOOD_VARS.replace('"shoulder.THM"', '"shoulder.qM"'), GOOD_STRUCTURE),
    ("R2 valueReference 2 \\(Real\\) is used by",
     GOOD_VARS.replace('valueReference="3"', 'valueReference="2"'), GOOD_STRUCTURE),
    ("R3 .*'shoulder.qH'.*causality 'input' cannot have variability 'fixed'",
     GOOD_VARS.replace('causality="input" variability="continuous"',
                       'causality="input" variability="fixed"'), GOOD_STRUCTURE),
    ("R4 .*'k'.*initial 'calculated' is not allowed for causality 'parameter'",
     GOOD_VARS.replace('variability="fixed">', 'variability="fixed" initial="calculated">'),
     GOOD_STRUCTURE),
    ("R4 .*'shoulder.qM'.*initial 'calculated' and must not have a start value",
     GOOD_VARS.replace('<Real unit="rad"/>', '<Real unit="rad" start="0"/>'), GOOD_STRUCTURE),
    ("R4 .*'shoulder.qH'.*needs a start value",
     GOOD_VARS.replace('<Real start="0" unit="rad"/>', '<Real unit="rad"/>'), GOOD_STRUCTURE),
    ("R5 .*'shoulder.qM'.*unit 'deg' is not defined in UnitDefinitions",
     GOOD_VARS.replace('<Real unit="rad"/>', '<Real unit="deg"/>'), GOOD_STRUCTURE),
    ("R6 .*'k'.*start 11.0 > max 10.0",
     GOOD_VARS.replace('start="1" min="0"', 'start="11" min="0"'), GOOD_STRUCTURE),
    ("R6 .*'k'.*min 5.0 > max 1.0",
     GOOD_VARS.replace('start="1" min="0" max="10"', 'start="1" min="5" max="1"'),
     GOOD_STRUCTURE),
    ("R7 .*'shoulder.THM'.*is missing from Outputs",
     GOOD_VARS, GOOD_STRUCTURE.replace('<Unknown index="4" dependencies="2"/>', "")),
    ("R7 Outputs lists variable 'k'",
     GOOD_VARS, GOOD_STRUCTURE.replace("<Outputs>", '<Outputs><Unknown index="1"/>')),
    ("R8 .*'shoulder.THM'.*is missing from InitialUnknowns",
     GOOD_VARS, GOOD_STRUCTURE.replace('<Unknown index="4"/></InitialUnknowns>',
                                       "</InitialUnknowns>")),
    ("R10 Outputs: Unknown index='9' is not a ScalarVariable index \\(1..4\\)",
     GOOD_VARS, GOOD_STRUCTURE.replace('index="4" dependencies="2"', 'index="9"')),
    ("R10 .*depends on variable 'k'.*not an input",
     GOOD_VARS, GOOD_STRUCTURE.replace('dependencies="2"', 'dependencies="1"')),
    ("R10 .*1 dependencies but 2 dependenciesKind",
     GOOD_VARS, GOOD_STRUCTURE.replace('dependencies="2"',
                                       'dependencies="2" dependenciesKind="dependent fixed"')),
    ("R11 .*'shoulder..qM'.*is not a legal structured name",
     GOOD_VARS.replace('"shoulder.qM"', '"shoulder..qM"'), GOOD_STRUCTURE),
    ("XSD line .*causality.*'sensor'",
     GOOD_VARS.replace('causality="output" variability="continuous">\n      <Real unit="rad"/>',
                       'causality="sensor" variability="continuous">\n      <Real unit="rad"/>'),
     GOOD_STRUCTURE),
]


@pytest.mark.parametrize("expected, variables, structure", BROKEN,
                         ids=[b[0].split(" ")[0] + "-" + str(k) for k, b in enumerate(BROKEN)])
def test_each_broken_rule_is_reported(expected, variables, structure):
    with pytest.raises(ModelDescriptionError, match=expected):
        _rules(_md(variables, structure))


def test_integer_cannot_be_continuous():
    v = GOOD_VARS + """
    <ScalarVariable name="count" valueReference="4" causality="output"><Integer/></ScalarVariable>"""
    s = GOOD_STRUCTURE.replace("</Outputs>", '<Unknown index="5"/></Outputs>').replace(
        "</InitialUnknowns>", '<Unknown index="5"/></InitialUnknowns>')
    with pytest.raises(ModelDescriptionError,
                       match="R3 .*'count'.*is Integer and cannot be continuous"):
        _rules(_md(v, s))


def test_missing_binary_is_reported(tmp_path):
    fmu = tmp_path / "M.fmu"
    with zipfile.ZipFile(fmu, "w") as zf:
        zf.writestr("modelDescription.xml", _md(GOOD_VARS, GOOD_STRUCTURE))
        zf.writestr("binaries/win64/M.dll", b"")
    with pytest.raises(ModelDescriptionError, match="R15 .*no binaries/linux64/M.so"):
        assert_valid(fmu)


@pytest.mark.parametrize("name, legal", [
    ("shoulder.qH", True), ("a[1,2].b_3", True), ("der(x)", True), ("der(a.b,2)", True),
    ("'a b'.c", True), ("_x", True), ("1x", False), ("a..b", False), ("a.", False),
    ("a[1,]", False), ("a b", False), ("der(x", False),
])
def test_structured_name_grammar(name, legal):
    assert bool(STRUCTURED_NAME.match(name)) is legal, f"{name!r} legal={legal}"


def test_flat_names_are_not_checked_against_the_grammar():
    xml = _md(GOOD_VARS.replace('"shoulder.qM"', '"shoulder..qM"'), GOOD_STRUCTURE,
              naming="flat")
    _rules(xml)


def test_policy_wants_units_and_descriptions(tmp_path):
    fmu = tmp_path / "M.fmu"
    with zipfile.ZipFile(fmu, "w") as zf:
        zf.writestr("modelDescription.xml", _md(GOOD_VARS, GOOD_STRUCTURE))
        zf.writestr("binaries/linux64/M.so", b"")
    assert_valid(fmu)                       # the standard is satisfied
    with pytest.raises(ModelDescriptionError, match="P2 Real variable 'shoulder.THM'"):
        assert_valid(fmu, policy=True)      # our policy is not


def test_command_line_exit_status(tmp_path):
    bad = tmp_path / "bad.xml"
    bad.write_bytes(_md(GOOD_VARS.replace('"shoulder.THM"', '"shoulder.qM"'), GOOD_STRUCTURE))
    run = subprocess.run([sys.executable, str(ROOT / "interop" / "mdcheck.py"), str(bad)],
                         capture_output=True, text=True)
    assert run.returncode == 1, run.stdout + run.stderr
    assert "R1 name 'shoulder.qM'" in run.stdout


# ---------------------------------------------------------------------- start values
def _real_starts():
    """``(fmu file, variable)`` for every Real with a start value in every FMU of fmus/."""
    out = []
    for name in ALL_FMUS:
        with zipfile.ZipFile(FMU_DIR / name) as zf:
            root = ET.fromstring(zf.read("modelDescription.xml"))
        for sv in root.iter("ScalarVariable"):
            real = sv.find("Real")
            if real is not None and real.get("start") is not None:
                marks = ([pytest.mark.xfail(strict=True, reason=KNOWN_LOSSY_STARTS[(name, sv.get(
                    "name"))])] if (name, sv.get("name")) in KNOWN_LOSSY_STARTS else [])
                out.append(pytest.param(name, sv.get("name"), id=f"{name}:{sv.get('name')}",
                                        marks=marks))
    return out or [pytest.param("(none)", "", id="no-fmu")]


#: Real starts known not to round-trip (pythonfmu 0.7 writes "%.16g"; tools/build_fmus.py now
#: rewrites every Real start with repr(), so none is expected).
KNOWN_LOSSY_STARTS = {}

_INTERNAL = {}
_GET_STARTS = """
import json, sys
sys.path.insert(0, sys.argv[2])
from fmi_helpers import Fmu
fmu = Fmu(sys.argv[1])
s = fmu.slave("start_values")
s.setupExperiment(startTime=0.0)    # FMI 2.0: values can be read from initialization mode on
s.enterInitializationMode()
reals = [v for v in fmu.md.modelVariables if v.type == "Real" and v.start is not None]
values = s.getReal([v.valueReference for v in reals])
print(json.dumps({v.name: x for v, x in zip(reals, values)}))
"""


def _internal_values(name):
    """Real values the FMU reports in initialization mode before anything is set (FMI 2.0
    allows no fmi2GetReal before it), by variable name (in a fresh interpreter, so that the
    FMU runs its own Python modules, not ones imported earlier)."""
    if name not in _INTERNAL:
        run = subprocess.run([sys.executable, "-c", _GET_STARTS, str(_fmu(name)),
                              str(ROOT / "tests")], capture_output=True, text=True, timeout=120)
        assert run.returncode == 0, f"instantiating fmus/{name} failed:\n{run.stderr}"
        _INTERNAL[name] = json.loads(run.stdout.splitlines()[-1])
    return _INTERNAL[name]


@pytest.mark.fmu
@pytest.mark.parametrize("name, variable", _real_starts())
def test_start_value_in_the_xml_is_the_fmus_own(name, variable):
    """A tool that applies the start values of modelDescription.xml (many do, before
    initialization) must get exactly the value the FMU uses when nobody sets it (FMPy, libcosim
    and our master do not set defaults): otherwise two tools run two different models."""
    with zipfile.ZipFile(_fmu(name)) as zf:
        root = ET.fromstring(zf.read("modelDescription.xml"))
    xml = next(float(sv.find("Real").get("start")) for sv in root.iter("ScalarVariable")
               if sv.get("name") == variable)
    internal = _internal_values(name)[variable]
    assert xml == internal, (f"fmus/{name} {variable}: start in modelDescription.xml "
                             f"{xml!r} != {internal!r} reported by fmi2GetReal in initialization "
                             "mode (write start values with repr(), 17 digits)")
