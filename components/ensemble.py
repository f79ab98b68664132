"""Batched ensemble runner: many rides of the monolithic model in one vectorized Newmark loop.

Runs differ only by the seed of the rail excitation (the seed of ``config.rail``
is replaced by each seed in turn) and by the stiffness mode. In the linear
modes every run shares the step's transition matrix: ``fixed`` runs share
``T0``; ``quasi_static`` runs share ``k_c(t)`` too, because the quasi-static
stiffness depends on the aero load only, which is the same for every seed
(one condensed Newton for the whole ride serves them all). So the state is a
batch ``(runs, 51)`` and a step is one matrix product for all runs. The modes
are *paired*: run ``(seed, fixed)`` and ``(seed, quasi_static)`` see the same
excitation, generated once.

Memory stays bounded: seeds are processed in chunks, the excitation is
generated a block of steps at a time, and statistics are accumulated block by
block (:class:`components.metrics.RunningStatistics`); whole time series
``(modes, seeds, steps, signals)`` are kept only with ``record=True``.

The ``nonlinear`` mode has no shared matrix: its runs step together through
the batched Newmark-Newton of :mod:`components.batched_newton` (per step, Newton
iterations on the batch with the tangent condensed to one 5x5 system per run and
per-run convergence masks), a chunk of seeds at a time, with the same streamed
excitation and statistics. Its runs see the same excitation as the other modes'
runs of the same seed (each seed's rail is deterministic).

:func:`run_ensemble_sets` runs sets whose runs differ in parameters too (a list of
configurations sharing the grid and the speed profile): set by set, each as a batch of its
seeds, so every run steps with its set's own transition matrices, loads and quasi-static
``k_c(t)``.

Batches step in the compiled loop of :mod:`components.transition_kernel`, which gives a run
the same bits whatever its batch (a parameter set of the sensitivity study, a chunk of seeds, a
single ``run_monolithic``); without numba, in NumPy (one BLAS product per step for the whole
batch, equal to round-off).

Each run equals its single run ``run_monolithic(replace(config, stiffness_mode=m,
rail=config.rail.with_seed(s)))`` to round-off (the batch changes only the order
of floating-point sums in the matrix products); nonlinear runs are bit-identical
to it (``nonlinear_exact=True``, the default).
"""

from __future__ import annotations

import logging
import os
import threading
from collections import Counter
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
import pandas as pd

from components.batched_newton import BatchedNonlinearDynamics
from components.dynamics import OUTPUT_NAMES, ElevatorDynamics, stiffness_mode_name
from components.metrics import RUNNING_STATISTICS, RunningStatistics
from components.model import N_CAR, N_DOF, N_ROLLER
from components.monolithic import MonolithicConfig, contact_stiffness, time_grid
from components.rail import stacked_excitations
from components.transition import N_INPUT, N_STATE, integrate, single_threaded_blas

log = logging.getLogger(__name__)

Progress = Callable[[int, int], None]
#: rows (runs) per batch: large enough for efficient matrix products, small enough for memory
MAX_ROWS = 512
#: floats per integration block buffer (block * rows * 68), ~32 MB
_BUF_FLOATS = 4_000_000
#: steps of excitation generated at a time for a chunk of seeds
_EXCITATION_BLOCK = 2048
#: steps per integration block at most: the statistics and recording of a block cost ~0.1 ms
#: of NumPy calls whatever its length, a set's runs take ~0.4 us a step
_MAX_BLOCK = 4096
#: whole-ride excitations kept for the parameter sets that share a rail (2.1 MB per seeded rail of
#: the 22 s ride at 1 ms)
_SHARED_EXCITATION_BYTES = 64 * 2**20
#: runs per batch of the nonlinear mode: its step cost per run flattens out (-8 % at 512) while the
#: chunk's rail caches and excitation block (~0.6 MB per run) grow
MAX_NONLINEAR_ROWS = 256


@dataclass(frozen=True)
class EnsembleResult:
    """Statistics (and optionally the time series) of an ensemble.

    Attributes
    ----------
    stats : pandas.DataFrame
        One row per (seed, stiffness_mode), in the order seeds x modes (seed-major):
        columns ``seed``, ``stiffness_mode`` and ``<signal>.<stat>``.
    time : ndarray (n_steps+1,) [s]
        The grid.
    series : ndarray (n_modes, n_seeds, n_steps+1, n_signals) or None
        The signals, only with ``record=True``.
    """

    stats: pd.DataFrame
    time: np.ndarray
    series: np.ndarray | None = None


def _output_index(names: Sequence[str]) -> list[int]:
    unknown = [n for n in names if n not in OUTPUT_NAMES]
    if unknown:
        raise ValueError(f"signals: unknown signal {unknown[0]!r}, expected names of OUTPUT_NAMES")
    return [OUTPUT_NAMES.index(n) for n in names]


def signal_values(dyn: ElevatorDynamics, index: Sequence[int], X: np.ndarray, e: np.ndarray,
                  k: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Dynamics outputs ``OUTPUT_NAMES[index]`` (..., n) of states X (..., 51), excitation e (..., 12), k (..., 12).

    Computes only what is asked (the same formulas as :func:`components.monolithic.linear_outputs`),
    into ``out`` (..., n) if given (e.g. a view of a recording: no intermediate array).
    """
    if out is None:
        out = np.empty(X.shape[:-1] + (len(index),))
    for c, j in enumerate(index):
        if j < N_CAR:                      # car accelerations
            out[..., c] = X[..., 2 * N_DOF + j]
        elif j < 2 * N_CAR:                # car displacements
            out[..., c] = X[..., j - N_CAR]
        elif j < 2 * N_CAR + N_ROLLER:     # contact forces
            r = j - 2 * N_CAR
            comp = dyn.model.facing[r] * (X[..., N_CAR + r] - dyn.model.excitation_signs[r] * e[..., r])
            out[..., c] = dyn.contacts.F_pre + np.broadcast_to(k[..., r], comp.shape) * comp
        else:                              # contact stiffnesses
            out[..., c] = np.broadcast_to(k[..., j - 2 * N_CAR - N_ROLLER], X.shape[:-1])
    return out


class _ChunkExcitation:
    """Excitation of a chunk of seeds, generated in aligned blocks of ``_EXCITATION_BLOCK`` steps.

    ``(n0, n1) -> ndarray (n1 - n0, repeat * n_seeds, 12)``: the seeds' excitations, repeated
    for each mode of the batch (paired runs). With ``shared`` holding every rail's whole ride,
    the blocks are slices of it. Else, while the batch steps through a block (the compiled step
    releases the GIL), the next block is generated on a thread (``prefetch``): the steps ask for
    the blocks in order. Each step's excitation is elementwise in time, so the bits do not depend
    on the blocks.
    """

    def __init__(self, rails: list, t: np.ndarray, z: np.ndarray, repeat: int,
                 shared: "_SharedRide | None" = None, prefetch: bool = True) -> None:
        self.rails, self.t, self.z, self.repeat = rails, t, z, repeat
        self._whole = None if shared is None else shared.whole(rails)
        self._blocks: dict[int, np.ndarray] = {}  # block index -> (steps, n_seeds, 12), the current two at most
        self._next: tuple[int, Future] | None = None
        self._prefetch = prefetch and self._whole is None

    def __call__(self, n0: int, n1: int) -> np.ndarray:
        if self._whole is not None:
            e = self._whole[n0:n1]
        else:
            k0, k1 = n0 // _EXCITATION_BLOCK, (n1 - 1) // _EXCITATION_BLOCK
            parts = [self._block(k)[max(n0 - k * _EXCITATION_BLOCK, 0):n1 - k * _EXCITATION_BLOCK]
                     for k in range(k0, k1 + 1)]
            e = parts[0] if len(parts) == 1 else np.concatenate(parts)
            self._blocks = {k: b for k, b in self._blocks.items() if k >= k1}  # the steps go forward only
            self._ask(k1 + 1)
        return np.tile(e, (1, self.repeat, 1)) if self.repeat > 1 else e

    def _block(self, k: int) -> np.ndarray:
        if k not in self._blocks:
            pending, self._next = self._next, None
            if pending is not None and pending[0] == k:
                self._blocks[k] = pending[1].result()
            else:
                if pending is not None:
                    pending[1].result()  # another block's: it ends before the rails are used in this thread
                self._blocks[k] = self._generate(k)
        return self._blocks[k]

    def _generate(self, k: int) -> np.ndarray:
        steps = slice(k * _EXCITATION_BLOCK, min((k + 1) * _EXCITATION_BLOCK, len(self.t)))
        return stacked_excitations(self.rails, self.t[steps], self.z[steps])

    def _ask(self, k: int) -> None:
        """Start generating block ``k`` on the prefetch thread (one block at a time, so the rails'
        noise caches are never used by two threads at once)."""
        if not self._prefetch or k * _EXCITATION_BLOCK >= len(self.t) or k in self._blocks:
            return
        if self._next is not None:
            if self._next[0] == k:
                return
            self._next[1].result()  # another block's, not asked for: let it end before the rails are used again
        self._next = (k, _prefetcher().submit(self._generate, k))


_PREFETCHER: ThreadPoolExecutor | None = None
_PREFETCHER_LOCK = threading.Lock()


def _prefetcher() -> ThreadPoolExecutor:
    """The thread that generates the next excitation blocks (one per process, made when first needed)."""
    global _PREFETCHER
    with _PREFETCHER_LOCK:
        if _PREFETCHER is None:
            _PREFETCHER = ThreadPoolExecutor(max_workers=1, thread_name_prefix="ensemble-rail")
        return _PREFETCHER


def _forget_prefetcher() -> None:
    # a forked child has none of its parent's threads: the parent's executor would queue work forever
    global _PREFETCHER, _PREFETCHER_LOCK
    _PREFETCHER, _PREFETCHER_LOCK = None, threading.Lock()


os.register_at_fork(after_in_child=_forget_prefetcher)


class _SharedRide:
    """What the parameter sets of :func:`run_ensemble_sets` share: the grid, the profile on it
    ``t, z, v`` (N+1,), and the whole-ride excitations of the seeded rails several sets ride.

    Sets of a sensitivity study that do not vary the rail see the same excitation for a seed;
    it is generated once (elementwise, so the same bits as block by block). Rails are
    matched by :meth:`components.rail.RailExcitation.excitation_key`; at most ``budget`` bytes
    are held (the rest is generated per set as usual).
    """

    def __init__(self, configs: list[MonolithicConfig], seeds: list[int], t: np.ndarray, z: np.ndarray,
                 v: np.ndarray, budget: int = _SHARED_EXCITATION_BYTES) -> None:
        self.t, self.z, self.v = t, z, v
        counts = Counter(config.rail.with_seed(s).excitation_key() for config in configs for s in seeds)
        per_rail = len(t) * N_ROLLER * 8
        shared = [key for key, n in counts.items() if n > 1]
        self._keys = set(shared[:budget // per_rail])
        self._e: dict[tuple, np.ndarray] = {}

    def whole(self, rails: list) -> np.ndarray | None:
        """``(N+1, len(rails), 12)`` of these rails if all are shared, else None."""
        keys = [rail.excitation_key() for rail in rails]
        if not all(key in self._keys for key in keys):
            return None
        for key, rail in zip(keys, rails):
            if key not in self._e:
                self._e[key] = rail.excitation_many(self.t, self.z)
        return np.stack([self._e[key] for key in keys], axis=1)


def run_ensemble(config: MonolithicConfig, seeds: Sequence[int],
                 stiffness_modes: Sequence[str] = ("fixed", "quasi_static"), *,
                 signals: Sequence[str] = ("a_cx", "a_cy", "alpha_y", "alpha_z"),
                 statistics: Sequence[str] = ("max_abs", "rms", "mean_abs"),
                 record: bool = False, progress: Progress | None = None, workers: int = 1,
                 nonlinear_exact: bool = True) -> EnsembleResult:
    """Run every (seed, stiffness mode) of the monolithic model, batched.

    Parameters
    ----------
    config : MonolithicConfig
        The ride; ``config.stiffness_mode`` is ignored (see ``stiffness_modes``) and the
        seed of ``config.rail`` is replaced by each of ``seeds``.
    seeds : sequence of int
        Rail excitation seeds (a rail without a seed raises ``ValueError``).
    stiffness_modes : sequence of str
        Any of ``"fixed"``, ``"quasi_static"`` and ``"nonlinear"`` (all batched).
    signals : sequence of str
        Dynamics outputs (:data:`components.dynamics.OUTPUT_NAMES`) to evaluate.
    statistics : sequence of str
        Whole-run statistics of :data:`components.metrics.RUNNING_STATISTICS`; none (``()``) saves
        their pass over every block, for a caller that takes them from the recorded series.
    record : bool
        Keep the signals' time series (memory ``modes x seeds x steps x signals``).
    progress : callable, optional
        ``progress(done, total)`` in run-steps (runs x steps), as the work advances.
    workers : int
        Processes (seeds split between them, every mode; 1: this process). An
        extension of the issue-9 contract; results equal the one-process run to round-off.
    nonlinear_exact : bool
        Nonlinear mode: ``True`` makes every run bit-identical to its single run (the
        single run's per-run products and Lambert-W contact law); ``False`` uses whole-batch
        arithmetic (:mod:`components.batched_newton`): ~1.3x faster per run at 100 seeds,
        ~1.6x at 256, slower below ~50; equal to round-off per step, which Newmark's
        acceleration update amplifies to ~5e-12 relative after 1 s (more near lift-off).

    Returns
    -------
    EnsembleResult
    """
    modes, seeds, index = _checked_request(stiffness_modes, seeds, signals, statistics)
    config.rail.with_seed(seeds[0])  # ValueError for a rail without a seed, before any work
    t = time_grid(config.t_start, config.t_stop, config.dt)
    n_steps = len(t) - 1
    total = len(modes) * len(seeds) * n_steps
    done = [0]

    def advance(run_steps: int) -> None:
        done[0] += run_steps
        if progress is not None:
            progress(done[0], total)

    stats = {m: np.zeros((len(seeds), len(index), len(statistics))) for m in modes}
    series = np.zeros((len(modes), len(seeds), len(t), len(index))) if record else None
    by_mode = None if series is None else {m: series[i] for i, m in enumerate(modes)}
    if workers > 1 and len(seeds) > 1:
        _run_parallel(config, t, seeds, modes, index, statistics, stats, by_mode, advance, workers, nonlinear_exact)
    else:
        _run_modes(config, t, seeds, modes, index, statistics, stats, by_mode, advance, nonlinear_exact)
    return EnsembleResult(_stats_frame(seeds, modes, signals, statistics, stats), t, series)


def _checked_request(stiffness_modes: Sequence[str], seeds: Sequence[int], signals: Sequence[str],
                     statistics: Sequence[str]) -> tuple[list[str], list[int], list[int]]:
    """Modes (canonical names), seeds and output indices of a request (``ValueError`` naming the bad field)."""
    modes = [stiffness_mode_name(m) for m in stiffness_modes]
    if len(set(modes)) != len(modes) or not modes:
        raise ValueError(f"stiffness_modes: expected distinct modes, got {list(stiffness_modes)!r}")
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("seeds: expected at least one seed")
    index = _output_index(signals)
    bad = [s for s in statistics if s not in RUNNING_STATISTICS]
    if bad:
        raise ValueError(f"statistics: unknown statistic {bad[0]!r}, expected some of {RUNNING_STATISTICS}")
    return modes, seeds, index


def _stats_frame(seeds: list[int], modes: list[str], signals: Sequence[str], statistics: Sequence[str],
                 stats: dict[str, np.ndarray]) -> pd.DataFrame:
    rows = {"seed": np.repeat(seeds, len(modes)), "stiffness_mode": np.tile(modes, len(seeds))}
    for i, sig in enumerate(signals):
        for j, st in enumerate(statistics):
            rows[f"{sig}.{st}"] = np.stack([stats[m][:, i, j] for m in modes], axis=1).reshape(-1)
    return pd.DataFrame(rows)


def _run_linear(config: MonolithicConfig, t: np.ndarray, seeds: list[int], modes: list[str], index: list[int],
                statistics: Sequence[str], stats: dict[str, np.ndarray], series: dict | None,
                advance: Callable[[int], None], shared: _SharedRide | None = None) -> None:
    """The linear modes, all seeds, in chunks of at most ``MAX_ROWS`` runs (paired across modes)."""
    z, v = (shared.z, shared.v) if shared is not None else config.profile.evaluate(t)[:2]
    loads = config.aero.loads(t, v)
    dyn = {m: ElevatorDynamics(config.params, config.dt, m, config.beta, config.gamma, variant=config.variant)
           for m in modes}
    tr = dyn[modes[0]].transition
    k = {m: contact_stiffness(dyn[m], loads) for m in modes}
    qs = "quasi_static" in modes
    c = tr.stiffness_factor(k["quasi_static"]) if qs else None
    # rows of a batch: modes[0] seeds..., modes[1] seeds...; the quasi-static ones are the last block
    order = sorted(modes, key=lambda m: m == "quasi_static")
    chunk = max(1, MAX_ROWS // len(order))
    for s0 in range(0, len(seeds), chunk):
        s1 = min(s0 + chunk, len(seeds))
        S = s1 - s0
        # the chunk's rails only: each holds a few noise blocks while the chunk runs
        exc = _ChunkExcitation([config.rail.with_seed(s, cache_blocks=3) for s in seeds[s0:s1]], t, z, len(order),
                               shared)
        e0 = exc(0, 1)[0]
        X0 = np.concatenate([tr.initial_state(loads[0], e0[i * S:(i + 1) * S], k[m][0])
                             for i, m in enumerate(order)])
        acc = {m: RunningStatistics((S, len(index))) for m in order}

        def sink(n0: int, Xb: np.ndarray, eb: np.ndarray, s0: int = s0, S: int = S, acc: dict = acc) -> None:
            for i, m in enumerate(order):
                rows = slice(i * S, (i + 1) * S)
                kb = k[m][n0:n0 + len(Xb), None, :]
                # written straight into the recording (steps first, as the block), else into a new array
                target = None if series is None else np.swapaxes(series[m][s0:s0 + S, n0:n0 + len(Xb)], 0, 1)
                values = signal_values(dyn[m], index, Xb[:, rows], eb[:, rows], kb, out=target)
                if statistics:  # none asked (a caller that takes them from the recorded series): no pass over it
                    acc[m].update(values)
            if n0 > 0:
                advance(len(Xb) * len(order) * S)

        block = max(8, min(_MAX_BLOCK, _BUF_FLOATS // (len(order) * S * (N_STATE + N_INPUT))))
        integrate(tr, X0, loads, exc, c, slice((len(order) - 1) * S, None) if qs else slice(None),
                  sink=sink, block=block)
        for m in order:
            stats[m][s0:s1] = _stacked(acc[m], statistics)
        log.debug("ensemble: seeds %d..%d of %d done (%s)", s0, s1 - 1, len(seeds), ", ".join(order))


def _stacked(acc: RunningStatistics, statistics: Sequence[str]) -> np.ndarray:
    """``statistics`` of ``acc`` stacked on a last axis: ndarray (*acc's shape, len(statistics))."""
    if not statistics:
        return np.zeros(acc.shape + (0,))
    res = acc.result(tuple(statistics))
    return np.stack([res[st] for st in statistics], axis=-1)


def _run_modes(config: MonolithicConfig, t: np.ndarray, seeds: list[int], modes: list[str], index: list[int],
               statistics: Sequence[str], stats: dict[str, np.ndarray], series: dict | None,
               advance: Callable[[int], None], nonlinear_exact: bool, shared: _SharedRide | None = None) -> None:
    """Every mode for ``seeds`` in this process: the linear ones together, then the nonlinear one."""
    linear = [m for m in modes if m != "nonlinear"]
    with single_threaded_blas():
        if linear:
            _run_linear(config, t, seeds, linear, index, statistics, stats, series, advance, shared)
        if "nonlinear" in modes:
            _run_nonlinear(config, t, seeds, index, statistics, stats["nonlinear"],
                           None if series is None else series["nonlinear"], advance, nonlinear_exact, shared)


def _worker(config: MonolithicConfig, t: np.ndarray, seeds: list[int], modes: list[str], index: list[int],
            statistics: Sequence[str], record: bool, nonlinear_exact: bool) -> tuple[dict, dict | None]:
    """One process's share of :func:`_run_modes` (module level: picklable)."""
    stats = {m: np.zeros((len(seeds), len(index), len(statistics))) for m in modes}
    series = {m: np.zeros((len(seeds), len(t), len(index))) for m in modes} if record else None
    _run_modes(config, t, seeds, modes, index, statistics, stats, series, lambda _n: None, nonlinear_exact)
    return stats, series


def _run_parallel(config: MonolithicConfig, t: np.ndarray, seeds: list[int], modes: list[str],
                  index: list[int], statistics: Sequence[str], stats: dict[str, np.ndarray],
                  series: dict | None, advance: Callable[[int], None], workers: int, nonlinear_exact: bool) -> None:
    """:func:`_run_modes` with the seeds split over ``workers`` processes."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    parts = [p for p in np.array_split(np.arange(len(seeds)), min(workers, len(seeds))) if len(p)]
    n_steps = len(t) - 1
    with ProcessPoolExecutor(len(parts), mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = [(p, pool.submit(_worker, config, t, [seeds[i] for i in p], modes, index,
                                   tuple(statistics), series is not None, nonlinear_exact)) for p in parts]
        for p, fut in futures:
            part_stats, part_series = fut.result()
            for m in modes:
                stats[m][p] = part_stats[m]
                if series is not None:
                    series[m][p] = part_series[m]
            advance(len(p) * len(modes) * n_steps)


def _run_nonlinear(config: MonolithicConfig, t: np.ndarray, seeds: list[int], index: list[int],
                   statistics: Sequence[str], stats: np.ndarray, series: np.ndarray | None,
                   advance: Callable[[int], None], exact: bool, shared: _SharedRide | None = None) -> None:
    """The nonlinear mode, all seeds, in chunks of at most ``MAX_NONLINEAR_ROWS`` runs (batched Newton)."""
    z, v = (shared.z, shared.v) if shared is not None else config.profile.evaluate(t)[:2]
    loads = config.aero.loads(t, v)
    dyn = ElevatorDynamics(config.params, config.dt, "nonlinear", config.beta, config.gamma, variant=config.variant)
    n_total = len(t) - 1
    for s0 in range(0, len(seeds), MAX_NONLINEAR_ROWS):
        s1 = min(s0 + MAX_NONLINEAR_ROWS, len(seeds))
        S = s1 - s0
        exc = _ChunkExcitation([config.rail.with_seed(s, cache_blocks=3) for s in seeds[s0:s1]], t, z, 1, shared)
        batch = BatchedNonlinearDynamics(dyn, S, exact)
        acc = RunningStatistics((S, len(index)))
        batch.initialize(loads[0], exc(0, 1)[0], t0=float(t[0]))
        first = np.stack([batch.output(j) for j in index], axis=-1)[None]
        if statistics:
            acc.update(first)
        if series is not None:
            series[s0:s1, 0] = first[0]
        for n0 in range(1, n_total + 1, _EXCITATION_BLOCK):
            n1 = min(n0 + _EXCITATION_BLOCK, n_total + 1)
            e = exc(n0, n1)
            values = np.empty((n1 - n0, S, len(index)))
            for i in range(n1 - n0):
                batch.step(loads[n0 + i], e[i])
                for k, j in enumerate(index):
                    values[i, :, k] = batch.output(j)
            if statistics:
                acc.update(values)
            if series is not None:
                series[s0:s1, n0:n1] = np.swapaxes(values, 0, 1)
            advance((n1 - n0) * S)
        stats[s0:s1] = _stacked(acc, statistics)
        log.debug("ensemble: nonlinear seeds %d..%d of %d done (%.2f Newton iterations per step and run)",
                  s0, s1 - 1, len(seeds), batch.stepper.newton_iterations.sum() / max(1, S * n_total))


# --------------------------------------------------------------------------- runs that differ in parameters


def run_ensemble_sets(configs: Sequence[MonolithicConfig], seeds: Sequence[int],
                      stiffness_modes: Sequence[str] = ("fixed", "quasi_static"), *,
                      signals: Sequence[str] = ("a_cx", "a_cy", "alpha_y", "alpha_z"),
                      statistics: Sequence[str] = ("max_abs", "rms", "mean_abs"),
                      record: bool = False, progress: Progress | None = None,
                      nonlinear_exact: bool = True) -> EnsembleResult:
    """Every (parameter set, seed, stiffness mode), batched although the sets differ in parameters.

    Each set runs as :func:`run_ensemble` runs one configuration (its seeds batched, paired
    across modes), so run ``(i, s, m)`` equals ``run_monolithic(replace(configs[i],
    stiffness_mode=m, rail=configs[i].rail.with_seed(s)))`` bit for bit (to round-off without
    numba). Memory is that of one set's batch unless ``record``.

    Parameters
    ----------
    configs : sequence of MonolithicConfig
        The parameter sets; they must share the time grid and the speed profile
        (``config.stiffness_mode`` and the rail's seed are ignored).
    seeds : sequence of int
        Rail seeds, each run for every set.
    stiffness_modes, signals, statistics, progress, nonlinear_exact
        As in :func:`run_ensemble`.
    record : bool
        Keep the time series (memory ``modes x sets x seeds x steps x signals``).

    Returns
    -------
    EnsembleResult
        ``stats``: one row per (set, seed, mode), set-major, with a ``set`` column (index into
        ``configs``); ``series``: (n_modes, n_sets * n_seeds, n_steps+1, n_signals), runs set-major.
    """
    modes, seeds, index = _checked_request(stiffness_modes, seeds, signals, statistics)
    configs = list(configs)
    if not configs:
        raise ValueError("configs: expected at least one parameter set")
    t, z, v = _shared_grid(configs)
    for config in configs:
        config.rail.with_seed(seeds[0])  # ValueError for a rail without a seed, before any work
    n_runs, n_steps = len(configs) * len(seeds), len(t) - 1
    total, done = len(modes) * n_runs * n_steps, [0]

    def advance(run_steps: int) -> None:
        done[0] += run_steps
        if progress is not None:
            progress(done[0], total)

    stats = {m: np.zeros((n_runs, len(index), len(statistics))) for m in modes}
    series = np.zeros((len(modes), n_runs, len(t), len(index))) if record else None
    by_mode = None if series is None else {m: series[i] for i, m in enumerate(modes)}
    S = len(seeds)
    shared = _SharedRide(configs, seeds, t, z, v)
    with single_threaded_blas():  # once for all sets (each _run_modes nests in it for free)
        for i, config in enumerate(configs):
            rows = slice(i * S, (i + 1) * S)
            _run_modes(config, t, seeds, modes, index, statistics, {m: stats[m][rows] for m in modes},
                       None if by_mode is None else {m: by_mode[m][rows] for m in modes}, advance,
                       nonlinear_exact, shared)
    frame = _stats_frame(list(range(n_runs)), modes, signals, statistics, stats)
    frame.insert(0, "set", np.repeat(np.arange(len(configs)), S * len(modes)))
    frame["seed"] = np.tile(np.repeat(seeds, len(modes)), len(configs))
    return EnsembleResult(frame, t, series)


def _shared_grid(configs: list[MonolithicConfig]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The grid ``t`` and the profile's ``z``, ``v`` every config shares (``ValueError`` if they do not)."""
    first = configs[0]
    t = time_grid(first.t_start, first.t_stop, first.dt)
    z, v, _ = first.profile.evaluate(t)
    for i, config in enumerate(configs[1:], start=1):
        if (config.t_start, config.t_stop, config.dt) != (first.t_start, first.t_stop, first.dt):
            raise ValueError(f"configs[{i}]: time grid differs from configs[0]'s")
        if config.profile is not first.profile:
            zi, vi, _ = config.profile.evaluate(t)
            if not (np.array_equal(zi, z) and np.array_equal(vi, v)):
                raise ValueError(f"configs[{i}]: speed profile differs from configs[0]'s")
    return t, z, v
