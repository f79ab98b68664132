"""Execution: failures keep results, observers are passive, resources are freed."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from cosim.errors import CosimError, FMUError
from cosim.execution import Execution, grid_steps
from cosim.observers import CSVObserver, LastValueObserver, TimeSeriesObserver, drop_partial_line
from cosim.scenario import ScenarioError
from cosim.system import resolve_system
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


@pytest.mark.slow
def test_failing_fmu_names_component_function_status_time_and_keeps_rows(fmus, tmp_path):
    csv_path = tmp_path / "out" / "results.csv"
    ex = Execution(resolve_system(failing(), resolver_for(fmus)), observers=[CSVObserver(csv_path)])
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


@pytest.mark.slow
def test_observers_do_not_change_results(fmus, tmp_path):
    sc = scenario(
        [comp("l1", "Lag", a=1.0, b=1.0, x0=1.0), comp("l2", "Lag", a=0.0, b=-1.0)],
        [conn("l2.x", "l1.u"), conn("l1.x", "l2.u")], stop=1.0, step=0.01,
    )
    with Execution(resolve_system(sc, resolver_for(fmus))) as ex:
        plain = ex.run()
    csv_path = tmp_path / "r.csv"
    last = LastValueObserver()
    with Execution(resolve_system(sc, resolver_for(fmus)), observers=[CSVObserver(csv_path, decimation=7), last]) as ex:
        observed = ex.run()
    pd.testing.assert_frame_equal(plain, observed, check_exact=True)
    on_disk = pd.read_csv(csv_path)
    np.testing.assert_array_equal(on_disk.to_numpy(), plain.to_numpy()[::7])  # repr round-trips
    assert last.time == pytest.approx(1.0)
    assert last.as_dict()["l1.x"] == plain["l1.x"].iloc[-1]


@pytest.mark.slow
def test_context_manager_frees_and_removes_temp_dirs(fmus):
    sc = failing()
    ex = Execution(resolve_system(sc, resolver_for(fmus)))
    with ex:
        dirs = [s.unzip_dir for s in ex.slaves.values()]
        assert all(d.is_dir() for d in dirs)
        with pytest.raises(CosimError):
            ex.run()
    assert not any(d.exists() for d in dirs)
    assert ex.slaves == {}


@pytest.mark.slow
def test_run_without_context_manager_cleans_up(fmus):
    sc = scenario([comp("r", "Ramp")], stop=0.3, step=0.1)
    ex = Execution(resolve_system(sc, resolver_for(fmus)))
    df = ex.run()
    assert len(df) == 4 and ex.slaves == {}


@pytest.mark.slow
def test_keyboard_interrupt_keeps_results(fmus, tmp_path):
    sc = scenario([comp("r", "Ramp"), comp("g", "Gain")], [conn("r.y", "g.u")], stop=10.0, step=0.01)
    csv_path = tmp_path / "r.csv"

    def progress(step, total):
        if step >= 300:
            raise KeyboardInterrupt

    ex = Execution(resolve_system(sc, resolver_for(fmus)), observers=[CSVObserver(csv_path)])
    with pytest.raises(KeyboardInterrupt):
        with ex:
            ex.run(progress=progress)
    partial = ex.results()
    assert len(partial) == 301
    np.testing.assert_array_equal(pd.read_csv(csv_path).to_numpy(), partial.to_numpy())


@pytest.mark.slow
def test_progress_reaches_total(fmus):
    calls = []
    sc = scenario([comp("r", "Ramp")], stop=1.0, step=0.001)
    with Execution(resolve_system(sc, resolver_for(fmus))) as ex:
        ex.run(progress=lambda s, n: calls.append((s, n)))
    assert calls[-1] == (1000, 1000) and len(calls) <= 201


@pytest.mark.slow
def test_output_interval_and_non_real_variables(fmus):
    sc = scenario(
        [comp("r", "Ramp", slope=2.0), comp("g", "Gain", k=3.0)], [conn("r.y", "g.u")],
        outputs=["g.y", "r.steps", "g.k", "g.u"], interval=0.25, stop=1.0, step=0.05,
    )
    with Execution(resolve_system(sc, resolver_for(fmus))) as ex:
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
        (dict(connections=[conn("r.y", "g.y")]), "output-to-output"),
        (dict(connections=[conn("g.u", "r.y")]), "input-to-output"),
        (dict(connections=[conn("r.y", "g.u"), conn("r.y", "g.u")]), "driven twice"),
        (dict(parameters={"zz": 1.0}), "has no variable 'zz'"),
        (dict(stop=1.05), "is not an integer"),
    ],
)
def test_wiring_errors(tmp_path, kw, message):
    from fmu_sources.fake import fake_fmus

    fmus = fake_fmus(tmp_path)
    params = kw.pop("parameters", {})
    sc = scenario([comp("r", "Ramp", **params), comp("g", "Gain")], kw.pop("connections", []),
                  stop=kw.pop("stop", 1.0), step=0.1)
    with pytest.raises(ScenarioError, match=message):
        resolve_system(sc, resolver_for(fmus))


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


@pytest.mark.slow
def test_exception_in_do_step_stops_with_fmi2error_and_keeps_rows(fmus):
    sc = failing()
    sc.components[1].parameters["raise_error"] = True
    ex = Execution(resolve_system(sc, resolver_for(fmus)))
    with pytest.raises(FMUError) as info:
        with ex:
            dirs = [s.unzip_dir for s in ex.slaves.values()]
            ex.run()
    assert info.value.status == 3 and info.value.status_name == "fmi2Error"
    assert "deliberate exception" in str(info.value)
    assert len(ex.results()) == 7
    assert not any(d.exists() for d in dirs)


@pytest.mark.slow
def test_parquet_observer_falls_back_to_csv_without_pyarrow(fmus, tmp_path, monkeypatch, caplog):
    import sys

    sc = scenario([comp("r", "Ramp")], outputs=["r.y"], stop=0.5, step=0.1)
    target = tmp_path / "r.parquet"
    # the [test] extra installs pyarrow: hide it (and pandas' other engine) so the fallback runs
    for engine in ("pyarrow", "fastparquet"):
        monkeypatch.setitem(sys.modules, engine, None)
    with pytest.raises(ImportError):
        pd.DataFrame({"x": [1.0]}).to_parquet(tmp_path / "probe.parquet")
    with caplog.at_level("WARNING", logger="cosim.observers"):
        with Execution(resolve_system(sc, resolver_for(fmus)), observers=[CSVObserver(target)]) as ex:
            df = ex.run()
    assert not target.exists()
    written = pd.read_csv(target.with_suffix(".csv"))
    assert list(written.columns) == list(df.columns) and len(written) == len(df) == 6
    np.testing.assert_array_equal(written.to_numpy(), df.to_numpy())
    assert any("pyarrow not installed" in r.getMessage() for r in caplog.records)


@pytest.mark.slow
def test_closing_forgets_python_imports_of_pythonfmu_fmus(fmus):
    import sys

    sc = scenario([comp("r", "Ramp")], stop=0.2, step=0.1)
    ex = Execution(resolve_system(sc, resolver_for(fmus)))
    with ex:
        folder = str(ex.slaves["r"].unzip_dir)
        ex.run()
    assert not [p for p in sys.path if p.startswith(folder)]
    assert not [m for m in list(sys.modules.values()) if (getattr(m, "__file__", None) or "").startswith(folder)]


# ----------------------------------------------------------------------------- fake-slave tier: interrupts, loops


@pytest.fixture(scope="module")
def fake(tmp_path_factory):
    from fmu_sources.helpers import make_backend

    return make_backend("fake", tmp_path_factory)


def _chain(stop=1.0):
    return scenario([comp("r", "Ramp"), comp("g", "Gain", k=2.0)], [conn("r.y", "g.u")], stop=stop, step=0.1)


def test_interrupt_inside_a_step_stops_after_that_step(fake, tmp_path):
    from cosim.execution import Interrupted
    from fmu_sources.fake import fake_factory

    csv_path = tmp_path / "r.csv"
    ex = fake.execution(_chain(), observers=[CSVObserver(csv_path)], factory=fake_factory({"g": 0.5}))
    with pytest.raises(Interrupted) as info:
        ex.run()
    # SIGINT arrived inside g's step from 0.5 to 0.6: that step completes, its row is kept, the run stops
    assert info.value.time == pytest.approx(0.6)
    partial = info.value.results
    np.testing.assert_allclose(partial["time"], 0.1 * np.arange(7))
    np.testing.assert_allclose(partial["g.y"], 2 * partial["time"], rtol=1e-14)
    np.testing.assert_array_equal(pd.read_csv(csv_path).to_numpy(), partial.to_numpy())
    assert isinstance(info.value, KeyboardInterrupt)


def test_interrupt_before_the_first_step(fake, monkeypatch):
    import signal

    from cosim.execution import Interrupted
    from fmu_sources.fake import FakeSlave

    def exit_init(self):
        if self.name == "r":
            signal.raise_signal(signal.SIGINT)

    monkeypatch.setattr(FakeSlave, "exit_initialization_mode", exit_init)
    with pytest.raises(Interrupted) as info:
        fake.run(_chain())
    assert len(info.value.results) == 0


def test_signal_handler_is_restored_after_a_run(fake):
    import signal

    before = signal.getsignal(signal.SIGINT)
    fake.run(_chain(stop=0.2))
    assert signal.getsignal(signal.SIGINT) is before


def gain_loop(k=0.5, **kw):
    """s.y = r.y + g.y, g.y = k s.y: s.y = r.y / (1 - k); a contraction of gain k."""
    return scenario(
        [comp("r", "Ramp", offset=1.0), comp("s", "Sum"), comp("g", "Gain", k=k)],
        [conn("r.y", "s.u1"), conn("s.y", "g.u"), conn("g.y", "s.u2")],
        outputs=["s.y"], stop=0.5, step=0.1, fixed_point=True, **kw,
    )


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_loop_gain_one_half_converges_with_the_defaults(fake, algorithm):
    df = fake.run(gain_loop(algorithm=algorithm))
    np.testing.assert_allclose(df["s.y"].iloc[0], 2.0, rtol=1e-8)
    if algorithm == "gauss-seidel":  # iterated every step
        np.testing.assert_allclose(df["s.y"], 2.0 * (1.0 + df["time"]), rtol=1e-8)


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_fixed_point_reports_the_true_residual(fake, algorithm):
    import re

    with pytest.raises(CosimError) as info:
        fake.run(gain_loop(algorithm=algorithm, max_iterations=4, fixed_point_tolerance=1e-12))
    change = float(re.search(r"relative input change (\S+) >", str(info.value)).group(1))
    # each sweep halves the error of a gain-0.5 loop: after a few sweeps the change is small but not 0
    assert 1e-4 < change < 0.5, str(info.value)


@pytest.mark.parametrize("tail, removed", [(b"", 0), (b"3.25,1.5", 8), (b"3.25," + b"7" * 9000, 9005)],
                         ids=["whole", "cut", "cut-over-pages"])
def test_drop_partial_line_cuts_a_stream_back_to_its_last_whole_line(tmp_path, tail, removed):
    whole = b"time,x\n" + b"".join(b"%d.0,%d\n" % (i, i) for i in range(2000))
    path = tmp_path / "results.csv"
    path.write_bytes(whole + tail)
    assert drop_partial_line(path) == removed
    assert path.read_bytes() == whole
    path.write_bytes(b"time,x")  # killed within the header: nothing whole is left
    assert drop_partial_line(path) == 6 and path.read_bytes() == b""
    assert drop_partial_line(path) == 0
