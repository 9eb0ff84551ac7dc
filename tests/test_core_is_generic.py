"""cosim/core/ is a generic FMI 2.0 co-simulation core: it imports nothing of the exoskeleton
system (its FMUs, cosim.exo, the studies, the command lines) and its code names none of the
system's instances or variables (docstrings may cite them as examples; code may not)."""
import ast
import re
from pathlib import Path

import pytest

CORE = Path(__file__).resolve().parents[1] / "cosim" / "core"

#: top-level packages and cosim subpackages the core must not import
FORBIDDEN = ("plant_fmu", "controller_fmu", "human_fmu", "supervisor_fmu", "fmu_common", "hil",
             "interop", "tools", "benchmarks", "cosim.exo", "cosim.studies", "cosim.cli",
             "cosim.api", "cosim.live", "cosim.standin", "cosim.sweep",
             "cosim.tune", "cosim.run", "cosim.startup", "cosim.testing")

#: the exoskeleton system's instance, FMU and variable names
OURS = re.compile(r"\b(human|plant|supervisor|shoulder|elbow|qH|dqH|qM|dqM|THM|T_HM|TL|q_H|q_M|"
                  r"F_HM|tau_\w*|m_load|STO|U_fallback|iA|ExoPlant|HumanMotion|"
                  r"FuzzyPDController|SafetySupervisor|ExoSystem)\b")

MODULES = sorted(CORE.glob("*.py"))


def imported(tree):
    """Every module a tree imports, absolute (relative imports resolved inside cosim.core)."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0:
                yield node.module
            else:
                base = ["cosim", "core"][:3 - node.level] if node.level <= 2 else []
                yield ".".join(base + ([node.module] if node.module else []))
                if node.module is None:
                    yield from (".".join(base + [a.name]) for a in node.names)


def docstrings(tree):
    """The nodes that are docstrings (of the module, a class or a function)."""
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                yield body[0].value


def literals(tree):
    """``(line, text)`` of every string literal that is not a docstring."""
    skip = {id(d) for d in docstrings(tree)}
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in skip:
            yield node.lineno, node.value


def test_the_checks_see_every_module_of_the_core():
    assert len(MODULES) >= 10 and CORE / "master.py" in MODULES


@pytest.mark.parametrize("path", MODULES, ids=lambda p: p.name)
def test_the_core_imports_nothing_of_the_exoskeleton_system(path):
    tree = ast.parse(path.read_text(), str(path))
    bad = [m for m in imported(tree) if any(m == f or m.startswith(f + ".") for f in FORBIDDEN)]
    assert not bad, f"{path.name} imports {bad}: the core must stay generic (put it in cosim/exo/)"


@pytest.mark.parametrize("path", MODULES, ids=lambda p: p.name)
def test_the_core_names_none_of_the_systems_variables(path):
    tree = ast.parse(path.read_text(), str(path))
    bad = [(line, text) for line, text in literals(tree) if OURS.search(text)]
    assert not bad, f"{path.name} names the exoskeleton system's variables: {bad}"


def test_the_checks_catch_what_they_look_for():
    """The checks themselves: a module importing cosim.exo relatively or absolutely, and a
    literal naming a variable, are found; a docstring naming one is not."""
    tree = ast.parse('"""plant.shoulder.THM in a docstring"""\nfrom ..exo import story\n'
                     'import plant_fmu.exoplant_model\nX = "plant.m_load"\n')
    assert set(imported(tree)) >= {"cosim.exo", "plant_fmu.exoplant_model"}
    assert [text for _, text in literals(tree)] == ["plant.m_load"]
