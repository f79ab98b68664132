"""Per-run saving of the slave pool (reset instances reused) against fresh instances per run.

Usage::

    python benchmarks/bench_pool.py                       # 0.2 s rides, 10 runs each way
    python benchmarks/bench_pool.py --stop 1 --runs 5
    python benchmarks/bench_pool.py --scenario scenarios/paper_fixed.toml
    python benchmarks/bench_pool.py --workers 2           # on a Dask LocalCluster: wall time of the batch

Each run is :func:`elevator_cosim.engine.simulate` of the scenario with its
own ``rail.seed`` (as an ensemble would), alternately with fresh instances
(``pool=None``: extract, load, instantiate, free every run) and through one
:class:`cosim.pool.SlavePool` (after its first run: ``fmi2Reset`` only). The
pool's first run, which opens the instances, is timed apart. Reports the median
wall time per run of each, the saving per run, the ratio, and checks that both
ways give identical results. With ``--workers N`` the runs go through
:class:`elevator_cosim.engine.Engine` on a LocalCluster instead (each worker's
own pool against ``pool=None``), alternating two batches each way after a
warm-up, and the wall time of each batch is reported.
"""
from __future__ import annotations

import argparse
import logging
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cosim.pool import SlavePool  # noqa: E402
from elevator_cosim.engine import Engine, simulate  # noqa: E402

def _fresh(task: tuple) -> float:
    t0 = time.perf_counter()
    simulate(task[0], task[1], pool=None)
    return time.perf_counter() - t0


def _pooled(task: tuple) -> float:
    t0 = time.perf_counter()
    simulate(task[0], task[1])  # the worker's own pool
    return time.perf_counter() - t0


def on_cluster(scenario: str, base: tuple, runs: int, workers: int) -> dict[str, float]:
    """Batches of ``runs`` runs each way on a LocalCluster; wall time per batch [s]."""
    tasks = [(scenario, base + (f"rail.seed={seed}",)) for seed in range(runs)]
    walls: dict[str, list[float]] = {"fresh": [], "pooled": []}
    with Engine(workers=workers) as engine:
        for fn in (_pooled, _fresh):  # warm-up: FMUs located, imports done, pools filled
            list(engine.map(fn, tasks[: 2 * workers]))
        for fn in (_fresh, _pooled, _fresh, _pooled):
            t0 = time.perf_counter()
            list(engine.map(fn, tasks))
            walls[fn.__name__[1:]].append(time.perf_counter() - t0)
    f, p = min(walls["fresh"]), min(walls["pooled"])
    print(f"{runs} runs of {Path(scenario).name} on {workers} workers: fresh {f:.2f} s, pooled {p:.2f} s "
          f"(best of 2 batches; {(f - p) / runs * 1e3:.1f} ms less wall time per run, fresh/pooled = {f / p:.2f})")
    return {"fresh_s": f, "pooled_s": p, "ratio": f / p}


def main(argv: list[str] | None = None) -> dict[str, float]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default=str(ROOT / "scenarios" / "paper_timevarying.toml"))
    parser.add_argument("--stop", type=float, default=0.2, help="ride length [s] (default 0.2)")
    parser.add_argument("--step", type=float, default=2e-3, help="communication step [s] (default 2e-3)")
    parser.add_argument("--runs", type=int, default=10, help="runs each way (default 10)")
    parser.add_argument("--workers", type=int, default=None, help="run on a Dask LocalCluster of N workers")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)

    base = (f"experiment.stop={args.stop}", f"experiment.step={args.step}")
    if args.workers:
        return on_cluster(args.scenario, base, args.runs, args.workers)
    simulate(args.scenario, base + ("rail.seed=0",), pool=None)  # build/locate the FMUs, warm imports
    fresh, pooled = [], []
    with SlavePool() as pool:
        t0 = time.perf_counter()
        simulate(args.scenario, base + ("rail.seed=0",), pool=pool)
        first = time.perf_counter() - t0
        for seed in range(1, args.runs + 1):
            overrides = base + (f"rail.seed={seed}",)
            t0 = time.perf_counter()
            a = simulate(args.scenario, overrides, pool=None)
            fresh.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            b = simulate(args.scenario, overrides, pool=pool)
            pooled.append(time.perf_counter() - t0)
            if not a.equals(b):
                raise SystemExit(f"seed {seed}: pooled run differs from the fresh run")
        stats = dict(pool.stats)
    f, p = statistics.median(fresh), statistics.median(pooled)
    print(f"scenario {Path(args.scenario).name}, ride {args.stop} s, step {args.step} s, {args.runs} runs each way")
    print(f"fresh instances per run : {f * 1e3:8.1f} ms (median)")
    print(f"pooled (fmi2Reset)      : {p * 1e3:8.1f} ms (median); the pool's first run {first * 1e3:.1f} ms")
    print(f"saving per run          : {(f - p) * 1e3:8.1f} ms  ({(f - p) / f:.0%}; fresh/pooled = {f / p:.2f})")
    print(f"pool: {stats}; results identical: yes")
    return {"fresh_s": f, "pooled_s": p, "first_s": first, "ratio": f / p}


if __name__ == "__main__":
    main()
