"""The compiled cores' C enums checked field by field against the Python tables
(tools/build_fmus.py compare_layout).

``make fmus`` (tools/build_fmus.py) runs the check before it compiles a core: a field missing,
extra or placed differently in C stops the build with one line naming it. Here the real
sources pass, copies with one field changed are refused with that line, and the build stops
before compiling such a core.
"""
import re
import shutil
import sys

import pytest

from conftest import ROOT

sys.path.insert(0, str(ROOT / "tools"))
import build_fmus  # noqa: E402

from controller_fmu import fuzzypd_core as fc  # noqa: E402
from plant_fmu import exoplant_model as em  # noqa: E402
from supervisor_fmu import safetysupervisor_model as sm  # noqa: E402

PLANT_C = ROOT / "plant_fmu" / "exoplant_core.c"
SUPERVISOR_C = ROOT / "supervisor_fmu" / "safetysupervisor_core.c"
CONTROLLER_C = ROOT / "controller_fmu" / "fuzzypd_core.c"

needs_cc = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                              reason="no C compiler (cc or gcc) on PATH: apt-get install gcc")


def edited(tmp_path, source, old, new):
    """A copy of ``source`` with ``old`` replaced by ``new`` once (``old`` must be there)."""
    text = source.read_text()
    assert len(re.findall(old, text)) >= 1, old
    copy = tmp_path / source.name
    copy.write_text(re.sub(old, new, text, count=1))
    return copy


def test_the_tables_name_each_position_and_code_once():
    assert [getattr(sm, n) for n in sm.POSITION_NAMES] == list(range(len(sm.INPUTS)))
    assert [getattr(sm, n) for n in sm.CODE_NAMES] == list(range(1, len(sm.REASONS)))


@needs_cc
@pytest.mark.parametrize("source, layout", [(PLANT_C, em.core_layout),
                                            (SUPERVISOR_C, sm.core_layout),
                                            (CONTROLLER_C, fc.core_layout)],
                         ids=["plant", "supervisor", "controller"])
def test_the_sources_match_their_tables(source, layout):
    build_fmus.compare_layout(source, layout())


def test_each_enum_of_the_sources_is_checked():
    """Every enumerator of the three cores is named by its model's table (none left unchecked)."""
    for source, layout in ((PLANT_C, em.core_layout()), (SUPERVISOR_C, sm.core_layout()),
                           (CONTROLLER_C, fc.core_layout())):
        names = {n for block in build_fmus.enumerators(source.read_text()) for n in block}
        assert names <= set(layout), names - set(layout)


S_OPP = sm.core_layout()["S_OPP"][0]
P_KP_FB1 = sm.core_layout()["P_KP_FB1"][0]

#: (what is changed, source, regex replaced, its replacement, layout, the refusal)
REFUSED = [
    ("state field moved", SUPERVISOR_C, r"S_OPP = S_A_CACHE \+ 3", "S_OPP = S_A_CACHE + 4",
     sm.core_layout, rf"^build_fmus: safetysupervisor_core.c: S_OPP = {S_OPP + 1} in C but "
     rf"safetysupervisor_core.S_OPP - N_PAR = {S_OPP} in Python; the layouts differ"),
    ("parameters swapped", SUPERVISOR_C, r"P_KP_FB1,\s*P_KD_FB1", "P_KD_FB1, P_KP_FB1",
     sm.core_layout, rf"P_KP_FB1 = {P_KP_FB1 + 1} in C but SupervisorParameters.shoulder_Kp_fb "
     rf"= {P_KP_FB1} in Python"),
    ("field missing in C", SUPERVISOR_C, r"P_KP_ONE1,", "", sm.core_layout,
     r"has no P_KP_ONE1 for SupervisorParameters.shoulder_Kp_one \(= \d+\); add it to the C "
     "enum"),
    ("field only in C", PLANT_C, r"RBLA, NPAR", "RBLA, EXTRA, NPAR", em.core_layout,
     r"has EXTRA, which no Python table gives"),
    ("constants out of order", PLANT_C, r"GA, GC", "GC, GA", em.core_layout,
     r"GA = 12 in C but CORE_CONSTANTS\[11\] Ga = 11 in Python"),
    ("controller joint fields swapped", CONTROLLER_C, r"J_E_LO, J_E_HI", "J_E_HI, J_E_LO",
     fc.core_layout, r"^build_fmus: fuzzypd_core.c: J_E_LO = 9 in C but JOINT_FIELDS\[8\] = 8 "
     r"in Python; the layouts differ"),
    ("controller state field moved", CONTROLLER_C, r"S_D_PREV = S_THM_PREV \+ 2",
     "S_D_PREV = S_THM_PREV + 3", fc.core_layout,
     rf"S_D_PREV = {fc.S_D_PREV + 1} in C but S_D_PREV = {fc.S_D_PREV} in Python"),
    ("controller derived constant only in C", CONTROLLER_C, r"X_INV_M, NX", "X_INV_M, X_EXTRA, NX",
     fc.core_layout, r"has X_EXTRA, which no Python table gives"),
    ("source not compiling", PLANT_C, r"RBLA, NPAR", "RBLA, NPAR,,", em.core_layout,
     r"^build_fmus: exoplant_core.c does not compile: .*error"),
]


@needs_cc
@pytest.mark.parametrize("what, source, old, new, layout, refusal", REFUSED,
                         ids=[r[0] for r in REFUSED])
def test_a_changed_layout_is_refused_naming_the_field(tmp_path, what, source, old, new, layout,
                                                      refusal):
    copy = edited(tmp_path, source, old, new)
    with pytest.raises(build_fmus.LayoutError, match=refusal):
        build_fmus.compare_layout(copy, layout())


@needs_cc
def test_the_build_stops_before_compiling_a_core_whose_layout_differs(tmp_path):
    """What ``make fmus`` runs (build_fmus.build): refused before the core is compiled."""
    copy = edited(tmp_path, PLANT_C, r"GA, GC", "GC, GA")
    library = tmp_path / "libexoplant_core.so"
    spec = dict(build_fmus.FMUS["ExoPlant"], core=(str(copy), str(library)))
    with pytest.raises(SystemExit, match=r"GA = 12 in C but CORE_CONSTANTS\[11\] Ga = 11"):
        build_fmus.build("ExoPlant", spec, tmp_path / "fmus")
    assert not library.exists() and not (tmp_path / "fmus").exists()


def test_every_module_of_the_supervisor_ships_in_its_fmu():
    """The supervisor's modules (one job each) all ship under its prefix."""
    spec = build_fmus.FMUS["SafetySupervisor"]
    shipped = {p.rsplit("/", 1)[1] for p in spec["files"]}
    here = {p.name for p in (ROOT / "supervisor_fmu").glob("safetysupervisor_*.py")
            if not p.is_symlink()}
    assert here <= shipped, here - shipped


@pytest.mark.fmu
def test_the_built_supervisor_ships_every_module_under_its_prefix():
    """The built FMU ships each module under its prefix (fmus/SafetySupervisor.fmu)."""
    import zipfile
    from conftest import built_fmu
    with zipfile.ZipFile(built_fmu("SafetySupervisor")) as z:
        shipped = {n.rsplit("/", 1)[1] for n in z.namelist() if n.startswith("resources/")}
    for p in (ROOT / "supervisor_fmu").glob("safetysupervisor_*.py"):
        assert p.name in shipped, f"fmus/SafetySupervisor.fmu lacks {p.name}: run 'make fmus'"


def test_every_compiled_core_is_checked_at_build_time():
    """Each FMU with a C core names the module whose core_layout() its enums must match."""
    specs = build_fmus.fmu_specs()
    cores = {name for name, spec in specs.items() if "core" in spec}
    assert cores == {"ExoPlant", "SafetySupervisor", "FuzzyPDController"}
    assert all("layout" in specs[name] for name in cores), \
        [name for name in cores if "layout" not in specs[name]]
