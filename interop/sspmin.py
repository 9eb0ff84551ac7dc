"""A minimal SSP 1.0 writer for systems other than ``fmus/ExoSystem.ssp`` (e.g. human + plant).

    write_ssp(path, {"human": "fmus/HumanMotion.fmu", "plant": "fmus/ExoPlant.fmu"},
              [("human", "shoulder.qH", "plant", "shoulder.qH"), ...])

The archive holds ``SystemStructure.ssd`` (one Component per instance, its connected
connectors declared with their kind and ``ssc:Real`` type, and the connections) and the FMUs
under ``resources/``. It is read by libcosim's SSP parser and by ``cosim.core.ssp.read`` alike.
The full system's archive is built by ``cosim/exo/system.py``; this writer exists so that the
interop tests can run sub-systems without the controller.
"""
from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Dict, Iterable, Tuple
from xml.dom.minidom import parseString
from xml.etree import ElementTree as ET

SSD = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"

#: docs/MODEL.md section 4: the wearer's motion drives the plant
HUMAN_TO_PLANT = tuple(("human", f"{j}.{v}", "plant", f"{j}.{v}")
                       for v in ("qH", "dqH") for j in ("shoulder", "elbow"))


def write_ssp(path, components: Dict[str, str], connections: Iterable[Tuple[str, str, str, str]],
              name: str = "SubSystem") -> Path:
    connections = list(connections)
    ET.register_namespace("ssd", SSD)
    ET.register_namespace("ssc", SSC)
    root = ET.Element(f"{{{SSD}}}SystemStructureDescription", version="1.0", name=name)
    system = ET.SubElement(root, f"{{{SSD}}}System", name=name)
    elements = ET.SubElement(system, f"{{{SSD}}}Elements")
    fmus = {inst: Path(p) for inst, p in components.items()}
    for inst, fmu in fmus.items():
        comp = ET.SubElement(elements, f"{{{SSD}}}Component", name=inst,
                             type="application/x-fmu-sharedlibrary",
                             source=f"resources/{inst}_{fmu.name}")
        cons = ET.SubElement(comp, f"{{{SSD}}}Connectors")
        declared = set()
        for kind, side in (("output", 0), ("input", 2)):
            for c in connections:
                if c[side] == inst and c[side + 1] not in declared:
                    declared.add(c[side + 1])
                    con = ET.SubElement(cons, f"{{{SSD}}}Connector", name=c[side + 1], kind=kind)
                    ET.SubElement(con, f"{{{SSC}}}Real")
    conns = ET.SubElement(system, f"{{{SSD}}}Connections")
    for a, ac, b, bc in connections:
        ET.SubElement(conns, f"{{{SSD}}}Connection", startElement=a, startConnector=ac,
                      endElement=b, endConnector=bc)
    xml = parseString(ET.tostring(root, encoding="UTF-8")).toprettyxml(indent="  ",
                                                                       encoding="UTF-8")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("SystemStructure.ssd", xml)
        for inst, fmu in fmus.items():
            zf.write(fmu, f"resources/{inst}_{fmu.name}")
    return path
