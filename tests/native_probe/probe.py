"""``NativeProbe``: the Python twin of ``tests/c_fmu/ec_test_model.c`` (the native core's test model).

The same variables in the same order (value references), so the native FMU built from the C
model has this class's interface (:mod:`fmus.native_build` writes the modelDescription from
these specs) and both builds can be driven by the same host and compared message for message.
"""

from __future__ import annotations

from typing import Any, Sequence

from pythonfmu.default_experiment import DefaultExperiment

from fmus._runtime import AdapterSlave, StepError, VarSpec, real_input, real_output, real_parameter


class NativeProbe(AdapterSlave):
    """``y = gain * u + offset``; ``t_end`` the step's end time; ``n`` the steps taken."""

    FMU_NAME = "NativeProbe"
    description = "test model of the native FMI core"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=1.0, step_size=1e-3)

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.steps = 0.0

    @classmethod
    def variable_specs(cls) -> Sequence[VarSpec]:
        return (
            real_parameter("gain", 2.0, "1", "gain (tunable)", tunable=True, min=0.0),
            real_parameter("offset", 0.5, "1", "offset"),
            VarSpec("substeps", "parameter", "Integer", 1, None, "unused, bounded", min=1, max=10),
            VarSpec("mode", "parameter", "String", "a", None, "'a' or 'b'", choices=("a", "b")),
            real_parameter("fail_at", -1.0, "s", "a step ending after this time fails (< 0: never)"),
            real_input("u", 0.0, "1", "input"),
            real_output("y", "1", "gain * u + offset"),
            real_output("t_end", "s", "end time of the last step"),
            real_output("n", "1", "steps taken"),
        )

    def _outputs(self, t: float) -> None:
        self.values["y"] = self.values["gain"] * self.values["u"] + self.values["offset"]
        self.values["t_end"] = t
        self.values["n"] = self.steps

    def _initialize(self) -> None:
        if self.values["mode"] not in ("a", "b"):
            raise StepError(f"mode must be one of ('a', 'b'), got {self.values['mode']!r}")
        self.steps = 0.0
        self._outputs(self.t_start)

    def _step(self, current_time: float, step_size: float) -> None:
        end = self.step_end_time(current_time, step_size)
        if self.values["fail_at"] >= 0 and end > self.values["fail_at"]:
            raise StepError(f"asked to fail after t={self.values['fail_at']:g}")
        self.steps += 1.0
        self._outputs(end)

    def _get_internal_state(self) -> dict[str, Any]:
        return {"steps": self.steps}

    def _set_internal_state(self, state: dict[str, Any]) -> None:
        self.steps = float(state["steps"])
