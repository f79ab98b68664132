"""Newmark-beta against closed forms: free and forced SDOF, order, energy, stability, Newton."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from components.model import N_CAR, ElevatorModel
from components.newmark import BlockSolver, NewmarkStepper

M1, K1 = 2.0, 800.0            # SDOF: omega = 20 rad/s
W = np.sqrt(K1 / M1)


def sdof(dt, c=0.0, q0=1.0, v0=0.0, force=lambda t: 0.0, **kw):
    return NewmarkStepper([[M1]], [[c]], [[K1]], dt, q0=[q0], v0=[v0], F0=[force(0.0)], **kw)


def run(stepper, t_end, force=lambda t: 0.0):
    n = int(round(t_end / stepper.coeffs.dt))
    q = [stepper.state.q[0]]
    for _ in range(n):
        stepper.step(np.array([force(stepper.t + stepper.coeffs.dt)]))
        q.append(stepper.state.q[0])
    return np.array(q)


def forced_closed_form(t, m, c, k, F0, Om):
    """Exact response of m x'' + c x' + k x = F0 sin(Om t) from rest."""
    wn = np.sqrt(k / m)
    z = c / (2 * np.sqrt(k * m))
    wd = wn * np.sqrt(1 - z**2)
    X = F0 / np.sqrt((k - m * Om**2) ** 2 + (c * Om) ** 2)
    phi = np.arctan2(c * Om, k - m * Om**2)
    xp = X * np.sin(Om * t - phi)
    # homogeneous part fitted to x(0) = x'(0) = 0
    A = X * np.sin(phi)
    B = (z * wn * A - X * Om * np.cos(phi)) / wd
    return xp + np.exp(-z * wn * t) * (A * np.cos(wd * t) + B * np.sin(wd * t))


def test_free_vibration_closed_form():
    dt = 1e-4
    q = run(sdof(dt), 1.0)
    t = np.arange(len(q)) * dt
    np.testing.assert_allclose(q, np.cos(W * t), atol=2e-5)


def test_forced_damped_closed_form():
    c, F0, Om = 8.0, 50.0, 13.0
    f = lambda t: F0 * np.sin(Om * t)
    dt = 1e-4
    q = run(sdof(dt, c=c, q0=0.0, force=f), 2.0, f)
    t = np.arange(len(q)) * dt
    exact = forced_closed_form(t, M1, c, K1, F0, Om)
    assert np.max(np.abs(q - exact)) < 1e-5 * np.max(np.abs(exact))


@pytest.mark.parametrize("c", [0.0, 8.0])
def test_second_order_convergence(c):
    F0, Om = 50.0, 13.0
    f = lambda t: F0 * np.sin(Om * t)
    errors = []
    for dt in (4e-3, 2e-3, 1e-3):
        q = run(sdof(dt, c=c, q0=0.0, force=f), 1.0, f)
        t = np.arange(len(q)) * dt
        errors.append(np.max(np.abs(q - forced_closed_form(t, M1, c, K1, F0, Om))))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    np.testing.assert_allclose(orders, 2.0, atol=0.1)


def test_first_order_for_gamma_above_half():
    # gamma > 1/2 adds numerical damping and drops to first order: the test can tell.
    errors = []
    for dt in (2e-3, 1e-3):
        q = run(sdof(dt, beta=0.3025, gamma=0.6), 1.0)
        errors.append(np.max(np.abs(q - np.cos(W * np.arange(len(q)) * dt))))
    assert np.log2(errors[0] / errors[1]) == pytest.approx(1.0, abs=0.15)


def energy(model, K, s):
    return 0.5 * s.v @ model.M @ s.v + 0.5 * s.q @ K @ s.q


def test_energy_conserved_17dof_undamped():
    model = ElevatorModel()
    K = model.K(np.full(12, 1.29e5))
    q0 = np.zeros(17)
    q0[:5] = [1e-3, -2e-3, 1e-4, 3e-4, -2e-4]
    st = NewmarkStepper(model.M, np.zeros((17, 17)), K, 1e-3, q0=q0, n_block=N_CAR)
    E0 = energy(model, K, st.state)
    drift = max(abs(energy(model, K, st.step(np.zeros(17))) - E0) for _ in range(3000))
    assert drift < 1e-10 * E0


def test_unconditionally_stable_at_large_step():
    period = 2 * np.pi / W
    q = run(sdof(10 * period), 50 * 10 * period)
    # Average acceleration: amplitude never grows, even at dt = 10 T.
    assert np.max(np.abs(q)) <= 1.0 + 1e-12


def test_step_time_is_on_integer_grid():
    st = sdof(0.1, t0=0.3)
    for _ in range(1000):
        st.step(np.zeros(1))
    assert st.n == 1000 and st.t == 0.3 + 1000 * 0.1


def test_block_solver_matches_dense():
    model = ElevatorModel()
    K = model.K(np.linspace(1.2e5, 1.4e5, 12)) + 1e3 * model.M
    b = np.random.default_rng(1).normal(size=17)
    np.testing.assert_allclose(BlockSolver(K, N_CAR).solve(b), np.linalg.solve(K, b), rtol=1e-10)


def test_newton_duffing_against_reference():
    # m x'' + k x + k3 x^3 = 0: Newton-Newmark converges at 2nd order to solve_ivp.
    k3 = 5e5
    g = lambda q: (np.array([k3 * q[0] ** 3]), np.array([[3 * k3 * q[0] ** 2]]))
    ref = solve_ivp(lambda t, y: [y[1], -(K1 * y[0] + k3 * y[0] ** 3) / M1], (0, 0.5), [0.05, 0.0],
                    rtol=1e-12, atol=1e-14, dense_output=True)
    errors = []
    for dt in (2e-3, 1e-3):
        st = NewmarkStepper([[M1]], [[0.0]], [[K1]], dt, q0=[0.05], v0=[0.0], F0=[0.0], internal_force=g)
        q = run(st, 0.5)
        errors.append(np.max(np.abs(q - ref.sol(np.arange(len(q)) * dt)[0])))
    assert np.log2(errors[0] / errors[1]) == pytest.approx(2.0, abs=0.15)


def test_invalid_coefficients():
    with pytest.raises(ValueError, match="dt"):
        sdof(0.0)


def test_set_stiffness_refactors_and_checks_shape():
    # from q = 0 the initial acceleration does not depend on K: changing K at once
    # must give exactly the oscillator built with the new K
    changed = sdof(1e-3, q0=0.0, v0=1.0)
    changed.set_stiffness([[4 * K1]])
    direct = NewmarkStepper([[M1]], [[0.0]], [[4 * K1]], 1e-3, q0=[0.0], v0=[1.0], F0=[0.0])
    np.testing.assert_array_equal(run(changed, 0.5), run(direct, 0.5))
    t = np.arange(501) * 1e-3
    np.testing.assert_allclose(run(sdof(1e-3, q0=0.0, v0=1.0), 0.5), np.sin(W * t) / W, atol=1e-4)
    with pytest.raises(ValueError, match="shape"):
        changed.set_stiffness(np.eye(2))
    with pytest.raises(TypeError):
        NewmarkStepper([[M1]], [[0.0]], [[K1]], 1e-3, [1.0])  # initial values are keyword-only
