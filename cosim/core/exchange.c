/* The master's stepping loop in C: the exchange and the doSteps of rows k0 .. k1-1.
 *
 * The same calls, in the same order and with the same time arithmetic, as the plain Python
 * loop of cosim/core/exchange.py (PythonRows), which stays the fallback where this library is
 * not built; both are bound to the same records (RealOp, IntOp, StepOp of exchange.py).
 * Plain C, no Python ABI: it only calls the function addresses it is given -- the FMI 2.0
 * functions the master took from FMPy's loaded library, or a master manipulator with their
 * signature (cosim/core/manipulators.py) -- and writes the record.
 *
 * Called through ctypes.PyDLL when every instance is a pythonfmu FMU, so the GIL stays held
 * across a chunk and each FMU takes it recursively (PyGILState_Ensure on the owning thread);
 * through ctypes.CDLL otherwise, so that a C FMU runs with the GIL released.
 *
 * Built by `python -m cosim.core.exchange build` (make fmus) with -ffp-contract=off, as the
 * plant's core: t = t0 + k*h must round exactly as Python's float arithmetic does.
 *
 * A set with a `last` buffer (Master(skip_unchanged=True), the default) sends only the inputs
 * whose values differ, byte for byte, from those its last call that returned fmi2OK left them
 * at (memcmp: -0.0 differs from 0.0, a NaN equals only the same NaN), and is not made when
 * none does; after any other status it sends all of them again. The records are bound
 * afresh for every run (exchange.py, Rows), none primed: the first point after
 * initialization sets every input (cosim/README.md section 3).
 */
#include <stddef.h>
#include <stdint.h>
#include <string.h>

typedef int (*fmi2_values_fn)(void *, const unsigned int *, size_t, void *);
typedef int (*fmi2_do_step_fn)(void *, double, double, int);

/* fmi2GetReal / fmi2SetReal on a run of the record's columns, or a set of scattered columns
 * gathered into values first. A set with last != NULL sends only the inputs whose values
 * differ, bit for bit, from those it last set (FMI 2.0: an input keeps its value until it is
 * set again), and is not called when none does. */
typedef struct {
    fmi2_values_fn fn;
    void *component;
    const unsigned int *vr;
    size_t n;
    size_t offset;              /* first column of the run, in doubles from the row start */
    const size_t *columns;      /* NULL: the run from offset; else the n columns to gather */
    double *values;             /* the gathered values (n), when columns != NULL */
    double *last;               /* NULL: always called with all n; else the values last set */
    unsigned int *sent_vr;      /* (n) the value references of the inputs sent, with last */
    double *sent;               /* (n) their values */
    int64_t primed;             /* last holds the values of a call that returned fmi2OK */
    int64_t skipped;            /* inputs not set so far (their values unchanged) */
} exo_real_op;

/* fmi2GetInteger / fmi2GetBoolean (both fill int arrays), copied to columns as doubles. */
typedef struct {
    fmi2_values_fn fn;
    void *component;
    const unsigned int *vr;
    size_t n;
    int *buffer;
    const size_t *columns;
} exo_int_op;

typedef struct {
    fmi2_do_step_fn fn;
    void *component;
} exo_step;

/* Where a call failed: kind 0 = real op, 2 = integer op, 1 = doStep (exchange.py, Rows). */
typedef struct {
    int kind;
    int index;
    int status;
    int pad;
    double t;
    int64_t k;
} exo_failure;

/* Returns k1 when every row is complete, n + 1 after the last row, or -1 after a call
 * returned a status other than fmi2OK (0) and fmi2Warning (1) -- a negative one too, as the
 * Python loop's test -- ; *failure says which. */
int64_t exo_rows(exo_real_op *ops, int n_ops, const exo_int_op *others, int n_others,
                 const exo_step *steps, int n_steps, int64_t k0, int64_t k1, int64_t n,
                 double *record, size_t ncols, int ns_time_base, double t0, double h,
                 int64_t t0_ns, int64_t h_ns, exo_failure *failure)
{
    for (int64_t k = k0; k < k1; ++k) {
        double t, hd;
        if (ns_time_base) {         /* whole nanoseconds, steps t_{k+1} - t_k (libcosim's) */
            t = (double)(t0_ns + k * h_ns) / 1e9;
            hd = (double)(t0_ns + (k + 1) * h_ns) / 1e9 - t;
        } else {
            t = t0 + (double)k * h;
            hd = h;
        }
        double *row = record + (size_t)k * ncols;
        row[0] = t;
        for (int i = 0; i < n_ops; ++i) {
            exo_real_op *op = &ops[i];
            double *values = row + op->offset;
            if (op->columns != NULL) {
                values = op->values;
                for (size_t j = 0; j < op->n; ++j)
                    values[j] = row[op->columns[j]];
            }
            const unsigned int *vr = op->vr;
            const double *send = values;
            size_t m = op->n;
            if (op->last != NULL && op->primed) {   /* only the inputs that changed */
                m = 0;
                for (size_t j = 0; j < op->n; ++j) {
                    if (memcmp(&values[j], &op->last[j], sizeof(double)) != 0) {
                        op->sent_vr[m] = op->vr[j];
                        memcpy(&op->sent[m], &values[j], sizeof(double));
                        ++m;
                    }
                }
                op->skipped += (int64_t)(op->n - m);
                if (m == 0)
                    continue;
                if (m < op->n) {
                    vr = op->sent_vr;
                    send = op->sent;
                }
            }
            int st = op->fn(op->component, vr, m, (void *)send);
            if (op->last != NULL) {     /* what the inputs hold now, when the call says so */
                op->primed = st == 0;
                if (st == 0)
                    memcpy(op->last, values, op->n * sizeof(double));
            }
            if (st != 0 && st != 1) {
                failure->kind = 0; failure->index = i; failure->status = st;
                failure->t = t; failure->k = k;
                return -1;
            }
        }
        for (int i = 0; i < n_others; ++i) {
            const exo_int_op *op = &others[i];
            int st = op->fn(op->component, op->vr, op->n, op->buffer);
            if (st != 0 && st != 1) {
                failure->kind = 2; failure->index = i; failure->status = st;
                failure->t = t; failure->k = k;
                return -1;
            }
            for (size_t j = 0; j < op->n; ++j)
                row[op->columns[j]] = (double)op->buffer[j];
        }
        if (k == n)
            return k + 1;
        for (int j = 0; j < n_steps; ++j) {
            int st = steps[j].fn(steps[j].component, t, hd, 1);
            if (st != 0 && st != 1) {
                failure->kind = 1; failure->index = j; failure->status = st;
                failure->t = t; failure->k = k;
                return -1;
            }
        }
    }
    return k1;
}
