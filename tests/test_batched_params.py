"""The batched runner with per-run parameters: every run equals its single run."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from components.aero import AeroCoefficients, AeroLoad
from components.ensemble import run_ensemble_sets
from components.metrics import RESPONSE_NAMES, signal_statistics
from components.monolithic import MonolithicConfig, run_monolithic
from components.params import DEFAULT_PARAMS
from components.rail import TimeRailExcitation

STATS = ("max_abs", "rms", "mean_abs", "peak_to_peak")


def _configs(t_stop: float) -> list[MonolithicConfig]:
    """Three sets differing in structure, aero and rail (k_s, J_y, E_r, C_hx, sigma)."""
    changes = [({}, 1.2, 0.6e-3), ({"k_s": 1.6e5, "J_y": 3000.0}, 2.0, 0.6e-3),
               ({"E_r": 5.5e6, "m_cf": 2500.0, "h_1": 2.5}, 0.7, 0.9e-3)]
    return [MonolithicConfig(params=DEFAULT_PARAMS.replace(**p), t_stop=t_stop,
                             aero=AeroLoad(coefficients=AeroCoefficients(C_hx=c)), rail=TimeRailExcitation(sigma=s))
            for p, c, s in changes]


@pytest.mark.parametrize("modes", [("fixed", "quasi_static"), ("quasi_static",), ("fixed",)])
def test_each_run_equals_its_single_run(modes):
    configs, seeds = _configs(1.0), [3, 8]
    res = run_ensemble_sets(configs, seeds, modes, signals=RESPONSE_NAMES + ("f_c3", "k_c3"),
                            statistics=STATS, record=True)
    assert len(res.stats) == len(configs) * len(seeds) * len(modes)
    for row in res.stats.to_dict("records"):
        cfg = configs[row["set"]]
        single = run_monolithic(replace(cfg, stiffness_mode=row["stiffness_mode"], rail=cfg.rail.with_seed(row["seed"])))
        run = list(configs).index(cfg) * len(seeds) + seeds.index(row["seed"])
        rec = res.series[modes.index(row["stiffness_mode"]), run]
        for j, name in enumerate(RESPONSE_NAMES + ("f_c3", "k_c3")):
            x = single[name].to_numpy()
            np.testing.assert_array_equal(rec[:, j], x)  # the compiled loop: a run's bits whatever its batch
            want = signal_statistics(x, STATS)
            for st in STATS:
                assert row[f"{name}.{st}"] == pytest.approx(float(want[st]), rel=1e-12)


def test_sets_really_differ_and_modes_are_paired():
    configs = _configs(1.0)
    res = run_ensemble_sets(configs, [0], signals=("a_cx",), statistics=("max_abs",))
    peaks = res.stats.pivot(index="set", columns="stiffness_mode", values="a_cx.max_abs")
    assert peaks["fixed"].nunique() == len(configs)          # the parameters act
    assert (peaks["quasi_static"] != peaks["fixed"]).all()    # the mode acts


def test_nonlinear_sets_equal_single_runs():
    configs = _configs(0.1)[:2]
    res = run_ensemble_sets(configs, [1], ("nonlinear",), signals=("a_cx", "alpha_y"), statistics=("max_abs",))
    for row in res.stats.to_dict("records"):
        cfg = configs[row["set"]]
        single = run_monolithic(replace(cfg, stiffness_mode="nonlinear", rail=cfg.rail.with_seed(1)))
        assert row["a_cx.max_abs"] == pytest.approx(float(np.abs(single["a_cx"]).max()), rel=1e-12)


def test_sets_must_share_the_grid():
    a, b = _configs(1.0)[:2]
    with pytest.raises(ValueError, match="time grid"):
        run_ensemble_sets([a, replace(b, t_stop=2.0)], [0])


@pytest.mark.slow
def test_paper_monolithic_on_two_workers_gives_the_in_process_rows(tmp_path):
    """``paper --monolithic --workers 2``: chunks of seeds on Dask, rows equal to the in-process ones
    bit for bit (the compiled step gives a run the same bits whatever its batch or chunk: README)."""
    import pandas as pd

    from elevator_cosim import paper_study as ps
    from elevator_cosim.engine import Engine, RunStore

    plan = ps.StudyPlan(["ours", "calibrated"], list(range(7)), "paired", 0.5, 1e-3)
    frames = {}
    for name, engine in (("local", Engine()), ("dask", Engine(workers=2))):
        store = RunStore(tmp_path / f"{name}.csv", ps.KEY_COLUMNS, ps.metric_columns())
        with engine:
            ps.run_monolithic_study(plan, store, engine=engine)
        frames[name] = (store.frame().drop(columns="wall_time_s").sort_values(list(ps.KEY_COLUMNS))
                        .reset_index(drop=True))
    assert len(frames["local"]) == 2 * 2 * 7
    pd.testing.assert_frame_equal(frames["dask"], frames["local"], check_exact=True)


def _sweep_rows(tmp_path, name, *extra):
    import pandas as pd

    from elevator_cosim.cli import main

    out = tmp_path / name
    assert main(["sweep", "k_s", "6e4", "1e5", "1.7e5", "--stop", "0.5", "--no-progress",
                 "-o", str(out), *extra]) == 0
    keys = ["dyn.k_s", "dyn.stiffness_mode"]
    frame = pd.read_csv(out / "runs.csv").drop(columns="wall_time_s")
    return frame.sort_values(keys).reset_index(drop=True), out


@pytest.mark.slow
def test_classic_sweep_monolithic_equals_cosimulation_and_workers(tmp_path):
    import json

    import pandas as pd

    mono, out = _sweep_rows(tmp_path, "mono", "--monolithic", "--threads", "2")
    assert json.loads((out / "manifest.json").read_text())["engine"] == \
        "monolithic (batched runner), in-process, 2 threads"
    one, out = _sweep_rows(tmp_path, "one", "--monolithic", "--threads", "1")
    assert json.loads((out / "manifest.json").read_text())["engine"] == "monolithic (batched runner), in-process"
    pd.testing.assert_frame_equal(one, mono, check_exact=True)  # batches on threads: the same bits
    cosim, _ = _sweep_rows(tmp_path, "cosim")
    numeric = [c for c in mono.columns if c != "error"]
    pd.testing.assert_frame_equal(mono[numeric], cosim[numeric], check_exact=False, rtol=1e-9, atol=1e-12)
    dask, out = _sweep_rows(tmp_path, "dask", "--monolithic", "--workers", "2")
    assert "LocalCluster, 2 worker" in json.loads((out / "manifest.json").read_text())["engine"]
    pd.testing.assert_frame_equal(dask, mono, check_exact=True)  # per-run products: chunk-invariant


def test_sweep_file_refuses_monolithic(tmp_path, capsys):
    from elevator_cosim.cli import main

    sweep = tmp_path / "s.toml"
    sweep.write_text('scenario = "paper_fixed"\n[vary]\n"aero.C_hx" = [1.0, 2.0]\n')
    assert main(["sweep", str(sweep), "--monolithic", "-o", str(tmp_path / "o")]) == 2
    assert "--monolithic: only with the classic form" in capsys.readouterr().err


def test_sets_sharing_a_rail_generate_its_excitation_once(monkeypatch):
    Rail = TimeRailExcitation
    configs = [MonolithicConfig(params=DEFAULT_PARAMS.replace(k_s=k), t_stop=0.5) for k in (0.8e5, 1.2e5, 1.6e5)]
    calls = []
    real = Rail.excitation_many
    monkeypatch.setattr(Rail, "excitation_many", lambda self, t, z=0.0: calls.append(len(t)) or real(self, t, z))
    res = run_ensemble_sets(configs, [4], signals=("a_cx",), statistics=("max_abs",), record=True)
    assert calls == [len(res.time)]                      # one seed, one rail: once, for the whole ride
    monkeypatch.setattr(Rail, "excitation_many", real)
    for i, cfg in enumerate(configs):
        for j, mode in enumerate(("fixed", "quasi_static")):
            single = run_monolithic(replace(cfg, stiffness_mode=mode, rail=cfg.rail.with_seed(4)))
            np.testing.assert_array_equal(res.series[j, i, :, 0], single["a_cx"].to_numpy())
