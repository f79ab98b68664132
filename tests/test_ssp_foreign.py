"""SSDs as other tools write them (OMSimulator, hand-written in the shapes SSP 1.0 allows).

Every SSD here is written by the test itself; the FMUs are description-only
fakes (an empty binary: ``validate`` never loads it) except in the run test,
which uses our C test FMU.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import pytest

from cosim.scenario import ScenarioError, load_scenario
from cosim.ssp import import_ssp
from cosim.system import resolve_system
from elevator_cosim.cli import main

HEAD = ('<?xml version="1.0" encoding="UTF-8"?>\n'
        '<ssd:SystemStructureDescription xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" '
        'xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" '
        'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" '
        'xmlns:ssm="http://ssp-standard.org/SSP1/SystemStructureParameterMapping" '
        'xmlns:osp="https://opensimulationplatform.com/SSP/1.0" '
        'xmlns:oms="https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd" '
        'name="foreign" version="1.0">\n')
SSV = 'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"'
SSM = ('xmlns:ssm="http://ssp-standard.org/SSP1/SystemStructureParameterMapping" '
       'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"')


def _var(name, vr, causality, kind="Real", start=None):
    start_attr = f' start="{start}"' if start is not None else ""
    variability = ' variability="fixed"' if causality == "parameter" else ""
    initial = ' initial="exact"' if causality == "parameter" else ""
    return (f'<ScalarVariable name="{name}" valueReference="{vr}" causality="{causality}"{variability}{initial}>'
            f'<{kind}{start_attr}/></ScalarVariable>')


def fake_fmu(folder: Path, name: str, step: float | None = None, stop: float | None = None) -> Path:
    """A description-only FMU: Real u -> y, parameter k, Integer n -> m, Boolean b -> c."""
    variables = [_var("u", 0, "input", start=0.0), _var("y", 1, "output"), _var("k", 2, "parameter", start=1.0),
                 _var("n", 3, "input", "Integer", 0), _var("m", 4, "output", "Integer"),
                 _var("b", 5, "input", "Boolean", "false"), _var("c", 6, "output", "Boolean"),
                 _var("mode", 7, "parameter", "Integer", 0)]
    experiment = ""
    if step is not None or stop is not None:
        attrs = (f' stepSize="{step}"' if step else "") + (f' stopTime="{stop}"' if stop else "")
        experiment = f"<DefaultExperiment{attrs}/>"
    md = (f'<?xml version="1.0"?><fmiModelDescription fmiVersion="2.0" modelName="{name}" guid="g-{name}">'
          f'<CoSimulation modelIdentifier="{name}"/>{experiment}<ModelVariables>{"".join(variables)}</ModelVariables>'
          '<ModelStructure><Outputs><Unknown index="2" dependencies=""/><Unknown index="5" dependencies=""/>'
          '<Unknown index="7" dependencies=""/></Outputs></ModelStructure></fmiModelDescription>')
    (folder / "resources").mkdir(exist_ok=True)
    path = folder / "resources" / f"{name}.fmu"
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("modelDescription.xml", md)
        zf.writestr(f"binaries/linux64/{name}.so", b"")
    return path


def component(name: str, fmu: str, body: str = "") -> str:
    return (f'<ssd:Component name="{name}" type="application/x-fmu-sharedlibrary" source="resources/{fmu}.fmu">'
            '<ssd:Connectors><ssd:Connector name="u" kind="input"><ssc:Real/></ssd:Connector>'
            '<ssd:Connector name="y" kind="output"><ssc:Real/></ssd:Connector>'
            '<ssd:Connector name="n" kind="input"><ssc:Integer/></ssd:Connector>'
            '<ssd:Connector name="m" kind="output"><ssc:Integer/></ssd:Connector>'
            '<ssd:Connector name="b" kind="input"><ssc:Boolean/></ssd:Connector>'
            '<ssd:Connector name="c" kind="output"><ssc:Boolean/></ssd:Connector>'
            f'</ssd:Connectors>{body}</ssd:Component>')


def connection(a: str, x: str, b: str, y: str, extra: str = "") -> str:
    start = f' startElement="{a}"' if a is not None else ""
    end = f' endElement="{b}"' if b is not None else ""
    return f'<ssd:Connection{start} startConnector="{x}"{end} endConnector="{y}">{extra}</ssd:Connection>'


def oms(step: float, wrapper: bool = True) -> str:
    info = (f'<oms:SimulationInformation><oms:FixedStepMaster description="oms-ma" stepSize="{step}" '
            'absoluteTolerance="0.0001" relativeTolerance="0.0001"/></oms:SimulationInformation>')
    if wrapper:
        info = f"<oms:Annotations>{info}</oms:Annotations>"
    return f'<ssd:Annotations><ssc:Annotation type="org.openmodelica">{info}</ssc:Annotation></ssd:Annotations>'


def ssd(folder: Path, system: str, default: str = '<ssd:DefaultExperiment startTime="0" stopTime="1"/>') -> Path:
    path = folder / "SystemStructure.ssd"
    path.write_text(HEAD + system + default + "</ssd:SystemStructureDescription>\n", encoding="utf-8")
    return path


def flat_system(annotations: str, connections: str = "") -> str:
    """OMSimulator's order: the annotation after the elements and connections."""
    return (f'<ssd:System name="root"><ssd:Elements>{component("a", "A")}{component("b", "B")}</ssd:Elements>'
            f'<ssd:Connections>{connections or connection("a", "y", "b", "u")}</ssd:Connections>'
            f'{annotations}</ssd:System>')


@pytest.fixture
def folder(tmp_path):
    for name in ("A", "B"):
        fake_fmu(tmp_path, name)
    return tmp_path


def _cli(capsys, *args):
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


# ----------------------------------------------------------------------------- the base step


@pytest.mark.parametrize("wrapper", [True, False], ids=["oms-annotations", "bare-simulation-information"])
def test_omsimulators_fixed_step_master_gives_the_step(folder, capsys, wrapper):
    path = ssd(folder, flat_system(oms(0.01, wrapper)))
    code, out, err = _cli(capsys, "validate", str(path))
    assert code == 0, err
    assert "100 steps of 0.01 s" in out and "1 connections" in out


def test_no_step_anywhere_asks_for_it_in_one_line_and_set_gives_it(folder, capsys):
    path = ssd(folder, flat_system(""))
    code, out, err = _cli(capsys, "validate", str(path))
    assert code == 2 and len(err.strip().splitlines()) == 1 and "--set experiment.step=SECONDS" in err
    code, out, err = _cli(capsys, "validate", str(path), "--set", "experiment.step=0.05")
    assert code == 0 and "20 steps of 0.05 s" in out, err


def test_the_step_sources_in_order(folder):
    osp = ('<ssd:DefaultExperiment startTime="0" stopTime="1"><ssd:Annotations>'
           '<ssc:Annotation type="com.opensimulationplatform"><osp:Algorithm>'
           '<osp:FixedStepAlgorithm baseStepSize="0.1"/></osp:Algorithm></ssc:Annotation></ssd:Annotations>'
           '</ssd:DefaultExperiment>')
    both = ssd(folder, flat_system(oms(0.01)), osp)
    assert import_ssp(both, experiment={"step": 0.2}).experiment.step == 0.2  # --set first
    assert import_ssp(both).experiment.step == 0.01  # then OMSimulator's
    assert import_ssp(ssd(folder, flat_system(""), osp)).experiment.step == 0.1  # then osp


def test_the_fmus_default_experiment_comes_last(tmp_path):
    fake_fmu(tmp_path, "A", step=0.02, stop=3.0)
    fake_fmu(tmp_path, "B", step=0.01, stop=2.0)
    scenario = import_ssp(ssd(tmp_path, flat_system(""), default=""))
    assert scenario.experiment.step == 0.01 and scenario.experiment.stop == 3.0


# ----------------------------------------------------------------------------- structure


def nested_system() -> str:
    """root: src -> sub(u) ; sub = {gain}, sub.u -> gain.u, gain.y -> sub.y ; sub(y) -> sink."""
    sub = ('<ssd:System name="sub"><ssd:Connectors><ssd:Connector name="u" kind="input"><ssc:Real/></ssd:Connector>'
           '<ssd:Connector name="y" kind="output"><ssc:Real/></ssd:Connector>'
           '<ssd:Connector name="gain_k" kind="parameter"><ssc:Real/></ssd:Connector></ssd:Connectors>'
           '<ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues><ssv:ParameterSet version="1.0" '
           'name="p"><ssv:Parameters><ssv:Parameter name="gain_k"><ssv:Real value="2.5"/></ssv:Parameter>'
           '</ssv:Parameters></ssv:ParameterSet></ssd:ParameterValues></ssd:ParameterBinding></ssd:ParameterBindings>'
           f'<ssd:Elements>{component("gain", "B")}</ssd:Elements><ssd:Connections>'
           + connection("", "u", "gain", "u", '<ssc:LinearTransformation factor="2" offset="1"/>')
           + connection("gain", "y", None, "y") + connection(None, "gain_k", "gain", "k")
           + '</ssd:Connections></ssd:System>')
    return (f'<ssd:System name="root"><ssd:Elements>{component("src", "A")}{sub}{component("sink", "A")}'
            '</ssd:Elements><ssd:Connections>'
            + connection("src", "y", "sub", "u", '<ssc:LinearTransformation factor="3"/>')
            + connection("sub", "y", "sink", "u") + connection("src", "m", "sink", "n")
            + connection("src", "c", "sink", "b")
            + f'</ssd:Connections>{oms(0.1)}</ssd:System>')


def test_nested_systems_are_flattened_with_dotted_names(folder):
    scenario = import_ssp(ssd(folder, nested_system()))
    assert [c.name for c in scenario.components] == ["src", "sub.gain", "sink"]
    conns = {(str(c.source), str(c.target)): (c.factor, c.offset) for c in scenario.connections}
    # src.y -(x3)-> sub.u -(x2 +1)-> sub.gain.u composes to x6 + 1
    assert conns[("src.y", "sub.gain.u")] == (6.0, 1.0)
    assert conns[("sub.gain.y", "sink.u")] == (1.0, 0.0)
    # Integer and Boolean connectors are connections like Real ones (their types are checked against the FMUs)
    assert ("src.m", "sink.n") in conns and ("src.c", "sink.b") in conns
    # a value bound to the subsystem's parameter connector reaches the component parameter wired to it
    assert scenario.component("sub.gain").parameters == {"k": 2.5}


def test_a_flattened_system_validates_and_takes_set_on_dotted_names(folder):
    path = ssd(folder, nested_system().replace(connection("src", "m", "sink", "n"), "")
               .replace(connection("src", "c", "sink", "b"), ""))
    scenario = import_ssp(path)
    system = resolve_system(scenario)
    assert system.component("sub.gain").parameters == (("k", 2.5),)
    from cosim.scenario import apply_overrides

    changed = apply_overrides(scenario, ["sub.gain.k=4.0"])
    assert changed.component("sub.gain").parameters["k"] == 4.0


def test_external_ssv_ssm_mapping_and_prefix(folder):
    (folder / "resources" / "p.ssv").write_text(
        f'<?xml version="1.0"?><ssv:ParameterSet {SSV} version="1.0" name="p"><ssv:Parameters>'
        '<ssv:Parameter name="gain"><ssv:Real value="2.0"/></ssv:Parameter>'
        '<ssv:Parameter name="on"><ssv:Boolean value="true"/></ssv:Parameter>'
        '<ssv:Parameter name="mode"><ssv:Integer value="3"/></ssv:Parameter>'
        '</ssv:Parameters></ssv:ParameterSet>', encoding="utf-8")
    (folder / "resources" / "p.ssm").write_text(
        f'<?xml version="1.0"?><ssm:ParameterMapping {SSM} version="1.0">'
        '<ssm:MappingEntry source="gain" target="k"><ssc:LinearTransformation factor="10" offset="1"/>'
        '</ssm:MappingEntry>'
        '<ssm:MappingEntry source="mode" target="mode"><ssc:IntegerMappingTransformation>'
        '<ssc:MapEntry source="3" target="7"/></ssc:IntegerMappingTransformation></ssm:MappingEntry>'
        '</ssm:ParameterMapping>', encoding="utf-8")
    binding = ('<ssd:ParameterBindings><ssd:ParameterBinding source="resources/p.ssv">'
               '<ssd:ParameterMapping source="resources/p.ssm"/></ssd:ParameterBinding></ssd:ParameterBindings>')
    system = flat_system(oms(0.1)).replace(component("a", "A"), component("a", "A", binding))
    # a system-level inline set with a prefix reaches b's parameter k
    system = system.replace('<ssd:Elements>', '<ssd:ParameterBindings><ssd:ParameterBinding prefix="b.">'
                            '<ssd:ParameterValues><ssv:ParameterSet version="1.0" name="q"><ssv:Parameters>'
                            '<ssv:Parameter name="k"><ssv:Real value="0.5"/></ssv:Parameter></ssv:Parameters>'
                            '</ssv:ParameterSet></ssd:ParameterValues></ssd:ParameterBinding>'
                            '</ssd:ParameterBindings><ssd:Elements>', 1)
    scenario = import_ssp(ssd(folder, system))
    assert scenario.component("a").parameters == {"k": 21.0, "on": True, "mode": 7}
    assert scenario.component("b").parameters == {"k": 0.5}


def test_an_unreadable_ssv_is_one_problem(folder):
    binding = ('<ssd:ParameterBindings><ssd:ParameterBinding source="resources/missing.ssv"/>'
               '</ssd:ParameterBindings>')
    system = flat_system(oms(0.1)).replace(component("a", "A"), component("a", "A", binding))
    with pytest.raises(ScenarioError, match="cannot read the parameter set 'resources/missing.ssv'"):
        import_ssp(ssd(folder, system))


def test_a_nested_ssp_component_is_refused_clearly(folder):
    system = flat_system(oms(0.1)).replace('type="application/x-fmu-sharedlibrary" source="resources/A.fmu"',
                                           'type="application/x-ssp-package" source="resources/A.ssp"', 1)
    with pytest.raises(ScenarioError, match="only FMUs"):
        import_ssp(ssd(folder, system))


def test_an_ssp_archive_of_a_foreign_ssd_runs_through_the_cli_validate(folder, capsys):
    ssd(folder, nested_system().replace(connection("src", "m", "sink", "n"), "")
        .replace(connection("src", "c", "sink", "b"), ""))
    archive = folder / "foreign.ssp"
    with zipfile.ZipFile(archive, "w") as zf:
        for path in folder.rglob("*"):
            if path.is_file() and path != archive:
                zf.write(path, path.relative_to(folder).as_posix())
    code, out, err = _cli(capsys, "validate", str(archive))
    assert code == 0 and "3 components, 2 connections, 10 steps of 0.1 s (jacobi)" in out, err


# ----------------------------------------------------------------------------- a run


def test_a_foreign_nested_ssd_runs_like_the_same_toml(tmp_path, cfd_fmu):
    (tmp_path / "resources").mkdir()
    (tmp_path / "resources" / "Cfd.fmu").write_bytes(cfd_fmu.read_bytes())
    cfd = ('<ssd:Component name="cfd" type="application/x-fmu-sharedlibrary" source="resources/Cfd.fmu">'
           '<ssd:Connectors><ssd:Connector name="v" kind="input"><ssc:Real/></ssd:Connector></ssd:Connectors>'
           '<ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues><ssv:ParameterSet version="1.0" '
           'name="p"><ssv:Parameters><ssv:Parameter name="rho"><ssv:Real value="1.3"/></ssv:Parameter>'
           '<ssv:Parameter name="v"><ssv:Real value="4.0"/></ssv:Parameter></ssv:Parameters></ssv:ParameterSet>'
           '</ssd:ParameterValues></ssd:ParameterBinding></ssd:ParameterBindings></ssd:Component>')
    system = (f'<ssd:System name="root"><ssd:Elements><ssd:System name="aero"><ssd:Elements>{cfd}</ssd:Elements>'
              f'</ssd:System></ssd:Elements>{oms(0.01)}</ssd:System>')
    from cosim.execution import Execution

    with Execution(resolve_system(import_ssp(ssd(tmp_path, system)))) as ex:
        foreign = ex.run()
    toml = tmp_path / "same.toml"
    toml.write_text(f'name = "same"\n[experiment]\nstop = 1.0\nstep = 0.01\nalgorithm = "jacobi"\n'
                    f'[[components]]\nname = "cfd"\nfmu = "{cfd_fmu}"\n[components.parameters]\nrho = 1.3\nv = 4.0\n')
    with Execution(resolve_system(load_scenario(toml))) as ex:
        ours = ex.run()
    assert list(foreign.columns) == ["time", "aero.cfd.F_hx", "aero.cfd.C_hx"]
    assert np.array_equal(foreign.to_numpy(), ours.to_numpy())


def test_element_names_that_are_not_identifiers_become_identifiers(folder):
    system = flat_system(oms(0.1)).replace('name="a"', 'name="sub-system a"').replace(
        'startElement="a"', 'startElement="sub-system a"')
    scenario = import_ssp(ssd(folder, system))
    assert [c.name for c in scenario.components] == ["sub_system_a", "b"]
    assert str(scenario.connections[0].source) == "sub_system_a.y"


def test_connections_written_from_input_to_output_are_followed_by_kind(folder):
    """OMSimulator's API writes a connection in the order it was given (e.g. input first)."""
    reversed_ = nested_system().replace(connection("", "u", "gain", "u", '<ssc:LinearTransformation factor="2" '
                                                   'offset="1"/>'), connection("gain", "u", "", "u"))
    reversed_ = reversed_.replace(connection("sub", "y", "sink", "u"), connection("sink", "u", "sub", "y"))
    scenario = import_ssp(ssd(folder, reversed_))
    conns = {(str(c.source), str(c.target)) for c in scenario.connections}
    assert {("src.y", "sub.gain.u"), ("sub.gain.y", "sink.u")} <= conns
    assert not any(str(c.source).endswith(".u") for c in scenario.connections)


def test_integer_and_boolean_connectors_validate_as_typed_connections(folder):
    system = resolve_system(import_ssp(ssd(folder, nested_system())))
    kinds = {(str(c.source), str(c.target)) for c in system.connections}
    assert {("src.m", "sink.n"), ("src.c", "sink.b"), ("src.y", "sub.gain.u")} <= kinds


def _inline(values: dict[str, float]) -> str:
    parameters = "".join(f'<ssv:Parameter name="{k}"><ssv:Real value="{v}"/></ssv:Parameter>' for k, v in values.items())
    return ('<ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues><ssv:ParameterSet version="1.0" '
            f'name="inline"><ssv:Parameters>{parameters}</ssv:Parameters></ssv:ParameterSet></ssd:ParameterValues>'
            '</ssd:ParameterBinding></ssd:ParameterBindings>')


def _omsimulator_shaped_ssp(folder: Path, cfd_fmu: Path) -> Path:
    """The SSP tests/test_ssp_omsimulator_written.py has OMSimulator's API write, in the shape it writes:
    a nested system ``aero`` whose parameter connector ``speed`` (value 6.0) is wired to ``front.v``,
    inline values, an ``.ssv`` bound through an ``.ssm`` on ``rear``, and a root parameter connector
    ``rear_speed`` (4.0) wired to ``rear.v`` by a connection written input first."""
    (folder / "resources").mkdir(parents=True)
    (folder / "resources" / "cfd.fmu").write_bytes(cfd_fmu.read_bytes())
    (folder / "resources" / "p.ssv").write_text(
        f'<?xml version="1.0"?><ssv:ParameterSet {SSV} version="1.0" name="p"><ssv:Parameters>'
        '<ssv:Parameter name="A"><ssv:Real value="5.0"/></ssv:Parameter></ssv:Parameters></ssv:ParameterSet>',
        encoding="utf-8")
    (folder / "resources" / "p.ssm").write_text(
        f'<?xml version="1.0"?><ssm:ParameterMapping {SSM} version="1.0">'
        '<ssm:MappingEntry source="A" target="area"/></ssm:ParameterMapping>', encoding="utf-8")

    def cfd(name: str, bindings: str) -> str:
        return (f'<ssd:Component name="{name}" type="application/x-fmu-sharedlibrary" source="resources/cfd.fmu">'
                '<ssd:Connectors><ssd:Connector name="v" kind="input"><ssc:Real/></ssd:Connector>'
                '<ssd:Connector name="F_hx" kind="output"><ssc:Real/></ssd:Connector></ssd:Connectors>'
                f'{bindings}</ssd:Component>')

    def parameter_connector(name: str) -> str:
        return f'<ssd:Connectors><ssd:Connector name="{name}" kind="parameter"><ssc:Real/></ssd:Connector></ssd:Connectors>'

    rear_binding = ('<ssd:ParameterBindings><ssd:ParameterBinding source="resources/p.ssv">'
                    '<ssd:ParameterMapping source="resources/p.ssm"/></ssd:ParameterBinding></ssd:ParameterBindings>')
    aero = (f'<ssd:System name="aero">{parameter_connector("speed")}{_inline({"speed": 6.0})}<ssd:Elements>'
            f'{cfd("front", _inline({"rho": 1.3}))}</ssd:Elements><ssd:Connections>'
            f'{connection(None, "speed", "front", "v")}</ssd:Connections></ssd:System>')
    system = (f'<ssd:System name="default">{parameter_connector("rear_speed")}{_inline({"rear_speed": 4.0})}'
              f'<ssd:Elements>{aero}{cfd("rear", rear_binding)}</ssd:Elements><ssd:Connections>'
              f'{connection("rear", "v", None, "rear_speed")}</ssd:Connections>{oms(1e-3)}</ssd:System>')
    ssd(folder, system, '<ssd:DefaultExperiment startTime="0" stopTime="0.05"/>')
    archive = folder / "written.ssp"
    with zipfile.ZipFile(archive, "w") as zf:
        for path in sorted(folder.rglob("*")):
            if path.is_file() and path != archive:
                zf.write(path, path.relative_to(folder).as_posix())
    return archive


def test_an_omsimulator_shaped_ssp_archive_runs_like_the_same_toml(tmp_path, cfd_fmu, capsys):
    """What the OMSimulator-written test checks, without OMSimulator: the values reach the right inputs
    and parameters, and ``elevator-cosim run`` of the archive gives the rows of the equivalent TOML."""
    archive = _omsimulator_shaped_ssp(tmp_path / "ssp", cfd_fmu)
    scenario = import_ssp(archive, extract_dir=tmp_path / "x")
    assert sorted(c.name for c in scenario.components) == ["aero.front", "rear"]
    assert scenario.component("aero.front").parameters == {"rho": 1.3, "v": 6.0}
    assert scenario.component("rear").parameters == {"area": 5.0, "v": 4.0}
    assert scenario.connections == []
    assert main(["run", str(archive), "-o", str(tmp_path / "run"), "--no-progress"]) == 0, capsys.readouterr().err
    toml = tmp_path / "same.toml"
    toml.write_text('name = "same"\n[experiment]\nstop = 0.05\nstep = 1e-3\nalgorithm = "jacobi"\n'
                    f'[[components]]\nname = "aero.front"\nfmu = "{cfd_fmu}"\nparameters = {{ rho = 1.3, v = 6.0 }}\n'
                    f'[[components]]\nname = "rear"\nfmu = "{cfd_fmu}"\nparameters = {{ area = 5.0, v = 4.0 }}\n')
    assert main(["run", str(toml), "-o", str(tmp_path / "toml"), "--no-progress"]) == 0, capsys.readouterr().err
    import pandas as pd

    ran, same = (pd.read_csv(tmp_path / d / "results.csv") for d in ("run", "toml"))
    assert len(ran) == 51 and {"aero.front.F_hx", "rear.F_hx"} <= set(ran.columns)
    pd.testing.assert_frame_equal(ran[same.columns], same, check_exact=True)
    assert ran["aero.front.F_hx"].iloc[-1] != ran["rear.F_hx"].iloc[-1]  # the two sets of values differ
