"""SSP 1.0 export and import of scenarios, readable by libcosim and OMSimulator.

:func:`export_ssp` writes an archive holding ``SystemStructure.ssd`` and the
FMUs under ``resources/``. What each tool needs of it:

libcosim (learned from its ``ssp_parser``):

- the base step as ``DefaultExperiment/Annotations/Annotation[@type="com.opensimulationplatform"]
  /osp:Algorithm/osp:FixedStepAlgorithm/@baseStepSize`` (otherwise the step
  must be given to ``from_ssp_file``);
- per-component step sizes as ``osp:StepSizeHint/@value`` [s];
- parameter values as an ``ssv:ParameterSet`` with a ``name``, either inline in
  ``ParameterBinding/ParameterValues`` (used here) or in a ``.ssv`` file;
- ``ssc:LinearTransformation`` on a connection becomes a libcosim function.

OMSimulator 3.0 (learned from its ``Model``/``System``/``Connector`` importers,
which match prefixed tag names literally, so the prefixes ``ssd``, ``ssc``,
``ssv`` and ``oms`` are part of the contract):

- the system must carry ``Annotations/Annotation[@type="org.openmodelica"]/
  oms:Annotations/oms:SimulationInformation/oms:FixedStepMaster`` (its
  ``oms-ma`` master, a Jacobi scheme) as the *first* annotation, otherwise
  the system has no type ("[NewSystem] internal error");
- the SSD's top level may hold only ``System``, ``Units``, ``Enumerations`` and
  ``DefaultExperiment`` (anything else: "wrong xml schema detected");
- connectors may not be ``ssc:String`` (it cannot import them);
- the system needs a name of its own: the SSD's name is its model name;
- names must be identifiers (``[A-Za-z_][A-Za-z0-9_]*``);
- it ignores ``osp:StepSizeHint``, ``ssc:LinearTransformation`` (it converts
  only by connector units) and ``ssv:String`` parameter values: the export
  warns when a scenario depends on them.

What SSP cannot say (Gauss-Seidel vs. Jacobi, extrapolation, outputs, events)
goes into an ``org.elevator-cosim`` annotation on the system, after
OMSimulator's, that other tools ignore and :func:`import_ssp` reads back.
libcosim and OMSimulator both run fixed-step Jacobi (all components step,
then values are transferred).

:func:`import_ssp` reads SSD 1.0 as other tools write it (:func:`scenario_dict_from_ssd`):
the base step from the caller (``--set experiment.step``), ``oms:FixedStepMaster``,
the osp annotation or the FMUs' DefaultExperiment, in that order; nested systems
flattened (:class:`_Flattener`, names joined with ``.``); ``.ssv`` files and inline
parameter sets, ``.ssm`` mappings, binding prefixes, values on system connectors.
"""

from __future__ import annotations

import logging
import re
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path
from typing import Any, Iterable

from cosim import units
from cosim.fmi3 import fmi2_view
from cosim.errors import FMUError
from cosim.scenario import (
    Problem,
    ScenarioError,
    read_description,
    resolve_fmu,
    scenario_from_dict,
)
from cosim.spec import Scenario

log = logging.getLogger(__name__)

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "ssm": "http://ssp-standard.org/SSP1/SystemStructureParameterMapping",
    "osp": "https://opensimulationplatform.com/SSP/1.0",
    "ec": "https://github.com/elevator-cosim/ssp/1.0",
    "oms": "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd",
}
OSP_ANNOTATION = "com.opensimulationplatform"
OMS_ANNOTATION = "org.openmodelica"
OUR_ANNOTATION = "org.elevator-cosim"
SSD_NAME = "SystemStructure.ssd"
SYSTEM_NAME = "root"  # OMSimulator's convention; it must differ from the SSD's (model) name
OMS_MASTER = "oms-ma"  # OMSimulator's fixed-step master algorithm
OMS_RELATIVE_TOLERANCE = 1e-4  # unused by oms-ma; written because OMSimulator's own export does
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_TYPES = {"Real": "Real", "Integer": "Integer", "Enumeration": "Integer", "Boolean": "Boolean", "String": "String"}

for _prefix, _uri in NS.items():
    ET.register_namespace(_prefix, _uri)


def _q(tag: str) -> str:
    prefix, _, name = tag.partition(":")
    return f"{{{NS[prefix]}}}{name}"


def _fmt(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


# --------------------------------------------------------------------------- export


def _value_element(parent: ET.Element, tag: str, var_type: str, value: Any) -> None:
    kind = _TYPES.get(var_type, "Real")
    ET.SubElement(parent, _q(f"{tag}:{kind}"), value=_fmt(value))


def _annotation(parent: ET.Element, tag: str, kind: str) -> ET.Element:
    annotations = ET.SubElement(parent, _q(f"{tag}:Annotations"))
    return ET.SubElement(annotations, _q("ssc:Annotation"), type=kind)


def _connectors(comp_el: ET.Element, md: Any, bound: Iterable[str], used_units: set[str]) -> None:
    # No String connectors: OMSimulator cannot import them, and no connection
    # of ours carries a string (String parameters are still bound by value).
    bound = set(bound)
    connectors = ET.SubElement(comp_el, _q("ssd:Connectors"))
    for var in md.modelVariables:
        kind = var.causality if var.causality in ("input", "output") else None
        if kind is None and var.name in bound:
            kind = "parameter"
        if kind is None or var.type not in _TYPES or var.type == "String":
            continue
        conn = ET.SubElement(connectors, _q("ssd:Connector"), name=var.name, kind=kind)
        attrs = {}
        unit = var.unit or (var.declaredType.unit if var.declaredType is not None else None)
        if var.type == "Real" and unit and units.lookup(unit) is not None:
            attrs["unit"] = unit
            used_units.add(unit)
        ET.SubElement(conn, _q(f"ssc:{_TYPES[var.type]}"), **attrs)


def _string_starts(md: Any, parameters: dict[str, Any]) -> dict[str, str]:
    """The String parameters of ``parameters`` that equal their FMU start value.

    Binding them changes nothing, and OMSimulator cannot read ``ssv:String``
    (an error per value), so they are kept in our annotation instead.
    """
    starts = {v.name: v.start for v in md.modelVariables if v.type == "String"}
    return {n: v for n, v in parameters.items() if n in starts and str(v) == (starts[n] or "")}


def _parameter_bindings(comp_el: ET.Element, md: Any, parameters: dict[str, Any]) -> None:
    skipped = _string_starts(md, parameters)
    parameters = {n: v for n, v in parameters.items() if n not in skipped}
    if not parameters:
        return
    types = {v.name: v.type for v in md.modelVariables}
    binding = ET.SubElement(ET.SubElement(comp_el, _q("ssd:ParameterBindings")), _q("ssd:ParameterBinding"))
    values = ET.SubElement(binding, _q("ssd:ParameterValues"))
    pset = ET.SubElement(values, _q("ssv:ParameterSet"), version="1.0", name="initialValues")
    params = ET.SubElement(pset, _q("ssv:Parameters"))
    for name, value in parameters.items():
        param = ET.SubElement(params, _q("ssv:Parameter"), name=name)
        _value_element(param, "ssv", types.get(name, "Real"), value)


def _units_element(root: ET.Element, used: set[str]) -> None:
    if not used:
        return
    units_el = ET.SubElement(root, _q("ssd:Units"))
    for name in sorted(used):
        info = units.lookup(name)
        unit_el = ET.SubElement(units_el, _q("ssc:Unit"), name=name)
        attrs = {b: str(e) for b, e in zip(units.BASE_UNITS, info.dims) if e}
        if info.factor != 1.0:
            attrs["factor"] = repr(info.factor)
        if info.offset != 0.0:
            attrs["offset"] = repr(info.offset)
        ET.SubElement(unit_el, _q("ssc:BaseUnit"), **attrs)


def _our_annotation(annotations: ET.Element, scenario: Scenario, descriptions: dict[str, Any]) -> None:
    exp = scenario.experiment
    ann = ET.SubElement(annotations, _q("ssc:Annotation"), type=OUR_ANNOTATION)
    el = ET.SubElement(ann, _q("ec:Scenario"), name=scenario.name, algorithm=exp.algorithm,
                       extrapolation=exp.extrapolation, fixedPoint=_fmt(exp.fixed_point),
                       maxIterations=str(exp.max_iterations), tolerance=repr(exp.fixed_point_tolerance))
    outputs = ET.SubElement(el, _q("ec:Outputs"))
    if scenario.outputs.interval is not None:
        outputs.set("interval", repr(scenario.outputs.interval))
    for ref in scenario.outputs.variables:
        ET.SubElement(outputs, _q("ec:Variable"), name=str(ref))
    events = ET.SubElement(el, _q("ec:Events"))
    for ev in scenario.events:
        kind = type(ev.value).__name__
        ET.SubElement(events, _q("ec:Event"), time=repr(ev.time), target=str(ev.target), action=ev.action,
                      value=_fmt(ev.value), type=kind)
    starts = ET.SubElement(el, _q("ec:StartValueParameters"))
    for comp in scenario.components:
        for name, value in _string_starts(descriptions[comp.name], comp.parameters).items():
            ET.SubElement(starts, _q("ec:Parameter"), component=comp.name, name=name, value=value)
    for comp in scenario.components:  # the FMUs' solver tolerance, where the scenario sets it
        if comp.tolerance is not None:
            ET.SubElement(el, _q("ec:Tolerance"), component=comp.name, value=repr(comp.tolerance))
    for comp in scenario.components:  # model exchange integrator options (cosim.me_system)
        options = {key: repr(getattr(comp, key)) for key in ("max_step", "substeps") if getattr(comp, key) is not None}
        if comp.solver is not None:
            options["solver"] = comp.solver
        if options:
            ET.SubElement(el, _q("ec:ModelExchange"), component=comp.name, **options)


#: SSP 1.0 ``implementation`` of a component -> the scenario's ``interface`` ("any": the FMU decides)
_IMPLEMENTATIONS = {"CoSimulation": "co-simulation", "ModelExchange": "model-exchange"}

def _model_exchange(comp: Any, md: Any) -> bool:
    """Whether ``comp`` runs its FMU's model exchange interface (asked, or the FMU has no other)."""
    return comp.interface == "model-exchange" or (comp.interface is None and md.coSimulation is None)


def _system_annotations(system: ET.Element, scenario: Scenario, descriptions: dict[str, Any]) -> None:
    """OMSimulator's master first (it reads only the first annotation), then ours."""
    annotations = ET.SubElement(system, _q("ssd:Annotations"))
    oms = ET.SubElement(annotations, _q("ssc:Annotation"), type=OMS_ANNOTATION)
    info = ET.SubElement(ET.SubElement(oms, _q("oms:Annotations")), _q("oms:SimulationInformation"))
    ET.SubElement(info, _q("oms:FixedStepMaster"), description=OMS_MASTER,
                  stepSize=repr(scenario.experiment.step), relativeTolerance=repr(OMS_RELATIVE_TOLERANCE))
    _our_annotation(annotations, scenario, descriptions)


def _model_name(name: str) -> str:
    """``name`` as an identifier (OMSimulator's model name); not :data:`SYSTEM_NAME`."""
    ident = re.sub(r"[^A-Za-z0-9_]", "_", name)
    if not _IDENT.fullmatch(ident):
        ident = f"_{ident}"
    return f"{ident}_model" if ident == SYSTEM_NAME else ident


def _warn_foreign_semantics(scenario: Scenario, descriptions: dict[str, Any]) -> None:
    """Log what libcosim or OMSimulator will run differently from ``elevator-cosim run``."""
    exp = scenario.experiment
    if exp.algorithm != "jacobi":
        log.warning("%s: algorithm %r is kept for `elevator-cosim run`; libcosim and OMSimulator step "
                    "every SSP Jacobi-style", scenario.name, exp.algorithm)
    for comp in scenario.components:
        if comp.step_multiple != 1:
            log.warning("%s: step_multiple %d written as osp:StepSizeHint; OMSimulator ignores it and steps "
                        "it at the base step", comp.name, comp.step_multiple)
        md = descriptions[comp.name]
        types = {v.name: v.type for v in md.modelVariables}
        starts = _string_starts(md, comp.parameters)
        strings = [n for n in comp.parameters if types.get(n) == "String" and n not in starts]
        if strings:
            log.warning("%s: String parameters %s are written as ssv:String; OMSimulator does not apply them "
                        "(the FMU keeps its start values there)", comp.name, ", ".join(strings))
    if any(c.factor != 1.0 or c.offset != 0.0 for c in scenario.connections):
        log.warning("%s: connection factors/offsets are written as ssc:LinearTransformation; OMSimulator "
                    "ignores it (it converts by connector units only)", scenario.name)
    if scenario.events:
        log.warning("%s: events are kept for `elevator-cosim run` only; other tools ignore them", scenario.name)


def system_structure(scenario: Scenario, descriptions: dict[str, Any]) -> ET.ElementTree:
    """The ``SystemStructure.ssd`` tree of a scenario.

    Parameters
    ----------
    scenario : Scenario
        Validated scenario.
    descriptions : dict
        Component name -> FMPy ``ModelDescription`` of its FMU.
    """
    exp = scenario.experiment
    bad = [c.name for c in scenario.components if not _IDENT.fullmatch(c.name)]
    if bad:
        raise ValueError(f"components: names {bad} are not identifiers ([A-Za-z_][A-Za-z0-9_]*), "
                         "which SSP tools such as OMSimulator require")
    root = ET.Element(_q("ssd:SystemStructureDescription"), version="1.0", name=_model_name(scenario.name))
    system = ET.SubElement(root, _q("ssd:System"), name=SYSTEM_NAME)
    elements = ET.SubElement(system, _q("ssd:Elements"))
    used_units: set[str] = set()
    for comp in scenario.components:
        md = descriptions[comp.name]
        comp_el = ET.SubElement(elements, _q("ssd:Component"), name=comp.name,
                                source=f"resources/{comp.name}.fmu", type="application/x-fmu-sharedlibrary")
        if _model_exchange(comp, md):  # SSP 1.0's attribute for which interface of the FMU runs
            comp_el.set("implementation", "ModelExchange")
        _connectors(comp_el, md, comp.parameters, used_units)
        _parameter_bindings(comp_el, md, comp.parameters)
        if comp.step_multiple != 1:
            ann = _annotation(comp_el, "ssd", OSP_ANNOTATION)
            ET.SubElement(ann, _q("osp:StepSizeHint"), value=repr(exp.step * comp.step_multiple))
    connections = ET.SubElement(system, _q("ssd:Connections"))
    for c in scenario.connections:
        conn = ET.SubElement(connections, _q("ssd:Connection"), startElement=c.source.component,
                             startConnector=c.source.variable, endElement=c.target.component,
                             endConnector=c.target.variable)
        if c.factor != 1.0 or c.offset != 0.0:
            ET.SubElement(conn, _q("ssc:LinearTransformation"), factor=repr(c.factor), offset=repr(c.offset))
    _system_annotations(system, scenario, descriptions)
    _units_element(root, used_units)
    default = ET.SubElement(root, _q("ssd:DefaultExperiment"), startTime=repr(exp.start), stopTime=repr(exp.stop))
    algorithm = ET.SubElement(_annotation(default, "ssd", OSP_ANNOTATION), _q("osp:Algorithm"))
    ET.SubElement(algorithm, _q("osp:FixedStepAlgorithm"), baseStepSize=repr(exp.step))
    ET.indent(root)
    return ET.ElementTree(root)


def export_ssp(scenario: Scenario, out_path: str | Path) -> Path:
    """Write ``scenario`` as an SSP 1.0 archive (``SystemStructure.ssd`` + ``resources/<component>.fmu``).

    Parameters
    ----------
    scenario : Scenario
        A validated scenario (its FMUs are resolved and copied; builtins are built if needed).
    out_path : str or Path
        The ``.ssp`` file to write (parents are created).

    Returns
    -------
    Path
        ``out_path``.

    Raises
    ------
    ValueError
        For a scenario with input tables (SSP 1.0 cannot carry them).
    """
    if scenario.inputs:
        raise ValueError(f"inputs: SSP 1.0 has no input tables, so {len(scenario.inputs)} [[inputs]] table(s) "
                         "cannot be exported; remove them (and drive those inputs by parameters or events) "
                         "or run the scenario with `elevator-cosim run`")
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    paths = {c.name: resolve_fmu(scenario, c) for c in scenario.components}
    descriptions = {name: fmi2_view(read_description(path)) for name, path in paths.items()}  # FMI 3.0: elements
    tree = system_structure(scenario, descriptions)
    _warn_foreign_semantics(scenario, descriptions)
    partial = out.with_name(f".{out.name}.partial")
    with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr(SSD_NAME, ET.tostring(tree.getroot(), encoding="UTF-8", xml_declaration=True))
        for name, path in paths.items():
            # FMUs are already compressed; storing them saves time and nothing else.
            zf.write(path, f"resources/{name}.fmu", compress_type=zipfile.ZIP_STORED)
    partial.replace(out)
    log.info("wrote %s (%d components)", out, len(paths))
    return out


# --------------------------------------------------------------------------- import


def _attr_float(el: ET.Element | None, name: str, default: float | None = None) -> float | None:
    if el is None or el.get(name) is None:
        return default
    return float(el.get(name))


def _parse_value(el: ET.Element) -> Any:
    kind = el.tag.rsplit("}", 1)[-1]
    text = el.get("value")
    if text is None:
        raise ValueError(f"ssv:{kind} without a value")
    if kind == "Real":
        return float(text)
    if kind == "Integer":
        return int(text)
    if kind == "Enumeration":  # SSV 1.0: the item's name; some tools write its value
        return int(text) if re.fullmatch(r"[+-]?\d+", text.strip()) else text
    if kind == "Boolean":
        return text.strip().lower() in ("true", "1")
    return text


def _parameter_set(pset: ET.Element) -> dict[str, Any]:
    values: dict[str, Any] = {}
    for param in pset.iterfind("ssv:Parameters/ssv:Parameter", NS):
        children = [c for c in param if c.tag.startswith(f"{{{NS['ssv']}}}")]
        if children:
            values[param.get("name")] = _parse_value(children[0])
    return values


def _external(base: Path, source: str, tag: str, what: str) -> ET.Element:
    """The root ``tag`` element of an external ``.ssv`` / ``.ssm`` file (relative to the SSD's folder)."""
    path = base / source
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise ValueError(f"cannot read the {what} {source!r}: {exc}") from None
    if root.tag != _q(tag):
        found = root.find(tag, NS)
        if found is None:
            raise ValueError(f"{source!r} is not an {tag} file")
        root = found
    return root


def _mapped(values: dict[str, Any], mapping: ET.Element | None) -> dict[str, Any]:
    """Apply an ``ssm:ParameterMapping``: rename (``source`` -> ``target``) and transform values.

    Unmapped parameters keep their names (SSP 1.0). A ``ssc:LinearTransformation``
    applies to Real values, the ``*MappingTransformation`` elements map values
    (``ssc:MapEntry source/target``).
    """
    if mapping is None:
        return values
    out = dict(values)
    for entry in mapping.iterfind("ssm:MappingEntry", NS):
        source, target = entry.get("source"), entry.get("target")
        if source not in values or not target:
            continue
        value = out.pop(source)
        lt = entry.find("ssc:LinearTransformation", NS)
        if lt is not None and isinstance(value, float):
            value = _attr_float(lt, "factor", 1.0) * value + _attr_float(lt, "offset", 0.0)
        for kind in ("Boolean", "Integer", "Enumeration"):
            table = entry.find(f"ssc:{kind}MappingTransformation", NS)
            if table is not None:
                pairs = {e.get("source"): e.get("target") for e in table.iterfind("ssc:MapEntry", NS)}
                key = _fmt(value)
                if key in pairs:
                    value = _parse_value(ET.Element(_q(f"ssv:{kind}"), value=pairs[key]))
        out[target] = value
    return out


def _bindings(el: ET.Element, base: Path) -> dict[str, Any]:
    """Every value the element's ``ssd:ParameterBindings`` give, by (prefixed, mapped) name."""
    values: dict[str, Any] = {}
    for binding in el.iterfind("ssd:ParameterBindings/ssd:ParameterBinding", NS):
        source = binding.get("source")
        if source:
            pset = _external(base, source, "ssv:ParameterSet", "parameter set")
        else:
            pset = binding.find("ssd:ParameterValues/ssv:ParameterSet", NS)
        if pset is None:
            continue
        found = _parameter_set(pset)
        mapping_el = binding.find("ssd:ParameterMapping", NS)
        mapping = None
        if mapping_el is not None:
            mapping = (_external(base, mapping_el.get("source"), "ssm:ParameterMapping", "parameter mapping")
                       if mapping_el.get("source") else mapping_el.find("ssm:ParameterMapping", NS))
        prefix = binding.get("prefix", "")
        values.update({prefix + name: value for name, value in _mapped(found, mapping).items()})
    return values


def _annotations_of(parent: ET.Element | None, kind: str) -> list[ET.Element]:
    if parent is None:
        return []
    return [a for a in parent.iterfind("ssd:Annotations/ssc:Annotation", NS) if a.get("type") == kind]


def _osp(parent: ET.Element | None, path: str) -> ET.Element | None:
    for ann in _annotations_of(parent, OSP_ANNOTATION):
        found = ann.find(path, NS)
        if found is not None:
            return found
    return None


def _oms_step(system: ET.Element) -> float | None:
    """``oms:FixedStepMaster/@stepSize`` of a system (with or without the ``oms:Annotations`` wrapper)."""
    for ann in _annotations_of(system, OMS_ANNOTATION):
        for path in ("oms:Annotations/oms:SimulationInformation/oms:FixedStepMaster",
                     "oms:SimulationInformation/oms:FixedStepMaster"):
            step = _attr_float(ann.find(path, NS), "stepSize")
            if step is not None:
                return step
    return None


def _ours(root: ET.Element) -> ET.Element | None:
    # On the system since OMSimulator support; at the SSD's top level in older exports.
    for path in ("ssd:System/ssd:Annotations/ssc:Annotation", "ssd:Annotations/ssc:Annotation"):
        for ann in root.iterfind(path, NS):
            if ann.get("type") == OUR_ANNOTATION:
                return ann.find("ec:Scenario", NS)
    return None


def _event_value(text: str, kind: str) -> Any:
    if kind == "bool":
        return text == "true"
    if kind == "int":
        return int(text)
    if kind == "float":
        return float(text)
    return text


def _apply_ours(data: dict[str, Any], el: ET.Element | None) -> None:
    if el is None:
        # Foreign SSP: libcosim's semantics (Jacobi), every output recorded.
        data["experiment"]["algorithm"] = "jacobi"
        return
    exp = data["experiment"]
    exp["algorithm"] = el.get("algorithm", "jacobi")
    exp["extrapolation"] = el.get("extrapolation", "hold")
    exp["fixed_point"] = el.get("fixedPoint", "false") == "true"
    exp["max_iterations"] = int(el.get("maxIterations", "20"))
    exp["fixed_point_tolerance"] = float(el.get("tolerance", "1e-10"))
    if el.get("name"):
        data["name"] = el.get("name")
    outputs = el.find("ec:Outputs", NS)
    if outputs is not None:
        data["outputs"] = {"variables": [v.get("name") for v in outputs.iterfind("ec:Variable", NS)]}
        if outputs.get("interval") is not None:
            data["outputs"]["interval"] = float(outputs.get("interval"))
    for par in el.iterfind("ec:StartValueParameters/ec:Parameter", NS):
        comp = next((c for c in data["components"] if c["name"] == par.get("component")), None)
        if comp is not None:
            comp.setdefault("parameters", {})[par.get("name")] = par.get("value")
    for tol in el.iterfind("ec:Tolerance", NS):
        comp = next((c for c in data["components"] if c["name"] == tol.get("component")), None)
        if comp is not None:
            comp["tolerance"] = float(tol.get("value"))
    for me in el.iterfind("ec:ModelExchange", NS):
        comp = next((c for c in data["components"] if c["name"] == me.get("component")), None)
        if comp is not None:
            for key, convert in (("solver", str), ("max_step", float), ("substeps", int)):
                if me.get(key) is not None:
                    comp[key] = convert(me.get(key))
    data["events"] = [
        {"time": float(ev.get("time")), "target": ev.get("target"),
         ev.get("action"): _event_value(ev.get("value"), ev.get("type", "float"))}
        for ev in el.iterfind("ec:Events/ec:Event", NS)
    ]


def _ssd_path(path: Path, extract_dir: Path | None) -> Path:
    if path.is_dir():
        return path / SSD_NAME
    if path.suffix.lower() == ".ssd":
        return path
    folder = extract_dir if extract_dir is not None else Path(tempfile.mkdtemp(prefix="elevator-cosim-ssp-"))
    folder.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(path) as zf:
        for member in zf.namelist():
            target = (folder / member).resolve()
            if not target.is_relative_to(folder.resolve()):
                raise ValueError(f"{path}: archive member {member!r} points outside the archive")
        zf.extractall(folder)
    return folder / SSD_NAME


Node = tuple[bool, str, str]  # (is a component, element path, connector)


class _Flattener:
    """Flattens an SSD's (nested) systems into components, connections and parameter values.

    A nested system's elements are named by their path joined with ``.``
    (``sub.gain``); connections through system connectors are followed from
    each component output (the SSD's connector kind; tools write connections
    in either direction) to the component inputs they reach, composing their
    linear transformations; a value bound to a system's parameter connector
    reaches the component parameters connected to it. Bindings of an enclosing
    system override an inner one's.
    """

    def __init__(self, base: Path) -> None:
        self.base = base
        self.components: dict[str, dict[str, Any]] = {}
        self.systems: list[ET.Element] = []
        self.edges: list[tuple[Node, Node, float, float]] = []
        self.port_values: dict[Node, Any] = {}
        self.kinds: dict[tuple[str, str], str] = {}  # (component, connector) -> the SSD's kind

    def walk(self, system: ET.Element, path: str) -> None:
        self.systems.append(system)
        for el in system.find("ssd:Elements", NS) if system.find("ssd:Elements", NS) is not None else ():
            name = self._identifier(el.get("name", ""))
            if name != el.get("name"):
                log.info("SSD element %r is called %r here (component names are identifiers)", el.get("name"), name)
            full = f"{path}.{name}" if path else name
            if el.tag == _q("ssd:System"):
                self.walk(el, full)
            elif el.tag == _q("ssd:Component"):
                self._component(el, full)
        for conn in system.iterfind("ssd:Connections/ssd:Connection", NS):
            lt = conn.find("ssc:LinearTransformation", NS)
            factor, offset = _attr_float(lt, "factor", 1.0), _attr_float(lt, "offset", 0.0)
            self.edges.append((self._node(path, conn.get("startElement"), conn.get("startConnector")),
                               self._node(path, conn.get("endElement"), conn.get("endConnector")), factor, offset))
        self._bind(path, _bindings(system, self.base))

    @staticmethod
    def _identifier(name: str) -> str:
        """``name`` as an identifier (SSP tools allow ``sub-system``; scenario names are identifiers)."""
        ident = re.sub(r"[^A-Za-z0-9_]", "_", name) or "_"
        return ident if _IDENT.fullmatch(ident) else f"_{ident}"

    def _component(self, el: ET.Element, full: str) -> None:
        """One ``ssd:Component`` as a component entry (its ``implementation`` as ``interface``)."""
        kind = el.get("type", "application/x-fmu-sharedlibrary")
        if kind != "application/x-fmu-sharedlibrary":
            raise ValueError(f"component {full!r} is of type {kind!r}; only FMUs (application/x-fmu-sharedlibrary) "
                             "can be run, not nested SSPs")
        for conn in el.iterfind("ssd:Connectors/ssd:Connector", NS):
            self.kinds[(full, conn.get("name", ""))] = conn.get("kind", "")
        entry: dict[str, Any] = {"name": full, "fmu": str((self.base / el.get("source", "")).resolve())}
        implementation = el.get("implementation", "any")  # SSP 1.0: any, CoSimulation, ModelExchange
        if implementation in _IMPLEMENTATIONS:
            entry["interface"] = _IMPLEMENTATIONS[implementation]
        hint = _attr_float(_osp(el, "osp:StepSizeHint"), "value")
        if hint is not None:
            entry["step_hint"] = hint
        params = _bindings(el, self.base)
        if params:
            entry["parameters"] = params
        self.components[full] = entry

    def _node(self, path: str, element: str | None, connector: str | None) -> Node:
        if not element:  # the enclosing system's own connector
            return (False, path, connector or "")
        element = self._identifier(element)
        full = f"{path}.{element}" if path else element
        return (full in self.components, full, connector or "")

    def _bind(self, path: str, values: dict[str, Any]) -> None:
        """System-level values: ``element.connector`` names reach components, others the system's connectors."""
        for name, value in values.items():
            full = f"{path}.{name}" if path else name
            comp = max((c for c in self.components if full.startswith(c + ".")), key=len, default=None)
            if comp is not None:
                self.components[comp].setdefault("parameters", {})[full[len(comp) + 1:]] = value
            else:
                self.port_values[(False, path, name)] = value

    def _neighbours(self, node: Node) -> Iterable[tuple[Node, float, float]]:
        """Nodes joined to ``node`` and the transformation towards them (tools write either direction)."""
        for start, end, f, o in self.edges:
            if start == node:
                yield end, f, o
            elif end == node:
                yield start, (1.0 / f if f else 1.0), (-o / f if f else 0.0)

    def _reach(self, node: Node) -> list[tuple[Node, float, float]]:
        """Component connectors reached from ``node`` through system connectors, with the composed
        ``value -> factor * value + offset``."""
        out, seen, todo = [], {node}, [(node, 1.0, 0.0)]
        while todo:
            current, factor, offset = todo.pop()
            for other, f, o in self._neighbours(current):
                if other in seen:
                    continue
                seen.add(other)
                composed = (f * factor, f * offset + o)
                if other[0]:
                    out.append((other, *composed))
                else:
                    todo.append((other, *composed))
        return out

    def _is_source(self, node: Node) -> bool:
        kind = self.kinds.get((node[1], node[2]))
        if kind is not None:
            return kind in ("output", "calculatedParameter")
        return any(start == node for start, _e, _f, _o in self.edges)  # undeclared: as written

    def connections(self) -> list[dict[str, Any]]:
        """Component-to-component connections, from each output; values bound to system connectors
        carried to the component parameters they reach."""
        nodes = list(dict.fromkeys(n for start, end, _f, _o in self.edges for n in (start, end)))
        out = []
        for node in nodes:
            if node[0] and self._is_source(node):
                for end, factor, offset in self._reach(node):
                    if self._is_source(end):
                        continue
                    entry = {"from": f"{node[1]}.{node[2]}", "to": f"{end[1]}.{end[2]}"}
                    if factor != 1.0 or offset != 0.0:
                        entry.update(factor=factor, offset=offset)
                    out.append(entry)
            elif not node[0] and node in self.port_values:
                value = self.port_values[node]
                for end, factor, offset in self._reach(node):
                    if not self._is_source(end):
                        v = factor * value + offset if isinstance(value, float) else value
                        self.components[end[1]].setdefault("parameters", {})[end[2]] = v
        return out


def _base_step(flat: _Flattener, default: ET.Element | None, given: dict[str, Any]) -> tuple[float | None, str]:
    """The base step and where it came from, in the documented order."""
    if given.get("step") is not None:
        return float(given["step"]), "--set experiment.step"
    for system in flat.systems:
        step = _oms_step(system)
        if step is not None:
            return step, "oms:FixedStepMaster"
    step = _attr_float(_osp(default, "osp:Algorithm/osp:FixedStepAlgorithm"), "baseStepSize")
    if step is not None:
        return step, "osp:FixedStepAlgorithm"
    steps = [d.stepSize for d in _fmu_experiments(flat) if d is not None and d.stepSize is not None]
    if steps:
        if len(set(steps)) > 1:
            log.warning("the FMUs' DefaultExperiment step sizes differ (%s); the smallest is the base step",
                        ", ".join(sorted({f"{float(x):g}" for x in steps})))
        return min(float(x) for x in steps), "the FMUs' DefaultExperiment"
    return None, ""


def _fmu_experiments(flat: _Flattener) -> list[Any]:
    out = []
    for entry in flat.components.values():
        try:
            out.append(read_description(Path(entry["fmu"])).defaultExperiment)
        except FMUError:  # reported by validation, with the component's key
            out.append(None)
    return out


def scenario_dict_from_ssd(ssd: Path, experiment: dict[str, Any] | None = None) -> dict[str, Any]:
    """Scenario data (as from TOML) of a ``SystemStructure.ssd``; FMU paths absolute.

    Parameters
    ----------
    ssd : Path
    experiment : dict, optional
        ``start``/``stop``/``step`` given by the user (``--set experiment.step=...``);
        they come first.

    Raises
    ------
    ScenarioError
        No base step anywhere (one line asking for ``--set experiment.step``),
        or an SSD this importer cannot read (its message says what).
    """
    given = dict(experiment or {})
    try:
        root = ET.parse(ssd).getroot()
    except ET.ParseError as exc:
        raise ScenarioError([Problem("", f"not an SSD (XML error: {exc})")], ssd) from None
    top = root.find("ssd:System", NS)
    if top is None:
        raise ScenarioError([Problem("System", "the SSD has no ssd:System")], ssd)
    flat = _Flattener(ssd.parent)
    try:
        flat.walk(top, "")
        connections = flat.connections()
    except ValueError as exc:
        raise ScenarioError([Problem("System", str(exc))], ssd) from None
    default = root.find("ssd:DefaultExperiment", NS)
    step, origin = _base_step(flat, default, given)
    if step is None:
        raise ScenarioError([Problem("DefaultExperiment", "the base step is unknown (no oms:FixedStepMaster "
                                     "stepSize, no osp:FixedStepAlgorithm baseStepSize, no FMU DefaultExperiment "
                                     "stepSize): give it with --set experiment.step=SECONDS")], ssd)
    log.info("%s: base step %g s from %s", ssd.name, step, origin)
    experiment_data: dict[str, Any] = {"start": _attr_float(default, "startTime", 0.0), "step": step}
    stop = _attr_float(default, "stopTime")
    if stop is None:
        stops = [float(d.stopTime) for d in _fmu_experiments(flat) if d is not None and d.stopTime is not None]
        stop = max(stops) if stops else None
    if stop is not None:
        experiment_data["stop"] = stop
    experiment_data.update({k: v for k, v in given.items() if k in ("start", "stop")})
    name = re.sub(r"[^A-Za-z0-9_.-]", "_", root.get("name") or ssd.parent.name) or "ssp"
    components = []
    for entry in flat.components.values():
        hint = entry.pop("step_hint", None)
        if hint is not None:
            entry["step_multiple"] = max(1, int(round(hint / step)))
        components.append(entry)
    data = {"name": name, "experiment": experiment_data, "components": components, "connections": connections}
    _apply_ours(data, _ours(root))
    return data


def import_ssp(path: str | Path, extract_dir: str | Path | None = None,
               experiment: dict[str, Any] | None = None) -> Scenario:
    """Read an SSP (``.ssp`` archive, ``.ssd`` file or extracted folder) as a :class:`Scenario`.

    Parameters
    ----------
    path : str or Path
    extract_dir : str or Path, optional
        Where to unpack an archive (default: a new temporary folder, left in
        place because the scenario's FMU paths point into it).
    experiment : dict, optional
        ``start``/``stop``/``step`` the user gives (``--set experiment.step=...``),
        used before anything the SSD says (see :func:`scenario_dict_from_ssd`).

    Returns
    -------
    Scenario
        Phase-a validated; component ``fmu`` fields are absolute paths.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no such SSP: {path}")
    ssd = _ssd_path(path, Path(extract_dir) if extract_dir is not None else None)
    if not ssd.is_file():
        raise ScenarioError([Problem("", f"no {SSD_NAME} in the SSP")], path)
    data = scenario_dict_from_ssd(ssd, experiment)
    return scenario_from_dict(data, source=ssd, display=path)
