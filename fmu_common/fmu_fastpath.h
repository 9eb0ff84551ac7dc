/*
 * fmu_fastpath.h - part 5 of fmu_common/fmu_frontend.c (its header comment says what and why):
 * fmi2GetReal / fmi2SetReal of a slave's plain Real inputs and outputs served from the slave's
 * value list ``_v`` through the CPython C API, and fmi2DoStep / fmi2GetInteger served by the
 * slave's compiled core, without pythonfmu's wrapper and without running Python code.
 * Included once by fmu_frontend.c, after its Instance; not a separate library.
 *
 * What a fast call does is what SlaveBase.get_real / set_real (fmu_common/slave_base.py) do
 * for these variables, so the two paths give the same values to the bit:
 *   get:  if slave._stale: the outputs part below if the slave has one, else the wrapper
 *         (SlaveBase.get_real updates the outputs first); value[i] = float(slave._v[vr[i]])
 *   set:  slave._v[vr[i]] = float(value[i]); if feedthrough: slave._stale = True
 *         (stepComplete only: the slave is initialized, the inputs are not parameters)
 * A fast call that meets anything unexpected (no list, a value that is not a number) leaves
 * the work to the wrapper, which behaves as it always did.
 *
 * The compiled step.  After a doStep through the wrapper that succeeded, the front-end asks
 * the slave once for its compiled parts, ``slave._fast_step()`` (SlaveBase: None, "none";
 * the controller and the plant: their cores), a tuple (ctx, n_ctx, step, outputs, ints):
 * ctx the address of the core's array of n_ctx doubles, and each part None or
 *   step     (fn, requires, ins, in_at, outs, out_at, h_at, flag_at, sets, time_attr)
 *   outputs  (fn, requires, ins, in_at, outs, out_at, -1, -1, sets, None)
 *   ints     (requires, ((value reference, index), ...))
 * A part applies while ``getattr(slave, name) is value`` for each (name, value) of its
 * ``requires``: first the object that holds ctx (the contract is kept, so it stays alive;
 * when the slave holds another one, the contract is dropped and asked for again after the
 * next step), then for a step ``_failed`` None and ``_params_changed`` False (SlaveBase's
 * guard) and what else the slave needs. Then
 *   ctx[in_at + i] = slave._v[ins[i]]; ctx[h_at] = h; rc = fn(ctx)
 * (h_at -1: no step size; flag_at -1: no flag) and when rc == 0 and ctx[flag_at] == 0:
 * slave._v[outs[j]] = ctx[out_at + j], then
 * setattr(slave, name, value) for each of ``sets`` and slave.<time_attr> = t + h. The step
 * runs in fmi2DoStep; the outputs when fmi2GetReal finds the slave stale (in place of its
 * _update_outputs); ints are the Integer outputs int(ctx[index]). When fn returns non-zero
 * or sets the flag, ctx is restored from a copy taken before the call and the call goes
 * through the wrapper, where the slave does what it always did (fails, or leaves the step
 * to its Python twin). A part that does not apply is left to the wrapper as well. A tuple
 * that does not fit this (or a value reference that is not a plain Real input or output of
 * the mask) is not taken; None is not asked for again until the slave attaches again.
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
static int fast_refresh(Instance *in, Py *v);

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
    int is_stale = stale == NULL || P.is_true(stale) != 0;
    if (stale != NULL) P.decref(stale);
    Py *v = P.get_attr(in->slave, P.s_v);
    if (v != NULL && is_stale && !fast_refresh(in, v)) {    /* _update_outputs' work */
        P.decref(v);
        v = NULL;
    }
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
static int vr_list(Instance *in, Py *tuple, int kind, fmi2ValueReference *out)
{
    PySize n = tuple != NULL ? P.tuple_size(tuple) : -1;
    if (n < 0 || n > MAX_FAST) return -1;
    for (PySize i = 0; i < n; i++) {
        size_t vr;
        if (size_at(tuple, i, &vr) != 0 || vr >= EXO_N_VR || in->fast[vr] != kind) return -1;
        out[i] = (fmi2ValueReference)vr;
    }
    return (int)n;
}

/* A tuple of (name, value) pairs (a part's requires or sets); 0 if it is one. */
static int pairs(Py *tuple)
{
    PySize n = tuple != NULL ? P.tuple_size(tuple) : -1;
    for (PySize i = 0; i < n; i++) {
        Py *pair = P.tuple_get(tuple, i);
        if (pair == NULL || P.tuple_size(pair) != 2) return -1;
    }
    return n < 0 ? -1 : 0;
}

/* A signed index into ctx (-1: none); 0 if it is one. */
static int index_at(Py *tuple, PySize i, size_t n_ctx, long *out)
{
    Py *item = P.tuple_get(tuple, i);
    PySize v = item != NULL ? P.as_size(item) : -2;
    if (v < -1 || (v >= 0 && (size_t)v >= n_ctx)) return -1;
    *out = (long)v;
    return 0;
}

/* One part (see the header comment); 0: read (or None: no such part). */
static int read_part(Instance *in, Py *t, size_t n_ctx, Part *part)
{
    memset(part, 0, sizeof *part);
    if (t == P.py_none) return 0;
    if (t == NULL || P.tuple_size(t) != 10) return -1;
    Py *fn = P.tuple_get(t, 0);
    part->requires = P.tuple_get(t, 1);
    part->sets = P.tuple_get(t, 8);
    part->time_attr = P.tuple_get(t, 9);
    if (fn == NULL || pairs(part->requires) || pairs(part->sets) || part->time_attr == NULL
        || (part->n_in = vr_list(in, P.tuple_get(t, 2), 1, part->in_vr)) < 0
        || size_at(t, 3, &part->in_at)
        || (part->n_out = vr_list(in, P.tuple_get(t, 4), 2, part->out_vr)) < 0
        || size_at(t, 5, &part->out_at) || index_at(t, 6, n_ctx, &part->h_at)
        || index_at(t, 7, n_ctx, &part->flag_at)
        || part->in_at + part->n_in > n_ctx || part->out_at + part->n_out > n_ctx)
        return -1;
    part->fn = (int (*)(double *))P.as_pointer(fn);
    return part->fn != NULL ? 0 : -1;
}

/* Reads slave._fast_step()'s tuple into in->step; 0: taken. */
static int read_step(Instance *in, Py *c)
{
    Step *st = &in->step;
    if (c == NULL || P.tuple_size(c) != 5) return -1;
    Py *ctx = P.tuple_get(c, 0), *ints = P.tuple_get(c, 4);
    st->ctx = ctx != NULL ? P.as_pointer(ctx) : NULL;
    if (st->ctx == NULL || size_at(c, 1, &st->n_ctx)
        || read_part(in, P.tuple_get(c, 2), st->n_ctx, &st->step)
        || read_part(in, P.tuple_get(c, 3), st->n_ctx, &st->outputs))
        return -1;
    if (ints != NULL && ints != P.py_none) {
        Py *list = P.tuple_size(ints) == 2 ? P.tuple_get(ints, 1) : NULL;
        PySize n = list != NULL ? P.tuple_size(list) : -1;
        st->int_requires = P.tuple_get(ints, 0);
        if (pairs(st->int_requires) || n < 0 || n > MAX_FAST) return -1;
        for (PySize i = 0; i < n; i++) {
            Py *pair = P.tuple_get(list, i);
            size_t vr, at;
            if (pair == NULL || P.tuple_size(pair) != 2 || size_at(pair, 0, &vr)
                || size_at(pair, 1, &at) || variable((fmi2ValueReference)vr) == NULL
                || VARS[vr].type != T_INTEGER || VARS[vr].causality != C_OUTPUT
                || at >= st->n_ctx)
                return -1;
            st->int_vr[i] = (fmi2ValueReference)vr;
            st->int_at[i] = at;
        }
        st->n_int = (int)n;
    }
    if ((st->snapshot = malloc(st->n_ctx * sizeof(double))) == NULL) return -1;
    st->contract = c;               /* kept: what ctx belongs to stays alive with it */
    return 0;
}

/* After a doStep through the wrapper that succeeded: ask the slave for its compiled parts,
 * once per attachment unless they stopped applying (their owner replaced). */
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
        in->step.declined = c == P.py_none;     /* None: never again for this attachment */
    }
    if (P.err_occurred() != NULL) P.err_clear();
    P.gil_release(gil);
}

/* Whether getattr(slave, name) is value for each pair (the first `most`). With the GIL. */
static int holds_first(Instance *in, Py *requires, PySize most)
{
    PySize n = P.tuple_size(requires);
    if (n > most) n = most;
    for (PySize i = 0; i < n; i++) {
        Py *pair = P.tuple_get(requires, i);
        Py *now = P.get_attr(in->slave, P.tuple_get(pair, 0));
        int same = now != NULL && now == P.tuple_get(pair, 1);
        if (now != NULL) P.decref(now);
        if (!same) return 0;
    }
    return 1;
}

static int holds(Instance *in, Py *requires)
{
    return holds_first(in, requires, MAX_FAST);
}

/* Runs a part on the slave's _v (see the header comment); 1: done, 0: left to the wrapper
 * (ctx as before). With the GIL. */
static int run_part(Instance *in, const Part *part, Py *v, double t, double h)
{
    Step *st = &in->step;
    double x[MAX_FAST];
    for (int i = 0; i < part->n_in; i++) {
        Py *item = P.list_get(v, (PySize)part->in_vr[i]);
        if (item == NULL || ((x[i] = P.as_double(item)) == -1.0 && P.err_occurred() != NULL))
            return 0;
    }
    memcpy(st->snapshot, st->ctx, st->n_ctx * sizeof(double));
    memcpy(st->ctx + part->in_at, x, (size_t)part->n_in * sizeof(double));
    if (part->h_at >= 0) st->ctx[part->h_at] = h;
    int done = part->fn(st->ctx) == 0 && (part->flag_at < 0 || st->ctx[part->flag_at] == 0.0);
    for (int k = 0; done && k < part->n_out; k++) {
        Py *y = P.from_double(st->ctx[part->out_at + k]);
        done = y != NULL && P.list_set(v, (PySize)part->out_vr[k], y) == 0;
    }
    PySize n = P.tuple_size(part->sets);
    for (PySize i = 0; done && i < n; i++) {
        Py *pair = P.tuple_get(part->sets, i);
        done = P.set_attr(in->slave, P.tuple_get(pair, 0), P.tuple_get(pair, 1)) == 0;
    }
    if (done && part->time_attr != P.py_none) {
        Py *end = P.from_double(t + h);
        done = end != NULL && P.set_attr(in->slave, part->time_attr, end) == 0;
        if (end != NULL) P.decref(end);
    }
    if (!done)          /* as before the call: the slave takes it from there */
        memcpy(st->ctx, st->snapshot, st->n_ctx * sizeof(double));
    return done;
}

/* fmi2DoStep by the slave's compiled step; 0: not taken (the caller goes to the wrapper). */
static int fast_step(Instance *in, double t, double h)
{
    Step *st = &in->step;
    if (in->slave == NULL || st->contract == NULL || st->step.fn == NULL) return 0;
    int gil = P.gil_ensure();
    int done = 0;
    if (holds(in, st->step.requires)) {
        Py *v = P.get_attr(in->slave, P.s_v);
        done = v != NULL && run_part(in, &st->step, v, t, h);
        if (v != NULL) P.decref(v);
    } else if (!holds_first(in, st->step.requires, 1)) {
        drop_step(in);      /* a new core (an FMU state restored): asked again after the step */
    }
    if (P.err_occurred() != NULL) P.err_clear();
    P.gil_release(gil);
    return done;
}

/* The slave's outputs brought up to date by its compiled outputs part, in place of
 * _update_outputs; 1: done. With the GIL. */
static int fast_refresh(Instance *in, Py *v)
{
    Step *st = &in->step;
    return st->contract != NULL && st->outputs.fn != NULL && holds(in, st->outputs.requires)
           && run_part(in, &st->outputs, v, 0.0, 0.0);
}

/* fmi2GetInteger of the Integer outputs named by ints; 0: not served. */
static int fast_get_integer(Instance *in, const fmi2ValueReference vr[], size_t nvr,
                            fmi2Integer value[])
{
    Step *st = &in->step;
    if (in->slave == NULL || st->contract == NULL || st->n_int == 0 || nvr > MAX_FAST) return 0;
    size_t at[MAX_FAST];
    for (size_t i = 0; i < nvr; i++) {
        int k = 0;
        while (k < st->n_int && st->int_vr[k] != vr[i]) k++;
        if (k == st->n_int) return 0;
        at[i] = st->int_at[k];
    }
    int gil = P.gil_ensure();
    int ok = holds(in, st->int_requires);
    if (P.err_occurred() != NULL) P.err_clear();
    P.gil_release(gil);
    if (!ok) return 0;
    for (size_t i = 0; i < nvr; i++) value[i] = (fmi2Integer)st->ctx[at[i]];
    return 1;
}
