"""The package's import graph, read from the source (ast, no import): no circle in cosim/.

A circle (``a`` imports ``b`` and ``b``, even lazily inside a function, imports ``a``) means
neither module can be understood, tested or moved without the other; the errors both need go
into a module both import (``cosim.studies.errors``, ``cosim.core.outdir.check_out``)."""
import ast
import sys
from pathlib import Path

import pytest

from conftest import ROOT


def modules(root: Path, package: str = "cosim") -> dict:
    """``{dotted name: path}`` of every module of ``package`` under ``root``."""
    out = {}
    for path in (root / package).rglob("*.py"):
        parts = list(path.relative_to(root).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _owner(name: str, known) -> str | None:
    while name and name not in known:
        name = name.rpartition(".")[0]
    return name or None


def import_graph(root: Path, package: str = "cosim") -> dict:
    """``{module: {modules of the package it imports}}``, every ``import`` and ``from ...
    import`` (top level or in a function). ``from p import m`` with ``m`` a module is an edge to
    ``p.m`` alone (Python runs ``p/__init__`` first, but that is the package's, not a
    dependency on what ``p`` re-exports); ``from p import name`` an edge to ``p``."""
    mods = modules(root, package)
    graph = {m: set() for m in mods}
    for name, path in mods.items():
        here = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = here.split(".")[:len(here.split(".")) - node.level + 1]
                    base = ".".join(up + ([base] if base else []))
                for a in node.names:
                    sub = f"{base}.{a.name}"
                    targets.append(sub if sub in mods else base)
            for t in targets:
                owner = _owner(t, mods)
                if owner is not None and owner != name:
                    graph[name].add(owner)
    return graph


def circles(graph: dict) -> list:
    """The strongly connected components of more than one module (Tarjan), sorted."""
    index, low, stack, on, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    limit = sys.getrecursionlimit()
    sys.setrecursionlimit(max(limit, 10 * len(graph)))
    try:
        for v in sorted(graph):
            if v not in index:
                visit(v)
    finally:
        sys.setrecursionlimit(limit)
    return sorted(found)


def test_no_import_circle_in_cosim():
    graph = import_graph(ROOT)
    found = circles(graph)
    assert found == [], "import circles: " + "; ".join(
        " <-> ".join(c) + " (" + ", ".join(f"{a} -> {sorted(graph[a] & set(c))}" for a in c) + ")"
        for c in found)


def test_the_circle_finder_finds_a_circle_however_lazy_the_import(tmp_path):
    pkg = tmp_path / "cosim"
    (pkg / "studies").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "studies" / "__init__.py").write_text("")
    (pkg / "cli.py").write_text("from cosim.studies import sweep\n")
    (pkg / "studies" / "batch.py").write_text("def f():\n    from .sweep import SweepError\n")
    (pkg / "studies" / "sweep.py").write_text("from cosim.studies import batch\n"
                                              "def g():\n    from cosim.cli import check_out\n")
    graph = import_graph(tmp_path)
    assert graph["cosim.studies.batch"] == {"cosim.studies.sweep"}
    assert graph["cosim.studies.sweep"] == {"cosim.studies.batch", "cosim.cli"}
    assert circles(graph) == [["cosim.cli", "cosim.studies.batch", "cosim.studies.sweep"]]


def test_a_package_that_re_exports_its_modules_is_no_circle(tmp_path):
    pkg = tmp_path / "cosim" / "tuning"
    pkg.mkdir(parents=True)
    (tmp_path / "cosim" / "__init__.py").write_text("")
    (pkg / "__init__.py").write_text("from .design import *\nfrom .gains import *\n")
    (pkg / "design.py").write_text("X = 1\n")
    (pkg / "gains.py").write_text("from . import design\nfrom .design import X\n")
    graph = import_graph(tmp_path)
    assert graph["cosim.tuning.gains"] == {"cosim.tuning.design"}
    assert circles(graph) == []



#: what a study and its report both need, in a module of its own (data, no run, no report):
#: both import it, it imports neither, and the report needs nothing of the study
SHARED = {"cosim.studies.paper_cases": ("paper", "paper_report"),
          "cosim.studies.paper_verdicts": ("paper", "paper_report"),
          "cosim.studies.faults_catalogue": ("faults", "faults_report"),
          "cosim.studies.adaptation_spec": ("adaptation", "adaptation_report")}


@pytest.mark.parametrize("shared", sorted(SHARED))
def test_a_study_and_its_report_share_a_module_that_imports_neither(shared):
    graph = import_graph(ROOT)
    study, report = (f"cosim.studies.{u}" for u in SHARED[shared])
    assert not graph[shared] & {study, report}, f"{shared} imports {sorted(graph[shared])}"
    assert shared in graph[study] and shared in graph[report]
    assert study not in graph[report], f"{report} imports {study}"
