/*
 * MEOscillator: a mass on a spring-damper to the ground and a coupling spring-damper to an
 * input position and velocity, FMI 2.0 model exchange and co-simulation:
 *
 *   m der(v) = -k0 x - c0 v + kc (ux - x) + cc (uv - v),   der(x) = v
 *
 * outputs x and v (states: no direct feedthrough) and the coupling force
 * f = kc (ux - x) + cc (uv - v) (direct feedthrough from ux, uv). Two instances coupled (ux, uv from the
 * other's x, v) are two coupled oscillators or a quarter car (body: k0 = 0; wheel: k0 the
 * tyre stiffness); the closed-form solution of the linear system checks them. The
 * co-simulation interface integrates the same equations with RK4, `cs_substeps` steps per
 * communication step, holding the inputs over the step: what co-simulating them costs.
 * crash_at >= 0 makes the derivatives write through a NULL pointer from that time on (SIGSEGV,
 * for the supervision tests).
 */
#define MODEL_NAME "MEOscillator"
#define GUID "{0b7e6c1e-5d2a-4c61-9d0e-me0osc111003}"
#define N_REAL 16
#define N_STATES 2
#define N_INDICATORS 0
#define STATES {0, 2}
#define DERIVATIVES {1, 3}
#define HAS_CS 1
#define CS_SUBSTEPS_VR 11

enum { X = 0, DER_X = 1, V = 2, DER_V = 3, M = 4, K0 = 5, C0 = 6, KC = 7, CC = 8, UX = 9, UV = 10,
       CS_SUBSTEPS = 11, X0 = 12, V0 = 13, F = 14, CRASH_AT = 15 };

#include "me_common.h"

static void reset_values(Model *m) {
    m->r[M] = 1.0;
    m->r[K0] = 1.0;
    m->r[C0] = 0.0;
    m->r[KC] = 0.0;
    m->r[CC] = 0.0;
    m->r[UX] = 0.0;
    m->r[UV] = 0.0;
    m->r[CS_SUBSTEPS] = 64.0;
    m->r[X0] = 0.0;
    m->r[V0] = 0.0;
    m->r[X] = 0.0;
    m->r[V] = 0.0;
    m->r[CRASH_AT] = -1.0;
}

static void initial_states(Model *m) {
    m->r[X] = m->r[X0];
    m->r[V] = m->r[V0];
}

static void derivatives(Model *m) {
    const double *r = m->r;
    if (r[CRASH_AT] >= 0.0 && m->time >= r[CRASH_AT]) *(volatile int *)0 = 1;  /* a buggy FMU */
    m->r[F] = r[KC] * (r[UX] - r[X]) + r[CC] * (r[UV] - r[V]);
    m->r[DER_X] = r[V];
    m->r[DER_V] = (-r[K0] * r[X] - r[C0] * r[V] + r[F]) / r[M];
}

static void indicators(const Model *m, double *z) { (void)m; (void)z; }
static void event_update(Model *m, fmi2EventInfo *info) { (void)m; (void)info; }
