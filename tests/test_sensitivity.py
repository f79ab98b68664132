"""``sensitivity``: Sobol indices (SALib) of the paper comparison on the batched runner."""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pandas as pd
import pytest

from elevator_cosim import paper_study as ps
from elevator_cosim import sensitivity as sa
from elevator_cosim.cli import main
from elevator_cosim.engine import Engine


def _ishigami(x: np.ndarray, a: float = 7.0, b: float = 0.1) -> np.ndarray:
    return np.sin(x[:, 0]) + a * np.sin(x[:, 1]) ** 2 + b * x[:, 2] ** 4 * np.sin(x[:, 0])


def test_ishigami_indices_equal_the_closed_form_within_their_confidence_interval():
    a, b, pi = 7.0, 0.1, math.pi
    v1 = 0.5 * (1 + b * pi**4 / 5) ** 2
    v2 = a**2 / 8
    v13 = b**2 * pi**8 * (1 / 18 - 1 / 50)
    v = v1 + v2 + v13
    s1, st = np.array([v1, v2, 0.0]) / v, np.array([v1 + v13, v2, v13]) / v
    problem = {"num_vars": 3, "names": ["x1", "x2", "x3"], "bounds": [[-pi, pi]] * 3}
    x = sa.saltelli_samples(problem, 2048, seed=3)
    assert x.shape == (2048 * 5, 3)
    idx = sa.sobol_indices(problem, _ishigami(x), seed=3)
    assert np.all(np.abs(idx["S1"] - s1) <= idx["S1_conf"])
    assert np.all(np.abs(idx["ST"] - st) <= idx["ST_conf"])
    assert idx["S1_conf"].max() < 0.05  # the intervals are tight enough to mean something


def test_constant_output_has_no_indices():
    problem = {"num_vars": 2, "names": ["p", "q"], "bounds": [[0, 1]] * 2}
    idx = sa.sobol_indices(problem, np.full(16 * 4, 3.0))
    assert idx[["S1", "ST"]].isna().all().all()


def test_a_change_within_round_off_has_no_indices_and_reads_zero():
    plan = _plan(8)
    x = np.asarray(plan.samples)
    rng = np.random.default_rng(0)
    frame = pd.DataFrame({c: 1.0 + x[:, 0] * (1 + i) + x[:, 1] for i, c in enumerate(sa.output_columns())})
    round_off = f"{sa.CHANGE}.a_cy.{sa.PEAK}"
    frame[round_off] = rng.normal(0.0, 0.1 * sa.ROUND_OFF_PCT, len(frame))  # a_cy's: F_hx leaves its k_c alone
    idx = sa.analyze(plan, frame)
    assert idx[idx.output == round_off][["S1", "ST"]].isna().all().all()
    assert idx[idx.output == f"{sa.CHANGE}.a_cx.{sa.PEAK}"]["ST"].notna().all()
    # the same noise on a peak (not a % change) is a real, if tiny, variation of a value near 1
    assert sa.sobol_indices(plan.problem, 1e3 * frame[round_off].to_numpy(), atol=0.0)["ST"].notna().all()
    lines = sa.answers(plan, frame.assign(error=""), idx)
    assert any(line.startswith("- **a_cy**: 0 for every set") for line in lines)
    assert any("% change of a_cy: constant over the samples, to round-off" in line for line in lines)


def _additive_outputs(plan: sa.SensitivityPlan) -> pd.DataFrame:
    """``samples.csv`` rows whose every output is ``1 + 4 z_1 + 2 z_2`` (z: the parameters scaled to [0, 1]),
    in a shuffled order, with an earlier, wrong row of some samples before their last one."""
    x = np.asarray(plan.samples)
    lo, hi = (np.array([b[i] for b in plan.problem["bounds"]]) for i in (0, 1))
    z = (x - lo) / (hi - lo)
    y = 1.0 + 4.0 * z[:, 0] + 2.0 * z[:, 1]
    frame = pd.DataFrame({"sample": np.arange(len(x)), **dict(zip(plan.problem["names"], x.T))})
    for column in sa.output_columns():
        frame[column] = y
    frame["error"] = ""
    stale = frame.iloc[::7].assign(**{c: -5.0 for c in sa.output_columns()})  # superseded by a rerun
    shuffled = frame.iloc[np.random.default_rng(1).permutation(len(frame))]
    return pd.concat([stale.iloc[::-1], shuffled], ignore_index=True)


def test_indices_of_a_closed_form_output_through_the_studys_ordering():
    """``ordered_samples`` then ``analyze``: each output is matched to its own sample's parameters.

    An additive output ``a z_1 + b z_2`` of uniform parameters has S1 = ST = a^2 / (a^2 + b^2) for z_1
    (16/20), 4/20 for z_2 and 0 for the parameter it ignores; rows that arrive shuffled or twice must
    not change that.
    """
    plan = sa.SensitivityPlan({"dyn.k_s": (5e4, 2e5), "aero.C_hx": (0.6, 2.4), "dyn.E_r": (5.5e6, 1e7)},
                              256, (0,), 0.5)
    shuffled = _additive_outputs(plan)
    assert not shuffled["sample"].is_monotonic_increasing
    idx = sa.analyze(plan, sa.ordered_samples(plan, shuffled))
    expected = {"dyn.k_s": 0.8, "aero.C_hx": 0.2, "dyn.E_r": 0.0}
    for out in sa.output_columns():
        rows = idx[idx.output == out].set_index("parameter")
        for name, value in expected.items():
            for index in ("S1", "ST"):
                assert abs(rows.loc[name, index] - value) <= max(rows.loc[name, f"{index}_conf"], 0.02), (out, name)


def _closed_form_frame(plan: sa.SensitivityPlan, y: np.ndarray) -> pd.DataFrame:
    frame = pd.DataFrame({column: y for column in sa.output_columns()})
    frame["fixed.alpha_y.max_abs"] = 1.0
    return frame


def _unit_samples(plan: sa.SensitivityPlan) -> np.ndarray:
    lo, hi = (np.array([b[i] for b in plan.problem["bounds"]]) for i in (0, 1))
    return (np.asarray(plan.samples) - lo) / (hi - lo)


THREE = {"dyn.k_s": (5e4, 2e5), "aero.C_hx": (0.6, 2.4), "dyn.E_r": (5.5e6, 1e7)}


def test_delta_ranks_a_closed_form_output_as_its_known_ranking():
    """delta through ``analyze``: 4 z_1 + 2 z_2 depends most on z_1, then z_2, not on z_3 (the
    estimator's floor at 512 rows, ~0.03)."""
    plan = sa.SensitivityPlan(THREE, 256, (0,), 0.5)
    z = _unit_samples(plan)
    out = f"{sa.CHANGE}.alpha_y.{sa.PEAK}"
    idx = sa.analyze(plan, _closed_form_frame(plan, 4 * z[:, 0] + 2 * z[:, 1]), ("delta",), [out])
    assert list(idx.columns) == ["parameter", "output", "delta", "delta_conf", "delta_S1", "delta_S1_conf",
                                 "unresolved"]
    by = idx.set_index("parameter")
    assert by.loc["dyn.k_s", "delta"] - by.loc["dyn.k_s", "delta_conf"] > by.loc["aero.C_hx", "delta"] \
        + by.loc["aero.C_hx", "delta_conf"]
    assert by.loc["aero.C_hx", "delta"] - by.loc["aero.C_hx", "delta_conf"] > by.loc["dyn.E_r", "delta"]
    assert by.loc["dyn.E_r", "delta"] < 0.08
    assert by.loc["dyn.k_s", "delta_S1"] == pytest.approx(0.8, abs=3 * by.loc["dyn.k_s", "delta_S1_conf"])


def test_a_heavy_tailed_output_gets_unresolved_sobol_indices_and_delta_its_bulk():
    """1 / |z_1 - 1/2| (a ratio with a denominator near 0) + 50 z_2: the tail of z_1 swamps the
    variance, so z_2's Sobol indices are unresolved, while delta, on the whole distribution, names
    z_2 first; the report says that the measures disagree."""
    plan = sa.SensitivityPlan(THREE, 256, (0,), 0.5)
    z = _unit_samples(plan)
    out = f"{sa.CHANGE}.alpha_y.{sa.PEAK}"
    idx = sa.analyze(plan, _closed_form_frame(plan, 1.0 / np.abs(z[:, 0] - 0.5 + 1e-4) + 50 * z[:, 1]),
                     outputs=[out])
    by = idx.set_index("parameter")
    assert {"S1", "ST"} <= set(by.loc["aero.C_hx", "unresolved"].split())
    assert not set(by.loc["aero.C_hx", "unresolved"].split()) & {"delta"}
    assert by["delta"].idxmax() == "aero.C_hx" and by.loc["dyn.E_r", "delta"] < 0.08
    text = sa.measures_compared(idx, out, 2)
    assert "by Sobol ST k_s" in text and "C_hx" not in text.split("; by delta")[0]
    assert "they disagree on" in text and "C_hx (delta only)" in text


def test_an_absolute_change_within_round_off_of_the_peak_has_no_indices():
    plan = _plan(8)
    rng = np.random.default_rng(2)
    peak = 0.05 + 0.01 * np.asarray(plan.samples)[:, 0] / 2e5
    frame = pd.DataFrame({"fixed.a_cy.max_abs": peak, "fixed.a_cx.max_abs": peak})
    frame[f"{sa.ABS_CHANGE}.a_cy.{sa.PEAK}"] = rng.normal(0.0, 1e-11, len(peak))  # round-off of a 0.05 peak
    frame[f"{sa.ABS_CHANGE}.a_cx.{sa.PEAK}"] = 1e-3 * peak  # a real change, if small
    idx = sa.analyze(plan, frame, ("sobol",), [f"{sa.ABS_CHANGE}.a_cy.{sa.PEAK}", f"{sa.ABS_CHANGE}.a_cx.{sa.PEAK}"])
    assert idx[idx.output.str.contains("a_cy")][["S1", "ST"]].isna().all().all()
    assert idx[idx.output.str.contains("a_cx")]["ST"].notna().all()


def test_analyze_refuses_an_unknown_method():
    with pytest.raises(ValueError, match="--method"):
        sa.analyze(_plan(2), pd.DataFrame(), ("fourier",))


def _changes(values: dict[str, list[float]]) -> pd.DataFrame:
    return pd.DataFrame({f"{sa.CHANGE}.{s}.{sa.PEAK}": v for s, v in values.items()},
                        index=pd.Index([10, 11, 12, 13], name="sample"))


def test_closest_to_paper_is_the_nearest_sample_and_reached_only_when_all_three_are():
    paper = ps.PAPER_MAX_ABS_CHANGE  # a_cx 16.97, a_cy 8.04, alpha_y 15.13
    samples = _changes({"a_cx": [0.0, 16.0, 30.0, -1.0], "a_cy": [0.0, 8.0, 0.0, 0.0],
                        "alpha_y": [15.0, 15.0, 90.0, 15.0], "alpha_z": [0.0, 0.0, 0.0, 0.0]})
    best, dist, reached = sa.closest_to_paper(samples)
    assert best == 11 and not reached  # 16.0 < 16.97 and 8.0 < 8.04: near, but short of two of them
    assert dist == pytest.approx(math.dist((16.0, 8.0, 15.0), tuple(paper.values())))
    samples.loc[12, f"{sa.CHANGE}.a_cy.{sa.PEAK}"] = 9.0  # sample 12 now exceeds all three (far away)
    best, _, reached = sa.closest_to_paper(samples)
    assert best == 11 and reached


def test_change_ranges_name_the_samples_at_both_ends():
    samples = _changes({"a_cx": [1.0, -4.0, 3.0, 2.0], "a_cy": [0.0, 0.0, 0.0, 0.0],
                        "alpha_y": [5.0, 7.0, 900.0, -9.0], "alpha_z": [0.5, 0.1, 0.3, 0.2]})
    ranges = sa.change_ranges(samples).set_index("signal")
    assert ranges.loc["a_cx", ["min", "max", "argmin", "argmax"]].tolist() == [-4.0, 3.0, 11, 12]
    assert ranges.loc["alpha_y", ["argmin", "argmax"]].tolist() == [13, 12]
    assert ranges.loc["alpha_y", "paper"] == ps.PAPER_MAX_ABS_CHANGE["alpha_y"]
    assert math.isnan(ranges.loc["alpha_z", "paper"])


def test_parse_param_and_bad_names():
    assert sa.parse_param("dyn.k_s=5e4:2e5") == ("dyn.k_s", 5e4, 2e5)
    for bad in ("dyn.k_s=2e5:5e4", "dyn.k_s=5e4", "dyn.k_s=a:b", "dyn.nope=1:2", "rail.seed=0:3"):
        with pytest.raises(ValueError):
            sa.parse_param(bad)


def test_default_ranges_hold_the_defaults_and_are_runner_names():
    from components.params import DEFAULT_PARAMS, PARAM_INFO

    defaults = {f"dyn.{k}": v for k, v in DEFAULT_PARAMS.as_dict().items()} | {"aero.C_hx": 1.2}
    for name, (lo, hi, why) in sa.DEFAULT_RANGES.items():
        assert lo < defaults[name] < hi and why
    assumed = {f"dyn.{k}" for k, info in PARAM_INFO.items() if info[2].startswith("assumed")}
    assert assumed <= set(sa.DEFAULT_RANGES)  # every assumed structural parameter is varied
    ps.split_settings({k: lo for k, (lo, _, _) in sa.DEFAULT_RANGES.items()})


def _plan(n: int = 2, stop: float = 0.5, seeds=(0, 1)) -> sa.SensitivityPlan:
    return sa.SensitivityPlan({"dyn.k_s": (5e4, 2e5), "aero.C_hx": (0.6, 2.4)}, n, seeds, stop)


def test_sample_rows_average_the_paired_runs_of_their_seeds():
    plan = _plan()
    chunk = sa.chunks(plan, [0, 5], True, 16)[0]
    rows = sa.run_chunk(chunk)
    assert [r["sample"] for r in rows] == [0, 5] and all(r["error"] == "" for r in rows)
    row = rows[1]
    singles = {}
    config = ps.VARIANTS[plan.variant].config(plan.t_stop, plan.dt, plan.settings(5))
    for case in ps.CASES:
        singles[case] = ps._monolithic_rows(config, plan.variant, (case,), tuple(plan.seeds))
    fixed = np.array([r["a_cx.max_abs"] for r in singles["fixed"]])
    varying = np.array([r["a_cx.max_abs"] for r in singles["time_varying"]])
    assert row["fixed.a_cx.max_abs"] == pytest.approx(fixed.mean(), rel=1e-12)
    assert row["change_pct.a_cx.max_abs"] == pytest.approx(np.mean(100 * (varying - fixed) / fixed), rel=1e-9)
    assert row["dyn.k_s"] == plan.samples[5, 0]


def test_sample_row_equals_the_metric_by_metric_means_bit_for_bit():
    seeds = tuple(range(13))
    rng = np.random.default_rng(4)
    names = sa.metric_names()
    runs = {(case, s): {m: rng.uniform(0.5, 2.0) for m in names} for case in ps.CASES for s in seeds}
    runs[("fixed", 3)][names[0]] = 0.0          # a zero reference: an infinite change
    runs[("time_varying", 5)][names[1]] = math.nan  # a missing figure (e.g. no constant-speed phase)
    row = sa.sample_row(7, {"dyn.k_s": 1e5}, runs, seeds)
    expected = {"sample": 7, "dyn.k_s": 1e5}
    for m in names:  # the straightforward computation: one metric at a time
        per_case = {case: np.array([float(runs[(case, s)][m]) for s in seeds]) for case in ps.CASES}
        for case, values in per_case.items():
            expected[f"{case}.{m}"] = float(values.mean())
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = 100.0 * (per_case["time_varying"] - per_case["fixed"]) / per_case["fixed"]
        expected[f"{sa.CHANGE}.{m}"] = float(np.mean(ratio))
    for m in names:
        expected[f"{sa.ABS_CHANGE}.{m}"] = float(np.mean(
            np.array([float(runs[("time_varying", s)][m]) - float(runs[("fixed", s)][m]) for s in seeds])))
    expected["error"] = ""
    assert list(row) == list(expected) and repr(row) == repr(expected)
    assert math.isinf(row[f"{sa.CHANGE}.{names[0]}"]) and math.isnan(row[f"time_varying.{names[1]}"])


def test_a_chunk_rides_one_profile_object_and_gives_the_rows_of_one_profile_per_set(monkeypatch):
    from components.profile import PiecewiseJerkProfile

    plan = _plan(stop=0.3, seeds=(0,))
    chunk = sa.chunks(plan, [0, 1, 2], True, 16)[0]
    evaluated = []
    evaluate = PiecewiseJerkProfile.evaluate
    monkeypatch.setattr(PiecewiseJerkProfile, "evaluate", lambda self, t: evaluated.append(self) or evaluate(self, t))
    shared = sa._monolithic_runs(chunk)
    assert len({id(p) for p in evaluated}) == 1
    config = ps.PaperVariant.config
    monkeypatch.setattr(ps.PaperVariant, "config", lambda self, t_stop, dt, settings=None, profile=None:
                        config(self, t_stop, dt, settings))  # a new profile per set, as before
    evaluated.clear()
    separate = sa._monolithic_runs(chunk)
    assert len({id(p) for p in evaluated}) == 3
    assert repr(shared) == repr(separate)  # bit for bit (repr round-trips floats, NaN included)


def test_resume_runs_only_the_missing_samples_and_refuses_another_plan(tmp_path):
    plan = _plan(seeds=(0,), stop=0.2)
    store = sa.open_store(plan, tmp_path, resume=False)
    with Engine() as engine:
        assert sa.run_study(plan, store, engine, True) == len(plan.samples)
    full = sa.ordered_samples(plan, store.frame())
    frame = pd.read_csv(tmp_path / "samples.csv")
    frame[frame["sample"] % 3 != 0].to_csv(tmp_path / "samples.csv", index=False)
    store = sa.open_store(plan, tmp_path, resume=True)
    with Engine() as engine:
        ran = sa.run_study(plan, store, engine, True)
    assert ran == sum(1 for i in range(len(plan.samples)) if i % 3 == 0)
    pd.testing.assert_frame_equal(sa.ordered_samples(plan, store.frame()).drop(columns="wall_time_s"),
                                  full.drop(columns="wall_time_s"), check_exact=True)
    with pytest.raises(ValueError, match="another study"):
        sa.open_store(_plan(n=4, seeds=(0,), stop=0.2), tmp_path, resume=True)


def test_threads_give_the_sequential_samples_bit_for_bit(tmp_path):
    """sensitivity --threads: the chunks on engine threads (any order) give the same rows."""
    plan = _plan(seeds=(0, 1), stop=0.3)
    frames = {}
    for threads in (1, 3):
        store = sa.open_store(plan, tmp_path / str(threads), resume=False)
        with Engine(threads=threads) as engine:
            assert sa.run_study(plan, store, engine, True) == len(plan.samples)
        frames[threads] = sa.ordered_samples(plan, store.frame()).drop(columns="wall_time_s")
    pd.testing.assert_frame_equal(frames[3], frames[1], check_exact=True)


def test_cli_refuses_threads_where_they_do_not_apply(capsys, tmp_path):
    for extra in (["--threads", "0", "--monolithic"], ["--threads", "2"],
                  ["--threads", "2", "--monolithic", "--workers", "2"]):
        assert main(["sensitivity", *extra, "-o", str(tmp_path / "x")]) == 2, extra
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("elevator-cosim: error: --threads"), (extra, err)


def test_cli_refuses_bad_input_in_one_line(capsys, tmp_path):
    assert main(["sensitivity", "--param", "dyn.k_s=3:1", "--monolithic", "-o", str(tmp_path / "x")]) == 2
    assert main(["sensitivity", "--samples", "6", "--monolithic", "-o", str(tmp_path / "y")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith("elevator-cosim: error:") for line in err)


@pytest.mark.slow
def test_small_study_end_to_end(tmp_path, capsys):
    out = tmp_path / "sens"
    args = ["sensitivity", "--param", "dyn.k_s=5e4:2e5", "--param", "aero.C_hx=0.6:2.4", "--param",
            "dyn.E_r=5.5e6:1e7", "--samples", "32", "--stop", "5", "--monolithic", "--no-progress", "-o", str(out)]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "ranges" in printed and "nearest" in printed
    samples = pd.read_csv(out / "samples.csv")
    assert len(samples) == 32 * 5 and samples["error"].isna().all()
    assert {"time_varying.a_cx.max_abs", "fixed.a_cx.wd_a95_pp_mg",
            "change_pct.alpha_y.max_abs"} <= set(samples.columns)
    indices = pd.read_csv(out / "indices.csv")
    assert list(indices.columns) == ["parameter", "output", "S1", "S1_conf", "ST", "ST_conf", "delta", "delta_conf",
                                     "delta_S1", "delta_S1_conf", "unresolved"]
    assert len(indices) == 3 * len(sa.output_columns())
    # C_hx drives the stiffness change (a total index clear of its interval) but cannot move a fixed
    # case's peak (its k_c is k_c(F_pre) whatever the load); k_s and E_r move every fixed peak
    by = indices.set_index(["output", "parameter"])
    change = by.loc[("change_pct.alpha_y.max_abs", "aero.C_hx")]
    assert change["ST"] - change["ST_conf"] > 0.1, change
    for peak in (f"fixed.{s}.max_abs" for s in sa.RESPONSE_NAMES):
        assert by.loc[(peak, "aero.C_hx"), "ST"] < 1e-3, peak
        assert max(by.loc[(peak, "dyn.k_s"), "ST"], by.loc[(peak, "dyn.E_r"), "ST"]) > 0.2, peak
    manifest = json.loads((out / "manifest.json").read_text())
    threads = min(4, len(os.sched_getaffinity(0)))  # the default --threads
    assert manifest["backend"] == "monolithic (batched runner), in-process" + (f", {threads} threads" if threads > 1
                                                                               else "")
    assert manifest["sets"] == 160
    report = (out / "report.md").read_text()
    assert "figures/indices.png" in report and (out / "figures" / "scatter.png").stat().st_size > 0
    # --resume with everything done runs nothing and reproduces the indices
    assert main(args + ["--resume"]) == 0
    assert json.loads((out / "manifest.json").read_text())["ran_now"] == 0
    pd.testing.assert_frame_equal(pd.read_csv(out / "indices.csv"), indices)


@pytest.mark.slow
def test_a_sample_row_equals_a_single_run_with_its_set_values():
    """The co-simulation of the shipped scenario with the sample's ``--set`` values gives its row."""
    from elevator_cosim.engine import signal_statistics, simulate
    from elevator_cosim.resolver import shipped_scenario
    from elevator_cosim.study import strip_prefix

    plan = _plan(seeds=(4,), stop=1.0)
    row = sa.run_chunk(sa.chunks(plan, [3], True, 1)[0])[0]
    for case, scenario in ps.CASE_SCENARIOS.items():
        frame = strip_prefix(simulate(shipped_scenario(scenario), plan.overrides(3) + ["rail.seed=4"]))
        stats = signal_statistics(frame, ("a_cx", "alpha_y"), ("max_abs", "rms"))
        for key, value in stats.items():
            assert row[f"{case}.{key}"] == pytest.approx(value, rel=1e-9), (case, key)


@pytest.mark.slow
def test_two_workers_give_the_in_process_rows(tmp_path):
    plan = _plan(n=4, seeds=(0, 2), stop=0.5)
    rows = {}
    for name, engine in (("local", Engine()), ("dask", Engine(workers=2))):
        store = sa.open_store(plan, tmp_path / name, resume=False)
        with engine:
            sa.run_study(plan, store, engine, True)
        rows[name] = sa.ordered_samples(plan, store.frame()).drop(columns="wall_time_s")
    pd.testing.assert_frame_equal(rows["dask"], rows["local"], check_exact=True)
