"""One validation path: a :class:`~cosim.spec.Scenario` plus its FMUs' descriptions
become a frozen :class:`ResolvedSystem`, the only thing an
:class:`~cosim.execution.Execution` runs.

:func:`resolve_system` is phase (b) of the scenario checks (phase (a), the data
alone, is :func:`cosim.scenario.load_scenario`). It reads every FMU's
modelDescription once (:func:`cosim.description.describe`) and checks, collecting
every problem into one :class:`~cosim.scenario.ScenarioError`:

* every FMU resolves to an FMI 2.0 or 3.0 co-simulation FMU with a binary for
  this platform (:func:`cosim.description.platform_problem`);
* parameters exist, are parameters or inputs, fit their type, lie inside the
  declared ``min``/``max``, name an enumeration item or a declared choice, and
  satisfy the FMU's declared rules (:mod:`cosim.rules`);
* connections go from an output to an input of one type (Real, Integer or
  Enumeration, Boolean: SSP 1.0's rules; factor/offset only for Real); Real units
  agree or are folded into the connection's factor/offset;
* recorded variables exist (a name is literal and may be any non-String
  variable; ``glob:``/``re:`` patterns match the component's outputs);
* events target inputs or tunable parameters with values of their type, and are
  compiled to base-step indices;
* the direct-feedthrough graph has no algebraic loop unless
  ``experiment.fixed_point``; a loop iterated per step has one step_multiple;
* the run fits the memory limit (:class:`RunEstimate`; its time is only a rough
  prior: a time limit is judged by the run from its measured first steps).

``validate`` and ``run`` both call this; nothing is checked later except what
only a running FMU can tell.
"""

from __future__ import annotations

import copy
import fnmatch
import logging
import math
import os
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Iterable, Mapping

from . import me_system, rules, units
from .inputs import InputFeed, resolve_inputs
from .description import FMUDescription, VariableInfo, describe, platform_problem
from .errors import FMUError
from .graph import AlgebraicLoop, find_algebraic_loops
from .scenario import (
    FmuResolver,
    Problems,
    ScenarioError,
    apply_overrides,
    default_fmu_resolver,
    load_scenario,
    ref_needles,
    resolve_fmu,
    scenario_from_dict,
    scenario_to_dict,
)
from .spec import Connection, EventAction, OutputSpec, Scenario, Value, VariablePattern, VariableRef

log = logging.getLogger(__name__)

_GLOB = set("*?[")
_RANGE_TEXT = re.compile(r"\{-?\d+\.\.-?\d+\}")
#: rough cost of one doStep of one component [s] (pythonfmu FMUs: 10-200 us); for the estimate only
DEFAULT_STEP_COST = 1.5e-4


# --------------------------------------------------------------------------- resolved parts


@dataclass(frozen=True)
class ResolvedComponent:
    """One FMU instance: where its FMU is, what it declares, its start values.

    ``tolerance`` is what ``fmi2SetupExperiment`` receives: the scenario's
    ``tolerance`` for this component, else the FMU's ``DefaultExperiment``
    tolerance, else ``None`` (none passed). ``restarts`` are the start values of
    unconnected inputs, set again after ``fmi2ExitInitializationMode``.
    """

    name: str
    fmu: str
    path: Path
    description: FMUDescription = field(repr=False)
    step_multiple: int
    parameters: tuple[tuple[str, Value], ...]
    loop: int | None = None
    tolerance: float | None = None
    restarts: tuple[tuple[str, Value], ...] = ()
    process: str = "same"  # "separate": in its own process (cosim.isolated)
    #: ``"model-exchange"``: integrated by the master (:mod:`cosim.me`) with ``me``'s options, in ``me_group``
    interface: str = "co-simulation"
    me: me_system.MEOptions | None = None
    me_group: int | None = None

    @property
    def variables(self) -> dict[str, VariableInfo]:
        return self.description.variables


@dataclass(frozen=True)
class ResolvedConnection:
    """``target = factor * source + offset`` (units already folded into factor/offset)."""

    source: VariableRef
    target: VariableRef
    factor: float = 1.0
    offset: float = 0.0


@dataclass(frozen=True)
class CompiledEvent:
    """An event at base step ``step`` (acts before that step's transfers).

    ``on_connection``: the target is a connected input, so the event edits the
    connection (``set`` replaces it by a constant, ``bias`` adds to its offset).
    """

    step: int
    time: float
    target: VariableRef
    action: EventAction
    value: Value
    on_connection: bool


@dataclass(frozen=True)
class RunEstimate:
    """Size of a run before it starts.

    Attributes
    ----------
    steps, points, columns : int
        Base steps, recorded rows, recorded variables.
    memory_bytes : int
        Recorded values in memory (the time series and its DataFrame copy) [B].
    seconds : float
        A rough prior of the wall time: component steps x :data:`DEFAULT_STEP_COST`
        (or the cost given to :class:`Limits`) [s]. FMUs differ by orders of
        magnitude, so a run with a time limit judges from the measured cost of
        its first steps instead (:class:`cosim.execution.TimeBudget`).
    """

    steps: int
    points: int
    columns: int
    memory_bytes: int
    seconds: float

    def __str__(self) -> str:
        return (f"{self.steps} steps, {self.points} rows x {self.columns} columns: "
                f"{_bytes(self.memory_bytes)} of results, roughly {_duration(self.seconds)} "
                f"(a rough prior at {DEFAULT_STEP_COST * 1e6:.0f} us per component step, not measured)")


@dataclass(frozen=True)
class Limits:
    """What a run may use.

    Parameters
    ----------
    max_memory_bytes : int, optional
        Default: half of the memory available now (``/proc/meminfo``), else no limit.
    max_seconds : float, optional
        Stop a run, from the measured cost of its first steps, as soon as it is
        projected to take longer (``None``: no limit; see :class:`cosim.execution.TimeBudget`).
    step_cost : float
        Assumed wall time of one component doStep [s], for the prior estimate only.
    """

    max_memory_bytes: int | None = None
    max_seconds: float | None = None
    step_cost: float = DEFAULT_STEP_COST


@dataclass(frozen=True)
class ResolvedSystem:
    """A scenario checked against its FMUs, ready to run; immutable.

    Build with :func:`resolve_system`; :meth:`with_overrides` and
    :meth:`with_experiment` return new, re-checked systems.

    Attributes
    ----------
    components : tuple of ResolvedComponent
        In scenario (Gauss-Seidel) order.
    connections : tuple of ResolvedConnection
    columns : tuple of VariableRef
        Recorded variables, patterns expanded.
    events : tuple of CompiledEvent
        Sorted by step (file order within a step).
    loops : tuple of AlgebraicLoop
        Algebraic loops (only with ``fixed_point``).
    n_steps, decimation : int
        Base steps of the run; record every ``decimation``-th grid point.
    estimate : RunEstimate
    """

    source_scenario: Scenario = field(repr=False)
    components: tuple[ResolvedComponent, ...]
    connections: tuple[ResolvedConnection, ...]
    columns: tuple[VariableRef, ...]
    events: tuple[CompiledEvent, ...]
    loops: tuple[AlgebraicLoop, ...]
    n_steps: int
    decimation: int
    estimate: RunEstimate
    resolver: FmuResolver = field(repr=False, compare=False)
    limits: Limits = field(default_factory=Limits, repr=False)
    inputs: InputFeed | None = field(default=None, repr=False, compare=False)
    #: groups of model exchange components, each integrated as one ODE system (:mod:`cosim.me_system`)
    me_groups: tuple[me_system.MEGroupSpec, ...] = ()

    @property
    def me_internal(self) -> frozenset[ResolvedConnection]:
        """The connections evaluated inside an ME group's right-hand side (not by the algorithm)."""
        return frozenset(c for g in self.me_groups for c in g.connections)

    @property
    def scenario(self) -> Scenario:
        """The resolved scenario (connections with unit factors, outputs expanded); a copy."""
        return copy.deepcopy(self.source_scenario)

    @property
    def name(self) -> str:
        return self.source_scenario.name

    @property
    def experiment(self) -> Any:
        return copy.copy(self.source_scenario.experiment)

    @property
    def n_points(self) -> int:
        return self.n_steps // self.decimation + 1

    def component(self, name: str) -> ResolvedComponent:
        """The component called ``name`` (``KeyError`` if absent)."""
        for comp in self.components:
            if comp.name == name:
                return comp
        raise KeyError(name)

    def with_overrides(self, overrides: Iterable[str]) -> "ResolvedSystem":
        """A new system with ``comp.var=value`` / ``experiment.field=value`` applied and re-checked."""
        changed = apply_overrides(self.source_scenario, list(overrides))
        return resolve_system(changed, self.resolver, limits=self.limits)

    def with_experiment(self, **changes: Any) -> "ResolvedSystem":
        """A new system with experiment fields changed (``stop=2.0, step=1e-3``), re-checked."""
        return self.with_overrides([f"experiment.{k}={v!r}" for k, v in changes.items()])

    def with_limits(self, limits: Limits) -> "ResolvedSystem":
        """The same system checked against other limits."""
        return resolve_system(self.source_scenario, self.resolver, limits=limits)


# --------------------------------------------------------------------------- resolution


def resolve_system(
    scenario: Scenario,
    fmu_resolver: FmuResolver | None = None,
    *,
    limits: Limits | None = None,
    text: str | None = None,
) -> ResolvedSystem:
    """Check ``scenario`` against its FMUs and the limits; return the frozen system.

    Parameters
    ----------
    scenario : Scenario
        Output of :func:`cosim.scenario.load_scenario` (or built in code).
    fmu_resolver : callable, optional
        ``(fmu_string, scenario_dir) -> Path``; default :func:`cosim.scenario.default_fmu_resolver`.
    limits : Limits, optional
    text : str, optional
        Raw TOML, for line numbers (default: re-read ``scenario.source``).

    Raises
    ------
    ScenarioError
        Listing every problem (file, key path and line where known).
    """
    resolver = fmu_resolver or default_fmu_resolver
    limits = limits or Limits()
    # phase (a) again, for scenarios built in code or edited after loading (a no-op for a loaded file)
    scenario = scenario_from_dict(scenario_to_dict(scenario), source=scenario.source)
    if text is None and scenario.source is not None and Path(scenario.source).is_file():
        try:
            text = Path(scenario.source).read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError):
            text = None
    checker = _Checker(scenario, Problems(text), resolver)
    checker.load()
    parameters = checker.parameters()
    connections = [checker.connection(c) for c in scenario.connections]
    groups = checker.me_groups(connections)
    columns = checker.outputs()
    events = checker.events(connections, groups)
    loops, loop_of = checker.loops(connections, groups)
    n_steps, decimation = _grid(scenario)
    feed = resolve_inputs(scenario, checker.models, checker.errs, n_steps, {c.target for c in connections},
                          _memory_budget(limits))
    estimate = _estimate(scenario, n_steps, decimation, len(columns), limits)
    checker.limits(estimate, limits)
    if checker.errs.items:
        raise ScenarioError(checker.errs.items, scenario.source)
    checker.unconnected_inputs(connections, set(feed.refs) if feed is not None else set())
    resolved = copy.deepcopy(scenario)
    resolved.connections = [Connection(c.source, c.target, c.factor, c.offset) for c in connections]
    resolved.outputs = OutputSpec(variables=list(columns), interval=scenario.outputs.interval)
    for comp in resolved.components:  # enumeration item names as their values (what an SSP can carry)
        comp.parameters = dict(parameters[comp.name])
    driven = {c.target for c in connections}
    components = tuple(
        ResolvedComponent(c.name, c.fmu, checker.paths[c.name], checker.models[c.name], int(c.step_multiple),
                          tuple(parameters[c.name].items()), loop_of.get(c.name),
                          c.tolerance if c.tolerance is not None else checker.models[c.name].default_tolerance,
                          _restarts(c.name, parameters[c.name], checker.models[c.name], driven),
                          process=c.process, **checker.me_fields(c, groups))
        for c in scenario.components
    )
    return ResolvedSystem(resolved, components, tuple(connections), tuple(columns), tuple(events), tuple(loops),
                          n_steps, decimation, estimate, resolver, limits, feed, tuple(groups))


def validate_scenario(scenario: Scenario, fmu_resolver: FmuResolver | None = None, text: str | None = None,
                      **kwargs: Any) -> Scenario:
    """Phase (b) through :func:`resolve_system`; returns the resolved scenario.

    For callers that want the scenario data; runs take the :class:`ResolvedSystem` itself.
    (Moved here from :mod:`cosim.scenario`, which no longer imports this module.)
    """
    return resolve_system(scenario, fmu_resolver, text=text, **kwargs).scenario


def prepare_scenario(path: str | Path, overrides: Iterable[str] = (), **kwargs: Any) -> Scenario:
    """Load, apply ``--set`` overrides and fully validate a scenario file (phases a and b)."""
    scenario = load_scenario(path)
    if overrides:
        scenario = apply_overrides(scenario, overrides)
    return validate_scenario(scenario, **kwargs)


def _restarts(name: str, values: Mapping[str, Value], model: FMUDescription,
              driven: set[VariableRef]) -> tuple[tuple[str, Value], ...]:
    """The start values of ``name``'s unconnected inputs (set again after initialization)."""
    return tuple((k, v) for k, v in values.items()
                 if model.variables[k].causality == "input" and VariableRef(name, k) not in driven)


def _grid(scenario: Scenario) -> tuple[int, int]:
    exp = scenario.experiment
    n_steps = int(round((exp.stop - exp.start) / exp.step))
    interval = scenario.outputs.interval
    decimation = 1 if interval is None else max(1, int(round(interval / exp.step)))
    return n_steps, decimation


def _estimate(scenario: Scenario, n_steps: int, decimation: int, n_columns: int, limits: Limits) -> RunEstimate:
    points = n_steps // decimation + 1
    memory = 2 * 8 * points * (1 + n_columns)
    per_step = sum(1.0 / max(1, c.step_multiple) for c in scenario.components)
    return RunEstimate(n_steps, points, n_columns, memory, n_steps * per_step * limits.step_cost)


def _memory_budget(limits: Limits) -> int | None:
    """``limits.max_memory_bytes``, else half of the memory available now (``None``: unknown)."""
    if limits.max_memory_bytes is not None:
        return limits.max_memory_bytes
    free = available_memory()
    return None if free is None else free // 2


def available_memory() -> int | None:
    """Memory available to a new allocation now [B] (Linux ``MemAvailable``), else ``None``."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def duration_text(seconds: float) -> str:
    """``"12 s"``, ``"3.5 min"``, ``"2.1 h"``... for messages."""
    return _duration(seconds)


def _bytes(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB", "TB"):
        if n < 1000 or unit == "TB":
            return f"{n:.3g} {unit}" if unit != "B" else f"{int(n)} B"
        n /= 1000
    return f"{n:.3g} TB"


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.2g} s"
    if seconds < 7200:
        return f"{seconds / 60:.3g} min"
    if seconds < 3 * 86400:
        return f"{seconds / 3600:.3g} h"
    return f"{seconds / 86400:.3g} days"


# --------------------------------------------------------------------------- checks


def _pattern_hint(variable: str, text: str) -> str:
    """A hint for a name that is no variable but looks like an unprefixed pattern."""
    if _RANGE_TEXT.search(variable):
        return f" (a range needs the prefix: \"range:{text}\")"
    if _GLOB & set(variable):
        return f" (a pattern needs a prefix: \"glob:{text}\")"
    return ""


def _fits(var: VariableInfo, value: Value) -> bool:
    kind = var.kind
    if kind == "Real":
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if kind == "Integer":
        return isinstance(value, int) and not isinstance(value, bool)
    if kind == "Boolean":
        return isinstance(value, bool)
    if kind in ("Int64", "UInt64"):  # FMI 3.0: settable exactly, though never moved as float64
        return isinstance(value, int) and not isinstance(value, bool)
    return kind == "String" and isinstance(value, str)


#: FMI types a connection may carry (SSP 1.0: same type, Integer and Enumeration interchangeable)
CONNECTABLE = ("Real", "Integer", "Boolean")


def _type_problem(conn: Connection | ResolvedConnection, src: VariableInfo, tgt: VariableInfo) -> str | None:
    """Why a connection between these two variables is refused, or ``None`` (SSP 1.0's rules)."""
    ends = f"{conn.source} ({src.type}) -> {conn.target} ({tgt.type})"
    if src.kind != tgt.kind:
        return f"type mismatch: {ends}; a connection joins variables of one type (Integer and Enumeration mix)"
    if src.kind not in CONNECTABLE:
        return f"{src.type} connections are not supported: {ends} (Real, Integer, Enumeration, Boolean are)"
    if src.kind != "Real" and (conn.factor != 1.0 or conn.offset != 0.0):
        return f"factor/offset apply to Real connections only: {ends}"
    return None


def _range_problem(var: VariableInfo, value: Value) -> str | None:
    """Why ``value`` is outside what ``var`` declares (min/max, items, choices), or ``None``."""
    if var.choices and value not in var.choices:
        return f"{var.name} must be one of {', '.join(map(repr, var.choices))}, got {value!r}"
    if var.items and value not in {v for _, v in var.items}:
        items = ", ".join(f"{n} = {v}" for n, v in var.items)
        return f"{var.name} must be an item of its enumeration ({items}), got {value!r}"
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        if not math.isfinite(value):
            return f"{var.name} must be finite, got {value!r}"
        if var.min is not None and value < var.min:
            return f"{var.name} = {value!r} is below its declared minimum {var.min:g}" + _range_text(var)
        if var.max is not None and value > var.max:
            return f"{var.name} = {value!r} is above its declared maximum {var.max:g}" + _range_text(var)
    return None


def _range_text(var: VariableInfo) -> str:
    lo = "-inf" if var.min is None else f"{var.min:g}"
    hi = "inf" if var.max is None else f"{var.max:g}"
    unit = f" {var.unit}" if var.unit and var.unit != "1" else ""
    return f" (range [{lo}, {hi}]{unit})"


class _Checker:
    """Collects the problems of one scenario against its FMUs."""

    def __init__(self, scenario: Scenario, errs: Problems, resolver: FmuResolver) -> None:
        self.scenario = scenario
        self.errs = errs
        self.resolver = resolver
        self.models: dict[str, FMUDescription] = {}
        self.paths: dict[str, Path] = {}
        self.index = {c.name: i for i, c in enumerate(scenario.components)}

    def var(self, ref: VariableRef) -> VariableInfo | None:
        model = self.models.get(ref.component)
        return None if model is None else model.variables.get(ref.variable)

    def load(self) -> None:
        for i, comp in enumerate(self.scenario.components):
            key = f"components.{comp.name}.fmu"
            where = {"section": "components", "index": i, "key": "fmu"}
            try:
                path = resolve_fmu(self.scenario, comp, self.resolver)
            except (ValueError, OSError, FMUError) as exc:
                self.errs.add(key, f"cannot resolve {comp.fmu!r}: {exc}", **where)
                continue
            if not path.is_file() and not path.is_dir():
                self.errs.add(key, f"FMU file not found: {path}", **where)
                continue
            try:
                model, problem = me_system.choose_interface(comp, describe(path))
            except FMUError as exc:
                self.errs.add(key, exc.detail, **where)
                continue
            self.models[comp.name] = model
            if problem:
                self.errs.add(f"components.{comp.name}", problem, section="components", index=i, key="interface")
            problem = platform_problem(self.models[comp.name])
            if problem:
                self.errs.add(key, problem, **where)
            self.paths[comp.name] = path

    def parameters(self) -> dict[str, dict[str, Value]]:
        """Check start values; return them per component (enumeration names turned into values)."""
        out: dict[str, dict[str, Value]] = {}
        for index, comp in enumerate(self.scenario.components):
            model = self.models.get(comp.name)
            if model is None:
                continue
            values: dict[str, Value] = {}
            for pname, value in comp.parameters.items():
                key = f"components.{comp.name}.parameters.{pname}"
                where = {"section": "components", "index": index, "key": pname}
                value = self._parameter(comp.fmu, model, pname, value, key, where)
                if value is not None:
                    values[pname] = value
            out[comp.name] = values
            self._rules(comp.name, index, model, values)
        return out

    def _parameter(self, fmu: str, model: FMUDescription, pname: str, value: Value, key: str,
                   where: dict) -> Value | None:
        var = model.variables.get(pname)
        if var is None:
            self.errs.add(key, f"{fmu!r} has no variable {pname!r}", **where)
            return None
        if var.causality not in ("parameter", "input"):
            self.errs.add(key, f"{pname!r} is a {var.causality} variable; only parameters and inputs "
                               "can be given values", **where)
            return None
        if var.variability == "constant":
            self.errs.add(key, f"{pname!r} is a constant", **where)
            return None
        if var.items and isinstance(value, str):
            names = dict(var.items)
            if value not in names:
                self.errs.add(key, f"{pname!r} is an enumeration of {', '.join(names)}; got {value!r}", **where)
                return None
            value = names[value]
        if not _fits(var, value):
            self.errs.add(key, f"{pname!r} is {var.type}, got {value!r}", **where)
            return None
        problem = _range_problem(var, value)
        if problem:
            self.errs.add(key, problem, **where)
            return None
        return value

    def _rules(self, name: str, index: int, model: FMUDescription, values: Mapping[str, Value]) -> None:
        declared = [v for v in model.variables.values() if v.rules]
        if not declared:
            return
        env = {v.name: v.typed_start for v in model.variables.values() if v.causality == "parameter"}
        env.update(values)
        for var in declared:
            for rule in var.rules:
                try:
                    ok = rules.evaluate(rule.test, env)
                except (rules.RuleError, TypeError, ZeroDivisionError) as exc:
                    self.errs.add(f"components.{name}.fmu", f"the FMU declares a rule that cannot be checked: {exc}",
                                  section="components", index=index, key="fmu")
                    continue
                if not ok:
                    key = f"components.{name}.parameters.{var.name}"
                    where = {"section": "components", "index": index, "key": var.name}
                    why = rule.message or f"violates {rule.test}"
                    self.errs.add(key, f"{var.name} = {env.get(var.name)!r}: {why}", **where)

    def connection(self, conn: Connection) -> ResolvedConnection:
        key = f"connections[{conn.source} -> {conn.target}]"
        where = {"section": "connections", "needle": ref_needles(conn.source)}
        resolved = ResolvedConnection(conn.source, conn.target, conn.factor, conn.offset)
        src, tgt = self.var(conn.source), self.var(conn.target)
        missing = False
        for ref, var in ((conn.source, src), (conn.target, tgt)):
            if var is None and ref.component in self.models:
                self.errs.add(key, f"component {ref.component!r} has no variable {ref.variable!r}"
                              + _pattern_hint(ref.variable, str(ref)), **where)
                missing = True
        if missing or src is None or tgt is None:
            return resolved
        if src.causality != "output" or tgt.causality != "input":
            self.errs.add(key, f"{src.causality}-to-{tgt.causality} connection: a connection must go from an "
                               "output to an input", **where)
            return resolved
        problem = _type_problem(conn, src, tgt)
        if problem:
            self.errs.add(key, problem, **where)
            return resolved
        if src.kind != "Real":
            return resolved
        return self._units(resolved, src, tgt, key, where)

    def _units(self, conn: ResolvedConnection, src: VariableInfo, tgt: VariableInfo, key: str,
               where: dict) -> ResolvedConnection:
        su, tu = src.unit or "", tgt.unit or ""
        if not su or not tu or su == tu:
            return conn
        if conn.factor != 1.0 or conn.offset != 0.0:
            log.info("%s: units %s -> %s, explicit factor/offset used as given", key, su, tu)
            return conn
        conv = units.conversion(su, tu, self.models[conn.source.component].unit_definitions,
                                self.models[conn.target.component].unit_definitions)
        if conv is None:
            self.errs.add(key, f"unit mismatch: {conn.source} is [{su}], {conn.target} is [{tu}] "
                               "and no conversion is known (give factor/offset explicitly)", **where)
            return conn
        log.info("%s: converting [%s] -> [%s] with factor %.12g, offset %.12g", key, su, tu, *conv)
        return replace(conn, factor=conv[0], offset=conv[1])

    def unconnected_inputs(self, connections: list[ResolvedConnection], fed: set[VariableRef] = frozenset()) -> None:
        driven = {c.target for c in connections} | set(fed)
        for comp in self.scenario.components:
            for var in self.models[comp.name].inputs:
                if VariableRef(comp.name, var.name) not in driven:
                    how = "its parameter value" if var.name in comp.parameters else f"its start value {var.start!r}"
                    log.warning("input %s.%s is not connected; it keeps %s", comp.name, var.name, how)

    def outputs(self) -> list[VariableRef]:
        spec = self.scenario.outputs
        if not spec.variables:
            return [VariableRef(c.name, v.name) for c in self.scenario.components if c.name in self.models
                    for v in self.models[c.name].outputs if v.kind in CONNECTABLE]
        result: list[VariableRef] = []
        for ref in spec.variables:
            model = self.models.get(ref.component)
            if model is None:
                continue
            where = {"section": "outputs", "needle": str(ref) if isinstance(ref, VariablePattern) else ref.variable}
            names = self._output_names(model, ref, where)
            if names is None:
                continue
            if not names:
                self.errs.add("outputs.variables", f"{ref} matches no variable of {ref.component!r}", **where)
            result.extend(r for r in (VariableRef(ref.component, n) for n in names) if r not in result)
        return result

    def _output_names(self, model: FMUDescription, ref: VariableRef | VariablePattern,
                      where: dict) -> list[str] | None:
        """Variable names one ``outputs.variables`` entry stands for (``None``: a problem was recorded).

        A literal name means that variable, of any causality; a pattern matches the outputs.
        """
        if isinstance(ref, VariablePattern):
            match = (re.compile(ref.pattern).fullmatch if ref.kind == "re"
                     else lambda n: fnmatch.fnmatchcase(n, ref.pattern))
            return [v.name for v in model.outputs if v.kind in CONNECTABLE and match(v.name)]
        var = model.variables.get(ref.variable)
        if var is None:
            if _GLOB & set(ref.variable):
                legacy = [v.name for v in model.outputs
                          if v.kind in CONNECTABLE and fnmatch.fnmatchcase(v.name, ref.variable)]
                if legacy:
                    log.warning("outputs.variables: %r is not a variable name; read as the pattern \"glob:%s\" "
                                "(deprecated: write the prefix)", str(ref), ref)
                    return legacy
            self.errs.add("outputs.variables", f"{ref} matches no variable of {ref.component!r}"
                          + _pattern_hint(ref.variable, str(ref)), **where)
            return None
        if var.type == "String":
            self.errs.add("outputs.variables", f"{ref} is a String; only numbers can be recorded", **where)
            return None
        if var.kind not in CONNECTABLE:  # FMI 3.0 Int64, UInt64, Binary, Clock (cosim.fmi3)
            self.errs.add("outputs.variables", f"{ref} is an FMI 3.0 {var.type}; only values a float64 holds "
                          "exactly can be recorded (Real, Integer, Enumeration, Boolean)", **where)
            return None
        return [var.name]

    def events(self, connections: list[ResolvedConnection],
               groups: Iterable[me_system.MEGroupSpec] = ()) -> list[CompiledEvent]:
        exp = self.scenario.experiment
        n_steps = int(round((exp.stop - exp.start) / exp.step))
        connected = {c.target for c in connections}
        inside = {c.target for g in groups for c in g.connections}
        out = []
        for i, event in enumerate(self.scenario.events):
            key = f"events[{i}]"
            where = {"section": "events", "index": i, "needle": ref_needles(event.target)}
            if event.target.component not in self.models:
                continue
            var = self.var(event.target)
            if var is None:
                self.errs.add(key, f"component {event.target.component!r} has no variable "
                                   f"{event.target.variable!r}", **where)
                continue
            if event.target in inside:
                self.errs.add(key, f"{event.target} is connected inside a model exchange group (evaluated in its "
                                   "right-hand side); an event cannot change it", **where)
                continue
            if var.causality not in ("input", "parameter") or (
                    var.causality == "parameter" and var.variability != "tunable"):
                self.errs.add(key, f"{event.target} is a {var.variability} {var.causality}; events can only "
                                   "change inputs and tunable parameters", **where)
                continue
            numeric = var.kind in ("Real", "Integer")
            value = event.value
            if var.items and isinstance(value, str) and event.action == "set":
                value = dict(var.items).get(value, value)  # an enumeration item by name
            if not _fits(var, value) or (event.action == "bias" and not numeric):
                self.errs.add(key, f"{event.target} is {var.type}, cannot {event.action} {event.value!r}", **where)
                continue
            if event.action == "set" and (problem := _range_problem(var, value)):
                self.errs.add(key, problem, **where)
                continue
            step = int(round((event.time - exp.start) / exp.step))
            if step >= n_steps:
                log.warning("event at t=%g s on %s is at the end of the run and has no effect",
                            event.time, event.target)
                continue
            out.append(CompiledEvent(step, event.time, event.target, event.action, value,
                                     event.target in connected))
        out.sort(key=lambda e: e.step)
        return out

    def me_groups(self, connections: list[ResolvedConnection]) -> list[me_system.MEGroupSpec]:
        """The model exchange groups (:func:`cosim.me_system.me_groups`); a group's members share
        one ``step_multiple``."""
        names = [c.name for c in self.scenario.components
                 if c.name in self.models and self.models[c.name].interface == "model-exchange"]
        if len(self.models) != len(self.scenario.components):
            return []
        groups, _ = me_system.me_groups(names, connections, self.models, [c.name for c in self.scenario.components])
        multiples = {c.name: c.step_multiple for c in self.scenario.components}
        for g in groups:
            if len({multiples[m] for m in g.members}) > 1:
                self.errs.add("components", f"model exchange components integrated together ({', '.join(g.members)}) "
                                            "need the same step_multiple", section="components")
        return groups

    def me_fields(self, comp: Any, groups: list[me_system.MEGroupSpec]) -> dict[str, Any]:
        """``interface``, ``me`` and ``me_group`` of one :class:`ResolvedComponent`."""
        model = self.models[comp.name]
        if model.interface != "model-exchange":
            return {}
        group = next((g.index for g in groups if comp.name in g.members), None)
        return {"interface": "model-exchange", "me": me_system.options(comp, model), "me_group": group}

    def loops(self, connections: list[ResolvedConnection],
              groups: list[me_system.MEGroupSpec] = ()) -> tuple[list[AlgebraicLoop], dict[str, int]]:
        """Algebraic loops and which components are iterated per step (loop index by name).

        A loop inside one model exchange group is iterated in that group's right-hand side
        (:mod:`cosim.me`), not here."""
        if len(self.models) != len(self.scenario.components):
            return [], {}
        feedthrough = {name: {o.name: o.dependencies or () for o in model.outputs}
                       for name, model in self.models.items()}
        edges = [(str(k.source), str(k.target)) for k in connections]
        found = find_algebraic_loops(feedthrough, edges, [c.name for c in self.scenario.components])
        exp = self.scenario.experiment
        if found and not exp.fixed_point:
            names = "; ".join(str(lp) for lp in found)
            self.errs.add("experiment.fixed_point", f"algebraic loop (direct feedthrough cycle): {names}. "
                          "Break it, or set experiment.fixed_point = true to iterate it",
                          section="experiment", key="fixed_point")
            return found, {}
        loop_of: dict[str, int] = {}
        multiples = {c.name: c.step_multiple for c in self.scenario.components}
        for index, lp in enumerate(found):
            if any(set(lp.components) <= set(g.members) for g in groups):
                continue
            stateless = [c for c in lp.components if not self.models[c].can_get_and_set_state]
            if exp.algorithm != "gauss-seidel" or stateless:
                why = (f"{', '.join(stateless)} cannot get/set FMU state" if stateless
                       else "per-step iteration needs gauss-seidel")
                log.warning("algebraic loop %s is iterated at initialization only (%s); during stepping it "
                            "runs with the ordinary one-step delay", lp, why)
                continue
            if len({multiples[c] for c in lp.components}) > 1:
                self.errs.add("components", f"components of one algebraic loop ({', '.join(lp.components)}) "
                                            "need the same step_multiple", section="components")
            for c in lp.components:
                loop_of[c] = index
        return found, loop_of

    def limits(self, estimate: RunEstimate, limits: Limits) -> None:
        budget = _memory_budget(limits)
        if budget is not None and estimate.memory_bytes > budget:
            self.errs.add("experiment", f"the run does not fit in memory: {estimate} (limit {_bytes(budget)}); "
                          "shorten it, raise experiment.step or record less often (outputs.interval)",
                          section="experiment", key="stop")
        if limits.max_seconds is not None and estimate.seconds > limits.max_seconds:
            # only a prior: the run itself judges from its measured first steps
            log.info("by the rough prior the run takes %s, more than the limit of %s; the run measures its "
                     "first steps and decides", _duration(estimate.seconds), _duration(limits.max_seconds))
