"""Values of a function of time on the grid ``t_start + n h``, evaluated a block at a time.

A source FMU steps on a fixed grid and outputs a pure function of time (speed
profile, aero load, time-mode rail excitation). One vectorized evaluation per
block of steps, then a lookup per step, costs far less than a vectorized call
per step; the values are the same to the bit because every function here is
evaluated element by element and the grid times are formed as in
``AdapterSlave.step_end_time`` (``t_start + n * h``).
"""

from __future__ import annotations

from typing import Callable

import numpy as np


class GridBlockCache:
    """Rows of ``evaluate(t)`` on the grid ``t_start + n h``, ``block`` steps at a time.

    Parameters
    ----------
    evaluate : callable
        ``evaluate(t (m,)) -> ndarray (m, k)``, element-wise in ``t``.
    t_start : float [s]
    step : float [s], > 0
    block : int
        Grid points per evaluation.
    """

    def __init__(self, evaluate: Callable[[np.ndarray], np.ndarray], t_start: float, step: float,
                 block: int = 1024) -> None:
        if not step > 0:
            raise ValueError(f"step must be > 0, got {step!r}")
        self.evaluate = evaluate
        self.t_start, self.step, self.block = float(t_start), float(step), int(block)
        self._n0 = 0
        self._rows: list[list[float]] = []

    def at(self, t: float) -> list[float] | None:
        """The row at ``t`` [s] as Python floats, or ``None`` if ``t`` is not a grid point."""
        n = round((t - self.t_start) / self.step)
        if n < 0 or self.t_start + n * self.step != t:
            return None
        i = n - self._n0
        if not 0 <= i < len(self._rows):
            self._n0, i = n, 0
            times = self.t_start + np.arange(n, n + self.block) * self.step
            self._rows = np.asarray(self.evaluate(times), dtype=float).tolist()
        return self._rows[i]
