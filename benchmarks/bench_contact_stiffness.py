"""Quasi-static k_c of one 22 s ride (dt = 1 ms): load-line interpolant against Newton at every load.

``contact_stiffness`` (the load-line path for constant aero coefficients) against the
exact path it replaces, Newton on every distinct load of the ride (np.unique rows, as
before the load line), on the paper ride and on points of the sensitivity study's
default ranges (both corners, random points). Printed: milliseconds per ride (best and
median of ``--repeat``, under single-threaded BLAS as the runners use), their ratio and
the largest relative difference of the two k_c, measured in one run.

Usage::

    python benchmarks/bench_contact_stiffness.py [--random 3] [--repeat 20]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from components.dynamics import ElevatorDynamics  # noqa: E402
from components.monolithic import MonolithicConfig, contact_stiffness_path, time_grid  # noqa: E402
from components.transition import single_threaded_blas  # noqa: E402
from elevator_cosim import paper_study as ps  # noqa: E402
from elevator_cosim import sensitivity as sa  # noqa: E402


def newton_everywhere(dyn: ElevatorDynamics, loads: np.ndarray) -> np.ndarray:
    """k_c (N, 12) by condensed Newton on every distinct row of ``loads`` (N, 5)."""
    unique, index = np.unique(loads, axis=0, return_inverse=True)
    return dyn.contacts.secant(dyn.statics.solve(unique)[1])[index.reshape(-1)]


def timed(fn, repeat: int) -> tuple[float, float]:
    """Best and median wall time [ms] of ``fn()``."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * min(times), 1e3 * float(np.median(times))


def cases(n_random: int, seed: int = 0) -> list[tuple[str, MonolithicConfig]]:
    bounds = {k: (lo, hi) for k, (lo, hi, _) in sa.DEFAULT_RANGES.items()}
    rng = np.random.default_rng(seed)
    points = [("low corner", {k: b[0] for k, b in bounds.items()}), ("high corner", {k: b[1] for k, b in bounds.items()})]
    points += [(f"random {i + 1}", {k: rng.uniform(*b) for k, b in bounds.items()}) for i in range(n_random)]
    variant = ps.VARIANTS[sa.SensitivityPlan.variant]
    return [("paper ride", MonolithicConfig())] + [(name, variant.config(22.0, 1e-3, p)) for name, p in points]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--random", type=int, default=3, help="random points of the default ranges")
    parser.add_argument("--repeat", type=int, default=20)
    args = parser.parse_args()
    t = time_grid(0.0, 22.0, 1e-3)
    print(f"{'case':12s} {'path':9s} {'Newton ms':>16s} {'load line ms':>16s} {'ratio':>6s} {'max rel diff':>12s}")
    with single_threaded_blas():
        for name, config in cases(args.random):
            dyn = ElevatorDynamics(config.params, config.dt, "quasi_static", variant=config.variant)
            loads = config.aero.loads(t, config.profile.evaluate(t)[1])
            k, path = contact_stiffness_path(dyn, loads)
            ref = newton_everywhere(dyn, loads)
            old = timed(lambda: newton_everywhere(dyn, loads), max(3, args.repeat // 4))
            new = timed(lambda: contact_stiffness_path(dyn, loads), args.repeat)
            print(f"{name:12s} {path:9s} {old[0]:7.1f} ({old[1]:6.1f}) {new[0]:7.2f} ({new[1]:6.2f}) "
                  f"{old[1] / new[1]:6.0f} {np.max(np.abs(k / ref - 1)):12.1e}")
    print("milliseconds per 22 s ride: best (median)")


if __name__ == "__main__":
    main()
