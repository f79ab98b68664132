"""Newmark-beta time stepping for ``M a + C v + K q (+ g(q)) = F``.

One stepper contract, scipy-style: a :class:`NewmarkState`, a pure kernel
(:func:`newmark_step` for linear systems, :func:`newmark_step_newton` with a
nonlinear internal force) and the :class:`NewmarkStepper` class that holds the
state, caches the factorization and calls the kernel in :meth:`~NewmarkStepper.step`.
Time lives on an integer grid, ``t = t0 + n * dt``.

The effective matrix ``K + a0 M + a1 C`` of the 17-DOF model has the block
form ``[[A, B], [B^T, D]]`` with ``D`` diagonal (rollers couple only to the
car), so :class:`BlockSolver` solves it through the 5x5 Schur complement
``A - B D^-1 B^T``; re-factoring when the contact stiffness changes is then as
cheap as a back-substitution. Any square matrix works with ``n_block=0``
(a plain dense LU).

The Newton path (:func:`newmark_step_newton`, :class:`BlockSolver` with a block,
:func:`initial_acceleration`) computes in a defined order: products summed in index
order (:func:`ordered_mv`), elimination without pivoting (:func:`lu_factor_ordered`),
no BLAS or LAPACK, whose blocked and fused kernels give machine-dependent bits.
Newmark's ``a = a0 (q_{n+1} - q_n) - ...`` turns one ulp of ``q`` into ~1e-12 of
``a``, so only the same operations in the same order keep another implementation of
the nonlinear mode (the C port ``fmus/native/ec_nonlinear.c``, the batched stepper
of :mod:`components.batched_newton`) equal to this one over a ride.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, NamedTuple

import numpy as np
import scipy.linalg as sla

#: ``internal_force(q) -> (g (n,), dg/dq (n, n))``: the nonlinear part of the restoring force.
InternalForce = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


class NewmarkState(NamedTuple):
    """Displacement ``q``, velocity ``v`` and acceleration ``a`` : ndarray (n,) at step ``n``."""

    n: int
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray


@dataclass(frozen=True)
class NewmarkCoefficients:
    """Integration constants of Newmark's method for step ``dt`` [s]."""

    dt: float
    beta: float = 0.25
    gamma: float = 0.5

    def __post_init__(self) -> None:
        if not self.dt > 0:
            raise ValueError(f"dt must be > 0, got {self.dt}")
        if not self.beta > 0:
            raise ValueError(f"beta must be > 0 (implicit Newmark), got {self.beta}")
        if not self.gamma >= 0:
            raise ValueError(f"gamma must be >= 0, got {self.gamma}")

    @property
    def a0(self) -> float:
        return 1.0 / (self.beta * self.dt**2)

    @property
    def a1(self) -> float:
        return self.gamma / (self.beta * self.dt)

    def effective(self, M: np.ndarray, C: np.ndarray, K: np.ndarray) -> np.ndarray:
        """Effective stiffness ``K + a0 M + a1 C`` : ndarray (n, n)."""
        return K + self.a0 * M + self.a1 * C

    def history(self, s: NewmarkState) -> tuple[np.ndarray, np.ndarray]:
        """Predictor terms: ``(a0 q + v/(beta dt) + (1/(2beta)-1) a, a1 q + (gamma/beta-1) v + dt(gamma/(2beta)-1) a)``."""
        b, g, dt = self.beta, self.gamma, self.dt
        hm = self.a0 * s.q + s.v / (b * dt) + (0.5 / b - 1.0) * s.a
        hc = self.a1 * s.q + (g / b - 1.0) * s.v + dt * (0.5 * g / b - 1.0) * s.a
        return hm, hc

    def update(self, s: NewmarkState, q_new: np.ndarray) -> NewmarkState:
        """Newmark's acceleration and velocity at ``n+1`` from the new displacement."""
        b, g, dt = self.beta, self.gamma, self.dt
        a_new = self.a0 * (q_new - s.q) - s.v / (b * dt) - (0.5 / b - 1.0) * s.a
        v_new = s.v + dt * ((1.0 - g) * s.a + g * a_new)
        return NewmarkState(s.n + 1, q_new, v_new, a_new)


def ordered_mv(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``A @ x`` with each row's products summed left to right.

    Parameters
    ----------
    A : ndarray (..., m, n)
        Matrix (or a stack of them; broadcast against ``x``).
    x : ndarray (..., n)
        Vector (or a stack of them).

    Returns
    -------
    ndarray (..., m)
        ``sum_j A[..., i, j] x[..., j]`` accumulated over ``j = 0, 1, ...`` (``np.add.accumulate``:
        sequential by definition).
    """
    return np.add.accumulate(A * x[..., None, :], axis=-1)[..., -1]


def lu_factor_ordered(S: list[list]) -> list[list]:
    """Gaussian elimination without pivoting, in index order (``S`` as nested lists).

    For the Newton path's matrices (diagonally dominated by ``a0 M``: no pivoting needed).
    :mod:`components.batched_newton` repeats it for a batch with vectorized row updates.

    Parameters
    ----------
    S : list of n lists of n
        Rows of the matrix (not modified).

    Returns
    -------
    list of n lists of n
        ``U`` on and above the diagonal, the multipliers of ``L`` (unit diagonal) below.
    """
    n = len(S)
    LU = [list(row) for row in S]
    columns = range(n)
    for k in columns:
        pivot = LU[k]
        pivot_k = pivot[k]
        tail = columns[k + 1:]
        for row in LU[k + 1:]:
            factor = row[k] = row[k] / pivot_k
            for j in tail:
                row[j] = row[j] - factor * pivot[j]
    return LU


def lu_solve_ordered(LU: list[list], b: list) -> list:
    """Solve with the factors of :func:`lu_factor_ordered`: forward, then back substitution.

    Each unknown's terms are subtracted in the order of column-oriented substitution
    (``k`` ascending forward, descending backward), which a batch reproduces by
    whole-column updates (:mod:`components.batched_newton`).
    """
    n = len(LU)
    y = list(b)
    for i in range(1, n):
        row, yi = LU[i], y[i]
        for k in range(i):
            yi = yi - row[k] * y[k]
        y[i] = yi
    for i in range(n - 1, -1, -1):
        row, yi = LU[i], y[i]
        for k in range(n - 1, i, -1):
            yi = yi - row[k] * y[k]
        y[i] = yi / row[i]
    return y


class BlockSolver:
    """Factorization of ``[[A, B], [B^T, D]]`` with diagonal ``D`` via the Schur complement.

    Parameters
    ----------
    K : ndarray (n, n)
        Matrix to factor; entries of ``D`` off its diagonal are ignored, so only
        pass matrices whose trailing block really is diagonal.
    n_block : int
        Size of the leading dense block ``A``; ``0`` falls back to a dense LU.

    With a block, the arithmetic is the ordered one of the module docstring:
    ``S = A - sum_k (B_ik D_k^-1) B_jk`` (:func:`ordered_mv`), factored by
    :func:`lu_factor_ordered` (plain floats: cheaper than LAPACK's wrappers at 5x5).
    """

    def __init__(self, K: np.ndarray, n_block: int = 0) -> None:
        self.n_block = n_block
        if n_block == 0:
            self._lu = sla.lu_factor(K)
            return
        nb = n_block
        self._B = K[:nb, nb:]
        self._dinv = 1.0 / K.diagonal()[nb:]
        BD = self._B * self._dinv
        self._BD = BD
        # S_ij = A_ij - sum_k B_jk BD_ik: ordered_mv(B, BD) with its product written out
        S = K[:nb, :nb] - np.add.accumulate(self._B * BD[:, None, :], axis=-1)[..., -1]
        self._schur_lu = lu_factor_ordered(S.tolist())

    def solve(self, b: np.ndarray) -> np.ndarray:
        """Solve ``K x = b`` for ``b`` : ndarray (n,)."""
        if self.n_block == 0:
            return sla.lu_solve(self._lu, b)
        nb = self.n_block
        x1 = np.array(lu_solve_ordered(self._schur_lu, (b[:nb] - ordered_mv(self._BD, b[nb:])).tolist()))
        x2 = self._dinv * (b[nb:] - ordered_mv(self._B.T, x1))
        return np.concatenate([x1, x2])


def initial_acceleration(M: np.ndarray, C: np.ndarray, K: np.ndarray, q: np.ndarray,
                         v: np.ndarray, F: np.ndarray, g: np.ndarray | None = None) -> np.ndarray:
    """Consistent initial acceleration ``a0 = M^-1 (F - C v - K q - g)`` : ndarray (n,).

    In the ordered arithmetic (module docstring; ``M`` is a mass matrix: no pivoting).
    """
    rhs = F - ordered_mv(C, v) - ordered_mv(K, q) - (0.0 if g is None else g)
    return np.array(lu_solve_ordered(lu_factor_ordered(np.asarray(M, dtype=float).tolist()), rhs.tolist()))


def newmark_step(state: NewmarkState, F_next: np.ndarray, M: np.ndarray, C: np.ndarray,
                 coeffs: NewmarkCoefficients, solve: Callable[[np.ndarray], np.ndarray]) -> NewmarkState:
    """One step of linear Newmark-beta (pure kernel).

    Parameters
    ----------
    state : NewmarkState
        State at step ``n``.
    F_next : ndarray (n,) [N, N.m]
        External load at ``t_{n+1}``.
    M, C : ndarray (n, n) [kg, N.s/m]
        Mass and damping matrices.
    coeffs : NewmarkCoefficients
        Step size and Newmark parameters.
    solve : callable
        Solves ``(K + a0 M + a1 C) x = b`` (the factorized effective stiffness at ``t_{n+1}``).

    Returns
    -------
    NewmarkState
        State at step ``n + 1``.
    """
    hm, hc = coeffs.history(state)
    q_new = solve(F_next + M @ hm + C @ hc)
    return coeffs.update(state, q_new)


def newmark_step_newton(state: NewmarkState, F_next: np.ndarray, M: np.ndarray, C: np.ndarray,
                        K: np.ndarray, internal_force: InternalForce, coeffs: NewmarkCoefficients,
                        factor: Callable[[np.ndarray], BlockSolver], tol: float = 1e-10,
                        max_iter: int = 30) -> tuple[NewmarkState, int]:
    """One Newmark step of ``M a + C v + K q + g(q) = F`` with Newton iterations (pure kernel).

    Parameters
    ----------
    state : NewmarkState
        State at step ``n``.
    F_next : ndarray (n,)
        External load at ``t_{n+1}``.
    M, C, K : ndarray (n, n)
        Mass, damping and linear stiffness.
    internal_force : callable
        ``q -> (g, dg/dq)`` for the state at ``t_{n+1}``.
    coeffs : NewmarkCoefficients
        Step size and Newmark parameters.
    factor : callable
        Turns the Newton matrix into an object with ``solve(b)``.
    tol : float [m]
        Convergence threshold on the max-norm of the displacement correction.
    max_iter : int
        Iteration cap; exceeding it raises ``RuntimeError``.

    Returns
    -------
    (NewmarkState, int)
        State at step ``n + 1`` and the number of Newton iterations.
    """
    hm, hc = coeffs.history(state)
    rhs = F_next + ordered_mv(M, hm) + ordered_mv(C, hc)
    K_eff = coeffs.effective(M, C, K)
    q = state.q + coeffs.dt * state.v + 0.5 * coeffs.dt**2 * state.a
    for it in range(1, max_iter + 1):
        g, dg = internal_force(q)
        dq = factor(K_eff + dg).solve(rhs - ordered_mv(K_eff, q) - g)
        q = q + dq
        if np.abs(dq).max() <= tol:
            return coeffs.update(state, q), it
    raise RuntimeError(f"Newmark Newton iteration did not converge in {max_iter} iterations "
                       f"at step {state.n + 1} (last correction {np.max(np.abs(dq)):.3e})")


class NewmarkStepper:
    """Newmark-beta integrator holding a state on the grid ``t = t0 + n dt``.

    Parameters
    ----------
    M, C, K : ndarray (n, n)
        Mass, damping and (initial) stiffness matrices.
    dt : float [s]
        Step size.
    q0, v0 : ndarray (n,), optional
        Initial displacement and velocity (default: 0). Keyword-only, like all that follow.
    F0 : ndarray (n,), optional
        Load at ``t0`` (gives the consistent initial acceleration; default: 0).
    beta, gamma : float
        Newmark parameters (average acceleration by default: unconditionally stable, 2nd order).
    t0 : float [s]
        Start time.
    n_block : int
        Size of the dense leading block for :class:`BlockSolver` (0: dense LU).
    internal_force : callable, optional
        Nonlinear restoring force ``q -> (g, dg/dq)``; enables Newton iterations.
    """

    def __init__(self, M: np.ndarray, C: np.ndarray, K: np.ndarray, dt: float, *,
                 q0: np.ndarray | None = None, v0: np.ndarray | None = None, F0: np.ndarray | None = None,
                 beta: float = 0.25, gamma: float = 0.5, t0: float = 0.0, n_block: int = 0,
                 internal_force: InternalForce | None = None) -> None:
        self.M, self.C = np.asarray(M, float), np.asarray(C, float)
        self.coeffs = NewmarkCoefficients(dt, beta, gamma)
        self.t0 = float(t0)
        self.n_block = n_block
        self.internal_force = internal_force
        self.newton_iterations = 0
        self.set_stiffness(K)
        n = self.M.shape[0]
        q0 = np.zeros(n) if q0 is None else np.array(q0, float)
        v0 = np.zeros(n) if v0 is None else np.array(v0, float)
        F0 = np.zeros(n) if F0 is None else np.asarray(F0, float)
        g0 = None if internal_force is None else internal_force(q0)[0]
        self.state = NewmarkState(0, q0, v0, initial_acceleration(self.M, self.C, self.K, q0, v0, F0, g0))

    def set_stiffness(self, K: np.ndarray) -> None:
        """Use the stiffness ``K`` (n, n) from the next step on (re-factors the effective matrix)."""
        K = np.asarray(K, dtype=float)
        if K.shape != self.M.shape:
            raise ValueError(f"K must have shape {self.M.shape}, got {K.shape}")
        self.K = K
        if self.internal_force is None:
            self._solver = BlockSolver(self.coeffs.effective(self.M, self.C, K), self.n_block)

    @property
    def n(self) -> int:
        """Step index."""
        return self.state.n

    @property
    def t(self) -> float:
        """Time ``t0 + n dt`` [s]."""
        return self.t0 + self.state.n * self.coeffs.dt

    def step(self, F_next: np.ndarray, K_next: np.ndarray | None = None) -> NewmarkState:
        """Advance one step with the load ``F_next`` (n,) at ``t + dt``.

        ``K_next`` (n, n), if given, is the stiffness at ``t + dt`` (re-factored);
        otherwise the cached factorization is reused.
        """
        if K_next is not None:
            self.set_stiffness(K_next)
        if self.internal_force is None:
            self.state = newmark_step(self.state, F_next, self.M, self.C, self.coeffs, self._solver.solve)
        else:
            self.state, its = newmark_step_newton(
                self.state, F_next, self.M, self.C, self.K, self.internal_force, self.coeffs,
                lambda A: BlockSolver(A, self.n_block))
            self.newton_iterations += its
        return self.state
