"""The run engine: failure rows, resume, in-process vs a 2-worker Dask LocalCluster, co-simulation
ensembles equal to the monolithic ones, sweep files."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from elevator_cosim import paper_study as ps
from elevator_cosim.engine import Engine, RunSpec, RunStore, pending, run_one, run_specs, signal_statistics
from elevator_cosim.sweep import expand_values, load_sweep

ROOT = Path(__file__).resolve().parents[1]
PAPER = str(ROOT / "scenarios" / "paper_timevarying.toml")
SHORT = ("experiment.stop=0.2", "experiment.step=2e-3")


def _spec(seed, *extra, scenario=PAPER):
    return RunSpec(labels=(("seed", seed),), scenario=scenario, overrides=SHORT + (f"rail.seed={seed}",) + extra)


def test_signal_statistics_by_suffix():
    df = pd.DataFrame({"time": np.arange(5) * 1e-3, "dyn.a_cx": [0.0, -2.0, 1.0, 0.0, 1.0]})
    row = signal_statistics(df, ["a_cx"], ["max_abs", "rms", "min"])
    assert row == {"a_cx.max_abs": 2.0, "a_cx.rms": pytest.approx(np.sqrt(6 / 5)), "a_cx.min": -2.0}
    with pytest.raises(ValueError, match="no column"):
        signal_statistics(df, ["a_cy"])


def test_missing_scenario_is_an_error_row(tmp_path):
    result = run_one(_spec(0, scenario=str(tmp_path / "nope.toml")))
    assert result.row["seed"] == 0 and "nope.toml" in result.row["error"]


def test_store_resume_keeps_successes_and_reruns_failures(tmp_path):
    path = tmp_path / "runs.csv"
    store = RunStore(path, ["seed"], ["a_cx.max_abs"])
    store.append({"seed": 0, "a_cx.max_abs": 1.5, "error": "", "wall_time_s": 1.0})
    store.append({"seed": 1, "error": "FMUError: boom", "wall_time_s": 0.1})
    specs = [_spec(s) for s in (0, 1, 2)]
    resumed = RunStore(path, ["seed"], ["a_cx.max_abs"], resume=True)
    assert [s.key for s in pending(specs, resumed)] == [("1",), ("2",)]
    assert resumed.frame()["a_cx.max_abs"].tolist() == [1.5]
    fresh = RunStore(path, ["seed"], ["a_cx.max_abs"])  # without resume: a new file
    assert len(fresh.frame()) == 0 and [s.key for s in pending(specs, fresh)] == [("0",), ("1",), ("2",)]


def test_expand_values():
    assert expand_values("a", [1, 2]) == [1, 2]
    assert expand_values("a", {"start": 0, "stop": 1, "num": 3}) == [0.0, 0.5, 1.0]
    assert expand_values("rail.seed", {"seeds": "0:3"}) == [0, 1, 2]
    with pytest.raises(ValueError, match="vary.a"):
        expand_values("a", "1..3")


def test_sweep_file_factorial_and_zip(tmp_path):
    path = tmp_path / "sweep.toml"
    path.write_text('scenario = "paper_fixed"\n[set]\n"experiment.stop" = 0.5\n'
                    '[vary]\n"aero.C_hx" = [0.0, 1.2]\n"rail.seed" = {seeds = "0:3"}\n'
                    '[metrics]\nsignals = ["a_cx"]\nstatistics = ["max_abs"]\n')
    sweep = load_sweep(path)
    specs = sweep.specs()
    assert len(specs) == 6 and specs[0].overrides == ("experiment.stop=0.5", "aero.C_hx=0.0", "rail.seed=0")
    assert specs[0].metric_columns() == ["a_cx.max_abs"]
    path.write_text(path.read_text().replace('scenario = "paper_fixed"', 'scenario = "paper_fixed"\ncombine = "zip"'))
    with pytest.raises(ValueError, match="one length"):
        load_sweep(path).specs()
    path.write_text('scenario = "paper_fixed"\n[vary]\n"aero.C_hx" = [1.0]\n[metrics]\nstatistics = ["median"]\n')
    with pytest.raises(ValueError, match="metrics.statistics"):
        load_sweep(path)


@pytest.mark.slow
def test_failing_run_is_a_row_and_the_others_go_on(tmp_path, builtin_fmus):
    store = RunStore(tmp_path / "runs.csv", ["seed"], _spec(0).metric_columns())
    specs = [_spec(0), _spec(1, "dyn.substeps=0"), _spec(2, "dyn.no_such_parameter=1")]
    rows = [r.row for r in run_specs(specs, Engine(), store)]
    assert rows[0]["error"] == "" and rows[0]["a_cx.max_abs"] > 0
    assert "substeps" in rows[1]["error"] and "no_such_parameter" in rows[2]["error"]
    assert store.frame()["error"].fillna("").tolist() == ["", rows[1]["error"], rows[2]["error"]]


@pytest.mark.slow
def test_cosim_study_equals_monolithic_study(tmp_path, builtin_fmus):
    plan = ps.StudyPlan(["ours", "literal"], [0, 1], "paired", 0.6, 2e-3)
    cosim = RunStore(tmp_path / "cosim.csv", ps.KEY_COLUMNS, ps.metric_columns())
    ps.run_cosim_study(plan, cosim, Engine())
    mono = RunStore(tmp_path / "mono.csv", ps.KEY_COLUMNS, ps.metric_columns())
    ps.run_monolithic_study(plan, mono)
    a = cosim.frame().sort_values(list(ps.KEY_COLUMNS)).reset_index(drop=True)
    b = mono.frame().sort_values(list(ps.KEY_COLUMNS)).reset_index(drop=True)
    assert (a["error"].isna()).all(), a["error"].tolist()
    cols = [c for c in ps.metric_columns() if not c.endswith("_const")]
    # Gauss-Seidel co-simulation reproduces the monolithic run, for every variant
    pd.testing.assert_frame_equal(a[cols], b[cols], rtol=1e-9, atol=1e-12)


@pytest.mark.slow
def test_two_worker_local_cluster_gives_the_in_process_rows(tmp_path, builtin_fmus):
    specs = [_spec(s) for s in range(4)]
    local = sorted((r.row for r in run_specs(specs, Engine())), key=lambda r: r["seed"])
    with Engine(workers=2) as engine:
        assert engine.client is not None and "LocalCluster" in engine.description
        store = RunStore(tmp_path / "runs.csv", ["seed"], specs[0].metric_columns())
        dask_rows = sorted((r.row for r in run_specs(specs, engine, store)), key=lambda r: r["seed"])
    metrics = specs[0].metric_columns()
    for mine, theirs in zip(local, dask_rows):
        assert theirs["error"] == "" and [mine[m] for m in metrics] == [theirs[m] for m in metrics]
    assert sorted(store.frame()["seed"]) == [0, 1, 2, 3]


@pytest.mark.slow
def test_a_cluster_started_ahead_and_closed_in_the_background():
    """start() connects in a thread while the caller goes on; with waits for it. close_in_background()
    leaves the engine closed at once and the cluster's processes gone once its result() returns."""
    engine = Engine(workers=1).start()
    assert engine.client is None  # still starting (a worker process takes seconds)
    with engine:
        client, cluster = engine.client, engine._cluster
        assert client is not None and client.submit(lambda x: x + 1, 1).result() == 2
        closing = engine.close_in_background()
        assert engine.client is None and engine._cluster is None
    closing.result()
    assert client.status == "closed" and cluster.status.name == "closed"


@pytest.mark.slow
def test_sweep_command_resume_computes_only_what_is_missing(tmp_path, capsys, builtin_fmus, monkeypatch):
    import elevator_cosim.engine as engine_module
    from elevator_cosim.cli import main

    sweep = tmp_path / "sweep.toml"
    sweep.write_text(f'scenario = "{PAPER}"\n[set]\n"experiment.stop" = 0.2\n"experiment.step" = 2e-3\n'
                     '[vary]\n"rail.seed" = {seeds = "0:3"}\n[metrics]\nsignals = ["a_cx", "k_c3"]\n'
                     'statistics = ["max_abs", "max"]\n')
    out = tmp_path / "out"
    assert main(["sweep", str(sweep), "-o", str(out), "--no-progress"]) == 0
    runs = pd.read_csv(out / "runs.csv")
    assert list(runs["rail.seed"]) == [0, 1, 2] and "k_c3.max" in runs
    runs.drop(index=[1]).to_csv(out / "runs.csv", index=False)
    seen = []
    real = engine_module.run_one
    monkeypatch.setattr(engine_module, "run_one", lambda spec: seen.append(spec.key) or real(spec))
    assert main(["sweep", str(sweep), "-o", str(out), "--no-progress", "--resume"]) == 0
    assert seen == [("1",)]
    again = pd.read_csv(out / "runs.csv").sort_values("rail.seed").reset_index(drop=True)
    pd.testing.assert_frame_equal(again.drop(columns="wall_time_s"), runs.drop(columns="wall_time_s"))
    capsys.readouterr()


@pytest.mark.slow
def test_paper_command_cosim_equals_monolithic(tmp_path, capsys, builtin_fmus):
    from elevator_cosim.cli import main

    runs = {}
    for flags in ([], ["--monolithic"]):
        out = tmp_path / ("mono" if flags else "cosim")
        code = main(["paper", "--seeds", "0:2", "--design", "paired", "--variant", "printed_signs", "--stop", "0.4",
                     "--step", "2e-3", "-o", str(out), "--no-progress", "--no-figures", *flags])
        assert code == 0, capsys.readouterr().err
        assert (out / "report.md").is_file() and (out / "summary.csv").is_file()
        runs[bool(flags)] = pd.read_csv(out / "runs.csv").drop(columns="wall_time_s")
    pd.testing.assert_frame_equal(runs[False], runs[True], rtol=1e-9)
    capsys.readouterr()


@pytest.mark.slow
def test_scheduler_address_of_a_running_cluster(builtin_fmus):
    from distributed import LocalCluster

    specs = [_spec(s) for s in (5, 6)]
    local = sorted((r.row for r in run_specs(specs, Engine())), key=lambda r: r["seed"])
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        with Engine(scheduler=cluster.scheduler_address) as engine:
            assert cluster.scheduler_address in engine.description
            remote = sorted((r.row for r in run_specs(specs, engine)), key=lambda r: r["seed"])
    assert [r["seed"] for r in local] == [r["seed"] for r in remote] == [5, 6]
    for mine, theirs in zip(local, remote, strict=True):
        assert mine["error"] == theirs["error"] == "" and theirs["a_cx.max_abs"] == mine["a_cx.max_abs"]
    with pytest.raises(ValueError, match="either workers or scheduler"):
        Engine(workers=2, scheduler="tcp://localhost:8786")


def test_lost_task_becomes_an_error_row(monkeypatch):
    class FakeEngine(Engine):
        def map(self, fn, items):
            for item in items:
                yield item, (RuntimeError("worker died") if item.key == ("1",) else fn(item))

    specs = [_spec(0, scenario="missing.toml"), _spec(1)]
    rows = [r.row for r in run_specs(specs, FakeEngine())]
    assert rows[1] == {"seed": 1, "error": "task lost: RuntimeError: worker died"}
    assert "missing.toml" in rows[0]["error"]


def test_threads_map_every_item_concurrently_and_raise_an_items_error():
    """Engine(threads=2): both items run at once (each waits for the other), results as each finishes."""
    import threading

    barrier = threading.Barrier(2, timeout=10)

    def meet(x: int) -> int:
        barrier.wait()  # sequentially this would time out
        return x * x

    with Engine(threads=2) as engine:
        assert sorted(engine.map(meet, [3, 4])) == [(3, 9), (4, 16)]
        assert engine.description == "in-process, 2 threads"

    def fail(x: int) -> int:
        if x == 2:
            raise RuntimeError("item 2")
        return x

    with Engine(threads=2) as engine, pytest.raises(RuntimeError, match="item 2"):
        list(engine.map(fail, [1, 2, 3]))
    with pytest.raises(ValueError, match="threads"):
        Engine(threads=0)
    with pytest.raises(ValueError, match="threads"):
        Engine(workers=2, threads=2)
