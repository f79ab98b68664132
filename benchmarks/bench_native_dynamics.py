"""Cost of one native ElevatorDynamics step from C (ec_dynamics_advance + ec_dynamics_outputs).

The C model of the native FMU (fmus/native/ec_dynamics.c) is compiled with the native build's
flags (``-O2 -ffp-contract=off``, the baseline ISA: SSE2 on x86-64) into a small driver that
steps the paper ride's aero loads and rail excitation (generated here by ``components``) in
each linear stiffness mode and reports the time per step, process CPU time and wall-clock (on a
shared machine CPU time is the steadier of the two). The FMI call itself (the core's state
machine and value copies) is not included: ``benchmarks/bench_physics.py`` times doStep.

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
    return results


if __name__ == "__main__":
    main()
