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

/* A function whose trace line is its name: forwarded with ARGS, logged, its status after it. */
#define FORWARD(NAME, PARAMS, ARGS)                                   \
    fmi2Status NAME PARAMS                                            \
    {                                                                 \
        FWD(NAME##TYPE, NAME);                                        \
        fmi2Status s = p_##NAME ARGS;                                 \
        LOG(c, #NAME); END(c, s);                                     \
        return s;                                                     \
    }
#define SIMPLE(NAME) FORWARD(NAME, (fmi2Component c), (T(c)->real))
SIMPLE(fmi2EnterInitializationMode)
SIMPLE(fmi2ExitInitializationMode)
SIMPLE(fmi2Terminate)
SIMPLE(fmi2Reset)
SIMPLE(fmi2CancelStep)

/* "NAME vr,vr = v,v": the values FMT-formatted, each as VALUE(v[i]) (a getter's after the call,
 * a setter's before it) */
#define VALUES_OUT(c, NAME, FMT, VALUE)                                                   \
    do {                                                                                  \
        if (T(c)->f) {                                                                    \
            fprintf(T(c)->f, #NAME " ");                                                  \
            vrs_out(T(c)->f, vr, n);                                                      \
            fprintf(T(c)->f, " = ");                                                      \
            for (size_t i = 0; i < n; i++)                                                \
                fprintf(T(c)->f, i ? "," FMT : FMT, VALUE(v[i]));                          \
        }                                                                                 \
    } while (0)
#define GETSET(GET, SET, CTYPE, FMT, VALUE)                                               \
    fmi2Status GET(fmi2Component c, const fmi2ValueReference vr[], size_t n, CTYPE v[])   \
    {                                                                                     \
        FWD(GET##TYPE, GET);                                                              \
        fmi2Status s = p_##GET(T(c)->real, vr, n, v);                                     \
        VALUES_OUT(c, GET, FMT, VALUE);                                                   \
        END(c, s);                                                                        \
        return s;                                                                         \
    }                                                                                     \
    fmi2Status SET(fmi2Component c, const fmi2ValueReference vr[], size_t n,              \
                   const CTYPE v[])                                                       \
    {                                                                                     \
        FWD(SET##TYPE, SET);                                                              \
        VALUES_OUT(c, SET, FMT, VALUE);                                                   \
        fmi2Status s = p_##SET(T(c)->real, vr, n, v);                                     \
        END(c, s);                                                                        \
        return s;                                                                         \
    }
#define AS_IS(x) (x)
#define AS_INT(x) ((int)(x))
GETSET(fmi2GetReal, fmi2SetReal, fmi2Real, "%.17g", AS_IS)
GETSET(fmi2GetInteger, fmi2SetInteger, fmi2Integer, "%d", AS_INT)
GETSET(fmi2GetBoolean, fmi2SetBoolean, fmi2Boolean, "%d", AS_INT)
GETSET(fmi2GetString, fmi2SetString, fmi2String, "\"%s\"", AS_IS)

FORWARD(fmi2GetFMUstate, (fmi2Component c, fmi2FMUstate *state),
        (T(c)->real, state))

FORWARD(fmi2SetFMUstate, (fmi2Component c, fmi2FMUstate state),
        (T(c)->real, state))

FORWARD(fmi2FreeFMUstate, (fmi2Component c, fmi2FMUstate *state),
        (T(c)->real, state))

FORWARD(fmi2SerializedFMUstateSize, (fmi2Component c, fmi2FMUstate state, size_t *size),
        (T(c)->real, state, size))

FORWARD(fmi2SerializeFMUstate,
        (fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[], size_t size),
        (T(c)->real, state, bytes, size))

FORWARD(fmi2DeSerializeFMUstate,
        (fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate *state),
        (T(c)->real, bytes, size, state))

FORWARD(fmi2GetDirectionalDerivative,
        (fmi2Component c, const fmi2ValueReference u[], size_t nu,
         const fmi2ValueReference z[], size_t nz, const fmi2Real dz[], fmi2Real dv[]),
        (T(c)->real, u, nu, z, nz, dz, dv))

/* ------------------------------------------------------------------ co-simulation functions */
FORWARD(fmi2SetRealInputDerivatives,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer order[],
         const fmi2Real v[]),
        (T(c)->real, vr, n, order, v))

FORWARD(fmi2GetRealOutputDerivatives,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer order[],
         fmi2Real v[]),
        (T(c)->real, vr, n, order, v))

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior)
{
    FWD(fmi2DoStepTYPE, fmi2DoStep);
    fmi2Status s = p_fmi2DoStep(T(c)->real, t, h, noSetPrior);
    LOG(c, "fmi2DoStep %.17g %.17g %d", t, h, (int)noSetPrior); END(c, s);
    return s;
}

#define STATUS(NAME, VTYPE) \
    FORWARD(NAME, (fmi2Component c, const fmi2StatusKind k, VTYPE *v), (T(c)->real, k, v))
STATUS(fmi2GetStatus, fmi2Status)
STATUS(fmi2GetRealStatus, fmi2Real)
STATUS(fmi2GetIntegerStatus, fmi2Integer)
STATUS(fmi2GetBooleanStatus, fmi2Boolean)
STATUS(fmi2GetStringStatus, fmi2String)
