/*
 * fmi_trace.c - an FMI 2.0 co-simulation shim that records every call an importing tool makes.
 *
 * Built by interop/fmitrace.py as binaries/linux64/<modelIdentifier>.so of a copy of an FMU;
 * the FMU's own library is renamed <modelIdentifier>.real.so next to it. Every fmi2 function
 * is forwarded to the real library; the call, its arguments and (for getters) the returned
 * values are appended to $FMI_TRACE_DIR/<instanceName>.trace, one line per call:
 *
 *   fmi2SetReal 19,20 = 1.5,-2 -> fmi2OK
 *   fmi2DoStep 0.001 0.001 1 -> fmi2OK
 *
 * Reals are printed with %.17g (round-trip exact). Without FMI_TRACE_DIR nothing is written.
 * The traces show, per instance, what a master calls, in which order and with which values:
 * interop/README.md compares libcosim's with our master's.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

typedef struct {
    fmi2Component real;
    FILE *f;
} Traced;

static void *real_lib = NULL;
static const char *ST[] = {"fmi2OK", "fmi2Warning", "fmi2Discard", "fmi2Error", "fmi2Fatal",
                           "fmi2Pending"};
#define SNAME(s) ((unsigned)(s) <= 5 ? ST[s] : "status?")

static void *real(const char *name)
{
    if (real_lib == NULL) {
        Dl_info info;
        char path[PATH_MAX];
        if (!dladdr((void *)&real, &info) || info.dli_fname == NULL) return NULL;
        snprintf(path, sizeof path, "%s", info.dli_fname);
        char *dot = strrchr(path, '.');           /* .../X.so -> .../X.real.so */
        if (dot == NULL) return NULL;
        snprintf(dot, sizeof path - (size_t)(dot - path), ".real.so");
        real_lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
        if (real_lib == NULL) {
            fprintf(stderr, "fmi_trace: cannot load %s: %s\n", path, dlerror());
            return NULL;
        }
    }
    return dlsym(real_lib, name);
}

#define FWD(type, name) static type *p_##name = NULL; \
    if (p_##name == NULL) p_##name = (type *)real(#name)

static void vrs_out(FILE *f, const fmi2ValueReference vr[], size_t n)
{
    for (size_t i = 0; i < n; i++) fprintf(f, i ? ",%u" : "%u", (unsigned)vr[i]);
}

#define T(c) ((Traced *)(c))
#define LOG(c, ...) do { if (T(c)->f) { fprintf(T(c)->f, __VA_ARGS__); } } while (0)
#define END(c, s) do { if (T(c)->f) { fprintf(T(c)->f, " -> %s\n", SNAME(s)); fflush(T(c)->f); } } while (0)

/* ------------------------------------------------------------------ common functions */
const char *fmi2GetTypesPlatform(void)
{
    FWD(fmi2GetTypesPlatformTYPE, fmi2GetTypesPlatform);
    return p_fmi2GetTypesPlatform ? p_fmi2GetTypesPlatform() : "default";
}

const char *fmi2GetVersion(void)
{
    FWD(fmi2GetVersionTYPE, fmi2GetVersion);
    return p_fmi2GetVersion ? p_fmi2GetVersion() : "2.0";
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                              fmi2String resources, const fmi2CallbackFunctions *cb,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    FWD(fmi2InstantiateTYPE, fmi2Instantiate);
    if (p_fmi2Instantiate == NULL) return NULL;
    fmi2Component c = p_fmi2Instantiate(name, type, guid, resources, cb, visible, loggingOn);
    if (c == NULL) return NULL;
    Traced *t = calloc(1, sizeof *t);
    t->real = c;
    const char *dir = getenv("FMI_TRACE_DIR");
    if (dir != NULL && *dir) {
        char path[PATH_MAX];
        snprintf(path, sizeof path, "%s/%s.trace", dir, name);
        t->f = fopen(path, "w");
    }
    if (t->f) {
        fprintf(t->f, "fmi2Instantiate %s type=%d visible=%d loggingOn=%d\n", name, (int)type,
                (int)visible, (int)loggingOn);
        fflush(t->f);
    }
    return t;
}

void fmi2FreeInstance(fmi2Component c)
{
    FWD(fmi2FreeInstanceTYPE, fmi2FreeInstance);
    if (c == NULL) return;
    p_fmi2FreeInstance(T(c)->real);
    if (T(c)->f) { fprintf(T(c)->f, "fmi2FreeInstance\n"); fclose(T(c)->f); }
    free(c);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[])
{
    FWD(fmi2SetDebugLoggingTYPE, fmi2SetDebugLogging);
    fmi2Status s = p_fmi2SetDebugLogging(T(c)->real, on, n, cat);
    LOG(c, "fmi2SetDebugLogging %d", (int)on); END(c, s);
    return s;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDef, fmi2Real tol,
                               fmi2Real start, fmi2Boolean stopDef, fmi2Real stop)
{
    FWD(fmi2SetupExperimentTYPE, fmi2SetupExperiment);
    fmi2Status s = p_fmi2SetupExperiment(T(c)->real, tolDef, tol, start, stopDef, stop);
    if (T(c)->f) {
        fprintf(T(c)->f, "fmi2SetupExperiment");
        if (tolDef) fprintf(T(c)->f, " tolerance=%.17g", tol);
        else fprintf(T(c)->f, " tolerance=(none)");
        fprintf(T(c)->f, " start=%.17g", start);
        if (stopDef) fprintf(T(c)->f, " stop=%.17g", stop);
        else fprintf(T(c)->f, " stop=(none)");
    }
    END(c, s);
    return s;
}

#define SIMPLE(NAME)                                                  \
    fmi2Status NAME(fmi2Component c)                                  \
    {                                                                 \
        FWD(NAME##TYPE, NAME);                                        \
        fmi2Status s = p_##NAME(T(c)->real);                          \
        LOG(c, #NAME); END(c, s);                                     \
        return s;                                                     \
    }
SIMPLE(fmi2EnterInitializationMode)
SIMPLE(fmi2ExitInitializationMode)
SIMPLE(fmi2Terminate)
SIMPLE(fmi2Reset)
SIMPLE(fmi2CancelStep)

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[])
{
    FWD(fmi2GetRealTYPE, fmi2GetReal);
    fmi2Status s = p_fmi2GetReal(T(c)->real, vr, n, v);
    if (T(c)->f) {
        fprintf(T(c)->f, "fmi2GetReal ");
        vrs_out(T(c)->f, vr, n);
        fprintf(T(c)->f, " = ");
        for (size_t i = 0; i < n; i++) fprintf(T(c)->f, i ? ",%.17g" : "%.17g", v[i]);
    }
    END(c, s);
    return s;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       const fmi2Real v[])
{
    FWD(fmi2SetRealTYPE, fmi2SetReal);
    if (T(c)->f) {
        fprintf(T(c)->f, "fmi2SetReal ");
        vrs_out(T(c)->f, vr, n);
        fprintf(T(c)->f, " = ");
        for (size_t i = 0; i < n; i++) fprintf(T(c)->f, i ? ",%.17g" : "%.17g", v[i]);
    }
    fmi2Status s = p_fmi2SetReal(T(c)->real, vr, n, v);
    END(c, s);
    return s;
}

#define INTLIKE(GET, SET, CTYPE)                                                          \
    fmi2Status GET(fmi2Component c, const fmi2ValueReference vr[], size_t n, CTYPE v[])   \
    {                                                                                     \
        FWD(GET##TYPE, GET);                                                              \
        fmi2Status s = p_##GET(T(c)->real, vr, n, v);                                     \
        if (T(c)->f) {                                                                    \
            fprintf(T(c)->f, #GET " ");                                                   \
            vrs_out(T(c)->f, vr, n);                                                      \
            fprintf(T(c)->f, " = ");                                                      \
            for (size_t i = 0; i < n; i++) fprintf(T(c)->f, i ? ",%d" : "%d", (int)v[i]); \
        }                                                                                 \
        END(c, s);                                                                        \
        return s;                                                                         \
    }                                                                                     \
    fmi2Status SET(fmi2Component c, const fmi2ValueReference vr[], size_t n,              \
                   const CTYPE v[])                                                       \
    {                                                                                     \
        FWD(SET##TYPE, SET);                                                              \
        if (T(c)->f) {                                                                    \
            fprintf(T(c)->f, #SET " ");                                                   \
            vrs_out(T(c)->f, vr, n);                                                      \
            fprintf(T(c)->f, " = ");                                                      \
            for (size_t i = 0; i < n; i++) fprintf(T(c)->f, i ? ",%d" : "%d", (int)v[i]); \
        }                                                                                 \
        fmi2Status s = p_##SET(T(c)->real, vr, n, v);                                     \
        END(c, s);                                                                        \
        return s;                                                                         \
    }
INTLIKE(fmi2GetInteger, fmi2SetInteger, fmi2Integer)
INTLIKE(fmi2GetBoolean, fmi2SetBoolean, fmi2Boolean)

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[])
{
    FWD(fmi2GetStringTYPE, fmi2GetString);
    fmi2Status s = p_fmi2GetString(T(c)->real, vr, n, v);
    if (T(c)->f) {
        fprintf(T(c)->f, "fmi2GetString ");
        vrs_out(T(c)->f, vr, n);
        fprintf(T(c)->f, " = ");
        for (size_t i = 0; i < n; i++) fprintf(T(c)->f, i ? ",\"%s\"" : "\"%s\"", v[i]);
    }
    END(c, s);
    return s;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         const fmi2String v[])
{
    FWD(fmi2SetStringTYPE, fmi2SetString);
    if (T(c)->f) {
        fprintf(T(c)->f, "fmi2SetString ");
        vrs_out(T(c)->f, vr, n);
        fprintf(T(c)->f, " = ");
        for (size_t i = 0; i < n; i++) fprintf(T(c)->f, i ? ",\"%s\"" : "\"%s\"", v[i]);
    }
    fmi2Status s = p_fmi2SetString(T(c)->real, vr, n, v);
    END(c, s);
    return s;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    FWD(fmi2GetFMUstateTYPE, fmi2GetFMUstate);
    fmi2Status s = p_fmi2GetFMUstate(T(c)->real, state);
    LOG(c, "fmi2GetFMUstate"); END(c, s);
    return s;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state)
{
    FWD(fmi2SetFMUstateTYPE, fmi2SetFMUstate);
    fmi2Status s = p_fmi2SetFMUstate(T(c)->real, state);
    LOG(c, "fmi2SetFMUstate"); END(c, s);
    return s;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    FWD(fmi2FreeFMUstateTYPE, fmi2FreeFMUstate);
    fmi2Status s = p_fmi2FreeFMUstate(T(c)->real, state);
    LOG(c, "fmi2FreeFMUstate"); END(c, s);
    return s;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size)
{
    FWD(fmi2SerializedFMUstateSizeTYPE, fmi2SerializedFMUstateSize);
    fmi2Status s = p_fmi2SerializedFMUstateSize(T(c)->real, state, size);
    LOG(c, "fmi2SerializedFMUstateSize"); END(c, s);
    return s;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[],
                                 size_t size)
{
    FWD(fmi2SerializeFMUstateTYPE, fmi2SerializeFMUstate);
    fmi2Status s = p_fmi2SerializeFMUstate(T(c)->real, state, bytes, size);
    LOG(c, "fmi2SerializeFMUstate"); END(c, s);
    return s;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size,
                                   fmi2FMUstate *state)
{
    FWD(fmi2DeSerializeFMUstateTYPE, fmi2DeSerializeFMUstate);
    fmi2Status s = p_fmi2DeSerializeFMUstate(T(c)->real, bytes, size, state);
    LOG(c, "fmi2DeSerializeFMUstate"); END(c, s);
    return s;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz,
                                        const fmi2Real dz[], fmi2Real dv[])
{
    FWD(fmi2GetDirectionalDerivativeTYPE, fmi2GetDirectionalDerivative);
    fmi2Status s = p_fmi2GetDirectionalDerivative(T(c)->real, u, nu, z, nz, dz, dv);
    LOG(c, "fmi2GetDirectionalDerivative"); END(c, s);
    return s;
}

/* ------------------------------------------------------------------ co-simulation functions */
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real v[])
{
    FWD(fmi2SetRealInputDerivativesTYPE, fmi2SetRealInputDerivatives);
    fmi2Status s = p_fmi2SetRealInputDerivatives(T(c)->real, vr, n, order, v);
    LOG(c, "fmi2SetRealInputDerivatives"); END(c, s);
    return s;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t n, const fmi2Integer order[], fmi2Real v[])
{
    FWD(fmi2GetRealOutputDerivativesTYPE, fmi2GetRealOutputDerivatives);
    fmi2Status s = p_fmi2GetRealOutputDerivatives(T(c)->real, vr, n, order, v);
    LOG(c, "fmi2GetRealOutputDerivatives"); END(c, s);
    return s;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior)
{
    FWD(fmi2DoStepTYPE, fmi2DoStep);
    fmi2Status s = p_fmi2DoStep(T(c)->real, t, h, noSetPrior);
    LOG(c, "fmi2DoStep %.17g %.17g %d", t, h, (int)noSetPrior); END(c, s);
    return s;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v)
{
    FWD(fmi2GetStatusTYPE, fmi2GetStatus);
    fmi2Status s = p_fmi2GetStatus(T(c)->real, k, v);
    LOG(c, "fmi2GetStatus"); END(c, s);
    return s;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v)
{
    FWD(fmi2GetRealStatusTYPE, fmi2GetRealStatus);
    fmi2Status s = p_fmi2GetRealStatus(T(c)->real, k, v);
    LOG(c, "fmi2GetRealStatus"); END(c, s);
    return s;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v)
{
    FWD(fmi2GetIntegerStatusTYPE, fmi2GetIntegerStatus);
    fmi2Status s = p_fmi2GetIntegerStatus(T(c)->real, k, v);
    LOG(c, "fmi2GetIntegerStatus"); END(c, s);
    return s;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v)
{
    FWD(fmi2GetBooleanStatusTYPE, fmi2GetBooleanStatus);
    fmi2Status s = p_fmi2GetBooleanStatus(T(c)->real, k, v);
    LOG(c, "fmi2GetBooleanStatus"); END(c, s);
    return s;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v)
{
    FWD(fmi2GetStringStatusTYPE, fmi2GetStringStatus);
    fmi2Status s = p_fmi2GetStringStatus(T(c)->real, k, v);
    LOG(c, "fmi2GetStringStatus"); END(c, s);
    return s;
}
