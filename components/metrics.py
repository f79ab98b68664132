"""Ride-quality metrics of a run: the seed paper's Table 4 statistics and their changes.

The paper compares the mean, maximum and RMS of the car's horizontal
accelerations ``a_cx``, ``a_cy`` [m/s2] and angular accelerations ``alpha_y``,
``alpha_z`` [rad/s2] between the fixed and the time-varying contact
stiffness. Peak-to-peak values (the ISO 18738-1 style A95 needs a 10 Hz
weighting not applied here) are given too.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

RESPONSE_NAMES = ("a_cx", "a_cy", "alpha_y", "alpha_z")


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
    rows = {}
    for name in columns:
        col = prefix + name
        if col not in df:
            raise ValueError(f"results have no column {col!r}")
        x = df[col].to_numpy(dtype=float)
        rows[name] = {"mean_abs": np.mean(np.abs(x)), "max_abs": np.max(np.abs(x)),
                      "rms": np.sqrt(np.mean(x * x)), "peak_to_peak": np.ptp(x)}
    return pd.DataFrame.from_dict(rows, orient="index")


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
