/*
 * loop_host.c - a fixed-step FMI 2.0 co-simulation master for a system of FMUs, in plain C
 * (no Python in the host: run it as `env -i PATH=/usr/bin:/bin loop_host ...`).
 *
 *   loop_host [--start T] [--stop T] [--step H] ARGS...
 *
 *   --fmu NAME DIR MODEL_IDENTIFIER GUID   an instance (unzipped FMU folder); system order
 *   --out NAME VR[,VR...]                  Real outputs of NAME read by "get NAME" (printed)
 *   --connect SRC VR DST VR                SRC's output VR feeds DST's input VR
 *   --set NAME VR=VALUE                    fmi2SetReal before fmi2EnterInitializationMode
 *   --op get:NAME | --op set:DST:SRC       the exchange, in order (Gauss-Seidel: a topological
 *                                          order of reads and sets, as cosim/core/master.py makes)
 *
 * The life cycle of cosim/core/master.py: instantiate and fmi2SetupExperiment(start, stop) every
 * instance, the --set values, fmi2EnterInitializationMode on every instance, one exchange,
 * fmi2ExitInitializationMode on every instance; then for k = 0..N (t_k = start + k*step):
 * the exchange, the row printed, fmi2DoStep(t_k, step) on every instance (not after the last
 * row); fmi2Terminate and fmi2FreeInstance. Rows: "time,NAME.VR,..." then one per point.
 *
 * Exit status: 0 done; 1 an FMI call failed (named, with its status; the instances are
 * freed); 2 bad arguments; 3 a library could not be loaded.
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

#define MAX_FMUS 8
#define MAX_VARS 64
#define MAX_CONN 64
#define MAX_OPS 32

typedef struct {
    const char *name, *dir, *id, *guid;
    fmi2Component c;
    fmi2InstantiateTYPE *instantiate;
    fmi2SetupExperimentTYPE *setup;
    fmi2EnterInitializationModeTYPE *enter;
    fmi2ExitInitializationModeTYPE *exit_init;
    fmi2SetRealTYPE *set_real;
    fmi2GetRealTYPE *get_real;
    fmi2DoStepTYPE *do_step;
    fmi2TerminateTYPE *terminate;
    fmi2FreeInstanceTYPE *free_instance;
    fmi2ValueReference out_vr[MAX_VARS];
    fmi2Real out[MAX_VARS];
    int n_out;
    fmi2ValueReference set_vr[MAX_VARS];
    fmi2Real set_val[MAX_VARS];
    int n_set;
} Fmu;

typedef struct { int src, src_idx, dst; fmi2ValueReference dst_vr; } Conn;
typedef struct { int kind, a, b; } Op;     /* kind 0: get a; 1: set a from b */

static Fmu F[MAX_FMUS];
static int n_fmus;
static Conn C[MAX_CONN];
static int n_conn;
static Op O[MAX_OPS];
static int n_ops;

static int find(const char *name)
{
    for (int i = 0; i < n_fmus; i++)
        if (!strcmp(F[i].name, name)) return i;
    fprintf(stderr, "loop_host: no --fmu named %s\n", name);
    exit(2);
}

static void usage(void)
{
    fprintf(stderr, "usage: loop_host [--start T] [--stop T] [--step H] --fmu NAME DIR ID GUID "
                    "... --out NAME VRS ... --connect SRC VR DST VR ... --op get:NAME|set:DST:SRC "
                    "... [--set NAME VR=VALUE]\n");
    exit(2);
}

static void *load(void *lib, const char *name)
{
    void *f = dlsym(lib, name);
    if (f == NULL) {
        fprintf(stderr, "loop_host: the FMU does not export %s\n", name);
        exit(3);
    }
    return f;
}

static void free_all(void)
{
    for (int i = 0; i < n_fmus; i++)
        if (F[i].c != NULL) {
            F[i].free_instance(F[i].c);
            F[i].c = NULL;
        }
    fprintf(stderr, "loop_host: every instance freed\n");
}

#define CHECK(call, name, who)                                                        \
    do {                                                                              \
        fmi2Status s_ = (call);                                                       \
        if (s_ > fmi2Warning) {                                                       \
            fprintf(stderr, "loop_host: %s of %s returned %s\n", name, who,            \
                    (unsigned)s_ <= 5 ? STATUS[s_] : "an unknown status");            \
            free_all();                                                               \
            return 1;                                                                 \
        }                                                                             \
    } while (0)

static int exchange(void)
{
    for (int k = 0; k < n_ops; k++) {
        Fmu *a = &F[O[k].a];
        if (O[k].kind == 0) {
            CHECK(a->get_real(a->c, a->out_vr, (size_t)a->n_out, a->out), "fmi2GetReal", a->name);
            continue;
        }
        fmi2ValueReference vr[MAX_CONN];
        fmi2Real val[MAX_CONN];
        size_t n = 0;
        for (int j = 0; j < n_conn; j++)
            if (C[j].dst == O[k].a && C[j].src == O[k].b) {
                vr[n] = C[j].dst_vr;
                val[n++] = F[C[j].src].out[C[j].src_idx];
            }
        if (n > 0) CHECK(a->set_real(a->c, vr, n, val), "fmi2SetReal", a->name);
    }
    return 0;
}

int main(int argc, char **argv)
{
    double start = 0.0, stop = 1.0, step = 1e-3;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        int left = argc - i - 1;
        if (!strcmp(a, "--start") && left >= 1) start = atof(argv[++i]);
        else if (!strcmp(a, "--stop") && left >= 1) stop = atof(argv[++i]);
        else if (!strcmp(a, "--step") && left >= 1) step = atof(argv[++i]);
        else if (!strcmp(a, "--fmu") && left >= 4 && n_fmus < MAX_FMUS) {
            Fmu *f = &F[n_fmus++];
            f->name = argv[++i]; f->dir = argv[++i]; f->id = argv[++i]; f->guid = argv[++i];
        } else if (!strcmp(a, "--out") && left >= 2) {
            Fmu *f = &F[find(argv[++i])];
            for (char *t = strtok(argv[++i], ","); t; t = strtok(NULL, ","))
                if (f->n_out < MAX_VARS) f->out_vr[f->n_out++] = (fmi2ValueReference)strtoul(t, NULL, 10);
        } else if (!strcmp(a, "--connect") && left >= 4 && n_conn < MAX_CONN) {
            int src = find(argv[++i]);
            fmi2ValueReference svr = (fmi2ValueReference)strtoul(argv[++i], NULL, 10);
            int dst = find(argv[++i]);
            fmi2ValueReference dvr = (fmi2ValueReference)strtoul(argv[++i], NULL, 10);
            int idx = -1;
            for (int j = 0; j < F[src].n_out; j++)
                if (F[src].out_vr[j] == svr) idx = j;
            if (idx < 0) { fprintf(stderr, "loop_host: give --out %s before --connect\n", F[src].name); return 2; }
            C[n_conn++] = (Conn){src, idx, dst, dvr};
        } else if (!strcmp(a, "--set") && left >= 2) {
            Fmu *f = &F[find(argv[++i])];
            char *eq = strchr(argv[++i], '=');
            if (eq == NULL || f->n_set == MAX_VARS) usage();
            *eq = '\0';
            f->set_vr[f->n_set] = (fmi2ValueReference)strtoul(argv[i], NULL, 10);
            f->set_val[f->n_set++] = strtod(eq + 1, NULL);
        } else if (!strcmp(a, "--op") && left >= 1 && n_ops < MAX_OPS) {
            char *spec = argv[++i];
            if (!strncmp(spec, "get:", 4)) O[n_ops++] = (Op){0, find(spec + 4), -1};
            else if (!strncmp(spec, "set:", 4) && strchr(spec + 4, ':')) {
                char *colon = strchr(spec + 4, ':');
                *colon = '\0';
                O[n_ops++] = (Op){1, find(spec + 4), find(colon + 1)};
            } else usage();
        } else usage();
    }
    if (n_fmus == 0 || n_ops == 0 || !(step > 0.0) || !(stop >= start)) usage();

    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    for (int i = 0; i < n_fmus; i++) {
        Fmu *f = &F[i];
        char path[PATH_MAX + 64], res[PATH_MAX + 64], absdir[PATH_MAX];
        if (realpath(f->dir, absdir) == NULL) { fprintf(stderr, "loop_host: no folder %s\n", f->dir); return 2; }
        snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", absdir, f->id);
        snprintf(res, sizeof res, "file://%s/resources", absdir);
        void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
        if (lib == NULL) { fprintf(stderr, "loop_host: cannot load %s: %s\n", path, dlerror()); return 3; }
        f->instantiate = (fmi2InstantiateTYPE *)load(lib, "fmi2Instantiate");
        f->setup = (fmi2SetupExperimentTYPE *)load(lib, "fmi2SetupExperiment");
        f->enter = (fmi2EnterInitializationModeTYPE *)load(lib, "fmi2EnterInitializationMode");
        f->exit_init = (fmi2ExitInitializationModeTYPE *)load(lib, "fmi2ExitInitializationMode");
        f->set_real = (fmi2SetRealTYPE *)load(lib, "fmi2SetReal");
        f->get_real = (fmi2GetRealTYPE *)load(lib, "fmi2GetReal");
        f->do_step = (fmi2DoStepTYPE *)load(lib, "fmi2DoStep");
        f->terminate = (fmi2TerminateTYPE *)load(lib, "fmi2Terminate");
        f->free_instance = (fmi2FreeInstanceTYPE *)load(lib, "fmi2FreeInstance");
        f->c = f->instantiate(f->name, fmi2CoSimulation, f->guid, res, &callbacks, fmi2False,
                              fmi2True);
        if (f->c == NULL) {
            fprintf(stderr, "loop_host: fmi2Instantiate of %s returned NULL\n", f->name);
            free_all();
            return 1;
        }
        CHECK(f->setup(f->c, fmi2False, 0.0, start, fmi2True, stop), "fmi2SetupExperiment", f->name);
        if (f->n_set > 0)
            CHECK(f->set_real(f->c, f->set_vr, (size_t)f->n_set, f->set_val), "fmi2SetReal", f->name);
    }
    for (int i = 0; i < n_fmus; i++)
        CHECK(F[i].enter(F[i].c), "fmi2EnterInitializationMode", F[i].name);
    if (exchange() != 0) return 1;
    for (int i = 0; i < n_fmus; i++)
        CHECK(F[i].exit_init(F[i].c), "fmi2ExitInitializationMode", F[i].name);

    printf("time");
    for (int i = 0; i < n_fmus; i++)
        for (int j = 0; j < F[i].n_out; j++) printf(",%s.%u", F[i].name, (unsigned)F[i].out_vr[j]);
    printf("\n");
    long n_steps = (long)((stop - start) / step + 0.5);
    for (long k = 0; k <= n_steps; k++) {
        double t = start + (double)k * step;
        if (exchange() != 0) return 1;
        printf("%.17g", t);
        for (int i = 0; i < n_fmus; i++)
            for (int j = 0; j < F[i].n_out; j++) printf(",%.17g", F[i].out[j]);
        printf("\n");
        if (k < n_steps)
            for (int i = 0; i < n_fmus; i++)
                CHECK(F[i].do_step(F[i].c, t, step, fmi2True), "fmi2DoStep", F[i].name);
    }
    for (int i = 0; i < n_fmus; i++) CHECK(F[i].terminate(F[i].c), "fmi2Terminate", F[i].name);
    free_all();
    fflush(stdout);
    return 0;
}
