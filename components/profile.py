"""Vertical speed profiles of the elevator car.

A profile maps time ``t`` [s] to the car's vertical position ``z`` [m], speed
``v`` [m/s] and acceleration ``a`` [m/s2] (FMU outputs ``z``, ``v``, ``a_z``).
All evaluation is closed form on the requested times, so a profile gives the
same answer however often or at whatever times it is queried.

Classes
-------
SpeedProfile
    Base class: ``evaluate(t) -> (z, v, a)``, ``position``, ``velocity``,
    ``acceleration``, ``duration``.
PiecewiseJerkProfile
    Piecewise-constant jerk, integrated exactly (piecewise cubic ``z``).
JerkLimitedProfile
    Classic symmetric seven-segment S-curve trip of a given distance.
TabulatedProfile
    Piecewise-linear ``v(t)`` from a table or a CSV file (columns ``t``, ``v``).

The paper (Qin & Yang 2021, Sec. 3.1, Fig. 6) gives only the phase times
(variable acceleration 0-7 s, 6.3 m/s constant speed 7-9 s, variable
deceleration 9-22 s). :func:`paper_profile` fills in the shape with ASSUMED
jerk-limited phases: acceleration with ``a = 1.0 m/s2``, ``j = 1/0.7 m/s3``
(6.3/1.0 + 1.0/j = 7 s) and deceleration with ``a = 0.5 m/s2``,
``j = 1.25 m/s3`` (6.3/0.5 + 0.5/1.25 = 13 s); the travel is 75.6 m.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np
from numpy.typing import ArrayLike

from components.tables import read_table

logger = logging.getLogger(__name__)

__all__ = [
    "SpeedProfile",
    "PiecewiseJerkProfile",
    "JerkLimitedProfile",
    "TabulatedProfile",
    "s_curve_segments",
    "paper_profile",
    "make_profile",
    "PROFILE_KINDS",
]

PROFILE_KINDS = ("paper", "jerk_limited", "table")

# A residual end speed below this is float round-off of a trip meant to end at
# rest; it is snapped to exactly 0 so the car does not creep after the trip.
_REST_SPEED_TOL = 1e-9  # [m/s]

# Assumed shape of the paper's run (only phase times and plateau are given).
PAPER_V_PLATEAU = 6.3  # [m/s], paper
PAPER_ACCEL = (1.0, 1.0 / 0.7)  # (a [m/s2], j [m/s3]), assumed -> 7 s
PAPER_DECEL = (0.5, 1.25)  # (a [m/s2], j [m/s3]), assumed -> 13 s
PAPER_CRUISE = 2.0  # [s], paper (7 s .. 9 s)


class SpeedProfile:
    """Base class of vertical speed profiles.

    Subclasses implement :meth:`evaluate` and :attr:`duration`.
    """

    @property
    def duration(self) -> float:
        """float : end time of the trip [s]; the car is at rest beyond it."""
        raise NotImplementedError

    def evaluate(self, t: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, speed and acceleration at times ``t``.

        Parameters
        ----------
        t : array_like (...) [s]

        Returns
        -------
        z : ndarray (...) [m]
        v : ndarray (...) [m/s]
        a : ndarray (...) [m/s2]
        """
        raise NotImplementedError

    def position(self, t: ArrayLike) -> np.ndarray:
        """Position ``z`` : ndarray (...) [m] at times ``t`` (...) [s]."""
        return self.evaluate(t)[0]

    def velocity(self, t: ArrayLike) -> np.ndarray:
        """Speed ``v`` : ndarray (...) [m/s] at times ``t`` (...) [s]."""
        return self.evaluate(t)[1]

    def acceleration(self, t: ArrayLike) -> np.ndarray:
        """Acceleration ``a`` : ndarray (...) [m/s2] at times ``t`` (...) [s]."""
        return self.evaluate(t)[2]


def _as_time(t: ArrayLike) -> np.ndarray:
    """Float array of times; ValueError on non-finite input."""
    arr = np.asarray(t, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ValueError("t: times must be finite")
    return arr


class PiecewiseJerkProfile(SpeedProfile):
    """Motion with piecewise-constant jerk, integrated exactly.

    The trip starts at ``t = 0`` at rest (``v = a = 0``) at ``z0``. Within a
    segment of jerk ``j`` starting at ``T_k`` with state ``(z_k, v_k, a_k)``
    and ``tau = t - T_k``::

        a = a_k + j tau
        v = v_k + a_k tau + j tau^2 / 2
        z = z_k + v_k tau + a_k tau^2 / 2 + j tau^3 / 6

    Before ``t = 0`` the car rests at ``z0``. Beyond :attr:`duration` it holds
    its final position with ``v = a = 0``; if the final speed is not ~0
    (``|v| > 1e-9 m/s``) it continues at that constant speed with ``a = 0``.

    Parameters
    ----------
    segments : sequence of (duration [s], jerk [m/s3])
        Durations must be finite and >= 0 with a positive total.
    z0 : float [m]
        Position at ``t = 0``.
    """

    def __init__(self, segments: Iterable[Sequence[float]], z0: float = 0.0) -> None:
        seg = np.asarray(list(segments), dtype=float)
        if seg.ndim != 2 or seg.shape[1] != 2 or seg.shape[0] == 0:
            raise ValueError("segments: expected a non-empty sequence of (duration, jerk) pairs")
        if not np.all(np.isfinite(seg)):
            raise ValueError("segments: durations and jerks must be finite")
        if np.any(seg[:, 0] < 0.0) or seg[:, 0].sum() <= 0.0:
            raise ValueError("segments: durations must be >= 0 with a positive total")
        if not math.isfinite(z0):
            raise ValueError("z0: must be finite")
        self.segments = seg
        self.z0 = float(z0)
        self._durations = seg[:, 0]
        self._jerks = seg[:, 1]
        self._starts, self._states = self._integrate_starts()

    def _integrate_starts(self) -> tuple[np.ndarray, np.ndarray]:
        """Start times (m+1,) [s] and states (m+1, 3) [m, m/s, m/s2] of segments."""
        m = len(self._durations)
        starts = np.concatenate([[0.0], np.cumsum(self._durations)])
        states = np.zeros((m + 1, 3))
        states[0] = (self.z0, 0.0, 0.0)
        for k in range(m):
            states[k + 1] = self._advance(states[k], self._jerks[k], self._durations[k])
        if abs(states[m, 1]) <= _REST_SPEED_TOL:
            states[m, 1] = 0.0
        else:
            logger.debug("profile ends at v=%g m/s; continuing at constant speed", states[m, 1])
        states[m, 2] = 0.0  # a = 0 beyond the end by definition
        return starts, states

    @staticmethod
    def _advance(state: np.ndarray, jerk: float, tau: np.ndarray | float) -> np.ndarray:
        """State after ``tau`` [s] of constant ``jerk`` [m/s3], stacked on the last axis."""
        z, v, a = state[..., 0], state[..., 1], state[..., 2]
        a1 = a + jerk * tau
        v1 = v + a * tau + 0.5 * jerk * tau**2
        z1 = z + v * tau + 0.5 * a * tau**2 + jerk * tau**3 / 6.0
        return np.stack([z1, v1, a1], axis=-1)

    @property
    def duration(self) -> float:
        return float(self._starts[-1])

    @property
    def final_state(self) -> tuple[float, float, float]:
        """(z [m], v [m/s], a [m/s2]) at the end of the trip."""
        z, v, a = self._states[-1]
        return float(z), float(v), float(a)

    @property
    def v_max(self) -> float:
        """float : largest ``|v|`` over the trip [m/s] (exact, incl. interior extrema)."""
        cands = [np.abs(self._states[:, 1])]
        a, j, d = self._states[:-1, 2], self._jerks, self._durations
        with np.errstate(divide="ignore", invalid="ignore"):
            tau = np.where(j != 0.0, -a / j, -1.0)
        inside = (tau > 0.0) & (tau < d)
        if np.any(inside):
            v_k = self._states[:-1, 1][inside]
            cands.append(np.abs(v_k + a[inside] * tau[inside] + 0.5 * j[inside] * tau[inside] ** 2))
        return float(np.max(np.concatenate(cands)))

    def evaluate(self, t: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = _as_time(t)
        m = len(self._durations)
        # side="right": a zero-length segment is skipped in favour of the next
        idx = np.searchsorted(self._starts, t, side="right") - 1
        idx = np.clip(idx, 0, m)
        tau = t - self._starts[idx]
        jerk = np.where(idx < m, self._jerks[np.minimum(idx, m - 1)], 0.0)
        out = self._advance(self._states[idx], jerk, tau)
        before = t < 0.0
        out = np.where(before[..., None], np.array([self.z0, 0.0, 0.0]), out)
        return out[..., 0], out[..., 1], out[..., 2]


def s_curve_segments(v_peak: float, a_max: float, j_max: float) -> list[tuple[float, float]]:
    """Jerk segments of a jerk-limited speed change from rest to ``v_peak``.

    If ``v_peak >= a_max**2 / j_max`` the acceleration reaches ``a_max``
    (jerk up, constant acceleration, jerk down), otherwise it peaks at
    ``sqrt(v_peak * j_max)`` with no constant-acceleration part.

    Parameters
    ----------
    v_peak : float [m/s], > 0
    a_max : float [m/s2], > 0
    j_max : float [m/s3], > 0

    Returns
    -------
    list of (duration [s], jerk [m/s3])
        Three segments (jerk ``+j``, ``0``, ``-j``); the middle one may be 0 s.
    """
    _check_positive(v_peak=v_peak, a_max=a_max, j_max=j_max)
    try:
        reaches_a_max = v_peak >= a_max**2 / j_max
    except OverflowError:
        raise _beyond_floats(a_max, j_max) from None
    if reaches_a_max:
        t_j = a_max / j_max
        t_a = v_peak / a_max - t_j
    else:
        t_j = math.sqrt(v_peak / j_max)
        t_a = 0.0
    return [(t_j, j_max), (t_a, 0.0), (t_j, -j_max)]


def _beyond_floats(a_max: float, j_max: float) -> ValueError:
    """The error of limits whose S-curve overflows a float (Python raises where C gives inf)."""
    return ValueError(f"a_max, j_max: {a_max!r} m/s2 and {j_max!r} m/s3 are beyond the range of floats "
                      f"for an S-curve")


def _phase_distance(v_peak: float, a_max: float, j_max: float) -> float:
    """Distance [m] of an S-curve speed change 0 -> ``v_peak``.

    ``v(t) + v(T - t) = v_peak`` on the phase, so the mean speed is ``v_peak/2``.
    """
    (t_up, _), (t_const, _), (t_down, _) = s_curve_segments(v_peak, a_max, j_max)
    # added left to right (sum() of floats is compensated from Python 3.12 on; the C port adds so)
    return 0.5 * v_peak * (t_up + t_const + t_down)


def _check_positive(**values: float) -> None:
    """ValueError naming the first parameter that is not a finite number > 0."""
    for name, value in values.items():
        if not (isinstance(value, (int, float, np.floating, np.integer))
                and math.isfinite(value) and value > 0):
            raise ValueError(f"{name}: must be a finite number > 0, got {value!r}")


class JerkLimitedProfile(PiecewiseJerkProfile):
    """Symmetric seven-segment S-curve trip over ``distance``.

    Segments: jerk up, constant acceleration, jerk down, cruise, and the
    mirror image for the deceleration. When the trip is too short to reach
    ``v_max`` the reachable peak speed ``v_peak`` solves
    ``2 * D_phase(v_peak) = distance`` in closed form:

    - ``a_max`` not reached (``distance <= 2 a^3/j^2``):
      ``v_peak = (distance * sqrt(j) / 2) ** (2/3)``;
    - ``a_max`` reached: ``v_peak^2 / a + v_peak a / j = distance``.

    Parameters
    ----------
    v_max : float [m/s], > 0
    a_max : float [m/s2], > 0
    j_max : float [m/s3], > 0
    distance : float [m], > 0
    z0 : float [m]
        Start position.
    """

    def __init__(self, v_max: float, a_max: float, j_max: float, distance: float,
                 z0: float = 0.0) -> None:
        _check_positive(v_max=v_max, a_max=a_max, j_max=j_max, distance=distance)
        self.v_limit = float(v_max)
        self.a_max = float(a_max)
        self.j_max = float(j_max)
        self.distance = float(distance)
        v_peak = min(self.v_limit, self._reachable_speed())
        phase = s_curve_segments(v_peak, self.a_max, self.j_max)
        cruise = max(0.0, (self.distance - 2.0 * _phase_distance(v_peak, a_max, j_max)) / v_peak)
        decel = [(d, -j) for d, j in phase]
        super().__init__(phase + [(cruise, 0.0)] + decel, z0=z0)
        self.v_peak = v_peak

    def _reachable_speed(self) -> float:
        """Peak speed [m/s] of a trip with no cruise covering ``distance``."""
        a, j, d = self.a_max, self.j_max, self.distance
        try:
            no_a_max = d <= 2.0 * a**3 / j**2
        except (OverflowError, ZeroDivisionError):
            raise _beyond_floats(a, j) from None
        if no_a_max:
            return (0.5 * d * math.sqrt(j)) ** (2.0 / 3.0)
        b = a / j  # v^2 + a b v - a d = 0, positive root
        return 0.5 * a * (-b + math.sqrt(b * b + 4.0 * d / a))


def paper_profile(z0: float = 0.0) -> PiecewiseJerkProfile:
    """The paper's 22 s run (Qin & Yang 2021, Fig. 6).

    0-7 s variable acceleration to 6.3 m/s, 7-9 s at 6.3 m/s, 9-22 s variable
    deceleration to rest; 75.6 m of travel. The jerk-limited phase shapes are
    ASSUMED (paper gives only the phase times and plateau): acceleration
    ``a = 1.0 m/s2, j = 1/0.7 m/s3``; deceleration ``a = 0.5 m/s2, j = 1.25 m/s3``.

    Parameters
    ----------
    z0 : float [m]
        Start position.

    Returns
    -------
    PiecewiseJerkProfile
    """
    acc = s_curve_segments(PAPER_V_PLATEAU, *PAPER_ACCEL)
    dec = [(d, -j) for d, j in s_curve_segments(PAPER_V_PLATEAU, *PAPER_DECEL)]
    return PiecewiseJerkProfile(acc + [(PAPER_CRUISE, 0.0)] + dec, z0=z0)


class TabulatedProfile(SpeedProfile):
    """Piecewise-linear speed ``v(t)`` through table points.

    ``z`` is the exact integral of the piecewise-linear ``v`` (quadratic
    within each interval) and ``a`` its piecewise-constant slope (the slope of
    the interval to the right at a knot). Outside ``[t[0], t[-1]]`` the speed
    is held at the end value with ``a = 0`` (so a table that ends at ``v = 0``
    leaves the car at rest); :attr:`duration` is ``t[-1]``.

    Parameters
    ----------
    t : array_like (n,) [s], strictly increasing, n >= 2
    v : array_like (n,) [m/s]
    z0 : float [m]
        Position at ``t[0]``.
    """

    def __init__(self, t: ArrayLike, v: ArrayLike, z0: float = 0.0) -> None:
        t = np.asarray(t, dtype=float)
        v = np.asarray(v, dtype=float)
        if t.ndim != 1 or t.size < 2:
            raise ValueError("t: expected a 1-D array with at least 2 points")
        if v.shape != t.shape:
            raise ValueError(f"v: shape {v.shape} does not match t shape {t.shape}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(v))):
            raise ValueError("t, v: values must be finite")
        if np.any(np.diff(t) <= 0.0):
            raise ValueError("t: must be strictly increasing")
        if not math.isfinite(z0):
            raise ValueError("z0: must be finite")
        self.t = t
        self.v = v
        self.z0 = float(z0)
        self._slope = np.diff(v) / np.diff(t)
        self._z = z0 + np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])

    @classmethod
    def from_csv(cls, path: str | Path, z0: float = 0.0) -> "TabulatedProfile":
        """Read columns ``t`` [s] and ``v`` [m/s] from a CSV file with a header."""
        _, t, cols = read_table(path, first=("t",), allowed=("v",), required=("v",))
        return cls(t, cols["v"], z0=z0)

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    def evaluate(self, t: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = _as_time(t)
        n = self.t.size
        k = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, n - 2)
        tc = np.clip(t, self.t[0], self.t[-1])
        tau = tc - self.t[k]
        s = self._slope[k]
        v = self.v[k] + s * tau
        z = self._z[k] + self.v[k] * tau + 0.5 * s * tau**2
        # constant-speed hold outside the table
        z = z + v * (t - tc)
        a = np.where((t >= self.t[0]) & (t < self.t[-1]), s, 0.0)
        return z, v, a


def make_profile(kind: str, **params: Any) -> SpeedProfile:
    """Build a profile from an FMU/scenario description.

    Parameters
    ----------
    kind : {"paper", "jerk_limited", "table"}
    **params
        ``paper``: optional ``z0``. ``jerk_limited``: ``v_max, a_max, j_max,
        distance`` and optional ``z0``. ``table``: ``file`` (CSV with columns
        ``t``, ``v``) and optional ``z0``.

    Returns
    -------
    SpeedProfile
    """
    allowed = {
        "paper": {"z0"},
        "jerk_limited": {"v_max", "a_max", "j_max", "distance", "z0"},
        "table": {"file", "z0"},
    }
    if kind not in allowed:
        raise ValueError(f"kind: unknown profile kind {kind!r}, expected one of {PROFILE_KINDS}")
    extra = set(params) - allowed[kind]
    if extra:
        raise ValueError(f"params: unexpected parameter(s) {sorted(extra)} for kind {kind!r}")
    if kind == "paper":
        return paper_profile(**params)
    if kind == "jerk_limited":
        missing = {"v_max", "a_max", "j_max", "distance"} - set(params)
        if missing:
            raise ValueError(f"params: missing parameter(s) {sorted(missing)} for kind 'jerk_limited'")
        return JerkLimitedProfile(**params)
    if "file" not in params:
        raise ValueError("file: required for kind 'table'")
    return TabulatedProfile.from_csv(params["file"], z0=params.get("z0", 0.0))
