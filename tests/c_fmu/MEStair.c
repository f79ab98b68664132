/*
 * MEStair: a counter that steps up by one every `period` seconds (time events, no states),
 * FMI 2.0 model exchange only, like the Reference FMUs' Stair; when it reaches `stop_at` the
 * FMU ends the simulation itself (terminateSimulation).
 */
#include <math.h>

#define MODEL_NAME "MEStair"
#define GUID "{0b7e6c1e-5d2a-4c61-9d0e-me0057a1r002}"
#define N_REAL 3
#define N_STATES 0
#define N_INDICATORS 0
#define STATES {0}
#define DERIVATIVES {0}
#define HAS_CS 0

enum { COUNTER = 0, PERIOD = 1, STOP_AT = 2 };

#include "me_common.h"

static void reset_values(Model *m) {
    m->r[COUNTER] = 1.0;
    m->r[PERIOD] = 1.0;
    m->r[STOP_AT] = 9.0;
}

static void initial_states(Model *m) { (void)m; }
static void derivatives(Model *m) { (void)m; }
static void indicators(const Model *m, double *z) { (void)m; (void)z; }

static void event_update(Model *m, fmi2EventInfo *info) {
    const double period = m->r[PERIOD];
    const double k = floor(m->time / period + 1e-9);   /* the events passed so far */
    if (k + 1.0 > m->r[STOP_AT]) {                      /* the count would pass stop_at: the end */
        info->terminateSimulation = fmi2True;
        return;
    }
    m->r[COUNTER] = k + 1.0;                            /* 1 + the periods passed */
    info->nextEventTimeDefined = fmi2True;
    info->nextEventTime = (k + 1.0) * period;
}
