"""Per-step cost of the master on FMI 3.0 FMUs against the same model as FMI 2.0.

The modelica/Reference-FMUs ``Feedthrough`` model, built from one source as FMI 2.0
(``cmake -DFMI_VERSION=2``) and FMI 3.0 (``-DFMI_VERSION=3``): three instances in a
Gauss-Seidel chain, each passing its Float64, Int32 and Boolean outputs to the next one's
inputs (6 connections), the last one's three outputs recorded. The same scenario runs on
both builds, with the compiled step kernel and with the Python loop; printed are
microseconds per step and the FMI 3.0 / FMI 2.0 ratio of each loop, measured in one run
(alternating, best of ``--repeat``).

Usage::

    python benchmarks/bench_fmi3_step.py --fmi2 B2/fmus/Feedthrough.fmu --fmi3 B3/fmus/Feedthrough.fmu
    python benchmarks/bench_fmi3_step.py ... --steps 20000 --repeat 5
"""
from __future__ import annotations

import argparse
import logging
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

PORTS = ("Float64_continuous", "Int32", "Boolean")


def scenario(fmu: Path, steps: int) -> str:
    conns = "".join(f'  {{ from = "f{k}.{p}_output", to = "f{k + 1}.{p}_input" }},\n' for k in (1, 2) for p in PORTS)
    comps = "".join(f'[[components]]\nname = "f{k}"\nfmu = "{fmu}"\n\n' for k in (1, 2, 3))
    outs = ", ".join(f'"f3.{p}_output"' for p in PORTS)
    return (f'name = "chain"\nconnections = [\n{conns}]\n\n[experiment]\nstop = {steps * 1e-3!r}\nstep = 0.001\n\n'
            f'{comps}[outputs]\nvariables = [{outs}]\n')


def per_step(system, kernel: bool, steps: int) -> tuple[float, str | None]:
    from cosim.execution import Execution

    with Execution(system, kernel=kernel, logging_on=False) as ex:
        ex.initialize()
        t0 = time.perf_counter()
        ex.run()
        elapsed = time.perf_counter() - t0
    return elapsed / steps * 1e6, (None if ex.kernel_used else ex.kernel_reason)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fmi2", type=Path, required=True, help="Feedthrough.fmu built as FMI 2.0")
    parser.add_argument("--fmi3", type=Path, required=True, help="Feedthrough.fmu built as FMI 3.0")
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)

    from cosim.scenario import load_scenario
    from cosim.system import resolve_system

    systems = {}
    with tempfile.TemporaryDirectory() as tmp:
        for version, fmu in (("FMI 2.0", args.fmi2), ("FMI 3.0", args.fmi3)):
            path = Path(tmp) / f"{version[-3]}.toml"
            path.write_text(scenario(fmu.resolve(), args.steps), encoding="utf-8")
            systems[version] = resolve_system(load_scenario(path))
    best: dict[tuple[str, bool], float] = {}
    for _ in range(args.repeat):
        for kernel in (True, False):
            for version, system in systems.items():
                us, reason = per_step(system, kernel, args.steps)
                if kernel and reason:
                    print(f"{version}: kernel not used: {reason}")
                key = (version, kernel)
                best[key] = min(best.get(key, us), us)
    print(f"3 x Feedthrough, 6 typed connections, {args.steps} steps, best of {args.repeat} (us/step):")
    for kernel, name in ((True, "compiled kernel"), (False, "Python loop")):
        two, three = best[("FMI 2.0", kernel)], best[("FMI 3.0", kernel)]
        print(f"  {name:16s} FMI 2.0 {two:7.2f}  FMI 3.0 {three:7.2f}  ratio 3.0/2.0 {three / two:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
