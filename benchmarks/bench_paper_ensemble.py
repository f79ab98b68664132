"""Full-size paper ensembles (not a test): wall time of the monolithic batched path and of the
co-simulation path in-process and on a Dask LocalCluster, measured in one run.

    python benchmarks/bench_paper_ensemble.py --seeds 0:10 [--workers 2] [--stop 22] [--skip-cosim]
    python benchmarks/bench_paper_ensemble.py --nonlinear 10 100 [--stop 1] [--fallback-seeds 10]

Prints the wall time per run of each path and their ratios; ratios matter more than seconds
on a shared machine. ``--nonlinear`` instead times the nonlinear stiffness mode: the batched
Newmark-Newton of ``run_ensemble`` (bit-identical arithmetic, and ``nonlinear_exact=False``)
against one ``run_monolithic`` per seed (the runner's former fallback; its cost per run does not
depend on the ensemble size, so it is measured on at most ``--fallback-seeds`` seeds).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from dataclasses import replace

from components.ensemble import run_ensemble
from components.monolithic import MonolithicConfig, run_monolithic
from components.transition import single_threaded_blas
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


def _runs_per_second(n_runs: int, work) -> float:
    t0 = time.perf_counter()
    work()
    return n_runs / (time.perf_counter() - t0)


def nonlinear_rows(sizes: list[int], stop: float, fallback_seeds: int) -> dict[str, float]:
    """Runs per second of the nonlinear mode: per-seed single runs vs the batched ensemble."""
    cfg = MonolithicConfig(t_stop=stop)
    k = max(1, min(fallback_seeds, max(sizes)))

    def singles() -> None:
        with single_threaded_blas():
            for s in range(k):
                run_monolithic(replace(cfg, stiffness_mode="nonlinear", rail=cfg.rail.with_seed(s)))

    rates = {"single runs": _runs_per_second(k, singles)}
    print(f"nonlinear mode, {stop:g} s ride ({round(stop / cfg.dt)} steps)")
    print(f"{'one run_monolithic per seed (measured on ' + str(k) + ')':48s} {rates['single runs']:9.2f} runs/s")
    for n in sizes:
        for exact in (True, False):
            label = f"run_ensemble {n} seeds" + ("" if exact else ", nonlinear_exact=False")
            rate = _runs_per_second(n, lambda: run_ensemble(cfg, range(n), ["nonlinear"], nonlinear_exact=exact))
            rates[label] = rate
            print(f"{label:48s} {rate:9.2f} runs/s  {rate / rates['single runs']:7.1f}x")
    return rates


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seeds", default="0:10")
    parser.add_argument("--stop", type=float, default=22.0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--variant", default="ours")
    parser.add_argument("--skip-cosim", action="store_true")
    parser.add_argument("--nonlinear", type=int, nargs="+", metavar="N",
                        help="time the nonlinear mode for ensembles of N seeds instead (ride: --stop)")
    parser.add_argument("--fallback-seeds", type=int, default=10,
                        help="seeds of the per-seed single-run reference (--nonlinear)")
    args = parser.parse_args()
    if args.nonlinear:
        nonlinear_rows(args.nonlinear, args.stop, args.fallback_seeds)
        return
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
    main()
