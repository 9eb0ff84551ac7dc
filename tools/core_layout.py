"""A compiled core's C enums checked field by field against its model's Python tables.

The cores (``plant_fmu/exoplant_core.c``, ``supervisor_fmu/safetysupervisor_core.c``) index
one array of doubles by C enumerators (the plant's folded constants, the supervisor's
parameters and state); the Python side fills and reads that array by its own tables. The
model module names every enumerator with the value its tables give it (its ``core_layout()``:
``{C name: (value, the Python name it stands for)}``); :func:`check` finds each in the C
source, has the C compiler evaluate them, and refuses with one line naming the first field
that is missing, extra or placed differently. ``tools/build_fmus.py`` runs it before it
compiles a core, so a layout mismatch fails ``make fmus``.
"""
from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
from pathlib import Path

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
        subprocess.run([cc, "-o", str(exe), str(probe), "-lm"], check=True)
        out = subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout
    return dict(zip(names, (int(v) for v in out.split())))


def check(source: Path, layout: dict, label: str | None = None) -> None:
    """Refuse (:class:`LayoutError`, one line) unless every name of ``layout`` (``{C name:
    (value, Python name)}``) is an enumerator or macro of ``source`` with that value, and
    every enumerator of an enum that holds one of them is in ``layout``."""
    label = label or source.name
    text = source.read_text()
    blocks = enumerators(text)
    known = {n for block in blocks for n in block} | set(_DEFINES.findall(_COMMENTS.sub(" ", text)))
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
