"""The transition-matrix step (components.transition, the fast path) against the plain NewmarkStepper.

Every runner (monolithic, ensemble, the FMU's step) steps the matrices of
:class:`NewmarkTransition`; here they meet an independent reference: the textbook
Newmark step (:class:`components.newmark.NewmarkStepper`, a factorization and a solve per
step) on ``M``, ``C``, ``K(k)`` and the load ``F(aero, k, e)`` of the model, over 2000
steps of random aero loads, rail inputs and contact stiffness.
"""

import numpy as np
import pytest

from components.contact import HertzLineContact
from components.model import N_ROLLER, ElevatorModel, ModelVariant
from components.newmark import NewmarkCoefficients, NewmarkStepper
from components.params import DEFAULT_PARAMS
from components.transition import COMPILED, N_STATE, NewmarkTransition, integrate

needs_numba = pytest.mark.skipif(not COMPILED, reason="numba is not installed")

N_STEPS = 2000
DT = 1e-3
#: the transition form's own round-off against the stepper, relative to each state entry's peak
RTOL = 1e-10


def random_inputs(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Reference stiffness (12,) and random aero (N+1, 5), rail (N+1, 12), stiffness (N+1, 12) inputs."""
    p = DEFAULT_PARAMS
    k_ref = np.full(N_ROLLER, float(HertzLineContact.from_material(p.E_r, p.nu_r, p.l_g, p.R_g)
                                    .secant_stiffness(p.F_pre)))
    rng = np.random.default_rng(seed)
    aero = rng.normal(0.0, [100.0, 30.0, 50.0, 50.0, 30.0], (N_STEPS + 1, 5))
    e = rng.normal(0.0, 5e-4, (N_STEPS + 1, N_ROLLER))
    # +-8 %: more than the quasi-static mode's +5 / -6 % over the paper's ride
    k = k_ref * (1.0 + rng.uniform(-0.08, 0.08, (N_STEPS + 1, N_ROLLER)))
    return k_ref, aero, e, k


def stepper_run(model: ElevatorModel, coeffs: NewmarkCoefficients, aero, e, k, varying: bool = True) -> np.ndarray:
    """States ``[q, v, a]`` (N+1, 51) of the plain stepper with ``K(k_n)`` and ``F(aero_n, k_n, e_n)``.

    ``varying=False``: ``k`` (12,) for every step, one factorization.
    """
    k = k if varying else np.broadcast_to(k, (len(aero), N_ROLLER))
    stepper = NewmarkStepper(model.M, model.C, model.K(k[0]), coeffs.dt, F0=model.load(aero[0], k[0], e[0]),
                             beta=coeffs.beta, gamma=coeffs.gamma)
    states = [np.concatenate(stepper.state[1:])]
    for n in range(1, len(aero)):
        s = stepper.step(model.load(aero[n], k[n], e[n]), K_next=model.K(k[n]) if varying else None)
        states.append(np.concatenate([s.q, s.v, s.a]))
    return np.array(states)


def transition_run(model: ElevatorModel, coeffs: NewmarkCoefficients, k_ref, aero, e, k,
                   compiled: bool = False) -> np.ndarray:
    """States (2, N+1, 51) of :func:`integrate`: row 0 at ``k_ref``, row 1 at the varying ``k``."""
    tr = NewmarkTransition(model, coeffs, k_ref)
    X0 = np.stack([tr.initial_state(aero[0], e[0], k_ref), tr.initial_state(aero[0], e[0], k[0])])
    states = np.empty((N_STEPS + 1, 2, N_STATE))

    def sink(n0, X, _e):
        states[n0:n0 + len(X)] = X

    integrate(tr, X0, aero, lambda n0, n1: np.repeat(e[n0:n1, None, :], 2, axis=1),
              c=tr.stiffness_factor(k), c_rows=slice(1, 2), sink=sink, block=700, compiled=compiled)
    return np.swapaxes(states, 0, 1)


def relative_error(got: np.ndarray, ref: np.ndarray) -> float:
    scale = np.max(np.abs(ref), axis=0)
    return float(np.max(np.abs(got - ref) / scale))


@pytest.mark.parametrize("variant, beta, gamma", [
    (ModelVariant(), 0.25, 0.5),                         # average acceleration (the runners' default)
    (ModelVariant("printed", "printed"), 0.25, 0.5),     # printed excitation gains, unsymmetric K and C
    (ModelVariant(), 0.3025, 0.6),                       # damped Newmark: beta and gamma enter every row
], ids=["average-acceleration", "printed-variant", "damped-newmark"])
@pytest.mark.parametrize("compiled", [False, pytest.param(True, marks=needs_numba)], ids=["numpy", "compiled"])
def test_transition_steps_equal_the_plain_newmark_stepper(variant, beta, gamma, compiled):
    model = ElevatorModel(DEFAULT_PARAMS, variant)
    coeffs = NewmarkCoefficients(DT, beta, gamma)
    k_ref, aero, e, k = random_inputs(seed=7)
    fixed, varying = transition_run(model, coeffs, k_ref, aero, e, k, compiled)
    assert relative_error(fixed, stepper_run(model, coeffs, aero, e, k_ref, varying=False)) < RTOL
    ref = stepper_run(model, coeffs, aero, e, k)
    assert relative_error(varying, ref) < RTOL
    # the stiffness change matters at this tolerance: stepping at k_ref is far from the varying run
    assert relative_error(fixed, ref) > 1e3 * RTOL


def test_nested_single_threaded_blas_asks_threadpoolctl_once(monkeypatch):
    threadpoolctl = pytest.importorskip("threadpoolctl")
    from components import transition

    calls = []
    real = threadpoolctl.threadpool_limits
    monkeypatch.setattr(threadpoolctl, "threadpool_limits", lambda **kw: calls.append(kw) or real(**kw))
    with transition.single_threaded_blas():
        with transition.single_threaded_blas():
            blas = [i for i in threadpoolctl.threadpool_info() if i["user_api"] == "blas"]
            assert all(i["num_threads"] == 1 for i in blas)
    assert calls == [{"limits": 1, "user_api": "blas"}]
    with pytest.raises(RuntimeError):
        with transition.single_threaded_blas():
            raise RuntimeError("a failing run")
    assert transition._BLAS_USERS == 0 and len(calls) == 2


def test_single_threaded_blas_holds_while_any_thread_is_inside():
    """Threads of runs (Engine's in-process threads, the caller holding the limit too, as its
    threaded map does): the first thread to leave must not lift the other's limit."""
    import threading

    threadpoolctl = pytest.importorskip("threadpoolctl")
    from components import transition

    def blas_threads() -> set[int]:
        return {i["num_threads"] for i in threadpoolctl.threadpool_info() if i["user_api"] == "blas"}

    before = blas_threads()
    first_in, first_out, second_in, seen = threading.Event(), threading.Event(), threading.Event(), []

    def first() -> None:
        with transition.single_threaded_blas():
            first_in.set()
            second_in.wait(10)
        first_out.set()

    def second() -> None:
        first_in.wait(10)
        with transition.single_threaded_blas():
            second_in.set()
            first_out.wait(10)
            seen.append(blas_threads())  # the first has left

    with transition.single_threaded_blas():
        threads = [threading.Thread(target=first), threading.Thread(target=second)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(20)
        assert transition._BLAS_USERS == 1
    assert seen == [{1}] or not before  # (no BLAS library loaded: nothing to limit)
    assert transition._BLAS_USERS == 0 and blas_threads() == before
