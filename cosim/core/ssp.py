"""A system of FMUs as one SSP 1.0 archive: :func:`write` and :func:`read`, for any FMUs.

    python -m cosim.core.ssp show SSP

The archive holds ``SystemStructure.ssd`` and the FMUs under ``resources/``. The SSD names
the instances, lists each FMU's inputs, outputs and parameters as connectors (with units) and
the connections. The master (:mod:`cosim.core.master`) reads the connections from here and
nowhere else. The exoskeleton system's own archive (its instances and connections) is built
on top of this by :mod:`cosim.exo.system`.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Tuple
from xml.dom.minidom import parseString
from xml.etree import ElementTree as ET

from .errors import CosimError, FMUFileError, SystemStructureError
from .fmu import FmuArchive, _tmp_root, archive_key

__all__ = ["Connection", "SystemSpec", "check_connections", "write", "read", "ROOT"]

ROOT = Path(__file__).resolve().parents[2]

SSD_NS = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC_NS = "http://ssp-standard.org/SSP1/SystemStructureCommon"
FMU_TYPE = "application/x-fmu-sharedlibrary"

@dataclass(frozen=True)
class Connection:
    """``start_element.start_connector`` (an output) drives ``end_element.end_connector``."""

    start_element: str
    start_connector: str
    end_element: str
    end_connector: str

    def __str__(self):
        return (f"{self.start_element}.{self.start_connector} -> "
                f"{self.end_element}.{self.end_connector}")


@dataclass
class SystemSpec:
    """What the master needs from an SSP: instances (with their FMUs) and connections."""

    name: str
    components: Dict[str, FmuArchive]      # instance name -> FMU, in system order
    sources: Dict[str, str]                # instance name -> where the FMU came from
    connections: List[Connection]
    start_time: float | None = None
    stop_time: float | None = None
    path: Path | None = None

    def replace_component(self, instance: str, fmu_path, check=None) -> None:
        """Use another FMU for ``instance`` (e.g. a controller stand-in); ``check(archive,
        fmu_path)``, if given, first (a system's contract for the instance), then
        :func:`check_connections`."""
        if instance not in self.components:
            raise SystemStructureError(f"the system has no instance '{instance}' (it has "
                                       f"{', '.join(self.components)})")
        archive = FmuArchive.load(fmu_path)
        if check is not None:
            check(archive, fmu_path)
        self.components[instance] = archive
        self.sources[instance] = str(fmu_path)
        check_connections(self.components, self.connections, self.sources)


def check_connections(components: Dict[str, FmuArchive], connections, sources=None,
                      hint: str = "") -> None:
    """Every connection joins an existing Real output to an existing Real input, once
    (``hint``: what the system asks of its components, said after a missing connector)."""
    seen: Dict[Tuple[str, str], Connection] = {}
    for c in connections:
        for element, connector, kind in ((c.start_element, c.start_connector, "output"),
                                         (c.end_element, c.end_connector, "input")):
            if element not in components:
                raise SystemStructureError(f"connection {c}: no instance '{element}' in the "
                                           f"system (instances: {', '.join(components)})")
            archive = components[element]
            where = (sources or {}).get(element, archive.path)
            v = archive.variables.get(connector)
            if v is None or v.causality != kind:
                role = "input" if kind == "input" else "output"
                have = ", ".join(x.name for x in (archive.inputs if kind == "input"
                                                   else archive.outputs))
                raise SystemStructureError(
                    f"connection {c}: the FMU of '{element}' ({where}) has no {role} "
                    f"'{connector}' (its {role}s: {have or 'none'}){hint}")
            if v.type != "Real":
                raise SystemStructureError(f"connection {c}: {element}.{connector} is "
                                           f"{v.type}; the master connects Real variables only")
        key = (c.end_element, c.end_connector)
        if key in seen:
            raise SystemStructureError(f"input {c.end_element}.{c.end_connector} is driven "
                                       f"twice ({seen[key]} and {c})")
        seen[key] = c


# ---------------------------------------------------------------------- writing
def _ssd_xml(name: str, components: Dict[str, FmuArchive], connections,
             start_time: float, stop_time: float, description: str = "") -> bytes:
    ET.register_namespace("ssd", SSD_NS)
    ET.register_namespace("ssc", SSC_NS)
    d, c = f"{{{SSD_NS}}}", f"{{{SSC_NS}}}"
    root = ET.Element(d + "SystemStructureDescription", version="1.0", name=name,
                      generationTool="cosim.core.ssp (exo-cosim testbed)")
    system = ET.SubElement(root, d + "System", name=name)
    if description:
        system.set("description", description)
    elements = ET.SubElement(system, d + "Elements")
    units: Dict[str, object] = {}
    for instance, archive in components.items():
        comp = ET.SubElement(elements, d + "Component", name=instance, type=FMU_TYPE,
                             source=f"resources/{archive.path.name}")
        connectors = ET.SubElement(comp, d + "Connectors")
        for v in archive.md.modelVariables:
            if v.causality not in ("input", "output", "parameter"):
                continue
            con = ET.SubElement(connectors, d + "Connector", name=v.name, kind=v.causality)
            if v.description:
                con.set("description", v.description)
            t = ET.SubElement(con, c + (v.type if v.type != "Enumeration" else "Integer"))
            if v.type == "Real" and v.unit:
                t.set("unit", v.unit)
                units.setdefault(v.unit, next((u for u in archive.md.unitDefinitions
                                               if u.name == v.unit), None))
    conns = ET.SubElement(system, d + "Connections")
    for k in connections:
        ET.SubElement(conns, d + "Connection", startElement=k.start_element,
                      startConnector=k.start_connector, endElement=k.end_element,
                      endConnector=k.end_connector)
    if units:
        units_el = ET.SubElement(root, d + "Units")
        for uname in sorted(units):
            u = ET.SubElement(units_el, c + "Unit", name=uname)
            base = ET.SubElement(u, c + "BaseUnit")
            bu = getattr(units[uname], "baseUnit", None)
            if bu is not None:
                for attr in ("kg", "m", "s", "A", "K", "mol", "cd", "rad"):
                    value = getattr(bu, attr, 0)
                    if value:
                        base.set(attr, str(value))
    ET.SubElement(root, d + "DefaultExperiment", startTime=repr(float(start_time)),
                  stopTime=repr(float(stop_time)))
    return parseString(ET.tostring(root, encoding="UTF-8")).toprettyxml(indent="  ",
                                                                       encoding="UTF-8")


def _zip_write(zf: zipfile.ZipFile, name: str, data: bytes) -> None:
    info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))   # reproducible archive
    info.compress_type = zipfile.ZIP_DEFLATED
    info.external_attr = 0o644 << 16
    zf.writestr(info, data)


def write(out, paths: Dict[str, Path], connections, name: str, description: str = "",
          start_time: float = 0.0, stop_time: float = 1.0, hint: str = "") -> Path:
    """Write the SSP ``out`` of the FMUs ``paths`` (instance name -> FMU file, in system
    order) joined by ``connections`` (checked first: :func:`check_connections`, ``hint``
    after a missing connector); the same FMUs give the same bytes."""
    paths = {inst: Path(p) for inst, p in paths.items()}
    for inst, path in paths.items():
        if not path.exists():
            raise FMUFileError(f"cannot build the SSP: the FMU of '{inst}' ({path}) does not "
                               "exist; build it first")
    components = {inst: FmuArchive.load(p) for inst, p in paths.items()}
    names = [a.path.name for a in components.values()]
    if len(set(names)) != len(names):
        raise SystemStructureError(f"the FMUs must have distinct file names, got {names}")
    check_connections(components, connections, {k: str(v) for k, v in paths.items()}, hint)
    xml = _ssd_xml(name, components, connections, start_time, stop_time, description)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    with zipfile.ZipFile(tmp, "w") as zf:
        _zip_write(zf, "SystemStructure.ssd", xml)
        for archive in components.values():
            _zip_write(zf, f"resources/{archive.path.name}", archive.path.read_bytes())
    tmp.replace(out)
    return out


# ---------------------------------------------------------------------- reading
_SSPS: Dict[Tuple[str, int, int], Tuple[str, dict]] = {}


def read(path, missing: str = "check the path") -> SystemSpec:
    """Read an SSP (validated against the SSP 1.0 schema by ``fmpy.ssp.ssd.read_ssd``);
    ``missing``: what to do when there is no file at ``path``."""
    from fmpy.ssp.ssd import Component, read_ssd

    path = Path(path)
    key = archive_key(path, f"system structure {path} not found; {missing}",
                      f"{path} is not an SSP archive (not a zip file)")
    if key not in _SSPS:
        try:
            ssd = read_ssd(str(path), validate=True)
        except Exception as err:     # fmpy raises bare Exception on a schema violation
            text = " ".join(str(err).split())
            raise SystemStructureError(f"{path}: SystemStructure.ssd is not valid SSP 1.0 "
                                       f"({text}); rebuild the archive") from None
        folder = Path(tempfile.mkdtemp(prefix="ssp_", dir=_tmp_root()))
        comps = {}
        with zipfile.ZipFile(path) as zf:
            members = set(zf.namelist())
            for el in ssd.system.elements:
                if not isinstance(el, Component):
                    raise SystemStructureError(f"{path}: element {el.name} is not a component;"
                                               " nested systems are not supported")
                if el.source not in members:
                    raise SystemStructureError(f"{path}: component {el.name} refers to "
                                               f"{el.source}, which is not in the archive")
                target = folder / el.name / Path(el.source).name
                target.parent.mkdir(parents=True)
                target.write_bytes(zf.read(el.source))
                comps[el.name] = (target, f"{path}!{el.source}")
        conns = [Connection(c.startElement, c.startConnector, c.endElement, c.endConnector)
                 for c in ssd.system.connections]
        root = ET.fromstring(zipfile.ZipFile(path).read("SystemStructure.ssd"))
        exp = root.find(f"{{{SSD_NS}}}DefaultExperiment")
        times = (None, None)
        if exp is not None:
            times = tuple(float(exp.get(a)) if exp.get(a) is not None else None
                          for a in ("startTime", "stopTime"))
        _SSPS[key] = (ssd.system.name, dict(comps=comps, conns=conns, times=times))
    name, info = _SSPS[key]
    components = {inst: FmuArchive.load(p) for inst, (p, _) in info["comps"].items()}
    sources = {inst: src for inst, (_, src) in info["comps"].items()}
    check_connections(components, info["conns"], sources)
    return SystemSpec(name=name, components=components, sources=sources,
                      connections=list(info["conns"]), start_time=info["times"][0],
                      stop_time=info["times"][1], path=path)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m cosim.core.ssp",
                                     description="Show a system's SSP archive.")
    sub = parser.add_subparsers(dest="command", required=True)
    s = sub.add_parser("show", help="print instances and connections")
    s.add_argument("ssp")
    args = parser.parse_args(argv)
    try:
        show(read(args.ssp))
    except CosimError as err:
        print(f"cosim.core.ssp: error: {err}", file=sys.stderr)
        return 2
    return 0


def show(spec: SystemSpec) -> None:
    """Print the instances (with where their FMUs came from) and the connections."""
    for inst, src in spec.sources.items():
        print(f"{inst:11s} {src}")
    for c in spec.connections:
        print(f"  {c}")


if __name__ == "__main__":
    sys.exit(main())
