"""Every FMI 2.0 variable type, literal structured names, start values that stick and the
FMUs' tolerance, with the C test FMU ``tests/c_fmu/TypedPorts`` (see its source).

The fast tests validate scenarios against the FMU's modelDescription only; the slow ones
build it and compare the master (Python loop and compiled kernel) against a plain FMPy
loop or ``fmpy.simulate_fmu``.
"""

from __future__ import annotations

import logging
import zipfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from cosim import kernel as K
from cosim.execution import Execution
from cosim.scenario import ScenarioError, load_scenario, resolved_scenario_toml
from cosim.system import resolve_system

HERE = Path(__file__).resolve().parent
XML = HERE / "c_fmu" / "TypedPorts.xml"
DEFAULT_TOLERANCE = 1e-5  # TypedPorts.xml's DefaultExperiment

COLUMNS = ["p.y_int", "p.y_enum", "p.y_bool", "p.X[1]", "c.y_int", "c.y_enum", "c.y_bool", "c.X[1]",
           "c.u_int", "c.u_bool", "c.der(x)", "c.'quoted name'", "c.count", "c.held_out", "c.tol",
           "c.label_length"]

CONNECTIONS = [("p.y_int", "c.u_int"), ("p.y_enum", "c.u_enum"), ("p.y_bool", "c.u_bool"),
               ("p.X[1]", "c.a.b[1].c")]


def scenario_text(fmu: Path, *, connections=CONNECTIONS, outputs=COLUMNS, extra: str = "",
                  c_extra: str = "", events: str = "") -> str:
    conns = "".join(f'  {{ from = "{a}", to = "{b}" }},\n' for a, b in connections)
    outs = ", ".join(f'"{o}"' for o in outputs)
    return f"""\
name = "typed"
connections = [
{conns}]

[experiment]
stop = 1.0
step = 0.1
{extra}

[[components]]
name = "p"
fmu = "{fmu}"
parameters = {{ u_int = 3, u_enum = "Low", u_bool = true, "a.b[1].c" = 0.25, gain = 2.0 }}

[[components]]
name = "c"
fmu = "{fmu}"
{c_extra}
parameters = {{ held = 0.5, label = "hello" }}

[outputs]
variables = [{outs}]
{events}
"""


def write(tmp_path: Path, text: str, name: str = "typed.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


@pytest.fixture
def md_fmu(tmp_path) -> Path:
    """TypedPorts' modelDescription alone: enough to validate, nothing to run."""
    path = tmp_path / "TypedPorts.fmu"
    with zipfile.ZipFile(path, "w") as zf:
        zf.write(XML, "modelDescription.xml")
        zf.writestr("binaries/linux64/TypedPorts.so", b"")  # never loaded: validate checks it is there
    return path


def resolve(tmp_path: Path, text: str):
    return resolve_system(load_scenario(write(tmp_path, text)))


# ----------------------------------------------------------------------------- validation


def test_typed_connections_and_literal_names_resolve(tmp_path, md_fmu):
    system = resolve(tmp_path, scenario_text(md_fmu))
    assert [str(c) for c in system.columns] == COLUMNS
    assert [(str(k.source), str(k.target)) for k in system.connections] == CONNECTIONS
    assert dict(system.component("p").parameters)["u_enum"] == 2  # the item "Low"


def test_real_to_integer_is_refused_in_one_line_naming_both_ends(tmp_path, md_fmu):
    with pytest.raises(ScenarioError) as info:
        resolve(tmp_path, scenario_text(md_fmu, connections=[("p.X[1]", "c.u_int")]))
    message = str(info.value)
    assert "\n" not in message
    assert "p.X[1] (Real) -> c.u_int (Integer)" in message


@pytest.mark.parametrize("pair", [("p.y_int", "c.u_enum"), ("p.y_enum", "c.u_int")])
def test_integer_and_enumeration_connect_both_ways(tmp_path, md_fmu, pair):
    system = resolve(tmp_path, scenario_text(md_fmu, connections=[pair]))
    assert [(str(k.source), str(k.target)) for k in system.connections] == [pair]


@pytest.mark.parametrize("pair", [("p.y_bool", "c.u_int"), ("p.y_int", "c.a.b[1].c")])
def test_other_type_mixes_are_refused(tmp_path, md_fmu, pair):
    with pytest.raises(ScenarioError, match="type mismatch"):
        resolve(tmp_path, scenario_text(md_fmu, connections=[pair]))


def test_factor_on_an_integer_connection_is_refused(tmp_path, md_fmu):
    text = scenario_text(md_fmu).replace('{ from = "p.y_int", to = "c.u_int" }',
                                         '{ from = "p.y_int", to = "c.u_int", factor = 2.0 }')
    with pytest.raises(ScenarioError, match="factor/offset apply to Real connections only"):
        resolve(tmp_path, text)


def test_patterns_need_a_prefix_and_match_outputs(tmp_path, md_fmu):
    system = resolve(tmp_path, scenario_text(md_fmu, outputs=["glob:p.y_*", "re:c.(count|tol)", "glob:*.X[[]1]"]))
    assert [str(c) for c in system.columns] == ["p.y_int", "p.y_enum", "p.y_bool", "c.tol", "c.count",
                                                 "c.X[1]", "p.X[1]"]


def test_an_unprefixed_pattern_is_a_name_first(tmp_path, md_fmu, caplog):
    with pytest.raises(ScenarioError, match=r'matches no variable.*"glob:p.z\*"'):
        resolve(tmp_path, scenario_text(md_fmu, outputs=["p.z*"]))
    with caplog.at_level(logging.WARNING, logger="cosim.system"):  # shipped before prefixes: still read
        system = resolve(tmp_path, scenario_text(md_fmu, outputs=["p.y_*"]))
    assert [str(c) for c in system.columns] == ["p.y_int", "p.y_enum", "p.y_bool"]
    assert "deprecated" in caplog.text


def test_a_range_needs_its_prefix(tmp_path, md_fmu):
    with pytest.raises(ScenarioError, match=r'range:c.X\[\{1..1\}\]'):
        resolve(tmp_path, scenario_text(md_fmu, connections=[("p.X[{1..1}]", "c.X[{1..1}]")]))
    system = resolve(tmp_path, scenario_text(md_fmu, connections=[("range:p.X[{1..1}]", "range:c.a.b[{1..1}].c")]))
    assert [str(k.target) for k in system.connections] == ["c.a.b[1].c"]


def test_resolved_toml_loads_again_with_the_same_names(tmp_path, md_fmu):
    first = resolve(tmp_path, scenario_text(md_fmu, outputs=["glob:c.*", "c.der(x)", "p.'quoted name'"]))
    text = resolved_scenario_toml(first.scenario)
    again = resolve_system(load_scenario(write(tmp_path, text, "again.toml")))
    assert again.columns == first.columns
    assert again.connections == first.connections
    assert [c.parameters for c in again.components] == [c.parameters for c in first.components]


def test_tolerance_defaults_to_the_fmus_and_the_scenario_can_set_it(tmp_path, md_fmu):
    system = resolve(tmp_path, scenario_text(md_fmu, c_extra="tolerance = 1e-7"))
    assert system.component("p").tolerance == DEFAULT_TOLERANCE
    assert system.component("c").tolerance == 1e-7
    with pytest.raises(ScenarioError, match="components.c.tolerance: must be > 0"):
        resolve(tmp_path, scenario_text(md_fmu, c_extra="tolerance = 0.0"))


def test_fixed_point_tolerance_has_its_own_name(tmp_path, md_fmu, caplog):
    system = resolve(tmp_path, scenario_text(md_fmu, extra="fixed_point_tolerance = 1e-6"))
    assert system.experiment.fixed_point_tolerance == 1e-6
    with caplog.at_level(logging.WARNING, logger="cosim.scenario"):
        system = resolve(tmp_path, scenario_text(md_fmu, extra="tolerance = 1e-7"))
    assert system.experiment.fixed_point_tolerance == 1e-7
    assert "experiment.tolerance is deprecated" in caplog.text
    assert "fixed_point_tolerance = 1e-07" in resolved_scenario_toml(system.scenario)
    assert system.with_overrides(["experiment.tolerance=1e-8"]).experiment.fixed_point_tolerance == 1e-8
    with pytest.raises(ScenarioError, match="deprecated name of fixed_point_tolerance"):
        resolve(tmp_path, scenario_text(md_fmu, extra="tolerance = 1e-7\nfixed_point_tolerance = 1e-6"))


def test_unconnected_inputs_with_values_are_set_again_after_initialization(tmp_path, md_fmu):
    system = resolve(tmp_path, scenario_text(md_fmu))
    assert dict(system.component("c").restarts) == {"held": 0.5}
    assert dict(system.component("p").restarts) == {"u_int": 3, "u_enum": 2, "u_bool": True, "a.b[1].c": 0.25}


# ----------------------------------------------------------------------------- runs (built FMU)


@pytest.fixture
def typed_fmu(c_fmu_builder, tmp_path_factory) -> Path:
    return c_fmu_builder.build_c_fmu(tmp_path_factory.mktemp("typed"), model="TypedPorts")


def run(system, kernel: bool) -> tuple[pd.DataFrame, Execution]:
    with Execution(system, kernel=kernel, logging_on=False) as ex:
        frame = ex.run()
    return frame, ex


def run_both(system) -> pd.DataFrame:
    """The Python loop's frame, after checking the kernel gives the same bits (and ran)."""
    python, _ = run(system, kernel=False)
    compiled, ex = run(system, kernel=True)
    if K.library() is not None:
        assert ex.kernel_used, ex.kernel_reason
    pd.testing.assert_frame_equal(compiled, python, check_exact=True)
    return python


class PlainLoop:
    """An independent reference: FMPy's FMU2Slave driven by hand, Gauss-Seidel p then c."""

    def __init__(self, fmu: Path, tmp: Path, tolerance: dict[str, float | None]):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        md = read_model_description(str(fmu))
        self.vars = {v.name: v for v in md.modelVariables}
        folder = extract(str(fmu), unzipdir=str(tmp / "plain"))
        self.fmus = {}
        for name in ("p", "c"):
            f = FMU2Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier="TypedPorts", instanceName=name)
            f.instantiate()
            f.setupExperiment(tolerance=tolerance[name], startTime=0.0, stopTime=1.0)
            self.fmus[name] = f

    def get(self, ref: str):
        comp, _, name = ref.partition(".")
        v, f = self.vars[name], self.fmus[comp]
        if v.type == "Real":
            return f.getReal([v.valueReference])[0]
        if v.type == "Boolean":
            return bool(f.getBoolean([v.valueReference])[0])
        return f.getInteger([v.valueReference])[0]

    def set(self, ref: str, value) -> None:
        comp, _, name = ref.partition(".")
        v, f = self.vars[name], self.fmus[comp]
        if v.type == "Real":
            f.setReal([v.valueReference], [float(value)])
        elif v.type == "Boolean":
            f.setBoolean([v.valueReference], [bool(value)])
        elif v.type == "String":
            f.setString([v.valueReference], [value])
        else:
            f.setInteger([v.valueReference], [int(value)])

    def run(self, starts: dict[str, object], connections, columns, n_steps: int, h: float,
            events: dict[int, dict[str, object]] | None = None) -> pd.DataFrame:
        events = events or {}
        overridden: dict[str, object] = {}
        for ref, value in starts.items():
            self.set(ref, value)

        def transfer(comp: str) -> None:
            for src, dst in connections:
                if dst.startswith(comp + "."):
                    self.set(dst, overridden.get(dst, self.get(src)))

        for f in self.fmus.values():
            f.enterInitializationMode()
        for comp in ("p", "c"):
            transfer(comp)
            self.fmus[comp].exitInitializationMode()
            for ref, value in starts.items():  # unconnected inputs again, as FMPy does after initialization
                if ref.startswith(comp + ".") and self.vars[ref.partition(".")[2]].causality == "input":
                    self.set(ref, value)
        rows = [[0.0] + [float(self.get(c)) for c in columns]]
        for n in range(n_steps):
            for ref, value in events.get(n, {}).items():
                if any(dst == ref for _, dst in connections):
                    overridden[ref] = value
                else:
                    self.set(ref, value)
            for comp in ("p", "c"):
                transfer(comp)
                self.fmus[comp].doStep(currentCommunicationPoint=n * h, communicationStepSize=h)
            rows.append([(n + 1) * h] + [float(self.get(c)) for c in columns])
        for f in self.fmus.values():
            f.terminate()
            f.freeInstance()
        return pd.DataFrame(rows, columns=["time", *columns])


EVENTS = """
[[events]]
time = 0.3
target = "p.u_int"
bias = 4

[[events]]
time = 0.5
target = "c.u_int"
set = 7

[[events]]
time = 0.6
target = "c.u_bool"
set = false

[[events]]
time = 0.7
target = "c.u_enum"
set = "High"
"""


STARTS = {"p.u_int": 3, "p.u_enum": 2, "p.u_bool": True, "p.a.b[1].c": 0.25, "p.gain": 2.0,
          "c.held": 0.5, "c.label": "hello"}


def test_typed_system_equals_a_plain_fmpy_loop_in_both_master_loops(tmp_path, typed_fmu):
    system = resolve(tmp_path, scenario_text(typed_fmu))
    ours = run_both(system)
    plain = PlainLoop(typed_fmu, tmp_path, {"p": DEFAULT_TOLERANCE, "c": DEFAULT_TOLERANCE})
    reference = plain.run(STARTS, CONNECTIONS, COLUMNS, 10, 0.1)
    assert np.array_equal(ours["time"].to_numpy(), reference["time"].to_numpy())
    pd.testing.assert_frame_equal(ours.drop(columns="time"), reference.drop(columns="time"), check_exact=True)
    assert set(ours["p.y_bool"]) == {0.0, 1.0} and ours["c.u_int"].iloc[-1] == 2 * 3 + 10


def test_events_on_typed_inputs_equal_the_plain_loop(tmp_path, typed_fmu):
    system = resolve(tmp_path, scenario_text(typed_fmu, events=EVENTS))
    ours = run_both(system)
    plain = PlainLoop(typed_fmu, tmp_path, {"p": DEFAULT_TOLERANCE, "c": DEFAULT_TOLERANCE})
    reference = plain.run(STARTS, CONNECTIONS, COLUMNS, 10, 0.1,
                          events={3: {"p.u_int": 3 + 4}, 5: {"c.u_int": 7}, 6: {"c.u_bool": False},
                                  7: {"c.u_enum": 3}})
    pd.testing.assert_frame_equal(ours.drop(columns="time"), reference.drop(columns="time"), check_exact=True)
    assert (ours["c.u_int"].iloc[6:] == 7).all()


def test_a_reset_input_keeps_its_value_as_fmpy_input_gives_it(tmp_path, typed_fmu):
    from fmpy import simulate_fmu

    system = resolve(tmp_path, scenario_text(typed_fmu, outputs=["c.held_out"]))
    ours = run_both(system)
    signal = np.array([(0.0, 0.5), (1.0, 0.5)], dtype=[("time", float), ("held", float)])
    reference = simulate_fmu(str(typed_fmu), stop_time=1.0, step_size=0.1, output_interval=0.1,
                             input=signal, output=["held_out"])
    # FMPy feeds the input before every doStep: equal from the first step on; we also
    # set it right after initialization, so t = 0 already has it (FMPy records 0 there)
    assert np.array_equal(ours["c.held_out"].to_numpy()[1:], reference["held_out"][1:])
    assert ours["c.held_out"].iloc[0] == 0.5 and reference["held_out"][0] == 0.0
    only_before = simulate_fmu(str(typed_fmu), stop_time=1.0, step_size=0.1, start_values={"held": 0.5},
                               output=["held_out"])
    assert (only_before["held_out"] == 0.0).all()  # what a value set only before initialization gives


@pytest.mark.parametrize("given", [None, 1e-7])
def test_setup_experiment_gets_the_tolerance_fmpy_passes(tmp_path, typed_fmu, given):
    from fmpy import simulate_fmu

    c_extra = "" if given is None else f"tolerance = {given!r}"
    system = resolve(tmp_path, scenario_text(typed_fmu, outputs=["p.tol", "c.tol"], c_extra=c_extra))
    ours = run_both(system)
    reference = simulate_fmu(str(typed_fmu), stop_time=0.2, step_size=0.1, relative_tolerance=given,
                             output=["tol"])
    assert (ours["p.tol"] == DEFAULT_TOLERANCE).all()
    assert (ours["c.tol"] == reference["tol"][0]).all()
    assert reference["tol"][0] == (DEFAULT_TOLERANCE if given is None else given)


def test_string_parameter_as_simulate_fmu(tmp_path, typed_fmu):
    from fmpy import simulate_fmu

    ours = run_both(resolve(tmp_path, scenario_text(typed_fmu, outputs=["c.label_length"])))
    reference = simulate_fmu(str(typed_fmu), stop_time=0.2, step_size=0.1, start_values={"label": "hello"},
                             output=["label_length"])
    assert (ours["c.label_length"] == reference["label_length"][0]).all() and reference["label_length"][0] == 5


def test_what_we_write_gives_the_same_run(tmp_path, typed_fmu):
    from cosim.ssp import export_ssp, import_ssp

    first = resolve(tmp_path, scenario_text(typed_fmu, c_extra="tolerance = 1e-7", events=EVENTS))
    frame = run_both(first)
    assert (frame["c.tol"] == 1e-7).all()
    again = resolve_system(load_scenario(write(tmp_path, resolved_scenario_toml(first.scenario), "again.toml")))
    pd.testing.assert_frame_equal(run_both(again), frame, check_exact=True)
    ssp = export_ssp(first.scenario, tmp_path / "typed.ssp")
    back = resolve_system(import_ssp(ssp, tmp_path / "unpacked"))
    pd.testing.assert_frame_equal(run_both(back), frame, check_exact=True)


def test_typed_columns_are_numbers_in_the_csv(tmp_path, typed_fmu):
    from cosim.observers import CSVObserver

    system = resolve(tmp_path, scenario_text(typed_fmu))
    for kernel in (False, True):
        csv = tmp_path / f"results-{kernel}.csv"
        with Execution(system, [CSVObserver(csv)], kernel=kernel, logging_on=False) as ex:
            frame = ex.run()
        back = pd.read_csv(csv)
        assert list(back.columns) == ["time", *COLUMNS]
        assert all(pd.api.types.is_float_dtype(back[c]) for c in COLUMNS)
        pd.testing.assert_frame_equal(back, frame, check_exact=True)


P_STEP_EVENT = """
[[events]]
time = 0.3
target = "p.u_int"
bias = 4
"""


def test_slow_integer_sources_are_held_under_linear_extrapolation(tmp_path, typed_fmu):
    def frame(extrapolation: str) -> pd.DataFrame:
        # p.u_int steps at 0.3 s: p.X[1] (Real) changes there, p.y_int (Integer) changes every step
        text = scenario_text(typed_fmu, extra=f'extrapolation = "{extrapolation}"', events=P_STEP_EVENT)
        text = text.replace('name = "p"\n', 'name = "p"\nstep_multiple = 2\n')
        system = resolve(tmp_path, text)
        ours, ex = run(system, kernel=True)
        assert not ex.kernel_used and "multi-rate" in ex.kernel_reason
        return ours

    held, linear = frame("hold"), frame("linear")
    for column in ("c.u_int", "c.u_bool", "c.y_enum"):
        assert np.array_equal(linear[column], held[column]), column
        assert np.array_equal(linear[column], np.round(linear[column]))
    # the Real connection p.X[1] -> c.a.b[1].c is extrapolated: linear extrapolation was in effect
    assert not np.array_equal(linear["c.der(x)"], held["c.der(x)"])


@pytest.mark.skipif(K.library() is None, reason="no C compiler for the step kernel")
def test_the_kernel_says_which_typed_function_it_lacks():
    from cosim.slave import CFunctions

    space = np.zeros(2)
    functions = CFunctions(component=1, do_step=1, get_real=1, set_real=1, python=False, slave=None)
    unit = K.KernelUnit("c", functions, input_refs=[0], output_refs=[], src_idx=np.zeros(1, dtype=np.int64),
                        factor=np.ones(1), offset=np.zeros(1), in_values=space[1:2], out_values=space[0:0],
                        affine=lambda: False, input_kinds={"Integer": 1})
    with pytest.raises(K.KernelUnavailable, match="c: no address of fmi2SetInteger"):
        K.StepKernel(K.library(), [unit], [(K.SET, 0)], space, 0.0, 0.1, np.zeros(0, dtype=np.int64), 1)
