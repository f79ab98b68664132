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
