"""Ride-quality metrics of a run.

* The seed paper's Table 4 statistics: mean of |x|, maximum |x| and RMS of the
  car's horizontal accelerations ``a_cx``, ``a_cy`` [m/s2] and angular
  accelerations ``alpha_y``, ``alpha_z`` [rad/s2], and their percent changes.
* Lift ride quality in the manner of ISO 18738-1: horizontal accelerations
  weighted with ISO 2631-1's ``W_d`` filter (:func:`wd_weighting`), then the
  maximum and the A95 of the peak-to-peak values (:func:`peak_to_peak_values`;
  a peak-to-peak value is the sum of the absolute peaks of two adjacent
  half-cycles between zero crossings; A95 is the value 95 % of them stay below).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import signal

RESPONSE_NAMES = ("a_cx", "a_cy", "alpha_y", "alpha_z")
#: standard gravity [m/s2] (ride quality is usually quoted in milli-g)
G_N = 9.80665


#: Whole-run statistics of a signal x (one definition for single runs and ensembles):
#: ``max_abs = max |x|``, ``rms = sqrt(mean x^2)``, ``mean_abs = mean |x|``, ``peak_to_peak = max x - min x``.
STATISTICS = ("max_abs", "rms", "mean_abs", "peak_to_peak")


class RunningStatistics:
    """:data:`STATISTICS` accumulated over blocks of samples (time on the first axis).

    Parameters
    ----------
    shape : tuple of int
        Shape of one sample (e.g. ``(n_runs, n_signals)``).
    """

    def __init__(self, shape: tuple[int, ...]) -> None:
        self.count = 0
        self._max = np.full(shape, -np.inf)
        self._min = np.full(shape, np.inf)
        self._max_abs = np.zeros(shape)
        self._sum_abs = np.zeros(shape)
        self._sum_sq = np.zeros(shape)

    def update(self, x: np.ndarray) -> None:
        """Add samples ``x`` : ndarray (n, *shape)."""
        x = np.asarray(x, dtype=float)
        if x.shape[0] == 0:
            return
        ax = np.abs(x)
        np.maximum(self._max, x.max(axis=0), out=self._max)
        np.minimum(self._min, x.min(axis=0), out=self._min)
        np.maximum(self._max_abs, ax.max(axis=0), out=self._max_abs)
        self._sum_abs += ax.sum(axis=0)
        self._sum_sq += np.einsum("i...,i...->...", x, x)
        self.count += x.shape[0]

    def result(self, names: tuple[str, ...] = STATISTICS) -> dict[str, np.ndarray]:
        """Statistic name -> ndarray (*shape); ``ValueError`` for unknown names or no samples."""
        unknown = [n for n in names if n not in STATISTICS]
        if unknown:
            raise ValueError(f"statistics: unknown {unknown[0]!r}, expected some of {STATISTICS}")
        if self.count == 0:
            raise ValueError("statistics of an empty record")
        values = {"max_abs": self._max_abs, "rms": np.sqrt(self._sum_sq / self.count),
                  "mean_abs": self._sum_abs / self.count, "peak_to_peak": self._max - self._min}
        return {n: values[n].copy() for n in names}


def signal_statistics(x: np.ndarray, names: tuple[str, ...] = STATISTICS) -> dict[str, np.ndarray]:
    """:data:`STATISTICS` of ``x`` (n, ...) over its first (time) axis."""
    acc = RunningStatistics(np.shape(x)[1:])
    acc.update(x)
    return acc.result(names)


def response_statistics(df: pd.DataFrame, columns: tuple[str, ...] = RESPONSE_NAMES,
                        prefix: str = "") -> pd.DataFrame:
    """Mean of |x|, max |x|, RMS and peak-to-peak of each response column.

    Parameters
    ----------
    df : pandas.DataFrame
        A run (monolithic or co-simulation results).
    columns : tuple of str
        Response names without prefix.
    prefix : str
        Column prefix in ``df``, e.g. ``"dyn."`` for co-simulation results.

    Returns
    -------
    pandas.DataFrame
        Index = response names, columns ``mean_abs, max_abs, rms, peak_to_peak``.
    """
    missing = [prefix + name for name in columns if prefix + name not in df]
    if missing:
        raise ValueError(f"results have no column {missing[0]!r}")
    x = df[[prefix + name for name in columns]].to_numpy(dtype=float)
    stats = signal_statistics(x, ("mean_abs", "max_abs", "rms", "peak_to_peak"))
    return pd.DataFrame(stats, index=list(columns))


def percent_change(reference: pd.DataFrame, other: pd.DataFrame) -> pd.DataFrame:
    """``100 (other - reference) / reference`` of two :func:`response_statistics` tables [%]."""
    return 100.0 * (other - reference) / reference


def stiffness_range(df: pd.DataFrame, prefix: str = "") -> tuple[float, float]:
    """Smallest and largest contact stiffness over all rollers and times [N/m]."""
    cols = [f"{prefix}k_c{i}" for i in range(1, 13)]
    missing = [c for c in cols if c not in df]
    if missing:
        raise ValueError(f"results have no column {missing[0]!r}")
    k = df[cols].to_numpy()
    return float(k.min()), float(k.max())


#: ISO 2631-1 Annex A, W_d (horizontal, seated/standing): band limits f1, f2 [Hz],
#: acceleration-velocity transition f3, f4 [Hz] and Q4.
WD_PARAMETERS = {"f1": 0.4, "f2": 100.0, "f3": 2.0, "f4": 2.0, "Q4": 0.63}


def wd_weighting(x: np.ndarray, fs: float) -> np.ndarray:
    """ISO 2631-1 ``W_d`` frequency weighting of an acceleration record.

    The analog weighting (band limiting x acceleration--velocity transition)
    is mapped to a digital filter by the bilinear transform and run forward
    (causal, like a measuring instrument).

    Parameters
    ----------
    x : ndarray (n,) [m/s2]
        Acceleration sampled at ``fs``.
    fs : float [Hz]
        Sampling rate; must exceed ``2 f2`` = 200 Hz.

    Returns
    -------
    ndarray (n,) [m/s2]
        Weighted acceleration.
    """
    p = WD_PARAMETERS
    if not fs > 2.0 * p["f2"]:
        raise ValueError(f"fs must be > {2 * p['f2']} Hz for the W_d band limit, got {fs}")
    w1, w2, w3, w4 = (2 * np.pi * p[k] for k in ("f1", "f2", "f3", "f4"))
    zeros = np.array([0.0, 0.0, -w3])
    poles = np.concatenate([np.roots([1.0, np.sqrt(2) * w1, w1**2]), np.roots([1.0, np.sqrt(2) * w2, w2**2]),
                            np.roots([1.0, w4 / p["Q4"], w4**2])])
    gain = w2**2 * w4**2 / w3
    sos = signal.zpk2sos(*signal.bilinear_zpk(zeros, poles, gain, fs))
    return signal.sosfilt(sos, np.asarray(x, dtype=float))


def peak_to_peak_values(x: np.ndarray) -> np.ndarray:
    """Peak-to-peak values (m,) of ``x`` (n,): sums of adjacent half-cycle peaks.

    A half-cycle is a run of samples of one sign between zero crossings; its
    peak is its largest |x|. The first and last runs are cut by the record's
    ends and are left out.
    """
    x = np.asarray(x, dtype=float)
    if x.size == 0:
        return np.zeros(0)
    starts = np.flatnonzero(np.diff(np.signbit(x))) + 1
    peaks = np.maximum.reduceat(np.abs(x), np.concatenate([[0], starts]))[1:-1]
    return peaks[:-1] + peaks[1:]


def ride_quality(df: pd.DataFrame, columns: tuple[str, ...] = ("a_cx", "a_cy"), prefix: str = "",
                 window: tuple[float, float] | None = None) -> pd.DataFrame:
    """ISO 18738-1 style horizontal ride quality of a run.

    Parameters
    ----------
    df : pandas.DataFrame
        A run with a uniformly sampled ``time`` column [s] (>= 200 Hz).
    columns : tuple of str
        Horizontal accelerations [m/s2] without prefix.
    prefix : str
        Column prefix, e.g. ``"dyn."``.
    window : (float, float), optional
        Evaluation interval [s] (after weighting the whole record), e.g. the
        constant-speed phase; default: the whole run.

    Returns
    -------
    pandas.DataFrame
        Index = column names; ``max_pp`` and ``a95_pp`` of the W_d-weighted
        signal [m/s2], and the same in milli-g (``max_pp_mg``, ``a95_pp_mg``).
    """
    t = df["time"].to_numpy(dtype=float)
    fs = 1.0 / float(t[1] - t[0])
    keep = np.ones_like(t, dtype=bool) if window is None else (t >= window[0]) & (t <= window[1])
    rows = {}
    for name in columns:
        col = prefix + name
        if col not in df:
            raise ValueError(f"results have no column {col!r}")
        pp = peak_to_peak_values(wd_weighting(df[col].to_numpy(), fs)[keep])
        max_pp = float(pp.max()) if pp.size else 0.0
        a95 = float(np.percentile(pp, 95)) if pp.size else 0.0
        rows[name] = {"max_pp": max_pp, "a95_pp": a95,
                      "max_pp_mg": 1e3 * max_pp / G_N, "a95_pp_mg": 1e3 * a95 / G_N}
    return pd.DataFrame.from_dict(rows, orient="index")

