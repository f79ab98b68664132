"""Hertz line contact between a rubber-tyred guide roller and a rigid rail.

Seed paper Eqs. (2)--(4), after Puttock & Thwaite (1969)::

    E*      = E / (1 - nu^2)                       (rail rigid)
    delta   = F / (pi E* l) * (1 + ln(pi E* l^3 / (F R)))
    k_c(F)  = F / delta = pi E* l / (ln(pi E* l^3 / (F R)) + 1)     (secant)
    k_t(F)  = d F / d delta = pi E* l / ln(pi E* l^3 / (F R))        (tangent)

With ``A = pi E* l`` and ``c = pi E* l^3 / R`` the deflection reads
``delta A / c = u (1 - ln u)`` with ``u = F / c``, which is inverted in closed
form with the lower branch of the Lambert W function:
``u = exp(1 + W_{-1}(-delta A / (e c))) = -(delta A / c) / W_{-1}(...)``. The formula holds for
``0 < F < c`` (``u (1 - ln u)`` peaks at ``u = 1``); real roller loads are
orders of magnitude below ``c``.

Loss of contact: ``F <= 0`` has no deflection in this law. :func:`deflection`
and the stiffness functions raise ``ValueError`` for ``F <= 0``;
:func:`force_from_deflection` returns 0 for ``delta <= 0`` (lift-off), which is
the defined behaviour the nonlinear contact mode relies on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.special import lambertw


def effective_modulus(E: float, nu: float) -> float:
    """Plane-strain modulus of the rubber against a rigid rail.

    Parameters
    ----------
    E : float [Pa]
        Young's modulus of the roller rubber.
    nu : float [1]
        Poisson's ratio of the roller rubber.

    Returns
    -------
    float [Pa]
        ``E* = E / (1 - nu^2)``.
    """
    if E <= 0:
        raise ValueError(f"E must be > 0, got {E}")
    if not 0.0 <= nu < 1.0:
        raise ValueError(f"nu must be in [0, 1), got {nu}")
    return E / (1.0 - nu * nu)


@dataclass(frozen=True)
class HertzLineContact:
    """Force--deflection law of one roller on a rigid rail.

    Parameters
    ----------
    E_star : float [Pa]
        Plane-strain modulus (see :func:`effective_modulus`).
    length : float [m]
        Axial width ``l`` of the roller tyre.
    radius : float [m]
        Roller radius ``R``.
    """

    E_star: float
    length: float
    radius: float

    def __post_init__(self) -> None:
        for name in ("E_star", "length", "radius"):
            if getattr(self, name) <= 0:
                raise ValueError(f"HertzLineContact.{name} must be > 0, got {getattr(self, name)}")

    @classmethod
    def from_material(cls, E: float, nu: float, length: float, radius: float) -> "HertzLineContact":
        """Build from the rubber's Young's modulus ``E`` [Pa] and Poisson's ratio ``nu``."""
        return cls(effective_modulus(E, nu), length, radius)

    @property
    def _A(self) -> float:
        return np.pi * self.E_star * self.length

    @property
    def force_limit(self) -> float:
        """Largest load [N] for which the law is valid, ``c = pi E* l^3 / R``."""
        return np.pi * self.E_star * self.length**3 / self.radius

    def _log_term(self, F: ArrayLike, what: str) -> np.ndarray:
        F = np.asarray(F, dtype=float)
        if (F <= 0).any():  # the methods: cheaper than np.any's dispatch at this size
            raise ValueError(f"{what}: contact force F must be > 0 (F <= 0 is loss of contact), got min {F.min()}")
        if (F >= self.force_limit).any():
            raise ValueError(f"{what}: contact force F must be < {self.force_limit:.4g} N for the Hertz line law")
        if F.ndim == 0:  # one load (the preload): libm's log, the bits of a C port on any CPU
            return np.float64(math.log(self.force_limit / float(F)))
        return np.log(self.force_limit / F)

    def deflection(self, F: ArrayLike) -> np.ndarray:
        """Elastic deflection ``delta(F)`` [m] for loads ``F`` [N] (any shape), Eq. (3)."""
        F = np.asarray(F, dtype=float)
        return F / self._A * (1.0 + self._log_term(F, "deflection"))

    def secant_stiffness(self, F: ArrayLike) -> np.ndarray:
        """Secant stiffness ``k_c = F / delta`` [N/m], seed Eq. (4)."""
        return self._A / (self._log_term(F, "secant_stiffness") + 1.0)

    def tangent_stiffness(self, F: ArrayLike) -> np.ndarray:
        """Tangent stiffness ``dF/d delta`` [N/m] (used by Newton iterations)."""
        return self._A / self._log_term(F, "tangent_stiffness")

    def force_from_deflection(self, delta: ArrayLike) -> np.ndarray:
        """Inverse law ``F(delta)`` [N]; 0 where ``delta <= 0`` (lift-off).

        Parameters
        ----------
        delta : array_like [m]
            Compression of the tyre, any shape.

        Returns
        -------
        ndarray [N]
            Contact force, same shape as ``delta``.
        """
        return self.force_and_tangent(delta)[0]

    def force_and_tangent(self, delta: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """``F(delta)`` [N] and ``dF/d delta`` [N/m] in one evaluation; both 0 on lift-off.

        With ``F = c exp(1 + w)``, ``w = W_{-1}(-delta A / (e c))``, the log term is
        ``ln(c/F) = -(1 + w)``, so the tangent ``A / ln(c/F)`` needs no further logarithm;
        and ``w e^w = -y / e`` (``y = delta A / c``) gives ``F = c (-y / w)`` without ``exp``
        (exact where ``|w|`` is large, and no NumPy transcendental whose bits vary by CPU).
        """
        delta = np.asarray(delta, dtype=float)
        A, c = self._A, self.force_limit
        y = delta * A / c
        if (y > 1.0).any():
            raise ValueError("force_from_deflection: deflection beyond the validity of the Hertz line law")
        touching = y > 0
        if touching.all():  # every roller in contact (the usual case): no masks, the same numbers
            w = lambertw(-y / np.e, k=-1).real
            return c * (-y / w), A / -(1.0 + w)
        F = np.zeros_like(delta)
        k_t = np.zeros_like(delta)
        y = y[touching]
        w = lambertw(-y / np.e, k=-1).real
        F[touching] = c * (-y / w)
        k_t[touching] = A / -(1.0 + w)
        return F, k_t
