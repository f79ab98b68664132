"""Quasi-static contact equilibrium condensed to the car's 5 DOFs (vectorized).

The static problem ``K_s q + g(q) = B aero`` (rail at rest) has a diagonal
roller block ``K_rr``: roller ``i`` feels only its suspension, the car's
motion through ``K_rc`` and its contact. Taking the contact force ``f_i`` as
the roller's unknown (the Hertz law gives the deflection explicitly,
``delta(f) = f/A (1 + ln(c/f))``, no Lambert W), the equations are::

    r1 = B_c aero - S0 q_c + G_s^T (f - F_pre)                   (5, car)
    r2 = delta(f) - delta0 + (f - F_pre)/K_rr + G_s q_c = 0      (12, rollers)

with ``G_s = diag(s/K_rr) K_rc`` and ``S0`` the Schur complement of ``K_s``
(zero for our model: the car is held only through the rollers). Newton's
Jacobian condenses to the 5x5 SPD ``S0 + G_s^T diag(1/r2') G_s``. Leading axes
are batch axes: one call solves every step of a ride.
"""

from __future__ import annotations

import logging
from typing import Callable

import numpy as np
from numpy.polynomial import chebyshev
from scipy.linalg import lapack

from components.contact import HertzLineContact
from components.model import N_CAR, ElevatorModel

log = logging.getLogger(__name__)

#: Newton stops once a correction is below this [N]: the next error is ~1e-3/N * corr**2
_SMALL_CORRECTION = 1e-4
#: loads on one line through zero to this many ulps of the largest: their effect is round-off's
COLLINEAR_ULPS = 8.0
#: node counts tried for the load-line interpolant, in order (beyond: exact Newton at every load)
LINE_NODES = (16, 20, 24, 32, 48, 64)
#: relative accuracy the load-line interpolant must show against Newton between its nodes
LINE_TOL = 1e-14
#: trailing Chebyshev coefficients whose |sum| is below this (relative) are dropped: round-off, not shape
_LINE_TAIL = 1e-15


class CondensedStatics:
    """Quasi-static contact forces of the 12 rollers under aero loads.

    Parameters
    ----------
    model : ElevatorModel
        Suspension stiffness, facing and load map.
    law : HertzLineContact
        Contact law of every roller.
    F_pre : float [N]
        Preload.
    """

    def __init__(self, model: ElevatorModel, law: HertzLineContact, F_pre: float) -> None:
        K = model.K_s
        K_rr = np.diag(K)[N_CAR:]
        off = K[N_CAR:, N_CAR:] - np.diag(K_rr)
        if np.any(off != 0.0):
            raise ValueError("CondensedStatics needs a diagonal roller block of K_s")
        self.s = model.facing
        self.K_rr_inv = 1.0 / K_rr
        self.Gs = (self.s * self.K_rr_inv)[:, None] * K[N_CAR:, :N_CAR]  # (12, 5)
        self.S0 = K[:N_CAR, :N_CAR] - K[:N_CAR, N_CAR:] @ (self.K_rr_inv[:, None] * K[N_CAR:, :N_CAR])
        self.B_c = np.column_stack([model.load(np.eye(5)[j], np.zeros(12), np.zeros(12))[:N_CAR]
                                    for j in range(5)])
        self.F_pre = float(F_pre)
        self.inv_A = 1.0 / law._A
        self.log_c = float(np.log(law.force_limit))
        self.delta0 = float(law.deflection(F_pre))
        self.law = law
        # linear initial guess: contact stiffness = tangent at the preload
        k_t = float(law.tangent_stiffness(F_pre))
        w1 = 1.0 / k_t + self.K_rr_inv
        J0 = self.S0 + self.Gs.T @ (self.Gs / w1[:, None])
        self._lin_q = np.linalg.solve(J0, self.B_c)            # q_c per unit aero (5, 5)
        self._lin_f = -(self.Gs @ self._lin_q) / w1[:, None]     # f - F_pre per unit aero (12, 5)
        # constant terms of the residuals r1, r2 (the tracker's affine part)
        self._r2_const = self.delta0 + self.F_pre * self.K_rr_inv
        self._r1_const = self.F_pre * self.Gs.sum(axis=0)
        self._G2 = np.einsum("ri,rj->rij", self.Gs, self.Gs).reshape(self.Gs.shape[0], N_CAR * N_CAR)

    def initial_guess(self, aero: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Linearized solution ``(q_c (..., 5), f (..., 12))`` for aero (..., 5)."""
        aero = np.asarray(aero, dtype=float)
        return aero @ self._lin_q.T, self.F_pre + aero @ self._lin_f.T

    def newton_step(self, aero: np.ndarray, q: np.ndarray, f: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, float]:
        """One Newton update; returns ``(q_c, f, max |force correction or residual| [N])``."""
        lf = np.log(f)
        L = self.log_c - lf
        r2 = f * self.inv_A * (1.0 + L) - self.delta0 + (f - self.F_pre) * self.K_rr_inv + q @ self.Gs.T
        winv = 1.0 / (L * self.inv_A + self.K_rr_inv)
        r1 = aero @ self.B_c.T - q @ self.S0.T + (f - self.F_pre) @ self.Gs
        # J = S0 + Gs^T diag(winv) Gs as one product with the rows' outer products (12, 25)
        J = self.S0 + (winv @ self._G2).reshape(winv.shape[:-1] + (N_CAR, N_CAR))
        rhs = r1 - (r2 * winv) @ self.Gs
        if J.ndim == 2:
            _, dq, info = lapack.dposv(J, rhs)
            if info != 0:
                raise np.linalg.LinAlgError(f"quasi-static Jacobian not positive definite (info={info})")
        else:
            dq = np.linalg.solve(J, rhs[..., None])[..., 0]
        df = -(r2 + dq @ self.Gs.T) * winv
        size = float(max(np.max(np.abs(df)), np.max(np.abs(r1))))
        return q + dq, f + df, size

    def solve(self, aero: np.ndarray, start: tuple[np.ndarray, np.ndarray] | None = None,
              max_iter: int = 50) -> tuple[np.ndarray, np.ndarray]:
        """Static contact forces for aero (..., 5): ``(q_c (..., 5), f (..., 12))`` [m, N].

        Newton from ``start`` (default: the linearized solution) until a correction
        is below 1e-4 N (the error is then ~1e-11 N), and one step more (round-off). ``ValueError`` if a
        contact is lost (``f <= 0``; the caller falls back to the full model).
        """
        aero = np.asarray(aero, dtype=float)
        q, f = self.initial_guess(aero) if start is None else start
        for _ in range(max_iter):
            if np.any(f <= 0.0) or np.any(f >= self.law.force_limit):
                raise ValueError("quasi-static contact force outside (0, force_limit): contact lost")
            q, f, size = self.newton_step(aero, q, f)
            if size <= _SMALL_CORRECTION:
                q, f, _ = self.newton_step(aero, q, f)  # quadratic convergence: now at round-off
                if np.any(f <= 0.0):
                    raise ValueError("quasi-static contact lost")
                return q, f
        raise RuntimeError(f"quasi-static contact equilibrium did not converge in {max_iter} iterations")


def load_line(loads: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Loads (N, 5) as ``outer(s, L0)``: ``(s (N,), L0 (5,))``, or ``None`` if they are not on one line.

    ``L0`` is the largest row; the loads are accepted as collinear when every entry
    is within :data:`COLLINEAR_ULPS` ulps of ``|L0|`` of ``s L0`` (constant aero
    coefficients give ``C (q A)``, one line to a rounding per product): the
    difference then acts like round-off in the loads.
    """
    loads = np.asarray(loads, dtype=float)
    if loads.ndim != 2 or len(loads) == 0:
        return None
    L0 = loads[np.argmax(np.einsum("ij,ij->i", loads, loads))]
    norm2 = float(L0 @ L0)
    if norm2 == 0.0:
        return np.zeros(len(loads)), L0
    s = loads @ (L0 / norm2)
    r = np.outer(s, L0)
    np.subtract(loads, r, out=r)  # in place: this check is a good part of the interpolant's cost
    deviation = np.max(np.abs(r, out=r))
    if not deviation <= COLLINEAR_ULPS * np.finfo(float).eps * np.sqrt(norm2):  # also refuses NaN
        return None
    return s, L0


def _truncated(c: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Chebyshev series ``c`` (n, m) without the trailing terms summing to at most ``_LINE_TAIL scale`` (m,).

    ``|T_k| <= 1`` on [-1, 1]: the values change by at most that sum (the tail of an
    interpolant through Newton's solutions is their round-off, ~3e-16 relative).
    """
    tail = np.cumsum(np.abs(c[::-1]), axis=0)[::-1]  # tail[k] = sum_{j >= k} |c_j|, non-increasing in k
    small = np.all(tail <= _LINE_TAIL * scale, axis=1)
    small[0] = False
    return c[:len(c) - int(np.count_nonzero(small))]


def _chebyshev_values(c: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Chebyshev series ``c`` (n, m) at ``x`` (N,) in [-1, 1]: (N, m) (one product, no Clenshaw loop on (m, N))."""
    return chebyshev.chebvander(x, len(c) - 1) @ c


def values_on_line(statics: CondensedStatics, s: np.ndarray, direction: np.ndarray,
                   value: Callable[[np.ndarray], np.ndarray]) -> np.ndarray | None:
    """``value(f)`` (N, 12) of the static contact forces ``f`` under the loads ``s L0``, interpolated in ``s``.

    ``f`` is analytic in ``s`` while every contact holds, so a Chebyshev
    interpolant through exact Newton solutions at a few nodes on
    ``[min s, max s]`` is as accurate as Newton. It is accepted only after
    Newton at the extrema of the nodes' polynomial (midway between the nodes,
    and the ends) agrees within :data:`LINE_TOL` (relative); the node counts
    :data:`LINE_NODES` are tried in turn. Values equal at every node and check
    point (rollers the loads do not reach) are returned as that constant.

    Parameters
    ----------
    statics : CondensedStatics
    s : ndarray (N,) [-]
        Load factors.
    direction : ndarray (5,) [N, N, N.m, N.m, N.m]
        ``L0``, the loads are ``outer(s, L0)``.
    value : callable
        ``value(f (n, 12)) -> (n, 12)``, applied to the forces at the nodes (e.g. a secant stiffness).

    Returns
    -------
    ndarray (N, 12) or None
        ``None`` if no node count passes the check. ``ValueError`` if a contact
        is lost at a node (as :meth:`CondensedStatics.solve`).
    """
    lo, hi = float(np.min(s)), float(np.max(s))
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)

    def exact(x: np.ndarray) -> np.ndarray:
        return value(statics.solve(np.outer(mid + half * x, direction))[1])

    if half == 0.0:  # one load
        return np.repeat(exact(np.zeros(1)), len(s), axis=0)
    x = np.clip((s - mid) / half, -1.0, 1.0)
    for n in LINE_NODES:
        nodes, checks = chebyshev.chebpts1(n), chebyshev.chebpts2(n + 1)
        y = exact(np.concatenate([nodes, checks]))  # one batched Newton
        c = chebyshev.chebfit(nodes, y[:n], n - 1)  # interpolation: n nodes, degree n - 1
        c = _truncated(c, np.min(np.abs(y), axis=0))  # fewer terms to evaluate on the ride
        if np.all(np.abs(_chebyshev_values(c, checks) - y[n:]) <= LINE_TOL * np.abs(y[n:])):
            log.debug("load-line interpolant: %d nodes, %d terms on s in [%g, %g]", n, len(c), lo, hi)
            out = _chebyshev_values(c, x)
            const = np.all(y == y[0], axis=0)  # e.g. rollers the loads do not reach: exact, as Newton's
            out[:, const] = y[0, const]
            return out
    return None


# StaticTracker's buffer slots (12 entries each) after [aero, skip, 1]
_SLOT_F3, _SLOT_F2, _SLOT_F, _SLOT_G, _SLOT_GUESS, _SLOT_SCALED = range(6)


class StaticTracker:
    """Quasi-static contact forces along a run, one load at a time (the FMU's path).

    The load changes little from step to step, so each solution starts from a
    cubic extrapolation of the last four and is corrected by chord
    iterations ``f <- P @ [f, f ln f, aero, 1]`` (the only nonlinearity of the
    condensed equations is ``f ln f``; the car displacements are linear in the
    forces and drop out), with the Jacobian of a recent solution. The Jacobian
    is refreshed when a step needs more than one iteration, so the contraction
    stays small and the accepted solution is within ~1e-12 N of the root on a
    smooth ride (~1e-10 N on a fast 0.4 s ramp to 150 N).

    A step is one matrix-vector product on the buffer ``buf``, laid out so that
    its result lands where the next step reads it::

        [aero (5) | skip | 1 | f_3 | f_2 | f | g | f_guess | s_1 f ... | w d | spare]     (12 each)

    The product reads ``[aero .. f_guess]`` with ``g = f_guess ln f_guess`` and the
    forces ``f_3, f_2`` of the steps before, and writes ``[f_3, f_2, f, ., f_guess,
    s_1 f, ..., w d]`` (``d = f - f_guess``, the
    correction, weighted by ``w``), and one ``log`` of ``[f_guess, s_1 f, ...]``
    gives the next ``g`` and :attr:`log_scaled`: a caller's functions affine in
    ``ln f``, ``a ln f + b = a ln(f e^(b/a))``, at the price of one
    multiplication. The ``spare`` entries after ``w d`` are the caller's: one dot
    product of :attr:`check` tests the convergence and the caller's own bound.

    Parameters
    ----------
    statics : CondensedStatics
        The condensed equations.
    scales : sequence of ndarray (12,)
        Positive factors ``s_k`` of the forces whose logarithms :attr:`log_scaled` holds.
    buf : ndarray, optional
        The buffer (a view into the caller's array: the ``skip`` entries after
        ``aero`` are the caller's, unused here); by default its own.
    skip : int
        Entries between ``aero`` and ``1`` in ``buf``.
    weight : float
        ``w``, the weight of the correction in :attr:`check`.
    """

    #: accept once a chord correction is below this [N]: the remaining error is ~1e-4..1e-2 of it
    ACCEPT = 1e-8

    def __init__(self, statics: CondensedStatics, scales: tuple[np.ndarray, ...] = (),
                 buf: np.ndarray | None = None, skip: int = 0, weight: float = 1.0) -> None:
        self.statics = st = statics
        m = self._m = st.Gs.shape[0]
        n = N_CAR + m
        self._lin = np.block([[-st.S0, st.Gs.T], [st.Gs, np.diag(st.inv_A * (1.0 + st.log_c) + st.K_rr_inv)]])
        self._b_aero = np.vstack([st.B_c, np.zeros((m, 5))])
        self._b0 = np.concatenate([-st._r1_const, -st._r2_const])
        self._N = np.zeros((n, m))
        self._N[N_CAR:] = st.inv_A * np.eye(m)
        self._scales = [np.asarray(s, dtype=float) for s in scales]
        o = self._o = 5 + skip + 1  # offset of f_3
        size = o + (_SLOT_SCALED + len(scales) + 2) * m  # f_3 .. spare
        self.buf = np.zeros(size) if buf is None else buf
        if self.buf.shape != (size,):
            raise ValueError(f"buf must have shape ({size},), got {self.buf.shape}")
        self.buf[o - 1] = 1.0
        self.aero = self.buf[:5]
        self.log_f = np.zeros((1 + len(scales)) * m)  # ln [f_guess, s_1 f, ...]
        self.log_scaled = self.log_f[m:]
        self._log_guess = self.log_f[:m]
        self._weight = float(weight)
        self._accept2 = (self._weight * self.ACCEPT)**2
        slot = self._slot
        end_scaled = slot(_SLOT_SCALED + len(scales)).start
        self._cols, self._rows = self.buf[:slot(_SLOT_GUESS).stop], self.buf[o:end_scaled + m]
        self._f, self._g, self._f_guess = self.buf[slot(_SLOT_F)], self.buf[slot(_SLOT_G)], self.buf[slot(_SLOT_GUESS)]
        self._logged = self.buf[slot(_SLOT_GUESS).start:end_scaled]
        self._positive = self.buf[slot(_SLOT_GUESS).start:slot(_SLOT_GUESS + (2 if scales else 1)).start]
        self._scaled = [self.buf[slot(_SLOT_SCALED + k)] for k in range(len(scales))]
        self._d = self.buf[end_scaled:end_scaled + m]
        self.spare = self.buf[end_scaled + m:]
        self.check = self.buf[end_scaled:]  # [w d, spare]
        self._P: np.ndarray | None = None  # chord map (m, 2m + 6) on [f, f ln f, aero, 1]
        self._R: np.ndarray | None = None  # the buffer step
        self._hot: tuple = ()
        self.refreshes = 0

    def _slot(self, k: int) -> slice:
        """The 12 entries of slot ``k`` (``_SLOT_*``) in ``buf``."""
        return slice(self._o + k * self._m, self._o + (k + 1) * self._m)

    @property
    def f(self) -> np.ndarray:
        """The last accepted contact forces (12,) [N] (a view: copy to keep)."""
        return self._f

    def reset(self, f: np.ndarray) -> None:
        """Start tracking from the solution ``f`` (12,) [N] (all > 0)."""
        f = np.asarray(f, dtype=float)
        for k in (_SLOT_F3, _SLOT_F2, _SLOT_F, _SLOT_GUESS):
            self.buf[self._slot(k)] = f
        for s, view in zip(self._scales, self._scaled):
            view[:] = s * f
        self._d[:] = 0.0  # converged
        self._refresh(f)
        self._finish()

    def get_state(self) -> dict:
        """Buffer, logarithms and chord matrix (restoring them resumes bit for bit)."""
        return {"buf": self.buf.copy(), "log_f": self.log_f.copy(), "P": self._P.copy()}

    def set_state(self, state: dict) -> None:
        """Restore :meth:`get_state`."""
        self.buf[:] = state["buf"]
        self.log_f[:] = state["log_f"]
        self._set_chord(np.array(state["P"], float))

    def _refresh(self, f: np.ndarray) -> None:
        """Chord map with the Jacobian at ``f`` (12,)."""
        st, m = self.statics, self._m
        J = self._lin.copy()
        J[N_CAR:, N_CAR:] -= np.diag(st.inv_A * (1.0 + np.log(f)))  # d(inv_A f ln f)/df
        Jinv = np.linalg.inv(J)
        P = np.hstack([np.eye(N_CAR + m) - Jinv @ self._lin, Jinv @ self._N, -Jinv @ self._b_aero,
                       -(Jinv @ self._b0)[:, None]])
        # the f-rows do not depend on the car displacements (the equations are linear in them)
        self._set_chord(P[N_CAR:, N_CAR:])
        self.refreshes += 1

    def _set_chord(self, P: np.ndarray) -> None:
        """The buffer step for the chord map ``P`` (m, 2m + 6) on ``[f, f ln f, aero, 1]``."""
        o, m, slot = self._o, self._m, self._slot
        eye = np.eye(m)
        f3, f2, f, g, f_guess = (slot(k) for k in (_SLOT_F3, _SLOT_F2, _SLOT_F, _SLOT_G, _SLOT_GUESS))
        new = np.zeros((m, slot(_SLOT_GUESS).stop))  # f_new = P @ [f_guess, g, aero, 1]
        new[:, f_guess], new[:, g], new[:, :5], new[:, o - 1] = P[:, :m], P[:, m:2 * m], P[:, 2 * m:-1], P[:, -1]
        n_scaled = len(self._scales)
        R = np.zeros(((_SLOT_SCALED + n_scaled + 1) * m, new.shape[1]))

        def rows(k: int) -> slice:
            return slice((k - _SLOT_F3) * m, (k - _SLOT_F3 + 1) * m)

        R[rows(_SLOT_F3), f2] = eye                       # f_3 <- f_2
        R[rows(_SLOT_F2), f] = eye                        # f_2 <- f
        R[rows(_SLOT_F)] = new                            # f <- f_new
        R[rows(_SLOT_GUESS)] = 4.0 * new                  # f_guess <- 4 f_new - 6 f + 4 f_2 - f_3
        R[rows(_SLOT_GUESS), f] -= 6.0 * eye
        R[rows(_SLOT_GUESS), f2] += 4.0 * eye
        R[rows(_SLOT_GUESS), f3] -= eye
        for k, s in enumerate(self._scales):              # s_k f_new
            R[rows(_SLOT_SCALED + k)] = s[:, None] * new
        R[-m:] = self._weight * new                       # w d = w (f_new - f_guess)
        R[-m:, f_guess] -= self._weight * eye
        self._P, self._R = P, R  # (the rows of g are zero: g follows from the log)
        self._hot = (R, self._cols, self._rows, self._positive, self._logged, self.log_f, self._f_guess,
                     self._log_guess, self._g)

    def _finish(self) -> None:
        """The logarithms and the next ``g``; ``ValueError`` if a contact force is not positive."""
        if min(self._logged.tolist()) <= 0.0 or min(self._f.tolist()) <= 0.0:
            if min(self._f.tolist()) <= 0.0:
                raise ValueError("quasi-static contact lost")
            self._f_guess[:] = self._f  # near lift-off: no extrapolation across f = 0
        np.log(self._logged, out=self.log_f)
        np.multiply(self._f_guess, self._log_guess, out=self._g)

    def track(self) -> None:
        """Advance to the load in :attr:`aero`: :attr:`f` and :attr:`log_scaled` at the new load.

        ``ValueError`` if a contact force leaves ``(0, force_limit)`` (contact lost),
        ``RuntimeError`` without convergence.
        """
        self.advance()
        if not self.converged():
            self.refine()

    def advance(self) -> None:
        """The step's first chord iterate (one product), its logarithms and the next ``g``.

        Accepted if :meth:`converged` (one dot product; :attr:`check` tests it
        together with the caller's bound), else :meth:`refine`.
        """
        R, cols, rows, positive, logged, log_f, f_guess, log_guess, g = self._hot  # bound once: every step
        R.dot(cols, rows)  # the output overlaps the input: numpy buffers it
        if min(positive.tolist()) <= 0.0:  # f_guess or f (s_k > 0)
            self._finish()  # raises or drops the extrapolation
            return
        np.log(logged, out=log_f)  # _finish, inlined
        np.multiply(f_guess, log_guess, out=g)

    def converged(self) -> bool:
        """Whether the last iterate's correction is below :attr:`ACCEPT`."""
        d = self._d
        return bool(d.dot(d) <= self._accept2)

    def refine(self) -> None:
        """Iterate the step to convergence (after :meth:`advance`)."""
        self._iterate()
        self._finish()

    def _iterate(self, max_iter: int = 30) -> None:
        """More chord iterations on the step's first iterate, with the Jacobian there."""
        f = self._f.copy()
        aero1 = np.append(self.aero, 1.0)
        if min(f.tolist()) > 0.0:
            self._refresh(f)  # the step needs a second iteration: the Jacobian has aged
        for _ in range(1, max_iter):
            if min(f.tolist()) <= 0.0:
                raise ValueError("quasi-static contact lost")
            f_new = self._P @ np.concatenate([f, f * np.log(f), aero1])
            d = f_new - f
            f = f_new
            if float(d @ d) <= self.ACCEPT**2:
                break
            self._refresh(f)
        else:
            raise RuntimeError(f"quasi-static equilibrium did not converge in {max_iter} iterations")
        self._f_guess += 4.0 * (f - self._f)  # the extrapolation from the accepted solution
        self._f[:] = f
        for s, view in zip(self._scales, self._scaled):
            view[:] = s * f
