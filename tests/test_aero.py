"""Tests of components.aero against the closed form of paper Eq. (5)."""

import numpy as np
import pytest

from components.aero import (
    AERO_NAMES,
    COEFFICIENT_NAMES,
    PAPER_COEFFICIENTS,
    AeroCoefficients,
    AeroLoad,
    CoefficientTable,
)

RHO, AREA, L = 1.225, 3.8, 2.525


def test_names():
    assert AERO_NAMES == ("F_hx", "F_hy", "M_pm", "M_ym", "M_rm")
    assert COEFFICIENT_NAMES == ("C_hx", "C_hy", "C_pm", "C_ym", "C_rm")


def test_closed_form_all_components():
    c = AeroCoefficients(C_hx=1.0, C_hy=-0.5, C_pm=0.1, C_ym=0.2, C_rm=-0.3)
    load = AeroLoad(coefficients=c)
    v = 7.0
    q = 0.5 * RHO * v * v
    expected = [q * AREA * 1.0, q * AREA * -0.5, q * AREA * L * 0.1,
                q * AREA * L * 0.2, q * AREA * L * -0.3]
    np.testing.assert_allclose(load.loads(3.0, v), expected, rtol=1e-14)


def test_paper_default_only_fhx():
    load = AeroLoad()
    f = load.loads(8.0, 6.3)
    assert f.shape == (5,)
    assert f[0] == pytest.approx(0.5 * 1.2 * RHO * 6.3**2 * AREA, rel=1e-14)
    np.testing.assert_array_equal(f[1:], 0.0)
    assert PAPER_COEFFICIENTS.C_hx == 1.2


def test_v_squared_scaling_and_sign():
    load = AeroLoad(coefficients=AeroCoefficients(C_hx=0.7, C_rm=0.4))
    v = np.linspace(0.1, 7.0, 13)
    f = load.loads(np.zeros_like(v), v)
    np.testing.assert_allclose(load.loads(0.0, 2 * v), 4 * f, rtol=1e-14)
    # the load's sign is set by geometry, not by travel direction
    np.testing.assert_allclose(load.loads(0.0, -v), f, rtol=1e-14)
    np.testing.assert_array_equal(load.loads(0.0, 0.0), 0.0)


def test_broadcasting():
    load = AeroLoad()
    t = np.linspace(0, 1, 4)[:, None]
    v = np.linspace(0, 6, 3)[None, :]
    out = load.loads(t, v)
    assert out.shape == (4, 3, 5)
    np.testing.assert_allclose(out[2, 1], load.loads(t[2, 0], v[0, 1]))


def test_table_constant_equals_coefficients():
    c = AeroCoefficients(C_hx=1.1, C_ym=0.3)
    table = CoefficientTable([0.0, 10.0], np.vstack([c.as_array(), c.as_array()]))
    t = np.linspace(-5, 15, 21)
    v = np.linspace(0, 7, 21)
    np.testing.assert_allclose(AeroLoad(coefficients=table).loads(t, v),
                               AeroLoad(coefficients=c).loads(t, v), rtol=1e-14)


def test_table_linear_interpolation_and_hold():
    C = np.zeros((2, 5))
    C[:, 0] = [1.0, 3.0]
    C[:, 4] = [0.0, -2.0]
    table = CoefficientTable([2.0, 4.0], C, variable="speed")
    got = table.at(np.zeros(4), np.array([0.0, 2.5, 3.0, 9.0]))
    np.testing.assert_allclose(got[:, 0], [1.0, 1.5, 2.0, 3.0])
    np.testing.assert_allclose(got[:, 4], [0.0, -0.5, -1.0, -2.0])
    np.testing.assert_array_equal(got[:, 1:4], 0.0)
    time_table = CoefficientTable([2.0, 4.0], C, variable="time")
    np.testing.assert_allclose(time_table.at(3.0, 99.0)[0], 2.0)


def test_table_validation():
    with pytest.raises(ValueError, match="x"):
        CoefficientTable([1.0, 0.0], np.zeros((2, 5)))
    with pytest.raises(ValueError, match="C"):
        CoefficientTable([0.0, 1.0], np.zeros((2, 4)))
    with pytest.raises(ValueError, match="variable"):
        CoefficientTable([0.0, 1.0], np.zeros((2, 5)), variable="height")
    with pytest.raises(ValueError, match="C_hy"):
        AeroCoefficients(C_hy=float("nan"))
    for name in ("rho", "area", "ref_length"):
        with pytest.raises(ValueError, match=name):
            AeroLoad(**{name: 0.0})


def test_csv_subset_of_columns(tmp_path):
    path = tmp_path / "cfd.csv"
    path.write_text("t,C_hx,C_pm\n0,0.0,0.5\n10,2.0,1.5\n")
    table = CoefficientTable.from_csv(path)
    assert table.variable == "time"
    got = table.at(5.0, 3.0)
    np.testing.assert_allclose(got, [1.0, 0.0, 1.0, 0.0, 0.0])
    f = AeroLoad(coefficients=table).loads(5.0, 3.0)
    q = 0.5 * RHO * 9.0
    np.testing.assert_allclose(f, [q * AREA, 0.0, q * AREA * L, 0.0, 0.0], rtol=1e-14)


def test_csv_speed_table(tmp_path):
    path = tmp_path / "speed.csv"
    path.write_text("v,C_hy\n0,0\n4,2\n")
    table = CoefficientTable.from_csv(path)
    assert table.variable == "speed"
    np.testing.assert_allclose(table.at(100.0, 1.0)[1], 0.5)


@pytest.mark.parametrize("text,match", [
    ("time,C_hx\n0,1\n", "first column"),
    ("t,C_x\n0,1\n", "C_x"),
    ("t,C_hx\n0,abc\n", "C_hx"),
    ("t,C_hx\n1,1\n0,1\n", "strictly increasing"),
])
def test_csv_errors_name_file_and_column(tmp_path, text, match):
    path = tmp_path / "bad_coeffs.csv"
    path.write_text(text)
    with pytest.raises(ValueError, match=match) as exc:
        CoefficientTable.from_csv(path)
    assert "bad_coeffs.csv" in str(exc.value)
