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
