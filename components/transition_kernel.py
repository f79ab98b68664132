"""The transition-form Newmark step as a compiled loop over steps and rows (numba).

:func:`components.transition.integrate` steps a batch of runs that share one
:class:`~components.transition.NewmarkTransition`. In NumPy a step is a matrix product per
step, whose cost for one run or a few is the call, not the arithmetic (~8 us per 51 x 68
product for one run, ~4 us per run for a parameter batch whose rows carry their own
matrices, which do not stay in cache). :func:`step_block` runs the same step in a compiled
loop over the steps of a block: the row's matrices stay in the first-level cache and the
step is Newmark's own: the new displacements from ``Tq`` (17, 68), the displacement rows of
``T0`` (``K_eff^-1`` times the history and the load, premultiplied), the stiffness correction
of the quasi-static rows, then the acceleration and velocity updates of
:meth:`components.newmark.NewmarkCoefficients.update` -- ~1,400 multiply-adds a step against
the ~4,300 of the full ``T0d`` product, as the other rows of ``T0`` are those updates.

Arithmetic, on purpose:

* every product is a sum over the columns of ``Tq`` in column order, each row of the batch on
  its own accumulator, so a run's results do not depend on the batch or the block it is
  stepped in (batched runs are bit-identical to single runs);
* no fast-math, so the compiler neither reorders the sums nor fuses multiply-adds: the
  results are the same on every IEEE-754 machine, whatever its vector width.

numba is a dependency of the project, not of the FMUs (they bundle ``components/`` and step
one run through :class:`components.dynamics.ElevatorDynamics`): this module imports numba, and
:mod:`components.transition` imports it only when it steps a batch, so an FMU never loads numba.
Without numba, :data:`components.transition.COMPILED` is false and ``integrate`` keeps its NumPy
loop.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_N_CAR = 5
_N_DOF = 17
_N_AERO = 5
_N_ROLLER = 12



def _jit(function):
    """``numba.njit`` with the machine code cached on disk, or compiled per process without a place for it.

    The cache (next to this file, else in the user's cache directory) lets a process load the
    code numba compiled before (~0.1 s) instead of compiling it (~2 s); numba refuses
    ``cache=True`` where neither is writable. ``error_model="numpy"``: no Python checks on
    the divisions.
    """
    try:
        return njit(cache=True, error_model="numpy")(function)
    except RuntimeError:  # "no locator available": a read-only install and home
        return njit(error_model="numpy")(function)


@_jit
def step_block(Tq_t: np.ndarray, Yq_t: np.ndarray, H_off_t: np.ndarray, gain: np.ndarray, newmark: np.ndarray,
               X: np.ndarray, aero: np.ndarray, e: np.ndarray, c: np.ndarray, n_fixed: int, sweeps: int,
               out: np.ndarray) -> None:
    """Step the rows of ``X`` through the ``nb`` steps of a block, in place.

    Parameters
    ----------
    Tq_t : ndarray (68, 17)
        ``NewmarkTransition.Tq_t``: new displacements ``q0 = [X_n, u_{n+1}] @ Tq_t`` at ``k_ref``.
    Yq_t : ndarray (12, 17)
        ``NewmarkTransition.Yq_t``: displacements per unit roller correction [m/N].
    H_off_t : ndarray (12, 12)
        ``NewmarkTransition.H_off_t``: roller coupling [m/N].
    gain : ndarray (12,)
        ``NewmarkTransition.gain``: excitation gain of the load.
    newmark : ndarray (5,)
        ``NewmarkTransition.newmark``: ``[a0, beta dt, 0.5/beta - 1, gamma, dt]``.
    X : ndarray (R, 51)
        States ``[q, v, a]`` before the block; the states after it on return.
    aero : ndarray (nb, 5) [N, N m]
        Aero loads of the block's steps, shared by the rows.
    e : ndarray (nb, R, 12) [m]
        Each row's rail excitation.
    c : ndarray (nb, 12) [N/m]
        Stiffness factors (``NewmarkTransition.stiffness_factor``) of the rows ``n_fixed ..
        R-1``, shared by them; unused (any shape (nb', 12)) when ``n_fixed == R``.
    n_fixed : int
        Rows ``0 .. n_fixed-1`` step at ``k_ref``; the others are quasi-static.
    sweeps : int
        Fixed-point sweeps of the roller coupling (``NewmarkTransition.sweeps``).
    out : ndarray (nb, R, 51)
        The states after each step.
    """
    q = np.empty(_N_DOF)
    y = np.empty(_N_ROLLER)
    hy = np.empty(_N_ROLLER)
    xu = np.empty(Tq_t.shape[0])
    n_state = X.shape[1]
    for n in range(aero.shape[0]):
        for r in range(X.shape[0]):
            for j in range(n_state):
                xu[j] = X[r, j]
            for j in range(_N_AERO):
                xu[n_state + j] = aero[n, j]
            for j in range(_N_ROLLER):
                xu[n_state + _N_AERO + j] = e[n, r, j]
            _displacements(Tq_t, xu, q)
            if r >= n_fixed:
                _roller_correction(Yq_t, H_off_t, gain, c[n], e[n, r], sweeps, q, y, hy)
            _newmark_update(newmark, q, X[r])
            for i in range(3 * _N_DOF):
                out[n, r, i] = X[r, i]


@_jit
def _displacements(Tq_t: np.ndarray, xu: np.ndarray, q: np.ndarray) -> None:
    """``q = xu @ Tq_t`` (xu: ``[X_n, aero, e]`` (68,))."""
    for i in range(q.shape[0]):
        q[i] = 0.0
    _add_vector_matrix(Tq_t, xu, q)


@_jit
def _add_vector_matrix(M: np.ndarray, x: np.ndarray, out: np.ndarray) -> None:
    """``out += x @ M``, row by row of ``M`` (each entry sums in row order)."""
    # trip counts from the shapes, not constants: a constant 17 is unrolled into scalar code,
    # a runtime one vectorized (2x faster)
    n_in, n_out = M.shape
    for j in range(n_in):
        xj = x[j]
        for i in range(n_out):
            out[i] += M[j, i] * xj


@_jit
def _roller_correction(Yq_t: np.ndarray, H_off_t: np.ndarray, gain: np.ndarray, c: np.ndarray, e: np.ndarray,
                       sweeps: int, q: np.ndarray, y: np.ndarray, hy: np.ndarray) -> None:
    """Add ``Yq @ y`` to the displacements ``q`` (17,), ``y`` solving ``y = c (d - H_off y)``.

    ``d = gain e - q_r`` (the roller compression change at ``k_ref``); ``y`` starts at ``c d``
    and takes ``sweeps`` fixed-point sweeps, as ``NewmarkTransition.correction_matrices`` does.
    """
    for k in range(_N_ROLLER):
        y[k] = c[k] * (gain[k] * e[k] - q[_N_CAR + k])
    for _ in range(sweeps):
        for k in range(_N_ROLLER):
            hy[k] = 0.0
        _add_vector_matrix(H_off_t, y, hy)
        for k in range(_N_ROLLER):
            y[k] = c[k] * ((gain[k] * e[k] - q[_N_CAR + k]) - hy[k])
    _add_vector_matrix(Yq_t, y, q)


@_jit
def _newmark_update(newmark: np.ndarray, q: np.ndarray, x: np.ndarray) -> None:
    """``x = [q, v, a]`` (51,) at ``n+1`` from the new ``q`` (:meth:`NewmarkCoefficients.update`)."""
    a0, b_dt, c_a, g, dt = newmark[0], newmark[1], newmark[2], newmark[3], newmark[4]
    for i in range(_N_DOF):
        q_old, v_old, a_old = x[i], x[_N_DOF + i], x[2 * _N_DOF + i]
        a_new = a0 * (q[i] - q_old) - v_old / b_dt - c_a * a_old
        x[i] = q[i]
        x[_N_DOF + i] = v_old + dt * ((1.0 - g) * a_old + g * a_new)
        x[2 * _N_DOF + i] = a_new
