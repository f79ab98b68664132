"""``ElevatorDynamics`` FMU: 17-DOF car--roller ride-vibration model (Newmark-beta).

Thin adapter over :class:`components.dynamics.ElevatorDynamics`.

Timing contract
---------------
* Inputs set before ``exitInitializationMode`` are the loads and excitations
  at ``t_start``; initialization computes the consistent initial acceleration
  from them, and the outputs are then those at ``t_start``.
* Inputs set before ``doStep(t, h)`` are the values at the END of the step,
  ``t + h`` (Newmark needs ``F(t + h)``); the outputs after it are the state
  at ``t + h``. A Gauss--Seidel master that steps ``AeroLoad`` and
  ``RailExcitation`` first therefore reproduces the monolithic run exactly.
* The Newmark step is ``dt = h / substeps``, fixed by the first ``doStep``.
  A later ``doStep`` with another ``h``, or at a communication point that is
  not the FMU's current time, is refused (logged fmi2Error, doStep returns
  fmi2Discard). With ``substeps > 1`` the inputs are interpolated linearly
  between the previous and the new communication point.
"""

from __future__ import annotations

import math
from operator import itemgetter
from typing import Any, Sequence

import numpy as np
from pythonfmu.default_experiment import DefaultExperiment

from components.aero import AERO_NAMES
from components.dynamics import OUTPUT_NAMES, STIFFNESS_MODES
from components.dynamics import ElevatorDynamics as DynamicsModel
from components.model import EXCITATION_SIGN_VARIANTS, MATRIX_VARIANTS, ModelVariant
from components.params import DEFAULT_PARAMS, PARAM_INFO, ElevatorParams
from components.rail import EXCITATION_NAMES
from fmus._runtime import STEP_RTOL, AdapterSlave, StepError, VarSpec, real_input, real_output, real_parameter

INPUT_NAMES = AERO_NAMES + EXCITATION_NAMES
_GET_INPUTS = itemgetter(*INPUT_NAMES)
_INPUT_INFO = {
    "F_hx": ("N", "aerodynamic force along X at the end of the step"),
    "F_hy": ("N", "aerodynamic force along Y at the end of the step"),
    "M_pm": ("N.m", "aerodynamic pitching moment (about Y) at the end of the step"),
    "M_ym": ("N.m", "aerodynamic yawing moment (about Z) at the end of the step"),
    "M_rm": ("N.m", "aerodynamic rolling moment (about X) at the end of the step"),
}
_CAR_OUTPUT_INFO = {
    "a_cx": ("m/s2", "car lateral acceleration along X"),
    "a_cy": ("m/s2", "car lateral acceleration along Y"),
    "alpha_x": ("rad/s2", "car angular acceleration about X (roll)"),
    "alpha_y": ("rad/s2", "car angular acceleration about Y (pitch)"),
    "alpha_z": ("rad/s2", "car angular acceleration about Z (yaw)"),
    "x_cf": ("m", "car displacement along X"),
    "y_cf": ("m", "car displacement along Y"),
    "theta_x": ("rad", "car rotation about X (roll)"),
    "theta_y": ("rad", "car rotation about Y (pitch)"),
    "theta_z": ("rad", "car rotation about Z (yaw)"),
}
#: provisional Newmark step [s] until the first doStep fixes it (= the default experiment step)
_DEFAULT_STEP = 1e-3


def _output_spec(name: str) -> VarSpec:
    if name in _CAR_OUTPUT_INFO:
        return real_output(name, *_CAR_OUTPUT_INFO[name])
    roller = name[3:]
    if name.startswith("f_c"):
        return real_output(name, "N", f"contact force of roller {roller}")
    return real_output(name, "N/m", f"contact stiffness of roller {roller}")


def _input_spec(name: str) -> VarSpec:
    if name in _INPUT_INFO:
        return real_input(name, 0.0, *_INPUT_INFO[name])
    return real_input(name, 0.0, "m", f"rail irregularity at roller {name[2:]} at the end of the step")


def _structural_bounds(name: str) -> dict[str, Any]:
    """Declared ranges of the structural parameters (as checked by ``ElevatorParams``)."""
    if name == "nu_r":
        return {"min": 0.0, "max": 0.5, "rules": (("nu_r < 0.5", "Poisson's ratio must be < 0.5"),)}
    return {"min": 0.0, "rules": ((f"{name} > 0", "must be > 0"),)}


def _parameters() -> tuple[VarSpec, ...]:
    structural = tuple(
        real_parameter(name, value, PARAM_INFO[name][0], f"{PARAM_INFO[name][1]} ({PARAM_INFO[name][2]})",
                       **_structural_bounds(name))
        for name, value in DEFAULT_PARAMS.as_dict().items()
    )
    modes = ", ".join(f"{i} {name}" for i, name in enumerate(STIFFNESS_MODES))
    return structural + (
        real_parameter("beta", 0.25, "1", "Newmark beta (0.25: average acceleration)", min=0.0, max=0.5),
        real_parameter("gamma", 0.5, "1", "Newmark gamma", min=0.0, max=1.0),
        VarSpec("stiffness_mode", "parameter", "Integer", 1, None, f"contact stiffness model: {modes}", min=0,
                max=len(STIFFNESS_MODES) - 1),
        VarSpec("substeps", "parameter", "Integer", 1, None,
                "Newmark steps per communication step (inputs interpolated linearly)", min=1),
        VarSpec("excitation_signs", "parameter", "Integer", 0, None,
                "paper variant, signs of k_c e in the load: " + _codes(EXCITATION_SIGN_VARIANTS),
                min=0, max=len(EXCITATION_SIGN_VARIANTS) - 1),
        VarSpec("matrices", "parameter", "Integer", 0, None,
                "paper variant, K and C: " + _codes(MATRIX_VARIANTS) + " (the paper's typos)",
                min=0, max=len(MATRIX_VARIANTS) - 1),
    )


def _codes(names: Sequence[str]) -> str:
    return ", ".join(f"{i} {name}" for i, name in enumerate(names))


class ElevatorDynamics(AdapterSlave):
    """FMI 2.0 co-simulation slave: aero loads + rail excitation -> car vibration."""

    FMU_NAME = "ElevatorDynamics"
    description = ("17-DOF horizontal ride-vibration model of a super high-speed elevator car with "
                   "Hertz roller contact, Newmark-beta integration (Qin & Yang 2021)")
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=22.0, step_size=_DEFAULT_STEP)

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.model: DynamicsModel | None = None
        self.model_key: tuple | None = None
        self.u_init = np.zeros(len(INPUT_NAMES))
        self.u_prev = np.zeros(len(INPUT_NAMES))

    @classmethod
    def variable_specs(cls) -> Sequence[VarSpec]:
        return (_parameters() + tuple(_input_spec(n) for n in INPUT_NAMES)
                + tuple(_output_spec(n) for n in OUTPUT_NAMES))

    # -- model construction ---------------------------------------------------------
    def _inputs(self) -> np.ndarray:
        """Current inputs (17,) in ``AERO_NAMES + EXCITATION_NAMES`` order (``StepError`` if not finite)."""
        values = _GET_INPUTS(self.values)
        if not math.isfinite(sum(values)):
            bad = [name for name, x in zip(INPUT_NAMES, values) if not math.isfinite(x)]
            raise StepError(f"inputs must be finite: {', '.join(bad) or 'their sum overflows'}")
        return np.array(values, dtype=float)

    def _substeps(self) -> int:
        substeps = int(self.values["substeps"])
        if substeps < 1:
            raise StepError(f"substeps must be >= 1, got {substeps}")
        return substeps

    def _model_key(self, dt: float) -> tuple:
        """Everything the model is constructed from (a restored state may reuse the model)."""
        names = tuple(DEFAULT_PARAMS.as_dict()) + ("beta", "gamma", "stiffness_mode", "excitation_signs", "matrices")
        return (dt,) + tuple(self.values[name] for name in names)

    def _make_model(self, dt: float) -> DynamicsModel:
        params = ElevatorParams(**{name: self.values[name] for name in DEFAULT_PARAMS.as_dict()})
        try:
            variant = ModelVariant.from_codes(self.values["excitation_signs"], self.values["matrices"])
        except ValueError as exc:
            raise StepError(str(exc)) from exc
        model = DynamicsModel(params, dt, int(self.values["stiffness_mode"]),
                              self.values["beta"], self.values["gamma"], variant=variant)
        self.model_key = self._model_key(dt)
        return model

    def _start(self, dt: float) -> None:
        """(Re)build the model with step ``dt`` and initialize it from the initial inputs."""
        self.model = self._make_model(dt)
        self.model.initialize(self.u_init[:5], self.u_init[5:], t0=self.t_start)
        self._publish()

    def _publish(self) -> None:
        self.values.update(zip(OUTPUT_NAMES, self.model.outputs().tolist()))

    # -- FMI hooks ------------------------------------------------------------------
    def _initialize(self) -> None:
        self._substeps()
        self.u_init = self._inputs()
        self.u_prev = self.u_init.copy()
        # dt is unknown until the first doStep; the initial state does not depend on it
        dt = _DEFAULT_STEP / self._substeps()
        self._start(dt)

    def _fix_step_size(self, step_size: float) -> None:
        if self.step_size is None:
            self.step_size = step_size
            dt = step_size / self._substeps()
            if dt != self.model.dt:
                self._start(dt)
        elif abs(step_size - self.step_size) > STEP_RTOL * self.step_size:
            raise StepError(
                f"communication step size changed from {self.step_size!r} to {step_size!r}; the "
                f"Newmark step is fixed at the first doStep (canHandleVariableCommunicationStepSize=false)"
            )

    def _step(self, current_time: float, step_size: float) -> None:
        if self.step_size is not None and step_size <= STEP_RTOL * self.step_size:
            return  # a sliver of a host's accumulated time (OMSimulator: t += h) before the stop time
        self._fix_step_size(step_size)
        n = self.step_index(current_time, self.step_size)
        substeps = self._substeps()
        if n * substeps != self.model.n:
            raise StepError(
                f"doStep at t={current_time!r} but the FMU is at t={self.t_start + self.model.n * self.model.dt!r} "
                f"(communication point {self.model.n // substeps}); restore a saved FMU state to go back"
            )
        u_new = self._inputs()
        model = self.model
        for k in range(1, substeps):
            model.advance_inputs(self.u_prev + (u_new - self.u_prev) * (k / substeps))
        model.advance_inputs(u_new)  # the last substep: the new inputs exactly
        self.u_prev = u_new
        self._publish()

    def _get_internal_state(self) -> dict[str, Any]:
        return {
            "dt": self.model.dt,
            "model": self.model.get_state(),
            "u_init": self.u_init.copy(),
            "u_prev": self.u_prev.copy(),
        }

    def _set_internal_state(self, state: dict[str, Any]) -> None:
        self.u_init = np.array(state["u_init"], dtype=float)
        if self.model is None or self.model_key != self._model_key(state["dt"]):
            # rollback masters restore every step: rebuild only for another configuration;
            # initialize() builds the stepper, set_state then overwrites its whole state
            self.model = self._make_model(state["dt"])
            self.model.initialize(self.u_init[:5], self.u_init[5:], t0=self.t_start)
        self.model.set_state(state["model"])
        self.u_prev = np.array(state["u_prev"], dtype=float)
        self._publish()
