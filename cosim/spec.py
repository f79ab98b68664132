"""Scenario data model shared by the scenario loader, the execution and the CLI.

A :class:`Scenario` is plain data: it is produced (and fully validated for
types, ranges and names) by :mod:`cosim.scenario` before any FMU is loaded, and
consumed by :mod:`cosim.execution`. Nothing here touches FMI.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Literal, Union

Value = Union[float, int, bool, str]
Algorithm = Literal["gauss-seidel", "jacobi"]
Extrapolation = Literal["hold", "linear"]
EventAction = Literal["set", "bias"]


@dataclass(frozen=True)
class VariableRef:
    """One variable of one component instance, written ``"component.variable"``."""

    component: str
    variable: str

    def __str__(self) -> str:
        return f"{self.component}.{self.variable}"


#: prefixes of name patterns in ``[outputs] variables`` (a name without one is literal)
PATTERN_KINDS = ("glob", "re")


@dataclass(frozen=True)
class VariablePattern:
    """Recorded variables of one component chosen by a pattern, written ``"glob:comp.pat"`` / ``"re:comp.regex"``.

    ``kind`` is ``"glob"`` (:func:`fnmatch.fnmatchcase`) or ``"re"`` (:func:`re.fullmatch`);
    the pattern applies to the variable name only (the component is already resolved).
    """

    kind: str
    component: str
    pattern: str

    def __str__(self) -> str:
        return f"{self.kind}:{self.component}.{self.pattern}"


@dataclass
class ComponentSpec:
    """One FMU instance in the system.

    Parameters
    ----------
    name : str
        Instance name, unique in the scenario (``[A-Za-z_][A-Za-z0-9_]*``).
    fmu : str
        ``"builtin:AeroLoad"``, ``"builtin:RailExcitation"``, ``"builtin:ElevatorDynamics"``
        or a path to any FMI 2.0 or 3.0 co-simulation FMU (relative paths are resolved
        against the scenario file's folder).
    parameters : dict
        Start values applied before initialization (parameters or inputs); values of
        unconnected inputs are set again after ``fmi2ExitInitializationMode``.
    step_multiple : int
        The component steps every ``step_multiple`` base steps (multi-rate).
    tolerance : float or None
        Relative tolerance passed to ``fmi2SetupExperiment`` (an FMU's internal
        solver); ``None``: the FMU's ``DefaultExperiment`` tolerance, if it declares one.
    process : {"same", "separate"}
        ``"separate"``: the FMU runs in its own process (:mod:`cosim.isolated`), so its
        crash fails the run instead of killing it.
    interface : {"co-simulation", "model-exchange"} or None
        Which FMI interface runs the FMU; ``None``: co-simulation when the FMU has it, else
        model exchange (:mod:`cosim.me`).
    solver, max_step, substeps
        Model exchange only (:mod:`cosim.me_system`): the integrator (``"cvode-bdf"``,
        ``"cvode-adams"``, ``"euler"``, ``"rk4"``), its largest step [s] and, for the
        fixed-step ones, the steps per communication step. ``None``: the defaults.
    """

    name: str
    fmu: str
    parameters: dict[str, Value] = field(default_factory=dict)
    step_multiple: int = 1
    tolerance: float | None = None
    process: str = "same"
    interface: str | None = None
    solver: str | None = None
    max_step: float | None = None
    substeps: int | None = None


@dataclass
class Connection:
    """``source`` (an output) drives ``target`` (an input): ``target = factor*source + offset``."""

    source: VariableRef
    target: VariableRef
    factor: float = 1.0
    offset: float = 0.0


@dataclass
class Event:
    """At ``time`` [s] set ``target`` to ``value`` or add ``value`` to it (``bias``)."""

    time: float
    target: VariableRef
    action: EventAction
    value: Value


@dataclass
class Experiment:
    """Time grid and co-simulation algorithm.

    ``step`` is the base communication step [s]; ``stop - start`` must be an
    integer multiple of it. ``fixed_point`` enables fixed-point iteration of
    algebraic loops (otherwise a direct-feedthrough cycle is refused); it stops
    when every input of the loop changes by at most ``fixed_point_tolerance * (1 + |u|)``,
    and fails after ``max_iterations`` sweeps (a cap against divergence: a
    contraction of gain 0.5 needs about 30). (``fixed_point_tolerance`` was called
    ``tolerance`` before; the FMUs' solver tolerance is per component,
    :attr:`ComponentSpec.tolerance`.)
    """

    start: float = 0.0
    stop: float = 1.0
    step: float = 1e-3
    algorithm: Algorithm = "gauss-seidel"
    extrapolation: Extrapolation = "hold"
    fixed_point: bool = False
    max_iterations: int = 100
    fixed_point_tolerance: float = 1e-9

    @property
    def tolerance(self) -> float:
        """Deprecated name of :attr:`fixed_point_tolerance`."""
        warnings.warn("Experiment.tolerance is now Experiment.fixed_point_tolerance", DeprecationWarning,
                      stacklevel=2)
        return self.fixed_point_tolerance


@dataclass
class OutputSpec:
    """What the observers record: ``variables`` (empty = all outputs) every ``interval`` [s]
    (``None`` = every base step). Patterns are expanded against the FMUs by
    :func:`cosim.system.resolve_system`; a resolved scenario holds names only."""

    variables: list[VariableRef | VariablePattern] = field(default_factory=list)
    interval: float | None = None


@dataclass
class InputTable:
    """A CSV table driving inputs (``[[inputs]]``; see :mod:`cosim.inputs`).

    ``file``: ``time`` then ``component.variable`` columns (relative to the scenario file);
    ``interpolation``: ``"linear"``, ``"hold"`` or ``None`` (linear for continuous Real
    inputs, hold otherwise); ``sample``: the value before ``doStep(t, h)`` is the table at
    ``t`` (``"start"``, FMPy's) or at ``t + h`` (``"end"``).
    """

    file: str
    interpolation: str | None = None
    sample: str = "start"


@dataclass
class Scenario:
    """A validated co-simulation scenario (components in execution order)."""

    name: str
    components: list[ComponentSpec]
    connections: list[Connection]
    experiment: Experiment
    outputs: OutputSpec = field(default_factory=OutputSpec)
    events: list[Event] = field(default_factory=list)
    source: Path | None = None
    inputs: list[InputTable] = field(default_factory=list)

    def component(self, name: str) -> ComponentSpec:
        """Return the component called ``name`` (``KeyError`` if absent)."""
        for comp in self.components:
            if comp.name == name:
                return comp
        raise KeyError(name)


def partition_ref(text: str, components: Iterable[str]) -> tuple[str, str, str]:
    """``text.partition(".")`` after the longest component name ``text`` starts with, else at the first dot.

    Component names may hold dots (the flattened systems of an imported SSP,
    ``sub.gain``), variable names always may (``sub.gain.a.b[1]``).
    """
    best = max((c for c in components if text.startswith(c + ".")), key=len, default=None)
    if best is None:
        return text.partition(".")
    return best, ".", text[len(best) + 1:]
