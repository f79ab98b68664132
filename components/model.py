"""The 17-DOF car--roller model built from a geometry table.

DOFs ``q = [x_cf, y_cf, theta_x, theta_y, theta_z, x1, y2, x3, x4, y5, x6, x7,
y8, x9, x10, y11, x12]`` (seed Eq. A1). The car (car + frame, one body) has 5
DOFs; each of the 12 rollers one, along its own contact normal.

The matrices are derived from the Lagrangian of the seed paper's Appendix
(Eqs. A3--A5), not typed from its printed K and C (which contain typos). Each
roller ``i`` is tied to its attachment point on the frame,
``u_i = G_i . q_car`` (Appendix A4), by the suspension spring ``k_s`` and
damper ``c_gf``, and to the rail by the contact spring ``k_c,i`` acting on
``q_i - e_i``::

    V   = sum_i 1/2 k_s (u_i - q_i)^2 + 1/2 k_c,i (q_i - e_i)^2
    Psi = sum_i 1/2 c_gf (du_i - dq_i)^2

so with the relative-displacement map ``d = A q``, ``A = [G, -I]`` (12 x 17)::

    K = k_s A^T A + P^T diag(k_c) P,   C = c_gf A^T A,   F = B f_aero + P^T diag(k_c) e

where ``P`` (12 x 17) picks the roller DOFs and ``B`` (17 x 5) puts the aero
loads on the car DOFs. The roller preload is internal (opposing rollers cancel
on the car) and balanced by the pre-compressed springs, so ``q = 0`` is the
preloaded equilibrium; the contact force of roller ``i`` is
``f_i = F_pre + s_i k_c,i (q_i - e_i)``, with the facing ``s_i = +1`` for rollers
whose contact a positive displacement compresses (2, 3, 6, 7, 8, 10) and
``-1`` for the others (1, 4, 5, 9, 11, 12), so ``+F_hx`` loads 3/6/7/10.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from components.params import DEFAULT_PARAMS, ElevatorParams

N_CAR = 5
N_ROLLER = 12
N_DOF = N_CAR + N_ROLLER
DOF_NAMES = (
    "x_cf", "y_cf", "theta_x", "theta_y", "theta_z",
    "x1", "y2", "x3", "x4", "y5", "x6", "x7", "y8", "x9", "x10", "y11", "x12",
)


@dataclass(frozen=True)
class RollerGeometry:
    """One row of the roller geometry table.

    Attributes
    ----------
    direction : str
        ``"x"`` or ``"y"``: the roller's contact normal.
    level : str
        ``"top"`` (at ``+h_1`` above O) or ``"bottom"`` (at ``-h_2``).
    rail_side : int
        ``+1`` or ``-1``: the rail at ``+w_g`` or ``-w_g`` (enters x-rollers through theta_z).
    facing : int
        ``+1`` if a positive roller displacement compresses its contact, else ``-1``.
    """

    direction: str
    level: str
    rail_side: int
    facing: int


#: Rollers 1..12 in DOF order (seed Appendix A4 and the facing of the issue).
ROLLERS: tuple[RollerGeometry, ...] = (
    RollerGeometry("x", "top", +1, -1),     # 1
    RollerGeometry("y", "top", +1, +1),     # 2
    RollerGeometry("x", "top", +1, +1),     # 3
    RollerGeometry("x", "top", -1, -1),     # 4
    RollerGeometry("y", "top", -1, -1),     # 5
    RollerGeometry("x", "top", -1, +1),     # 6
    RollerGeometry("x", "bottom", +1, +1),  # 7
    RollerGeometry("y", "bottom", +1, +1),  # 8
    RollerGeometry("x", "bottom", +1, -1),  # 9
    RollerGeometry("x", "bottom", -1, +1),  # 10
    RollerGeometry("y", "bottom", -1, -1),  # 11
    RollerGeometry("x", "bottom", -1, -1),  # 12
)

#: Aero load order -> car DOF it acts on: F_hx->x, F_hy->y, M_pm->theta_y, M_ym->theta_z, M_rm->theta_x.
AERO_DOF = (0, 1, 3, 4, 2)
# index arrays of the per-step hot path (load vector, stiffness update), built once
_AERO_IDX = np.array(AERO_DOF)
_ROLLER_IDX = np.arange(N_CAR, N_DOF)


def attachment_row(roller: RollerGeometry, p: ElevatorParams) -> np.ndarray:
    """Kinematic row ``G_i`` (5,) mapping car DOFs to the attachment displacement [m]."""
    h = p.h_1 if roller.level == "top" else -p.h_2
    if roller.direction == "x":
        return np.array([1.0, 0.0, 0.0, h, roller.rail_side * p.w_g])
    return np.array([0.0, 1.0, h, 0.0, 0.0])


@dataclass(frozen=True)
class ElevatorModel:
    """Linear(ised) structural matrices of the 17-DOF model.

    Parameters
    ----------
    params : ElevatorParams
        Structural parameters.
    """

    params: ElevatorParams = DEFAULT_PARAMS

    @cached_property
    def facing(self) -> np.ndarray:
        """Facing ``s`` : ndarray (12,) of +-1."""
        return np.array([r.facing for r in ROLLERS], dtype=float)

    @cached_property
    def G(self) -> np.ndarray:
        """Attachment kinematics ``G`` : ndarray (12, 5) [m/m, m/rad]."""
        return np.array([attachment_row(r, self.params) for r in ROLLERS])

    @cached_property
    def A(self) -> np.ndarray:
        """Suspension relative-displacement map ``A = [G, -I]`` : ndarray (12, 17)."""
        return np.hstack([self.G, -np.eye(N_ROLLER)])

    @cached_property
    def P(self) -> np.ndarray:
        """Roller-DOF selector ``P`` : ndarray (12, 17)."""
        return np.hstack([np.zeros((N_ROLLER, N_CAR)), np.eye(N_ROLLER)])

    @cached_property
    def B(self) -> np.ndarray:
        """Aero load map ``B`` : ndarray (17, 5), columns in ``AERO_NAMES`` order."""
        B = np.zeros((N_DOF, 5))
        B[_AERO_IDX, range(5)] = 1.0
        return B

    @cached_property
    def _AtA(self) -> np.ndarray:
        # Symmetrized so that K and C are symmetric to the last bit (BLAS need not be).
        S = self.A.T @ self.A
        return 0.5 * (S + S.T)

    @cached_property
    def M(self) -> np.ndarray:
        """Mass matrix ``M`` : ndarray (17, 17) [kg, kg.m2] (diagonal)."""
        p = self.params
        return np.diag([p.m_cf, p.m_cf, p.J_x, p.J_y, p.J_z] + [p.m_g] * N_ROLLER)

    @cached_property
    def C(self) -> np.ndarray:
        """Damping matrix ``C = c_gf A^T A`` : ndarray (17, 17) [N.s/m]."""
        return self.params.c_gf * self._AtA

    @cached_property
    def K_s(self) -> np.ndarray:
        """Suspension stiffness ``k_s A^T A`` : ndarray (17, 17) [N/m] (no contact)."""
        return self.params.k_s * self._AtA

    def K(self, k_c: np.ndarray) -> np.ndarray:
        """Stiffness matrix for contact stiffnesses ``k_c`` : ndarray (12,) [N/m] -> (17, 17) [N/m]."""
        K = self.K_s.copy()
        K[_ROLLER_IDX, _ROLLER_IDX] += k_c
        return K

    def load(self, aero: np.ndarray, k_c: np.ndarray, e: np.ndarray) -> np.ndarray:
        """External load vector ``F = B aero + P^T (k_c e)`` : ndarray (17,).

        Parameters
        ----------
        aero : ndarray (5,) [N, N, N.m, N.m, N.m]
            ``F_hx, F_hy, M_pm, M_ym, M_rm``.
        k_c : ndarray (12,) [N/m]
            Contact stiffnesses.
        e : ndarray (12,) [m]
            Rail irregularity under each roller.
        """
        F = np.zeros(N_DOF)
        F[_AERO_IDX] = aero
        F[N_CAR:] = k_c * e
        return F

    def compression(self, q: np.ndarray, e: np.ndarray) -> np.ndarray:
        """Change of contact compression ``s_i (q_i - e_i)`` : ndarray (12,) [m]."""
        return self.facing * (q[N_CAR:] - e)
