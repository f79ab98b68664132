"""Newmark-beta of the linear 17-DOF model in transition-matrix form (the fast path).

For a fixed contact stiffness ``k_ref`` a Newmark step is a linear map of the
state ``X = [q, v, a]`` (51,) and the inputs ``u = [aero (5), e (12)]`` at the
end of the step::

    X_{n+1} = T0 @ [X_n; u_{n+1}]                      T0 : (51, 68)

one matrix-vector product per step instead of a factorization, a solve and a
dozen vector updates. Time-varying contact stiffness ``k = k_ref + D``
(quasi-static mode) only changes the roller diagonal of the effective matrix and
the excitation load; both act as an extra roller force ``y = D (E e - q_r)``
(``E`` the excitation gain of :meth:`ElevatorModel.load`, ``q_r`` the new roller
displacements), so::

    X_{n+1} = X0 + Y @ y,   (I + D H) y = D (E e - q_r0)

with ``X0 = T0 @ [X_n; u]``, ``q_r0`` its roller part, ``Y`` (51, 12) the
response to a unit roller force and ``H = P Y_q`` (12, 12). ``H`` is diagonal
up to a tiny coupling through the car (``|H_off| / h ~ 1e-5`` at 1 ms), so the
roller-diagonal part is solved exactly and the coupling by a few fixed-point
sweeps whose number follows from the contraction factor (to round-off).

:func:`integrate` steps a batch of runs (states ``(B, 51)``): the monolithic
runner (``B = 1``) and the ensemble runners share it, in the compiled loop of
:mod:`components.transition_kernel` (a run's bits do not depend on its batch; NumPy without
numba); :class:`components.dynamics.ElevatorDynamics`
(the FMU's path) steps the same matrices for one run on one buffer (``T0d`` with its
rows swapped).
"""

from __future__ import annotations

import importlib.util
import threading
from contextlib import contextmanager
from typing import Callable, Iterator

import numpy as np

from components.model import N_CAR, N_DOF, N_ROLLER, ElevatorModel
from components.newmark import NewmarkCoefficients

N_STATE = 3 * N_DOF
N_INPUT = 5 + N_ROLLER
#: relative error target of the roller-coupling correction (itself a few % of the state, so
#: ~1e-14 of it: the transition form's own round-off against the monolithic run)
_SWEEP_TOL = 1e-12
_MAX_SWEEPS = 60
#: whether numba is installed: :mod:`components.transition_kernel` is imported (and numba with it)
#: only when :func:`integrate` first steps in it, never by an FMU's single-run path
COMPILED = importlib.util.find_spec("numba") is not None
#: rho**2 up to which s = 1, 2, ... sweeps reach _SWEEP_TOL (rho**(s + 1) <= _SWEEP_TOL)
_SWEEP_RHO2 = tuple(_SWEEP_TOL ** (2.0 / (s + 1)) for s in range(1, _MAX_SWEEPS))

_Q = slice(0, N_DOF)
_V = slice(N_DOF, 2 * N_DOF)
_A = slice(2 * N_DOF, 3 * N_DOF)
_QR = slice(N_CAR, N_DOF)


def ordered_solve(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``A^-1 B`` by Gaussian elimination with partial pivoting, in a defined order.

    LAPACK's blocked kernels give machine-dependent bits; here every entry sees the same
    operations in the same order on any machine, as ``ec_solve`` of ``fmus/native/ec_linalg.c``
    repeats them: the pivot is the first largest ``|A_ik|``; eliminating column ``k`` turns
    each entry below row ``k`` into ``x - l_ik y`` with ``l_ik = A_ik / A_kk``; back substitution
    subtracts ``A_ij X_j`` for ``j`` descending, then divides by ``A_ii``. Whole-block updates
    (a few NumPy calls per column, on ``[A | B]``) keep it fast: ~0.15 ms for the 17 x 148 system.

    Parameters
    ----------
    A : ndarray (n, n)
        Nonsingular matrix.
    B : ndarray (n, m)
        Right-hand sides.

    Returns
    -------
    ndarray (n, m)
    """
    n = len(A)
    M = np.hstack([A, B]).astype(float)  # [A | B]: one update per column eliminates in both
    for k in range(n):
        p = k + int(np.argmax(np.abs(M[k:, k])))
        if M[p, k] == 0.0:
            raise np.linalg.LinAlgError("Singular matrix")
        if p != k:
            M[[k, p]] = M[[p, k]]
        l = M[k + 1:, k] / M[k, k]
        M[k + 1:, k + 1:] -= l[:, None] * M[k, k + 1:]
    X = M[:, n:]
    for j in range(n - 1, -1, -1):
        X[j] /= M[j, j]
        X[:j] -= M[:j, j, None] * X[j]
    return X


def load_maps(model: ElevatorModel, k: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Linear maps of :meth:`ElevatorModel.load` probed column by column.

    Returns
    -------
    B_aero : ndarray (17, 5)
        Load per unit aero input.
    B_e : ndarray (17, 12)
        Load per unit excitation at stiffness ``k`` (12,) [N/m].
    gain : ndarray (12,)
        Roller load per unit ``k e``: ``F_r = gain * k * e`` (+1 for every roller by default).
    """
    z5, z12 = np.zeros(5), np.zeros(N_ROLLER)
    B_aero = np.column_stack([model.load(np.eye(5)[j], z12, z12) for j in range(5)])
    B_e = np.column_stack([model.load(z5, k, np.eye(N_ROLLER)[j]) for j in range(N_ROLLER)])
    gain = model.load(z5, np.ones(N_ROLLER), np.ones(N_ROLLER))[N_CAR:]
    return B_aero, B_e, gain


class NewmarkTransition:
    """Transition matrices of the linear Newmark step around the stiffness ``k_ref``.

    Parameters
    ----------
    model : ElevatorModel
        Mass, damping and suspension stiffness, and the load map.
    coeffs : NewmarkCoefficients
        Step and Newmark parameters.
    k_ref : ndarray (12,) [N/m]
        Contact stiffness of ``T0`` (the fixed mode's).

    Attributes
    ----------
    T0 : ndarray (51, 68)
        ``X_{n+1} = T0 @ [X_n; u_{n+1}]`` at ``k_ref``.
    Y : ndarray (51, 12)
        Response of ``X_{n+1}`` to a unit extra roller force [per N].
    h, H_off : ndarray (12,), (12, 12)
        Diagonal and off-diagonal part of ``H`` (roller displacement per roller force) [m/N].
    gain : ndarray (12,)
        Excitation gain of the load.
    """

    def __init__(self, model: ElevatorModel, coeffs: NewmarkCoefficients, k_ref: np.ndarray) -> None:
        self.model, self.coeffs = model, coeffs
        self.k_ref = np.array(k_ref, dtype=float)
        M, C = model.M, model.C
        b, g, dt = coeffs.beta, coeffs.gamma, coeffs.dt
        a0, a1 = coeffs.a0, coeffs.a1
        K = model.K(self.k_ref)
        K_eff = coeffs.effective(M, C, K)
        B_aero, B_e, self.gain = load_maps(model, self.k_ref)
        self.B_aero = B_aero
        # rhs = W @ [q, v, a, aero, e]: the history terms of NewmarkCoefficients.history
        W = np.hstack([a0 * M + a1 * C, M / (b * dt) + (g / b - 1.0) * C,
                       (0.5 / b - 1.0) * M + dt * (0.5 * g / b - 1.0) * C, B_aero, B_e])
        # The accelerations of NewmarkCoefficients.update, a0 (Tq - I_q) - I_v / (b dt) - (0.5/b - 1) I_a,
        # with the identities taken into the solve (K_eff^-1 (a0 W - K_eff [I_q, I_v / (b dt), (0.5/b - 1) I_a])):
        # no cancellation of a0 Tq against a0 I_q (which cost ~1e-11 of an acceleration's peak and made
        # the rows depend on the solver's last bits)
        Wa = np.hstack([-a0 * K, -a0 * C - K / (b * dt), (g - 1.0) / (b * dt) * C - (0.5 / b - 1.0) * K,
                        a0 * B_aero, a0 * B_e])
        rhs_maps = np.hstack([W, np.eye(N_DOF)[:, N_CAR:], Wa])  # then 12 columns: extra roller force
        sol = ordered_solve(K_eff, rhs_maps)
        n_xu = N_STATE + N_INPUT
        Tq, Yq, Ta = sol[:, :n_xu], sol[:, n_xu:n_xu + N_ROLLER], sol[:, n_xu + N_ROLLER:]
        sel = np.eye(N_STATE, n_xu)
        Tv = sel[_V] + dt * (1.0 - g) * sel[_A] + dt * g * Ta
        self.T0 = np.ascontiguousarray(np.vstack([Tq, Tv, Ta]))
        self.Y = np.ascontiguousarray(np.vstack([Yq, dt * g * a0 * Yq, a0 * Yq]))
        H = Yq[N_CAR:]
        self.h = np.diag(H).copy()
        self.H_off = H - np.diag(self.h)
        self._H_off_norm = float(np.max(np.sum(np.abs(self.H_off), axis=1)))
        # transposed copies for row-major batches: X (B, 51) = xu (B, 68) @ T0t
        self.T0t = np.ascontiguousarray(self.T0.T)
        self.Yt = np.ascontiguousarray(self.Y.T)
        self.H_off_t = np.ascontiguousarray(self.H_off.T)
        # [X0, d] = xu @ T0d_t with d = gain * e - q_r0, the driver of the stiffness correction
        D = np.zeros((N_ROLLER, N_STATE + N_INPUT))
        D[:, N_STATE + 5:] = np.diag(self.gain)
        self.T0d = np.vstack([self.T0, D - self.T0[_QR]])
        self.T0d_t = np.ascontiguousarray(self.T0d.T)
        # the compiled step's: displacement rows of T0 and of Y, and NewmarkCoefficients.update's scalars
        self.Tq_t = np.ascontiguousarray(Tq.T)
        self.Yq_t = np.ascontiguousarray(Yq.T)
        self.newmark = np.array([a0, b * dt, 0.5 / b - 1.0, g, dt])

    # -- stiffness changes ---------------------------------------------------------
    def stiffness_factor(self, k: np.ndarray) -> np.ndarray:
        """``c = D / (1 + D h)`` (..., 12) for stiffness ``k`` (..., 12) [N/m], ``D = k - k_ref``."""
        D = np.asarray(k, dtype=float) - self.k_ref
        return D / (D * self.h + 1.0)

    def correction_matrices(self, c: np.ndarray, n_sweeps: int) -> np.ndarray:
        """``W`` (..., 12, 12) with ``y = W @ d`` the roller correction of :meth:`step` (``d = gain e - q_r0``)."""
        cd = c[..., :, None] * np.eye(N_ROLLER)
        W = cd
        for _ in range(n_sweeps):
            W = cd - c[..., :, None] * (self.H_off @ W)
        return W

    def sweeps(self, c: np.ndarray) -> int:
        """Fixed-point sweeps for the roller coupling to reach round-off for factors ``c``."""
        return self.sweeps_for_norm2(float(c.dot(c)))

    def sweeps_for_norm2(self, cc: float) -> int:
        """:meth:`sweeps` from ``cc = c @ c`` (the one-run step's path: no array call)."""
        rho2 = cc * self._H_off_norm**2  # rho = |c|_2 |H_off|_inf >= max |c| |H_off|_inf
        if rho2 == 0.0:
            return 0
        if rho2 >= 0.25:
            raise ValueError(f"contact stiffness change too large for the transition form (rho={rho2**0.5:.3g})")
        # the error of the correction after s sweeps is rho**(s + 1) of it
        for s, bound in enumerate(_SWEEP_RHO2, start=1):
            if rho2 <= bound:
                return s
        return _MAX_SWEEPS

    def norm2_for_sweeps(self, sweeps: int) -> float:
        """Largest ``c @ c`` for which :meth:`sweeps` gives at most ``sweeps`` (>= 1)."""
        return _SWEEP_RHO2[sweeps - 1] / self._H_off_norm**2

    def initial_state(self, aero: np.ndarray, e: np.ndarray, k: np.ndarray) -> np.ndarray:
        """Rest state ``[q=0, v=0, a]`` (..., 51) with ``a = M^-1 F`` for aero (..., 5), e (..., 12)."""
        aero, e = np.asarray(aero, float), np.asarray(e, float)
        shape = np.broadcast_shapes(aero.shape[:-1], e.shape[:-1], np.shape(k)[:-1])
        X = np.zeros(shape + (N_STATE,))
        F = np.broadcast_to(aero @ self.B_aero.T, shape + (N_DOF,)).copy()
        F[..., N_CAR:] += self.gain * k * e
        X[..., _A] = F / np.diag(self.model.M)
        return X


#: single_threaded_blas uses now active in this process (any thread), and the limit they share
_BLAS_USERS = 0
_BLAS_LIMITER = None
_BLAS_LOCK = threading.Lock()


@contextmanager
def single_threaded_blas() -> Iterator[None]:
    """Limit BLAS to one thread (with threadpoolctl, when installed).

    The matrix products of the stepping are small (at most ~512 x 68 x 63): threads
    gain little on them and, on a loaded machine, spin-wait: OpenBLAS with 2 threads
    ran the ensemble 8x slower than with 1 on our shared 2-core machine. Parallelism
    across cores belongs to processes or to threads of runs (one ensemble chunk each).

    The limit is process-wide: the first use asks threadpoolctl (~5 ms: it scans the process's
    loaded libraries) and the last one to end, in whatever thread, lifts it; uses nested in it or
    overlapping it on other threads cost nothing, so a runner may limit every parameter set it runs.
    """
    global _BLAS_USERS, _BLAS_LIMITER
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # optional: the FMUs bundle components/ and need only numpy and scipy
        yield
        return
    with _BLAS_LOCK:
        if _BLAS_USERS == 0:
            _BLAS_LIMITER = threadpool_limits(limits=1, user_api="blas")
        _BLAS_USERS += 1
    try:
        yield
    finally:
        with _BLAS_LOCK:
            _BLAS_USERS -= 1
            if _BLAS_USERS == 0:
                limiter, _BLAS_LIMITER = _BLAS_LIMITER, None
                limiter.restore_original_limits()


def integrate(tr: NewmarkTransition, X0: np.ndarray, aero: np.ndarray,
              excitation: Callable[[int, int], np.ndarray], c: np.ndarray | None = None,
              c_rows: slice = slice(None), sink: Callable[[int, np.ndarray, np.ndarray], None] | None = None,
              block: int = 2048, compiled: bool | None = None) -> np.ndarray:
    """Step a batch of runs through the grid, in blocks of steps.

    Parameters
    ----------
    tr : NewmarkTransition
        The step.
    X0 : ndarray (B, 51)
        States at step 0.
    aero : ndarray (N+1, 5)
        Aero loads at every step, shared by the batch.
    excitation : callable
        ``excitation(n0, n1) -> ndarray (n1 - n0, B, 12)``: rail inputs of steps ``n0 .. n1-1``.
    c : ndarray (N+1, 12), optional
        Stiffness factors (:meth:`NewmarkTransition.stiffness_factor`) of every step for
        the rows ``c_rows`` (quasi-static runs, the last rows of the batch); the rows
        before them step at ``k_ref``.
    sink : callable, optional
        ``sink(n0, X (nb, B, 51), e (nb, B, 12))`` receives the states and excitations of steps
        ``n0 .. n0+nb-1`` (step 0 first, in its own call).
    block : int
        Steps per block (bounds the memory: ``block * B * 68`` floats).
    compiled : bool, optional
        Step in the compiled loop of :mod:`components.transition_kernel` (default when numba
        is available) or in NumPy (one ``T0`` product per step for the whole batch). They
        agree to round-off (~4e-11 of an acceleration's peak over the paper ride: the compiled
        step takes the accelerations from Newmark's update, whose cancellation that is, the NumPy
        one from premultiplied rows, within 2e-13 of a long-double run); the compiled one gives
        each run the same bits whatever its batch and block.

    Returns
    -------
    ndarray (B, 51)
        States at step N.
    """
    n_total = aero.shape[0] - 1
    B = X0.shape[0]
    sweeps = 0 if c is None else tr.sweeps(c[np.argmax(np.einsum("ij,ij->i", c, c))])  # the largest change
    X = np.array(X0, dtype=float)
    if sink is not None:
        sink(0, X[None], excitation(0, 1))
    if compiled is None:
        compiled = COMPILED
    if compiled:
        return _integrate_compiled(tr, X, aero, excitation, c, c_rows, sweeps, sink, block)
    buf = np.empty((block + 1, B, N_STATE + N_INPUT))
    T0t, T0d_t, Yt = tr.T0t, tr.T0d_t, tr.Yt
    for n0 in range(1, n_total + 1, block):
        n1 = min(n0 + block, n_total + 1)
        nb = n1 - n0
        e = excitation(n0, n1)
        buf[:nb, :, N_STATE:N_STATE + 5] = aero[n0:n1, None, :]
        buf[:nb, :, N_STATE + 5:] = e
        buf[0, :, :N_STATE] = X
        if c is None:
            for i in range(nb):
                buf[i + 1, :, :N_STATE] = buf[i] @ T0t
        else:
            Wt = np.swapaxes(tr.correction_matrices(c[n0:n1], sweeps), -1, -2).copy()
            fixed_rows = slice(0, c_rows.indices(B)[0])  # the rows before c_rows step at k_ref
            has_fixed = c_rows.indices(B)[0] > 0
            for i in range(nb):
                if has_fixed:
                    buf[i + 1, fixed_rows, :N_STATE] = buf[i, fixed_rows] @ T0t
                Xd = buf[i, c_rows] @ T0d_t
                X = Xd[:, :N_STATE]
                X += (Xd[:, N_STATE:] @ Wt[i]) @ Yt
                buf[i + 1, c_rows, :N_STATE] = X
        X = buf[nb, :, :N_STATE].copy()
        if sink is not None:
            sink(n0, buf[1:nb + 1, :, :N_STATE], e)
    return X


def _integrate_compiled(tr: NewmarkTransition, X: np.ndarray, aero: np.ndarray,
                        excitation: Callable[[int, int], np.ndarray], c: np.ndarray | None, c_rows: slice,
                        sweeps: int, sink: Callable[[int, np.ndarray, np.ndarray], None] | None,
                        block: int) -> np.ndarray:
    """:func:`integrate`'s loop in :func:`components.transition_kernel.step_block` (``X`` (B, 51) after step 0)."""
    from components import transition_kernel

    n_total, B = aero.shape[0] - 1, X.shape[0]
    n_fixed = B if c is None else c_rows.indices(B)[0]
    if c is not None and c_rows.indices(B)[1] != B:
        raise ValueError("c_rows: the quasi-static rows must be the last rows of the batch")
    no_c = np.zeros((1, N_ROLLER))
    out = np.empty((min(block, n_total), B, N_STATE))
    for n0 in range(1, n_total + 1, block):
        n1 = min(n0 + block, n_total + 1)
        e = np.ascontiguousarray(excitation(n0, n1), dtype=float)
        cb = no_c if c is None else np.ascontiguousarray(c[n0:n1])
        transition_kernel.step_block(tr.Tq_t, tr.Yq_t, tr.H_off_t, tr.gain, tr.newmark, X,
                                     np.ascontiguousarray(aero[n0:n1]), e, cb, n_fixed, sweeps, out[:n1 - n0])
        if sink is not None:
            sink(n0, out[:n1 - n0], e)
    return X
