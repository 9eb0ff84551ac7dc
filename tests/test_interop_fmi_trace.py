"""The trace shim (interop/fmi_trace/fmi_trace.c) on its own: compiled in front of a small fake
FMU library written here and called through ctypes; each call's trace line to the letter, and
the values and statuses forwarded unchanged."""
import ctypes
import subprocess

import pytest

from interop import fmitrace

#: the "real" FMU: getters return values made from the value references, each function its
#: own status (so that a status is seen to be forwarded, not made up)
FAKE = r"""
#include <stddef.h>
#include "fmi2Functions.h"
static int dummy;
fmi2Component fmi2Instantiate(fmi2String n, fmi2Type t, fmi2String g, fmi2String r,
                              const fmi2CallbackFunctions *cb, fmi2Boolean v, fmi2Boolean l)
{ return &dummy; }
void fmi2FreeInstance(fmi2Component c) {}
fmi2Status fmi2Reset(fmi2Component c) { return fmi2Warning; }
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean p)
{ return fmi2Discard; }
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[])
{ for (size_t i = 0; i < n; i++) v[i] = vr[i] + 0.1; return fmi2OK; }
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       const fmi2Real v[]) { return fmi2Error; }
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          fmi2Integer v[])
{ for (size_t i = 0; i < n; i++) v[i] = -(fmi2Integer)vr[i]; return fmi2OK; }
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          fmi2Boolean v[])
{ for (size_t i = 0; i < n; i++) v[i] = (fmi2Boolean)(vr[i] % 2); return fmi2OK; }
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         const fmi2String v[]) { return fmi2OK; }
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         fmi2String v[])
{ for (size_t i = 0; i < n; i++) v[i] = vr[i] ? "b" : "a"; return fmi2OK; }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v)
{ *v = 2.5; return fmi2OK; }
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { *s = &dummy; return fmi2OK; }
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n)
{ return fmi2Fatal; }
"""


@pytest.fixture(scope="module")
def shim(tmp_path_factory):
    """The shim as ``lib/fake.so`` in front of ``lib/fake.real.so``, loaded; its trace folder."""
    cc = fmitrace.compiler()
    if cc is None:
        pytest.skip("no C compiler (cc or gcc) on PATH: apt-get install gcc")
    lib = tmp_path_factory.mktemp("lib")
    (lib / "fake.c").write_text(FAKE)
    headers = str(fmitrace.fmi_headers())
    for src, out in ((lib / "fake.c", lib / "fake.real.so"),
                     (fmitrace.SHIM_SOURCE, lib / "fake.so")):
        subprocess.run([cc, "-std=c99", "-O1", "-fPIC", "-shared", "-I", headers, str(src),
                        "-o", str(out), "-ldl"], check=True, capture_output=True)
    return ctypes.CDLL(str(lib / "fake.so"))


def test_every_call_is_one_trace_line_and_is_forwarded_unchanged(shim, tmp_path, monkeypatch):
    monkeypatch.setenv("FMI_TRACE_DIR", str(tmp_path))
    shim.fmi2Instantiate.restype = ctypes.c_void_p
    c = ctypes.c_void_p(shim.fmi2Instantiate(b"inst", 1, b"guid", b"", None, 0, 1))
    vr = (ctypes.c_uint * 2)(3, 4)
    reals, ints, bools = (ctypes.c_double * 2)(), (ctypes.c_int * 2)(), (ctypes.c_int * 2)()
    strings = (ctypes.c_char_p * 2)()
    shim.fmi2DoStep.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
    statuses = [
        shim.fmi2SetReal(c, vr, ctypes.c_size_t(2), (ctypes.c_double * 2)(1.5, -2.0)),
        shim.fmi2GetReal(c, vr, ctypes.c_size_t(2), reals),
        shim.fmi2GetInteger(c, vr, ctypes.c_size_t(2), ints),
        shim.fmi2GetBoolean(c, vr, ctypes.c_size_t(2), bools),
        shim.fmi2SetString(c, vr, ctypes.c_size_t(2), (ctypes.c_char_p * 2)(b"x", b"y z")),
        shim.fmi2GetString(c, (ctypes.c_uint * 2)(0, 1), ctypes.c_size_t(2), strings),
        shim.fmi2GetRealStatus(c, 2, ctypes.byref(ctypes.c_double())),
        shim.fmi2GetFMUstate(c, ctypes.byref(ctypes.c_void_p())),
        shim.fmi2SerializeFMUstate(c, None, None, ctypes.c_size_t(0)),
        shim.fmi2DoStep(c, 0.001, 0.001, 1),
        shim.fmi2Reset(c),
    ]
    shim.fmi2FreeInstance(c)
    assert statuses == [3, 0, 0, 0, 0, 0, 0, 0, 4, 2, 1]
    assert list(reals) == [3.1, 4.1] and list(ints) == [-3, -4] and list(bools) == [1, 0]
    assert list(strings) == [b"a", b"b"]
    assert (tmp_path / "inst.trace").read_text().splitlines() == [
        "fmi2Instantiate inst type=1 visible=0 loggingOn=1",
        "fmi2SetReal 3,4 = 1.5,-2 -> fmi2Error",
        "fmi2GetReal 3,4 = 3.1000000000000001,4.0999999999999996 -> fmi2OK",
        "fmi2GetInteger 3,4 = -3,-4 -> fmi2OK",
        "fmi2GetBoolean 3,4 = 1,0 -> fmi2OK",
        'fmi2SetString 3,4 = "x","y z" -> fmi2OK',
        'fmi2GetString 0,1 = "a","b" -> fmi2OK',
        "fmi2GetRealStatus -> fmi2OK",
        "fmi2GetFMUstate -> fmi2OK",
        "fmi2SerializeFMUstate -> fmi2Fatal",
        "fmi2DoStep 0.001 0.001 1 -> fmi2Discard",
        "fmi2Reset -> fmi2Warning",
        "fmi2FreeInstance",
    ]
