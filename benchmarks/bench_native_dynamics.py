"""Cost of one native ElevatorDynamics step from C (ec_dynamics_advance + ec_dynamics_outputs).

The C model of the native FMU (fmus/native/ec_dynamics.c) is compiled with the native build's
flags (``-O2 -ffp-contract=off``, the baseline ISA: SSE2 on x86-64) into a small driver that
steps the paper ride's aero loads and rail excitation (generated here by ``components``) in
each linear stiffness mode and reports the time per step, process CPU time and wall-clock (on a
shared machine CPU time is the steadier of the two); then the same ride through the native FMU's
FMI 2.0 interface from a C host (fmi2SetReal of the 17 inputs, fmi2DoStep, fmi2GetReal of the 10
car outputs), doStep alone and the whole per-step exchange, as the median of the steps' wall-clock
times (the median keeps a loaded machine's preemptions out).

Usage::

    python benchmarks/bench_native_dynamics.py            # the 22 s paper ride, 5 passes per mode
    python benchmarks/bench_native_dynamics.py --quick    # a short ride (smoke test)
"""
from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.native_dyn import DYNAMICS_SOURCES, paper_inputs  # noqa: E402
from tests.native_lib import CFLAGS, NATIVE  # noqa: E402

DRIVER = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include "ec_dynamics.h"

static double seconds(clockid_t clock)
{
    struct timespec t;
    clock_gettime(clock, &t);
    return t.tv_sec + 1e-9 * t.tv_nsec;
}

int main(int argc, char **argv)
{
    if (argc != 4)
        return 2;
    int mode = atoi(argv[2]), passes = atoi(argv[3]);
    FILE *file = fopen(argv[1], "rb");
    long n;
    if (file == NULL || fread(&n, sizeof n, 1, file) != 1)
        return 2;
    double *U = malloc(sizeof(double) * 17 * (size_t)n), out[EC_N_OUTPUTS], check = 0.0;
    if (U == NULL || fread(U, sizeof(double) * 17, (size_t)n, file) != (size_t)n)
        return 2;
    fclose(file);
    ec_params p = {3000.0, 4000.0, 3900.0, 2500.0, 2.5, 1e5, 800.0, 2.2, 2.0, 1.1, 0.075, 0.025, 7.6e6, 0.49, 40.0};
    ec_variant variant = {0, 0};
    ec_dynamics *dyn = malloc(sizeof *dyn);
    char message[1024];
    if (dyn == NULL || ec_dynamics_init(dyn, &p, 1e-3, mode, 0.25, 0.5, variant, message, sizeof message)) {
        fprintf(stderr, "%s\n", message);
        return 1;
    }
    double cpu = 0.0, wall = 0.0;
    for (int pass = 0; pass < passes; pass++) {
        ec_dynamics_initialize(dyn, U, U + 5, 0.0, message, sizeof message);
        double c0 = seconds(CLOCK_PROCESS_CPUTIME_ID), w0 = seconds(CLOCK_MONOTONIC);
        for (long k = 1; k < n; k++) {
            if (ec_dynamics_advance(dyn, U + 17 * k, message, sizeof message)) {
                fprintf(stderr, "%s\n", message);
                return 1;
            }
            ec_dynamics_outputs(dyn, out);
            check += out[0];
        }
        cpu += seconds(CLOCK_PROCESS_CPUTIME_ID) - c0;
        wall += seconds(CLOCK_MONOTONIC) - w0;
    }
    printf("%.6f %.6f %.17g\n", 1e6 * cpu / ((double)passes * (n - 1)), 1e6 * wall / ((double)passes * (n - 1)), check);
    return 0;
}
"""


HOST = r"""
#define _POSIX_C_SOURCE 199309L
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "fmi2Functions.h"

static double now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec + 1e-9 * t.tv_nsec;
}

static int ascending(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static void logger(fmi2ComponentEnvironment e, fmi2String i, fmi2Status s, fmi2String c, fmi2String m, ...)
{
    (void)e, (void)c;
    fprintf(stderr, "%s %d %s\n", i, (int)s, m);
}

#define GET(name) fmi2##name##TYPE *name = (fmi2##name##TYPE *)dlsym(lib, "fmi2" #name)

int main(int argc, char **argv)
{
    if (argc != 6)
        return 2;
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (lib == NULL)
        return 3;
    GET(Instantiate); GET(SetupExperiment); GET(EnterInitializationMode); GET(ExitInitializationMode);
    GET(SetInteger); GET(SetReal); GET(GetReal); GET(DoStep); GET(FreeInstance);
    FILE *file = fopen(argv[3], "rb");
    long n;
    if (file == NULL || fread(&n, sizeof n, 1, file) != 1)
        return 2;
    double *U = malloc(sizeof(double) * 17 * (size_t)n), out[10], check = 0.0;
    if (U == NULL || fread(U, sizeof(double) * 17, (size_t)n, file) != (size_t)n)
        return 2;
    fclose(file);
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c = Instantiate("dyn", fmi2CoSimulation, argv[2], argv[5], &callbacks, fmi2False, fmi2False);
    if (c == NULL)
        return 4;
    const fmi2ValueReference mode_vr = 17, in[17] = {21, 22, 23, 24, 25, 26, 27, 28, 29, 30, 31, 32, 33, 34, 35, 36, 37};
    const fmi2ValueReference car[10] = {38, 39, 40, 41, 42, 43, 44, 45, 46, 47};
    fmi2Integer mode = atoi(argv[4]);
    SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
    EnterInitializationMode(c);
    SetInteger(c, &mode_vr, 1, &mode);
    SetReal(c, in, 17, U);
    if (ExitInitializationMode(c) != fmi2OK)
        return 5;
    /* per-step wall-clock times, their medians (robust against the preemption of a shared machine) */
    double *step = malloc(sizeof(double) * (size_t)n), *exchange = malloc(sizeof(double) * (size_t)n);
    if (step == NULL || exchange == NULL)
        return 2;
    for (long k = 1; k < n; k++) {
        double t0 = now();
        SetReal(c, in, 17, U + 17 * k);
        double t1 = now();
        if (DoStep(c, (k - 1) * 1e-3, 1e-3, fmi2True) != fmi2OK)
            return 6;
        double t2 = now();
        GetReal(c, car, 10, out);
        double t3 = now();
        step[k - 1] = t2 - t1;
        exchange[k - 1] = t3 - t0;
        check += out[0];
    }
    qsort(step, (size_t)(n - 1), sizeof *step, ascending);
    qsort(exchange, (size_t)(n - 1), sizeof *exchange, ascending);
    printf("%.6f %.6f %.17g\n", 1e6 * step[(n - 1) / 2], 1e6 * exchange[(n - 1) / 2], check);
    FreeInstance(c);
    return 0;
}
"""


def build_host(folder: Path) -> tuple[Path, Path, str]:
    """The C host, the native FMU's linux64 binary unpacked into ``folder`` and its GUID."""
    import zipfile

    from fmpy import read_model_description

    from fmus import native_build
    from fmus.wrapper import fmi2_headers

    fmu = native_build.build_native_fmu("ElevatorDynamics", folder / "fmu", 2, all_platforms=False)
    with zipfile.ZipFile(fmu) as z:
        z.extractall(folder / "unpacked")
    binary = folder / "unpacked" / "binaries" / "linux64" / "ElevatorDynamics_native.so"
    (folder / "host.c").write_text(HOST)
    exe = folder / "host"
    subprocess.run([shutil.which("gcc") or "gcc", "-std=c99", "-O2", "-I", str(fmi2_headers()), str(folder / "host.c"),
                    "-o", str(exe), "-ldl"], check=True)
    return exe, binary, read_model_description(str(fmu)).guid


def build(folder: Path) -> Path:
    gcc = shutil.which("gcc")
    if gcc is None:
        raise SystemExit("gcc is needed")
    (folder / "driver.c").write_text(DRIVER)
    flags = [f for f in CFLAGS if f not in ("-shared", "-fPIC")]
    exe = folder / "bench_native_dynamics"
    subprocess.run([gcc, *flags, "-I", str(NATIVE), str(folder / "driver.c"), *[str(NATIVE / s) for s in DYNAMICS_SOURCES],
                    "-o", str(exe), "-lm"], check=True)
    return exe


def main(argv: list[str] | None = None) -> dict[str, float]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="a 0.5 s ride, one pass")
    args = parser.parse_args(argv)
    n_steps, passes = (500, 1) if args.quick else (22000, 5)
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        exe = build(folder)
        U = paper_inputs(n_steps)
        with open(folder / "ride.bin", "wb") as f:
            f.write(len(U).to_bytes(8, sys.byteorder, signed=True))
            f.write(U.astype("=f8").tobytes())
        print(f"native ElevatorDynamics step from C, paper ride {n_steps} steps x {passes} passes")
        for mode, name in ((0, "fixed"), (1, "quasi_static")):
            out = subprocess.run([str(exe), str(folder / "ride.bin"), str(mode), str(passes)], check=True,
                                 capture_output=True, text=True).stdout.split()
            cpu, wall = float(out[0]), float(out[1])
            results[name] = cpu
            print(f"  {name:13s} {cpu:6.3f} us/step CPU   {wall:6.3f} us/step wall")
        host, binary, guid = build_host(folder)
        uri = (folder / "unpacked" / "resources").as_uri()
        print("the native FMU from a C host (FMI 2.0), median wall-clock time per step")
        for mode, name in ((0, "fixed"), (1, "quasi_static"), (2, "nonlinear")):
            if mode == 2 and not args.quick:
                n_host = 2001  # Newton iterations: a short ride is enough to time them
                with open(folder / "short.bin", "wb") as f:
                    f.write(n_host.to_bytes(8, sys.byteorder, signed=True))
                    f.write(U[:n_host].astype("=f8").tobytes())
                ride = folder / "short.bin"
            else:
                ride = folder / "ride.bin"
            out = subprocess.run([str(host), str(binary), guid, str(ride), str(mode), uri], check=True,
                                 capture_output=True, text=True).stdout.split()
            results[f"doStep.{name}"] = float(out[0])
            print(f"  {name:13s} doStep {float(out[0]):6.3f} us   setReal(17) + doStep + getReal(10) "
                  f"{float(out[1]):6.3f} us")
    return results


if __name__ == "__main__":
    main()
