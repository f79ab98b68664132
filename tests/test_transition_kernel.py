"""The compiled transition loop (components.transition_kernel) against the NumPy one, and its batch invariance.

:func:`components.transition.integrate` steps small batches in the compiled loop and large
ones in NumPy; both must give the same states (to round-off), and the compiled loop must give
a run the same bits whatever batch it is stepped in: that is what makes every run of
:func:`components.ensemble.run_ensemble_sets` equal to its single ``run_monolithic``.
"""

import subprocess
import sys

import numpy as np
import pytest

from components.model import ElevatorModel, ModelVariant
from components.newmark import NewmarkCoefficients
from components.params import DEFAULT_PARAMS
from components.transition import N_STATE, NewmarkTransition, integrate
from tests.test_transition import random_inputs

transition_kernel = pytest.importorskip("components.transition_kernel", reason="numba is not installed")

N_ROWS = 5


def batch_run(tr: NewmarkTransition, aero, e, k, n_fixed: int, compiled: bool, block: int = 300) -> np.ndarray:
    """States (N+1, B, 51) of :func:`integrate` with rows ``n_fixed..`` quasi-static; ``e`` (N+1, B, 12)."""
    B = e.shape[1]
    X0 = np.concatenate([tr.initial_state(aero[0], e[0, :n_fixed], tr.k_ref),
                         tr.initial_state(aero[0], e[0, n_fixed:], k[0])])
    states = np.empty((len(aero), B, N_STATE))

    def sink(n0, X, _e):
        states[n0:n0 + len(X)] = X

    last = integrate(tr, X0, aero, lambda n0, n1: e[n0:n1], c=tr.stiffness_factor(k) if n_fixed < B else None,
                     c_rows=slice(n_fixed, B), sink=sink, block=block, compiled=compiled)
    np.testing.assert_array_equal(last, states[-1])
    return states


@pytest.fixture(scope="module", params=[ModelVariant(), ModelVariant("printed", "printed")], ids=["derived", "printed"])
def case(request):
    k_ref, aero, e1, k = random_inputs(seed=11)
    tr = NewmarkTransition(ElevatorModel(DEFAULT_PARAMS, request.param), NewmarkCoefficients(1e-3), k_ref)
    rng = np.random.default_rng(3)
    e = e1[:, None, :] * rng.uniform(0.5, 1.5, (1, N_ROWS, 1))  # every row its own excitation
    return tr, aero, e, k


def test_compiled_equals_numpy_to_round_off(case):
    tr, aero, e, k = case
    got = batch_run(tr, aero, e, k, n_fixed=2, compiled=True)
    ref = batch_run(tr, aero, e, k, n_fixed=2, compiled=False)
    scale = np.max(np.abs(ref), axis=0)
    # the compiled step takes accelerations from Newmark's update (a0 (q_new - q)): round-off
    # of test_transition's RTOL, which both paths meet against the textbook stepper
    assert np.max(np.abs(got - ref) / scale) < 1e-10
    # the quasi-static rows really are corrected: far from the same excitation at k_ref
    at_ref = batch_run(tr, aero, e, k, n_fixed=N_ROWS, compiled=True)
    assert np.max(np.abs(got[:, 2:] - at_ref[:, 2:]) / scale[2:]) > 1e-3


def test_a_run_has_the_same_bits_in_any_batch_and_block(case):
    tr, aero, e, k = case
    batch = batch_run(tr, aero, e, k, n_fixed=2, compiled=True)
    for row in (0, 1, 3, 4):
        fixed = row < 2
        alone = batch_run(tr, aero, e[:, row:row + 1], k, n_fixed=1 if fixed else 0, compiled=True, block=977)
        np.testing.assert_array_equal(alone[:, 0], batch[:, row])


@pytest.mark.parametrize("rows, n_fixed", [(70, 37), (2 * transition_kernel.GROUP, 0), (45, 45)])
def test_row_groups_have_the_bits_of_the_row_at_a_time_step(case, rows, n_fixed):
    """Groups of GROUP rows held transposed, a remainder group, a group cut at n_fixed and rows
    stepped one at a time (a tail shorter than MIN_GROUP) all give step_rows' bits."""
    tr, aero, e, k = case
    nb = 60
    rng = np.random.default_rng(5)
    eb = rng.normal(0.0, 5e-4, (nb, rows, 12))
    c = tr.stiffness_factor(k[:nb])
    X0 = rng.normal(0.0, 1e-4, (rows, N_STATE))
    outs = []
    for step in (transition_kernel.step_block, transition_kernel.step_rows):
        X, out = X0.copy(), np.empty((nb, rows, N_STATE))
        step(tr.Tq_t, tr.Yq_t, tr.H_off_t, tr.gain, tr.newmark, X, aero[1:nb + 1], eb, c, n_fixed, tr.sweeps(c[0]),
             out)
        np.testing.assert_array_equal(X, out[-1])
        outs.append(out)
    np.testing.assert_array_equal(outs[0].view(np.uint64), outs[1].view(np.uint64))


def test_integrate_steps_compiled_by_default_at_any_batch_size(monkeypatch, case):
    tr, aero, e, k = case
    calls = []
    real = transition_kernel.step_block
    monkeypatch.setattr(transition_kernel, "step_block", lambda *a: calls.append(a[5].shape[0]) or real(*a))
    batch_run(tr, aero[:50], e[:50], k[:50], n_fixed=2, compiled=None)
    wide = np.repeat(e[:50], 120, axis=1)
    batch_run(tr, aero[:50], wide, k[:50], n_fixed=2, compiled=None)
    assert set(calls) == {N_ROWS, 120 * N_ROWS}
    calls.clear()
    batch_run(tr, aero[:50], e[:50], k[:50], n_fixed=2, compiled=False)
    assert not calls


def test_quasi_static_rows_must_be_the_last(case):
    tr, aero, e, k = case
    X0 = np.zeros((N_ROWS, N_STATE))
    with pytest.raises(ValueError, match="c_rows"):
        integrate(tr, X0, aero[:10], lambda n0, n1: e[n0:n1], c=tr.stiffness_factor(k[:10]), c_rows=slice(1, 2),
                  compiled=True)


@pytest.mark.slow
def test_the_fmus_single_run_path_never_loads_numba():
    """An FMU bundles components/ and steps ElevatorDynamics: importing numba there would cost its start."""
    code = ("import sys\n"
            "from components.dynamics import ElevatorDynamics\n"
            "from components.params import DEFAULT_PARAMS\n"
            "import numpy as np\n"
            "d = ElevatorDynamics(DEFAULT_PARAMS, 1e-3, 'quasi_static')\n"
            "d.initialize(np.zeros(5), np.zeros(12))\n"
            "d.step(np.ones(5), np.zeros(12))\n"
            "print('numba' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_without_a_writable_cache_the_step_compiles_per_process():
    """numba refuses cache=True where it finds no place for the cache (a function from exec has no file)."""
    namespace = {}
    exec("def double(x):\n    return 2.0 * x\n", namespace)
    import numba

    with pytest.raises(RuntimeError, match="cannot cache"):
        numba.njit(cache=True)(namespace["double"])
    assert transition_kernel._jit(namespace["double"])(1.5) == 3.0
