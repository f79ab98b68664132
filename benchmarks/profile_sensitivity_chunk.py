"""Where a set of the default sensitivity study spends its time (not a test): one profiled chunk.

    python benchmarks/profile_sensitivity_chunk.py [--sets 32] [--top 0]

Runs ``sensitivity.run_chunk`` on the first ``--sets`` sets of the default N = 1024 design
(after a 2-set warm-up: imports, numba's cached machine code) under ``cProfile`` and prints the
cumulative time per set of the chunk's main parts; ``--top K`` also prints the K most expensive
functions by own time. Profiled times run ~10 % above plain ones; compare runs of one session.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time

from elevator_cosim import sensitivity as sa

#: the parts of a chunk (function names; the first match in the profile is printed)
PARTS = ("run_chunk", "integrate", "integrate_stack", "contact_stiffness", "run_metrics", "excitation_many",
         "stiffness_factor", "sample_row")


def main(argv: list[str] | None = None) -> dict[str, float]:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sets", type=int, default=32, help="sets in the chunk (default 32)")
    p.add_argument("--top", type=int, default=0, help="also print the TOP functions by own time")
    args = p.parse_args(argv)
    bounds = {k: (lo, hi) for k, (lo, hi, _) in sa.DEFAULT_RANGES.items()}
    plan = sa.SensitivityPlan(bounds, 1024, (0,), 22.0)
    sa.run_chunk(sa.chunks(plan, [0, 1], True, 2)[0])
    chunk = sa.chunks(plan, list(range(args.sets)), True, args.sets)[0]
    profile = cProfile.Profile()
    t0 = time.perf_counter()
    profile.runcall(sa.run_chunk, chunk)
    wall = time.perf_counter() - t0
    stats = pstats.Stats(profile)
    per_set = {}
    for (path, line, name), entry in stats.stats.items():  # type: ignore[attr-defined]
        if name in PARTS and name not in per_set:
            per_set[name] = 1e3 * entry[3] / args.sets
    print(f"{args.sets} sets, {1e3 * wall / args.sets:.1f} ms per set (profiled wall time)")
    for name in PARTS:
        if name in per_set:
            print(f"  {name:20s} {per_set[name]:7.1f} ms per set (cumulative)")
    if args.top:
        stats.sort_stats("tottime").print_stats(args.top)
    return per_set


if __name__ == "__main__":
    main()
