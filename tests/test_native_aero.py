"""The native AeroLoad against the Python one.

Tier 1 (fast, ctypes): ``fmus/native/ec_profile.c`` and ``ec_aero.c`` against
``components/profile.py`` and ``components/aero.py`` function by function: the same
formulas in the same order give the same bits, and the same refusals the same messages.
"""

from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np
import pytest

from components.aero import AeroCoefficients, AeroLoad, CoefficientTable
from components.profile import JerkLimitedProfile, PiecewiseJerkProfile, TabulatedProfile, paper_profile
from native_lib import native_library

SOURCES = ["ec_aero.c", "ec_profile.c", "ec_table.c", "ec_repr.c"]
MESSAGE = 2048
D = ctypes.c_double


@pytest.fixture(scope="module")
def lib() -> ctypes.CDLL:
    return native_library(SOURCES)


def _call(function, *args) -> str | None:
    """Call a C constructor ``f(..., message, size)``: None on success, else its message."""
    message = ctypes.create_string_buffer(MESSAGE)
    status = function(*args, message, ctypes.c_size_t(MESSAGE))
    return None if status == 0 else message.value.decode()


def _python_error(build) -> str | None:
    try:
        build()
    except ValueError as exc:
        return str(exc)
    return None


class Native:
    """A C object (ec_profile / ec_coefficients) in a buffer, freed at the end."""

    def __init__(self, lib, free: str) -> None:
        self.buffer = ctypes.create_string_buffer(8192)
        self.free = getattr(lib, free)

    def __enter__(self):
        return self.buffer

    def __exit__(self, *exc) -> None:
        self.free(self.buffer)


def _evaluate(lib, profile, t: np.ndarray) -> np.ndarray:
    out = np.empty((len(t), 3))
    z, v, a = D(), D(), D()
    message = ctypes.create_string_buffer(MESSAGE)
    for k, tk in enumerate(t):
        assert lib.ec_profile_evaluate(profile, D(tk), ctypes.byref(z), ctypes.byref(v), ctypes.byref(a),
                                       message, ctypes.c_size_t(MESSAGE)) == 0
        out[k] = z.value, v.value, a.value
    return out


def _times(profile_end: float, knots: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Times over and beyond a trip: random, on a 1 ms grid, exactly at the knots and either side."""
    step = max(7e-3, profile_end / 3000)
    grid = np.arange(-50, int(profile_end / step) + 300) * step
    near = np.concatenate([knots, np.nextafter(knots, -np.inf), np.nextafter(knots, np.inf)])
    return np.concatenate([grid, near, rng.uniform(-1.0, profile_end + 2.0, 500), [-0.0, 0.0]])


def _assert_profile_bits(lib, profile, python, t: np.ndarray) -> None:
    got = _evaluate(lib, profile, t)
    want = np.column_stack(python.evaluate(t))
    assert got.tobytes() == want.tobytes(), np.max(np.abs(got - want))


def test_paper_profile_is_bit_identical(lib):
    py = paper_profile()
    with Native(lib, "ec_profile_free") as p:
        assert _call(lib.ec_profile_paper, p, D(0.0)) is None
        _assert_profile_bits(lib, p, py, _times(py.duration, py._starts, np.random.default_rng(0)))
    with Native(lib, "ec_profile_free") as p:  # another start position
        assert _call(lib.ec_profile_paper, p, D(-12.5)) is None
        _assert_profile_bits(lib, p, paper_profile(-12.5), np.linspace(-1, 23, 301))


def _jerk_limited_cases(rng: np.random.Generator, n: int) -> list[tuple[float, float, float, float]]:
    """(v_max, a_max, j_max, distance) reaching v_max, reaching only a_max, or neither."""
    cases = [(6.3, 1.0, 1.0 / 0.7, 75.6), (6.0, 1.0, 1.0, 100.0), (6.0, 1.0, 1.0, 5.0), (6.0, 1.0, 1.0, 1.0),
             (10.0, 1.0, 1.0, 2.0), (1e-3, 2.0, 50.0, 1e3)]
    for _ in range(n):
        v, a, j = 10 ** rng.uniform(-1, 1.3), 10 ** rng.uniform(-1, 0.7), 10 ** rng.uniform(-1, 1)
        cases.append((v, a, j, 10 ** rng.uniform(-2, 3)))
    return cases


def test_jerk_limited_profiles_are_bit_identical(lib):
    rng = np.random.default_rng(1)
    for v_max, a_max, j_max, distance in _jerk_limited_cases(rng, 60):
        py = JerkLimitedProfile(v_max, a_max, j_max, distance)
        with Native(lib, "ec_profile_free") as p:
            assert _call(lib.ec_profile_jerk_limited, p, D(v_max), D(a_max), D(j_max), D(distance), D(0.0)) is None
            t = _times(py.duration, py._starts, rng)[::3]
            _assert_profile_bits(lib, p, py, t)


@pytest.mark.parametrize("args", [
    (0.0, 1.0, 1.0, 10.0), (6.0, -1.0, 1.0, 10.0), (6.0, 1.0, float("nan"), 10.0), (6.0, 1.0, 1.0, float("inf")),
    (6.0, 1.0, 1.0, 0.0), (6.0, 1.0, 1.0, -5.0),
])
def test_jerk_limited_refusals_have_the_python_messages(lib, args):
    want = _python_error(lambda: JerkLimitedProfile(*args))
    with Native(lib, "ec_profile_free") as p:
        got = _call(lib.ec_profile_jerk_limited, p, *map(D, args), D(0.0))
    assert want is not None and got == want


def test_piecewise_jerk_profiles_are_bit_identical(lib):
    rng = np.random.default_rng(2)
    for case in range(40):
        m = int(rng.integers(1, 12))
        durations = rng.uniform(0, 3, m) * (rng.uniform(size=m) > 0.2)  # zero-length segments too
        durations[0] += 0.1
        jerks = rng.normal(0, 2, m)
        z0 = float(rng.normal(0, 10)) if case % 2 else 0.0
        py = PiecewiseJerkProfile(np.column_stack([durations, jerks]), z0=z0)
        with Native(lib, "ec_profile_free") as p:
            assert _call(lib.ec_profile_piecewise_jerk, p, durations.ctypes.data_as(ctypes.c_void_p),
                         jerks.ctypes.data_as(ctypes.c_void_p), ctypes.c_size_t(m), D(z0)) is None
            _assert_profile_bits(lib, p, py, _times(py.duration, py._starts, rng)[::2])


@pytest.mark.parametrize("segments", [[], [(-1.0, 0.0), (2.0, 1.0)], [(0.0, 1.0)], [(1.0, float("nan"))]])
def test_piecewise_jerk_refusals(lib, segments):
    want = _python_error(lambda: PiecewiseJerkProfile(segments))
    d = np.array([s[0] for s in segments] + [0.0])
    j = np.array([s[1] for s in segments] + [0.0])
    with Native(lib, "ec_profile_free") as p:
        got = _call(lib.ec_profile_piecewise_jerk, p, d.ctypes.data_as(ctypes.c_void_p),
                    j.ctypes.data_as(ctypes.c_void_p), ctypes.c_size_t(len(segments)), D(0.0))
    assert want is not None and got == want


def _write_table(path: Path, header: str, columns: list[np.ndarray]) -> Path:
    lines = [header] + [",".join(repr(float(c[k])) for c in columns) for k in range(len(columns[0]))]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_tabulated_profiles_are_bit_identical(lib, tmp_path):
    rng = np.random.default_rng(3)
    for case in range(20):
        n = int(rng.integers(2, 400))
        t = np.cumsum(rng.uniform(1e-3, 0.5, n)) - (1.0 if case % 3 == 0 else 0.0)
        v = rng.normal(0, 3, n) * (rng.uniform(size=n) > 0.1)
        path = _write_table(tmp_path / f"p{case}.csv", "t,v", [t, v])
        py = TabulatedProfile.from_csv(path)
        with Native(lib, "ec_profile_free") as p:
            assert _call(lib.ec_profile_from_csv, p, str(path).encode(), D(0.0)) is None
            _assert_profile_bits(lib, p, py, _times(py.duration, t, rng)[::2])
        z0 = float(rng.normal())
        with Native(lib, "ec_profile_free") as p:
            assert _call(lib.ec_profile_tabulated, p, t.ctypes.data_as(ctypes.c_void_p),
                         v.ctypes.data_as(ctypes.c_void_p), ctypes.c_size_t(n), D(z0)) is None
            _assert_profile_bits(lib, p, TabulatedProfile(t, v, z0=z0), np.linspace(t[0] - 1, t[-1] + 1, 333))


@pytest.mark.parametrize("text", ["t,v\n0,0\n", "t,v\n0,0\n1,1\n1,2\n", "t\n0\n1\n", "t,v\n0,0\n1,x\n",
                                  "v,t\n0,0\n1,1\n", "t,v,C_hx\n0,0,0\n"])
def test_tabulated_refusals(lib, tmp_path, text):
    path = tmp_path / "profile.csv"
    path.write_text(text)
    want = _python_error(lambda: TabulatedProfile.from_csv(str(path)))
    with Native(lib, "ec_profile_free") as p:
        got = _call(lib.ec_profile_from_csv, p, str(path).encode(), D(0.0))
    assert want is not None and got == want


# ---------------------------------------------------------------------------- aero loads
def _loads(lib, aero, source, t: np.ndarray, v: np.ndarray) -> np.ndarray:
    out = np.empty((len(t), 5))
    row = (D * 5)()
    message = ctypes.create_string_buffer(MESSAGE)
    for k in range(len(t)):
        assert lib.ec_aero_loads(aero, source, D(t[k]), D(v[k]), row, message, ctypes.c_size_t(MESSAGE)) == 0
        out[k] = row[:]
    return out


def test_constant_coefficient_loads_are_bit_identical(lib):
    rng = np.random.default_rng(4)
    t, v = rng.uniform(-1, 30, 2000), rng.normal(0, 5, 2000)
    for _ in range(10):
        C = rng.normal(0, 1, 5)
        rho, area, length = 10 ** rng.uniform(-1, 1, 3)
        aero = ctypes.create_string_buffer(256)
        assert _call(lib.ec_aero_init, aero, D(rho), D(area), D(length)) is None
        with Native(lib, "ec_coefficients_free") as source:
            assert _call(lib.ec_aero_coefficients, source, (D * 5)(*C)) is None
            want = AeroLoad(rho, area, length, AeroCoefficients(*C)).loads(t, v)
            assert _loads(lib, aero, source, t, v).tobytes() == want.tobytes()


def test_table_coefficient_loads_are_bit_identical(lib, tmp_path):
    rng = np.random.default_rng(5)
    aero = ctypes.create_string_buffer(256)
    assert _call(lib.ec_aero_init, aero, D(1.225), D(3.8), D(2.525)) is None
    for case in range(16):
        n = int(rng.integers(1, 60))
        x = np.cumsum(rng.uniform(0.01, 2.0, n)) - 3.0
        names = [c for c in ("C_hx", "C_hy", "C_pm", "C_ym", "C_rm") if rng.uniform() < 0.7] or ["C_ym"]
        first = "tv"[case % 2]
        path = _write_table(tmp_path / f"c{case}.csv", ",".join([first] + names),
                            [x] + [rng.normal(0, 1, n) for _ in names])
        table = CoefficientTable.from_csv(str(path))
        t = np.concatenate([rng.uniform(x[0] - 2, x[-1] + 2, 600), x])
        v = np.concatenate([rng.uniform(x[0] - 2, x[-1] + 2, 600), x])[::-1]
        with Native(lib, "ec_coefficients_free") as source:
            assert _call(lib.ec_coefficient_table_from_csv, source, str(path).encode()) is None
            want = AeroLoad(coefficients=table).loads(t, v)
            assert _loads(lib, aero, source, t, v).tobytes() == want.tobytes()


@pytest.mark.parametrize("text", ["t,C_hx\n1,1\n0,1\n", "t,C_hx\n", "time,C_hx\n0,1\n", "t,C_x\n0,1\n",
                                  "t,C_hx\n0,abc\n"])
def test_coefficient_table_refusals(lib, tmp_path, text):
    path = tmp_path / "bad_coeffs.csv"
    path.write_text(text)
    want = _python_error(lambda: CoefficientTable.from_csv(str(path)))
    with Native(lib, "ec_coefficients_free") as source:
        got = _call(lib.ec_coefficient_table_from_csv, source, str(path).encode())
    assert want is not None and got == want


@pytest.mark.parametrize("args", [(0.0, 3.8, 2.5), (1.2, -0.0, 2.5), (1.2, 3.8, float("inf")), (float("nan"), 1, 1)])
def test_aero_refusals(lib, args):
    aero = ctypes.create_string_buffer(256)
    assert _call(lib.ec_aero_init, aero, *map(D, args)) == _python_error(lambda: AeroLoad(*args))
    C = [0.0, float("-inf"), 0.0, 0.0, 0.0]
    with Native(lib, "ec_coefficients_free") as source:
        assert _call(lib.ec_aero_coefficients, source, (D * 5)(*C)) == _python_error(lambda: AeroCoefficients(*C))


def test_float_repr_is_pythons(lib):
    """The messages' numbers: ec_text_double writes repr(float)."""
    rng = np.random.default_rng(6)
    values = np.concatenate([rng.standard_normal(3000) * 10.0 ** rng.integers(-330, 308, 3000),
                             [0.0, -0.0, np.inf, -np.inf, np.nan, 1e16, 1e15, 1e-4, 1e-5, 0.1, 5e-324,
                              1.7976931348623157e308, 123456789012345678.0, 75.6, 1 / 3]])
    with np.errstate(over="ignore", invalid="ignore"):  # round() of the largest: inf, fine here
        values = np.concatenate([values, np.round(values, 3), np.floor(values)])

    class Text(ctypes.Structure):
        _fields_ = [("buf", ctypes.c_char_p), ("size", ctypes.c_size_t), ("len", ctypes.c_size_t)]

    buffer = ctypes.create_string_buffer(64)
    for x in values:
        text = Text(ctypes.cast(buffer, ctypes.c_char_p), 64, 0)
        lib.ec_text_double(ctypes.byref(text), D(x))
        assert buffer.value.decode() == repr(float(x))
