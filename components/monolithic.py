"""Monolithic runner: speed profile -> aero load -> rail excitation -> dynamics in one process.

It is the reference the co-simulation is checked against (same components,
same grid, same order: the sources are evaluated at ``t_{n+1}`` and the
dynamics steps to ``t_{n+1}`` with them, which is what a Gauss--Seidel master
stepping the sources first does) and the fast path for studies.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import pandas as pd

from components.aero import AERO_NAMES, AeroLoad
from components.dynamics import OUTPUT_NAMES, ElevatorDynamics
from components.model import N_CAR, N_DOF, ModelVariant
from components.params import DEFAULT_PARAMS, ElevatorParams
from components.profile import SpeedProfile, paper_profile
from components.rail import EXCITATION_NAMES, RailExcitation, TimeRailExcitation
from components.statics import load_line, values_on_line
from components.transition import N_STATE, integrate, single_threaded_blas

log = logging.getLogger(__name__)

Progress = Callable[[int, int], None]


def time_grid(t_start: float, t_stop: float, dt: float) -> np.ndarray:
    """Integer-indexed grid ``t_n = t_start + n dt`` : ndarray (N+1,) [s].

    ``ValueError`` unless ``t_stop > t_start``, ``dt > 0`` and ``dt`` divides the interval.
    """
    if not dt > 0:
        raise ValueError(f"dt must be > 0, got {dt}")
    if not t_stop > t_start:
        raise ValueError(f"t_stop ({t_stop}) must be > t_start ({t_start})")
    steps = (t_stop - t_start) / dt
    n = int(round(steps))
    if abs(steps - n) > 1e-9 * max(1.0, steps):
        raise ValueError(f"dt={dt} does not divide the interval [{t_start}, {t_stop}]")
    return t_start + np.arange(n + 1) * dt


@dataclass
class MonolithicConfig:
    """Everything a monolithic run needs.

    Parameters
    ----------
    params : ElevatorParams
        Structural parameters.
    stiffness_mode : str
        ``"fixed"``, ``"quasi_static"`` or ``"nonlinear"``.
    dt : float [s]
        Step (communication step of the equivalent co-simulation).
    t_start, t_stop : float [s]
        Time interval.
    profile : SpeedProfile
        Car travel curve.
    aero : AeroLoad
        Aerodynamic load model.
    rail : RailExcitation
        Rail irregularity source.
    beta, gamma : float
        Newmark parameters.
    variant : ModelVariant
        Paper variant of the dynamics (printed excitation signs / matrices).
    """

    params: ElevatorParams = DEFAULT_PARAMS
    stiffness_mode: str = "quasi_static"
    dt: float = 1e-3
    t_start: float = 0.0
    t_stop: float = 22.0
    profile: SpeedProfile = field(default_factory=paper_profile)
    aero: AeroLoad = field(default_factory=AeroLoad)
    rail: RailExcitation = field(default_factory=TimeRailExcitation)
    beta: float = 0.25
    gamma: float = 0.5
    variant: ModelVariant = field(default_factory=ModelVariant)


def source_signals(config: MonolithicConfig, t: np.ndarray) -> dict[str, np.ndarray]:
    """Profile, aero and rail signals on the grid ``t`` (N,): name -> ndarray (N,)."""
    z, v, a = config.profile.evaluate(t)
    loads = config.aero.loads(t, v)
    e = config.rail.excitation_many(t, z)
    signals = {"v": v, "z": z, "a_z": a}
    signals.update({name: loads[:, i] for i, name in enumerate(AERO_NAMES)})
    signals.update({name: e[:, i] for i, name in enumerate(EXCITATION_NAMES)})
    return signals


def run_monolithic(config: MonolithicConfig | None = None, progress: Progress | None = None) -> pd.DataFrame:
    """Run the whole chain in one process.

    Parameters
    ----------
    config : MonolithicConfig, optional
        Defaults to the paper's time-varying case.
    progress : callable, optional
        ``progress(step, total)`` called as the run advances (every block of steps) and at the end.

    Returns
    -------
    pandas.DataFrame
        Columns ``time``, ``v``, ``z``, ``a_z``, the aero loads, ``e_1..e_12`` and the
        dynamics outputs (``OUTPUT_NAMES``); one row per grid point, the first at ``t_start``.
    """
    config = config or MonolithicConfig()
    t = time_grid(config.t_start, config.t_stop, config.dt)
    sig = source_signals(config, t)
    loads = np.column_stack([sig[n] for n in AERO_NAMES])
    e = np.column_stack([sig[n] for n in EXCITATION_NAMES])
    with single_threaded_blas():
        out = _integrate(config, t, loads, e, progress)
    frame = pd.DataFrame({"time": t, **sig})
    return pd.concat([frame, pd.DataFrame(out, columns=list(OUTPUT_NAMES))], axis=1)


def _integrate(config: MonolithicConfig, t: np.ndarray, loads: np.ndarray, e: np.ndarray,
               progress: Progress | None) -> np.ndarray:
    """Step the dynamics through the precomputed inputs; returns outputs (N, N_OUTPUTS).

    The linear modes run the transition-matrix integrator (:func:`components.transition.integrate`)
    with ``k_c(t)`` of the whole ride solved at once; the nonlinear mode steps
    :class:`ElevatorDynamics`.
    """
    dyn = ElevatorDynamics(config.params, config.dt, config.stiffness_mode, config.beta, config.gamma,
                           variant=config.variant)
    if dyn.mode == "nonlinear":
        return _integrate_stepwise(dyn, t, loads, e, progress)
    k = contact_stiffness(dyn, loads)
    tr = dyn.transition
    X = np.empty((len(t), N_STATE))
    total = len(t) - 1

    def sink(n0: int, Xb: np.ndarray, _e: np.ndarray) -> None:
        X[n0:n0 + len(Xb)] = Xb[:, 0]
        if progress is not None and n0 > 0:
            progress(n0 + len(Xb) - 1, total)

    c = None if dyn.mode == "fixed" else tr.stiffness_factor(k)
    integrate(tr, tr.initial_state(loads[0], e[0], k[0])[None], loads, lambda n0, n1: e[n0:n1, None, :],
              c, sink=sink)
    log.debug("monolithic run: %d steps, mode %s", total, config.stiffness_mode)
    return linear_outputs(dyn, X, e, k)


def contact_stiffness(dyn: ElevatorDynamics, loads: np.ndarray) -> np.ndarray:
    """Contact stiffness ``k_c`` (N, 12) [N/m] of the linear modes at every step for aero loads (N, 5)."""
    return contact_stiffness_path(dyn, loads)[0]


#: how :func:`contact_stiffness_path` solved the statics
STATICS_PATHS = ("fixed", "load_line", "newton", "full_model")


def contact_stiffness_path(dyn: ElevatorDynamics, loads: np.ndarray) -> tuple[np.ndarray, str]:
    """:func:`contact_stiffness` and the path that computed it (one of :data:`STATICS_PATHS`).

    ``"load_line"``: the loads are one vector times a scalar (constant aero
    coefficients), and ``k_c`` is interpolated in that scalar between exact
    solutions (:func:`components.statics.values_on_line`); ``"newton"``: condensed
    Newton at every distinct load; ``"full_model"``: a contact is lost somewhere,
    the full model step by step.
    """
    if dyn.mode == "fixed":
        return np.broadcast_to(dyn.transition.k_ref, (len(loads), len(dyn.transition.k_ref))).copy(), "fixed"
    line = load_line(loads)
    if line is not None:
        try:
            k = values_on_line(dyn.statics, *line, dyn.contacts.secant)
        except ValueError:  # a contact is lost on the line: the exact paths below decide where
            log.debug("a contact is lost on the load line; Newton at every load")
        else:
            if k is not None:
                return k, "load_line"
            log.debug("load-line interpolant of k_c failed its check; Newton at every load")
    distinct, index = _distinct_rows(loads)
    try:
        f, path = dyn.statics.solve(distinct)[1], "newton"
    except ValueError:  # a contact is lost somewhere: the full model, step by step
        log.warning("quasi-static contact lost during the run; solving the full model step by step")
        f, path = np.array([dyn.static_contact_forces(a) for a in distinct]), "full_model"
    return dyn.contacts.secant(f)[index], path


def _distinct_rows(loads: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows (M, 5) of ``loads`` (N, 5) differing from the row before, and each row's index among them (N,).

    A ride repeats its loads at rest and at constant speed, i.e. in runs: this finds
    them in O(N), where ``np.unique(axis=0)`` sorts the rows (slower than the Newton solve).
    """
    new = np.ones(len(loads), dtype=bool)
    new[1:] = np.any(loads[1:] != loads[:-1], axis=1)
    return loads[new], np.cumsum(new) - 1


def linear_outputs(dyn: ElevatorDynamics, X: np.ndarray, e: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Dynamics outputs (..., N_OUTPUTS) from states X (..., 51), excitation e (..., 12), stiffness k."""
    comp = dyn.model.facing * (X[..., N_CAR:N_DOF] - dyn.model.excitation_signs * e)  # as ElevatorModel.compression
    f_c = dyn.contacts.F_pre + k * comp
    k_c = np.broadcast_to(k, f_c.shape)
    return np.concatenate([X[..., 2 * N_DOF:2 * N_DOF + N_CAR], X[..., :N_CAR], f_c, k_c], axis=-1)


def _integrate_stepwise(dyn: ElevatorDynamics, t: np.ndarray, loads: np.ndarray, e: np.ndarray,
                        progress: Progress | None) -> np.ndarray:
    dyn.initialize(loads[0], e[0], t0=float(t[0]))
    out = np.empty((len(t), len(OUTPUT_NAMES)))
    out[0] = dyn.outputs()
    total = len(t) - 1
    for n in range(1, len(t)):
        dyn.step(loads[n], e[n])
        out[n] = dyn.outputs()
        if progress is not None and (n % 1000 == 0 or n == total):
            progress(n, total)
    return out
