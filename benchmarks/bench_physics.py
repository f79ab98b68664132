"""Speed of the physics, side by side in one process: master with our FMUs, the FMI floor,
each FMU's doStep alone, the monolithic runner, the straightforward NumPy loop and the
batched ensemble runner.

Usage::

    python benchmarks/bench_physics.py              # paper ride (22 s at 1 ms), ensembles of 1..1000 seeds
    python benchmarks/bench_physics.py --seeds 1 10 100
    python benchmarks/bench_physics.py --quick      # smoke test (tiny ride, no timing meaning)
    python benchmarks/bench_physics.py --markdown   # also print the README table

All times are wall-clock of one run on a possibly shared machine; the ratios
(measured in the same run) are what to compare. The straightforward loop
(``benchmarks/straightforward.py``, independent of ``components/``) assembles
``K(t)`` and calls ``np.linalg.solve`` every step with ``k_c(t)`` given; its
accelerations are also compared with the monolithic run.
"""
from __future__ import annotations

import argparse
import dataclasses
import logging
import os
import platform
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "benchmarks"))

import straightforward  # noqa: E402

from components.aero import AERO_NAMES  # noqa: E402
from components.dynamics import OUTPUT_NAMES  # noqa: E402
from components.ensemble import run_ensemble  # noqa: E402
from components.monolithic import MonolithicConfig, run_monolithic  # noqa: E402
from components.rail import EXCITATION_NAMES  # noqa: E402


def machine() -> str:
    """CPU model, cores and load average (the table names the machine)."""
    cpu = platform.processor() or "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg()) if hasattr(os, "getloadavg") else "?"
    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, load average {load}"


#: issue 8's doStep budgets [us], set when the straightforward loop cost 48 us/step: compared
#: here as ratios to the loop measured in the same run (budget / 48 us)
BUDGETS_US = {"AeroLoad": 3.0, "RailExcitation": 3.0, "ElevatorDynamics": 15.0, "ElevatorDynamics (fixed)": 10.0}
BUDGET_LOOP_US = 48.0
DOSTEP_ROWS = tuple(BUDGETS_US)


def timed(fn, *args, **kwargs):
    t0 = time.perf_counter()
    out = fn(*args, **kwargs)
    return time.perf_counter() - t0, out


def fmu_dostep_costs(paths: dict[str, Path], mono, stop: float, step: float) -> dict[str, float]:
    """Mean seconds per doStep of each FMU alone, fed with the monolithic run's inputs."""
    import fmpy
    from fmpy.fmi2 import FMU2Slave

    n_steps = int(round(stop / step))
    dyn_inputs = list(AERO_NAMES + EXCITATION_NAMES)
    cases = {"AeroLoad": ("AeroLoad", [], {}), "RailExcitation": ("RailExcitation", ["z"], {}),
             "ElevatorDynamics": ("ElevatorDynamics", dyn_inputs, {"stiffness_mode": 1}),
             "ElevatorDynamics (fixed)": ("ElevatorDynamics", dyn_inputs, {"stiffness_mode": 0})}
    costs = {}
    for label, (name, inputs, params) in cases.items():
        md = fmpy.read_model_description(str(paths[name]), validate=False)
        vr = {v.name: v.valueReference for v in md.modelVariables}
        unzipped = fmpy.extract(str(paths[name]))
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
                        instanceName=name)
        fmu.instantiate()
        try:
            fmu.setupExperiment(startTime=0.0, stopTime=stop)
            for p, value in params.items():
                fmu.setInteger([vr[p]], [value])
            fmu.enterInitializationMode()
            in_vrs = [vr[i] for i in inputs]
            values = mono[inputs].to_numpy() if inputs else None
            if inputs:
                fmu.setReal(in_vrs, values[0].tolist())
            fmu.exitInitializationMode()
            spent = 0.0
            for n in range(n_steps):
                if inputs:
                    fmu.setReal(in_vrs, values[n + 1].tolist())
                t0 = time.perf_counter()
                fmu.doStep(n * step, step)
                spent += time.perf_counter() - t0
            fmu.terminate()
        finally:
            fmu.freeInstance()
        costs[label] = spent / n_steps
    return costs


def c_host_dostep_costs(bench_master, stop: float) -> dict[str, float]:
    """Seconds per doStep of each FMU in the paper scenarios, timed from C by the master's kernel.

    What a C/C++ FMI host pays per doStep (no ctypes or FMPy wrapper in the way).
    Empty when the kernel is unavailable (no C compiler).
    """
    from elevator_cosim.resolver import fmu_resolver

    costs = {}
    for scenario, suffix in (("paper_timevarying", ""), ("paper_fixed", " (fixed)")):
        sc = bench_master.paper_scenario(stop, scenario)
        per_call, _ = bench_master.fmi_call_costs(sc, fmu_resolver)
        names = {"aero": "AeroLoad", "rail": "RailExcitation", "dyn": "ElevatorDynamics"}
        for comp, calls in per_call.items():
            if comp in names and (suffix == "" or comp == "dyn"):
                costs[names[comp] + suffix] = calls["doStep"] * 1e-6
    return costs


def _rss_mb() -> float:
    """Resident set size of this process [MB] (Linux /proc; 0 elsewhere)."""
    try:
        return int(Path("/proc/self/statm").read_text().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, AttributeError):
        return 0.0


class PeakRSS:
    """Peak resident memory above the start [MB], sampled every 5 ms by a thread.

    (tracemalloc would slow the many small NumPy allocations of a stepping loop several-fold.)
    """

    def __enter__(self) -> "PeakRSS":
        self.base = self.peak = _rss_mb()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample, daemon=True)
        self._thread.start()
        return self

    def _sample(self) -> None:
        while not self._stop.wait(0.005):
            self.peak = max(self.peak, _rss_mb())

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()
        self.peak = max(self.peak, _rss_mb())

    @property
    def increase(self) -> float:
        return self.peak - self.base


def ensemble_row(n_seeds: int, stop: float) -> tuple[float, float, float]:
    """(seconds, runs per second, peak memory increase [MB]) of ``n_seeds`` x 2 paired runs."""
    cfg = MonolithicConfig(t_stop=stop)
    with PeakRSS() as mem:
        seconds, _ = timed(run_ensemble, cfg, range(n_seeds))
    return seconds, 2 * n_seeds / seconds, mem.increase


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--stop", type=float, default=22.0, help="ride length [s] (default: the paper's 22 s)")
    parser.add_argument("--seeds", type=int, nargs="*", default=[1, 10, 100, 1000], help="ensemble sizes")
    parser.add_argument("--quick", action="store_true", help="smoke test: 0.2 s ride, ensembles of 1 and 2 seeds")
    parser.add_argument("--no-fmus", action="store_true", help="skip the FMU rows (no FMU build)")
    parser.add_argument("--markdown", action="store_true", help="print the README table")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    stop, seeds = (0.2, [1, 2]) if args.quick else (args.stop, args.seeds)
    step = 1e-3
    n_steps = int(round(stop / step))
    print(f"machine: {machine()}")
    print(f"ride: {stop} s at {step} s ({n_steps} steps)")
    rows: list[tuple[str, float]] = []  # (label, seconds for the ride)

    # first use: numba loads (or, after an edit, compiles) the runner's step; not part of a ride
    t_first, _ = timed(run_monolithic, MonolithicConfig(t_stop=0.01))
    print(f"monolithic runner, first use (0.01 s ride): {t_first:.2f} s")
    t_mono, mono = timed(run_monolithic, MonolithicConfig(t_stop=stop))
    t_mono_fixed, _ = timed(run_monolithic, MonolithicConfig(t_stop=stop, stiffness_mode="fixed"))
    loads, e = mono[list(AERO_NAMES)].to_numpy(), mono[list(EXCITATION_NAMES)].to_numpy()
    k = mono[[f"k_c{i}" for i in range(1, 13)]].to_numpy()
    from components.params import DEFAULT_PARAMS

    t_loop, acc = timed(straightforward.run, DEFAULT_PARAMS.as_dict(), step, loads, e, k)
    ref = mono[list(OUTPUT_NAMES[:5])].to_numpy()
    loop_diff = float(np.max(np.abs(acc - ref) / np.max(np.abs(ref), axis=0)))

    results = {"straightforward": t_loop, "monolithic": t_mono, "monolithic_fixed": t_mono_fixed}
    if not args.no_fmus:
        import bench_master

        sc = bench_master.paper_scenario(stop)
        from elevator_cosim.resolver import fmu_resolver as default_fmu_resolver

        t_master, frame = bench_master.master(sc, default_fmu_resolver)
        t_master_py, _ = bench_master.master(sc, default_fmu_resolver, kernel=False)
        rel = max(float(np.max(np.abs(frame[f"dyn.{c}"].to_numpy() - mono[c].to_numpy()))
                        / np.max(np.abs(mono[c].to_numpy()))) for c in ("a_cx", "a_cy", "alpha_y"))
        # a folder that outlives this call: the test-FMU helper caches the paths per process
        floor_dir = Path(tempfile.gettempdir()) / "elevcosim-bench-test-fmus"
        floor_dir.mkdir(exist_ok=True)
        floor_sc, floor_resolver = bench_master.test_fmu_scenario(stop, floor_dir)
        t_floor, _ = bench_master.master(floor_sc, floor_resolver)
        scenario_dir = Path(sc.source).parent if sc.source else None
        paths = {c.fmu.split(":", 1)[1]: Path(default_fmu_resolver(c.fmu, scenario_dir)) for c in sc.components}
        costs = fmu_dostep_costs(paths, mono, stop, step)
        results.update(master=t_master, master_python=t_master_py, floor=t_floor, master_vs_mono=rel,
                       **{f"doStep.{n}": c for n, c in costs.items()},
                       **{f"doStepC.{n}": c for n, c in c_host_dostep_costs(bench_master, stop).items()})
    ens = [(n, *ensemble_row(n, stop)) for n in seeds]
    results["ensemble"] = ens

    us = 1e6 / n_steps
    print(f"\n{'run':48s} {'ride [s]':>9s} {'per step':>10s} {'/ loop':>8s}")
    table = []
    if "master" in results:
        table += [("master, our three FMUs (quasi-static)", results["master"]),
                  ("master, same, Python loop (ELEVCOSIM_KERNEL=0)", results["master_python"]),
                  ("master, three trivial FMUs (the FMI floor)", results["floor"])]
    table += [("monolithic runner, quasi-static", t_mono), ("monolithic runner, fixed", t_mono_fixed),
              ("straightforward NumPy loop (solve 17x17 per step)", t_loop)]
    for label, sec in table:
        print(f"{label:48s} {sec:9.3f} {sec * us:8.1f} us {sec / t_loop:8.3f}")
    if "master" in results:
        loop_step = t_loop / n_steps
        print(f"  {'doStep of one FMU':30s} {'FMPy alone':>12s} {'from C':>10s} {'/ loop':>8s} {'budget':>7s}")
        for name in DOSTEP_ROWS:
            fmpy_cost, c_cost = results["doStep." + name], results.get("doStepC." + name, float("nan"))
            print(f"  {name:30s} {fmpy_cost * 1e6:9.1f} us {c_cost * 1e6:7.1f} us {c_cost / loop_step:8.3f} "
                  f"{BUDGETS_US[name] / BUDGET_LOOP_US:7.3f}")
        print(f"max |master - monolithic| / max |monolithic| (a_cx, a_cy, alpha_y): {results['master_vs_mono']:.2e}")
    print(f"max |straightforward - monolithic| / max (car accelerations): {loop_diff:.2e}")
    print(f"\n{'ensemble (seeds x 2 paired modes)':36s} {'seconds':>9s} {'runs/s':>8s} {'+RSS MB':>8s}")
    for n, sec, rate, peak in ens:
        print(f"{n:6d} seeds x 2 {'':22s} {sec:9.2f} {rate:8.1f} {peak:8.1f}")
    if args.markdown:
        print_markdown(results, table, ens, n_steps, stop, t_loop)
    return results


def print_markdown(results: dict, table, ens, n_steps: int, stop: float, t_loop: float) -> None:
    us = 1e6 / n_steps
    print(f"\nMachine: {machine()}; ride {stop} s at 1 ms.\n")
    print("| run | ride | per step | ratio to the straightforward loop |\n|---|---|---|---|")
    for label, sec in table:
        print(f"| {label} | {sec:.2f} s | {sec * us:.1f} µs | {sec / t_loop:.3f} |")
    if "master" in results:
        print("\n| doStep of one FMU | FMPy `doStep` alone | from C (master's kernel, paper ride) | "
              "ratio to the loop (from C) | issue 8's budget as a ratio |\n|---|---|---|---|---|")
        for name in DOSTEP_ROWS:
            fmpy_cost, c_cost = results["doStep." + name], results.get("doStepC." + name, float("nan"))
            print(f"| {name} | {fmpy_cost * 1e6:.1f} µs | {c_cost * 1e6:.1f} µs | {c_cost * n_steps / t_loop:.3f} | "
                  f"{BUDGETS_US[name] / BUDGET_LOOP_US:.3f} |")
    print("\n| ensemble, seeds × 2 paired modes | time | runs/s | peak memory (RSS increase) |\n|---|---|---|---|")
    for n, sec, rate, peak in ens:
        print(f"| {n} | {sec:.2f} s | {rate:.1f} | {peak:.0f} MB |")


if __name__ == "__main__":
    main()
