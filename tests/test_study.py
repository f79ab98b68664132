"""Study tools: paper comparison, sweep and figures on short runs."""

import numpy as np
import pytest

from elevator_cosim.plots import amplitude_spectrum, plot_study
from elevator_cosim.study import paper_study, paper_table, strip_prefix, sweep


@pytest.fixture(scope="module")
def study():
    return paper_study(t_stop=8.0, dt=2e-3)


@pytest.mark.slow
def test_time_varying_stiffness_rises_on_loaded_rollers(study):
    # By 8 s the car is at 6.3 m/s: the loaded rollers' k_c is up, the unloaded down.
    k0 = study.fixed["k_c3"].iloc[0]
    assert study.varying["k_c3"].max() > k0 > study.varying["k_c1"].min()
    assert 0 < study.k_c_increase_loaded_pct < 20
    table = paper_table(study)
    assert table.loc["k_c max [N/m]", "this model"] == study.k_c_range[1]


@pytest.mark.slow
def test_y_response_unchanged_without_y_loads(study):
    # Only F_hx acts: the y-rollers keep k_c(F_pre), so a_cy is the same in both runs.
    np.testing.assert_allclose(study.varying["a_cy"], study.fixed["a_cy"], rtol=1e-6, atol=1e-12)


@pytest.mark.slow
def test_sweep_zero_aero_gives_no_change():
    frame = sweep("C_hx", [0.0, 1.2], t_stop=2.0, dt=2e-3)
    assert list(frame.index) == [0.0, 1.2]
    np.testing.assert_allclose(frame.loc[0.0, "max_abs_change_pct_a_cx"], 0.0, atol=1e-8)
    with pytest.raises(ValueError, match="unknown sweep parameter"):
        sweep("mass", [1.0])


def test_amplitude_spectrum_of_a_sine():
    t = np.arange(4000) * 1e-3
    f, amp = amplitude_spectrum(t, 0.3 * np.sin(2 * np.pi * 2.5 * t))
    assert f[np.argmax(amp)] == pytest.approx(2.5)
    assert amp.max() == pytest.approx(0.3, rel=1e-6)


@pytest.mark.slow
def test_plots_written(study, tmp_path):
    paths = plot_study(study.fixed, study.varying, tmp_path)
    assert len(paths) == 5 and all(p.stat().st_size > 10_000 for p in paths)


def test_strip_prefix():
    import pandas as pd
    df = pd.DataFrame({"time": [0.0], "dyn.a_cx": [1.0], "aero.v": [2.0]})
    assert list(strip_prefix(df).columns) == ["time", "a_cx", "v"]


def test_plot_run_groups_and_fallback(tmp_path):
    import pandas as pd

    from elevator_cosim.plots import plot_run

    t = np.linspace(0, 1, 50)
    ours = pd.DataFrame({"time": t, "dyn.a_cx": np.sin(t), "dyn.k_c1": 1e5 + t, "aero.v": t})
    assert plot_run(ours, tmp_path / "ours.png").stat().st_size > 5_000
    other = pd.DataFrame({"time": t, "plant.y": t**2})
    assert plot_run(other, tmp_path / "other.png") is not None
    assert plot_run(pd.DataFrame({"time": t}), tmp_path / "none.png") is None
