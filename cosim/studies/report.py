"""The one output pipeline of the studies: numbers as text, Markdown, JSON, TOML, figures.

Every report of the studies (the paper's ``report.md``, ``sensitivity.md``, a sweep's and a
tuning's ``summary.md``) is written with :class:`Markdown` and the formatters below; its
figures are rendered on the batch's executor (:func:`render`); the tuning's gains files are
TOML written by tomli-w (:func:`write_toml`). Each formatter keeps the exact text the files
had before they shared it:

* :func:`fmt` -- ``"—"`` for a missing value or NaN, ``inf`` spelled out (the paper's tables);
* :func:`fmt_finite` -- ``"—"`` for anything that is not a finite number (sweeps, tunings);
* :func:`to_float` -- a runs.csv cell back to a number (NaN when empty or not one).
"""
from __future__ import annotations

import hashlib
import math
import tomllib
from pathlib import Path
from typing import Callable, Dict, Iterable, List, Optional, Sequence, Tuple

__all__ = ["fmt", "fmt_finite", "to_float", "sha12", "first_comment", "leading_comments",
           "jsonable", "Markdown", "toml_text", "write_toml", "render"]

DASH = "—"


def fmt(x, digits: int = 4) -> str:
    """``x`` to ``digits`` significant digits; ``"—"`` for None or NaN."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return DASH
    return f"{x:.{digits}g}"


def fmt_finite(x, digits: int = 4) -> str:
    """``x`` to ``digits`` significant digits; ``"—"`` for None, a non-number, NaN or inf."""
    if x is None or not isinstance(x, (int, float)) or not math.isfinite(x):
        return DASH
    return f"{x:.{digits}g}"


def to_float(text) -> float:
    """A cell of a table (``"0.25"``, ``""``) as a float; NaN where it is not a number."""
    try:
        return float(text)
    except (TypeError, ValueError):
        return math.nan


def sha12(path) -> str:
    """The first 12 hex digits of a file's sha256 (``"?"`` when it cannot be read)."""
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:12]
    except OSError:
        return "?"


def first_comment(path) -> str:
    """The text of a file's first ``#`` comment line (``""`` when none or unreadable)."""
    try:
        for line in Path(path).read_text().splitlines():
            if line.startswith("#"):
                return line.lstrip("# ").strip()
    except OSError:
        pass
    return ""


def leading_comments(path) -> List[str]:
    """The comment block a file starts with, without the ``# `` of each line."""
    out = []
    try:
        for line in Path(path).read_text().splitlines():
            if not line.startswith("#"):
                break
            out.append(line[2:] if line.startswith("# ") else line[1:])
    except OSError:
        pass
    return out


def jsonable(x, key: Optional[Callable[[tuple], str]] = None):
    """``x`` with numpy scalars as Python numbers and tuple keys as strings (``key(t)``;
    default ``"/".join(t)``), for ``json.dumps``."""
    import numpy as np
    join = key or "/".join

    def conv(v):
        if isinstance(v, dict):
            return {(join(k) if isinstance(k, tuple) else str(k)): conv(e) for k, e in v.items()}
        if isinstance(v, (list, tuple)):
            return [conv(e) for e in v]
        if isinstance(v, (np.floating, np.integer)):
            return v.item()
        return v

    return conv(x)


class Markdown:
    """A Markdown document built line by line: ``doc("text")``, ``doc.table(head, rows)``,
    ``doc.write(path)`` (the lines joined by newlines, one at the end)."""

    def __init__(self):
        self.lines: List[str] = []

    def __call__(self, line: str = "") -> None:
        self.lines.append(line)

    def extend(self, lines: Iterable[str]) -> None:
        self.lines.extend(lines)

    def table(self, head: Sequence[str], rows: Iterable[Sequence[object]]) -> None:
        self.lines.append("| " + " | ".join(head) + " |")
        self.lines.append("|" + "---|" * len(head))
        for row in rows:
            self.lines.append("| " + " | ".join(str(c) for c in row) + " |")

    def text(self) -> str:
        return "\n".join(self.lines) + "\n"

    def write(self, path) -> Path:
        path = Path(path)
        path.write_text(self.text())
        return path


# ============================================================================ TOML
def toml_text(header: Sequence[str], sections: Sequence[Tuple[Sequence[str], dict]]) -> str:
    """A TOML document: ``header`` as its leading comment block, then each section's comment
    lines and its tables as tomli-w writes them (a blank line between sections)."""
    import tomli_w
    parts = []
    if header:
        parts.append("".join(("# " + h).rstrip() + "\n" for h in header))
    for comments, data in sections:
        parts.append("".join(f"# {c}\n" for c in comments) + tomli_w.dumps(data))
    return "\n".join(parts)


def _merged(sections: Sequence[Tuple[Sequence[str], dict]]) -> dict:
    """What the sections' text reads back as: tables merged, arrays of tables appended."""
    out: dict = {}

    def merge(into, data):
        for k, v in data.items():
            if isinstance(v, dict) and isinstance(into.get(k), dict):
                merge(into[k], v)
            elif isinstance(v, list) and v and all(isinstance(e, dict) for e in v) \
                    and isinstance(into.get(k), list):
                into[k].extend(v)
            else:
                into[k] = v

    for _, data in sections:
        merge(out, {k: (list(v) if isinstance(v, list) else dict(v) if isinstance(v, dict)
                        else v) for k, v in data.items()})
    return out


def write_toml(path, header: Sequence[str], sections: Sequence[Tuple[Sequence[str], dict]]
               ) -> Path:
    """:func:`toml_text` to ``path`` (through a temporary file), checked to read back as the
    sections' data."""
    path = Path(path)
    text = toml_text(header, sections)
    if tomllib.loads(text) != _merged(sections):
        raise RuntimeError(f"{path}: the TOML written would not read back as its data")
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)
    return path


# ============================================================================ figures
def render(fn: Callable, specs: List[dict], executor=None, progress: bool | None = None,
           desc: str = "figures") -> Dict[object, str]:
    """Render each figure spec with ``fn(spec, shared)`` (returns the file name) on the
    executor of the batch (in this process without one); ``{spec["key"]: name}``."""
    from cosim.core import progress as _progress
    from cosim.studies.executors import InlineExecutor
    bar = _progress.bar(len(specs), desc, progress)
    names: Dict[int, str] = {}
    ex = executor if executor is not None else InlineExecutor()
    try:
        for idx, name in ex.map(fn, specs, None):
            names[idx] = name
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return {spec["key"]: names[i] for i, spec in enumerate(specs)}


def replace_block(path, begin: str, end: str, body: str) -> bool:
    """Replace what lies between the lines ``begin`` and ``end`` of the file at ``path`` by
    ``body`` (the markers kept); False, the file untouched, when it lacks them."""
    path = Path(path)
    text = path.read_text()
    a, b = text.find(begin), text.find(end)
    if a < 0 or b < a:
        return False
    path.write_text(text[:a] + begin + "\n" + body.rstrip("\n") + "\n" + text[b:])
    return True


def markdown_table(text: str, first_header: str) -> str:
    """The Markdown table of ``text`` whose header row starts with ``first_header``
    (through its last row), or "" when there is none."""
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if line.startswith(first_header):
            j = i
            while j < len(lines) and lines[j].startswith("|"):
                j += 1
            return "\n".join(lines[i:j]) + "\n"
    return ""
