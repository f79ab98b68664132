"""17-DOF matrices: symmetry, definiteness, the paper's closed-form K11 entries, eigenfrequencies."""

import numpy as np
import pytest
import scipy.linalg as sla

from components.model import N_CAR, ElevatorModel
from components.params import DEFAULT_PARAMS

KC = 1.29e5


@pytest.fixture
def model():
    return ElevatorModel(DEFAULT_PARAMS.replace(h_1=2.3, h_2=1.7))


def test_symmetric_and_definite(model):
    K, C, M = model.K(np.full(12, KC)), model.C, model.M
    for A in (K, C, M):
        np.testing.assert_allclose(A, A.T, atol=0)
    assert np.all(np.linalg.eigvalsh(M) > 0)
    assert np.all(np.linalg.eigvalsh(K) > 0)
    assert np.all(np.linalg.eigvalsh(C) > -1e-9 * np.abs(C).max())


def test_K11_matches_paper_closed_forms(model):
    p = model.params
    ks, h1, h2, wg = p.k_s, p.h_1, p.h_2, p.w_g
    K11 = model.K(np.full(12, KC))[:N_CAR, :N_CAR]
    expected = np.array([
        [8 * ks, 0, 0, 4 * ks * (h1 - h2), 0],
        [0, 4 * ks, 2 * ks * (h1 - h2), 0, 0],
        [0, 2 * ks * (h1 - h2), 2 * ks * (h1**2 + h2**2), 0, 0],
        [4 * ks * (h1 - h2), 0, 0, 4 * ks * (h1**2 + h2**2), 0],
        [0, 0, 0, 0, 8 * ks * wg**2],  # the paper prints 8 k_s w_g: a typo (units)
    ])
    np.testing.assert_allclose(K11, expected, rtol=1e-14, atol=1e-9)


def test_K22_and_C22(model):
    p = model.params
    k_c = np.linspace(1.2e5, 1.4e5, 12)
    np.testing.assert_allclose(model.K(k_c)[N_CAR:, N_CAR:], np.diag(p.k_s + k_c))
    np.testing.assert_allclose(model.C[N_CAR:, N_CAR:], p.c_gf * np.eye(12))


def test_K12_rows_match_attachment_kinematics(model):
    p = model.params
    K12 = model.K(np.full(12, KC))[:N_CAR, N_CAR:]
    # x_cf row: -k_s on every x roller; y_cf row: -k_s on every y roller.
    x_rollers = [0, 2, 3, 5, 6, 8, 9, 11]
    np.testing.assert_allclose(K12[0, x_rollers], -p.k_s)
    np.testing.assert_allclose(K12[1, [1, 4, 7, 10]], -p.k_s)
    # theta_y row: -k_s h1 for top x rollers, +k_s h2 for bottom ones.
    np.testing.assert_allclose(K12[3, [0, 2, 3, 5]], -p.k_s * p.h_1)
    np.testing.assert_allclose(K12[3, [6, 8, 9, 11]], p.k_s * p.h_2)


def test_x_mode_against_series_springs():
    # h1 = h2 decouples x from pitch; with light rollers the car rides on 8
    # series springs k_s--k_c, so f = sqrt(8 k_ser / m) / 2 pi.
    p = DEFAULT_PARAMS.replace(h_1=2.0, h_2=2.0, m_g=1e-4)
    m = ElevatorModel(p)
    w2, modes = sla.eigh(m.K(np.full(12, KC)), m.M)
    k_ser = p.k_s * KC / (p.k_s + KC)
    x_mode = np.argmax(np.abs(modes[0, :]) / np.linalg.norm(modes[:N_CAR, :], axis=0))
    assert np.sqrt(w2[x_mode]) == pytest.approx(np.sqrt(8 * k_ser / p.m_cf), rel=1e-5)


def test_roller_mode_against_clamped_roller():
    # A very heavy car is a fixed base: each roller vibrates at sqrt((k_s + k_c)/m_g).
    p = DEFAULT_PARAMS.replace(m_cf=1e9, J_x=1e9, J_y=1e9, J_z=1e9)
    m = ElevatorModel(p)
    w2 = sla.eigh(m.K(np.full(12, KC)), m.M, eigvals_only=True)
    np.testing.assert_allclose(np.sqrt(w2[N_CAR:]), np.sqrt((p.k_s + KC) / p.m_g), rtol=1e-6)


def test_aero_load_mapping(model):
    F = model.load(np.array([1.0, 2.0, 3.0, 4.0, 5.0]), np.zeros(12), np.zeros(12))
    # F_hx->x, F_hy->y, M_pm->theta_y, M_ym->theta_z, M_rm->theta_x
    np.testing.assert_array_equal(F[:N_CAR], [1.0, 2.0, 5.0, 3.0, 4.0])
    np.testing.assert_array_equal(F[N_CAR:], 0.0)


def test_newmark_free_vibration_oscillates_at_the_eigenfrequency():
    # Released from its lowest mode shape, the undamped 17-DOF model must oscillate at
    # that mode's eigh frequency (Newmark's period error is O((w dt)^2), ~1e-6 here).
    from components.newmark import NewmarkStepper

    m = ElevatorModel()
    K = m.K(np.full(12, KC))
    w2, modes = sla.eigh(K, m.M)
    period = 2 * np.pi / np.sqrt(w2[0])
    dt = period / 2000
    st = NewmarkStepper(m.M, np.zeros((17, 17)), K, dt, q0=1e-3 * modes[:, 0], n_block=N_CAR)
    q = [st.state.q @ m.M @ modes[:, 0]]
    for _ in range(int(3.2 * 2000)):
        q.append(st.step(np.zeros(17)).q @ m.M @ modes[:, 0])
    q = np.array(q)
    crossings = np.flatnonzero(np.diff(np.signbit(q)))  # upward and downward zero crossings
    t_cross = (crossings + q[crossings] / (q[crossings] - q[crossings + 1])) * dt
    measured = 2 * np.mean(np.diff(t_cross))
    assert measured == pytest.approx(period, rel=1e-5)
