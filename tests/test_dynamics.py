"""ElevatorDynamics: statics, contact-force balance, stiffness modes, state round trip."""

import numpy as np
import pytest

from components.dynamics import OUTPUT_NAMES, ElevatorDynamics
from components.model import N_CAR
from components.params import DEFAULT_PARAMS

X_LOADED = [2, 5, 6, 9]     # rollers 3, 6, 7, 10 (0-based)
X_UNLOADED = [0, 3, 8, 11]  # rollers 1, 4, 9, 12
Y_ROLLERS = [1, 4, 7, 10]
OUT = {n: i for i, n in enumerate(OUTPUT_NAMES)}


def settle(mode, F_hx, t_end=80.0, dt=4e-2):
    """Ramp F_hx in smoothly over 5 s, then hold until the car is at rest.

    The transient decays in time, not in steps, and the average-acceleration
    Newmark step is unconditionally stable with the exact static limit, so a
    coarse step reaches the same rest state (balance to ~1e-15 at 4e-2 s and at
    1e-2 s) at a quarter of the cost.
    """
    d = ElevatorDynamics(dt=dt, stiffness_mode=mode)
    d.initialize(np.zeros(5), np.zeros(12))
    for n in range(1, int(round(t_end / dt)) + 1):
        ramp = min(n * dt / 5.0, 1.0)
        d.step(np.array([F_hx * (3 * ramp**2 - 2 * ramp**3), 0, 0, 0, 0]), np.zeros(12))
    return d


def test_fixed_mode_static_deflection_matches_stiffness():
    d = settle("fixed", 100.0)
    K = d.model.K(d.k_c)
    q_static = np.linalg.solve(K, d.model.load(np.array([100.0, 0, 0, 0, 0]), d.k_c, np.zeros(12)))
    np.testing.assert_allclose(d.state.q, q_static, rtol=1e-6, atol=1e-12)


@pytest.mark.parametrize("mode", ["fixed", "quasi_static", "nonlinear"])
def test_contact_forces_balance_aero_load(mode):
    F_hx = 110.0
    d = settle(mode, F_hx)
    f = d.outputs()[OUT["f_c1"]:OUT["f_c12"] + 1]
    s = d.model.facing
    x = X_LOADED + X_UNLOADED
    # At rest the rail carries the aero force: sum of s_i (f_i - F_pre) over x rollers.
    assert np.sum(s[x] * (f[x] - DEFAULT_PARAMS.F_pre)) == pytest.approx(F_hx, rel=1e-5)
    assert np.all(f[X_LOADED] > DEFAULT_PARAMS.F_pre) and np.all(f[X_UNLOADED] < DEFAULT_PARAMS.F_pre)
    np.testing.assert_allclose(f[Y_ROLLERS], DEFAULT_PARAMS.F_pre, rtol=1e-9)


def test_quasi_static_stiffness_follows_load():
    d = ElevatorDynamics(stiffness_mode="quasi_static")
    d.initialize(np.zeros(5), np.zeros(12))
    k0 = d.k_c.copy()
    d.step(np.array([110.0, 0, 0, 0, 0]), np.zeros(12))
    assert np.all(d.k_c[X_LOADED] > k0[X_LOADED])
    assert np.all(d.k_c[X_UNLOADED] < k0[X_UNLOADED])
    np.testing.assert_allclose(d.k_c[Y_ROLLERS], k0[Y_ROLLERS], rtol=1e-14)
    # a second solve (another starting point) agrees to the solver's 1e-9 N force tolerance
    f = d.static_contact_forces(np.array([110.0, 0, 0, 0, 0]))
    np.testing.assert_allclose(d.k_c, d.contacts.secant(f), rtol=1e-10)


def test_quasi_static_without_aero_equals_fixed():
    rng = np.random.default_rng(3)
    e = rng.normal(0, 1e-4, (300, 12))
    runs = []
    for mode in ("fixed", "quasi_static"):
        d = ElevatorDynamics(stiffness_mode=mode)
        d.initialize(np.zeros(5), np.zeros(12))
        runs.append(np.array([d.step(np.zeros(5), e_n).q for e_n in e]))
    np.testing.assert_allclose(runs[0], runs[1], rtol=1e-9, atol=1e-15)


def test_nonlinear_small_amplitude_is_tangent_linear():
    # Small excitation: the nonlinear contact linearises to the tangent stiffness at F_pre.
    rng = np.random.default_rng(4)
    e = 1e-7 * rng.normal(size=(400, 12))
    nl = ElevatorDynamics(stiffness_mode="nonlinear")
    nl.initialize(np.zeros(5), np.zeros(12))
    lin = ElevatorDynamics(stiffness_mode="fixed")
    lin.initialize(np.zeros(5), np.zeros(12))
    k_t = float(lin.contacts.law.tangent_stiffness(DEFAULT_PARAMS.F_pre))
    lin.set_contact_stiffness(np.full(12, k_t))
    q_nl = np.array([nl.step(np.zeros(5), e_n).q for e_n in e])
    q_lin = np.array([lin.step(np.zeros(5), e_n).q for e_n in e])
    assert np.max(np.abs(q_nl - q_lin)) < 1e-3 * np.max(np.abs(q_lin))


def test_nonlinear_lift_off():
    d = ElevatorDynamics(stiffness_mode="nonlinear")
    d.initialize(np.zeros(5), np.zeros(12))
    e = np.zeros(12)
    e[2] = 2e-3  # rail surface moves away from roller 3 by far more than its preload deflection
    for _ in range(200):
        d.step(np.zeros(5), e)
    assert d.f_c[2] == 0.0 and d.k_c[2] == 0.0


@pytest.mark.parametrize("mode", ["fixed", "quasi_static", "nonlinear"])
def test_state_round_trip(mode):
    rng = np.random.default_rng(5)
    loads = np.column_stack([np.linspace(0, 100, 200), np.zeros((200, 4))])
    e = rng.normal(0, 2e-4, (200, 12))
    d = ElevatorDynamics(stiffness_mode=mode)
    d.initialize(loads[0], e[0])
    for n in range(1, 100):
        d.step(loads[n], e[n])
    saved = d.get_state()
    first = [d.step(loads[n], e[n]) and d.outputs() for n in range(100, 200)]
    d.set_state(saved)
    second = [d.step(loads[n], e[n]) and d.outputs() for n in range(100, 200)]
    np.testing.assert_array_equal(np.array(first), np.array(second))
    assert d.n == 199


def test_bad_input_named():
    d = ElevatorDynamics()
    with pytest.raises(ValueError, match="stiffness_mode"):
        ElevatorDynamics(stiffness_mode="stiff")
    with pytest.raises(RuntimeError, match="initialize"):
        d.step(np.zeros(5), np.zeros(12))
    d.initialize(np.zeros(5), np.zeros(12))
    with pytest.raises(ValueError, match="e must have shape"):
        d.step(np.zeros(5), np.zeros(6))


def test_outputs_layout():
    d = ElevatorDynamics()
    d.initialize(np.array([50.0, 0, 0, 0, 0]), np.zeros(12))
    out = d.outputs()
    assert len(out) == len(OUTPUT_NAMES) == 34
    # consistent initial acceleration: a = F/m for the car at rest
    assert out[OUT["a_cx"]] == pytest.approx(50.0 / DEFAULT_PARAMS.m_cf)
    assert d.state.q[:N_CAR].tolist() == [0.0] * N_CAR
