"""Tests of components.rail: reproducibility, exact filtering, statistics, geometry."""

import importlib.util

import numpy as np
import pytest
from scipy.signal import savgol_coeffs, savgol_filter, welch

from components.rail import (
    EXCITATION_NAMES,
    FilteredNoise,
    MeasuredRailExcitation,
    PositionRailExcitation,
    RailExcitation,
    TimeRailExcitation,
    filtered_sigma_ratio,
    make_rail,
)

SIGMA = 0.6e-3
needs_numba = pytest.mark.skipif(importlib.util.find_spec("numba") is None, reason="numba is not installed")


def test_names():
    assert EXCITATION_NAMES == tuple(f"e_{i}" for i in range(1, 13))


def test_seed_reproducibility():
    n = np.arange(-100, 9000)
    a = FilteredNoise(seed=3).values(n)
    b = FilteredNoise(seed=3).values(n)
    c = FilteredNoise(seed=4).values(n)
    assert a.shape == (6, n.size)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    # the six lines are distinct sequences
    assert np.abs(np.corrcoef(a)[np.triu_indices(6, 1)]).max() < 0.1


def test_raw_block_follows_documented_seeding():
    noise = FilteredNoise(sigma=SIGMA, seed=7, block=128)
    for j, b in [(0, 0), (5, 3), (2, -4)]:
        rng = np.random.default_rng(np.random.SeedSequence([7, j, b + 2**31]))
        np.testing.assert_array_equal(noise.raw_block(b)[j], rng.standard_normal(128) * SIGMA)


def test_query_order_independence():
    blk = 256
    idx5 = 5 * blk + np.arange(blk)
    idx0 = np.arange(blk)
    a = FilteredNoise(block=blk, cache_blocks=1)
    a5, a0 = a.values(idx5), a.values(idx0)
    b = FilteredNoise(block=blk, cache_blocks=1)
    b0, b5 = b.values(idx0), b.values(idx5)
    np.testing.assert_array_equal(a0, b0)
    np.testing.assert_array_equal(a5, b5)
    # scattered scalar queries agree with one bulk query
    rng = np.random.default_rng(1)
    pick = rng.integers(-3 * blk, 8 * blk, 200)
    bulk = FilteredNoise(block=blk).values(np.arange(-3 * blk, 8 * blk))
    c = FilteredNoise(block=blk, cache_blocks=2)
    single = np.stack([c.values(np.array([p]))[:, 0] for p in pick], axis=1)
    np.testing.assert_array_equal(single, bulk[:, pick + 3 * blk])


@pytest.mark.parametrize("window,order", [(21, 3), (11, 2), (5, 0), (65, 4)])
def test_matches_scipy_savgol_filter_interior(window, order):
    blk = 64  # small blocks so the window crosses many block boundaries
    noise = FilteredNoise(sg_window=window, sg_polyorder=order, block=blk)
    n = np.arange(-5 * blk, 7 * blk)
    raw = noise.raw_values(n)
    filt = noise.values(n)
    h = window // 2
    ref = savgol_filter(raw, window, order, axis=1)
    # near-zero samples differ by rounding only: the absolute floor scales with the signal
    np.testing.assert_allclose(filt[:, h:-h], ref[:, h:-h], rtol=1e-10,
                               atol=1e-12 * np.abs(ref).max())


def test_filtered_sigma_ratio_closed_forms():
    # orders 0 and 1 are a moving average: coefficients 1/w
    for w in (3, 11, 21):
        assert filtered_sigma_ratio(w, 0) == pytest.approx(1 / np.sqrt(w), rel=1e-12)
        assert filtered_sigma_ratio(w, 1) == pytest.approx(1 / np.sqrt(w), rel=1e-12)
    # higher order keeps more bandwidth
    assert 1 / np.sqrt(21) < filtered_sigma_ratio(21, 3) < 1.0
    np.testing.assert_allclose(filtered_sigma_ratio(21, 3) ** 2,
                               np.sum(savgol_coeffs(21, 3) ** 2), rtol=1e-12)


def test_measured_std_before_and_after_filtering():
    noise = FilteredNoise(sigma=SIGMA, seed=11)
    n = np.arange(200_000)
    raw = noise.raw_values(n)
    filt = noise.values(n)
    assert abs(raw.mean()) < 5 * SIGMA / np.sqrt(raw.size)
    assert raw.std() == pytest.approx(SIGMA, rel=0.01)
    # correlated over ~21 samples: effective size ~1e5, std error ~0.3 %
    assert filt.std() == pytest.approx(filtered_sigma_ratio(21, 3) * SIGMA, rel=0.02)


def test_interp_on_grid_and_between():
    noise = FilteredNoise(block=128)
    dt = 1e-3
    n = np.arange(-50, 700)
    np.testing.assert_array_equal(noise.interp(n * dt, dt), noise.values(n))
    mid = noise.interp((n[:-1] + 0.25) * dt, dt)
    v = noise.values(n)
    np.testing.assert_allclose(mid, 0.75 * v[:, :-1] + 0.25 * v[:, 1:], rtol=1e-9, atol=1e-18)


def test_time_mode_duplicates_lines_and_ignores_z():
    rail = TimeRailExcitation(seed=2)
    t = np.arange(5000) * 1e-3
    e = rail.excitation_many(t, np.zeros_like(t))
    assert e.shape == (t.size, 12)
    np.testing.assert_array_equal(e[:, 6:], e[:, :6])
    np.testing.assert_array_equal(rail.excitation_many(t, 10.0 + t), e)
    np.testing.assert_array_equal(rail.excitation(t[123], 0.0), e[123])
    assert rail.excitation(0.5, 0.0).shape == (12,)


def test_time_mode_uses_sample_interval():
    fine = TimeRailExcitation(seed=2, sample_interval=1e-3)
    coarse = TimeRailExcitation(seed=2, sample_interval=2e-3)
    t = np.arange(1000) * 1e-3
    np.testing.assert_array_equal(coarse.excitation_many(2 * t, 0.0), fine.excitation_many(t, 0.0))


def test_position_mode_delay_identity():
    s = 4.0
    rail = PositionRailExcitation(seed=5, shoe_spacing=s, top_offset=2.0)
    z = np.linspace(0.0, 75.6, 3001)
    here = rail.excitation_many(np.zeros_like(z), z)
    earlier = rail.excitation_many(np.zeros_like(z), z - s)
    np.testing.assert_array_equal(here[:, 6:], earlier[:, :6])
    # time does not matter in position mode
    np.testing.assert_array_equal(rail.excitation_many(z, z), here)
    # top rollers read the profile at z + top_offset
    np.testing.assert_array_equal(here[:, :6].T, rail.noise.interp(z + 2.0, 5e-3))


def _spectral_centroid(x, fs):
    f, p = welch(x, fs=fs, nperseg=2048)
    return np.sum(f * p) / np.sum(p)


def test_position_mode_frequency_scales_with_speed():
    rail = PositionRailExcitation(seed=9)
    dt = 1e-3
    t = np.arange(40_000) * dt
    v = 1.5
    slow = rail.excitation_many(t, v * t)
    fast = rail.excitation_many(t, (2 * v) * t)
    # fast run at t == slow run at 2t (multiplication by 2 is exact)
    slow_2t = rail.excitation_many(2 * t, v * (2 * t))
    np.testing.assert_array_equal(fast, slow_2t)
    ratio = _spectral_centroid(fast[:, 0], 1 / dt) / _spectral_centroid(slow[:, 0], 1 / dt)
    assert ratio == pytest.approx(2.0, rel=0.1)


def _write(path, header, rows):
    np.savetxt(path, rows, delimiter=",", header=",".join(header), comments="", fmt="%.17g")


def test_measured_time_six_columns(tmp_path):
    t = np.array([0.0, 1.0, 2.0])
    E = np.arange(18, dtype=float).reshape(3, 6) * 1e-4
    path = tmp_path / "meas.csv"
    _write(path, ["t"] + list(EXCITATION_NAMES[:6]), np.column_stack([t, E]))
    rail = MeasuredRailExcitation.from_csv(path)
    e = rail.excitation_many(np.array([0.5, 2.0, 9.0]), 0.0)
    np.testing.assert_allclose(e[0, :6], 0.5 * (E[0] + E[1]))
    np.testing.assert_allclose(e[1, :6], E[2])
    np.testing.assert_allclose(e[2, :6], E[2])  # held beyond the table
    np.testing.assert_array_equal(e[:, 6:], e[:, :6])


def test_measured_position_and_twelve_columns(tmp_path):
    zq = np.linspace(-10, 100, 1101)
    E6 = np.column_stack([np.sin(zq * (k + 1) * 0.1) for k in range(6)]) * 1e-3
    rail = MeasuredRailExcitation(zq, E6, variable="position", top_offset=1.5, shoe_spacing=3.0)
    z = np.linspace(5, 50, 100)
    e = rail.excitation_many(0.0, z)
    np.testing.assert_array_equal(e[:, 6:], rail.excitation_many(0.0, z - 3.0)[:, :6])
    np.testing.assert_allclose(e[:, 0], np.interp(z + 1.5, zq, E6[:, 0]))
    path = tmp_path / "per_roller.csv"
    E12 = np.random.default_rng(0).normal(size=(5, 12))
    _write(path, ["z"] + list(EXCITATION_NAMES), np.column_stack([np.arange(5.0), E12]))
    rail12 = make_rail("measured", file=str(path))
    assert rail12.variable == "position"
    np.testing.assert_allclose(rail12.excitation(0.0, 2.0), E12[2])


@pytest.mark.parametrize("header,match", [
    (["t", "e_1", "e_2", "e_3", "e_4", "e_5"], "e_6"),
    (["time", "e_1", "e_2", "e_3", "e_4", "e_5", "e_6"], "first column"),
    (["t", "e_1", "e_2", "e_3", "e_4", "e_5", "e_6", "e_7"], "e_8"),
])
def test_measured_csv_errors(tmp_path, header, match):
    path = tmp_path / "bad_rail.csv"
    _write(path, header, np.zeros((2, len(header))) + np.arange(2)[:, None])
    with pytest.raises(ValueError, match=match) as exc:
        MeasuredRailExcitation.from_csv(path)
    assert "bad_rail.csv" in str(exc.value)


@pytest.mark.parametrize("kw,field", [
    (dict(sg_window=20), "sg_window"),
    (dict(sg_window=3, sg_polyorder=3), "sg_window"),
    (dict(sg_polyorder=-1), "sg_polyorder"),
    (dict(sigma=-1e-3), "sigma"),
    (dict(seed=-1), "seed"),
    (dict(sample_interval=0.0), "sample_interval"),
])
def test_validation(kw, field):
    with pytest.raises(ValueError, match=field):
        TimeRailExcitation(**kw)


def test_make_rail():
    assert isinstance(make_rail("time", seed=1), TimeRailExcitation)
    assert isinstance(make_rail("position", shoe_spacing=3.0), PositionRailExcitation)
    with pytest.raises(ValueError, match="mode"):
        make_rail("random")
    with pytest.raises(ValueError, match="shoe_spacing"):
        make_rail("time", shoe_spacing=3.0)
    with pytest.raises(ValueError, match="file"):
        make_rail("measured")


# --- the dense-span interpolation and the excitation key (one excitation per distinct rail)


def _interp_straightforward(noise, s, spacing):
    """Interpolation as written before the dense-span path: both neighbours gathered sample by sample."""
    u = np.asarray(s, dtype=float) / spacing
    r = np.rint(u)
    u = np.where(np.abs(u - r) <= 1e-9 * np.maximum(1.0, np.abs(r)), r, u)
    n0 = np.floor(u).astype(np.int64)
    both = noise.values(np.stack([n0, n0 + 1]))
    return both[:, 0] + (u - n0) * (both[:, 1] - both[:, 0])


@pytest.mark.parametrize("query", [
    np.arange(22001) * 1e-3,                                # the paper's time grid, 1 ms samples
    np.arange(-3000, 9000) * 1e-3 + 0.4e-3,                 # between samples, negative samples, 3 blocks
    np.array([[1.0, 1.0005, 4.096], [4.0965, 8.191, 8.192]]),  # 2-D, on and between block edges
    np.random.default_rng(5).uniform(-5.0, 60.0, 300),      # sparse: 16 blocks, the sample-wise path
    np.array([2.5]), np.zeros(0),
])
def test_interp_equals_the_straightforward_gather_bit_for_bit(query):
    noise = FilteredNoise(seed=11, cache_blocks=2)
    np.testing.assert_array_equal(noise.interp(query, 1e-3), _interp_straightforward(FilteredNoise(seed=11), query, 1e-3))


def test_position_mode_in_blocks_equals_one_query_and_the_straightforward_gather():
    t = np.arange(22001) * 1e-3
    z = 3.0 * t**2 / (1.0 + t)  # a car speeding up to ~3 m/s: 5 mm samples, read 4.2 m apart
    rail = PositionRailExcitation(seed=2)
    whole = rail.excitation_many(t, z)
    blocks = np.concatenate([PositionRailExcitation(seed=2).excitation_many(t[i:i + 2048], z[i:i + 2048])
                             for i in range(0, t.size, 2048)])
    np.testing.assert_array_equal(blocks, whole)
    heights = np.stack([z + rail.top_offset, (z - rail.shoe_spacing) + rail.top_offset])
    ref = _interp_straightforward(FilteredNoise(seed=2), heights, rail.sample_spacing)
    np.testing.assert_array_equal(whole, np.concatenate([ref[:, 0], ref[:, 1]], axis=0).T)


def test_rails_of_the_default_study_share_one_key_and_one_excitation():
    from elevator_cosim import paper_study as ps
    from elevator_cosim import sensitivity as sa

    bounds = {k: (lo, hi) for k, (lo, hi, _) in sa.DEFAULT_RANGES.items()}
    plan = sa.SensitivityPlan(bounds, 8, (0,), 22.0)
    rails = [ps.VARIANTS[plan.variant].config(plan.t_stop, plan.dt, plan.settings(i)).rail.with_seed(0, cache_blocks=3)
             for i in range(4)]
    assert len({r.excitation_key() for r in rails}) == 1
    t = np.arange(3000) * 1e-3
    for r in rails[1:]:
        np.testing.assert_array_equal(r.excitation_many(t, 0.0), rails[0].excitation_many(t, 0.0))
    noisier = ps.VARIANTS[plan.variant].config(plan.t_stop, plan.dt, {"rail.sigma": 8e-4}).rail.with_seed(0)
    assert noisier.excitation_key() != rails[0].excitation_key()


def test_excitation_keys_tell_rails_apart():
    base = TimeRailExcitation()
    assert base.excitation_key() == TimeRailExcitation().with_seed(0, cache_blocks=1).excitation_key()
    others = [base.with_seed(1), TimeRailExcitation(sigma=1e-3), TimeRailExcitation(sg_window=11),
              TimeRailExcitation(sample_interval=2e-3), PositionRailExcitation(), PositionRailExcitation(top_offset=2.0)]
    keys = [base.excitation_key()] + [r.excitation_key() for r in others]
    assert len(set(keys)) == len(keys)
    x, E = np.array([0.0, 1.0, 2.0]), np.arange(18.0).reshape(3, 6)
    assert MeasuredRailExcitation(x, E).excitation_key() == MeasuredRailExcitation(x.copy(), E.copy()).excitation_key()
    assert MeasuredRailExcitation(x, E).excitation_key() != MeasuredRailExcitation(x, E + 1e-9).excitation_key()

    class Custom(RailExcitation):  # a rail without a key of its own
        def excitation_many(self, t, z):
            return np.zeros((np.size(t), 12))

    a, b = Custom(), Custom()
    assert a.excitation_key() == a.excitation_key() != b.excitation_key()


def test_smoothing_coefficients_are_computed_once_per_window_and_read_only():
    a, b = FilteredNoise(seed=1), FilteredNoise(seed=2, sg_window=21, sg_polyorder=3)
    assert a.coeffs is b.coeffs and not a.coeffs.flags.writeable
    # scipy's lstsq on the Vandermonde matrix is itself off by 2.4e-14 at (21, 3)
    np.testing.assert_allclose(a.coeffs, savgol_coeffs(21, 3, use="dot"), rtol=0, atol=1e-13)
    np.testing.assert_allclose(FilteredNoise(sg_window=11, sg_polyorder=2).coeffs, savgol_coeffs(11, 2, use="dot"),
                               rtol=0, atol=1e-14)


def _exact_smoothing_coeffs(window, max_order=None):
    """The exact coefficients of the orders 0 ... max_order (window-1): monic Gram polynomials in fractions."""
    from fractions import Fraction

    h = (window - 1) // 2
    xs = range(-h, h + 1)
    p_prev, p, norm = [Fraction(0)] * window, [Fraction(1)] * window, Fraction(window)
    c = [p[h] * v / norm for v in p]
    out = [c]
    for j in range(window - 1 if max_order is None else max_order):
        beta = Fraction(j * j * (window**2 - j * j), 4 * (4 * j * j - 1)) if j else Fraction(0)
        p_prev, p = p, [x * pk - beta * pp for x, pk, pp in zip(xs, p, p_prev)]
        norm *= Fraction((j + 1) ** 2 * (window**2 - (j + 1) ** 2), 4 * (4 * (j + 1) ** 2 - 1))
        if (j + 1) % 2 == 0:  # odd polynomials vanish at the centre
            c = [ck + p[h] * pk / norm for ck, pk in zip(c, p)]
        out.append(c)
    return [np.array([float(v) for v in ck]) for ck in out]


@pytest.mark.parametrize("window", [1, 3, 5, 9, 21, 31, 51])
def test_smoothing_coefficients_equal_the_exact_least_squares_fit_at_every_order(window):
    from components.rail import _smoothing_coeffs

    for order, exact in enumerate(_exact_smoothing_coeffs(window)):
        c = _smoothing_coeffs(window, order)
        np.testing.assert_allclose(c, exact, rtol=0, atol=1e-14 * np.abs(exact).max(), err_msg=f"order {order}")
        assert c.sum() == pytest.approx(1.0, abs=1e-13)  # a smoother passes constants
        np.testing.assert_array_equal(c, c[::-1])  # exactly symmetric (even and odd q_j kept apart)


@pytest.mark.parametrize("window,orders", [(101, (2, 30, 100)), (1001, (0, 3, 12))])
def test_smoothing_coefficients_of_long_windows(window, orders):
    from components.rail import _smoothing_coeffs

    exact = _exact_smoothing_coeffs(window, max(orders))
    for order in orders:
        c = _smoothing_coeffs(window, order)
        np.testing.assert_allclose(c, exact[order], rtol=0, atol=1e-14 * np.abs(exact[order]).max())
        if order <= 3:  # lstsq on the Vandermonde matrix still holds digits (9e-7 at (1001, 4))
            ref = savgol_coeffs(window, order, use="dot")
            np.testing.assert_allclose(c, ref, rtol=0, atol=1e-9 * np.abs(ref).max())


@pytest.mark.parametrize("compiled", [False, pytest.param(True, marks=needs_numba)])
def test_stacked_excitations_equal_one_query_per_rail_with_one_per_key(monkeypatch, compiled):
    from components import rail
    from components.rail import stacked_excitations

    monkeypatch.setattr(rail, "COMPILED", compiled)
    rails = [TimeRailExcitation(seed=s).with_seed(s, cache_blocks=3) for s in (0, 1, 0, 0, 2, 1)]
    rails.append(PositionRailExcitation(seed=0))
    t = np.arange(5000) * 1e-3
    z = 2.0 * t
    expected = np.stack([r.excitation_many(t, z) for r in rails], axis=1)
    calls = []
    span = FilteredNoise._span
    monkeypatch.setattr(FilteredNoise, "_span", lambda self, *a, span=span: calls.append(self) or span(self, *a))
    got = stacked_excitations(rails, t, z)
    assert got.shape == (t.size, len(rails), 12)
    np.testing.assert_array_equal(got, expected)
    assert calls == [rails[i].noise for i in (0, 1, 4, 6)]  # the first rail of each key, once
    calls.clear()
    np.testing.assert_array_equal(stacked_excitations(rails[4:], t, z), expected[:, 4:])  # all distinct
    assert len(calls) == 3
