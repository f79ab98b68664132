"""Aerodynamic load on the elevator car (Qin & Yang 2021, Eq. 5).

Forces ``F = 1/2 C rho v^2 A`` and moments ``M = 1/2 C rho v^2 A l`` with the
paper's ``rho = 1.225 kg/m3``, ``A = 3.8 m2`` (car cross-section) and
``l = 2.525 m`` (reference length). Outputs are in :data:`AERO_NAMES` order
``(F_hx, F_hy, M_pm, M_ym, M_rm)`` [N, N, N.m, N.m, N.m].

The load uses ``v**2``, not ``v*|v|``: the sign of each component is fixed
by the car/hoistway geometry (the paper's F_hx pushes towards +X), not by the
travel direction.

Coefficients are either constant (:class:`AeroCoefficients`) or tabulated
against time or speed (:class:`CoefficientTable`, e.g. CFD output).

:data:`PAPER_COEFFICIENTS` is ASSUMED: the paper's Table 2 (mean/max/RMS of
C_hx) did not survive, and only F_hx is considered there (the other loads are
"small"). ``C_hx = 1.2`` gives ``F_hx = 110.9 N`` at the 6.3 m/s plateau, which
raises the loaded rollers' contact force by ~14 N over the 40 N preload and
reproduces the paper's +5.2 % contact stiffness change.
"""

from __future__ import annotations

import logging
import math
from dataclasses import astuple, dataclass
from functools import cached_property
from pathlib import Path
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike

from components.tables import read_table

logger = logging.getLogger(__name__)

__all__ = [
    "AERO_NAMES",
    "COEFFICIENT_NAMES",
    "AeroCoefficients",
    "CoefficientTable",
    "AeroLoad",
    "PAPER_COEFFICIENTS",
]

AERO_NAMES = ("F_hx", "F_hy", "M_pm", "M_ym", "M_rm")
COEFFICIENT_NAMES = ("C_hx", "C_hy", "C_pm", "C_ym", "C_rm")
TABLE_VARIABLES = ("time", "speed")
# Forces scale with A, moments with A * l: True where the reference length applies.
_IS_MOMENT = np.array([False, False, True, True, True])


class CoefficientSource(Protocol):
    """Anything giving the five coefficients at (t, v)."""

    def at(self, t: ArrayLike, v: ArrayLike) -> np.ndarray:  # pragma: no cover
        ...


@dataclass(frozen=True)
class AeroCoefficients:
    """Constant dimensionless aerodynamic coefficients (paper Eq. 5).

    Parameters
    ----------
    C_hx, C_hy : float [-]
        Horizontal force coefficients in X and Y.
    C_pm, C_ym, C_rm : float [-]
        Pitching (about Y), yawing (about Z) and rolling (about X) moment
        coefficients.
    """

    C_hx: float = 0.0
    C_hy: float = 0.0
    C_pm: float = 0.0
    C_ym: float = 0.0
    C_rm: float = 0.0

    def __post_init__(self) -> None:
        for name, value in zip(COEFFICIENT_NAMES, astuple(self)):
            if not math.isfinite(value):
                raise ValueError(f"{name}: must be finite, got {value!r}")

    def as_array(self) -> np.ndarray:
        """Coefficients : ndarray (5,) [-] in :data:`COEFFICIENT_NAMES` order."""
        return self._array.copy()

    @cached_property
    def _array(self) -> np.ndarray:
        # computed once: astuple() is slow and at() runs every communication step in the FMU
        return np.array(astuple(self), dtype=float)

    def at(self, t: ArrayLike, v: ArrayLike) -> np.ndarray:
        """Coefficients at times ``t`` and speeds ``v`` (constant here).

        Parameters
        ----------
        t : array_like (...) [s]
        v : array_like (...) [m/s]

        Returns
        -------
        ndarray (..., 5) [-]
            Broadcast shape of ``t`` and ``v`` plus the coefficient axis.
        """
        shape = np.broadcast_shapes(np.shape(t), np.shape(v))
        return np.broadcast_to(self._array, shape + (5,)).copy()


PAPER_COEFFICIENTS = AeroCoefficients(C_hx=1.2)  # ASSUMED, see module docstring


class CoefficientTable:
    """Coefficients tabulated against time or speed.

    Linear interpolation between table rows; outside the table the first or
    last row is held. With ``variable="speed"`` the signed speed ``v`` is
    looked up as given.

    Parameters
    ----------
    x : array_like (n,) [s] or [m/s]
        Strictly increasing table abscissa, n >= 1.
    C : array_like (n, 5) [-]
        Coefficients in :data:`COEFFICIENT_NAMES` order.
    variable : {"time", "speed"}
    """

    def __init__(self, x: ArrayLike, C: ArrayLike, variable: str = "time") -> None:
        x = np.asarray(x, dtype=float)
        C = np.asarray(C, dtype=float)
        if variable not in TABLE_VARIABLES:
            raise ValueError(f"variable: expected one of {TABLE_VARIABLES}, got {variable!r}")
        if x.ndim != 1 or x.size < 1:
            raise ValueError("x: expected a non-empty 1-D array")
        if C.shape != (x.size, 5):
            raise ValueError(f"C: expected shape ({x.size}, 5), got {C.shape}")
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(C))):
            raise ValueError("x, C: values must be finite")
        if np.any(np.diff(x) <= 0.0):
            raise ValueError("x: must be strictly increasing")
        self.x = x
        self.C = C
        self.variable = variable

    @classmethod
    def from_csv(cls, path: str | Path) -> "CoefficientTable":
        """Read a headed CSV: first column ``t`` [s] or ``v`` [m/s], then any
        subset of :data:`COEFFICIENT_NAMES` (missing ones are 0)."""
        first, x, cols = read_table(path, first=("t", "v"), allowed=COEFFICIENT_NAMES)
        C = np.zeros((len(x), 5))
        for i, name in enumerate(COEFFICIENT_NAMES):
            if name in cols:
                C[:, i] = cols[name]
        try:
            return cls(x, C, variable="time" if first == "t" else "speed")
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None

    def at(self, t: ArrayLike, v: ArrayLike) -> np.ndarray:
        """Interpolated coefficients.

        Parameters
        ----------
        t : array_like (...) [s]
        v : array_like (...) [m/s]

        Returns
        -------
        ndarray (..., 5) [-]
        """
        t, v = np.broadcast_arrays(np.asarray(t, dtype=float), np.asarray(v, dtype=float))
        q = t if self.variable == "time" else v
        return np.stack([np.interp(q, self.x, self.C[:, i]) for i in range(5)], axis=-1)


class AeroLoad:
    """Aerodynamic forces and moments on the car.

    Parameters
    ----------
    rho : float [kg/m3], > 0
        Air density.
    area : float [m2], > 0
        Car cross-sectional area ``A``.
    ref_length : float [m], > 0
        Reference length ``l`` of the moments.
    coefficients : AeroCoefficients or CoefficientTable
        Anything with ``at(t, v) -> ndarray (..., 5)``.
    """

    def __init__(self, rho: float = 1.225, area: float = 3.8, ref_length: float = 2.525,
                 coefficients: CoefficientSource = PAPER_COEFFICIENTS) -> None:
        for name, value in (("rho", rho), ("area", area), ("ref_length", ref_length)):
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name}: must be a finite number > 0, got {value!r}")
        if not callable(getattr(coefficients, "at", None)):
            raise ValueError("coefficients: must provide at(t, v)")
        self.rho = float(rho)
        self.area = float(area)
        self.ref_length = float(ref_length)
        self.coefficients = coefficients
        self._scale = np.where(_IS_MOMENT, self.area * self.ref_length, self.area)

    def loads(self, t: ArrayLike, v: ArrayLike) -> np.ndarray:
        """Loads at times ``t`` and car speeds ``v``.

        Parameters
        ----------
        t : array_like (...) [s]
        v : array_like (...) [m/s]

        Returns
        -------
        ndarray (..., 5)
            ``(F_hx, F_hy, M_pm, M_ym, M_rm)`` [N, N, N.m, N.m, N.m] for the
            broadcast shape of ``t`` and ``v``.
        """
        t = np.asarray(t, dtype=float)
        v = np.asarray(v, dtype=float)
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(v))):
            raise ValueError("t, v: must be finite")
        q = 0.5 * self.rho * v**2  # dynamic pressure [Pa]; sign fixed by geometry
        C = self.coefficients.at(t, v)
        return C * (np.broadcast_to(q, C.shape[:-1])[..., None] * self._scale)
