"""Batched Newmark-Newton: many runs of the nonlinear contact model stepped at once.

The nonlinear stiffness mode solves ``M a + C v + K_s q + g(q) = F`` with Newton
iterations per step (:func:`components.newmark.newmark_step_newton`). ``g`` acts
on the roller DOFs only and roller ``i``'s force depends only on its own
displacement, so the Newton matrix ``K_eff + diag(0, k_t)`` keeps the block form
``[[A, B], [L, D + diag(k_t)]]`` of :class:`~components.newmark.BlockSolver`
and condenses to a 5x5 Schur complement per run. Here the state is a batch
``(B, 17)`` and one step is, per Newton iteration, a handful of array operations
and one batched ``np.linalg.solve`` of ``(B, 5, 5)`` systems.

It reproduces the single-run stepper run by run: the same predictor
``q + dt v + dt^2/2 a`` as initial guess, the same full Newton update, the same
stopping rule (``max |dq| <= tol`` after the update, per run) and cap. A run that
has converged is frozen while the others iterate (a convergence mask), so every
run takes exactly the iterations it takes alone.

Two arithmetics (``exact``):

``True`` (default)
    Bit-identical to the single run: the ordered arithmetic of :mod:`components.newmark`
    (products summed in index order, :func:`~components.newmark.ordered_mv`; the Schur
    complement eliminated as :class:`~components.newmark.BlockSolver` does, entry by
    entry over the batch) and the contact law in the Lambert-W closed form
    (:meth:`HertzLineContact.force_and_tangent`).
    Anything less cannot promise 1e-12: Newmark's ``a = a0 (q_{n+1} - q_n) - ...``
    turns a one-ulp difference in ``q`` into ~1e-12 of ``a`` (``a0 |q| / |a| ~ 1e4``),
    and the secant ``k_c`` near lift-off is ill-conditioned.
``False``
    Whole-batch matrix products, one batched ``solve``, and the contact law inverted
    by :func:`hertz_force` (Halley's iteration on the explicit ``delta(F)``,
    warm-started from the run's previous evaluation): equal to round-off per step,
    ~2x faster from a few hundred runs per batch.

Pieces, scipy-style: the pure kernel :func:`newmark_step_newton_batch`, the
stepper :class:`BatchedNewmarkStepper` (state and ``step()``), the contact force
:class:`BatchedContactForce` and :class:`BatchedNonlinearDynamics`, the batched
twin of :class:`~components.dynamics.ElevatorDynamics` in nonlinear mode that
the ensemble runner steps.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from scipy.special import lambertw

from components.contact import HertzLineContact
from components.dynamics import ElevatorDynamics
from components.model import N_CAR, N_DOF, N_ROLLER
from components.newmark import NewmarkCoefficients, NewmarkState, lu_factor_ordered

#: ``restoring(q_d (b, m), rows (b,)) -> (g (b, m), k_t (b, m))``: the nonlinear force on the
#: diagonal-block DOFs of runs ``rows`` and its (diagonal) tangent.
BatchRestoring = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]

#: relative force correction [1] after which the Halley iteration of :func:`hertz_force` stops:
#: its error is then below ~correction**3, under round-off
_FORCE_RTOL = 1e-6
_FORCE_MAX_ITER = 6


def hertz_force(law: HertzLineContact, delta: np.ndarray, guess: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
    """Contact force ``F(delta)`` [N] and tangent ``dF/d delta`` [N/m]; both 0 where ``delta <= 0``.

    :meth:`HertzLineContact.force_and_tangent` to round-off. Halley's iteration on
    ``phi(F) = F/A (1 + ln(c/F)) = delta`` (``phi' = ln(c/F)/A``, ``phi'' = -1/(A F)``)
    from ``guess``; entries without a guess in ``(0, c)``, or whose iteration does not
    settle in a few steps, take the Lambert-W closed form.

    Parameters
    ----------
    law : HertzLineContact
        The contact law.
    delta : ndarray (b, m) [m]
        Compressions.
    guess : ndarray (b, m) [N], optional
        Starting forces (e.g. a tangent extrapolation of the last evaluation); none: the closed form.

    Returns
    -------
    F, k_t : ndarray (b, m) [N], [N/m]
    """
    A, c = law._A, law.force_limit
    if guess is None:
        return law.force_and_tangent(delta)
    if np.any(delta * A > c):
        raise ValueError("force_from_deflection: deflection beyond the validity of the Hertz line law")
    touching = delta > 0.0
    valid = touching & (guess > 0.0) & (guess < c)
    log_c, inv_A = float(np.log(c)), 1.0 / A
    # entries without a valid guess iterate on a dummy problem solved by F = 1 N
    F = np.where(valid, guess, 1.0)
    target = np.where(valid, delta, inv_A * (1.0 + log_c))
    with np.errstate(invalid="ignore", divide="ignore"):
        for _ in range(_FORCE_MAX_ITER):
            L = log_c - np.log(F)
            r = F * inv_A * (1.0 + L) - target
            # Halley: dF = -2 r phi' / (2 phi'^2 - r phi''), times A^2
            dF = (-2.0 * A) * r * L / (2.0 * L * L + r * A / F)
            F = F + dF
            small = np.abs(dF) <= _FORCE_RTOL * F
            if small.all():
                break
        good = valid & small & (F > 0.0) & (F < c)
        k_t = A / (log_c - np.log(F))
    cold = touching & ~good
    if cold.any():
        F[cold], k_t[cold] = law.force_and_tangent(delta[cold])
    off = ~touching
    F[off], k_t[off] = 0.0, 0.0
    return F, k_t


def _closed_form(law: HertzLineContact, delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:meth:`HertzLineContact.force_and_tangent` (the same operations on every entry, so the
    same bits) without its masked gathers: ``lambertw`` runs on the whole array and lifted-off
    entries are zeroed afterwards."""
    A, c = law._A, law.force_limit
    y = delta * A / c
    if (y > 1.0).any():
        raise ValueError("force_from_deflection: deflection beyond the validity of the Hertz line law")
    with np.errstate(all="ignore"):  # W_{-1} of the lifted-off entries' arguments (>= 0) is discarded
        w = lambertw(-y / np.e, k=-1).real
        touching = y > 0
        F = np.where(touching, c * (-y / w), 0.0)  # HertzLineContact.force_and_tangent's c exp(1 + w)
        k_t = np.where(touching, A / -(1.0 + w), 0.0)
    return F, k_t


def _ordered_products(A: np.ndarray, X: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """``A * X`` broadcast to ``shape`` in a new C-ordered array (the layout :func:`_ordered_sum_first` needs)."""
    return np.multiply(A, X, out=np.empty(shape))


def _ordered_sum_first(P: np.ndarray) -> np.ndarray:
    """``P[0] + P[1] + ...`` left to right over the first axis of the C-ordered ``P`` (n, ...).

    NumPy reduces the outer axis of a C-ordered array one row after the other (its pairwise
    summation is for the inner axis only): one call for what ``P.shape[0] - 1`` additions do.
    The batch's bit-identity to the single run (``np.add.accumulate``) is tested.
    """
    if not P.flags.c_contiguous:
        raise ValueError("_ordered_sum_first needs a C-ordered array")
    return np.add.reduce(P, axis=0)


def _ordered_mv_rows(A: np.ndarray, X: np.ndarray) -> np.ndarray:
    """:func:`~components.newmark.ordered_mv` run by run: ``A`` (m, n) or (b, m, n), ``X`` (b, n) -> (b, m).

    The same sums in the same order as one run's, with the batch innermost (long rows
    for NumPy's loops; ``np.add.accumulate`` over a short last axis is slow for big batches).
    """
    A_t = A.T[:, :, None] if A.ndim == 2 else A.transpose(2, 1, 0)
    return _ordered_sum_first(_ordered_products(A_t, X.T[:, None, :], A_t.shape[:2] + X.shape[:1])).T


def _solve_rows(S: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``S x = t`` for a batch, ``S`` (n, n, b) and ``t`` (n, b): the bits of the single run's
    :func:`~components.newmark.lu_factor_ordered` and :func:`~components.newmark.lu_solve_ordered`.

    The right-hand side rides along the elimination as an extra column (its forward substitution
    is then the same operations in the same order); the row updates are vectorized.
    """
    n = len(S)
    aug = np.empty((n, n + 1) + S.shape[2:])
    aug[:, :n], aug[:, n] = S, t
    for k in range(n - 1):
        factor = aug[k + 1:, k] / aug[k, k]
        aug[k + 1:, k + 1:] -= factor[:, None] * aug[k, None, k + 1:]
    return _back_substitute(aug[:, :n], aug[:, n])


def _lu_solve_rows(LU: np.ndarray, b: np.ndarray) -> np.ndarray:
    """:func:`~components.newmark.lu_solve_ordered` for a batch: ``LU`` (n, n) shared, ``b`` (n, b)."""
    y = np.array(b, dtype=float)
    LU = LU[:, :, None]
    for k in range(len(LU) - 1):
        y[k + 1:] -= LU[k + 1:, k] * y[k]
    return _back_substitute(LU, y)


def _back_substitute(U: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The back substitution of :func:`~components.newmark.lu_solve_ordered`, column by column
    (``k`` descending), on the batch ``U`` (n, n, b), ``y`` (n, b) (overwritten)."""
    for k in range(len(U) - 1, -1, -1):
        y[k] = y[k] / U[k, k]
        y[:k] -= U[:k, k] * y[k]
    return y


class CondensedTangent:
    """Newton matrices ``K_eff + diag(0, k_t)`` of a batch, solved through the Schur complement.

    Parameters
    ----------
    K_eff : ndarray (n, n)
        Effective stiffness ``K + a0 M + a1 C``; its trailing ``n - n_block`` block must be diagonal.
    n_block : int
        Size of the leading dense block (the car DOFs).
    exact : bool
        ``True``: the arithmetic of :class:`~components.newmark.BlockSolver`, run by run
        (its products and explicit Schur inverse: bit-identical results). ``False``: whole-batch
        matrix products and one batched ``solve`` (faster; equal to round-off).
    """

    def __init__(self, K_eff: np.ndarray, n_block: int, exact: bool = True) -> None:
        K_eff = np.array(K_eff, dtype=float)
        nb = n_block
        D = K_eff[nb:, nb:]
        if np.any(D - np.diag(np.diag(D)) != 0.0):
            raise ValueError("CondensedTangent: the trailing block of K_eff must be diagonal")
        self.n_block, self.exact = nb, bool(exact)
        self.K_eff = K_eff
        self.K_eff_t = np.ascontiguousarray(K_eff.T)
        self.A = K_eff[:nb, :nb]
        self.B = K_eff[:nb, nb:]        # (nb, m), as BlockSolver slices it
        self.d = np.diag(D).copy()
        # BlockSolver's lower block is B^T (K_eff symmetric in it: the model's C and K_s are)
        if np.any(K_eff[nb:, :nb] != self.B.T):
            raise ValueError("CondensedTangent: K_eff must be symmetric between the blocks")
        self._Bt_c = np.ascontiguousarray(self.B.T)
        # fast path: S = A - sum_i dinv_i B[:, i] B[:, i]^T as one product with the outer products
        self._BB = np.einsum("ai,bi->iab", self.B, self.B).reshape(len(self.d), nb * nb)

    def residual(self, rhs: np.ndarray, q: np.ndarray) -> np.ndarray:
        """``rhs - K_eff q`` (b, n) for rows ``q`` (b, n)."""
        return rhs - (_ordered_mv_rows(self.K_eff, q) if self.exact else q @ self.K_eff_t)

    def solve(self, k_t: np.ndarray, r: np.ndarray) -> np.ndarray:
        """Solve ``(K_eff + diag(0, k_t)) x = r`` for every run.

        Parameters
        ----------
        k_t : ndarray (b, m)
            Diagonal additions to the trailing block.
        r : ndarray (b, n)
            Right-hand sides.

        Returns
        -------
        ndarray (b, n)
        """
        nb = self.n_block
        dinv = 1.0 / (self.d + k_t)
        r1, r2 = r[:, :nb], r[:, nb:]
        if self.exact:  # BlockSolver.__init__ and .solve, term by term (the entries: arrays over the batch)
            BD = self.B * dinv[:, None, :]
            # S_ij = A_ij - sum_k B_jk BD_ik, the batch innermost: (m, nb, nb, b) summed over k
            m, b = dinv.shape[1], dinv.shape[0]
            BB = _ordered_sum_first(_ordered_products(self.B.T[:, None, :, None], BD.transpose(2, 1, 0)[:, :, None, :],
                                                      (m, nb, nb, b)))
            x1 = _solve_rows(self.A[:, :, None] - BB, (r1 - _ordered_mv_rows(BD, r2)).T).T
            x2 = dinv * (r2 - _ordered_mv_rows(self.B.T, x1))
        else:
            S = self.A - (dinv @ self._BB).reshape(-1, nb, nb)
            x1 = np.linalg.solve(S, (r1 - (r2 * dinv) @ self._Bt_c)[..., None])[..., 0]
            x2 = dinv * (r2 - x1 @ self.B)
        return np.concatenate([x1, x2], axis=1)


def newmark_step_newton_batch(state: NewmarkState, F_next: np.ndarray, M: np.ndarray, C: np.ndarray,
                              tangent: CondensedTangent, restoring: BatchRestoring, coeffs: NewmarkCoefficients,
                              tol: float = 1e-10, max_iter: int = 30) -> tuple[NewmarkState, np.ndarray]:
    """One Newmark step of ``M a + C v + K q + g(q) = F`` for a batch of runs (pure kernel).

    The batched :func:`components.newmark.newmark_step_newton` (same predictor, update,
    stopping rule and cap, run by run), for ``g`` acting on the trailing diagonal block.

    Parameters
    ----------
    state : NewmarkState
        States at step ``n``: ``q, v, a`` : ndarray (B, n).
    F_next : ndarray (B, n) or (n,)
        External loads at ``t_{n+1}``.
    M, C : ndarray (n, n)
        Mass and damping.
    tangent : CondensedTangent
        The effective stiffness ``K + a0 M + a1 C`` in block form (its ``exact`` flag also
        selects the products here).
    restoring : callable
        ``(q_d (b, m), rows (b,)) -> (g, k_t)`` for the runs ``rows`` at ``t_{n+1}``.
    coeffs : NewmarkCoefficients
        Step size and Newmark parameters.
    tol : float [m]
        Convergence threshold on each run's max-norm of the displacement correction.
    max_iter : int
        Iteration cap; a run exceeding it raises ``RuntimeError``.

    Returns
    -------
    (NewmarkState, ndarray (B,) of int)
        States at step ``n + 1`` and each run's Newton iterations.
    """
    nb = tangent.n_block
    hm, hc = coeffs.history(state)
    if tangent.exact:
        rhs = F_next + _ordered_mv_rows(M, hm) + _ordered_mv_rows(C, hc)
    else:
        rhs = F_next + hm @ M.T + hc @ C.T
    q = state.q + coeffs.dt * state.v + 0.5 * coeffs.dt**2 * state.a
    iterations = np.zeros(len(q), dtype=int)
    rows = np.arange(len(q))
    qa, rhs_a = q, rhs
    for it in range(1, max_iter + 1):
        g, k_t = restoring(qa[:, nb:], rows)
        r = tangent.residual(rhs_a, qa)
        r[:, nb:] -= g
        dq = tangent.solve(k_t, r)
        qa = qa + dq
        size = np.abs(dq).max(axis=1)
        done = size <= tol
        if done.all():
            q[rows] = qa
            iterations[rows] = it
            return coeffs.update(state, q), iterations
        if done.any():  # converged runs keep their solution; the others iterate on
            q[rows[done]] = qa[done]
            iterations[rows[done]] = it
            keep = ~done
            rows, qa, rhs_a = rows[keep], qa[keep], rhs_a[keep]
    raise RuntimeError(f"batched Newmark Newton iteration did not converge in {max_iter} iterations at step "
                       f"{state.n + 1} for {len(rows)} run(s) (largest last correction {np.max(size):.3e})")


class BatchedNewmarkStepper:
    """Newmark-beta with Newton iterations for a batch of runs, on the grid ``t = t0 + n dt``.

    Parameters
    ----------
    M, C, K : ndarray (n, n)
        Mass, damping and linear stiffness (shared by the batch).
    dt : float [s]
        Step size.
    restoring : callable
        ``(q_d (b, m), rows (b,)) -> (g, k_t)``: the nonlinear force on the trailing
        ``m = n - n_block`` DOFs (see :func:`newmark_step_newton_batch`).
    q0, v0 : ndarray (B, n)
        Initial displacements and velocities.
    F0 : ndarray (B, n) or (n,)
        Loads at ``t0`` (consistent initial accelerations).
    beta, gamma : float
        Newmark parameters.
    t0 : float [s]
        Start time.
    n_block : int
        Size of the dense leading block.
    tol, max_iter : float [m], int
        Newton stopping rule (as :class:`~components.newmark.NewmarkStepper`).
    exact : bool
        Bit-identical to :class:`~components.newmark.NewmarkStepper` run by run
        (:class:`CondensedTangent`); ``False`` for the faster whole-batch products.
    """

    def __init__(self, M: np.ndarray, C: np.ndarray, K: np.ndarray, dt: float, restoring: BatchRestoring, *,
                 q0: np.ndarray, v0: np.ndarray, F0: np.ndarray, beta: float = 0.25, gamma: float = 0.5,
                 t0: float = 0.0, n_block: int = N_CAR, tol: float = 1e-10, max_iter: int = 30,
                 exact: bool = True) -> None:
        self.M, self.C, self.K = (np.asarray(X, dtype=float) for X in (M, C, K))
        self.coeffs = NewmarkCoefficients(dt, beta, gamma)
        self.t0, self.tol, self.max_iter = float(t0), float(tol), int(max_iter)
        self.restoring = restoring
        self.tangent = CondensedTangent(self.coeffs.effective(self.M, self.C, self.K), n_block, exact)
        q0, v0 = np.array(q0, dtype=float), np.array(v0, dtype=float)
        if q0.ndim != 2 or q0.shape[1] != self.M.shape[0] or v0.shape != q0.shape:
            raise ValueError(f"q0, v0: expected shape (B, {self.M.shape[0]}), got {q0.shape} and {v0.shape}")
        rows = np.arange(len(q0))
        g = np.zeros_like(q0)
        g[:, n_block:] = restoring(q0[:, n_block:], rows)[0]
        # components.newmark.initial_acceleration, row by row
        rhs = np.broadcast_to(F0, q0.shape) - _ordered_mv_rows(self.C, v0) - _ordered_mv_rows(self.K, q0) - g
        a0 = _lu_solve_rows(np.array(lu_factor_ordered(self.M.tolist())), rhs.T).T
        self.state = NewmarkState(0, q0, v0, a0)
        self.newton_iterations = np.zeros(len(q0), dtype=int)

    @property
    def n(self) -> int:
        """Step index."""
        return self.state.n

    @property
    def t(self) -> float:
        """Time ``t0 + n dt`` [s]."""
        return self.t0 + self.state.n * self.coeffs.dt

    def step(self, F_next: np.ndarray) -> NewmarkState:
        """Advance every run one step with the loads ``F_next`` (B, n) or (n,) at ``t + dt``."""
        self.state, its = newmark_step_newton_batch(self.state, F_next, self.M, self.C, self.tangent,
                                                    self.restoring, self.coeffs, self.tol, self.max_iter)
        self.newton_iterations += its
        return self.state


class BatchedContactForce:
    """The Hertz contact force on the 12 roller DOFs of a batch, for the current excitation.

    A :data:`BatchRestoring` for :class:`BatchedNewmarkStepper`: ``g = s (F - F_pre)``,
    ``k_t = dF/d delta``, with the compression ``delta_0 + s (q_r - s_e e)`` of
    :meth:`ElevatorModel.compression` and lift-off (``F = 0``). Keeps each run's last
    evaluation to warm-start the next (:func:`hertz_force`).

    Parameters
    ----------
    dyn : ElevatorDynamics
        Supplies the model (facing, excitation signs) and the contact law.
    n_runs : int
        Batch size.
    exact : bool
        ``True``: the Lambert-W law of the single run (bit-identical); ``False``: the
        warm-started :func:`hertz_force` (the same to round-off, ~5x cheaper for 512 runs).
    """

    def __init__(self, dyn: ElevatorDynamics, n_runs: int, exact: bool = True) -> None:
        self.exact = bool(exact)
        self.law = dyn.contacts.law
        self.F_pre, self.delta0 = dyn.contacts.F_pre, dyn.contacts.delta0
        self.facing = dyn.model.facing
        self._e_sign = dyn.model.excitation_signs
        self.e_signed = np.zeros((n_runs, N_ROLLER))
        self._delta = np.zeros((n_runs, N_ROLLER))
        self._F = np.full((n_runs, N_ROLLER), self.F_pre)
        self._k_t = np.full((n_runs, N_ROLLER), float(self.law.tangent_stiffness(self.F_pre)))
        self._delta[:] = self.delta0

    def set_excitation(self, e: np.ndarray) -> None:
        """Rail irregularity (B, 12) [m] at the step being solved."""
        self.e_signed = e * self._e_sign if np.any(self._e_sign != 1.0) else e

    def deflection(self, q_r: np.ndarray, rows: np.ndarray | slice) -> np.ndarray:
        """Tyre compression ``delta_0 + s (q_r - s_e e)`` (b, 12) [m] of runs ``rows``."""
        return self.delta0 + self.facing * (q_r - self.e_signed[rows])

    def evaluate(self, q_r: np.ndarray, rows: np.ndarray | slice) -> tuple[np.ndarray, np.ndarray]:
        """Contact forces and tangents (b, 12) at roller displacements ``q_r`` of runs ``rows``."""
        delta = self.deflection(q_r, rows)
        if self.exact:
            return _closed_form(self.law, delta)
        guess = self._F[rows] + self._k_t[rows] * (delta - self._delta[rows])
        F, k_t = hertz_force(self.law, delta, guess)
        self._delta[rows], self._F[rows], self._k_t[rows] = delta, F, k_t
        return F, k_t

    def __call__(self, q_r: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        F, k_t = self.evaluate(q_r, rows)
        return self.facing * (F - self.F_pre), k_t


class BatchedNonlinearDynamics:
    """:class:`~components.dynamics.ElevatorDynamics` in nonlinear mode for a batch of runs.

    The runs share the model and the aero loads and differ by their rail excitation.
    Each run equals the single run of ``ElevatorDynamics(..., "nonlinear")`` with its
    excitation to round-off.

    Parameters
    ----------
    dyn : ElevatorDynamics
        The model, contact law and Newmark parameters (any mode; only its configuration is used).
    n_runs : int
        Batch size ``B``.
    exact : bool
        ``True`` (default): every run bit-identical to its single run; ``False``: faster
        arithmetic (whole-batch products, warm-started contact inverse), equal to round-off.
    """

    def __init__(self, dyn: ElevatorDynamics, n_runs: int, exact: bool = True) -> None:
        if n_runs < 1:
            raise ValueError(f"n_runs: expected >= 1, got {n_runs}")
        self.dyn, self.n_runs, self.exact = dyn, int(n_runs), bool(exact)
        self.contacts = BatchedContactForce(dyn, self.n_runs, self.exact)
        self._zero = np.zeros(N_ROLLER)
        self.stepper: BatchedNewmarkStepper | None = None
        self._f_c: np.ndarray | None = None  # contact forces of the current state, when asked

    def _load(self, loads: np.ndarray) -> np.ndarray:
        """The load (17,) of the aero loads (5,): the excitation acts through the compression only."""
        return self.dyn.model.load(np.asarray(loads, dtype=float), self._zero, self._zero)

    def initialize(self, loads: np.ndarray, e: np.ndarray, t0: float = 0.0) -> None:
        """Start every run at rest (preloaded equilibrium) with aero loads (5,) and excitations (B, 12)."""
        d = self.dyn
        e = self._check_e(e)
        self.contacts.set_excitation(e)
        zero = np.zeros((self.n_runs, N_DOF))
        self.stepper = BatchedNewmarkStepper(d.model.M, d.model.C, d.model.K_s, d.dt, self.contacts, q0=zero,
                                             v0=zero, F0=self._load(loads), beta=d.beta, gamma=d.gamma, t0=t0,
                                             n_block=N_CAR, exact=self.exact)
        self._f_c = None

    def step(self, loads_next: np.ndarray, e_next: np.ndarray) -> NewmarkState:
        """Advance every run one step with aero loads (5,) and excitations (B, 12) at ``t + dt``."""
        if self.stepper is None:
            raise RuntimeError("BatchedNonlinearDynamics.initialize() must be called before stepping")
        self.contacts.set_excitation(self._check_e(e_next))
        state = self.stepper.step(self._load(loads_next))
        self._f_c = None
        return state

    def _check_e(self, e: np.ndarray) -> np.ndarray:
        e = np.asarray(e, dtype=float)
        if e.shape != (self.n_runs, N_ROLLER):
            raise ValueError(f"e: expected shape ({self.n_runs}, {N_ROLLER}), got {e.shape}")
        return e

    @property
    def f_c(self) -> np.ndarray:
        """Contact forces (B, 12) [N] of the current state (evaluated on first use; 0 on lift-off)."""
        if self._f_c is None:
            self._f_c = self.contacts.evaluate(self.state.q[:, N_CAR:], slice(None))[0]
        return self._f_c

    @property
    def state(self) -> NewmarkState:
        """The batch's Newmark state (q, v, a : ndarray (B, 17))."""
        if self.stepper is None:
            raise RuntimeError("BatchedNonlinearDynamics.initialize() must be called first")
        return self.stepper.state

    @property
    def k_c(self) -> np.ndarray:
        """Secant contact stiffness (B, 12) [N/m] of the current forces; 0 on lift-off."""
        return self.dyn.contacts.secant(self.f_c)

    def output(self, j: int) -> np.ndarray:
        """Output ``OUTPUT_NAMES[j]`` of every run : ndarray (B,)."""
        s = self.state
        if j < N_CAR:
            return s.a[:, j]
        if j < 2 * N_CAR:
            return s.q[:, j - N_CAR]
        if j < 2 * N_CAR + N_ROLLER:
            return self.f_c[:, j - 2 * N_CAR]
        r = j - 2 * N_CAR - N_ROLLER
        return self.dyn.contacts.secant(self.f_c[:, r])
