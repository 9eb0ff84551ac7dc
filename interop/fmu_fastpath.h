/*
 * fmu_fastpath.h - part 5 of interop/fmu_frontend.c (its header comment says what and why):
 * fmi2GetReal / fmi2SetReal of a slave's plain Real inputs and outputs served from the slave's
 * value list ``_v`` through the CPython C API, without pythonfmu's wrapper and without running
 * Python code. Included once by fmu_frontend.c, after its Instance; not a separate library.
 *
 * What a fast call does is what SlaveBase.get_real / set_real (fmu_common/slave_base.py) do
 * for these variables, so the two paths give the same values to the bit:
 *   get:  if slave._stale: the wrapper (SlaveBase.get_real updates the outputs first)
 *         else value[i] = float(slave._v[vr[i]])
 *   set:  slave._v[vr[i]] = float(value[i]); if feedthrough: slave._stale = True
 *         (stepComplete only: the slave is initialized, the inputs are not parameters)
 * A fast call that meets anything unexpected (no list, a value that is not a number) leaves
 * the work to the wrapper, which behaves as it always did.
 *
 * No Python headers: the few functions used are looked up with dlsym where the front-end found
 * CPython (g_python), as the rest of the front-end does; PyObject is opaque here.
 */

typedef struct Py Py;       /* PyObject */
typedef ptrdiff_t PySize;   /* Py_ssize_t */

static struct {
    int loaded;             /* 1: every function below was found, 0: not tried, -1: missing */
    int (*gil_ensure)(void);                /* PyGILState_Ensure (its enum as int) */
    void (*gil_release)(int);
    Py *(*get_attr)(Py *, Py *);            /* new reference */
    int (*set_attr)(Py *, Py *, Py *);
    Py *(*intern)(const char *);
    PySize (*list_size)(Py *);              /* -1 (and an exception) if not a list */
    Py *(*list_get)(Py *, PySize);          /* borrowed */
    int (*list_set)(Py *, PySize, Py *);    /* steals the item */
    Py *(*from_double)(double);
    double (*as_double)(Py *);
    int (*is_true)(Py *);
    Py *(*from_long)(long);                 /* PyBool_FromLong */
    Py *(*err_occurred)(void);
    void (*err_clear)(void);
    void (*decref)(Py *);
    Py *s_v, *s_stale, *py_true;            /* "_v", "_stale", True: made once */
} P;

/* The C API, found once (called with the GIL held, from exo_frontend_attach). */
static int fast_api(void)
{
    if (P.loaded) return P.loaded > 0;
    void *h = g_python != NULL ? g_python : RTLD_DEFAULT;
    P.loaded = -1;
#define API(field, name) SYMBOL(P.field, name)
    const Symbol table[] = {
        API(gil_ensure, "PyGILState_Ensure"), API(gil_release, "PyGILState_Release"),
        API(get_attr, "PyObject_GetAttr"), API(set_attr, "PyObject_SetAttr"),
        API(intern, "PyUnicode_InternFromString"), API(list_size, "PyList_Size"),
        API(list_get, "PyList_GetItem"), API(list_set, "PyList_SetItem"),
        API(from_double, "PyFloat_FromDouble"), API(as_double, "PyFloat_AsDouble"),
        API(is_true, "PyObject_IsTrue"), API(from_long, "PyBool_FromLong"),
        API(err_occurred, "PyErr_Occurred"), API(err_clear, "PyErr_Clear"),
        API(decref, "Py_DecRef"),
    };
#undef API
    if (lookup(h, table, sizeof table / sizeof table[0]) != NULL) return 0;
    P.s_v = P.intern("_v");
    P.s_stale = P.intern("_stale");
    P.py_true = P.from_long(1);
    if (P.s_v == NULL || P.s_stale == NULL || P.py_true == NULL) {
        P.err_clear();
        return 0;
    }
    P.loaded = 1;
    return 1;
}

/* The instance whose wrapper call is running in this thread (the slave attaches during it). */
static __thread Instance *t_calling;

/* Called by the slave (ctypes.PyDLL: with the GIL) when its initialization ends: ``slave`` is
 * the slave object, ``mask[vr]`` 1 for a plain Real input, 2 for a plain Real output (n =
 * the number of value references), ``feedthrough`` the slave's class attribute. 1: attached. */
__attribute__((visibility("default")))
int exo_frontend_attach(Py *slave, const unsigned char *mask, size_t n, int feedthrough)
{
    Instance *in = t_calling;
    const char *off = getenv("EXO_FMU_FASTPATH");
    if (in == NULL || slave == NULL || mask == NULL || (off != NULL && !strcmp(off, "0"))
        || !fast_api())
        return 0;
    for (fmi2ValueReference vr = 0; vr < EXO_N_VR; vr++) {
        const Var *v = variable(vr);
        int kind = vr < n ? mask[vr] : 0;
        /* only what the model description agrees is a Real input or output */
        in->fast[vr] = v != NULL && v->type == T_REAL &&
                       ((kind == 1 && v->causality == C_INPUT) ||
                        (kind == 2 && v->causality == C_OUTPUT)) ? (unsigned char)kind : 0;
    }
    in->feedthrough = feedthrough != 0;
    in->slave = slave;
    return 1;
}

static void fast_detach(Instance *in)
{
    in->slave = NULL;
}

/* fmi2GetReal served from _v; 0: not served (the caller goes through the wrapper). */
static int fast_get(Instance *in, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    if (in->slave == NULL) return 0;
    for (size_t i = 0; i < nvr; i++)
        if (!in->fast[vr[i]]) return 0;
    int gil = P.gil_ensure();
    size_t i = 0;
    Py *stale = P.get_attr(in->slave, P.s_stale);
    int fresh = stale != NULL && P.is_true(stale) == 0;
    if (stale != NULL) P.decref(stale);
    Py *v = fresh ? P.get_attr(in->slave, P.s_v) : NULL;
    for (; v != NULL && i < nvr; i++) {
        Py *item = P.list_get(v, (PySize)vr[i]);
        if (item == NULL) break;
        double x = P.as_double(item);
        if (x == -1.0 && P.err_occurred() != NULL) break;
        value[i] = x;
    }
    if (v != NULL) P.decref(v);
    if (P.err_occurred() != NULL) P.err_clear();
    P.gil_release(gil);
    return v != NULL && i == nvr;
}

/* fmi2SetReal served into _v (stepComplete, inputs only); 0: not served. */
static int fast_set(Instance *in, const fmi2ValueReference vr[], size_t nvr,
                    const fmi2Real value[])
{
    if (in->slave == NULL || in->state != S_STEP_COMPLETE) return 0;
    fmi2ValueReference top = 0;
    for (size_t i = 0; i < nvr; i++) {
        if (in->fast[vr[i]] != 1) return 0;
        if (vr[i] > top) top = vr[i];
    }
    int gil = P.gil_ensure();
    int done = 0;
    Py *v = P.get_attr(in->slave, P.s_v);
    if (v != NULL && P.list_size(v) > (PySize)top) {
        size_t i = 0;
        for (; i < nvr; i++) {
            Py *x = P.from_double(value[i]);
            if (x == NULL || P.list_set(v, (PySize)vr[i], x) != 0) break;
        }
        done = i == nvr && (!in->feedthrough || P.set_attr(in->slave, P.s_stale, P.py_true) == 0);
    }
    if (v != NULL) P.decref(v);
    if (P.err_occurred() != NULL) P.err_clear();
    P.gil_release(gil);
    return done;
}
