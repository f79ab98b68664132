"""Tests of components.profile against closed forms and kinematic identities."""

import numpy as np
import pytest
from scipy.integrate import cumulative_trapezoid

from components.profile import (
    JerkLimitedProfile,
    PiecewiseJerkProfile,
    TabulatedProfile,
    make_profile,
    paper_profile,
)

DT = 1e-4


def _grid(t_end: float, dt: float = DT) -> np.ndarray:
    return np.arange(int(round(t_end / dt)) + 1) * dt


def _check_derivatives(prof, t_end):
    """z' = v and v' = a by central differences; v = integral of a."""
    t = _grid(t_end)
    z, v, a = prof.evaluate(t)
    h = 1e-6
    zp, vp, _ = prof.evaluate(t + h)
    zm, vm, _ = prof.evaluate(t - h)
    np.testing.assert_allclose((zp - zm) / (2 * h), v, atol=1e-6)
    # jerk kinks make v' one-sided at segment boundaries: compare away from them
    dv = (vp - vm) / (2 * h)
    smooth = np.abs(dv - a) < 1e-3
    assert smooth.mean() > 0.99
    # midpoint rule: exact for piecewise-constant a with knots on the grid
    a_mid = prof.acceleration(0.5 * (t[1:] + t[:-1]))
    v_int = np.concatenate([[0.0], np.cumsum(a_mid * np.diff(t))]) + v[0]
    np.testing.assert_allclose(v_int, v, atol=1e-6)
    z_int = cumulative_trapezoid(v, t, initial=0.0) + z[0]
    np.testing.assert_allclose(z_int, z, atol=1e-6)


def test_paper_profile_phases():
    p = paper_profile()
    assert p.duration == pytest.approx(22.0, abs=1e-12)
    t = np.arange(7000, 9001) * 1e-3
    np.testing.assert_allclose(p.velocity(t), 6.3, rtol=0, atol=1e-12)
    np.testing.assert_allclose(p.acceleration(t[1:-1]), 0.0, atol=1e-12)
    z, v, a = p.evaluate(np.array([0.0, 22.0, 30.0]))
    np.testing.assert_allclose(v, 0.0, atol=1e-12)
    np.testing.assert_allclose(a, 0.0, atol=1e-12)
    np.testing.assert_allclose(z, [0.0, 75.6, 75.6], atol=1e-9)
    # speed rises strictly in 0..7 and falls strictly in 9..22
    assert np.all(np.diff(p.velocity(_grid(7.0, 1e-2))) > 0)
    assert np.all(np.diff(p.velocity(9.0 + _grid(13.0, 1e-2))) < 0)
    assert p.v_max == pytest.approx(6.3, abs=1e-12)


def test_paper_profile_limits():
    p = paper_profile()
    t = _grid(22.0)
    a = p.acceleration(t)
    assert a.max() <= 1.0 + 1e-12 and a.max() > 0.999
    assert a.min() >= -0.5 - 1e-12 and a.min() < -0.499
    jerk = np.diff(a) / DT
    assert np.abs(jerk).max() <= 1.0 / 0.7 + 1e-6


def test_paper_profile_derivatives():
    _check_derivatives(paper_profile(), 22.0)


# (v_max, a_max, j_max, distance, regime)
REGIMES = [
    (6.0, 1.0, 1.0, 100.0, "full"),  # reaches a_max and v_max
    (6.0, 1.0, 1.0, 10.0, "a_reached_v_not"),  # 2a^3/j^2 = 2 < 10 < v(v/a+a/j)=42
    (6.0, 1.0, 1.0, 1.0, "neither"),  # 1 < 2a^3/j^2
    (0.5, 1.0, 1.0, 10.0, "v_reached_a_not"),  # v_max < a^2/j
]


@pytest.mark.parametrize("v_max,a_max,j_max,distance,regime", REGIMES)
def test_jerk_limited_regimes(v_max, a_max, j_max, distance, regime):
    p = JerkLimitedProfile(v_max, a_max, j_max, distance)
    z, v, a = p.evaluate(np.array([0.0, p.duration, p.duration + 5.0]))
    np.testing.assert_allclose(z, [0.0, distance, distance], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(v, 0.0, atol=1e-12)
    t = _grid(p.duration, 1e-3)
    zz, vv, aa = p.evaluate(t)
    assert np.abs(aa).max() <= a_max * (1 + 1e-12)
    assert np.abs(np.diff(aa) / 1e-3).max() <= j_max * (1 + 1e-9)
    assert vv.max() <= v_max * (1 + 1e-12)
    reached_a = np.abs(aa).max() > a_max * (1 - 1e-9)
    reached_v = p.v_max > v_max * (1 - 1e-12)
    expected = {
        "full": (True, True),
        "a_reached_v_not": (True, False),
        "neither": (False, False),
        "v_reached_a_not": (False, True),
    }[regime]
    assert (reached_a, reached_v) == expected
    _check_derivatives(p, p.duration)


def test_jerk_limited_short_trip_closed_form():
    # neither limit reached: 4 jerk segments of t_j each, d = 2 j t_j^3
    j, d = 2.0, 0.5
    p = JerkLimitedProfile(10.0, 10.0, j, d)
    t_j = (d / (2 * j)) ** (1 / 3)
    assert p.duration == pytest.approx(4 * t_j, rel=1e-12)
    assert p.v_max == pytest.approx(j * t_j**2, rel=1e-12)


@pytest.mark.parametrize("field", ["v_max", "a_max", "j_max", "distance"])
@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan")])
def test_jerk_limited_validation(field, bad):
    kw = dict(v_max=6.0, a_max=1.0, j_max=1.0, distance=10.0)
    kw[field] = bad
    with pytest.raises(ValueError, match=field):
        JerkLimitedProfile(**kw)


def test_piecewise_constant_speed_after_end():
    p = PiecewiseJerkProfile([(1.0, 2.0)], z0=1.0)  # ends at v = 1, a = 2
    z, v, a = p.evaluate(np.array([-1.0, 1.0, 3.0]))
    np.testing.assert_allclose(v, [0.0, 1.0, 1.0])
    np.testing.assert_allclose(a, [0.0, 0.0, 0.0])
    np.testing.assert_allclose(z, [1.0, 1.0 + 1.0 / 3.0, 1.0 + 1.0 / 3.0 + 2.0])


def test_piecewise_validation():
    with pytest.raises(ValueError, match="segments"):
        PiecewiseJerkProfile([(-1.0, 1.0)])
    with pytest.raises(ValueError, match="segments"):
        PiecewiseJerkProfile([])


def test_evaluate_broadcasts_shape():
    p = paper_profile()
    z, v, a = p.evaluate(np.ones((3, 4)))
    assert z.shape == v.shape == a.shape == (3, 4)
    assert np.ndim(p.velocity(1.0)) == 0


def test_tabulated_exact_integration():
    t = np.array([0.0, 1.0, 3.0, 4.0])
    v = np.array([0.0, 2.0, 2.0, 0.0])
    p = TabulatedProfile(t, v, z0=5.0)
    # trapezoid areas: 1, 4, 1
    z, vv, a = p.evaluate(np.array([0.5, 1.0, 2.0, 3.5, 4.0, 10.0]))
    np.testing.assert_allclose(z, [5.25, 6.0, 8.0, 10.0 + 0.75, 11.0, 11.0])
    np.testing.assert_allclose(vv, [1.0, 2.0, 2.0, 1.0, 0.0, 0.0])
    np.testing.assert_allclose(a, [2.0, 0.0, 0.0, -2.0, 0.0, 0.0])
    _check_derivatives(p, 4.0)


def test_tabulated_matches_paper_profile():
    ref = paper_profile()
    t = _grid(22.0, 1e-3)
    p = TabulatedProfile(t, ref.velocity(t))
    tq = np.linspace(0.0, 22.0, 777)
    np.testing.assert_allclose(p.position(tq), ref.position(tq), atol=1e-5)


def test_tabulated_validation():
    with pytest.raises(ValueError, match="t"):
        TabulatedProfile([0.0, 1.0, 1.0], [0.0, 1.0, 0.0])
    with pytest.raises(ValueError, match="v"):
        TabulatedProfile([0.0, 1.0], [0.0, 1.0, 2.0])


def test_csv_round_trip(tmp_path):
    ref = paper_profile()
    t = _grid(22.0, 1e-2)
    path = tmp_path / "run.csv"
    np.savetxt(path, np.column_stack([t, ref.velocity(t)]), delimiter=",",
               header="t,v", comments="", fmt="%.17g")
    p = TabulatedProfile.from_csv(path)
    np.testing.assert_allclose(p.velocity(t), ref.velocity(t), atol=1e-15)
    q = make_profile("table", file=str(path))
    np.testing.assert_allclose(q.position(t), p.position(t))


def test_csv_missing_column(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("t,speed\n0,0\n1,1\n")
    with pytest.raises(ValueError, match=r"bad\.csv.*'v'"):
        TabulatedProfile.from_csv(path)


def test_make_profile():
    p = make_profile("paper")
    assert p.duration == pytest.approx(22.0)
    q = make_profile("jerk_limited", v_max=6.0, a_max=1.0, j_max=1.0, distance=50.0)
    assert q.position(q.duration) == pytest.approx(50.0)
    with pytest.raises(ValueError, match="kind"):
        make_profile("sine")
    with pytest.raises(ValueError, match="distance"):
        make_profile("jerk_limited", v_max=6.0, a_max=1.0, j_max=1.0)
    with pytest.raises(ValueError, match="file"):
        make_profile("table")
