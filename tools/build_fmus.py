"""Build the project's FMUs into ``fmus/`` with pythonfmu, then complete their model descriptions.

    python tools/build_fmus.py [--dest fmus] [NAME ...]

pythonfmu 0.7 writes no units, no min/max and no ModelStructure/InitialUnknowns. Each slave
therefore keeps, next to its registrations, a ``meta`` dict ``{name: {unit, min, max,
depends}}`` (filled by the registration of the slave base, fmu_common/slave_base.py); this
tool reads it from a build-time instance and rewrites modelDescription.xml:

* ``UnitDefinitions`` with the SI base-unit exponents of every unit used, and ``unit`` (and
  ``min``/``max`` where physical) on each ``Real``;
* ``ModelStructure/Outputs`` with the inputs each output depends on directly
  (``dependencies=""`` for outputs that depend on the state only);
* ``ModelStructure/InitialUnknowns`` for the outputs with ``initial="calculated"``;
* ``start`` of every Real parameter and input rewritten exactly (``repr``: pythonfmu prints
  16 significant digits, which moves e.g. pi/3 by one ulp).

The modules of fmu_common/ a spec names in ``shared`` are shipped in ``resources/`` under the
FMU's own prefix (``exoplant_slave_base.py``: FMUs in one interpreter never share a module),
from the symbolic link of that name beside the slave's script (checked here).

A C core named in the spec is compiled first (``cc -O2 -ffp-contract=off``, plain C, loaded
with ctypes) into the FMU's folder and shipped in ``resources/``; before that its C enums are
checked field by field against the Python tables of the spec's ``layout`` module
(:func:`compare_layout`): a mismatch stops the build with a line naming the field.
"""
from __future__ import annotations

import argparse
import importlib.util
import os
import re
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path
from xml.dom.minidom import parseString
from xml.etree import ElementTree as ET

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
from cosim import startup

startup.guard(__name__, "build_fmus.py")   # a Ctrl-C while importing: one line, 130
from fmu_common import fmu_frontend  # noqa: E402

#: name -> script, helper files, the shared modules it ships (``shared``: modules of
#: fmu_common/, each as ``<prefix>_<module>.py``), optional C core (source, library), the
#: module whose ``core_layout()`` the core's C enums must match (compare_layout), FMU
#: state support
FMUS = {
    "HumanMotion": dict(script="human_fmu/HumanMotion.py",
                        files=["human_fmu/humanmotion_model.py"],
                        prefix="humanmotion", shared=("slave_base", "model_common")),
    "ExoPlant": dict(script="plant_fmu/ExoPlant.py",
                     files=["plant_fmu/exoplant_model.py"],
                     prefix="exoplant", shared=("slave_base", "model_common"),
                     core=("plant_fmu/exoplant_core.c", "plant_fmu/libexoplant_core.so"),
                     layout="exoplant_model"),
    "SafetySupervisor": dict(script="supervisor_fmu/SafetySupervisor.py",
                             files=["supervisor_fmu/safetysupervisor_model.py",
                                    "supervisor_fmu/safetysupervisor_tables.py",
                                    "supervisor_fmu/safetysupervisor_checks.py",
                                    "supervisor_fmu/safetysupervisor_core.py",
                                    "supervisor_fmu/safetysupervisor_reaction.py",
                                    "supervisor_fmu/safetysupervisor_onedrive.py",
                                    "supervisor_fmu/safetysupervisor_tuned_gains.toml"],
                             prefix="safetysupervisor", shared=("slave_base", "model_common"),
                             core=("supervisor_fmu/safetysupervisor_core.c",
                                   "supervisor_fmu/libsafetysupervisor_core.so"),
                             layout="safetysupervisor_core"),
    # hardware-in-the-loop stand-ins for the controller (hil/PROTOCOL.md)
    "UdpBridge": dict(script="hil/bridge_fmu/UdpBridge.py",
                      files=["hil/bridge_fmu/exobridge_protocol.py"],
                      prefix="exobridge", shared=("slave_base",),
                      state=False),        # cannot roll back an external controller
    "VoltageReplay": dict(script="hil/replay_fmu/VoltageReplay.py",
                          files=["hil/replay_fmu/voltagereplay_model.py"],
                          prefix="voltagereplay", shared=("slave_base", "model_common")),
}

#: the one source of what the FMUs share (fmu_common/README.md)
SHARED = ROOT / "fmu_common"

CONTROLLER_SPEC = ROOT / "controller_fmu" / "fmu_spec.py"

#: unit -> exponents of the SI base units (kg, m, s, A, rad); "1" is dimensionless.
UNITS = {
    "1": {},
    "s": dict(s=1),
    "Hz": dict(s=-1),
    "1/s": dict(s=-1),
    "m": dict(m=1),
    "kg": dict(kg=1),
    "rad": dict(rad=1),
    "rad/s": dict(rad=1, s=-1),
    "m/s2": dict(m=1, s=-2),
    "kg.m2": dict(kg=1, m=2),
    "A": dict(A=1),
    "V": dict(kg=1, m=2, s=-3, A=-1),
    "Ohm": dict(kg=1, m=2, s=-3, A=-2),
    "H": dict(kg=1, m=2, s=-2, A=-2),
    "N": dict(kg=1, m=1, s=-2),
    "N.m": dict(kg=1, m=2, s=-2),
    "N/m": dict(kg=1, s=-2),
    "N.m/rad": dict(kg=1, m=2, s=-2, rad=-1),
    "N.m.s/rad": dict(kg=1, m=2, s=-1, rad=-1),
    "N.m/A": dict(kg=1, m=2, s=-2, A=-1),
    "V.s/rad": dict(kg=1, m=2, s=-2, A=-1, rad=-1),
    "V/(N.m)": dict(s=-1, A=-1),
    "V/(N.m.s)": dict(s=-2, A=-1),
    "N.m/s": dict(kg=1, m=2, s=-3),
}


def fmu_specs() -> dict:
    specs = dict(FMUS)
    if CONTROLLER_SPEC.exists():   # the controller registers itself (controller_fmu/fmu_spec.py)
        spec = importlib.util.spec_from_file_location("controller_fmu_spec", CONTROLLER_SPEC)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        specs.update(module.FMUS)
    return specs


def compile_core(source: Path, library: Path) -> None:
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise SystemExit(f"build_fmus: no C compiler (cc/gcc) found to build {library.name}; "
                         "install gcc (apt-get install gcc)")
    if library.exists() and library.stat().st_mtime >= source.stat().st_mtime:
        return
    subprocess.run([cc, "-O2", "-fPIC", "-shared", "-ffp-contract=off", "-o", str(library),
                    str(source), "-lm"], check=True)


def check_layout(folder: Path, module_name: str, source: Path) -> None:
    """The core's C enums against ``module_name``'s ``core_layout()`` (a module of the FMU's
    ``folder``, imported as the FMU imports it); refuses with one line naming the field."""
    sys.path.insert(0, str(folder))
    try:
        module = importlib.import_module(module_name)
    finally:
        sys.path.remove(str(folder))
    label = source.relative_to(ROOT) if source.is_relative_to(ROOT) else source
    compare_layout(source, module.core_layout(), str(label))


# ---------------------------------------------------------------- the cores' C layouts
# The cores index one array of doubles by C enumerators (the plant's folded constants, the
# supervisor's parameters and state); the Python side fills and reads that array by its own
# tables. The model names every enumerator with the value its tables give it (its
# core_layout(): {C name: (value, the Python name it stands for)}); compare_layout finds each
# in the C source, has the C compiler evaluate them, and refuses with one line naming the
# first field that is missing, extra or placed differently.
_COMMENTS = re.compile(r"/\*.*?\*/|//[^\n]*", re.S)
_ENUMS = re.compile(r"\benum\s*\{(.*?)\}", re.S)
_DEFINES = re.compile(r"^\s*#\s*define\s+([A-Za-z_]\w*)", re.M)


class LayoutError(SystemExit):
    """The C layout and the Python tables differ (the message names the field)."""


def enumerators(text: str) -> list:
    """The C source's enums, each as the list of its enumerators' names in order."""
    text = _COMMENTS.sub(" ", text)
    blocks = []
    for body in _ENUMS.findall(text):
        names = [item.split("=")[0].strip() for item in body.split(",")]
        blocks.append([n for n in names if n])
    return blocks


def c_values(source: Path, names) -> dict:
    """The values the C compiler gives ``names`` (enumerators or macros) in ``source``."""
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise SystemExit(f"build_fmus: no C compiler (cc/gcc) found to check {source.name}; "
                         "install gcc (apt-get install gcc)")
    prints = "".join(f'    printf("%ld\\n", (long)({n}));\n' for n in names)
    with tempfile.TemporaryDirectory(prefix="exo_layout_") as tmp:
        probe = Path(tmp) / "probe.c"
        probe.write_text(f'#include "{source.resolve()}"\n#include <stdio.h>\n'
                         f"int main(void)\n{{\n{prints}    return 0;\n}}\n")
        exe = Path(tmp) / "probe"
        built = subprocess.run([cc, "-o", str(exe), str(probe), "-lm"], capture_output=True,
                               text=True)
        if built.returncode:
            first = next((ln for ln in built.stderr.splitlines() if "error" in ln),
                         built.stderr.strip())
            raise LayoutError(f"build_fmus: {source.name} does not compile: {first}")
        out = subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout
    return dict(zip(names, (int(v) for v in out.split())))


def compare_layout(source: Path, layout: dict, label: str | None = None) -> None:
    """Refuse (:class:`LayoutError`, one line) unless every name of ``layout`` (``{C name:
    (value, Python name)}``) is an enumerator or macro of ``source`` with that value, and
    every enumerator of an enum that holds one of them is in ``layout``."""
    label = label or source.name
    text = source.read_text()
    blocks = enumerators(text)
    macros = set(_DEFINES.findall(_COMMENTS.sub(" ", text)))
    known = {n for block in blocks for n in block} | macros
    for name, (value, python) in layout.items():
        if name not in known:
            raise LayoutError(f"build_fmus: {label} has no {name} for {python} (= {value}); "
                              f"add it to the C enum where the Python tables place it")
    for block in blocks:
        if any(n in layout for n in block):
            extra = [n for n in block if n not in layout]
            if extra:
                raise LayoutError(f"build_fmus: {label} has {extra[0]}, which no Python table "
                                  "gives; add its field to the Python tables or remove it "
                                  "from the C enum")
    values = c_values(source, list(layout))
    for name, (value, python) in layout.items():
        if values[name] != value:
            raise LayoutError(f"build_fmus: {label}: {name} = {values[name]} in C but {python} "
                              f"= {value} in Python; the layouts differ: put {name} where the "
                              "Python tables place it")


def build_time_meta(script: Path, class_name: str) -> dict:
    """Instantiate the slave as pythonfmu does at build time and return its ``meta``."""
    sys.path.insert(0, str(script.parent))
    try:
        spec = importlib.util.spec_from_file_location(f"_meta_{class_name}", script)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        instance = getattr(module, class_name)(instance_name="build", resources=str(script.parent))
    finally:
        sys.path.remove(str(script.parent))
    meta = {name: dict(info) for name, info in instance.meta.items()}
    for var in instance.vars.values():       # exact start values (pythonfmu prints 16 digits)
        if type(var).__name__ == "Real" and var.getter is not None and var.causality is not None \
                and var.causality.name in ("parameter", "input"):
            meta.setdefault(var.name, {})["start"] = float(var.getter())
    return meta


def complete_model_description(xml: bytes, meta: dict) -> bytes:
    root = ET.fromstring(xml)
    for element in root.iter():     # drop pythonfmu's pretty-printing before printing anew
        element.tail = None
        if element.text is not None and not element.text.strip():
            element.text = None
    variables = root.find("ModelVariables")
    scalars = list(variables)
    index = {sv.get("name"): k + 1 for k, sv in enumerate(scalars)}
    used = set()
    for sv in scalars:
        info = meta.get(sv.get("name"), {})
        typed = sv[0] if len(sv) else None
        if typed is None or not info or typed.tag not in ("Real", "Integer"):
            continue
        if typed.tag == "Real" and "start" in info and typed.get("start") is not None:
            typed.set("start", repr(info["start"]))     # shortest exact round-trip
        real = typed
        unit = info.get("unit") if typed.tag == "Real" else None
        if unit is not None:
            if unit not in UNITS:
                raise SystemExit(f"build_fmus: unit {unit!r} of {sv.get('name')} is not in "
                                 "tools/build_fmus.py UNITS; add its base-unit exponents")
            real.set("unit", unit)
            used.add(unit)
        for bound in ("min", "max"):
            if info.get(bound) is not None:
                value = info[bound]
                real.set(bound, f"{value:.16g}" if typed.tag == "Real" else str(int(value)))
    # UnitDefinitions go right after CoSimulation (FMI 2.0 schema order)
    units = ET.Element("UnitDefinitions")
    for unit in sorted(used):
        u = ET.SubElement(units, "Unit", name=unit)
        ET.SubElement(u, "BaseUnit", {k: str(v) for k, v in UNITS[unit].items()})
    cs_pos = list(root).index(root.find("CoSimulation"))
    root.insert(cs_pos + 1, units)

    structure = root.find("ModelStructure")
    for child in list(structure):
        structure.remove(child)
    outputs = [sv for sv in scalars if sv.get("causality") == "output"]
    if outputs:
        out_node = ET.SubElement(structure, "Outputs")
        for sv in outputs:
            attrib = {"index": str(index[sv.get("name")])}
            depends = meta.get(sv.get("name"), {}).get("depends")
            if depends is not None:
                attrib["dependencies"] = " ".join(str(index[d]) for d in depends)
            ET.SubElement(out_node, "Unknown", attrib)
        calculated = [sv for sv in outputs if sv.get("initial", "calculated") != "exact"]
        if calculated:
            init_node = ET.SubElement(structure, "InitialUnknowns")
            for sv in calculated:
                ET.SubElement(init_node, "Unknown", index=str(index[sv.get("name")]))
    return parseString(ET.tostring(root, encoding="UTF-8")).toprettyxml(
        indent="  ", encoding="UTF-8")


def shared_files(name: str, spec: dict) -> list:
    """The FMU's copies of the shared modules: ``<prefix>_<module>.py`` beside its script, a
    symbolic link to ``fmu_common/<module>.py`` (pythonfmu ships the file it points to)."""
    folder = (ROOT / spec["script"]).parent
    files = []
    for module in spec.get("shared", ()):
        link, source = folder / f"{spec['prefix']}_{module}.py", SHARED / f"{module}.py"
        if link.resolve() != source.resolve():
            raise SystemExit(
                f"build_fmus: {name} ships {module} as {link.relative_to(ROOT)}, which must be "
                f"a symbolic link to {source.relative_to(ROOT)}: ln -sfn "
                f"{os.path.relpath(source, folder)} {link.relative_to(ROOT)}")
        files.append(link)
    return files


def build(name: str, spec: dict, dest: Path) -> Path:
    from pythonfmu.builder import FmuBuilder

    script = ROOT / spec["script"]
    files = [ROOT / f for f in spec.get("files", [])] + shared_files(name, spec)
    if "core" in spec:
        source, library = (ROOT / f for f in spec["core"])
        if "layout" in spec:
            check_layout(script.parent, spec["layout"], source)
        compile_core(source, library)
        files.append(library)
    meta = build_time_meta(script, name)
    dest.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="exo_fmu_") as tmp:
        state = spec.get("state", True)
        raw = FmuBuilder.build_FMU(script, dest=Path(tmp) / f"{name}.fmu", project_files=files,
                                   canGetAndSetFMUstate=state, canSerializeFMUstate=state)
        target = dest / f"{name}.fmu"
        with zipfile.ZipFile(raw) as zin, zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as zout:
            for item in zin.infolist():
                data = zin.read(item.filename)
                if item.filename == "modelDescription.xml":
                    data = complete_model_description(data, meta)
                zout.writestr(item.filename, data)
    fmu_frontend.install(target)        # our C front-end in front of pythonfmu's wrapper
    return target


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", help="FMUs to build (default: all)")
    parser.add_argument("--dest", default=str(ROOT / "fmus"), help="output folder")
    args = parser.parse_args(argv)
    specs = fmu_specs()
    unknown = [n for n in args.names if n not in specs]
    if unknown:
        print(f"build_fmus: unknown FMU {', '.join(unknown)}; known: {', '.join(specs)}",
              file=sys.stderr)
        return 2
    for name in args.names or specs:
        path = build(name, specs[name], Path(args.dest))
        print(f"built {path.relative_to(ROOT) if path.is_relative_to(ROOT) else path}")
    return 0


if __name__ == "__main__":
    sys.exit(startup.run(main))
