"""Input tables: FMU inputs driven from CSV files (``[[inputs]]`` in a scenario).

A table is a CSV file whose first column is ``time`` [s] and whose other
columns are named ``component.variable``, each an unconnected input of the
system. :func:`resolve_inputs` (called by :func:`cosim.system.resolve_system`,
so ``validate`` and ``run`` check alike) reads and checks every table and
precomputes, for every base step, the value each column feeds:
an :class:`InputFeed`. :class:`Feeder` writes those values into the
simulators during a run.

Which value is fed before ``doStep(t, h)``
    ``sample = "start"`` (default): the table at ``t``, exactly as FMPy's
    ``simulate_fmu(input=...)`` computes it (its ``Input.interpolate``, with the
    value after a discontinuity) -- right for FMUs that, like most exported
    models, treat an input set before ``doStep(t, h)`` as the value at ``t``.
    ``sample = "end"``: the table at ``t + h``, the contract of our
    ElevatorDynamics (inputs set before ``doStep(t, h)`` are the loads at
    ``t + h``; docs/fmu-interface.md). A component with ``step_multiple = M``
    gets the value at the start (or end) of its own macro step.

Interpolation
    ``"linear"`` between samples for Real inputs of continuous variability (the
    default for them), ``"hold"`` (the last sample at or before the time) for
    everything else; Integer, Enumeration and Boolean inputs are always held.
    Before the first sample the first value is fed, after the last sample the
    last value (a warning says so when the table does not cover the run).
    During initialization the table at ``start`` is fed (FMPy's value before a
    discontinuity there).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from .spec import InputTable, Scenario, VariableRef, partition_ref

log = logging.getLogger(__name__)

INTERPOLATIONS = ("linear", "hold")
SAMPLES = ("start", "end")
#: FMPy's ``math.isclose`` default (relative 1e-9), used to find samples at a grid time
_REL_TOL = 1e-9


@dataclass(frozen=True)
class FedColumn:
    """One table column: the input it drives and how."""

    ref: VariableRef
    kind: str  # "Real", "Integer" or "Boolean" (Enumeration as Integer)
    value_reference: int
    hold: bool
    table: int  # index of its [[inputs]] table


@dataclass(frozen=True)
class InputFeed:
    """Every input table of a system, sampled on the base grid.

    Attributes
    ----------
    columns : tuple of FedColumn
    initial : ndarray (n_columns,) float64
        Values fed before initialization (the tables at ``start``).
    values : ndarray (n_steps, n_columns) float64
        Row ``n``: the values fed before base step ``n`` (read-only).
    changes : ndarray (m,) int64
        The steps ``n`` whose row is fed: 0 and every step whose row differs
        from the previous one (sorted).
    """

    columns: tuple[FedColumn, ...]
    initial: np.ndarray = field(repr=False)
    values: np.ndarray = field(repr=False)
    changes: np.ndarray = field(repr=False)

    @property
    def refs(self) -> tuple[VariableRef, ...]:
        return tuple(c.ref for c in self.columns)


# --------------------------------------------------------------------------- interpolation


def _isclose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``math.isclose`` elementwise (relative tolerance 1e-9, no absolute tolerance)."""
    return np.abs(a - b) <= _REL_TOL * np.maximum(np.abs(a), np.abs(b))


def interpolate(t: np.ndarray, y: np.ndarray, times: np.ndarray, hold: bool, after_event: bool = True) -> np.ndarray:
    """Table ``(t, y)`` at ``times`` as FMPy's ``Input.interpolate`` computes it, vectorized.

    Parameters
    ----------
    t : ndarray (k,)
        Sample times [s], non-decreasing.
    y : ndarray (k,)
        Sample values.
    times : ndarray (m,)
        Where to evaluate [s].
    hold : bool
        Hold the last sample (FMPy's "discrete") instead of interpolating linearly.
    after_event : bool
        At a sample time, take the value from that sample on (FMPy during
        stepping); ``False`` the value before it (FMPy during initialization).

    Returns
    -------
    ndarray (m,) float64
        The same float64 operations as FMPy's (``w0 = (t1 - time)/(t1 - t0)``,
        ``w1 = 1 - w0``, ``w0*v0 + w1*v1``), so equal bit for bit.
    """
    t = np.asarray(t, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    times = np.asarray(times, dtype=np.float64)
    if t.size < 2:
        return np.full(times.shape, y[0])
    i0 = np.searchsorted(t, times)
    out = np.empty(times.shape)
    first, last = i0 == 0, i0 == t.size
    out[first], out[last] = y[0], y[-1]
    mid = ~(first | last)
    im = i0[mid]
    tm = times[mid]
    if hold:
        i = im - 1
        if after_event:
            i = _advance_close(t, tm, i)
        out[mid] = y[i]
        return out
    t0, t1 = t[im - 1], t[im]
    w0 = (t1 - tm) / (t1 - t0)
    w1 = 1 - w0
    out[mid] = w0 * y[im - 1] + w1 * y[im]
    # FMPy's time-event branch (two samples at one time) is rare: take its own result there
    nxt = np.minimum(im + 1, t.size - 1)
    event = _isclose(tm, t1) & (im < t.size - 1) & _isclose(t1, t[nxt])
    if event.any():
        from fmpy.simulation import Input

        pos = np.flatnonzero(mid)[event]
        for p in pos:
            out[p] = Input.interpolate(float(times[p]), t, y.reshape(1, -1), discrete=False,
                                       after_event=after_event)[0][0]
    return out


def _advance_close(t: np.ndarray, times: np.ndarray, i: np.ndarray) -> np.ndarray:
    """FMPy's ``while i + 1 < k and (t[i+1] < time or isclose(time, t[i+1])): i += 1``."""
    i = i.copy()
    k = t.size
    while True:
        j = np.minimum(i + 1, k - 1)
        move = (i + 1 < k) & ((t[j] < times) | _isclose(times, t[j]))
        if not move.any():
            return i
        i[move] += 1


def feed_times(start: float, step: float, n_steps: int, multiple: int, sample: str) -> np.ndarray:
    """Time [s] whose table value is fed before each base step ``n`` (shape ``(n_steps,)``).

    A component with ``step_multiple = M`` steps from ``t_s`` with ``s = (n // M) * M``
    to ``t_{min(s + M, n_steps)}``; ``t_n = start + n * step`` as the master computes it.
    """
    n = np.arange(n_steps, dtype=np.int64)
    s = (n // multiple) * multiple
    if sample == "end":
        s = np.minimum(s + multiple, n_steps)
    return start + s * step


# --------------------------------------------------------------------------- reading and checking


def table_path(scenario: Scenario, table: InputTable) -> Path:
    """The table's file: a relative path against the scenario file's folder (else the working directory)."""
    path = Path(table.file).expanduser()
    if not path.is_absolute() and scenario.source is not None:
        path = Path(scenario.source).parent / path
    return path


def read_table(path: Path) -> tuple[np.ndarray, list[str], np.ndarray]:
    """``(time (k,), column names, values (k, n))`` of a CSV input table.

    Raises
    ------
    ValueError
        Unreadable file, no ``time`` first column, no data column, a value that
        is not a number, or times that do not strictly increase (the message
        names the column or row).
    """
    import pandas as pd

    try:
        frame = pd.read_csv(path, skipinitialspace=True)
    except FileNotFoundError:
        raise ValueError(f"file not found: {path}") from None
    except (OSError, UnicodeDecodeError, pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
        raise ValueError(f"cannot read {path} as CSV: {' '.join(str(exc).split())}") from None
    names = [str(c).strip() for c in frame.columns]
    if not names or names[0] != "time":
        raise ValueError(f"{path}: the first column must be 'time', got {names[0] if names else 'none'!r}")
    if len(names) < 2:
        raise ValueError(f"{path}: no input column after 'time'")
    if len(frame) == 0:
        raise ValueError(f"{path}: no rows")
    values = np.empty((len(frame), len(names)))
    for j, name in enumerate(names):
        column = frame.iloc[:, j]
        if column.dtype == bool:
            column = column.astype(float)
        numbers = pd.to_numeric(column, errors="coerce").to_numpy(dtype=np.float64)
        bad = np.flatnonzero(~np.isfinite(numbers))
        if bad.size:
            row = int(bad[0])
            raise ValueError(f"{path}: column {name!r}, data row {row + 1}: {frame.iloc[row, j]!r} is not a finite number")
        values[:, j] = numbers
    t = values[:, 0]
    back = np.flatnonzero(np.diff(t) <= 0)
    if back.size:
        row = int(back[0]) + 1
        raise ValueError(f"{path}: time must strictly increase; data row {row + 1} has t={t[row]!r} after "
                         f"t={t[row - 1]!r}")
    return t, names[1:], values[:, 1:]


class _Column:
    """A checked column before sampling."""

    def __init__(self, ref: VariableRef, var: Any, hold: bool, table: int, t: np.ndarray, y: np.ndarray,
                 sample: str) -> None:
        self.ref, self.var, self.hold, self.table = ref, var, hold, table
        self.t, self.y, self.sample = t, y, sample


def _value_problem(var: Any, y: np.ndarray) -> str | None:
    kind = var.kind
    if kind == "Integer" and np.any(y != np.round(y)):
        return f"{var.name} is {var.type}; the column holds non-integer values"
    if kind == "Boolean" and np.any((y != 0) & (y != 1)):
        return f"{var.name} is Boolean; the column must hold 0/1 or true/false"
    if var.items and not set(np.unique(y).astype(int)) <= {v for _, v in var.items}:
        return f"{var.name} is an enumeration; the column holds values that are not items of it"
    return None


def resolve_inputs(scenario: Scenario, models: Mapping[str, Any], errs: Any, n_steps: int,
                   driven: set[VariableRef], max_bytes: int | None = None) -> InputFeed | None:
    """Read and check every ``[[inputs]]`` table; sample them on the grid (phase b).

    Parameters
    ----------
    scenario : Scenario
    models : mapping of str to FMUDescription
        The components' descriptions (a component missing here already has a problem).
    errs : cosim.scenario.Problems
        Problems are added here (key ``inputs[i]`` and the table's line).
    n_steps : int
        Base steps of the run.
    driven : set of VariableRef
        Inputs driven by connections (a table may not drive them too).
    max_bytes : int, optional
        Memory the sampled values may take (they are refused, not allocated, beyond it).

    Returns
    -------
    InputFeed or None
        ``None`` without tables or when a problem was found.
    """
    if not scenario.inputs:
        return None
    exp = scenario.experiment
    multiples = {c.name: c.step_multiple for c in scenario.components}
    names = [c.name for c in scenario.components]
    columns: list[_Column] = []
    seen: dict[VariableRef, int] = {}
    before = len(errs.items)
    for i, table in enumerate(scenario.inputs):
        key, where = f"inputs[{i}]", {"section": "inputs", "index": i}
        path = table_path(scenario, table)
        try:
            t, heads, values = read_table(path)
        except ValueError as exc:
            errs.add(f"{key}.file", str(exc), **where, key="file")
            continue
        for j, head in enumerate(heads):
            comp, _, variable = partition_ref(head, names)
            if comp not in names or not variable:
                errs.add(f"{key}.file", f"{path.name}: column {head!r} names no component "
                                        f"(columns are component.variable; components: {', '.join(names)})", **where)
                continue
            ref = VariableRef(comp, variable)
            model = models.get(ref.component)
            if model is None:
                continue
            var = model.variables.get(ref.variable)
            problem = _column_problem(ref, var, driven, seen, values[:, j])
            if problem:
                errs.add(f"{key}.file", f"{path.name}: column {head!r}: {problem}", **where)
                continue
            seen[ref] = i
            hold = (table.interpolation == "hold" or var.kind != "Real"
                    or (table.interpolation is None and var.variability in ("discrete", "tunable")))
            columns.append(_Column(ref, var, hold, i, t, values[:, j], table.sample))
        if t[0] > exp.start or t[-1] < exp.stop:
            log.warning("inputs[%d] (%s) covers [%g, %g] s, the run [%g, %g] s: outside it the %s value is held",
                        i, path.name, t[0], t[-1], exp.start, exp.stop,
                        "first and the last" if t[0] > exp.start and t[-1] < exp.stop
                        else ("first" if t[0] > exp.start else "last"))
    _check_events(scenario, seen, errs)
    need = 3 * 8 * n_steps * len(columns)  # the values, their times and a comparison
    if max_bytes is not None and need > max_bytes:
        errs.add("inputs", f"the input tables sampled on the grid ({n_steps} steps x {len(columns)} columns) need "
                           f"{need / 1e6:.3g} MB, more than the {max_bytes / 1e6:.3g} MB available; shorten the run or "
                           "raise experiment.step", section="inputs")
    if len(errs.items) > before or not columns:
        return None
    return _sample(columns, exp.start, exp.step, n_steps, multiples)


def _column_problem(ref: VariableRef, var: Any, driven: set[VariableRef], seen: Mapping[VariableRef, int],
                    y: np.ndarray) -> str | None:
    if var is None:
        return f"component {ref.component!r} has no variable {ref.variable!r}"
    if var.causality != "input":
        return f"{ref} has causality {var.causality}; a table drives inputs only"
    if var.kind == "String":
        return f"{ref} is a String; tables hold numbers"
    if ref in driven:
        return f"{ref} is also driven by a connection"
    if ref in seen:
        return f"{ref} is already driven by inputs[{seen[ref]}]"
    return _value_problem(var, y)


def _check_events(scenario: Scenario, fed: Mapping[VariableRef, int], errs: Any) -> None:
    for i, event in enumerate(scenario.events):
        if event.target in fed:
            errs.add(f"events[{i}]", f"{event.target} is driven by inputs[{fed[event.target]}]; change the table "
                                     "instead of adding an event", section="events", index=i)


def _sample(columns: Sequence[_Column], start: float, step: float, n_steps: int,
            multiples: Mapping[str, int]) -> InputFeed:
    values = np.empty((n_steps, len(columns)))
    initial = np.empty(len(columns))
    for j, col in enumerate(columns):
        times = feed_times(start, step, n_steps, multiples[col.ref.component], col.sample)
        values[:, j] = interpolate(col.t, col.y, times, col.hold, after_event=True)
        initial[j] = interpolate(col.t, col.y, np.array([start]), col.hold, after_event=False)[0]
    if n_steps:
        differs = np.any(values[1:] != values[:-1], axis=1)
        changes = np.concatenate([[0], 1 + np.flatnonzero(differs)]).astype(np.int64)
    else:
        changes = np.zeros(0, dtype=np.int64)
    for array in (values, initial, changes):
        array.flags.writeable = False
    fed = tuple(FedColumn(c.ref, c.var.kind, c.var.value_reference, c.hold, c.table) for c in columns)
    return InputFeed(fed, initial, values, changes)


# --------------------------------------------------------------------------- feeding a run


class Feeder:
    """Writes an :class:`InputFeed` into open simulators.

    Real columns go through each simulator's :meth:`~cosim.simulator.Simulator.real_writer`
    (one ``fmi2SetReal`` per component), Integer and Boolean ones through ``set_values``.
    """

    def __init__(self, feed: InputFeed, simulators: Mapping[str, Any]) -> None:
        self.feed = feed
        self._writers: list[Callable[[np.ndarray], None]] = []
        by_comp: dict[str, list[int]] = {}
        for j, col in enumerate(feed.columns):
            by_comp.setdefault(col.ref.component, []).append(j)
        for comp, cols in by_comp.items():
            self._writers.extend(self._component_writers(simulators[comp], [feed.columns[j] for j in cols], cols))
        self._pos = 0

    @staticmethod
    def _component_writers(sim: Any, columns: list[FedColumn], cols: list[int]) -> list[Callable[[np.ndarray], None]]:
        writers = []
        real = [(j, c) for j, c in zip(cols, columns) if c.kind == "Real"]
        other = [(j, c) for j, c in zip(cols, columns) if c.kind != "Real"]
        if real:
            buf = np.zeros(len(real))
            write = sim.real_writer([c.value_reference for _, c in real], buf)
            idx = np.array([j for j, _ in real], dtype=np.intp)

            def write_real(row: np.ndarray, buf=buf, idx=idx, write=write) -> None:
                np.take(row, idx, out=buf)
                write()

            writers.append(write_real)
        if other:
            def write_other(row: np.ndarray, sim=sim, other=other) -> None:
                sim.set_values({c.ref.variable: (bool(row[j]) if c.kind == "Boolean" else int(row[j]))
                                for j, c in other})

            writers.append(write_other)
        return writers

    def _write(self, row: np.ndarray) -> None:
        for write in self._writers:
            write(row)

    def initial(self) -> None:
        """Feed the values at ``start`` (before initialization, as start values)."""
        self._write(self.feed.initial)

    @property
    def next_step(self) -> int:
        """The next step whose row must be fed (``-1``: none left)."""
        changes = self.feed.changes
        return int(changes[self._pos]) if self._pos < len(changes) else -1

    def apply(self, n: int) -> None:
        """Feed row ``n`` if it is due (call before the transfers of step ``n``, in step order)."""
        changes = self.feed.changes
        if self._pos < len(changes) and changes[self._pos] == n:
            self._write(self.feed.values[n])
            self._pos += 1

    def dense(self, n_steps: int) -> bool:
        """Whether rows change at more than one step in :data:`DENSE_FRACTION` (the compiled kernel
        would then run one step per block; the Python loop is as fast)."""
        return len(self.feed.changes) * DENSE_FRACTION > max(1, n_steps)


#: the compiled kernel is kept when the fed values change at most at one step in this many
DENSE_FRACTION = 8


__all__ = ["DENSE_FRACTION", "FedColumn", "Feeder", "INTERPOLATIONS", "InputFeed", "SAMPLES", "feed_times",
           "interpolate", "read_table", "resolve_inputs", "table_path"]
