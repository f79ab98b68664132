"""Stand-in for the batched ensemble runner ``components.ensemble.run_ensemble``.

Same signature and result as the batched runner of the fast-physics issue, done
the slow way: one :func:`components.monolithic.run_monolithic` per seed and
stiffness mode. :mod:`elevator_cosim.paper_study` imports the real runner when it
exists and this one otherwise (its single import point).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, replace
from typing import Callable, Sequence

import numpy as np
import pandas as pd

from components.monolithic import MonolithicConfig, run_monolithic
from components.rail import FilteredNoise, RailExcitation


@dataclass(frozen=True)
class EnsembleResult:
    """Statistics (and optionally time series) of an ensemble.

    Attributes
    ----------
    stats : pandas.DataFrame
        One row per (seed, stiffness_mode): ``seed``, ``stiffness_mode``, ``<signal>.<stat>``.
    time : ndarray (n_steps + 1,) [s]
    series : ndarray (n_modes, n_seeds, n_steps + 1, n_signals) or None
        The signals, when ``record=True``.
    """

    stats: pd.DataFrame
    time: np.ndarray
    series: np.ndarray | None


def with_seed(rail: RailExcitation, seed: int) -> RailExcitation:
    """A copy of a noise-based rail excitation drawing from ``seed`` (``ValueError`` for measured rails)."""
    noise = getattr(rail, "noise", None)
    if not isinstance(noise, FilteredNoise):
        raise ValueError(f"{type(rail).__name__} has no random seed to vary")
    out = copy.copy(rail)
    out.noise = FilteredNoise(noise.sigma, int(seed), noise.sg_window, noise.sg_polyorder, noise.n_lines,
                              noise.block, noise.cache_blocks)
    return out


_STATS: dict[str, Callable[[np.ndarray], float]] = {
    "max_abs": lambda x: float(np.max(np.abs(x))),
    "rms": lambda x: float(np.sqrt(np.mean(x * x))),
    "mean_abs": lambda x: float(np.mean(np.abs(x))),
}


def run_ensemble(config: MonolithicConfig, seeds: Sequence[int],
                 stiffness_modes: Sequence[str] = ("fixed", "quasi_static"), *,
                 signals: Sequence[str] = ("a_cx", "a_cy", "alpha_y", "alpha_z"),
                 statistics: Sequence[str] = ("max_abs", "rms", "mean_abs"),
                 record: bool = False, progress: Callable[[int, int], None] | None = None) -> EnsembleResult:
    """Run ``config`` for every seed (replacing the rail's seed) and stiffness mode.

    Each run equals ``run_monolithic`` of that seed and mode.
    """
    unknown = [s for s in statistics if s not in _STATS]
    if unknown:
        raise ValueError(f"unknown statistic {unknown[0]!r} (known: {sorted(_STATS)})")
    rows, series, t = [], [], None
    total, done = len(seeds) * len(stiffness_modes), 0
    for mode in stiffness_modes:
        per_mode = []
        for seed in seeds:
            df = run_monolithic(replace(config, stiffness_mode=mode, rail=with_seed(config.rail, seed)))
            t = df["time"].to_numpy()
            x = df[list(signals)].to_numpy()
            row = {"seed": int(seed), "stiffness_mode": mode}
            row.update({f"{s}.{stat}": _STATS[stat](x[:, j]) for j, s in enumerate(signals) for stat in statistics})
            rows.append(row)
            if record:
                per_mode.append(x)
            done += 1
            if progress is not None:
                progress(done, total)
        series.append(per_mode)
    stats = pd.DataFrame(rows, columns=["seed", "stiffness_mode"]
                         + [f"{s}.{stat}" for s in signals for stat in statistics])
    return EnsembleResult(stats, np.asarray(t), np.asarray(series) if record else None)
