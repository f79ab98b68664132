"""The native ElevatorDynamics FMU in the nonlinear stiffness mode over the whole paper ride.

The mode's arithmetic is defined (components/newmark.py's ordered Newton path, followed by
fmus/native/ec_nonlinear.c), so the native FMU gives the Python FMU's bits on every output
in a plain FMPy loop, lift-off included (where NumPy's exp/log are libm's: see
tests/test_native_nonlinear.py numpy_exp_log_are_libm). The ride's start in both FMI versions,
the printed variants with substeps, restored states and the refusals are in
tests/test_native_dynamics.py.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from components.aero import AERO_NAMES
from components.dynamics import OUTPUT_NAMES
from components.rail import EXCITATION_NAMES
from tests.native_dyn import paper_inputs
from tests.native_host import open_instance
from tests.test_native_nonlinear import assert_port_equal

pytestmark = pytest.mark.slow
INPUTS = AERO_NAMES + EXCITATION_NAMES
F_C = [OUTPUT_NAMES.index(f"f_c{i}") for i in range(1, 13)]
H = 1e-3


def ride_outputs(path: Path, U: np.ndarray) -> np.ndarray:
    """Outputs (N + 1, 34): initialized in nonlinear mode with ``U[0]`` at t = 0, then a doStep per row."""
    inst = open_instance(path)
    try:
        fmu = inst.fmu
        if inst.version == 2:
            fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode(**({} if inst.version == 2 else {"startTime": 0.0}))
        inst.set({"stiffness_mode": 2, **dict(zip(INPUTS, U[0]))})
        fmu.exitInitializationMode()
        rows = [inst.get(OUTPUT_NAMES)]
        for n in range(len(U) - 1):
            inst.set(dict(zip(INPUTS, U[n + 1])))
            inst.step(n * H, H)
            rows.append(inst.get(OUTPUT_NAMES))
        assert not inst.errors(), inst.messages
        return np.array(rows)
    finally:
        inst.close()


def test_the_whole_paper_ride_bit_for_bit(native_fmus, tmp_path):
    from fmus.build import builtin_fmu_path

    U = paper_inputs(22000)
    native = ride_outputs(native_fmus["ElevatorDynamics", 2], U)
    python = ride_outputs(builtin_fmu_path("ElevatorDynamics", tmp_path, fmi_version=2), U)
    assert np.sum(python[:, F_C] == 0.0) > 5000  # rollers lift off all along the ride
    assert_port_equal(native, python)
