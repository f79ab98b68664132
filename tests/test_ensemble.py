"""Batched ensemble runner: every run equals its single monolithic run; layout; bad input."""

import os
import time
from dataclasses import replace

import numpy as np
import pytest

from components.ensemble import EnsembleResult, run_ensemble
from components.monolithic import MonolithicConfig, run_monolithic
from components.rail import MeasuredRailExcitation, PositionRailExcitation
from numpy_statistics import direct_statistics

SIGNALS = ("a_cx", "a_cy", "alpha_y", "alpha_z", "f_c3", "k_c3")
SEEDS = (0, 3, 11)
STATS = ("max_abs", "rms", "mean_abs", "peak_to_peak")


@pytest.fixture(scope="module")
def config():
    return MonolithicConfig(t_stop=1.5)


@pytest.fixture(scope="module")
def ensemble(config) -> EnsembleResult:
    return run_ensemble(config, SEEDS, signals=SIGNALS, statistics=STATS, record=True)


def single(config, seed, mode):
    return run_monolithic(replace(config, stiffness_mode=mode, rail=config.rail.with_seed(seed)))


@pytest.mark.parametrize("mode_index, mode", [(0, "fixed"), (1, "quasi_static")])
def test_each_run_equals_its_single_run(config, ensemble, mode_index, mode):
    for i, seed in enumerate(SEEDS):
        ref = single(config, seed, mode)[list(SIGNALS)].to_numpy()
        got = ensemble.series[mode_index, i]
        assert np.max(np.abs(got - ref) / np.max(np.abs(ref), axis=0)) <= 1e-12
        row = ensemble.stats[(ensemble.stats.seed == seed) & (ensemble.stats.stiffness_mode == mode)]
        assert len(row) == 1
        expected = direct_statistics(ref)
        for j, sig in enumerate(SIGNALS):
            for stat, value in expected.items():
                assert row[f"{sig}.{stat}"].iloc[0] == pytest.approx(value[j], rel=1e-12, abs=1e-300)


def test_layout(config, ensemble):
    st = ensemble.stats
    assert list(st.columns[:2]) == ["seed", "stiffness_mode"]
    assert "a_cx.max_abs" in st and "k_c3.peak_to_peak" in st
    assert st.seed.tolist() == [s for s in SEEDS for _ in range(2)]
    assert st.stiffness_mode.tolist() == ["fixed", "quasi_static"] * len(SEEDS)
    assert ensemble.time.shape == (1501,) and ensemble.time[-1] == 1.5
    assert ensemble.series.shape == (2, len(SEEDS), 1501, len(SIGNALS))
    # paired runs: the fixed run keeps k_c, the quasi-static one follows the aero load
    assert st["k_c3.peak_to_peak"].iloc[0] == 0.0 and st["k_c3.peak_to_peak"].iloc[1] > 0.0


def test_seeds_differ_and_series_only_when_asked(config):
    calls = []
    res = run_ensemble(config, [1, 2], ["quasi_static"], progress=lambda d, t: calls.append((d, t)))
    assert res.series is None
    assert res.stats["a_cx.max_abs"].iloc[0] != res.stats["a_cx.max_abs"].iloc[1]
    assert calls[-1] == (2 * 1500, 2 * 1500)


@pytest.mark.parametrize("modes", [("fixed", "quasi_static"), ("nonlinear",)])
def test_no_statistics_asked_records_the_same_series(config, ensemble, modes):
    short = modes[0] == "nonlinear"
    res = run_ensemble(replace(config, t_stop=0.3) if short else config, SEEDS, modes, signals=SIGNALS,
                       statistics=(), record=True)
    assert list(res.stats.columns) == ["seed", "stiffness_mode"]
    if not short:
        np.testing.assert_array_equal(res.series, ensemble.series)
    else:
        assert res.series.shape == (1, len(SEEDS), 301, len(SIGNALS)) and np.isfinite(res.series).all()


def test_small_chunks_give_the_same_rows(config, ensemble, monkeypatch):
    import components.ensemble as ens

    monkeypatch.setattr(ens, "MAX_ROWS", 2)  # one seed (two paired runs) per batch
    res = run_ensemble(config, SEEDS, signals=SIGNALS, statistics=("max_abs", "rms", "mean_abs", "peak_to_peak"))
    cols = [c for c in res.stats.columns if "." in c]
    np.testing.assert_allclose(res.stats[cols].to_numpy(), ensemble.stats[cols].to_numpy(), rtol=1e-12)


def test_position_rail_nonlinear_and_quasi_static():
    cfg = MonolithicConfig(t_stop=0.3, rail=PositionRailExcitation(seed=0))
    res = run_ensemble(cfg, [4], ["nonlinear", "quasi_static"], signals=("a_cx",), statistics=("max_abs",),
                       record=True)
    for j, mode in enumerate(("nonlinear", "quasi_static")):
        ref = single(cfg, 4, mode)["a_cx"].to_numpy()
        np.testing.assert_allclose(res.series[j, 0, :, 0], ref, rtol=0, atol=1e-12 * np.max(np.abs(ref)))


def test_bad_input_is_named(config, tmp_path):
    with pytest.raises(ValueError, match="signals"):
        run_ensemble(config, [0], signals=("a_cz",))
    with pytest.raises(ValueError, match="statistics"):
        run_ensemble(config, [0], statistics=("median",))
    with pytest.raises(ValueError, match="stiffness_mode"):
        run_ensemble(config, [0], ["stiff"])
    with pytest.raises(ValueError, match="seeds"):
        run_ensemble(config, [])
    measured = MeasuredRailExcitation([0.0, 1.0], np.zeros((2, 6)))
    with pytest.raises(ValueError, match="seed"):
        run_ensemble(replace(config, rail=measured), [0])


@pytest.mark.slow  # starts a 2-process Dask LocalCluster (~5 s)
def test_two_workers_give_the_same_rows(config, ensemble):
    res = run_ensemble(config, SEEDS, signals=SIGNALS, statistics=("max_abs", "rms", "mean_abs", "peak_to_peak"),
                       record=True, workers=2)
    cols = [c for c in res.stats.columns if "." in c]
    assert res.stats.seed.tolist() == ensemble.stats.seed.tolist()
    np.testing.assert_allclose(res.stats[cols].to_numpy(), ensemble.stats[cols].to_numpy(), rtol=1e-12)
    np.testing.assert_allclose(res.series, ensemble.series, rtol=0, atol=1e-12 * np.abs(ensemble.series).max())


# ----------------------------------------------------------------------------- the prefetched excitation


@pytest.mark.parametrize("block", [1, 459, 2047, 2048, 3000])
def test_prefetched_blocks_are_the_excitation_for_any_integration_block(monkeypatch, block):
    """Steps ask for ``block`` steps at a time, straddling the excitation's aligned blocks: the same
    bits as the whole stack of the rails, with the next block generated on the prefetch thread."""
    import components.ensemble as ens
    from components.rail import stacked_excitations

    monkeypatch.setattr(ens, "_EXCITATION_BLOCK", 256)  # several blocks in a short grid
    cfg = MonolithicConfig(t_stop=1.3)
    t = np.arange(1301) * 1e-3
    z = cfg.profile.evaluate(t)[0]
    rails = [cfg.rail.with_seed(s, cache_blocks=3) for s in (4, 5, 6)]
    want = stacked_excitations([cfg.rail.with_seed(s) for s in (4, 5, 6)], t, z)
    for prefetch in (True, False):
        exc = ens._ChunkExcitation(rails, t, z, 2, prefetch=prefetch)
        got = [exc(0, 1)] + [exc(n0, min(n0 + block, len(t))) for n0 in range(1, len(t), block)]
        got = np.concatenate(got)
        assert np.array_equal(got, np.tile(want, (1, 2, 1))), f"prefetch {prefetch}"
        assert len(exc._blocks) <= 2  # the blocks behind the steps are dropped
        rails = [cfg.rail.with_seed(s, cache_blocks=3) for s in (4, 5, 6)]


def test_a_forked_child_gets_its_own_prefetch_thread(config):
    """The parent's prefetch thread does not exist in a fork: an ensemble there must not wait for it."""
    import components.ensemble as ens

    run_ensemble(config, [1], ("fixed",))  # the parent's thread exists from here on
    parent = ens._PREFETCHER
    assert parent is not None
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child
        code = 1
        try:
            code = 0 if ens._PREFETCHER is None and len(run_ensemble(config, [1, 2], ("fixed",)).stats) == 2 else 1
        finally:
            os._exit(code)
    deadline = time.monotonic() + 60.0
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            break
        if time.monotonic() > deadline:
            os.kill(pid, 9)
            pytest.fail("the forked child's ensemble waited for its parent's prefetch thread")
        time.sleep(0.05)
    assert os.waitstatus_to_exitcode(status) == 0


def test_a_request_past_the_prefetched_block_waits_for_it_before_using_the_rails(monkeypatch):
    """Steps never skip a block, but if one did, the prefetch thread must be done with the rails first."""
    import threading

    import components.ensemble as ens

    monkeypatch.setattr(ens, "_EXCITATION_BLOCK", 64)
    cfg = MonolithicConfig(t_stop=0.5)
    t = np.arange(501) * 1e-3
    z = cfg.profile.evaluate(t)[0]
    exc = ens._ChunkExcitation([cfg.rail.with_seed(7, cache_blocks=3)], t, z, 1)
    inside, overlapped = threading.Lock(), []
    generate = exc._generate

    def exclusive(k):
        if not inside.acquire(blocking=False):
            overlapped.append(k)
            inside.acquire()
        try:
            time.sleep(0.05)
            return generate(k)
        finally:
            inside.release()

    monkeypatch.setattr(exc, "_generate", exclusive)
    exc(0, 10)          # block 0 here, block 1 asked of the prefetch thread
    got = exc(300, 310)  # block 4: skips 1-3
    want = ens.stacked_excitations([cfg.rail.with_seed(7)], t[300:310], z[300:310])
    assert np.array_equal(got, want) and not overlapped
