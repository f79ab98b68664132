"""Per-set costs of a sensitivity chunk outside the time stepping and the statics (not a test).

    python benchmarks/bench_chunk_overhead.py [--sets 32] [--repeat 3]

Times, per parameter set of the default sensitivity study (22 s ride, dt = 1 ms, rail seed 0), the
pieces :func:`elevator_cosim.sensitivity.run_chunk` spends besides integrating and solving the
statics: building the set's configuration, its two :class:`~components.dynamics.ElevatorDynamics`
(one per mode) with their transition matrices, the aero loads, the speed profile on the grid, the
rail excitation (queried in blocks of 2048 steps, as the batched runner does), the ride figures of
its two runs (:func:`elevator_cosim.paper_study.run_metrics`) and the sample row. Each piece is
the best of ``--repeat`` passes over ``--sets`` sets [ms per set]. Run it with the interpreters of
two checkouts to compare them: the timings are only comparable within one run on one machine.
"""

from __future__ import annotations

import argparse
import inspect
import time
from typing import Callable

import numpy as np

from components.dynamics import ElevatorDynamics
from components.ensemble import run_ensemble_sets
from components.metrics import constant_speed_window
from components.monolithic import time_grid
from components.profile import paper_profile
from elevator_cosim import paper_study as ps
from elevator_cosim import sensitivity as sa

#: steps per excitation query of the batched runner (components.ensemble._EXCITATION_BLOCK)
BLOCK = 2048


def best_ms(work: Callable[[], object], n: int, repeat: int) -> float:
    """Best of ``repeat`` timings of ``work()`` [ms], divided by ``n`` (per set)."""
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        work()
        best = min(best, time.perf_counter() - t0)
    return 1e3 * best / n


def main(argv: list[str] | None = None) -> dict[str, float]:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sets", type=int, default=32, help="parameter sets of the design (default 32)")
    p.add_argument("--repeat", type=int, default=3, help="passes per piece, the best is kept (default 3)")
    args = p.parse_args(argv)

    bounds = {k: (lo, hi) for k, (lo, hi, _) in sa.DEFAULT_RANGES.items()}
    plan = sa.SensitivityPlan(bounds, 1024, (0,), 22.0)
    variant = ps.VARIANTS[plan.variant]
    settings = [plan.settings(i) for i in range(args.sets)]
    # a chunk's sets ride one profile object where the checkout's PaperVariant.config takes one
    shared = "profile" in inspect.signature(variant.config).parameters
    one_ride = {"profile": paper_profile()} if shared else {}
    configs = [variant.config(plan.t_stop, plan.dt, s, **one_ride) for s in settings]
    n = len(configs)
    t = time_grid(0.0, plan.t_stop, plan.dt)
    z, v, _ = configs[0].profile.evaluate(t)
    modes = list(ps.CASES.values())

    def dynamics() -> None:
        for c in configs:
            for m in modes:
                ElevatorDynamics(c.params, c.dt, m, c.beta, c.gamma, variant=c.variant).transition

    def rails(share: bool) -> Callable[[], None]:
        def work() -> None:
            chunk = [c.rail.with_seed(0, cache_blocks=3) for c in configs]
            if share:  # one excitation per distinct rail (excitation_key), as a batch could compute it
                chunk = list({r.excitation_key(): r for r in chunk}.values())
            for n0 in range(0, len(t), BLOCK):
                [rail.excitation_many(t[n0:n0 + BLOCK], z[n0:n0 + BLOCK]) for rail in chunk]
        return work

    rides = list({id(c.profile): c.profile for c in configs}.values())

    res = run_ensemble_sets(configs[:1], (0,), modes, signals=sa.RESPONSE_NAMES, statistics=sa.STATISTICS,
                            record=True)
    window = constant_speed_window(res.time, v)
    recs = res.stats.to_dict("records")

    def ride() -> None:
        for _ in configs:
            for j, rec in enumerate(recs):
                ps.run_metrics(res.time, rec, res.series[j, 0], window)

    metrics = {(case, 0): ps.run_metrics(res.time, recs[j], res.series[j, 0], window)
               for j, case in enumerate(ps.CASES)}

    pieces = {
        "config": lambda: [variant.config(plan.t_stop, plan.dt, s, **one_ride) for s in settings],
        "dynamics (2 per set)": dynamics,
        "aero loads": lambda: [c.aero.loads(t, v) for c in configs],
        "profile on the grid": lambda: [p.evaluate(t) for p in rides],
        "rail excitation": rails(False),
        "ride figures (2 runs)": ride,
        "sample row": lambda: [sa.sample_row(i, s, metrics, (0,)) for i, s in enumerate(settings)],
    }
    out = {name: best_ms(work, n, args.repeat) for name, work in pieces.items()}
    for name, ms in out.items():
        print(f"{name:24s} {ms:8.3f} ms per set")
    print(f"{'total':24s} {sum(out.values()):8.3f} ms per set")
    if hasattr(configs[0].rail, "excitation_key"):
        shared_ms = best_ms(rails(True), n, args.repeat)
        print(f"{'(rail, one per key)':24s} {shared_ms:8.3f} ms per set: "
              f"{len({c.rail.with_seed(0).excitation_key() for c in configs})} distinct rail(s) in {n} sets")
        out["rail excitation, one per key"] = shared_ms
    return out


if __name__ == "__main__":
    main()
