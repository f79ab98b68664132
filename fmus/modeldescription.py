"""Post-processing of the modelDescription.xml written by pythonfmu 0.7.0.

pythonfmu emits no units, no ``ModelStructure/InitialUnknowns`` and no
``dependencies`` (defect 1: ``fmpy validate`` rejects every FMU with outputs).
:func:`complete_model_description` rewrites the XML from the FMU's
:class:`~fmus._runtime.VarSpec` declarations:

* ``UnitDefinitions`` with SI base-unit exponents for every unit used, and a
  ``unit`` attribute on every Real variable that has one;
* a description on every variable; the declared ``min``/``max``; for what
  FMI 2.0 cannot declare (a String's allowed values, rules between
  parameters) an ``Annotations/Tool name="org.elevator-cosim.constraints"``
  element holding one ``Constraints`` element with ``Choice`` and ``Rule`` children;
* ``ModelStructure/Outputs``: every output with its ``dependencies`` on
  inputs. Outputs of these FMUs change only in ``doStep`` (they are the state
  at the end of the step; inputs set before ``doStep`` are used inside it), so
  declaring no dependency is exact; an FMU may declare a superset (e.g.
  ``RailExcitation`` declares ``z`` so that masters step the position source
  first);
* ``ModelStructure/InitialUnknowns``: every output, without a
  ``dependencies`` attribute (= may depend on all knowns: the parameters and
  the inputs set before ``exitInitializationMode``);
* ``generationTool``, a deterministic ``guid`` and a ``VendorAnnotations``
  record of the project version and source hash.
"""

from __future__ import annotations

import uuid
import xml.etree.ElementTree as ET
from typing import Any, Mapping, Sequence

from fmus._runtime import VarSpec

TOOL_NAME = "elevator-cosim"
#: tool name of the per-variable constraint annotations (read by ``cosim.description``)
CONSTRAINTS_TOOL = "org.elevator-cosim.constraints"
_GUID_NAMESPACE = uuid.UUID("6f1c4f8e-5b0e-4f55-9a53-3f1d2c7d0e11")

#: unit symbol -> SI base-unit exponents (FMI 2.0 BaseUnit attributes)
UNITS: dict[str, dict[str, int]] = {
    "1": {},
    "s": {"s": 1},
    "m": {"m": 1},
    "m2": {"m": 2},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "m/s3": {"m": 1, "s": -3},
    "rad": {"rad": 1},
    "rad/s2": {"rad": 1, "s": -2},
    "kg": {"kg": 1},
    "kg/m3": {"kg": 1, "m": -3},
    "kg.m2": {"kg": 1, "m": 2},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "N/m": {"kg": 1, "s": -2},
    "N.s/m": {"kg": 1, "s": -1},
    "Pa": {"kg": 1, "m": -1, "s": -2},
}

# Order of the optional children of fmiModelDescription in the FMI 2.0 schema.
_CHILD_ORDER = ("ModelExchange", "CoSimulation", "UnitDefinitions", "TypeDefinitions", "LogCategories",
                "DefaultExperiment", "VendorAnnotations", "ModelVariables", "ModelStructure")


class ModelDescriptionError(ValueError):
    """The pythonfmu XML and the variable declarations do not match."""


def deterministic_guid(model_name: str, source_hash: str) -> str:
    """GUID derived from the model name and the source hash (same sources, same GUID)."""
    return "{" + str(uuid.uuid5(_GUID_NAMESPACE, f"{model_name}:{source_hash}")) + "}"


def complete_model_description(xml: bytes, specs: Sequence[VarSpec], build_info: Mapping[str, Any],
                               output_dependencies: Mapping[str, Sequence[str]]) -> bytes:
    """Return the completed modelDescription.

    Parameters
    ----------
    xml : bytes
        modelDescription.xml as written by pythonfmu.
    specs : sequence of VarSpec
        The FMU's variable declarations (all of them, any order).
    build_info : mapping
        ``version``, ``source_hash``, ``components_hash``, ``module_prefix``,
        ``pythonfmu_version``.
    output_dependencies : mapping
        Output name -> names of the inputs it is declared to depend on.

    Returns
    -------
    bytes
        UTF-8 XML.

    Raises
    ------
    ModelDescriptionError
        If a variable has no declaration or a unit is unknown.
    """
    root = ET.fromstring(xml)
    by_name = {spec.name: spec for spec in specs}
    variables = root.find("ModelVariables")
    if variables is None:
        raise ModelDescriptionError("modelDescription has no ModelVariables")
    index = _annotate_variables(variables, by_name)
    _set_header(root, build_info)
    _replace(root, "UnitDefinitions", _unit_definitions(by_name.values()))
    _replace(root, "VendorAnnotations", _vendor_annotations(build_info))
    _replace(root, "ModelStructure", _model_structure(index, by_name, output_dependencies))
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"


def _annotate_variables(variables: ET.Element, by_name: Mapping[str, VarSpec]) -> dict[str, int]:
    """Add descriptions and units; return name -> 1-based ModelVariables index."""
    index: dict[str, int] = {}
    for i, element in enumerate(variables.findall("ScalarVariable"), start=1):
        name = element.get("name")
        spec = by_name.get(name)
        if spec is None:
            raise ModelDescriptionError(f"variable {name!r} has no VarSpec declaration")
        index[name] = i
        element.set("description", spec.description)
        type_element = element.find(spec.type)
        if type_element is None:
            raise ModelDescriptionError(f"variable {name!r} is not of type {spec.type}")
        if spec.type == "Real" and type_element.get("start") is not None:
            # exact shortest round-trip form of the declared default: pythonfmu's %.16g
            # writes 0.0005999999999999999 for 6e-4 and truncates 1/0.7 to 1.428571428571429
            type_element.set("start", repr(float(spec.start)))
        if spec.unit is not None:
            if spec.unit not in UNITS:
                raise ModelDescriptionError(f"variable {name!r}: unit {spec.unit!r} not in UNITS")
            type_element.set("unit", spec.unit)
        _set_bounds(type_element, spec)
        _constraints(element, spec)
    missing = sorted(set(by_name) - set(index))
    if missing:
        raise ModelDescriptionError(f"declared but not registered: {missing}")
    return index


def _set_bounds(type_element: ET.Element, spec: VarSpec) -> None:
    """FMI ``min``/``max`` attributes (declared range, inclusive)."""
    for attr in ("min", "max"):
        value = getattr(spec, attr)
        if value is None:
            continue
        if spec.type not in ("Real", "Integer"):
            raise ModelDescriptionError(f"variable {spec.name!r}: {attr} on a {spec.type} variable")
        type_element.set(attr, repr(float(value)) if spec.type == "Real" else str(int(value)))


def _constraints(element: ET.Element, spec: VarSpec) -> None:
    """Allowed String values and parameter rules, as a per-variable annotation (FMI 2.0 has no field)."""
    if not spec.choices and not spec.rules:
        return
    annotations = ET.SubElement(element, "Annotations")
    tool = ET.SubElement(annotations, "Tool", name=CONSTRAINTS_TOOL)
    # the FMI 2.0 schema allows one child element under Tool
    constraints = ET.SubElement(tool, "Constraints")
    for value in spec.choices:
        ET.SubElement(constraints, "Choice", value=str(value))
    for test, message in spec.rules:
        ET.SubElement(constraints, "Rule", test=test, message=message)


def _set_header(root: ET.Element, info: Mapping[str, Any]) -> None:
    root.set("generationTool", f"{TOOL_NAME} {info['version']} (PythonFMU {info['pythonfmu_version']})")
    root.set("guid", deterministic_guid(root.get("modelName", ""), info["source_hash"]))


def _unit_definitions(specs: Sequence[VarSpec] | Any) -> ET.Element:
    node = ET.Element("UnitDefinitions")
    for unit in sorted({spec.unit for spec in specs if spec.unit is not None}):
        unit_node = ET.SubElement(node, "Unit", name=unit)
        ET.SubElement(unit_node, "BaseUnit", {k: str(v) for k, v in UNITS[unit].items()})
    return node


def _vendor_annotations(info: Mapping[str, Any]) -> ET.Element:
    node = ET.Element("VendorAnnotations")
    tool = ET.SubElement(node, "Tool", name=TOOL_NAME)
    ET.SubElement(tool, "Build", {
        "version": str(info["version"]),
        "sourceHash": str(info["source_hash"]),
        "componentsHash": str(info["components_hash"]),
        "modulePrefix": str(info["module_prefix"]),
    })
    return node


def _model_structure(index: Mapping[str, int], by_name: Mapping[str, VarSpec],
                     output_dependencies: Mapping[str, Sequence[str]]) -> ET.Element:
    node = ET.Element("ModelStructure")
    outputs = [name for name in index if by_name[name].causality == "output"]
    if not outputs:
        return node
    outputs_node = ET.SubElement(node, "Outputs")
    for name in outputs:
        deps = output_dependencies.get(name, ())
        for dep in deps:
            if by_name.get(dep) is None or by_name[dep].causality != "input":
                raise ModelDescriptionError(f"output {name!r} depends on {dep!r}, which is not an input")
        ET.SubElement(outputs_node, "Unknown", index=str(index[name]),
                      dependencies=" ".join(str(index[dep]) for dep in deps))
    initial = ET.SubElement(node, "InitialUnknowns")
    for name in outputs:
        ET.SubElement(initial, "Unknown", index=str(index[name]))
    return node


def _replace(root: ET.Element, tag: str, new: ET.Element) -> None:
    """Put ``new`` in place of ``root``'s ``tag`` child, at its schema position."""
    old = root.find(tag)
    if old is not None:
        root.remove(old)
    rank = _CHILD_ORDER.index(tag)
    position = 0
    for i, child in enumerate(list(root)):
        if child.tag in _CHILD_ORDER and _CHILD_ORDER.index(child.tag) < rank:
            position = i + 1
    root.insert(position, new)


# ---------------------------------------------------------------------- FMI 3.0
#: name of the independent variable FMI 3.0 requires (served by the bridge, fmus._bridge.Instance3)
TIME_VARIABLE = "time"
_FMI3_TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"}
_FMI3_COSIMULATION = ("modelIdentifier", "needsExecutionTool", "canBeInstantiatedOnlyOncePerProcess",
                      "canHandleVariableCommunicationStepSize")
_FMI3_VARIABLE_ATTRIBUTES = ("name", "valueReference", "description", "causality", "variability", "initial")
_FMI3_TYPE_ATTRIBUTES = ("unit", "min", "max")


def fmi3_model_description(xml: bytes) -> tuple[bytes, int]:
    """The FMI 3.0 modelDescription of an FMU whose completed FMI 2.0 one is ``xml``.

    Same variables (names, value references, causality, variability, start values,
    units, ranges, constraint annotations), typed ``Float64``/``Int32``/``Boolean``/
    ``String``; the GUID becomes the ``instantiationToken``; ``ModelStructure`` lists
    ``Output`` (with the same dependencies, as value references) and
    ``InitialUnknown`` elements; the build record moves from ``VendorAnnotations``
    to ``Annotations``. FMI 3.0 requires an independent variable: ``time`` is added
    with the next free value reference.

    Parameters
    ----------
    xml : bytes
        Output of :func:`complete_model_description`.

    Returns
    -------
    tuple of (bytes, int)
        UTF-8 XML and the value reference of ``time``.
    """
    old = ET.fromstring(xml)
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "3.0", "modelName": old.get("modelName", ""), "description": old.get("description", ""),
        "generationTool": old.get("generationTool", ""), "instantiationToken": old.get("guid", ""),
        "variableNamingConvention": old.get("variableNamingConvention", "flat")})
    cs = old.find("CoSimulation")
    new_cs = ET.SubElement(root, "CoSimulation", {k: cs.get(k) for k in _FMI3_COSIMULATION if cs.get(k) is not None})
    new_cs.set("canGetAndSetFMUState", cs.get("canGetAndSetFMUstate", "false"))
    new_cs.set("canSerializeFMUState", cs.get("canSerializeFMUstate", "false"))
    new_cs.set("hasEventMode", "false")
    for tag in ("UnitDefinitions", "LogCategories", "DefaultExperiment"):
        node = old.find(tag)
        if node is not None:
            root.append(node)
    _define_unit(root, "s")  # the unit of time
    for category in root.iterfind("LogCategories/Category"):
        category.set("description", category.get("description", "").replace("fmi2", "fmi3"))
    variables = ET.SubElement(root, "ModelVariables")
    by_index: dict[str, str] = {}
    vrs = []
    for i, element in enumerate(old.iterfind("ModelVariables/ScalarVariable"), start=1):
        by_index[str(i)] = element.get("valueReference")
        vrs.append(int(element.get("valueReference")))
        variables.append(_fmi3_variable(element))
    time_vr = max(vrs, default=-1) + 1
    variables.insert(0, ET.Element("Float64", {"name": TIME_VARIABLE, "valueReference": str(time_vr),
                                               "description": "simulation time", "causality": "independent",
                                               "variability": "continuous", "unit": "s"}))
    structure = ET.SubElement(root, "ModelStructure")
    for tag, new_tag in (("Outputs", "Output"), ("InitialUnknowns", "InitialUnknown")):
        for unknown in old.iterfind(f"ModelStructure/{tag}/Unknown"):
            attributes = {"valueReference": by_index[unknown.get("index")]}
            if unknown.get("dependencies") is not None:
                attributes["dependencies"] = " ".join(by_index[i] for i in unknown.get("dependencies").split())
            ET.SubElement(structure, new_tag, attributes)
    vendor = old.find("VendorAnnotations")
    if vendor is not None:
        annotations = ET.SubElement(root, "Annotations")
        for tool in vendor.iterfind("Tool"):
            annotation = ET.SubElement(annotations, "Annotation", type=tool.get("name", ""))
            annotation.extend(list(tool))
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n", time_vr


def _fmi3_variable(element: ET.Element) -> ET.Element:
    """One FMI 2.0 ``ScalarVariable`` as its FMI 3.0 typed variable element."""
    type_element = next(child for child in element if child.tag in _FMI3_TYPES)
    kind = type_element.tag
    new = ET.Element(_FMI3_TYPES[kind], {k: element.get(k) for k in _FMI3_VARIABLE_ATTRIBUTES
                                         if element.get(k) is not None})
    for attr in _FMI3_TYPE_ATTRIBUTES:
        if type_element.get(attr) is not None:
            new.set(attr, type_element.get(attr))
    tool_annotations = element.find("Annotations")
    if tool_annotations is not None:  # FMI 3.0: Annotations/Annotation type=... first
        annotations = ET.SubElement(new, "Annotations")
        for tool in tool_annotations.iterfind("Tool"):
            annotation = ET.SubElement(annotations, "Annotation", type=tool.get("name", ""))
            annotation.extend(list(tool))
    start = type_element.get("start")
    if start is not None:
        if kind == "String":
            ET.SubElement(new, "Start", value=start)
        else:
            new.set("start", start)
    return new


def _define_unit(root: ET.Element, unit: str) -> None:
    """Add ``unit`` to ``UnitDefinitions`` (kept sorted by name) unless it is there."""
    units = root.find("UnitDefinitions")
    if units is None:
        units = ET.Element("UnitDefinitions")
        root.insert(list(root).index(root.find("CoSimulation")) + 1, units)
    if any(u.get("name") == unit for u in units):
        return
    node = ET.Element("Unit", name=unit)
    ET.SubElement(node, "BaseUnit", {k: str(v) for k, v in UNITS[unit].items()})
    names = [u.get("name", "") for u in units]
    units.insert(sum(name < unit for name in names), node)
