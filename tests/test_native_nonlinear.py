"""The C nonlinear stiffness mode (fmus/native/ec_nonlinear.c) against components/ through ctypes.

The Newton path of components/newmark.py computes in a defined order (ordered_mv, elimination
without pivoting), so the C port equals it bit for bit: the comparisons are exact (where NumPy's
exp/log are not libm's, see numpy_exp_log_are_libm, those through the contact law are bounded
instead). The whole paper ride is compared at the FMU level (tests/test_native_nonlinear_fmu.py).
"""

from __future__ import annotations

import ctypes
import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import pytest

from components.dynamics import ElevatorDynamics
from components.model import N_CAR, N_DOF, N_ROLLER, ModelVariant
from components.newmark import (BlockSolver, NewmarkCoefficients, lu_factor_ordered, lu_solve_ordered,
                                newmark_step_newton, ordered_mv)
from tests import native_dyn
from tests.native_lib import native_library
from tests.test_native_contact import MESSAGE_MAX, ContactSetC, D, P, declare_contact

I = ctypes.c_int


class NonlinearC(ctypes.Structure):
    """``ec_nonlinear`` of ec_nonlinear.h."""

    _fields_ = [("M", D * (N_DOF * N_DOF)), ("C", D * (N_DOF * N_DOF)), ("K", D * (N_DOF * N_DOF)),
                ("K_eff", D * (N_DOF * N_DOF)), ("dt", D), ("beta", D), ("gamma", D), ("a0", D), ("a1", D),  # ec_newmark
                ("tol", D), ("max_iter", I), ("contacts", ContactSetC), ("printed", I),
                ("excitation_signs", D * N_ROLLER)]


VARIANTS = {"lagrangian": ModelVariant(), "printed": ModelVariant("printed", "printed")}
#: where NumPy's exp/log are not libm's (below), how close the port must stay: of each output's peak
RTOL_OFF_LIBM = 1e-12


@lru_cache(maxsize=None)
def numpy_exp_log_are_libm() -> bool:
    """Whether NumPy's float64 ``exp`` and ``log`` give libm's bits on this machine.

    The C calls libm; NumPy has AVX-512 loops of its own for both (within an ulp, not
    libm's bits), which it uses where the CPU has AVX-512 (not on the machine these tests
    were written on). The mode's state avoids them (the Hertz law's ``F = c (-y / w)``, the
    preload's ``math.log``); the secant ``k_c`` of the outputs is NumPy's ``log`` of the forces.
    """
    rng = np.random.default_rng(0)
    x = np.concatenate([rng.uniform(-40.0, 2.0, 20000), -1.0 - np.geomspace(1e-12, 30.0, 5000)])
    y = np.concatenate([rng.uniform(1.0, 1e3, 20000), np.geomspace(1e-6, 1e6, 5000)])
    return (np.exp(x).tolist() == [math.exp(v) for v in x.tolist()]
            and np.log(y).tolist() == [math.log(v) for v in y.tolist()])


def assert_port_equal(c: np.ndarray, py: np.ndarray) -> None:
    """Equal bits (NumPy's exp/log are libm's), else within RTOL_OFF_LIBM of each column's peak."""
    c, py = np.atleast_2d(c), np.atleast_2d(py)
    if numpy_exp_log_are_libm():
        np.testing.assert_array_equal(c, py)
        return
    peak = np.max(np.abs(py), axis=0)
    assert np.all(np.abs(c - py) <= RTOL_OFF_LIBM * np.where(peak > 0, peak, 1.0)), "NumPy's exp/log are not libm's"


@pytest.fixture(scope="module")
def lib():
    lib = declare_contact(native_library(["ec_repr.c", "ec_contact.c", "ec_newmark.c", "ec_linalg.c", "ec_nonlinear.c"]))
    S = ctypes.POINTER(NonlinearC)
    lib.ec_nonlinear_init.argtypes = [S, P, P, P, D, D, D, ctypes.POINTER(ContactSetC), P, ctypes.c_char_p]
    lib.ec_nonlinear_internal_force.argtypes = [S, P, P, P, P, ctypes.c_char_p]
    lib.ec_nonlinear_initial_acceleration.argtypes = [S, P, P, P, P, P, ctypes.c_char_p]
    lib.ec_nonlinear_step.argtypes = [S, ctypes.c_int64, P, P, P, P, P, P, P, P, ctypes.POINTER(I), ctypes.c_char_p]
    lib.ec_nonlinear_contact.argtypes = [S, P, P, P, P, ctypes.c_char_p]
    lib.ec_block_solve.argtypes = [ctypes.c_size_t, ctypes.c_size_t, P, P, P]  # ec_newmark's BlockSolver
    return lib


def ptr(a: np.ndarray):
    assert a.dtype == np.float64 and a.flags.c_contiguous
    return a.ctypes.data_as(P)


def arr(x) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=float)


@dataclass
class Pair:
    """A Python ElevatorDynamics in nonlinear mode and the C mode built from its model."""

    lib: ctypes.CDLL
    dyn: ElevatorDynamics
    nl: NonlinearC

    def call(self, name: str, *args) -> tuple[int, str]:
        message = ctypes.create_string_buffer(MESSAGE_MAX)
        status = getattr(self.lib, f"ec_nonlinear_{name}")(ctypes.byref(self.nl), *args, message)
        return status, message.value.decode()


def make_pair(lib, variant: str = "lagrangian", dt: float = 1e-3, beta: float = 0.25, gamma: float = 0.5):
    dyn = ElevatorDynamics(dt=dt, stiffness_mode="nonlinear", beta=beta, gamma=gamma, variant=VARIANTS[variant])
    m, p = dyn.model, dyn.model.params
    contacts, facing = ContactSetC(), arr(m.facing)
    assert lib.ec_contact_set_init(ctypes.byref(contacts), p.E_r, p.nu_r, p.l_g, p.R_g, p.F_pre, ptr(facing), None) == 0
    signs = arr(m.excitation_signs) if m.variant.excitation_signs == "printed" else None
    nl, message = NonlinearC(), ctypes.create_string_buffer(MESSAGE_MAX)
    M, C, K = arr(m.M), arr(m.C), arr(m.K_s)
    status = lib.ec_nonlinear_init(ctypes.byref(nl), ptr(M), ptr(C), ptr(K), dt, beta, gamma, ctypes.byref(contacts),
                                   None if signs is None else ptr(signs), message)
    assert status == 0, message.value
    # the ctypes mirror reads the C layout back
    assert (nl.dt, nl.tol, nl.max_iter, nl.printed) == (dt, 1e-10, 30, int(signs is not None))
    np.testing.assert_array_equal(np.array(nl.K_eff).reshape(N_DOF, N_DOF), dyn.coeffs.effective(m.M, m.C, m.K_s))
    return Pair(lib, dyn, nl)


def paper_inputs(t_stop: float) -> tuple[np.ndarray, np.ndarray]:
    """Aero loads (N, 5) and rail excitation (N, 12) of the paper ride on the 1 ms grid."""
    U = native_dyn.paper_inputs(int(round(t_stop / 1e-3)))
    return U[:, :5], U[:, 5:]


def ride(pair: Pair, loads: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Both sides over the inputs as ElevatorDynamics steps them: outputs (N, 34) each, lifted roller-steps."""
    dyn, m = pair.dyn, pair.dyn.model
    dyn.initialize(loads[0], e[0])
    q, v, a, f, k = (np.zeros(n) for n in (N_DOF, N_DOF, N_DOF, N_ROLLER, N_ROLLER))
    e0, F0 = arr(e[0]), arr(m.load(loads[0], np.zeros(N_ROLLER), e[0]))
    assert pair.call("initial_acceleration", ptr(q), ptr(v), ptr(F0), ptr(e0), ptr(a)) == (0, "")
    assert pair.call("contact", ptr(q), ptr(e0), ptr(f), ptr(k)) == (0, "")
    out_c, out_py = [np.concatenate([a[:N_CAR], q[:N_CAR], f, k])], [dyn.outputs()]
    iterations, its = 0, I()
    for n in range(1, len(loads)):
        dyn.step(loads[n], e[n])
        F, en = arr(m.load(loads[n], np.zeros(N_ROLLER), e[n])), arr(e[n])
        status = pair.call("step", n - 1, ptr(q), ptr(v), ptr(a), ptr(F), ptr(en), ptr(q), ptr(v), ptr(a),
                           ctypes.byref(its))
        assert status == (0, "")
        assert pair.call("contact", ptr(q), ptr(en), ptr(f), ptr(k)) == (0, "")
        iterations += its.value
        out_c.append(np.concatenate([a[:N_CAR], q[:N_CAR], f, k]))
        out_py.append(dyn.outputs())
    assert iterations == dyn._stepper.newton_iterations
    out_c, out_py = np.array(out_c), np.array(out_py)
    return out_c, out_py, int(np.sum(out_py[:, 2 * N_CAR:2 * N_CAR + N_ROLLER] == 0.0))


# -- the ordered arithmetic the port relies on ---------------------------------------------------

def test_ordered_mv_sums_left_to_right():
    rng = np.random.default_rng(7)
    for shape in [(17, 17), (5, 12), (12, 5), (3, 5, 12)]:
        A = rng.normal(size=shape) * 10.0 ** rng.integers(-8, 8, size=shape)
        x = rng.normal(size=shape[-1])
        expected = np.zeros(shape[:-1])
        for index in np.ndindex(*shape[:-1]):
            s = float(A[index][0] * x[0])
            for j in range(1, shape[-1]):
                s = s + float(A[index][j]) * float(x[j])
            expected[index] = s
        np.testing.assert_array_equal(ordered_mv(A, x), expected)


def test_ordered_lu_solves():
    rng = np.random.default_rng(8)
    S = rng.normal(size=(5, 5)) + 8 * np.eye(5)
    b = rng.normal(size=5)
    x = np.array(lu_solve_ordered(lu_factor_ordered(S.tolist()), b.tolist()))
    np.testing.assert_allclose(S @ x, b, rtol=0, atol=1e-14)


# -- the C kernels ------------------------------------------------------------------------------

@pytest.mark.parametrize("variant", VARIANTS)
def test_internal_force_and_initial_acceleration(lib, variant):
    pair = make_pair(lib, variant)
    rng = np.random.default_rng(9)
    dyn = pair.dyn
    e = arr(rng.normal(0.0, 2e-4, N_ROLLER))  # some rollers lift off
    dyn._e = e
    q = arr(rng.normal(0.0, 1e-4, N_DOF))
    g, k_t = np.zeros(N_DOF), np.zeros(N_ROLLER)
    assert pair.call("internal_force", ptr(q), ptr(e), ptr(g), ptr(k_t)) == (0, "")
    g_py, dg_py = dyn._internal_force(q)
    assert np.any(k_t == 0.0) and np.any(k_t > 0.0)
    assert_port_equal(g, g_py)
    assert_port_equal(np.diag(k_t), dg_py[N_CAR:, N_CAR:])
    loads = np.array([120.0, -30.0, 5.0, -2.0, 1.0])
    dyn.initialize(loads, e)
    F0, a, zero = arr(dyn.model.load(loads, np.zeros(N_ROLLER), e)), np.zeros(N_DOF), np.zeros(N_DOF)
    assert pair.call("initial_acceleration", ptr(zero), ptr(zero), ptr(F0), ptr(e), ptr(a)) == (0, "")
    assert_port_equal(a, dyn.state.a)


@pytest.mark.parametrize("variant", VARIANTS)
def test_block_solve_as_block_solver(lib, variant):
    """The step's Newton solve (ec_newmark's ec_block_solve, the port of BlockSolver)."""
    m = ElevatorDynamics(stiffness_mode="nonlinear", variant=VARIANTS[variant]).model
    rng = np.random.default_rng(12)
    for J in (m.K_s, NewmarkCoefficients(1e-3).effective(m.M, m.C, m.K_s)):  # _static_full's and a step's
        J = arr(J)
        J[N_CAR:, N_CAR:] += np.diag(rng.uniform(0.0, 3e5, N_ROLLER) * (rng.random(N_ROLLER) > 0.3))
        b, x = arr(rng.normal(0.0, 100.0, N_DOF)), np.zeros(N_DOF)
        assert lib.ec_block_solve(N_DOF, N_CAR, ptr(J), ptr(b), ptr(x)) == 0
        np.testing.assert_array_equal(x, BlockSolver(J, N_CAR).solve(b))
        assert lib.ec_block_solve(N_DOF, N_CAR, ptr(J), ptr(b), ptr(b)) == 0  # in place
        np.testing.assert_array_equal(b, x)


def test_one_step_from_a_state_off_rest(lib):
    pair = make_pair(lib)
    dyn, m = pair.dyn, pair.dyn.model
    rng = np.random.default_rng(10)
    q, v, a = (arr(rng.normal(0.0, s, N_DOF)) for s in (1e-4, 1e-3, 1e-1))
    e = arr(rng.normal(0.0, 2e-4, N_ROLLER))
    F = arr(m.load(rng.normal(0.0, 100.0, 5), np.zeros(N_ROLLER), e))
    dyn._e = e
    from components.newmark import NewmarkState
    state, its_py = newmark_step_newton(NewmarkState(41, q, v, a), F, m.M, m.C, m.K_s, dyn._internal_force,
                                        dyn.coeffs, lambda A: BlockSolver(A, N_CAR))
    out = [np.zeros(N_DOF) for _ in range(3)]
    its = I()
    assert pair.call("step", 41, ptr(q), ptr(v), ptr(a), ptr(F), ptr(e), *map(ptr, out), ctypes.byref(its)) == (0, "")
    assert its.value == its_py > 1
    for c, py in zip(out, state[1:]):
        assert_port_equal(c, py)


@pytest.mark.parametrize("variant", VARIANTS)
def test_paper_ride_start_with_lift_off(lib, variant):
    loads, e = paper_inputs(0.4)
    out_c, out_py, lifted = ride(make_pair(lib, variant), loads, e)
    assert lifted > 50  # the paper's rail lifts rollers off from the first steps
    assert_port_equal(out_c, out_py)


def test_newmark_parameters_off_the_default(lib):
    loads, e = paper_inputs(0.1)
    out_c, out_py, _ = ride(make_pair(lib, dt=5e-4, beta=0.3025, gamma=0.6), loads, e)
    assert_port_equal(out_c, out_py)


def test_newton_failure_message_as_python(lib):
    pair = make_pair(lib)
    dyn, m = pair.dyn, pair.dyn.model
    pair.nl.max_iter = 1
    rng = np.random.default_rng(11)
    q, v, a = (arr(rng.normal(0.0, s, N_DOF)) for s in (1e-4, 1e-3, 1e-1))
    e = arr(rng.normal(0.0, 2e-4, N_ROLLER))
    F = arr(m.load(np.zeros(5), np.zeros(N_ROLLER), e))
    dyn._e = e
    from components.newmark import NewmarkState
    with pytest.raises(RuntimeError) as info:
        newmark_step_newton(NewmarkState(6, q, v, a), F, m.M, m.C, m.K_s, dyn._internal_force, dyn.coeffs,
                            lambda A: BlockSolver(A, N_CAR), max_iter=1)
    before = [x.copy() for x in (q, v, a)]
    status, message = pair.call("step", 6, ptr(q), ptr(v), ptr(a), ptr(F), ptr(e), ptr(q), ptr(v), ptr(a), None)
    assert status == 3
    assert message == f"RuntimeError: {info.value}"
    for x, x0 in zip((q, v, a), before):  # an error leaves the state alone
        np.testing.assert_array_equal(x, x0)


def test_deflection_beyond_the_law_as_python(lib):
    pair = make_pair(lib)
    dyn = pair.dyn
    q, e = np.zeros(N_DOF), np.zeros(N_ROLLER)
    q[N_CAR + 3] = 5.0 * dyn.model.facing[3]  # 5 m of compression: far beyond the Hertz law
    dyn._e = e
    with pytest.raises(ValueError) as info:
        dyn._internal_force(q)
    g, k_t = np.zeros(N_DOF), np.zeros(N_ROLLER)
    assert pair.call("internal_force", ptr(q), ptr(e), ptr(g), ptr(k_t)) == (3, f"ValueError: {info.value}")
    f, k = np.zeros(N_ROLLER), np.zeros(N_ROLLER)
    assert pair.call("contact", ptr(q), ptr(e), ptr(f), ptr(k)) == (3, f"ValueError: {info.value}")


@pytest.mark.parametrize("dt, beta, gamma", [(0.0, 0.25, 0.5), (-1e-3, 0.25, 0.5), (1e-3, 0.0, 0.5), (1e-3, 0.25, -0.1),
                                             (np.nan, 0.25, 0.5)])
def test_newmark_coefficients_checked_as_python(lib, dt, beta, gamma):
    with pytest.raises(ValueError) as info:
        NewmarkCoefficients(dt, beta, gamma)
    nl, contacts, message = NonlinearC(), ContactSetC(), ctypes.create_string_buffer(MESSAGE_MAX)
    Z = np.zeros((N_DOF, N_DOF))
    assert lib.ec_nonlinear_init(ctypes.byref(nl), ptr(Z), ptr(Z), ptr(Z), dt, beta, gamma, ctypes.byref(contacts),
                                 None, message) == 3
    assert message.value.decode() == f"ValueError: {info.value}"
