"""Fixed-step Gauss–Seidel and Jacobi master algorithms (multi-rate, fixed-point).

Time grid
    Base step ``n`` goes from ``t_n`` to ``t_{n+1}`` with ``t_n = start + n*step``
    (never accumulated). A component with ``step_multiple = M`` steps at base
    steps ``n`` with ``(n + 1) % M == 0`` (end aligned: its communication
    points are ``t_0, t_M, t_2M, ...``) and once more at the last base step if
    ``M`` does not divide the number of steps, with a shortened final step.

Gauss–Seidel
    Components step in scenario order. Right before a component steps, each of
    its connected inputs receives the *current* value of its source output, so
    a component placed after its sources sees their values at ``t_{n+1}``: our
    FMUs' contract (inputs set before ``doStep(t, h)`` are the loads at
    ``t + h``). A source placed later (feedback) is seen with a one-step delay.

Jacobi
    Every component receives its inputs at the start of its own step (the
    values at ``t_n`` for a single-rate component, at the start of its macro
    step for a slow one, as in libcosim), then all due components step, then
    their outputs are fetched: every coupling has a one-step delay and the
    components could run in parallel.

Multi-rate
    A reader between a slow source's communication points sees the source's
    last value (``extrapolation = "hold"``) or the straight line through its
    last two communication points evaluated at the transfer time (``"linear"``;
    ``t_{n+1}`` for Gauss–Seidel, ``t_n`` for Jacobi). Recorded values of a
    slow component are its outputs at its latest communication point.

Algebraic loops (``fixed_point``)
    Initialization always iterates transfers until the inputs stop changing.
    During stepping, a loop whose components all support
    ``canGetAndSetFMUstate`` is iterated every base step (Gauss–Seidel
    sweeps over the loop's components, restoring their saved states between
    sweeps) until the loop's inputs change by less than ``tolerance``
    (relative); otherwise the loop runs with the ordinary one-step delay and a
    warning is logged (see :class:`cosim.execution.Execution`).

Buffers
    One float64 "value space" holds, contiguously, every fetched Real output,
    the extrapolated values of slow sources and every connected input. FMI
    get/set calls read and write it directly through ctypes pointers, and a
    transfer is one ``numpy.take`` per component.
"""

from __future__ import annotations

import ctypes
import logging
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .errors import CosimError
from .slave import Slave, real_array
from .spec import Experiment

log = logging.getLogger(__name__)

_DOUBLE_P = ctypes.POINTER(ctypes.c_double)


@dataclass
class ComponentPorts:
    """Wiring of one component, resolved by the execution.

    Attributes
    ----------
    outputs : list of str
        Real outputs fetched after every step of this component.
    inputs : list of str
        Connected Real inputs, each driven by exactly one source.
    sources : list of (str, str)
        ``(component, output)`` driving each input, same length as ``inputs``.
    factor, offset : ndarray, shape (len(inputs),)
        ``input = factor * source + offset``.
    loop : int or None
        Index of the algebraic loop this component belongs to if that loop is
        iterated at every step, else ``None``.
    """

    name: str
    slave: Slave
    multiple: int = 1
    outputs: list[str] = field(default_factory=list)
    inputs: list[str] = field(default_factory=list)
    sources: list[tuple[str, str]] = field(default_factory=list)
    factor: np.ndarray = field(default_factory=lambda: np.ones(0))
    offset: np.ndarray = field(default_factory=lambda: np.zeros(0))
    loop: int | None = None

    # filled in by FixedStepAlgorithm
    out_slice: slice = field(default_factory=lambda: slice(0, 0))
    ext_slice: slice | None = None
    in_slice: slice = field(default_factory=lambda: slice(0, 0))
    src_idx: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.intp))
    affine: bool = False
    last_n: int = 0
    prev_n: int = -1
    prev_out: np.ndarray | None = None


class FixedStepAlgorithm:
    """Steps a set of initialized-together slaves on a fixed base grid.

    Parameters
    ----------
    components : sequence of ComponentPorts
        In scenario (Gauss–Seidel) order; their slaves must be open.
    experiment : Experiment
        Grid (``start``, ``step``), ``algorithm``, ``extrapolation``,
        ``max_iterations``, ``tolerance``.
    n_steps : int
        Number of base steps (``(stop - start) / step``).
    """

    def __init__(self, components: Sequence[ComponentPorts], experiment: Experiment, n_steps: int) -> None:
        self.components = list(components)
        self.experiment = experiment
        self.n_steps = int(n_steps)
        self.start = float(experiment.start)
        self.step_size = float(experiment.step)
        self.jacobi = experiment.algorithm == "jacobi"
        self.linear = experiment.extrapolation == "linear"
        self._layout()
        self._loops = self._group_loops()

    # -- layout -----------------------------------------------------------------------

    def _layout(self) -> None:
        comps = self.components
        pos = 0
        out_index: dict[tuple[str, str], int] = {}
        for c in comps:
            c.out_slice = slice(pos, pos + len(c.outputs))
            for k, name in enumerate(c.outputs):
                out_index[(c.name, name)] = pos + k
            pos += len(c.outputs)
        self.n_outputs = pos
        ext_index: dict[tuple[str, str], int] = {}
        for c in comps:
            if self.linear and c.multiple > 1 and c.outputs:
                c.ext_slice = slice(pos, pos + len(c.outputs))
                for k, name in enumerate(c.outputs):
                    ext_index[(c.name, name)] = pos + k
                pos += len(c.outputs)
                c.prev_out = np.zeros(len(c.outputs))
        for c in comps:
            c.in_slice = slice(pos, pos + len(c.inputs))
            pos += len(c.inputs)
        self.inputs_region = slice(min((c.in_slice.start for c in comps), default=pos), pos)
        self._space_c = real_array(pos)
        self.space = np.frombuffer(self._space_c, dtype=np.float64, count=max(pos, 1))
        self.out_index = out_index
        self._base = ctypes.addressof(self._space_c)
        for c in comps:
            if len(c.sources) != len(c.inputs):
                raise ValueError(f"{c.name}: {len(c.inputs)} inputs but {len(c.sources)} sources")
            try:
                c.src_idx = np.array(
                    [ext_index.get(s, out_index[s]) for s in c.sources], dtype=np.intp
                )
            except KeyError as exc:
                raise ValueError(f"{c.name}: source {exc.args[0]} is not a fetched output") from None
            c.factor = np.asarray(c.factor, dtype=np.float64).copy()
            c.offset = np.asarray(c.offset, dtype=np.float64).copy()
            c.affine = bool(np.any(c.factor != 1.0) or np.any(c.offset != 0.0))
            c.last_n, c.prev_n = 0, -1

    def _ptr(self, sl: slice) -> ctypes._Pointer:
        return ctypes.cast(self._base + 8 * sl.start, _DOUBLE_P)

    def input_index(self, component: str, variable: str) -> int | None:
        """Position of a connected input in :attr:`space`, or ``None``."""
        for c in self.components:
            if c.name == component and variable in c.inputs:
                return c.in_slice.start + c.inputs.index(variable)
        return None

    def output_index(self, component: str, variable: str) -> int | None:
        """Position of a fetched output in :attr:`space`, or ``None``."""
        return self.out_index.get((component, variable))

    def time(self, n: int) -> float:
        """``t_n = start + n * step`` [s]."""
        return self.start + n * self.step_size

    # -- connection edits (events) -----------------------------------------------------

    def _locate_input(self, component: str, variable: str) -> tuple[ComponentPorts, int]:
        for c in self.components:
            if c.name == component and variable in c.inputs:
                return c, c.inputs.index(variable)
        raise KeyError(f"{component}.{variable}")

    def override_input(self, component: str, variable: str, value: float) -> None:
        """Replace a connected input's transferred value by a constant from now on."""
        c, k = self._locate_input(component, variable)
        c.factor[k] = 0.0
        c.offset[k] = float(value)
        c.affine = True

    def bias_input(self, component: str, variable: str, value: float) -> None:
        """Add ``value`` to a connected input's transferred value from now on."""
        c, k = self._locate_input(component, variable)
        c.offset[k] += float(value)
        c.affine = True

    # -- steppers ------------------------------------------------------------------------

    def _make_transfer(self, c: ComponentPorts):
        """Closure: gather sources, apply factor/offset, ``fmi2SetReal`` (no-op without inputs)."""
        n_in = len(c.inputs)
        if n_in == 0:
            return lambda: None
        space, src_idx = self.space, c.src_idx
        take = space.take  # the bound method skips numpy's Python-level np.take wrapper
        view = space[c.in_slice]
        refs = c.slave.real_refs(c.inputs)
        ptr = self._ptr(c.in_slice)
        slave = c.slave
        set_real = slave._set_real
        handle = slave._component
        factor, offset = c.factor, c.offset
        multiply, add = np.multiply, np.add

        def transfer() -> None:
            take(src_idx, out=view)
            if c.affine:
                multiply(view, factor, out=view)
                add(view, offset, out=view)
            status = set_real(handle, refs, n_in, ptr)
            if status:
                slave.check("setReal", status)

        return transfer

    def _make_fetch(self, c: ComponentPorts):
        """Closure: ``fmi2GetReal`` of the component's outputs into the value space."""
        n_out = len(c.outputs)
        if n_out == 0:
            return lambda: None
        refs = c.slave.real_refs(c.outputs)
        ptr = self._ptr(c.out_slice)
        slave = c.slave
        get_real = slave._get_real
        handle = slave._component

        def fetch() -> None:
            status = get_real(handle, refs, n_out, ptr)
            if status:
                slave.check("getReal", status)

        return fetch

    def _prepare(self) -> None:
        self._transfer = [self._make_transfer(c) for c in self.components]
        self._fetch = [self._make_fetch(c) for c in self.components]
        self._slow = [i for i, c in enumerate(self.components) if c.multiple > 1]
        self._slow_linear = [i for i in self._slow if self.components[i].ext_slice is not None]
        self._single_rate = not self._slow
        self._units = [self._make_unit(i) for i in range(len(self.components))]

    def _fetch_all(self, i: int) -> None:
        """Fetch outputs and, for a linearly extrapolated source, refresh its held copy."""
        self._fetch[i]()
        c = self.components[i]
        if c.ext_slice is not None:
            self.space[c.ext_slice] = self.space[c.out_slice]

    # -- initialization -------------------------------------------------------------------

    def initialize(self) -> int:
        """Initialization mode: propagate outputs to inputs until a fixed point, then exit.

        The slaves must be set up (``setupExperiment``, start values) but not
        yet in initialization mode. Sweeps (transfer + fetch for every
        component, in scenario order) repeat until the inputs stop changing;
        the components then leave initialization mode in scenario order, each
        with inputs from the already exited upstream components (some FMUs
        compute outputs only on leaving), and the sweeps repeat once more, so
        the first step starts from consistent values. Returns the total
        number of sweeps.

        Raises
        ------
        CosimError
            When the inputs still change after ``max_iterations`` sweeps.
        """
        self._prepare()
        comps = self.components
        for c in comps:
            c.slave.enter_initialization_mode()
        for i in range(len(comps)):
            self._fetch_all(i)
        sweeps = self._propagate("initialization mode")
        for i, c in enumerate(comps):
            self._transfer[i]()
            c.slave.exit_initialization_mode()
            self._fetch_all(i)
        sweeps += self._propagate("after initialization mode")
        for c in comps:
            c.last_n, c.prev_n = 0, -1
            if c.prev_out is not None:
                c.prev_out[:] = self.space[c.out_slice]
        log.debug("initialized in %d sweep(s)", sweeps)
        return sweeps

    def _propagate(self, phase: str) -> int:
        """Gauss–Seidel sweeps of transfers until the inputs are unchanged (relative ``tolerance``)."""
        inputs = self.space[self.inputs_region]
        if inputs.size == 0:
            return 0
        previous = inputs.copy()
        tol = self.experiment.tolerance
        limit = max(2, self.experiment.max_iterations)
        for sweep in range(1, limit + 1):
            for i in range(len(self.components)):
                self._transfer[i]()
                self._fetch_all(i)
            if sweep > 1 and _close(inputs, previous, tol):
                return sweep
            previous[:] = inputs
        worst = float(np.max(np.abs(inputs - previous)))
        raise CosimError(
            f"initialization ({phase}) did not reach a fixed point after {limit} sweeps "
            f"(largest input change {worst:.3g}); check for an algebraic loop",
            function="initialize",
            time=self.start,
        )

    # -- stepping ------------------------------------------------------------------------

    def _active(self, c: ComponentPorts, n: int) -> bool:
        m = c.multiple
        return m == 1 or (n + 1) % m == 0 or n == self.n_steps - 1

    def _extrapolate(self, tau: int) -> None:
        """Write each slow linear source's value at grid index ``tau`` into its ext slice."""
        space = self.space
        for i in self._slow_linear:
            c = self.components[i]
            if c.prev_n < 0 or c.last_n == tau:
                space[c.ext_slice] = space[c.out_slice]
            else:
                r = (tau - c.last_n) / (c.last_n - c.prev_n)
                out = space[c.out_slice]
                space[c.ext_slice] = out + r * (out - c.prev_out)

    def _begin_slow_step(self, c: ComponentPorts) -> None:
        if c.prev_out is not None:
            c.prev_out[:] = self.space[c.out_slice]

    def step(self, n: int) -> None:
        """Advance every component due at base step ``n`` (from ``t_n`` to ``t_{n+1}``).

        Raises
        ------
        FMUError
            A get/set/doStep call failed (names component, function, status, time).
        """
        if self.jacobi:
            self._step_jacobi(n)
        elif self._single_rate and not self._loops:
            self._step_gs_single(n)
        else:
            self._step_gs(n)

    def _make_unit(self, i: int):
        """Closure: transfer, ``fmi2DoStep``, fetch for component ``i`` (single-rate fast path)."""
        transfer, fetch = self._transfer[i], self._fetch[i]
        slave = self.components[i].slave
        do_step, handle = slave._do_step, slave._component

        def unit(t: float, h: float) -> None:
            transfer()
            status = do_step(handle, t, h, 1)
            if status:
                slave.check("doStep", status, t)
            slave.time = t + h
            fetch()

        return unit

    def _step_gs_single(self, n: int) -> None:
        t = self.start + n * self.step_size
        h = self.step_size
        for unit in self._units:
            unit(t, h)
        # last_n/prev_n are only needed (and only kept) on the multi-rate/loop path

    def _step_gs(self, n: int) -> None:
        if self._slow_linear:
            self._extrapolate(n + 1)
        done_loops: set[int] = set()
        for i, c in enumerate(self.components):
            if not self._active(c, n):
                continue
            if c.loop is not None:
                if c.loop not in done_loops:
                    done_loops.add(c.loop)
                    self._step_loop(c.loop, n)
                continue
            self._advance(i, c, n, transfer=True)

    def _advance(self, i: int, c: ComponentPorts, n: int, transfer: bool) -> None:
        t = self.start + c.last_n * self.step_size
        h = (n + 1 - c.last_n) * self.step_size
        if transfer:
            self._transfer[i]()
        self._begin_slow_step(c)
        c.slave.do_step(t, h)
        self._fetch_all(i)
        c.prev_n, c.last_n = c.last_n, n + 1

    def _step_jacobi(self, n: int) -> None:
        if self._slow_linear:
            self._extrapolate(n)
        # Inputs are sampled at the start of each component's own step (t_{last_n}),
        # as libcosim does; for single-rate components that is simply t_n.
        for i, c in enumerate(self.components):
            if c.last_n == n:
                self._transfer[i]()
        active = [i for i, c in enumerate(self.components) if self._active(c, n)]
        for i in active:
            c = self.components[i]
            t = self.start + c.last_n * self.step_size
            h = (n + 1 - c.last_n) * self.step_size
            self._begin_slow_step(c)
            c.slave.do_step(t, h)
        for i in active:
            c = self.components[i]
            self._fetch_all(i)
            c.prev_n, c.last_n = c.last_n, n + 1

    # -- algebraic loops -----------------------------------------------------------------

    def _group_loops(self) -> dict[int, list[int]]:
        groups: dict[int, list[int]] = {}
        for i, c in enumerate(self.components):
            if c.loop is not None:
                groups.setdefault(c.loop, []).append(i)
        for members in groups.values():
            multiples = {self.components[i].multiple for i in members}
            if len(multiples) > 1:
                names = ", ".join(self.components[i].name for i in members)
                raise ValueError(f"components of one algebraic loop ({names}) need the same step_multiple")
        return groups

    def _step_loop(self, loop: int, n: int) -> None:
        """Gauss–Seidel sweeps over one loop's components, rolling back between sweeps."""
        members = self._loops[loop]
        comps = [self.components[i] for i in members]
        views = [self.space[c.in_slice] for c in comps]
        previous = np.concatenate(views)
        current = previous.copy()
        states = [c.slave.get_state() for c in comps]
        last = [(c.last_n, c.prev_n) for c in comps]
        tol = self.experiment.tolerance
        for c in comps:
            self._begin_slow_step(c)
        try:
            for sweep in range(1, max(2, self.experiment.max_iterations) + 1):
                for i, c in zip(members, comps):
                    t = self.start + c.last_n * self.step_size
                    h = (n + 1 - c.last_n) * self.step_size
                    self._transfer[i]()
                    status = c.slave._do_step(c.slave._component, t, h, 0)
                    if status:
                        c.slave.check("doStep", status, t)
                    c.slave.time = t + h
                    self._fetch_all(i)
                np.concatenate(views, out=current)
                if sweep > 1 and _close(current, previous, tol):
                    for c in comps:
                        c.prev_n, c.last_n = c.last_n, n + 1
                    return
                previous[:] = current
                for c, s, (ln, pn) in zip(comps, states, last):
                    c.slave.set_state(s)
                    c.last_n, c.prev_n = ln, pn
            names = ", ".join(c.name for c in comps)
            raise CosimError(
                f"fixed-point iteration of the loop through {names} did not converge in "
                f"{self.experiment.max_iterations} sweeps",
                function="doStep",
                time=self.time(n),
            )
        finally:
            for c, s in zip(comps, states):
                if c.slave.phase not in ("error", "fatal"):
                    c.slave.free_state(s)


def _close(a: np.ndarray, b: np.ndarray, tol: float) -> bool:
    """``|a - b| <= tol * (1 + |a|)`` elementwise (relative with an absolute floor)."""
    return bool(np.all(np.abs(a - b) <= tol * (1.0 + np.abs(a))))
