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
from typing import Any

import numpy as np

from components.contact import HertzLineContact
from components.model import DEFAULT_VARIANT, N_CAR, N_DOF, N_ROLLER, ElevatorModel, ModelVariant
from components.newmark import BlockSolver, NewmarkState, NewmarkStepper
from components.params import DEFAULT_PARAMS, ElevatorParams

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
        """Secant stiffness (12,) [N/m]; 0 for rollers that lost contact."""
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


class ElevatorDynamics:
    """Car--roller dynamics of the 17-DOF model, stepped with Newmark-beta.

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
        self._idx = np.arange(N_CAR, N_DOF)
        self._stepper: NewmarkStepper | None = None
        self._e = np.zeros(N_ROLLER)
        self._q_static = np.zeros(N_DOF)
        self._q_static_prev = np.zeros(N_DOF)
        self.k_c = np.full(N_ROLLER, self.contacts.k_pre)
        self.f_c = np.full(N_ROLLER, self.contacts.F_pre)

    # -- contact laws -------------------------------------------------------------
    def _internal_force(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Nonlinear contact force on all DOFs for the current excitation ``self._e``."""
        g_r, k_t, _ = self.contacts.restoring(self.model.compression(q, self._e))
        g = np.zeros(N_DOF)
        g[N_CAR:] = g_r
        dg = np.zeros((N_DOF, N_DOF))
        dg[self._idx, self._idx] = k_t
        return g, dg

    def static_contact_forces(self, aero: np.ndarray, tol: float = 1e-9, max_iter: int = 50) -> np.ndarray:
        """Contact forces (12,) [N] of the static equilibrium under ``aero`` (5,), rail at rest.

        Solves ``K_s q + g(q) = B aero`` by Newton's method until the force
        residual is below ``tol`` [N]. Warm-started from the previous solution:
        one iteration per step while the load changes smoothly, none while it holds.
        """
        K_s = self.model.K_s
        F = self.model.load(aero, np.zeros(N_ROLLER), np.zeros(N_ROLLER))
        e0 = np.zeros(N_ROLLER)
        # linear predictor from the last two solutions: the load is smooth in time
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

    def _update_stiffness(self, aero: np.ndarray) -> None:
        if self.mode == "quasi_static":
            f_static = self.static_contact_forces(aero)
            if np.any(f_static <= 0):
                log.warning("quasi-static contact lost on rollers %s", list(np.flatnonzero(f_static <= 0) + 1))
            self.k_c = self.contacts.secant(f_static)

    def _linear_load(self, aero: np.ndarray, e: np.ndarray) -> np.ndarray:
        return self.model.load(aero, self.k_c, e)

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
        self.k_c = np.full(N_ROLLER, self.contacts.k_pre)
        self._update_stiffness(loads)
        self._e = e
        zero = np.zeros(N_DOF)
        if self.mode == "nonlinear":
            self._stepper = NewmarkStepper(self.model.M, self.model.C, self.model.K_s, self.dt, zero, zero,
                                           self.model.load(loads, np.zeros(N_ROLLER), e), self.beta,
                                           self.gamma, t0, N_CAR, self._internal_force)
        else:
            self._stepper = NewmarkStepper(self.model.M, self.model.C, self.model.K(self.k_c), self.dt, zero,
                                           zero, self._linear_load(loads, e), self.beta, self.gamma, t0, N_CAR)
        self._update_contact_outputs()

    def step(self, loads_next: np.ndarray, e_next: np.ndarray) -> NewmarkState:
        """Advance one step ``dt`` with the loads (5,) and excitation (12,) at ``t + dt``."""
        stepper = self._require_stepper()
        loads_next, e_next = self._check(loads_next, e_next)
        self._e = e_next
        if self.mode == "nonlinear":
            state = stepper.step(self.model.load(loads_next, np.zeros(N_ROLLER), e_next))
        elif self.mode == "quasi_static":
            self._update_stiffness(loads_next)
            state = stepper.step(self._linear_load(loads_next, e_next), self.model.K(self.k_c))
        else:
            state = stepper.step(self._linear_load(loads_next, e_next))
        self._update_contact_outputs()
        return state

    def _update_contact_outputs(self) -> None:
        q = self._require_stepper().state.q
        comp = self.model.compression(q, self._e)
        if self.mode == "nonlinear":
            self.f_c = self.contacts.forces(comp)
            self.k_c = self.contacts.secant(self.f_c)
        else:
            self.f_c = self.contacts.F_pre + self.k_c * comp

    @staticmethod
    def _check(loads: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        loads, e = np.asarray(loads, dtype=float), np.asarray(e, dtype=float)
        if loads.shape != (5,):
            raise ValueError(f"loads must have shape (5,), got {loads.shape}")
        if e.shape != (N_ROLLER,):
            raise ValueError(f"e must have shape (12,), got {e.shape}")
        if not (np.all(np.isfinite(loads)) and np.all(np.isfinite(e))):
            raise ValueError("loads and e must be finite")
        return loads, e

    def _require_stepper(self) -> NewmarkStepper:
        if self._stepper is None:
            raise RuntimeError("ElevatorDynamics.initialize() must be called before stepping")
        return self._stepper

    @property
    def n(self) -> int:
        """Step index since :meth:`initialize`."""
        return self._require_stepper().n

    @property
    def t(self) -> float:
        """Time ``t0 + n dt`` [s]."""
        return self._require_stepper().t

    @property
    def state(self) -> NewmarkState:
        """Current Newmark state (q, v, a : ndarray (17,))."""
        return self._require_stepper().state

    def outputs(self) -> np.ndarray:
        """Outputs (``N_OUTPUTS``,) in :data:`OUTPUT_NAMES` order.

        Car accelerations [m/s2, rad/s2], car displacements [m, rad], contact forces [N]
        and contact stiffnesses [N/m].
        """
        s = self.state
        return np.concatenate([s.a[:N_CAR], s.q[:N_CAR], self.f_c, self.k_c])

    # -- state save/restore -----------------------------------------------------------
    def get_state(self) -> dict[str, Any]:
        """Everything needed to resume exactly (plain numpy arrays and scalars)."""
        st = self._require_stepper()
        return {
            "n": st.state.n, "q": st.state.q.copy(), "v": st.state.v.copy(), "a": st.state.a.copy(),
            "t0": st.t0, "k_c": self.k_c.copy(), "f_c": self.f_c.copy(), "e": self._e.copy(),
            "q_static": self._q_static.copy(), "q_static_prev": self._q_static_prev.copy(), "K": st.K.copy(),
        }

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore a state produced by :meth:`get_state` of an identically configured instance."""
        st = self._require_stepper()
        st.t0 = float(state["t0"])
        st._set_stiffness(np.array(state["K"], dtype=float))
        st.state = NewmarkState(int(state["n"]), np.array(state["q"], float), np.array(state["v"], float),
                                np.array(state["a"], float))
        self.k_c = np.array(state["k_c"], float)
        self.f_c = np.array(state["f_c"], float)
        self._e = np.array(state["e"], float)
        self._q_static = np.array(state["q_static"], float)
        self._q_static_prev = np.array(state["q_static_prev"], float)
