"""The transition-form Newmark step as a compiled loop over steps and rows (numba).

:func:`components.transition.integrate` steps a batch of runs that share one
:class:`~components.transition.NewmarkTransition`. In NumPy a step is a matrix product per
step, whose cost for one run or a few is the call, not the arithmetic (~8 us per 51 x 68
product for one run, ~4 us per run for a parameter batch whose rows carry their own
matrices, which do not stay in cache). :func:`step_block` runs the same step in a compiled
loop over the steps of a block: the row's matrices stay in the first-level cache and the
step costs its ~4,300 multiply-adds (~0.7 us per run on our machine).

Arithmetic, on purpose:

* every product is a sum over the columns of ``T0d`` in column order, each row of the batch
  on its own accumulator, so a run's results do not depend on the batch it is stepped in
  (batched runs are bit-identical to single runs);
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

_N_STATE = 51
_N_AERO = 5
_N_ROLLER = 12


# cache=True: a process loads the machine code numba compiled before (~0.1 s) instead of
# compiling it (~2 s); error_model="numpy": no division checks (there is no division)
_JIT = dict(cache=True, error_model="numpy")


@njit(**_JIT)
def step_block(T0d_t: np.ndarray, Yt: np.ndarray, H_off_t: np.ndarray, X: np.ndarray, aero: np.ndarray,
                e: np.ndarray, c: np.ndarray, n_fixed: int, sweeps: int, out: np.ndarray) -> None:
    """Step the rows of ``X`` through the ``nb`` steps of a block, in place.

    Parameters
    ----------
    T0d_t : ndarray (68, 63)
        ``NewmarkTransition.T0d_t``: ``[X0, d] = [X_n, u_{n+1}] @ T0d_t`` (C order).
    Yt : ndarray (12, 51)
        ``NewmarkTransition.Yt``: state change per unit roller correction [per N].
    H_off_t : ndarray (12, 12)
        ``NewmarkTransition.H_off_t``: roller coupling [m/N].
    X : ndarray (R, 51)
        States before the block; the states after it on return.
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
    n_in, n_out = T0d_t.shape
    R = X.shape[0]
    xu = np.empty((R, n_in))
    acc = np.empty((R, n_out))
    y = np.empty(_N_ROLLER)
    hy = np.empty(_N_ROLLER)
    for r in range(R):
        for i in range(_N_STATE):
            xu[r, i] = X[r, i]
    for n in range(aero.shape[0]):
        for r in range(R):
            for j in range(_N_AERO):
                xu[r, _N_STATE + j] = aero[n, j]
            for j in range(_N_ROLLER):
                xu[r, _N_STATE + _N_AERO + j] = e[n, r, j]
        _products(T0d_t, xu, acc, n_fixed)
        for r in range(n_fixed, R):
            _roller_correction(Yt, H_off_t, c[n], acc[r], sweeps, y, hy)
        for r in range(R):
            for i in range(_N_STATE):
                xu[r, i] = acc[r, i]
                out[n, r, i] = acc[r, i]
    for r in range(R):
        for i in range(_N_STATE):
            X[r, i] = xu[r, i]


@njit(**_JIT)
def _products(T0d_t: np.ndarray, xu: np.ndarray, acc: np.ndarray, n_fixed: int) -> None:
    """``acc[r] = xu[r] @ T0d_t`` column by column (fixed rows: the state part only)."""
    n_in, n_out = T0d_t.shape
    for r in range(xu.shape[0]):
        width = _N_STATE if r < n_fixed else n_out
        for i in range(width):
            acc[r, i] = 0.0
        for j in range(n_in):
            x = xu[r, j]
            for i in range(width):
                acc[r, i] += T0d_t[j, i] * x


@njit(**_JIT)
def _roller_correction(Yt: np.ndarray, H_off_t: np.ndarray, c: np.ndarray, acc: np.ndarray, sweeps: int,
                       y: np.ndarray, hy: np.ndarray) -> None:
    """Add ``Y @ y`` to the state part of ``acc`` (63,), ``y`` solving ``y = c (d - H_off y)``.

    ``d = acc[51:]`` (the driver ``gain e - q_r0``); ``y`` starts at ``c d`` and takes
    ``sweeps`` fixed-point sweeps, as ``NewmarkTransition.correction_matrices`` does.
    """
    for k in range(_N_ROLLER):
        y[k] = c[k] * acc[_N_STATE + k]
    for _ in range(sweeps):
        for k in range(_N_ROLLER):
            hy[k] = 0.0
        for q in range(_N_ROLLER):
            yq = y[q]
            for k in range(_N_ROLLER):
                hy[k] += H_off_t[q, k] * yq
        for k in range(_N_ROLLER):
            y[k] = c[k] * (acc[_N_STATE + k] - hy[k])
    for q in range(_N_ROLLER):
        yq = y[q]
        for i in range(_N_STATE):
            acc[i] += Yt[q, i] * yq
