"""doStep of our FMUs timed from a C host (no Python in the host): from the host's main thread
and from a worker thread, and optionally against another build of the FMUs in the same run.

A C host that steps an FMU from a thread pool (libcosim, Ecos) calls it from threads
Python does not know; the wrapper keeps one Python thread state per such thread, so a
worker-thread doStep should cost what a main-thread one does (issue 18 aims at <= 1.5x).
``--compare DIR`` times the FMUs in DIR (e.g. built from another branch) the same way in
the same run, and then both builds of each FMU loaded in one process and stepped from the
main thread in alternating rounds (an A/B that the machine's load affects alike): the
ratio is what the change costs per doStep.

Usage::

    python benchmarks/bench_fmu_threads.py                      # 20000 steps per round
    python benchmarks/bench_fmu_threads.py --compare /tmp/main-fmus
    python benchmarks/bench_fmu_threads.py --quick              # smoke test

The host (``tests/c_fmu/fmi2_fuzz.c bench``) alternates 5 rounds on one instance: a round
from the main thread, then a round from a new worker thread. Times are wall-clock on a
possibly shared machine; compare the ratios.
"""
from __future__ import annotations

import argparse
import importlib.util
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

FMUS = ("AeroLoad", "RailExcitation", "ElevatorDynamics")
_LINE = re.compile(r"BENCH (\S+) main ([\d.]+) us worker ([\d.]+) us")
_AB = re.compile(r"COMPARE (\S+) this ([\d.]+) us other ([\d.]+) us")


def c_hosts():
    """``tests/c_fmu/build.py`` as a module (it compiles the C test hosts)."""
    spec = importlib.util.spec_from_file_location("c_fmu_build", ROOT / "tests" / "c_fmu" / "build.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def step_costs(host: Path, folder: Path, steps: int) -> tuple[float, float]:
    """(main-thread, worker-thread) µs per doStep of the FMU unpacked in ``folder``."""
    out = subprocess.run([str(host), "bench", str(folder), str(steps)], capture_output=True, text=True,
                         check=True, timeout=1800).stdout
    match = _LINE.search(out)
    if match is None:
        raise RuntimeError(f"no BENCH line from {host}: {out}")
    return float(match.group(2)), float(match.group(3))


def main(argv: list[str] | None = None) -> dict[str, tuple[float, float]]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=20000, help="doSteps per round (default 20000)")
    parser.add_argument("--compare", type=Path, help="folder with another build of the three FMUs")
    parser.add_argument("--quick", action="store_true", help="smoke test: 200 steps per round")
    args = parser.parse_args(argv)
    steps = 200 if args.quick else args.steps

    from fmus.build import BUILTIN_FMUS, builtin_fmu_path

    builds = {"this": {name: builtin_fmu_path(name) for name in BUILTIN_FMUS}}
    if args.compare:
        builds["compare"] = {name: args.compare / f"{name}.fmu" for name in BUILTIN_FMUS}
    hosts = c_hosts()
    results: dict[str, tuple[float, float]] = {}
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    print(f"doStep from a C host, {steps} steps x 5 rounds per thread kind, load average {load}")
    print(f"{'FMU':<18} {'build':<8} {'main [us]':>10} {'worker [us]':>12} {'worker/main':>12}")
    with tempfile.TemporaryDirectory(prefix="bench_fmu_threads_") as tmp:
        host = hosts.build_c_host("fmi2_fuzz", Path(tmp) / "fmi2_fuzz")
        for name in FMUS:
            for label, paths in builds.items():
                folder = hosts.unpack_fmu(paths[name], Path(tmp) / label / name)
                main_us, worker_us = step_costs(host, folder, steps)
                results[f"{name}/{label}"] = (main_us, worker_us)
                print(f"{name:<18} {label:<8} {main_us:>10.2f} {worker_us:>12.2f} {worker_us / main_us:>12.2f}")
            if args.compare:
                this, other = results[f"{name}/this"], results[f"{name}/compare"]
                print(f"{'':<18} this/compare: main {this[0] / other[0]:.3f}, worker {this[1] / other[1]:.3f}")
                out = subprocess.run([str(host), "compare", str(Path(tmp) / "this" / name),
                                      str(Path(tmp) / "compare" / name), str(steps)], capture_output=True,
                                     text=True, check=True, timeout=1800).stdout
                ab = _AB.search(out)
                results[f"{name}/ab"] = (float(ab.group(2)), float(ab.group(3)))
                print(f"{'':<18} A/B in one process, main thread: {ab.group(2)} vs {ab.group(3)} us, "
                      f"this/compare {float(ab.group(2)) / float(ab.group(3)):.3f}")
    return results


if __name__ == "__main__":
    main()
