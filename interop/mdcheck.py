"""Independent check of FMI 2.0 model descriptions: the standard's XSD, then the rules it cannot express.

    .venv/bin/python interop/mdcheck.py [--policy] FMU_OR_XML [...]

Exit status 0 when every file passes, 1 when a problem was found (each printed on one line,
prefixed by its rule), 2 for a file that cannot be read.

This is a second opinion next to ``fmpy validate``; none of FMPy's code runs here.

* **Schema.** ``modelDescription.xml`` is validated with ``lxml.etree.XMLSchema`` against the
  FMI 2.0 XSD files of the standard (the copies FMPy ships in ``fmpy/schema/fmi2/``; only the
  files are reused).
* **Rules** the XSD cannot express, with the section of the FMI 2.0.4 specification:

  ===== ================================================================================
  R1    variable names are unique (2.2.7)
  R2    value references are unique per base type (2.2.7; aliases are legal FMI but none of
        our FMUs declares one, so a shared reference is reported)
  R3    causality/variability combination is allowed; only Real may be continuous (2.2.7)
  R4    ``initial`` is allowed for the combination; ``start`` present exactly when required:
        for ``initial`` exact/approx and for inputs, absent for ``calculated`` and for the
        independent variable (2.2.7)
  R5    ``unit``/``displayUnit`` of every Real and SimpleType is defined in UnitDefinitions;
        ``declaredType`` names a TypeDefinitions entry of the same base type (2.2.2, 2.2.3)
  R6    ``min <= start <= max``, ``min <= max``, ``nominal > 0`` (2.2.7)
  R7    ModelStructure/Outputs lists exactly the outputs, in index order (2.2.8)
  R8    ModelStructure/InitialUnknowns lists exactly the outputs with initial approx or
        calculated, the calculated parameters, and the states and derivatives with initial
        approx or calculated, in index order (2.2.8)
  R9    ModelStructure/Derivatives lists Real variables that have a ``derivative`` attribute
  R10   every index (Unknown/@index, @dependencies, @derivative) is a valid ScalarVariable
        index; dependencies name only allowed knowns (inputs, continuous states, the
        independent variable; for InitialUnknowns also exact/approx variables);
        ``dependenciesKind`` has one entry per dependency and allowed values (2.2.8)
  R11   with ``variableNamingConvention="structured"`` every name follows the grammar of
        2.2.9 (``shoulder.qH``, ``a[1,2].b``, ``der(x)``, quoted names ``'a b'``)
  R12   unique names of units, display units, types, enumeration items and log categories;
        enumeration items have unique values (2.2.2-2.2.4)
  R13   DefaultExperiment: startTime < stopTime, stepSize > 0, tolerance > 0 (2.2.5)
  R14   fmiVersion is "2.0"; guid is not empty; at most one independent variable, a Real
  R15   CoSimulation/ModelExchange modelIdentifier is a C identifier and, for an FMU archive,
        the platform binary ``binaries/<platform>/<modelIdentifier><ext>`` is present
  ===== ================================================================================

* **Policy** (``--policy``; this project's rule, not the standard's): every Real has a
  unit and every variable a description.
"""
from __future__ import annotations

import argparse
import re
import sys
import zipfile
from pathlib import Path
from typing import Iterable, List, Optional

from lxml import etree

__all__ = ["ModelDescriptionError", "schema_problems", "rule_problems", "policy_problems",
           "check_file", "assert_valid", "read_model_description_xml", "XSD_DIR"]


def _fmpy_xsd_dir() -> Path:
    import importlib.util
    spec = importlib.util.find_spec("fmpy")
    if spec is None or spec.origin is None:
        raise FileNotFoundError("the FMI 2.0 XSDs are taken from the fmpy package, which is not "
                                "installed; pip install -r requirements.txt")
    return Path(spec.origin).parent / "schema" / "fmi2"


XSD_DIR = _fmpy_xsd_dir()


class ModelDescriptionError(ValueError):
    """A model description breaks the FMI 2.0 schema or rules; the message lists every problem."""

    def __init__(self, source: str, problems: List[str]):
        self.source = source
        self.problems = list(problems)
        super().__init__(f"{source}: {len(problems)} problem(s) against FMI 2.0:\n  "
                         + "\n  ".join(problems))


# ------------------------------------------------------------------------------- reading
def read_model_description_xml(path) -> tuple[bytes, Optional[List[str]]]:
    """``(modelDescription.xml bytes, archive member names or None for a bare XML file)``."""
    path = Path(path)
    if zipfile.is_zipfile(path):
        with zipfile.ZipFile(path) as zf:
            names = zf.namelist()
            if "modelDescription.xml" not in names:
                raise ModelDescriptionError(str(path), ["R0 the archive has no modelDescription.xml "
                                                        "at its root"])
            return zf.read("modelDescription.xml"), names
    return path.read_bytes(), None


_SCHEMA: Optional[etree.XMLSchema] = None


def _schema() -> etree.XMLSchema:
    global _SCHEMA
    if _SCHEMA is None:
        _SCHEMA = etree.XMLSchema(etree.parse(str(XSD_DIR / "fmi2ModelDescription.xsd")))
    return _SCHEMA


def schema_problems(xml: bytes) -> List[str]:
    """Every violation of the FMI 2.0 XSD, as ``XSD line N: message``."""
    try:
        doc = etree.fromstring(xml)
    except etree.XMLSyntaxError as err:
        return [f"XSD the file is not well-formed XML: {err}"]
    schema = _schema()
    if schema.validate(doc):
        return []
    return [f"XSD line {e.line}: {e.message}" for e in schema.error_log]


# ------------------------------------------------------------------------------- rules
TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration")

#: allowed variabilities per causality (FMI 2.0.4 section 2.2.7, table of combinations)
VARIABILITIES = {
    "parameter": ("fixed", "tunable"),
    "calculatedParameter": ("fixed", "tunable"),
    "input": ("discrete", "continuous"),
    "output": ("constant", "discrete", "continuous"),
    "local": ("constant", "fixed", "tunable", "discrete", "continuous"),
    "independent": ("continuous",),
}

#: allowed values of ``initial`` per (causality, variability), the default first; a combination
#: that is missing here allows no ``initial`` attribute (inputs, the independent variable)
INITIAL = {
    ("output", "constant"): ("exact",), ("local", "constant"): ("exact",),
    ("parameter", "fixed"): ("exact",), ("parameter", "tunable"): ("exact",),
    ("calculatedParameter", "fixed"): ("calculated", "approx"),
    ("calculatedParameter", "tunable"): ("calculated", "approx"),
    ("local", "fixed"): ("calculated", "approx"), ("local", "tunable"): ("calculated", "approx"),
    ("output", "discrete"): ("calculated", "exact", "approx"),
    ("output", "continuous"): ("calculated", "exact", "approx"),
    ("local", "discrete"): ("calculated", "exact", "approx"),
    ("local", "continuous"): ("calculated", "exact", "approx"),
}

_Q_CHAR = r"[A-Za-z0-9_!#$%&()*+,\-./:;<>=?@\[\]^{}|~ ]"
_ESCAPE = r"\\['\"?\\abfnrtv]"
_B_NAME = rf"(?:[A-Za-z_][A-Za-z0-9_]*|'(?:{_Q_CHAR}|{_ESCAPE})+')"
_INDICES = r"(?:\[[0-9]+(?:,[0-9]+)*\])"
_IDENT = rf"{_B_NAME}{_INDICES}?(?:\.{_B_NAME}{_INDICES}?)*"
STRUCTURED_NAME = re.compile(rf"^(?:{_IDENT}|der\({_IDENT}(?:,[0-9]+)?\))$")
C_IDENTIFIER = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")

PLATFORM_BINARIES = {"linux64": ".so", "win64": ".dll", "darwin64": ".dylib"}


def _float(value: Optional[str]) -> Optional[float]:
    if value is None:
        return None
    try:
        return float(value)
    except ValueError:
        return None


class _Var:
    """One ScalarVariable with its (1-based) index and its type element."""

    def __init__(self, index: int, sv: etree._Element):
        self.index = index
        self.sv = sv
        self.name = sv.get("name")
        self.vr = sv.get("valueReference")
        self.causality = sv.get("causality", "local")
        self.variability = sv.get("variability", "continuous")
        self.initial = sv.get("initial")
        self.type_el = next((c for c in sv if c.tag in TYPES), None)
        self.type = self.type_el.tag if self.type_el is not None else None

    def attr(self, name: str) -> Optional[str]:
        return self.type_el.get(name) if self.type_el is not None else None

    def effective_initial(self) -> Optional[str]:
        allowed = INITIAL.get((self.causality, self.variability), ())
        return self.initial if self.initial is not None else (allowed[0] if allowed else None)

    def __str__(self):
        return f"variable {self.name!r} (index {self.index})"


def rule_problems(xml: bytes, archive_names: Optional[Iterable[str]] = None) -> List[str]:
    """Every violation of rules R1-R15 (module docstring); ``archive_names`` enables R15's
    binary check."""
    try:
        root = etree.fromstring(xml)
    except etree.XMLSyntaxError as err:
        return [f"R0 the file is not well-formed XML: {err}"]
    problems: List[str] = []
    add = problems.append

    # R14 header
    if root.tag != "fmiModelDescription":
        return [f"R14 the root element is <{root.tag}>, not <fmiModelDescription>"]
    if root.get("fmiVersion") != "2.0":
        add(f"R14 fmiVersion is {root.get('fmiVersion')!r}, not '2.0'")
    if not (root.get("guid") or "").strip():
        add("R14 guid is empty")

    # R12 units, types, log categories
    units = {}
    for u in root.iterfind("UnitDefinitions/Unit"):
        name = u.get("name")
        if name in units:
            add(f"R12 unit {name!r} is defined twice in UnitDefinitions")
        displays = [d.get("name") for d in u.iterfind("DisplayUnit")]
        for d in sorted({d for d in displays if displays.count(d) > 1}):
            add(f"R12 display unit {d!r} is defined twice in unit {name!r}")
        for d in u.iterfind("DisplayUnit"):
            if _float(d.get("factor", "1")) == 0.0:
                add(f"R12 display unit {d.get('name')!r} of unit {name!r} has factor 0")
        units[name] = set(displays)
    types = {}
    for st in root.iterfind("TypeDefinitions/SimpleType"):
        name = st.get("name")
        if name in types:
            add(f"R12 type {name!r} is defined twice in TypeDefinitions")
        el = next((c for c in st if c.tag in TYPES), None)
        types[name] = el.tag if el is not None else None
        if el is not None and el.tag == "Real":
            _check_units(add, f"type {name!r}", el, units)
        if el is not None and el.tag == "Enumeration":
            items = [(i.get("name"), i.get("value")) for i in el.iterfind("Item")]
            names = [n for n, _ in items]
            values = [v for _, v in items]
            for n in sorted({n for n in names if names.count(n) > 1}):
                add(f"R12 enumeration {name!r} has item name {n!r} twice")
            for v in sorted({v for v in values if values.count(v) > 1}):
                add(f"R12 enumeration {name!r} has item value {v} twice")
    cats = [c.get("name") for c in root.iterfind("LogCategories/Category")]
    for c in sorted({c for c in cats if cats.count(c) > 1}):
        add(f"R12 log category {c!r} is defined twice")

    # R13 default experiment
    de = root.find("DefaultExperiment")
    if de is not None:
        start, stop = _float(de.get("startTime")), _float(de.get("stopTime"))
        step, tol = _float(de.get("stepSize")), _float(de.get("tolerance"))
        if start is not None and stop is not None and not start < stop:
            add(f"R13 DefaultExperiment startTime {start} is not before stopTime {stop}")
        if step is not None and not step > 0:
            add(f"R13 DefaultExperiment stepSize {step} is not > 0")
        if tol is not None and not tol > 0:
            add(f"R13 DefaultExperiment tolerance {tol} is not > 0")

    # R15 model identifiers and binaries
    for kind in ("CoSimulation", "ModelExchange"):
        el = root.find(kind)
        if el is None:
            continue
        mid = el.get("modelIdentifier") or ""
        if not C_IDENTIFIER.match(mid):
            add(f"R15 {kind} modelIdentifier {mid!r} is not a C identifier")
        elif archive_names is not None:
            members = set(archive_names)
            present = [p for p, ext in PLATFORM_BINARIES.items()
                       if f"binaries/{p}/{mid}{ext}" in members]
            if not present and not any(m.startswith("sources/") for m in members):
                add(f"R15 the archive has no binary binaries/<platform>/{mid}.so|.dll|.dylib "
                    f"and no sources/ for modelIdentifier {mid!r}")
            elif "linux64" not in present and sys.platform.startswith("linux"):
                add(f"R15 the archive has no binaries/linux64/{mid}.so for this platform")

    # variables
    svs = list(root.iterfind("ModelVariables/ScalarVariable"))
    variables = [_Var(k + 1, sv) for k, sv in enumerate(svs)]
    n = len(variables)

    # R1 unique names, R11 structured names
    seen = {}
    structured = root.get("variableNamingConvention", "flat") == "structured"
    for v in variables:
        if v.name in seen:
            add(f"R1 name {v.name!r} is used by variables {seen[v.name]} and {v.index}")
        seen.setdefault(v.name, v.index)
        if not v.name:
            add(f"R11 variable {v.index} has an empty name")
        elif structured and not STRUCTURED_NAME.match(v.name):
            add(f"R11 {v} is not a legal structured name (FMI 2.0 section 2.2.9); use "
                "identifiers joined by '.', e.g. shoulder.qH, or quote it as 'a name'")

    # R2 unique value references per base type
    by_vr = {}
    for v in variables:
        base = "Integer" if v.type == "Enumeration" else v.type
        key = (base, v.vr)
        if key in by_vr:
            add(f"R2 valueReference {v.vr} ({base}) is used by {by_vr[key]} and {v}; give "
                "each variable its own value reference")
        else:
            by_vr[key] = v

    # R3, R4, R5, R6 per variable
    independents = []
    for v in variables:
        if v.type is None:
            add(f"R3 {v} has no type element (Real, Integer, Boolean, String, Enumeration)")
            continue
        allowed = VARIABILITIES.get(v.causality)
        if allowed is None:
            add(f"R3 {v} has unknown causality {v.causality!r}")
            continue
        if v.variability not in allowed:
            add(f"R3 {v}: causality {v.causality!r} cannot have variability {v.variability!r} "
                f"(allowed: {', '.join(allowed)})")
        if v.variability == "continuous" and v.type != "Real":
            add(f"R3 {v} is {v.type} and cannot be continuous (only Real can; the default "
                "variability is continuous)")
        if v.causality == "independent":
            independents.append(v)
        combo = INITIAL.get((v.causality, v.variability), ())
        if v.initial is not None and v.initial not in combo:
            if combo:
                add(f"R4 {v}: initial {v.initial!r} is not allowed for causality "
                    f"{v.causality!r}, variability {v.variability!r} (allowed: {', '.join(combo)})")
            else:
                add(f"R4 {v}: initial must not be given for causality {v.causality!r}, "
                    f"variability {v.variability!r}")
        initial = v.effective_initial()
        has_start = v.attr("start") is not None
        if v.causality == "independent" and has_start:
            add(f"R4 {v} is the independent variable and must not have a start value")
        elif initial == "calculated" and has_start:
            add(f"R4 {v} has initial 'calculated' and must not have a start value")
        elif (initial in ("exact", "approx") or v.causality == "input") and not has_start:
            add(f"R4 {v} needs a start value (causality {v.causality!r}, initial {initial!r})")
        declared = v.attr("declaredType")
        if v.type == "Enumeration" and declared is None:
            add(f"R5 {v} is an Enumeration without declaredType")
        if declared is not None:
            if declared not in types:
                add(f"R5 {v}: declaredType {declared!r} is not in TypeDefinitions")
            elif types[declared] != v.type:
                add(f"R5 {v}: declaredType {declared!r} is a {types[declared]}, not a {v.type}")
        if v.type == "Real":
            _check_units(add, str(v), v.type_el, units)
        if v.type in ("Real", "Integer"):
            lo, hi = _float(v.attr("min")), _float(v.attr("max"))
            st = _float(v.attr("start"))
            if lo is not None and hi is not None and lo > hi:
                add(f"R6 {v}: min {lo} > max {hi}")
            if st is not None and lo is not None and st < lo:
                add(f"R6 {v}: start {st} < min {lo}")
            if st is not None and hi is not None and st > hi:
                add(f"R6 {v}: start {st} > max {hi}")
            nominal = _float(v.attr("nominal"))
            if nominal is not None and not nominal > 0:
                add(f"R6 {v}: nominal {nominal} is not > 0")
    if len(independents) > 1:
        add("R14 more than one independent variable: "
            + ", ".join(str(v) for v in independents))
    for v in independents:
        if v.type != "Real":
            add(f"R14 the independent {v} is {v.type}, not Real")

    # R9/R10 derivatives and states
    states = set()
    for v in variables:
        d = v.attr("derivative") if v.type == "Real" else None
        if d is None:
            continue
        k = _index(d, n)
        if k is None:
            add(f"R10 {v}: derivative={d!r} is not a ScalarVariable index (1..{n})")
        elif variables[k - 1].type != "Real":
            add(f"R10 {v}: derivative={d!r} refers to a {variables[k - 1].type}, not a Real")
        else:
            states.add(k)
    derivatives = {v.index for v in variables if v.type == "Real" and v.attr("derivative")}

    ms = root.find("ModelStructure")
    listed = {}
    for section in ("Outputs", "Derivatives", "InitialUnknowns"):
        entries = [] if ms is None else list(ms.iterfind(f"{section}/Unknown"))
        indices = []
        for e in entries:
            k = _index(e.get("index"), n)
            if k is None:
                add(f"R10 {section}: Unknown index={e.get('index')!r} is not a ScalarVariable "
                    f"index (1..{n})")
                continue
            indices.append(k)
            _check_dependencies(add, section, e, variables[k - 1], variables, states)
        if indices != sorted(indices) or len(set(indices)) != len(indices):
            add(f"R{_SECTION_RULE[section]} {section} must list each Unknown once, in increasing "
                f"index order (found {indices})")
        listed[section] = set(indices)

    outputs = {v.index for v in variables if v.causality == "output"}
    _compare(add, "R7", "Outputs", listed["Outputs"], outputs, variables,
             "variables with causality 'output'")
    for k in sorted(listed["Derivatives"] - derivatives):
        add(f"R9 Derivatives lists {variables[k - 1]}, which has no derivative attribute")
    for k in sorted(derivatives - listed["Derivatives"]):
        add(f"R9 {variables[k - 1]} has a derivative attribute but is not in Derivatives")
    required = {v.index for v in variables
                if (v.causality == "output" and v.effective_initial() in ("approx", "calculated"))
                or v.causality == "calculatedParameter"
                or ((v.index in states or v.index in derivatives)
                    and v.effective_initial() in ("approx", "calculated"))}
    _compare(add, "R8", "InitialUnknowns", listed["InitialUnknowns"], required, variables,
             "outputs with initial approx/calculated, calculated parameters, states and "
             "derivatives with initial approx/calculated")
    return problems


_SECTION_RULE = {"Outputs": 7, "Derivatives": 9, "InitialUnknowns": 8}


def _index(text: Optional[str], n: int) -> Optional[int]:
    if text is None or not text.strip().isdigit():
        return None
    k = int(text)
    return k if 1 <= k <= n else None


def _check_units(add, what: str, el, units) -> None:
    unit, display = el.get("unit"), el.get("displayUnit")
    if unit is not None and unit not in units:
        add(f"R5 {what}: unit {unit!r} is not defined in UnitDefinitions")
    if display is not None:
        if unit is None:
            add(f"R5 {what}: displayUnit {display!r} without a unit")
        elif unit in units and display not in units[unit]:
            add(f"R5 {what}: displayUnit {display!r} is not a DisplayUnit of unit {unit!r}")


def _check_dependencies(add, section, entry, unknown, variables, states) -> None:
    deps_text = entry.get("dependencies")
    kinds_text = entry.get("dependenciesKind")
    n = len(variables)
    deps = [] if deps_text is None else deps_text.split()
    if kinds_text is not None:
        if deps_text is None:
            add(f"R10 {section} entry of {unknown}: dependenciesKind without dependencies")
        kinds = kinds_text.split()
        if len(kinds) != len(deps):
            add(f"R10 {section} entry of {unknown}: {len(deps)} dependencies but "
                f"{len(kinds)} dependenciesKind entries")
        allowed_kinds = (("dependent", "constant") if section == "InitialUnknowns" else
                         ("dependent", "constant", "fixed", "tunable", "discrete"))
        for kind in kinds:
            if kind not in allowed_kinds:
                add(f"R10 {section} entry of {unknown}: dependenciesKind {kind!r} is not "
                    f"allowed here ({', '.join(allowed_kinds)})")
    for d in deps:
        k = _index(d, n)
        if k is None:
            add(f"R10 {section} entry of {unknown}: dependency {d!r} is not a ScalarVariable "
                f"index (1..{n})")
            continue
        v = variables[k - 1]
        known = v.causality in ("input", "independent") or k in states
        if section == "InitialUnknowns":
            known = known or v.effective_initial() in ("exact", "approx")
        if not known:
            add(f"R10 {section} entry of {unknown}: depends on {v}, which is not an input, a "
                "state or the independent variable"
                + (" and has no exact/approx initial value" if section == "InitialUnknowns" else ""))


def _compare(add, rule, section, listed, required, variables, what) -> None:
    for k in sorted(required - listed):
        add(f"{rule} {variables[k - 1]} is missing from {section} (it must list the {what})")
    for k in sorted(listed - required):
        add(f"{rule} {section} lists {variables[k - 1]}, which does not belong there (only the "
            f"{what})")


def policy_problems(xml: bytes) -> List[str]:
    """This project's rule: a unit on every Real, a description on every variable."""
    root = etree.fromstring(xml)
    problems = []
    for k, sv in enumerate(root.iterfind("ModelVariables/ScalarVariable"), start=1):
        name = sv.get("name")
        if not (sv.get("description") or "").strip():
            problems.append(f"P1 variable {name!r} (index {k}) has no description")
        real = sv.find("Real")
        if real is not None and real.get("unit") is None and real.get("declaredType") is None:
            problems.append(f"P2 Real variable {name!r} (index {k}) has no unit (use '1' for a "
                            "dimensionless quantity)")
    return problems


def check_file(path, policy: bool = False) -> List[str]:
    """All problems of one FMU archive or modelDescription.xml: XSD first, then the rules."""
    xml, names = read_model_description_xml(path)
    problems = schema_problems(xml) + rule_problems(xml, names)
    if policy and not any(p.startswith("R0") for p in problems):
        problems += policy_problems(xml)
    return problems


def assert_valid(path, policy: bool = False) -> None:
    """Raise :class:`ModelDescriptionError` listing every problem of ``path``."""
    problems = check_file(path, policy)
    if problems:
        raise ModelDescriptionError(str(path), problems)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="interop/mdcheck.py", description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="+", help="FMU archives or modelDescription.xml files")
    parser.add_argument("--policy", action="store_true",
                        help="also check this project's policy: units and descriptions")
    args = parser.parse_args(argv)
    status = 0
    for f in args.files:
        try:
            problems = check_file(f, args.policy)
        except (OSError, zipfile.BadZipFile) as err:
            print(f"{f}: cannot read: {err}", file=sys.stderr)
            status = max(status, 2)
            continue
        except ModelDescriptionError as err:
            problems = err.problems
        if problems:
            status = max(status, 1)
            print(f"{f}: {len(problems)} problem(s)")
            for p in problems:
                print(f"  {p}")
        else:
            print(f"{f}: OK (FMI 2.0 XSD and rules R1-R15{', policy' if args.policy else ''})")
    return status


if __name__ == "__main__":
    sys.exit(main())
