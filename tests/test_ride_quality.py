"""ISO 2631-1 weightings W_d / W_k against the standard's table; peak-to-peak ride quality."""

import numpy as np
import pytest

from components.metrics import (constant_speed_window, ensemble_summary, iso2631_weighting,
                                peak_to_peak_summary, weighting_magnitude)

# ISO 2631-1:1997 Table 3, weighting factors x 1000 (published values, not computed here).
WK_TABLE = {0.5: 418, 1.0: 482, 2.0: 531, 4.0: 967, 5.0: 1039, 8.0: 1036, 16.0: 768, 31.5: 405}
WD_TABLE = {0.5: 853, 1.0: 1011, 2.0: 890, 4.0: 512, 8.0: 253, 16.0: 125, 31.5: 63.2}


@pytest.mark.parametrize("name, table", [("Wk", WK_TABLE), ("Wd", WD_TABLE)])
def test_analog_weighting_matches_iso_table(name, table):
    f = np.array(sorted(table))
    np.testing.assert_allclose(weighting_magnitude(name, f), [table[x] / 1000 for x in f], rtol=0.02)


@pytest.mark.parametrize("f", [1.0, 5.0, 8.0])
def test_digital_wk_filter_gain_of_a_sine(f):
    fs = 1000.0
    t = np.arange(int(40 * fs)) / fs
    y = iso2631_weighting(np.sin(2 * np.pi * f * t), fs, "Wk")
    steady = y[len(y) // 2:]
    assert np.sqrt(2) * np.sqrt(np.mean(steady**2)) == pytest.approx(WK_TABLE[f] / 1000, rel=0.02)


def test_weighting_errors():
    with pytest.raises(ValueError, match="weighting"):
        weighting_magnitude("Wx", [1.0])
    with pytest.raises(ValueError, match="fs must be"):
        iso2631_weighting(np.zeros(10), 100.0, "Wk")


def test_peak_to_peak_summary_and_window():
    t = np.arange(20000) * 1e-3
    x = 0.3 * np.sin(2 * np.pi * 5.0 * t)
    rq = peak_to_peak_summary(t, x, "Wk", window=(5.0, 20.0))
    assert rq["max_pp"] == pytest.approx(0.6 * 1.039, rel=0.02)
    assert rq["a95_pp_mg"] == pytest.approx(1e3 * rq["a95_pp"] / 9.80665)


def test_constant_speed_window():
    t = np.linspace(0, 22, 2201)
    v = np.interp(t, [0, 7, 9, 22], [0, 6.3, 6.3, 0])
    lo, hi = constant_speed_window(t, v)
    assert lo == pytest.approx(7.0, abs=0.1) and hi == pytest.approx(9.0, abs=0.1)
    assert constant_speed_window(t, np.zeros_like(t)) is None


def test_ensemble_summary():
    x = np.array([1.0, 2.0, 3.0, 4.0, np.nan])
    s = ensemble_summary(x)
    assert s["n"] == 4 and s["mean"] == 2.5 and s["p50"] == 2.5
    assert s["sd"] == pytest.approx(np.std(x[:4], ddof=1))
    half = 3.182446305284263 * s["sd"] / 2  # t_{0.975, 3}
    assert s["ci_high"] - s["mean"] == pytest.approx(half)
    assert np.isnan(ensemble_summary(np.array([1.0]))["sd"])


def test_ride_quality_command(tmp_path, capsys):
    import json

    import pandas as pd

    from elevator_cosim.cli import main

    t = np.arange(22001) * 1e-3
    v = np.interp(t, [0, 7, 9, 22], [0, 6.3, 6.3, 0])
    x = 0.05 * np.sin(2 * np.pi * 1.0 * t) * (1 + (abs(v - 6.3) < 1e-9))  # doubled at constant speed
    path = tmp_path / "measured.csv"
    pd.DataFrame({"time": t, "acc_x": x, "acc_z": 0.2 * np.sin(2 * np.pi * 5.0 * t), "speed": v}).to_csv(path, index=False)
    out = tmp_path / "rq.json"
    assert main(["ride-quality", str(path), "--signal", "acc_x", "--speed", "speed", "-o", str(out)]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report == json.loads(out.read_text()) and report["weighting"].startswith("W_d")
    whole = report["signals"]["acc_x"]["whole_run"]["max_peak_to_peak"]
    const = report["signals"]["acc_x"]["constant_speed"]["a95_peak_to_peak"]
    assert whole["mg"] == pytest.approx(1e3 * whole["m/s2"] / 9.80665)
    assert const["m/s2"] == pytest.approx(0.2 * 1.011, rel=0.02)  # W_d passes 1 Hz at 1.011
    assert report["constant_speed_window_s"][0] == pytest.approx(7.0, abs=0.1)
    assert main(["ride-quality", str(path), "--signal", "acc_z", "--axis", "vertical"]) == 0
    vertical = json.loads(capsys.readouterr().out)
    assert vertical["weighting"].startswith("W_k") and "constant_speed" not in vertical["signals"]["acc_z"]
    assert vertical["signals"]["acc_z"]["whole_run"]["max_peak_to_peak"]["m/s2"] == pytest.approx(0.4 * 1.039, rel=0.02)
    assert main(["ride-quality", str(path), "--signal", "acc_y"]) == 2
    assert "no column 'acc_y'" in capsys.readouterr().err


# --- the cached weighting and the one-filter-per-signal ride figures against a straightforward computation


def _straightforward_summary(t, x, name, window):
    """The ride figures as written before the filter was cached: a fresh filter per call, the whole record."""
    from scipy import signal

    from components.metrics import peak_to_peak_values, weighting_zpk

    fs = 1.0 / float(np.diff(t).mean())
    w = signal.sosfilt(signal.zpk2sos(*signal.bilinear_zpk(*weighting_zpk(name), fs)), x)
    keep = np.ones_like(t, dtype=bool) if window is None else (t >= window[0]) & (t <= window[1])
    pp = peak_to_peak_values(w[keep])
    return {"max_pp_mg": 1e3 * float(pp.max()) / 9.80665, "a95_pp_mg": 1e3 * float(np.percentile(pp, 95)) / 9.80665}


def test_weighting_filter_is_cached_per_name_and_rate_and_read_only():
    from scipy import signal

    from components.metrics import weighting_sos, weighting_zpk

    sos = weighting_sos("Wd", 1000.0)
    assert weighting_sos("Wd", 1000.0) is sos and not sos.flags.writeable
    for name, fs in (("Wd", 1000.0), ("Wd", 500.0), ("Wk", 1000.0)):
        np.testing.assert_array_equal(weighting_sos(name, fs),
                                      signal.zpk2sos(*signal.bilinear_zpk(*weighting_zpk(name), fs)))
    assert not np.array_equal(weighting_sos("Wd", 500.0), sos) and not np.array_equal(weighting_sos("Wk", 1000.0), sos)
    with pytest.raises(ValueError, match="weighting"):
        weighting_sos("Wx", 1000.0)


@pytest.fixture(scope="module")
def recorded_runs():
    """Both cases of one parameter set of the paper comparison, recorded through the batched runner (22 s)."""
    from components.ensemble import run_ensemble_sets
    from components.metrics import RESPONSE_NAMES
    from elevator_cosim import paper_study as ps

    config = ps.VARIANTS["ours"].config(22.0, 1e-3, {"dyn.k_s": 1.5e5})
    res = run_ensemble_sets([config], (3,), list(ps.CASES.values()), signals=RESPONSE_NAMES, record=True)
    _, v, _ = config.profile.evaluate(res.time)
    return res, constant_speed_window(res.time, v)


def test_ride_figures_equal_the_straightforward_computation_bit_for_bit(recorded_runs):
    from components.metrics import RESPONSE_NAMES
    from elevator_cosim import paper_study as ps

    res, window = recorded_runs
    assert window is not None
    for i, rec in enumerate(res.stats.to_dict("records")):
        row = ps.run_metrics(res.time, rec, res.series[i, 0], window)
        for name in ps.RIDE_SIGNALS:
            x = res.series[i, 0, :, RESPONSE_NAMES.index(name)]
            for suffix, win in (("", None), ("_const", window)):
                ref = _straightforward_summary(res.time, x, "Wd", win)
                assert row[f"{name}.wd_max_pp_mg{suffix}"] == ref["max_pp_mg"]
                assert row[f"{name}.wd_a95_pp_mg{suffix}"] == ref["a95_pp_mg"]


def test_summaries_of_several_windows_equal_single_summaries(recorded_runs):
    from components.metrics import peak_to_peak_summaries

    res, window = recorded_runs
    x = res.series[1, 0, :, 0]
    windows = (None, window, (2.0, 3.0), (30.0, 40.0))
    assert peak_to_peak_summaries(res.time, x, "Wk", windows) == [peak_to_peak_summary(res.time, x, "Wk", w)
                                                                   for w in windows]
    assert peak_to_peak_summary(res.time, x, "Wk", (30.0, 40.0))["max_pp"] == 0.0  # an empty window
