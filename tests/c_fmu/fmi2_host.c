/*
 * A minimal FMI 2.0 co-simulation host in C, as a C tool would load our FMUs
 * (tests/test_c_host.py compiles and runs it). No Python anywhere in it.
 *
 *   fmi2_host run     STEPS DIR...   every FMU (unpacked in DIR) in this one process, two
 *                                    instances each, the whole FMI 2.0 CS sequence, then a
 *                                    second instantiation, then dlclose
 *   fmi2_host threads STEPS DIR      two host threads stepping two instances at once
 *   fmi2_host missing DIR            expects fmi2Instantiate to return NULL
 *
 * Every log message is printed as "LOG <status> <instance>: <message>". Exit 0 on
 * success; a failing check prints "FAIL ..." and exits 1.
 * HOST_URI=short passes the resource location as file:/path instead of file:///path.
 */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#include "fmi2_host_common.h"

typedef struct {
    Fmu *fmu;
    fmi2Component c;
    int n;           /* next step index */
    double h;
    double out[MAX_VARS];
} Instance;

static fmi2Component instantiate(Fmu *f, const char *name) {
    fmi2Component c = f->instantiate(name, fmi2CoSimulation, f->guid, f->uri, &callbacks, fmi2False, fmi2False);
    if (!c) fail("%s: fmi2Instantiate(%s) returned NULL", f->id, f->uri);
    return c;
}

static void start(Instance *in, Fmu *f, const char *name) {
    in->fmu = f;
    in->n = 0;
    in->h = 1e-3;
    in->c = instantiate(f, name);
    CHECK(f->setup(in->c, fmi2False, 0.0, 0.0, fmi2True, 1.0));
    CHECK(f->enter_init(in->c));
    double zeros[MAX_VARS] = {0};
    if (f->n_in) CHECK(f->set_real(in->c, f->in, f->n_in, zeros));
    if (f->n_out) CHECK(f->get_real(in->c, f->out, f->n_out, in->out));
    CHECK(f->exit_init(in->c));
}

/* one step with deterministic inputs; outputs into in->out */
static void step(Instance *in) {
    Fmu *f = in->fmu;
    double u[MAX_VARS];
    for (size_t i = 0; i < f->n_in; ++i) u[i] = 1e-5 * sin(0.1 * in->n + (double)i);
    if (f->n_in) CHECK(f->set_real(in->c, f->in, f->n_in, u));
    CHECK(f->do_step(in->c, in->n * in->h, in->h, fmi2True));
    if (f->n_out) CHECK(f->get_real(in->c, f->out, f->n_out, in->out));
    for (size_t i = 0; i < f->n_out; ++i)
        if (!isfinite(in->out[i])) fail("%s: output %u not finite", f->id, (unsigned)f->out[i]);
    ++in->n;
}

static void run_steps(Instance *in, int steps, double *trace) {
    for (int k = 0; k < steps; ++k) {
        step(in);
        if (trace) memcpy(trace + (size_t)k * in->fmu->n_out, in->out, in->fmu->n_out * sizeof(double));
    }
}

static void same(const double *a, const double *b, size_t n, const char *what) {
    if (memcmp(a, b, n * sizeof(double)) != 0) fail("%s: traces differ", what);
}

/* get/set/serialize/deserialize/free FMU state: resuming from it repeats the run exactly */
static void check_state(Instance *in, int steps) {
    Fmu *f = in->fmu;
    size_t n = (size_t)steps * (f->n_out ? f->n_out : 1);
    double *first = calloc(n, sizeof(double)), *again = calloc(n, sizeof(double));
    fmi2FMUstate state = NULL, copy = NULL;
    int n0 = in->n;
    CHECK(f->get_state(in->c, &state));
    run_steps(in, steps, first);
    CHECK(f->set_state(in->c, state));
    in->n = n0;
    run_steps(in, steps, again);
    same(first, again, n, "set FMU state");
    size_t size = 0;
    CHECK(f->state_size(in->c, state, &size));
    fmi2Byte *bytes = malloc(size);
    CHECK(f->serialize(in->c, state, bytes, size));
    CHECK(f->deserialize(in->c, bytes, size, &copy));
    free(bytes);
    CHECK(f->set_state(in->c, copy));
    in->n = n0;
    run_steps(in, steps, again);
    same(first, again, n, "deserialized FMU state");
    CHECK(f->free_state(in->c, &state));
    CHECK(f->free_state(in->c, &copy));
    if (state || copy) fail("fmi2FreeFMUstate did not reset the pointer");
    free(first);
    free(again);
}

static void finish(Instance *in) {
    CHECK(in->fmu->terminate(in->c));
    in->fmu->free_instance(in->c);
    in->c = NULL;
}

static int cmd_run(int steps, int n, char **dirs) {
    Fmu *fmus = calloc((size_t)n, sizeof(Fmu));
    Instance *a = calloc((size_t)n, sizeof(Instance)), *b = calloc((size_t)n, sizeof(Instance));
    for (int i = 0; i < n; ++i) {
        load(&fmus[i], dirs[i]);
        start(&a[i], &fmus[i], "first");
        start(&b[i], &fmus[i], "second");
    }
    for (int k = 0; k < steps; ++k)  /* all instances of all FMUs, interleaved */
        for (int i = 0; i < n; ++i) { step(&a[i]); step(&b[i]); }
    for (int i = 0; i < n; ++i) {
        same(a[i].out, b[i].out, fmus[i].n_out, "two instances of one FMU");
        check_state(&a[i], 5);
        CHECK(fmus[i].reset(b[i].c));
        finish(&a[i]);
        fmus[i].free_instance(b[i].c); /* reset: Instantiated, where fmi2Terminate is illegal */
        b[i].c = NULL;
        start(&a[i], &fmus[i], "again"); /* instantiate again after freeing */
        run_steps(&a[i], 3, NULL);
        finish(&a[i]);
        printf("OK %s %zu inputs %zu outputs\n", fmus[i].id, fmus[i].n_in, fmus[i].n_out);
    }
    for (int i = 0; i < n; ++i)
        if (dlclose(fmus[i].lib) != 0) fail("dlclose: %s", dlerror());
    free(fmus); free(a); free(b);
    return 0;
}

typedef struct { Fmu *fmu; int steps; const char *name; double out[MAX_VARS]; } Job;

static void *thread_main(void *arg) {
    Job *job = arg;
    Instance in;
    start(&in, job->fmu, job->name);
    run_steps(&in, job->steps, NULL);
    memcpy(job->out, in.out, sizeof in.out);
    finish(&in);
    return NULL;
}

static int cmd_threads(int steps, const char *dir) {
    Fmu f;
    load(&f, dir);
    Job jobs[2] = {{&f, steps, "thread1", {0}}, {&f, steps, "thread2", {0}}};
    pthread_t threads[2];
    for (int i = 0; i < 2; ++i)
        if (pthread_create(&threads[i], NULL, thread_main, &jobs[i]) != 0) fail("pthread_create");
    for (int i = 0; i < 2; ++i) pthread_join(threads[i], NULL);
    same(jobs[0].out, jobs[1].out, f.n_out, "two threads");
    printf("OK %s threads\n", f.id);
    dlclose(f.lib);
    return 0;
}

static int cmd_missing(const char *dir) {
    Fmu f;
    load(&f, dir);
    fmi2Component c = f.instantiate("probe", fmi2CoSimulation, f.guid, f.uri, &callbacks, fmi2False, fmi2False);
    if (c != NULL) fail("fmi2Instantiate succeeded");
    printf("NULL %d\n", n_errors_logged);
    dlclose(f.lib);
    return 0;
}

int main(int argc, char **argv) {
    setvbuf(stdout, NULL, _IOLBF, 0);
    if (argc >= 4 && strcmp(argv[1], "run") == 0) return cmd_run(atoi(argv[2]), argc - 3, argv + 3);
    if (argc == 4 && strcmp(argv[1], "threads") == 0) return cmd_threads(atoi(argv[2]), argv[3]);
    if (argc == 3 && strcmp(argv[1], "missing") == 0) return cmd_missing(argv[2]);
    fprintf(stderr, "usage: %s run STEPS DIR... | threads STEPS DIR | missing DIR\n", argv[0]);
    return 2;
}
