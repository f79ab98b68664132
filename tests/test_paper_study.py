"""The paper ensemble study: designs and seeds, ensemble rows equal single runs, resume, the report."""

import json
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from components.monolithic import run_monolithic
from elevator_cosim import paper_study as ps
from elevator_cosim.engine import RunStore
from components.ensemble import run_ensemble

T_STOP, DT = 1.0, 2e-3


def test_designs_use_the_seeds_they_say():
    pairs = ps.comparison_pairs([3, 4, 5], "both")
    assert pairs["paired"] == [(("fixed", s), ("time_varying", s)) for s in (3, 4, 5)]
    assert pairs["unpaired"] == [(("fixed", s), ("time_varying", s + 3)) for s in (3, 4, 5)]
    assert pairs["fixed_vs_fixed"] == [(("fixed", s), ("fixed", s + 3)) for s in (3, 4, 5)]
    assert set(ps.comparison_pairs([0, 1], "paired")) == {"paired"}
    assert ps.required_runs([0, 1], "unpaired") == [("fixed", 0), ("fixed", 1), ("time_varying", 2),
                                                     ("time_varying", 3)]
    # non-contiguous seeds: the unpaired partner never reuses a seed of the set
    unpaired = ps.comparison_pairs([0, 7], "unpaired")["unpaired"]
    assert {b[1] for _, b in unpaired}.isdisjoint({0, 7})
    with pytest.raises(ValueError, match="design"):
        ps.comparison_pairs([0], "crossed")


def test_parse_seeds():
    assert ps.parse_seeds("0:3") == [0, 1, 2]
    assert ps.parse_seeds("2-4") == [2, 3, 4]
    assert ps.parse_seeds("5,1") == [5, 1]
    for bad in ("a:b", "3:3", "1,1", "-1"):
        with pytest.raises(ValueError, match="--seeds"):
            ps.parse_seeds(bad)


def test_batched_ensemble_of_a_variant_equals_single_runs():
    # the printed-signs variant must reach the batched runner's fast path
    config = ps.VARIANTS["printed_signs"].config(T_STOP, DT)
    seeds, modes = [0, 2], ("fixed", "quasi_static")
    result = run_ensemble(config, seeds, modes, record=True)
    assert sorted(result.stats[["seed", "stiffness_mode"]].itertuples(index=False, name=None)) == sorted(
        (s, m) for s in seeds for m in modes)
    for _, row in result.stats.iterrows():
        seed, mode = int(row["seed"]), row["stiffness_mode"]
        df = run_monolithic(replace(config, stiffness_mode=mode, rail=config.rail.with_seed(seed)))
        for name in ("a_cx", "alpha_y"):
            x = df[name].to_numpy()
            assert row[f"{name}.max_abs"] == pytest.approx(np.max(np.abs(x)), rel=1e-12)
            assert row[f"{name}.rms"] == pytest.approx(np.sqrt(np.mean(x * x)), rel=1e-12)
        a_cx = df["a_cx"].to_numpy()
        np.testing.assert_allclose(result.series[modes.index(mode), seeds.index(seed), :, 0], a_cx,
                                   rtol=0, atol=1e-12 * np.abs(a_cx).max())


def test_study_rows_equal_single_runs(tmp_path):
    plan = ps.StudyPlan(["ours"], [1, 2], "paired", T_STOP, DT)
    store = RunStore(tmp_path / "runs.csv", ps.KEY_COLUMNS, ps.metric_columns())
    ps.run_monolithic_study(plan, store)
    runs = store.frame()
    assert len(runs) == 4 and (runs["error"].isna()).all()
    config = ps.VARIANTS["ours"].config(T_STOP, DT)
    for row in runs.itertuples(index=False):
        df = run_monolithic(replace(config, stiffness_mode=ps.CASES[row.case], rail=config.rail.with_seed(row.seed)))
        assert getattr(row, "_3") == pytest.approx(np.max(np.abs(df["a_cx"])), rel=1e-12)  # a_cx.max_abs


@pytest.mark.parametrize("design, workers", [("paired", 0), ("paired", 2), ("both", 3), ("unpaired", 0)])
def test_tasks_run_every_missing_run_once_a_seeds_cases_paired(design, workers):
    plan = ps.StudyPlan(["ours"], list(range(150)), design, T_STOP, DT)
    todo = plan.runs[5:]  # some runs done
    tasks = ps.monolithic_tasks(plan, "ours", todo, workers)
    runs = [(t.variant, c, s) for t in tasks for c in t.cases for s in t.seeds]
    assert sorted(runs) == sorted(todo)
    both = {s for v, c, s in todo if (v, "fixed", s) in todo and (v, "time_varying", s) in todo}
    assert {s for t in tasks if len(t.cases) == 2 for s in t.seeds} == both  # one rail serves both cases
    assert max(len(t.seeds) for t in tasks) <= ps.CHUNK_SEEDS
    if workers:
        assert len([t for t in tasks if len(t.cases) == 2]) % workers == 0


def test_resume_runs_only_what_is_missing(tmp_path, monkeypatch):
    plan = ps.StudyPlan(["ours"], [0, 1], "paired", T_STOP, DT)
    path = tmp_path / "runs.csv"
    ps.run_monolithic_study(plan, RunStore(path, ps.KEY_COLUMNS, ps.metric_columns()))
    full = pd.read_csv(path)
    full.drop(index=[1]).to_csv(path, index=False)  # lose (ours, 1, fixed)
    calls = []
    real = ps.run_ensemble

    def counting(config, seeds, modes, **kw):
        calls.append((tuple(seeds), tuple(modes)))
        return real(config, seeds, modes, **kw)

    monkeypatch.setattr(ps, "run_ensemble", counting)
    store = RunStore(path, ps.KEY_COLUMNS, ps.metric_columns(), resume=True)
    ps.run_monolithic_study(plan, store)
    assert calls == [((1,), ("fixed",))]
    again = store.frame().sort_values(list(ps.KEY_COLUMNS)).reset_index(drop=True)
    expected = full.sort_values(list(ps.KEY_COLUMNS)).reset_index(drop=True)
    pd.testing.assert_frame_equal(again.drop(columns="wall_time_s"), expected.drop(columns="wall_time_s"),
                                  check_dtype=False)


def test_failed_batch_is_rows_with_error(tmp_path, monkeypatch):
    def broken(*args, **kwargs):
        raise RuntimeError("static contact equilibrium did not converge")

    monkeypatch.setattr(ps, "run_ensemble", broken)
    plan = ps.StudyPlan(["ours"], [0, 1], "paired", T_STOP, DT)
    store = RunStore(tmp_path / "runs.csv", ps.KEY_COLUMNS, ps.metric_columns())
    ps.run_monolithic_study(plan, store)
    runs = store.frame()
    assert len(runs) == 4 and runs["error"].str.contains("did not converge").all()
    changes = ps.pair_changes(runs, plan.seeds, plan.design)
    assert changes["a_cx.max_abs"].isna().all()


def test_summary_statistics_of_changes():
    runs = pd.DataFrame({"variant": "ours", "seed": [0, 1, 0, 1], "case": ["fixed", "fixed", "time_varying",
                                                                          "time_varying"],
                         "a_cx.max_abs": [1.0, 2.0, 1.1, 2.4], "error": ""})
    changes = ps.pair_changes(runs, [0, 1], "paired")
    np.testing.assert_allclose(changes["a_cx.max_abs"], [10.0, 20.0])
    row = ps.summarize(changes).iloc[0]
    assert row["mean"] == pytest.approx(15.0) and row["paper"] == 16.97
    assert row["ci_low"] < 15.0 < row["ci_high"]


@pytest.mark.slow  # 16 runs and 7 report figures (~6 s, mostly matplotlib layout)
def test_paper_command_monolithic_writes_runs_summary_report(tmp_path, capsys):
    from elevator_cosim.cli import main

    out = tmp_path / "paper"
    code = main(["paper", "--seeds", "0:2", "--monolithic", "--stop", "1.0", "--step", "2e-3", "-o", str(out),
                 "--variant", "ours", "--variant", "literal", "--no-progress"])
    text, err = capsys.readouterr()
    assert code == 0, err
    runs = pd.read_csv(out / "runs.csv")
    assert len(runs) == 2 * 8  # 2 variants x (2 seeds x 2 cases + 2 unpaired time-varying + 2 null-comparison fixed)
    assert {"seed", "case", "a_cx.max_abs", "alpha_z.mean_abs", "a_cx.wd_a95_pp_mg"} <= set(runs.columns)
    pd.testing.assert_frame_equal(pd.read_parquet(out / "runs.parquet"), runs, check_dtype=False)
    summary = pd.read_csv(out / "summary.csv")
    assert set(summary["design"]) == {"paired", "unpaired", "fixed_vs_fixed"}
    assert {"mean", "sd", "p5", "p50", "p95", "ci_low", "ci_high", "paper"} <= set(summary.columns)
    report = (out / "report.md").read_text()
    assert "Comparison with the paper" in report and "reproduced" not in report
    for name in ("contact.png", "hist_ours.png", "hist_literal.png", "response_alpha_y.png"):
        assert (out / "figures" / name).stat().st_size > 10_000
        assert f"figures/{name}" in report
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["runs"] == 16 and manifest["failed"] == 0 and manifest["wall_time_s"] > 0
    assert "16.97" in text
