"""Model exchange in the scenario and the resolved system: options, checks and ME groups.

Pure data, no FMU is loaded here (the integration is :mod:`cosim.me`):

* :func:`parse_options` reads a component's ME keys (``interface``, ``solver``,
  ``max_step``, ``substeps``) in phase (a), :func:`cosim.scenario.load_scenario`;
* :func:`choose_interface` decides, in phase (b), which interface runs a component
  (``interface`` if given, else co-simulation when the FMU has it, else model
  exchange) and refuses ME options on a co-simulation component and an FMU without
  the interface asked for, each in one line;
* :func:`me_groups` joins model exchange components connected by Real connections into
  groups, each integrated as one ODE system by one solver: the connections inside a
  group are evaluated in the right-hand side (strong coupling) in dependency order
  (direct feedthrough read from ``ModelStructure/Outputs``); an algebraic loop inside a
  group is iterated there only with ``experiment.fixed_point`` (else the loop check of
  :mod:`cosim.system` refuses it). Everything else -- connections between groups and
  co-simulation FMUs, Integer and Boolean connections -- is exchanged at the
  communication points by the master algorithm as for co-simulation.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from .description import FMUDescription

INTERFACES = ("co-simulation", "model-exchange")
#: integrators: CVODE (SUNDIALS, as FMPy ships it) with BDF or Adams-Moulton; explicit fixed-step
SOLVERS = ("cvode-bdf", "cvode-adams", "euler", "rk4")
#: the component keys that only model exchange takes
ME_KEYS = ("solver", "max_step", "substeps")
#: relative tolerance when neither the component nor the FMU's DefaultExperiment gives one (FMPy's)
DEFAULT_TOLERANCE = 1e-5
#: CVODE's default largest step as a fraction of the run (FMPy's ``(stop - start) / 50``)
MAX_STEP_FRACTION = 1.0 / 50.0


@dataclass(frozen=True)
class MEOptions:
    """How one model exchange component is integrated.

    Attributes
    ----------
    solver : str
        One of :data:`SOLVERS`.
    tolerance : float
        Relative tolerance of CVODE (absolute: the states' nominal values times it).
    max_step : float or None
        CVODE's largest step [s]; ``None``: ``(stop - start) / 50``.
    substeps : int
        Steps per communication step of ``euler``/``rk4``.
    """

    solver: str = "cvode-bdf"
    tolerance: float = DEFAULT_TOLERANCE
    max_step: float | None = None
    substeps: int = 1


@dataclass(frozen=True)
class MEGroupSpec:
    """Model exchange components integrated together.

    Attributes
    ----------
    index : int
        Group number (scenario order of the first member).
    members : tuple of str
        Component names in evaluation order (sources before the inputs they feed).
    connections : tuple
        The Real connections between members (``cosim.system.ResolvedConnection``),
        evaluated inside the right-hand side.
    iterate : bool
        The members' feedthrough has an algebraic loop, solved by fixed-point iteration
        at each evaluation (``experiment.fixed_point``).
    """

    index: int
    members: tuple[str, ...]
    connections: tuple[Any, ...] = ()
    iterate: bool = False


def parse_options(errs: Any, data: Mapping[str, Any], prefix: str, where: dict) -> dict[str, Any]:
    """A component table's ME keys, checked as data (phase a); the problems go to ``errs``.

    Returns
    -------
    dict
        ``interface``, ``solver``, ``max_step``, ``substeps`` (``None`` when absent or bad).
    """
    def number(v: Any) -> bool:
        return isinstance(v, (int, float)) and not isinstance(v, bool) and bool(np.isfinite(v))

    rules = {  # key: (accepted, converted, what it must be)
        "interface": (lambda v: v in INTERFACES, str, "must be \"co-simulation\" or \"model-exchange\""),
        "solver": (lambda v: v in SOLVERS, str, f"must be one of {', '.join(map(repr, SOLVERS))}"),
        "max_step": (lambda v: number(v) and v > 0, float, "must be a number > 0 [s]"),
        "substeps": (lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 1, int,
                     "must be an integer >= 1"),
    }
    out: dict[str, Any] = {}
    for key, (accepted, convert, rule) in rules.items():
        value = data.get(key)
        out[key] = None
        if value is None:
            continue
        if accepted(value):
            out[key] = convert(value)
        else:
            errs.add(f"{prefix}.{key}", f"{rule}, got {value!r}", **where, key=key)
    return out


def choose_interface(comp: Any, model: FMUDescription) -> tuple[FMUDescription, str | None]:
    """The description ``comp`` runs with and the one problem that refuses it (``None``: fine).

    ``comp`` is a :class:`cosim.spec.ComponentSpec`. Co-simulation is taken when the FMU has
    it and the component does not ask for model exchange.
    """
    asked = comp.interface
    given = [k for k in ME_KEYS if getattr(comp, k, None) is not None]
    if asked is None:
        asked = "co-simulation" if "co-simulation" in model.interfaces else "model-exchange"
    if asked not in model.interfaces:
        return model, (f"interface = {asked!r}, but {model.path.name} has only "
                       f"{' and '.join(model.interfaces)}")
    if asked == "co-simulation":
        if given:
            return model, (f"{', '.join(given)} appl{'ies' if len(given) == 1 else 'y'} to model exchange only; "
                           "this component runs as "
                           "co-simulation (set interface = \"model-exchange\" if the FMU has it)")
        return model, None
    problem = _me_problem(model)
    me_model = model if model.interface == "model-exchange" else model.for_model_exchange()
    if problem is None and comp.substeps is not None and (comp.solver or "cvode-bdf").startswith("cvode"):
        problem = "substeps applies to the fixed-step solvers (\"euler\", \"rk4\"); CVODE chooses its own steps"
    if problem is None and comp.process == "separate":
        problem = ("process = \"separate\" runs co-simulation FMUs only; a model exchange component is "
                   "integrated in the master's process")
    return me_model, problem


def runs_model_exchange(scenario: Any, comp: Any, resolver: Any = None) -> bool:
    """Whether ``comp`` of ``scenario`` will run as model exchange (``run --isolate`` leaves it in
    the master's process); ``False`` when its FMU cannot be read (validation then says why)."""
    if comp.interface is not None:
        return comp.interface == "model-exchange"
    from .description import describe
    from .errors import FMUError
    from .scenario import resolve_fmu

    try:
        return "co-simulation" not in describe(resolve_fmu(scenario, comp, resolver)).interfaces
    except (ValueError, OSError, FMUError):
        return False


def _me_problem(model: FMUDescription) -> str | None:
    """Why this FMU's model exchange interface cannot be integrated (missing functions), or ``None``."""
    md = model.model_description
    if md is None or model.me is None:
        return None
    from .description import binary_path

    needed = _ME_FUNCTIONS_3 if model.fmi_version.startswith("3.") else _ME_FUNCTIONS_2
    missing = _missing_symbols(model, binary_path(model.me.model_identifier, fmi_version=model.fmi_version),
                               needed)
    if missing:
        return (f"{model.path.name} lacks the model exchange functions {', '.join(missing)}; "
                "it cannot be integrated")
    return None


_ME_FUNCTIONS_2 = ("fmi2SetTime", "fmi2SetContinuousStates", "fmi2GetDerivatives", "fmi2GetEventIndicators",
                   "fmi2GetContinuousStates", "fmi2GetNominalsOfContinuousStates", "fmi2EnterEventMode",
                   "fmi2NewDiscreteStates", "fmi2EnterContinuousTimeMode", "fmi2CompletedIntegratorStep")
_ME_FUNCTIONS_3 = ("fmi3InstantiateModelExchange", "fmi3SetTime", "fmi3SetContinuousStates",
                   "fmi3GetContinuousStateDerivatives", "fmi3GetEventIndicators", "fmi3GetContinuousStates",
                   "fmi3GetNominalsOfContinuousStates", "fmi3EnterEventMode", "fmi3UpdateDiscreteStates",
                   "fmi3EnterContinuousTimeMode", "fmi3CompletedIntegratorStep")


def _missing_symbols(model: FMUDescription, member: str, names: Sequence[str]) -> list[str]:
    """Which of ``names`` the FMU's shared library does not export (read from its ELF symbol
    table without loading it); empty when the library cannot be read (the platform check says why)."""
    try:
        stat = model.path.stat()
    except OSError:
        return []
    exported = _library_exports(model.path, stat.st_mtime_ns, stat.st_size, member)
    return [] if exported is None else [n for n in names if n not in exported]


@functools.lru_cache(maxsize=64)
def _library_exports(path: Path, _mtime_ns: int, _size: int, member: str) -> frozenset[str] | None:
    """The exports of ``member`` in the FMU at ``path`` (cached per file version, as descriptions are)."""
    import zipfile

    try:
        if path.is_dir():
            data = (path / member).read_bytes()
        else:
            with zipfile.ZipFile(path) as archive:
                data = archive.read(member)
    except (OSError, KeyError, zipfile.BadZipFile):
        return None
    exported = _elf_exports(data)
    return None if exported is None else frozenset(exported)


def _elf_exports(data: bytes) -> set[str] | None:
    """Names of the defined dynamic symbols of an ELF64 little-endian shared library (``None``: not one)."""
    import struct

    if data[:4] != b"\x7fELF" or data[4] != 2 or data[5] != 1:
        return None
    shoff, = struct.unpack_from("<Q", data, 0x28)
    shentsize, shnum = struct.unpack_from("<HH", data, 0x3A)
    sections = [struct.unpack_from("<IIQQQQIIQQ", data, shoff + k * shentsize) for k in range(shnum)]
    names: set[str] = set()
    for sh in sections:
        if sh[1] != 11:  # SHT_DYNSYM
            continue
        strtab = sections[sh[6]]
        str_off = strtab[4]
        for pos in range(sh[4], sh[4] + sh[5], sh[9] or 24):
            st_name, _info, _other, st_shndx = struct.unpack_from("<IBBH", data, pos)
            if st_shndx == 0 or st_name == 0:  # undefined (imported) symbols
                continue
            end = data.index(b"\0", str_off + st_name)
            names.add(data[str_off + st_name:end].decode("ascii", "replace"))
    return names


def options(comp: Any, model: FMUDescription) -> MEOptions:
    """The :class:`MEOptions` of a model exchange component (defaults filled in)."""
    tolerance = comp.tolerance if comp.tolerance is not None else model.default_tolerance
    return MEOptions(solver=comp.solver or "cvode-bdf",
                     tolerance=tolerance if tolerance is not None else DEFAULT_TOLERANCE,
                     max_step=comp.max_step, substeps=comp.substeps or 1)


def me_groups(me_names: Sequence[str], connections: Iterable[Any], models: Mapping[str, FMUDescription],
              order: Sequence[str]) -> tuple[list[MEGroupSpec], list[str]]:
    """Join model exchange components into groups (see the module docstring).

    Parameters
    ----------
    me_names : sequence of str
        The model exchange components.
    connections : iterable of ResolvedConnection
    models : mapping of str to FMUDescription
    order : sequence of str
        All component names in scenario order.

    Returns
    -------
    groups : list of MEGroupSpec
        Every ME component in exactly one group (a single one alone), by scenario order.
    loops : list of str
        The groups whose members' feedthrough forms an algebraic loop (text for messages).
    """
    me = [n for n in order if n in set(me_names)]
    index = {n: k for k, n in enumerate(me)}
    internal = [c for c in connections if c.source.component in index and c.target.component in index
                and models[c.source.component].variables[c.source.variable].kind == "Real"]
    n = len(me)
    if n == 0:
        return [], []
    from scipy.sparse import csr_matrix  # here: a run without model exchange never imports scipy.sparse
    from scipy.sparse.csgraph import connected_components

    rows = [index[c.source.component] for c in internal]
    cols = [index[c.target.component] for c in internal]
    graph = csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    _, labels = connected_components(graph, directed=True, connection="weak")
    groups, loops = [], []
    seen: dict[int, int] = {}
    for name in me:
        label = labels[index[name]]
        if label in seen:
            continue
        seen[label] = len(groups)
        members = [m for m in me if labels[index[m]] == label]
        conns = tuple(c for c in internal if c.target.component in members)
        ordered, cyclic = _evaluation_order(members, conns, models)
        if cyclic:
            loops.append(", ".join(members))
        groups.append(MEGroupSpec(len(groups), tuple(ordered), conns, iterate=cyclic))
    return groups, loops


def _evaluation_order(members: list[str], conns: Sequence[Any],
                      models: Mapping[str, FMUDescription]) -> tuple[list[str], bool]:
    """Members ordered so that each reads its inputs from sources already evaluated: a source
    whose output depends directly on its inputs (feedthrough) comes before the member it feeds
    (Kahn's algorithm); ``True`` when a feedthrough cycle remains (scenario order then)."""
    before: dict[str, set[str]] = {m: set() for m in members}
    for c in conns:
        if models[c.source.component].variables[c.source.variable].dependencies:
            before[c.target.component].add(c.source.component)
    ordered: list[str] = []
    pending = list(members)
    while pending:
        ready = [m for m in pending if before[m] - {m} <= set(ordered)]
        if not ready:
            return ordered + pending, True
        ordered.append(ready[0])
        pending.remove(ready[0])
    return ordered, False


__all__ = ["DEFAULT_TOLERANCE", "INTERFACES", "ME_KEYS", "MEGroupSpec", "MEOptions", "SOLVERS",
           "choose_interface", "me_groups", "options", "parse_options", "runs_model_exchange"]
