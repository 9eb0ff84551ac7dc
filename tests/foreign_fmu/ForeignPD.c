/*
 * ForeignPD: a controller-contract FMU written in plain C, with no code from this project's
 * FMUs, to show that the master runs a foreign controller. FMI 2.0 co-simulation.
 *
 * The law is the conventional PD of docs/MODEL.md section 2 with the PI inner loop, per joint:
 *   D   = (THM - THM_prev) / h_prev   (0 at the first point)
 *   T_u = Kp THM + Kd D,  T_i = T_u - TL,  v = Kp2 T_i + z,  U = clip(v, -U_max, U_max)
 *   z  += h Ki2 T_i at doStep, skipped while U is at a limit and T_i pushes further,
 *         then clipped to +-U_max (conditional integration).
 * Evaluated in the same order of operations as controller_fmu/fuzzypd_model.py with
 * fuzzy = false and T_f = 0, so the two give the same numbers. Timing of a digital
 * controller, as FuzzyPDController: doStep samples the inputs, evaluates the law and commits;
 * U is output from the next communication point on (0 V before the first step).
 *
 * Value references: 0-3 inputs shoulder.THM, elbow.THM, shoulder.TL, elbow.TL; 4-5 outputs
 * shoulder.U, elbow.U; 6-13 parameters {shoulder, elbow}.{Kp_star, Kd_star, Kp2, Ki2}; 14 U_max.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"

#define NV 15
typedef struct {
    double v[NV];
    double z[2], thm_prev[2], h_prev;
    int failed;
    fmi2CallbackFunctions cb;
    char name[64];
} PD;

static double clip(double x, double m) { return x > m ? m : (x < -m ? -m : x); }

static void evaluate(PD *c, int j, double *U, double *T_i, double *v_out)
{
    const double *p = c->v + 6 + 4 * j;               /* Kp, Kd, Kp2, Ki2 */
    double THM = c->v[j], TL = c->v[2 + j];
    double D = c->h_prev > 0.0 ? (0.0 * 0.0 + (THM - c->thm_prev[j])) / (0.0 + c->h_prev) : 0.0;
    double Kp1 = p[0] + 0.0, Kd1 = p[1] + 0.0;
    double T_u = Kp1 * THM + Kd1 * D;
    double ti = T_u - TL;
    double v = p[2] * ti + c->z[j];
    *U = clip(v, c->v[14]);
    *T_i = ti;
    *v_out = v;
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) { return fmi2OK; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String res,
                              const fmi2CallbackFunctions *cb, fmi2Boolean vis, fmi2Boolean log)
{
    PD *c = calloc(1, sizeof(PD));
    if (!c) return NULL;
    c->cb = *cb;
    strncpy(c->name, name ? name : "", sizeof c->name - 1);
    const double start[NV] = {0, 0, 0, 0, 0, 0, 30, 0.1, 0.2, 20, 10, 0.05, 0.2, 20, 48};
    memcpy(c->v, start, sizeof start);
    return c;
}
void fmi2FreeInstance(fmi2Component c) { free(c); }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real t0, fmi2Boolean sd, fmi2Real t1) { return fmi2OK; }
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2Terminate(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c)
{
    PD *p = c; fmi2CallbackFunctions cb = p->cb; char n[64]; memcpy(n, p->name, 64);
    fmi2Component fresh = fmi2Instantiate(n, fmi2CoSimulation, "", "", &cb, 0, 0);
    memcpy(p, fresh, sizeof(PD)); free(fresh); return fmi2OK;
}
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[])
{
    PD *p = c;
    for (size_t i = 0; i < n; ++i) { if (vr[i] >= NV) return fmi2Error; value[i] = p->v[vr[i]]; }
    return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[])
{
    PD *p = c;
    for (size_t i = 0; i < n; ++i) { if (vr[i] >= NV || (vr[i] >= 4 && vr[i] < 6)) return fmi2Error; p->v[vr[i]] = value[i]; }
    return fmi2OK;
}
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noset)
{
    PD *p = c;
    if (p->failed) return fmi2Error;
    for (int i = 0; i < 4; ++i)
        if (!isfinite(p->v[i])) {
            p->failed = 1;
            p->cb.logger(p->cb.componentEnvironment, p->name, fmi2Error, "logStatusError",
                         "ForeignPD: a non-finite input");
            return fmi2Error;
        }
    for (int j = 0; j < 2; ++j) {
        double U, ti, v, m = p->v[14];
        evaluate(p, j, &U, &ti, &v);
        p->v[4 + j] = U;                              /* output from the next point on */
        double inc = h * p->v[6 + 4 * j + 3] * ti;
        if ((v >= m && inc > 0.0) || (v <= -m && inc < 0.0)) inc = 0.0;
        p->z[j] = clip(p->z[j] + inc, m);
        p->thm_prev[j] = p->v[j];
    }
    p->h_prev = h;
    return fmi2OK;
}
/* everything else: not supported */
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) { return n ? fmi2Error : fmi2OK; }
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) { return n ? fmi2Error : fmi2OK; }
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) { return n ? fmi2Error : fmi2OK; }
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) { return n ? fmi2Error : fmi2OK; }
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) { return n ? fmi2Error : fmi2OK; }
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) { return n ? fmi2Error : fmi2OK; }
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { return fmi2Error; }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { return fmi2Error; }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { return fmi2Error; }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) { return fmi2Error; }
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) { return fmi2Error; }
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) { return fmi2Error; }
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu, const fmi2ValueReference z[], size_t nz, const fmi2Real dz[], fmi2Real du[]) { return fmi2Error; }
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[], const fmi2Real v[]) { return fmi2Error; }
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[], fmi2Real v[]) { return fmi2Error; }
fmi2Status fmi2CancelStep(fmi2Component c) { return fmi2Error; }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *v) { return fmi2Error; }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *v) { return fmi2Error; }
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *v) { return fmi2Error; }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *v) { return fmi2Error; }
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *v) { return fmi2Error; }
