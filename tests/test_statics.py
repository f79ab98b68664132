"""Quasi-static contact equilibrium: condensed Newton, the step-by-step tracker, lift-off detection."""

import numpy as np
import pytest

from components.dynamics import ElevatorDynamics
from components.model import N_CAR
from components.statics import StaticTracker


@pytest.fixture(scope="module")
def statics():
    return ElevatorDynamics(stiffness_mode="quasi_static").statics


def ramp(n: int, peak: float) -> np.ndarray:
    """Smooth aero loads (n, 5) rising to about ``peak`` [N] on F_hx, with moments."""
    s = np.linspace(0.0, 1.0, n)[:, None]
    return peak * (3 * s**2 - 2 * s**3) * np.array([1.0, 0.3, 0.5, -0.4, 0.2])


def residual(statics, aero: np.ndarray, f: np.ndarray) -> float:
    """Largest |r| [N] of the condensed equations with q_c solved from the car rows (least squares)."""
    r2 = f * statics.inv_A * (1.0 + statics.log_c - np.log(f)) - statics.delta0 + (f - statics.F_pre) * statics.K_rr_inv
    q, *_ = np.linalg.lstsq(statics.Gs, -r2, rcond=None)
    r1 = statics.B_c @ aero + (f - statics.F_pre) @ statics.Gs
    return float(max(np.max(np.abs(r1)), np.max(np.abs(r2 + statics.Gs @ q)) / statics.inv_A))


def test_tracker_follows_the_root(statics):
    aero = ramp(400, 150.0)
    tracker = StaticTracker(statics)
    tracker.reset(statics.solve(aero[0])[1])
    for a in aero[1:]:
        tracker.aero[:] = a
        tracker.track()
        # Newton itself is accurate to ~1e-11 N here (conditioning of the force split)
        np.testing.assert_allclose(tracker.f, statics.solve(a)[1], rtol=0, atol=1e-9)  # a fast ramp: 0.4 s at 1 ms
    assert residual(statics, aero[-1], tracker.f) < 1e-9
    assert tracker.refreshes < len(aero) // 4  # mostly one product per step, the Jacobian kept


def test_tracker_logs_of_scaled_forces(statics):
    scales = (np.full(12, 0.025), np.linspace(1.0, 2.0, 12))
    tracker = StaticTracker(statics, scales)
    tracker.reset(statics.solve(np.array([50.0, 0, 0, 0, 0]))[1])
    tracker.aero[:] = [60.0, 1.0, 0, 0, 0]
    tracker.track()
    np.testing.assert_allclose(tracker.log_scaled, np.log(np.concatenate([s * tracker.f for s in scales])),
                               rtol=1e-15)


def test_tracker_state_round_trip(statics):
    aero = ramp(60, 200.0)
    tracker = StaticTracker(statics)
    tracker.reset(statics.solve(aero[0])[1])
    for a in aero[1:30]:
        tracker.aero[:] = a
        tracker.track()
    saved = tracker.get_state()
    run = []
    for a in aero[30:]:
        tracker.aero[:] = a
        tracker.track()
        run.append(tracker.f.copy())
    tracker.set_state(saved)
    for a, f in zip(aero[30:], run):
        tracker.aero[:] = a
        tracker.track()
        np.testing.assert_array_equal(tracker.f, f)


def test_tracker_on_the_paper_ride_is_the_newton_solution(statics):
    from components.aero import AeroLoad
    from components.profile import paper_profile

    t = np.arange(0, 22001) * 1e-3
    _, v, _ = paper_profile().evaluate(t)
    aero = AeroLoad().loads(t, v)
    tracker = StaticTracker(statics)
    tracker.reset(statics.solve(aero[0])[1])
    for n in range(1, len(t)):
        tracker.aero[:] = aero[n]
        tracker.track()
        if n % 1000 == 0:
            np.testing.assert_allclose(tracker.f, statics.solve(aero[n])[1], rtol=0, atol=1e-12)


def test_tracker_reports_lost_contact(statics):
    tracker = StaticTracker(statics)
    tracker.reset(statics.solve(np.zeros(5))[1])
    tracker.aero[:] = [1e5, 0, 0, 0, 0]  # unloads rollers far past zero force
    with pytest.raises(ValueError, match="quasi-static contact lost"):
        tracker.track()  # in the step that loses contact, not a non-convergence later


def test_condensed_solution_balances_the_car(statics):
    aero = np.array([110.0, -20.0, 5.0, 3.0, -2.0])
    q, f = statics.solve(aero)
    assert q.shape == (N_CAR,) and residual(statics, aero, f) < 1e-9


# -- k_c of a ride: the load-line interpolant against Newton at every load ------------------------

def ride_loads(config, dt: float = 1e-3, t_stop: float = 22.0) -> np.ndarray:
    """Aero loads (N, 5) of the paper ride under ``config`` on a grid of ``dt`` [s]."""
    t = np.arange(int(round(t_stop / dt)) + 1) * dt
    return config.aero.loads(t, config.profile.evaluate(t)[1])


def newton_k_c(dyn, loads: np.ndarray) -> np.ndarray:
    """Secant k_c (N, 12) of today's exact path: condensed Newton at every load."""
    return dyn.contacts.secant(dyn.statics.solve(loads)[1])


def test_load_line_k_c_is_newton_on_the_paper_ride():
    from components.monolithic import MonolithicConfig, contact_stiffness, contact_stiffness_path

    dyn = ElevatorDynamics(stiffness_mode="quasi_static")
    loads = ride_loads(MonolithicConfig())
    k, path = contact_stiffness_path(dyn, loads)
    assert path == "load_line"
    ref = newton_k_c(dyn, loads)
    assert np.ptp(ref[:, 0]) > 1e-2 * ref[0, 0]  # k_c varies along the ride: not a trivial check
    np.testing.assert_allclose(k, ref, rtol=1e-12, atol=0)
    np.testing.assert_array_equal(k[:, [1, 4, 7, 10]], ref[:, [1, 4, 7, 10]])  # F_hx only: y-rollers at F_pre
    np.testing.assert_array_equal(contact_stiffness(dyn, loads), k)


def sensitivity_configs(n_random: int, seed: int = 7):
    """Configs of the sensitivity study's default ranges: both corners and random points."""
    from elevator_cosim import paper_study as ps
    from elevator_cosim import sensitivity as sa

    bounds = {k: (lo, hi) for k, (lo, hi, _) in sa.DEFAULT_RANGES.items()}
    rng = np.random.default_rng(seed)
    points = [{k: b[i] for k, b in bounds.items()} for i in (0, 1)]
    points += [{k: rng.uniform(*b) for k, b in bounds.items()} for _ in range(n_random)]
    variant = ps.VARIANTS[sa.SensitivityPlan.variant]
    return [variant.config(22.0, 1e-3, p) for p in points]


@pytest.mark.parametrize("config", sensitivity_configs(4), ids=["low", "high", "r1", "r2", "r3", "r4"])
def test_load_line_k_c_is_newton_over_the_sensitivity_ranges(config):
    from components.monolithic import contact_stiffness_path

    dyn = ElevatorDynamics(config.params, config.dt, "quasi_static", variant=config.variant)
    loads = ride_loads(config, dt=5e-3)
    k, path = contact_stiffness_path(dyn, loads)
    assert path == "load_line"
    np.testing.assert_allclose(k, newton_k_c(dyn, loads), rtol=1e-12, atol=0)


def test_load_line_near_lift_off_refines_its_nodes(caplog):
    from components.aero import AeroCoefficients, AeroLoad
    from components.monolithic import MonolithicConfig, contact_stiffness_path

    # F_hx up to ~280 N: the unloaded rollers near 0 N, k_c(s) near its singularity
    config = MonolithicConfig(aero=AeroLoad(coefficients=AeroCoefficients(C_hx=3.0)))
    dyn = ElevatorDynamics(stiffness_mode="quasi_static")
    loads = ride_loads(config, dt=5e-3)
    with caplog.at_level("DEBUG", logger="components.statics"):
        k, path = contact_stiffness_path(dyn, loads)
    assert path == "load_line" and "interpolant: 16 nodes" not in caplog.text and "interpolant: 20 nodes" not in caplog.text
    np.testing.assert_allclose(k, newton_k_c(dyn, loads), rtol=1e-12, atol=0)


def test_load_line_accepts_round_off_and_refuses_other_loads():
    from components.statics import load_line

    s = np.linspace(0.0, 1.0, 101)
    L0 = np.array([110.0, -20.0, 5.0, 3.0, -2.0])
    loads = np.outer(s, L0)
    found = load_line(loads * (1.0 + 2.0 * np.finfo(float).eps))
    assert found is not None
    np.testing.assert_allclose(np.outer(*found), loads, rtol=0, atol=1e-12)
    bent = loads.copy()
    bent[50, 1] += 1e-10 * 110.0  # far below any physical effect, far above round-off
    assert load_line(bent) is None
    nan = loads.copy()
    nan[3, 2] = np.nan
    assert load_line(nan) is None
    s0, _ = load_line(np.zeros((4, 5)))
    np.testing.assert_array_equal(s0, 0.0)


def test_non_collinear_loads_take_newton_at_every_load():
    from components.aero import AeroLoad, CoefficientTable
    from components.monolithic import MonolithicConfig, contact_stiffness_path

    # C_hy grows with time: the loads leave the line of the first one
    table = CoefficientTable([0.0, 22.0], [[1.2, 0.0, 0.0, 0.0, 0.0], [1.2, 0.5, 0.1, 0.0, 0.0]])
    dyn = ElevatorDynamics(stiffness_mode="quasi_static")
    loads = ride_loads(MonolithicConfig(aero=AeroLoad(coefficients=table)), dt=1e-2)
    k, path = contact_stiffness_path(dyn, loads)
    assert path == "newton"
    np.testing.assert_array_equal(k, newton_k_c(dyn, loads))


def test_load_line_failing_its_check_falls_back_to_newton(monkeypatch):
    from components import statics as st
    from components.monolithic import MonolithicConfig, contact_stiffness_path

    dyn = ElevatorDynamics(stiffness_mode="quasi_static")
    loads = ride_loads(MonolithicConfig(), dt=1e-2)
    monkeypatch.setattr(st, "LINE_NODES", (3,))  # a quadratic cannot hold k_c to 1e-14
    k, path = contact_stiffness_path(dyn, loads)
    assert path == "newton"
    np.testing.assert_array_equal(k, newton_k_c(dyn, loads))


def test_lost_contact_on_the_load_line_solves_the_full_model():
    from components.aero import AeroCoefficients, AeroLoad
    from components.monolithic import MonolithicConfig, contact_stiffness_path

    dyn = ElevatorDynamics(stiffness_mode="quasi_static")
    loads = ride_loads(MonolithicConfig(aero=AeroLoad(coefficients=AeroCoefficients(C_hx=400.0))), t_stop=1.0)
    k, path = contact_stiffness_path(dyn, loads)
    assert path == "full_model"
    assert k.min() == 0.0 and np.all(k[:, [1, 4, 7, 10]] > 0)  # rollers 1/4/9/12 lift off, the others hold
    np.testing.assert_array_equal(k[0], dyn.contacts.secant(dyn.statics.solve(loads[0])[1]))  # at rest
