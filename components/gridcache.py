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
        self._last_i = -1  # index in _rows of the row returned last (-1: none)
        self._last_t = float("nan")  # its grid time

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
        self._last_i, self._last_t = i, t
        return self._rows[i]

    def following(self, t: float, h: float) -> list[float] | None:
        """The row at ``t + h`` when ``t`` is the grid point returned last and ``h`` the grid step.

        The per-step call of a source FMU (a master stepping the grid in order):
        two comparisons and an index instead of :meth:`at`'s grid arithmetic.
        ``None`` otherwise, or at the end of the block; then use :meth:`at`.
        """
        if t != self._last_t or h != self.step:
            return None
        i = self._last_i + 1
        if i >= len(self._rows):
            return None
        self._last_i = i
        self._last_t = self.t_start + (self._n0 + i) * self.step
        return self._rows[i]
