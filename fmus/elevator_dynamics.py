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
import struct
from operator import itemgetter
from typing import Any, Callable, Optional, Sequence

import numpy as np
from pythonfmu.default_experiment import DefaultExperiment

from components.aero import AERO_NAMES
from components.dynamics import OUTPUT_NAMES, STIFFNESS_MODES
from components.dynamics import ElevatorDynamics as DynamicsModel
from components.model import EXCITATION_SIGN_VARIANTS, MATRIX_VARIANTS, ModelVariant
from components.params import DEFAULT_PARAMS, PARAM_INFO, ElevatorParams
from components.rail import EXCITATION_NAMES
from fmus._runtime import (STEP_RTOL, AdapterSlave, StepError, VarSpec, real_input, real_output, real_parameter,
                           tuple_getter)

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
#: largest ``substeps``: a doStep is at most this many Newmark steps (about 10-50 us each)
MAX_SUBSTEPS = 1000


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
                "Newmark steps per communication step (inputs interpolated linearly; at most "
                f"{MAX_SUBSTEPS}, so that a doStep stays short)", min=1, max=MAX_SUBSTEPS),
        VarSpec("excitation_signs", "parameter", "Integer", 0, None,
                "paper variant, signs of k_c e in the load: " + _codes(EXCITATION_SIGN_VARIANTS),
                min=0, max=len(EXCITATION_SIGN_VARIANTS) - 1),
        VarSpec("matrices", "parameter", "Integer", 0, None,
                "paper variant, K and C: " + _codes(MATRIX_VARIANTS) + " (the paper's typos)",
                min=0, max=len(MATRIX_VARIANTS) - 1),
    )


def _codes(names: Sequence[str]) -> str:
    return ", ".join(f"{i} {name}" for i, name in enumerate(names))


_INPUT_INDEX = {name: i for i, name in enumerate(INPUT_NAMES)}
_OUTPUT_INDEX = {name: i for i, name in enumerate(OUTPUT_NAMES)}
_N_CAR_OUTPUTS = 10  # a_cx .. theta_z: what a master reads every step


class ElevatorDynamics(AdapterSlave):
    """FMI 2.0 co-simulation slave: aero loads + rail excitation -> car vibration.

    Fast value access (the wrapper's bridge asks :meth:`real_writer` /
    :meth:`real_reader` once per value-reference list): inputs go into the input
    buffer ``u`` (17,) and outputs are computed from the model when read.
    ``self.values`` stays the one view of every variable: reading it (any
    access, pythonfmu's getters and setters, FMU state) first brings it up to
    date with the buffer and the model, and while no fast write is pending it
    is the inputs' master copy (``doStep`` reads it).
    """

    FMU_NAME = "ElevatorDynamics"
    description = ("17-DOF horizontal ride-vibration model of a super high-speed elevator car with "
                   "Hertz roller contact, Newmark-beta integration (Qin & Yang 2021)")
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=22.0, step_size=_DEFAULT_STEP)

    # class defaults: AdapterSlave.__init__ fills self.values before ours runs
    _inputs_ahead = False  # fast writes in u that self.values does not have yet
    _outputs_behind = False  # self.values lacks the model's current outputs
    _check_inputs = False  # a fast write may have brought a non-finite input

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.model: DynamicsModel | None = None
        self.model_key: tuple | None = None
        self.u = np.zeros(len(INPUT_NAMES))
        self.u_init = np.zeros(len(INPUT_NAMES))
        self.u_prev = np.zeros(len(INPUT_NAMES))
        self._n_sub = 1  # substeps, fixed at initialization
        self._n_comm = 0  # communication steps done since the start
        self._t_expected = 0.0  # the communication point of the next doStep
        self._t_tolerance = 0.0
        self._out_list: list[float] | None = None  # outputs of the current step once computed

    @property
    def values(self) -> dict[str, Any]:
        """Variable values by FMI name (up to date with the input buffer and the model)."""
        if self._inputs_ahead or self._outputs_behind:
            self._sync_values()
        return self._values

    @values.setter
    def values(self, values: dict[str, Any]) -> None:
        self._values = values

    def _sync_values(self) -> None:
        values = self._values
        if self._inputs_ahead:
            self._inputs_ahead = False
            values.update(zip(INPUT_NAMES, self.u.tolist()))
        if self._outputs_behind:
            self._outputs_behind = False
            values.update(zip(OUTPUT_NAMES, self._outputs()))

    def _outputs(self) -> list[float]:
        """The model's outputs (``N_OUTPUTS``) in :data:`OUTPUT_NAMES` order."""
        if self._out_list is None:
            self._out_list = self.model.outputs().tolist()
        return self._out_list

    @classmethod
    def variable_specs(cls) -> Sequence[VarSpec]:
        return (_parameters() + tuple(_input_spec(n) for n in INPUT_NAMES)
                + tuple(_output_spec(n) for n in OUTPUT_NAMES))

    # -- fast value access (fmus._bridge) ---------------------------------------------
    def real_writer(self, vrs: Sequence[int]) -> Optional[Callable[[tuple], None]]:
        """Inputs straight into ``u``; any other list through the variables' setters."""
        names = self._real_names(vrs)
        if names is None:
            return None
        if not all(name in _INPUT_INDEX for name in names):
            return super().real_writer(vrs)  # its setters go through self.values
        u = self.u
        index = [_INPUT_INDEX[name] for name in names]
        if index == list(range(len(INPUT_NAMES))):  # all inputs in order: packed into u's memory
            pack, n = struct.Struct(f"={len(index)}d").pack_into, len(index)

            def store(new: tuple) -> None:
                if len(new) != n:
                    raise ValueError(f"{n} values expected, got {len(new)}")
                pack(u, 0, *new)
        else:
            target = np.array(index)

            def store(new: tuple) -> None:
                u[target] = new

        def write_inputs(new: tuple) -> None:
            if not self._inputs_ahead:  # self.values holds the inputs: start from them
                self._load_inputs()
            store(new)
            self.dirty = True
            if not math.isfinite(sum(new)):
                self._check_inputs = True

        return write_inputs

    def real_reader(self, vrs: Sequence[int]) -> Optional[Callable[[], tuple]]:
        """Outputs from the model when read; lists with other variables through ``self.values``."""
        names = self._real_names(vrs)
        if names is None:
            return None
        has_output = any(name in _OUTPUT_INDEX for name in names)
        if not all(name in _OUTPUT_INDEX for name in names):
            get_named = tuple_getter(names)

            def read_values() -> tuple:
                if has_output and self.phase == "initialization" and self.dirty:
                    self._initialize_now(final=False)  # as the output getters do
                return get_named(self.values)

            return read_values
        get_named = tuple_getter(names)
        get = tuple_getter([_OUTPUT_INDEX[name] for name in names])
        car = names == list(OUTPUT_NAMES[:_N_CAR_OUTPUTS])

        def read() -> tuple:
            if self.phase == "initialization" and self.dirty:
                self._initialize_now(final=False)  # as the output getters do
            if not self._outputs_behind:  # no model output newer than self.values
                return get_named(self._values)
            if car:
                return tuple(self.model.car_outputs())
            return get(self._outputs())

        return read

    def _load_inputs(self) -> None:
        """``u`` from ``self.values`` (when no fast write is pending)."""
        self.u[:] = _GET_INPUTS(self._values)
        self._inputs_ahead = True
        self._check_inputs = True

    # -- model construction ---------------------------------------------------------
    def _inputs(self) -> np.ndarray:
        """Current inputs (17,) in ``AERO_NAMES + EXCITATION_NAMES`` order (``StepError`` if not finite).

        ``u`` itself after fast writes (do not keep it), else a new array.
        """
        if self._inputs_ahead:
            if self._check_inputs:
                self._raise_unless_finite(self.u.tolist())
                self._check_inputs = False
            return self.u
        values = _GET_INPUTS(self._values)
        self._raise_unless_finite(values)
        return np.array(values, dtype=float)

    @staticmethod
    def _raise_unless_finite(values: Sequence[float]) -> None:
        if not math.isfinite(sum(values)):
            bad = [name for name, x in zip(INPUT_NAMES, values) if not math.isfinite(x)]
            raise StepError(f"inputs must be finite: {', '.join(bad) or 'their sum overflows'}")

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
        self._n_comm = 0
        self._publish()

    def _publish(self) -> None:
        """The model's outputs are the current ones (computed when read)."""
        self._out_list = None
        self._outputs_behind = True
        t = self._t_expected = self.t_start + self._n_comm * self.step_size if self.step_size else self.t_start
        self._t_tolerance = 1e-9 * max(self.step_size or 0.0, abs(t))  # as AdapterSlave.on_grid

    # -- FMI hooks ------------------------------------------------------------------
    def _initialize(self) -> None:
        self._n_sub = self._substeps()
        self.u_init = self._inputs().copy()
        self.u_prev = self.u_init.copy()
        # dt is unknown until the first doStep; the initial state does not depend on it
        dt = _DEFAULT_STEP / self._n_sub
        self._start(dt)

    def _fix_step_size(self, step_size: float) -> None:
        if self.step_size is None:
            self.step_size = step_size
            dt = step_size / self._n_sub
            if dt != self.model.dt:
                self._start(dt)
        elif abs(step_size - self.step_size) > STEP_RTOL * self.step_size:
            raise StepError(
                f"communication step size changed from {self.step_size!r} to {step_size!r}; the "
                f"Newmark step is fixed at the first doStep (canHandleVariableCommunicationStepSize=false)"
            )

    def _step(self, current_time: float, step_size: float) -> None:
        if (step_size == self.step_size and self._n_sub == 1
                and abs(current_time - self._t_expected) <= self._t_tolerance):
            # the next grid point with the fixed step and one substep: what _checked_step checks
            self.model.advance_inputs(self.u if self._inputs_ahead and not self._check_inputs else self._inputs())
        elif self._checked_step(current_time, step_size):
            return
        self._n_comm += 1
        self._publish()

    def _checked_step(self, current_time: float, step_size: float) -> bool:
        """The step from any communication point (``True``: nothing to do)."""
        if not step_size > 0.0 or not math.isfinite(step_size) or not math.isfinite(current_time):
            raise StepError(f"doStep(t={current_time!r}, h={step_size!r}): the step size must be > 0 and both finite")
        if self.step_size is not None and step_size <= STEP_RTOL * self.step_size:
            # a sliver of a host's accumulated time (OMSimulator: t += h) before the stop time: nothing
            # to do, but only at the FMU's own time
            if abs(current_time - self._t_expected) > max(self._t_tolerance, STEP_RTOL * self.step_size):
                raise StepError(f"doStep at t={current_time!r} but the FMU is at t={self._t_expected!r}; "
                                f"restore a saved FMU state to go back")
            return True
        self._fix_step_size(step_size)
        n = self.step_index(current_time, self.step_size)
        substeps = self._n_sub
        if n * substeps != self.model.n:
            raise StepError(
                f"doStep at t={current_time!r} but the FMU is at t={self.t_start + self.model.n * self.model.dt!r} "
                f"(communication point {self.model.n // substeps}); restore a saved FMU state to go back"
            )
        u_new = self._inputs().copy()
        model = self.model
        for k in range(1, substeps):
            model.advance_inputs(self.u_prev + (u_new - self.u_prev) * (k / substeps))
        model.advance_inputs(u_new)  # the last substep: the new inputs exactly
        self.u_prev = u_new
        self._n_comm = n
        return False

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
        self._n_sub = self._substeps()  # a fixed parameter, restored with self.values
        self._n_comm = self.model.n // self._n_sub
        self._publish()
