"""The controller's contract (cosim/exo/contract.py, docs/MODEL.md section 4) on its own:
every problem of a stand-in listed at once, one line each, in the contract's order; the built
controller fulfils it, the wearer's FMU lacks all of it."""
import re
from types import SimpleNamespace

import pytest

from cosim.exo.contract import CONTROLLER_CONTRACT, check_controller, contract_problems
from cosim.core.errors import SystemStructureError
from cosim.core.fmu import FmuArchive

from conftest import built_fmu


def var(causality, type="Real", unit=None, declared_unit=None):
    declared = None if declared_unit is None else SimpleNamespace(unit=declared_unit)
    return SimpleNamespace(causality=causality, type=type, unit=unit, declaredType=declared)


def archive(variables, version="2.0", cosim=True):
    md = SimpleNamespace(fmiVersion=version, coSimulation=object() if cosim else None)
    return SimpleNamespace(md=md, variables=variables)


def fulfilling():
    return {n: var(c, unit=u) for n, (c, u) in CONTROLLER_CONTRACT.items()}


def test_a_controller_with_the_contracts_variables_has_no_problem():
    assert contract_problems(archive(fulfilling())) == []
    # a unit given by the declared type counts, and no unit at all is not a wrong one
    v = fulfilling()
    v["shoulder.THM"] = var("input", declared_unit="N.m")
    v["elbow.U"] = var("output")
    assert contract_problems(archive(v)) == []
    assert check_controller(archive(v), "x.fmu") is None


def test_every_problem_is_listed_once_in_the_contracts_order():
    v = fulfilling()
    v["shoulder.THM"] = var("output", type="Integer", unit="V")
    v["shoulder.TL"] = var("input", declared_unit="mN.m")
    del v["elbow.U"]
    assert contract_problems(archive(v, version="3.0", cosim=False)) == [
        "FMI version 3.0, the master runs FMI 2.0",
        "no CoSimulation interface (a model-exchange-only FMU)",
        "shoulder.THM: causality output, expected input; type Integer, expected Real; unit V, "
        "expected N.m",
        "shoulder.TL: unit mN.m, expected N.m",
        "missing output elbow.U (Real, V)",
    ]


def test_check_controller_refuses_with_every_problem_and_the_fix():
    v = fulfilling()
    del v["shoulder.U"], v["elbow.TL"]
    with pytest.raises(SystemStructureError, match=re.escape(
            "stand-in.fmu does not fulfil the controller contract (docs/MODEL.md section 4): "
            "missing input elbow.TL (Real, N.m); missing output shoulder.U (Real, V). A "
            "controller needs Real inputs shoulder.THM, elbow.THM, shoulder.TL, elbow.TL [N.m] "
            "and Real outputs shoulder.U, elbow.U [V]") + "$"):
        check_controller(archive(v), "stand-in.fmu")


@pytest.mark.fmu
def test_the_built_controller_fulfils_the_contract_and_the_wearer_does_not():
    assert contract_problems(FmuArchive.load(built_fmu("FuzzyPDController"))) == []
    assert contract_problems(FmuArchive.load(built_fmu("HumanMotion"))) == [
        f"missing {c} {n} (Real, {u})" for n, (c, u) in CONTROLLER_CONTRACT.items()]
