"""Model exchange FMUs in the master (cosim.me, cosim.me_system; issue 24).

Fast tier: the scenario keys, the interface choice, ME groups and their evaluation order,
on descriptions built in code. Slow tier (builds the C test FMUs of tests/c_fmu/):
MEBall (state events) and MEStair (time events, ends itself) against closed forms and
``fmpy.simulate_fmu(fmi_type="ModelExchange")``; two coupled MEOscillators and a quarter car
against the closed-form solution of the linear system, as one ME group (strong coupling)
and co-simulated; a solver failure; the refusals. With ``REFERENCE_FMUS`` naming a folder of
Reference FMUs built for FMI 2.0 (and ``REFERENCE_FMUS3`` for 3.0), BouncingBall, Stair,
VanDerPol and Dahlquist against ``simulate_fmu`` too.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import expm

from cosim.description import FMUDescription, MEInfo, VariableInfo
from cosim.errors import FMUError
from cosim.me_system import _elf_exports, choose_interface, me_groups
from cosim.scenario import ScenarioError, scenario_from_dict
from cosim.spec import ComponentSpec, VariableRef
from cosim.system import ResolvedConnection

# ----------------------------------------------------------------------------- fast tier


def _scenario(components: list[dict], **extra) -> dict:
    return {"name": "me", "experiment": {"stop": 1.0, "step": 0.1}, "components": components, **extra}


@pytest.mark.parametrize("key, value, words", [
    ("interface", "me", "must be \"co-simulation\" or \"model-exchange\""),
    ("solver", "lsoda", "must be one of 'cvode-bdf'"),
    ("max_step", 0.0, "must be a number > 0"),
    ("substeps", 0, "must be an integer >= 1"),
])
def test_bad_me_keys_are_refused_naming_the_key(key, value, words):
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict(_scenario([{"name": "a", "fmu": "a.fmu", key: value}]))
    assert f"components.a.{key}" in str(err.value) and words in str(err.value)


def test_me_keys_round_trip_through_the_scenario_dict():
    from cosim.scenario import scenario_to_dict

    data = _scenario([{"name": "a", "fmu": "a.fmu", "interface": "model-exchange", "solver": "rk4",
                       "max_step": 0.01, "substeps": 4}])
    again = scenario_to_dict(scenario_from_dict(data))["components"][0]
    assert (again["interface"], again["solver"], again["max_step"], again["substeps"]) == \
        ("model-exchange", "rk4", 0.01, 4)


def _var(name: str, ref: int, causality: str, deps: tuple[str, ...] | None = None) -> VariableInfo:
    return VariableInfo(name, ref, "Real", causality, "continuous", dependencies=deps)


def _model(name: str, interfaces=("model-exchange",), feedthrough: bool = False) -> FMUDescription:
    variables = {"u": _var("u", 0, "input"), "y": _var("y", 1, "output", ("u",) if feedthrough else ())}
    me = MEInfo(name, 1, 0, False, False) if "model-exchange" in interfaces else None
    return FMUDescription(Path(f"{name}.fmu"), "2.0", name, "{g}", name, False, True, variables,
                          interfaces=tuple(interfaces), me=me,
                          interface="co-simulation" if "co-simulation" in interfaces else "model-exchange")


def _conn(a: str, b: str) -> ResolvedConnection:
    return ResolvedConnection(VariableRef(a, "y"), VariableRef(b, "u"))


def test_interface_defaults_to_co_simulation_and_me_options_on_it_are_refused():
    both = _model("both", ("co-simulation", "model-exchange"))
    model, problem = choose_interface(ComponentSpec("a", "both.fmu"), both)
    assert problem is None and model.interface == "co-simulation"
    _, problem = choose_interface(ComponentSpec("a", "both.fmu", solver="rk4"), both)
    assert "solver applies to model exchange only" in problem
    model, problem = choose_interface(ComponentSpec("a", "both.fmu", interface="model-exchange"), both)
    assert problem is None and model.interface == "model-exchange"
    _, problem = choose_interface(ComponentSpec("a", "cs.fmu", interface="model-exchange"),
                                  _model("cs", ("co-simulation",)))
    assert "has only co-simulation" in problem
    _, problem = choose_interface(ComponentSpec("a", "me.fmu", process="separate"), _model("me"))
    assert "process = \"separate\"" in problem


def test_me_components_connected_by_real_connections_form_one_group_in_feedthrough_order():
    models = {"a": _model("a", feedthrough=True), "b": _model("b"), "c": _model("c"), "cs": _model("cs", ("co-simulation",))}
    conns = [_conn("b", "a"), _conn("a", "c"), _conn("c", "cs")]
    groups, loops = me_groups(["a", "b", "c"], conns, models, ["c", "b", "a", "cs"])
    assert loops == [] and len(groups) == 1
    group = groups[0]
    # a's output depends on its input u (direct feedthrough): a's inputs are set before c reads a.y
    assert group.members.index("a") < group.members.index("c")
    assert set(group.connections) == {conns[0], conns[1]}  # c -> cs goes through the algorithm


def test_a_feedthrough_cycle_inside_a_group_is_reported_and_separate_components_stay_apart():
    models = {"a": _model("a", feedthrough=True), "b": _model("b", feedthrough=True), "d": _model("d")}
    groups, loops = me_groups(["a", "b", "d"], [_conn("a", "b"), _conn("b", "a")], models, ["a", "b", "d"])
    assert loops == ["a, b"] and groups[0].iterate and groups[1].members == ("d",)


def test_the_elf_reader_sees_the_exports_of_a_shared_library():
    from fmpy.sundials import libraries

    data = Path(libraries.sundials_cvode._name).read_bytes()
    exported = _elf_exports(data)
    assert exported is not None and "CVodeCreate" in exported and "fmi2DoStep" not in exported


# ----------------------------------------------------------------------------- slow tier


@pytest.fixture(scope="module")
def me_fmus(c_fmu_builder, tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("me_fmus")
    return {m: c_fmu_builder.build_c_fmu(folder, model=m) for m in ("MEBall", "MEStair", "MEOscillator", "Me3Ball")}


def _run(data: dict, **kwargs):
    from cosim.execution import Execution
    from cosim.system import resolve_system

    system = resolve_system(scenario_from_dict(data))
    with Execution(system, **kwargs) as ex:
        frame = ex.run()
        return frame, ex


def _ball(fmu: Path, stop: float = 3.0, step: float = 0.01, **component) -> dict:
    return {"name": "ball", "experiment": {"stop": stop, "step": step},
            "components": [{"name": "ball", "fmu": str(fmu), **component}],
            "outputs": {"variables": ["ball.h", "ball.v", "ball.der(v)"]}}


def _bounces(h0: float = 1.0, g: float = 9.81, e: float = 0.7, n: int = 4) -> np.ndarray:
    v, t, times = np.sqrt(2 * g * h0), np.sqrt(2 * h0 / g), []
    for _ in range(n):
        times.append(t)
        v *= e
        t += 2 * v / g
    return np.array(times)


@pytest.mark.parametrize("model", ["MEBall", "Me3Ball"], ids=["fmi2", "fmi3"])
def test_an_me_only_fmu_runs_as_model_exchange_with_state_events_at_the_closed_form_times(me_fmus, model):
    frame, ex = _run(_ball(me_fmus[model]))
    assert not ex.kernel_used and "model exchange" in ex.kernel_reason
    t, v = frame["time"].to_numpy(), frame["ball.v"].to_numpy()
    # between two rows a bounce turns v from falling to rising; the row after it holds the
    # closed-form state: v = e * v_impact - g * (t - t_bounce)
    bounce = _bounces()
    for k, tb in enumerate(bounce[:3]):
        row = np.searchsorted(t, tb)
        v_after = 0.7 ** (k + 1) * np.sqrt(2 * 9.81) - 9.81 * (t[row] - tb)
        assert v[row] == pytest.approx(v_after, abs=1e-4)
        assert v[row - 1] < 0 < v[row]
    assert frame["ball.h"].min() > -1e-6


@pytest.mark.parametrize("model", ["MEBall", "Me3Ball"], ids=["fmi2", "fmi3"])
def test_me_results_equal_fmpy_simulate_fmu_model_exchange(me_fmus, model):
    import fmpy

    frame, _ = _run(_ball(me_fmus[model], tolerance=1e-7))
    ref = fmpy.simulate_fmu(str(me_fmus[model]), fmi_type="ModelExchange", stop_time=3.0, output_interval=0.01,
                            relative_tolerance=1e-7, record_events=False)
    assert len(frame) == len(ref)
    np.testing.assert_allclose(frame["time"], ref["time"], rtol=0, atol=1e-12)
    for name in ("h", "v"):
        np.testing.assert_allclose(frame[f"ball.{name}"], ref[name], rtol=1e-9, atol=1e-9)


def test_a_stair_with_time_events_ends_the_run_itself_normally(me_fmus):
    data = {"name": "stair", "experiment": {"stop": 12.0, "step": 0.25},
            "components": [{"name": "s", "fmu": str(me_fmus["MEStair"])}]}
    frame, ex = _run(data)
    assert ex.terminated_early and frame["time"].iloc[-1] == pytest.approx(9.0)
    t = frame["time"].to_numpy()[:-1]
    np.testing.assert_array_equal(frame["s.counter"].to_numpy()[:-1], 1 + np.floor(t + 1e-9))


@pytest.mark.parametrize("solver, substeps, limit", [("rk4", 10, 1e-7), ("euler", 100, 5e-2)])
def test_fixed_step_solvers_converge_to_the_closed_form(me_fmus, solver, substeps, limit):
    data = {"name": "osc", "experiment": {"stop": 5.0, "step": 0.1},
            "components": [{"name": "o", "fmu": str(me_fmus["MEOscillator"]), "interface": "model-exchange",
                            "solver": solver, "substeps": substeps, "parameters": {"x0": 1.0}}]}
    frame, _ = _run(data)
    error = np.max(np.abs(frame["o.x"] - np.cos(frame["time"])))
    assert error < limit
    coarse, _ = _run({**data, "components": [{**data["components"][0], "substeps": 1}]})
    assert np.max(np.abs(coarse["o.x"] - np.cos(coarse["time"]))) > 5 * error  # the substeps matter


OSCILLATORS = ({"k0": 1.0, "kc": 0.5, "x0": 1.0}, {"k0": 1.0, "kc": 0.5}, 5.0)
QUARTER_CAR = ({"m": 250.0, "k0": 0.0, "kc": 16000.0, "cc": 1000.0, "x0": 0.05},   # body on the suspension
               {"m": 40.0, "k0": 1.6e6, "kc": 16000.0, "cc": 1000.0}, 1.0)         # the wheel on a stiff tyre


def _pair(fmu: Path, a: dict, b: dict, stop: float, step: float, interfaces=("model-exchange",) * 2) -> dict:
    comps = [{"name": n, "fmu": str(fmu), "interface": i, "parameters": p,
              **({"tolerance": 1e-8} if i == "model-exchange" else {})}
             for n, p, i in (("a", a, interfaces[0]), ("b", b, interfaces[1]))]
    return {"name": "pair", "experiment": {"stop": stop, "step": step, "algorithm": "jacobi"}, "components": comps,
            "connections": {"a.x": "b.ux", "a.v": "b.uv", "b.x": "a.ux", "b.v": "a.uv"},
            "outputs": {"variables": ["a.x", "a.v", "b.x", "b.v"]}}


def _closed_form(a: dict, b: dict, t: np.ndarray) -> np.ndarray:
    """The linear system's solution ``expm(A t) x0``, shape ``(len(t), 4)``: a.x, a.v, b.x, b.v."""
    def row(p):
        return p.get("m", 1.0), p.get("k0", 1.0), p.get("c0", 0.0), p.get("kc", 0.0), p.get("cc", 0.0)

    ma, ka, ca, kca, cca = row(a)
    mb, kb, cb, kcb, ccb = row(b)
    matrix = np.array([[0, 1, 0, 0], [(-ka - kca) / ma, (-ca - cca) / ma, kca / ma, cca / ma],
                       [0, 0, 0, 1], [kcb / mb, ccb / mb, (-kb - kcb) / mb, (-cb - ccb) / mb]])
    x0 = np.array([a.get("x0", 0.0), a.get("v0", 0.0), b.get("x0", 0.0), b.get("v0", 0.0)])
    step = expm(matrix * (t[1] - t[0]))  # t is a uniform grid from 0: x(t_{n+1}) = expm(A dt) x(t_n)
    out = np.empty((len(t), 4))
    out[0] = x0
    for n in range(1, len(t)):
        out[n] = step @ out[n - 1]
    return out


def _error(frame, a: dict, b: dict) -> float:
    return float(np.max(np.abs(frame[["a.x", "a.v", "b.x", "b.v"]].to_numpy()
                               - _closed_form(a, b, frame["time"].to_numpy()))))


@pytest.mark.parametrize("case", [OSCILLATORS, QUARTER_CAR], ids=["oscillators", "quarter_car"])
def test_coupled_me_fmus_in_one_solver_do_not_depend_on_the_communication_step(me_fmus, case):
    a, b, stop = case
    fmu = me_fmus["MEOscillator"]
    steps = (0.1, 0.02) if stop > 1 else (0.02, 0.004)
    me = [_error(_run(_pair(fmu, a, b, stop, step))[0], a, b) for step in steps]
    cs = [_error(_run(_pair(fmu, a, b, stop, step, ("co-simulation",) * 2))[0], a, b) for step in steps]
    assert max(me) < 2e-5 and me[0] < 3 * me[1] + 1e-6     # the solver's error only
    assert cs[0] > 3 * cs[1] and cs[1] > 10 * max(me)      # co-simulation: the coupling's, O(step)


def test_an_me_group_and_a_co_simulation_fmu_exchange_at_communication_points(me_fmus):
    a, b, stop = OSCILLATORS
    fmu = me_fmus["MEOscillator"]
    mixed = _error(_run(_pair(fmu, a, b, stop, 0.02, ("model-exchange", "co-simulation")))[0], a, b)
    both_cs = _error(_run(_pair(fmu, a, b, stop, 0.02, ("co-simulation",) * 2))[0], a, b)
    assert 1e-5 < mixed < 2 * both_cs  # a loose coupling again, as good as co-simulation


def test_a_solver_failure_names_component_time_and_cvode_message_and_keeps_rows(me_fmus):
    from cosim.execution import Execution
    from cosim.system import resolve_system

    data = {"name": "fail", "experiment": {"stop": 1.0, "step": 0.1},
            "components": [{"name": "osc", "fmu": str(me_fmus["MEOscillator"]), "interface": "model-exchange",
                            "max_step": 1e-5, "parameters": {"x0": 1.0}}]}
    with Execution(resolve_system(scenario_from_dict(data))) as ex:
        with pytest.raises(FMUError) as err:
            ex.run()
    assert err.value.instance == "osc" and err.value.function == "CVode"
    assert "CV_TOO_MUCH_WORK" in str(err.value) and 0 < err.value.time < 0.1
    assert len(err.value.results) == 1  # the row at t = 0


def test_the_cli_exits_1_on_a_solver_failure_and_2_on_me_options_for_co_simulation(me_fmus, tmp_path, capsys):
    from elevator_cosim.cli import main

    path = tmp_path / "fail.toml"
    path.write_text(f'name = "fail"\n[experiment]\nstop = 1.0\nstep = 0.1\n[[components]]\nname = "osc"\n'
                    f'fmu = "{me_fmus["MEOscillator"]}"\ninterface = "model-exchange"\nmax_step = 1e-5\n')
    assert main(["run", str(path), "-o", str(tmp_path / "out"), "--no-progress", "--no-plot"]) == 1
    err = capsys.readouterr().err
    assert "osc.CVode at t=" in err and "mxstep steps taken" in err and "Traceback" not in err
    assert (tmp_path / "out" / "results.csv").read_text().count("\n") == 2  # header and t = 0
    path.write_text(path.read_text().replace('interface = "model-exchange"', 'solver = "rk4"'))
    assert main(["validate", str(path)]) == 2
    assert "components.osc: solver, max_step apply to model exchange only" in capsys.readouterr().err


def test_events_tables_pool_and_recording_work_for_me(me_fmus, tmp_path):
    from cosim.pool import SlavePool

    table = tmp_path / "u.csv"
    table.write_text("time,o.ux\n0.0,0.0\n1.0,1.0\n")
    data = {"name": "osc", "experiment": {"stop": 2.0, "step": 0.1},
            "components": [{"name": "o", "fmu": str(me_fmus["MEOscillator"]), "interface": "model-exchange",
                            "parameters": {"kc": 1.0}, "tolerance": 1e-8}],
            "inputs": [{"file": str(table), "interpolation": "hold"}],
            "outputs": {"variables": ["o.x", "o.der(v)", "o.ux"]}}
    pool = SlavePool()
    try:
        first, _ = _run(data, simulator_factory=pool)
        again, _ = _run(data, simulator_factory=pool)
        assert pool.stats["reused"] == 1
    finally:
        pool.close()
    np.testing.assert_array_equal(first.to_numpy(), again.to_numpy())
    # x'' = -2 x + ux with ux = 1 from t = 1: x = (1 - cos(sqrt(2) (t - 1))) / 2 there
    t = first["time"].to_numpy()
    late = t >= 1.0
    np.testing.assert_allclose(first["o.x"][late], (1 - np.cos(np.sqrt(2) * (t[late] - 1))) / 2, atol=1e-5)
    np.testing.assert_allclose(first["o.der(v)"], -2 * first["o.x"] + first["o.ux"], atol=1e-12)


def test_an_event_on_a_connection_inside_a_group_is_refused(me_fmus):
    from cosim.system import resolve_system

    a, b, stop = OSCILLATORS
    data = _pair(me_fmus["MEOscillator"], a, b, stop, 0.1)
    data["events"] = [{"time": 1.0, "target": "b.ux", "set": 0.0}]
    with pytest.raises(ScenarioError, match="connected inside a model exchange group"):
        resolve_system(scenario_from_dict(data))


REFERENCE = [(v, m) for v, env in ((2, "REFERENCE_FMUS"), (3, "REFERENCE_FMUS3")) if os.environ.get(env)
             for m in ("BouncingBall", "Stair", "VanDerPol", "Dahlquist")]


@pytest.mark.slow
@pytest.mark.skipif(not REFERENCE, reason="set REFERENCE_FMUS (FMI 2.0) / REFERENCE_FMUS3 (FMI 3.0) to folders of "
                                          "built Reference FMUs")
@pytest.mark.parametrize("version, model", REFERENCE)
def test_reference_fmus_as_model_exchange_equal_simulate_fmu(version, model):
    import fmpy

    fmu = Path(os.environ["REFERENCE_FMUS" if version == 2 else "REFERENCE_FMUS3"]) / f"{model}.fmu"
    stop = float(fmpy.read_model_description(str(fmu)).defaultExperiment.stopTime)
    frame, _ = _run({"name": "ref", "experiment": {"stop": stop, "step": 0.01},
                     "components": [{"name": "c", "fmu": str(fmu), "interface": "model-exchange"}]})
    ref = fmpy.simulate_fmu(str(fmu), fmi_type="ModelExchange", stop_time=stop, output_interval=0.01,
                            record_events=False)
    n = min(len(frame), len(ref))  # Stair ends itself at 9 s: FMPy keeps no row there, we keep the step's
    assert n >= len(ref)
    for name in ref.dtype.names[1:]:
        np.testing.assert_allclose(frame[f"c.{name}"][:n], ref[name][:n], rtol=1e-9, atol=1e-9, err_msg=name)


def test_ssp_export_writes_model_exchange_and_the_import_runs_it_again(me_fmus, tmp_path):
    import xml.etree.ElementTree as ET
    import zipfile

    from cosim.ssp import NS, export_ssp, import_ssp

    a, b, stop = OSCILLATORS
    data = _pair(me_fmus["MEOscillator"], a, b, stop, 0.1)
    data["components"][1]["solver"] = "cvode-adams"
    ssp = export_ssp(scenario_from_dict(data), tmp_path / "pair.ssp")
    with zipfile.ZipFile(ssp) as archive:
        root = ET.fromstring(archive.read("SystemStructure.ssd"))
    assert {c.get("implementation") for c in root.iterfind(".//ssd:Component", NS)} == {"ModelExchange"}
    back = import_ssp(ssp, extract_dir=tmp_path / "x")
    assert [(c.interface, c.solver) for c in back.components] == [("model-exchange", None),
                                                                   ("model-exchange", "cvode-adams")]
    from cosim.scenario import scenario_to_dict

    again, _ = _run(scenario_to_dict(back))
    first, _ = _run(data)
    np.testing.assert_allclose(again[["a.x", "b.x"]], first[["a.x", "b.x"]], rtol=0, atol=1e-12)


def test_a_scenario_event_on_an_me_parameter_restarts_the_integrator(me_fmus):
    data = _ball(me_fmus["MEBall"], tolerance=1e-8)
    data["events"] = [{"time": 0.2, "target": "ball.e", "set": 0.5}]
    frame, _ = _run(data)
    t, v = frame["time"].to_numpy(), frame["ball.v"].to_numpy()
    row = np.searchsorted(t, _bounces()[0])
    # the first bounce (after the event) restitutes with e = 0.5
    assert v[row] == pytest.approx(0.5 * np.sqrt(2 * 9.81) - 9.81 * (t[row] - _bounces()[0]), abs=1e-4)


def _chain(fmu: Path, connections: dict, **experiment) -> dict:
    comps = [{"name": n, "fmu": str(fmu), "interface": "model-exchange", "parameters": p}
             for n, p in (("c", {"kc": 0.5}), ("a", {"x0": 1.0}), ("b", {"kc": 0.4, "x0": -0.5}))]
    return {"name": "chain", "experiment": {"stop": 1.0, "step": 0.1, **experiment}, "components": comps,
            "connections": connections, "outputs": {"variables": ["a.x", "b.x", "b.f", "b.ux", "c.ux", "a.ux"]}}


def test_feedthrough_inside_a_group_is_evaluated_in_dependency_order(me_fmus):
    # c is first in the file, but reads b.f, which depends on b.ux (fed by a): b must be evaluated first
    frame, _ = _run(_chain(me_fmus["MEOscillator"], {"a.x": "b.ux", "b.f": "c.ux"}))
    np.testing.assert_array_equal(frame["c.ux"], frame["b.f"])
    np.testing.assert_allclose(frame["b.f"], 0.4 * (frame["a.x"] - frame["b.x"]), rtol=1e-12, atol=1e-15)


def test_an_algebraic_loop_inside_a_group_is_refused_then_iterated_with_fixed_point(me_fmus):
    from cosim.system import resolve_system

    loop = {"a.f": "b.ux", "b.f": "a.ux"}
    data = _chain(me_fmus["MEOscillator"], loop)
    data["components"][1]["parameters"]["kc"] = 0.5
    with pytest.raises(ScenarioError, match="algebraic loop"):
        resolve_system(scenario_from_dict(data))
    data["experiment"].update(fixed_point=True, fixed_point_tolerance=1e-12)
    frame, _ = _run(data)
    # a.ux = 0.4 (b.ux - b.x), b.ux = 0.5 (a.ux - a.x): the loop's solution from the states
    xa, xb = frame["a.x"], frame["b.x"]
    np.testing.assert_allclose(frame["a.ux"], (-0.4 * 0.5 * xa - 0.4 * xb) / (1 - 0.2), rtol=1e-9, atol=1e-11)


def test_a_crash_inside_the_right_hand_side_names_the_me_call(me_fmus, tmp_path, capsys):
    from elevator_cosim.cli import main

    path = tmp_path / "crash.toml"
    path.write_text(f'name = "crash"\n[experiment]\nstop = 1.0\nstep = 0.1\n[[components]]\nname = "osc"\n'
                    f'fmu = "{me_fmus["MEOscillator"]}"\ninterface = "model-exchange"\n'
                    '[components.parameters]\nx0 = 1.0\ncrash_at = 0.35\n')
    assert main(["run", str(path), "-o", str(tmp_path / "out"), "--no-progress", "--no-plot"]) == 1
    err = capsys.readouterr().err
    assert "component osc crashed (SIGSEGV) in fmi2GetDerivatives at t = 0.3" in err and "Traceback" not in err
    assert (tmp_path / "out" / "results.csv").read_text().count("\n") == 5  # header, t = 0 ... 0.3


def test_fmi3_event_indicators_are_variables_and_recorded_by_name(me_fmus):
    from cosim.description import describe

    description = describe(me_fmus["Me3Ball"])
    assert description.interface == "model-exchange" and description.me.event_indicators == ("h",)
    assert description.me.states == ("h", "v") and description.me.derivatives == ("der(h)", "der(v)")


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_a_multi_rate_me_group_steps_at_its_own_communication_points(me_fmus, algorithm):
    a, b, stop = OSCILLATORS
    fmu = me_fmus["MEOscillator"]
    data = _pair(fmu, a, b, stop, 0.05)
    data["experiment"].update(algorithm=algorithm, extrapolation="linear")
    for comp in data["components"]:
        comp["step_multiple"] = 2
    data["components"].append({"name": "c", "fmu": str(fmu), "interface": "co-simulation"})  # at the base step
    data["connections"]["a.x"] = ["b.ux", "c.ux"]
    slow, _ = _run(data)
    single, _ = _run(_pair(fmu, a, b, stop, 0.1))
    np.testing.assert_allclose(slow[["a.x", "b.x"]].to_numpy()[::2], single[["a.x", "b.x"]], rtol=0, atol=1e-12)


class _Fake:
    """A simulator that logs its calls; ``group_step`` is the stepper a group's first member gets."""

    def __init__(self, name: str, log: list, stepper=None) -> None:
        self.name, self.log, self._stepper = name, log, stepper

    def enter_initialization_mode(self) -> None:
        self.log.append((self.name, "enter"))

    def exit_initialization_mode(self) -> None:
        self.log.append((self.name, "exit"))

    def stepper(self):
        if self._stepper is not None:
            return self._stepper

        def step(t: float, h: float) -> None:
            self.log.append((self.name, "step"))

        return step

    def real_reader(self, refs, out):
        def read() -> None:
            out[:] = 1.0
            self.log.append((self.name, "get"))

        return read

    def real_writer(self, refs, values):
        def write() -> None:
            self.log.append((self.name, "set"))

        return write


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_the_algorithm_transfers_steps_and_fetches_a_group_at_its_first_members_turn(algorithm):
    from cosim.algorithm import ComponentWiring, FixedStepAlgorithm
    from cosim.spec import Experiment

    log: list = []
    sims = {"a": _Fake("a", log, lambda t, h: log.append(("group", "step"))),
            "x": _Fake("x", log), "b": _Fake("b", log, lambda t, h: None)}
    wiring = [ComponentWiring("a", outputs=("y",), output_refs=(1,), inputs=("u",), input_refs=(0,),
                              sources=(("x", "y"),), factor=(1.0,), offset=(0.0,)),
              ComponentWiring("x", outputs=("y",), output_refs=(1,), inputs=("u",), input_refs=(0,),
                              sources=(("b", "y"),), factor=(1.0,), offset=(0.0,)),
              ComponentWiring("b", outputs=("y",), output_refs=(1,), inputs=("u",), input_refs=(0,),
                              sources=(("x", "y"),), factor=(1.0,), offset=(0.0,))]
    propagated = []
    alg = FixedStepAlgorithm(wiring, sims, Experiment(stop=1.0, step=0.5, algorithm=algorithm), 2,
                             groups=[(("a", "b"), lambda: propagated.append(1))])
    alg.initialize()
    log.clear()
    alg.step(0)
    if algorithm == "gauss-seidel":  # a's turn: both members' inputs, the group's step, both members' outputs
        assert log == [("a", "set"), ("b", "set"), ("group", "step"), ("a", "get"), ("b", "get"),
                       ("x", "set"), ("x", "step"), ("x", "get")]
    else:
        assert log[:3] == [("a", "set"), ("b", "set"), ("x", "set")] and log.count(("group", "step")) == 1
        assert log.index(("group", "step")) < log.index(("a", "get")) and ("b", "get") in log
    assert propagated  # the group's own transfer between its members runs with its inputs


def test_an_me_fmu_whose_binary_lacks_the_me_functions_is_refused_before_loading(tmp_path):
    import zipfile

    from fmpy.sundials import libraries

    from cosim.system import resolve_system

    fmu = tmp_path / "MEBall.fmu"
    with zipfile.ZipFile(fmu, "w") as archive:  # a shared library, but not the model's
        archive.write(Path(__file__).parent / "c_fmu" / "MEBall.xml", "modelDescription.xml")
        archive.write(libraries.sundials_nvecserial._name, "binaries/linux64/MEBall.so")
    with pytest.raises(ScenarioError) as err:
        resolve_system(scenario_from_dict(_scenario([{"name": "ball", "fmu": str(fmu)}])))
    assert "components.ball: MEBall.fmu lacks the model exchange functions fmi2SetTime" in str(err.value)
    assert len(err.value.problems) == 1


def test_run_isolate_leaves_me_components_in_process(me_fmus, tmp_path, capsys):
    from elevator_cosim.cli import main

    path = tmp_path / "iso.toml"
    path.write_text(f'name = "iso"\n[experiment]\nstop = 0.5\nstep = 0.1\n[[components]]\nname = "ball"\n'
                    f'fmu = "{me_fmus["MEBall"]}"\n[[components]]\nname = "osc"\nfmu = "{me_fmus["MEOscillator"]}"\n')
    assert main(["run", str(path), "-o", str(tmp_path / "out"), "--no-progress", "--no-plot", "--isolate"]) == 0
    assert (tmp_path / "out" / "results.csv").read_text().count("\n") == 7


def test_fmi2_event_indicators_are_recorded_under_their_numbers(me_fmus):
    data = _ball(me_fmus["MEBall"])
    data["outputs"]["variables"] = ["ball.h", "ball.__event_indicator[1]"]
    frame, _ = _run(data)
    np.testing.assert_array_equal(frame["ball.__event_indicator[1]"], frame["ball.h"])  # MEBall's z = h
