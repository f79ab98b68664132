"""``sensitivity``: Sobol indices (SALib) of the paper comparison on the batched runner."""

from __future__ import annotations

import json
import math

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
    for case in ps.CASES:
        task = ps.MonolithicTask(plan.variant, case, tuple(plan.seeds), plan.t_stop, plan.dt)
        config = ps.VARIANTS[plan.variant].config(plan.t_stop, plan.dt, plan.settings(5))
        singles[case] = ps._monolithic_rows(config, task.variant, case, ps.CASES[case], task.seeds)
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
    assert list(indices.columns) == ["parameter", "output", "S1", "S1_conf", "ST", "ST_conf"]
    assert len(indices) == 3 * len(sa.output_columns())
    # C_hx drives the stiffness change; it cannot move the fixed case's peaks much
    lead = sa.leading(indices, "change_pct.alpha_y.max_abs", 3)
    assert "aero.C_hx" in set(lead["parameter"])
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["backend"] == "monolithic (batched runner), in-process" and manifest["sets"] == 160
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
