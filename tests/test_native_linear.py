"""fmus/native ec_transition.c, ec_statics.c and ec_dynamics.c against components/ (ctypes).

The C builds the transition matrices with the Python's operations in their order (the 17 x 17
solve too: components.transition.ordered_solve), so they are equal bit for bit; what differs is
the order of the step's sums (BLAS's dgemv there, column order here) and the statics' small
solves (LAPACK there), so a ride agrees to round-off: the paper ride's outputs within ~1e-13
of each signal's peak, measured; the bound is 1e-12.

(The nonlinear mode's kernels are native-nl's ec_nonlinear.c, tested in its own files; here
ec_dynamics drives them as ElevatorDynamics does: equal bits over a ride.)
"""

import ctypes

import numpy as np
import pytest

from components.dynamics import ElevatorDynamics
from components.model import ModelVariant
from components.params import DEFAULT_PARAMS
from tests.native_dyn import (N_STATE, N_XU, NativeDynamics, Newmark, Transition, c_matrices, dynamics_library,
                              paper_inputs, peak_relative, ptr, ride_outputs, view)
from tests.test_native_nonlinear import assert_port_equal  # equal bits where NumPy's exp/log are libm's

#: outputs against the Python, relative to each output's peak over the ride
RTOL = 1e-12

VARIANTS = {"lagrangian": ModelVariant(), "printed-signs": ModelVariant("printed", "lagrangian"),
            "printed-matrices": ModelVariant("potential", "printed"), "printed": ModelVariant("printed", "printed")}


@pytest.fixture(scope="module")
def lib():
    return dynamics_library()


@pytest.mark.parametrize("variant", VARIANTS.values(), ids=VARIANTS.keys())
@pytest.mark.parametrize("beta, gamma", [(0.25, 0.5), (0.3025, 0.6)], ids=["average", "damped"])
def test_transition_matrices_equal_the_python(lib, variant, beta, gamma):
    py = ElevatorDynamics(DEFAULT_PARAMS, 1e-3, "fixed", beta, gamma, variant)
    tr = py.transition
    coeffs = Newmark()
    assert lib.ec_newmark_init(ctypes.byref(coeffs), ctypes.c_double(1e-3), ctypes.c_double(beta),
                               ctypes.c_double(gamma)) == 0
    assert (coeffs.a0, coeffs.a1) == (py.coeffs.a0, py.coeffs.a1)
    c = Transition()
    model = c_matrices(lib, DEFAULT_PARAMS, variant)
    assert lib.ec_transition_init(ctypes.byref(c), ctypes.byref(model), ctypes.byref(coeffs), ptr(tr.k_ref.copy())) == 0
    np.testing.assert_array_equal(view(c.T0, (N_STATE, N_XU)), tr.T0)
    np.testing.assert_array_equal(view(c.T0d, (N_STATE + 12, N_XU)), tr.T0d)
    np.testing.assert_array_equal(view(c.Y, (N_STATE, 12)), tr.Y)
    np.testing.assert_array_equal(view(c.H_off, (12, 12)), tr.H_off)
    np.testing.assert_array_equal(view(c.h, (12,)), tr.h)
    np.testing.assert_array_equal(view(c.gain, (12,)), tr.gain)
    np.testing.assert_array_equal(view(c.B_aero, (17, 5)), tr.B_aero)
    assert c.H_off_norm == tr._H_off_norm  # numpy's pairwise row sums, as ec_numpy_sum adds them


def test_sweeps_and_stiffness_factor_equal_the_python(lib):
    tr = ElevatorDynamics(DEFAULT_PARAMS, 1e-3).transition
    c = Transition()
    coeffs = Newmark()
    lib.ec_newmark_init(ctypes.byref(coeffs), ctypes.c_double(1e-3), ctypes.c_double(0.25), ctypes.c_double(0.5))
    lib.ec_transition_init(ctypes.byref(c), ctypes.byref(c_matrices(lib, DEFAULT_PARAMS, ModelVariant())),
                           ctypes.byref(coeffs), ptr(tr.k_ref.copy()))
    lib.ec_transition_norm2_for_sweeps.restype = ctypes.c_double
    for s in (1, 2, 5):
        assert lib.ec_transition_norm2_for_sweeps(ctypes.byref(c), s) == tr.norm2_for_sweeps(s)
    for cc in (0.0, 1e-20, 1e-12, 1e-6, 1e-2, 0.1, 1e3):
        try:
            expected = tr.sweeps_for_norm2(cc)
        except ValueError:
            expected = -1
        assert lib.ec_transition_sweeps_for_norm2(ctypes.byref(c), ctypes.c_double(cc)) == expected
    k = tr.k_ref * np.linspace(0.9, 1.1, 12)
    out = np.empty(12)
    lib.ec_transition_stiffness_factor(ctypes.byref(c), ptr(k), ptr(out))
    np.testing.assert_array_equal(out, tr.stiffness_factor(k))


def ride_difference(lib, mode: int, n_steps: int, variant: ModelVariant = ModelVariant(), beta: float = 0.25,
                    gamma: float = 0.5, U: np.ndarray | None = None) -> np.ndarray:
    U = paper_inputs(n_steps) if U is None else U
    ref = ride_outputs(ElevatorDynamics(DEFAULT_PARAMS, 1e-3, mode, beta, gamma, variant), U)
    got = ride_outputs(NativeDynamics(lib, DEFAULT_PARAMS, 1e-3, mode, beta, gamma, variant), U)
    return peak_relative(got, ref)


@pytest.fixture(scope="module")
def start_of_ride():
    return paper_inputs(1500)


@pytest.mark.parametrize("variant", VARIANTS.values(), ids=VARIANTS.keys())
@pytest.mark.parametrize("mode", [0, 1], ids=["fixed", "quasi_static"])
def test_ride_start_equals_the_python(lib, start_of_ride, mode, variant):
    assert np.max(ride_difference(lib, mode, 1500, variant, U=start_of_ride)) <= RTOL


def test_damped_newmark_ride_equals_the_python(lib, start_of_ride):
    assert np.max(ride_difference(lib, 1, 1500, beta=0.3025, gamma=0.6, U=start_of_ride)) <= RTOL


def test_quasi_static_tracks_a_fast_load_ramp(lib):
    # a 0.4 s ramp to 150 N and back: the tracker refreshes its Jacobian and refines
    n = np.arange(1201)
    U = np.zeros((len(n), 17))
    U[:, 0] = 150.0 * np.clip(np.minimum(n, 1200 - n) / 400.0, 0.0, 1.0)
    U[:, 3] = -0.4 * U[:, 0]
    U[:, 5:] = 1e-4 * np.sin(0.05 * n[:, None] + np.arange(12))
    assert np.max(ride_difference(lib, 1, 1200, U=U)) <= RTOL


@pytest.mark.parametrize("variant", ["lagrangian", "printed"])
def test_nonlinear_mode_equals_the_python_bit_for_bit(lib, start_of_ride, variant):
    U = start_of_ride[:301]
    ref = ride_outputs(ElevatorDynamics(DEFAULT_PARAMS, 1e-3, 2, variant=VARIANTS[variant]), U)
    assert_port_equal(ride_outputs(NativeDynamics(lib, DEFAULT_PARAMS, 1e-3, 2, variant=VARIANTS[variant]), U), ref)


@pytest.mark.slow
@pytest.mark.parametrize("mode, variant", [(0, "lagrangian"), (1, "lagrangian"), (1, "printed")])
def test_paper_ride_equals_the_python(lib, mode, variant):
    assert np.max(ride_difference(lib, mode, 22000, VARIANTS[variant])) <= RTOL


def lift_off_load() -> np.ndarray:
    """Inputs (401, 17) of a load that unloads rollers 9 and 12 to lift-off and back."""
    n = np.arange(401)
    U = np.zeros((len(n), 17))
    U[:, 0] = 600.0 * np.clip(np.minimum(n, 400 - n) / 150.0, 0.0, 1.0)
    U[:, 3:5] = [0.2, 0.3] * U[:, :1]  # every DOF moves (a yaw zero by symmetry would be round-off's)
    U[:, 5:] = 2e-4 * np.sin(0.05 * n[:, None] + np.arange(12))
    return U


def test_nonlinear_lift_off_equals_the_python_bit_for_bit(lib):
    U = lift_off_load()
    ref = ride_outputs(ElevatorDynamics(DEFAULT_PARAMS, 1e-3, 2), U)
    assert np.sum(np.any(ref[:, 10:22] == 0.0, axis=1)) > 100  # lifted off
    assert_port_equal(ride_outputs(NativeDynamics(lib, DEFAULT_PARAMS, 1e-3, 2), U), ref)


def test_quasi_static_contact_loss_falls_back_to_the_full_model(lib):
    # k_c from the full model's statics while a contact is lost
    U = lift_off_load()
    ref = ride_outputs(ElevatorDynamics(DEFAULT_PARAMS, 1e-3, 1), U)
    assert np.sum(np.any(ref[:, 22:] == 0.0, axis=1)) > 100  # lost contacts have k_c = 0
    got = ride_outputs(NativeDynamics(lib, DEFAULT_PARAMS, 1e-3, 1), U)
    assert np.max(peak_relative(got, ref)) <= RTOL
