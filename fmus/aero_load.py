"""``AeroLoad`` FMU: speed profile and aerodynamic loads on the car (no inputs).

Thin adapter over :mod:`components.profile` and :mod:`components.aero`: at the
end of every communication step the FMU outputs the car kinematics
``(v, z, a_z)`` and the loads ``(F_hx, F_hy, M_pm, M_ym, M_rm)`` at
``t_start + (n + 1) h`` (the outputs after initialization are those at
``t_start``).
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from pythonfmu.default_experiment import DefaultExperiment

from components.aero import AERO_NAMES, PAPER_COEFFICIENTS, AeroCoefficients, CoefficientTable
from components.aero import AeroLoad as AeroModel
from components.profile import PAPER_ACCEL, PAPER_V_PLATEAU, PROFILE_KINDS, make_profile, paper_profile
from fmus._runtime import StepError, VarSpec, check_table_file, real_output, real_parameter
from fmus._source import GridSourceSlave

_PAPER_DISTANCE = float(f"{paper_profile().final_state[0]:.12g}")  # [m], 75.6 m trip

_OUTPUTS = (
    real_output("v", "m/s", "car speed along the hoistway"),
    real_output("z", "m", "car centroid position along the hoistway"),
    real_output("a_z", "m/s2", "car acceleration along the hoistway"),
    real_output("F_hx", "N", "aerodynamic horizontal force along X"),
    real_output("F_hy", "N", "aerodynamic horizontal force along Y"),
    real_output("M_pm", "N.m", "aerodynamic pitching moment (about Y, drives theta_y)"),
    real_output("M_ym", "N.m", "aerodynamic yawing moment (about Z, drives theta_z)"),
    real_output("M_rm", "N.m", "aerodynamic rolling moment (about X, drives theta_x)"),
)


_OUTPUT_NAMES = tuple(spec.name for spec in _OUTPUTS)


def _jerk_limited_positive(name: str) -> tuple[tuple[str, str], ...]:
    return ((f"profile != 'jerk_limited' or {name} > 0", "must be > 0 for the jerk_limited profile"),)


def _parameters() -> tuple[VarSpec, ...]:
    coeffs = PAPER_COEFFICIENTS
    return (
        real_parameter("rho", 1.225, "kg/m3", "air density (tunable)", tunable=True, min=0.0),
        real_parameter("area", 3.8, "m2", "car cross-sectional area A (tunable)", tunable=True, min=0.0),
        real_parameter("ref_length", 2.525, "m", "reference length l of the moments (tunable)", tunable=True,
                       min=0.0),
        real_parameter("C_hx", coeffs.C_hx, "1", "coefficient of F_hx (used when coefficient_file is empty; tunable)",
                       tunable=True),
        real_parameter("C_hy", coeffs.C_hy, "1", "coefficient of F_hy (used when coefficient_file is empty; tunable)",
                       tunable=True),
        real_parameter("C_pm", coeffs.C_pm, "1", "coefficient of M_pm (used when coefficient_file is empty; tunable)",
                       tunable=True),
        real_parameter("C_ym", coeffs.C_ym, "1", "coefficient of M_ym (used when coefficient_file is empty; tunable)",
                       tunable=True),
        real_parameter("C_rm", coeffs.C_rm, "1", "coefficient of M_rm (used when coefficient_file is empty; tunable)",
                       tunable=True),
        VarSpec("profile", "parameter", "String", "paper", None,
                "speed profile: 'paper' (22 s, 6.3 m/s), 'jerk_limited' (v_max, a_max, j_max, "
                "distance) or 'table' (profile_file)", choices=PROFILE_KINDS),
        real_parameter("v_max", PAPER_V_PLATEAU, "m/s", "jerk_limited profile: speed limit", min=0.0,
                       rules=_jerk_limited_positive("v_max")),
        real_parameter("a_max", PAPER_ACCEL[0], "m/s2", "jerk_limited profile: acceleration limit", min=0.0,
                       rules=_jerk_limited_positive("a_max")),
        real_parameter("j_max", PAPER_ACCEL[1], "m/s3", "jerk_limited profile: jerk limit", min=0.0,
                       rules=_jerk_limited_positive("j_max")),
        real_parameter("distance", _PAPER_DISTANCE, "m", "jerk_limited profile: travel distance", min=0.0,
                       rules=_jerk_limited_positive("distance")),
        VarSpec("profile_file", "parameter", "String", "", None,
                "table profile: CSV with columns t [s], v [m/s] (absolute path, or relative to the "
                "host's working directory)"),
        VarSpec("coefficient_file", "parameter", "String", "", None,
                "optional CSV of coefficients vs t [s] or v [m/s] (columns t|v, C_hx..C_rm); "
                "empty = constant C_hx..C_rm"),
    )


class AeroLoad(GridSourceSlave):
    """FMI 2.0 co-simulation slave: speed profile -> aerodynamic loads."""

    FMU_NAME = "AeroLoad"
    OUTPUT_NAMES = _OUTPUT_NAMES
    description = "Speed profile and aerodynamic loads on a super high-speed elevator car (Qin & Yang 2021, Eq. 5)"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=22.0, step_size=1e-3)

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.profile_model = None
        self.aero_model = None

    @classmethod
    def variable_specs(cls) -> Sequence[VarSpec]:
        return _parameters() + _OUTPUTS

    def _build(self) -> None:
        p = self.values
        kind = p["profile"]
        if kind not in PROFILE_KINDS:
            raise StepError(f"profile must be one of {PROFILE_KINDS}, got {kind!r}")
        if kind == "jerk_limited":
            self.profile_model = make_profile(kind, v_max=p["v_max"], a_max=p["a_max"],
                                              j_max=p["j_max"], distance=p["distance"])
        elif kind == "table":
            if not p["profile_file"]:
                raise StepError("profile='table' needs profile_file")
            check_table_file(p["profile_file"], "profile_file")
            self.profile_model = make_profile(kind, file=p["profile_file"])
        else:
            self.profile_model = make_profile(kind)
        if p["coefficient_file"]:
            check_table_file(p["coefficient_file"], "coefficient_file")
            coefficients = CoefficientTable.from_csv(p["coefficient_file"])
        else:
            coefficients = AeroCoefficients(*(p[name] for name in ("C_hx", "C_hy", "C_pm", "C_ym", "C_rm")))
        self.aero_model = AeroModel(p["rho"], p["area"], p["ref_length"], coefficients)

    def _outputs_at(self, t: np.ndarray) -> np.ndarray:
        """Outputs (m, 8) at times ``t`` (m,) [s] in ``_OUTPUT_NAMES`` order."""
        z, v, a = self.profile_model.evaluate(t)
        return np.column_stack([v, z, a, self.aero_model.loads(t, v)])

    def _grid_rows(self):
        return self._outputs_at

    def _point(self, t: float) -> list[float]:
        return self._outputs_at(np.array([t]))[0].tolist()
