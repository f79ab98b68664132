"""Scenario files: phase-a data checks, phase-b modelDescription checks, overrides, write-back.

Phase-b tests use tiny description-only FMUs (a zip holding just a
modelDescription.xml), so they need neither built FMUs nor a compiler.
"""

from __future__ import annotations

import logging
import re
import textwrap
import zipfile
from pathlib import Path

import pytest

from cosim.scenario import (
    ScenarioError,
    apply_overrides,
    default_fmu_resolver,
    load_scenario,
    resolved_scenario_toml,
)
from cosim.system import validate_scenario
from cosim.spec import VariableRef

RANGE = '"range:aero.e_{1..3}" = "range:dyn.e_{1..3}"'
BASE = """\
name = "demo"

[experiment]
start = 0.0
stop = 1.0
step = 1e-3
algorithm = "gauss-seidel"
extrapolation = "hold"

[[components]]
name = "aero"
fmu = "builtin:Src"
[components.parameters]
C_hx = 1.2

[[components]]
name = "dyn"
fmu = "builtin:Sink"
step_multiple = 2

[connections]
"aero.F_hx" = "dyn.F_hx"
"range:aero.e_{1..3}" = "range:dyn.e_{1..3}"

[outputs]
variables = ["glob:dyn.a_*"]
interval = 0.01

[[events]]
time = 0.5
target = "aero.C_hx"
set = 1.5
"""


def write(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def error_of(path: Path) -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    return info.value


# ----------------------------------------------------------------------------- phase a


def test_base_loads_and_expands(tmp_path):
    sc = load_scenario(write(tmp_path, BASE))
    assert sc.name == "demo"
    assert [c.name for c in sc.components] == ["aero", "dyn"]
    assert sc.component("dyn").step_multiple == 2
    assert [str(c.target) for c in sc.connections] == ["dyn.F_hx", "dyn.e_1", "dyn.e_2", "dyn.e_3"]
    assert sc.connections[2].source == VariableRef("aero", "e_2")
    assert sc.events[0].action == "set" and sc.events[0].value == 1.5
    assert sc.outputs.interval == 0.01
    assert sc.source == (tmp_path / "s.toml").resolve()


def test_arrow_and_table_connection_forms(tmp_path):
    text = BASE.replace(f'[connections]\n"aero.F_hx" = "dyn.F_hx"\n{RANGE}\n', "")
    text = text.replace('name = "demo"\n', 'name = "demo"\nconnections = [\n  "aero.F_hx -> dyn.F_hx",\n'
                        '  { from = "range:aero.e_{1..3}", to = "range:dyn.e_{1..3}", factor = 2.0, offset = 0.5 },\n]\n')
    sc = load_scenario(write(tmp_path, text))
    assert len(sc.connections) == 4
    assert sc.connections[3].factor == 2.0 and sc.connections[3].offset == 0.5


ERROR_CASES = [
    # (replace old, by new, expected key path, expected words)
    ('step = 1e-3', 'step = 0.0', "experiment.step", "must be > 0"),
    ('step = 1e-3', 'step = -1e-3', "experiment.step", "must be > 0"),
    ('step = 1e-3', 'step = 3e-3', "experiment.step", "is not an integer"),
    ('step = 1e-3', 'step = "fast"', "experiment.step", "finite number"),
    ('stop = 1.0', 'stop = 0.0', "experiment.stop", "greater than start"),
    ('stop = 1.0', 'stop = -1.0', "experiment.stop", "greater than start"),
    ('algorithm = "gauss-seidel"', 'algorithm = "newton"', "experiment.algorithm", "gauss-seidel, jacobi"),
    ('extrapolation = "hold"', 'extrapolation = "cubic"', "experiment.extrapolation", "hold, linear"),
    ('step_multiple = 2', 'step_multiple = 0', "components.dyn.step_multiple", "integer >= 1"),
    ('step_multiple = 2', 'step_multiple = 1.5', "components.dyn.step_multiple", "integer >= 1"),
    ('name = "dyn"', 'name = "2dyn"', "components[1].name", "identifier"),
    ('name = "dyn"', 'name = "aero"', "components[1].name", "duplicate"),
    ('fmu = "builtin:Sink"', 'fmu = ""', "components.dyn.fmu", "non-empty"),
    ('step_multiple = 2', 'step_multiple = 2\nstepmultiple = 2', "components.dyn.stepmultiple", "unknown key"),
    ('"aero.F_hx" = "dyn.F_hx"', '"aero.F_hx" = "dynF_hx"', 'connections."aero.F_hx"', "component.variable"),
    ('"aero.F_hx" = "dyn.F_hx"', '"aero.F_hx" = "body.F_hx"', 'connections."aero.F_hx"', "unknown component"),
    (RANGE, RANGE.replace("dyn.e_{1..3}", "dyn.e_{1..4}"), 'connections."range:aero.e_{1..3}"', "expands to 3"),
    (RANGE, RANGE.replace("{1..3}", "{3..1}"), 'connections."range:aero.e_{3..1}"', "bad pattern"),
    (RANGE, RANGE + '\n"aero.G" = "dyn.F_hx"', "connections[aero.G -> dyn.F_hx]", "driven twice"),
    ('interval = 0.01', 'interval = 0.0105', "outputs.interval", "not a multiple"),
    ('interval = 0.01', 'interval = -0.01', "outputs.interval", "> 0"),
    ('variables = ["glob:dyn.a_*"]', 'variables = ["dyn"]', "outputs.variables[0]", "component.variable"),
    ('time = 0.5', 'time = 1.5', "events[0].time", "outside the experiment"),
    ('time = 0.5', 'time = -0.5', "events[0].time", "outside the experiment"),
    ('set = 1.5', 'set = 1.5\nbias = 0.1', "events[0]", "exactly one of"),
    ('set = 1.5', 'bias = "x"', "events[0].bias", "must be a number"),
    ('target = "aero.C_hx"', 'target = "wing.C_hx"', "events[0].target", "unknown component"),
    ('name = "demo"', 'name = "demo"\ncolour = "red"', "colour", "unknown key"),
    ('C_hx = 1.2', 'C_hx = [1.2]', "components.aero.parameters.C_hx", "number, boolean or string"),
]


@pytest.mark.parametrize("old,new,key,words", ERROR_CASES, ids=[c[2] + ":" + c[1][:20] for c in ERROR_CASES])
def test_phase_a_errors_name_file_key_and_line(tmp_path, old, new, key, words):
    assert old in BASE
    path = write(tmp_path, BASE.replace(old, new, 1))
    err = error_of(path)
    message = str(err)
    assert f": {key}: " in message, message
    assert words in message, message
    assert str(path) in message
    problem = next(p for p in err.problems if p.key == key)
    assert problem.line is not None, message
    line_text = path.read_text().splitlines()[problem.line - 1]
    assert line_text.strip(), message


def test_line_points_at_the_offending_key(tmp_path):
    path = write(tmp_path, BASE.replace("step_multiple = 2", "step_multiple = 0"))
    err = error_of(path)
    (problem,) = err.problems
    assert path.read_text().splitlines()[problem.line - 1] == "step_multiple = 0"
    assert f"{path}:{problem.line}: components.dyn.step_multiple" in str(err)


def test_all_errors_reported_together(tmp_path):
    text = BASE.replace("step = 1e-3", "step = 0.0").replace("step_multiple = 2", "step_multiple = 0")
    text = text.replace("time = 0.5", "time = 9.0")
    err = error_of(write(tmp_path, text))
    keys = {p.key for p in err.problems}
    assert {"experiment.step", "components.dyn.step_multiple", "events[0].time"} <= keys
    assert str(err).startswith("3 problems")


def test_toml_syntax_error_has_line(tmp_path):
    path = write(tmp_path, BASE.replace('stop = 1.0', 'stop = = 1.0'))
    err = error_of(path)
    assert err.problems[0].line == 5
    assert f"{path}:5" in str(err) and "TOML syntax error" in str(err)


def test_missing_sections(tmp_path):
    err = error_of(write(tmp_path, 'name = "x"\n'))
    keys = {p.key for p in err.problems}
    assert {"experiment", "components"} <= keys


def test_step_divides_within_tolerance(tmp_path):
    # 22 s / 1 ms is 22000.000000000004 in floating point: accepted.
    sc = load_scenario(write(tmp_path, BASE.replace("stop = 1.0", "stop = 22.0")))
    assert sc.experiment.stop == 22.0


# ----------------------------------------------------------------------------- overrides and write-back


def test_apply_overrides(tmp_path):
    sc = load_scenario(write(tmp_path, BASE))
    out = apply_overrides(sc, ["aero.C_hx=1.4", "dyn.stiffness_mode=1", "experiment.stop=0.5", "aero.label=abc"])
    assert out.component("aero").parameters["C_hx"] == 1.4
    assert out.component("dyn").parameters["stiffness_mode"] == 1
    assert out.component("aero").parameters["label"] == "abc"
    assert out.experiment.stop == 0.5
    assert sc.component("aero").parameters["C_hx"] == 1.2  # the input is not modified


@pytest.mark.parametrize("item,words", [
    ("wing.C_hx=1", "unknown component"),
    ("aeroC_hx=1", "component.variable=value"),
    ("experiment.speed=2", "unknown experiment field"),
    ("experiment.step=0.0", "must be > 0"),
])
def test_bad_overrides(tmp_path, item, words):
    sc = load_scenario(write(tmp_path, BASE))
    with pytest.raises(ScenarioError, match=words):
        apply_overrides(sc, [item])


def test_resolved_toml_round_trips(tmp_path):
    sc = load_scenario(write(tmp_path, BASE.replace('fmu = "builtin:Sink"', 'fmu = "sub/Sink.fmu"')))
    text = resolved_scenario_toml(sc)
    again = load_scenario(write(tmp_path, text, "resolved.toml"))
    assert again.connections == sc.connections
    assert again.experiment == sc.experiment
    assert again.events == sc.events
    assert again.outputs == sc.outputs
    assert again.component("dyn").fmu == str((tmp_path / "sub" / "Sink.fmu").resolve())
    assert again.component("aero").parameters == sc.component("aero").parameters


# ----------------------------------------------------------------------------- phase b


def _md(name: str, variables: list[tuple], fmi: str = "2.0", cosim: bool = True) -> str:
    """A modelDescription.xml with ``variables`` = (name, causality, type, unit, start)."""
    svs, outputs = [], []
    for i, (vname, causality, vtype, unit, start) in enumerate(variables, start=1):
        attrs = f' unit="{unit}"' if unit else ""
        variability = "continuous" if vtype == "Real" and causality in ("input", "output") else (
            "discrete" if causality in ("input", "output") else "tunable")
        init = ' initial="exact"' if causality == "parameter" else ""
        st = f' start="{start}"' if start is not None else ""
        svs.append(f'<ScalarVariable name="{vname}" valueReference="{i}" causality="{causality}" '
                   f'variability="{variability}"{init}><{vtype}{attrs}{st}/></ScalarVariable>')
        if causality == "output":
            outputs.append(f'<Unknown index="{i}"/>')
    cs = f'<CoSimulation modelIdentifier="{name}"/>' if cosim else f'<ModelExchange modelIdentifier="{name}"/>'
    return (f'<?xml version="1.0"?><fmiModelDescription fmiVersion="{fmi}" modelName="{name}" guid="x">{cs}'
            f'<ModelVariables>{"".join(svs)}</ModelVariables>'
            f'<ModelStructure><Outputs>{"".join(outputs)}</Outputs></ModelStructure></fmiModelDescription>')


SRC_VARS = [("C_hx", "parameter", "Real", "1", 1.2), ("F_hx", "output", "Real", "N", None),
            ("F_kN", "output", "Real", "kN", None), ("z_mm", "output", "Real", "mm", None),
            ("e_1", "output", "Real", "m", None), ("e_2", "output", "Real", "m", None),
            ("e_3", "output", "Real", "m", None), ("G", "output", "Real", "N", None),
            ("count", "output", "Integer", None, None), ("u", "input", "Real", "m", 0.0)]
SINK_VARS = [("F_hx", "input", "Real", "N", 0.0), ("e_1", "input", "Real", "m", 0.0),
             ("e_2", "input", "Real", "m", 0.0), ("e_3", "input", "Real", "m", 0.0),
             ("spare", "input", "Real", "m", 0.0), ("stiffness_mode", "parameter", "Integer", None, 0),
             ("a_cx", "output", "Real", "m/s2", None), ("a_cy", "output", "Real", "m/s2", None),
             ("x_cf", "output", "Real", "m", None)]


@pytest.fixture
def fake_fmus(tmp_path):
    folder = tmp_path / "fmus"
    folder.mkdir()
    for name, variables in (("Src", SRC_VARS), ("Sink", SINK_VARS)):
        with zipfile.ZipFile(folder / f"{name}.fmu", "w") as zf:
            zf.writestr("modelDescription.xml", _md(name, variables))
            zf.writestr(f"binaries/linux64/{name}.so", b"")  # never loaded: validate checks it is there
    with zipfile.ZipFile(folder / "OldME.fmu", "w") as zf:
        zf.writestr("modelDescription.xml", _md("OldME", SRC_VARS, cosim=False))

    def resolve(fmu, scenario_dir):
        if fmu.startswith("builtin:"):
            return folder / f"{fmu.removeprefix('builtin:')}.fmu"
        return default_fmu_resolver(fmu, scenario_dir)

    return resolve


def check(tmp_path, fake_fmus, text: str):
    path = write(tmp_path, text)
    return validate_scenario(load_scenario(path), fmu_resolver=fake_fmus)


def test_phase_b_ok_expands_outputs_and_warns_unconnected(tmp_path, fake_fmus, caplog):
    with caplog.at_level(logging.WARNING, logger="cosim.scenario"):
        sc = check(tmp_path, fake_fmus, BASE)
    assert [str(v) for v in sc.outputs.variables] == ["dyn.a_cx", "dyn.a_cy"]
    assert "dyn.spare is not connected" in caplog.text
    assert "aero.u is not connected" in caplog.text


def test_phase_b_empty_outputs_means_all(tmp_path, fake_fmus):
    sc = check(tmp_path, fake_fmus, BASE.replace('variables = ["glob:dyn.a_*"]', "variables = []"))
    names = [str(v) for v in sc.outputs.variables]
    assert "aero.F_hx" in names and "dyn.x_cf" in names and "dyn.F_hx" not in names


def test_unit_conversion_is_folded_into_factor(tmp_path, fake_fmus):
    sc = check(tmp_path, fake_fmus, BASE.replace('"aero.F_hx" = "dyn.F_hx"', '"aero.F_kN" = "dyn.F_hx"\n'
                                                                               '"aero.z_mm" = "dyn.spare"'))
    conv = {str(c.source): c for c in sc.connections}
    assert conv["aero.F_kN"].factor == pytest.approx(1e3)
    assert conv["aero.z_mm"].factor == pytest.approx(1e-3)


PHASE_B_CASES = [
    ('"aero.F_hx" = "dyn.F_hx"', '"aero.F_hy" = "dyn.F_hx"', "has no variable 'F_hy'"),
    ('"aero.F_hx" = "dyn.F_hx"', '"aero.F_hx" = "dyn.Fx"', "has no variable 'Fx'"),
    ('"aero.F_hx" = "dyn.F_hx"', '"aero.F_hx" = "dyn.a_cx"', "output-to-output"),
    ('"aero.F_hx" = "dyn.F_hx"', '"aero.u" = "dyn.F_hx"', "input-to-input"),
    ('"aero.F_hx" = "dyn.F_hx"', '"aero.count" = "dyn.F_hx"', "type mismatch"),
    ('"aero.F_hx" = "dyn.F_hx"', '"aero.e_1" = "dyn.F_hx"', "unit mismatch"),
    ('C_hx = 1.2', 'C_hx = 1.2\nC_hz = 1.0', "has no variable 'C_hz'"),
    ('C_hx = 1.2', 'C_hx = 1.2\nF_hx = 1.0', "only parameters and inputs"),
    ('C_hx = 1.2', 'C_hx = "big"', "is Real"),
    ('fmu = "builtin:Sink"', 'fmu = "builtin:Nope"', "FMU file not found"),
    ('fmu = "builtin:Sink"', 'fmu = "builtin:OldME"', "OldME.fmu has no binary for this platform"),  # ME: cosim.me
    ('target = "aero.C_hx"', 'target = "aero.F_hx"', "events can only change"),
    ('variables = ["glob:dyn.a_*"]', 'variables = ["glob:dyn.b_*"]', "matches no variable"),
]


@pytest.mark.parametrize("old,new,words", PHASE_B_CASES, ids=[c[2] for c in PHASE_B_CASES])
def test_phase_b_errors(tmp_path, fake_fmus, old, new, words):
    assert old in BASE
    with pytest.raises(ScenarioError) as info:
        check(tmp_path, fake_fmus, BASE.replace(old, new, 1))
    assert words in str(info.value)
    assert "s.toml" in str(info.value)


def test_relative_fmu_path_resolves_against_scenario(tmp_path, fake_fmus):
    text = BASE.replace('fmu = "builtin:Sink"', 'fmu = "fmus/Sink.fmu"')
    sc = check(tmp_path, fake_fmus, text)
    assert sc.component("dyn").fmu == "fmus/Sink.fmu"


@pytest.mark.parametrize("old,new,expected", [
    ('"aero.F_hx" = "dyn.F_hx"', '"aero.e_1" = "dyn.F_hx"', '"aero.e_1" = "dyn.F_hx"'),
    (RANGE, RANGE.replace("dyn.e_{1..3}", "dyn.e_{2..4}"), RANGE.replace("dyn.e_{1..3}", "dyn.e_{2..4}")),
    ('target = "aero.C_hx"', 'target = "aero.F_hx"', 'target = "aero.F_hx"'),
])
def test_phase_b_lines_point_at_the_entry(tmp_path, fake_fmus, old, new, expected):
    # e_4 does not exist in Sink: the expanded connection is located through its range form.
    path = write(tmp_path, BASE.replace(old, new, 1))
    with pytest.raises(ScenarioError) as info:
        validate_scenario(load_scenario(path), fmu_resolver=fake_fmus)
    lines = path.read_text().splitlines()
    problem = info.value.problems[0]
    assert lines[problem.line - 1] == expected, str(info.value)


# ----------------------------------------------------------------------------- package boundaries


def test_the_master_imports_neither_the_physics_nor_the_fmus_nor_the_application():
    import subprocess
    import sys

    code = ("import sys, cosim.scenario, cosim.system, cosim.execution, cosim.ssp, cosim.slave, cosim.description;"
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('components', 'fmus', 'elevator_cosim'));"
            "print(bad); sys.exit(1 if bad else 0)")
    root = Path(__file__).resolve().parents[1]
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=root, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_unknown_fmu_scheme_is_a_scenario_problem(tmp_path):
    from cosim.system import resolve_system

    text = BASE.replace('fmu = "builtin:Sink"', 'fmu = "nosuchscheme:Sink"')
    with pytest.raises(ScenarioError, match="no FMU resolver for 'nosuchscheme'"):
        resolve_system(load_scenario(write(tmp_path, text)))


def test_overrides_give_a_new_checked_system(tmp_path, fake_fmus):
    from cosim.system import resolve_system

    system = resolve_system(load_scenario(write(tmp_path, BASE)), fake_fmus)
    shorter = system.with_experiment(stop=0.5)
    assert shorter.n_steps == 500 and system.n_steps == 1000
    with pytest.raises(ScenarioError, match="has no variable 'C_hz'"):
        system.with_overrides(["aero.C_hz=1.0"])
    with pytest.raises(AttributeError):
        system.n_steps = 3  # frozen


# ----------------------------------------------------------------------------- declared ranges


_RANGED = """<?xml version="1.0"?>
<fmiModelDescription fmiVersion="2.0" modelName="Ranged" guid="r">
  <CoSimulation modelIdentifier="Ranged"/>
  <TypeDefinitions>
    <SimpleType name="Mode"><Enumeration><Item name="off" value="0"/><Item name="on" value="3"/></Enumeration>
    </SimpleType>
  </TypeDefinitions>
  <ModelVariables>
    <ScalarVariable name="mass" valueReference="1" causality="parameter" variability="fixed" initial="exact">
      <Real start="1.0" min="0.0" max="10.0" unit="kg"/></ScalarVariable>
    <ScalarVariable name="mode" valueReference="2" causality="parameter" variability="fixed" initial="exact">
      <Enumeration declaredType="Mode" start="0"/></ScalarVariable>
    <ScalarVariable name="window" valueReference="3" causality="parameter" variability="fixed" initial="exact">
      <Integer start="5"/>
      <Annotations><Tool name="org.elevator-cosim.constraints"><Constraints>
        <Rule test="window % 2 == 1" message="must be odd"/><Rule test="window &gt; order" message="must exceed order"/>
      </Constraints></Tool></Annotations></ScalarVariable>
    <ScalarVariable name="order" valueReference="4" causality="parameter" variability="fixed" initial="exact">
      <Integer start="2"/></ScalarVariable>
    <ScalarVariable name="kind" valueReference="5" causality="parameter" variability="fixed" initial="exact">
      <String start="a"/>
      <Annotations><Tool name="org.elevator-cosim.constraints"><Constraints>
        <Choice value="a"/><Choice value="b"/></Constraints></Tool></Annotations></ScalarVariable>
    <ScalarVariable name="y" valueReference="6" causality="output" variability="continuous"><Real/></ScalarVariable>
  </ModelVariables>
  <ModelStructure><Outputs><Unknown index="6" dependencies=""/></Outputs></ModelStructure>
</fmiModelDescription>
"""


def _ranged(tmp_path, parameters: str):
    from cosim.system import resolve_system

    with zipfile.ZipFile(tmp_path / "Ranged.fmu", "w") as zf:
        zf.writestr("modelDescription.xml", _RANGED)
        zf.writestr("binaries/linux64/Ranged.so", b"")
    path = write(tmp_path, f'name = "r"\n[experiment]\nstop = 1.0\nstep = 0.1\n[[components]]\nname = "c"\n'
                           f'fmu = "Ranged.fmu"\n[components.parameters]\n{parameters}\n')
    return resolve_system(load_scenario(path))


@pytest.mark.parametrize("parameters, words", [
    ("mass = -1.0", "below its declared minimum 0 (range [0, 10] kg)"),
    ("mass = 11.0", "above its declared maximum 10"),
    ("mode = 1", "must be an item of its enumeration (off = 0, on = 3)"),
    ('mode = "dim"', "enumeration of off, on"),
    ("window = 4", "window = 4: must be odd"),
    ("window = 3\norder = 3", "window = 3: must exceed order"),
    ('kind = "c"', "kind must be one of 'a', 'b', got 'c'"),
])
def test_declared_ranges_are_checked(tmp_path, parameters, words):
    with pytest.raises(ScenarioError, match=re.escape(words)):
        _ranged(tmp_path, parameters)


def test_enumeration_items_by_name(tmp_path):
    system = _ranged(tmp_path, 'mode = "on"\nwindow = 7\nkind = "b"')
    assert dict(system.component("c").parameters) == {"mode": 3, "window": 7, "kind": "b"}


@pytest.mark.parametrize("test", ["__import__('os').system('true')", "x.real > 0", "[1][0]", "open('f')"])
def test_rules_evaluate_nothing_but_arithmetic(test):
    from cosim.rules import RuleError, evaluate

    with pytest.raises(RuleError):
        evaluate(test, {"x": 1})
    assert evaluate("0 < x <= 2 and not x == 3 or abs(x) > 9", {"x": 1})
