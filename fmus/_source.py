"""Common adapter of the source FMUs: outputs that are functions of time on the grid.

``AeroLoad`` and ``RailExcitation`` output, after ``doStep(t, h)``, a function
of the step's end time ``t_start + (n + 1) h`` (and, for a position-dependent
rail, of the input ``z``). Where the function depends on time only, its values
are evaluated a block of grid points at a time (:class:`GridBlockCache`) and
a step in grid order is two comparisons and a lookup: the FMI call costs
about as much as the FMU's own work.
"""

from __future__ import annotations

from typing import Any, Callable, Optional, Sequence

import numpy as np

from components.gridcache import GridBlockCache
from fmus._runtime import AdapterSlave, tuple_getter

Rows = Callable[[np.ndarray], np.ndarray]


class GridSourceSlave(AdapterSlave):
    """:class:`AdapterSlave` whose outputs ``OUTPUT_NAMES`` are evaluated on the time grid.

    Subclasses implement :meth:`_build` (models from the parameters),
    :meth:`_grid_rows` (the vectorized function of time, or ``None`` when the
    outputs depend on inputs too) and :meth:`_point` (one evaluation, used off
    the grid and when :meth:`_grid_rows` is ``None``).
    """

    #: output names in the column order of :meth:`_grid_rows` and :meth:`_point`
    OUTPUT_NAMES: Sequence[str] = ()
    # class default: AdapterSlave.__init__ fills self.values before ours runs
    _outputs_behind = False  # self._row holds outputs newer than self.values

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self.cache: Optional[GridBlockCache] = None
        self._row: Sequence[float] = ()

    # ------------------------------------------------------------------ outputs
    # A step only keeps its row (a dict update of 8-12 names costs as much as the rest
    # of the step); self.values, the one view of every variable, catches up when read.
    @property
    def values(self) -> dict[str, Any]:
        """Variable values by FMI name (up to date with the last step's outputs)."""
        if self._outputs_behind:
            self._outputs_behind = False
            self._values.update(zip(self.OUTPUT_NAMES, self._row))
        return self._values

    @values.setter
    def values(self, values: dict[str, Any]) -> None:
        self._values = values

    def _publish(self, row: Sequence[float]) -> None:
        self._row = row
        self._outputs_behind = True

    def real_reader(self, vrs: Sequence[int]) -> Optional[Callable[[], tuple]]:
        """Accessor of the Real variables ``vrs``: outputs from the last row, the rest from ``self.values``."""
        names = self._real_names(vrs)
        if names is None:
            return None
        columns = list(self.OUTPUT_NAMES)
        has_output = any(name in columns for name in names)
        from_values = tuple_getter(names)
        from_row = tuple_getter([columns.index(n) for n in names]) if all(n in columns for n in names) else None

        def read() -> tuple:
            if has_output and self.phase == "initialization" and self.dirty:
                self._initialize_now(final=False)  # as the output getters do
            if from_row is not None and self._outputs_behind:
                return from_row(self._row)
            return from_values(self.values)

        return read

    # ------------------------------------------------------------------ subclass hooks
    def _build(self) -> None:
        """(Re)build the models from ``self.values``; raise ``StepError`` for bad parameters."""
        raise NotImplementedError

    def _grid_rows(self) -> Optional[Rows]:
        """``rows(t (m,)) -> ndarray (m, len(OUTPUT_NAMES))``, element-wise in ``t``; or ``None``."""
        return None

    def _point(self, t: float) -> list[float]:
        """Outputs at time ``t`` [s] for the current inputs, in ``OUTPUT_NAMES`` order."""
        raise NotImplementedError

    # ------------------------------------------------------------------ AdapterSlave hooks
    def _rebuild(self) -> None:
        self._build()
        self.cache = None  # made again at the next step (the step size is known then)

    def _evaluate(self, t: float) -> None:
        """Set the outputs to their values at ``t`` [s]."""
        if self.cache is None and self.step_size is not None:
            rows = self._grid_rows()
            if rows is not None:
                self.cache = GridBlockCache(rows, self.t_start, self.step_size)
        row = None if self.cache is None else self.cache.at(t)
        if row is None:  # off the grid, before the first step, or input-dependent
            row = self._point(t)
        self._publish(row)

    def _initialize(self) -> None:
        self._rebuild()
        self._evaluate(self.t_start)

    def _step(self, current_time: float, step_size: float) -> None:
        cache = self.cache
        row = None if cache is None else cache.following(current_time, step_size)
        if row is None:
            self._evaluate(self.step_end_time(current_time, step_size))
        else:
            self._publish(row)

    def _retune(self) -> None:
        # tunable parameters change the function: the next step evaluates the new one
        self._rebuild()

    def _set_internal_state(self, state) -> None:
        # the outputs are a pure function of the parameters and (t, inputs): rebuild
        self._rebuild()
