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

Rows step in groups of :data:`GROUP` (32): a group's state is held transposed, ``(51, g)``, so
that each multiply-add of the step is one loop over the group's rows, which the compiler
vectorizes across rows (~2x faster per row-step than one row at a time, whose loops over 17
outputs do not fill the vector units). Each row still sums every product on its own
accumulator in the same order, so a row's bits are those of :func:`step_rows`, the row-at-a-time
definition of the step, which takes the groups too small to vectorize (fewer than
:data:`MIN_GROUP` rows, e.g. a single run).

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
#: rows stepped together, transposed (32: best per row-step at 300 rows; 16 is 1.3x slower, 64 no faster)
GROUP = 32
#: fewer rows than this step one at a time (:func:`step_rows`): a group's loops are too short to pay
MIN_GROUP = 12


def _jit(function):
    """``numba.njit`` with the machine code cached on disk, or compiled per process without a place for it.

    The cache (next to this file, else in the user's cache directory) lets a process load the
    code numba compiled before (~0.1 s) instead of compiling it (~2 s); numba refuses
    ``cache=True`` where neither is writable. ``error_model="numpy"``: no Python checks on
    the divisions. ``nogil``: another thread of the process (the study's figures, the next block's
    rail excitation) runs while a block steps.
    """
    try:
        return njit(cache=True, error_model="numpy", nogil=True)(function)
    except RuntimeError:  # "no locator available": a read-only install and home
        return njit(error_model="numpy", nogil=True)(function)


@_jit
def step_block(Tq_t: np.ndarray, Yq_t: np.ndarray, H_off_t: np.ndarray, gain: np.ndarray, newmark: np.ndarray,
               X: np.ndarray, aero: np.ndarray, e: np.ndarray, c: np.ndarray, n_fixed: int, sweeps: int,
               out: np.ndarray) -> None:
    """Step the rows of ``X`` through the ``nb`` steps of a block, in place, in groups of :data:`GROUP` rows.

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
    R = X.shape[0]
    r0 = 0
    while r0 < R:
        # a group is all fixed or all quasi-static rows
        r1 = min(r0 + GROUP, n_fixed if r0 < n_fixed else R)
        if r1 - r0 < MIN_GROUP:
            step_rows(Tq_t, Yq_t, H_off_t, gain, newmark, X[r0:r1], aero, e[:, r0:r1], c,
                      n_fixed - r0 if r0 < n_fixed else 0, sweeps, out[:, r0:r1])
        else:
            _step_group(Tq_t, Yq_t, H_off_t, gain, newmark, X, aero, e, c, r0, r1, r0 < n_fixed, sweeps, out)
        r0 = r1


@_jit
def _step_group(Tq_t: np.ndarray, Yq_t: np.ndarray, H_off_t: np.ndarray, gain: np.ndarray, newmark: np.ndarray,
                X: np.ndarray, aero: np.ndarray, e: np.ndarray, c: np.ndarray, r0: int, r1: int, fixed: bool,
                sweeps: int, out: np.ndarray) -> None:
    """:func:`step_block` for the rows ``r0 .. r1-1`` of ``X``, all fixed or all quasi-static, held transposed."""
    g, n_state = r1 - r0, X.shape[1]
    XT = np.empty((n_state, g))       # [q, v, a] of each row, a column per row
    Q = np.empty((_N_DOF, g))         # new displacements
    E = np.empty((_N_ROLLER, g))      # the step's excitations
    D = np.empty((_N_ROLLER, g))      # roller compression changes at k_ref
    Y = np.empty((_N_ROLLER, g))      # roller corrections
    HY = np.empty((_N_ROLLER, g))
    for w in range(g):
        for j in range(n_state):
            XT[j, w] = X[r0 + w, j]
    for n in range(aero.shape[0]):
        for w in range(g):
            for k in range(_N_ROLLER):
                E[k, w] = e[n, r0 + w, k]
        _group_displacements(Tq_t, XT, aero[n], E, Q)
        if not fixed:
            _group_roller_correction(Yq_t, H_off_t, gain, c[n], E, sweeps, Q, D, Y, HY)
        _group_newmark_update(newmark, Q, XT)
        for w in range(g):
            for i in range(3 * _N_DOF):
                out[n, r0 + w, i] = XT[i, w]
    for w in range(g):
        for j in range(n_state):
            X[r0 + w, j] = XT[j, w]


@_jit
def _group_displacements(Tq_t: np.ndarray, XT: np.ndarray, aero: np.ndarray, E: np.ndarray, Q: np.ndarray) -> None:
    """``Q[:, w] = [XT[:, w], aero, E[:, w]] @ Tq_t`` for each row ``w``: :func:`_displacements`' sums."""
    n_state = XT.shape[0]
    Q[:] = 0.0
    _group_add_matrix(Tq_t, 0, XT, Q)
    for j in range(_N_AERO):  # the aero loads are the rows' own: their products are shared
        for i in range(_N_DOF):
            p = Tq_t[n_state + j, i] * aero[j]
            for w in range(Q.shape[1]):
                Q[i, w] += p
    _group_add_matrix(Tq_t, n_state + _N_AERO, E, Q)


@_jit
def _group_add_matrix(M: np.ndarray, j0: int, A: np.ndarray, Q: np.ndarray) -> None:
    """``Q[i, w] += sum_j M[j0 + j, i] A[j, w]``, the sum in ``j`` order (:func:`_add_vector_matrix` per row)."""
    # four terms of the sum per pass over Q: a quarter of its loads and stores, the same order
    # of additions. The loops over w have a runtime length so that they are vectorized (with
    # a check that Q and A do not overlap); a constant one is unrolled and not
    n_in, n_out, g = A.shape[0], Q.shape[0], Q.shape[1]
    j = 0
    while j + 4 <= n_in:
        for i in range(n_out):
            t0, t1 = M[j0 + j, i], M[j0 + j + 1, i]
            t2, t3 = M[j0 + j + 2, i], M[j0 + j + 3, i]
            for w in range(g):
                Q[i, w] = (((Q[i, w] + t0 * A[j, w]) + t1 * A[j + 1, w]) + t2 * A[j + 2, w]) + t3 * A[j + 3, w]
        j += 4
    while j < n_in:
        for i in range(n_out):
            t = M[j0 + j, i]
            for w in range(g):
                Q[i, w] += t * A[j, w]
        j += 1


@_jit
def _group_roller_correction(Yq_t: np.ndarray, H_off_t: np.ndarray, gain: np.ndarray, c: np.ndarray,
                             E: np.ndarray, sweeps: int, Q: np.ndarray, D: np.ndarray, Y: np.ndarray,
                             HY: np.ndarray) -> None:
    """:func:`_roller_correction` of each row ``w`` of the group (``Q`` (17, g) in place)."""
    g = Q.shape[1]
    for k in range(_N_ROLLER):
        for w in range(g):
            D[k, w] = gain[k] * E[k, w] - Q[_N_CAR + k, w]
            Y[k, w] = c[k] * D[k, w]
    for _ in range(sweeps):
        HY[:] = 0.0
        _group_add_matrix(H_off_t, 0, Y, HY)
        for k in range(_N_ROLLER):
            for w in range(g):
                Y[k, w] = c[k] * (D[k, w] - HY[k, w])
    _group_add_matrix(Yq_t, 0, Y, Q)


@_jit
def _group_newmark_update(newmark: np.ndarray, Q: np.ndarray, XT: np.ndarray) -> None:
    """:func:`_newmark_update` of each row ``w`` of the group (``XT`` (51, g) in place)."""
    a0, b_dt, c_a, g, dt = newmark[0], newmark[1], newmark[2], newmark[3], newmark[4]
    for i in range(_N_DOF):
        for w in range(Q.shape[1]):
            q_old, v_old, a_old = XT[i, w], XT[_N_DOF + i, w], XT[2 * _N_DOF + i, w]
            a_new = a0 * (Q[i, w] - q_old) - v_old / b_dt - c_a * a_old
            XT[i, w] = Q[i, w]
            XT[_N_DOF + i, w] = v_old + dt * ((1.0 - g) * a_old + g * a_new)
            XT[2 * _N_DOF + i, w] = a_new


@_jit
def step_rows(Tq_t: np.ndarray, Yq_t: np.ndarray, H_off_t: np.ndarray, gain: np.ndarray, newmark: np.ndarray,
              X: np.ndarray, aero: np.ndarray, e: np.ndarray, c: np.ndarray, n_fixed: int, sweeps: int,
              out: np.ndarray) -> None:
    """:func:`step_block` one row at a time: the definition of the step (the same arguments)."""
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
