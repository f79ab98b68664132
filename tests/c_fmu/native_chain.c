/*
 * A portable FMI 2.0 C host for the native FMUs (tests/test_native_platforms.py): the three
 * binaries chained as tests/fmu_chain.py does (Gauss-Seidel: AeroLoad, RailExcitation with
 * z, ElevatorDynamics with the loads and excitations, each input the value at t + h), the bits
 * of every ElevatorDynamics output printed per step (hexadecimal: no C runtime's printf involved). Compiled for Linux x86-64 (the
 * reference numbers), for Windows with mingw-w64 (run under wine) and for aarch64 Linux
 * (run under qemu-user): C99, LoadLibrary or dlopen, no other dependency. The value
 * references come from the generated variable tables (fmus/native/<fmu>_variables.h).
 *
 *   native_chain STEPS AERO_LIB AERO_GUID RAIL_LIB RAIL_GUID DYN_LIB DYN_GUID
 */
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifdef _WIN32
#include <windows.h>
#define OPEN(path) ((void *)LoadLibraryA(path))
#define SYMBOL(lib, name) ((void *)GetProcAddress((HMODULE)(lib), name))
#else
#include <dlfcn.h>
#define OPEN(path) dlopen(path, RTLD_NOW | RTLD_LOCAL)
#define SYMBOL(lib, name) dlsym(lib, name)
#endif

#include "fmi2Functions.h"
#include "aero_load_variables.h"
#include "elevator_dynamics_variables.h"
#include "rail_excitation_variables.h"

typedef struct {
    fmi2InstantiateTYPE *instantiate;
    fmi2FreeInstanceTYPE *free_instance;
    fmi2SetupExperimentTYPE *setup;
    fmi2EnterInitializationModeTYPE *enter;
    fmi2ExitInitializationModeTYPE *exit;
    fmi2DoStepTYPE *do_step;
    fmi2GetRealTYPE *get_real;
    fmi2SetRealTYPE *set_real;
    fmi2Component c;
} Fmu;

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    (void)env; (void)category;
    char text[1000];
    va_list args;
    va_start(args, message);
    vsnprintf(text, sizeof text, message, args);
    va_end(args);
    printf("LOG %d %s: %s\n", (int)status, name ? name : "", text);
}

static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

static void die(const char *what) {
    printf("FAIL %s\n", what);
    exit(1);
}

static void *need(void *lib, const char *name) {
    void *s = SYMBOL(lib, name);
    if (s == NULL) die(name);
    return s;
}

static void open_fmu(Fmu *f, const char *path, const char *guid, const char *name) {
    void *lib = OPEN(path);
    if (lib == NULL) die(path);
    f->instantiate = (fmi2InstantiateTYPE *)need(lib, "fmi2Instantiate");
    f->free_instance = (fmi2FreeInstanceTYPE *)need(lib, "fmi2FreeInstance");
    f->setup = (fmi2SetupExperimentTYPE *)need(lib, "fmi2SetupExperiment");
    f->enter = (fmi2EnterInitializationModeTYPE *)need(lib, "fmi2EnterInitializationMode");
    f->exit = (fmi2ExitInitializationModeTYPE *)need(lib, "fmi2ExitInitializationMode");
    f->do_step = (fmi2DoStepTYPE *)need(lib, "fmi2DoStep");
    f->get_real = (fmi2GetRealTYPE *)need(lib, "fmi2GetReal");
    f->set_real = (fmi2SetRealTYPE *)need(lib, "fmi2SetReal");
    f->c = f->instantiate(name, fmi2CoSimulation, guid, NULL, &callbacks, fmi2False, fmi2False);
    if (f->c == NULL) die("fmi2Instantiate");
    if (f->setup(f->c, fmi2False, 0.0, 0.0, fmi2False, 0.0) > fmi2Warning || f->enter(f->c) > fmi2Warning)
        die("initialization");
}

#define CHECK(call) do { if ((call) > fmi2Warning) die(#call); } while (0)

int main(int argc, char **argv) {
    if (argc != 8) {
        fprintf(stderr, "usage: %s STEPS AERO_LIB AERO_GUID RAIL_LIB RAIL_GUID DYN_LIB DYN_GUID\n", argv[0]);
        return 2;
    }
    setvbuf(stdout, NULL, _IOFBF, 1 << 16);
    int steps = atoi(argv[1]);
    const double h = 1e-3;
    Fmu aero, rail, dyn;
    open_fmu(&aero, argv[2], argv[3], "aero");
    open_fmu(&rail, argv[4], argv[5], "rail");
    open_fmu(&dyn, argv[6], argv[7], "dyn");
    const fmi2ValueReference loads[5] = {EC_AERO_LOAD_F_hx, EC_AERO_LOAD_F_hy, EC_AERO_LOAD_M_pm,
                                         EC_AERO_LOAD_M_ym, EC_AERO_LOAD_M_rm};
    const fmi2ValueReference dyn_loads[5] = {EC_ELEVATOR_DYNAMICS_F_hx, EC_ELEVATOR_DYNAMICS_F_hy,
                                             EC_ELEVATOR_DYNAMICS_M_pm, EC_ELEVATOR_DYNAMICS_M_ym,
                                             EC_ELEVATOR_DYNAMICS_M_rm};
    fmi2ValueReference excitations[12], dyn_excitations[12], outputs[EC_ELEVATOR_DYNAMICS_N_VARIABLES];
    for (int i = 0; i < 12; ++i) {
        excitations[i] = (fmi2ValueReference)(EC_RAIL_EXCITATION_e_1 + i);
        dyn_excitations[i] = (fmi2ValueReference)(EC_ELEVATOR_DYNAMICS_e_1 + i);
    }
    size_t n_out = 0;
    for (fmi2ValueReference vr = EC_ELEVATOR_DYNAMICS_a_cx; vr < EC_ELEVATOR_DYNAMICS_N_VARIABLES; ++vr)
        outputs[n_out++] = vr;
    const fmi2ValueReference z_aero = EC_AERO_LOAD_z, z_rail = EC_RAIL_EXCITATION_z;
    double z, f[5], e[12], y[EC_ELEVATOR_DYNAMICS_N_VARIABLES];
    /* initial values along the connections, then initialization */
    CHECK(aero.exit(aero.c));
    CHECK(aero.get_real(aero.c, &z_aero, 1, &z));
    CHECK(aero.get_real(aero.c, loads, 5, f));
    CHECK(rail.set_real(rail.c, &z_rail, 1, &z));
    CHECK(rail.exit(rail.c));
    CHECK(rail.get_real(rail.c, excitations, 12, e));
    CHECK(dyn.set_real(dyn.c, dyn_loads, 5, f));
    CHECK(dyn.set_real(dyn.c, dyn_excitations, 12, e));
    CHECK(dyn.exit(dyn.c));
    for (int n = 0; n <= steps; ++n) {
        if (n > 0) {
            double t = (n - 1) * h;
            CHECK(aero.do_step(aero.c, t, h, fmi2True));
            CHECK(aero.get_real(aero.c, &z_aero, 1, &z));
            CHECK(aero.get_real(aero.c, loads, 5, f));
            CHECK(rail.set_real(rail.c, &z_rail, 1, &z));
            CHECK(rail.do_step(rail.c, t, h, fmi2True));
            CHECK(rail.get_real(rail.c, excitations, 12, e));
            CHECK(dyn.set_real(dyn.c, dyn_loads, 5, f));
            CHECK(dyn.set_real(dyn.c, dyn_excitations, 12, e));
            CHECK(dyn.do_step(dyn.c, t, h, fmi2True));
        }
        CHECK(dyn.get_real(dyn.c, outputs, n_out, y));
        printf("%d", n);
        for (size_t k = 0; k < n_out; ++k) {
            uint64_t bits;
            memcpy(&bits, &y[k], sizeof bits);
            printf(" %08lx%08lx", (unsigned long)(bits >> 32), (unsigned long)(bits & 0xFFFFFFFFu));
        }
        printf("\n");
    }
    aero.free_instance(aero.c);
    rail.free_instance(rail.c);
    dyn.free_instance(dyn.c);
    printf("OK\n");
    return 0;
}
