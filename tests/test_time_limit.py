"""``run --time-limit``: judged from the measured cost of the first steps, rows so far kept."""

from __future__ import annotations

import time

import pandas as pd
import pytest

from cosim.execution import Execution, TimeBudget, TimeLimitExceeded
from cosim.scenario import load_scenario
from cosim.system import Limits, resolve_system
from elevator_cosim.cli import main


def test_budget_projects_from_the_measured_steps(monkeypatch):
    clock = [100.0]
    monkeypatch.setattr(time, "perf_counter", lambda: clock[0])
    budget = TimeBudget(limit=5.0, n_steps=1000, opened=99.0)  # 1 s to open and initialize
    clock[0] += 8 * 0.001  # 1 ms per step: 1 + 1 s in all
    budget.check(8, 0.08)
    assert budget.next_check == 16
    clock[0] += 8 * 0.02  # now 10.5 ms per step on average: about 11.4 s projected
    with pytest.raises(TimeLimitExceeded) as err:
        budget.check(16, 0.16)
    assert 10.0 < err.value.projected < 12.0 and "more than the time limit of 5 s" in str(err.value)


def test_budget_waits_for_a_measurable_time_before_judging(monkeypatch):
    clock = [0.0]
    monkeypatch.setattr(time, "perf_counter", lambda: clock[0])
    budget = TimeBudget(limit=100.0, n_steps=10**9, opened=0.0)
    clock[0] += 1e-3  # 8 steps in 1 ms would project 35 h, but 1 ms is noise
    budget.check(8, 0.0)
    clock[0] = 1.0
    with pytest.raises(TimeLimitExceeded):
        budget.check(budget.next_check, 0.0)


def _long(tmp_path, fmu, stop=1e4):
    path = tmp_path / "long.toml"
    path.write_text(f'name = "long"\n[experiment]\nstop = {stop!r}\nstep = 1e-3\n[outputs]\ninterval = 0.01\n'
                    f'[[components]]\nname = "cfd"\nfmu = "{fmu}"\n')
    return path


@pytest.mark.parametrize("kernel", [True, False])
def test_execution_stops_early_keeping_the_rows(tmp_path, cfd_fmu, kernel):
    system = resolve_system(load_scenario(_long(tmp_path, cfd_fmu)), limits=Limits(max_seconds=0.5))
    t0 = time.perf_counter()
    with Execution(system, kernel=kernel) as ex:
        with pytest.raises(TimeLimitExceeded) as err:
            ex.run()
    assert time.perf_counter() - t0 < 5.0  # 1e7 steps would take minutes
    rows = err.value.results
    assert 1 < len(rows) < system.n_points and err.value.projected > 0.5
    assert rows["time"].iloc[-1] <= err.value.time


def test_run_exits_2_with_the_projection_and_writes_the_rows(tmp_path, cfd_fmu, capsys):
    out = tmp_path / "out"
    code = main(["run", str(_long(tmp_path, cfd_fmu)), "-o", str(out), "--no-plot", "--no-progress",
                 "--time-limit", "1"])
    err = capsys.readouterr().err
    assert code == 2 and "would take about" in err and "--time-limit" in err, err
    assert len(pd.read_csv(out / "results.csv")) > 1


def test_a_run_within_its_limit_is_not_stopped(tmp_path, cfd_fmu):
    system = resolve_system(load_scenario(_long(tmp_path, cfd_fmu, stop=2.0)), limits=Limits(max_seconds=60))
    with Execution(system) as ex:
        assert len(ex.run()) == system.n_points


def test_the_stop_pickles_for_a_supervised_run():
    import pickle

    exc = TimeLimitExceeded(12.0, 5.0, 64, 2e-3, 0.128)
    exc.results = "rows"
    back = pickle.loads(pickle.dumps(exc))
    assert type(back) is TimeLimitExceeded and str(back) == str(exc)
    assert (back.projected, back.limit, back.results) == (12.0, 5.0, "rows")
