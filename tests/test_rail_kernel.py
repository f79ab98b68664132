"""The rail noise's compiled loops (components/rail_kernel.py) against the NumPy reference path, bit for bit.

Every comparison is on the float bits (signed zeros included): the compiled path must give the rows
the NumPy path gives, for both rail modes, any window and order, block size, seed, negative samples,
queries between samples and across blocks, sigma 0, and the ensemble's block-by-block reads.
"""

import importlib.util
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.skipif(importlib.util.find_spec("numba") is None, reason="numba is not installed")

from components import rail  # noqa: E402
from components.rail import (  # noqa: E402
    FilteredNoise,
    MeasuredRailExcitation,
    PositionRailExcitation,
    TimeRailExcitation,
    stacked_excitations,
)


@pytest.fixture(scope="module")
def kernel():
    from components import rail_kernel  # loads numba: the compiled path is then taken for a lone rail too

    return rail_kernel


def same_bits(a, b) -> bool:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return a.shape == b.shape and np.array_equal(a.view(np.uint64), b.view(np.uint64))


def both_paths(monkeypatch, fn):
    """``fn()`` on the NumPy reference path, then in the compiled loops (fresh objects each time)."""
    monkeypatch.setattr(rail, "COMPILED", False)
    reference = fn()
    monkeypatch.setattr(rail, "COMPILED", True)
    return reference, fn()


@pytest.mark.parametrize("seed,block_entropy,lines,m", [
    (0, 2**31, 6, 4096),
    (2**64 - 1, 2**32 + 5, 5, 3000),     # two-word seed and block entropy; an odd number of lines
    (12345678901, 0, 1, 200_000),       # enough draws for the ziggurat's wedges and tail
    (7, 2**31 - 9, 2, 1),
])
def test_normals_equal_numpys_generator(kernel, seed, block_entropy, lines, m):
    out = np.empty((lines, m))
    kernel.fill_normals(np.uint64(seed), np.uint64(block_entropy), 0.6e-3, out)
    for j in range(lines):
        ref = np.random.default_rng(np.random.SeedSequence([seed, j, block_entropy])).standard_normal(m) * 0.6e-3
        assert same_bits(out[j], ref), j
    if m == 200_000:  # the tail branch was read (|x| > r = 3.654), not only the rectangles
        assert np.sum(np.abs(out) > 3.6541528853610088 * 0.6e-3) > 10


def test_normals_with_sigma_zero_keep_the_signed_zeros(kernel):
    out = np.empty((6, 500))
    kernel.fill_normals(np.uint64(3), np.uint64(2**31 + 1), 0.0, out)
    ref = np.stack([np.random.default_rng(np.random.SeedSequence([3, j, 2**31 + 1])).standard_normal(500) * 0.0
                    for j in range(6)])
    assert same_bits(out, ref) and np.signbit(out).any() and not np.signbit(out).all()


@pytest.mark.parametrize("window,order,block", [(21, 3, 4096), (21, 3, 64), (11, 2, 100), (65, 4, 32),
                                                (1, 0, 16), (3, 2, 16), (33, 5, 16)])  # 33 = 2 * block + 1
@pytest.mark.parametrize("seed", [0, 5])
def test_filtered_and_raw_blocks_equal_the_reference(kernel, monkeypatch, window, order, block, seed):
    n = np.arange(-5 * block - 3, 4 * block + 7)

    def values():
        noise = FilteredNoise(seed=seed, sg_window=window, sg_polyorder=order, block=block, cache_blocks=2)
        # a span of many blocks first (its end blocks filtered in part), then sample by sample
        between = FilteredNoise(seed=seed, sg_window=window, sg_polyorder=order, block=block).interp(
            (n + 0.3) * 1e-3, 1e-3)
        return between, noise.values(n), noise.raw_values(n)

    for ref, got in zip(*both_paths(monkeypatch, values)):
        assert same_bits(got, ref)


@pytest.mark.parametrize("window", [5, 33])
def test_spans_that_end_anywhere_in_a_block_then_the_blocks_after_them(kernel, monkeypatch, window):
    """A long span's last block is filtered in part; what it leaves behind (the raw tail kept for
    the next block) must not change the next blocks, whichever sample the span ended at."""
    block = 16

    def reads():
        rows = []
        for end in range(2 * block + 1, 3 * block + 1):
            noise = FilteredNoise(seed=1, sg_window=window, sg_polyorder=3, block=block, cache_blocks=2)
            rows.append(noise.interp(np.arange(-block // 2, end) * 1e-3, 1e-3))
            rows.append(noise.interp(np.arange(end - 3, 5 * block) * 1e-3, 1e-3))
        return rows

    for ref, got in zip(*both_paths(monkeypatch, reads)):
        assert same_bits(got, ref)


def test_a_blocks_head_is_the_start_of_the_block(kernel, monkeypatch):
    def heads():
        noise = FilteredNoise(seed=2, block=256)
        return [(noise._make_raw(b, h), noise._make_raw(b)[:, :h]) for b in (-3, 0, 4) for h in (1, 10, 256)]

    for reference, compiled in zip(*both_paths(monkeypatch, heads)):
        assert same_bits(compiled[0], compiled[1]) and same_bits(compiled[0], reference[0])


def _ride():
    t = np.arange(22001) * 1e-3
    return t, 3.0 * t**2 / (1.0 + t)  # a car speeding up to ~3 m/s: 5 mm samples, read 4.2 m apart


@pytest.mark.parametrize("make", [
    lambda: TimeRailExcitation(seed=3),
    lambda: TimeRailExcitation(seed=4, sg_window=11, sg_polyorder=2, sample_interval=2e-3),
    lambda: TimeRailExcitation(seed=1, sigma=0.0),          # all zeros, of either sign
    lambda: TimeRailExcitation(seed=1, sg_window=1, sg_polyorder=0),  # h = 0: no margins
    lambda: PositionRailExcitation(seed=2),
    lambda: PositionRailExcitation(seed=2, sigma=0.0, sg_window=65, sg_polyorder=4),
])
@pytest.mark.parametrize("query", ["ride", "between samples", "sparse"])
def test_rail_rows_equal_the_reference(kernel, monkeypatch, make, query):
    t, z = _ride()
    if query == "between samples":  # negative samples, 3 blocks, fractions of a sample
        t = np.arange(-3000, 9000) * 1e-3 + 0.4e-3
        z = -2.0 + 1e-3 * np.arange(t.size) + 1.7e-3
    elif query == "sparse":          # 16 blocks apart: the sample-wise path
        t = np.random.default_rng(5).uniform(-5.0, 60.0, 300)
        z = 10 * t
    ref, got = both_paths(monkeypatch, lambda: make().excitation_many(t, z))
    assert same_bits(got, ref)


def test_ensemble_reads_equal_the_reference(kernel, monkeypatch):
    """The runner's pattern: a chunk's rails (cache_blocks=3) read in 2048-step windows that do not
    start on the noise blocks, with repeated keys, both modes and a measured rail."""
    t, z = _ride()
    x = np.linspace(-1.0, 30.0, 50)
    measured = MeasuredRailExcitation(x, np.sin(x)[:, None] * np.arange(1, 7))

    def reads():
        rails = [TimeRailExcitation(seed=s).with_seed(s, cache_blocks=3) for s in (0, 1, 0, 7)]
        rails += [PositionRailExcitation(seed=s).with_seed(s, cache_blocks=3) for s in (0, 2)]
        rails.append(TimeRailExcitation(seed=9, sigma=0.0))
        blocks = [stacked_excitations(rails, t[:1], z[:1])]
        blocks += [stacked_excitations(rails, t[n0:n0 + 2048], z[n0:n0 + 2048]) for n0 in range(1, t.size, 1939)]
        blocks.append(stacked_excitations(rails + [measured], t[5000:5100], z[5000:5100]))  # not all noise rails
        return blocks

    for ref, got in zip(*both_paths(monkeypatch, reads)):
        assert same_bits(got, ref)


def test_stacked_excitations_write_into_out(kernel, monkeypatch):
    t = np.arange(3000) * 1e-3
    rails = [TimeRailExcitation(seed=s) for s in (0, 1, 0)]
    for compiled in (False, True):
        monkeypatch.setattr(rail, "COMPILED", compiled)
        for group in (rails[:2], rails):  # distinct keys, and a repeated one
            out = np.full((t.size, len(group), 12), np.nan)
            assert stacked_excitations(group, t, 0.0, out=out) is out
            assert same_bits(out, stacked_excitations(group, t, 0.0))
        with pytest.raises(ValueError, match="out"):
            stacked_excitations(rails[:2], t, 0.0, out=np.empty((t.size, 3, 12)))


def test_seeds_beyond_64_bits_take_the_reference_path(kernel, monkeypatch):
    t = np.arange(5000) * 1e-3
    ref, got = both_paths(monkeypatch, lambda: TimeRailExcitation(seed=2**70).excitation_many(t, 0.0))
    assert same_bits(got, ref)


def test_a_numba_without_the_loops_falls_back_to_numpy(kernel, monkeypatch, caplog):
    t = np.arange(5000) * 1e-3
    monkeypatch.setattr(rail, "COMPILED", False)
    ref = TimeRailExcitation(seed=3).excitation_many(t, 0.0)
    monkeypatch.setattr(rail, "COMPILED", True)
    monkeypatch.delitem(sys.modules, "components.rail_kernel")

    def broken(name):
        raise ImportError(f"no {name}")

    monkeypatch.setattr(rail.importlib, "import_module", broken)
    got = stacked_excitations([TimeRailExcitation(seed=3), TimeRailExcitation(seed=4)], t, 0.0)
    assert same_bits(got[:, 0], ref) and rail.COMPILED is False
    assert "generated in NumPy" in caplog.text


def test_a_lone_rail_does_not_import_numba():
    code = ("import sys, numpy as np; from components.rail import TimeRailExcitation; "
            "TimeRailExcitation().excitation_many(np.arange(9000) * 1e-3, 0.0); "
            "sys.exit('numba' in sys.modules)")
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0


def test_the_rail_benchmark_measures_both_paths_alike(kernel):
    """``benchmarks/bench_rail.py``'s functions run (no timing asserted) and see the same bits."""
    spec = importlib.util.spec_from_file_location("bench_rail", Path(__file__).resolve().parents[1]
                                                  / "benchmarks" / "bench_rail.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    for fast in (False, True):
        assert bench.rail_seconds([0, 1], 0.5, fast) > 0
        assert bench.whole_ride_seconds([0], 0.5, fast, mode="position") > 0
    assert bench._identical("ensemble", [0, 1], 0.5, "time") and bench._identical("whole ride", [3], 0.5, "position")


@pytest.mark.slow
def test_threads_that_reach_for_the_kernels_together_wait_for_their_import():
    """A study's figure thread runs rails while its runner first imports the kernels: a thread must
    never get the half-executed module (it did, through sys.modules: AttributeError, 2 runs in 3)."""
    code = """if True:
        import threading
        import numba  # loaded: the rails take the compiled loops
        import numpy as np
        from components.rail import TimeRailExcitation, stacked_excitations

        errors, barrier = [], threading.Barrier(4)

        def ride(seed):
            barrier.wait()
            try:
                t = np.arange(5000) * 1e-3
                stacked_excitations([TimeRailExcitation(seed=seed + k) for k in range(3)], t, 0 * t)
            except Exception as exc:
                errors.append(repr(exc))

        threads = [threading.Thread(target=ride, args=(s,)) for s in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        print(errors)
    """
    for _ in range(3):
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                             cwd=Path(__file__).resolve().parents[1])
        assert out.stdout.strip() == "[]", out.stdout
