"""What our FMUs need of a host machine, and what their front-end recorded at build time.

    .venv/bin/python interop/host_requirements.py [FMU ...]      (default: fmus/*.fmu)

Our FMUs' ``binaries/linux64/<id>.so`` is our front-end (fmu_common/fmu_frontend.c, README
section 4), which loads libpython and starts the interpreter itself: a host sets nothing on
the build machine. It records, from this Python:

1. **libpython**: loaded with ``RTLD_GLOBAL`` when the host has no Python
   (``EXO_FMU_LIBPYTHON`` overrides on another machine);
2. **PYTHONHOME**: the base installation the interpreter starts from (``EXO_FMU_PYTHONHOME``);
3. **PYTHONPATH**: the site-packages added to ``sys.path`` (``EXO_FMU_PYTHONPATH``), for the
   third-party packages the FMU imports (``pythonfmu`` itself and the model's own modules are
   shipped in the FMU's ``resources/``).

This script prints those three for this machine and, per FMU, the modules its Python code
imports, split into standard library, shipped in ``resources/``, and third party (with the
distribution that provides each here).
"""
from __future__ import annotations

import ast
import importlib.metadata
import importlib.util
import sys
import sysconfig
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Set

ROOT = Path(__file__).resolve().parents[1]


@dataclass
class FmuImports:
    fmu: Path
    stdlib: Set[str] = field(default_factory=set)
    shipped: Set[str] = field(default_factory=set)
    third_party: Dict[str, str] = field(default_factory=dict)   # module -> "dist version" or ""


def libpython() -> Path | None:
    if not sysconfig.get_config_var("Py_ENABLE_SHARED"):
        return None
    return Path(sysconfig.get_config_var("LIBDIR")) / sysconfig.get_config_var("LDLIBRARY")


def _top_level_imports(source: str) -> Set[str]:
    names = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            names.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


def fmu_imports(path) -> FmuImports:
    """Every module imported by the Python files in the FMU's ``resources/``."""
    path = Path(path)
    out = FmuImports(path)
    with zipfile.ZipFile(path) as zf:
        members = [n for n in zf.namelist() if n.startswith("resources/")]
        shipped = set()
        for m in members:
            rel = Path(m).relative_to("resources")
            if rel.suffix == ".py" and len(rel.parts) == 1:
                shipped.add(rel.stem)
            elif len(rel.parts) > 1:
                shipped.add(rel.parts[0])
        imported = set()
        for m in members:
            if m.endswith(".py"):
                imported |= _top_level_imports(zf.read(m).decode("utf-8"))
    dists = importlib.metadata.packages_distributions()
    for name in sorted(imported - {"__future__"}):
        if name in sys.stdlib_module_names:
            out.stdlib.add(name)
        elif name in shipped:
            out.shipped.add(name)
        else:
            found = importlib.util.find_spec(name) is not None
            dist = dists.get(name, [""])[0]
            version = importlib.metadata.version(dist) if dist else ""
            out.third_party[name] = (f"{dist} {version}".strip() if found else "NOT INSTALLED")
    return out


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    fmus = [Path(a) for a in argv] or sorted((ROOT / "fmus").glob("*.fmu"))
    lib = libpython()
    print(f"Python {sys.version.split()[0]} ({sys.implementation.name})")
    print(f"  libpython   {lib if lib else 'none: this Python was built without --enable-shared'}")
    print(f"  PYTHONHOME  {sys.base_prefix}")
    print(f"  PYTHONPATH  {sysconfig.get_paths()['purelib']}")
    print("  (recorded in each FMU's front-end at build time: nothing to set on this machine; "
          "elsewhere EXO_FMU_LIBPYTHON, EXO_FMU_PYTHONHOME, EXO_FMU_PYTHONPATH)")
    missing = False
    for f in fmus:
        imp = fmu_imports(f)
        print(f"{f.name}:")
        print(f"  shipped in resources/: {', '.join(sorted(imp.shipped)) or '-'}")
        print(f"  standard library:      {', '.join(sorted(imp.stdlib)) or '-'}")
        third = ", ".join(f"{m} ({d})" for m, d in sorted(imp.third_party.items()))
        print(f"  third party:           {third or '- (none)'}")
        missing |= any(d == "NOT INSTALLED" for d in imp.third_party.values())
    return 1 if missing else 0


if __name__ == "__main__":
    sys.exit(main())
