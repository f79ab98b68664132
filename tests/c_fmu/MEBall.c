/*
 * MEBall: a bouncing ball, FMI 2.0 model exchange only (a test FMU like the Reference FMUs'
 * BouncingBall): height h and velocity v, der(h) = v, der(v) = g; the event indicator h
 * crosses zero at a bounce, where v becomes -e*v (a state reinitialisation); below v_min the
 * ball lies still (v = 0, g = 0). Closed form of the bounce times: t_1 = sqrt(2 h0 / |g|),
 * then flights of 2 v_k / |g| with v_k = e^k sqrt(2 |g| h0).
 */
#include <math.h>

#define MODEL_NAME "MEBall"
#define GUID "{0b7e6c1e-5d2a-4c61-9d0e-me0ba11000001}"
#define N_REAL 8
#define N_STATES 2
#define N_INDICATORS 1
#define STATES {0, 2}
#define DERIVATIVES {1, 3}
#define HAS_CS 0

enum { H = 0, DER_H = 1, V = 2, DER_V = 3, G = 4, E = 5, V_MIN = 6, H0 = 7 };

#include "me_common.h"

static void reset_values(Model *m) {
    m->r[H0] = 1.0;
    m->r[H] = 1.0;
    m->r[V] = 0.0;
    m->r[G] = -9.81;
    m->r[E] = 0.7;
    m->r[V_MIN] = 0.1;
}

static void initial_states(Model *m) {
    m->r[H] = m->r[H0];
    m->r[V] = 0.0;
}

static void derivatives(Model *m) {
    m->r[DER_H] = m->r[V];
    m->r[DER_V] = m->r[G];
}

static void indicators(const Model *m, double *z) { z[0] = m->r[H]; }

static void event_update(Model *m, fmi2EventInfo *info) {
    if (m->r[H] <= 0.0 && m->r[V] < 0.0) {
        m->r[H] = 0.0;
        m->r[V] = -m->r[E] * m->r[V];
        if (m->r[V] < m->r[V_MIN]) {
            m->r[V] = 0.0;
            m->r[G] = 0.0;
        }
        info->valuesOfContinuousStatesChanged = fmi2True;
    }
}
