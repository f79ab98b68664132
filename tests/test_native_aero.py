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


def test_jerk_limited_extremes_agree(lib):
    """Limits from 1e-300 to 1e300: the same refusal, or the same numbers (inf and nan alike)."""
    import itertools

    magnitudes = (1e-300, 1e-9, 1.0, 7e9, 1e300)
    outcomes = set()
    for v_max, a_max, j_max, distance in itertools.product(magnitudes, repeat=4):
        try:
            with np.errstate(all="ignore"):  # inf and nan in the start states: refused below, or kept
                py = JerkLimitedProfile(v_max, a_max, j_max, distance)
        except ValueError as exc:
            py = str(exc)
        with Native(lib, "ec_profile_free") as p:
            got = _call(lib.ec_profile_jerk_limited, p, D(v_max), D(a_max), D(j_max), D(distance), D(0.0))
            if isinstance(py, str):
                assert got == py
                outcomes.add("refused")
                continue
            assert got is None
            end = py.duration
            t = np.array([0.0, 1e-3, 1.0, 0.5 * end, end, 2.0 * end, 1e300]) if np.isfinite(end) else np.array([1.0])
            with np.errstate(all="ignore"):
                want = np.column_stack(py.evaluate(t))
            np.testing.assert_array_equal(_evaluate(lib, p, t), want)  # nan where nan
            outcomes.add("built")
    assert outcomes == {"refused", "built"}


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


# ============================================================================ tier 2: the FMUs
# The native AeroLoad FMU against the Python one in a plain FMPy loop, FMI 2.0 and 3.0: every
# output after initialization and after every step, bit for bit; the refusals with the same log.
OUTPUTS = ("v", "z", "a_z", "F_hx", "F_hy", "M_pm", "M_ym", "M_rm")
FMI_VERSIONS = (2, 3)


@pytest.fixture(scope="module")
def aero_fmus(fmu_paths, native_fmus) -> dict[tuple[str, int], Path]:
    """(kind, FMI version) -> FMU: the Python AeroLoad and its native build (the session's)."""
    from fmus.build import builtin_fmu_path

    fmus = {("python", 2): fmu_paths["AeroLoad"], ("python", 3): builtin_fmu_path("AeroLoad", fmi_version=3)}
    for version in FMI_VERSIONS:
        fmus["native", version] = native_fmus["AeroLoad", version]
    return fmus


def _ride(path: Path, parameters: dict, times, t_start: float | None = None, changes: dict | None = None,
          h: float | None = None):
    """Outputs after initialization and after each doStep(times[k], times[k+1] - times[k]) (or
    doStep(times[k], h), as a master stepping a fixed h does); ``changes``: {step index:
    parameters set before that step}."""
    from native_host import open_instance

    inst = open_instance(path)
    try:
        inst.start(parameters, times[0] if t_start is None else t_start)
        rows = [inst.get(OUTPUTS)]
        for k, (t0, t1) in enumerate(zip(times[:-1], times[1:])):
            if changes and k in changes:
                inst.set(changes[k])
            inst.step(t0, t1 - t0 if h is None else h)
            rows.append(inst.get(OUTPUTS))
        assert not inst.errors(), inst.messages
        return np.array(rows)
    finally:
        inst.close()


def _both(aero_fmus, version: int, parameters: dict, times, **kw) -> np.ndarray:
    native = _ride(aero_fmus["native", version], parameters, times, **kw)
    python = _ride(aero_fmus["python", version], parameters, times, **kw)
    np.testing.assert_array_equal(native, python)  # measured: equal bits, max difference 0
    assert np.ptp(native[:, 0]) > 0 and np.ptp(native[:, 3]) > 0  # a ride, with a load
    return native


def _profile_csv(path: Path) -> str:
    rng = np.random.default_rng(11)
    t = np.concatenate([[0.0], np.cumsum(rng.uniform(0.05, 0.4, 30))])
    v = np.concatenate([[0.0], rng.uniform(0.5, 7.0, 29), [0.0]])
    return str(_write_table(path, "t,v", [t, v]))


def _coefficient_csv(path: Path, first: str) -> str:
    rng = np.random.default_rng(12 if first == "t" else 13)
    x = np.sort(rng.uniform(-1.0, 8.0, 25))
    return str(_write_table(path, f"{first},C_hx,C_pm,C_rm", [x, *rng.normal(1.0, 0.5, (3, 25))]))


GRID = list(np.arange(3001) * 1e-3)  # 3 s of ride at the paper's 1 ms
RIDE = list(np.arange(22001) * 1e-3)  # the paper's whole ride


@pytest.mark.slow
@pytest.mark.parametrize("version", FMI_VERSIONS)
@pytest.mark.parametrize("parameters", [
    {},
    {"profile": "jerk_limited"},
    {"profile": "jerk_limited", "v_max": 4.0, "a_max": 0.8, "j_max": 0.9, "distance": 3.0},  # neither limit
    {"profile": "jerk_limited", "v_max": 10.0, "a_max": 1.2, "j_max": 2.0, "distance": 20.0},  # a_max only
    {"C_hx": 0.7, "C_hy": -0.3, "C_pm": 0.05, "C_ym": 0.2, "C_rm": -0.1, "rho": 1.1, "area": 4.2,
     "ref_length": 3.0},
])
def test_profiles_and_coefficients_equal_the_python_fmu(aero_fmus, version, parameters):
    _both(aero_fmus, version, parameters, GRID)


@pytest.mark.slow
@pytest.mark.parametrize("version", FMI_VERSIONS)
@pytest.mark.parametrize("first", ["t", "v"])
def test_table_files_equal_the_python_fmu(aero_fmus, tmp_path, version, first):
    files = {"profile": "table", "profile_file": _profile_csv(tmp_path / "profile.csv"),
             "coefficient_file": _coefficient_csv(tmp_path / "coefficients.csv", first)}
    _both(aero_fmus, version, files, list(np.arange(1201) * 1e-2))  # past the table's end


@pytest.mark.slow
@pytest.mark.parametrize("version", FMI_VERSIONS)
def test_relative_table_paths_are_the_working_directory(aero_fmus, tmp_path, monkeypatch, version):
    _profile_csv(tmp_path / "profile.csv")
    _coefficient_csv(tmp_path / "coefficients.csv", "t")
    monkeypatch.chdir(tmp_path)  # the host's working directory, as the Python FMU resolves them
    _both(aero_fmus, version, {"profile": "table", "profile_file": "profile.csv",
                               "coefficient_file": "./coefficients.csv"}, list(np.arange(301) * 1e-2))


@pytest.mark.slow
@pytest.mark.parametrize("version", FMI_VERSIONS)
def test_off_grid_steps_start_times_and_retuning(aero_fmus, version):
    rng = np.random.default_rng(1)
    times = list(np.concatenate([[0.0], np.cumsum(rng.uniform(1e-4, 9e-3, 500))]))  # a variable-step master
    _both(aero_fmus, version, {"profile": "jerk_limited", "distance": 40.0}, times)
    _both(aero_fmus, version, {}, list(np.arange(700) * 4e-3 + 0.25))  # h = 4 ms from 0.25 s
    _both(aero_fmus, version, {}, list(np.arange(1500) * 1e-3 - 0.5))  # from before the trip
    _both(aero_fmus, version, {}, GRID, changes={800: {"C_hx": 2.4, "rho": 1.0}, 2000: {"area": 2.0, "C_ym": 0.3}})


@pytest.mark.slow
@pytest.mark.parametrize("version", FMI_VERSIONS)
def test_the_whole_paper_ride(aero_fmus, tmp_path, version):
    _both(aero_fmus, version, {}, RIDE, h=1e-3)  # the step ends on the grid, not at t + h
    _both(aero_fmus, version, {"coefficient_file": _coefficient_csv(tmp_path / "c.csv", "v")}, RIDE)


@pytest.mark.slow
@pytest.mark.parametrize("version", FMI_VERSIONS)
def test_fmu_state_round_trip(aero_fmus, version):
    from native_host import open_instance

    inst = open_instance(aero_fmus["native", version])
    try:
        inst.start({"profile": "jerk_limited"})
        for n in range(1000):
            inst.step(n * 1e-3, 1e-3)
        state, first = inst.get_state(), []
        inst.set({"C_hx": 5.0})  # tunable: the saved state has the old one
        for n in range(1000, 1500):
            inst.step(n * 1e-3, 1e-3)
            first.append(inst.get(OUTPUTS))
        inst.set_state(state)
        inst.set({"C_hx": 5.0})
        again = []
        for n in range(1000, 1500):
            inst.step(n * 1e-3, 1e-3)
            again.append(inst.get(OUTPUTS))
        assert not inst.errors(), inst.messages
        assert first == again
    finally:
        inst.close()


def _refusal(path: Path, parameters: dict, retune: dict | None = None) -> list[str]:
    """The error messages of an initialization with ``parameters`` (or of a step after ``retune``)."""
    from fmpy.fmi1 import FMICallException

    from native_host import open_instance

    inst = open_instance(path)
    try:
        try:
            inst.start(parameters)
            inst.step(0.0, 1e-3)
            if retune:
                inst.set(retune)
            inst.step(1e-3, 1e-3)
        except FMICallException:
            pass
        return inst.errors()
    finally:
        inst.close()


def _bad_files(tmp_path: Path) -> dict[str, str]:
    files = {
        "value": "t,v\n0,0\n\n1,1.5\n2,abc\n",
        "fields": "t,v\n0,0\n1,1,1\n",
        "order": "t,v\n0,0\n2,1\n1,0\n",
        "short": "t,v\n0,0\n",
        "coeff_value": "v,C_hx\n0,1\n1,1e999\n",
        "coeff_column": "t,C_hx,C_zz\n0,1,1\n",
        "coeff_order": "t,C_hx\n1,1\n1,2\n",
        "wide": "t," + ",".join(f"C_{k}" for k in range(400)) + "\n",  # a message past 1000 bytes, cut
    }
    paths = {}
    for name, text in files.items():
        (tmp_path / f"{name}.csv").write_text(text)
        paths[name] = str(tmp_path / f"{name}.csv")
    big = tmp_path / "big.csv"
    with open(big, "wb") as stream:
        stream.truncate(64 * 2**20 + 1)  # sparse: past MAX_TABLE_BYTES without writing it
    paths["big"] = str(big)
    paths["folder"] = str(tmp_path)
    return paths


@pytest.mark.slow
@pytest.mark.parametrize("version", FMI_VERSIONS)
def test_bad_input_is_refused_with_the_python_message(aero_fmus, tmp_path, version):
    files = _bad_files(tmp_path)
    cases = [
        ({"rho": 0.0}, "rho: must be a finite number > 0, got 0.0"),
        ({"area": 0.0}, "area: must be"),
        ({"area": -1.0}, "area must be >= 0.0 (its declared min), got -1.0"),
        ({"profile": "jerk_limited", "v_max": 0.0}, "v_max: must be a finite number > 0"),
        ({"profile": "jerk_limited", "distance": 0.0}, "distance: must be"),
        ({"profile": "bogus"}, "profile must be one of ('paper', 'jerk_limited', 'table'), got 'bogus'"),
        ({"profile": "table"}, "profile='table' needs profile_file"),
        ({"profile": "table", "profile_file": "/nonexistent/p.csv"}, "/nonexistent/p.csv: file not found"),
        ({"profile": "table", "profile_file": files["value"]}, "line 5, column 'v': 'abc' is not a finite number"),
        ({"profile": "table", "profile_file": files["fields"]}, "line 3: 3 fields, the header has 2"),
        ({"profile": "table", "profile_file": files["order"]}, "t: must be strictly increasing"),
        ({"profile": "table", "profile_file": files["short"]}, "at least 2 points"),
        ({"profile": "table", "profile_file": files["big"]}, "bytes; tables of at most 67108864 bytes are read"),
        ({"profile": "table", "profile_file": files["folder"]}, "not a regular file"),
        ({"coefficient_file": files["coeff_value"]}, "line 3, column 'C_hx': '1e999' is not a finite number"),
        ({"coefficient_file": files["coeff_column"]}, "unknown column(s) ['C_zz']"),
        ({"coefficient_file": files["coeff_order"]}, "coeff_order.csv: x: must be strictly increasing"),
        ({"coefficient_file": files["big"]}, "coefficient_file="),
        ({"coefficient_file": files["wide"]}, "unknown column(s) ['C_0', 'C_1', 'C_2',"),
        ({"C_rm": float("nan")}, "C_rm: must be finite, got nan"),
    ]
    for parameters, words in cases:
        native = _refusal(aero_fmus["native", version], parameters)
        python = _refusal(aero_fmus["python", version], parameters)
        assert native == python, parameters
        assert any(words in m and "initialization failed" in m for m in native), (words, native)
    for retune, words in [({"C_hx": float("inf")}, "C_hx: must be finite, got inf"), ({"rho": -2.0}, "got -2.0")]:
        native = _refusal(aero_fmus["native", version], {}, retune)
        assert native == _refusal(aero_fmus["python", version], {}, retune)
        assert any(words in m and "doStep(t=0.001, h=0.001) failed" in m for m in native), native


def _probe(path: Path, version: int, parameters: dict, t_start: float) -> tuple[list, list, list]:
    """Outputs read in Initialization Mode after setting ``parameters``, after exit, and the log."""
    from fmpy.fmi1 import FMICallException

    from native_host import open_instance

    inst = open_instance(path)
    try:
        if version == 2:
            inst.fmu.setupExperiment(startTime=t_start)
            inst.fmu.enterInitializationMode()
        else:
            inst.fmu.enterInitializationMode(startTime=t_start)
        inst.set(parameters)
        probed = inst.get(OUTPUTS)
        try:
            inst.fmu.exitInitializationMode()
            after = inst.get(OUTPUTS)
        except FMICallException:
            after = []
        return probed, after, inst.errors()
    finally:
        inst.close()


@pytest.mark.slow
@pytest.mark.parametrize("version", FMI_VERSIONS)
def test_outputs_read_in_initialization_mode(aero_fmus, version):
    for parameters, t_start in [({"profile": "jerk_limited", "distance": 30.0}, 2.5), ({"C_hy": 0.4}, 8.0),
                                ({"rho": -1.0}, 1.0)]:  # a bad one: the probe is not logged, exit is
        native = _probe(aero_fmus["native", version], version, parameters, t_start)
        assert native == _probe(aero_fmus["python", version], version, parameters, t_start), parameters
        assert native[0] != [0.0] * len(OUTPUTS) or parameters.get("rho", 1) < 0


def _master_ride(tmp_path: Path, fmu: Path, parameters: dict, stop: float) -> "object":
    """The aero outputs of a run of our master with ``fmu`` as the only component."""
    from cosim.execution import Execution
    from cosim.scenario import load_scenario
    from cosim.system import resolve_system

    values = "".join(f"{k} = {v!r}\n" if not isinstance(v, str) else f'{k} = "{v}"\n' for k, v in parameters.items())
    variables = ", ".join(f'"aero.{name}"' for name in OUTPUTS)
    path = tmp_path / f"{fmu.stem}.toml"
    path.write_text(f'name = "aero"\n[experiment]\nstop = {stop!r}\nstep = 1e-3\n'
                    f'[[components]]\nname = "aero"\nfmu = "{fmu}"\n[components.parameters]\n{values}'
                    f'[outputs]\nvariables = [{variables}]\n')
    with Execution(resolve_system(load_scenario(path))) as ex:
        return ex.run()


@pytest.mark.slow
@pytest.mark.parametrize("version", FMI_VERSIONS)
def test_through_our_master(aero_fmus, tmp_path, version):
    for parameters, stop in [({}, 22.0), ({"profile": "jerk_limited", "distance": 20.0,
                                           "coefficient_file": _coefficient_csv(tmp_path / "c.csv", "v")}, 6.0)]:
        native = _master_ride(tmp_path, aero_fmus["native", version], parameters, stop)
        python = _master_ride(tmp_path, aero_fmus["python", version], parameters, stop)
        assert list(native.columns) == list(python.columns) and len(native) == round(stop / 1e-3) + 1
        assert native.to_numpy().tobytes() == python.to_numpy().tobytes()
