"""``RailExcitation`` FMU: guide-rail irregularity ``e_1 ... e_12`` of the 12 rollers.

Thin adapter over :mod:`components.rail`. The noise lives on its own grid
(``sample_interval`` in time mode, ``sample_spacing`` in position mode) and is
interpolated, so the excitation does not depend on the communication step.
The output after ``doStep(t, h)`` is the excitation at ``t_start + (n + 1) h``
for the car position ``z`` set before that ``doStep`` (the position at the end
of the step, as produced by an ``AeroLoad`` stepped first).
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from pythonfmu.default_experiment import DefaultExperiment

from components.params import DEFAULT_PARAMS
from components.rail import EXCITATION_NAMES, RAIL_MODES, make_rail
from fmus._runtime import StepError, VarSpec, check_table_file, real_input, real_output, real_parameter
from fmus._source import GridSourceSlave

#: largest Savitzky-Golay window [samples] (the filter's work per sample)
MAX_SG_WINDOW = 1001
#: smallest noise sample interval [s] / spacing [m]: at most 1e6 samples per second of ride
#: (or per metre of travel), so that a doStep stays short
MIN_SAMPLE = 1e-6

_OUTPUTS = tuple(real_output(name, "m", f"rail irregularity at roller {i}")
                 for i, name in enumerate(EXCITATION_NAMES, start=1))


def _parameters() -> tuple[VarSpec, ...]:
    return (
        VarSpec("mode", "parameter", "String", "time", None,
                "'time' (noise sampled in time, z ignored; paper), 'position' (rail profile along "
                "the hoistway read at the car position z) or 'measured' (profile_file)", choices=RAIL_MODES),
        real_parameter("sigma", 0.6e-3, "m", "standard deviation of the raw white noise (before filtering)", min=0.0),
        VarSpec("seed", "parameter", "Integer", 0, None, "random seed of the noise", min=0),
        VarSpec("sg_window", "parameter", "Integer", 21, None,
                "Savitzky-Golay filter window [samples] (odd, > sg_polyorder)", min=1, max=MAX_SG_WINDOW,
                rules=(("sg_window % 2 == 1", "the Savitzky-Golay window must be odd"),
                       ("sg_window > sg_polyorder", "the Savitzky-Golay window must be greater than sg_polyorder"))),
        VarSpec("sg_polyorder", "parameter", "Integer", 3, None, "Savitzky-Golay polynomial order", min=0,
                max=MAX_SG_WINDOW - 1),
        real_parameter("sample_interval", 1e-3, "s", "time mode: noise sample interval", min=MIN_SAMPLE,
                       rules=(("sample_interval > 0", "must be > 0"),)),
        real_parameter("sample_spacing", 5e-3, "m", "position mode: rail profile sample spacing", min=MIN_SAMPLE,
                       rules=(("sample_spacing > 0", "must be > 0"),)),
        real_parameter("shoe_spacing", DEFAULT_PARAMS.h_1 + DEFAULT_PARAMS.h_2, "m",
                       "vertical distance between top and bottom guide shoes (h_1 + h_2)", min=0.0,
                       rules=(("shoe_spacing > 0", "must be > 0"),)),
        real_parameter("top_offset", DEFAULT_PARAMS.h_1, "m",
                       "height of the top guide shoes above the car centroid (h_1)", min=0.0),
        VarSpec("profile_file", "parameter", "String", "", None,
                "measured mode: CSV with t [s] or z [m], then e_1..e_6 (rail lines) or e_1..e_12 "
                "(per roller) [m]"),
    )


class RailExcitation(GridSourceSlave):
    """FMI 2.0 co-simulation slave: car position -> roller excitations."""

    FMU_NAME = "RailExcitation"
    OUTPUT_NAMES = EXCITATION_NAMES
    description = "Guide-rail irregularity excitation of the 12 guide rollers (filtered white noise or measured)"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=22.0, step_size=1e-3)

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.rail_model = None

    @classmethod
    def variable_specs(cls) -> Sequence[VarSpec]:
        return _parameters() + (real_input("z", 0.0, "m", "car centroid position (used in position mode "
                                           "and by position-based measured tables)"),) + _OUTPUTS

    @classmethod
    def output_dependencies(cls) -> dict[str, tuple[str, ...]]:
        # e_i(t+h) is computed from the z set before doStep; declaring z (exact only in position
        # mode, a superset otherwise) makes dependency-aware masters step the z source first
        return {spec.name: ("z",) for spec in _OUTPUTS}

    def _build(self) -> None:
        p = self.values
        mode = p["mode"]
        if mode == "time":
            self.rail_model = make_rail(mode, sigma=p["sigma"], seed=p["seed"], sg_window=p["sg_window"],
                                        sg_polyorder=p["sg_polyorder"], sample_interval=p["sample_interval"])
        elif mode == "position":
            self.rail_model = make_rail(mode, sigma=p["sigma"], seed=p["seed"], sg_window=p["sg_window"],
                                        sg_polyorder=p["sg_polyorder"], sample_spacing=p["sample_spacing"],
                                        shoe_spacing=p["shoe_spacing"], top_offset=p["top_offset"])
        elif mode == "measured":
            if not p["profile_file"]:
                raise StepError("mode='measured' needs profile_file")
            check_table_file(p["profile_file"], "profile_file")
            self.rail_model = make_rail(mode, file=p["profile_file"], top_offset=p["top_offset"],
                                        shoe_spacing=p["shoe_spacing"])
        else:
            raise StepError(f"mode must be one of {RAIL_MODES}, got {mode!r}")

    def _grid_rows(self):
        model = self.rail_model
        if model.depends_on_z:
            return None
        return lambda times: model.excitation_many(times, 0.0)

    def _point(self, t: float) -> list[float]:
        return self.rail_model.excitation_many(np.array([t]), np.array([self.values["z"]]))[0].tolist()
