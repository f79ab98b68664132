"""The 17-DOF elevator ride-vibration dynamics with Hertz contact stiffness.

:class:`ElevatorDynamics` combines :class:`~components.model.ElevatorModel`,
the Hertz contact law and the Newmark stepper. Three stiffness modes:

``fixed``
    ``k_c,i = k_c(F_pre)`` for all rollers: the paper's baseline.
``quasi_static``
    The paper's time-varying model: at every step the contact forces ``f_i``
    of the static equilibrium under the current aero load are found (with the
    nonlinear Hertz law), and ``k_c,i(t) = k_c(f_i(t))`` (secant) enters the
    linear dynamic model.
``nonlinear``
    The contact force follows the instantaneous compression through the
    inverse Hertz law, ``f_i = F(delta_0 + s_i (q_i - e_i))`` with lift-off
    (``f_i = 0``) when the compression reaches zero; Newton iterations per step.

The state at rest ``q = 0`` is the preloaded equilibrium (every roller at
``F_pre``). Loads passed to :meth:`ElevatorDynamics.step` are those at the END
of the step (Newmark needs ``F(t + dt)``).
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np

from components.contact import HertzLineContact
from components.model import DEFAULT_VARIANT, N_CAR, N_DOF, N_ROLLER, ElevatorModel, ModelVariant
from components.newmark import BlockSolver, NewmarkCoefficients, NewmarkState, NewmarkStepper
from components.params import DEFAULT_PARAMS, ElevatorParams
from components.statics import CondensedStatics, StaticTracker
from components.transition import N_INPUT, N_STATE, NewmarkTransition

log = logging.getLogger(__name__)

STIFFNESS_MODES = ("fixed", "quasi_static", "nonlinear")
OUTPUT_NAMES: tuple[str, ...] = (
    ("a_cx", "a_cy", "alpha_x", "alpha_y", "alpha_z", "x_cf", "y_cf", "theta_x", "theta_y", "theta_z")
    + tuple(f"f_c{i}" for i in range(1, N_ROLLER + 1))
    + tuple(f"k_c{i}" for i in range(1, N_ROLLER + 1))
)
N_OUTPUTS = len(OUTPUT_NAMES)


def stiffness_mode_name(mode: str | int) -> str:
    """Normalize a stiffness mode given by name or FMU integer code (0, 1, 2)."""
    if isinstance(mode, (int, np.integer)) and not isinstance(mode, bool):
        if 0 <= mode < len(STIFFNESS_MODES):
            return STIFFNESS_MODES[mode]
    elif mode in STIFFNESS_MODES:
        return str(mode)
    raise ValueError(f"stiffness_mode must be one of {STIFFNESS_MODES} or 0..2, got {mode!r}")


class ContactSet:
    """The 12 roller contacts of a model: Hertz law, preload and facing.

    Parameters
    ----------
    model : ElevatorModel
        Supplies the facing and parameters.
    """

    def __init__(self, model: ElevatorModel) -> None:
        p = model.params
        self.law = HertzLineContact.from_material(p.E_r, p.nu_r, p.l_g, p.R_g)
        self.F_pre = p.F_pre
        self.facing = model.facing
        self.delta0 = float(self.law.deflection(p.F_pre))
        self.k_pre = float(self.law.secant_stiffness(p.F_pre))

    def forces(self, compression: np.ndarray) -> np.ndarray:
        """Contact forces ``f`` (12,) [N] for compression changes (12,) [m] from the preload; 0 on lift-off."""
        return self.law.force_from_deflection(self.delta0 + compression)

    def secant(self, f: np.ndarray) -> np.ndarray:
        """Secant stiffness (..., 12) [N/m]; 0 for rollers that lost contact."""
        f = np.asarray(f, dtype=float)
        k = np.zeros_like(f)
        on = f > 0
        k[on] = self.law.secant_stiffness(f[on])
        return k

    def restoring(self, compression: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Roller-DOF restoring force beyond the preload and its tangent.

        Returns
        -------
        g : ndarray (12,) [N]
            ``s_i (f_i - F_pre)``: the rail's push on roller ``i`` (sign of ``+q_i``).
        k_t : ndarray (12,) [N/m]
            ``d g_i / d q_i`` (0 on lift-off).
        f : ndarray (12,) [N]
            Contact forces.
        """
        f, k_t = self.law.force_and_tangent(self.delta0 + compression)
        return self.facing * (f - self.F_pre), k_t, f


# The linear modes' step buffer: [y | d | X0 | u | tracker's remaining entries]; the state is
# X = X0 + Y y (X0 before the roller correction y, which the next step's product applies)
_Y = slice(0, N_ROLLER)
_D = slice(N_ROLLER, 2 * N_ROLLER)
_X = slice(2 * N_ROLLER, 2 * N_ROLLER + N_STATE)
_U = slice(_X.stop, _X.stop + N_INPUT)
_TRACKER_SKIP = N_ROLLER  # the tracker's buffer starts at aero; e is skipped
_Z_SIZE = _U.start + 5 + _TRACKER_SKIP + 1 + 9 * N_ROLLER  # StaticTracker: 5 slots, 2 scaled, d, spare


class _LinearConstants:
    """Matrices and constants of the linear modes' one-run step (``ElevatorDynamics._step_linear``).

    The stiffness factor ``c = D / (1 + D h)`` of the transition, ``D = k - k_ref`` with the
    secant ``k = A / (L - ln f)`` (``HertzLineContact.secant_stiffness``, ``L = 1 + ln c_lim``),
    is ``c = (a_n ln f + b_n) / (a_d ln f + b_d)`` with ``a_n = k_ref``, ``b_n = A - k_ref L``,
    ``a_d = h k_ref - 1``, ``b_d = h b_n + L``; so ``c = rho ln(sigma_n f) / ln(sigma_d f)`` with
    ``rho = a_n / a_d`` and ``sigma = exp(b / a)``: one division of two logarithms the tracker
    provides. The step works with ``c / rho`` and absorbs ``rho`` into ``d`` and ``H_off``.
    """

    def __init__(self, dyn: "ElevatorDynamics") -> None:
        tr, law = dyn.transition, dyn.contacts.law
        A, L, k_ref, h = law._A, dyn.statics.log_c + 1.0, tr.k_ref, tr.h
        a_n, b_n = k_ref, A - k_ref * L
        a_d, b_d = h * k_ref - 1.0, h * b_n + L
        self.rho = a_n / a_d
        self.rho_max2 = float(np.max(self.rho**2))
        self.sigma = (np.exp(b_n / a_n), np.exp(b_d / a_d))
        self.A = A
        self.L_k = L + np.log(self.sigma[0])  # k = A / (L_k - ln(sigma_n f))
        T0d = tr.T0d  # [T0; gain E_e - T0_qr]
        # [d, X0] of the next step from [X, u] (no correction pending) or from [y, d, X0, u] (X = X0 + Y y)
        self.map = np.ascontiguousarray(np.vstack([self.rho[:, None] * T0d[N_STATE:], T0d[:N_STATE]]))
        self.map_y = np.ascontiguousarray(np.hstack([self.map[:, :N_STATE] @ tr.Y, np.zeros((len(self.map), N_ROLLER)),
                                                     self.map]))
        # X = X0 + Y y from [y, d, X0], and the rows of it the outputs read
        self.X_map = np.hstack([tr.Y, np.zeros((N_STATE, N_ROLLER)), np.eye(N_STATE)])
        self.car_map = np.ascontiguousarray(self.X_map[np.r_[2 * N_DOF:2 * N_DOF + N_CAR, 0:N_CAR]])
        self.q_r_map = np.ascontiguousarray(self.X_map[N_CAR:N_DOF])
        # y <- (c / rho) (d - rho H_off y) as one product on [y, d]
        self.G = np.ascontiguousarray(np.hstack([-self.rho[:, None] * tr.H_off, np.eye(N_ROLLER)]))
        self.Y = tr.Y
        self.sweeps_for_norm2 = tr.sweeps_for_norm2
        # |c / rho|^2 up to which one sweep reaches round-off (|c| <= max|rho| |c / rho|)
        self.cc_one_sweep = tr.norm2_for_sweeps(1) / self.rho_max2


class ElevatorDynamics:
    """Car--roller dynamics of the 17-DOF model, stepped with Newmark-beta.

    The linear modes (``fixed``, ``quasi_static``) step in transition-matrix form
    (:class:`~components.transition.NewmarkTransition`: one matrix-vector product
    per step, plus a roller-diagonal correction when ``k_c`` differs from the
    preload's) and track the quasi-static equilibrium condensed to the car's 5
    DOFs (:class:`~components.statics.StaticTracker`: one more product and one
    ``log`` per step). Both work on one buffer, laid out so that each product's
    result lands where the next one reads it (the per-call cost of NumPy, not the
    flops, dominates at this size): a quasi-static step is about ten NumPy calls,
    a fixed one a copy and a product. ``k_c``, ``f_c`` and the outputs are
    computed when read. The nonlinear mode uses
    :class:`~components.newmark.NewmarkStepper` with Newton iterations.

    Parameters
    ----------
    params : ElevatorParams
        Structural parameters.
    dt : float [s]
        Newmark step.
    stiffness_mode : str or int
        ``"fixed"`` (0), ``"quasi_static"`` (1) or ``"nonlinear"`` (2).
    beta, gamma : float
        Newmark parameters (average acceleration by default).
    variant : ModelVariant
        The paper's printed excitation signs / matrices instead of the Lagrangian ones.
    """

    def __init__(self, params: ElevatorParams = DEFAULT_PARAMS, dt: float = 1e-3,
                 stiffness_mode: str | int = "fixed", beta: float = 0.25, gamma: float = 0.5,
                 variant: ModelVariant = DEFAULT_VARIANT) -> None:
        self.model = ElevatorModel(params, variant)
        self.contacts = ContactSet(self.model)
        self.mode = stiffness_mode_name(stiffness_mode)
        self.dt, self.beta, self.gamma = float(dt), float(beta), float(gamma)
        self.coeffs = NewmarkCoefficients(self.dt, self.beta, self.gamma)
        self._idx = np.arange(N_CAR, N_DOF)
        self._diag_flat = self._idx * (N_DOF + 1)
        self._stepper: NewmarkStepper | None = None
        self._transition: NewmarkTransition | None = None
        self._statics: CondensedStatics | None = None
        self._started = False
        self._e = np.zeros(N_ROLLER)
        self._q_static = np.zeros(N_DOF)
        self._q_static_prev = np.zeros(N_DOF)
        self._n = 0
        self._t0 = 0.0
        # linear modes: one buffer z = [y | d | X | u | tracker] (see _LAYOUT); a step is the product
        # z[d, X] = map @ z[X, u] with X = [q, v, a] and u = [aero, e] at the end of the step,
        # d = rho (gain e - q_r0) driving the correction y for k_c != k_ref, and the tracker's
        # product on z[u, tracker] (its aero is ours)
        self._z = np.zeros(_Z_SIZE)
        self._rows, self._cols = self._z[_D.start:_X.stop], self._z[_X.start:_U.stop]
        self._cols_y = self._z[:_U.stop]
        self._y, self._yd = self._z[_Y], self._z[_Y.start:_D.stop]
        self._d, self._X0, self._u = self._z[_D], self._z[_X], self._z[_U]
        self._state_src = self._z[:_X.stop]  # [y, d, X0]
        self._e_in = self._u[5:]
        # the printed excitation signs act as a rail s_e e on the contact force too (ElevatorModel.compression)
        self._e_signs = None if self.model.variant.excitation_signs == "potential" else self.model.excitation_signs
        self._hy = np.zeros(N_ROLLER)
        self._c: np.ndarray | None = None  # scaled stiffness factor c / rho of the transition (None: k_ref)
        self._sweeps = 0
        self._aero_last: list[float] | None = None
        self._tracker: StaticTracker | None = None
        # contact stiffness: an array, or None while it follows the tracker's ln f (computed when read)
        self._k: np.ndarray | None = np.full(N_ROLLER, self.contacts.k_pre)
        self._k_read: np.ndarray | None = None
        self._f_read: np.ndarray | None = None  # f_c of the current step once computed
        self._f_nonlinear = np.full(N_ROLLER, self.contacts.F_pre)
        self._consts: _LinearConstants | None = None
        self._hot: tuple = ()  # the correction step's arrays (bound once)
        self._tracked: tuple = ()  # the tracker's ln(s_n f), ln(s_d f), c and check (bound once)
        self._quasi_static = self.mode == "quasi_static"
        self._linear_started = False  # initialized in a linear mode

    @property
    def transition(self) -> NewmarkTransition:
        """Transition matrices of the linear modes (built on first use)."""
        if self._transition is None:
            self._transition = NewmarkTransition(self.model, self.coeffs, np.full(N_ROLLER, self.contacts.k_pre))
        return self._transition

    @property
    def statics(self) -> CondensedStatics:
        """The condensed quasi-static contact solver."""
        if self._statics is None:
            self._statics = CondensedStatics(self.model, self.contacts.law, self.contacts.F_pre)
        return self._statics

    # -- contact laws -------------------------------------------------------------
    def _internal_force(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Nonlinear contact force on all DOFs for the current excitation ``self._e``."""
        g_r, k_t, _ = self.contacts.restoring(self.model.compression(q, self._e))
        g = np.zeros(N_DOF)
        g[N_CAR:] = g_r
        dg = np.zeros(N_DOF * N_DOF)
        dg[self._diag_flat] = k_t  # the rollers' diagonal (cheaper than dg[idx, idx])
        return g, dg.reshape(N_DOF, N_DOF)

    def static_contact_forces(self, aero: np.ndarray, tol: float = 1e-9, max_iter: int = 50) -> np.ndarray:
        """Contact forces (12,) [N] of the static equilibrium under ``aero`` (5,), rail at rest.

        Condensed Newton (:class:`~components.statics.CondensedStatics`) from the
        linearized solution; where a contact is lost it falls back to Newton on the
        full 17-DOF model with the lift-off law, to a force residual of ``tol`` [N].
        """
        try:
            return self.statics.solve(np.asarray(aero, dtype=float), max_iter=max_iter)[1]
        except ValueError:
            return self._static_full(np.asarray(aero, dtype=float), tol, max_iter)

    def _static_full(self, aero: np.ndarray, tol: float, max_iter: int) -> np.ndarray:
        """Static equilibrium on the full model (handles lift-off: ``f = 0``)."""
        K_s = self.model.K_s
        F = self.model.load(aero, np.zeros(N_ROLLER), np.zeros(N_ROLLER))
        e0 = np.zeros(N_ROLLER)
        q = 2.0 * self._q_static - self._q_static_prev
        for _ in range(max_iter):
            g_r, k_t, f = self.contacts.restoring(self.model.compression(q, e0))
            r = F - K_s @ q
            r[N_CAR:] -= g_r
            if np.max(np.abs(r)) <= tol:
                self._q_static_prev, self._q_static = self._q_static, q
                return f
            J = K_s.copy()
            J[self._idx, self._idx] += k_t
            q = q + BlockSolver(J, N_CAR).solve(r)
        raise RuntimeError(f"static contact equilibrium under aero loads {aero} did not converge")

    # -- quasi-static stiffness -------------------------------------------------------
    def _constants(self) -> _LinearConstants:
        """The linear modes' step constants (built on first use, with the step's bound arrays)."""
        if self._consts is None:
            lin = self._consts = _LinearConstants(self)
            self._hot = (lin.map_y, self._cols_y, self._rows, self._y, self._yd, self._hy, lin.G, self._d)
        return self._consts

    def _new_tracker(self) -> StaticTracker:
        """The tracker on the step buffer (its aero is ours, its spare entries hold c)."""
        lin = self._constants()
        tracker = self._tracker = StaticTracker(self.statics, lin.sigma, self._z[_U.start:], _TRACKER_SKIP,
                                                weight=lin.cc_one_sweep**0.5 / StaticTracker.ACCEPT)
        logs = tracker.log_scaled
        self._tracked = (logs[:N_ROLLER], logs[N_ROLLER:], tracker.spare, tracker.check)
        return tracker

    def _restart_static(self, aero: np.ndarray) -> None:
        """Solve from scratch; track from this solution while every contact holds (else k_c fixed here)."""
        f = self.static_contact_forces(aero)
        if min(f.tolist()) > 0.0:
            try:
                f = self.statics.solve(aero)[1]  # the tracker starts from the condensed solution
            except ValueError:  # no condensed start in contact (next to lift-off): keep the full one
                pass
            else:
                tracker = self._tracker if self._tracker is not None else self._new_tracker()
                tracker.reset(f)
                self._factor_from_tracker()  # the reset's check is 0: one sweep or as c needs
                return
        else:
            log.warning("quasi-static contact lost on rollers %s", list(np.flatnonzero(f <= 0) + 1))
        self._tracker = None
        self._set_stiffness(self.contacts.secant(f))

    def _quasi_static_factor(self) -> None:
        """k_c and the transition factor under the aero load in the input buffer."""
        tracker = self._tracker
        if tracker is not None:
            try:
                tracker.advance()
                log_n, log_d, c, check = self._tracked
                np.divide(log_n, log_d, out=c)  # _factor_from_tracker's usual case, inlined
                if check.dot(check) <= self._consts.cc_one_sweep:
                    self._c, self._k, self._sweeps = c, None, 1
                else:
                    self._factor_from_tracker()
                return
            except (ValueError, RuntimeError, np.linalg.LinAlgError):
                pass  # contact lost or no convergence: solve from scratch
        aero = self._u[:5].copy()
        key = aero.tolist()
        if key != self._aero_last or self._tracker is not None:
            self._aero_last = key
            self._restart_static(aero)

    def _factor_from_tracker(self) -> None:
        """The scaled transition factor ``c / rho`` from the tracker's first iterate (k_c follows when read).

        ``c`` goes to the tracker's spare entries: one dot product of ``[w d, c]`` tells
        that the iterate is accepted and one correction sweep suffices (the usual case).
        """
        tracker, lin = self._tracker, self._consts
        logs = tracker.log_scaled
        self._c = c = np.divide(logs[:N_ROLLER], logs[N_ROLLER:], out=tracker.spare)
        self._k = None
        check = tracker.check
        if check.dot(check) <= lin.cc_one_sweep:
            self._sweeps = 1
            return
        if not tracker.converged():
            tracker.refine()
            np.divide(logs[:N_ROLLER], logs[N_ROLLER:], out=c)
        cc = c.dot(c)
        self._sweeps = 1 if cc <= lin.cc_one_sweep else lin.sweeps_for_norm2(cc * lin.rho_max2)

    def _set_stiffness(self, k: np.ndarray) -> None:
        """Step with the contact stiffness ``k`` (12,) [N/m] (no correction at ``k_ref``)."""
        tr = self.transition
        if self._c is not None:  # apply the pending correction: X0 = X, y = 0
            self._X0[:] = self._consts.X_map.dot(self._state_src)
            self._y[:] = 0.0
        self._k = np.array(k, dtype=float)
        if np.array_equal(self._k, tr.k_ref):
            self._c, self._sweeps = None, 0
        else:
            c = tr.stiffness_factor(self._k)
            self._sweeps = tr.sweeps(c)
            self._c = c / self._constants().rho

    # -- contact outputs ------------------------------------------------------------
    @property
    def k_c(self) -> np.ndarray:
        """Contact stiffness (12,) [N/m] at the current step (0 for rollers without contact)."""
        if self.mode == "nonlinear":
            return self.contacts.secant(self._f_nonlinear)
        if self._k is not None:
            return self._k
        if self._k_read is None:  # quasi-static: the secant of the tracked forces
            lin = self._constants()
            self._k_read = lin.A / (lin.L_k - self._tracker.log_scaled[:N_ROLLER])
        return self._k_read

    @property
    def f_c(self) -> np.ndarray:
        """Contact forces (12,) [N] at the current step: ``F_pre + k_c s (q_r - s_e e)`` (linear modes)."""
        if self.mode == "nonlinear":
            return self._f_nonlinear
        if self._f_read is None:
            q_r = self._consts.q_r_map.dot(self._state_src)
            e = self._e_in if self._e_signs is None else self._e_signs * self._e_in
            self._f_read = self.contacts.F_pre + self.k_c * (self.model.facing * (q_r - e))
        return self._f_read

    # -- public stepping ------------------------------------------------------------
    def initialize(self, loads: np.ndarray, e: np.ndarray, t0: float = 0.0) -> None:
        """Start at rest (preloaded equilibrium) at ``t0`` [s] with consistent acceleration.

        Parameters
        ----------
        loads : ndarray (5,) [N, N, N.m, N.m, N.m]
            Aero loads at ``t0`` in ``AERO_NAMES`` order.
        e : ndarray (12,) [m]
            Rail irregularity at ``t0``.
        """
        loads, e = self._check(loads, e)
        self._q_static = np.zeros(N_DOF)
        self._q_static_prev = np.zeros(N_DOF)
        self._aero_last = None
        self._e = e
        self._t0, self._n, self._started = float(t0), 0, True
        self._linear_started = self.mode != "nonlinear"
        self._k_read = self._f_read = None
        zero = np.zeros(N_DOF)
        if self.mode == "nonlinear":
            self._stepper = NewmarkStepper(self.model.M, self.model.C, self.model.K_s, self.dt, q0=zero, v0=zero,
                                           F0=self.model.load(loads, np.zeros(N_ROLLER), e), beta=self.beta,
                                           gamma=self.gamma, t0=t0, n_block=N_CAR,
                                           internal_force=self._internal_force)
            self._update_nonlinear_outputs()
            return
        self._constants()
        self._set_stiffness(np.full(N_ROLLER, self.contacts.k_pre))
        self._u[:5], self._u[5:] = loads, e
        if self.mode == "quasi_static":
            self._restart_static(loads)
        self._X0[:] = self.transition.initial_state(loads, e, self.k_c)

    def step(self, loads_next: np.ndarray, e_next: np.ndarray) -> NewmarkState:
        """Advance one step ``dt`` with the loads (5,) and excitation (12,) at ``t + dt``."""
        self.advance(loads_next, e_next)
        return self.state

    def advance(self, loads_next: np.ndarray, e_next: np.ndarray, check: bool = True) -> None:
        """:meth:`step` without building the returned state (see also :meth:`advance_inputs`).

        ``check=False`` skips the input checks: only for float arrays of the right shapes
        whose finiteness the caller has checked (the FMU checks its inputs itself).
        """
        self._require_started()
        if check:
            loads_next, e_next = self._check(loads_next, e_next)
        if self.mode == "nonlinear":
            self._e = e_next
            self._stepper.step(self.model.load(loads_next, np.zeros(N_ROLLER), e_next))
            self._update_nonlinear_outputs()
            return
        u = self._u
        u[:5], u[5:] = loads_next, e_next
        self._step_linear()

    def advance_inputs(self, u: np.ndarray) -> None:
        """:meth:`advance` from ``u = [loads (5), e (12)]`` (17,) at ``t + dt``, unchecked.

        The FMU's per-step call: ``u`` is a float64 array of finite values (copied).
        """
        if not self._linear_started:
            self.advance(u[:5], u[5:].copy(), check=False)
            return
        self._u[:] = u  # one write for loads and excitation
        self._step_linear()

    def _step_linear(self) -> None:
        """Linear modes: step ``z = [y, d, X0, u_{n+1}]`` to the next ``[y, d, X0]``."""
        if self._quasi_static:
            self._quasi_static_factor()
        c = self._c
        if c is None:  # no correction (y = 0)
            self._consts.map.dot(self._cols, self._rows)  # [d, X0]; output overlapping input: numpy buffers it
        else:  # the roller correction y (module docstring of components.transition)
            map_y, cols_y, rows, y, yd, hy, G, d = self._hot
            map_y.dot(cols_y, rows)  # applies the last step's y
            np.multiply(c, d, out=y)
            for _ in range(self._sweeps):
                G.dot(yd, hy)  # d - rho H_off y
                np.multiply(c, hy, out=y)
        self._k_read = self._f_read = None
        self._n += 1

    def _update_nonlinear_outputs(self) -> None:
        self._f_nonlinear = self.contacts.forces(self.model.compression(self._stepper.state.q, self._e))

    def set_contact_stiffness(self, k_c: np.ndarray) -> None:
        """Fixed mode: use the contact stiffness ``k_c`` (12,) [N/m] from the next step on."""
        if self.mode != "fixed":
            raise ValueError(f"set_contact_stiffness needs stiffness_mode 'fixed', not {self.mode!r}")
        self._set_stiffness(k_c)
        self._f_read = None

    @staticmethod
    def _check(loads: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if type(loads) is not np.ndarray or loads.dtype != np.float64:
            loads = np.asarray(loads, dtype=float)
        if type(e) is not np.ndarray or e.dtype != np.float64:
            e = np.asarray(e, dtype=float)
        if loads.shape != (5,):
            raise ValueError(f"loads must have shape (5,), got {loads.shape}")
        if e.shape != (N_ROLLER,):
            raise ValueError(f"e must have shape (12,), got {e.shape}")
        # one reduction for both (|x| < 1e150 keeps the squares finite)
        if not math.isfinite(float(np.dot(loads, loads)) + float(np.dot(e, e))):
            raise ValueError("loads and e must be finite")
        return loads, e

    def _require_started(self) -> None:
        if not self._started:
            raise RuntimeError("ElevatorDynamics.initialize() must be called before stepping")

    @property
    def n(self) -> int:
        """Step index since :meth:`initialize`."""
        self._require_started()
        return self._stepper.n if self.mode == "nonlinear" else self._n

    @property
    def t(self) -> float:
        """Time ``t0 + n dt`` [s]."""
        return self._t0 + self.n * self.dt

    @property
    def state(self) -> NewmarkState:
        """Current Newmark state (q, v, a : ndarray (17,), copies)."""
        self._require_started()
        if self.mode == "nonlinear":
            return self._stepper.state
        X = self._consts.X_map.dot(self._state_src)
        return NewmarkState(self._n, X[:N_DOF], X[N_DOF:2 * N_DOF], X[2 * N_DOF:N_STATE])

    def car_outputs(self) -> list[float]:
        """The first 10 outputs (car accelerations and displacements), as floats."""
        if self.mode == "nonlinear":
            s = self._stepper.state
            return s.a[:N_CAR].tolist() + s.q[:N_CAR].tolist()
        if self._c is None:  # no correction pending: X = X0
            X0 = self._X0
            return X0[2 * N_DOF:2 * N_DOF + N_CAR].tolist() + X0[:N_CAR].tolist()
        return self._consts.car_map.dot(self._state_src).tolist()

    def outputs(self) -> np.ndarray:
        """Outputs (``N_OUTPUTS``,) in :data:`OUTPUT_NAMES` order.

        Car accelerations [m/s2, rad/s2], car displacements [m, rad], contact forces [N]
        and contact stiffnesses [N/m].
        """
        if self.mode == "nonlinear":
            s = self.state
            return np.concatenate([s.a[:N_CAR], s.q[:N_CAR], self.f_c, self.k_c])
        return np.concatenate([self._consts.car_map.dot(self._state_src), self.f_c, self.k_c])

    # -- state save/restore -----------------------------------------------------------
    def get_state(self) -> dict[str, Any]:
        """Everything needed to resume exactly (plain numpy arrays and scalars)."""
        self._require_started()
        state: dict[str, Any] = {"mode": self.mode}
        if self.mode == "nonlinear":
            st = self._stepper
            state.update(n=st.state.n, q=st.state.q.copy(), v=st.state.v.copy(), a=st.state.a.copy(), t0=st.t0,
                         e=self._e.copy(), f_c=self._f_nonlinear.copy())
        else:
            state.update(n=self._n, t0=self._t0, z=self._z.copy(),
                         k=None if self._k is None else self._k.copy(),
                         c=None if self._c is None else self._c.copy(), sweeps=self._sweeps,
                         aero_last=None if self._aero_last is None else list(self._aero_last),
                         static=None if self._tracker is None else self._tracker.get_state())
        return state

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore a state produced by :meth:`get_state` of an identically configured instance."""
        self._require_started()
        if state.get("mode") != self.mode:
            raise ValueError(f"state of stiffness_mode {state.get('mode')!r} cannot be restored into {self.mode!r}")
        if self.mode == "nonlinear":
            self._e = np.array(state["e"], float)
            self._f_nonlinear = np.array(state["f_c"], float)
            st = self._stepper
            st.t0 = float(state["t0"])
            st.state = NewmarkState(int(state["n"]), np.array(state["q"], float), np.array(state["v"], float),
                                    np.array(state["a"], float))
            return
        self._n, self._t0 = int(state["n"]), float(state["t0"])
        self._z[:] = state["z"]
        self._k = None if state["k"] is None else np.array(state["k"], float)
        if state["c"] is None:
            self._c = None
        else:
            self._c = np.array(state["c"], float)
        self._sweeps = int(state["sweeps"])
        self._aero_last = None if state["aero_last"] is None else list(state["aero_last"])
        self._k_read = self._f_read = None
        if state["static"] is None:
            self._tracker = None
        else:
            tracker = self._tracker if self._tracker is not None else self._new_tracker()
            tracker.set_state(state["static"])
