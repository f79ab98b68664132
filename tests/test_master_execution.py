"""Execution: failures keep results, observers are passive, resources are freed."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from cosim.errors import CosimError, FMUError
from cosim.execution import Execution, grid_steps
from cosim.observers import CSVObserver, LastValueObserver, TimeSeriesObserver
from fmu_sources.helpers import comp, conn, get_fmus, resolver_for, scenario


@pytest.fixture(scope="session")
def fmus(tmp_path_factory):
    return get_fmus(tmp_path_factory.mktemp("master_fmus"))


def failing(**kw):
    return scenario(
        [comp("r", "Ramp"), comp("f", "FailAfter", t_fail=0.5), comp("g", "Gain", k=2.0)],
        [conn("r.y", "f.u"), conn("f.y", "g.u")],
        stop=1.0, step=0.1, **kw,
    )


def test_failing_fmu_names_component_function_status_time_and_keeps_rows(fmus, tmp_path):
    csv_path = tmp_path / "out" / "results.csv"
    ex = Execution(failing(), resolver_for(fmus), observers=[CSVObserver(csv_path)])
    with pytest.raises(FMUError) as info:
        with ex:
            ex.run()
    err = info.value
    assert (err.instance, err.function, err.status) == ("f", "doStep", 2)
    assert err.time == pytest.approx(0.6)
    assert str(err).startswith("f.doStep at t=0.6 s returned fmi2Discard: deliberate failure")
    # rows t = 0 .. 0.5 plus the completed point before the failing step (0.6 is where it failed)
    partial = ex.results()
    assert list(partial["time"].round(12)) == [round(0.1 * m, 12) for m in range(7)]
    pd.testing.assert_frame_equal(err.results, partial)
    on_disk = pd.read_csv(csv_path)
    assert list(on_disk.columns) == ["time", "r.y", "r.steps", "f.y", "g.y"]
    np.testing.assert_array_equal(on_disk.to_numpy(), partial.to_numpy())


def test_observers_do_not_change_results(fmus, tmp_path):
    sc = scenario(
        [comp("l1", "Lag", a=1.0, b=1.0, x0=1.0), comp("l2", "Lag", a=0.0, b=-1.0)],
        [conn("l2.x", "l1.u"), conn("l1.x", "l2.u")], stop=1.0, step=0.01,
    )
    with Execution(sc, resolver_for(fmus)) as ex:
        plain = ex.run()
    csv_path = tmp_path / "r.csv"
    last = LastValueObserver()
    with Execution(sc, resolver_for(fmus), observers=[CSVObserver(csv_path, decimation=7), last]) as ex:
        observed = ex.run()
    pd.testing.assert_frame_equal(plain, observed, check_exact=True)
    on_disk = pd.read_csv(csv_path)
    np.testing.assert_array_equal(on_disk.to_numpy(), plain.to_numpy()[::7])  # repr round-trips
    assert last.time == pytest.approx(1.0)
    assert last.as_dict()["l1.x"] == plain["l1.x"].iloc[-1]


def test_context_manager_frees_and_removes_temp_dirs(fmus):
    sc = failing()
    ex = Execution(sc, resolver_for(fmus))
    with ex:
        dirs = [s.unzip_dir for s in ex.slaves.values()]
        assert all(d.is_dir() for d in dirs)
        with pytest.raises(CosimError):
            ex.run()
    assert not any(d.exists() for d in dirs)
    assert ex.slaves == {}


def test_run_without_context_manager_cleans_up(fmus):
    sc = scenario([comp("r", "Ramp")], stop=0.3, step=0.1)
    ex = Execution(sc, resolver_for(fmus))
    df = ex.run()
    assert len(df) == 4 and ex.slaves == {}


def test_keyboard_interrupt_keeps_results(fmus, tmp_path):
    sc = scenario([comp("r", "Ramp"), comp("g", "Gain")], [conn("r.y", "g.u")], stop=10.0, step=0.01)
    csv_path = tmp_path / "r.csv"

    def progress(step, total):
        if step >= 300:
            raise KeyboardInterrupt

    ex = Execution(sc, resolver_for(fmus), observers=[CSVObserver(csv_path)])
    with pytest.raises(KeyboardInterrupt):
        with ex:
            ex.run(progress=progress)
    partial = ex.results()
    assert len(partial) == 301
    np.testing.assert_array_equal(pd.read_csv(csv_path).to_numpy(), partial.to_numpy())


def test_progress_reaches_total(fmus):
    calls = []
    sc = scenario([comp("r", "Ramp")], stop=1.0, step=0.001)
    with Execution(sc, resolver_for(fmus)) as ex:
        ex.run(progress=lambda s, n: calls.append((s, n)))
    assert calls[-1] == (1000, 1000) and len(calls) <= 201


def test_output_interval_and_non_real_variables(fmus):
    sc = scenario(
        [comp("r", "Ramp", slope=2.0), comp("g", "Gain", k=3.0)], [conn("r.y", "g.u")],
        outputs=["g.y", "r.steps", "g.k", "g.u"], interval=0.25, stop=1.0, step=0.05,
    )
    with Execution(sc, resolver_for(fmus)) as ex:
        df = ex.run()
    assert list(df.columns) == ["time", "g.y", "r.steps", "g.k", "g.u"]
    np.testing.assert_allclose(df["time"], [0, 0.25, 0.5, 0.75, 1.0])
    np.testing.assert_allclose(df["r.steps"], [0, 5, 10, 15, 20])
    np.testing.assert_allclose(df["g.k"], 3.0)
    np.testing.assert_allclose(df["g.y"], 6.0 * df["time"], rtol=1e-14)
    np.testing.assert_allclose(df["g.u"], 2.0 * df["time"], rtol=1e-14)


@pytest.mark.parametrize(
    "kw, message",
    [
        (dict(connections=[conn("r.y", "g.nope")]), "has no variable 'nope'"),
        (dict(connections=[conn("r.y", "g.y")]), "not an input"),
        (dict(connections=[conn("g.u", "r.y")]), "not an output"),
        (dict(connections=[conn("r.y", "g.u"), conn("r.y", "g.u")]), "driven twice"),
        (dict(parameters={"zz": 1.0}), "has no variable 'zz'"),
        (dict(stop=1.05), "not an integer multiple"),
    ],
)
def test_wiring_errors(fmus, kw, message):
    params = kw.pop("parameters", {})
    sc = scenario([comp("r", "Ramp", **params), comp("g", "Gain")], kw.pop("connections", []),
                  stop=kw.pop("stop", 1.0), step=0.1)
    with pytest.raises(ValueError, match=message):
        Execution(sc, resolver_for(fmus))


def test_grid_steps():
    assert grid_steps(0.0, 22.0, 1e-3) == 22000
    with pytest.raises(ValueError):
        grid_steps(1.0, 0.0, 0.1)


def test_csv_flushes_while_running(tmp_path):
    obs = CSVObserver(tmp_path / "x.csv", flush_every=2)
    obs.start(["a.b"], 10)
    for n in range(4):
        obs.record(n, 0.1 * n, np.array([float(n)]))
    assert len(pd.read_csv(tmp_path / "x.csv")) == 4
    obs.finish()


def test_time_series_observer_partial():
    obs = TimeSeriesObserver()
    obs.start(["a.x", "b.y"], 5)
    obs.record(0, 0.0, np.array([1.0, 2.0]))
    obs.record(1, 0.5, np.array([3.0, 4.0]))
    df = obs.to_dataframe()
    assert list(df.columns) == ["time", "a.x", "b.y"] and df.shape == (2, 3)


def test_exception_in_do_step_stops_with_fmi2error_and_keeps_rows(fmus):
    sc = failing()
    sc.components[1].parameters["raise_error"] = True
    ex = Execution(sc, resolver_for(fmus))
    with pytest.raises(FMUError) as info:
        with ex:
            dirs = [s.unzip_dir for s in ex.slaves.values()]
            ex.run()
    assert info.value.status == 3 and info.value.status_name == "fmi2Error"
    assert "deliberate exception" in str(info.value)
    assert len(ex.results()) == 7
    assert not any(d.exists() for d in dirs)


def test_parquet_observer_falls_back_to_csv_without_pyarrow(fmus, tmp_path):
    sc = scenario([comp("r", "Ramp")], outputs=["r.y"], stop=0.5, step=0.1)
    target = tmp_path / "r.parquet"
    with Execution(sc, resolver_for(fmus), observers=[CSVObserver(target)]) as ex:
        df = ex.run()
    try:
        import pyarrow  # noqa: F401

        written = pd.read_parquet(target)
    except ImportError:
        written = pd.read_csv(target.with_suffix(".csv"))
    np.testing.assert_array_equal(written.to_numpy(), df.to_numpy())


def test_closing_forgets_python_imports_of_pythonfmu_fmus(fmus):
    import sys

    sc = scenario([comp("r", "Ramp")], stop=0.2, step=0.1)
    ex = Execution(sc, resolver_for(fmus))
    with ex:
        folder = str(ex.slaves["r"].unzip_dir)
        ex.run()
    assert not [p for p in sys.path if p.startswith(folder)]
    assert not [m for m in list(sys.modules.values()) if (getattr(m, "__file__", None) or "").startswith(folder)]
