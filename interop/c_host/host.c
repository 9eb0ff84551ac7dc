/*
 * host.c - a minimal FMI 2.0 co-simulation host in plain C (no Python, no FMPy).
 *
 *   host [options] UNZIPPED_FMU_DIR MODEL_IDENTIFIER GUID
 *
 *   --preload LIB        dlopen(LIB, RTLD_NOW | RTLD_GLOBAL) before the FMU's library
 *                        (a raw pythonfmu FMU needs libpython's symbols in the global scope;
 *                        ours locate libpython themselves: interop/README.md section 4)
 *   --start T --stop T --step H      experiment (default 0, 1, 0.001 s)
 *   --set VR=VALUE       fmi2SetReal before fmi2EnterInitializationMode (repeatable):
 *                        parameters and input values, inputs are then held constant
 *   --out VR[,VR...]     Real value references to print (required)
 *   --instance NAME      instance name (default "host")
 *
 * Prints CSV to stdout: "time,<vr>,<vr>..." then one row per communication point
 * t_k = start + k*step, k = 0..N, from fmi2GetReal before each fmi2DoStep (row 0 after
 * fmi2ExitInitializationMode). The FMU's log goes to stderr.
 *
 * Life cycle: dlopen(binaries/linux64/<MODEL_IDENTIFIER>.so) -> fmi2Instantiate(CoSimulation,
 * resources as a file:// URI) -> fmi2SetupExperiment -> fmi2SetReal(--set) ->
 * fmi2EnterInitializationMode -> fmi2ExitInitializationMode -> {fmi2GetReal, fmi2DoStep}* ->
 * fmi2Terminate -> fmi2FreeInstance -> dlclose.
 *
 * Exit status: 0 done; 1 an FMI call failed (the function and status are printed, then the
 * instance is freed);
 * 2 bad arguments; 3 the FMU's library could not be loaded (dlerror is printed).
 *
 * Build: cc -std=c99 -O2 -I <dir of fmi2Functions.h> host.c -o host -ldl
 * (FMPy ships the standard's headers in fmpy/c-code/.)
 */
#define _XOPEN_SOURCE 700
#include <dlfcn.h>
#include <limits.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "host_log.h"

#define MAX_VARS 256

static void *load(void *lib, const char *name)
{
    void *f = dlsym(lib, name);
    if (f == NULL) {
        fprintf(stderr, "host: the FMU does not export %s: %s\n", name, dlerror());
        exit(3);
    }
    return f;
}

/* A failed call ends the run: the status is printed, the instance freed (fmi2FreeInstance
 * is allowed after fmi2Error, and our FMUs make it safe after anything), exit status 1. */
#define CHECK(call, name)                                                            \
    do {                                                                             \
        fmi2Status s_ = (call);                                                      \
        if (s_ > fmi2Warning) {                                                      \
            fprintf(stderr, "host: %s returned %s\n", name,                          \
                    (unsigned)s_ <= 5 ? STATUS[s_] : "an unknown status");           \
            free_instance(c);                                                        \
            fprintf(stderr, "host: instance freed\n");                               \
            return 1;                                                                \
        }                                                                            \
    } while (0)

static int parse_vrs(char *text, fmi2ValueReference *vrs)
{
    int n = 0;
    for (char *tok = strtok(text, ","); tok != NULL; tok = strtok(NULL, ",")) {
        char *end;
        unsigned long v = strtoul(tok, &end, 10);
        if (*end != '\0' || n == MAX_VARS) return -1;
        vrs[n++] = (fmi2ValueReference)v;
    }
    return n;
}

static void usage(void)
{
    fprintf(stderr, "usage: host [--preload LIB] [--start T] [--stop T] [--step H] "
                    "[--set VR=VALUE ...] [--instance NAME] --out VR[,VR...] "
                    "UNZIPPED_FMU_DIR MODEL_IDENTIFIER GUID\n");
}

int main(int argc, char **argv)
{
    const char *preload = NULL, *instance = "host";
    double start = 0.0, stop = 1.0, step = 1e-3;
    fmi2ValueReference set_vr[MAX_VARS], out_vr[MAX_VARS];
    fmi2Real set_val[MAX_VARS];
    int n_set = 0, n_out = 0;
    const char *pos[3];
    int n_pos = 0;

    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        int has_value = i + 1 < argc;
        if (!strcmp(a, "--preload") && has_value) preload = argv[++i];
        else if (!strcmp(a, "--start") && has_value) start = atof(argv[++i]);
        else if (!strcmp(a, "--stop") && has_value) stop = atof(argv[++i]);
        else if (!strcmp(a, "--step") && has_value) step = atof(argv[++i]);
        else if (!strcmp(a, "--instance") && has_value) instance = argv[++i];
        else if (!strcmp(a, "--out") && has_value) {
            n_out = parse_vrs(argv[++i], out_vr);
            if (n_out <= 0) { usage(); return 2; }
        } else if (!strcmp(a, "--set") && has_value) {
            char *eq = strchr(argv[++i], '=');
            if (eq == NULL || n_set == MAX_VARS) { usage(); return 2; }
            *eq = '\0';
            set_vr[n_set] = (fmi2ValueReference)strtoul(argv[i], NULL, 10);
            set_val[n_set++] = strtod(eq + 1, NULL);
        } else if (a[0] == '-' && a[1] == '-') { usage(); return 2; }
        else if (n_pos < 3) pos[n_pos++] = a;
        else { usage(); return 2; }
    }
    if (n_pos != 3 || n_out == 0 || !(step > 0.0) || !(stop >= start)) { usage(); return 2; }
    const char *dir = pos[0], *model_identifier = pos[1], *guid = pos[2];

    if (preload != NULL && dlopen(preload, RTLD_NOW | RTLD_GLOBAL) == NULL) {
        fprintf(stderr, "host: cannot preload %s: %s\n", preload, dlerror());
        return 3;
    }
    char absdir[PATH_MAX], path[PATH_MAX + 64], resources[PATH_MAX + 64];
    if (realpath(dir, absdir) == NULL) {
        fprintf(stderr, "host: no such folder %s\n", dir);
        return 2;
    }
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", absdir, model_identifier);
    snprintf(resources, sizeof resources, "file://%s/resources", absdir);
    /* RTLD_NOW: an unresolved symbol (libpython's, when it was not preloaded) fails here,
     * with dlerror naming it, instead of at the first call. */
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (lib == NULL) {
        fprintf(stderr, "host: cannot load %s: %s\n", path, dlerror());
        return 3;
    }

    fmi2InstantiateTYPE *instantiate = (fmi2InstantiateTYPE *)load(lib, "fmi2Instantiate");
    fmi2SetupExperimentTYPE *setup = (fmi2SetupExperimentTYPE *)load(lib, "fmi2SetupExperiment");
    fmi2EnterInitializationModeTYPE *enter =
        (fmi2EnterInitializationModeTYPE *)load(lib, "fmi2EnterInitializationMode");
    fmi2ExitInitializationModeTYPE *exit_init =
        (fmi2ExitInitializationModeTYPE *)load(lib, "fmi2ExitInitializationMode");
    fmi2SetRealTYPE *set_real = (fmi2SetRealTYPE *)load(lib, "fmi2SetReal");
    fmi2GetRealTYPE *get_real = (fmi2GetRealTYPE *)load(lib, "fmi2GetReal");
    fmi2DoStepTYPE *do_step = (fmi2DoStepTYPE *)load(lib, "fmi2DoStep");
    fmi2TerminateTYPE *terminate = (fmi2TerminateTYPE *)load(lib, "fmi2Terminate");
    fmi2FreeInstanceTYPE *free_instance = (fmi2FreeInstanceTYPE *)load(lib, "fmi2FreeInstance");
    fmi2GetVersionTYPE *get_version = (fmi2GetVersionTYPE *)load(lib, "fmi2GetVersion");

    if (strcmp(get_version(), "2.0") != 0) {
        fprintf(stderr, "host: the FMU implements FMI %s, not 2.0\n", get_version());
        return 3;
    }
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c = NULL;
    c = instantiate(instance, fmi2CoSimulation, guid, resources, &callbacks,
                                  fmi2False, fmi2True);
    if (c == NULL) {
        fprintf(stderr, "host: fmi2Instantiate returned NULL\n");
        return 1;
    }
    CHECK(setup(c, fmi2False, 0.0, start, fmi2True, stop), "fmi2SetupExperiment");
    if (n_set > 0) CHECK(set_real(c, set_vr, (size_t)n_set, set_val), "fmi2SetReal");
    CHECK(enter(c), "fmi2EnterInitializationMode");
    CHECK(exit_init(c), "fmi2ExitInitializationMode");

    printf("time");
    for (int j = 0; j < n_out; j++) printf(",%u", (unsigned)out_vr[j]);
    printf("\n");
    long n_steps = (long)((stop - start) / step + 0.5);
    fmi2Real values[MAX_VARS];
    for (long k = 0; k <= n_steps; k++) {
        double t = start + (double)k * step;        /* communication point from the step count */
        CHECK(get_real(c, out_vr, (size_t)n_out, values), "fmi2GetReal");
        printf("%.17g", t);
        for (int j = 0; j < n_out; j++) printf(",%.17g", values[j]);
        printf("\n");
        if (k < n_steps) CHECK(do_step(c, t, step, fmi2True), "fmi2DoStep");
    }
    CHECK(terminate(c), "fmi2Terminate");
    free_instance(c);
    fflush(stdout);
    /* dlclose is not called: pythonfmu's interpreter thread may still be finishing. */
    return 0;
}
