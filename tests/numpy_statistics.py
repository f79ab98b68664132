"""Reference statistics computed directly with NumPy (tests/ is on sys.path under pytest).

The ensemble and study code accumulate their statistics block by block
(:class:`components.metrics.RunningStatistics`); tests compare them with these.
"""

import numpy as np


def direct_statistics(x: np.ndarray) -> dict[str, np.ndarray]:
    """``max_abs, rms, mean_abs, peak_to_peak`` of ``x`` (n, ...) over its first (time) axis."""
    x = np.asarray(x, dtype=float)
    return {"max_abs": np.max(np.abs(x), axis=0), "rms": np.sqrt(np.mean(x**2, axis=0)),
            "mean_abs": np.mean(np.abs(x), axis=0), "peak_to_peak": np.ptp(x, axis=0)}
