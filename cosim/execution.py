"""An execution: one scenario's slaves, algorithm, events and observers.

Typical use::

    with Execution(scenario) as ex:
        frame = ex.run(progress=callback)

``Execution(...)`` reads every FMU's modelDescription and checks the wiring
(names, causalities, types, one driver per input, algebraic loops) without
instantiating anything; entering the context extracts and instantiates the
FMUs; :meth:`Execution.run` initializes and steps; leaving the context
terminates and frees every instance and deletes the extraction folders, also
after an error.

Failures
    A ``doStep`` (or any FMI call) returning discard/error/fatal raises
    :class:`~cosim.errors.FMUError` naming component, function, status and
    time; the rows recorded until then stay in every observer
    (:attr:`Execution.time_series`, the CSV file) and are attached to the
    exception as ``results``. Ctrl-C (``KeyboardInterrupt``) stops the same way
    and is re-raised.

Events
    An event at time ``te`` acts at base step ``k = round((te - start)/step)``,
    before that step's transfers, so it affects the step from ``t_k`` to
    ``t_{k+1}`` (with our FMUs' contract: the inputs at ``t_{k+1}`` on). On a
    connected Real input, ``set`` replaces the connection's value by the
    constant and ``bias`` adds to the connection's offset, both for the rest of
    the run. On anything else (a parameter, an unconnected input) the value is
    set on the FMU; ``bias`` adds to its current value.
"""

from __future__ import annotations

import contextlib
import fnmatch
import logging
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Callable, Sequence

import numpy as np
import pandas as pd

from .algorithm import ComponentPorts, FixedStepAlgorithm
from .errors import CosimError
from .graph import AlgebraicLoop, find_algebraic_loops
from .observers import LastValueObserver, Observer, TimeSeriesObserver
from .scenario import FmuResolver, default_fmu_resolver
from .slave import FMUDescription, Slave, describe, real_array
from .spec import Event, Scenario, VariableRef

log = logging.getLogger(__name__)

Progress = Callable[[int, int], None]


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


def scenario_loops(scenario: Scenario, descriptions: dict[str, FMUDescription]) -> list[AlgebraicLoop]:
    """Algebraic loops of a scenario given each component's FMU description."""
    feedthrough = {
        c.name: {o.name: o.dependencies or () for o in descriptions[c.name].outputs}
        for c in scenario.components
    }
    edges = [(str(k.source), str(k.target)) for k in scenario.connections]
    return find_algebraic_loops(feedthrough, edges, [c.name for c in scenario.components])


@dataclass
class _CompiledEvent:
    step: int
    event: Event


class Execution:
    """Runs one :class:`~cosim.spec.Scenario`.

    Parameters
    ----------
    scenario : Scenario
        Validated scenario (components in execution order).
    fmu_resolver : callable, optional
        ``(fmu_string, scenario_dir) -> Path``; default :func:`default_fmu_resolver`.
    observers : sequence of Observer, optional
        Extra observers (a :class:`TimeSeriesObserver` and a
        :class:`LastValueObserver` are always attached).
    logging_on : bool
        Forward FMU log messages to ``logging``.

    Raises
    ------
    ValueError
        Wiring errors, a time grid that does not divide, or an algebraic loop
        without ``experiment.fixed_point`` (the message names the cycle).
    FMUError
        An FMU that cannot be read.
    """

    def __init__(
        self,
        scenario: Scenario,
        fmu_resolver: FmuResolver | None = None,
        observers: Sequence[Observer] = (),
        *,
        logging_on: bool = True,
    ) -> None:
        self.scenario = scenario
        self.experiment = scenario.experiment
        resolver = fmu_resolver or default_fmu_resolver
        scenario_dir = Path(scenario.source).parent if scenario.source else None
        self.fmu_paths = {c.name: Path(resolver(c.fmu, scenario_dir)) for c in scenario.components}
        self.descriptions = {name: describe(p) for name, p in self.fmu_paths.items()}
        exp = self.experiment
        self.n_steps = grid_steps(exp.start, exp.stop, exp.step)
        for c in scenario.components:
            if int(c.step_multiple) < 1:
                raise ValueError(f"components.{c.name}.step_multiple must be >= 1, got {c.step_multiple}")
        self.decimation = self._decimation()
        self.n_points = self.n_steps // self.decimation + 1
        self._check_wiring()
        self.loops = scenario_loops(scenario, self.descriptions)
        self._loop_of = self._plan_loops()
        self.columns = [str(v) for v in self._recorded_variables()]
        self.events = self._compile_events()
        self.time_series = TimeSeriesObserver()
        self.last_values = LastValueObserver()
        self.observers: list[Observer] = [self.time_series, self.last_values, *observers]
        self.logging_on = logging_on
        self.slaves: dict[str, Slave] = {}
        self.algorithm: FixedStepAlgorithm | None = None
        self._stack: contextlib.ExitStack | None = None
        self._initialized = False
        self._finished = False

    # -- checks ---------------------------------------------------------------------------

    def _var(self, ref: VariableRef, what: str):
        desc = self.descriptions.get(ref.component)
        if desc is None:
            raise ValueError(f"{what} {ref}: no component {ref.component!r}")
        info = desc.variables.get(ref.variable)
        if info is None:
            raise ValueError(f"{what} {ref}: {ref.component} ({desc.path.name}) has no variable {ref.variable!r}")
        return info

    def _check_wiring(self) -> None:
        driven: dict[VariableRef, VariableRef] = {}
        for k in self.scenario.connections:
            src = self._var(k.source, "connection source")
            dst = self._var(k.target, "connection target")
            if src.causality != "output":
                raise ValueError(f"connection {k.source} -> {k.target}: source is a {src.causality}, not an output")
            if dst.causality != "input":
                raise ValueError(f"connection {k.source} -> {k.target}: target is a {dst.causality}, not an input")
            if src.type != "Real" or dst.type != "Real":
                raise ValueError(
                    f"connection {k.source} -> {k.target}: only Real connections are supported "
                    f"({src.type} -> {dst.type})"
                )
            if k.target in driven:
                raise ValueError(f"input {k.target} is driven twice (by {driven[k.target]} and {k.source})")
            driven[k.target] = k.source
        for comp in self.scenario.components:
            for name in comp.parameters:
                self._var(VariableRef(comp.name, name), "parameter")

    def _plan_loops(self) -> dict[str, int]:
        """Which components get per-step fixed-point iteration (loop index by name)."""
        if not self.loops:
            return {}
        if not self.experiment.fixed_point:
            names = "; ".join(str(lp) for lp in self.loops)
            raise ValueError(
                f"algebraic loop (direct feedthrough cycle): {names}. Break it, or set "
                "experiment.fixed_point = true to iterate it"
            )
        loop_of: dict[str, int] = {}
        for index, lp in enumerate(self.loops):
            stateless = [c for c in lp.components if not self.descriptions[c].can_get_and_set_state]
            if self.experiment.algorithm != "gauss-seidel" or stateless:
                why = (
                    f"{', '.join(stateless)} cannot get/set FMU state"
                    if stateless
                    else "per-step iteration needs gauss-seidel"
                )
                log.warning(
                    "algebraic loop %s is iterated at initialization only (%s); during stepping it "
                    "runs with the ordinary one-step delay",
                    lp,
                    why,
                )
                continue
            for c in lp.components:
                loop_of[c] = index
        return loop_of

    def _decimation(self) -> int:
        interval = self.scenario.outputs.interval
        if interval is None:
            return 1
        return max(1, grid_steps(0.0, float(interval), self.experiment.step, "outputs.interval"))

    def _recorded_variables(self) -> list[VariableRef]:
        """Recorded variables; ``*``/``?``/``[..]`` patterns expand against each FMU's variables."""
        wanted = []
        for ref in self.scenario.outputs.variables:
            if not any(ch in ref.variable for ch in "*?["):
                wanted.append(ref)
                continue
            desc = self.descriptions.get(ref.component)
            if desc is None:
                raise ValueError(f"output {ref}: no component {ref.component!r}")
            matches = [VariableRef(ref.component, name) for name in desc.variables
                       if fnmatch.fnmatchcase(name, ref.variable)]
            if not matches:
                raise ValueError(f"output {ref}: no variable of {ref.component} matches {ref.variable!r}")
            wanted.extend(m for m in matches if m not in wanted)
        if not wanted:
            wanted = [
                VariableRef(c.name, o.name)
                for c in self.scenario.components
                for o in self.descriptions[c.name].outputs
                if o.type != "String"
            ]
        for ref in wanted:
            info = self._var(ref, "output")
            if info.type == "String":
                raise ValueError(f"output {ref}: String variables cannot be recorded")
        return wanted

    def _compile_events(self) -> list[_CompiledEvent]:
        exp = self.experiment
        out = []
        for ev in self.scenario.events:
            info = self._var(ev.target, "event target")
            if ev.action == "bias" and info.type not in ("Real", "Integer"):
                raise ValueError(f"event at t={ev.time}: cannot bias {info.type} variable {ev.target}")
            k = int(round((ev.time - exp.start) / exp.step))
            if k < 0 or k >= self.n_steps:
                log.warning("event at t=%g s on %s is outside the run and ignored", ev.time, ev.target)
                continue
            out.append(_CompiledEvent(k, ev))
        out.sort(key=lambda e: e.step)
        return out

    # -- lifecycle ----------------------------------------------------------------------

    def __enter__(self) -> "Execution":
        self.open()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def add_observer(self, observer: Observer) -> None:
        """Attach another observer (before :meth:`run`)."""
        self.observers.append(observer)

    def open(self) -> None:
        """Extract and instantiate every FMU, set up the experiment, apply parameters."""
        if self._stack is not None:
            return
        stack = contextlib.ExitStack()
        self._stack = stack
        exp = self.experiment
        try:
            for comp in self.scenario.components:
                slave = Slave(self.fmu_paths[comp.name], comp.name, self.descriptions[comp.name],
                              logging_on=self.logging_on)
                stack.enter_context(slave)
                self.slaves[comp.name] = slave
                slave.setup_experiment(exp.start, exp.stop)
                if comp.parameters:
                    slave.set_values(comp.parameters)
            self.algorithm = FixedStepAlgorithm(self._ports(), exp, self.n_steps)
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        """Terminate and free every instance and delete extraction folders (idempotent)."""
        stack, self._stack = self._stack, None
        if stack is not None:
            stack.close()
        self.slaves = {}

    def _ports(self) -> list[ComponentPorts]:
        recorded = {(v.component, v.variable) for v in map(_parse_ref, self.columns)}
        sources = {(k.source.component, k.source.variable) for k in self.scenario.connections}
        ports = []
        for comp in self.scenario.components:
            desc = self.descriptions[comp.name]
            outputs = [
                o.name
                for o in desc.outputs
                if o.type == "Real" and ((comp.name, o.name) in sources or (comp.name, o.name) in recorded)
            ]
            conns = [k for k in self.scenario.connections if k.target.component == comp.name]
            ports.append(
                ComponentPorts(
                    name=comp.name,
                    slave=self.slaves[comp.name],
                    multiple=int(comp.step_multiple),
                    outputs=outputs,
                    inputs=[k.target.variable for k in conns],
                    sources=[(k.source.component, k.source.variable) for k in conns],
                    factor=np.array([k.factor for k in conns], dtype=np.float64),
                    offset=np.array([k.offset for k in conns], dtype=np.float64),
                    loop=self._loop_of.get(comp.name),
                )
            )
        return ports

    # -- recording ----------------------------------------------------------------------

    def _make_recorder(self) -> Callable[[int], None]:
        """Closure recording grid point ``n`` into all observers from already fetched values."""
        alg = self.algorithm
        space = alg.space
        n_cols = len(self.columns)
        values = np.zeros(n_cols)
        readonly = values.view()
        readonly.flags.writeable = False
        space_cols, space_idx, extras = [], [], []
        for col, name in enumerate(self.columns):
            ref = _parse_ref(name)
            idx = alg.output_index(ref.component, ref.variable)
            if idx is None:
                idx = alg.input_index(ref.component, ref.variable)
            if idx is None:
                extras.append((col, ref))
            else:
                space_cols.append(col)
                space_idx.append(idx)
        idx_arr = np.array(space_idx, dtype=np.intp)
        col_arr = np.array(space_cols, dtype=np.intp)
        direct = not extras and np.array_equal(col_arr, np.arange(n_cols))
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

    def _extra_fetchers(self, extras: list[tuple[int, VariableRef]]) -> list[Callable[[np.ndarray], None]]:
        """Per-slave getters for recorded variables the algorithm does not fetch anyway."""
        by_comp: dict[str, list[tuple[int, VariableRef]]] = {}
        for col, ref in extras:
            by_comp.setdefault(ref.component, []).append((col, ref))
        fetchers = []
        for comp, items in by_comp.items():
            slave = self.slaves[comp]
            real = [(c, r) for c, r in items if slave.variables[r.variable].type == "Real"]
            other = [(c, r) for c, r in items if slave.variables[r.variable].type != "Real"]
            if real:
                refs = slave.real_refs([r.variable for _, r in real])
                cols = np.array([c for c, _ in real], dtype=np.intp)
                buf = real_array(len(real))
                view = np.frombuffer(buf, dtype=np.float64, count=len(real))

                def fetch_real(values, slave=slave, refs=refs, cols=cols, buf=buf, view=view, n=len(real)):
                    slave.get_real_into(refs, n, buf)
                    values[cols] = view

                fetchers.append(fetch_real)
            if other:
                names = [r.variable for _, r in other]
                cols_o = [c for c, _ in other]

                def fetch_other(values, slave=slave, names=names, cols=cols_o):
                    got = slave.get_values(names)
                    for c, name in zip(cols, names):
                        values[c] = float(got[name])

                fetchers.append(fetch_other)
        return fetchers

    # -- events ---------------------------------------------------------------------------

    def _apply_event(self, ev: Event) -> None:
        alg = self.algorithm
        ref = ev.target
        slave = self.slaves[ref.component]
        info = slave.variables[ref.variable]
        if alg.input_index(ref.component, ref.variable) is not None:
            if ev.action == "set":
                alg.override_input(ref.component, ref.variable, float(ev.value))
            else:
                alg.bias_input(ref.component, ref.variable, float(ev.value))
        elif ev.action == "set":
            slave.set_values({ref.variable: ev.value})
        else:
            current = slave.get_values([ref.variable])[ref.variable]
            slave.set_values({ref.variable: current + (int(ev.value) if info.type == "Integer" else float(ev.value))})
        log.info("event at t=%g s: %s %s %s", ev.time, ev.action, ref, ev.value)

    # -- run ------------------------------------------------------------------------------

    def initialize(self) -> None:
        """Initialization mode and propagation (done by :meth:`run` if not called)."""
        if self._initialized:
            return
        if self.algorithm is None:
            self.open()
        self.algorithm.initialize()
        self._initialized = True

    def results(self) -> pd.DataFrame:
        """Everything recorded so far: ``time`` then ``component.variable`` columns."""
        return self.time_series.to_dataframe()

    def run(self, progress: Progress | None = None) -> pd.DataFrame:
        """Initialize, step to ``experiment.stop`` and return the recorded time series.

        Parameters
        ----------
        progress : callable, optional
            ``progress(step, total)`` called about 200 times per run and at the end.

        Returns
        -------
        pandas.DataFrame
            Shape ``(n_points, 1 + n_columns)``; ``time`` [s] then ``component.variable``.

        Raises
        ------
        CosimError
            On any FMU failure; ``exc.results`` holds the partial DataFrame.
        """
        if self._finished:
            raise RuntimeError("an Execution runs once; create a new one")
        if self._stack is None:
            with self:
                return self.run(progress)
        for obs in self.observers:
            obs.start(self.columns, self.n_points)
        try:
            self.initialize()
            self._loop(progress)
        except CosimError as exc:
            exc.results = self.results()
            log.error("run stopped: %s", exc)
            raise
        except KeyboardInterrupt:
            log.warning("run interrupted at t=%g s; results so far are kept",
                        self.last_values.time if self.last_values.time is not None else self.experiment.start)
            raise
        finally:
            self._finished = True
            for obs in self.observers:
                try:
                    obs.finish()
                except Exception:
                    log.exception("observer %r failed to finish", obs)
        return self.results()

    def _loop(self, progress: Progress | None) -> None:
        alg = self.algorithm
        record = self._make_recorder()
        record(0)
        n_steps, dec = self.n_steps, self.decimation
        stride = max(1, n_steps // 200)
        events = self.events
        next_event = events[0].step if events else -1
        ev_pos = 0
        step = alg.step
        for n in range(n_steps):
            if n == next_event:
                while ev_pos < len(events) and events[ev_pos].step == n:
                    self._apply_event(events[ev_pos].event)
                    ev_pos += 1
                next_event = events[ev_pos].step if ev_pos < len(events) else -1
            step(n)
            m = n + 1
            if m % dec == 0:
                record(m)
            if progress is not None and (m % stride == 0 or m == n_steps):
                progress(m, n_steps)


def _parse_ref(text: str) -> VariableRef:
    comp, var = text.split(".", 1)
    return VariableRef(comp, var)


__all__ = [
    "Execution",
    "default_fmu_resolver",
    "grid_steps",
    "scenario_loops",
]
