"""Speed of the rail excitation: the NumPy reference path against the compiled loops (issue 25).

Usage::

    python benchmarks/bench_rail.py            # the paper ride (22 s at 1 ms), seeds 0:300
    python benchmarks/bench_rail.py --quick    # a short run (seeds 0:40, 6 s)

Rows, each pattern measured both ways in one run (the ratio is what to compare on a shared
machine):

* **ensemble**: what the batched runner does (``components.ensemble``): chunks of
  ``MAX_ROWS // 2`` seeds (two paired stiffness modes), each rail with ``cache_blocks=3``, the
  chunk's excitation read through ``_ChunkExcitation`` (``stacked_excitations`` on 2048-step
  blocks) as ``components.transition.integrate`` asks for it; time mode (the paper's
  :class:`~components.rail.TimeRailExcitation`) and position mode;
* **whole ride**: one rail's ``excitation_many(t, z)`` on the whole grid, seed by seed (what
  ``_SharedRide`` and the ``RailExcitation`` FMU's grid cache do).

The reference is :mod:`components.rail` with ``COMPILED = False`` (its NumPy path, the code as it
was before the compiled loops); the compiled loops are loaded (and compiled on a first run) before
the timing, as a study has loaded numba for its Newmark step. Every pattern's rows are checked bit
for bit equal between the two paths.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Callable

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from components import rail  # noqa: E402
from components.ensemble import _BUF_FLOATS, _EXCITATION_BLOCK, MAX_ROWS, _ChunkExcitation  # noqa: E402
from components.monolithic import MonolithicConfig, time_grid  # noqa: E402
from components.transition import N_INPUT, N_STATE  # noqa: E402

MODES = {"time": rail.TimeRailExcitation, "position": rail.PositionRailExcitation}


def _grid(stop: float) -> tuple[np.ndarray, np.ndarray]:
    """The paper's time grid to ``stop`` [s] and the car position on it [m]."""
    config = MonolithicConfig(t_stop=stop)
    t = time_grid(config.t_start, config.t_stop, config.dt)
    return t, config.profile.evaluate(t)[0]


def _ensemble(seeds: list[int], t: np.ndarray, z: np.ndarray, mode: str,
              keep: list | None = None, chunk_excitation: type = _ChunkExcitation) -> None:
    """The runner's excitation reads for ``seeds`` (``keep``: collect the first chunk's blocks)."""
    chunk = max(1, MAX_ROWS // 2)
    for s0 in range(0, len(seeds), chunk):
        rails = [MODES[mode]().with_seed(s, cache_blocks=3) for s in seeds[s0:s0 + chunk]]
        exc = chunk_excitation(rails, t, z, 1)
        block = max(8, min(4096, _BUF_FLOATS // (2 * len(rails) * (N_STATE + N_INPUT))))
        first = exc(0, 1)
        if keep is not None and s0 == 0:
            keep.append(first.copy())
        for n0 in range(1, len(t), block):
            e = exc(n0, min(n0 + block, len(t)))
            if keep is not None and s0 == 0:
                keep.append(e.copy())


class _ReusedChunk(_ChunkExcitation):
    """``_ChunkExcitation`` writing each block's stack into the previous block's array
    (``stacked_excitations(..., out=)``): what the runner would gain from it."""

    def __call__(self, n0: int, n1: int) -> np.ndarray:
        if not (self._n0 <= n0 and n1 <= self._n0 + len(self._e)):
            m1 = min(len(self.t), max(n1, n0 + _EXCITATION_BLOCK))
            reuse = self._e if len(self._e) == m1 - n0 else None
            self._e = rail.stacked_excitations(self.rails, self.t[n0:m1], self.z[n0:m1], out=reuse)
            self._n0 = n0
        return self._e[n0 - self._n0:n1 - self._n0]


def _ensemble_reused(seeds: list[int], t: np.ndarray, z: np.ndarray, mode: str,
                     keep: list | None = None) -> None:
    _ensemble(seeds, t, z, mode, keep, _ReusedChunk)


def _whole_ride(seeds: list[int], t: np.ndarray, z: np.ndarray, mode: str,
                keep: list | None = None) -> None:
    """One rail's whole-ride ``excitation_many`` per seed."""
    for s in seeds:
        e = MODES[mode]().with_seed(s).excitation_many(t, z)
        if keep is not None:
            keep.append(e)


PATTERNS: dict[str, Callable] = {"ensemble": _ensemble, "ensemble, out= reused": _ensemble_reused,
                                 "whole ride": _whole_ride}


def _timed(pattern: str, seeds: list[int], stop: float, fast: bool, mode: str,
           keep: list | None = None, repeat: int = 1) -> float:
    """Best wall time [s] of ``repeat`` runs of a pattern (the least disturbed on a shared machine)."""
    return min(_run(pattern, seeds, stop, fast, mode, keep)[0] for _ in range(repeat))


def _run(pattern: str, seeds: list[int], stop: float, fast: bool, mode: str,
         keep: list | None = None) -> tuple[float, float]:
    """Wall and CPU time [s] of one run of a pattern."""
    t, z = _grid(stop)
    saved = rail.COMPILED
    rail.COMPILED = fast and saved
    try:
        if rail.COMPILED:  # load (or compile) the loops outside the timing, as a study has
            rail.stacked_excitations([MODES[mode](seed=0), MODES[mode](seed=1)], t[:64], z[:64])
        wall, cpu = time.perf_counter(), time.process_time()
        PATTERNS[pattern](seeds, t, z, mode, keep)
        return time.perf_counter() - wall, time.process_time() - cpu
    finally:
        rail.COMPILED = saved


def rail_seconds(seeds: list[int], stop: float, fast: bool, mode: str = "time", repeat: int = 1) -> float:
    """Wall time [s] of the ensemble runner's rail excitations for ``seeds`` on a ``stop`` [s] ride.

    ``fast``: the compiled loops (when numba is installed), else the NumPy reference path;
    ``mode``: ``"time"`` (the paper's) or ``"position"``; the best of ``repeat`` runs.
    """
    return _timed("ensemble", list(seeds), stop, fast, mode, repeat=repeat)


def whole_ride_seconds(seeds: list[int], stop: float, fast: bool, mode: str = "time", repeat: int = 1) -> float:
    """Wall time [s] of one rail's whole-ride ``excitation_many`` per seed of ``seeds`` (as :func:`rail_seconds`)."""
    return _timed("whole ride", list(seeds), stop, fast, mode, repeat=repeat)


def _identical(pattern: str, seeds: list[int], stop: float, mode: str) -> bool:
    """Whether both paths give the same bits (a few seeds)."""
    rows = []
    for fast in (False, True):
        rows.append([])
        _timed(pattern, seeds, stop, fast, mode, rows[-1])
    return all(np.array_equal(a.view(np.int64), b.view(np.int64)) for a, b in zip(*rows))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="seeds 0:40 of a 6 s ride")
    parser.add_argument("--seeds", type=int, default=None, help="seeds 0:N (default 300, --quick 40)")
    parser.add_argument("--stop", type=float, default=None, help="ride length [s] (default 22, --quick 6)")
    parser.add_argument("--repeat", type=int, default=None, help="best of N runs per row (default 3, --quick 1)")
    args = parser.parse_args()
    n_seeds = args.seeds or (40 if args.quick else 300)
    stop = args.stop or (6.0 if args.quick else 22.0)
    repeat = args.repeat or (1 if args.quick else 3)
    seeds = list(range(n_seeds))
    if not rail.COMPILED:
        print("numba is not installed: only the NumPy path runs")
    print(f"rail excitations, seeds 0:{n_seeds}, {stop:g} s ride at 1 ms, best of {repeat} "
          f"({'compiled loops' if rail.COMPILED else 'NumPy'} against the NumPy reference, measured in one run)")
    print(f"{'pattern':24s} {'mode':9s} {'reference':>10s} {'compiled':>10s} {'ratio':>6s} {'CPU ratio':>9s}"
          "  bit-identical")
    for pattern in PATTERNS:
        for mode in MODES:
            n = seeds if pattern.startswith("ensemble") else seeds[:max(1, len(seeds) // 3)]
            # the two paths in turn, the best of each: both see the same share of a loaded machine
            runs = [[_run(pattern, n, stop, fast, mode) for fast in (False, True)] for _ in range(repeat)]
            (ref, ref_cpu), (fast, fast_cpu) = [tuple(min(r[i][k] for r in runs) for k in (0, 1)) for i in (0, 1)]
            same = _identical(pattern, seeds[:3], min(stop, 6.0), mode)
            label = pattern if pattern.startswith("ensemble") else f"{pattern} ({len(n)} seeds)"
            print(f"{label:24s} {mode:9s} {ref:9.3f}s {fast:9.3f}s {ref / fast:5.2f}x {ref_cpu / fast_cpu:8.2f}x"
                  f"  {'yes' if same else 'NO'}")


if __name__ == "__main__":
    main()
