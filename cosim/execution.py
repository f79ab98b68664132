"""An execution: one resolved system's simulators, algorithm, event manipulator and observers.

Typical use::

    system = resolve_system(load_scenario("s.toml"))
    with Execution(system) as ex:
        frame = ex.run(progress=callback)

``Execution`` takes only a :class:`~cosim.system.ResolvedSystem` (every check
is done when that is built); entering the context extracts and instantiates
the FMUs; :meth:`Execution.run` initializes and steps; leaving the context
terminates and frees every instance and deletes the extraction folders, also
after an error.

Failures
    A ``doStep`` (or any FMI call) returning discard/error/fatal raises
    :class:`~cosim.errors.FMUError` naming component, function, status and
    time; the rows recorded until then stay in every observer
    (:attr:`Execution.time_series`, the CSV file) and are attached to the
    exception as ``results``.

Interrupts
    While :meth:`Execution.run` runs in the main thread, Ctrl-C (SIGINT) only
    sets a flag: an FMU call in progress (a Python FMU runs in this very
    interpreter) completes, the run stops after the current step and
    :class:`Interrupted` (a ``KeyboardInterrupt``) is raised with the rows so
    far. A second Ctrl-C interrupts at once. (With the compiled kernel and FMUs
    that never run Python, the flag is seen at the end of the block in progress,
    at most :data:`cosim.kernel.BLOCK_STEPS` steps later, unless something sets its
    C mirror :attr:`StopFlag.c_flag` sooner: a supervised child's watchdog does,
    see :mod:`elevator_cosim.supervise`.) :meth:`StopFlag.holding` makes a second
    Ctrl-C wait for the end of a block of code that must complete.

An FMU ends the run
    FMI 2.0 ``fmi2DoStep`` returning ``fmi2Discard`` with
    ``fmi2GetBooleanStatus(fmi2Terminated)`` true (:class:`~cosim.errors.SimulationEnded`)
    ends the run normally at that step's start; FMI 3.0 ``terminateSimulation``
    after that step (its results recorded), as FMPy does. A warning names the
    component and time, and :attr:`Execution.ended_by` holds them.

Compiled kernel
    When it applies (single-rate Gauss–Seidel or Jacobi without iterated loops,
    every simulator an FMU slave), the steps run in blocks through
    :mod:`cosim.kernel`, with results bit-identical to the Python loop. Blocks
    end before every event step, at every progress report and after
    :data:`cosim.kernel.BLOCK_STEPS` steps; observers get each block's rows
    (``record_block``, see :mod:`cosim.observers`) before any error is raised.
    ``Execution(..., kernel=False)`` or ``ELEVCOSIM_KERNEL=0`` keep the Python
    loop; :attr:`Execution.kernel_used` tells which one ran.

Time limit
    With ``system.limits.max_seconds`` set, a :class:`TimeBudget` projects the
    wall time from the measured cost of the steps made so far (after 8, 16, 32...
    steps, then every 1 % of the run) and raises :class:`TimeLimitExceeded`
    (a :class:`~cosim.errors.CosimError`, with the rows so far) as soon as the
    projection exceeds the limit.

Events
    :class:`EventManipulator` applies each compiled event before the
    transfers of its base step ``k``, so it affects the step from ``t_k`` to
    ``t_{k+1}`` (with our FMUs' contract: the inputs at ``t_{k+1}`` on). On a
    connected input (Real, Integer or Boolean), ``set`` replaces the connection's value by the
    constant and ``bias`` adds to the connection's offset, both for the rest of
    the run. On anything else (a parameter, an unconnected input) the value is
    set on the simulator; ``bias`` adds to its current value.
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
import os
import signal
import threading
import time
from types import TracebackType
from typing import TYPE_CHECKING, Any, Callable, Iterator, Sequence

import numpy as np

from . import blackbox as _blackbox
from . import kernel as _kernel
from .algorithm import KINDS, ComponentWiring, FixedStepAlgorithm
from .errors import CosimError, SimulationEnded
from .inputs import Feeder
from .observers import LastValueObserver, Observer, Rows, TimeSeriesObserver, record_rows
from .simulator import Simulator
from .slave import Slave, reclaim_logger
from .spec import VariableRef
from .system import CompiledEvent, ResolvedComponent, ResolvedSystem

if TYPE_CHECKING:  # imported by the results' DataFrame (a supervised child asks for Rows instead)
    import pandas as pd

log = logging.getLogger(__name__)

Progress = Callable[[int, int], None]
#: ``factory(component, logging_on) -> Simulator``; default opens a :class:`~cosim.slave.Slave`
SimulatorFactory = Callable[[ResolvedComponent, bool], Simulator]


class Interrupted(KeyboardInterrupt):
    """Ctrl-C (or SIGTERM) stopped a run cleanly after a completed step; ``results`` holds the rows so far.

    ``signum`` is the signal that asked for the stop (``signal.SIGINT`` or ``signal.SIGTERM``).
    """

    def __init__(self, time: float | None = None, signum: int = signal.SIGINT) -> None:
        what = "terminated" if signum == signal.SIGTERM else "interrupted"
        super().__init__(f"{what} at t={time:.6g} s" if time is not None else what)
        self.time = time
        self.signum = signum
        self.results: Any = None

    def __reduce__(self) -> tuple:  # pickled by a supervised process for its parent
        return (type(self), (self.time, self.signum), self.__dict__)


def interrupt_signal(exc: BaseException) -> int:
    """The signal behind a ``KeyboardInterrupt`` (``SIGINT`` unless it is an :class:`Interrupted` by SIGTERM)."""
    return getattr(exc, "signum", signal.SIGINT)


class TimeLimitExceeded(CosimError):
    """The measured cost of the first steps projects the run past its time limit.

    Raised (with ``results``, the rows so far) as soon as the projection exceeds
    :attr:`cosim.system.Limits.max_seconds`; ``projected`` is the projected wall time [s].
    """

    def __init__(self, projected: float, limit: float, steps: int, per_step: float, time: float) -> None:
        from .system import duration_text

        self.projected, self.limit = projected, limit
        self._args = (projected, limit, steps, per_step, time)
        cost = f"{per_step * 1e3:.3g} ms" if per_step >= 1e-3 else f"{per_step * 1e6:.3g} us"
        super().__init__(f"the run would take about {duration_text(projected)}, more than the time limit of "
                         f"{duration_text(limit)} (measured {cost} per step over {steps} steps); "
                         "stopped early", time=time)

    def __reduce__(self) -> tuple:  # pickled by a supervised process for its parent
        return (type(self), self._args, self.__dict__)


class TimeBudget:
    """Projects a run's wall time from its measured steps and stops it when over the limit.

    :meth:`check` is called after step ``m`` whenever ``m`` reaches :attr:`next_check`:
    after 8, 16, 32... steps, then every 1 % of the run. The projection is the time
    since the simulators were opened plus the remaining steps at the cost per step
    measured so far; it is first judged once :data:`MIN_MEASURED` seconds (or 2 %
    of the limit, if less) of stepping have been measured, and at any time once the
    elapsed time alone exceeds the limit.

    Parameters
    ----------
    limit : float
        Wall-time limit [s].
    n_steps : int
        Base steps of the run.
    opened : float
        ``time.perf_counter()`` when the run's simulators were opened.
    """

    MIN_MEASURED = 0.2

    def __init__(self, limit: float, n_steps: int, opened: float) -> None:
        self.limit, self.n_steps, self.opened = float(limit), int(n_steps), opened
        self.started = time.perf_counter()  # stepping starts (initialization done)
        self.next_check = min(8, self.n_steps)

    def check(self, m: int, t: float) -> None:
        """Judge after ``m`` completed steps (simulation time ``t``); raises :class:`TimeLimitExceeded`."""
        now = time.perf_counter()
        elapsed, stepping = now - self.opened, now - self.started
        per_step = stepping / max(1, m)
        projected = elapsed + per_step * (self.n_steps - m)
        measured = stepping >= min(self.MIN_MEASURED, 0.02 * self.limit)
        if (measured and projected > self.limit) or elapsed > self.limit:
            raise TimeLimitExceeded(max(projected, elapsed), self.limit, m, per_step, t)
        self.next_check = min(self.n_steps, m + min(max(8, m), max(8, self.n_steps // 100)))


def grid_steps(start: float, stop: float, step: float, what: str = "stop - start") -> int:
    """Number of base steps ``(stop - start) / step``, which must be an integer.

    Raises
    ------
    ValueError
        Non-positive step, stop before start, or a span that is not a multiple of step.
    """
    if not step > 0:
        raise ValueError(f"experiment.step must be > 0, got {step}")
    span = stop - start
    if span < 0:
        raise ValueError(f"experiment.stop ({stop}) is before experiment.start ({start})")
    n = round(span / step)
    if abs(n * step - span) > 1e-9 * max(1.0, abs(span)):
        raise ValueError(f"{what} = {span} s is not an integer multiple of experiment.step = {step} s")
    return int(n)


def wiring_of(system: ResolvedSystem) -> tuple[ComponentWiring, ...]:
    """The algorithm's immutable wiring: fetched outputs, connected inputs, coefficients.

    Fetched are the outputs that drive a connection (Real, Integer, Enumeration,
    Boolean) and the recorded Real outputs (other recorded variables are read on
    recording steps only); each component's outputs and inputs are ordered Real,
    then Integer, then Boolean (:data:`cosim.algorithm.KINDS`), each in
    modelDescription / connection order.
    """
    recorded = {(v.component, v.variable) for v in system.columns}
    internal = system.me_internal  # evaluated in an ME group's right-hand side, not transferred
    connections = [k for k in system.connections if k not in internal]
    sources = {(k.source.component, k.source.variable) for k in connections}
    out = []
    for comp in system.components:
        variables = comp.variables
        outputs = _by_kind([o for o in comp.description.outputs if (comp.name, o.name) in sources or (
            o.kind == "Real" and (comp.name, o.name) in recorded)], lambda o: o.kind)
        conns = _by_kind([k for k in connections if k.target.component == comp.name],
                         lambda k: variables[k.target.variable].kind)
        out.append(ComponentWiring(
            name=comp.name,
            multiple=comp.step_multiple,
            outputs=tuple(o.name for o in outputs),
            output_refs=tuple(o.value_reference for o in outputs),
            inputs=tuple(k.target.variable for k in conns),
            input_refs=tuple(variables[k.target.variable].value_reference for k in conns),
            sources=tuple((k.source.component, k.source.variable) for k in conns),
            factor=tuple(k.factor for k in conns),
            offset=tuple(k.offset for k in conns),
            loop=comp.loop,
            output_kinds=tuple(o.kind for o in outputs),
            input_kinds=tuple(variables[k.target.variable].kind for k in conns),
        ))
    return tuple(out)


def _by_access(items: list[tuple[int, VariableRef]], variables: dict) -> list[tuple[str, list]]:
    """Recorded non-Real columns grouped by FMI access type (``Integer`` then ``Boolean``), one call each.

    Raises
    ------
    KernelUnavailable
        For a type no getter moves (the resolved system never records Strings).
    """
    groups: dict[str, list] = {}
    for col, ref in items:
        kind = variables[ref.variable].kind
        if kind not in KINDS:
            raise _kernel.KernelUnavailable(f"recorded {ref} is a {variables[ref.variable].type}")
        groups.setdefault(kind, []).append((col, ref))
    return [(k, groups[k]) for k in KINDS if k in groups]


def _by_kind(items: list, kind: Callable[[Any], str]) -> list:
    """``items`` stably sorted by their FMI access type in :data:`cosim.algorithm.KINDS` order."""
    return sorted(items, key=lambda item: KINDS.index(kind(item)))


def open_slave(component: ResolvedComponent, logging_on: bool) -> Simulator:
    """The default :data:`SimulatorFactory`: an (unopened) :class:`~cosim.slave.Slave`, a
    :class:`~cosim.slave3.Slave3` for an FMI 3.0 FMU (chosen by its ``fmiVersion``), or for
    ``process = "separate"`` an :class:`~cosim.isolated.IsolatedSlave` (the FMU in its own process)."""
    if component.interface == "model-exchange":
        from .me import open_me_slave

        return open_me_slave(component, logging_on)
    if component.process == "separate":
        from .isolated import IsolatedSlave

        return IsolatedSlave(component.path, component.name, component.description, logging_on=logging_on)
    if component.description.fmi_version.startswith("3."):
        from .slave3 import Slave3

        return Slave3(component.path, component.name, component.description, logging_on=logging_on)
    return Slave(component.path, component.name, component.description, logging_on=logging_on)


class EventManipulator:
    """Applies compiled events before the transfers of their base step (libcosim's manipulator)."""

    def __init__(self, events: Sequence[CompiledEvent], algorithm: FixedStepAlgorithm,
                 simulators: dict[str, Simulator]) -> None:
        self.events = list(events)
        self.algorithm = algorithm
        self.simulators = simulators
        self._pos = 0

    @property
    def next_step(self) -> int:
        """Base step of the next pending event, ``-1`` when none is left."""
        return self.events[self._pos].step if self._pos < len(self.events) else -1

    def apply(self, n: int) -> None:
        """Apply every event of base step ``n``."""
        while self._pos < len(self.events) and self.events[self._pos].step == n:
            self._apply(self.events[self._pos])
            self._pos += 1

    def _apply(self, ev: CompiledEvent) -> None:
        ref = ev.target
        if ev.on_connection:
            if ev.action == "set":
                self.algorithm.override_input(ref.component, ref.variable, float(ev.value))
            else:
                self.algorithm.bias_input(ref.component, ref.variable, float(ev.value))
        else:
            sim = self.simulators[ref.component]
            value = ev.value
            if ev.action == "bias":
                current = sim.get_values([ref.variable])[ref.variable]
                value = current + value
            sim.set_values({ref.variable: value})
        log.info("event at t=%g s: %s %s %s", ev.time, ev.action, ref, ev.value)


class StopFlag(threading.Event):
    """A ``threading.Event`` mirrored in a C ``int32`` (:attr:`c_flag`) that the step kernel polls.

    ``signum`` is the signal that set it; ``count`` how many SIGINT/SIGTERM arrived while it
    was active; :meth:`holding` makes a second one wait (see :func:`deferred_interrupts`).
    """

    def __init__(self) -> None:
        super().__init__()
        self.c_flag = ctypes.c_int32(0)
        self.signum = signal.SIGINT  # which signal set it
        self.count = 0
        self._holds = 0

    def set(self) -> None:
        self.c_flag.value = 1
        super().set()

    def clear(self) -> None:
        self.c_flag.value = 0
        super().clear()

    @property
    def held(self) -> bool:
        """Whether a second signal now waits for the end of :meth:`holding` instead of raising."""
        return self._holds > 0

    @contextlib.contextmanager
    def holding(self) -> Iterator["StopFlag"]:
        """A block a second Ctrl-C must not cut (e.g. writing a run's manifest): it raises
        :class:`Interrupted` at the block's end instead, if the block itself completed."""
        self._holds += 1
        try:
            yield self
        finally:
            self._holds -= 1
        if not self._holds and self.count >= 2:
            raise Interrupted(None, self.signum)


@contextlib.contextmanager
def deferred_interrupts(on_second: Callable[[int], None] | None = None,
                        announce: bool = True) -> Iterator[StopFlag]:
    """Turn the first SIGINT or SIGTERM into a flag (yielded); the second raises ``KeyboardInterrupt``.

    SIGTERM (batch schedulers, ``docker stop``) is handled as Ctrl-C, the flag's
    ``signum`` telling which one came (and :class:`Interrupted` carrying it).

    Outside the main thread (signal handlers cannot be installed) the flag is
    never set and Ctrl-C behaves as usual. Nested uses share the outer flag, so
    a Ctrl-C that arrives while an application prepares a run stops that run.

    Parameters
    ----------
    on_second : callable, optional
        ``on_second(signum)`` is called for the second and every later signal instead
        of raising, and the flag is a new one even if an outer use is active (a
        supervised child's own: :mod:`elevator_cosim.supervise`).
    announce : bool
        Log the first signal's "stopping after the current step" (a supervisor says it itself).
    """
    global _ACTIVE_FLAG
    if _ACTIVE_FLAG is not None and on_second is None:
        yield _ACTIVE_FLAG
        return
    flag = StopFlag()
    if threading.current_thread() is not threading.main_thread():
        yield flag
        return

    def handler(signum: int, frame: Any) -> None:
        flag.count += 1
        if flag.is_set():
            if on_second is not None:
                on_second(signum)
            elif not flag.held:
                raise Interrupted(None, flag.signum)
            return
        flag.signum = signum
        flag.set()
        if announce:
            what = "terminate" if signum == signal.SIGTERM else "interrupt"
            log.warning("%s: stopping after the current step (Ctrl-C again to abort at once)", what)

    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    outer, _ACTIVE_FLAG = _ACTIVE_FLAG, flag
    try:
        yield flag
    finally:
        _ACTIVE_FLAG = outer
        for sig, old in previous.items():
            signal.signal(sig, old)


_ACTIVE_FLAG: StopFlag | None = None


def active_stop_flag() -> StopFlag | None:
    """The flag of the outermost :func:`deferred_interrupts` now active in this process, if any."""
    return _ACTIVE_FLAG


class Execution:
    """Runs one :class:`~cosim.system.ResolvedSystem`.

    Parameters
    ----------
    system : ResolvedSystem
        From :func:`cosim.system.resolve_system`; never modified.
    observers : sequence of Observer, optional
        Extra observers (a :class:`TimeSeriesObserver` and a
        :class:`LastValueObserver` are always attached).
    logging_on : bool
        Forward FMU log messages to ``logging``.
    simulator_factory : callable, optional
        ``factory(component, logging_on) -> Simulator`` (default: an FMU :class:`~cosim.slave.Slave`;
        a :class:`cosim.pool.SlavePool` reuses reset instances across executions).
    kernel : bool
        Step with the compiled kernel when it applies (see the module docstring);
        ``ELEVCOSIM_KERNEL=0`` in the environment also turns it off.
    timings : bool
        With the kernel, measure the seconds each component spends in its FMI
        calls (:meth:`timings`; costs two clock reads per call).
    frames : bool
        :meth:`run` and :meth:`results` return a ``pandas.DataFrame`` (default); with
        ``False`` a :class:`~cosim.observers.Rows` (the same rows, pickled into a DataFrame,
        pandas never imported: a supervised child's results).

    Attributes
    ----------
    kernel_used : bool
        Whether the last :meth:`run` stepped with the compiled kernel.
    kernel_reason : str or None
        Why it did not (``None`` when it did or before a run).
    """

    def __init__(
        self,
        system: ResolvedSystem,
        observers: Sequence[Observer] = (),
        *,
        logging_on: bool = True,
        simulator_factory: SimulatorFactory | None = None,
        kernel: bool = True,
        timings: bool = False,
        frames: bool = True,
    ) -> None:
        if not isinstance(system, ResolvedSystem):
            raise TypeError("Execution runs a ResolvedSystem: build it with cosim.system.resolve_system(scenario)")
        self.system = system
        self.experiment = system.experiment
        self.n_steps = system.n_steps
        self.decimation = system.decimation
        self.n_points = system.n_points
        self.loops = system.loops
        self.columns = [str(v) for v in system.columns]
        self.time_series = TimeSeriesObserver()
        self.last_values = LastValueObserver()
        self.observers: list[Observer] = [self.time_series, self.last_values, *observers]
        self.logging_on = logging_on
        self.factory = simulator_factory if simulator_factory is not None else open_slave
        self.slaves: dict[str, Simulator] = {}
        self.algorithm: FixedStepAlgorithm | None = None
        self._stack: contextlib.ExitStack | None = None
        self._initialized = False
        self._finished = False
        self.use_kernel = bool(kernel)
        self.measure_timings = bool(timings)
        self.frames = bool(frames)
        self.kernel_used = False
        self.kernel_reason: str | None = None
        self.terminated_early = False  # an FMU ended the run before experiment.stop
        #: ``(component, time [s])`` of the FMU that ended the simulation (see :meth:`_ended`), else ``None``
        self.ended_by: tuple[str, float] | None = None
        self._kernel: _kernel.StepKernel | None = None
        self.feeder: Feeder | None = None
        self._opened: float | None = None

    # -- lifecycle ----------------------------------------------------------------------

    def __enter__(self) -> "Execution":
        self.open()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close(exc)

    def add_observer(self, observer: Observer) -> None:
        """Attach another observer (before :meth:`run`)."""
        self.observers.append(observer)

    def open(self) -> None:
        """Instantiate every simulator, set up the experiment, apply start values."""
        if self._stack is not None:
            return
        stack = contextlib.ExitStack()
        self._stack = stack
        self._opened = time.perf_counter()
        exp = self.experiment
        box = _blackbox.active()
        if box is not None:  # the kernel's unit index is the index in system.components
            box.register([comp.name for comp in self.system.components], exp.start, exp.step,
                         [comp.description.fmi_version.startswith("3.") for comp in self.system.components])
        try:
            for comp in self.system.components:
                sim = self.factory(comp, self.logging_on)
                if hasattr(sim, "__enter__"):
                    stack.enter_context(sim)
                self.slaves[comp.name] = sim
                sim.setup_experiment(exp.start, exp.stop, comp.tolerance)
                if comp.parameters:
                    sim.set_values(dict(comp.parameters))
            if self.system.inputs is not None:
                self.feeder = Feeder(self.system.inputs, self.slaves)
                self.feeder.initial()
            groups = []
            if self.system.me_groups:  # model exchange: one integrator per group (cosim.me)
                from .me import attach_groups

                for group in attach_groups(self.system, self.slaves):
                    stack.callback(group.close)
                    groups.append((group.spec.members, group.propagate if group.has_connections else None))
            self.algorithm = FixedStepAlgorithm(wiring_of(self.system), self.slaves, exp, self.n_steps,
                                                groups=groups)
        except BaseException as exc:
            self.close(exc)
            raise

    def close(self, exc: BaseException | None = None) -> None:
        """Terminate and free every instance and delete extraction folders (idempotent).

        ``exc``, the exception ending the run if any, is passed to each
        simulator's ``__exit__`` (a pooled one decides from it whether it may be reused).
        """
        stack, self._stack = self._stack, None
        if stack is not None:
            if exc is None:
                stack.close()
            else:
                stack.__exit__(type(exc), exc, exc.__traceback__)
        self.slaves = {}

    # -- recording ----------------------------------------------------------------------

    def _record_layout(self) -> tuple[np.ndarray, np.ndarray, list[tuple[int, VariableRef]]]:
        """Recorded columns found in the value space (column numbers, positions) and the others."""
        alg = self.algorithm
        space_cols, space_idx, extras = [], [], []
        for col, ref in enumerate(self.system.columns):
            idx = alg.output_index(ref.component, ref.variable)
            if idx is None:
                idx = alg.input_index(ref.component, ref.variable)
            if idx is None:
                extras.append((col, ref))
            else:
                space_cols.append(col)
                space_idx.append(idx)
        return np.array(space_cols, dtype=np.intp), np.array(space_idx, dtype=np.intp), extras

    def _make_recorder(self) -> Callable[[int], None]:
        """Closure recording grid point ``n`` into all observers from already fetched values."""
        alg = self.algorithm
        space = alg.space
        values = np.zeros(len(self.columns))
        readonly = values.view()
        readonly.flags.writeable = False
        col_arr, idx_arr, extras = self._record_layout()
        direct = not extras and np.array_equal(col_arr, np.arange(len(self.columns)))
        extra_fetch = self._extra_fetchers(extras)
        observers = list(self.observers)
        start, step = alg.start, alg.step_size
        take = space.take

        def record(n: int) -> None:
            if direct:
                take(idx_arr, out=values)
            else:
                values[col_arr] = space[idx_arr]
                for fetch in extra_fetch:
                    fetch(values)
            t = start + n * step
            for obs in observers:
                obs.record(n, t, readonly)

        return record

    def _make_block_recorder(self) -> "_kernel.Emit":
        """``emit(steps, values)``: rows of a kernel block to every observer (``record_block`` or per row)."""
        observers = list(self.observers)
        start, step = self.algorithm.start, self.algorithm.step_size

        def emit(steps: np.ndarray, values: np.ndarray) -> None:
            times = start + steps * step  # the Python recorder's float operations, elementwise
            for obs in observers:
                record_rows(obs, steps, times, values)

        return emit

    def _extra_groups(self, extras: list[tuple[int, VariableRef]]) -> list[tuple[str, list, list]]:
        """Extra recorded columns by component: ``(component, [(col, ref)] Real, [(col, ref)] others)``."""
        by_comp: dict[str, list[tuple[int, VariableRef]]] = {}
        for col, ref in extras:
            by_comp.setdefault(ref.component, []).append((col, ref))
        groups = []
        for comp, items in by_comp.items():
            variables = self.system.component(comp).variables
            real = [(c, r) for c, r in items if variables[r.variable].type == "Real"]
            other = [(c, r) for c, r in items if variables[r.variable].type != "Real"]
            groups.append((comp, real, other))
        return groups

    def _extra_fetchers(self, extras: list[tuple[int, VariableRef]]) -> list[Callable[[np.ndarray], None]]:
        """Per-simulator getters for recorded variables the algorithm does not fetch anyway."""
        fetchers = []
        for comp, real, other in self._extra_groups(extras):
            sim = self.slaves[comp]
            variables = self.system.component(comp).variables
            for kind, items in ([("Real", real)] if real else []) + _by_access(other, variables):
                fetchers.append(self._typed_fetch(sim, kind, items, variables))
        return fetchers

    @staticmethod
    def _typed_fetch(sim: Simulator, kind: str, items: list[tuple[int, VariableRef]],
                     variables: dict) -> Callable[[np.ndarray], None]:
        """One getter call for recorded variables of one kind (Integer, Boolean without ``value_reader``: per name)."""
        cols = np.array([c for c, _ in items], dtype=np.intp)
        reader = sim.real_reader if kind == "Real" else getattr(sim, "value_reader", None)
        if reader is not None:
            buf = np.zeros(len(items))
            refs = [variables[r.variable].value_reference for _, r in items]
            read = reader(refs, buf) if kind == "Real" else reader(kind, refs, buf)

            def fetch(values: np.ndarray) -> None:
                read()
                values[cols] = buf

            return fetch
        names = [r.variable for _, r in items]

        def fetch_by_name(values: np.ndarray) -> None:
            got = sim.get_values(names)
            values[cols] = [float(got[name]) for name in names]

        return fetch_by_name

    def _kernel_reads(self, extras: list[tuple[int, VariableRef]],
                      record_index: np.ndarray) -> list["_kernel.KernelRead"]:
        """The extra columns as kernel reads, in the order of :meth:`_extra_fetchers`' calls.

        Fills the extra columns' entries of ``record_index`` (``-1 - position`` in the reads' values).

        Raises
        ------
        KernelUnavailable
            A simulator without C functions, or a variable type the kernel cannot read.
        """
        reads, pos = [], 0
        for comp, real, other in self._extra_groups(extras):
            sim = self.slaves[comp]
            functions = getattr(sim, "c_functions", lambda: None)()
            if functions is None:
                why = getattr(sim, "kernel_reason", None) or "is not an FMU slave with C functions"
                raise _kernel.KernelUnavailable(f"{comp} {why}")
            variables = self.system.component(comp).variables
            calls = ([("Real", real)] if real else []) + _by_access(other, variables)
            for kind, items in calls:
                reads.append(_kernel.KernelRead(comp, kind, [variables[r.variable].value_reference
                                                             for _, r in items], functions))
                for col, _ in items:
                    record_index[col] = -1 - pos
                    pos += 1
        return reads

    # -- run ------------------------------------------------------------------------------

    def initialize(self) -> None:
        """Initialization mode and propagation (done by :meth:`run` if not called)."""
        if self._initialized:
            return
        if self.algorithm is None:
            self.open()
        self.algorithm.initialize(self._set_restarts)
        self._initialized = True

    def _set_restarts(self, name: str) -> None:
        """Unconnected inputs' start values again, after ``fmi2ExitInitializationMode`` (as FMPy does)."""
        values = dict(self.system.component(name).restarts)
        if values:
            self.slaves[name].set_values(values)

    def results(self) -> "pd.DataFrame | Rows":
        """Everything recorded so far: ``time`` then ``component.variable`` columns (``Rows`` without ``frames``)."""
        return self.time_series.to_dataframe() if self.frames else self.time_series.rows()

    def run(self, progress: Progress | None = None) -> "pd.DataFrame | Rows":
        """Initialize, step to ``experiment.stop`` and return the recorded time series.

        Parameters
        ----------
        progress : callable, optional
            ``progress(step, total)`` called once before the first step (``step = 0``),
            about 200 times per run and at the end.

        Returns
        -------
        pandas.DataFrame
            Shape ``(n_points, 1 + n_columns)``; ``time`` [s] then ``component.variable``
            (:class:`~cosim.observers.Rows` of that shape with ``frames=False``).

        Raises
        ------
        CosimError
            On any FMU failure; ``exc.results`` holds the partial DataFrame.
        Interrupted
            After Ctrl-C, at the end of the step in progress; ``exc.results`` likewise.
        """
        if self._finished:
            raise RuntimeError("an Execution runs once; create a new one")
        if self._stack is None:
            with self:
                return self.run(progress)
        reclaim_logger()  # code run since instantiation may have taken FMPy's logger proxy over
        for obs in self.observers:
            obs.start(self.columns, self.n_points)
        try:
            with deferred_interrupts() as stop:
                if progress is not None:
                    progress(0, self.n_steps)
                self.initialize()
                try:
                    self._loop(progress, stop)
                except SimulationEnded as end:  # in the Python loop or the kernel: the rows up to it stand
                    self._ended(end)
        except (CosimError, KeyboardInterrupt) as exc:
            exc.results = self.results()
            if isinstance(exc, KeyboardInterrupt):
                log.warning("run interrupted at t=%g s; results so far are kept",
                            self.last_values.time if self.last_values.time is not None else self.experiment.start)
            else:
                log.error("run stopped: %s", exc)
            raise
        finally:
            self._finished = True
            for obs in self.observers:
                try:
                    obs.finish()
                except Exception:
                    log.exception("observer %r failed to finish", obs)
        return self.results()

    def timings(self) -> dict[str, dict[str, float]]:
        """Seconds each component spent in its FMI calls, measured from C by the kernel.

        Returns
        -------
        dict
            ``{component: {"setReal": s, "doStep": s, "getReal": s, "steps": n}}``
            (see :meth:`cosim.kernel.StepKernel.timings`); empty unless the run used
            the kernel and the execution was created with ``timings=True``.
        """
        if self._kernel is None or not self.measure_timings:
            return {}
        return self._kernel.timings()

    def _step_kernel(self, stop: threading.Event) -> "_kernel.StepKernel | None":
        """The compiled kernel for this run, or ``None`` (with :attr:`kernel_reason`)."""
        reason = None
        if not self.use_kernel:
            reason = "disabled (kernel=False)"
        elif not _kernel.enabled_by_environment():
            reason = f"disabled ({_kernel.ENV_SWITCH}={os.environ.get(_kernel.ENV_SWITCH)})"
        elif self.feeder is not None and self.feeder.dense(self.n_steps):
            reason = (f"input tables change the fed values at {len(self.feeder.feed.changes)} of {self.n_steps} "
                      "steps; the kernel takes table values only between blocks")
        else:
            cols, idx, extras = self._record_layout()
            record_index = np.zeros(len(self.columns), dtype=np.int64)
            record_index[cols] = idx
            try:
                reads = self._kernel_reads(extras, record_index)
                return self.algorithm.step_kernel(
                    record_index, self.decimation, stop_flag=getattr(stop, "c_flag", None),
                    timing=self.measure_timings, reads=reads, journal=self._block_journal())
            except _kernel.KernelUnavailable as exc:
                reason = str(exc)
        self.kernel_reason = reason
        log.debug("stepping in Python: %s", reason)
        return None

    def _block_journal(self) -> Any:
        """The first observer's file-backed row buffer for the kernel's blocks, if one offers it
        (:class:`cosim.observers.CSVObserver`): a crash mid-block then loses at most the step in progress."""
        alg = self.algorithm
        for obs in self.observers:
            offer = getattr(obs, "block_journal", None)
            if offer is not None:
                return offer(_kernel.BLOCK_STEPS, len(self.columns), alg.start, alg.step_size, self.decimation)
        return None

    def _budget(self) -> TimeBudget | None:
        """The run's :class:`TimeBudget` when the system's limits set ``max_seconds``."""
        limit = self.system.limits.max_seconds
        if limit is None or self.n_steps == 0:
            return None
        return TimeBudget(limit, self.n_steps, self._opened if self._opened is not None else time.perf_counter())

    def _loop(self, progress: Progress | None, stop: threading.Event) -> None:
        alg = self.algorithm
        record = self._make_recorder()
        if stop.is_set():
            raise Interrupted(alg.start, stop.signum)
        record(0)
        kernel = self._step_kernel(stop)
        self._kernel = kernel
        self.kernel_used = kernel is not None
        if kernel is not None:
            self._loop_kernel(kernel, progress, stop)
            return
        n_steps, dec = self.n_steps, self.decimation
        stride = max(1, n_steps // 200)
        events = EventManipulator(self.system.events, alg, self.slaves)
        next_event = events.next_step
        feeder = self.feeder
        next_feed = feeder.next_step if feeder is not None else -1
        budget = self._budget()
        next_check = budget.next_check if budget is not None else -1
        step = alg.step
        stopped = stop.is_set
        # observers that write files push their rows out as often as the kernel's blocks end
        flushers = [obs.flush for obs in self.observers if callable(getattr(obs, "flush", None))]
        terminable = self._terminable()
        for n in range(n_steps):
            if n == next_feed:
                feeder.apply(n)
                next_feed = feeder.next_step
            if n == next_event:
                events.apply(n)
                next_event = events.next_step
            step(n)
            m = n + 1
            if m % dec == 0:
                record(m)
            if m % stride == 0:
                for flush in flushers:
                    flush()
            if terminable and self._termination_requested(m, terminable):
                return
            if progress is not None and (m % stride == 0 or m == n_steps):
                progress(m, n_steps)
            if m == next_check and m < n_steps:
                budget.check(m, alg.time(m))
                next_check = budget.next_check
            if stopped() and m < n_steps:
                raise Interrupted(alg.time(m), stop.signum)

    def _ended(self, end: SimulationEnded) -> None:
        """An FMI 2.0 FMU ended the simulation in the step from ``end.time``: the run ends there, normally."""
        t = end.time if end.time is not None else self.algorithm.start
        log.warning("component %s ended the simulation at t = %g s (fmi2DoStep returned fmi2Discard with "
                    "fmi2Terminated); the run ends there", end.instance, t)
        self.terminated_early = True
        self.ended_by = (end.instance, float(t))

    def _terminable(self) -> list[tuple[str, Any]]:
        """The slaves that can ask to end the run (FMI 3.0 ``terminateSimulation``,
        :mod:`cosim.slave3`); FMI 2.0 slaves never do, so their runs check nothing per step."""
        return [(name, sim) for name, sim in self.slaves.items() if hasattr(sim, "stop_requested")]

    def _termination_requested(self, m: int, terminable: list[tuple[str, Any]]) -> bool:
        """Whether one of ``terminable`` asked to end the run in the step that ended at step
        ``m``: the run then ends there, normally."""
        asking = [name for name, sim in terminable if sim.stop_requested]
        if asking and m < self.n_steps:
            log.warning("component %s ended the simulation at t = %g s (terminateSimulation); the run ends there",
                        ", ".join(asking), self.algorithm.time(m))
            self.terminated_early = True
            self.ended_by = (asking[0], float(self.algorithm.time(m)))
        return bool(asking)

    def _loop_kernel(self, kernel: "_kernel.StepKernel", progress: Progress | None,
                     stop: threading.Event) -> None:
        """:meth:`_loop` in blocks: each ends before an event step, at a progress report or after ``kernel.block``."""
        alg = self.algorithm
        emit = self._make_block_recorder()
        n_steps = self.n_steps
        stride = max(1, n_steps // 200) if progress is not None else n_steps
        events = EventManipulator(self.system.events, alg, self.slaves)
        feeder = self.feeder
        budget = self._budget()
        terminable = self._terminable()
        c_flag = getattr(stop, "c_flag", None)  # the kernel's stop: set before the Python handler runs, if
        n = 0                                    # a supervised child's watchdog saw the signal first
        while n < n_steps:
            if feeder is not None:
                feeder.apply(n)
            if n == events.next_step:
                events.apply(n)
            end = min(n_steps, n + kernel.block, (n // stride + 1) * stride)
            for pending in (events.next_step, feeder.next_step if feeder is not None else -1,
                            budget.next_check if budget is not None else -1):
                if pending > n:
                    end = min(end, pending)
            n = alg.step_block(kernel, n, end, emit)
            if progress is not None and (n % stride == 0 or n == n_steps):
                progress(n, n_steps)
            if terminable and self._termination_requested(n, terminable):
                return
            if budget is not None and n >= budget.next_check and n < n_steps:
                budget.check(n, alg.time(n))
            if (stop.is_set() or (c_flag is not None and c_flag.value)) and n < n_steps:
                raise Interrupted(alg.time(n), stop.signum)


__all__ = ["EventManipulator", "Execution", "Interrupted", "StopFlag", "TimeBudget", "TimeLimitExceeded", "active_stop_flag",
           "deferred_interrupts", "grid_steps", "interrupt_signal", "wiring_of"]
