"""Ride-quality metrics of a run.

* The seed paper's Table 4 statistics: mean of |x|, maximum |x| and RMS of the
  car's horizontal accelerations ``a_cx``, ``a_cy`` [m/s2] and angular
  accelerations ``alpha_y``, ``alpha_z`` [rad/s2], and their percent changes.
* Lift ride quality in the manner of ISO 18738-1: horizontal (vertical) accelerations
  weighted with ISO 2631-1's ``W_d`` (``W_k``) filter (:func:`iso2631_weighting`), then the
  maximum and the A95 of the peak-to-peak values (:func:`peak_to_peak_values`;
  a peak-to-peak value is the sum of the absolute peaks of two adjacent
  half-cycles between zero crossings; A95 is the value 95 % of them stay below).
"""

from __future__ import annotations

import functools
from typing import Sequence

import numpy as np
import pandas as pd

RESPONSE_NAMES = ("a_cx", "a_cy", "alpha_y", "alpha_z")
#: standard gravity [m/s2] (ride quality is usually quoted in milli-g)
G_N = 9.80665


#: Whole-run statistics of a signal x (one definition for single runs and ensembles):
#: ``max_abs = max |x|``, ``rms = sqrt(mean x^2)``, ``mean_abs = mean |x|``, ``peak_to_peak = max x - min x``.
STATISTICS = ("max_abs", "rms", "mean_abs", "peak_to_peak")
#: what :class:`RunningStatistics` also gives: :data:`STATISTICS` and the extremes ``min x``, ``max x``
RUNNING_STATISTICS = STATISTICS + ("min", "max")


class RunningStatistics:
    """:data:`STATISTICS` accumulated over blocks of samples (time on the first axis).

    Parameters
    ----------
    shape : tuple of int
        Shape of one sample (e.g. ``(n_runs, n_signals)``).
    """

    def __init__(self, shape: tuple[int, ...]) -> None:
        self.count = 0
        self.shape = tuple(shape)
        self._max = np.full(shape, -np.inf)
        self._min = np.full(shape, np.inf)
        self._max_abs = np.zeros(shape)
        self._sum_abs = np.zeros(shape)
        self._sum_sq = np.zeros(shape)

    def update(self, x: np.ndarray) -> None:
        """Add samples ``x`` : ndarray (n, *shape)."""
        x = np.asarray(x, dtype=float)
        n = x.shape[0]
        if n == 0:
            return
        # time last and contiguous: the reductions run along memory (7x faster than along
        # the first axis of a (1024, 1, 4) block, the ensemble's typical one)
        xt = np.ascontiguousarray(x.reshape(n, -1).T)
        ax = np.abs(xt)
        shape = self._max.shape
        np.maximum(self._max, xt.max(axis=1).reshape(shape), out=self._max)
        np.minimum(self._min, xt.min(axis=1).reshape(shape), out=self._min)
        np.maximum(self._max_abs, ax.max(axis=1).reshape(shape), out=self._max_abs)
        self._sum_abs += ax.sum(axis=1).reshape(shape)
        self._sum_sq += np.einsum("ij,ij->i", xt, xt).reshape(shape)
        self.count += n

    def result(self, names: tuple[str, ...] = STATISTICS) -> dict[str, np.ndarray]:
        """Statistic name -> ndarray (*shape); ``ValueError`` for unknown names or no samples."""
        unknown = [n for n in names if n not in RUNNING_STATISTICS]
        if unknown:
            raise ValueError(f"statistics: unknown {unknown[0]!r}, expected some of {RUNNING_STATISTICS}")
        if self.count == 0:
            raise ValueError("statistics of an empty record")
        values = {"max_abs": self._max_abs, "rms": np.sqrt(self._sum_sq / self.count),
                  "mean_abs": self._sum_abs / self.count, "peak_to_peak": self._max - self._min,
                  "min": self._min, "max": self._max}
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
#: ISO 2631-1 Annex A, W_k (vertical): as W_d plus the upward step f5, Q5, f6, Q6.
WK_PARAMETERS = {"f1": 0.4, "f2": 100.0, "f3": 12.5, "f4": 12.5, "Q4": 0.63,
                 "f5": 2.37, "Q5": 0.91, "f6": 3.35, "Q6": 0.91}
WEIGHTINGS = {"Wd": WD_PARAMETERS, "Wk": WK_PARAMETERS}
#: ISO 18738-1 weighting per axis: W_d horizontal, W_k vertical.
AXIS_WEIGHTING = {"horizontal": "Wd", "vertical": "Wk"}


def _quadratic_roots(w: float, Q: float) -> np.ndarray:
    return np.roots([1.0, w / Q, w**2])


def weighting_zpk(name: str) -> tuple[np.ndarray, np.ndarray, float]:
    """Analog zeros, poles [rad/s] and gain of an ISO 2631-1 weighting (band limiting included).

    ``H = H_h H_l H_t H_s``: 2nd-order Butterworth high pass ``f1`` and low pass
    ``f2``, acceleration--velocity transition ``(1 + s/w3) / (1 + s/(Q4 w4) + (s/w4)^2)``
    and, for W_k, the upward step ``(s^2 + s w5/Q5 + w5^2) / (s^2 + s w6/Q6 + w6^2)`` (gain
    (f5/f6)^2 = 0.5 below f5, 1 above f6, as the standard's Table 3 has it).
    """
    if name not in WEIGHTINGS:
        raise ValueError(f"weighting must be one of {sorted(WEIGHTINGS)}, got {name!r}")
    p = {k: (2 * np.pi * v if k.startswith("f") else v) for k, v in WEIGHTINGS[name].items()}
    w1, w2, w3, w4 = p["f1"], p["f2"], p["f3"], p["f4"]
    zeros = [np.zeros(2), np.array([-w3])]
    poles = [_quadratic_roots(w1, 1 / np.sqrt(2)), _quadratic_roots(w2, 1 / np.sqrt(2)),
             _quadratic_roots(w4, p["Q4"])]
    gain = w2**2 * w4**2 / w3
    if "f5" in p:
        zeros.append(_quadratic_roots(p["f5"], p["Q5"]))
        poles.append(_quadratic_roots(p["f6"], p["Q6"]))
    return np.concatenate(zeros), np.concatenate(poles), float(gain)


def weighting_magnitude(name: str, f: np.ndarray) -> np.ndarray:
    """|H(j 2 pi f)| of the analog weighting ``name`` at frequencies ``f`` (n,) [Hz]."""
    from scipy import signal  # ~1 s to import: only where a weighting is computed (CLI start-up)

    z, p, k = weighting_zpk(name)
    _, h = signal.freqs_zpk(z, p, k, worN=2 * np.pi * np.asarray(f, dtype=float))
    return np.abs(h)


@functools.lru_cache(maxsize=32)
def weighting_sos(name: str, fs: float) -> np.ndarray:
    """Digital second-order sections (n_sections, 6) of the ISO 2631-1 weighting ``name`` at ``fs`` [Hz].

    The analog :func:`weighting_zpk` mapped by the bilinear transform. It depends only on
    ``(name, fs)``, so it is computed once per pair and cached; the array is read-only.
    ``ValueError`` for an unknown ``name`` or ``fs <= 2 f2`` (200 Hz).
    """
    zeros, poles, gain = weighting_zpk(name)
    f2 = WEIGHTINGS[name]["f2"]
    if not fs > 2.0 * f2:
        raise ValueError(f"fs must be > {2 * f2} Hz for the {name} band limit, got {fs}")
    from scipy import signal  # ~1 s to import: only where a weighting is computed (CLI start-up)

    sos = signal.zpk2sos(*signal.bilinear_zpk(zeros, poles, gain, fs))
    sos.flags.writeable = False
    return sos


def iso2631_weighting(x: np.ndarray, fs: float, name: str = "Wd") -> np.ndarray:
    """ISO 2631-1 frequency weighting ``name`` (``"Wd"`` or ``"Wk"``) of an acceleration record.

    The analog weighting is mapped to a digital filter by the bilinear transform
    (:func:`weighting_sos`) and run forward (causal, like a measuring instrument).

    Parameters
    ----------
    x : ndarray (n,) [m/s2]
        Acceleration sampled at ``fs``.
    fs : float [Hz]
        Sampling rate; must exceed ``2 f2`` = 200 Hz.
    name : str
        ``"Wd"`` (horizontal) or ``"Wk"`` (vertical).

    Returns
    -------
    ndarray (n,) [m/s2]
        Weighted acceleration.
    """
    sos = weighting_sos(name, float(fs))
    from scipy import signal

    # sosfilt's compiled loop takes writable sections only: a copy of the cached ones (24 numbers)
    return signal.sosfilt(sos.copy(), np.asarray(x, dtype=float))


def wd_weighting(x: np.ndarray, fs: float) -> np.ndarray:
    """ISO 2631-1 ``W_d`` weighting (horizontal) of ``x`` (n,) [m/s2] at ``fs`` [Hz]; see :func:`iso2631_weighting`."""
    return iso2631_weighting(x, fs, "Wd")


def wk_weighting(x: np.ndarray, fs: float) -> np.ndarray:
    """ISO 2631-1 ``W_k`` weighting (vertical) of ``x`` (n,) [m/s2] at ``fs`` [Hz]; see :func:`iso2631_weighting`."""
    return iso2631_weighting(x, fs, "Wk")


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
                 window: tuple[float, float] | None = None, weighting: str = "Wd") -> pd.DataFrame:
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
    weighting : str
        ``"Wd"`` (horizontal, default) or ``"Wk"`` (vertical).

    Returns
    -------
    pandas.DataFrame
        Index = column names; ``max_pp`` and ``a95_pp`` of the W_d-weighted
        signal [m/s2], and the same in milli-g (``max_pp_mg``, ``a95_pp_mg``).
    """
    if "time" not in df:
        raise ValueError("results have no column 'time'")
    t = df["time"].to_numpy(dtype=float)
    rows = {}
    for name in columns:
        col = prefix + name
        if col not in df:
            raise ValueError(f"results have no column {col!r}")
        rows[name] = peak_to_peak_summary(t, df[col].to_numpy(dtype=float), weighting, window)
    return pd.DataFrame.from_dict(rows, orient="index")


def sample_rate(t: np.ndarray) -> float:
    """Sampling rate [Hz] of a uniform time column ``t`` (n,) [s]; ``ValueError`` if not uniform."""
    t = np.asarray(t, dtype=float)
    if t.size < 3:
        raise ValueError("time: need at least 3 samples")
    dt = np.diff(t)
    if not np.all(dt > 0) or np.ptp(dt) > 1e-6 * dt.mean():
        raise ValueError("time: must be uniformly sampled and increasing")
    return 1.0 / float(dt.mean())


def peak_to_peak_summary(t: np.ndarray, x: np.ndarray, weighting: str = "Wd",
                         window: tuple[float, float] | None = None) -> dict[str, float]:
    """Weighted max and A95 peak-to-peak of ``x`` (n,) [m/s2] sampled at ``t`` (n,) [s].

    The whole record is weighted first (the filter's transient stays at the start),
    then the ``window`` [s] is cut. Returns ``max_pp``, ``a95_pp`` [m/s2] and
    ``max_pp_mg``, ``a95_pp_mg`` [milli-g].
    """
    return peak_to_peak_summaries(t, x, weighting, (window,))[0]


def peak_to_peak_summaries(t: np.ndarray, x: np.ndarray, weighting: str = "Wd",
                           windows: Sequence[tuple[float, float] | None] = (None,)) -> list[dict[str, float]]:
    """:func:`peak_to_peak_summary` of ``x`` (n,) [m/s2] for each of ``windows`` [s] (``None``: the whole run).

    The record is weighted once for all windows (the figures equal separate calls').
    """
    t = np.asarray(t, dtype=float)
    weighted = iso2631_weighting(x, sample_rate(t), weighting)
    out = []
    for window in windows:
        part = weighted if window is None else weighted[(t >= window[0]) & (t <= window[1])]
        pp = peak_to_peak_values(part)
        max_pp = float(pp.max()) if pp.size else 0.0
        a95 = float(np.percentile(pp, 95)) if pp.size else 0.0
        out.append({"max_pp": max_pp, "a95_pp": a95, "max_pp_mg": 1e3 * max_pp / G_N, "a95_pp_mg": 1e3 * a95 / G_N})
    return out


def constant_speed_window(t: np.ndarray, v: np.ndarray, rtol: float = 0.005,
                          min_duration: float = 0.5) -> tuple[float, float] | None:
    """Longest interval [s] where |v| stays within ``rtol`` of its maximum.

    ``None`` if the car never moves or the interval is shorter than ``min_duration`` [s]
    (a record that ends while the car still accelerates has no constant-speed phase).
    """
    t, speed = np.asarray(t, dtype=float), np.abs(np.asarray(v, dtype=float))
    if speed.size == 0 or speed.max() <= 0:
        return None
    near = speed >= (1.0 - rtol) * speed.max()
    edges = np.flatnonzero(np.diff(np.concatenate([[0], near.astype(int), [0]])))
    starts, stops = edges[::2], edges[1::2] - 1
    i = int(np.argmax(t[stops] - t[starts]))
    if t[stops[i]] - t[starts[i]] < min_duration:
        return None
    return float(t[starts[i]]), float(t[stops[i]])



def ensemble_summary(values: np.ndarray, confidence: float = 0.95) -> dict[str, float]:
    """Mean, sd, 5/50/95 % percentiles and the ``confidence`` interval of the mean of ``values`` (n,).

    The interval is Student's t, ``mean +- t_{n-1} sd / sqrt(n)``; NaN values
    (failed runs) are left out and counted in ``n``'s absence. With fewer than
    two values the sd and interval are NaN.
    """
    # Student's t quantile from scipy.special (what scipy.stats.t.ppf evaluates): importing scipy.stats
    # costs ~0.45 s a study's summary need not pay
    from scipy.special import stdtrit

    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    n = x.size
    out = {"n": float(n), "mean": float(x.mean()) if n else np.nan,
           "sd": float(x.std(ddof=1)) if n > 1 else np.nan}
    for q in (5, 50, 95):
        out[f"p{q}"] = float(np.percentile(x, q)) if n else np.nan
    half = float(stdtrit(n - 1, 0.5 + confidence / 2) * out["sd"] / np.sqrt(n)) if n > 1 else np.nan
    out["ci_low"], out["ci_high"] = out["mean"] - half, out["mean"] + half
    return out
