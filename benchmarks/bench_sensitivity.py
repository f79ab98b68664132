"""The default sensitivity study (not a test): wall time and runs/s in-process and on Dask workers.

    python benchmarks/bench_sensitivity.py [--samples 1024] [--workers 2] [--measure 128] [--stop 22]
    python benchmarks/bench_sensitivity.py --full [--samples 1024] [--workers 2]

The default study varies every parameter of ``elevator_cosim.sensitivity.DEFAULT_RANGES``
(D of them: N (D + 2) parameter sets, 2 paired runs each, one rail seed). Without ``--full`` it
runs the first ``--measure`` sets of that design in-process (in one thread and on ``--threads``
threads, the CLI's default) and on ``--workers`` Dask workers, measured in one run, and extrapolates the full design from the workers' rate (sets cost the same
on average: the design fills the box evenly). ``--full`` runs the whole design on the workers.
Times include each chunk's statics, rails, runs and ride figures, not the cluster's start-up
(printed apart) nor the Sobol analysis (seconds).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from elevator_cosim import sensitivity as sa
from elevator_cosim.engine import Engine


def cpu_timed_chunk(chunk: sa.SampleChunk) -> tuple[list, float]:
    """:func:`sa.run_chunk` and the CPU time it took in its thread [s]."""
    t0 = time.thread_time()
    rows = sa.run_chunk(chunk)
    return rows, time.thread_time() - t0


def timed_sets(plan: sa.SensitivityPlan, todo: list[int], workers: int | None,
               threads: int = 1) -> tuple[float, float, float]:
    """(wall time of the runs, cluster start-up, CPU time of the chunks) [s] of the samples ``todo``."""
    with tempfile.TemporaryDirectory() as tmp:
        store = sa.RunStore(Path(tmp) / "samples.csv", ("sample",), sa.sample_columns(plan.names))
        t0 = time.perf_counter()
        with Engine(workers, threads=threads) as engine:
            started = time.perf_counter()
            n_workers = workers or threads
            tasks = sa.chunks(plan, todo, True, max(1, min(sa.chunk_size(plan, True, n_workers),
                                                           -(-len(todo) // (2 * n_workers)))))
            cpu = 0.0
            for _, result in engine.map(cpu_timed_chunk, tasks):
                if isinstance(result, BaseException):
                    raise result
                rows, seconds = result
                cpu += seconds
                for row in rows:
                    store.append(row)
            wall = time.perf_counter() - started
        failed = int((store.frame()["error"].fillna("").astype(str) != "").sum())
    if failed:
        print(f"  ({failed} failed sets)")
    return wall, started - t0, cpu


def main(argv: list[str] | None = None) -> dict[str, float]:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--samples", type=int, default=1024, help="Saltelli N of the study (default 1024)")
    p.add_argument("--workers", type=int, default=2, help="Dask workers (default 2)")
    p.add_argument("--threads", type=int, default=2, help="in-process threads of the second row (default 2)")
    p.add_argument("--measure", type=int, default=128, help="sets measured (default 128)")
    p.add_argument("--stop", type=float, default=22.0, help="ride [s] (default 22)")
    p.add_argument("--full", action="store_true", help="run the whole design on the workers")
    args = p.parse_args(argv)
    bounds = {k: (lo, hi) for k, (lo, hi, _) in sa.DEFAULT_RANGES.items()}
    plan = sa.SensitivityPlan(bounds, args.samples, (0,), args.stop)
    n_sets = len(plan.samples)
    print(f"default study: D = {len(bounds)}, N = {args.samples}: {n_sets} sets, {2 * n_sets} runs "
          f"of {args.stop:g} s")
    results: dict[str, float] = {"sets": n_sets}
    if args.full:
        wall, start, cpu = timed_sets(plan, list(range(n_sets)), args.workers)
        print(f"full design on {args.workers} workers: {wall:.1f} s ({2 * n_sets / wall:.1f} runs/s; "
              f"cluster start {start:.1f} s; CPU {cpu:.0f} s)")
        results.update(full_wall_s=wall, runs_per_s=2 * n_sets / wall)
        return results
    todo = list(range(min(args.measure, n_sets)))
    local, _, cpu_local = timed_sets(plan, todo, None)
    threaded, _, cpu_threaded = timed_sets(plan, todo, None, args.threads)
    dask, start, cpu_dask = timed_sets(plan, todo, args.workers)
    rate = len(todo) / dask
    print(f"{'backend':24s} {'sets':>5s} {'wall':>8s} {'runs/s':>7s} {'CPU/set':>8s}")
    print(f"{'in-process':24s} {len(todo):5d} {local:7.1f}s {2 * len(todo) / local:7.2f} "
          f"{cpu_local / len(todo):7.3f}s")
    print(f"{f'in-process, {args.threads} threads':24s} {len(todo):5d} {threaded:7.1f}s "
          f"{2 * len(todo) / threaded:7.2f} {cpu_threaded / len(todo):7.3f}s")
    print(f"{f'dask, {args.workers} workers':24s} {len(todo):5d} {dask:7.1f}s {2 * rate:7.2f} "
          f"{cpu_dask / len(todo):7.3f}s   (cluster start {start:.1f} s)")
    print(f"workers / in-process wall time: {dask / local:.3f}; {args.threads} threads / in-process: "
          f"{threaded / local:.3f} (this machine, now)")
    idle = cpu_dask / len(todo) * n_sets / args.workers
    print(f"full design on {args.workers} workers, from the measured wall rate: {n_sets / rate:.0f} s "
          f"({n_sets / rate / 60:.1f} min); from the CPU time per set on {args.workers} idle cores: "
          f"{idle:.0f} s ({idle / 60:.1f} min, {2 * n_sets / idle:.1f} runs/s)")
    results.update(local_s=local, threads_s=threaded, dask_s=dask, ratio=dask / local, runs_per_s=2 * rate,
                   extrapolated_s=n_sets / rate, idle_estimate_s=idle)
    return results


if __name__ == "__main__":
    main()
