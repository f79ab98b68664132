"""Paper variants of the dynamics: printed excitation signs and printed matrices; the k_c calibration."""

import numpy as np
import pytest
from scipy.optimize import brentq

from components.aero import AERO_NAMES
from components.calibration import calibrate_to_paper
from components.dynamics import OUTPUT_NAMES, ElevatorDynamics
from components.ensemble import run_ensemble
from components.model import (N_CAR, N_DOF, PRINTED_EXCITATION_SIGNS, ElevatorModel, ModelVariant,
                              printed_typos)
from components.monolithic import MonolithicConfig, run_monolithic
from components.params import CALIBRATED_C_HX, CALIBRATED_PARAMS, DEFAULT_PARAMS, PAPER_K_C_PRELOAD
from components.rail import EXCITATION_NAMES, TimeRailExcitation

RNG = np.random.default_rng(3)
K_C = np.linspace(1.2e5, 1.4e5, 12)
E = RNG.normal(0.0, 2e-4, 12)
AERO = np.array([150.0, 0.0, 0.0, 0.0, 0.0])


def _models(**variant):
    return ElevatorModel(DEFAULT_PARAMS), ElevatorModel(DEFAULT_PARAMS, ModelVariant(**variant))


def test_printed_signs_flip_exactly_the_printed_rollers():
    ours, printed = _models(excitation_signs="printed")
    F0, F1 = ours.load(AERO, K_C, E), printed.load(AERO, K_C, E)
    flipped = np.flatnonzero(PRINTED_EXCITATION_SIGNS < 0)
    np.testing.assert_array_equal(flipped + 1, [1, 3, 5, 6, 9, 11, 12])  # the paper's minus signs
    np.testing.assert_array_equal(F1[:N_CAR], F0[:N_CAR])
    np.testing.assert_array_equal(F1[N_CAR + flipped], -F0[N_CAR + flipped])
    kept = np.setdiff1d(np.arange(12), flipped)
    np.testing.assert_array_equal(F1[N_CAR + kept], F0[N_CAR + kept])
    # matrices untouched; the compression sees the same signed irregularity as the load
    np.testing.assert_array_equal(printed.K(K_C), ours.K(K_C))
    np.testing.assert_array_equal(printed.C, ours.C)
    q = RNG.normal(0.0, 1e-4, N_DOF)
    np.testing.assert_allclose(printed.compression(q, E), ours.compression(q, PRINTED_EXCITATION_SIGNS * E))


def test_printed_matrices_differ_exactly_at_the_typos():
    ours, printed = _models(matrices="printed")
    p = DEFAULT_PARAMS
    dK = printed.K(K_C) - ours.K(K_C)
    dC = printed.C - ours.C
    assert sorted(zip(*np.nonzero(dK))) == [(1, 4), (4, 4)]
    assert sorted(zip(*np.nonzero(dC))) == [(4, 4), (4, 16), (16, 4)]
    assert printed.K(K_C)[1, 4] == -p.k_s and printed.K(K_C)[4, 1] == 0.0
    assert printed.K(K_C)[4, 4] == pytest.approx(8 * p.k_s * p.w_g)
    assert ours.K(K_C)[4, 4] == pytest.approx(8 * p.k_s * p.w_g**2)
    assert printed.C[4, 4] == pytest.approx(8 * p.c_gf * p.w_g)
    assert printed.C[4, 16] == pytest.approx(-ours.C[4, 16]) == pytest.approx(-p.c_gf * p.w_g)
    np.testing.assert_array_equal(printed.load(AERO, K_C, E), ours.load(AERO, K_C, E))
    K_s, C = printed_typos(p)
    assert set(K_s) == {(1, 4), (4, 4)} and set(C) == {(4, 4), (4, 16), (16, 4)}


def test_variant_validation_and_codes():
    with pytest.raises(ValueError, match="excitation_signs"):
        ModelVariant(excitation_signs="flipped")
    with pytest.raises(ValueError, match="matrices"):
        ModelVariant.from_codes(0, 2)
    v = ModelVariant.from_codes(1, 1)
    assert v == ModelVariant("printed", "printed") and v.codes == (1, 1)


class FlippedRail:
    """The rail ``s_e e`` (e of ``rail``, flipped under the rollers the paper prints with a minus sign)."""

    def __init__(self, rail) -> None:
        self.rail = rail

    def excitation_many(self, t, z):
        return self.rail.excitation_many(t, z) * PRINTED_EXCITATION_SIGNS


def test_printed_signs_change_alpha_y_not_a_cy_mechanism():
    base = dict(t_stop=1.0, dt=2e-3)
    printed = ModelVariant(excitation_signs="printed")
    runs = {(v, mode): run_monolithic(MonolithicConfig(**base, stiffness_mode=mode, variant=v))
            for v in (ModelVariant(), printed) for mode in ("fixed", "quasi_static")}
    assert not np.allclose(runs[ModelVariant(), "fixed"]["alpha_y"], runs[printed, "fixed"]["alpha_y"])
    # the mechanism: the printed signs act as a flipped rail, on every output (load and contact force alike)
    for mode in ("fixed", "quasi_static"):
        flipped = run_monolithic(MonolithicConfig(**base, stiffness_mode=mode, rail=FlippedRail(TimeRailExcitation())))
        ref = flipped[list(OUTPUT_NAMES)].to_numpy()
        np.testing.assert_allclose(runs[printed, mode][list(OUTPUT_NAMES)].to_numpy(), ref, rtol=0,
                                   atol=1e-12 * np.abs(ref).max())
    # not an a_cy mechanism: an F_hx-only load leaves the y-rollers at F_pre, so the time-varying k_c
    # does not reach a_cy, with either signs; it does reach alpha_y (x-rollers: far above round-off
    # even in this first second, where the speed and so the k_c change are small)
    for v in (ModelVariant(), printed):
        fixed, varying = runs[v, "fixed"], runs[v, "quasi_static"]
        np.testing.assert_allclose(varying["a_cy"], fixed["a_cy"], rtol=0, atol=1e-12 * np.abs(fixed["a_cy"]).max())
        assert np.abs(varying["alpha_y"] - fixed["alpha_y"]).max() > 1e-5 * np.abs(fixed["alpha_y"]).max()


@pytest.mark.parametrize("mode", ["fixed", "quasi_static"])
def test_printed_signs_reach_the_contact_force_on_every_path(mode):
    # the FMU's step-by-step path and the ensemble compute f_c like the monolithic runner
    cfg = MonolithicConfig(t_stop=0.3, dt=2e-3, stiffness_mode=mode, variant=ModelVariant("printed", "printed"))
    run = run_monolithic(cfg)
    names = [f"f_c{i}" for i in range(1, 13)]
    dyn = ElevatorDynamics(cfg.params, cfg.dt, mode, variant=cfg.variant)
    loads, e = run[list(AERO_NAMES)].to_numpy(), run[list(EXCITATION_NAMES)].to_numpy()
    dyn.initialize(loads[0], e[0])
    steps = [dyn.f_c.copy()] + [dyn.step(loads[n], e[n]) and dyn.f_c.copy() for n in range(1, len(loads))]
    ref = run[names].to_numpy()
    np.testing.assert_allclose(np.array(steps), ref, rtol=0, atol=1e-12 * np.abs(ref).max())
    ens = run_ensemble(cfg, [0], [mode], signals=tuple(names), statistics=("rms",), record=True)  # seed 0: cfg's rail
    np.testing.assert_allclose(ens.series[0, 0], ref, rtol=0, atol=1e-12 * np.abs(ref).max())


def test_calibration_solver_hits_its_two_targets_and_the_shipped_constants_are_its_result():
    # k_c(F_pre) and the +5.2 % are what brentq solves for: this checks the solver and the constants
    cal = calibrate_to_paper()
    assert cal.k_c_preload == pytest.approx(PAPER_K_C_PRELOAD, rel=1e-9)
    assert PAPER_K_C_PRELOAD == pytest.approx(1.3346e5, rel=1e-4)
    assert cal.k_c_max / cal.k_c_preload == pytest.approx(1.052, rel=1e-9)
    # not a target: the unloaded rollers soften more than the loaded stiffen (Eq. 4), the paper's -4.3 % is out of reach
    assert cal.k_c_min / cal.k_c_preload - 1 < -0.043
    # the shipped rounded constants are this calibration
    assert CALIBRATED_PARAMS.E_r == pytest.approx(cal.params.E_r, rel=1e-4)
    assert CALIBRATED_C_HX == pytest.approx(cal.C_hx, rel=1e-4)


def eq3_deflection(p, f):
    """Tyre compression [m] at contact force f [N] (Eq. 3, from the parameters)."""
    E_star = p.E_r / (1.0 - p.nu_r**2)
    return f / (np.pi * E_star * p.l_g) * (1.0 + np.log(np.pi * E_star * p.l_g**3 / (p.R_g * f)))


def statics_k_c(p, F_hx: float) -> np.ndarray:
    """k_c (12,) [N/m] under an F_hx-only load, solved without the model's matrices.

    The car is statically determinate for the x-roller pairs (one attachment, facings +-1: rollers
    3|1, 6|4, 7|9, 10|12): the net pair loads P balance F_hx, with no moment about the centroid, so
    ``P = F_hx h_2 / (2 (h_1 + h_2))`` at the top, ``F_hx h_1 / (2 (h_1 + h_2))`` at the bottom. In
    a pair, tyre and suspension spring in series keep the attachment common:
    ``phi(f+) + phi(f-) = 2 phi(F_pre)``, ``phi(f) = delta(f) + f / k_s``, with ``f+ - f- = P``.
    The y-rollers carry no load: F_pre.
    """
    def phi(f):
        return eq3_deflection(p, f) + f / p.k_s

    f = np.full(12, p.F_pre)
    top, bottom = F_hx * p.h_2 / (2 * (p.h_1 + p.h_2)), F_hx * p.h_1 / (2 * (p.h_1 + p.h_2))
    for P, loaded, unloaded in [(top, 3, 1), (top, 6, 4), (bottom, 7, 9), (bottom, 10, 12)]:
        f_minus = brentq(lambda x: phi(x + P) + phi(x) - 2 * phi(p.F_pre), 1e-9, p.F_pre, xtol=1e-14, rtol=1e-15)
        f[unloaded - 1], f[loaded - 1] = f_minus, f_minus + P
    return f / eq3_deflection(p, f)  # secant stiffness


def test_calibrated_run_reaches_the_paper_range_and_follows_the_statics_at_other_speeds():
    from components.aero import AeroCoefficients, AeroLoad

    cfg = MonolithicConfig(params=CALIBRATED_PARAMS, aero=AeroLoad(coefficients=AeroCoefficients(C_hx=CALIBRATED_C_HX)),
                           t_start=4.0, t_stop=9.0, dt=5e-3)
    df = run_monolithic(cfg)
    k = df[[f"k_c{i}" for i in range(1, 13)]].to_numpy()
    assert k.max() == pytest.approx(1.404e5, rel=1e-4)  # the fit, at the 6.3 m/s plateau
    # what the fit does not force: every roller's k_c at the speeds below the plateau, y-rollers included
    rows = np.arange(0, len(df), 50)
    assert df["v"].iloc[rows].min() < 4.0 and df["v"].iloc[rows].max() == pytest.approx(6.3)
    expected = np.array([statics_k_c(CALIBRATED_PARAMS, F) for F in df["F_hx"].iloc[rows]])
    np.testing.assert_allclose(k[rows], expected, rtol=1e-9)
    assert np.all(k[:, [1, 4, 7, 10]] == k[0, 1])  # y-rollers: F_pre throughout
    assert df[[f"k_c{i}" for i in (3, 6, 7, 10)]].to_numpy().max() == k.max()


@pytest.mark.parametrize("variant", ["calibrated", "literal"])
@pytest.mark.parametrize("case", ["fixed", "timevarying"])
def test_variant_scenarios_match_the_study_variants(variant, case):
    from cosim.scenario import load_scenario
    from elevator_cosim.resolver import shipped_scenario
    from elevator_cosim.paper_study import VARIANTS

    sc = load_scenario(shipped_scenario(f"paper_{variant}_{case}"))
    params = {c.name: c.parameters for c in sc.components}
    v = VARIANTS[variant]
    assert params["aero"]["C_hx"] == v.C_hx and params["dyn"]["E_r"] == v.params.E_r
    assert (params["dyn"].get("excitation_signs", 0), params["dyn"].get("matrices", 0)) == v.model.codes
    assert params["dyn"]["stiffness_mode"] == (0 if case == "fixed" else 1)
