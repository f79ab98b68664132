"""The straightforward NumPy loop of the 17-DOF model, written from the model's definition.

Independent of ``components/``: it assembles ``K(t)`` from the geometry every
step and calls ``np.linalg.solve`` on the 17x17 effective system, with the
contact stiffness ``k_c(t)`` given. It is the yardstick of the benchmarks (what
one writes first) and a cross-check of the fast path's results.
"""
from __future__ import annotations

import numpy as np

# geometry of the 12 rollers: (direction, level, rail side, facing), DOF order of the model
ROLLERS = (("x", 1, +1, -1), ("y", 1, +1, +1), ("x", 1, +1, +1), ("x", 1, -1, -1), ("y", 1, -1, -1),
           ("x", 1, -1, +1), ("x", -1, +1, +1), ("y", -1, +1, +1), ("x", -1, +1, -1), ("x", -1, -1, +1),
           ("y", -1, -1, -1), ("x", -1, -1, -1))


def matrices(p: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """M, C, suspension stiffness K_s (17, 17) and facing (12,) from the parameters ``p``."""
    G = np.zeros((12, 5))
    for i, (d, level, side, _) in enumerate(ROLLERS):
        h = p["h_1"] if level > 0 else -p["h_2"]
        G[i] = [1.0, 0.0, 0.0, h, side * p["w_g"]] if d == "x" else [0.0, 1.0, h, 0.0, 0.0]
    A = np.hstack([G, -np.eye(12)])
    M = np.diag([p["m_cf"]] * 2 + [p["J_x"], p["J_y"], p["J_z"]] + [p["m_g"]] * 12)
    return M, p["c_gf"] * A.T @ A, p["k_s"] * A.T @ A, np.array([r[3] for r in ROLLERS], float)


def run(p: dict, dt: float, loads: np.ndarray, e: np.ndarray, k_c: np.ndarray,
        beta: float = 0.25, gamma: float = 0.5) -> np.ndarray:
    """Newmark-beta from rest; returns the car accelerations (N, 5).

    loads (N, 5) = F_hx, F_hy, M_pm, M_ym, M_rm; e (N, 12) [m]; k_c (N, 12) [N/m].
    """
    M, C, K_s, _ = matrices(p)
    aero_dof = [0, 1, 3, 4, 2]
    a0, a1 = 1.0 / (beta * dt**2), gamma / (beta * dt)
    n = len(loads)
    q, v = np.zeros(17), np.zeros(17)
    F = np.zeros(17)
    F[aero_dof] = loads[0]
    F[5:] = k_c[0] * e[0]
    a = np.linalg.solve(M, F)
    out = np.empty((n, 5))
    out[0] = a[:5]
    for i in range(1, n):
        K = K_s.copy()
        K[range(5, 17), range(5, 17)] += k_c[i]
        F = np.zeros(17)
        F[aero_dof] = loads[i]
        F[5:] = k_c[i] * e[i]
        rhs = (F + M @ (a0 * q + v / (beta * dt) + (0.5 / beta - 1.0) * a)
               + C @ (a1 * q + (gamma / beta - 1.0) * v + dt * (0.5 * gamma / beta - 1.0) * a))
        q_new = np.linalg.solve(K + a0 * M + a1 * C, rhs)
        a_new = a0 * (q_new - q) - v / (beta * dt) - (0.5 / beta - 1.0) * a
        v = v + dt * ((1.0 - gamma) * a + gamma * a_new)
        q, a = q_new, a_new
        out[i] = a[:5]
    return out
