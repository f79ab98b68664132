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

Paper variants (:class:`ModelVariant`) reproduce what the paper prints where it
differs from its own Lagrangian: the excitation signs of its force vector
``F_12`` (:data:`PRINTED_EXCITATION_SIGNS`) and its K/C entries with their
typos (:func:`printed_typos`). Both default to the Lagrangian.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from components.params import DEFAULT_PARAMS, ElevatorParams

N_CAR = 5
N_ROLLER = 12
N_DOF = N_CAR + N_ROLLER
#: roller groups of the paper's Figs. 9-10: loaded by +F_hx, unloaded by it, the y-rollers (keep F_pre)
ROLLER_GROUPS = {"loaded 3/6/7/10": (3, 6, 7, 10), "unloaded 1/4/9/12": (1, 4, 9, 12),
                 "y-rollers 2/5/8/11": (2, 5, 8, 11)}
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


EXCITATION_SIGN_VARIANTS = ("potential", "printed")
MATRIX_VARIANTS = ("lagrangian", "printed")
#: Signs of ``k_c,i e_i`` in the paper's printed force vector F_12 (Sec. 2.1), rollers 1..12;
#: the potential of its Appendix A4 gives +1 for every roller.
PRINTED_EXCITATION_SIGNS = np.array([-1, +1, -1, +1, -1, -1, +1, +1, -1, +1, -1, -1], dtype=float)


@dataclass(frozen=True)
class ModelVariant:
    """Which of the paper's printed forms the model uses where they differ from its Lagrangian.

    Attributes
    ----------
    excitation_signs : str
        ``"potential"`` (default: ``+k_c,i e_i`` for every roller, from Appendix A4)
        or ``"printed"`` (the signs of the printed F_12, :data:`PRINTED_EXCITATION_SIGNS`).
    matrices : str
        ``"lagrangian"`` (default) or ``"printed"``: K and C with the printed
        entries that differ from the Lagrangian (:func:`printed_typos`).
    """

    excitation_signs: str = "potential"
    matrices: str = "lagrangian"

    def __post_init__(self) -> None:
        if self.excitation_signs not in EXCITATION_SIGN_VARIANTS:
            raise ValueError(f"excitation_signs must be one of {EXCITATION_SIGN_VARIANTS}, "
                             f"got {self.excitation_signs!r}")
        if self.matrices not in MATRIX_VARIANTS:
            raise ValueError(f"matrices must be one of {MATRIX_VARIANTS}, got {self.matrices!r}")

    @classmethod
    def from_codes(cls, excitation_signs: int, matrices: int) -> "ModelVariant":
        """Variant from the FMU's Integer codes (0 = default, 1 = printed)."""
        def pick(names: tuple[str, ...], code: int, what: str) -> str:
            if int(code) != code or not 0 <= int(code) < len(names):
                raise ValueError(f"{what} must be 0..{len(names) - 1}, got {code!r}")
            return names[int(code)]
        return cls(pick(EXCITATION_SIGN_VARIANTS, excitation_signs, "excitation_signs"),
                   pick(MATRIX_VARIANTS, matrices, "matrices"))

    @property
    def codes(self) -> tuple[int, int]:
        """``(excitation_signs, matrices)`` as the FMU's Integer codes."""
        return (EXCITATION_SIGN_VARIANTS.index(self.excitation_signs), MATRIX_VARIANTS.index(self.matrices))


DEFAULT_VARIANT = ModelVariant()


def printed_typos(p: ElevatorParams) -> tuple[dict[tuple[int, int], float], dict[tuple[int, int], float]]:
    """Entries of the paper's printed K_s and C (0-based, 17 x 17) that differ from the Lagrangian.

    Printed (Sec. 2.1) vs derived from Appendix A4/A5 (rows/columns 1-based as in the paper):

    * ``K11(2,5) = -k_s`` (y_cf -- theta_z) with ``K11(5,2) = 0``; the Lagrangian has 0 for both;
    * ``K11(5,5) = 8 k_s w_g`` instead of ``8 k_s w_g^2``;
    * ``C11(5,5) = 8 c_gf w_g`` instead of ``8 c_gf w_g^2``;
    * ``C12(5,12) = -c_gf w_g`` (theta_z -- x12) instead of ``+c_gf w_g``; the paper
      defines ``C21 = C12^T``, so the twin ``C21(12,5)`` flips too.

    Printed entries that cannot be entered as a matrix are left at the Lagrangian
    value: row 1 of K12 and of C12 has 11 entries for 12 rollers, row 4 of C11 six
    entries for five columns and rows 2-4 of C12 nine (the text we have may have
    lost entries in extraction).

    Returns
    -------
    K_s, C : dict (row, col) -> value [N/m, N.s/m]
        The printed values of the differing entries.
    """
    ks, c, wg = p.k_s, p.c_gf, p.w_g
    theta_z, y_cf, x12 = 4, 1, N_CAR + 11
    K_s = {(y_cf, theta_z): -ks, (theta_z, theta_z): 8 * ks * wg}
    C = {(theta_z, theta_z): 8 * c * wg, (theta_z, x12): -c * wg, (x12, theta_z): -c * wg}
    return K_s, C


def _with_entries(A: np.ndarray, entries: dict[tuple[int, int], float]) -> np.ndarray:
    A = A.copy()
    for (i, j), value in entries.items():
        A[i, j] = value
    return A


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
    variant : ModelVariant
        Lagrangian (default) or the paper's printed excitation signs / matrices.
    """

    params: ElevatorParams = DEFAULT_PARAMS
    variant: ModelVariant = field(default=DEFAULT_VARIANT)

    @cached_property
    def excitation_signs(self) -> np.ndarray:
        """Sign of each roller's ``k_c,i e_i`` in the load vector : ndarray (12,) of +-1."""
        if self.variant.excitation_signs == "printed":
            return PRINTED_EXCITATION_SIGNS.copy()
        return np.ones(N_ROLLER)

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
        # Summed over the rollers in order, one rounding per product and addition (not BLAS, whose
        # order is its own): symmetric to the last bit, and the native port (fmus/native/ec_matrices.c)
        # builds the same bits
        S = np.zeros((N_DOF, N_DOF))
        for row in self.A:
            S += np.outer(row, row)
        return S

    @cached_property
    def M(self) -> np.ndarray:
        """Mass matrix ``M`` : ndarray (17, 17) [kg, kg.m2] (diagonal)."""
        p = self.params
        return np.diag([p.m_cf, p.m_cf, p.J_x, p.J_y, p.J_z] + [p.m_g] * N_ROLLER)

    @cached_property
    def C(self) -> np.ndarray:
        """Damping matrix ``C = c_gf A^T A`` : ndarray (17, 17) [N.s/m] (printed entries for that variant)."""
        C = self.params.c_gf * self._AtA
        if self.variant.matrices == "printed":
            C = _with_entries(C, printed_typos(self.params)[1])
        return C

    @cached_property
    def K_s(self) -> np.ndarray:
        """Suspension stiffness ``k_s A^T A`` : ndarray (17, 17) [N/m] (no contact; printed entries for that variant)."""
        K_s = self.params.k_s * self._AtA
        if self.variant.matrices == "printed":
            K_s = _with_entries(K_s, printed_typos(self.params)[0])
        return K_s

    def K(self, k_c: np.ndarray) -> np.ndarray:
        """Stiffness matrix for contact stiffnesses ``k_c`` : ndarray (12,) [N/m] -> (17, 17) [N/m]."""
        K = self.K_s.copy()
        K[_ROLLER_IDX, _ROLLER_IDX] += k_c
        return K

    def load(self, aero: np.ndarray, k_c: np.ndarray, e: np.ndarray) -> np.ndarray:
        """External load vector ``F = B aero + P^T (k_c s_e e)`` : ndarray (17,).

        ``s_e`` are the :attr:`excitation_signs` (all +1 unless the printed variant).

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
        F[N_CAR:] = k_c * self._signed(e)
        return F

    def compression(self, q: np.ndarray, e: np.ndarray) -> np.ndarray:
        """Change of contact compression ``s_i (q_i - s_e,i e_i)`` : ndarray (12,) [m].

        The printed excitation signs act as a rail irregularity ``s_e,i e_i``, so the
        contact force stays consistent with the load vector of that variant.
        """
        return self.facing * (q[N_CAR:] - self._signed(e))

    def _signed(self, e: np.ndarray) -> np.ndarray:
        if self.variant.excitation_signs == "printed":
            return self.excitation_signs * e
        return e
