"""Time the co-simulation master against a bare hand-written FMPy loop and the
monolithic runner, on the same FMUs, in one process.

Usage::

    python benchmarks/bench_master.py                 # scenarios/paper_timevarying.toml
    python benchmarks/bench_master.py --stop 2        # shorter run
    python benchmarks/bench_master.py --test-fmus     # trivial test FMUs: master overhead only

The bare loop is what a user would write with FMPy's own API (``setReal`` /
``doStep`` / ``getReal`` with lists) in Gauss–Seidel order, recording every
step into a preallocated array; it initializes the same way as the master
(parameters, init mode, outputs propagated in order, exit in order). Times
cover initialization and stepping, not FMU extraction. One run of each,
printed with ratios (``--repeat N`` keeps the fastest of N alternated runs,
useful on a loaded machine); also the largest difference between master and bare
loop results (should be 0: same calls, same order). The master runs with its
compiled step kernel (``cosim.kernel``) and with its Python loop
(``Execution(..., kernel=False)``), side by side; their results must be identical.
"""
from __future__ import annotations

import argparse
import dataclasses
import logging
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

import fmpy  # noqa: E402
from fmpy.fmi2 import FMU2Slave  # noqa: E402

from cosim.execution import Execution, grid_steps  # noqa: E402
from cosim.system import resolve_system  # noqa: E402
from elevator_cosim.resolver import fmu_resolver as default_fmu_resolver  # noqa: E402
from cosim.spec import Scenario  # noqa: E402


def bare_loop(scenario: Scenario, paths: dict[str, Path], columns: list[str]) -> tuple[float, np.ndarray]:
    """Hand-written FMPy Gauss–Seidel loop; returns (seconds, results (n_points, 1 + n_cols))."""
    exp = scenario.experiment
    n_steps = grid_steps(exp.start, exp.stop, exp.step)
    fmus, mds, dirs = {}, {}, []
    try:
        for c in scenario.components:
            md = fmpy.read_model_description(str(paths[c.name]), validate=False)
            d = fmpy.extract(str(paths[c.name]))
            dirs.append(d)
            fmu = FMU2Slave(guid=md.guid, unzipDirectory=d,
                            modelIdentifier=md.coSimulation.modelIdentifier, instanceName=c.name)
            fmu.instantiate()
            fmus[c.name], mds[c.name] = fmu, {v.name: v for v in md.modelVariables}
        t0 = time.perf_counter()
        for c in scenario.components:
            fmu, var = fmus[c.name], mds[c.name]
            fmu.setupExperiment(startTime=exp.start, stopTime=exp.stop)
            for name, value in c.parameters.items():
                v = var[name]
                if v.type == "Real":
                    fmu.setReal([v.valueReference], [float(value)])
                elif v.type in ("Integer", "Enumeration"):
                    fmu.setInteger([v.valueReference], [int(value)])
                elif v.type == "Boolean":
                    fmu.setBoolean([v.valueReference], [bool(value)])
                else:
                    fmu.setString([v.valueReference], [str(value)])
        # wiring: per component, input refs and the (component, output) feeding each
        wiring = []
        for c in scenario.components:
            conns = [k for k in scenario.connections if k.target.component == c.name]
            in_vrs = [mds[c.name][k.target.variable].valueReference for k in conns]
            srcs = [(k.source.component, k.source.variable, k.factor, k.offset) for k in conns]
            out_names = [v.name for v in mds[c.name].values() if v.causality == "output" and v.type == "Real"]
            out_vrs = [mds[c.name][n].valueReference for n in out_names]
            wiring.append((fmus[c.name], c.name, in_vrs, srcs, out_names, out_vrs))
        values: dict[tuple[str, str], float] = {}

        def fetch(fmu, name, out_names, out_vrs):
            for n, x in zip(out_names, fmu.getReal(out_vrs)):
                values[(name, n)] = x

        def push(fmu, in_vrs, srcs):
            if in_vrs:
                fmu.setReal(in_vrs, [f * values[(sc, sv)] + o for sc, sv, f, o in srcs])

        for fmu, *_ in wiring:
            fmu.enterInitializationMode()
        for fmu, name, in_vrs, srcs, out_names, out_vrs in wiring:
            fetch(fmu, name, out_names, out_vrs)
        for _ in range(2):
            for fmu, name, in_vrs, srcs, out_names, out_vrs in wiring:
                push(fmu, in_vrs, srcs)
                fetch(fmu, name, out_names, out_vrs)
        for fmu, name, in_vrs, srcs, out_names, out_vrs in wiring:
            push(fmu, in_vrs, srcs)
            fmu.exitInitializationMode()
            fetch(fmu, name, out_names, out_vrs)
        for _ in range(2):
            for fmu, name, in_vrs, srcs, out_names, out_vrs in wiring:
                push(fmu, in_vrs, srcs)
                fetch(fmu, name, out_names, out_vrs)
        keys = [tuple(col.split(".", 1)) for col in columns]
        rec = np.empty((n_steps + 1, 1 + len(columns)))
        rec[0, 0] = exp.start
        rec[0, 1:] = [values[k] for k in keys]
        h = exp.step
        for n in range(n_steps):
            t = exp.start + n * h
            for fmu, name, in_vrs, srcs, out_names, out_vrs in wiring:
                push(fmu, in_vrs, srcs)
                fmu.doStep(t, h)
                fetch(fmu, name, out_names, out_vrs)
            rec[n + 1, 0] = exp.start + (n + 1) * h
            rec[n + 1, 1:] = [values[k] for k in keys]
        elapsed = time.perf_counter() - t0
        for fmu in fmus.values():
            fmu.terminate()
        return elapsed, rec
    finally:
        for fmu in fmus.values():
            try:
                fmu.freeInstance()
            except Exception:
                pass
        for d in dirs:
            shutil.rmtree(d, ignore_errors=True)


def master(scenario: Scenario, resolver, kernel: bool = True) -> tuple[float, "object"]:
    with Execution(resolve_system(scenario, resolver), kernel=kernel) as ex:  # extraction/instantiation not timed
        t0 = time.perf_counter()
        frame = ex.run()
        elapsed = time.perf_counter() - t0
    if ex.kernel_used != kernel:
        print(f"note: the master's compiled kernel was not used: {ex.kernel_reason}")
    return elapsed, frame


def fmi_call_costs(scenario: Scenario, resolver) -> tuple[dict[str, dict[str, float]], float]:
    """Per component, microseconds per step in setReal / doStep / getReal, timed from C by the kernel,
    and the microseconds per step of that run."""
    with Execution(resolve_system(scenario, resolver), timings=True) as ex:
        t0 = time.perf_counter()
        ex.run()
        per_step = (time.perf_counter() - t0) / max(1, ex.n_steps) * 1e6
    return {name: {k: t[k] / max(1, t["steps"]) * 1e6 for k in ("setReal", "doStep", "getReal")}
            for name, t in ex.timings().items()}, per_step


def paper_scenario(stop: float | None, name: str = "paper_timevarying") -> Scenario:
    """A shipped scenario (``scenarios/<name>.toml``), optionally shortened to ``stop`` [s]."""
    from cosim.scenario import load_scenario

    sc = load_scenario(ROOT / "scenarios" / f"{name}.toml")
    if stop is not None:
        sc.experiment = dataclasses.replace(sc.experiment, stop=stop)
    return sc


def test_fmu_scenario(stop: float | None, build_dir: Path):
    from fmu_sources.helpers import comp, conn, get_fmus, resolver_for, scenario

    fmus = get_fmus(build_dir)
    sc = scenario(
        [comp("r", "Ramp"), comp("g", "Gain", k=2.0), comp("l", "Lag")],
        [conn("r.y", "g.u"), conn("g.y", "l.u")],
        outputs=["r.y", "g.y", "l.x"], stop=stop or 22.0, step=1e-3,
    )
    return sc, resolver_for(fmus)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--stop", type=float, default=None, help="override experiment.stop [s]")
    parser.add_argument("--test-fmus", action="store_true", help="trivial test FMUs instead of ours")
    parser.add_argument("--no-monolithic", action="store_true")
    parser.add_argument("--repeat", type=int, default=1,
                        help="alternate master and bare runs this many times, report the fastest of each")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)

    with tempfile.TemporaryDirectory() as tmp:
        if args.test_fmus:
            sc, resolver = test_fmu_scenario(args.stop, Path(tmp))
        else:
            sc, resolver = paper_scenario(args.stop), default_fmu_resolver
        scenario_dir = Path(sc.source).parent if sc.source else None
        paths = {c.name: Path(resolver(c.fmu, scenario_dir)) for c in sc.components}
        n_steps = grid_steps(sc.experiment.start, sc.experiment.stop, sc.experiment.step)
        print(f"scenario {sc.name}: {len(sc.components)} FMUs, {n_steps} steps of {sc.experiment.step} s")

        t_master = t_python = t_bare = float("inf")
        for _ in range(max(1, args.repeat)):
            t, frame = master(sc, resolver)
            t_master = min(t_master, t)
            t, frame_py = master(sc, resolver, kernel=False)
            t_python = min(t_python, t)
            t, rec = bare_loop(sc, paths, list(frame.columns[1:]))
            t_bare = min(t_bare, t)
        diff = float(np.max(np.abs(frame.to_numpy() - rec))) if rec.shape == frame.shape else float("nan")
        same = frame.equals(frame_py)
        print(f"master (kernel)       {t_master:8.3f} s  ({t_master / n_steps * 1e6:7.1f} us/step)")
        print(f"master (Python loop)  {t_python:8.3f} s  ({t_python / n_steps * 1e6:7.1f} us/step)")
        print(f"bare FMPy loop        {t_bare:8.3f} s  ({t_bare / n_steps * 1e6:7.1f} us/step)")
        print(f"kernel / Python loop  {t_master / t_python:8.3f}   results identical: {same}")
        print(f"master / bare         {t_master / t_bare:8.3f}   (target <= 1.25); max |master - bare| = {diff:.3g}")
        costs, per_step = fmi_call_costs(sc, resolver)
        for name, c in costs.items():
            print(f"  {name:12s} FMI calls timed from C: setReal {c['setReal']:6.2f}  doStep {c['doStep']:7.2f}  "
                  f"getReal {c['getReal']:6.2f} us/step")
        in_calls = sum(sum(c.values()) for c in costs.values())
        print(f"  in that run: {per_step:.2f} us/step, of which outside the FMI calls {per_step - in_calls:.2f}")

        if not args.test_fmus and not args.no_monolithic:
            from components.monolithic import MonolithicConfig, run_monolithic

            cfg = MonolithicConfig(t_start=sc.experiment.start, t_stop=sc.experiment.stop, dt=sc.experiment.step)
            t0 = time.perf_counter()
            mono = run_monolithic(cfg)
            t_mono = time.perf_counter() - t0
            print(f"monolithic            {t_mono:8.3f} s  ({t_mono / n_steps * 1e6:7.1f} us/step)")
            print(f"master / mono         {t_master / t_mono:8.3f}")
            for col in ("a_cx", "a_cy"):
                if f"dyn.{col}" in frame:
                    a, b = frame[f"dyn.{col}"].to_numpy(), mono[col].to_numpy()
                    rel = np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300)
                    print(f"max |dyn.{col} - monolithic| / max|monolithic| = {rel:.3g}")


if __name__ == "__main__":
    main()
