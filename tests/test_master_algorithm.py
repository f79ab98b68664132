"""Master algorithms with closed-form answers, on the pure-Python fake slaves (fast tier) and on
the same models built as pythonfmu FMUs (``slow``)."""
from __future__ import annotations

import logging

import numpy as np
import pytest
from scipy.linalg import expm

from cosim.scenario import ScenarioError
from cosim.spec import Event
from fmu_sources.helpers import comp, conn, make_backend, ref, scenario


@pytest.fixture(scope="module", params=["fake", pytest.param("fmu", marks=pytest.mark.slow)])
def fmus(request, tmp_path_factory):
    return make_backend(request.param, tmp_path_factory)


def run(backend, sc):
    return backend.run(sc)


def chain(algorithm, **kw):
    return scenario(
        [comp("r", "Ramp"), comp("g", "Gain", k=2.0), comp("g2", "Gain", k=3.0)],
        [conn("r.y", "g.u"), conn("g.y", "g2.u")],
        outputs=["r.y", "g.y", "g2.y"],
        start=0.0, stop=1.0, step=0.1, algorithm=algorithm, **kw,
    )


def test_gauss_seidel_chain_sees_upstream_at_end_of_step(fmus):
    df = run(fmus, chain("gauss-seidel"))
    t = 0.1 * np.arange(11)
    np.testing.assert_allclose(df["time"], t, rtol=0, atol=0)
    np.testing.assert_allclose(df["g.y"], 2 * t, rtol=1e-14)
    np.testing.assert_allclose(df["g2.y"], 6 * t, rtol=1e-14)


def test_jacobi_chain_has_one_step_delay_per_coupling(fmus):
    df = run(fmus, chain("jacobi"))
    t = 0.1 * np.arange(11)
    delayed1 = np.concatenate(([0.0], t[:-1]))
    delayed2 = np.concatenate(([0.0, 0.0], t[:-2]))
    np.testing.assert_allclose(df["r.y"], t, rtol=1e-14)
    np.testing.assert_allclose(df["g.y"], 2 * delayed1, rtol=1e-14)
    np.testing.assert_allclose(df["g2.y"], 6 * delayed2, rtol=1e-14)


def test_time_grid_is_not_accumulated(fmus):
    sc = scenario([comp("r", "Ramp")], outputs=["r.y"], start=0.0, stop=10.0, step=1e-3)
    df = run(fmus, sc)
    n = np.arange(10001)
    assert np.array_equal(df["time"].to_numpy(), 0.0 + n * 1e-3)


def test_connection_factor_and_offset(fmus):
    sc = scenario([comp("r", "Ramp"), comp("g", "Gain")], [conn("r.y", "g.u", factor=-2.0, offset=0.5)],
                  outputs=["g.y"], stop=1.0, step=0.25)
    df = run(fmus, sc)
    np.testing.assert_allclose(df["g.y"], -2.0 * df["time"] + 0.5, rtol=1e-14)


def oscillator_error(fmus, algorithm, step):
    """x1' = -x1 + x2, x2' = -x1 split over two Lag FMUs; max error vs expm over [0, 2]."""
    sc = scenario(
        [comp("l1", "Lag", a=1.0, b=1.0, x0=1.0), comp("l2", "Lag", a=0.0, b=-1.0, x0=0.0)],
        [conn("l2.x", "l1.u"), conn("l1.x", "l2.u")],
        outputs=["l1.x", "l2.x"], stop=2.0, step=step, algorithm=algorithm,
    )
    df = run(fmus, sc)
    A = np.array([[-1.0, 1.0], [-1.0, 0.0]])
    # exp(A t) x0 for every t at once (A has distinct eigenvalues); one expm checks the diagonalization
    w, V = np.linalg.eig(A)
    c = np.linalg.solve(V, [1.0, 0.0])
    t = df["time"].to_numpy()
    exact = np.real((V[None, :, :] * (c * np.exp(np.outer(t, w)))[:, None, :]).sum(axis=2))
    np.testing.assert_allclose(exact[-1], expm(A * t[-1]) @ [1.0, 0.0], rtol=1e-12)
    return float(np.max(np.abs(df[["l1.x", "l2.x"]].to_numpy() - exact)))


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_first_order_convergence(fmus, algorithm):
    errors = [oscillator_error(fmus, algorithm, h) for h in (0.02, 0.01, 0.005)]
    ratios = [errors[0] / errors[1], errors[1] / errors[2]]
    assert all(1.8 < r < 2.2 for r in ratios), (errors, ratios)


def multirate(extrapolation, algorithm="gauss-seidel", stop=1.2):
    return scenario(
        [comp("r", "Ramp", step_multiple=4), comp("g", "Gain", k=2.0)],
        [conn("r.y", "g.u")],
        outputs=["r.y", "r.steps", "g.y"], stop=stop, step=0.1,
        algorithm=algorithm, extrapolation=extrapolation,
    )


def test_multirate_hold(fmus):
    df = run(fmus, multirate("hold"))
    m = np.arange(13)
    t = 0.1 * m
    held = 0.1 * (4 * (m // 4))  # slow component's latest communication point
    np.testing.assert_allclose(df["r.y"], held, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(df["g.y"], 2 * held, rtol=1e-14, atol=1e-15)
    assert df["r.steps"].iloc[-1] == 3
    assert np.allclose(df["time"], t)


def test_multirate_linear_extrapolation_is_exact_for_a_ramp(fmus):
    df = run(fmus, multirate("linear"))
    t = 0.1 * np.arange(13)
    # before its second communication point the slow source can only be held
    expected = np.where(np.arange(13) < 4, 0.0, 2 * t)
    np.testing.assert_allclose(df["g.y"], expected, rtol=1e-12, atol=1e-14)


def test_multirate_jacobi_linear(fmus):
    df = run(fmus, multirate("linear", algorithm="jacobi"))
    m = np.arange(13)
    expected = np.where(m < 5, 0.0, 2 * 0.1 * (m - 1))
    np.testing.assert_allclose(df["g.y"], expected, rtol=1e-12, atol=1e-14)


def test_multirate_shortened_last_step(fmus):
    df = run(fmus, multirate("hold", stop=1.0))
    assert df["r.steps"].iloc[-1] == 3  # steps at t=0.4, 0.8 and a short one to 1.0
    assert df["r.y"].iloc[-1] == pytest.approx(1.0, rel=1e-14)


def test_events_set_and_bias(fmus):
    sc = scenario(
        [comp("r", "Ramp"), comp("g1", "Gain", k=2.0), comp("g2", "Gain")],
        [conn("r.y", "g1.u"), conn("r.y", "g2.u")],
        outputs=["r.y", "g1.y", "g2.y"], stop=1.0, step=0.1,
        events=[
            Event(0.3, ref("g1.u"), "bias", 1.0),   # connected input: persistent offset
            Event(0.5, ref("g2.u"), "set", 7.0),    # connected input: overrides the connection
            Event(0.61, ref("g1.k"), "set", 10.0),  # parameter; nearest grid step is 0.6
            Event(0.8, ref("r.offset"), "bias", 0.5),
        ],
    )
    df = run(fmus, sc)
    m = np.arange(11)
    t = 0.1 * m
    r = t + np.where(m >= 9, 0.5, 0.0)
    np.testing.assert_allclose(df["r.y"], r, rtol=1e-14)
    u1 = r + np.where(m >= 4, 1.0, 0.0)
    k1 = np.where(m >= 7, 10.0, 2.0)
    np.testing.assert_allclose(df["g1.y"], k1 * u1, rtol=1e-14)
    np.testing.assert_allclose(df["g2.y"], np.where(m >= 6, 7.0, r), rtol=1e-14)


def loop(**kw):
    return scenario(
        [comp("r", "Ramp", offset=1.0), comp("s", "Sum"), comp("g", "Gain", k=0.1)],
        [conn("r.y", "s.u1"), conn("s.y", "g.u"), conn("g.y", "s.u2")],
        outputs=["s.y", "g.y"], stop=0.5, step=0.1, **kw,
    )


def test_algebraic_loop_refused_with_cycle_named(fmus):
    with pytest.raises(ScenarioError, match=r"s\.y -> g\.u -> g\.y -> s\.u2 -> s\.y"):
        fmus.system(loop())


def test_algebraic_loop_iterated_every_step(fmus):
    df = run(fmus, loop(fixed_point=True, fixed_point_tolerance=1e-12, max_iterations=50))
    np.testing.assert_allclose(df["s.y"], (1.0 + df["time"]) / 0.9, rtol=1e-10)


def test_algebraic_loop_fixed_point_at_init_only(fmus, caplog):
    with caplog.at_level(logging.WARNING, logger="cosim.system"):
        df = run(fmus, loop(fixed_point=True, algorithm="jacobi", fixed_point_tolerance=1e-12, max_iterations=50))
    assert "initialization only" in caplog.text
    assert df["s.y"].iloc[0] == pytest.approx(1.0 / 0.9, rel=1e-10)


def test_init_fixed_point_not_converging_is_reported(fmus):
    from cosim.errors import CosimError

    with pytest.raises(CosimError, match="fixed point"):
        run(fmus, loop(fixed_point=True, algorithm="jacobi", fixed_point_tolerance=1e-12, max_iterations=3))
