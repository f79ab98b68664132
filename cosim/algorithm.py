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
    sweeps) until the loop's inputs change by less than ``fixed_point_tolerance``
    (relative, see :func:`residual`); otherwise the loop runs with the ordinary one-step delay and a
    warning is logged (see :class:`cosim.execution.Execution`).

Buffers
    One float64 "value space" holds, contiguously, every fetched Real output,
    the extrapolated values of slow sources and every connected input. FMI
    get/set calls read and write it directly through ctypes pointers, and a
    transfer is one ``numpy.take`` per component.

Compiled kernel
    Single-rate Gauss–Seidel or Jacobi without iterated loops, over simulators
    that expose their FMI functions (:meth:`cosim.slave.Slave.c_functions`),
    can step whole blocks in C (:meth:`FixedStepAlgorithm.step_kernel`,
    :mod:`cosim.kernel`): the same FMI calls in the same order on the same
    value space, so the results are bit-identical to the Python loop.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Callable, Mapping, Sequence

import numpy as np

from . import kernel as _kernel
from .errors import CosimError
from .simulator import Simulator
from .spec import Experiment

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ComponentWiring:
    """Immutable wiring of one component (from the :class:`~cosim.system.ResolvedSystem`).

    Attributes
    ----------
    outputs, output_refs : tuple
        Outputs fetched after every step of this component, and their value references.
    inputs, input_refs : tuple
        Connected inputs (each driven by exactly one source) and their value references.
    output_kinds, input_kinds : tuple of str
        FMI access type of each output / input: ``"Real"``, ``"Integer"`` (also
        Enumeration) or ``"Boolean"``, Real ones first, then Integer, then Boolean
        (empty: all Real). Their values live in the float64 value space as exact
        numbers (Boolean 0.0 / 1.0).
    sources : tuple of (str, str)
        ``(component, output)`` driving each input, same length as ``inputs``.
    factor, offset : tuple of float
        ``input = factor * source + offset``.
    loop : int or None
        Index of the algebraic loop this component belongs to if that loop is
        iterated at every step, else ``None``.
    """

    name: str
    multiple: int = 1
    outputs: tuple[str, ...] = ()
    output_refs: tuple[int, ...] = ()
    inputs: tuple[str, ...] = ()
    input_refs: tuple[int, ...] = ()
    sources: tuple[tuple[str, str], ...] = ()
    factor: tuple[float, ...] = ()
    offset: tuple[float, ...] = ()
    loop: int | None = None
    output_kinds: tuple[str, ...] = ()
    input_kinds: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for names, kinds in ((self.outputs, self.output_kinds), (self.inputs, self.input_kinds)):
            if kinds and (len(kinds) != len(names) or list(kinds) != sorted(kinds, key=KINDS.index)):
                raise ValueError(f"{self.name}: port kinds {kinds} must name every port, Real, then Integer, "
                                 "then Boolean")

    def kind_counts(self, which: str) -> dict[str, int]:
        """``{"Real": n, "Integer": n, "Boolean": n}`` of the ``"inputs"`` or ``"outputs"``."""
        names, kinds = (self.inputs, self.input_kinds) if which == "inputs" else (self.outputs, self.output_kinds)
        kinds = kinds or ("Real",) * len(names)
        return {k: kinds.count(k) for k in KINDS}


#: the FMI access types the step loop moves, in the order they sit in a component's slices
KINDS = ("Real", "Integer", "Boolean")


def kind_groups(counts: Mapping[str, int], refs: Sequence[int]) -> list[tuple[str, slice, tuple[int, ...]]]:
    """``(kind, slice, refs)`` of each non-empty kind's contiguous run (see :data:`KINDS`)."""
    out, pos = [], 0
    for kind in KINDS:
        n = counts.get(kind, 0)
        if n:
            out.append((kind, slice(pos, pos + n), tuple(refs[pos:pos + n])))
        pos += n
    if pos != len(refs):
        raise ValueError(f"{len(refs)} value references but {pos} typed ports")
    return out


@dataclass
class _Runtime:
    """Mutable per-component state of one run: buffer slices, bound calls, connection coefficients."""

    wiring: ComponentWiring
    sim: Simulator
    out_slice: slice
    in_slice: slice
    ext_slice: slice | None = None
    src_idx: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.intp))
    factor: np.ndarray = field(default_factory=lambda: np.ones(0))
    offset: np.ndarray = field(default_factory=lambda: np.zeros(0))
    affine: bool = False
    last_n: int = 0
    prev_n: int = -1
    prev_out: np.ndarray | None = None
    n_real_out: int = 0
    transfer: Callable[[], None] = lambda: None
    fetch: Callable[[], None] = lambda: None
    step: Callable[[float, float], None] = lambda t, h: None
    #: the first member of a model exchange group: the members it transfers, steps and fetches
    members: tuple["_Runtime", ...] = ()
    #: a later member of such a group (its transfers, step and fetch are the first one's)
    follower: bool = False

    @property
    def name(self) -> str:
        return self.wiring.name

    @property
    def multiple(self) -> int:
        return self.wiring.multiple


class FixedStepAlgorithm:
    """Steps a set of initialized-together simulators on a fixed base grid.

    Parameters
    ----------
    wiring : sequence of ComponentWiring
        In scenario (Gauss–Seidel) order.
    simulators : mapping of str to Simulator
        One open simulator per component name (set up, not yet initialized).
    experiment : Experiment
        Grid (``start``, ``step``), ``algorithm``, ``extrapolation``,
        ``max_iterations``, ``fixed_point_tolerance``.
    n_steps : int
        Number of base steps (``(stop - start) / step``).
    groups : sequence of (names, propagate)
        Model exchange groups (:mod:`cosim.me`): the member names and the group's own
        transfer between its members (``None``: none). A group steps at its first member's
        turn, which transfers all members' inputs, integrates them and fetches their outputs.
    """

    def __init__(self, wiring: Sequence[ComponentWiring], simulators: Mapping[str, Simulator],
                 experiment: Experiment, n_steps: int,
                 groups: Sequence[tuple[Sequence[str], Callable[[], None] | None]] = ()) -> None:
        self._groups = tuple(groups)
        self.wiring = tuple(wiring)
        self.experiment = experiment
        self.n_steps = int(n_steps)
        self.start = float(experiment.start)
        self.step_size = float(experiment.step)
        self.jacobi = experiment.algorithm == "jacobi"
        self.linear = experiment.extrapolation == "linear"
        self._layout(simulators)
        self._loops = self._group_loops()
        self._bind()

    # -- layout -----------------------------------------------------------------------

    def _layout(self, simulators: Mapping[str, Simulator]) -> None:
        pos = 0
        out_index: dict[tuple[str, str], int] = {}
        runtimes = []
        for w in self.wiring:
            rt = _Runtime(w, simulators[w.name], slice(pos, pos + len(w.outputs)), slice(0, 0))
            for k, name in enumerate(w.outputs):
                out_index[(w.name, name)] = pos + k
            pos += len(w.outputs)
            runtimes.append(rt)
        ext_index: dict[tuple[str, str], int] = {}
        for rt in runtimes:
            if self.linear and rt.multiple > 1 and rt.wiring.outputs:
                rt.ext_slice = slice(pos, pos + len(rt.wiring.outputs))
                for k, name in enumerate(rt.wiring.outputs):
                    ext_index[(rt.name, name)] = pos + k
                pos += len(rt.wiring.outputs)
                rt.prev_out = np.zeros(len(rt.wiring.outputs))
                rt.n_real_out = rt.wiring.kind_counts("outputs")["Real"]
        for rt in runtimes:
            rt.in_slice = slice(pos, pos + len(rt.wiring.inputs))
            pos += len(rt.wiring.inputs)
        self.inputs_region = slice(min((rt.in_slice.start for rt in runtimes), default=pos), pos)
        self._space = np.zeros(max(pos, 1))
        self.out_index = out_index
        for rt in runtimes:
            w = rt.wiring
            if len(w.sources) != len(w.inputs):
                raise ValueError(f"{w.name}: {len(w.inputs)} inputs but {len(w.sources)} sources")
            try:
                rt.src_idx = np.array([ext_index.get(s, out_index[s]) for s in w.sources], dtype=np.intp)
            except KeyError as exc:
                raise ValueError(f"{w.name}: source {exc.args[0]} is not a fetched output") from None
            rt.factor = np.array(w.factor, dtype=np.float64).reshape(len(w.inputs))
            rt.offset = np.array(w.offset, dtype=np.float64).reshape(len(w.inputs))
            rt.affine = bool(np.any(rt.factor != 1.0) or np.any(rt.offset != 0.0))
        self._rt = runtimes

    @property
    def space(self) -> np.ndarray:
        """The value space (fetched outputs, held copies, inputs); read-only view."""
        view = self._space.view()
        view.flags.writeable = False
        return view

    def input_index(self, component: str, variable: str) -> int | None:
        """Position of a connected input in :attr:`space`, or ``None``."""
        for rt in self._rt:
            if rt.name == component and variable in rt.wiring.inputs:
                return rt.in_slice.start + rt.wiring.inputs.index(variable)
        return None

    def output_index(self, component: str, variable: str) -> int | None:
        """Position of a fetched output in :attr:`space`, or ``None``."""
        return self.out_index.get((component, variable))

    def time(self, n: int) -> float:
        """``t_n = start + n * step`` [s]."""
        return self.start + n * self.step_size

    # -- connection edits (events) -----------------------------------------------------

    def _locate_input(self, component: str, variable: str) -> tuple[_Runtime, int]:
        for rt in self._rt:
            if rt.name == component and variable in rt.wiring.inputs:
                return rt, rt.wiring.inputs.index(variable)
        raise KeyError(f"{component}.{variable}")

    def override_input(self, component: str, variable: str, value: float) -> None:
        """Replace a connected input's transferred value by a constant from now on."""
        rt, k = self._locate_input(component, variable)
        rt.factor[k] = 0.0
        rt.offset[k] = float(value)
        rt.affine = True

    def bias_input(self, component: str, variable: str, value: float) -> None:
        """Add ``value`` to a connected input's transferred value from now on."""
        rt, k = self._locate_input(component, variable)
        rt.offset[k] += float(value)
        rt.affine = True

    # -- bound calls ---------------------------------------------------------------------

    def _make_transfer(self, rt: _Runtime) -> Callable[[], None]:
        """Closure: gather sources, apply factor/offset, write the inputs (no-op without inputs)."""
        if not rt.wiring.inputs:
            return lambda: None
        space, src_idx = self._space, rt.src_idx
        take = space.take  # the bound method skips numpy's Python-level np.take wrapper
        view = space[rt.in_slice]
        write = _typed_calls(rt.sim, "writer", rt.wiring.kind_counts("inputs"), rt.wiring.input_refs, view)
        factor, offset = rt.factor, rt.offset
        multiply, add = np.multiply, np.add

        def transfer() -> None:
            take(src_idx, out=view)
            if rt.affine:
                multiply(view, factor, out=view)
                add(view, offset, out=view)
            write()

        return transfer

    def _bind(self) -> None:
        for rt in self._rt:
            rt.transfer = self._make_transfer(rt)
            rt.fetch = _typed_calls(rt.sim, "reader", rt.wiring.kind_counts("outputs"), rt.wiring.output_refs,
                                    self._space[rt.out_slice])
            rt.step = rt.sim.stepper()
        self._merge_groups()
        self._slow_linear = [rt for rt in self._rt if rt.multiple > 1 and rt.ext_slice is not None]
        self._single_rate = all(rt.multiple == 1 for rt in self._rt)
        self._units = [self._make_unit(rt) for rt in self._rt]

    def _merge_groups(self) -> None:
        """Each model exchange group's transfers and fetches become its first member's."""
        by_name = {rt.name: rt for rt in self._rt}
        space = self._space
        for names, propagate in self._groups:
            members = sorted((by_name[n] for n in names), key=self._rt.index)
            head = members[0]
            transfers = [m.transfer for m in members] + ([propagate] if propagate is not None else [])
            fetches = [m.fetch for m in members]
            held = [(m.ext_slice, m.out_slice) for m in members[1:] if m.ext_slice is not None]

            def transfer(transfers: list = transfers) -> None:
                for call in transfers:
                    call()

            def fetch(fetches: list = fetches, held: list = held) -> None:
                for call in fetches:
                    call()
                for ext, out in held:
                    space[ext] = space[out]

            head.transfer, head.fetch, head.members = transfer, fetch, tuple(members)
            for m in members[1:]:
                m.follower, m.transfer, m.fetch = True, _no_call, _no_call

    def _fetch_all(self, rt: _Runtime) -> None:
        """Fetch outputs and, for a linearly extrapolated source, refresh its held copy."""
        rt.fetch()
        if rt.ext_slice is not None:
            self._space[rt.ext_slice] = self._space[rt.out_slice]

    # -- initialization -------------------------------------------------------------------

    def initialize(self, after_exit: Callable[[str], None] | None = None) -> int:
        """Initialization mode: propagate outputs to inputs until a fixed point, then exit.

        The simulators must be set up (``setupExperiment``, start values) but not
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
        for rt in self._rt:
            rt.sim.enter_initialization_mode()
        for rt in self._rt:
            self._fetch_all(rt)
        sweeps = self._propagate("initialization mode")
        for rt in self._rt:
            rt.transfer()
            rt.sim.exit_initialization_mode()
            if after_exit is not None:
                after_exit(rt.name)
            self._fetch_all(rt)
        sweeps += self._propagate("after initialization mode")
        for rt in self._rt:
            rt.last_n, rt.prev_n = 0, -1
            if rt.prev_out is not None:
                rt.prev_out[:] = self._space[rt.out_slice]
        log.debug("initialized in %d sweep(s)", sweeps)
        return sweeps

    def _propagate(self, phase: str) -> int:
        """Gauss–Seidel sweeps of transfers until the inputs are unchanged (see :func:`residual`)."""
        inputs = self._space[self.inputs_region]
        if inputs.size == 0:
            return 0
        previous = inputs.copy()
        tol = self.experiment.fixed_point_tolerance
        limit = max(2, self.experiment.max_iterations)
        change = float("inf")
        for sweep in range(1, limit + 1):
            for rt in self._rt:
                rt.transfer()
                self._fetch_all(rt)
            if sweep > 1:
                change = residual(inputs, previous)
                if change <= tol:
                    return sweep
            previous[:] = inputs
        raise CosimError(
            f"initialization ({phase}) did not reach a fixed point after {limit} sweeps "
            f"(relative input change {change:.3g} > fixed_point_tolerance {tol:g}); check for an algebraic loop "
            "or raise experiment.max_iterations",
            function="initialize",
            time=self.start,
        )

    # -- stepping ------------------------------------------------------------------------

    def _active(self, rt: _Runtime, n: int) -> bool:
        m = rt.multiple
        return m == 1 or (n + 1) % m == 0 or n == self.n_steps - 1

    def _extrapolate(self, tau: int) -> None:
        """Write each slow linear source's value at grid index ``tau`` into its ext slice."""
        space = self._space
        for rt in self._slow_linear:
            if rt.prev_n < 0 or rt.last_n == tau:
                space[rt.ext_slice] = space[rt.out_slice]
            else:
                r = (tau - rt.last_n) / (rt.last_n - rt.prev_n)
                out = space[rt.out_slice]
                space[rt.ext_slice] = out + r * (out - rt.prev_out)
                if rt.n_real_out < len(rt.wiring.outputs):  # Integer and Boolean values are held
                    space[rt.ext_slice][rt.n_real_out:] = out[rt.n_real_out:]

    def _begin_slow_step(self, rt: _Runtime) -> None:
        if rt.prev_out is not None:
            rt.prev_out[:] = self._space[rt.out_slice]

    def step(self, n: int) -> None:
        """Advance every component due at base step ``n`` (from ``t_n`` to ``t_{n+1}``).

        Raises
        ------
        CosimError
            A read/write/step call failed (names component, function, status, time).
        """
        if self.jacobi:
            self._step_jacobi(n)
        elif self._single_rate and not self._loops:
            self._step_gs_single(n)
        else:
            self._step_gs(n)

    def _make_unit(self, rt: _Runtime) -> Callable[[float, float], None]:
        """Closure: transfer, step, fetch for one component (single-rate fast path)."""
        transfer, step, fetch = rt.transfer, rt.step, rt.fetch

        def unit(t: float, h: float) -> None:
            transfer()
            step(t, h)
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
        for rt in self._rt:
            if rt.follower or not self._active(rt, n):
                continue
            loop = rt.wiring.loop
            if loop is not None:
                if loop not in done_loops:
                    done_loops.add(loop)
                    self._step_loop(loop, n)
                continue
            t = self.start + rt.last_n * self.step_size
            h = (n + 1 - rt.last_n) * self.step_size
            rt.transfer()
            for m in rt.members or (rt,):
                self._begin_slow_step(m)
            rt.step(t, h)
            self._fetch_all(rt)
            for m in rt.members or (rt,):
                m.prev_n, m.last_n = m.last_n, n + 1

    def _step_jacobi(self, n: int) -> None:
        if self._slow_linear:
            self._extrapolate(n)
        # Inputs are sampled at the start of each component's own step (t_{last_n}),
        # as libcosim does; for single-rate components that is simply t_n.
        for rt in self._rt:
            if rt.last_n == n:
                rt.transfer()
        active = [rt for rt in self._rt if self._active(rt, n)]
        for rt in active:
            t = self.start + rt.last_n * self.step_size
            h = (n + 1 - rt.last_n) * self.step_size
            self._begin_slow_step(rt)
            rt.step(t, h)
        for rt in active:
            self._fetch_all(rt)
            rt.prev_n, rt.last_n = rt.last_n, n + 1

    # -- compiled kernel -----------------------------------------------------------------

    def step_kernel(self, record_index: np.ndarray, decimation: int, **options) -> "_kernel.StepKernel":
        """A compiled loop over this algorithm's components (see :mod:`cosim.kernel`).

        Parameters
        ----------
        record_index : ndarray (n_columns,) int
            Positions in :attr:`space` of the recorded columns (``-1 - j``: the
            ``j``-th value of the ``reads`` option).
        decimation : int
            Record after every step ``n`` with ``(n + 1) % decimation == 0``.
        **options
            ``stop_flag``, ``timing``, ``reads``, ``block``, ``hold_gil`` of
            :class:`cosim.kernel.StepKernel`.

        Raises
        ------
        KernelUnavailable
            Multi-rate, iterated loops, a simulator without C functions, or no compiler.
        """
        if not self._single_rate:
            raise _kernel.KernelUnavailable("multi-rate components (step_multiple > 1)")
        if self._loops:
            raise _kernel.KernelUnavailable("algebraic loops iterated at every step")
        units = []
        for rt in self._rt:
            functions = getattr(rt.sim, "c_functions", lambda: None)()
            if functions is None:
                why = getattr(rt.sim, "kernel_reason", None) or "is not an FMU slave with C functions"
                raise _kernel.KernelUnavailable(f"{rt.name} {why}")
            units.append(_kernel.KernelUnit(
                name=rt.name, functions=functions, input_refs=rt.wiring.input_refs,
                output_refs=rt.wiring.output_refs, src_idx=rt.src_idx, factor=rt.factor, offset=rt.offset,
                in_values=self._space[rt.in_slice], out_values=self._space[rt.out_slice],
                affine=lambda rt=rt: rt.affine,
                input_kinds=rt.wiring.kind_counts("inputs"), output_kinds=rt.wiring.kind_counts("outputs"),
            ))
        lib = _kernel.library()
        if lib is None:
            raise _kernel.KernelUnavailable("the kernel could not be compiled (see the log)")
        return _kernel.StepKernel(lib, units, self._program(), self._space, self.start, self.step_size,
                                  record_index, decimation, **options)

    def _program(self) -> list[tuple[int, int]]:
        """One base step as kernel operations, in the order :meth:`step` makes the calls."""
        k = _kernel
        # no call for a component without inputs (outputs), as the Python closures
        sets = [[(k.SET, i)] if rt.wiring.inputs else [] for i, rt in enumerate(self._rt)]
        steps = [[(k.STEP, i)] for i in range(len(self._rt))]
        gets = [[(k.GET, i)] if rt.wiring.outputs else [] for i, rt in enumerate(self._rt)]
        if self.jacobi:
            return [op for group in (sets, steps, gets) for ops in group for op in ops]
        return [op for unit in zip(sets, steps, gets) for ops in unit for op in ops]

    def step_block(self, kernel: "_kernel.StepKernel", n0: int, n1: int, emit: "_kernel.Emit") -> int:
        """Steps ``n0`` .. ``n1 - 1`` with ``kernel``; returns the next step (see :meth:`StepKernel.run`)."""
        n = kernel.run(n0, n1, emit)
        for rt in self._rt:  # the Python path's bookkeeping, as if it had made these steps
            rt.prev_n, rt.last_n = n - 1, n
        return n

    # -- algebraic loops -----------------------------------------------------------------

    def _group_loops(self) -> dict[int, list[_Runtime]]:
        groups: dict[int, list[_Runtime]] = {}
        for rt in self._rt:
            if rt.wiring.loop is not None:
                groups.setdefault(rt.wiring.loop, []).append(rt)
        for members in groups.values():
            if len({rt.multiple for rt in members}) > 1:
                names = ", ".join(rt.name for rt in members)
                raise ValueError(f"components of one algebraic loop ({names}) need the same step_multiple")
        return groups

    def _step_loop(self, loop: int, n: int) -> None:
        """Gauss–Seidel sweeps over one loop's components, rolling back between sweeps."""
        comps = self._loops[loop]
        views = [self._space[rt.in_slice] for rt in comps]
        previous = np.concatenate(views)
        current = previous.copy()
        states = [rt.sim.get_state() for rt in comps]
        last = [(rt.last_n, rt.prev_n) for rt in comps]
        tol = self.experiment.fixed_point_tolerance
        change = float("inf")
        for rt in comps:
            self._begin_slow_step(rt)
        try:
            for sweep in range(1, max(2, self.experiment.max_iterations) + 1):
                for rt in comps:
                    t = self.start + rt.last_n * self.step_size
                    h = (n + 1 - rt.last_n) * self.step_size
                    rt.transfer()
                    rt.sim.do_step(t, h, no_set_prior=False)
                    self._fetch_all(rt)
                np.concatenate(views, out=current)
                if sweep > 1:
                    change = residual(current, previous)
                    if change <= tol:
                        for rt in comps:
                            rt.prev_n, rt.last_n = rt.last_n, n + 1
                        return
                previous[:] = current
                for rt, s, (ln, pn) in zip(comps, states, last):
                    rt.sim.set_state(s)
                    rt.last_n, rt.prev_n = ln, pn
            names = ", ".join(rt.name for rt in comps)
            raise CosimError(
                f"fixed-point iteration of the loop through {names} did not converge in "
                f"{self.experiment.max_iterations} sweeps (relative input change {change:.3g} > "
                f"fixed_point_tolerance {tol:g})",
                function="doStep",
                time=self.time(n),
            )
        finally:
            for rt, s in zip(comps, states):
                if rt.sim.healthy:
                    rt.sim.free_state(s)


def _typed_calls(sim: Simulator, role: str, counts: Mapping[str, int], refs: Sequence[int],
                 view: np.ndarray) -> Callable[[], None]:
    """One closure making the ``reader``/``writer`` call of each kind over its part of ``view``.

    All Real (the common case): the simulator's ``real_reader``/``real_writer`` itself.
    """
    groups = kind_groups(counts, refs)
    if len(groups) <= 1 and counts.get("Real", 0) == len(refs):
        return getattr(sim, f"real_{role}")(refs, view)
    typed = getattr(sim, f"value_{role}", None)
    if typed is None:
        raise ValueError(f"{sim.name}: the simulator moves only Real values (no value_{role})")
    calls = [typed(kind, group_refs, view[part]) for kind, part, group_refs in groups]

    def call() -> None:
        for c in calls:
            c()

    return call


def _no_call() -> None:
    return None


def residual(a: np.ndarray, b: np.ndarray) -> float:
    """Largest relative change ``max |a - b| / (1 + |a|)`` between two sweeps' inputs."""
    if a.size == 0:
        return 0.0
    return float(np.max(np.abs(a - b) / (1.0 + np.abs(a))))
