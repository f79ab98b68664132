"""Monolithic runner: grid, columns, sources consistent with the components, determinism."""

import numpy as np
import pandas as pd
import pytest

from components.aero import AERO_NAMES, AeroLoad
from components.dynamics import OUTPUT_NAMES, ElevatorDynamics
from components.metrics import percent_change, response_statistics, stiffness_range
from components.monolithic import MonolithicConfig, run_monolithic, time_grid
from components.profile import paper_profile
from components.rail import EXCITATION_NAMES, TimeRailExcitation


@pytest.fixture(scope="module")
def short_run():
    return run_monolithic(MonolithicConfig(t_stop=1.0, stiffness_mode="quasi_static"))


def test_time_grid_integer_indexed():
    t = time_grid(0.0, 22.0, 1e-3)
    assert len(t) == 22001 and t[-1] == 22.0 and t[7000] == 7000 * 1e-3
    with pytest.raises(ValueError, match="divide"):
        time_grid(0.0, 1.0, 0.3)
    with pytest.raises(ValueError, match="t_stop"):
        time_grid(1.0, 0.0, 0.1)


def test_columns(short_run):
    expected = ["time", "v", "z", "a_z", *AERO_NAMES, *EXCITATION_NAMES, *OUTPUT_NAMES]
    assert list(short_run.columns) == expected
    assert len(short_run) == 1001


def test_sources_match_components(short_run):
    t = short_run["time"].to_numpy()
    z, v, a = paper_profile().evaluate(t)
    np.testing.assert_array_equal(short_run["v"], v)
    np.testing.assert_array_equal(short_run["F_hx"], AeroLoad().loads(t, v)[:, 0])
    e = TimeRailExcitation().excitation_many(t, z)
    np.testing.assert_array_equal(short_run[list(EXCITATION_NAMES)].to_numpy(), e)


@pytest.mark.parametrize("mode", ["fixed", "quasi_static"])
def test_block_runner_equals_the_step_by_step_path(mode):
    # The runner is: initialize with the t0 inputs, step with the inputs at t_{n+1}. It solves
    # k_c(t) for the whole ride at once and steps in blocks; the step-by-step path (the FMU's)
    # tracks k_c with warm starts: both agree to round-off. Both step the transition matrices
    # (test_transition checks those against the plain NewmarkStepper); the runner's compiled
    # step takes the accelerations from Newmark's update a0 (q_new - q), whose cancellation
    # leaves ~5e-12 of the peak (the FMU's premultiplied rows ~1e-14): test_transition's bound.
    run = run_monolithic(MonolithicConfig(t_stop=1.0, stiffness_mode=mode))
    loads = run[list(AERO_NAMES)].to_numpy()
    e = run[list(EXCITATION_NAMES)].to_numpy()
    d = ElevatorDynamics(stiffness_mode=mode)
    d.initialize(loads[0], e[0])
    out = [d.outputs()] + [d.step(loads[n], e[n]) and d.outputs() for n in range(1, len(loads))]
    ref = run[list(OUTPUT_NAMES)].to_numpy()
    scale = np.max(np.abs(ref), axis=0)
    assert np.max(np.abs(np.array(out) - ref) / scale) < 1e-10


def test_deterministic_and_progress():
    calls = []
    cfg = MonolithicConfig(t_stop=2.0, stiffness_mode="fixed")
    a = run_monolithic(cfg, progress=lambda n, total: calls.append((n, total)))
    b = run_monolithic(cfg)
    pd.testing.assert_frame_equal(a, b)
    assert calls[-1] == (2000, 2000)


def test_metrics(short_run):
    stats = response_statistics(short_run)
    x = short_run["a_cx"].to_numpy()
    assert stats.loc["a_cx", "max_abs"] == np.max(np.abs(x))
    assert stats.loc["a_cx", "rms"] == pytest.approx(np.sqrt(np.mean(x**2)))
    np.testing.assert_allclose(percent_change(stats, 1.1 * stats), 10.0)
    k_lo, k_hi = stiffness_range(short_run)
    assert k_lo <= short_run["k_c3"].min() and k_hi >= short_run["k_c3"].max()
    with pytest.raises(ValueError, match="dyn.a_cx"):
        response_statistics(short_run, prefix="dyn.")


# ISO 2631-1 Table 3, W_d weighting factors (published values, not computed here).
WD_TABLE = {0.5: 0.853, 1.0: 1.011, 2.0: 0.890, 4.0: 0.512, 8.0: 0.253, 16.0: 0.125}


@pytest.mark.parametrize("f, weight", sorted(WD_TABLE.items()))
def test_wd_weighting_matches_iso_table(f, weight):
    from components.metrics import wd_weighting

    fs = 1000.0
    t = np.arange(int(60 * fs)) / fs
    y = wd_weighting(np.sin(2 * np.pi * f * t), fs)
    steady = y[len(y) // 2:]  # after the filter's transient
    assert np.sqrt(2) * np.sqrt(np.mean(steady**2)) == pytest.approx(weight, rel=0.01)


def test_peak_to_peak_of_sine_and_a95():
    from components.metrics import peak_to_peak_values, ride_quality

    t = np.arange(20000) * 1e-3
    x = 0.3 * np.sin(2 * np.pi * 1.0 * t + 0.1)
    pp = peak_to_peak_values(x)
    np.testing.assert_allclose(pp, 0.6, rtol=1e-4)
    assert len(pp) == 38  # 41 half-cycles in 20 s at 1 Hz, the 2 cut by the ends left out
    df = pd.DataFrame({"time": t, "a_cx": x, "a_cy": 2 * x})
    rq = ride_quality(df, window=(5.0, 20.0))
    # W_d passes 1 Hz with gain 1.011; a_cy is twice a_cx
    assert rq.loc["a_cx", "max_pp"] == pytest.approx(0.6 * 1.011, rel=0.01)
    assert rq.loc["a_cy", "a95_pp"] == pytest.approx(2 * rq.loc["a_cx", "a95_pp"], rel=1e-9)
    assert rq.loc["a_cx", "max_pp_mg"] == pytest.approx(1e3 * rq.loc["a_cx", "max_pp"] / 9.80665)


def test_quasi_static_lift_off_step_path_equals_runner(caplog):
    # a huge aero force unloads rollers 1/4/9/12 to zero: k_c = 0 there, both paths agree
    from components.aero import AeroCoefficients

    cfg = MonolithicConfig(t_stop=1.0, aero=AeroLoad(coefficients=AeroCoefficients(C_hx=400.0)))
    run = run_monolithic(cfg)
    k = run[[f"k_c{i}" for i in range(1, 13)]].to_numpy()
    assert k.min() == 0.0 and np.all(k[:, [1, 4, 7, 10]] > 0)
    loads, e = run[list(AERO_NAMES)].to_numpy(), run[list(EXCITATION_NAMES)].to_numpy()
    d = ElevatorDynamics(stiffness_mode="quasi_static")
    d.initialize(loads[0], e[0])
    out = [d.outputs()] + [d.step(loads[n], e[n]) and d.outputs() for n in range(1, len(loads))]
    ref = run[list(OUTPUT_NAMES)].to_numpy()
    scale = np.max(np.abs(ref), axis=0)
    scale[scale == 0] = 1.0
    assert np.max(np.abs(np.array(out) - ref) / scale) < 1e-9  # the lift-off fallback solves to 1e-9 N
