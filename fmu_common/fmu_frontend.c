/*
 * fmu_frontend.c - the FMI 2.0 co-simulation library of our pythonfmu FMUs
 * (binaries/linux64/<modelIdentifier>.so), in front of pythonfmu 0.7's own wrapper.
 *
 * Built per FMU by fmu_common/fmu_frontend.py (make fmus) with a generated fmu_frontend_config.h:
 * the FMU's GUID, its variables (value reference, type, causality, variability, initial) from
 * the modelDescription.xml it ships, its log categories, and where the build machine's Python
 * is. pythonfmu's wrapper is shipped next to this library as binaries/linux64/pythonfmu-export.so.
 *
 * What it does (interop/README.md section 4 has the why):
 *
 * 1. Python.  A host that already runs CPython (FMPy, libcosimpy) provides the C API in the
 *    global symbol scope: it is used as it is, and no second interpreter is started. A host
 *    without it (a C or C++ tool): at the first fmi2Instantiate libpython is dlopened with
 *    RTLD_GLOBAL (EXO_FMU_LIBPYTHON, else the build machine's LIBDIR/LDLIBRARY, else its soname
 *    through the loader's search path), initialized with the build machine's base prefix as
 *    home (EXO_FMU_PYTHONHOME overrides) and the environment ignored, the build's
 *    site-packages added (EXO_FMU_PYTHONPATH, colon-separated, overrides), and the GIL released.
 *    That interpreter lives until the process ends; it is never finalized.
 *    Then pythonfmu's wrapper is dlopened (RTLD_LOCAL) and every FMI call is forwarded to it.
 *
 * 2. Truthful statuses.  The wrapper is given our own logger; the highest status the slave
 *    logs during a call becomes the call's status when it is higher than what the wrapper
 *    returned (pythonfmu returns fmi2OK from a call whose slave logged an fmi2Error, and
 *    fmi2Discard for a refused step). A Python exception escaping the slave (pythonfmu:
 *    fmi2Fatal, after releasing the slave's Python objects) becomes fmi2Error with the
 *    exception's text; the instance is then "broken": every call but fmi2FreeInstance is
 *    refused, and fmi2FreeInstance does not hand it back to the wrapper (which would release
 *    the same Python objects a second time).
 *
 * 3. The FMI 2.0 state machine and the arguments, checked for every call before anything
 *    reaches Python: calls not allowed in the instance's state, NULL or freed instances, value
 *    references that are not variables of the right type (any magnitude), sets of outputs,
 *    constants, fixed parameters after initialization, a wrong GUID, a doStep whose
 *    communication point is not the FMU's time or whose step is not > 0. Each is fmi2Error with
 *    a logged message naming the call and the reason; a refused call has no effect, the
 *    instance keeps its state. Errors are always passed to the host's logger; other
 *    messages only when logging is on (fmi2Instantiate / fmi2SetDebugLogging, categories).
 *
 * 4. Exit.  pythonfmu's wrapper keeps its interpreter handle in a static std::shared_ptr that
 *    the process's exit handlers destroy, and then its __attribute__((destructor)) assigns
 *    nullptr to the destroyed object (a second release of freed memory: "corrupted
 *    double-linked list" at exit). An exit handler registered here after the wrapper is loaded
 *    runs before the wrapper's static destructor and empties the pointer first (the wrapper's
 *    finalizePythonInterpreter), so both later steps find nothing to release. This library
 *    is linked -z nodelete: dlclose never unloads it (nor, therefore, the wrapper).
 *
 * 5. Fast path for the hot value calls.  When initialization ends, a slave on the project's
 *    slave base (fmu_common/slave_base.py) calls exo_frontend_attach with itself and a mask of
 *    the Real inputs and outputs whose value is the slave's ``_v[vr]`` (no getter or setter of
 *    its own). From then on, after the checks of 3, fmi2GetReal of such variables reads
 *    ``_v`` through the Python C API (no Python code runs, pythonfmu's wrapper is not
 *    entered) unless the slave's ``_stale`` is set (its outputs need ``_update_outputs``:
 *    then the wrapper, or the slave's compiled outputs below),
 *    and fmi2SetReal of such inputs in stepComplete writes ``_v`` and, for a ``feedthrough``
 *    slave, sets ``_stale``: what SlaveBase.get_real/set_real do, to the bit. Anything else
 *    (other variables, a stale slave, an unexpected value) goes through the wrapper as
 *    before. fmi2DoStep: after a step through the wrapper that succeeded, the front-end asks
 *    the slave once for its compiled parts (``slave._fast_step()``: the core's C functions,
 *    its array, where inputs, step size, outputs and a give-up flag go; the controller and
 *    the plant have them) and from then on takes the step itself, inputs from ``_v`` into
 *    the array, the core's function, outputs back into ``_v``, while the slave still holds
 *    that core and has nothing pending (``_failed`` None, no ``_params_changed``); a step the
 *    core gives up (fmu_fastpath.h: the array is restored first) goes through the wrapper,
 *    where Python takes it as before. A stale slave's outputs are computed by its core's
 *    outputs function (the plant's) in place of ``_update_outputs``; fmi2GetInteger of the
 *    Integer outputs the slave names (the controller's saturation counts) is read from the
 *    array. The slave is a borrowed reference, valid while the wrapper holds it: detached at
 *    fmi2Reset and fmi2FreeInstance, never used once the instance is broken. A slave that
 *    does not attach (other FMUs, EXO_FMU_FASTPATH=0 in the environment) is served by the
 *    wrapper only.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <float.h>
#include <limits.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>
#include <wchar.h>

#include "fmi2Functions.h"
#include "fmu_frontend_config.h"

/* ------------------------------------------------------------------ states */
enum {
    S_INSTANTIATED = 1 << 0,
    S_INIT = 1 << 1,
    S_STEP_COMPLETE = 1 << 2,
    S_STEP_FAILED = 1 << 3,
    S_TERMINATED = 1 << 4,
    S_ERROR = 1 << 5,
};
#define S_ANY (S_INSTANTIATED | S_INIT | S_STEP_COMPLETE | S_STEP_FAILED | S_TERMINATED | S_ERROR)
#define S_GET (S_INIT | S_STEP_COMPLETE | S_STEP_FAILED | S_TERMINATED | S_ERROR)
#define S_SET (S_INSTANTIATED | S_INIT | S_STEP_COMPLETE)
#define S_STATUS (S_STEP_COMPLETE | S_STEP_FAILED | S_TERMINATED)

static const char *state_name(int s)
{
    switch (s) {
    case S_INSTANTIATED: return "instantiated";
    case S_INIT: return "initializationMode";
    case S_STEP_COMPLETE: return "stepComplete";
    case S_STEP_FAILED: return "stepFailed";
    case S_TERMINATED: return "terminated";
    case S_ERROR: return "error";
    default: return "?";
    }
}

static const char *hint(const char *fn, int state)
{
    if (state == S_ERROR) return "after fmi2Error only fmi2Get*, fmi2Reset, the FMU-state "
                                 "functions and fmi2FreeInstance are allowed";
    if (!strcmp(fn, "fmi2DoStep") && (state == S_INSTANTIATED || state == S_INIT))
        return "call fmi2EnterInitializationMode and fmi2ExitInitializationMode first";
    if (!strcmp(fn, "fmi2DoStep") && state == S_STEP_FAILED)
        return "the last step failed: restore a state, reset or free the instance";
    if (!strncmp(fn, "fmi2Get", 7) && state == S_INSTANTIATED)
        return "values can be read from fmi2EnterInitializationMode on";
    return "see the FMI 2.0 co-simulation state machine";
}

#define MAGIC_ALIVE 0x45584f46u /* "EXOF" */

/* The slave's compiled step and outputs (5., fmu_common/fmu_fastpath.h). */
#define MAX_FAST 32
typedef struct {
    int (*fn)(double *);    /* NULL: no such part */
    void *requires, *sets, *time_attr;      /* borrowed from the contract */
    size_t in_at, out_at;
    long h_at, flag_at;     /* -1: none */
    int n_in, n_out;
    fmi2ValueReference in_vr[MAX_FAST], out_vr[MAX_FAST];
} Part;
typedef struct {
    void *contract;         /* slave._fast_step()'s tuple (a strong reference), NULL: none */
    double *ctx, *snapshot;
    size_t n_ctx;
    Part step, outputs;
    void *int_requires;
    int n_int, declined;
    fmi2ValueReference int_vr[MAX_FAST];
    size_t int_at[MAX_FAST];
} Step;
#define MAGIC_DEAD 0x44454144u  /* "DEAD" */

typedef struct Instance {
    uint32_t magic;
    int state;
    int broken;             /* the wrapper released the slave: only fmi2FreeInstance */
    int raised;             /* a Python exception escaped during the current call */
    int call_max;           /* highest status the slave logged during the current call */
    int logging_on;
    double time;            /* the FMU's time: start, then end of the last successful step */
    void *inner;            /* pythonfmu's component */
    char *name;
    fmi2CallbackFunctions host;      /* the host's callbacks (logger may be NULL) */
    fmi2CallbackFunctions to_wrapper; /* ours, given to the wrapper (it keeps the pointer) */
    char **categories;      /* NULL: every category */
    size_t n_categories;
    char exc[1024];         /* text of the exception that broke the instance */
    void *slave;            /* fast path (5.): the attached slave (borrowed), NULL: none */
    Step step;              /* and its compiled step (fmu_fastpath.h) */
    int feedthrough;        /* a fast fmi2SetReal sets the slave's _stale */
    unsigned char fast[EXO_N_VR];   /* 1: a Real input, 2: a Real output served from _v */
} Instance;

/* ------------------------------------------------------------------ logging */
static void forward(Instance *in, fmi2Status status, fmi2String category, const char *text)
{
    if (in->host.logger == NULL) return;
    if (status < fmi2Error) {
        if (!in->logging_on) return;
        if (in->categories != NULL) {
            int found = 0;
            for (size_t i = 0; i < in->n_categories && !found; i++)
                found = category != NULL && !strcmp(in->categories[i], category);
            if (!found) return;
        }
    }
    /* The message is a printf format for the host: a '%' in the text is doubled. */
    size_t n = 0, len = strlen(text);
    for (const char *p = text; *p; p++) n += *p == '%';
    char *copy = NULL;
    if (n > 0 && (copy = malloc(len + n + 1)) != NULL) {
        char *q = copy;
        for (const char *p = text; *p; p++) {
            *q++ = *p;
            if (*p == '%') *q++ = '%';
        }
        *q = '\0';
        text = copy;
    } else if (n > 0) {
        text = "(a log message could not be copied: out of memory)";
    }
    in->host.logger(in->host.componentEnvironment, in->name, status,
                    category ? category : "", text);
    free(copy);
}

static void fe_log(Instance *in, fmi2Status status, const char *fmt, ...)
{
    char buf[2048];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    forward(in, status, status >= fmi2Error ? "logStatusError" : "logAll", buf);
}

/* The wrapper passes the slave's text as the format, with no arguments: it is read as text. */
static void wrapper_logger(fmi2ComponentEnvironment env, fmi2String instance_name,
                           fmi2Status status, fmi2String category, fmi2String message, ...)
{
    (void)instance_name;
    Instance *in = env;
    if (in == NULL || message == NULL) return;
    static const char fatal[] = "Fatal py exception encountered: ";
    if (status == fmi2Fatal && !strncmp(message, fatal, sizeof fatal - 1)) {
        in->raised = 1;             /* "[doStep] PyObject_CallMethod\nValueError('...')" */
        const char *text = message + sizeof fatal - 1, *nl = strchr(text, '\n');
        snprintf(in->exc, sizeof in->exc, "%s", nl != NULL && nl[1] ? nl + 1 : text);
        return;                 /* reported by the front-end once the call returns */
    }
    if ((int)status > in->call_max) in->call_max = status;
    forward(in, status, category, message);
}

/* Logging before an instance exists (fmi2Instantiate). */
static void early_log(const fmi2CallbackFunctions *f, fmi2String name, const char *fmt, ...)
{
    if (f == NULL || f->logger == NULL) return;
    Instance tmp;
    memset(&tmp, 0, sizeof tmp);
    tmp.host = *f;
    tmp.name = (char *)(name ? name : "");
    char buf[2048];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    forward(&tmp, fmi2Error, "logStatusError", buf);
}

/* ------------------------------------------------------------------ Python and the wrapper */
typedef struct {
    fmi2InstantiateTYPE *instantiate;
    fmi2FreeInstanceTYPE *free_instance;
    fmi2SetupExperimentTYPE *setup;
    fmi2EnterInitializationModeTYPE *enter;
    fmi2ExitInitializationModeTYPE *exit_init;
    fmi2TerminateTYPE *terminate;
    fmi2ResetTYPE *reset;
    fmi2GetRealTYPE *get_real;
    fmi2GetIntegerTYPE *get_integer;
    fmi2GetBooleanTYPE *get_boolean;
    fmi2GetStringTYPE *get_string;
    fmi2SetRealTYPE *set_real;
    fmi2SetIntegerTYPE *set_integer;
    fmi2SetBooleanTYPE *set_boolean;
    fmi2SetStringTYPE *set_string;
    fmi2GetFMUstateTYPE *get_state;
    fmi2SetFMUstateTYPE *set_state;
    fmi2FreeFMUstateTYPE *free_state;
    fmi2SerializedFMUstateSizeTYPE *state_size;
    fmi2SerializeFMUstateTYPE *serialize;
    fmi2DeSerializeFMUstateTYPE *deserialize;
    fmi2DoStepTYPE *do_step;
    fmi2GetRealStatusTYPE *get_real_status;
    void (*finalize)(void);
} Wrapper;

static Wrapper W;
static int g_ready = 0;
static char g_error[2048];
static pthread_mutex_t g_lock = PTHREAD_MUTEX_INITIALIZER;

static void *g_python;     /* where the CPython API is (dlsym handle) */

static void at_exit(void)
{
    /* Empty pythonfmu's static shared_ptr<PyState> before the exit handlers destroy it. */
    if (W.finalize != NULL) W.finalize();
}

static int file_exists(const char *path)
{
    struct stat st;
    return stat(path, &st) == 0;
}

static int fail(const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(g_error, sizeof g_error, fmt, ap);
    va_end(ap);
    return -1;
}

static void *sym(void *handle, const char *name)
{
    return dlsym(handle, name);
}

/* Function pointers to look up: where each goes, and its symbol. */
typedef struct { void **slot; const char *name; } Symbol;
#define SYMBOL(target, name) {(void **)&(target), name}

/* Looks up every symbol of the table in handle; the name of the first one missing, or NULL. */
static const char *lookup(void *handle, const Symbol *table, size_t n)
{
    for (size_t i = 0; i < n; i++)
        if ((*table[i].slot = dlsym(handle, table[i].name)) == NULL) return table[i].name;
    return NULL;
}

/* The folder of this library (binaries/linux64). */
static int own_folder(char *out, size_t size)
{
    Dl_info info;
    if (!dladdr((void *)&own_folder, &info) || info.dli_fname == NULL) return -1;
    char real[PATH_MAX];
    if (realpath(info.dli_fname, real) == NULL) snprintf(real, sizeof real, "%s", info.dli_fname);
    char *slash = strrchr(real, '/');
    if (slash == NULL) return -1;
    *slash = '\0';
    snprintf(out, size, "%s", real);
    return 0;
}

/* Python code that adds each folder of a colon-separated list with site.addsitedir; the
 * paths go in hexadecimal, so that no quote or backslash in them can break the code. */
static char *site_code(const char *dirs)
{
    size_t len = strlen(dirs);
    char *code = malloc(len * 2 + 256);
    if (code == NULL) return NULL;
    char *q = code + sprintf(code, "import site\nfor _p in bytes.fromhex('");
    for (const unsigned char *p = (const unsigned char *)dirs; *p; p++)
        q += sprintf(q, "%02x", *p);
    sprintf(q, "').decode('utf-8', 'surrogateescape').split(':'):\n"
               "    if _p: site.addsitedir(_p)\ndel _p\n");
    return code;
}

static int start_python(void)
{
    void *py = RTLD_DEFAULT;
    const char *source = "the host process";
    if (dlsym(RTLD_DEFAULT, "Py_IsInitialized") == NULL) {
        const char *env = getenv("EXO_FMU_LIBPYTHON");
        const char *tried[3] = {env && *env ? env : NULL, EXO_LIBPYTHON, EXO_LIBPYTHON_SONAME};
        char errors[1024] = "";
        py = NULL;
        for (int i = 0; i < 3 && py == NULL; i++) {
            if (tried[i] == NULL || !*tried[i]) continue;
            py = dlopen(tried[i], RTLD_NOW | RTLD_GLOBAL);
            if (py == NULL) {
                size_t used = strlen(errors);
                snprintf(errors + used, sizeof errors - used, "%s%s", used ? "; " : "",
                         dlerror());
            } else {
                source = tried[i];
            }
        }
        if (py == NULL)
            return fail("cannot load libpython " EXO_PYTHON_VERSION " (%s); this FMU runs on "
                        "CPython " EXO_PYTHON_VERSION " with a shared libpython: set "
                        "EXO_FMU_LIBPYTHON to its path", errors);
    }
    int (*is_initialized)(void) = (int (*)(void))sym(py, "Py_IsInitialized");
    const char *(*get_version)(void) = (const char *(*)(void))sym(py, "Py_GetVersion");
    if (is_initialized == NULL || get_version == NULL)
        return fail("%s does not provide the CPython API (Py_IsInitialized)", source);
    const char *version = get_version();
    size_t vlen = strlen(EXO_PYTHON_VERSION);
    if (strncmp(version, EXO_PYTHON_VERSION, vlen) != 0 || version[vlen] != '.')
        return fail("this FMU was built for CPython " EXO_PYTHON_VERSION " but %s runs CPython "
                    "%.20s; run it with CPython " EXO_PYTHON_VERSION " (EXO_FMU_LIBPYTHON)",
                    source, version);
    g_python = py;
    if (is_initialized()) return 0;

    /* Our own interpreter: home, environment ignored, no signal handlers, site-packages. */
    const char *home = getenv("EXO_FMU_PYTHONHOME");
    if (home == NULL || !*home) home = EXO_PYTHON_HOME;
    const char *path = getenv("EXO_FMU_PYTHONPATH");
    if (path == NULL || !*path) path = EXO_PYTHON_PATH;
    char probe[PATH_MAX + 64];
    snprintf(probe, sizeof probe, "%s/lib/python" EXO_PYTHON_VERSION "/os.py", home);
    if (!file_exists(probe))
        return fail("Python's standard library is not at %s/lib/python" EXO_PYTHON_VERSION
                    " (no os.py); set EXO_FMU_PYTHONHOME to the prefix of a CPython "
                    EXO_PYTHON_VERSION " installation", home);
    wchar_t *(*decode)(const char *, size_t *) =
        (wchar_t *(*)(const char *, size_t *))sym(py, "Py_DecodeLocale");
    void (*set_home)(const wchar_t *) = (void (*)(const wchar_t *))sym(py, "Py_SetPythonHome");
    void (*set_program)(const wchar_t *) =
        (void (*)(const wchar_t *))sym(py, "Py_SetProgramName");
    void (*initialize)(int) = (void (*)(int))sym(py, "Py_InitializeEx");
    int (*run)(const char *, void *) = (int (*)(const char *, void *))sym(py, "PyRun_SimpleStringFlags");
    void *(*save_thread)(void) = (void *(*)(void))sym(py, "PyEval_SaveThread");
    int *ignore_env = sym(py, "Py_IgnoreEnvironmentFlag");
    int *no_user_site = sym(py, "Py_NoUserSiteDirectory");
    if (!decode || !set_home || !set_program || !initialize || !run || !save_thread)
        return fail("%s lacks part of the CPython " EXO_PYTHON_VERSION " embedding API", source);
    if (ignore_env) *ignore_env = 1;
    if (no_user_site) *no_user_site = 1;
    static wchar_t *w_home, *w_program;    /* must outlive the interpreter */
    char program[PATH_MAX + 64];
    snprintf(program, sizeof program, "%s/bin/python" EXO_PYTHON_VERSION, home);
    w_home = decode(home, NULL);
    w_program = decode(program, NULL);
    if (w_home == NULL || w_program == NULL) return fail("cannot decode the path %s", home);
    set_home(w_home);
    set_program(w_program);
    initialize(0);
    char *code = site_code(path);
    int rc = code ? run(code, NULL) : -1;
    free(code);
    save_thread();           /* release the GIL: every call takes it (PyGILState_Ensure) */
    if (rc != 0) return fail("adding the site-packages %s to sys.path failed", path);
    return 0;
}

static int load_wrapper(void)
{
    char dir[PATH_MAX], path[PATH_MAX + 64];
    if (own_folder(dir, sizeof dir) != 0) return fail("cannot find the folder of this library");
    snprintf(path, sizeof path, "%s/" EXO_WRAPPER_FILE, dir);
    void *h = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (h == NULL) return fail("cannot load pythonfmu's library: %s", dlerror());
#define GET(field, name) SYMBOL(W.field, name)
    const Symbol table[] = {
        GET(instantiate, "fmi2Instantiate"), GET(free_instance, "fmi2FreeInstance"),
        GET(setup, "fmi2SetupExperiment"), GET(enter, "fmi2EnterInitializationMode"),
        GET(exit_init, "fmi2ExitInitializationMode"), GET(terminate, "fmi2Terminate"),
        GET(reset, "fmi2Reset"), GET(get_real, "fmi2GetReal"),
        GET(get_integer, "fmi2GetInteger"), GET(get_boolean, "fmi2GetBoolean"),
        GET(get_string, "fmi2GetString"), GET(set_real, "fmi2SetReal"),
        GET(set_integer, "fmi2SetInteger"), GET(set_boolean, "fmi2SetBoolean"),
        GET(set_string, "fmi2SetString"), GET(get_state, "fmi2GetFMUstate"),
        GET(set_state, "fmi2SetFMUstate"), GET(free_state, "fmi2FreeFMUstate"),
        GET(state_size, "fmi2SerializedFMUstateSize"), GET(serialize, "fmi2SerializeFMUstate"),
        GET(deserialize, "fmi2DeSerializeFMUstate"), GET(do_step, "fmi2DoStep"),
        GET(get_real_status, "fmi2GetRealStatus"), GET(finalize, "finalizePythonInterpreter"),
    };
#undef GET
    const char *missing = lookup(h, table, sizeof table / sizeof table[0]);
    if (missing != NULL)
        return fail("pythonfmu's library %s does not export %s", path, missing);
    atexit(at_exit);        /* after the wrapper's static constructors: runs before them */
    return 0;
}

static int ready(void)
{
    pthread_mutex_lock(&g_lock);
    if (!g_ready && start_python() == 0 && load_wrapper() == 0) g_ready = 1;
    int ok = g_ready;
    pthread_mutex_unlock(&g_lock);
    return ok;
}

/* ------------------------------------------------------------------ variables */
static const Var *variable(fmi2ValueReference vr)
{
    if (vr >= EXO_N_VR || VARS[vr].type == 0) return NULL;
    return &VARS[vr];
}

static const char *TYPE_NAME[] = {"?", "Real", "Integer", "Boolean", "String"};
static const char *CAUSALITY_NAME[] = {"?", "parameter", "calculatedParameter", "input",
                                       "output", "local", "independent"};
static const char *VARIABILITY_NAME[] = {"?", "constant", "fixed", "tunable", "discrete",
                                         "continuous"};

static int check_refs(Instance *in, const char *fn, int type, const fmi2ValueReference vr[],
                      size_t nvr, const void *values, int set)
{
    if (nvr > 0 && (vr == NULL || values == NULL)) {
        fe_log(in, fmi2Error, "%s: %s is NULL with nvr = %zu", fn,
               vr == NULL ? "the value reference array" : "the value array", nvr);
        return -1;
    }
    for (size_t i = 0; i < nvr; i++) {
        const Var *v = variable(vr[i]);
        if (v == NULL) {
            fe_log(in, fmi2Error, "%s: value reference %u is not a variable of this FMU "
                   "(model description: %s)", fn, (unsigned)vr[i], EXO_MODEL_IDENTIFIER);
            return -1;
        }
        if (v->type != type) {
            fe_log(in, fmi2Error, "%s: value reference %u is the %s variable '%s', not a %s",
                   fn, (unsigned)vr[i], TYPE_NAME[v->type], v->name, TYPE_NAME[type]);
            return -1;
        }
        if (!set) continue;
        const char *why = NULL;
        if (v->variability == V_CONSTANT)
            why = "is a constant";
        else if (v->causality != C_PARAMETER && v->causality != C_INPUT)
            why = v->causality == C_OUTPUT ? "is an output" : "cannot be set (its causality is "
                                                              "not parameter or input)";
        else if (in->state == S_STEP_COMPLETE && v->causality == C_PARAMETER &&
                 v->variability != V_TUNABLE)
            why = "is a fixed parameter: it can only be set before fmi2ExitInitializationMode";
        if (why != NULL) {
            fe_log(in, fmi2Error, "%s: variable '%s' (value reference %u, causality %s, "
                   "variability %s) %s; nothing was set", fn, v->name, (unsigned)vr[i],
                   CAUSALITY_NAME[v->causality], VARIABILITY_NAME[v->variability], why);
            return -1;
        }
        if (type == T_STRING && ((const fmi2String *)values)[i] == NULL) {
            fe_log(in, fmi2Error, "%s: the value for '%s' is a NULL string", fn, v->name);
            return -1;
        }
    }
    return 0;
}

/* ------------------------------------------------------------------ fast path (5.) */
#include "fmu_fastpath.h"

/* ------------------------------------------------------------------ call discipline */
static Instance *enter(fmi2Component c, const char *fn, int allowed)
{
    Instance *in = c;
    if (in == NULL || in->magic != MAGIC_ALIVE) return NULL;   /* nothing to log to */
    if (in->broken) {
        fe_log(in, fmi2Error, "%s: refused: the instance is broken since a Python exception "
               "escaped the slave (%s); only fmi2FreeInstance is possible", fn, in->exc);
        return NULL;
    }
    if (!(in->state & allowed)) {
        fe_log(in, fmi2Error, "%s: not allowed in state %s (%s)", fn, state_name(in->state),
               hint(fn, in->state));
        return NULL;
    }
    in->call_max = fmi2OK;
    in->raised = 0;
    return in;
}

/* The call's status: the wrapper's, raised to what the slave logged; an exception breaks. */
static fmi2Status finish(Instance *in, const char *fn, fmi2Status w)
{
    if (in->raised || w == fmi2Fatal) {
        in->broken = 1;
        in->state = S_ERROR;
        if (!in->raised) snprintf(in->exc, sizeof in->exc, "pythonfmu returned fmi2Fatal");
        fe_log(in, fmi2Error, "%s: the slave raised %s; the instance cannot continue (free "
               "it with fmi2FreeInstance)", fn, in->exc);
        return fmi2Error;
    }
    fmi2Status s = (int)w > in->call_max ? w : (fmi2Status)in->call_max;
    if (s >= fmi2Error) in->state = S_ERROR;
    return s;
}

#define ENTER(fn, mask)                                 \
    Instance *in = enter(c, fn, mask);                  \
    if (in == NULL) return fmi2Error;

/* ------------------------------------------------------------------ FMI 2.0 */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

static int resources_path(const char *uri, char *out, size_t size)
{
    if (uri == NULL || !*uri) {         /* not given: the FMU's own resources folder */
        char dir[PATH_MAX];
        if (own_folder(dir, sizeof dir) != 0) return -1;
        snprintf(out, size, "%s/../../resources", dir);
    } else {
        const char *p = uri;
        if (!strncmp(p, "file://localhost/", 17)) p += 16;
        else if (!strncmp(p, "file:///", 8)) p += 7;
        else if (!strncmp(p, "file:/", 6)) p += 5;
        else if (!strncmp(p, "file:", 5)) return -1;
        else if (strstr(p, "://") != NULL) return -1;     /* another scheme */
        size_t k = 0;
        for (; *p && k + 1 < size; p++) {                  /* percent-decoding */
            if (p[0] == '%' && p[1] && p[2]) {
                char hex[3] = {p[1], p[2], 0}, *end;
                long v = strtol(hex, &end, 16);
                if (*end == '\0') { out[k++] = (char)v; p += 2; continue; }
            }
            out[k++] = *p;
        }
        out[k] = '\0';
    }
    size_t len = strlen(out);
    while (len > 1 && out[len - 1] == '/') out[--len] = '\0';
    return 0;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    if (functions == NULL) return NULL;
    if (instanceName == NULL || !*instanceName) {
        early_log(functions, "", "fmi2Instantiate: instanceName is NULL or empty");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        early_log(functions, instanceName, "fmi2Instantiate: fmuType = %d: this FMU supports "
                  "co-simulation only (fmi2CoSimulation)", (int)fmuType);
        return NULL;
    }
    if (fmuGUID == NULL || strcmp(fmuGUID, EXO_GUID) != 0) {
        early_log(functions, instanceName, "fmi2Instantiate: GUID %s is not this FMU's (%s): "
                  "the model description used does not belong to this binary", fmuGUID ?
                  fmuGUID : "(NULL)", EXO_GUID);
        return NULL;
    }
    char res[PATH_MAX], probe[PATH_MAX + 32];
    if (resources_path(fmuResourceLocation, res, sizeof res) != 0) {
        early_log(functions, instanceName, "fmi2Instantiate: fmuResourceLocation %s is not a "
                  "file: URI", fmuResourceLocation);
        return NULL;
    }
    snprintf(probe, sizeof probe, "%s/slavemodule.txt", res);
    if (!file_exists(probe)) {
        early_log(functions, instanceName, "fmi2Instantiate: %s is not this FMU's resources "
                  "folder (no slavemodule.txt)", res);
        return NULL;
    }
    if (!ready()) {
        early_log(functions, instanceName, "fmi2Instantiate: %s", g_error);
        return NULL;
    }
    Instance *in = calloc(1, sizeof *in);
    if (in == NULL || (in->name = strdup(instanceName)) == NULL) {
        free(in);
        early_log(functions, instanceName, "fmi2Instantiate: out of memory");
        return NULL;
    }
    in->magic = MAGIC_ALIVE;
    in->host = *functions;
    in->logging_on = loggingOn != fmi2False;
    in->to_wrapper.logger = wrapper_logger;
    in->to_wrapper.allocateMemory = calloc;
    in->to_wrapper.freeMemory = free;
    in->to_wrapper.componentEnvironment = in;
    char uri[PATH_MAX + 16];
    snprintf(uri, sizeof uri, "file://%s", res);
    in->inner = W.instantiate(instanceName, fmi2CoSimulation, fmuGUID, uri, &in->to_wrapper,
                              visible, fmi2True);
    if (in->inner == NULL) {
        fe_log(in, fmi2Error, "fmi2Instantiate: the Python slave could not be created: %s",
               in->raised ? in->exc : "see the messages above");
        in->magic = MAGIC_DEAD;
        return NULL;         /* the record is kept: the wrapper may still hold its address */
    }
    in->state = S_INSTANTIATED;
    in->time = 0.0;
    return in;
}

void fmi2FreeInstance(fmi2Component c)
{
    Instance *in = c;
    if (in == NULL || in->magic != MAGIC_ALIVE) return;
    in->magic = MAGIC_DEAD;
    fast_detach(in);
    if (!in->broken) W.free_instance(in->inner);
    in->inner = NULL;
    for (size_t i = 0; i < in->n_categories; i++) free(in->categories[i]);
    free(in->categories);
    in->categories = NULL;
    in->n_categories = 0;
    /* The record itself (a few hundred bytes) is kept, marked freed, so that a later call
     * with this handle is refused instead of reading freed memory. */
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    ENTER("fmi2SetDebugLogging", S_ANY)
    if (nCategories > 0 && categories == NULL) {
        fe_log(in, fmi2Error, "fmi2SetDebugLogging: categories is NULL with nCategories = %zu",
               nCategories);
        return fmi2Error;
    }
    for (size_t i = 0; i < nCategories; i++) {
        int known = 0;
        for (size_t k = 0; categories[i] && k < EXO_N_CATEGORIES && !known; k++)
            known = !strcmp(categories[i], CATEGORIES[k]);
        if (!known) {
            fe_log(in, fmi2Error, "fmi2SetDebugLogging: unknown log category '%s' (this FMU "
                   "has %s)", categories[i] ? categories[i] : "(NULL)", EXO_CATEGORY_LIST);
            return fmi2Error;
        }
    }
    char **copy = NULL;
    if (nCategories > 0) {
        copy = calloc(nCategories, sizeof *copy);
        for (size_t i = 0; copy && i < nCategories; i++) copy[i] = strdup(categories[i]);
    }
    for (size_t i = 0; i < in->n_categories; i++) free(in->categories[i]);
    free(in->categories);
    in->categories = copy;
    in->n_categories = copy ? nCategories : 0;
    in->logging_on = loggingOn != fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    ENTER("fmi2SetupExperiment", S_INSTANTIATED)
    if (!isfinite(startTime) || (toleranceDefined && !(tolerance > 0.0 && isfinite(tolerance)))
        || (stopTimeDefined && !(stopTime >= startTime))) {
        fe_log(in, fmi2Error, "fmi2SetupExperiment: startTime = %.17g must be finite, "
               "stopTime (%s%.17g) >= startTime and tolerance (%s%.17g) > 0", startTime,
               stopTimeDefined ? "" : "undefined: ", stopTime,
               toleranceDefined ? "" : "undefined: ", tolerance);
        return fmi2Error;
    }
    fmi2Status s = finish(in, "fmi2SetupExperiment",
                          W.setup(in->inner, toleranceDefined, tolerance, startTime,
                                  stopTimeDefined, stopTime));
    if (s <= fmi2Warning) in->time = startTime;
    return s;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    ENTER("fmi2EnterInitializationMode", S_INSTANTIATED)
    fmi2Status s = finish(in, "fmi2EnterInitializationMode", W.enter(in->inner));
    if (s <= fmi2Warning) in->state = S_INIT;
    return s;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    ENTER("fmi2ExitInitializationMode", S_INIT)
    t_calling = in;             /* the slave attaches its fast path (5.) during the call */
    fmi2Status w = W.exit_init(in->inner);
    t_calling = NULL;
    fmi2Status s = finish(in, "fmi2ExitInitializationMode", w);
    if (s <= fmi2Warning) in->state = S_STEP_COMPLETE;
    return s;
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    ENTER("fmi2Terminate", S_STEP_COMPLETE | S_STEP_FAILED)
    fmi2Status s = finish(in, "fmi2Terminate", W.terminate(in->inner));
    if (s <= fmi2Warning) in->state = S_TERMINATED;
    return s;
}

fmi2Status fmi2Reset(fmi2Component c)
{
    ENTER("fmi2Reset", S_ANY)
    fast_detach(in);            /* pythonfmu makes a new slave: it attaches again */
    fmi2Status s = finish(in, "fmi2Reset", W.reset(in->inner));
    if (s <= fmi2Warning) {
        in->state = S_INSTANTIATED;
        in->time = 0.0;
    }
    return s;
}

/* fmi2Get/fmi2Set for each type: one body (SET 0 or 1, QUAL empty or const), the fast path
 * first where the type has one. */
#define ACCESSOR(NAME, QUAL, TYPE, MASK, SET, T, FIELD, FAST)                               \
    fmi2Status NAME(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,            \
                    QUAL TYPE value[])                                                      \
    {                                                                                       \
        ENTER(#NAME, MASK)                                                                  \
        if (check_refs(in, #NAME, T, vr, nvr, value, SET) != 0) return fmi2Error;           \
        if (nvr == 0) return fmi2OK;                                                        \
        if (FAST) return fmi2OK;                                                            \
        return finish(in, #NAME, W.FIELD(in->inner, vr, nvr, value));                       \
    }
#define GETTER(NAME, TYPE, T, FIELD, FAST) ACCESSOR(NAME, , TYPE, S_GET, 0, T, FIELD, FAST)
#define SETTER(NAME, TYPE, T, FIELD, FAST) ACCESSOR(NAME, const, TYPE, S_SET, 1, T, FIELD, FAST)
GETTER(fmi2GetReal, fmi2Real, T_REAL, get_real, fast_get(in, vr, nvr, value))
GETTER(fmi2GetInteger, fmi2Integer, T_INTEGER, get_integer,
       fast_get_integer(in, vr, nvr, value))
GETTER(fmi2GetBoolean, fmi2Boolean, T_BOOLEAN, get_boolean, 0)
GETTER(fmi2GetString, fmi2String, T_STRING, get_string, 0)
SETTER(fmi2SetReal, fmi2Real, T_REAL, set_real, fast_set(in, vr, nvr, value))
SETTER(fmi2SetInteger, fmi2Integer, T_INTEGER, set_integer, 0)
SETTER(fmi2SetBoolean, fmi2Boolean, T_BOOLEAN, set_boolean, 0)
SETTER(fmi2SetString, fmi2String, T_STRING, set_string, 0)

/* The communication point must be the FMU's time, up to rounding: hosts compute it as
 * t0 + k*h, as integer nanoseconds / 1e9, or as a running sum, and each differs from
 * "end of the last step" (t_k + h_k in doubles) by a few units in the last place. 64 ulp of
 * the time plus 1e-9 of the step is far above that and far below a skipped or repeated step. */
static double time_tolerance(double t, double h)
{
    return 64.0 * DBL_EPSILON * fabs(t) + 1e-9 * h;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    ENTER("fmi2DoStep", S_STEP_COMPLETE)
    double t = currentCommunicationPoint, h = communicationStepSize;
    if (!(h > 0.0 && isfinite(h))) {
        fe_log(in, fmi2Error, "fmi2DoStep: communicationStepSize = %.17g s must be > 0 and "
               "finite", h);
        return fmi2Error;
    }
    if (!isfinite(t) || fabs(t - in->time) > time_tolerance(in->time, h)) {
        fe_log(in, fmi2Error, "fmi2DoStep: currentCommunicationPoint = %.17g s is not the "
               "FMU's time %.17g s (the start time or the end of the last step): a step was "
               "skipped or repeated", t, in->time);
        return fmi2Error;
    }
    if (fast_step(in, t, h)) {      /* the slave's compiled step (5.) */
        in->time = t + h;
        return fmi2OK;
    }
    fmi2Status s = finish(in, "fmi2DoStep",
                          W.do_step(in->inner, t, h, noSetFMUStatePriorToCurrentPoint));
    if (s <= fmi2Warning) {
        in->time = t + h;
        if (s == fmi2OK) fast_pull(in);
    } else if (s == fmi2Discard) in->state = S_STEP_FAILED;
    return s;
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    ENTER("fmi2CancelStep", S_ANY)
    fe_log(in, fmi2Error, "fmi2CancelStep: no asynchronous step is pending (this FMU steps "
           "synchronously)");
    return fmi2Error;
}

/* The status functions: one kind provided each by GetReal/GetBooleanStatus, none by the rest
 * (the slave steps synchronously); the same body, the macros below. */
#define NO_STATUS(NAME, VTYPE, WHY)                                                         \
    fmi2Status NAME(fmi2Component c, const fmi2StatusKind s, VTYPE *value)                \
    {                                                                                       \
        ENTER(#NAME, S_STATUS)                                                              \
        (void)value;                                                                        \
        fe_log(in, fmi2Error, #NAME ": status kind %d is not provided" WHY, (int)s);        \
        return fmi2Error;                                                                   \
    }
#define ONE_STATUS(NAME, VTYPE, KIND, VALUE)                                                \
    fmi2Status NAME(fmi2Component c, const fmi2StatusKind s, VTYPE *value)                \
    {                                                                                       \
        ENTER(#NAME, S_STATUS)                                                              \
        if (s == KIND && value != NULL) {                                                   \
            *value = (VALUE);                                                               \
            return fmi2OK;                                                                  \
        }                                                                                   \
        fe_log(in, fmi2Error, #NAME ": only " #KIND " is provided, into a non-NULL value"); \
        return fmi2Error;                                                                   \
    }
NO_STATUS(fmi2GetStatus, fmi2Status, " (no asynchronous steps)")
ONE_STATUS(fmi2GetRealStatus, fmi2Real, fmi2LastSuccessfulTime, in->time)
NO_STATUS(fmi2GetIntegerStatus, fmi2Integer, "")
ONE_STATUS(fmi2GetBooleanStatus, fmi2Boolean, fmi2Terminated,
           fmi2False)           /* the slave never asks to end the simulation */
NO_STATUS(fmi2GetStringStatus, fmi2String, "")
#undef NO_STATUS
#undef ONE_STATUS

/* What the model description says this FMU does not do: an error naming the capability. */
#define UNSUPPORTED(NAME, PARAMS, UNUSED, WHY)                                              \
    fmi2Status NAME PARAMS                                                                  \
    {                                                                                       \
        ENTER(#NAME, S_ANY)                                                                 \
        UNUSED;                                                                             \
        fe_log(in, fmi2Error, #NAME ": not supported (" WHY ")");                           \
        return fmi2Error;                                                                   \
    }
UNSUPPORTED(fmi2SetRealInputDerivatives,
            (fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
             const fmi2Integer order[], const fmi2Real value[]),
            ((void)vr, (void)nvr, (void)order, (void)value), "canInterpolateInputs = false")
UNSUPPORTED(fmi2GetRealOutputDerivatives,
            (fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
             const fmi2Integer order[], fmi2Real value[]),
            ((void)vr, (void)nvr, (void)order, (void)value), "maxOutputDerivativeOrder = 0")
UNSUPPORTED(fmi2GetDirectionalDerivative,
            (fmi2Component c, const fmi2ValueReference u[], size_t nu,
             const fmi2ValueReference z[], size_t nz, const fmi2Real dz[], fmi2Real du[]),
            ((void)u, (void)nu, (void)z, (void)nz, (void)dz, (void)du),
            "providesDirectionalDerivative = false")
#undef UNSUPPORTED

/* ------------------------------------------------------------------ FMU state */
#define STATE_MAGIC 0x5354415445584f46ull   /* "FOXETATS" */
typedef struct {
    uint64_t magic;
    fmi2FMUstate inner;
    double time;
    int state;
} State;

static int can_state(Instance *in, const char *fn)
{
    if (EXO_CAN_GET_SET_STATE) return 1;
    fe_log(in, fmi2Error, "%s: this FMU cannot save or restore its state "
           "(canGetAndSetFMUstate = false)", fn);
    return 0;
}

static State *state_of(Instance *in, const char *fn, fmi2FMUstate s)
{
    State *st = s;
    if (st == NULL || st->magic != STATE_MAGIC) {
        fe_log(in, fmi2Error, "%s: the FMU state is NULL or not one of this FMU's", fn);
        return NULL;
    }
    return st;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    ENTER("fmi2GetFMUstate", S_ANY)
    if (!can_state(in, "fmi2GetFMUstate")) return fmi2Error;
    if (FMUstate == NULL) {
        fe_log(in, fmi2Error, "fmi2GetFMUstate: FMUstate is NULL");
        return fmi2Error;
    }
    State *st = *FMUstate != NULL ? state_of(in, "fmi2GetFMUstate", *FMUstate) : NULL;
    if (*FMUstate != NULL && st == NULL) return fmi2Error;
    int fresh = st == NULL;
    if (fresh && (st = calloc(1, sizeof *st)) == NULL) return fmi2Error;
    fmi2FMUstate old = st->inner;
    fmi2FMUstate inner = NULL;
    fmi2Status s = finish(in, "fmi2GetFMUstate", W.get_state(in->inner, &inner));
    if (s > fmi2Warning) {
        if (fresh) free(st);
        return s;
    }
    if (old != NULL) W.free_state(in->inner, &old);      /* overwriting a state */
    st->magic = STATE_MAGIC;
    st->inner = inner;
    st->time = in->time;
    st->state = in->state;
    *FMUstate = st;
    return s;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    ENTER("fmi2SetFMUstate", S_ANY)
    if (!can_state(in, "fmi2SetFMUstate")) return fmi2Error;
    State *st = state_of(in, "fmi2SetFMUstate", FMUstate);
    if (st == NULL) return fmi2Error;
    fmi2Status s = finish(in, "fmi2SetFMUstate", W.set_state(in->inner, st->inner));
    if (s <= fmi2Warning) {         /* back to the saved state, also out of error */
        in->state = st->state;
        in->time = st->time;
    }
    return s;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    ENTER("fmi2FreeFMUstate", S_ANY)
    if (FMUstate == NULL || *FMUstate == NULL) return fmi2OK;
    State *st = state_of(in, "fmi2FreeFMUstate", *FMUstate);
    if (st == NULL) return fmi2Error;
    fmi2Status s = finish(in, "fmi2FreeFMUstate", W.free_state(in->inner, &st->inner));
    st->magic = 0;
    free(st);
    *FMUstate = NULL;
    return s;
}

/* A serialized state is JSON, as pythonfmu's own (json.dumps of the slave's state):
 *   {"fmu_frontend": {"time": T, "state": S}, "slave": <pythonfmu's bytes>}
 * with the FMU's time (%.17g: exact) and state-machine state, which the slave does not hold. */
#define PREFIX "{\"fmu_frontend\": {\"time\": %.17g, \"state\": %d}, \"slave\": "

static size_t prefix_len(const State *st)
{
    return (size_t)snprintf(NULL, 0, PREFIX, st->time, st->state);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    ENTER("fmi2SerializedFMUstateSize", S_ANY)
    State *st = state_of(in, "fmi2SerializedFMUstateSize", FMUstate);
    if (st == NULL || size == NULL) return fmi2Error;
    size_t inner = 0;
    fmi2Status s = finish(in, "fmi2SerializedFMUstateSize",
                          W.state_size(in->inner, st->inner, &inner));
    *size = prefix_len(st) + inner + 1;
    return s;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate,
                                 fmi2Byte serializedState[], size_t size)
{
    ENTER("fmi2SerializeFMUstate", S_ANY)
    State *st = state_of(in, "fmi2SerializeFMUstate", FMUstate);
    if (st == NULL) return fmi2Error;
    size_t inner = 0, head = prefix_len(st);
    if (W.state_size(in->inner, st->inner, &inner) > fmi2Warning || serializedState == NULL
        || size != head + inner + 1) {
        fe_log(in, fmi2Error, "fmi2SerializeFMUstate: size %zu is not "
               "fmi2SerializedFMUstateSize's %zu (or the buffer is NULL)", size, head + inner + 1);
        return fmi2Error;
    }
    char *buf = malloc(head + 1);
    if (buf == NULL) return fmi2Error;
    snprintf(buf, head + 1, PREFIX, st->time, st->state);
    memcpy(serializedState, buf, head);
    free(buf);
    serializedState[head + inner] = '}';
    return finish(in, "fmi2SerializeFMUstate",
                  W.serialize(in->inner, st->inner, serializedState + head, inner));
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *FMUstate)
{
    ENTER("fmi2DeSerializeFMUstate", S_ANY)
    if (!can_state(in, "fmi2DeSerializeFMUstate")) return fmi2Error;
    static const char key[] = "{\"fmu_frontend\": {\"time\": ";
    static const char slave[] = "}, \"slave\": ";
    double t = 0.0;
    int machine = 0, used = 0;
    char head[128] = "";
    if (serializedState != NULL && size > sizeof key)
        memcpy(head, serializedState, size < sizeof head - 1 ? size : sizeof head - 1);
    const char *end = strstr(head, slave);
    if (FMUstate == NULL || strncmp(head, key, sizeof key - 1) != 0 || end == NULL
        || sscanf(head + sizeof key - 1, "%lf, \"state\": %d%n", &t, &machine, &used) != 2
        || serializedState[size - 1] != '}') {
        fe_log(in, fmi2Error, "fmi2DeSerializeFMUstate: not a state serialized by this FMU");
        return fmi2Error;
    }
    size_t offset = (size_t)(end - head) + sizeof slave - 1;
    State *st = calloc(1, sizeof *st);
    if (st == NULL) return fmi2Error;
    fmi2FMUstate inner = NULL;
    fmi2Status s = finish(in, "fmi2DeSerializeFMUstate",
                          W.deserialize(in->inner, serializedState + offset,
                                        size - offset - 1, &inner));
    if (s > fmi2Warning) {
        free(st);
        return s;
    }
    st->magic = STATE_MAGIC;
    st->inner = inner;
    st->time = t;
    st->state = (machine & S_ANY) && machine != S_ERROR ? machine : S_STEP_COMPLETE;
    *FMUstate = st;
    return s;
}
