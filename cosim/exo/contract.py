"""The controller's interface contract (docs/MODEL.md section 4), checked before a run.

A controller stand-in (another FMU, a hardware bridge, a replay) is accepted when it has the
controller's four inputs and its two ``U`` outputs, as FMI 2.0 co-simulation Real variables
with the contract's units. :func:`check_controller` lists *every* problem at once, so that the
author of a stand-in fixes them in one go.
"""
from __future__ import annotations

from typing import List

from cosim.core.errors import SystemStructureError

#: name -> (causality, unit)
CONTROLLER_CONTRACT = {
    "shoulder.THM": ("input", "N.m"),
    "elbow.THM": ("input", "N.m"),
    "shoulder.TL": ("input", "N.m"),
    "elbow.TL": ("input", "N.m"),
    "shoulder.U": ("output", "V"),
    "elbow.U": ("output", "V"),
}


def contract_problems(archive) -> List[str]:
    """What ``archive`` (a :class:`cosim.core.fmu.FmuArchive`) lacks or has wrong, one line each."""
    problems = []
    md = archive.md
    if md.fmiVersion != "2.0":
        problems.append(f"FMI version {md.fmiVersion}, the master runs FMI 2.0")
    if md.coSimulation is None:
        problems.append("no CoSimulation interface (a model-exchange-only FMU)")
    for name, (causality, unit) in CONTROLLER_CONTRACT.items():
        v = archive.variables.get(name)
        if v is None:
            problems.append(f"missing {causality} {name} (Real, {unit})")
            continue
        wrong = []
        if v.causality != causality:
            wrong.append(f"causality {v.causality}, expected {causality}")
        if v.type != "Real":
            wrong.append(f"type {v.type}, expected Real")
        have_unit = v.unit or (v.declaredType.unit if v.declaredType is not None else None)
        if have_unit is not None and have_unit != unit:
            wrong.append(f"unit {have_unit}, expected {unit}")
        if wrong:
            problems.append(f"{name}: " + "; ".join(wrong))
    return problems


def check_controller(archive, source) -> None:
    """Raise :class:`SystemStructureError` listing every contract problem of ``archive``."""
    problems = contract_problems(archive)
    if problems:
        raise SystemStructureError(
            f"{source} does not fulfil the controller contract (docs/MODEL.md section 4): "
            + "; ".join(problems) + ". A controller needs Real inputs shoulder.THM, elbow.THM, "
            "shoulder.TL, elbow.TL [N.m] and Real outputs shoulder.U, elbow.U [V]")
