"""Per-set costs of a sensitivity chunk outside the time stepping and the statics (not a test).

    python benchmarks/bench_chunk_overhead.py [--sets 32] [--repeat 3] [--against /work/main]

Times, per parameter set of the default sensitivity study (22 s ride, dt = 1 ms, rail seed 0), the
pieces :func:`elevator_cosim.sensitivity.run_chunk` spends besides integrating and solving the
statics: building the set's configuration, its two :class:`~components.dynamics.ElevatorDynamics`
(one per mode) with their transition matrices, the aero loads, the speed profile on the grid (once
per distinct profile object of the chunk), the rail excitation (queried in blocks of 2048 steps, as
the batched runner does; and once per distinct ``excitation_key`` where rails have one), the ride
figures of its two runs (:func:`elevator_cosim.paper_study.run_metrics`) and the sample row. Each piece is
the best of ``--repeat`` passes over ``--sets`` sets [ms per set]. Run it with the interpreters of
two checkouts to compare them (the timings are only comparable within one run on one machine), or
with ``--against DIR`` to time the rail excitation and the ride figures of another checkout's
``components/rail.py`` and ``components/metrics.py`` interleaved with this one's, in one process.
"""

from __future__ import annotations

import argparse
import importlib.util
import inspect
import time
from pathlib import Path
from types import ModuleType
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
    p.add_argument("--against", metavar="DIR", help="another checkout: time its components/rail.py and "
                   "components/metrics.py against this one's, interleaved in this process (a fair ratio on a "
                   "loaded machine)")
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
    if args.against:
        out.update(against(Path(args.against), t, z, res.time, res.series[:, 0], window, 5 * args.repeat))
    return out


def _module(name: str, path: Path) -> ModuleType:
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def against(other: Path, t: np.ndarray, z: np.ndarray, time_: np.ndarray, series: np.ndarray,
            window: tuple[float, float] | None, rounds: int) -> dict[str, float]:
    """Median CPU time per set [ms] of one rail's excitation and two runs' ride figures, here and in ``other``."""
    import components.metrics as here_metrics
    import components.rail as here_rail

    ride_columns = [sa.RESPONSE_NAMES.index(name) for name in ps.RIDE_SIGNALS]

    def rail(module: ModuleType) -> None:
        r = module.TimeRailExcitation().with_seed(0, cache_blocks=3)
        for n0 in range(0, len(t), BLOCK):
            r.excitation_many(t[n0:n0 + BLOCK], z[n0:n0 + BLOCK])

    def ride(module: ModuleType) -> None:  # as engine.ride_figures: the whole run and the window
        for run in series:
            for j in ride_columns:
                if hasattr(module, "peak_to_peak_summaries"):
                    module.peak_to_peak_summaries(time_, run[:, j], "Wd", (None, window))
                else:
                    module.peak_to_peak_summary(time_, run[:, j], "Wd")
                    module.peak_to_peak_summary(time_, run[:, j], "Wd", window)

    modules = {"here": (here_rail, here_metrics),
               "other": (_module("other_rail", other / "components" / "rail.py"),
                         _module("other_metrics", other / "components" / "metrics.py"))}
    out = {}
    for label, work, k in (("rail excitation", rail, 0), ("ride figures (2 runs)", ride, 1)):
        times: dict[str, list[float]] = {"here": [], "other": []}
        for _ in range(rounds):
            for side, pair in modules.items():
                c0 = time.process_time()
                work(pair[k])
                times[side].append(1e3 * (time.process_time() - c0))
        here, there = float(np.median(times["here"])), float(np.median(times["other"]))
        print(f"A/B {label:20s} here {here:7.2f} ms, {other}: {there:7.2f} ms per set (median CPU of {rounds}), "
              f"ratio {here / there:.2f}")
        out[f"A/B {label}"] = here / there
    return out


if __name__ == "__main__":
    main()
