"""ec_rail.c against components/rail.py, bit for bit: coefficients, noise blocks, interpolation, modes.

Every comparison is ``assert_array_equal``: the C port follows the Python's operations in the
same order (components.rail._smoothing_coeffs, FilteredNoise._make_filtered, interp, np.interp).
"""

from __future__ import annotations

import ctypes
import shutil
import subprocess
import warnings
from pathlib import Path

import numpy as np
import pytest

from components.rail import (
    FilteredNoise,
    MeasuredRailExcitation,
    PositionRailExcitation,
    TimeRailExcitation,
    _smoothing_coeffs,
)
from native_lib import CFLAGS, NATIVE, native_library

MESSAGE = 512
DP = np.ctypeslib.ndpointer(np.float64, flags="C_CONTIGUOUS")


class BlockCache(ctypes.Structure):
    _fields_ = [("index", ctypes.c_void_p), ("used", ctypes.c_void_p), ("data", ctypes.c_void_p),
                ("capacity", ctypes.c_int), ("clock", ctypes.c_ulong)]


class Noise(ctypes.Structure):
    _fields_ = [("sigma", ctypes.c_double), ("seed", ctypes.c_uint64), ("sg_window", ctypes.c_int),
                ("sg_polyorder", ctypes.c_int), ("n_lines", ctypes.c_int), ("block", ctypes.c_int),
                ("half", ctypes.c_int), ("coeffs", ctypes.c_void_p), ("ext", ctypes.c_void_p),
                ("raw", BlockCache), ("filtered", BlockCache)]


class Measured(ctypes.Structure):
    _fields_ = [("n", ctypes.c_size_t), ("n_cols", ctypes.c_int), ("position", ctypes.c_int),
                ("top_offset", ctypes.c_double), ("shoe_spacing", ctypes.c_double),
                ("x", ctypes.c_void_p), ("E", ctypes.c_void_p)]


@pytest.fixture(scope="module")
def lib():
    lib = native_library(["ec_rail.c", "ec_random.c", "ec_repr.c", "ec_table.c"])
    noise_p, meas_p, msg = ctypes.POINTER(Noise), ctypes.POINTER(Measured), ctypes.c_char_p
    lib.ec_rail_smoothing_coeffs.argtypes = [ctypes.c_int, ctypes.c_int, DP]
    lib.ec_filtered_noise_init.argtypes = [noise_p, ctypes.c_double, ctypes.c_int64, ctypes.c_int, ctypes.c_int,
                                           ctypes.c_int, ctypes.c_int, ctypes.c_int, msg]
    lib.ec_filtered_noise_free.argtypes = [noise_p]
    for name in ("ec_filtered_noise_values", "ec_filtered_noise_raw_values"):
        getattr(lib, name).argtypes = [noise_p, ctypes.c_int64, DP, msg]
    lib.ec_filtered_noise_interp.argtypes = [noise_p, ctypes.c_double, ctypes.c_double, DP, msg]
    lib.ec_rail_time_excitation.argtypes = [noise_p, ctypes.c_double, ctypes.c_double, DP, msg]
    lib.ec_rail_position_excitation.argtypes = [noise_p, ctypes.c_double, ctypes.c_double, ctypes.c_double,
                                                ctypes.c_double, DP, msg]
    lib.ec_measured_rail_init.argtypes = [meas_p, DP, DP, ctypes.c_size_t, ctypes.c_int, ctypes.c_int,
                                          ctypes.c_double, ctypes.c_double, msg]
    lib.ec_measured_rail_free.argtypes = [meas_p]
    lib.ec_measured_rail_excitation.argtypes = [meas_p, ctypes.c_double, ctypes.c_double, DP]
    return lib


class CNoise:
    """An ec_filtered_noise, queried one sample (or coordinate) at a time."""

    def __init__(self, lib, sigma=0.6e-3, seed=0, sg_window=21, sg_polyorder=3, n_lines=6, block=4096,
                 cache_blocks=4):
        self.lib, self.noise, self.msg = lib, Noise(), ctypes.create_string_buffer(MESSAGE)
        self.n_lines = n_lines
        status = lib.ec_filtered_noise_init(ctypes.byref(self.noise), sigma, seed, sg_window, sg_polyorder, n_lines,
                                            block, cache_blocks, self.msg)
        self.status = status
        if status:
            self.close()

    def close(self):
        self.lib.ec_filtered_noise_free(ctypes.byref(self.noise))

    def _each(self, function, args):
        out = np.empty((len(args), self.n_lines))
        for i, a in enumerate(args):
            row = np.empty(self.n_lines)
            assert function(ctypes.byref(self.noise), *a, row, self.msg) == 0, self.msg.value
            out[i] = row
        return out.T

    def values(self, n):
        return self._each(self.lib.ec_filtered_noise_values, [(int(k),) for k in n])

    def raw_values(self, n):
        return self._each(self.lib.ec_filtered_noise_raw_values, [(int(k),) for k in n])

    def interp(self, s, spacing):
        return self._each(self.lib.ec_filtered_noise_interp, [(float(v), spacing) for v in s])


def test_smoothing_coefficients_bit_for_bit(lib):
    cases = [(w, o) for w in range(1, 32, 2) for o in range(w)]
    cases += [(101, o) for o in range(0, 101, 9)] + [(1001, 0), (1001, 3), (1001, 25), (333, 2)]
    for w, o in cases:
        c = np.empty(w)
        assert lib.ec_rail_smoothing_coeffs(w, o, c) == 0
        np.testing.assert_array_equal(c, _smoothing_coeffs(w, o), err_msg=f"window {w}, order {o}")


@pytest.mark.parametrize("seed,window,order,block,cache", [
    (0, 21, 3, 4096, 4), (7, 11, 2, 64, 1), (123456789, 5, 0, 16, 2), (2**31 - 1, 65, 4, 64, 3),
    (3, 1, 0, 8, 1), (11, 129, 6, 64, 1), (5, 3, 2, 1, 1),
])
def test_filtered_noise_blocks_and_query_orders(lib, seed, window, order, block, cache):
    py = FilteredNoise(seed=seed, sg_window=window, sg_polyorder=order, block=block, cache_blocks=cache)
    c = CNoise(lib, seed=seed, sg_window=window, sg_polyorder=order, block=block, cache_blocks=cache)
    try:
        rng = np.random.default_rng(seed % 1000)
        # across block boundaries, backwards, negative samples, scattered
        edges = np.arange(-3, 4)[:, None] * block + np.arange(-40, 40)[None, :]  # around the block boundaries
        n = np.concatenate([edges.ravel()[::-1], rng.integers(-50 * block, 50 * block, 60), edges[3]])
        np.testing.assert_array_equal(c.values(n), py.values(n))
        np.testing.assert_array_equal(c.raw_values(n[:300]), py.raw_values(n[:300]))
    finally:
        c.close()


def test_interp_on_off_and_near_the_grid(lib):
    py, c = FilteredNoise(seed=4, block=128), CNoise(lib, seed=4, block=128, cache_blocks=2)
    try:
        dt = 1e-3
        n = np.arange(-300, 700)
        s = np.concatenate([n * dt, (n + 0.25) * dt, n * dt * (1 + 3e-10), n * dt * (1 - 5e-9), [0.0, -0.0, 1e-13]])
        for spacing in (dt, 5e-3, 0.7):
            np.testing.assert_array_equal(c.interp(s, spacing), py.interp(s, spacing))
    finally:
        c.close()


@pytest.mark.parametrize("seed,window,order", [(0, 21, 3), (9, 11, 2), (2, 51, 5)])
def test_time_and_position_modes(lib, seed, window, order):
    t = np.arange(0, 9000, 7) * 1e-3
    z = 3.0 * t**2 / (1.0 + t) - 1.0
    time_py = TimeRailExcitation(seed=seed, sg_window=window, sg_polyorder=order, sample_interval=1.3e-3)
    pos_py = PositionRailExcitation(seed=seed, sg_window=window, sg_polyorder=order, sample_spacing=4e-3,
                                    shoe_spacing=4.2, top_offset=2.2)
    c = CNoise(lib, seed=seed, sg_window=window, sg_polyorder=order)
    try:
        e_time, e_pos, row = np.empty((t.size, 12)), np.empty((t.size, 12)), np.empty(12)
        for i in range(t.size):
            assert lib.ec_rail_time_excitation(ctypes.byref(c.noise), 1.3e-3, t[i], row, c.msg) == 0
            e_time[i] = row
            assert lib.ec_rail_position_excitation(ctypes.byref(c.noise), 4e-3, 4.2, 2.2, z[i], row, c.msg) == 0
            e_pos[i] = row
        np.testing.assert_array_equal(e_time, time_py.excitation_many(t, 0.0))
        np.testing.assert_array_equal(e_pos, pos_py.excitation_many(t, z))
    finally:
        c.close()


@pytest.mark.parametrize("n_cols,variable", [(6, "time"), (6, "position"), (12, "time"), (12, "position")])
def test_measured_tables(lib, n_cols, variable):
    rng = np.random.default_rng(n_cols)
    x = np.cumsum(rng.uniform(0.01, 1.0, 40)) - 3.0
    E = rng.normal(size=(40, n_cols)) * 1e-3
    py = MeasuredRailExcitation(x, E, variable, top_offset=1.7, shoe_spacing=3.1)
    rail, msg = Measured(), ctypes.create_string_buffer(MESSAGE)
    assert lib.ec_measured_rail_init(ctypes.byref(rail), x, np.ascontiguousarray(E), 40, n_cols,
                                     variable == "position", 1.7, 3.1, msg) == 0
    try:
        q = np.concatenate([rng.uniform(x[0] - 5, x[-1] + 5, 300), x, [x[0], x[-1]]])
        t, z = q, q[::-1].copy()
        got, row = np.empty((q.size, 12)), np.empty(12)
        for i in range(q.size):
            lib.ec_measured_rail_excitation(ctypes.byref(rail), t[i], z[i], row)
            got[i] = row
        np.testing.assert_array_equal(got, py.excitation_many(t, z))
    finally:
        lib.ec_measured_rail_free(ctypes.byref(rail))
    one = MeasuredRailExcitation(x[:1], E[:1], variable)  # one row: held everywhere
    assert lib.ec_measured_rail_init(ctypes.byref(rail), x[:1].copy(), np.ascontiguousarray(E[:1]), 1, n_cols,
                                     variable == "position", 2.2, 4.2, msg) == 0
    lib.ec_measured_rail_excitation(ctypes.byref(rail), 5.0, -5.0, row)
    lib.ec_measured_rail_free(ctypes.byref(rail))
    np.testing.assert_array_equal(row, one.excitation(5.0, -5.0))


@pytest.mark.parametrize("kw", [dict(sg_window=20), dict(sg_window=3, sg_polyorder=3), dict(sg_polyorder=-1),
                                dict(sigma=-1e-3), dict(sigma=float("nan")), dict(seed=-1), dict(block=0),
                                dict(sg_window=41, block=8)])
def test_bad_parameters_give_the_python_messages(lib, kw):
    with pytest.raises(ValueError) as info:
        FilteredNoise(**kw)
    c = CNoise(lib, **kw)
    assert c.status == 1
    assert c.msg.value.decode() == str(info.value)


def test_measured_table_errors_give_the_python_messages(lib):
    rail, msg = Measured(), ctypes.create_string_buffer(MESSAGE)
    E = np.zeros((3, 6))
    for x, E, kw in [(np.array([0.0, 1.0, 1.0]), E, {}), (np.array([0.0, np.inf, 2.0]), E, {}),
                     (np.array([0.0, 1.0, 2.0]), E, dict(top_offset=np.nan)),
                     (np.array([0.0, 1.0, 2.0]), E, dict(shoe_spacing=0.0))]:
        with pytest.raises(ValueError) as info:
            MeasuredRailExcitation(x, E, **kw)
        kw = {"top_offset": 2.2, "shoe_spacing": 4.2, **kw}
        status = lib.ec_measured_rail_init(ctypes.byref(rail), x, E, 3, 6, 0, kw["top_offset"], kw["shoe_spacing"], msg)
        assert status == 1
        lib.ec_measured_rail_free(ctypes.byref(rail))
        assert msg.value.decode() == str(info.value)


@pytest.mark.parametrize("z", [1e300, -1e300, 5e16, -2e16, 2e16, -1e10, 1e13])
def test_far_coordinates_give_the_python_values_or_message(lib, z):
    py = PositionRailExcitation()
    c = CNoise(lib)
    try:
        row = np.empty(12)
        status = lib.ec_rail_position_excitation(ctypes.byref(c.noise), 5e-3, py.shoe_spacing, py.top_offset, z,
                                                 row, c.msg)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # numpy's cast of a coordinate beyond int64
                expected = py.excitation(0.0, z)
        except ValueError as exc:
            assert status == 1 and c.msg.value.decode() == str(exc)
        else:
            assert status == 0, c.msg.value
            np.testing.assert_array_equal(row, expected)
    finally:
        c.close()


#: the sources the bit hash needs, and the flags every build uses (no -shared/-fPIC: an executable)
_BITS_SOURCES = ("ec_random.c", "ec_rail.c", "ec_repr.c", "ec_table.c")
_EXE_FLAGS = [f for f in CFLAGS if f not in ("-shared", "-fPIC")]


def _bits_hash(compiler: str, runner: list[str], out: Path, extra: tuple = ()) -> str:
    driver = Path(__file__).parent / "native_rail" / "bits.c"
    command = [compiler, *_EXE_FLAGS, *extra, "-I", str(NATIVE), str(driver),
               *[str(NATIVE / s) for s in _BITS_SOURCES], "-o", str(out), "-lm"]
    subprocess.run(command, check=True, capture_output=True, timeout=120)
    return subprocess.run([*runner, str(out)], check=True, capture_output=True, text=True, timeout=120).stdout.strip()


@pytest.mark.slow
@pytest.mark.parametrize("target", ["aarch64"])
def test_same_bits_on_other_targets(tmp_path, target):
    """The cross-compiled noise (aarch64 under qemu-user) has the same bits as this machine's.

    Not win64: its C runtime's maths functions (the ziggurat's log1p and exp among them) differ from
    glibc's in the last bit, so its rail differs from Linux's in the last bits of some values (the
    hash here differs); tests/test_native_platforms.py checks the Windows FMUs against Linux to 1e-9."""
    compiler, runner, extra = {"aarch64": ("aarch64-linux-gnu-gcc", ["qemu-aarch64"], ("-static",))}[target]
    missing = [tool for tool in (compiler, runner[0], "gcc") if shutil.which(tool) is None]
    if missing:
        pytest.skip(f"{', '.join(missing)} not installed (Debian: gcc-aarch64-linux-gnu qemu-user)")
    here = _bits_hash("gcc", [], tmp_path / "bits")
    assert _bits_hash(compiler, runner, tmp_path / f"bits_{target}.exe", extra) == here
