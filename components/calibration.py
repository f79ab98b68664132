"""Calibration of the structural set to the paper's contact-stiffness figures.

:func:`calibrate_to_paper` fits the rubber modulus ``E_r`` and the drag
coefficient ``C_hx`` to the paper's k_c(F_pre) and +5.2 % increase
(:data:`components.params.PAPER_K_C_PRELOAD`, ``PAPER_K_C_INCREASE_PCT``). It
needs the quasi-static contact equilibrium of :mod:`components.dynamics`, which
itself needs :mod:`components.params`, so it lives here (imports go one way:
params <- dynamics <- calibration). The rounded result ships as
:data:`components.params.CALIBRATED_PARAMS` and ``CALIBRATED_C_HX``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from components.aero import AeroCoefficients, AeroLoad
from components.contact import HertzLineContact
from components.dynamics import ElevatorDynamics
from components.params import (DEFAULT_PARAMS, PAPER_K_C_INCREASE_PCT, PAPER_K_C_PRELOAD, PAPER_PEAK_SPEED,
                               ElevatorParams)


@dataclass(frozen=True)
class Calibration:
    """A parameter set fitted to the paper's k_c figures (a calibration, not a measurement).

    Attributes
    ----------
    params : ElevatorParams
        :data:`DEFAULT_PARAMS` with ``E_r`` fitted so that ``k_c(F_pre) = PAPER_K_C_PRELOAD``.
    C_hx : float
        Aero coefficient fitted so that the loaded rollers' k_c peaks at +5.2 % (6.3 m/s).
    k_c_preload, k_c_max, k_c_min : float [N/m]
        What the fitted set gives: preload value and the quasi-static extremes at peak speed.
    """

    params: ElevatorParams
    C_hx: float
    k_c_preload: float
    k_c_max: float
    k_c_min: float


def calibrate_to_paper(base: ElevatorParams | None = None, rtol: float = 1e-10) -> Calibration:
    """Fit ``E_r`` and ``C_hx`` to the paper's k_c(F_pre) ~ 1.335e5 N/m and +5.2 %.

    Two numbers fix two unknowns: the rubber modulus sets the preload stiffness
    (R_g, l_g and nu_r kept), then the drag coefficient sets the peak increase
    through the quasi-static contact equilibrium at 6.3 m/s. The paper's minimum
    1.277e5 N/m (-4.3 %) is not a target: with Eq. 4 the unloaded rollers soften
    more than the loaded ones stiffen, so it cannot be met together with +5.2 %.
    """
    base = base or DEFAULT_PARAMS

    def k_pre(E: float) -> float:
        return float(HertzLineContact.from_material(E, base.nu_r, base.l_g, base.R_g).secant_stiffness(base.F_pre))

    E_r = brentq(lambda E: k_pre(E) - PAPER_K_C_PRELOAD, 1e5, 1e9, rtol=rtol)
    params = base.replace(E_r=float(E_r))
    dyn = ElevatorDynamics(params, stiffness_mode="quasi_static")

    def k_peak(C_hx: float) -> np.ndarray:
        loads = AeroLoad(coefficients=AeroCoefficients(C_hx=C_hx)).loads(np.array([0.0]),
                                                                          np.array([PAPER_PEAK_SPEED]))[0]
        return dyn.contacts.secant(dyn.static_contact_forces(loads, tol=1e-11))

    target = PAPER_K_C_PRELOAD * (1.0 + PAPER_K_C_INCREASE_PCT / 100.0)
    C_hx = brentq(lambda C: k_peak(C).max() - target, 1e-3, 20.0, rtol=rtol)
    k = k_peak(C_hx)
    return Calibration(params, float(C_hx), k_pre(E_r), float(k.max()), float(k.min()))
