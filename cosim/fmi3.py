"""FMI 3.0 variables as the master sees them: types mapped onto its kinds, arrays element-wise.

The master moves values through one float64 value space and knows three access kinds
(Real, Integer, Boolean; :data:`cosim.algorithm.KINDS`). An FMI 3.0 variable gets
:attr:`cosim.description.VariableInfo.type` of the kind it maps onto, exactly, and
keeps its own type in ``fmi_type``:

===========================================  =================  =====================
FMI 3.0 type                                  ``type`` (kind)    why
===========================================  =================  =====================
Float64, Float32                             ``Real``           a Float32 is widened exactly; set values round to Float32
Int8, UInt8, Int16, UInt16, Int32, UInt32    ``Integer``        every value is an exact float64
Boolean                                      ``Boolean``
Enumeration                                  ``Enumeration``    (Int64-valued items, moved as Integer)
String                                       ``String``
Int64, UInt64                                ``Int64``/``UInt64``  not every value is a float64: settable as parameters, never connected or recorded
Binary, Clock                                as is              not moved
===========================================  =================  =====================

The value range of the integer types narrower than Int32 (and of UInt32) becomes the
variable's ``min``/``max`` where it declares none, so ``validate`` refuses e.g. 300 for a UInt8.

Arrays
    An array variable ``x`` of shape ``(3,)`` appears as three variables ``x[1]``,
    ``x[2]``, ``x[3]``; a matrix ``A`` of shape ``(2, 3)`` as ``A[1,1]`` ... ``A[2,3]``,
    in the array's row-major order: FMI 2.0's structured names (one-based, comma
    separated, no spaces), so a scenario names an element as it names an FMI 2.0
    array element (``"comp.x[2]"``; literal names, see docs/scenario-format.md).
    The array itself is not a variable of the description. An element's
    ``value_reference`` is a *virtual* reference (:func:`element_ref`) that only
    :class:`cosim.slave3.Slave3` resolves into the array's reference and the
    element's position; its ``element`` field holds ``(position, size)``. The shape
    is the declared one (``Dimension/@start``, or the structural parameter's start):
    changing it in configuration mode is not supported.
"""

from __future__ import annotations

import copy
import itertools
from typing import Any, Callable

#: FMI 3.0 type -> the master's kind (``VariableInfo.type``); types not listed keep their name
KIND_OF = {
    "Float64": "Real", "Float32": "Real",
    "Int8": "Integer", "UInt8": "Integer", "Int16": "Integer", "UInt16": "Integer",
    "Int32": "Integer", "UInt32": "Integer",
    "Boolean": "Boolean", "String": "String", "Enumeration": "Enumeration",
}
#: inclusive value range of each FMI 3.0 integer type (Enumeration values are Int64)
INT_RANGE = {
    "Int8": (-2**7, 2**7 - 1), "UInt8": (0, 2**8 - 1), "Int16": (-2**15, 2**15 - 1), "UInt16": (0, 2**16 - 1),
    "Int32": (-2**31, 2**31 - 1), "UInt32": (0, 2**32 - 1), "Int64": (-2**63, 2**63 - 1),
    "UInt64": (0, 2**64 - 1), "Enumeration": (-2**63, 2**63 - 1),
}
#: integer types narrower than FMI 2.0's Integer (and UInt32): their range is a declared min/max
NARROW_RANGE = {t: INT_RANGE[t] for t in ("Int8", "UInt8", "Int16", "UInt16", "UInt32")}
#: the bits of a virtual reference above which the element's position (plus one) is kept
_ELEMENT_SHIFT = 32
_VR_MASK = (1 << _ELEMENT_SHIFT) - 1


def element_ref(value_reference: int, position: int) -> int:
    """The virtual reference of element ``position`` (0-based, row-major) of an array variable."""
    return value_reference | ((position + 1) << _ELEMENT_SHIFT)


def split_ref(ref: int) -> tuple[int, int | None]:
    """``(value reference, position)`` of a (virtual) reference; position ``None`` for a scalar."""
    position = (ref >> _ELEMENT_SHIFT) - 1
    return ref & _VR_MASK, (position if position >= 0 else None)


def element_names(name: str, shape: tuple[int, ...]) -> list[str]:
    """``x[1]`` ... of an array of ``shape``, row-major, one-based (FMI 2.0 structured names)."""
    return [f"{name}[{','.join(str(i + 1) for i in index)}]"
            for index in itertools.product(*(range(n) for n in shape))]


def _starts(start: Any, count: int) -> list[Any]:
    """Per-element start texts: FMI 3.0 writes an array's start as space-separated values."""
    if start is None:
        return [None] * count
    parts = str(start).split()
    if len(parts) == count:
        return parts
    return [parts[0] if len(parts) == 1 else None] * count


def expand(v: Any, make: Callable[..., Any]) -> list[Any]:
    """The master's variables for one FMPy FMI 3.0 ``ModelVariable`` ``v``.

    ``make(v, name=..., value_reference=..., type=..., fmi_type=..., start=..., element=...)``
    builds one :class:`cosim.description.VariableInfo` (the caller adds what FMI 2.0 and
    3.0 share: unit, range, items, annotations).
    """
    kind = KIND_OF.get(v.type, v.type)
    shape = tuple(getattr(v, "shape", ()) or ())
    vr = int(v.valueReference)
    if not shape:
        return [make(v, name=v.name, value_reference=vr, type=kind, fmi_type=v.type, start=v.start, element=None)]
    size = 1
    for n in shape:
        size *= int(n)
    starts = _starts(v.start, size)
    return [make(v, name=name, value_reference=element_ref(vr, k), type=kind, fmi_type=v.type, start=starts[k],
                 element=(k, size))
            for k, name in enumerate(element_names(v.name, shape))]


def names_of(v: Any) -> tuple[str, ...]:
    """The master's names of one FMPy variable (its elements for an array)."""
    shape = tuple(getattr(v, "shape", ()) or ())
    return tuple(element_names(v.name, shape)) if shape else (v.name,)


def output_dependencies(md: Any, inputs: tuple[str, ...]) -> dict[str, tuple[str, ...]]:
    """Direct-feedthrough inputs of each output (by the master's names), from ``ModelStructure/Output``.

    An array output's elements depend on what the array depends on, an array input counts
    as all its elements. No ``dependencies`` attribute, or an output not listed: all inputs.
    """
    input_set = set(inputs)
    deps: dict[str, tuple[str, ...]] = {}
    for unknown in md.outputs:
        if unknown.dependencies is None:
            names: tuple[str, ...] = inputs
        else:
            names = tuple(n for d in unknown.dependencies for n in names_of(d) if n in input_set)
        for element in names_of(unknown.variable):
            deps[element] = names
    for v in md.modelVariables:
        if v.causality == "output":
            for element in names_of(v):
                deps.setdefault(element, inputs)
    return deps


def fmi2_view(md: Any) -> Any:
    """FMPy's ``ModelDescription`` with FMI 3.0 variables as FMI 2.0-style scalars (``md`` itself for 2.0).

    For readers written against FMI 2.0 (the SSP export, :mod:`cosim.ssp`): each variable's
    ``type`` is its kind (:data:`KIND_OF`; Int64 ... keep their name), arrays are their
    elements (:func:`element_names`, per-element starts). The original is not changed.
    """
    if not str(md.fmiVersion).startswith("3."):
        return md
    view = copy.copy(md)
    view.modelVariables = []
    for v in md.modelVariables:
        names = names_of(v)
        starts = _starts(v.start, len(names)) if getattr(v, "shape", ()) else [v.start]
        for name, start in zip(names, starts):
            scalar = copy.copy(v)
            scalar.name, scalar.type, scalar.start = name, KIND_OF.get(v.type, v.type), start
            view.modelVariables.append(scalar)
    return view


__all__ = ["INT_RANGE", "fmi2_view", "KIND_OF", "element_names", "element_ref", "expand", "output_dependencies", "split_ref"]
