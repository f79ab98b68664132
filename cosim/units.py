"""Unit compatibility of connected variables.

A connection ``source -> target`` between variables with different units is
either converted (``target = factor*source + offset``) when both units are
known and have the same SI dimension, or refused. Two sources of knowledge are
used, in this order:

1. the FMUs' own ``UnitDefinitions`` (FMI 2.0 ``BaseUnit`` exponents, factor
   and offset), which is what the standard intends;
2. a small built-in table of the units this project meets (:data:`KNOWN_UNITS`),
   for FMUs that name units without defining them.

Units are compared by their SI dimension vector ``(kg, m, s, A, K, mol, cd, rad)``
and converted through SI: ``v_SI = factor*v + offset``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

#: Order of the exponents in :attr:`UnitInfo.dims` (FMI 2.0 ``BaseUnit`` attributes).
BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


@dataclass(frozen=True)
class UnitInfo:
    """A unit as an affine map to SI: ``v_SI = factor*v + offset``.

    Parameters
    ----------
    dims : tuple of int, shape (8,)
        Exponents of :data:`BASE_UNITS`.
    factor, offset : float
        Affine map to the SI unit of the same dimension.
    """

    dims: tuple[int, ...]
    factor: float = 1.0
    offset: float = 0.0


def _d(kg: int = 0, m: int = 0, s: int = 0, rad: int = 0) -> tuple[int, ...]:
    return (kg, m, s, 0, 0, 0, 0, rad)


_G_N = 9.80665  # standard gravity [m/s2]

#: Built-in unit table. ``g`` is the gram (as in FMI/Modelica), ``gn`` standard gravity.
KNOWN_UNITS: dict[str, UnitInfo] = {
    "1": UnitInfo(_d()),
    "s": UnitInfo(_d(s=1)),
    "ms": UnitInfo(_d(s=1), 1e-3),
    "min": UnitInfo(_d(s=1), 60.0),
    "h": UnitInfo(_d(s=1), 3600.0),
    "m": UnitInfo(_d(m=1)),
    "mm": UnitInfo(_d(m=1), 1e-3),
    "um": UnitInfo(_d(m=1), 1e-6),
    "cm": UnitInfo(_d(m=1), 1e-2),
    "km": UnitInfo(_d(m=1), 1e3),
    "m2": UnitInfo(_d(m=2)),
    "m3": UnitInfo(_d(m=3)),
    "kg": UnitInfo(_d(kg=1)),
    "g": UnitInfo(_d(kg=1), 1e-3),
    "t": UnitInfo(_d(kg=1), 1e3),
    "kg/m3": UnitInfo(_d(kg=1, m=-3)),
    "kg.m2": UnitInfo(_d(kg=1, m=2)),
    "m/s": UnitInfo(_d(m=1, s=-1)),
    "mm/s": UnitInfo(_d(m=1, s=-1), 1e-3),
    "km/h": UnitInfo(_d(m=1, s=-1), 1.0 / 3.6),
    "m/s2": UnitInfo(_d(m=1, s=-2)),
    "mm/s2": UnitInfo(_d(m=1, s=-2), 1e-3),
    "gn": UnitInfo(_d(m=1, s=-2), _G_N),
    "N": UnitInfo(_d(kg=1, m=1, s=-2)),
    "kN": UnitInfo(_d(kg=1, m=1, s=-2), 1e3),
    "N.m": UnitInfo(_d(kg=1, m=2, s=-2)),
    "kN.m": UnitInfo(_d(kg=1, m=2, s=-2), 1e3),
    "N/m": UnitInfo(_d(kg=1, s=-2)),
    "kN/m": UnitInfo(_d(kg=1, s=-2), 1e3),
    "N/mm": UnitInfo(_d(kg=1, s=-2), 1e3),
    "N.s/m": UnitInfo(_d(kg=1, s=-1)),
    "Pa": UnitInfo(_d(kg=1, m=-1, s=-2)),
    "kPa": UnitInfo(_d(kg=1, m=-1, s=-2), 1e3),
    "MPa": UnitInfo(_d(kg=1, m=-1, s=-2), 1e6),
    "GPa": UnitInfo(_d(kg=1, m=-1, s=-2), 1e9),
    "rad": UnitInfo(_d(rad=1)),
    "deg": UnitInfo(_d(rad=1), 3.141592653589793 / 180.0),
    "rad/s": UnitInfo(_d(s=-1, rad=1)),
    "deg/s": UnitInfo(_d(s=-1, rad=1), 3.141592653589793 / 180.0),
    "rad/s2": UnitInfo(_d(s=-2, rad=1)),
    "deg/s2": UnitInfo(_d(s=-2, rad=1), 3.141592653589793 / 180.0),
    "Hz": UnitInfo(_d(s=-1)),
}

# Spellings seen in FMUs from other tools, mapped to the table's names.
_ALIASES = {
    "m/s^2": "m/s2", "m/s**2": "m/s2", "rad/s^2": "rad/s2", "N*m": "N.m", "Nm": "N.m",
    "kN*m": "kN.m", "kg*m2": "kg.m2", "kg.m^2": "kg.m2", "kg/m^3": "kg/m3", "N*s/m": "N.s/m",
    "m^2": "m2", "m^3": "m3", "kmh": "km/h", "kph": "km/h", "µm": "um", "-": "1",
}


def unit_definitions_from_model(model_description: object) -> dict[str, UnitInfo]:
    """Read the ``UnitDefinitions`` of an FMPy ``ModelDescription``.

    Parameters
    ----------
    model_description : fmpy.model_description.ModelDescription

    Returns
    -------
    dict
        Unit name -> :class:`UnitInfo`, for units that have a ``BaseUnit``.
    """
    units: dict[str, UnitInfo] = {}
    for unit in getattr(model_description, "unitDefinitions", None) or []:
        base = getattr(unit, "baseUnit", None)
        if base is None:
            continue
        dims = tuple(int(getattr(base, name, 0) or 0) for name in BASE_UNITS)
        units[unit.name] = UnitInfo(dims, float(base.factor or 1.0), float(base.offset or 0.0))
    return units


def lookup(unit: str, definitions: Mapping[str, UnitInfo] | None = None) -> UnitInfo | None:
    """Return what is known about ``unit`` (FMU definitions first, then the table)."""
    if definitions and unit in definitions:
        return definitions[unit]
    name = _ALIASES.get(unit, unit)
    return KNOWN_UNITS.get(name)


def conversion(
    from_unit: str,
    to_unit: str,
    from_definitions: Mapping[str, UnitInfo] | None = None,
    to_definitions: Mapping[str, UnitInfo] | None = None,
) -> tuple[float, float] | None:
    """Affine map from values in ``from_unit`` to values in ``to_unit``.

    Parameters
    ----------
    from_unit, to_unit : str
        Unit names as they appear in the modelDescriptions.
    from_definitions, to_definitions : mapping, optional
        ``UnitDefinitions`` of the source and target FMU
        (see :func:`unit_definitions_from_model`).

    Returns
    -------
    (factor, offset) or None
        ``v_to = factor*v_from + offset``; ``(1.0, 0.0)`` for equal names;
        ``None`` when either unit is unknown or the dimensions differ.
    """
    if from_unit == to_unit:
        return (1.0, 0.0)
    src = lookup(from_unit, from_definitions)
    dst = lookup(to_unit, to_definitions)
    if src is None or dst is None or src.dims != dst.dims:
        return None
    # v_SI = fs*v + os = fd*w + od  =>  w = (fs/fd)*v + (os - od)/fd
    factor = src.factor / dst.factor
    offset = (src.offset - dst.offset) / dst.factor
    return (factor, offset)
