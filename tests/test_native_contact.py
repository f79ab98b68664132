"""The C Hertz law (fmus/native/ec_contact.c) against components/contact.py and ContactSet, through ctypes."""

from __future__ import annotations

import ctypes

import numpy as np
import pytest
from scipy.special import lambertw

from components.contact import HertzLineContact, effective_modulus
from components.dynamics import ContactSet
from components.model import ElevatorModel
from components.params import DEFAULT_PARAMS
from tests.native_lib import native_library

D = ctypes.c_double
P = ctypes.POINTER(ctypes.c_double)
MESSAGE_MAX = 1024
N_ROLLER = 12

#: parameter sets (E*, l, R): the paper's roller and far off it
LAWS = [
    (7.6e6 / (1 - 0.49**2), 0.025, 0.075),
    (1.0e7, 0.025, 0.075),
    (2.0e5, 0.4, 0.01),
    (3.0e9, 0.003, 1.5),
]


class Hertz(ctypes.Structure):
    _fields_ = [("E_star", D), ("length", D), ("radius", D)]


class ContactSetC(ctypes.Structure):
    _fields_ = [("law", Hertz), ("F_pre", D), ("facing", D * N_ROLLER), ("delta0", D), ("k_pre", D)]


def declare_contact(lib: ctypes.CDLL) -> ctypes.CDLL:
    """Declare the signatures of ec_contact.h on a library holding ec_contact.c."""
    for name in ("ec_hertz_A", "ec_hertz_force_limit"):
        getattr(lib, name).restype = D
        getattr(lib, name).argtypes = [ctypes.POINTER(Hertz)]
    lib.ec_lambertw_m1.restype = D
    lib.ec_lambertw_m1.argtypes = [D, D]
    lib.ec_effective_modulus.argtypes = [D, D, P, ctypes.c_char_p]
    lib.ec_hertz_init.argtypes = [ctypes.POINTER(Hertz), D, D, D, ctypes.c_char_p]
    lib.ec_hertz_from_material.argtypes = [ctypes.POINTER(Hertz), D, D, D, D, ctypes.c_char_p]
    for name in ("deflection", "secant_stiffness", "tangent_stiffness", "force_from_deflection"):
        getattr(lib, f"ec_hertz_{name}").argtypes = [ctypes.POINTER(Hertz), ctypes.c_size_t, P, P, ctypes.c_char_p]
    lib.ec_hertz_force_and_tangent.argtypes = [ctypes.POINTER(Hertz), ctypes.c_size_t, P, P, P, ctypes.c_char_p]
    lib.ec_contact_set_init.argtypes = [ctypes.POINTER(ContactSetC), D, D, D, D, D, P, ctypes.c_char_p]
    lib.ec_contact_set_forces.argtypes = [ctypes.POINTER(ContactSetC), P, P, ctypes.c_char_p]
    lib.ec_contact_set_secant.argtypes = [ctypes.POINTER(ContactSetC), ctypes.c_size_t, P, P, ctypes.c_char_p]
    lib.ec_contact_set_restoring.argtypes = [ctypes.POINTER(ContactSetC), P, P, P, P, ctypes.c_char_p]
    return lib


@pytest.fixture(scope="module")
def lib():
    return declare_contact(native_library(["ec_repr.c", "ec_contact.c"]))


def ptr(a: np.ndarray):
    return a.ctypes.data_as(P)


def c_law(lib, E_star, length, radius) -> Hertz:
    law, message = Hertz(), ctypes.create_string_buffer(MESSAGE_MAX)
    assert lib.ec_hertz_init(ctypes.byref(law), E_star, length, radius, message) == 0, message.value
    return law


def call(lib, name, law, x, n_out=1):
    """Run ec_hertz_<name> on x; (outputs..., None) or (None, message)."""
    x = np.ascontiguousarray(x, dtype=float)
    outs = [np.full(x.shape, -12345.0) for _ in range(n_out)]
    message = ctypes.create_string_buffer(MESSAGE_MAX)
    status = getattr(lib, f"ec_hertz_{name}")(ctypes.byref(law), x.size, ptr(x), *map(ptr, outs), message)
    if status != 0:
        return None, message.value.decode()
    return (outs[0] if n_out == 1 else tuple(outs)), None


def assert_close(c, py, rtol):
    """Equal to rtol relative (exactly where the Python gives 0, inf or nan)."""
    c, py = np.asarray(c, float), np.asarray(py, float)
    exact = ~np.isfinite(py) | (py == 0)
    np.testing.assert_array_equal(c[exact], py[exact])
    np.testing.assert_allclose(c[~exact], py[~exact], rtol=rtol, atol=0)


def test_lambertw_equals_scipy_on_the_whole_branch(lib):
    y = np.concatenate([np.geomspace(1e-300, 1.0, 4001), 1.0 - np.arange(0, 400) * 2.0**-53,
                        np.linspace(1e-3, 1.0, 2001), [5e-324, 1e-320]])
    z = -y / np.e
    py = lambertw(z, k=-1).real
    c = np.array([lib.ec_lambertw_m1(v, 1e-8) for v in z])
    # the same iteration in real arithmetic: equal to the last bit (glibc's exp/log on both sides)
    np.testing.assert_array_equal(c, py)


@pytest.mark.parametrize("params", LAWS)
def test_constants(lib, params):
    law, py = c_law(lib, *params), HertzLineContact(*params)
    assert lib.ec_hertz_A(ctypes.byref(law)) == py._A
    assert lib.ec_hertz_force_limit(ctypes.byref(law)) == py.force_limit


@pytest.mark.parametrize("params", LAWS)
def test_law_of_the_load_against_python(lib, params):
    law, py = c_law(lib, *params), HertzLineContact(*params)
    F = np.geomspace(1e-9, (1 - 1e-12) * py.force_limit, 3001)
    for name in ("deflection", "secant_stiffness", "tangent_stiffness"):
        c, error = call(lib, name, law, F)
        assert error is None
        assert_close(c, getattr(py, name)(F), 1e-15)


@pytest.mark.parametrize("params", LAWS)
def test_inverse_law_against_python(lib, params):
    law, py = c_law(lib, *params), HertzLineContact(*params)
    y_max = py.force_limit / py._A  # the deflection at which y = 1
    delta = np.concatenate([[-1.0, -1e-300, 0.0, 5e-324], np.geomspace(1e-300, y_max, 3001), np.linspace(-y_max, y_max, 501)])
    (F, k_t), error = call(lib, "force_and_tangent", law, delta, n_out=2)
    assert error is None
    F_py, k_py = py.force_and_tangent(delta)
    assert_close(F, F_py, 1e-15)
    assert_close(k_t, k_py, 1e-15)
    F_only, error = call(lib, "force_from_deflection", law, delta)
    np.testing.assert_array_equal(F_only, F)


def python_error(function, *args) -> str:
    with pytest.raises(ValueError) as info:
        function(*args)
    return str(info.value)


@pytest.mark.parametrize("F", [[0.0], [1.0, -2.0], [-1e-300, 3.0, -7.25e-7], [2.0, -np.inf], [-1.5e16, 1.0],
                               [-12345678.9], [np.nan, -1.0], [-1.0, np.nan]])
def test_loss_of_contact_errors_name_the_minimum_as_python(lib, F):
    law, py = c_law(lib, *LAWS[0]), HertzLineContact(*LAWS[0])
    for name in ("deflection", "secant_stiffness", "tangent_stiffness"):
        out, error = call(lib, name, law, F)
        assert out is None
        assert error == python_error(getattr(py, name), np.array(F))


def test_beyond_the_law_errors_as_python(lib):
    law, py = c_law(lib, *LAWS[0]), HertzLineContact(*LAWS[0])
    for name in ("deflection", "secant_stiffness", "tangent_stiffness"):
        F = [1.0, py.force_limit]
        assert call(lib, name, law, F)[1] == python_error(getattr(py, name), np.array(F))
    delta = [0.0, 1.0001 * py.force_limit / py._A]
    for name in ("force_and_tangent", "force_from_deflection"):
        assert call(lib, name, law, delta, 2 if name == "force_and_tangent" else 1)[1] == \
            python_error(getattr(py, name), np.array(delta))


@pytest.mark.parametrize("E, nu", [(0.0, 0.3), (-7.6e6, 0.3), (1e6, 1.2), (1e6, -0.1), (1e6, 1.0), (1e6, np.nan)])
def test_effective_modulus_errors_as_python(lib, E, nu):
    out, message = D(), ctypes.create_string_buffer(MESSAGE_MAX)
    assert lib.ec_effective_modulus(E, nu, ctypes.byref(out), message) != 0
    assert message.value.decode() == python_error(effective_modulus, E, nu)


def test_effective_modulus_equals_python(lib):
    out = D()
    for E, nu in [(7.6e6, 0.49), (1e3, 0.0), (2.1e11, 0.3), (5e6, 0.999999)]:
        assert lib.ec_effective_modulus(E, nu, ctypes.byref(out), None) == 0
        assert out.value == effective_modulus(E, nu)


@pytest.mark.parametrize("values", [(0.0, 0.025, 0.075), (1e7, -0.025, 0.075), (1e7, 0.025, -1e-5)])
def test_law_parameters_checked_as_python(lib, values):
    law, message = Hertz(), ctypes.create_string_buffer(MESSAGE_MAX)
    assert lib.ec_hertz_init(ctypes.byref(law), *values, message) != 0
    assert message.value.decode() == python_error(HertzLineContact, *values)
    assert lib.ec_hertz_from_material(ctypes.byref(law), 7.6e6, 0.49, values[1], values[2], message) == \
        (0 if min(values[1:]) > 0 else 3)


def contact_sets(lib):
    model = ElevatorModel(DEFAULT_PARAMS)
    py = ContactSet(model)
    p, c = DEFAULT_PARAMS, ContactSetC()
    facing = np.ascontiguousarray(model.facing, dtype=float)
    assert lib.ec_contact_set_init(ctypes.byref(c), p.E_r, p.nu_r, p.l_g, p.R_g, p.F_pre, ptr(facing), None) == 0
    return py, c


def test_contact_set_preload(lib):
    py, c = contact_sets(lib)
    assert (c.F_pre, c.delta0, c.k_pre) == (py.F_pre, py.delta0, py.k_pre)
    np.testing.assert_array_equal(np.array(c.facing), py.facing)


def test_contact_set_forces_secant_restoring(lib):
    py, c = contact_sets(lib)
    rng = np.random.default_rng(23)
    message = ctypes.create_string_buffer(MESSAGE_MAX)
    for scale in (1e-7, 1e-5, 1e-4, 3e-4):  # up to well past lift-off (delta0 is ~0.3 mm)
        compression = rng.normal(0.0, scale, N_ROLLER)
        f, g, k_t, f2, k = (np.zeros(N_ROLLER) for _ in range(5))
        assert lib.ec_contact_set_forces(ctypes.byref(c), ptr(compression), ptr(f), message) == 0
        assert_close(f, py.forces(compression), 1e-15)
        assert lib.ec_contact_set_restoring(ctypes.byref(c), ptr(compression), ptr(g), ptr(k_t), ptr(f2), message) == 0
        g_py, k_py, f_py = py.restoring(compression)
        np.testing.assert_array_equal(f2, f)
        assert_close(k_t, k_py, 1e-15)
        np.testing.assert_allclose(g, g_py, rtol=0, atol=1e-15 * py.F_pre)
        assert lib.ec_contact_set_secant(ctypes.byref(c), N_ROLLER, ptr(f), ptr(k), message) == 0
        assert_close(k, py.secant(f), 1e-15)
    lifted = py.forces(np.full(N_ROLLER, -1e-3))
    np.testing.assert_array_equal(lifted, 0.0)


def test_contact_set_secant_refuses_loads_beyond_the_law(lib):
    py, c = contact_sets(lib)
    f = np.full(N_ROLLER, 40.0)
    f[3] = 2 * py.law.force_limit
    k, message = np.zeros(N_ROLLER), ctypes.create_string_buffer(MESSAGE_MAX)
    assert lib.ec_contact_set_secant(ctypes.byref(c), N_ROLLER, ptr(f), ptr(k), message) != 0
    assert message.value.decode() == python_error(py.secant, f)
