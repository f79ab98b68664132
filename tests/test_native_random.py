"""ec_random.c against numpy: SeedSequence -> PCG64 -> standard_normal, bit for bit.

The rail draws its raw noise as ``np.random.default_rng(np.random.SeedSequence([seed, line,
block + 2**31])).standard_normal(block)`` (components/rail.py); the native FMU must give the
same numbers, so every stage is compared with numpy: the entropy pool, generate_state, the
PCG64 outputs, next_double and the normals (ziggurat rectangle, wedge and tail branches).
"""

from __future__ import annotations

import ctypes

import numpy as np
import pytest

from fmus import native_ziggurat
from native_lib import native_library

#: the ziggurat's tail edge: a normal beyond it came from the tail branch
TAIL = native_ziggurat.NOR_R


class U128(ctypes.Structure):
    _fields_ = [("hi", ctypes.c_uint64), ("lo", ctypes.c_uint64)]


class PCG64(ctypes.Structure):
    _fields_ = [("state", U128), ("inc", U128)]


@pytest.fixture(scope="module")
def lib():
    lib = native_library(["ec_random.c"])
    u32p, u64p, dp = (np.ctypeslib.ndpointer(t, flags="C_CONTIGUOUS") for t in (np.uint32, np.uint64, np.float64))
    lib.ec_int_to_words.argtypes = [ctypes.c_uint64, u32p]
    lib.ec_int_to_words.restype = ctypes.c_size_t
    lib.ec_seed_sequence_pool.argtypes = [u32p, ctypes.c_size_t, u32p]
    lib.ec_seed_sequence_generate_state.argtypes = [u32p, u32p, ctypes.c_size_t]
    lib.ec_pcg64_from_entropy.argtypes = [ctypes.POINTER(PCG64), u64p, ctypes.c_size_t]
    lib.ec_pcg64_next64.argtypes = [ctypes.POINTER(PCG64)]
    lib.ec_pcg64_next64.restype = ctypes.c_uint64
    lib.ec_pcg64_next_double.argtypes = [ctypes.POINTER(PCG64)]
    lib.ec_pcg64_next_double.restype = ctypes.c_double
    lib.ec_standard_normal_fill.argtypes = [ctypes.POINTER(PCG64), ctypes.c_size_t, dp]
    return lib


def _rng(lib, entropy) -> PCG64:
    rng = PCG64()
    values = np.array(entropy, dtype=np.uint64)
    lib.ec_pcg64_from_entropy(ctypes.byref(rng), values, values.size)
    return rng


def _words(value: int) -> list[int]:
    """numpy's _int_to_uint32_array: little-endian 32-bit words (0 -> [0])."""
    return [(value >> (32 * k)) & 0xFFFFFFFF for k in range(max(1, (value.bit_length() + 31) // 32))]


def _normals(lib, rng: PCG64, n: int) -> np.ndarray:
    out = np.empty(n)
    lib.ec_standard_normal_fill(ctypes.byref(rng), n, out)
    return out


#: entropy words of every size: 0, 32-bit edges, 64-bit edges (2**63 ...)
BIG = [0, 1, 2, 2**31, 2**32 - 1, 2**32, 2**32 + 1, 2**53 + 7, 2**63 - 1, 2**63, 2**63 + 12345, 2**64 - 1]
#: entropies of 1 ... 9 values (more words than the 4-word pool), the rail's [seed, line, block + 2**31]
ENTROPIES = ([[v] for v in BIG] + [BIG[:k] for k in range(2, len(BIG) + 1)]
             + [[seed, j, b + 2**31] for seed in (0, 1, 7, 2**31 - 1, 2**40) for j in range(6) for b in (-3, 0, 5)])


def test_ziggurat_header_is_current():
    assert native_ziggurat.HEADER.read_text() == native_ziggurat.header(), "run python -m fmus.native_ziggurat"


@pytest.mark.parametrize("value", BIG)
def test_int_to_words(lib, value):
    out = np.zeros(2, np.uint32)
    n = lib.ec_int_to_words(value, out)
    assert out[:n].tolist() == _words(value)


def test_seed_sequence_pool_and_generate_state(lib):
    for entropy in ENTROPIES:
        ss = np.random.SeedSequence(entropy)
        words = np.array([w for v in entropy for w in _words(v)], dtype=np.uint32)
        pool = np.zeros(4, np.uint32)
        lib.ec_seed_sequence_pool(words, words.size, pool)
        np.testing.assert_array_equal(pool, ss.pool, err_msg=str(entropy))
        state = np.zeros(11, np.uint32)  # an odd count: the pool is cycled
        lib.ec_seed_sequence_generate_state(pool, state, state.size)
        np.testing.assert_array_equal(state, ss.generate_state(11), err_msg=str(entropy))


def test_pcg64_raw_outputs_and_doubles(lib):
    for entropy in ENTROPIES:
        rng = _rng(lib, entropy)
        raw = np.array([lib.ec_pcg64_next64(ctypes.byref(rng)) for _ in range(40)], dtype=np.uint64)
        np.testing.assert_array_equal(raw, np.random.PCG64(np.random.SeedSequence(entropy)).random_raw(40),
                                      err_msg=str(entropy))
        doubles = [lib.ec_pcg64_next_double(ctypes.byref(rng)) for _ in range(10)]
        reference = np.random.default_rng(np.random.SeedSequence(entropy))
        reference.bit_generator.advance(40)
        assert doubles == reference.random(10).tolist(), entropy


def test_standard_normal_over_many_seeds_and_blocks(lib):
    """~3.2 million normals: every entropy above, then 400 rail seeds in blocks of every size."""
    rs = np.random.default_rng(2024)
    draws = tails = 0
    cases = [(entropy, 20_000) for entropy in ENTROPIES]
    cases += [([int(s), int(j), int(b) + 2**31], int(n)) for s, j, b, n in
              zip(rs.integers(0, 2**62, 400), rs.integers(0, 6, 400), rs.integers(-10**6, 10**6, 400),
                  rs.integers(1, 9000, 400))]
    for entropy, n in cases:
        expected = np.random.default_rng(np.random.SeedSequence(entropy)).standard_normal(n)
        rng = _rng(lib, entropy)
        cut = n // 3  # the stream continues across calls: two fills equal one
        got = np.concatenate([_normals(lib, rng, cut), _normals(lib, rng, n - cut)])
        np.testing.assert_array_equal(got, expected, err_msg=str(entropy))
        draws += n
        tails += int(np.count_nonzero(np.abs(expected) > TAIL))
    assert draws > 3_000_000
    assert tails > 300  # the tail branch (|x| > r, ~2.6e-4 of draws) was compared too


def test_tail_draws_with_rejections(lib):
    """Positions where the ziggurat entered its tail branch, found from numpy's raw outputs."""
    hits = 0
    ki0 = np.uint64(native_ziggurat.tables()[0][0])
    for seed in range(40):
        entropy = [seed, 0, 2**31]
        raw = np.random.PCG64(np.random.SeedSequence(entropy)).random_raw(20_000)
        idx = raw & np.uint64(0xFF)
        rabs = (raw >> np.uint64(9)) & np.uint64(0x000FFFFFFFFFFFFF)
        hits += int(np.count_nonzero((idx == 0) & (rabs >= ki0)))
        n = 15_000  # fewer normals than raw outputs (rejections consume more)
        np.testing.assert_array_equal(_normals(lib, _rng(lib, entropy), n),
                                      np.random.default_rng(np.random.SeedSequence(entropy)).standard_normal(n))
    assert hits > 100
