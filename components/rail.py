"""Guide-rail irregularity excitation ``e_1 ... e_12`` [m] of the 12 rollers.

The paper (Qin & Yang 2021, Sec. 2.3) models the rail irregularity as zero-mean
Gaussian white noise with standard deviation 0.6 mm, smoothed by a
Savitzky-Golay filter because a roller touches the rail over a face, not a
point. Its Eq. (1) feeds rollers 7-12 with the same six rail signals as
rollers 1-6 (``e_7 = e_1, ..., e_12 = e_6``).

The paper gives neither the sample interval nor the filter window; the
defaults here are ASSUMED: ``sg_window = 21`` samples, ``sg_polyorder = 3``,
1 ms samples in time mode, 5 mm samples in position mode.

Filtering white noise of std ``sigma`` with FIR coefficients ``c`` gives std
``sigma * sqrt(sum(c**2))`` (:func:`filtered_sigma_ratio`). For the defaults
(21, 3) the ratio is 0.32795, so the std drops from 0.600 mm before to
0.197 mm after filtering (window 11: ratio 0.4555 -> 0.273 mm; window 51:
ratio 0.2101 -> 0.126 mm).

The noise is generated in NumPy (the reference path, and the only one in an FMU) or, where numba
is loaded, in the compiled loops of :mod:`components.rail_kernel`, which give the same bits
(numpy's seeding, PCG64 and ziggurat, the FIR tap by tap, the interpolation): ~3-4x faster for
the batched runner's chunks of seeds (:func:`stacked_excitations`), see ``benchmarks/bench_rail.py``.

Classes
-------
FilteredNoise
    Infinite, reproducible, lazily generated filtered white noise on an
    integer sample grid (one sequence per rail line).
TimeRailExcitation
    The paper's model: noise sampled in time, ``z`` ignored.
PositionRailExcitation
    A rail profile along the hoistway: the top rollers read it at
    ``z + top_offset``, the bottom rollers at ``z + top_offset - shoe_spacing``,
    so the excitation frequency scales with the car speed.
MeasuredRailExcitation
    A measured table against time or position (CSV).
"""

from __future__ import annotations

import functools
import importlib
import importlib.util
import inspect
import logging
import math
import sys
from collections import OrderedDict
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from numpy.typing import ArrayLike

from components.params import DEFAULT_PARAMS
from components.tables import read_table

logger = logging.getLogger(__name__)

# Roller heights of the default car: top shoes h_1 above the centroid, bottom
# shoes h_1 + h_2 below the top ones.
_TOP_OFFSET = DEFAULT_PARAMS.h_1
_SHOE_SPACING = DEFAULT_PARAMS.h_1 + DEFAULT_PARAMS.h_2

__all__ = [
    "EXCITATION_NAMES",
    "RAIL_MODES",
    "filtered_sigma_ratio",
    "FilteredNoise",
    "RailExcitation",
    "TimeRailExcitation",
    "PositionRailExcitation",
    "MeasuredRailExcitation",
    "make_rail",
    "stacked_excitations",
    "COMPILED",
]

EXCITATION_NAMES = tuple(f"e_{i}" for i in range(1, 13))
RAIL_MODES = ("time", "position", "measured")
N_LINES = 6
# Seed-sequence offset so that negative block indices stay non-negative entropy.
_BLOCK_OFFSET = 2**31
# Grid coordinates this close to an integer are taken as that sample, so
# queries on the integer time grid return the stored samples exactly.
_SNAP_TOL = 1e-9
#: whether numba is installed: the noise is then generated in the compiled loops of
#: :mod:`components.rail_kernel` (the same bits as the NumPy path, which stays the reference)
#: where numba is loaded anyway (the batched runner's Newmark step loads it) or for a batch of rails
#: (:func:`stacked_excitations`); a lone rail (an FMU, a single run) never imports numba for itself:
#: its whole ride costs ~15 ms in NumPy, the import ~0.5 s
COMPILED = importlib.util.find_spec("numba") is not None
_ENTROPY_LIMIT = 2**64  # the compiled seeding takes entropy values as uint64
#: rails per compiled interpolation: their spans of filtered noise (~100 KB each for 2048 steps) stay
#: in the cache while their rows are written
_GROUP = 16


def _kernel(load: bool = False):
    """:mod:`components.rail_kernel` if the compiled loops are to be used, else None.

    ``load``: import numba if it is not loaded yet (a batch of rails), else only if it is.
    """
    global COMPILED
    if not COMPILED or not (load or "numba" in sys.modules):
        return None
    try:
        # import_module, not sys.modules: it waits while another thread is still executing the module
        # (a study's figure thread runs a rail while its runner imports the kernels)
        return importlib.import_module("components.rail_kernel")
    except ImportError as exc:  # a numba without what the loops use (e.g. its copy of numpy's ziggurat tables)
        logger.warning("rail: the compiled loops are unavailable (%s); the noise is generated in NumPy", exc)
        COMPILED = False
        return None


def _check_sg(sg_window: int, sg_polyorder: int) -> None:
    """ValueError naming the bad Savitzky-Golay parameter."""
    if not isinstance(sg_polyorder, (int, np.integer)) or sg_polyorder < 0:
        raise ValueError(f"sg_polyorder: must be an integer >= 0, got {sg_polyorder!r}")
    if (not isinstance(sg_window, (int, np.integer)) or sg_window % 2 != 1
            or sg_window <= sg_polyorder):
        raise ValueError(
            f"sg_window: must be an odd integer > sg_polyorder={sg_polyorder}, got {sg_window!r}")


def _check_positive(name: str, value: float) -> None:
    if not (isinstance(value, (int, float, np.integer, np.floating))
            and math.isfinite(value) and value > 0):
        raise ValueError(f"{name}: must be a finite number > 0, got {value!r}")


def _check_finite(name: str, value: float) -> None:
    if not (isinstance(value, (int, float, np.integer, np.floating)) and math.isfinite(value)):
        raise ValueError(f"{name}: must be a finite number, got {value!r}")


def filtered_sigma_ratio(sg_window: int = 21, sg_polyorder: int = 3) -> float:
    """Std reduction of the Savitzky-Golay smoother on white noise.

    Parameters
    ----------
    sg_window : int
        Odd window length [samples].
    sg_polyorder : int
        Polynomial order, < ``sg_window``.

    Returns
    -------
    float [-]
        ``sqrt(sum(c**2))`` of the smoothing coefficients ``c``; 0.32795 for
        the defaults (21, 3).
    """
    _check_sg(sg_window, sg_polyorder)
    c = _smoothing_coeffs(sg_window, sg_polyorder)
    return float(np.sqrt(np.sum(c**2)))


def _dot(a: np.ndarray, b: np.ndarray) -> float:
    """``sum(a * b)`` added left to right (``cumsum`` is sequential; ``np.dot`` sums in the BLAS's order)."""
    return float(np.cumsum(a * b)[-1])


@functools.lru_cache(maxsize=16)
def _smoothing_coeffs(sg_window: int, sg_polyorder: int) -> np.ndarray:
    """Savitzky-Golay smoothing coefficients (sg_window,) for a dot product, read-only; computed once
    per window and order.

    The centre row of the least-squares fit of a polynomial of degree ``sg_polyorder`` over the
    window's points ``x = -h ... h`` (what ``scipy.signal.savgol_coeffs`` solves by lstsq on the
    Vandermonde matrix, which loses digits as ``h**order`` grows: 2e-14 at the default (21, 3), all of
    them at (21, 18)): ``c = sum_j q_j[h] q_j`` over an orthonormal basis ``q_0 ... q_order`` of the
    polynomials on the points, built by Arnoldi (``q_{j+1}`` is ``x q_j`` orthogonalized against
    ``q_0 ... q_j`` by modified Gram-Schmidt; "Vandermonde with Arnoldi", Brubeck, Nakatsukasa &
    Trefethen 2021): within 1e-14 of the exact fractions at every window and order. The points are
    symmetric, so ``q_j`` is even or odd with ``j`` and orthogonal to every ``q_i`` of the other parity
    exactly: only those of its own parity are projected out (half the work; every ``q_j`` stays exactly
    even or odd, ``c`` exactly symmetric). Element-wise operations and left-to-right sums in a fixed
    order, so ``fmus/native/ec_rail.c`` computes the same coefficients bit for bit. Work
    ``O(order**2 window)``: microseconds at the defaults, seconds at the largest window and order.
    """
    n_points, h = sg_window, (sg_window - 1) // 2
    x = np.arange(-h, h + 1, dtype=float)
    basis = [np.full(n_points, 1.0 / math.sqrt(n_points))]
    c = basis[0][h] * basis[0]
    for j in range(sg_polyorder):
        v = x * basis[j]
        for q in basis[(j + 1) % 2::2]:  # q_i of v's parity
            v = v - _dot(q, v) * q
        v = v / math.sqrt(_dot(v, v))
        basis.append(v)
        c = c + v[h] * v
    c.flags.writeable = False
    return c


class FilteredNoise:
    """Savitzky-Golay-filtered Gaussian white noise on an integer grid.

    Line ``j`` is an infinite raw sequence ``x_j[n]``, generated in blocks of
    ``block`` samples: block ``b`` comes from
    ``np.random.default_rng(np.random.SeedSequence([seed, j, b + 2**31]))``
    ``.standard_normal(block) * sigma``. The filtered value is the exact FIR
    smoother ``y_j[n] = sum_k c_k x_j[n - h + k]`` (``h = (sg_window-1)/2``)
    of the infinite sequence, using the neighbouring blocks for the margins,
    so a value does not depend on which samples were asked for before.

    Parameters
    ----------
    sigma : float [m], >= 0
        Std of the raw white noise.
    seed : int, >= 0
    sg_window : int
        Odd filter window [samples], ``sg_polyorder < sg_window <= 2*block+1``.
    sg_polyorder : int
    n_lines : int
        Number of independent sequences.
    block : int
        Samples per generated block.
    cache_blocks : int
        Filtered (and raw) blocks kept in a small LRU cache.
    """

    def __init__(self, sigma: float = 0.6e-3, seed: int = 0, sg_window: int = 21,
                 sg_polyorder: int = 3, n_lines: int = N_LINES, block: int = 4096,
                 cache_blocks: int = 16) -> None:
        if not (isinstance(sigma, (int, float, np.integer, np.floating))
                and math.isfinite(sigma) and sigma >= 0):
            raise ValueError(f"sigma: must be a finite number >= 0, got {sigma!r}")
        if not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"seed: must be an integer >= 0, got {seed!r}")
        for name, value in (("n_lines", n_lines), ("block", block), ("cache_blocks", cache_blocks)):
            if not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name}: must be an integer >= 1, got {value!r}")
        _check_sg(sg_window, sg_polyorder)
        if sg_window > 2 * block + 1:
            raise ValueError(f"sg_window: must be <= 2*block+1 = {2 * block + 1}, got {sg_window}")
        self.sigma = float(sigma)
        self.seed = int(seed)
        self.sg_window = int(sg_window)
        self.sg_polyorder = int(sg_polyorder)
        self.n_lines = int(n_lines)
        self.block = int(block)
        self.cache_blocks = int(cache_blocks)
        self.coeffs = _smoothing_coeffs(self.sg_window, self.sg_polyorder)
        self._half = (self.sg_window - 1) // 2
        self._raw_cache: OrderedDict[int, np.ndarray] = OrderedDict()
        self._filt_cache: OrderedDict[int, np.ndarray] = OrderedDict()
        self._tail_cache: OrderedDict[int, np.ndarray] = OrderedDict()  # compiled path: blocks' last h samples

    def _cached(self, cache: OrderedDict, b: int, make) -> np.ndarray:
        """LRU lookup; the cache only saves work, results do not depend on it."""
        if b in cache:
            cache.move_to_end(b)
            return cache[b]
        arr = make(b)
        cache[b] = arr
        if len(cache) > self.cache_blocks:
            cache.popitem(last=False)
        return arr

    def key(self) -> tuple:
        """What the values depend on (not the cache): equal keys give equal values."""
        return (self.sigma, self.seed, self.sg_window, self.sg_polyorder, self.n_lines, self.block)

    def _make_raw(self, b: int, m: int | None = None) -> np.ndarray:
        """The first ``m`` (default all) raw samples of block ``b``: ndarray (n_lines, m) [m].

        A stream's first ``m`` normals do not depend on how many more are drawn after them, so a
        block's head (the right margin of the filter) costs ``m`` draws, not ``block``.
        """
        m = self.block if m is None else m
        kernel = _kernel()
        if kernel is not None and self.seed < _ENTROPY_LIMIT and 0 <= b + _BLOCK_OFFSET < _ENTROPY_LIMIT:
            out = np.empty((self.n_lines, m))
            kernel.fill_normals(np.uint64(self.seed), np.uint64(b + _BLOCK_OFFSET), self.sigma, out)
            return out
        out = np.empty((self.n_lines, m))
        for j in range(self.n_lines):
            ss = np.random.SeedSequence([self.seed, j, b + _BLOCK_OFFSET])
            np.random.default_rng(ss).standard_normal(m, out=out[j])
            out[j] *= self.sigma  # in place: the product of x * sigma, without a temporary
        return out

    def _make_filtered(self, b: int) -> np.ndarray:
        h = self._half
        kernel = _kernel()
        if kernel is not None and h > 0:
            return self._make_filtered_compiled(kernel, b)
        core = self.raw_block(b)
        if h == 0:
            return core * self.coeffs[0]
        ext = np.concatenate([self.raw_block(b - 1)[:, -h:], core,
                              self.raw_block(b + 1)[:, :h]], axis=1)
        # the FIR sum tap by tap in a fixed order (y = c_0 x_0 + c_1 x_1 + ...), element-wise:
        # a matrix product's summation order is the BLAS's, this one ec_rail.c follows bit for bit
        n = self.block
        out = ext[:, 0:n] * self.coeffs[0]
        term = np.empty_like(out)
        for k in range(1, self.sg_window):
            np.multiply(ext[:, k:k + n], self.coeffs[k], out=term)
            out += term
        return out

    def _make_filtered_compiled(self, kernel, b: int) -> np.ndarray:
        """:meth:`_make_filtered` in the compiled loops, drawing only what the filter reads.

        Block ``b`` in full, of block ``b + 1`` its first ``h`` samples, of block ``b - 1`` its last
        ``h`` (kept from when it was filtered itself: a ride filters the blocks in turn). The raw
        blocks are not kept: a chunk of 256 rails would hold ~150 MB of them, out of the cache.
        """
        h = self._half
        core = self._raw_cache.get(b)
        core = self._make_raw(b) if core is None else core
        left = self._cached(self._tail_cache, b - 1, self._make_tail)
        head = self._raw_cache.get(b + 1)
        right = self._make_raw(b + 1, h) if head is None else head[:, :h]
        self._cached(self._tail_cache, b, lambda _b: core[:, -h:].copy())
        out = np.empty((self.n_lines, self.block))
        kernel.fir(left, core, right, self.coeffs, out)
        return out

    def _make_tail(self, b: int) -> np.ndarray:
        """The last ``h`` raw samples of block ``b``: ndarray (n_lines, h) [m]."""
        raw = self._raw_cache.get(b)
        return (self._make_raw(b) if raw is None else raw)[:, -self._half:].copy()

    def raw_block(self, b: int) -> np.ndarray:
        """Raw noise of block ``b``: ndarray (n_lines, block) [m]."""
        return self._cached(self._raw_cache, int(b), self._make_raw)

    def filtered_block(self, b: int) -> np.ndarray:
        """Filtered noise of block ``b``: ndarray (n_lines, block) [m]."""
        return self._cached(self._filt_cache, int(b), self._make_filtered)

    def _gather(self, n: ArrayLike, getter) -> np.ndarray:
        n = np.asarray(n)
        if n.size and not np.issubdtype(n.dtype, np.integer):
            raise ValueError(f"n: sample indices must be integers, got dtype {n.dtype}")
        flat = n.astype(np.int64).ravel()
        b = np.floor_divide(flat, self.block)
        off = flat - b * self.block
        out = np.empty((self.n_lines, flat.size))
        if flat.size:
            lo, hi = int(b.min()), int(b.max())
            if lo == hi:
                out[:] = getter(lo)[:, off]
            else:
                for bb in (np.unique(b) if hi - lo > 8 else range(lo, hi + 1)):
                    sel = b == bb
                    if sel.any():
                        out[:, sel] = getter(int(bb))[:, off[sel]]
        return out.reshape((self.n_lines,) + n.shape)

    def raw_values(self, n: ArrayLike) -> np.ndarray:
        """Unfiltered noise at integer samples ``n`` (...): ndarray (n_lines, ...) [m]."""
        return self._gather(n, self.raw_block)

    def values(self, n: ArrayLike) -> np.ndarray:
        """Filtered noise at integer samples ``n`` (...): ndarray (n_lines, ...) [m]."""
        return self._gather(n, self.filtered_block)

    def interp(self, s: ArrayLike, spacing: float) -> np.ndarray:
        """Filtered noise linearly interpolated between samples.

        Parameters
        ----------
        s : array_like (...) [s] or [m]
            Query coordinates; sample ``n`` sits at ``s = n * spacing``.
        spacing : float [s] or [m], > 0

        Returns
        -------
        ndarray (n_lines, ...) [m]
        """
        n0, frac = _grid_coordinates(s, spacing)
        dense = _dense_range(n0)
        if dense is not None:
            # a dense query (a stretch of the time grid or of the hoistway): the samples n0, n0 + 1
            # are read out of the one span lo..hi of filtered noise they lie in
            lo, hi = dense
            span = self._span(lo, hi)
            i = n0 - lo
            v0, v1 = span.take(i, axis=1), span.take(i + 1, axis=1)  # take: 3x faster than span[:, i]
        else:
            both = self.values(np.stack([n0, n0 + 1]))
            v0, v1 = both[:, 0], both[:, 1]
        return v0 + frac * (v1 - v0)

    def _span(self, lo: int, hi: int, out: np.ndarray | None = None) -> np.ndarray:
        """Filtered noise of the samples ``lo ... hi - 1``: ndarray (n_lines, hi - lo) [m] (as :meth:`values`),
        into ``out`` if given."""
        out = np.empty((self.n_lines, hi - lo)) if out is None else out
        # a span longer than a block (a whole ride) reads its end blocks only in part: the compiled
        # loops filter (and draw) just that part, uncached, unless the block is at hand
        kernel = _kernel() if hi - lo > self.block and self._half > 0 else None
        for b in range(lo // self.block, (hi - 1) // self.block + 1):
            s0, s1 = max(lo, b * self.block), min(hi, (b + 1) * self.block)
            c0, c1 = s0 - b * self.block, s1 - b * self.block
            if kernel is not None and c1 - c0 < self.block and b not in self._filt_cache:
                out[:, s0 - lo:s1 - lo] = self._filter_part(kernel, b, c0, c1)
            else:
                out[:, s0 - lo:s1 - lo] = self.filtered_block(b)[:, c0:c1]
        return out

    def _filter_part(self, kernel, b: int, c0: int, c1: int) -> np.ndarray:
        """Columns ``c0 ... c1 - 1`` of :meth:`filtered_block` ``(b)`` in the compiled loops: ndarray
        (n_lines, c1 - c0) [m], from the raw samples they read only (the block before only if
        ``c0 < h``, this one up to ``c1 + h``, the next one's first ``c1 + h - block``)."""
        h, n = self._half, self.block
        x0, x1 = c0 - h, c1 + h  # the raw samples read, in block b's coordinates
        none = np.empty((self.n_lines, 0))
        left = self._cached(self._tail_cache, b - 1, self._make_tail)[:, c0:] if x0 < 0 else none
        raw = self._raw_cache.get(b)
        if raw is None:
            raw = self._make_raw(b, min(n, x1))
            if x1 >= n:  # drawn in full: the next block's left margin
                self._cached(self._tail_cache, b, lambda _b: raw[:, -h:].copy())
        right = self._make_raw(b + 1, x1 - n) if x1 > n else none
        out = np.empty((self.n_lines, c1 - c0))
        kernel.fir(left, raw[:, max(0, x0):min(n, x1)], right, self.coeffs, out)
        return out


def _grid_coordinates(s: ArrayLike, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Samples ``n0`` (...) int64 and fractions ``frac`` (...) of queries ``s`` (...) [s] or [m] on a grid
    of ``spacing``: ``s = (n0 + frac) * spacing``, queries within :data:`_SNAP_TOL` of a sample on it."""
    s = _checked_queries(s, spacing)
    u = s / spacing
    r = np.rint(u)
    u = np.where(np.abs(u - r) <= _SNAP_TOL * np.maximum(1.0, np.abs(r)), r, u)
    n0 = np.floor(u).astype(np.int64)
    return n0, u - n0


def _dense_query(kernel, s: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray, tuple[int, int] | None]:
    """``n0, frac`` (P, n) of :func:`_grid_coordinates` of queries ``s`` (P, n), by the compiled
    ``kernel``, and their :func:`_dense_range`."""
    s = _checked_queries(s, spacing)
    n0, frac = np.empty(s.shape, dtype=np.int64), np.empty(s.shape)
    kernel.grid_coordinates(np.ascontiguousarray(s), float(spacing), _SNAP_TOL, n0, frac)
    return n0, frac, _dense_range(n0)


def _checked_queries(s: ArrayLike, spacing: float) -> np.ndarray:
    """``s`` as floats (``ValueError`` unless finite, and ``spacing`` > 0)."""
    _check_positive("spacing", spacing)
    s = np.asarray(s, dtype=float)
    if not np.all(np.isfinite(s)):
        raise ValueError("s: query coordinates must be finite")
    return s


def _dense_range(n0: np.ndarray) -> tuple[int, int] | None:
    """The samples ``lo ... hi - 1`` that queries between ``n0`` and ``n0 + 1`` read, if they are few
    enough to generate as one span (at most about twice the queries), else None."""
    lo, hi = (int(n0.min()), int(n0.max()) + 2) if n0.size else (0, 0)
    return (lo, hi) if 0 < hi - lo <= 2 * n0.size + 2 else None


class RailExcitation:
    """Base class: roller excitations ``e_1 ... e_12`` [m].

    Subclasses implement :meth:`excitation_many`; results depend only on the
    parameters and the query ``(t, z)``.
    """

    def excitation(self, t: float, z: float) -> np.ndarray:
        """Excitation at one instant.

        Parameters
        ----------
        t : float [s]
        z : float [m]
            Car centroid position.

        Returns
        -------
        ndarray (12,) [m] in :data:`EXCITATION_NAMES` order.
        """
        return self.excitation_many(np.array([float(t)]), np.array([float(z)]))[0]

    #: whether the excitation depends on the car position ``z`` (else on time only)
    depends_on_z = True

    def excitation_key(self) -> tuple:
        """A hashable key of what :meth:`excitation_many` depends on besides ``(t, z)``.

        Two rails with equal keys give equal (bit for bit) excitations at equal ``(t, z)``, so a
        batch of runs may compute one excitation per key (e.g. the parameter sets of a study that
        all ride rail seed 0). Caches (``cache_blocks``) are not part of it. The base class's key is
        the object itself: a subclass that does not define one is never shared.
        """
        return (type(self).__qualname__, self)

    def with_seed(self, seed: int, cache_blocks: int | None = None) -> "RailExcitation":
        """The same excitation with another random ``seed`` (``ValueError`` if it has none).

        ``cache_blocks`` bounds the noise blocks kept in memory (ensembles hold many).
        """
        raise ValueError(f"seed: {type(self).__name__} has no random seed")

    def excitation_many(self, t: ArrayLike, z: ArrayLike) -> np.ndarray:
        """Excitation at many instants.

        Parameters
        ----------
        t : array_like (n,) [s]
        z : array_like (n,) [m]
            Broadcast against ``t``.

        Returns
        -------
        ndarray (n, 12) [m]
        """
        raise NotImplementedError

    @staticmethod
    def _tz(t: ArrayLike, z: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        t, z = np.broadcast_arrays(np.atleast_1d(np.asarray(t, dtype=float)),
                                   np.atleast_1d(np.asarray(z, dtype=float)))
        if t.ndim != 1:
            raise ValueError(f"t, z: expected 1-D arrays, got shape {t.shape}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(z))):
            raise ValueError("t, z: must be finite")
        return t, z


class _NoiseRail(RailExcitation):
    """A rail of :class:`FilteredNoise` read by one reader (time mode) or two (position mode: the top
    and the bottom rollers).

    Subclasses give the readers' coordinates on the noise grid; in the compiled loops
    (:data:`COMPILED`) the rows are written straight from the filtered lines (same bits as the
    NumPy path, which each subclass keeps as the reference).
    """

    noise: FilteredNoise

    def _readers(self, t: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, float]:
        """Query coordinates (P, n) [s] or [m] of ``t, z`` (n,) and the noise sample spacing."""
        raise NotImplementedError

    def _readers_key(self) -> tuple:
        """What :meth:`_readers` depends on: rails with equal keys read the same coordinates."""
        raise NotImplementedError

    def _reference(self, t: np.ndarray, z: np.ndarray) -> np.ndarray:
        """:meth:`excitation_many` of checked ``t, z`` (n,) in NumPy: ndarray (n, 12) [m]."""
        raise NotImplementedError

    def excitation_many(self, t: ArrayLike, z: ArrayLike) -> np.ndarray:
        t, z = self._tz(t, z)
        kernel = _kernel()
        if kernel is None:
            return self._reference(t, z)
        out = np.empty((t.size, 1, 12))
        _noise_rows(kernel, [self], t, z, _dense_query(kernel, *self._readers(t, z)), out)
        return out[:, 0]


class TimeRailExcitation(_NoiseRail):
    """The paper's excitation: filtered noise sampled in time.

    Rollers 7-12 read the same six lines as rollers 1-6 (paper Eq. 1); the car
    position is ignored.

    Parameters
    ----------
    sigma : float [m]
        Raw noise std (paper: 0.6 mm).
    seed : int
    sg_window, sg_polyorder : int
        Savitzky-Golay window [samples] and order (assumed 21, 3).
    sample_interval : float [s], > 0
        Noise sample interval (assumed 1 ms).
    """

    def __init__(self, sigma: float = 0.6e-3, seed: int = 0, sg_window: int = 21,
                 sg_polyorder: int = 3, sample_interval: float = 1e-3) -> None:
        _check_positive("sample_interval", sample_interval)
        self.noise = FilteredNoise(sigma, seed, sg_window, sg_polyorder)
        self.sample_interval = float(sample_interval)

    depends_on_z = False

    def with_seed(self, seed: int, cache_blocks: int | None = None) -> "TimeRailExcitation":
        n = self.noise
        other = TimeRailExcitation(n.sigma, seed, n.sg_window, n.sg_polyorder, self.sample_interval)
        if cache_blocks is not None:
            other.noise.cache_blocks = int(cache_blocks)
        return other

    def excitation_key(self) -> tuple:
        return ("time", self.sample_interval) + self.noise.key()

    def excitation_many(self, t: ArrayLike, z: ArrayLike = 0.0) -> np.ndarray:
        return super().excitation_many(t, z)

    def _readers(self, t: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, float]:
        return t[None], self.sample_interval

    def _readers_key(self) -> tuple:
        return ("time", self.sample_interval)

    def _reference(self, t: np.ndarray, z: np.ndarray) -> np.ndarray:
        e = self.noise.interp(t, self.sample_interval)  # (6, n)
        return np.concatenate([e, e], axis=0).T


class PositionRailExcitation(_NoiseRail):
    """Filtered-noise rail profile along the hoistway.

    Rollers 1-6 read line ``j`` at height ``z + top_offset``, rollers 7-12 the
    same line at ``(z - shoe_spacing) + top_offset``: the bottom rollers at car
    position ``z`` see what the top rollers saw at ``z - shoe_spacing``, and
    at speed ``v`` a rail wavelength ``L`` excites at ``v / L``.

    Parameters
    ----------
    sigma : float [m]
    seed : int
    sg_window, sg_polyorder : int
    sample_spacing : float [m], > 0
        Rail profile sample spacing (assumed 5 mm).
    shoe_spacing : float [m], > 0
        Vertical distance between top and bottom guide shoes.
    top_offset : float [m]
        Height of the top shoes above the car centroid.
    """

    def __init__(self, sigma: float = 0.6e-3, seed: int = 0, sg_window: int = 21,
                 sg_polyorder: int = 3, sample_spacing: float = 5e-3,
                 shoe_spacing: float = _SHOE_SPACING, top_offset: float = _TOP_OFFSET) -> None:
        _check_positive("sample_spacing", sample_spacing)
        _check_positive("shoe_spacing", shoe_spacing)
        _check_finite("top_offset", top_offset)
        self.noise = FilteredNoise(sigma, seed, sg_window, sg_polyorder)
        self.sample_spacing = float(sample_spacing)
        self.shoe_spacing = float(shoe_spacing)
        self.top_offset = float(top_offset)

    def with_seed(self, seed: int, cache_blocks: int | None = None) -> "PositionRailExcitation":
        n = self.noise
        other = PositionRailExcitation(n.sigma, seed, n.sg_window, n.sg_polyorder, self.sample_spacing,
                                       self.shoe_spacing, self.top_offset)
        if cache_blocks is not None:
            other.noise.cache_blocks = int(cache_blocks)
        return other

    def excitation_key(self) -> tuple:
        return ("position", self.sample_spacing, self.shoe_spacing, self.top_offset) + self.noise.key()

    def _readers(self, t: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, float]:
        # same operation order as a top-roller query at z - shoe_spacing,
        # so the delay identity holds bit for bit
        return np.stack([z + self.top_offset, (z - self.shoe_spacing) + self.top_offset]), self.sample_spacing

    def _readers_key(self) -> tuple:
        return ("position", self.sample_spacing, self.shoe_spacing, self.top_offset)

    def _reference(self, t: np.ndarray, z: np.ndarray) -> np.ndarray:
        heights, spacing = self._readers(t, z)
        e = self.noise.interp(heights, spacing)  # (6, 2, n)
        return np.concatenate([e[:, 0], e[:, 1]], axis=0).T


class MeasuredRailExcitation(RailExcitation):
    """Excitation interpolated from a measured table.

    Linear interpolation, end values held outside the table.

    - ``E`` (n, 6), ``variable="time"``: rail lines vs time, rollers 7-12
      repeat rollers 1-6 (as in the paper).
    - ``E`` (n, 6), ``variable="position"``: rail lines vs height along the
      hoistway, read at ``z + top_offset`` (rollers 1-6) and
      ``(z - shoe_spacing) + top_offset`` (rollers 7-12).
    - ``E`` (n, 12): per-roller records vs time or car position ``z``, used
      as given (no offsets).

    Parameters
    ----------
    x : array_like (n,) [s] or [m], strictly increasing
    E : array_like (n, 6) or (n, 12) [m]
    variable : {"time", "position"}
    top_offset : float [m]
    shoe_spacing : float [m], > 0
    """

    def __init__(self, x: ArrayLike, E: ArrayLike, variable: str = "time",
                 top_offset: float = _TOP_OFFSET, shoe_spacing: float = _SHOE_SPACING) -> None:
        x = np.asarray(x, dtype=float)
        E = np.asarray(E, dtype=float)
        if variable not in ("time", "position"):
            raise ValueError(f"variable: expected 'time' or 'position', got {variable!r}")
        if x.ndim != 1 or x.size < 1:
            raise ValueError("x: expected a non-empty 1-D array")
        if E.ndim != 2 or E.shape[0] != x.size or E.shape[1] not in (6, 12):
            raise ValueError(f"E: expected shape ({x.size}, 6) or ({x.size}, 12), got {E.shape}")
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(E))):
            raise ValueError("x, E: values must be finite")
        if np.any(np.diff(x) <= 0.0):
            raise ValueError("x: must be strictly increasing")
        _check_finite("top_offset", top_offset)
        _check_positive("shoe_spacing", shoe_spacing)
        self.x, self.E, self.variable = x, E, variable
        self.depends_on_z = variable == "position"
        self.top_offset = float(top_offset)
        self.shoe_spacing = float(shoe_spacing)

    @classmethod
    def from_csv(cls, path: str | Path, top_offset: float = _TOP_OFFSET,
                 shoe_spacing: float = _SHOE_SPACING) -> "MeasuredRailExcitation":
        """Read a headed CSV: first column ``t`` [s] or ``z`` [m], then
        ``e_1 ... e_6`` (rail lines) or ``e_1 ... e_12`` (per roller) [m]."""
        first, x, cols = read_table(path, first=("t", "z"), allowed=EXCITATION_NAMES)
        n_cols = 12 if any(c in cols for c in EXCITATION_NAMES[6:]) else 6
        missing = [name for name in EXCITATION_NAMES[:n_cols] if name not in cols]
        if missing:
            raise ValueError(f"{path}: missing column {missing[0]!r}")
        E = np.column_stack([cols[name] for name in EXCITATION_NAMES[:n_cols]])
        variable = "time" if first == "t" else "position"
        try:
            return cls(x, E, variable, top_offset=top_offset, shoe_spacing=shoe_spacing)
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None

    def _lookup(self, q: np.ndarray) -> np.ndarray:
        """Table rows at ``q`` (m,): ndarray (m, k) [m]."""
        return np.stack([np.interp(q, self.x, self.E[:, i]) for i in range(self.E.shape[1])],
                        axis=-1)

    def excitation_key(self) -> tuple:
        return ("measured", self.variable, self.top_offset, self.shoe_spacing, self.E.shape,
                self.x.tobytes(), self.E.tobytes())

    def excitation_many(self, t: ArrayLike, z: ArrayLike) -> np.ndarray:
        t, z = self._tz(t, z)
        q = t if self.variable == "time" else z
        if self.E.shape[1] == 12:
            return self._lookup(q)
        if self.variable == "time":
            e = self._lookup(q)
            return np.concatenate([e, e], axis=1)
        top = self._lookup(z + self.top_offset)
        bottom = self._lookup((z - self.shoe_spacing) + self.top_offset)
        return np.concatenate([top, bottom], axis=1)


def stacked_excitations(rails: Sequence[RailExcitation], t: ArrayLike, z: ArrayLike,
                        out: np.ndarray | None = None) -> np.ndarray:
    """Excitations of many rails at the same instants: ndarray (n, len(rails), 12) [m].

    Equal to ``np.stack([rail.excitation_many(t, z) for rail in rails], axis=1)``, with one
    :meth:`~RailExcitation.excitation_many` per distinct :meth:`~RailExcitation.excitation_key`
    (by the first rail of each key, so its noise cache serves successive calls): the parameter
    sets of a study that all ride one rail seed cost one excitation. In the compiled loops
    (:data:`COMPILED`) the noise rails are written straight into the stack.

    ``out``: an array (n, len(rails), 12) float64 to write into (and return), e.g. the previous
    block's: a fresh stack of 256 rails over 2048 steps is 50 MB of new pages per call.
    """
    if out is not None:
        shape = (RailExcitation._tz(t, z)[0].size, len(rails), 12)
        if out.shape != shape or out.dtype != np.float64:
            raise ValueError(f"out: expected a float64 array of shape {shape}, got {out.dtype} {out.shape}")
    keys = [rail.excitation_key() for rail in rails]
    first: dict[tuple, int] = {}
    for i, key in enumerate(keys):
        first.setdefault(key, i)
    distinct = len(first) == len(rails)
    unique = _excitations([rails[i] for i in first.values()], t, z, out if distinct else None)
    if distinct:
        return unique
    column = {key: j for j, key in enumerate(first)}
    return np.take(unique, [column[key] for key in keys], axis=1, out=out)


def _excitations(rails: list[RailExcitation], t: ArrayLike, z: ArrayLike,
                 out: np.ndarray | None = None) -> np.ndarray:
    """``np.stack([rail.excitation_many(t, z) for rail in rails], axis=1, out=out)``: ndarray (n, len(rails), 12) [m].

    Noise rails in the compiled loops share their readers' grid coordinates (computed once per
    :meth:`_NoiseRail._readers_key`, not per rail) and are written into the stack row by row, a
    group of successive rails of one key at a time.
    """
    kernel = _kernel(load=len(rails) > 1)
    if kernel is None or not all(isinstance(rail, _NoiseRail) for rail in rails):
        return np.stack([rail.excitation_many(t, z) for rail in rails], axis=1, out=out)
    t, z = RailExcitation._tz(t, z)
    out = np.empty((t.size, len(rails), 12)) if out is None else out
    queries: dict[tuple, tuple] = {}
    r0 = 0
    while r0 < len(rails):
        key = rails[r0]._readers_key()
        r1 = r0 + 1
        while r1 < len(rails) and r1 - r0 < _GROUP and rails[r1]._readers_key() == key:
            r1 += 1
        if key not in queries:
            queries[key] = _dense_query(kernel, *rails[r0]._readers(t, z))
        _noise_rows(kernel, rails[r0:r1], t, z, queries[key], out[:, r0:r1])
        r0 = r1
    return out


def _noise_rows(kernel, rails: Sequence[_NoiseRail], t: np.ndarray, z: np.ndarray, query: tuple,
                out: np.ndarray) -> None:
    """Rows of noise rails that read the same coordinates into ``out`` (n, len(rails), 12) [m].

    ``query``: :func:`_dense_query` of their readers. A dense query goes through the compiled
    ``kernel`` (the rails' spans of filtered noise, then the interpolation); a sparse one, or a rail
    of other than six lines, through the NumPy reference.
    """
    n0, frac, dense = query
    if dense is None or any(rail.noise.n_lines != N_LINES for rail in rails):
        for g, rail in enumerate(rails):
            out[:, g] = rail._reference(t, z)
        return
    lo, hi = dense
    spans = np.empty((len(rails), N_LINES, hi - lo))
    for g, rail in enumerate(rails):
        rail.noise._span(lo, hi, spans[g])
    kernel.interp_lines(spans, n0 - lo, frac, out)


def make_rail(mode: str, **params: Any) -> RailExcitation:
    """Build a rail excitation from an FMU/scenario description.

    Parameters
    ----------
    mode : {"time", "position", "measured"}
    **params
        Keyword arguments of :class:`TimeRailExcitation`,
        :class:`PositionRailExcitation`, or for ``"measured"`` ``file`` plus
        optional ``top_offset``, ``shoe_spacing``.

    Returns
    -------
    RailExcitation
    """
    builders = {
        "time": TimeRailExcitation,
        "position": PositionRailExcitation,
        "measured": MeasuredRailExcitation.from_csv,
    }
    if mode not in builders:
        raise ValueError(f"mode: unknown rail mode {mode!r}, expected one of {RAIL_MODES}")
    params = dict(params)
    if mode == "measured":
        if "file" not in params:
            raise ValueError("file: required for rail mode 'measured'")
        params["path"] = params.pop("file")
    allowed = set(inspect.signature(builders[mode]).parameters)
    extra = set(params) - allowed
    if extra:
        raise ValueError(f"params: unexpected parameter(s) {sorted(extra)} for rail mode {mode!r}")
    return builders[mode](**params)
