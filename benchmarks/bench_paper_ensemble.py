"""Full-size paper ensembles (not a test): wall time of the monolithic batched path and of the
co-simulation path in-process and on a Dask LocalCluster, measured in one run.

    python benchmarks/bench_paper_ensemble.py --seeds 0:10 [--workers 2] [--stop 22] [--skip-cosim]

Prints the wall time per run of each path and their ratios; ratios matter more than seconds
on a shared machine.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from elevator_cosim import paper_study as ps
from elevator_cosim.engine import Engine, RunStore


def _timed(label: str, plan: ps.StudyPlan, run) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        store = RunStore(Path(tmp) / "runs.csv", ps.KEY_COLUMNS, ps.metric_columns())
        t0 = time.perf_counter()
        run(plan, store)
        wall = time.perf_counter() - t0
        failed = int((store.frame()["error"].fillna("") != "").sum())
    per_run = wall / len(plan.runs)
    print(f"{label:40s} {len(plan.runs):4d} runs  {wall:8.1f} s  {per_run:6.2f} s/run  ({failed} failed)")
    return per_run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seeds", default="0:10")
    parser.add_argument("--stop", type=float, default=22.0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--variant", default="ours")
    parser.add_argument("--skip-cosim", action="store_true")
    args = parser.parse_args()
    plan = ps.StudyPlan([args.variant], ps.parse_seeds(args.seeds), "paired", args.stop, 1e-3)
    mono = _timed("monolithic (batched runner)", plan, ps.run_monolithic_study)
    if args.skip_cosim:
        return
    with Engine() as engine:
        local = _timed("co-simulation, in-process", plan, lambda p, s: ps.run_cosim_study(p, s, engine))
    with Engine(workers=args.workers) as engine:
        dask = _timed(f"co-simulation, LocalCluster {args.workers} workers", plan,
                      lambda p, s: ps.run_cosim_study(p, s, engine))
    print(f"co-simulation / monolithic: {local / mono:.2f}; in-process / LocalCluster: {local / dask:.2f}")


if __name__ == "__main__":
    from cosim.hostexit import flush_and_exit

    main()
    flush_and_exit(0)
