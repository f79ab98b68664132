"""Speed of the native FMUs (issue 23) against the Python FMUs and the straightforward NumPy loop.

Usage::

    python benchmarks/bench_native.py               # the paper ride (22 s at 1 ms)
    python benchmarks/bench_native.py --stop 2      # shorter
    python benchmarks/bench_native.py --markdown    # also print the README table

Rows, all measured in one run (ratios are what to compare on a shared machine):

* doStep of each FMU timed from C by the master's kernel (``cosim.kernel``): what a C/C++
  FMI host pays per call, Python FMUs vs native ones; ElevatorDynamics in the quasi-static
  (``paper_timevarying``) and the fixed (``paper_fixed``) stiffness mode;
* the paper ride through our master on the Python and on the native FMUs, per step, against the
  straightforward NumPy loop (``benchmarks/straightforward.py``);
* ``elevator-cosim run`` as a process (start-up, FMU loading, the ride, writing the results);
* FMPy's ``simulate_fmu`` of each FMU alone, and the C hosts found here: the Reference FMUs'
  ``fmusim`` (``$FMUSIM``) on each FMU alone and OMSimulator (``$OMSIMULATOR``) on the exported
  paper SSP (``export-ssp [--native]``), skipped when absent.
"""
from __future__ import annotations

import argparse
import logging
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "benchmarks"))

import bench_master  # noqa: E402
import straightforward  # noqa: E402

from components.aero import AERO_NAMES  # noqa: E402
from components.monolithic import MonolithicConfig, run_monolithic  # noqa: E402
from components.rail import EXCITATION_NAMES  # noqa: E402
from elevator_cosim.resolver import fmu_resolver, native_builtin  # noqa: E402

NAMES = {"aero": "AeroLoad", "rail": "RailExcitation", "dyn": "ElevatorDynamics"}


def native_resolver(fmu: str, scenario_dir):
    """The scenario's ``builtin:`` FMUs replaced by their native builds."""
    return fmu_resolver(native_builtin(fmu), scenario_dir)


def timed(fn, *args, **kwargs):
    t0 = time.perf_counter()
    out = fn(*args, **kwargs)
    return time.perf_counter() - t0, out


def straightforward_seconds(stop: float, step: float) -> float:
    """The straightforward NumPy loop over the ride (loads, excitations and k_c from the monolithic run)."""
    from components.params import DEFAULT_PARAMS

    mono = run_monolithic(MonolithicConfig(t_stop=stop))
    loads, e = mono[list(AERO_NAMES)].to_numpy(), mono[list(EXCITATION_NAMES)].to_numpy()
    k = mono[[f"k_c{i}" for i in range(1, 13)]].to_numpy()
    seconds, _ = timed(straightforward.run, DEFAULT_PARAMS.as_dict(), step, loads, e, k)
    return seconds


def dostep_costs(stop: float, resolver) -> dict[str, float]:
    """Microseconds per doStep from C (the master's kernel), per FMU; ``ElevatorDynamics (fixed)`` too."""
    costs = {}
    for scenario, suffix in (("paper_timevarying", ""), ("paper_fixed", " (fixed)")):
        per_call, _ = bench_master.fmi_call_costs(bench_master.paper_scenario(stop, scenario), resolver)
        for comp, calls in per_call.items():
            if comp in NAMES and (suffix == "" or comp == "dyn"):
                costs[NAMES[comp] + suffix] = calls["doStep"]
    return costs


def native_scenario(stop: float, folder: Path) -> Path:
    """``paper_timevarying.toml`` with the native FMUs and the ride shortened to ``stop``."""
    text = (ROOT / "scenarios" / "paper_timevarying.toml").read_text(encoding="utf-8")
    for name in NAMES.values():
        text = text.replace(f'"builtin:{name}"', f'"builtin:{name}_native"')
    path = folder / "paper_native.toml"
    path.write_text(text, encoding="utf-8")
    return path


def run_process_seconds(scenario: Path, stop: float, out: Path) -> float:
    """``elevator-cosim run`` as a user starts it, wall clock."""
    command = [sys.executable, "-m", "elevator_cosim.cli", "run", str(scenario), "--set", f"experiment.stop={stop}",
               "-o", str(out)]
    seconds, result = timed(subprocess.run, command, capture_output=True, text=True, cwd=ROOT)
    if result.returncode != 0:
        raise RuntimeError(f"{' '.join(command)} failed:\n{result.stderr[-3000:]}")
    return seconds


def fmpy_seconds(path: Path, stop: float) -> float:
    """FMPy's ``simulate_fmu`` of one FMU alone (default inputs), the ride at 1 ms."""
    import fmpy

    seconds, _ = timed(fmpy.simulate_fmu, str(path), stop_time=stop, step_size=1e-3, output_interval=1e-3)
    return seconds


def fmusim_seconds(path: Path, stop: float) -> float | None:
    """The Reference FMUs' fmusim (``$FMUSIM``) on one FMU alone, or None without it."""
    fmusim = os.environ.get("FMUSIM") or shutil.which("fmusim")
    if not fmusim:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        command = [fmusim, "--interface-type", "cs", "--stop-time", repr(stop), "--output-interval", "0.001",
                   "--output-file", str(Path(tmp) / "out.csv"), str(path)]
        seconds, result = timed(subprocess.run, command, capture_output=True, text=True)
    return seconds if result.returncode == 0 else None


def omsimulator_seconds(stop: float, native: bool, folder: Path) -> float | None:
    """OMSimulator (``$OMSIMULATOR``) on the exported paper SSP, wall clock, or None without it."""
    oms = os.environ.get("OMSIMULATOR") or shutil.which("OMSimulator")
    if not oms:
        return None
    from elevator_cosim import cli

    ssp = folder / f"paper_{'native' if native else 'python'}.ssp"
    args = ["export-ssp", str(ROOT / "scenarios" / "paper_timevarying.toml"), "-o", str(ssp)]
    if cli.main(args + (["--native"] if native else [])) != 0:
        return None
    seconds, result = timed(subprocess.run, [oms, str(ssp), f"--stopTime={stop!r}",
                                             f"--resultFile={folder / (ssp.stem + '.mat')}"],
                            capture_output=True, text=True)
    return seconds if result.returncode == 0 else None


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--stop", type=float, default=22.0, help="ride length [s] (default: the paper's 22 s)")
    parser.add_argument("--markdown", action="store_true", help="print the README table")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    stop, step = args.stop, 1e-3
    n_steps = int(round(stop / step))
    from bench_physics import machine

    print(f"machine: {machine()}")
    print(f"ride: {stop} s at {step} s ({n_steps} steps)")
    results: dict = {"n_steps": n_steps}
    for kind, resolver in (("python", fmu_resolver), ("native", native_resolver)):
        sc = bench_master.paper_scenario(stop)
        bench_master.master(bench_master.paper_scenario(min(stop, 0.1)), resolver)  # build, load, warm up
        results[f"master.{kind}"], _ = bench_master.master(sc, resolver)
        results[f"doStep.{kind}"] = dostep_costs(min(stop, 5.0), resolver)
    results["straightforward"] = straightforward_seconds(stop, step)
    with tempfile.TemporaryDirectory() as tmp:
        scenario = native_scenario(stop, Path(tmp))
        results["run.python"] = run_process_seconds(ROOT / "scenarios" / "paper_timevarying.toml", stop,
                                                    Path(tmp) / "py")
        results["run.native"] = run_process_seconds(scenario, stop, Path(tmp) / "native")
        for kind in ("python", "native"):
            results[f"omsimulator.{kind}"] = omsimulator_seconds(stop, kind == "native", Path(tmp))
    for kind, suffix in (("python", ""), ("native", "_native")):
        for name in NAMES.values():
            path = Path(fmu_resolver(f"builtin:{name}{suffix}", None))
            results[f"fmpy.{kind}.{name}"] = fmpy_seconds(path, stop)
            results[f"fmusim.{kind}.{name}"] = fmusim_seconds(path, stop)
    report(results)
    if args.markdown:
        markdown(results)
    return results


def report(r: dict) -> None:
    n, loop = r["n_steps"], r["straightforward"]
    print(f"\n{'doStep from C [us]':32s} {'Python FMU':>11s} {'native':>9s} {'ratio':>7s}")
    for name, py in r["doStep.python"].items():
        nat = r["doStep.native"][name]
        print(f"{name:32s} {py:11.3f} {nat:9.3f} {nat / py:7.3f}")
    print(f"\n{'paper ride':44s} {'seconds':>8s} {'per step':>10s} {'/ loop':>8s}")
    rows = [("straightforward NumPy loop", loop), ("our master, Python FMUs", r["master.python"]),
            ("our master, native FMUs", r["master.native"]), ("`elevator-cosim run`, Python FMUs", r["run.python"]),
            ("`elevator-cosim run`, native FMUs", r["run.native"])]
    for label, sec in rows:
        print(f"{label:44s} {sec:8.3f} {sec / n * 1e6:8.2f} us {sec / loop:8.3f}")
    if r.get("omsimulator.native") is not None:
        print(f"OMSimulator, the paper SSP: Python FMUs {r['omsimulator.python']:.2f} s, "
              f"native FMUs {r['omsimulator.native']:.2f} s")
    print(f"\n{'one FMU alone, the ride':32s} {'host':>8s} {'Python':>9s} {'native':>9s}")
    for host in ("fmpy", "fmusim"):
        for name in NAMES.values():
            py, nat = r[f"{host}.python.{name}"], r[f"{host}.native.{name}"]
            if py is not None or nat is not None:
                print(f"{name:32s} {host:>8s} {py if py is not None else float('nan'):9.3f} "
                      f"{nat if nat is not None else float('nan'):9.3f}")


def markdown(r: dict) -> None:
    n, loop = r["n_steps"], r["straightforward"]
    print("\n| host | what | Python FMUs | native FMUs | native / Python |\n|---|---|---|---|---|")
    for name, py in r["doStep.python"].items():
        nat = r["doStep.native"][name]
        print(f"| C (master's kernel) | {name} doStep | {py:.2f} µs | {nat:.2f} µs | {nat / py:.3f} |")
    for label, key in (("our master", "master"), ("`elevator-cosim run` (process)", "run")):
        py, nat = r[f"{key}.python"], r[f"{key}.native"]
        print(f"| {label} | paper ride, {n} steps | {py:.2f} s ({py / loop:.2f}x loop) | "
              f"{nat:.2f} s ({nat / loop:.3f}x loop) | {nat / py:.3f} |")
    py, nat = r.get("omsimulator.python"), r.get("omsimulator.native")
    if py is not None and nat is not None:
        print(f"| OMSimulator | paper SSP, {n} steps | {py:.2f} s | {nat:.2f} s | {nat / py:.3f} |")
    for host in ("fmpy", "fmusim"):
        for name in NAMES.values():
            py, nat = r[f"{host}.python.{name}"], r[f"{host}.native.{name}"]
            if py is not None and nat is not None:
                print(f"| {host} | {name} alone, the ride | {py:.2f} s | {nat:.2f} s | {nat / py:.3f} |")
    print(f"\nstraightforward NumPy loop: {loop:.2f} s ({loop / n * 1e6:.1f} µs per step)")


if __name__ == "__main__":
    main()
