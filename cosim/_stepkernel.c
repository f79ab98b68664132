/*
 * elevator-cosim step kernel: the master's fixed-step loop over FMI 2.0 co-simulation
 * slaves (and FMI 3.0 ones through the adapters at the end), for a block of base steps, in C.
 *
 * The Python master (cosim/algorithm.py, cosim/execution.py) lays out a "value space"
 * (float64: fetched outputs, then connected inputs), resolves every slave's
 * fmi2SetReal / fmi2DoStep / fmi2GetReal and describes one base step as a small
 * program of operations (cosim/kernel.py builds it):
 *
 *   SET c     inputs of component c gathered from the space (input = source * factor
 *             + offset when the connection is affine), then fmi2SetReal (and fmi2SetInteger,
 *             fmi2SetBoolean for c's Integer and Boolean inputs, which follow its Real ones)
 *   STEP c    fmi2DoStep(t_n, h), t_n = start + n * h (never accumulated)
 *   GET c     fmi2GetReal of c's outputs into its slice of the space (then fmi2GetInteger,
 *             fmi2GetBoolean; their values are stored as exact doubles, Boolean 0.0 / 1.0)
 *   READ r    on a recording step, the FMI getter of read r (fmi2GetReal, fmi2GetInteger or
 *             fmi2GetBoolean) for recorded variables that are not in the space
 *   RECORD    on a recording step ((n + 1) % decimation == 0), the recorded columns
 *             (from the space, or from the reads) into the next row
 *
 * Gauss-Seidel is SET/STEP/GET per component in order; Jacobi all SETs, all STEPs,
 * all GETs. sk_run returns at the first FMI call that does not return fmi2OK (the
 * Python side turns the status into a warning or an exception with the slave's own
 * status check, then resumes after that call for a warning), when the interrupt
 * flag is set at the end of a step, or at the end of the block.
 *
 * Exactness: the arithmetic is the Python path's, operation for operation (a
 * multiply then an add, each rounded: the build uses -ffp-contract=off so no fused
 * multiply-add changes a result). Plain C99 + POSIX clock_gettime; no Python.h.
 */
#include <stddef.h>
#include <stdint.h>
#include <time.h>

typedef unsigned int sk_vr; /* fmi2ValueReference */
typedef int (*sk_set_real_fn)(void *, const sk_vr *, size_t, const double *);
typedef int (*sk_get_real_fn)(void *, const sk_vr *, size_t, double *);
typedef int (*sk_do_step_fn)(void *, double, double, int);
typedef int (*sk_get_int_fn)(void *, const sk_vr *, size_t, int *); /* fmi2GetInteger, fmi2GetBoolean */
typedef int (*sk_set_int_fn)(void *, const sk_vr *, size_t, const int *); /* fmi2SetInteger, fmi2SetBoolean */

enum { SK_SET = 0, SK_STEP = 1, SK_GET = 2, SK_RECORD = 3, SK_READ = 4 };
enum { SK_REAL = 0, SK_INTEGER = 1, SK_BOOLEAN = 2 };
enum { SK_DONE = 0, SK_FMI_STATUS = 1, SK_STOPPED = 2 };
enum { SK_WARNING = 1 }; /* fmi2Warning: the Python side logs it and the call sequence goes on */

/* Mirrored by cosim.kernel._Component (ctypes): keep the two in step. */
typedef struct {
    void *component;
    sk_do_step_fn do_step;
    sk_get_real_fn get_real;
    sk_set_real_fn set_real;
    const sk_vr *in_refs;
    const int64_t *src_idx;  /* into space */
    const double *factor;
    const double *offset;
    double *in_values;       /* the component's inputs slice of space */
    const sk_vr *out_refs;
    double *out_values;      /* the component's outputs slice of space */
    int64_t n_in;
    int64_t n_out;
    int64_t affine;          /* nonzero: apply factor and offset */
    double seconds[3];       /* accumulated when timing: SET (with the gather), STEP, GET */
    int64_t calls[3];
    /* Integer and Boolean ports: the last n_in_int + n_in_bool inputs and n_out_int + n_out_bool
       outputs (Integer first), moved through scratch ints */
    sk_set_int_fn set_integer;
    sk_set_int_fn set_boolean;
    sk_get_int_fn get_integer;
    sk_get_int_fn get_boolean;
    int64_t n_in_int, n_in_bool, n_out_int, n_out_bool;
    int32_t *scratch;        /* max(n_in, n_out) ints */
    int64_t failed;          /* the typed call whose status was returned: SK_REAL, SK_INTEGER, SK_BOOLEAN */
} sk_component;

/* Mirrored by cosim.kernel._Read: recorded variables read only on recording steps. */
typedef struct {
    void *component;
    void *get;               /* fmi2GetReal, fmi2GetInteger or fmi2GetBoolean */
    int64_t type;            /* SK_REAL, SK_INTEGER, SK_BOOLEAN */
    const sk_vr *refs;
    int64_t n;
    int32_t *scratch;        /* n ints for SK_INTEGER / SK_BOOLEAN */
    double *values;          /* n doubles: the record's extra columns */
} sk_read;

typedef struct {
    int32_t kind;
    int32_t comp;            /* component index; for SK_READ the read's index */
} sk_op;

/* The head of cosim.blackbox.BoxStruct, in memory a supervising process still maps when
 * this one dies: what was in progress (component, operation kind, step). */
typedef struct {
    int32_t comp;
    int32_t func;
    int64_t step;
} sk_box;

/* Mirrored by cosim.kernel._Plan. */
typedef struct {
    sk_component *comps;
    const sk_op *ops;
    int64_t n_ops;
    double start;
    double h;
    const double *space;
    const int64_t *rec_idx;  /* >= 0: index into space; < 0: -1 - index into extra */
    int64_t n_rec;
    sk_read *reads;
    const double *extra;     /* the reads' values, contiguous */
    int64_t decimation;
    double *rows;            /* (max_rows, n_rec), C order */
    int64_t max_rows;
    const volatile int32_t *stop; /* set by the SIGINT handler: return after this step */
    int64_t timing;
    sk_box *box;             /* never NULL: written before every FMI call (plain stores) */
    volatile int64_t *row_count; /* NULL, or the rows written so far by this call, stored after each
                                    row: rows live in a file-backed mapping that outlives a crash */
} sk_plan;

typedef struct {
    int64_t step;   /* SK_FMI_STATUS: the step of the failing call; else the next step to do */
    int64_t op;     /* SK_FMI_STATUS: index of the failing operation; else -1 */
    int64_t status; /* SK_FMI_STATUS: what the FMI function returned */
    int64_t rows;   /* rows written to plan->rows by this call */
} sk_result;

static double now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* fmi2SetInteger / fmi2SetBoolean of n values of in (exact integers; Boolean: nonzero). */
static int put_ints(sk_component *c, sk_set_int_fn set, const sk_vr *refs, const double *in, int64_t n, int boolean) {
    for (int64_t k = 0; k < n; ++k) c->scratch[k] = boolean ? in[k] != 0.0 : (int32_t)in[k];
    return set(c->component, refs, (size_t)n, c->scratch);
}

/* fmi2GetInteger / fmi2GetBoolean of n values into out (as doubles; Boolean 0.0 / 1.0). */
static int take_ints(sk_component *c, sk_get_int_fn get, const sk_vr *refs, double *out, int64_t n, int boolean) {
    int status = get(c->component, refs, (size_t)n, c->scratch);
    for (int64_t k = 0; k < n; ++k) out[k] = boolean ? (c->scratch[k] != 0 ? 1.0 : 0.0) : (double)c->scratch[k];
    return status;
}

/* The Real call, then the Integer and Boolean ones (each only if it has values), as the Python
   loop makes them: stop at the first status worse than a warning, else return the worst. */
static int typed_calls(sk_component *c, int setting, const sk_vr *refs, double *values, int64_t n,
                       int64_t n_int, int64_t n_bool) {
    const int64_t n_real = n - n_int - n_bool;
    const int64_t count[3] = {n_real, n_int, n_bool};
    int worst = 0;
    int64_t pos = 0;
    c->failed = SK_REAL;
    for (int kind = SK_REAL; kind <= SK_BOOLEAN; ++kind) {
        int status;
        if (count[kind] == 0) continue;
        if (kind == SK_REAL)
            status = setting ? c->set_real(c->component, refs, (size_t)n_real, values)
                             : c->get_real(c->component, refs, (size_t)n_real, values);
        else if (setting)
            status = put_ints(c, kind == SK_INTEGER ? c->set_integer : c->set_boolean, refs + pos, values + pos,
                              count[kind], kind == SK_BOOLEAN);
        else
            status = take_ints(c, kind == SK_INTEGER ? c->get_integer : c->get_boolean, refs + pos, values + pos,
                               count[kind], kind == SK_BOOLEAN);
        pos += count[kind];
        if (status > worst) {
            worst = status;
            c->failed = kind;
        }
        if (status > SK_WARNING) break;
    }
    return worst;
}

static int set_inputs(const sk_plan *p, sk_component *c) {
    const double *space = p->space;
    double *in = c->in_values;
    const int64_t *src = c->src_idx;
    if (c->affine) {
        for (int64_t k = 0; k < c->n_in; ++k) {
            double x = space[src[k]] * c->factor[k]; /* rounded, as numpy.multiply */
            in[k] = x + c->offset[k];                /* then rounded again, as numpy.add */
        }
    } else {
        for (int64_t k = 0; k < c->n_in; ++k) in[k] = space[src[k]];
    }
    if (c->n_in_int == 0 && c->n_in_bool == 0) return c->set_real(c->component, c->in_refs, (size_t)c->n_in, in);
    return typed_calls(c, 1, c->in_refs, in, c->n_in, c->n_in_int, c->n_in_bool);
}

static int run_op(const sk_plan *p, sk_op op, double t) {
    sk_component *c = &p->comps[op.comp];
    double t0 = p->timing ? now() : 0.0;
    int status;
    p->box->comp = op.comp;
    p->box->func = op.kind;
    switch (op.kind) {
    case SK_SET:
        status = set_inputs(p, c);
        break;
    case SK_STEP:
        status = c->do_step(c->component, t, p->h, 1);
        break;
    default:
        if (c->n_out_int == 0 && c->n_out_bool == 0)
            status = c->get_real(c->component, c->out_refs, (size_t)c->n_out, c->out_values);
        else
            status = typed_calls(c, 0, c->out_refs, c->out_values, c->n_out, c->n_out_int, c->n_out_bool);
        break;
    }
    if (p->timing) {
        c->seconds[op.kind] += now() - t0;
        c->calls[op.kind] += 1;
    }
    return status;
}

static int read_values(const sk_read *rd) {
    if (rd->type == SK_REAL) return ((sk_get_real_fn)rd->get)(rd->component, rd->refs, (size_t)rd->n, rd->values);
    int status = ((sk_get_int_fn)rd->get)(rd->component, rd->refs, (size_t)rd->n, rd->scratch);
    for (int64_t k = 0; k < rd->n; ++k) {
        int v = rd->scratch[k];
        rd->values[k] = rd->type == SK_BOOLEAN ? (v ? 1.0 : 0.0) : (double)v;
    }
    return status;
}

static void record_row(const sk_plan *p, double *row) {
    for (int64_t j = 0; j < p->n_rec; ++j) {
        int64_t i = p->rec_idx[j];
        row[j] = i >= 0 ? p->space[i] : p->extra[-1 - i];
    }
}

/* Steps n0 .. n1-1 (at most max_rows of them), starting step n0 at operation op0. */
int sk_run(const sk_plan *p, int64_t n0, int64_t op0, int64_t n1, sk_result *r) {
    int64_t rows = 0;
    if (n1 - n0 > p->max_rows) n1 = n0 + p->max_rows; /* at most one row per step */
    r->op = -1;
    r->status = 0;
    for (int64_t n = n0; n < n1; ++n) {
        const double t = p->start + (double)n * p->h;
        p->box->step = n;
        for (int64_t k = n == n0 ? op0 : 0; k < p->n_ops; ++k) {
            const sk_op op = p->ops[k];
            int status;
            if (op.kind >= SK_RECORD) {
                if ((n + 1) % p->decimation != 0) continue;
                if (op.kind == SK_RECORD) {
                    record_row(p, p->rows + rows * p->n_rec);
                    ++rows;
                    if (p->row_count != NULL) *p->row_count = rows;
                    continue;
                }
                p->box->comp = op.comp;
                p->box->func = SK_READ;
                status = read_values(&p->reads[op.comp]);
            } else {
                status = run_op(p, op, t);
            }
            if (status != 0) {
                r->step = n;
                r->op = k;
                r->status = status;
                r->rows = rows;
                return SK_FMI_STATUS;
            }
        }
        if (p->stop != NULL && *p->stop) {
            r->step = n + 1;
            r->rows = rows;
            return SK_STOPPED;
        }
    }
    r->step = n1;
    r->rows = rows;
    return SK_DONE;
}

/* ---------------------------------------------------------------------------------------------
 * FMI 3.0 slaves (cosim/slave3.py): adapters with the fmi2 signatures above, so the loop is the
 * same for both versions. A component's "component" pointer is then an sk_fmi3 and its function
 * pointers are these adapters, each making exactly one FMI 3.0 call (the Python loop's call):
 * fmi3DoStep (noSetFMUStatePriorToCurrentPoint as given; terminateSimulation or earlyReturn set
 * adds SK3_STOP to the status, for the Python side to raise), fmi3Get/SetFloat64, Int32 and
 * Boolean of scalars (nValues = nValueReferences). Booleans (C bool) go through x->bools.
 */
#include <stdbool.h>

enum { SK3_STOP = 16 };

typedef int (*sk3_do_step_fn)(void *, double, double, bool, bool *, bool *, bool *, double *);
typedef int (*sk3_get_f64_fn)(void *, const sk_vr *, size_t, double *, size_t);
typedef int (*sk3_set_f64_fn)(void *, const sk_vr *, size_t, const double *, size_t);
typedef int (*sk3_get_i32_fn)(void *, const sk_vr *, size_t, int32_t *, size_t);
typedef int (*sk3_set_i32_fn)(void *, const sk_vr *, size_t, const int32_t *, size_t);
typedef int (*sk3_get_bool_fn)(void *, const sk_vr *, size_t, bool *, size_t);
typedef int (*sk3_set_bool_fn)(void *, const sk_vr *, size_t, const bool *, size_t);

/* Mirrored by cosim.slave3._Adapter. */
typedef struct {
    void *instance;
    sk3_do_step_fn do_step;
    sk3_get_f64_fn get_float64;
    sk3_set_f64_fn set_float64;
    sk3_get_i32_fn get_int32;
    sk3_set_i32_fn set_int32;
    sk3_get_bool_fn get_boolean;
    sk3_set_bool_fn set_boolean;
    bool *bools;             /* n_bools scratch Booleans */
    int64_t n_bools;
    int64_t terminate;       /* the last fmi3DoStep's terminateSimulation */
    int64_t early_return;    /* ... and earlyReturn */
    double last_successful_time;
} sk_fmi3;

static int sk3_do_step(void *a, double t, double h, int no_set_prior) {
    sk_fmi3 *x = a;
    bool event = false, terminate = false, early = false;
    double last = t + h;
    int status = x->do_step(x->instance, t, h, no_set_prior != 0, &event, &terminate, &early, &last);
    x->terminate = terminate;
    x->early_return = early;
    x->last_successful_time = last;
    return (status <= SK_WARNING && (terminate || early)) ? status | SK3_STOP : status;
}

static int sk3_get_real(void *a, const sk_vr *vr, size_t n, double *v) {
    sk_fmi3 *x = a;
    return x->get_float64(x->instance, vr, n, v, n);
}

static int sk3_set_real(void *a, const sk_vr *vr, size_t n, const double *v) {
    sk_fmi3 *x = a;
    return x->set_float64(x->instance, vr, n, v, n);
}

static int sk3_get_int(void *a, const sk_vr *vr, size_t n, int *v) {
    sk_fmi3 *x = a;
    return x->get_int32(x->instance, vr, n, (int32_t *)v, n);
}

static int sk3_set_int(void *a, const sk_vr *vr, size_t n, const int *v) {
    sk_fmi3 *x = a;
    return x->set_int32(x->instance, vr, n, (const int32_t *)v, n);
}

static int sk3_get_bool(void *a, const sk_vr *vr, size_t n, int *v) {
    sk_fmi3 *x = a;
    if ((int64_t)n > x->n_bools) return 3; /* fmi3Error: never with the Python side's sizing */
    int status = x->get_boolean(x->instance, vr, n, x->bools, n);
    for (size_t k = 0; k < n; ++k) v[k] = x->bools[k] ? 1 : 0;
    return status;
}

static int sk3_set_bool(void *a, const sk_vr *vr, size_t n, const int *v) {
    sk_fmi3 *x = a;
    if ((int64_t)n > x->n_bools) return 3;
    for (size_t k = 0; k < n; ++k) x->bools[k] = v[k] != 0;
    return x->set_boolean(x->instance, vr, n, x->bools, n);
}

/* The adapters' addresses: 0 doStep, 1 getReal, 2 setReal, 3 getInteger, 4 setInteger,
   5 getBoolean, 6 setBoolean. */
void *sk3_adapter(int which) {
    switch (which) {
    case 0: return (void *)sk3_do_step;
    case 1: return (void *)sk3_get_real;
    case 2: return (void *)sk3_set_real;
    case 3: return (void *)sk3_get_int;
    case 4: return (void *)sk3_set_int;
    case 5: return (void *)sk3_get_bool;
    case 6: return (void *)sk3_set_bool;
    default: return NULL;
    }
}

/* The size of the structs, so the Python side can check its mirror. */
int64_t sk_sizeof(int which) {
    switch (which) {
    case 0: return (int64_t)sizeof(sk_component);
    case 1: return (int64_t)sizeof(sk_op);
    case 2: return (int64_t)sizeof(sk_plan);
    case 3: return (int64_t)sizeof(sk_result);
    case 5: return (int64_t)sizeof(sk_fmi3);
    default: return (int64_t)sizeof(sk_read);
    }
}
