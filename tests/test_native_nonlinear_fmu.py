"""The native ElevatorDynamics FMU in the nonlinear stiffness mode over the whole paper ride.

The mode's arithmetic is defined (components/newmark.py's ordered Newton path, followed by
fmus/native/ec_nonlinear.c), so the native FMU gives the Python FMU's bits on every output
in a plain FMPy loop, lift-off included (where NumPy's exp/log are libm's: see
tests/test_native_nonlinear.py numpy_exp_log_are_libm). The ride's start in both FMI versions, the printed
variants with substeps, restored states and the refusals are in tests/test_native_dynamics.py.
"""

from __future__ import annotations

import numpy as np
import pytest

from components.dynamics import OUTPUT_NAMES
from tests.test_native_dynamics import _run, dyn_fmus, ride  # noqa: F401 (fixtures)
from tests.test_native_nonlinear import assert_port_equal

pytestmark = pytest.mark.slow
F_C = [OUTPUT_NAMES.index(f"f_c{i}") for i in range(1, 13)]


def test_the_whole_paper_ride_bit_for_bit(dyn_fmus, ride):  # noqa: F811 (fixtures)
    native = _run(dyn_fmus["native", 2], {"stiffness_mode": 2}, ride)
    python = _run(dyn_fmus["python", 2], {"stiffness_mode": 2}, ride)
    assert np.sum(python[:, F_C] == 0.0) > 5000  # rollers lift off all along the ride
    assert_port_equal(native, python)  # equal bits where NumPy's exp/log are libm's
