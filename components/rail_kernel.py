"""The rail noise's compiled loops (numba): seeding, normals, FIR smoother, interpolation.

:class:`components.rail.FilteredNoise` draws block ``b`` of line ``j`` from
``np.random.default_rng(np.random.SeedSequence([seed, j, b + 2**31])).standard_normal(m)``
and smooths it with the Savitzky-Golay FIR tap by tap. In NumPy a 4096-sample block of one line
costs ~30 us of seeding (the ``SeedSequence`` and ``Generator`` objects) and ~60 us of normals
(numpy's ziggurat draws through a function pointer per number), the 21-tap FIR of six lines
~0.7 ms (40 passes over the block). Here the same arithmetic runs in compiled loops:

* :func:`fill_normals`: numpy's ``SeedSequence`` hash, PCG64's seeding and step (XSL-RR
  output, its 128-bit arithmetic in LLVM's ``i128``) and numpy's 256-layer ziggurat
  (``random_standard_normal``, with the tables numba holds for its own ``Generator``
  support), bit for bit, as ``fmus/native/ec_random.c`` repeats them in C;
* :func:`fir`: ``y = c_0 x_0 + c_1 x_1 + ...`` tap by tap, each product rounded then added
  (as NumPy's element-wise passes), no fast-math: LLVM neither reorders the sums nor fuses
  multiply-adds, so the bits are NumPy's on any IEEE-754 machine;
* :func:`interp_lines`: ``v0 + frac * (v1 - v0)`` of :meth:`FilteredNoise.interp`, written
  straight into the excitation rows (time mode: the six lines twice, paper Eq. 1).

numba is optional, as for :mod:`components.transition_kernel`: :mod:`components.rail` imports
this module only when it generates in it, never in an FMU (which bundles ``components/`` with
numpy and scipy only), and keeps its NumPy path as the reference (``tests/test_rail_kernel.py``
holds the two equal bit for bit).
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic
# numpy's ziggurat tables (ki, wi, fi) as numba's Generator support holds them; the tests compare
# the normals with numpy's over enough draws to read every layer, the wedges and the tail
from numba.np.random._constants import fi_double, ki_double, wi_double, ziggurat_nor_inv_r, ziggurat_nor_r

from components.transition_kernel import _jit

_M32 = np.uint64(0xFFFFFFFF)
# SeedSequence's hash constants (numpy's bit_generator.pyx)
_INIT_A = np.uint64(0x43B0D7E5)
_MULT_A = np.uint64(0x931E8875)
_INIT_B = np.uint64(0x8B51F9DD)
_MULT_B = np.uint64(0x58F38DED)
_MIX_MULT_L = np.uint64(0xCA01F9DD)
_MIX_MULT_R = np.uint64(0x4973F715)
_POOL = 4
# PCG64's default 128-bit multiplier
_PCG_MULT = (0x2360ED051FC65DA4 << 64) | 0x4385DF649FCCF645
_U0, _U1 = np.uint64(0), np.uint64(1)


@intrinsic
def _pcg_step(typingctx, hi, lo, inc_hi, inc_lo):
    """PCG64's step ``state * MULT + inc`` mod 2**128 on ``(hi, lo)`` words, in LLVM's ``i128``
    (one 64x64->128 multiply and two low ones on x86-64)."""
    def codegen(context, builder, signature, args):
        wide, narrow = ir.IntType(128), ir.IntType(64)
        shift = ir.Constant(wide, 64)

        def join(high, low):
            return builder.or_(builder.shl(builder.zext(high, wide), shift), builder.zext(low, wide))

        state = builder.add(builder.mul(join(args[0], args[1]), ir.Constant(wide, _PCG_MULT)),
                            join(args[2], args[3]))
        return context.make_tuple(builder, signature.return_type,
                                  [builder.trunc(builder.lshr(state, shift), narrow), builder.trunc(state, narrow)])
    return types.UniTuple(types.uint64, 2)(types.uint64, types.uint64, types.uint64, types.uint64), codegen


@_jit
def _hashmix(value, hash_const):
    """SeedSequence's ``hashmix`` on 32-bit words held in uint64: ``(value, next hash_const)``."""
    value = (value ^ hash_const) & _M32
    hash_const = (hash_const * _MULT_A) & _M32
    value = (value * hash_const) & _M32
    value ^= value >> np.uint64(16)
    return value, hash_const


@_jit
def _mix(x, y):
    result = (_MIX_MULT_L * x - _MIX_MULT_R * y) & _M32
    return result ^ (result >> np.uint64(16))


@_jit
def _words(values, out):
    """The 32-bit words of the entropy ``values`` (uint64), as SeedSequence splits each int: count."""
    n = 0
    for v in values:
        if v == _U0:
            out[n] = _U0
            n += 1
        while v > _U0:
            out[n] = v & _M32
            n += 1
            v >>= np.uint64(32)
    return n


@_jit
def _pcg64_state(values):
    """PCG64 ``(state_hi, state_lo, inc_hi, inc_lo)`` of ``PCG64(SeedSequence(values))``."""
    words = np.zeros(2 * values.size, dtype=np.uint64)
    n = _words(values, words)
    pool = np.zeros(_POOL, dtype=np.uint64)
    hc = _INIT_A
    for i in range(_POOL):
        pool[i], hc = _hashmix(words[i] if i < n else _U0, hc)
    for src in range(_POOL):
        for dst in range(_POOL):
            if src != dst:
                mixed, hc = _hashmix(pool[src], hc)
                pool[dst] = _mix(pool[dst], mixed)
    for src in range(_POOL, n):
        for dst in range(_POOL):
            mixed, hc = _hashmix(words[src], hc)
            pool[dst] = _mix(pool[dst], mixed)
    # generate_state(4, uint64): 8 words, read in pairs as little-endian uint64
    v = np.zeros(4, dtype=np.uint64)
    hb = _INIT_B
    for i in range(8):
        w = (pool[i % _POOL] ^ hb) & _M32
        hb = (hb * _MULT_B) & _M32
        w = (w * hb) & _M32
        w ^= w >> np.uint64(16)
        v[i // 2] |= w << np.uint64(32 * (i % 2))
    # PCG's srandom(initstate = v[0:2], initseq = v[2:4]): inc = initseq << 1 | 1; step; += initstate; step
    inc_hi = (v[2] << _U1) | (v[3] >> np.uint64(63))
    inc_lo = (v[3] << _U1) | _U1
    hi, lo = _pcg_step(_U0, _U0, inc_hi, inc_lo)
    lo_sum = lo + v[1]
    hi = hi + v[0] + (_U1 if lo_sum < lo else _U0)
    hi, lo = _pcg_step(hi, lo_sum, inc_hi, inc_lo)
    return hi, lo, inc_hi, inc_lo


@_jit
def _output(hi, lo):
    """PCG64's XSL-RR output of a state."""
    x = hi ^ lo
    rot = hi >> np.uint64(58)
    return (x >> rot) | (x << ((np.uint64(64) - rot) & np.uint64(63)))


@_jit
def _next_double(state):
    """numpy's ``next_double`` (53 bits) of the PCG64 ``state`` (4,) uint64, advanced in place."""
    state[0], state[1] = _pcg_step(state[0], state[1], state[2], state[3])
    return np.float64(np.int64(_output(state[0], state[1]) >> np.uint64(11))) * (1.0 / 9007199254740992.0)


@_jit
def _finish_normal(state, idx, rabs, x):
    """A draw the ziggurat's rectangle rejected, finished on the stream ``state`` (4,), advanced in place.

    The rare branches (~0.7 % of draws): the tail beyond ``r`` (``idx == 0``) or a wedge, then, if
    the wedge rejects too, whole draws again until one is accepted.
    """
    while True:
        if idx == 0:
            while True:
                xx = -ziggurat_nor_inv_r * np.log1p(-_next_double(state))
                yy = -np.log1p(-_next_double(state))
                if yy + yy > xx * xx:
                    return -(ziggurat_nor_r + xx) if (rabs >> np.uint64(8)) & _U1 else ziggurat_nor_r + xx
        if (fi_double[idx - _U1] - fi_double[idx]) * _next_double(state) + fi_double[idx] < np.exp(-0.5 * x * x):
            return x
        state[0], state[1] = _pcg_step(state[0], state[1], state[2], state[3])
        idx, rabs, x = _ziggurat_layer(_output(state[0], state[1]))
        if rabs < ki_double[idx]:
            return x


@_jit
def _ziggurat_layer(r):
    """Layer ``idx``, magnitude bits ``rabs`` and candidate ``x`` of the 64 random bits ``r``."""
    idx = r & np.uint64(0xFF)
    r >>= np.uint64(8)
    rabs = (r >> _U1) & np.uint64(0x000FFFFFFFFFFFFF)
    x = np.float64(np.int64(rabs)) * wi_double[idx]  # rabs < 2**52: exact either way
    return idx, rabs, -x if r & _U1 else x


@_jit
def fill_normals(seed, block_entropy, sigma, out):
    """``out[j] = default_rng(SeedSequence([seed, j, block_entropy])).standard_normal(m) * sigma``, bit for bit.

    Parameters
    ----------
    seed, block_entropy : uint64
        The first and last entropy values of every line's stream (the rail seed, ``b + 2**31``).
    sigma : float
    out : ndarray (n_lines, m) float64
        Written: the first ``m`` normals of each line's stream times ``sigma``.

    Two lines are drawn side by side: PCG64's step is one chain of dependent multiplies, two
    independent chains keep the multiplier busy (~1.3x).
    """
    entropy = np.empty(3, dtype=np.uint64)
    entropy[0], entropy[2] = seed, block_entropy
    a = np.empty(4, dtype=np.uint64)
    b = np.empty(4, dtype=np.uint64)
    n_lines = out.shape[0]
    for j in range(0, n_lines, 2):
        jb = min(j + 1, n_lines - 1)  # an odd last line is drawn twice
        entropy[1] = j
        a[0], a[1], a[2], a[3] = _pcg64_state(entropy)
        entropy[1] = jb
        b[0], b[1], b[2], b[3] = _pcg64_state(entropy)
        ha, la, hb, lb = a[0], a[1], b[0], b[1]
        for i in range(out.shape[1]):
            ha, la = _pcg_step(ha, la, a[2], a[3])
            hb, lb = _pcg_step(hb, lb, b[2], b[3])
            idx, rabs, xa = _ziggurat_layer(_output(ha, la))
            if not rabs < ki_double[idx]:
                a[0], a[1] = ha, la
                xa = _finish_normal(a, idx, rabs, xa)
                ha, la = a[0], a[1]
            idx, rabs, xb = _ziggurat_layer(_output(hb, lb))
            if not rabs < ki_double[idx]:
                b[0], b[1] = hb, lb
                xb = _finish_normal(b, idx, rabs, xb)
                hb, lb = b[0], b[1]
            out[j, i] = xa * sigma
            out[jb, i] = xb * sigma


#: outputs per tile of the FIR: the tile's accumulators and input stay in the first-level cache
_FIR_TILE = 512


@_jit
def fir(left, core, right, coeffs, out):
    """``out[j, i] = sum_k coeffs[k] * x_j[i + k]``, tap by tap (k ascending), each product rounded.

    Each output's sum is NumPy's ``((c_0 x_0 + c_1 x_1) + c_2 x_2) + ...``, in tiles of outputs that
    stay in the first-level cache. ``x_j = [left[j], core[j], right[j]]`` (``n + w - 1`` samples),
    put together one line at a time in a scratch row (a concatenation of all lines would be a fresh
    array of the whole block).

    Parameters
    ----------
    left, core, right : ndarray (n_lines, ...)
        The samples the outputs read: e.g. the end of the block before, the block, the start of the
        block after.
    coeffs : ndarray (w,)
    out : ndarray (n_lines, n), written
    """
    a, b, n = left.shape[1], left.shape[1] + core.shape[1], out.shape[1]
    x = np.empty(b + right.shape[1])
    if x.size != n + coeffs.size - 1:
        raise ValueError("fir: the samples must number the outputs plus the window minus one")
    acc = np.empty(_FIR_TILE)
    for j in range(out.shape[0]):
        x[:a] = left[j]
        x[a:b] = core[j]
        x[b:] = right[j]
        for i0 in range(0, n, _FIR_TILE):
            m = min(_FIR_TILE, n - i0)
            c = coeffs[0]
            for t in range(m):
                acc[t] = x[i0 + t] * c
            k = 1
            while k + 4 <= coeffs.size:  # four taps a pass, added one after the other: a quarter of the passes
                c1, c2, c3, c4 = coeffs[k], coeffs[k + 1], coeffs[k + 2], coeffs[k + 3]
                x1, x2 = x[i0 + k:i0 + k + m], x[i0 + k + 1:i0 + k + 1 + m]
                x3, x4 = x[i0 + k + 2:i0 + k + 2 + m], x[i0 + k + 3:i0 + k + 3 + m]
                for t in range(m):
                    acc[t] = (((acc[t] + x1[t] * c1) + x2[t] * c2) + x3[t] * c3) + x4[t] * c4
                k += 4
            while k < coeffs.size:
                c = coeffs[k]
                xs = x[i0 + k:i0 + k + m]
                for t in range(m):
                    acc[t] += xs[t] * c
                k += 1
            for t in range(m):
                out[j, i0 + t] = acc[t]


@_jit
def grid_coordinates(s, spacing, tol, n0, frac):
    """:func:`components.rail._grid_coordinates` of queries ``s`` (P, n): ``n0`` (P, n) int64 and
    ``frac`` (P, n), written (the same operations: ``u = s / spacing``, snapped to ``rint(u)`` within
    ``tol * max(1, |rint(u)|)``, ``n0 = floor(u)``, ``frac = u - n0``)."""
    for p in range(s.shape[0]):
        for q in range(s.shape[1]):
            u = s[p, q] / spacing
            r = np.rint(u)
            if np.abs(u - r) <= tol * max(1.0, np.abs(r)):
                u = r
            n = np.int64(np.floor(u))
            n0[p, q] = n
            frac[p, q] = u - np.float64(n)


@_jit
def interp_lines(spans, index, frac, out):
    """Excitation rows from filtered lines: ``v0 + frac * (v1 - v0)`` of :meth:`FilteredNoise.interp`.

    Parameters
    ----------
    spans : ndarray (G, n_lines, L)
        Filtered noise of ``G`` rails over the samples the queries lie between.
    index, frac : ndarray (P, n)
        Query ``q`` of reader ``p`` lies ``frac[p, q]`` past sample ``index[p, q]`` of the spans.
    out : ndarray (n, G, 2 * n_lines), written
        Column ``p * n_lines + j`` of rail ``g`` is its line ``j`` read by reader ``p`` (position
        mode: top and bottom rollers); with one reader (time mode) both halves hold it. Row by row,
        all rails at once: a row of a stack of many rails is one stretch of memory, a rail's column
        of it thousands of pages.
    """
    n_rails, n_lines = spans.shape[0], spans.shape[1]
    readers = index.shape[0]
    for q in range(index.shape[1]):
        for p in range(readers):
            i, f = index[p, q], frac[p, q]
            c0 = p * n_lines
            c1 = n_lines if readers == 1 else c0  # time mode: the second half repeats the first
            for g in range(n_rails):  # indexed, not sliced: a view per row would cost a reference count
                for j in range(n_lines):
                    v0 = spans[g, j, i]
                    v = v0 + f * (spans[g, j, i + 1] - v0)
                    out[q, g, c0 + j] = v
                    out[q, g, c1 + j] = v
