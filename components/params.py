"""Default structural parameters of the 7 m/s elevator, with their provenance.

The seed paper's Table 3 (structural parameters) is lost, so most values are
assumed for a plausible 7 m/s super high-speed lift. Each entry of
:data:`PARAM_INFO` says whether it is taken from the paper or assumed, and why.

The roller values are chosen so that the Hertz secant contact stiffness at the
40 N preload, ``k_c(40 N) = 1.288e5 N/m``, lies in the paper's reported range
of 1.277--1.404e5 N/m (E* = E/(1-nu^2) = 1.0e7 Pa, l = 25 mm, R = 75 mm).
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any


@dataclass(frozen=True)
class ElevatorParams:
    """Structural parameters of the 17-DOF car--roller model (SI units).

    Field names are the public parameter names of the ``ElevatorDynamics`` FMU.
    See :data:`PARAM_INFO` for units, meaning and provenance.
    """

    m_cf: float = 3000.0
    J_x: float = 4000.0
    J_y: float = 3900.0
    J_z: float = 2500.0
    m_g: float = 2.5
    k_s: float = 1.0e5
    c_gf: float = 800.0
    h_1: float = 2.2
    h_2: float = 2.0
    w_g: float = 1.1
    R_g: float = 0.075
    l_g: float = 0.025
    E_r: float = 7.6e6
    nu_r: float = 0.49
    F_pre: float = 40.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, (int, float)) or value != value:
                raise ValueError(f"ElevatorParams.{f.name} must be a real number, got {value!r}")
            if f.name == "nu_r":
                if not 0.0 <= value < 0.5:
                    raise ValueError(f"ElevatorParams.nu_r must be in [0, 0.5), got {value}")
            elif value <= 0.0:
                raise ValueError(f"ElevatorParams.{f.name} must be > 0, got {value}")

    def replace(self, **changes: Any) -> "ElevatorParams":
        """Return a copy with the named fields changed (``ValueError`` for unknown names)."""
        known = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - known)
        if unknown:
            raise ValueError(f"unknown ElevatorParams field(s): {', '.join(unknown)}")
        return replace(self, **changes)

    def as_dict(self) -> dict[str, float]:
        """Return the parameters as a plain ``{name: value}`` dict."""
        return {f.name: float(getattr(self, f.name)) for f in fields(self)}


DEFAULT_PARAMS = ElevatorParams()

#: name -> (unit, description, source)
PARAM_INFO: dict[str, tuple[str, str, str]] = {
    "m_cf": ("kg", "mass of car and car frame (one rigid body)", "assumed: 7 m/s lift, ~1600 kg rated load"),
    "J_x": ("kg.m2", "moment of inertia of car+frame about X", "assumed: box 3 m high, 2.0 m deep, plus frame"),
    "J_y": ("kg.m2", "moment of inertia of car+frame about Y", "assumed: box 3 m high, 1.9 m wide, plus frame"),
    "J_z": ("kg.m2", "moment of inertia of car+frame about the vertical Z axis", "assumed"),
    "m_g": ("kg", "effective mass of one guide roller with its arm", "assumed"),
    "k_s": ("N/m", "stiffness of the roller suspension spring (roller to frame)", "assumed"),
    "c_gf": ("N.s/m", "damping of the roller suspension (roller to frame)", "assumed"),
    "h_1": ("m", "vertical distance from the centroid O to the top guide shoes", "assumed"),
    "h_2": ("m", "vertical distance from the centroid O to the bottom guide shoes", "assumed"),
    "w_g": ("m", "horizontal distance (Y) from the centroid O to the rails", "assumed"),
    "R_g": ("m", "roller radius", "assumed (issue: 75 mm gives k_c in the paper's range)"),
    "l_g": ("m", "axial width of the roller tyre", "assumed (issue: 25 mm)"),
    "E_r": ("Pa", "Young's modulus of the roller rubber", "assumed: gives E* = 1.0e7 Pa with nu_r"),
    "nu_r": ("1", "Poisson's ratio of the roller rubber", "assumed: nearly incompressible rubber"),
    "F_pre": ("N", "roller preload at installation", "paper (40 N)"),
}


# --------------------------------------------------------------------------- the paper's k_c figures
# (the fit to them needs the dynamics: components.calibration, so imports go params <- dynamics <- calibration)

#: The paper's reported contact stiffness range [N/m] and peak increase on rollers 3/6/7/10 [%].
PAPER_K_C_MAX = 1.404e5
PAPER_K_C_MIN = 1.277e5
PAPER_K_C_INCREASE_PCT = 5.2
#: k_c(F_pre) the paper's numbers imply: its maximum is the preload value raised by 5.2 % [N/m].
PAPER_K_C_PRELOAD = PAPER_K_C_MAX / (1.0 + PAPER_K_C_INCREASE_PCT / 100.0)
#: Peak speed of the paper's profile [m/s], where the aero load and k_c peak.
PAPER_PEAK_SPEED = 6.3

#: :func:`components.calibration.calibrate_to_paper` of the defaults, rounded to 5 digits (the scenarios
#: ``paper_calibrated_*.toml`` use these values; a test re-runs the calibration).
CALIBRATED_PARAMS = DEFAULT_PARAMS.replace(E_r=7.9284e6)
CALIBRATED_C_HX = 1.1570
