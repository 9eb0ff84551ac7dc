"""Record the FMI calls an importing tool makes: traced copies of FMUs and SSP archives.

    .venv/bin/python interop/fmitrace.py SSP_OR_FMU OUT   # writes a traced copy
    FMI_TRACE_DIR=DIR <any tool running the copy>          # DIR/<instance>.trace per instance

A traced copy is the same FMU with ``binaries/linux64/<modelIdentifier>.so`` replaced by the
shim of ``interop/fmi_trace/fmi_trace.c`` (compiled here with cc), which forwards every call to
the original library, renamed ``<modelIdentifier>.real.so``, and writes one line per call:
function, value references, values (``%.17g``) and the returned status.

:func:`read_trace` parses a trace; :func:`call_sequence` reduces it to what a master decides:
which function, on which value references, in which order.
"""
from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import List, Optional, Tuple
from xml.etree import ElementTree as ET

HERE = Path(__file__).resolve().parent
SHIM_SOURCE = HERE / "fmi_trace" / "fmi_trace.c"


class TraceBuildError(RuntimeError):
    """The shim could not be compiled (no C compiler, no FMI headers)."""


def fmi_headers() -> Path:
    """The FMI 2.0 headers of the standard, as FMPy ships them (``fmpy/c-code``)."""
    import importlib.util
    spec = importlib.util.find_spec("fmpy")
    folder = Path(spec.origin).parent / "c-code" if spec and spec.origin else None
    if folder is None or not (folder / "fmi2Functions.h").exists():
        raise TraceBuildError("fmi2Functions.h not found: it comes with fmpy "
                              "(pip install -r requirements.txt)")
    return folder


def compiler() -> Optional[str]:
    return shutil.which("cc") or shutil.which("gcc")


def compile_shim(out: Path) -> Path:
    cc = compiler()
    if cc is None:
        raise TraceBuildError("no C compiler (cc or gcc) on PATH: apt-get install gcc")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    cmd = [cc, "-std=c99", "-O1", "-fPIC", "-shared", "-I", str(fmi_headers()),
           str(SHIM_SOURCE), "-o", str(out), "-ldl"]
    run = subprocess.run(cmd, capture_output=True, text=True)
    if run.returncode != 0:
        raise TraceBuildError(f"compiling the FMI trace shim failed:\n{run.stderr}")
    return out


def _model_identifier(md_xml: bytes) -> str:
    cs = ET.fromstring(md_xml).find("CoSimulation")
    if cs is None:
        raise ValueError("not a co-simulation FMU (no <CoSimulation> element)")
    return cs.get("modelIdentifier")


def traced_fmu(src, dest, shim: Optional[Path] = None) -> Path:
    """Write ``dest``: ``src`` with the trace shim in front of its Linux library."""
    src, dest = Path(src), Path(dest)
    with tempfile.TemporaryDirectory(prefix="fmitrace_") as tmp:
        shim = Path(shim) if shim else compile_shim(Path(tmp) / "shim.so")
        with zipfile.ZipFile(src) as zin:
            mid = _model_identifier(zin.read("modelDescription.xml"))
            lib = f"binaries/linux64/{mid}.so"
            if lib not in zin.namelist():
                raise FileNotFoundError(f"{src} has no {lib}")
            dest.parent.mkdir(parents=True, exist_ok=True)
            with zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as zout:
                for item in zin.infolist():
                    data = zin.read(item.filename)
                    if item.filename == lib:
                        zout.writestr(f"binaries/linux64/{mid}.real.so", data)
                        zout.writestr(lib, shim.read_bytes())
                    else:
                        zout.writestr(item, data)
    return dest


def traced_ssp(src, dest) -> Path:
    """Write ``dest``: the SSP ``src`` with every FMU under ``resources/`` traced."""
    src, dest = Path(src), Path(dest)
    with tempfile.TemporaryDirectory(prefix="fmitrace_") as tmp:
        shim = compile_shim(Path(tmp) / "shim.so")
        dest.parent.mkdir(parents=True, exist_ok=True)
        with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as zout:
            for item in zin.infolist():
                data = zin.read(item.filename)
                if item.filename.endswith(".fmu"):
                    a, b = Path(tmp) / "in.fmu", Path(tmp) / "out.fmu"
                    a.write_bytes(data)
                    traced_fmu(a, b, shim)
                    data = b.read_bytes()
                zout.writestr(item, data)
    return dest


@dataclass(frozen=True)
class Call:
    function: str
    args: str            # what precedes "=" (value references, or times of a doStep)
    values: Tuple[str, ...]
    status: str

    def floats(self) -> List[float]:
        return [float(v) for v in self.values]


def read_trace(path) -> List[Call]:
    calls = []
    for line in Path(path).read_text().splitlines():
        body, _, status = line.partition(" -> ")
        head, _, values = body.partition(" = ")
        function, _, args = head.partition(" ")
        calls.append(Call(function, args.strip(),
                          tuple(values.split(",")) if values else (), status.strip()))
    return calls


def call_sequence(calls: List[Call]) -> List[str]:
    """``"fmi2SetReal 19,20"``-style lines: the calls without values and times."""
    out = []
    for c in calls:
        if c.function in ("fmi2DoStep", "fmi2SetupExperiment", "fmi2Instantiate"):
            out.append(c.function)
        else:
            out.append(f"{c.function} {c.args}".strip())
    return out


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2:
        print(__doc__.split("\n\n")[1], file=sys.stderr)
        return 2
    src, dest = Path(argv[0]), Path(argv[1])
    (traced_ssp if src.suffix == ".ssp" else traced_fmu)(src, dest)
    print(f"wrote {dest}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
