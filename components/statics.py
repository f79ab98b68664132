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

import numpy as np
from scipy.linalg import lapack

from components.contact import HertzLineContact
from components.model import N_CAR, ElevatorModel

#: Newton stops once a correction is below this [N]: the next error is ~1e-3/N * corr**2
_SMALL_CORRECTION = 1e-4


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
        # constants of the one-run Newton step (newton_step1)
        self._GsT = np.ascontiguousarray(self.Gs.T)
        self._r2_lin = self.inv_A + self.K_rr_inv
        self._r2_const = self.delta0 + self.F_pre * self.K_rr_inv
        self._r1_const = self.F_pre * self.Gs.sum(axis=0)
        self._has_S0 = bool(np.any(self.S0 != 0.0))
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

    def newton_step1(self, aero: np.ndarray, q: np.ndarray, f: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, float]:
        """:meth:`newton_step` for one state (aero (5,), q (5,), f (12,)), with fewer NumPy calls."""
        t = (self.log_c - np.log(f)) * self.inv_A
        r2 = f * (t + self._r2_lin) - self._r2_const + self.Gs @ q
        winv = 1.0 / (t + self.K_rr_inv)
        r1 = self.B_c @ aero - self._r1_const + f @ self.Gs
        if self._has_S0:
            r1 -= self.S0 @ q
        Gw = self.Gs * winv[:, None]
        J = self._GsT @ Gw
        if self._has_S0:
            J += self.S0
        _, dq, info = lapack.dposv(J, r1 - r2 @ Gw)
        if info != 0:
            raise np.linalg.LinAlgError(f"quasi-static Jacobian not positive definite (info={info})")
        df = (r2 + self.Gs @ dq) * -winv
        size = max(float(df @ df), float(r1 @ r1)) ** 0.5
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


class StaticTracker:
    """Quasi-static contact forces along a run, one load at a time (the FMU's path).

    The load changes little from step to step, so each solution starts from a
    quadratic extrapolation of the last three and is corrected by chord
    iterations, ``x <- P @ [x, f ln f, aero, 1]`` (one matrix-vector product:
    the only nonlinearity of the condensed equations is ``f ln f``), with the
    Jacobian of a recent solution. The Jacobian is refreshed when a step needs
    more than two iterations, so the contraction stays ~1e-4 and the accepted
    solution is within ~1e-12 N of the root.

    Parameters
    ----------
    statics : CondensedStatics
        The condensed equations.
    """

    #: accept once a chord correction is below this [N, m]: the remaining error is ~1e-4 of it
    ACCEPT = 1e-7

    def __init__(self, statics: CondensedStatics) -> None:
        self.statics = st = statics
        n = N_CAR + st.Gs.shape[0]
        self._n = n
        self._buf = np.zeros(n + st.Gs.shape[0] + 6)
        self._buf[-1] = 1.0
        self._lin = np.block([[-st.S0, st.Gs.T], [st.Gs, np.diag(st.inv_A * (1.0 + st.log_c) + st.K_rr_inv)]])
        self._b_aero = np.vstack([st.B_c, np.zeros((st.Gs.shape[0], 5))])
        self._b0 = np.concatenate([-st._r1_const, -st._r2_const])
        self._P: np.ndarray | None = None
        self.history: list[np.ndarray] = []
        self.refreshes = 0

    def reset(self, x: np.ndarray) -> None:
        """Start tracking from the solution ``x = [q_c, f]`` (17,)."""
        self.history = [x, x, x]
        self._refresh(x)

    def get_state(self) -> dict:
        """History and chord matrix (restoring them resumes bit for bit)."""
        return {"history": np.array(self.history), "P": self._P.copy()}

    def set_state(self, state: dict) -> None:
        """Restore :meth:`get_state`."""
        self.history = [np.array(x, float) for x in state["history"]]
        self._P = np.array(state["P"], float)

    def _refresh(self, x: np.ndarray) -> None:
        st, n = self.statics, self._n
        f = x[N_CAR:]
        N = np.zeros((n, f.size))
        N[N_CAR:] = st.inv_A * np.eye(f.size)
        J = self._lin.copy()
        J[N_CAR:, N_CAR:] -= np.diag(st.inv_A * (1.0 + np.log(f)))  # d(inv_A f ln f)/df
        Jinv = np.linalg.inv(J)
        self._P = np.hstack([np.eye(n) - Jinv @ self._lin, Jinv @ N, -Jinv @ self._b_aero,
                             -(Jinv @ self._b0)[:, None]])
        self.refreshes += 1

    def solve(self, aero: np.ndarray, max_iter: int = 30) -> np.ndarray:
        """``x = [q_c (5), f (12)]`` of the equilibrium under ``aero`` (5,); appends it to the history.

        ``ValueError`` if a contact force leaves ``(0, force_limit)`` (contact lost).
        """
        x2, x1, x0 = self.history
        x = 3.0 * (x0 - x1) + x2
        buf, n = self._buf, self._n
        m = x.size - N_CAR
        buf_x, buf_flnf = buf[:n], buf[n:n + m]
        buf[-6:-1] = aero
        multiply, log = np.multiply, np.log
        for it in range(max_iter):
            f = x[N_CAR:]
            if min(f.tolist()) <= 0.0:
                raise ValueError("quasi-static contact lost")
            buf_x[:] = x
            multiply(f, log(f), out=buf_flnf)
            x_new = self._P @ buf
            d = x_new - x
            x = x_new
            if float(d @ d) <= self.ACCEPT**2:
                break
            if it >= 1:
                self._refresh(x)
        else:
            raise RuntimeError(f"quasi-static equilibrium did not converge in {max_iter} iterations")
        self.history = [x1, x0, x]
        return x
