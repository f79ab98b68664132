/*
 * A hostile or careless FMI 2.0 host in C (tests/test_fmu_strict.py compiles and runs it):
 * every case runs in a forked child with a timeout, so a crash, an exit or a hang of
 * the FMU is a failed case, not a failed host.
 *
 *   fmi2_fuzz cases DIR [CASE...]   the cases (default: all) on the FMU unpacked in DIR;
 *                                   prints "PASS <case>" or "FAIL <case>: <why>" per case
 *   fmi2_fuzz table DIR             the FMI 2.0 state machine: every function in every state
 *   fmi2_fuzz instantiate DIR URI NAME   fmi2Instantiate with this URI and instance name;
 *                                   prints "NULL" or "INSTANCE", and the last message
 *   fmi2_fuzz bench DIR STEPS       doStep cost [us] from the main thread and a worker thread
 *   fmi2_fuzz compare DIR OTHER STEPS   doStep cost [us] of two builds of one FMU, loaded in one
 *                                   process and stepped in alternating rounds (an A/B of a change)
 *
 * The parent starts Python once (one instance, freed) before forking, so each child
 * begins with a warm interpreter. Exit status: 0 if every case passed.
 * CASE_TIMEOUT (seconds, default 60) bounds each case.
 */
#define _POSIX_C_SOURCE 200809L
#include <math.h>
#include <signal.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include "fmi2_host_common.h"

static Fmu fmu;
static const double H = 1e-3;

static fmi2Component new_instance(const char *name) {
    return fmu.instantiate(name, fmi2CoSimulation, fmu.guid, fmu.uri, &callbacks, fmi2False, fmi2False);
}

/* an instance in Initialization Mode / after ExitInit / after one step */
static fmi2Component in_init(void) {
    fmi2Component c = new_instance("fuzz");
    if (!c) fail("fmi2Instantiate returned NULL");
    CHECK(fmu.setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    CHECK(fmu.enter_init(c));
    return c;
}
static fmi2Component stepping(int steps) {
    fmi2Component c = in_init();
    CHECK(fmu.exit_init(c));
    for (int n = 0; n < steps; ++n) CHECK(fmu.do_step(c, n * H, H, fmi2True));
    return c;
}

/* `call` must give fmi2Error and log an error message (counted by the logger) */
static int expect_error(const char *what, fmi2Status status, int errors_before) {
    if (status != fmi2Error) {
        printf("  %s: status %d, expected fmi2Error (3)\n", what, (int)status);
        return 1;
    }
    if (n_errors_logged <= errors_before) {
        printf("  %s: fmi2Error without an error message\n", what);
        return 1;
    }
    return 0;
}
#define EXPECT_ERROR(call) (errors = n_errors_logged, bad += expect_error(#call, (call), errors))

/* ------------------------------------------------------------------ cases */
static int case_crafted_pickle(void) {
    /* protocol-0 pickle of sys.exit(7): the host exited with status 7 when states were pickled */
    static const char pickle[] = "csys\nexit\n(I7\ntR.";
    fmi2Component c = stepping(1);
    fmi2FMUstate s = NULL;
    int errors, bad = 0;
    EXPECT_ERROR(fmu.deserialize(c, (const fmi2Byte *)pickle, sizeof pickle - 1, &s));
    if (s != NULL) { printf("  a state was made from a pickle\n"); ++bad; }
    CHECK(fmu.do_step(c, H, H, fmi2True)); /* a refused state leaves the instance usable */
    fmu.free_instance(c);
    return bad;
}

static int case_random_bytes(void) {
    fmi2Component c = stepping(1);
    int errors, bad = 0;
    unsigned seed = 12345;
    for (size_t size = 0; size < 4096; size = size * 2 + 1) {
        fmi2Byte *bytes = malloc(size + 1);
        for (size_t i = 0; i < size; ++i) bytes[i] = (fmi2Byte)(rand_r(&seed) & 0xFF);
        fmi2FMUstate s = NULL;
        EXPECT_ERROR(fmu.deserialize(c, bytes, size, &s));
        free(bytes);
    }
    fmu.free_instance(c);
    return bad;
}

/* serialized state of an instance after `steps` steps (malloc'd, size in *size) */
static fmi2Byte *serialized(fmi2Component c, size_t *size) {
    fmi2FMUstate s = NULL;
    CHECK(fmu.get_state(c, &s));
    CHECK(fmu.state_size(c, s, size));
    fmi2Byte *bytes = malloc(*size);
    CHECK(fmu.serialize(c, s, bytes, *size));
    CHECK(fmu.free_state(c, &s));
    return bytes;
}

static int case_truncated_and_corrupted(void) {
    fmi2Component c = stepping(2);
    size_t size = 0;
    fmi2Byte *bytes = serialized(c, &size);
    int errors, bad = 0;
    for (size_t cut = 0; cut < size; cut += 1 + size / 97) {
        fmi2FMUstate s = NULL;
        EXPECT_ERROR(fmu.deserialize(c, bytes, cut, &s));
    }
    for (size_t at = 0; at < size; at += 1 + size / 53) { /* every flipped byte is noticed */
        fmi2FMUstate s = NULL;
        bytes[at] ^= 0x5A;
        EXPECT_ERROR(fmu.deserialize(c, bytes, size, &s));
        bytes[at] ^= 0x5A;
    }
    fmi2FMUstate s = NULL; /* and the intact bytes are a state */
    CHECK(fmu.deserialize(c, bytes, size, &s));
    CHECK(fmu.set_state(c, s));
    CHECK(fmu.free_state(c, &s));
    CHECK(fmu.do_step(c, 2 * H, H, fmi2True));
    free(bytes);
    fmu.free_instance(c);
    return bad;
}

static int case_null_state_arguments(void) {
    fmi2Component c = stepping(1);
    fmi2FMUstate s = NULL;
    size_t size = 0;
    fmi2Byte byte = 0;
    int errors, bad = 0;
    CHECK(fmu.get_state(c, &s));
    EXPECT_ERROR(fmu.get_state(c, NULL));
    EXPECT_ERROR(fmu.set_state(c, NULL));
    EXPECT_ERROR(fmu.state_size(c, s, NULL));
    EXPECT_ERROR(fmu.state_size(c, NULL, &size));
    EXPECT_ERROR(fmu.serialize(c, s, NULL, 10));
    EXPECT_ERROR(fmu.serialize(c, NULL, &byte, 1));
    EXPECT_ERROR(fmu.serialize(c, s, &byte, 1)); /* buffer too small */
    EXPECT_ERROR(fmu.deserialize(c, NULL, 10, &s));
    EXPECT_ERROR(fmu.deserialize(c, &byte, 1, NULL));
    EXPECT_ERROR(fmu.free_state(c, NULL));
    CHECK(fmu.free_state(c, &s));
    CHECK(fmu.do_step(c, H, H, fmi2True));
    fmu.free_instance(c);
    return bad;
}

/* every Integer parameter one past its declared max: refused at ExitInit, promptly */
static int case_parameters_beyond_max(void) {
    int errors, bad = 0;
    for (size_t i = 0; i < fmu.n_int_params; ++i) {
        fmi2Integer values[] = {(fmi2Integer)(fmu.int_max[i] + 1), 2147483647};
        for (int k = 0; k < 2; ++k) {
            fmi2Component c = in_init();
            CHECK(fmu.set_integer(c, &fmu.int_param[i], 1, &values[k]));
            EXPECT_ERROR(fmu.exit_init(c));
            EXPECT_ERROR(fmu.do_step(c, 0.0, H, fmi2True));
            fmu.free_instance(c);
        }
    }
    return bad;
}

static int case_bad_step_arguments(void) {
    const double cases[][2] = {{H, 0.0}, {H, -1e-3}, {123.0, -INFINITY}, {H, NAN}, {NAN, H},
                               {H, INFINITY}, {INFINITY, H}, {-INFINITY, H}};
    int errors, bad = 0;
    for (size_t k = 0; k < sizeof cases / sizeof cases[0]; ++k) {
        fmi2Component c = stepping(1);
        EXPECT_ERROR(fmu.do_step(c, cases[k][0], cases[k][1], fmi2True));
        fmu.free_instance(c);
        c = stepping(0); /* the first step too */
        EXPECT_ERROR(fmu.do_step(c, cases[k][0], cases[k][1], fmi2True));
        fmu.free_instance(c);
    }
    return bad;
}

/* ElevatorDynamics integrates: a step must start at its own time */
static int case_step_off_time(void) {
    if (strncmp(fmu.id, "ElevatorDynamics", 16) != 0) return 0; /* and its native build */
    const double starts[] = {123.0, 0.0, 5 * H, H + 1e-7};
    int errors, bad = 0;
    for (size_t k = 0; k < sizeof starts / sizeof starts[0]; ++k) {
        fmi2Component c = stepping(1);
        EXPECT_ERROR(fmu.do_step(c, starts[k], H, fmi2True));
        fmu.free_instance(c);
        c = stepping(1);
        EXPECT_ERROR(fmu.do_step(c, starts[k], 1e-12, fmi2True)); /* a sliver elsewhere */
        fmu.free_instance(c);
    }
    return bad;
}

static int case_fixed_parameter_after_init(void) {
    if (!fmu.has_fixed_real) return 0;
    int errors, bad = 0;
    fmi2Component c = stepping(1);
    double value = 1.0;
    EXPECT_ERROR(fmu.set_real(c, &fmu.fixed_real, 1, &value));
    fmu.free_instance(c);
    c = in_init(); /* before: allowed */
    CHECK(fmu.get_real(c, &fmu.fixed_real, 1, &value));
    CHECK(fmu.set_real(c, &fmu.fixed_real, 1, &value));
    fmu.free_instance(c);
    return bad;
}

static int case_illegal_sequences(void) {
    int errors, bad = 0;
    fmi2Component c = stepping(1);
    CHECK(fmu.terminate(c));
    EXPECT_ERROR(fmu.do_step(c, H, H, fmi2True));
    EXPECT_ERROR(fmu.terminate(c));
    fmu.free_instance(c);
    c = new_instance("fuzz");
    EXPECT_ERROR(fmu.exit_init(c));
    CHECK(fmu.enter_init(c));
    EXPECT_ERROR(fmu.enter_init(c));
    EXPECT_ERROR(fmu.setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    CHECK(fmu.exit_init(c));
    EXPECT_ERROR(fmu.setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    EXPECT_ERROR(fmu.cancel_step(c));
    fmu.free_instance(c);
    return bad;
}

/* each message fits a 1000-byte buffer (FMI4cpp formats into one) */
static int case_long_messages(void) {
    char name[3000];
    memset(name, 'x', sizeof name - 1);
    name[sizeof name - 1] = '\0';
    for (int i = 0; i < 600; ++i) memcpy(name + 1 + 4 * i, "%s\xc3\xa4", 4); /* '%' and 2-byte UTF-8 */
    fmi2Component c = fmu.instantiate(name, fmi2CoSimulation, fmu.guid, fmu.uri, &callbacks, fmi2False, fmi2False);
    if (!c) fail("fmi2Instantiate returned NULL");
    int bad = 0;
    if (fmu.do_step(c, 0.0, H, fmi2True) != fmi2Error) { printf("  doStep in Instantiated: not fmi2Error\n"); ++bad; }
    if (fmu.do_step(c, 0.0, H, fmi2True) != fmi2Error) ++bad;
    fmu.free_instance(c);
    if (n_long_messages) { printf("  %d messages longer than 999 bytes\n", n_long_messages); ++bad; }
    /* cut on a UTF-8 boundary: the message ends with a whole character (then "...") */
    size_t n = strlen(last_message);
    if (n < 3 || strcmp(last_message + n - 3, "...") != 0) { printf("  not cut: %s\n", last_message); ++bad; }
    else {
        const unsigned char *s = (const unsigned char *)last_message;
        size_t i = n - 3, start = i;
        while (start > 0 && (s[start - 1] & 0xC0) == 0x80) --start;
        if (start > 0 && s[start - 1] >= 0xC0 && i - (start - 1) != 2) { printf("  cut inside a character\n"); ++bad; }
    }
    return bad;
}

/* a host logger that takes a host mutex, while another host thread holds that mutex and
 * calls the FMU: with messages logged while the GIL is held, this deadlocks */
static pthread_mutex_t host_mutex = PTHREAD_MUTEX_INITIALIZER;
static volatile int stop_threads = 0;

static void *holder(void *arg) {
    fmi2Component c = arg;
    double y;
    while (!stop_threads) {
        pthread_mutex_lock(&host_mutex);
        fmu.get_real(c, fmu.out, fmu.n_out ? 1 : 0, &y);
        pthread_mutex_unlock(&host_mutex);
    }
    return NULL;
}

static void *chatter(void *arg) {
    fmi2Component c = arg;
    fmi2ValueReference nowhere = 999999;
    double y;
    while (!stop_threads) {
        fmu.get_real(c, &nowhere, 1, &y);        /* a message from Python */
        fmu.get_real(c, NULL, 1, &y);            /* a message from C */
        fmu.do_step(c, 0.0, -1.0, fmi2True);
    }
    return NULL;
}

static int case_locking_logger(void) {
    fmi2Component a = stepping(1), b = stepping(1);
    logger_takes = &host_mutex;
    pthread_t t1, t2;
    pthread_create(&t1, NULL, holder, a);
    pthread_create(&t2, NULL, chatter, b);
    struct timespec run = {1, 500 * 1000 * 1000}; /* both threads at it for 1.5 s */
    nanosleep(&run, NULL);
    stop_threads = 1;
    pthread_join(t1, NULL);
    pthread_join(t2, NULL);
    logger_takes = NULL;
    fmu.free_instance(a);
    fmu.free_instance(b);
    return n_errors_logged < 100; /* the chatter's messages arrived */
}

static int case_create_free_cycles(void) {
    for (int i = 0; i < 200; ++i) {
        fmi2Component c = stepping(i % 3);
        if (i % 2) CHECK(fmu.terminate(c));
        fmu.free_instance(c);
    }
    return 0;
}

typedef struct { const char *name; int (*run)(void); } Case;
static const Case CASES[] = {
    {"crafted_pickle", case_crafted_pickle},
    {"random_bytes", case_random_bytes},
    {"truncated_and_corrupted", case_truncated_and_corrupted},
    {"null_state_arguments", case_null_state_arguments},
    {"parameters_beyond_max", case_parameters_beyond_max},
    {"bad_step_arguments", case_bad_step_arguments},
    {"step_off_time", case_step_off_time},
    {"fixed_parameter_after_init", case_fixed_parameter_after_init},
    {"illegal_sequences", case_illegal_sequences},
    {"long_messages", case_long_messages},
    {"locking_logger", case_locking_logger},
    {"create_free_cycles", case_create_free_cycles},
};
#define N_CASES (sizeof CASES / sizeof CASES[0])

/* ------------------------------------------------------------------ the state machine table */
enum { ST_INSTANTIATED, ST_INIT, ST_STEP_COMPLETE, ST_TERMINATED, ST_ERROR, N_STATES };
static const char *const STATE_NAMES[N_STATES] = {"Instantiated", "InitializationMode", "StepComplete",
                                                  "Terminated", "Error"};

static fmi2Component in_state(int state) {
    fmi2Component c = new_instance("table");
    if (!c) fail("fmi2Instantiate returned NULL");
    if (state == ST_INSTANTIATED) return c;
    CHECK(fmu.setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    CHECK(fmu.enter_init(c));
    if (state == ST_INIT) return c;
    CHECK(fmu.exit_init(c));
    CHECK(fmu.do_step(c, 0.0, H, fmi2True));
    if (state == ST_TERMINATED) CHECK(fmu.terminate(c));
    double x = 1.0; /* a model error (a fixed parameter set after initialization) */
    if (state == ST_ERROR && (!fmu.has_fixed_real || fmu.set_real(c, &fmu.fixed_real, 1, &x) != fmi2Error)) {
        fmu.free_instance(c);
        return NULL; /* this FMU has no such error */
    }
    return c;
}

/* FMI 2.0 co-simulation (section 4.2.4), columns as STATE_NAMES */
typedef struct { const char *name; int allowed[N_STATES]; } Row;
static const Row TABLE[] = {
    {"fmi2SetDebugLogging", {1, 1, 1, 1, 1}},
    {"fmi2SetupExperiment", {1, 0, 0, 0, 0}},
    {"fmi2EnterInitializationMode", {1, 0, 0, 0, 0}},
    {"fmi2ExitInitializationMode", {0, 1, 0, 0, 0}},
    {"fmi2Terminate", {0, 0, 1, 0, 0}},
    {"fmi2Reset", {1, 1, 1, 1, 1}},
    {"fmi2GetReal", {0, 1, 1, 1, 1}},
    {"fmi2GetInteger", {0, 1, 1, 1, 1}},
    {"fmi2GetBoolean", {0, 1, 1, 1, 1}},
    {"fmi2GetString", {0, 1, 1, 1, 1}},
    {"fmi2SetReal", {1, 1, 1, 0, 0}},
    {"fmi2SetInteger", {1, 1, 1, 0, 0}},
    {"fmi2SetBoolean", {1, 1, 1, 0, 0}},
    {"fmi2SetString", {1, 1, 1, 0, 0}},
    {"fmi2GetFMUstate", {1, 1, 1, 1, 1}},
    {"fmi2SetFMUstate", {1, 1, 1, 1, 1}},
    {"fmi2FreeFMUstate", {1, 1, 1, 1, 1}},
    {"fmi2SerializedFMUstateSize", {1, 1, 1, 1, 1}},
    {"fmi2SerializeFMUstate", {1, 1, 1, 1, 1}},
    {"fmi2DeSerializeFMUstate", {1, 1, 1, 1, 1}},
    {"fmi2DoStep", {0, 0, 1, 0, 0}},
    {"fmi2CancelStep", {0, 0, 0, 0, 0}},
    {"fmi2GetStatus", {0, 0, 1, 1, 0}},
};
#define N_ROWS (sizeof TABLE / sizeof TABLE[0])

/* one call of row `r` with valid arguments (states and bytes from a donor instance) */
static fmi2Status call_row(size_t r, fmi2Component c, fmi2FMUstate donor, const fmi2Byte *bytes, size_t size) {
    fmi2ValueReference vr = fmu.n_out ? fmu.out[0] : 0, in = fmu.n_in ? fmu.in[0] : (fmu.n_out ? fmu.out[0] : 0);
    double x = 0.0;
    fmi2Integer i = 0;
    fmi2Boolean b = 0;
    fmi2String str = NULL;
    fmi2FMUstate s = NULL;
    fmi2Status st;
    size_t n = 0;
    fmi2Byte *buffer;
    switch (r) {
    case 0: return fmu.set_debug_logging(c, fmi2False, 0, NULL);
    case 1: return fmu.setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
    case 2: return fmu.enter_init(c);
    case 3: return fmu.exit_init(c);
    case 4: return fmu.terminate(c);
    case 5: return fmu.reset(c);
    case 6: return fmu.get_real(c, &vr, 1, &x);
    case 7: return fmu.get_integer(c, &vr, 0, &i); /* no Integer outputs: n = 0 still checks the state */
    case 8: return fmu.get_boolean(c, &vr, 0, &b);
    case 9: return fmu.get_string(c, &vr, 0, &str);
    case 10: return fmu.set_real(c, &in, fmu.n_in ? 1 : 0, &x);
    case 11: return fmu.set_integer(c, &vr, 0, &i);
    case 12: return fmu.set_boolean(c, &vr, 0, &b);
    case 13: return fmu.set_string(c, &vr, 0, &str);
    case 14: st = fmu.get_state(c, &s); if (s) fmu.free_state(c, &s); return st;
    case 15: return fmu.set_state(c, donor);
    case 16: return fmu.free_state(c, &s); /* *s NULL: nothing to free */
    case 17: return fmu.state_size(c, donor, &n);
    case 18: buffer = malloc(size); st = fmu.serialize(c, donor, buffer, size); free(buffer); return st;
    case 19: st = fmu.deserialize(c, bytes, size, &s); if (s) fmu.free_state(c, &s); return st;
    case 20: return fmu.do_step(c, H, H, fmi2True);
    case 21: return fmu.cancel_step(c);
    default: { fmi2Status pending; return fmu.get_status(c, fmi2DoStepStatus, &pending); }
    }
}

static int cmd_table(void) {
    fmi2Component donor_instance = in_state(ST_STEP_COMPLETE);
    fmi2FMUstate donor = NULL;
    CHECK(fmu.get_state(donor_instance, &donor));
    size_t size = 0;
    CHECK(fmu.state_size(donor_instance, donor, &size));
    fmi2Byte *bytes = malloc(size);
    CHECK(fmu.serialize(donor_instance, donor, bytes, size));
    int failures = 0;
    for (size_t r = 0; r < N_ROWS; ++r) {
        for (int state = 0; state < N_STATES; ++state) {
            fmi2Component c = in_state(state);
            if (c == NULL) {
                printf("SKIP %s in %s: the FMU does not reach it\n", TABLE[r].name, STATE_NAMES[state]);
                continue;
            }
            int errors = n_errors_logged;
            fmi2Status st = call_row(r, c, donor, bytes, size);
            char lower[1000]; /* "Illegal call sequence" (Reference FMUs) or "illegal call sequence" */
            for (size_t i = 0; i < sizeof lower; ++i)
                lower[i] = (char)(last_message[i] >= 'A' && last_message[i] <= 'Z' ? last_message[i] + 32
                                                                                   : last_message[i]);
            int said_illegal = n_errors_logged > errors && strstr(lower, "illegal call sequence") != NULL &&
                               strstr(last_message, TABLE[r].name) != NULL;
            int named = said_illegal && strstr(last_message, STATE_NAMES[state]) != NULL;
            int ok = TABLE[r].allowed[state] ? !said_illegal : (st == fmi2Error && said_illegal);
            printf("%s %s in %s: status %d%s\n", ok ? "PASS" : "FAIL", TABLE[r].name, STATE_NAMES[state], (int)st,
                   named ? " (illegal call sequence, state named)" : said_illegal ? " (illegal call sequence)" : "");
            failures += !ok;
            fmu.free_instance(c);
        }
    }
    fmu.free_state(donor_instance, &donor);
    fmu.free_instance(donor_instance);
    free(bytes);
    return failures != 0;
}

/* ------------------------------------------------------------------ forked cases */
static int run_forked(const char *name, int (*run)(void), int timeout) {
    fflush(stdout);
    pid_t pid = fork();
    if (pid < 0) fail("fork");
    if (pid == 0) {
        log_quiet = 1;
        int bad = run();
        fflush(stdout);
        _exit(bad ? 3 : 0);
    }
    int status = 0;
    struct timespec pause = {0, 20 * 1000 * 1000};
    for (int waited = 0; waitpid(pid, &status, WNOHANG) == 0; ++waited) {
        if (waited * 0.02 > timeout) {
            kill(pid, SIGKILL);
            waitpid(pid, &status, 0);
            printf("FAIL %s: hang (no return within %d s)\n", name, timeout);
            return 1;
        }
        nanosleep(&pause, NULL);
    }
    if (WIFSIGNALED(status)) { printf("FAIL %s: crash (signal %d)\n", name, WTERMSIG(status)); return 1; }
    if (WEXITSTATUS(status) == 3) { printf("FAIL %s: wrong results (above)\n", name); return 1; }
    if (WEXITSTATUS(status) != 0) { printf("FAIL %s: exit status %d\n", name, WEXITSTATUS(status)); return 1; }
    printf("PASS %s\n", name);
    return 0;
}

static int cmd_cases(int n, char **names, int timeout) {
    int failures = 0;
    for (size_t k = 0; k < N_CASES; ++k) {
        int wanted = n == 0;
        for (int i = 0; i < n; ++i) wanted |= strcmp(names[i], CASES[k].name) == 0;
        if (wanted) failures += run_forked(CASES[k].name, CASES[k].run, timeout);
    }
    return failures != 0;
}

static int cmd_instantiate(const char *uri, const char *name) {
    fmi2Component c = fmu.instantiate(name, fmi2CoSimulation, fmu.guid, uri, &callbacks, fmi2False, fmi2False);
    printf("%s\nMESSAGE %s\n", c ? "INSTANCE" : "NULL", last_message);
    if (c) fmu.free_instance(c);
    return 0;
}

/* ------------------------------------------------------------------ doStep cost per thread */
typedef struct { Fmu *f; fmi2Component c; int steps, start; double seconds; } Timing;

static double now(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static void *time_steps(void *arg) {
    Timing *t = arg;
    double t0 = now();
    for (int n = t->start; n < t->start + t->steps; ++n) CHECK(t->f->do_step(t->c, n * H, H, fmi2True));
    t->seconds = now() - t0;
    return NULL;
}

/* alternating rounds on one instance, main thread then a new worker thread per round */
static int cmd_bench(int steps) {
    fmi2Component c = stepping(0);
    int n = 0, rounds = 5;
    double main_s = 0.0, worker_s = 0.0;
    Timing warm = {&fmu, c, steps / 10 + 1, n, 0};
    time_steps(&warm);
    n += warm.steps;
    for (int r = 0; r < rounds; ++r) {
        Timing t = {&fmu, c, steps, n, 0};
        time_steps(&t);
        main_s += t.seconds;
        n += steps;
        Timing w = {&fmu, c, steps, n, 0};
        pthread_t thread;
        pthread_create(&thread, NULL, time_steps, &w);
        pthread_join(thread, NULL);
        worker_s += w.seconds;
        n += steps;
    }
    printf("BENCH %s main %.3f us worker %.3f us ratio %.2f\n", fmu.id, 1e6 * main_s / (rounds * steps),
           1e6 * worker_s / (rounds * steps), worker_s / main_s);
    CHECK(fmu.terminate(c));
    fmu.free_instance(c);
    return 0;
}

/* instance of `f` after ExitInit */
static fmi2Component started(Fmu *f, const char *name) {
    fmi2Component c = f->instantiate(name, fmi2CoSimulation, f->guid, f->uri, &callbacks, fmi2False, fmi2False);
    if (!c) fail("%s: fmi2Instantiate returned NULL", f->dir);
    CHECK(f->setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    CHECK(f->enter_init(c));
    CHECK(f->exit_init(c));
    return c;
}

/* this build and another of one FMU in one process, main thread, alternating rounds */
static int cmd_compare(const char *other_dir, int steps) {
    static Fmu other;
    load(&other, other_dir);
    Fmu *builds[2] = {&fmu, &other};
    fmi2Component c[2] = {started(&fmu, "this"), started(&other, "other")};
    double seconds[2] = {0.0, 0.0};
    int n = 0, rounds = 10;
    for (int r = -1; r < rounds; ++r, n += steps) { /* round -1 warms both up */
        for (int k = 0; k < 2; ++k) {
            int first = (r & 1) ? 1 - k : k; /* alternate which build goes first */
            Timing t = {builds[first], c[first], steps, n, 0};
            time_steps(&t);
            if (r >= 0) seconds[first] += t.seconds;
        }
    }
    printf("COMPARE %s this %.3f us other %.3f us ratio %.3f\n", fmu.id, 1e6 * seconds[0] / (rounds * steps),
           1e6 * seconds[1] / (rounds * steps), seconds[0] / seconds[1]);
    for (int k = 0; k < 2; ++k) {
        CHECK(builds[k]->terminate(c[k]));
        builds[k]->free_instance(c[k]);
    }
    return 0;
}

int main(int argc, char **argv) {
    setvbuf(stdout, NULL, _IOLBF, 0);
    if (argc < 3) {
        fprintf(stderr, "usage: %s cases DIR [CASE...] | table DIR | instantiate DIR URI NAME | bench DIR STEPS\n",
                argv[0]);
        return 2;
    }
    load(&fmu, argv[2]);
    const char *env = getenv("CASE_TIMEOUT");
    int timeout = env ? atoi(env) : 60;
    if (strcmp(argv[1], "instantiate") == 0 && argc == 5) return cmd_instantiate(argv[3], argv[4]);
    log_quiet = 1;
    fmi2Component warm = new_instance("warm"); /* Python started before any fork */
    if (!warm) fail("fmi2Instantiate returned NULL: %s", last_message);
    fmu.free_instance(warm);
    if (strcmp(argv[1], "cases") == 0) return cmd_cases(argc - 3, argv + 3, timeout);
    if (strcmp(argv[1], "table") == 0) return run_forked("table", cmd_table, timeout * 4);
    if (strcmp(argv[1], "bench") == 0 && argc == 4) return cmd_bench(atoi(argv[3]));
    if (strcmp(argv[1], "compare") == 0 && argc == 5) return cmd_compare(argv[3], atoi(argv[4]));
    fprintf(stderr, "unknown command %s\n", argv[1]);
    return 2;
}
