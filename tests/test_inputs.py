"""Input tables (``[[inputs]]``): FMPy's interpolation, the checks, a run against ``simulate_fmu``."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest
from fmpy.simulation import Input

from cosim.execution import Execution
from cosim.inputs import feed_times, interpolate, read_table
from cosim.scenario import ScenarioError, load_scenario, resolved_scenario_toml, scenario_from_dict
from cosim.system import resolve_system

T = np.array([0.0, 0.3, 0.75, 1.2, 2.5])
V = np.array([0.0, 3.0, 5.5, 2.0, 8.0])


def _fmpy(t, y, time, hold, after_event):
    return Input.interpolate(time, t, y.reshape(1, -1), discrete=hold, after_event=after_event)[0][0]


# ----------------------------------------------------------------------------- interpolation


@pytest.mark.parametrize("hold", [False, True])
@pytest.mark.parametrize("after_event", [False, True])
def test_interpolation_equals_fmpys_bit_for_bit(hold, after_event):
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.01, 0.2, 40))
    y = rng.normal(size=40)
    # grid times, the samples themselves, before the first and after the last
    times = np.concatenate([0.0 + np.arange(200) * 0.037, t, [t[0] - 1.0, t[-1] + 1.0]])
    ours = interpolate(t, y, times, hold, after_event)
    theirs = np.array([_fmpy(t, y, float(x), hold, after_event) for x in times])
    assert np.array_equal(ours, theirs)


def test_interpolation_of_a_duplicate_time_takes_fmpys_event_branch():
    t = np.array([0.0, 1.0, 1.0, 2.0])
    y = np.array([0.0, 1.0, 5.0, 6.0])
    times = np.array([0.5, 1.0, 1.5])
    for after in (False, True):
        theirs = [_fmpy(t, y, float(x), False, after) for x in times]
        assert np.array_equal(interpolate(t, y, times, False, after), theirs)


def test_feed_times_start_end_and_multirate():
    assert np.array_equal(feed_times(0.0, 0.5, 4, 1, "start"), [0.0, 0.5, 1.0, 1.5])
    assert np.array_equal(feed_times(0.0, 0.5, 4, 1, "end"), [0.5, 1.0, 1.5, 2.0])
    # a component stepping every 3 base steps gets its own macro step's start / end (the last one shortened)
    assert np.array_equal(feed_times(0.0, 1.0, 5, 3, "start"), [0, 0, 0, 3, 3])
    assert np.array_equal(feed_times(0.0, 1.0, 5, 3, "end"), [3, 3, 3, 5, 5])


# ----------------------------------------------------------------------------- the table file


def _write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.parametrize("text, words", [
    ("t,a.x\n0,1\n", "first column must be 'time'"),
    ("time\n0\n", "no input column"),
    ("time,a.x\n0,1\n0.5,oops\n", "data row 2"),
    ("time,a.x\n0,1\n1,2\n1,3\n", "strictly increase"),
])
def test_bad_tables_name_the_problem(tmp_path, text, words):
    with pytest.raises(ValueError, match=words):
        read_table(_write(tmp_path / "t.csv", text))


def test_booleans_read_as_numbers(tmp_path):
    t, names, values = read_table(_write(tmp_path / "t.csv", "time, a.on\n0, true\n1, false\n"))
    assert names == ["a.on"] and values[:, 0].tolist() == [1.0, 0.0]


@pytest.mark.parametrize("entry, words", [
    ({"file": ""}, "inputs[0].file"),
    ({"file": "a.csv", "interpolation": "cubic"}, "inputs[0].interpolation"),
    ({"file": "a.csv", "sample": "middle"}, "inputs[0].sample"),
    ({"file": "a.csv", "colums": 1}, "inputs[0].colums: unknown key"),
])
def test_phase_a_checks_the_table_entries(entry, words):
    data = {"name": "s", "experiment": {"stop": 1.0, "step": 0.1},
            "components": [{"name": "a", "fmu": "a.fmu"}], "inputs": [entry]}
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict(data)
    assert words in str(err.value)


# ----------------------------------------------------------------------------- against FMPy, with the C FMU


def _scenario(folder: Path, fmu: Path, table: str, extra: str = "", stop: float = 2.0, step: float = 0.01) -> Path:
    _write(folder / "v.csv", table)
    return _write(folder / "s.toml", f'name = "tab"\n[experiment]\nstop = {stop!r}\nstep = {step!r}\n'
                                     f'[[components]]\nname = "cfd"\nfmu = "{fmu}"\n'
                                     f'[[inputs]]\nfile = "v.csv"\n{extra}'
                                     '[outputs]\nvariables = ["cfd.F_hx", "cfd.v"]\n')


def _table(t=T, v=V) -> str:
    return "time,cfd.v\n" + "".join(f"{float(a)!r},{float(b)!r}\n" for a, b in zip(t, v))


def _simulate_fmu(fmu: Path, t: np.ndarray, v: np.ndarray, stop=2.0, step=0.01):
    from fmpy import simulate_fmu

    signals = np.array(list(zip(t, v)), dtype=[("time", float), ("v", float)])
    return simulate_fmu(str(fmu), stop_time=stop, step_size=step, output_interval=step, input=signals,
                        output=["F_hx"])


def test_run_feeds_what_simulate_fmu_feeds(tmp_path, cfd_fmu):
    system = resolve_system(load_scenario(_scenario(tmp_path, cfd_fmu, _table())))
    reference = _simulate_fmu(cfd_fmu, T, V)
    for kernel in (True, False):
        with Execution(system, kernel=kernel) as ex:
            df = ex.run()
        assert np.array_equal(df["time"].to_numpy(), reference["time"])
        assert np.array_equal(df["cfd.F_hx"].to_numpy(), reference["F_hx"])


def test_end_sample_feeds_the_value_at_the_end_of_the_step(tmp_path, cfd_fmu):
    system = resolve_system(load_scenario(_scenario(tmp_path, cfd_fmu, _table(), 'sample = "end"\n')))
    with Execution(system) as ex:
        df = ex.run()
    # the value at t + h fed at t is FMPy's table shifted one step earlier
    reference = _simulate_fmu(cfd_fmu, T - 0.01, V)
    assert np.allclose(df["cfd.F_hx"].to_numpy()[1:], reference["F_hx"][1:], rtol=1e-12, atol=1e-9)
    assert not np.allclose(df["cfd.F_hx"].to_numpy(), _simulate_fmu(cfd_fmu, T, V)["F_hx"])


def test_hold_table_keeps_the_kernel_and_equals_the_python_loop(tmp_path, cfd_fmu):
    t = np.arange(0.0, 2.01, 0.25)
    v = np.linspace(0.0, 8.0, t.size)
    system = resolve_system(load_scenario(_scenario(tmp_path, cfd_fmu, _table(t, v), 'interpolation = "hold"\n')))
    frames = []
    for kernel in (True, False):
        with Execution(system, kernel=kernel) as ex:
            frames.append(ex.run())
            assert ex.kernel_used is kernel and (ex.kernel_reason is None) is kernel
    assert frames[0].equals(frames[1])
    fed = frames[0]["cfd.v"].to_numpy()
    assert set(np.round(fed, 12)) <= set(np.round(v, 12))  # held samples only, never in between


def test_linear_table_falls_back_with_a_reason(tmp_path, cfd_fmu):
    system = resolve_system(load_scenario(_scenario(tmp_path, cfd_fmu, _table())))
    with Execution(system) as ex:
        ex.run()
    assert not ex.kernel_used and "input tables change" in ex.kernel_reason


def test_relative_table_path_is_the_scenario_folder_and_the_resolved_copy_loads(tmp_path, cfd_fmu, monkeypatch):
    folder = tmp_path / "case"
    folder.mkdir()
    scenario = load_scenario(_scenario(folder, cfd_fmu, _table()))
    monkeypatch.chdir(tmp_path)  # not the scenario's folder
    system = resolve_system(scenario)
    copy = _write(tmp_path / "elsewhere.toml", resolved_scenario_toml(system.scenario))
    again = resolve_system(load_scenario(copy))
    assert np.array_equal(again.inputs.values, system.inputs.values)


@pytest.mark.parametrize("table, extra, words", [
    ("time,cfd.nothing\n0,1\n", "", "has no variable 'nothing'"),
    ("time,cfd.F_hx\n0,1\n", "", "has causality output"),
    ("time,other.v\n0,1\n", "", "names no component"),
    ("time,cfd.v\n0,1\n", '[[events]]\ntime = 0.5\ntarget = "cfd.v"\nset = 2.0\n', "change the table"),
])
def test_phase_b_checks_the_columns(tmp_path, cfd_fmu, table, extra, words):
    path = _scenario(tmp_path, cfd_fmu, table)
    path.write_text(path.read_text() + extra)
    with pytest.raises(ScenarioError) as err:
        resolve_system(load_scenario(path))
    assert words in str(err.value)


def test_a_short_table_warns_that_it_holds_the_last_value(tmp_path, cfd_fmu, caplog):
    with caplog.at_level(logging.WARNING, logger="cosim.inputs"):
        resolve_system(load_scenario(_scenario(tmp_path, cfd_fmu, "time,cfd.v\n0,1\n1,2\n")))
    assert "the last value is held" in caplog.text


def test_a_connected_input_cannot_be_fed_too(tmp_path, cfd_fmu):
    path = _scenario(tmp_path, cfd_fmu, _table())
    text = path.read_text().replace('[[inputs]]', '[[components]]\nname = "cfd2"\nfmu = "%s"\n'
                                    '[connections]\n"cfd2.F_hx" = "cfd.v"\n[[inputs]]' % cfd_fmu)
    path.write_text(text)
    with pytest.raises(ScenarioError, match="also driven by a connection"):
        resolve_system(load_scenario(path))


def test_export_ssp_refuses_input_tables(tmp_path, cfd_fmu):
    from cosim.ssp import export_ssp

    system = resolve_system(load_scenario(_scenario(tmp_path, cfd_fmu, _table())))
    with pytest.raises(ValueError, match="inputs"):
        export_ssp(system.scenario, tmp_path / "s.ssp")


# ----------------------------------------------------------------------------- Integer/Boolean, multi-rate (fakes)


def _fake_system(tmp_path, table: str, algorithm: str = "gauss-seidel", multiple: int = 1):
    import zipfile

    from fmu_sources.fake import FakeModel, model_description

    model = FakeModel(
        (("u", "input", "continuous", "Real", 0.0), ("n", "input", "discrete", "Integer", 0),
         ("b", "input", "discrete", "Boolean", False), ("y", "output", "continuous", "Real", 0.0)),
        {"y": ("u", "n", "b")}, computed={"y": lambda v: v["u"] + 100 * v["n"] + 1000 * float(v["b"])})
    with zipfile.ZipFile(tmp_path / "Mix.fmu", "w") as zf:
        zf.writestr("modelDescription.xml", model_description("Mix", model))
        zf.writestr("binaries/linux64/Mix.so", b"")
    _write(tmp_path / "t.csv", table)
    path = _write(tmp_path / "s.toml", f'name = "mix"\n[experiment]\nstop = 1.0\nstep = 0.25\nalgorithm = "{algorithm}"\n'
                                       f'[[components]]\nname = "m"\nfmu = "Mix.fmu"\nstep_multiple = {multiple}\n'
                                       '[[inputs]]\nfile = "t.csv"\n[outputs]\nvariables = ["m.y"]\n')
    return resolve_system(load_scenario(path)), model


def _run_fake(system, model):
    from fmu_sources.fake import FakeSlave

    factory = lambda component, logging_on: FakeSlave(model, component.name, component.description)  # noqa: E731
    with Execution(system, simulator_factory=factory) as ex:
        return ex.run()


def test_integer_and_boolean_columns_are_held_and_set_with_their_types(tmp_path):
    system, model = _fake_system(tmp_path, "time,m.u,m.n,m.b\n0,0,1,false\n0.5,1,2,true\n1,2,3,false\n")
    assert [c.hold for c in system.inputs.columns] == [False, True, True]
    y = _run_fake(system, model)["m.y"].to_numpy()
    # u linear at t = 0, 0.25, 0.5, 0.75 ; n, b held ; y is read after the step that was fed at its start
    expected = [0 + 100, 0 + 100, 0.5 + 100, 1 + 200 + 1000, 1.5 + 200 + 1000]
    assert np.allclose(y, expected)


def test_a_non_integer_value_for_an_integer_input_is_refused(tmp_path):
    with pytest.raises(ScenarioError, match="non-integer"):
        _fake_system(tmp_path, "time,m.n\n0,1.5\n")


def test_a_slow_component_gets_the_value_at_its_own_step_start(tmp_path):
    system, _ = _fake_system(tmp_path, "time,m.u\n0,0\n1,1\n", multiple=2)
    assert system.inputs.values[:, 0].tolist() == [0.0, 0.0, 0.5, 0.5]


def test_tables_too_large_for_memory_are_refused_before_sampling(tmp_path, cfd_fmu):
    from cosim.system import Limits

    scenario = load_scenario(_scenario(tmp_path, cfd_fmu, _table(), stop=1e6, step=1e-3))
    with pytest.raises(ScenarioError, match="input tables sampled on the grid"):
        resolve_system(scenario, limits=Limits(max_memory_bytes=10**9))


def test_run_records_the_tables_in_the_manifest(tmp_path, cfd_fmu, capsys):
    import hashlib
    import json

    from elevator_cosim.cli import main

    path = _scenario(tmp_path, cfd_fmu, _table())
    assert main(["run", str(path), "-o", str(tmp_path / "out"), "--no-plot", "--no-progress"]) == 0
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    digest = hashlib.sha256((tmp_path / "v.csv").read_bytes()).hexdigest()
    assert manifest["inputs"] == [{"file": str((tmp_path / "v.csv").resolve()), "sha256": digest}]
    assert "input tables change" in manifest["master_loop"]["reason"]
