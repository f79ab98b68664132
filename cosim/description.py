"""The master's one reader of an FMU's ``modelDescription.xml``.

:func:`describe` reads an FMU (an ``.fmu`` archive or an extracted folder)
without extracting binaries or instantiating anything, and returns an
:class:`FMUDescription`: what validation, dependency analysis, the slaves
and ``inspect`` need, from one parse (FMPy's) plus the optional
per-variable annotations of this project (see below).

Declared ranges
    ``min``/``max`` (the variable's own, else its declared type's) and
    enumeration items are standard FMI 2.0 and are checked against scenario
    values by :mod:`cosim.system`.

What FMI 2.0 cannot declare
    A String variable's allowed values, or a rule between parameters (a
    Savitzky-Golay window must be odd and larger than the polynomial order).
    An FMU may declare them in the standard per-variable ``Annotations``
    element, under the tool name :data:`ANNOTATION_TOOL`::

        <ScalarVariable name="mode" ...>
          <String start="time"/>
          <Annotations>
            <Tool name="org.elevator-cosim.constraints">
              <Constraints>
                <Choice value="time"/><Choice value="position"/>
                <Rule test="sg_window % 2 == 1" message="must be odd"/>
              </Constraints>
            </Tool>
          </Annotations>
        </ScalarVariable>

    Other FMI tools ignore the annotation; this master checks it before a run
    (a ``Rule`` is a Python-like expression over the FMU's parameter names,
    evaluated by :func:`cosim.rules.evaluate`).
"""

from __future__ import annotations

import dataclasses
import functools
import os
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from . import units
from .errors import FMUError

#: Tool name of the per-variable constraint annotations this master reads.
ANNOTATION_TOOL = "org.elevator-cosim.constraints"


@dataclass(frozen=True)
class Rule:
    """A declared relation between parameters: ``test`` must be true (``message`` says why)."""

    test: str
    message: str = ""


@dataclass(frozen=True)
class VariableInfo:
    """One scalar variable of an FMU, as declared in its modelDescription.

    ``unit`` is the variable's own unit or, failing that, its declared type's;
    ``min``/``max`` likewise (as floats). ``items`` maps enumeration item names to
    their values (Enumeration variables). ``dependencies`` is only meaningful for
    outputs: the names of the inputs the output depends on directly; ``None`` for
    other causalities. ``choices`` and ``rules`` come from the project annotation.
    FMI 3.0 (:mod:`cosim.fmi3`): ``type`` is the master's kind (Float64 -> ``"Real"``,
    Int32 -> ``"Integer"`` ...), ``fmi_type`` the declared type; ``element`` is
    ``(position, size)`` for an element of an array variable (``None`` otherwise).
    """

    name: str
    value_reference: int
    type: str
    causality: str
    variability: str
    initial: str | None = None
    unit: str | None = None
    start: str | None = None
    description: str | None = None
    dependencies: tuple[str, ...] | None = None
    min: float | None = None
    max: float | None = None
    items: tuple[tuple[str, int], ...] = ()
    choices: tuple[str, ...] = ()
    rules: tuple[Rule, ...] = ()
    line: int | None = None
    fmi_type: str | None = None
    element: tuple[int, int] | None = None

    @property
    def kind(self) -> str:
        """FMI access type: Enumeration variables are read and written as Integer."""
        return "Integer" if self.type == "Enumeration" else self.type

    @property
    def typed_start(self) -> Any:
        """``start`` converted to the variable's Python type (``None`` if absent)."""
        if self.start is None:
            return None
        try:
            if self.kind == "Real":
                return float(self.start)
            if self.kind == "Integer":
                return int(self.start)
            if self.kind == "Boolean":
                return self.start in ("true", "1")
        except ValueError:
            return self.start
        return self.start


@dataclass(frozen=True)
class MEInfo:
    """What the model exchange interface of an FMU declares (:mod:`cosim.me`).

    ``states`` and ``derivatives`` name the continuous states and their derivatives in
    state-vector order (empty when the modelDescription does not list them);
    ``event_indicators`` names FMI 3.0's event indicator variables (FMI 2.0 has no names).
    """

    model_identifier: str
    n_states: int
    n_event_indicators: int
    needs_completed_integrator_step: bool
    can_get_and_set_state: bool
    states: tuple[str, ...] = ()
    derivatives: tuple[str, ...] = ()
    event_indicators: tuple[str, ...] = ()


@dataclass(frozen=True)
class FMUDescription:
    """What the master needs from one FMU's modelDescription.

    Attributes
    ----------
    variables : dict of str to VariableInfo
        In modelDescription order.
    unit_definitions : dict of str to units.UnitInfo
        The FMU's ``UnitDefinitions`` with a ``BaseUnit``.
    default_tolerance : float or None
        ``DefaultExperiment/@tolerance`` (the FMU's suggested relative tolerance of its
        internal solver), ``None`` if not declared.
    model_description : fmpy.model_description.ModelDescription
        The full FMPy object, for anything not summarized here.
    """

    path: Path
    fmi_version: str
    model_name: str
    guid: str
    model_identifier: str
    can_get_and_set_state: bool
    can_handle_variable_step: bool
    variables: dict[str, VariableInfo]
    unit_definitions: dict[str, units.UnitInfo] = field(default_factory=dict)
    default_tolerance: float | None = None
    model_description: Any = field(default=None, repr=False, compare=False)
    #: the FMU's interfaces, ``"co-simulation"`` and/or ``"model-exchange"``
    interfaces: tuple[str, ...] = ("co-simulation",)
    #: its model exchange interface (``None`` without one)
    me: MEInfo | None = None
    #: the interface this description runs with (:meth:`for_model_exchange` makes the ME one)
    interface: str = "co-simulation"

    def for_model_exchange(self) -> "FMUDescription":
        """This description as its model exchange interface runs it (its own model identifier;
        no FMU state: the master's integrator state is not in it)."""
        if self.me is None:
            raise ValueError(f"{self.path.name} has no model exchange interface")
        return dataclasses.replace(self, model_identifier=self.me.model_identifier, can_get_and_set_state=False,
                                   can_handle_variable_step=True, interface="model-exchange",
                                   variables={**self.variables, **_event_indicator_variables(self)})

    def with_causality(self, causality: str) -> list[VariableInfo]:
        """Variables of one causality (``"input"``, ``"output"``, ``"parameter"``...)."""
        return [v for v in self.variables.values() if v.causality == causality]

    @property
    def inputs(self) -> list[VariableInfo]:
        return self.with_causality("input")

    @property
    def outputs(self) -> list[VariableInfo]:
        return self.with_causality("output")

    @property
    def parameters(self) -> list[VariableInfo]:
        return self.with_causality("parameter")


def describe(fmu_path: str | os.PathLike) -> FMUDescription:
    """Read an FMU's modelDescription without extracting or instantiating it.

    Parameters
    ----------
    fmu_path : path-like
        An ``.fmu`` archive (or an extracted FMU folder).

    Returns
    -------
    FMUDescription
        Cached per (path, modification time, size): describing the same
        unchanged FMU again is free.

    Raises
    ------
    FMUError
        If the file is missing, not an FMU, not FMI 2.0 or 3.0 or has neither co-simulation
        nor model exchange (``function`` is ``"describe"``; the message names the file). An
        FMU with model exchange only is described as that interface runs it
        (:meth:`FMUDescription.for_model_exchange`).
    """
    path = Path(fmu_path).resolve()
    try:
        st = path.stat()
    except OSError as exc:
        raise FMUError(f"cannot read FMU {path}: {exc.strerror or exc}", function="describe") from None
    return _describe_cached(path, st.st_mtime_ns, st.st_size)


@functools.lru_cache(maxsize=64)
def _describe_cached(path: Path, _mtime_ns: int, _size: int) -> FMUDescription:
    import fmpy

    try:
        md = fmpy.read_model_description(str(path), validate=False)
    except Exception as exc:  # FMPy raises bare Exceptions (BadZipFile, XML errors, KeyError)
        what = "not an FMU (no zip archive)" if isinstance(exc, zipfile.BadZipFile) else str(exc)
        raise FMUError(f"cannot read modelDescription of {path}: {what}", function="describe") from None
    fmi3 = str(md.fmiVersion).startswith("3.")
    if not (fmi3 or str(md.fmiVersion).startswith("2.")):
        raise FMUError(f"{path} is FMI {md.fmiVersion}; an FMI 2.0 or 3.0 co-simulation FMU is required",
                       function="describe")
    if md.coSimulation is None and md.modelExchange is None:
        raise FMUError(f"{path} has neither co-simulation nor model exchange; an FMI 2.0 or 3.0 "
                       "co-simulation or model exchange FMU is required", function="describe")
    annotations = _annotations(path)
    variables = _variables3(md, annotations) if fmi3 else _variables2(md, annotations)
    cs, me = md.coSimulation, _me_info(md)
    interfaces = tuple(name for name, part in (("co-simulation", cs), ("model-exchange", me)) if part is not None)
    description = FMUDescription(
        path=path,
        fmi_version=str(md.fmiVersion),
        model_name=md.modelName,
        guid=md.guid,
        model_identifier=cs.modelIdentifier if cs is not None else me.model_identifier,
        can_get_and_set_state=bool(cs.canGetAndSetFMUstate) if cs is not None else False,
        can_handle_variable_step=bool(cs.canHandleVariableCommunicationStepSize) if cs is not None else True,
        variables=variables,
        unit_definitions=units.unit_definitions_from_model(md),
        default_tolerance=_positive_float(getattr(md.defaultExperiment, "tolerance", None)),
        model_description=md,
        interfaces=interfaces,
        me=me,
    )
    return description if cs is not None else description.for_model_exchange()


#: value reference of the first of FMI 2.0's unnamed event indicators as recordable variables
EVENT_INDICATOR_REF = 0xFFFF0000
#: their names, ``__event_indicator[1]`` ... (one-based, as FMI 3.0 arrays)
EVENT_INDICATOR_NAME = "__event_indicator[{}]"


def _event_indicator_variables(description: "FMUDescription") -> dict[str, VariableInfo]:
    """FMI 2.0's event indicators, which have no names, as read-only local variables
    ``__event_indicator[k]`` (virtual references from :data:`EVENT_INDICATOR_REF`), so a
    scenario can record them; FMI 3.0 names them by variables already."""
    me = description.me
    if me is None or me.event_indicators or description.fmi_version.startswith("3."):
        return {}
    out = {}
    for k in range(me.n_event_indicators):
        name = EVENT_INDICATOR_NAME.format(k + 1)
        if name not in description.variables:
            out[name] = VariableInfo(name, EVENT_INDICATOR_REF + k, "Real", "local", "continuous",
                                     description=f"event indicator {k + 1} (FMI 2.0 gives it no name)")
    return out


def _me_info(md: Any) -> MEInfo | None:
    """The model exchange part of FMPy's modelDescription, ``None`` without one."""
    me = md.modelExchange
    if me is None:
        return None
    derivatives = tuple(u.variable.name for u in md.derivatives)
    states = tuple(getattr(u.variable.derivative, "name", "") or "" for u in md.derivatives)
    indicators = tuple(u.variable.name for u in getattr(md, "eventIndicators", None) or ())
    return MEInfo(
        model_identifier=me.modelIdentifier,
        n_states=int(md.numberOfContinuousStates or 0),
        n_event_indicators=int(md.numberOfEventIndicators or 0),
        needs_completed_integrator_step=bool(getattr(me, "needsCompletedIntegratorStep", False)),
        can_get_and_set_state=bool(getattr(me, "canGetAndSetFMUstate", False)),
        states=states if all(states) else (),
        derivatives=derivatives,
        event_indicators=indicators,
    )


def _variables2(md: Any, annotations: dict) -> dict[str, VariableInfo]:
    inputs = tuple(v.name for v in md.modelVariables if v.causality == "input")
    deps = _output_dependencies(md, inputs)
    return {v.name: _variable(v, deps.get(v.name), annotations.get(v.name, ((), ()))) for v in md.modelVariables}


def _variables3(md: Any, annotations: dict) -> dict[str, VariableInfo]:
    """FMI 3.0 variables by the master's names: kinds, arrays element-wise (:mod:`cosim.fmi3`)."""
    from . import fmi3

    inputs = tuple(n for v in md.modelVariables if v.causality == "input" for n in fmi3.names_of(v))
    deps = fmi3.output_dependencies(md, inputs)

    def make(v: Any, **fields: Any) -> VariableInfo:
        info = _variable(v, deps.get(fields["name"]), annotations.get(v.name, ((), ())), **fields)
        lo, hi = fmi3.NARROW_RANGE.get(v.type, (None, None))  # so validation checks what the type holds
        if lo is not None and (info.min is None or info.max is None):
            info = dataclasses.replace(info, min=float(lo) if info.min is None else info.min,
                                       max=float(hi) if info.max is None else info.max)
        return info

    return {info.name: info for v in md.modelVariables for info in fmi3.expand(v, make)}


def binary_path(model_identifier: str, platform: str | None = None, fmi_version: str = "2.0") -> str:
    """The archive member of an FMU's shared library for ``platform`` (default: this one),
    e.g. ``binaries/linux64/Model.so`` (FMI 2.0) or ``binaries/x86_64-linux/Model.so`` (FMI 3.0)."""
    import fmpy

    if platform is None:
        platform = fmpy.platform_tuple if str(fmi_version).startswith("3") else fmpy.platform
    system = platform.split("-")[-1] if "-" in platform else platform[:5]
    extension = {"linux": ".so", "darwi": ".dylib", "darwin": ".dylib", "win32": ".dll", "win64": ".dll",
                 "windows": ".dll"}.get(system, ".so")
    return f"binaries/{platform}/{model_identifier}{extension}"


def platform_problem(description: FMUDescription) -> str | None:
    """Why this FMU cannot run on this platform (no ``binaries/<platform>/<modelIdentifier>.so``), or ``None``.

    The message names the platforms the FMU has (FMPy's ``supported_platforms``:
    ``c-code`` for sources only).
    """
    import fmpy

    path = description.path
    member = binary_path(description.model_identifier, fmi_version=description.fmi_version)
    try:
        if path.is_dir():
            present = (path / member).is_file()
        else:
            with zipfile.ZipFile(path) as archive:
                present = member in archive.namelist()
        platforms = fmpy.supported_platforms(str(path))
    except (OSError, zipfile.BadZipFile) as exc:
        return f"cannot list the binaries of {path}: {exc}"
    if present:
        return None
    has = ", ".join(platforms) if platforms else "none"
    return (f"{path.name} has no binary for this platform (no {member}); "
            f"the FMU has binaries for: {has}")


def _float(text: Any) -> float | None:
    try:
        return None if text is None else float(text)
    except ValueError:
        return None


def _positive_float(text: Any) -> float | None:
    value = _float(text)
    return value if value is not None and value > 0 else None


def _variable(v: Any, dependencies: tuple[str, ...] | None,
              annotation: tuple[tuple[str, ...], tuple[Rule, ...]], **fmi3: Any) -> VariableInfo:
    """One variable; ``fmi3`` overrides name, reference, type and start (FMI 3.0, :func:`_variables3`)."""
    declared = v.declaredType
    unit = v.unit if v.unit is not None else getattr(declared, "unit", None)
    vmin = v.min if v.min is not None else getattr(declared, "min", None)
    vmax = v.max if v.max is not None else getattr(declared, "max", None)
    items = tuple((item.name, int(item.value)) for item in getattr(declared, "items", None) or ())
    fields = {"name": v.name, "value_reference": int(v.valueReference), "type": v.type, "start": v.start, **fmi3}
    return VariableInfo(
        causality=v.causality or "local",
        variability=v.variability or "continuous",
        initial=v.initial,
        unit=unit,
        description=v.description,
        dependencies=dependencies,
        min=_float(vmin),
        max=_float(vmax),
        items=items,
        choices=annotation[0],
        rules=annotation[1],
        line=getattr(v, "sourceline", None),
        **fields,
    )


def _output_dependencies(md: Any, inputs: tuple[str, ...]) -> dict[str, tuple[str, ...]]:
    """Direct-feedthrough inputs of each output.

    FMI 2.0: an ``Unknown`` without a ``dependencies`` attribute depends on all
    inputs; an output missing from ``ModelStructure/Outputs`` (a non-conforming
    FMU) is treated the same way, the safe assumption for loop detection.
    """
    input_set = set(inputs)
    deps: dict[str, tuple[str, ...]] = {}
    for unknown in md.outputs:
        if unknown.dependencies is None:
            deps[unknown.variable.name] = inputs
        else:
            deps[unknown.variable.name] = tuple(d.name for d in unknown.dependencies if d.name in input_set)
    for v in md.modelVariables:
        if v.causality == "output" and v.name not in deps:
            deps[v.name] = inputs
    return deps


def _model_description_xml(path: Path) -> bytes | None:
    if path.is_dir():
        file = path / "modelDescription.xml"
        return file.read_bytes() if file.is_file() else None
    with zipfile.ZipFile(path) as archive:
        return archive.read("modelDescription.xml")


def _annotations(path: Path) -> dict[str, tuple[tuple[str, ...], tuple[Rule, ...]]]:
    """``{variable: (choices, rules)}`` from the :data:`ANNOTATION_TOOL` annotations."""
    try:
        data = _model_description_xml(path)
        root = ET.fromstring(data) if data else None
    except (OSError, KeyError, zipfile.BadZipFile, ET.ParseError):
        return {}
    out: dict[str, tuple[tuple[str, ...], tuple[Rule, ...]]] = {}
    if root is None:
        return out
    for sv in root.iterfind("ModelVariables/*"):  # FMI 2.0 ScalarVariable, FMI 3.0 <Float64> ...
        tool = sv.find(f"Annotations/Tool[@name='{ANNOTATION_TOOL}']")
        if tool is None:
            continue
        choices = tuple(c.get("value", "") for c in tool.iterfind(".//Choice"))
        rules = tuple(Rule(r.get("test", "True"), r.get("message", "")) for r in tool.iterfind(".//Rule"))
        out[sv.get("name", "")] = (choices, rules)
    return out
