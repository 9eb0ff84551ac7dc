"""The exoskeleton system's structure (SSP 1.0, cosim.exo.system on the generic cosim.core.ssp):
built from the FMUs, read back, checked against them."""
import zipfile

import pytest

from cosim.core import ssp
from cosim.exo import system as exo
from cosim import testing
from cosim.core.errors import FMUFileError, SystemStructureError

pytestmark = pytest.mark.fmu


def test_the_archive_holds_the_ssd_and_the_four_fmus(standin_ssp):
    with zipfile.ZipFile(standin_ssp) as zf:
        names = sorted(zf.namelist())
    assert names == ["SystemStructure.ssd", "resources/CosimStandInController.fmu",
                     "resources/ExoPlant.fmu", "resources/HumanMotion.fmu",
                     "resources/SafetySupervisor.fmu"]


JOINTS = ("shoulder", "elbow")
#: docs/MODEL.md section 4 without the supervisor
CONTROL_LOOP = ({f"human.{j}.{v} -> plant.{j}.{v}" for j in JOINTS for v in ("qH", "dqH")}
                | {f"plant.{j}.{v} -> controller.{j}.{v}" for j in JOINTS for v in ("THM", "TL")}
                | {f"controller.{j}.U -> plant.{j}.U" for j in JOINTS})


def test_reading_gives_the_instances_and_connections_of_model_md(standin_ssp):
    spec = ssp.read(standin_ssp)      # validated against the SSP 1.0 schema by fmpy
    assert list(spec.components) == ["human", "plant", "controller", "supervisor"]
    got = {str(c) for c in spec.connections}
    want = set(CONTROL_LOOP)
    want |= {f"plant.{v} -> supervisor.{v}" for v in ("Fx", "Fy", "Tz")}
    want |= {f"plant.{j}.{v} -> supervisor.{j}.{v}" for j in JOINTS
             for v in ("THM", "qM", "dqM", "iA")}
    want |= {f"controller.{j}.U -> supervisor.{j}.U" for j in JOINTS}
    want |= {f"supervisor.{j}.{v} -> plant.{j}.{v}" for j in JOINTS
             for v in ("STO", "fallback", "U_fallback")}
    assert got == want
    assert (spec.start_time, spec.stop_time) == (0.0, 3.0)


def test_the_system_without_the_supervisor_is_the_control_loop(tmp_path):
    if testing.standin_ssp() is None:
        pytest.skip("fmus/*.fmu are not built: run 'make fmus'")
    spec = ssp.read(exo.build(tmp_path / "bare.ssp", controller=testing.standin_fmu(),
                              supervisor=False))
    assert list(spec.components) == ["human", "plant", "controller"]
    assert {str(c) for c in spec.connections} == CONTROL_LOOP


def test_the_build_is_reproducible(standin_ssp, tmp_path):
    again = exo.build(tmp_path / "again.ssp", controller=testing.standin_fmu())
    assert again.read_bytes() == standin_ssp.read_bytes(), "same FMUs must give the same SSP"


def test_a_component_without_the_contracts_connectors_is_refused(standin_ssp):
    spec = ssp.read(standin_ssp)
    with pytest.raises(SystemStructureError,
                       match=r"HumanMotion.fmu does not fulfil the controller contract \(docs/MODEL.md "
                             r"section 4\): missing input shoulder.THM \(Real, N.m\); .*missing "
                             r"output elbow.U \(Real, V\)"):
        exo.replace_component(spec, "controller", ssp.ROOT / "fmus" / "HumanMotion.fmu")


def test_a_component_that_breaks_a_connection_is_refused(standin_ssp):
    spec = ssp.read(standin_ssp)
    with pytest.raises(SystemStructureError,
                       match=r"connection human.shoulder.qH -> plant.shoulder.qH: the FMU of "
                             r"'human' \(.*ExoPlant.fmu\) has no output 'shoulder.qH'"):
        exo.replace_component(spec, "human", ssp.ROOT / "fmus" / "ExoPlant.fmu")


def test_a_missing_archive_says_how_to_build_it(tmp_path):
    with pytest.raises(FMUFileError, match=r"nope.ssp not found; build it with 'python -m "
                                           r"cosim.exo.system build'"):
        exo.read(tmp_path / "nope.ssp")


def test_a_missing_fmu_stops_the_build(tmp_path):
    with pytest.raises(FMUFileError, match=r"the FMU of 'controller' \(.*Nope.fmu\) does not "
                                           r"exist; run 'make fmus' first"):
        exo.build(tmp_path / "x.ssp", controller=tmp_path / "Nope.fmu")
