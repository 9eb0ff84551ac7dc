/*
 * fmu_fastpath.h - part 5 of interop/fmu_frontend.c (its header comment says what and why):
 * fmi2GetReal / fmi2SetReal of a slave's plain Real inputs and outputs served from the slave's
 * value list ``_v`` through the CPython C API, and fmi2DoStep / fmi2GetInteger served by the
 * slave's compiled core, without pythonfmu's wrapper and without running Python code.
 * Included once by fmu_frontend.c, after its Instance; not a separate library.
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
 * The compiled step.  After a doStep through the wrapper that succeeded, the front-end asks
 * the slave once for its step, ``slave._fast_step()`` (SlaveBase: None, "no"; the
 * controller: its core, controller_fmu/FuzzyPDController.py), a tuple
 *   (attr, owner, fn, ctx, n_ctx, ins, in_at, h_at, outs, out_at, flag_at, ints)
 * meaning: while ``getattr(slave, attr) is owner`` (the object that holds the core's buffer
 * ctx of n_ctx doubles; the tuple is kept, so owner stays alive), one step is
 *   ctx[in_at + i] = slave._v[ins[i]]; ctx[h_at] = h; int fn(double *ctx)
 * and, when fn returns 0 and ctx[flag_at] == 0, slave._v[outs[j]] = ctx[out_at + j] and
 * slave._stale = False; ``ints`` are (value reference, index) pairs of Integer outputs that
 * are int(ctx[index]). The front-end takes it when slave._failed is None and
 * slave._params_changed is false (SlaveBase's guard: otherwise Python has work to do);
 * when fn returns non-zero or sets the flag, ctx is restored from a copy taken before the
 * call and the step goes through the wrapper, where the slave takes it (and fails it, or
 * leaves it to the Python twin) as it always did.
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
    Py *(*tuple_get)(Py *, PySize);         /* borrowed */
    PySize (*tuple_size)(Py *);
    PySize (*as_size)(Py *);                /* PyLong_AsSsize_t */
    void *(*as_pointer)(Py *);              /* PyLong_AsVoidPtr */
    Py *(*call)(Py *, Py *);                /* PyObject_CallObject: new reference */
    void (*incref)(Py *);
    Py *py_none;                            /* _Py_NoneStruct */
    Py *s_v, *s_stale, *py_true;            /* "_v", "_stale", True: made once */
    Py *s_failed, *s_params_changed, *s_fast_step, *py_false;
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
        API(decref, "Py_DecRef"), API(incref, "Py_IncRef"),
        API(tuple_get, "PyTuple_GetItem"), API(tuple_size, "PyTuple_Size"),
        API(as_size, "PyLong_AsSsize_t"), API(as_pointer, "PyLong_AsVoidPtr"),
        API(call, "PyObject_CallObject"), API(py_none, "_Py_NoneStruct"),
    };
#undef API
    if (lookup(h, table, sizeof table / sizeof table[0]) != NULL) return 0;
    P.s_v = P.intern("_v");
    P.s_stale = P.intern("_stale");
    P.py_true = P.from_long(1);
    P.py_false = P.from_long(0);
    P.s_failed = P.intern("_failed");
    P.s_params_changed = P.intern("_params_changed");
    P.s_fast_step = P.intern("_fast_step");
    if (P.s_v == NULL || P.s_stale == NULL || P.py_true == NULL || P.py_false == NULL
        || P.s_failed == NULL || P.s_params_changed == NULL || P.s_fast_step == NULL) {
        P.err_clear();
        return 0;
    }
    P.loaded = 1;
    return 1;
}

static void drop_step(Instance *in);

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
    drop_step(in);                  /* attached again (a second initialization) */
    in->feedthrough = feedthrough != 0;
    in->slave = slave;
    return 1;
}

static void drop_step(Instance *in)
{
    Step *st = &in->step;
    if (st->contract != NULL) P.decref(st->contract);
    free(st->snapshot);
    memset(st, 0, sizeof *st);
}

static void fast_detach(Instance *in)
{
    if (in->step.contract != NULL) {       /* the kept tuple is released with the GIL */
        int gil = P.gil_ensure();
        drop_step(in);
        P.gil_release(gil);
    }
    memset(&in->step, 0, sizeof in->step);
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

/* ------------------------------------------------------------------ the compiled step */
static int size_at(Py *tuple, PySize i, size_t *out)
{
    Py *item = P.tuple_get(tuple, i);
    PySize v = item != NULL ? P.as_size(item) : -1;
    if (v < 0) return -1;
    *out = (size_t)v;
    return 0;
}

/* A tuple of value references whose fast[] kind is `kind`; their number, -1 if not. */
static int vr_list(Instance *in, Py *tuple, int kind, fmi2ValueReference *out, int max)
{
    PySize n = tuple != NULL ? P.tuple_size(tuple) : -1;
    if (n < 0 || n > max) return -1;
    for (PySize i = 0; i < n; i++) {
        size_t vr;
        if (size_at(tuple, i, &vr) != 0 || vr >= EXO_N_VR || in->fast[vr] != kind) return -1;
        out[i] = (fmi2ValueReference)vr;
    }
    return (int)n;
}

/* Reads slave._fast_step()'s tuple (see the header comment) into in->step; 0: taken. */
static int read_step(Instance *in, Py *c)
{
    Step *st = &in->step;
    if (c == NULL || P.tuple_size(c) != 12) return -1;
    st->attr = P.tuple_get(c, 0);
    st->owner = P.tuple_get(c, 1);
    Py *fn = P.tuple_get(c, 2), *ctx = P.tuple_get(c, 3), *ints = P.tuple_get(c, 11);
    st->fn = fn != NULL ? (int (*)(double *))P.as_pointer(fn) : NULL;
    st->ctx = ctx != NULL ? P.as_pointer(ctx) : NULL;
    if (st->attr == NULL || st->owner == NULL || st->fn == NULL || st->ctx == NULL
        || size_at(c, 4, &st->n_ctx) || size_at(c, 6, &st->in_at) || size_at(c, 7, &st->h_at)
        || size_at(c, 9, &st->out_at) || size_at(c, 10, &st->flag_at)
        || (st->n_in = vr_list(in, P.tuple_get(c, 5), 1, st->in_vr, MAX_FAST)) < 0
        || (st->n_out = vr_list(in, P.tuple_get(c, 8), 2, st->out_vr, MAX_FAST)) < 0
        || st->in_at + st->n_in > st->n_ctx || st->out_at + st->n_out > st->n_ctx
        || st->h_at >= st->n_ctx || st->flag_at >= st->n_ctx)
        return -1;
    PySize n_int = ints != NULL ? P.tuple_size(ints) : -1;
    if (n_int < 0 || n_int > MAX_FAST) return -1;
    for (PySize i = 0; i < n_int; i++) {
        Py *pair = P.tuple_get(ints, i);
        size_t vr, at;
        if (pair == NULL || P.tuple_size(pair) != 2 || size_at(pair, 0, &vr)
            || size_at(pair, 1, &at) || variable((fmi2ValueReference)vr) == NULL
            || VARS[vr].type != T_INTEGER || VARS[vr].causality != C_OUTPUT || at >= st->n_ctx)
            return -1;
        st->int_vr[i] = (fmi2ValueReference)vr;
        st->int_at[i] = at;
    }
    st->n_int = (int)n_int;
    if ((st->snapshot = malloc(st->n_ctx * sizeof(double))) == NULL) return -1;
    st->contract = c;               /* kept: owner and ctx stay alive with it */
    return 0;
}

/* After a doStep through the wrapper that succeeded: ask the slave for its compiled step,
 * once per attachment unless it has one that stopped applying (its owner replaced). */
static void fast_pull(Instance *in)
{
    if (in->slave == NULL || in->step.contract != NULL || in->step.declined) return;
    int gil = P.gil_ensure();
    Py *method = P.get_attr(in->slave, P.s_fast_step);
    Py *c = method != NULL ? P.call(method, NULL) : NULL;
    if (method != NULL) P.decref(method);
    if (c == NULL || c == P.py_none || read_step(in, c) != 0) {
        if (c != NULL) P.decref(c);
        free(in->step.snapshot);
        memset(&in->step, 0, sizeof in->step);
        in->step.declined = 1;      /* None, or a tuple that does not fit: never again */
    }
    if (P.err_occurred() != NULL) P.err_clear();
    P.gil_release(gil);
}

/* Whether the step applies now: its owner still the slave's, and nothing for Python to do.
 * With the GIL. A replaced owner drops the step (asked for again after the next step). */
static int step_applies(Instance *in)
{
    Step *st = &in->step;
    Py *owner = P.get_attr(in->slave, st->attr);
    int same = owner == st->owner;
    if (owner != NULL) P.decref(owner);
    if (!same) {
        drop_step(in);
        return 0;
    }
    Py *failed = P.get_attr(in->slave, P.s_failed);
    Py *changed = P.get_attr(in->slave, P.s_params_changed);
    int ok = failed == P.py_none && changed != NULL && P.is_true(changed) == 0;
    if (failed != NULL) P.decref(failed);
    if (changed != NULL) P.decref(changed);
    return ok;
}

/* fmi2DoStep by the slave's compiled step; 0: not taken (the caller goes to the wrapper). */
static int fast_step(Instance *in, double h)
{
    Step *st = &in->step;
    if (in->slave == NULL || st->contract == NULL) return 0;
    int gil = P.gil_ensure();
    int done = 0;
    Py *v = step_applies(in) ? P.get_attr(in->slave, P.s_v) : NULL;
    double x[MAX_FAST];
    int i = 0;
    for (; v != NULL && i < st->n_in; i++) {
        Py *item = P.list_get(v, (PySize)st->in_vr[i]);
        if (item == NULL || ((x[i] = P.as_double(item)) == -1.0 && P.err_occurred() != NULL))
            break;
    }
    if (v != NULL && i == st->n_in) {
        memcpy(st->snapshot, st->ctx, st->n_ctx * sizeof(double));
        memcpy(st->ctx + st->in_at, x, (size_t)st->n_in * sizeof(double));
        st->ctx[st->h_at] = h;
        int k = 0;
        if (st->fn(st->ctx) == 0 && st->ctx[st->flag_at] == 0.0) {
            for (; k < st->n_out; k++) {
                Py *y = P.from_double(st->ctx[st->out_at + k]);
                if (y == NULL || P.list_set(v, (PySize)st->out_vr[k], y) != 0) break;
            }
            done = k == st->n_out && P.set_attr(in->slave, P.s_stale, P.py_false) == 0;
        }
        if (!done)      /* as before the call: the slave takes the step from there */
            memcpy(st->ctx, st->snapshot, st->n_ctx * sizeof(double));
    }
    if (v != NULL) P.decref(v);
    if (P.err_occurred() != NULL) P.err_clear();
    P.gil_release(gil);
    return done;
}

/* fmi2GetInteger of the step's Integer outputs; 0: not served. */
static int fast_get_integer(Instance *in, const fmi2ValueReference vr[], size_t nvr,
                            fmi2Integer value[])
{
    Step *st = &in->step;
    if (in->slave == NULL || st->contract == NULL || st->n_int == 0) return 0;
    size_t at[MAX_FAST];
    for (size_t i = 0; i < nvr; i++) {
        int k = 0;
        while (k < st->n_int && st->int_vr[k] != vr[i]) k++;
        if (k == st->n_int || i >= MAX_FAST) return 0;
        at[i] = st->int_at[k];
    }
    int gil = P.gil_ensure();
    Py *owner = P.get_attr(in->slave, st->attr);
    int same = owner == st->owner;
    if (owner != NULL) P.decref(owner);
    if (P.err_occurred() != NULL) P.err_clear();
    P.gil_release(gil);
    if (!same) return 0;        /* dropped at the next doStep */
    for (size_t i = 0; i < nvr; i++) value[i] = (fmi2Integer)st->ctx[at[i]];
    return 1;
}
