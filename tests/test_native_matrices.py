"""fmus/native ec_linalg.c and ec_matrices.c against numpy/scipy and components/model.py (ctypes)."""

import ctypes

import numpy as np
import pytest

from components.model import ElevatorModel, ModelVariant
from components.params import DEFAULT_PARAMS
from tests.native_dyn import N_DOF, N_ROLLER, c_matrices, matrices_library, ptr, view

VARIANTS = [ModelVariant(), ModelVariant("printed", "lagrangian"), ModelVariant("potential", "printed"),
            ModelVariant("printed", "printed")]
_rng = np.random.default_rng(0)
#: the defaults, and a geometry whose sums over the rollers round differently in another order
PARAMS = [DEFAULT_PARAMS, DEFAULT_PARAMS.replace(h_1=float(_rng.uniform(1, 3)), h_2=float(_rng.uniform(1, 3)),
                                                 w_g=float(_rng.uniform(0.5, 1.5)), k_s=1.7e5, c_gf=613.0)]


@pytest.fixture(scope="module")
def lib():
    return matrices_library()


@pytest.mark.parametrize("params", PARAMS, ids=["defaults", "other"])
@pytest.mark.parametrize("variant", VARIANTS, ids=lambda v: f"{v.excitation_signs}-{v.matrices}")
def test_matrices_equal_the_python_bit_for_bit(lib, params, variant):
    model = ElevatorModel(params, variant)
    m = c_matrices(lib, params, variant)
    np.testing.assert_array_equal(np.diag(view(m.M, (N_DOF,))), model.M)
    np.testing.assert_array_equal(view(m.C, (N_DOF, N_DOF)), model.C)
    np.testing.assert_array_equal(view(m.K_s, (N_DOF, N_DOF)), model.K_s)
    np.testing.assert_array_equal(view(m.facing, (N_ROLLER,)), model.facing)
    np.testing.assert_array_equal(view(m.excitation_signs, (N_ROLLER,)), model.excitation_signs)
    rng = np.random.default_rng(3)
    k, e, q, aero = (rng.normal(1.3e5, 1e4, N_ROLLER), rng.normal(0, 1e-3, N_ROLLER), rng.normal(0, 1e-3, N_DOF),
                     rng.normal(0, 100, 5))
    out17, out12 = np.empty(N_DOF * N_DOF), np.empty(N_ROLLER)
    lib.ec_matrices_K(ctypes.byref(m), ptr(k), ptr(out17))
    np.testing.assert_array_equal(out17.reshape(N_DOF, N_DOF), model.K(k))
    F = np.empty(N_DOF)
    lib.ec_matrices_load(ctypes.byref(m), ptr(aero), ptr(k), ptr(e), ptr(F))
    np.testing.assert_array_equal(F, model.load(aero, k, e))
    lib.ec_matrices_compression(ctypes.byref(m), ptr(q), ptr(e), ptr(out12))
    np.testing.assert_array_equal(out12, model.compression(q, e))


@pytest.mark.parametrize("n, nrhs", [(5, 1), (17, 85), (12, 3)])
def test_solve_and_inverse_equal_lapack_to_round_off(lib, n, nrhs):
    rng = np.random.default_rng(n)
    A = rng.normal(size=(n, n)) + n * np.eye(n)
    B = rng.normal(size=(n, nrhs))
    X, piv = B.copy(), (ctypes.c_size_t * n)()
    assert lib.ec_solve(ctypes.c_size_t(n), ptr(A.copy()), ptr(X), ctypes.c_size_t(nrhs), piv) == 0
    ref = np.linalg.solve(A, B)
    assert np.max(np.abs(X - ref)) <= 1e-14 * np.max(np.abs(ref))
    inv = np.empty((n, n))
    assert lib.ec_inverse(ctypes.c_size_t(n), ptr(A.copy()), ptr(inv), piv) == 0
    assert np.max(np.abs(inv - np.linalg.inv(A))) <= 1e-14 * np.max(np.abs(inv))
    S = A @ A.T
    b = B[:, 0].copy()
    assert lib.ec_cholesky_solve(ctypes.c_size_t(n), ptr(S.copy()), ptr(b)) == 0
    assert np.max(np.abs(b - np.linalg.solve(S, B[:, 0]))) <= 1e-13 * np.max(np.abs(b))
    assert lib.ec_cholesky_solve(ctypes.c_size_t(n), ptr(-S), ptr(b)) == 1  # not positive definite
    singular = A.copy()
    singular[:, 2] = 0.0
    assert lib.ec_solve(ctypes.c_size_t(n), ptr(singular), ptr(B.copy()), ctypes.c_size_t(nrhs), piv) == 3


def test_products_sum_in_index_order(lib):
    rng = np.random.default_rng(1)
    A, x = rng.normal(size=(24, 9)), rng.normal(size=9)
    y, yc = np.empty(24), np.empty(24)
    lib.ec_matvec(ctypes.c_size_t(24), ctypes.c_size_t(9), ptr(A), ptr(x), ptr(y))
    ordered = np.zeros(24)
    for j in range(9):  # the stated order: j ascending, one rounding per multiply and add
        ordered = ordered + A[:, j] * x[j]
    np.testing.assert_array_equal(y, ordered)
    At = np.ascontiguousarray(A.T)  # by columns: the same sums, twelve rows at a time
    lib.ec_matvec_columns(ctypes.c_size_t(24), ctypes.c_size_t(9), ptr(At), ptr(x), ctypes.c_size_t(0), ptr(yc))
    np.testing.assert_array_equal(yc, ordered)
    lib.ec_matvec_columns(ctypes.c_size_t(24), ctypes.c_size_t(9), ptr(At), ptr(x), ctypes.c_size_t(4), ptr(yc))
    np.testing.assert_array_equal(yc, sum((A[:, j] * x[j] for j in range(5, 9)), A[:, 4] * x[4]))
    lib.ec_dot.restype = ctypes.c_double
    assert lib.ec_dot(ctypes.c_size_t(9), ptr(x), ptr(x)) == sum(float(v) * float(v) for v in x)


@pytest.mark.parametrize("pivoting", [False, True], ids=["dominant", "pivoting"])
def test_solve_equals_ordered_solve_bit_for_bit(lib, pivoting):
    from components.transition import ordered_solve

    rng = np.random.default_rng(5)
    A = rng.normal(size=(17, 17)) + (0.0 if pivoting else 17.0) * np.eye(17)
    B = rng.normal(size=(17, 148))
    X, piv = B.copy(), (ctypes.c_size_t * 17)()
    assert lib.ec_solve(ctypes.c_size_t(17), ptr(A.copy()), ptr(X), ctypes.c_size_t(148), piv) == 0
    assert pivoting == any(piv[k] != k for k in range(17))
    np.testing.assert_array_equal(X, ordered_solve(A, B))
