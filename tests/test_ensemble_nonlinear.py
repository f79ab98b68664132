"""Batched Newmark-Newton (nonlinear mode): every run equals its single run, masks, lift-off, memory."""

import tracemalloc
from dataclasses import replace

import numpy as np
import pytest
from scipy.optimize import brentq

from components.batched_newton import (BatchedNewmarkStepper, BatchedNonlinearDynamics, CondensedTangent,
                                       hertz_force)
from components.dynamics import ElevatorDynamics
from components.ensemble import run_ensemble
from components.monolithic import MonolithicConfig, run_monolithic, time_grid
from components.newmark import BlockSolver, NewmarkStepper
from components.model import ModelVariant
from components.params import DEFAULT_PARAMS
from components.rail import PositionRailExcitation, TimeRailExcitation
from numpy_statistics import direct_statistics

SIGNALS = ("a_cx", "a_cy", "alpha_y", "alpha_z", "theta_y", "f_c3", "f_c5", "k_c3")
SEEDS = (0, 3, 11)
STATS = ("max_abs", "rms", "mean_abs", "peak_to_peak")


def single(config, seed):
    return run_monolithic(replace(config, stiffness_mode="nonlinear", rail=config.rail.with_seed(seed)))


def relative_difference(got, ref):
    scale = np.max(np.abs(ref), axis=0)
    return float(np.max(np.abs(got - ref) / np.where(scale > 0, scale, 1.0)))


@pytest.fixture(scope="module")
def rough():
    # twice the paper's rail roughness: rollers lose contact many times in 0.6 s
    return MonolithicConfig(t_stop=0.6, rail=TimeRailExcitation(sigma=1.2e-3))


@pytest.fixture(scope="module")
def refs(rough):
    return {s: single(rough, s) for s in SEEDS}


@pytest.fixture(scope="module")
def ensemble(rough):
    return run_ensemble(rough, SEEDS, ["fixed", "nonlinear"], signals=SIGNALS, statistics=STATS, record=True)


def test_each_nonlinear_run_is_its_single_run(ensemble, refs):
    lifted = 0
    for i, seed in enumerate(SEEDS):
        ref = refs[seed][list(SIGNALS)].to_numpy()
        got = ensemble.series[1, i]
        assert relative_difference(got, ref) <= 1e-12
        np.testing.assert_array_equal(got, ref)  # the default arithmetic is the single run's, bit for bit
        lifted += int(np.sum(refs[seed][[f"f_c{r}" for r in range(1, 13)]].to_numpy() == 0.0))
        row = ensemble.stats[(ensemble.stats.seed == seed) & (ensemble.stats.stiffness_mode == "nonlinear")]
        expected = direct_statistics(ref)
        for j, sig in enumerate(SIGNALS):
            for stat in STATS:
                assert row[f"{sig}.{stat}"].iloc[0] == pytest.approx(expected[stat][j], rel=1e-12, abs=1e-300)
    assert lifted > 100  # the case exercises lift-off (f = 0, k_t = 0)


def test_printed_variant_and_position_rail_are_bit_identical_too():
    cfg = MonolithicConfig(t_stop=0.25, variant=ModelVariant("printed", "printed"),
                           rail=PositionRailExcitation(sigma=1.2e-3, seed=0))
    res = run_ensemble(cfg, [2, 5], ["nonlinear"], signals=SIGNALS, statistics=("rms",), record=True)
    for i, seed in enumerate((2, 5)):
        np.testing.assert_array_equal(res.series[0, i], single(cfg, seed)[list(SIGNALS)].to_numpy())


def test_paired_modes_share_the_excitation(rough, ensemble):
    # the fixed run of each seed still equals its own single run next to the nonlinear batch
    for i, seed in enumerate(SEEDS):
        ref = run_monolithic(replace(rough, stiffness_mode="fixed", rail=rough.rail.with_seed(seed)))
        assert relative_difference(ensemble.series[0, i], ref[list(SIGNALS)].to_numpy()) <= 1e-12
    assert ensemble.stats.stiffness_mode.tolist() == ["fixed", "nonlinear"] * len(SEEDS)


def test_fast_arithmetic_equals_to_round_off(rough, refs):
    cfg = replace(rough, t_stop=0.3)
    res = run_ensemble(cfg, SEEDS, ["nonlinear"], signals=SIGNALS[:5] + ("f_c3",), statistics=("rms",),
                       record=True, nonlinear_exact=False)
    for i, seed in enumerate(SEEDS):
        ref = refs[seed][list(SIGNALS[:5] + ("f_c3",))].to_numpy()[:301]
        # round-off only, amplified by Newmark's a = a0 (q_{n+1} - q_n) - ... (a0 |q| / |a| ~ 1e4)
        assert relative_difference(res.series[0, i], ref) <= 1e-10


def test_small_chunks_and_progress(rough, ensemble, monkeypatch):
    import components.ensemble as ens

    monkeypatch.setattr(ens, "MAX_NONLINEAR_ROWS", 2)
    monkeypatch.setattr(ens, "_EXCITATION_BLOCK", 128)
    calls = []
    res = run_ensemble(rough, SEEDS, ["nonlinear"], signals=SIGNALS, statistics=STATS,
                       progress=lambda d, t: calls.append((d, t)))
    cols = [c for c in res.stats.columns if "." in c]
    expected = ensemble.stats[ensemble.stats.stiffness_mode == "nonlinear"][cols].to_numpy()
    # the same series (bit for bit); the statistics' sums only grouped by other blocks
    np.testing.assert_allclose(res.stats[cols].to_numpy(), expected, rtol=1e-14, atol=0)
    assert calls[-1] == (3 * 600, 3 * 600) and len(calls) > 3


# -- the kernel, away from the elevator ----------------------------------------------------

def _cubic_system():
    """3 DOFs: a dense 1-DOF block and two DOFs with a hardening spring g = k3 q^3 on the diagonal."""
    M = np.diag([2.0, 0.5, 0.3])
    K = np.array([[300.0, -100.0, -50.0], [-100.0, 100.0, 0.0], [-50.0, 0.0, 50.0]])
    C = 0.01 * K
    k3 = np.array([4e6, 9e6])
    return M, C, K, k3


def test_kernel_reproduces_the_single_stepper_with_masks():
    M, C, K, k3 = _cubic_system()
    amplitudes = np.array([0.0, 1e-3, 3e-2, 0.1])  # from linear (1 iteration) to strongly nonlinear

    def single_force(q):
        g = np.zeros(3)
        g[1:] = k3 * q[1:] ** 3
        dg = np.zeros((3, 3))
        dg[[1, 2], [1, 2]] = 3 * k3 * q[1:] ** 2
        return g, dg

    def batch_force(q_d, rows):
        return k3 * q_d**3, 3 * k3 * q_d**2

    q0 = np.zeros((len(amplitudes), 3))
    q0[:, 1] = amplitudes
    dt = 2e-3
    batch = BatchedNewmarkStepper(M, C, K, dt, batch_force, q0=q0, v0=np.zeros_like(q0), F0=np.zeros(3),
                                  n_block=1)
    singles = [NewmarkStepper(M, C, K, dt, q0=q, n_block=1, internal_force=single_force) for q in q0]
    per_step = []
    for n in range(1, 200):
        F = np.array([np.sin(20 * n * dt), 0.0, 0.0])
        before = batch.newton_iterations.copy()
        batch.step(F)
        per_step.append(batch.newton_iterations - before)
        for i, s in enumerate(singles):
            s.step(F)
            np.testing.assert_array_equal(batch.state.q[i], s.state.q)
            np.testing.assert_array_equal(batch.state.a[i], s.state.a)
    assert batch.newton_iterations.tolist() == [s.newton_iterations for s in singles]
    per_step = np.array(per_step)
    assert np.mean(per_step.min(axis=1) < per_step.max(axis=1)) > 0.5  # different counts in one batch
    assert len(set(batch.newton_iterations.tolist())) >= 3


def test_kernel_cap_raises():
    M, C, K, k3 = _cubic_system()
    q0 = np.array([[0.0, 0.1, 0.0]])
    batch = BatchedNewmarkStepper(M, C, K, 2e-3, lambda q, r: (k3 * q**3, 3 * k3 * q**2), q0=q0,
                                  v0=np.zeros_like(q0), F0=np.zeros(3), n_block=1, max_iter=1)
    with pytest.raises(RuntimeError, match="did not converge in 1 iterations"):
        batch.step(np.zeros(3))


@pytest.mark.parametrize("exact", [True, False])
def test_condensed_tangent_solves_the_newton_matrix(exact):
    d = ElevatorDynamics(stiffness_mode="nonlinear")
    K_eff = d.coeffs.effective(d.model.M, d.model.C, d.model.K_s)
    rng = np.random.default_rng(1)
    k_t = rng.uniform(0.0, 2e5, (4, 12))
    k_t[0, :3] = 0.0  # lifted-off rollers
    r = rng.standard_normal((4, 17))
    x = CondensedTangent(K_eff, 5, exact).solve(k_t, r)
    for i in range(4):
        J = K_eff.copy()
        J[range(5, 17), range(5, 17)] += k_t[i]
        np.testing.assert_allclose(J @ x[i], r[i], rtol=0, atol=1e-12 * np.abs(J).max() * np.abs(x[i]).max())
        if exact:
            np.testing.assert_array_equal(x[i], BlockSolver(J, 5).solve(r[i]))


def test_condensed_tangent_needs_the_block_form():
    K = np.eye(4)
    K[2, 3] = 0.1
    with pytest.raises(ValueError, match="diagonal"):
        CondensedTangent(K, 2)


def eq3_force_and_tangent(delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Independent reference: ``F`` solving Eq. 3, ``delta = F / (pi E* l) (1 + ln(pi E* l^3 / (R F)))``,
    by bracketing (``brentq``) from the default parameters, and ``dF/d delta = 1 / (d delta / dF)``."""
    p = DEFAULT_PARAMS
    E_star = p.E_r / (1.0 - p.nu_r**2)
    A, c = np.pi * E_star * p.l_g, np.pi * E_star * p.l_g**3 / p.R_g
    F = np.array([brentq(lambda f: f / A * (1.0 + np.log(c / f)) - d, 1e-300, c, xtol=1e-300,
                         rtol=4 * np.finfo(float).eps, maxiter=500) if d > 0 else 0.0 for d in delta])
    k_t = np.zeros_like(F)
    k_t[F > 0] = A / np.log(c / F[F > 0])
    return F, k_t


def test_hertz_force_and_its_closed_form_solve_eq_3():
    law = ElevatorDynamics().contacts.law
    delta = np.concatenate([np.linspace(-1e-4, 2e-3, 400), [0.0, 1e-9]])
    F_ref, k_ref = eq3_force_and_tangent(delta)
    F, k_t = law.force_and_tangent(delta)  # Lambert W
    np.testing.assert_allclose(F, F_ref, rtol=1e-14, atol=0)
    np.testing.assert_allclose(k_t, k_ref, rtol=1e-14, atol=0)
    for guess in (F * (1 + 1e-4), F * 0.7 + 1.0, np.full_like(F, 40.0), np.zeros_like(F)):
        got_F, got_k = hertz_force(law, delta, guess)  # Halley's iteration, or the closed form without a guess
        np.testing.assert_allclose(got_F, F_ref, rtol=1e-14, atol=0)
        np.testing.assert_allclose(got_k, k_ref, rtol=1e-14, atol=0)
        np.testing.assert_allclose(got_F, F, rtol=2e-15, atol=0)  # the closed form to round-off
        assert np.all(got_F[delta <= 0] == 0.0) and np.all(got_k[delta <= 0] == 0.0)
    with pytest.raises(ValueError, match="validity"):
        hertz_force(law, np.array([1.0]), np.array([40.0]))


def test_batched_dynamics_outputs_and_errors():
    cfg = MonolithicConfig(t_stop=0.05)
    t = time_grid(0.0, 0.05, 1e-3)
    e = np.stack([cfg.rail.with_seed(s).excitation_many(t) for s in (1, 2)], axis=1)
    dyn = ElevatorDynamics(stiffness_mode="nonlinear")
    batch = BatchedNonlinearDynamics(dyn, 2)
    with pytest.raises(RuntimeError, match="initialize"):
        batch.step(np.zeros(5), e[1])
    batch.initialize(np.zeros(5), e[0])
    with pytest.raises(ValueError, match="e: expected shape"):
        batch.step(np.zeros(5), e[1, 0])
    one = ElevatorDynamics(stiffness_mode="nonlinear")
    one.initialize(np.zeros(5), e[0, 1])
    for n in range(1, len(t)):
        batch.step(np.zeros(5), e[n])
        one.step(np.zeros(5), e[n, 1])
    np.testing.assert_array_equal(np.stack([batch.output(j)[1] for j in range(34)]), one.outputs())
    with pytest.raises(ValueError, match="n_runs"):
        BatchedNonlinearDynamics(dyn, 0)


def test_memory_is_bounded_without_record(monkeypatch):
    import components.ensemble as ens
    from components.dynamics import OUTPUT_NAMES

    monkeypatch.setattr(ens, "_EXCITATION_BLOCK", 64)
    seeds = [0, 1]

    def peak(t_stop, record=False):
        tracemalloc.start()
        run_ensemble(MonolithicConfig(t_stop=t_stop), seeds, ["nonlinear"], signals=OUTPUT_NAMES, record=record)
        size = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        return size

    grown = len(seeds) * 1000 * len(OUTPUT_NAMES) * 8  # bytes (runs x steps x signals) of 1 s more ride
    long = peak(1.4)
    # only the grid and the sources' signals ((steps, 8) floats) grow with the ride ...
    assert long - peak(0.4) < grown / 4
    # ... unless the series are asked for
    assert peak(1.4, record=True) - long > 0.9 * len(seeds) * 1401 * len(OUTPUT_NAMES) * 8


@pytest.mark.slow  # starts 2 processes
def test_two_workers_give_the_same_nonlinear_runs(rough, ensemble):
    res = run_ensemble(rough, SEEDS, ["fixed", "nonlinear"], signals=SIGNALS, statistics=STATS, record=True,
                       workers=2)
    np.testing.assert_array_equal(res.series[1], ensemble.series[1])
    cols = [c for c in res.stats.columns if "." in c]
    nl = ensemble.stats.stiffness_mode == "nonlinear"
    np.testing.assert_array_equal(res.stats[nl][cols].to_numpy(), ensemble.stats[nl][cols].to_numpy())
    np.testing.assert_allclose(res.stats[cols].to_numpy(), ensemble.stats[cols].to_numpy(), rtol=1e-12)
