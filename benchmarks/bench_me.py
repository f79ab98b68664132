"""Cost per communication step of model exchange FMUs in the master against ``fmpy.simulate_fmu``.

Cases (each the same FMU, tolerance, solver (CVODE BDF) and output grid in both):

* ``BouncingBall``: state events (the Reference FMU with ``--reference DIR``, else the C test
  FMU ``MEBall`` of tests/c_fmu);
* ``VanDerPol``: a nonlinear oscillator (Reference FMU, only with ``--reference``);
* ``pair``: two coupled ``MEOscillator`` instances integrated as one ODE system in the master;
  FMPy cannot couple ME FMUs, so its figure is two ``simulate_fmu`` runs of one instance each.

Both sides are timed end to end (extract, instantiate, initialize, integrate, terminate), one
run each, alternating, best of ``--repeat``; printed are microseconds per communication step
and the ratio master / FMPy (below 1: the master is faster).

Usage::

    python benchmarks/bench_me.py [--reference DIR] [--steps 20000] [--repeat 3]
"""
from __future__ import annotations

import argparse
import importlib.util
import logging
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def c_fmu(model: str, folder: Path) -> Path:
    """A C test FMU of tests/c_fmu, built into ``folder``."""
    spec = importlib.util.spec_from_file_location("c_fmu_build", ROOT / "tests" / "c_fmu" / "build.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.build_c_fmu(folder, model=model)


def master(components: list[dict], connections: dict, stop: float, step: float) -> float:
    """Wall time [s] of one master run."""
    from cosim.execution import Execution
    from cosim.scenario import scenario_from_dict
    from cosim.system import resolve_system

    system = resolve_system(scenario_from_dict({"name": "bench", "experiment": {"stop": stop, "step": step},
                                                "components": components, "connections": connections}))
    t0 = time.perf_counter()
    with Execution(system, logging_on=False) as ex:
        ex.run()
    return time.perf_counter() - t0


def fmpy_run(fmu: Path, stop: float, step: float, tolerance: float, start_values: dict | None = None) -> float:
    """Wall time [s] of one ``fmpy.simulate_fmu`` model exchange run."""
    import fmpy

    t0 = time.perf_counter()
    fmpy.simulate_fmu(str(fmu), fmi_type="ModelExchange", stop_time=stop, output_interval=step,
                      relative_tolerance=tolerance, start_values=start_values or {}, record_events=False)
    return time.perf_counter() - t0


def cases(reference: Path | None, folder: Path, steps: int) -> list[tuple[str, callable, callable, int]]:
    """``(name, master run, FMPy run, communication steps)`` of each case."""
    out = []
    ball = reference / "BouncingBall.fmu" if reference else c_fmu("MEBall", folder)
    step = 3.0 / steps
    comp = [{"name": "bb", "fmu": str(ball), "interface": "model-exchange", "tolerance": 1e-6}]
    out.append(("BouncingBall", lambda: master(comp, {}, 3.0, step), lambda: fmpy_run(ball, 3.0, step, 1e-6), steps))
    if reference:
        vdp = reference / "VanDerPol.fmu"
        vstep = 20.0 / steps
        vcomp = [{"name": "vdp", "fmu": str(vdp), "interface": "model-exchange", "tolerance": 1e-6}]
        out.append(("VanDerPol", lambda: master(vcomp, {}, 20.0, vstep),
                    lambda: fmpy_run(vdp, 20.0, vstep, 1e-6), steps))
    osc = c_fmu("MEOscillator", folder)
    a, b = {"k0": 1.0, "kc": 0.5, "x0": 1.0}, {"k0": 1.0, "kc": 0.5}
    pair = [{"name": n, "fmu": str(osc), "interface": "model-exchange", "tolerance": 1e-6, "parameters": p}
            for n, p in (("a", a), ("b", b))]
    links = {"a.x": "b.ux", "a.v": "b.uv", "b.x": "a.ux", "b.v": "a.uv"}
    pstep = 10.0 / steps
    out.append(("pair", lambda: master(pair, links, 10.0, pstep),
                lambda: fmpy_run(osc, 10.0, pstep, 1e-6, a) + fmpy_run(osc, 10.0, pstep, 1e-6, b), steps))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reference", type=Path, default=None,
                        help="folder of Reference FMUs built for FMI 2.0 (BouncingBall.fmu, VanDerPol.fmu)")
    parser.add_argument("--steps", type=int, default=20000, help="communication steps per run")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    with tempfile.TemporaryDirectory() as tmp:
        print("| case | master [us/step] | fmpy.simulate_fmu [us/step] | master / FMPy |")
        print("|---|---|---|---|")
        for name, ours, theirs, steps in cases(args.reference, Path(tmp), args.steps):
            best_ours = best_theirs = float("inf")
            for _ in range(args.repeat):
                best_ours = min(best_ours, ours())
                best_theirs = min(best_theirs, theirs())
            print(f"| {name} | {best_ours / steps * 1e6:.1f} | {best_theirs / steps * 1e6:.1f} | "
                  f"{best_ours / best_theirs:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
