"""SSP 1.0 export: the archive's structure, import round trip, and a libcosim run of the
exported system matching our own (Jacobi) run of the same scenario."""

from __future__ import annotations

import copy
import re
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest

from cosim.scenario import apply_overrides, load_scenario
from cosim.system import validate_scenario
from cosim.ssp import NS, export_ssp, import_ssp

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
SHORT = ["experiment.stop=0.5", "experiment.algorithm=jacobi"]
COMPARED = ("aero.z", "aero.F_hx", "rail.e_1", "rail.e_12", "dyn.a_cx", "dyn.a_cy", "dyn.alpha_y", "dyn.k_c1")


def scenario(name: str, overrides=SHORT):
    return validate_scenario(apply_overrides(load_scenario(SCENARIOS / f"{name}.toml"), overrides))


def our_run(sc):
    """Our master's run of ``sc``, recording every output."""
    from cosim.execution import Execution
    from cosim.spec import OutputSpec
    from cosim.system import resolve_system

    sc = copy.deepcopy(sc)
    sc.outputs = OutputSpec()
    with Execution(resolve_system(sc)) as ex:
        return ex.run()


def libcosim_run(ssp: Path, variables: list[str], stop: float) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Run an SSP in libcosim; return ``name -> (times [s], values)`` for the given variables."""
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.WARNING)
    execution = CosimExecution.from_ssp_file(str(ssp))
    observer = CosimObserver.create_time_series()
    execution.add_observer(observer)
    refs = {}
    for name in variables:
        comp, var = name.split(".", 1)
        index = execution.slave_index_from_instance_name(comp)
        by_name = {(v.name.decode() if isinstance(v.name, bytes) else v.name): v.reference
                   for v in execution.slave_variables(index)}
        refs[name] = (index, by_name[var])
        assert observer.start_time_series(index, by_name[var], CosimVariableType.REAL)
    assert execution.simulate_until(int(round(stop * 1e9)))
    out = {}
    for name, (index, ref) in refs.items():
        times, steps, values = observer.time_series_real_samples(index, ref, from_step=1, sample_count=100000)
        out[name] = (np.array(times) * 1e-9, np.array(values))
    return out


def test_archive_structure(tmp_path, builtin_fmus):
    sc = scenario("paper_timevarying")
    ssp = export_ssp(sc, tmp_path / "system.ssp")
    with zipfile.ZipFile(ssp) as zf:
        names = set(zf.namelist())
        root = ET.fromstring(zf.read("SystemStructure.ssd"))
    assert names == {"SystemStructure.ssd", "resources/aero.fmu", "resources/rail.fmu", "resources/dyn.fmu"}
    assert root.get("version") == "1.0" and root.get("name") == "paper_timevarying"
    comps = root.findall("ssd:System/ssd:Elements/ssd:Component", NS)
    assert [c.get("source") for c in comps] == ["resources/aero.fmu", "resources/rail.fmu", "resources/dyn.fmu"]
    dyn = comps[2]
    kinds = {c.get("name"): c.get("kind") for c in dyn.findall("ssd:Connectors/ssd:Connector", NS)}
    assert kinds["e_7"] == "input" and kinds["a_cx"] == "output" and kinds["stiffness_mode"] == "parameter"
    param = dyn.find("ssd:ParameterBindings/ssd:ParameterBinding/ssd:ParameterValues/ssv:ParameterSet/"
                     "ssv:Parameters/ssv:Parameter[@name='stiffness_mode']/ssv:Integer", NS)
    assert param.get("value") == "1"
    assert len(root.findall("ssd:System/ssd:Connections/ssd:Connection", NS)) == len(sc.connections)
    base = root.find("ssd:DefaultExperiment/ssd:Annotations/ssc:Annotation/osp:Algorithm/osp:FixedStepAlgorithm", NS)
    assert float(base.get("baseStepSize")) == 1e-3
    assert float(root.find("ssd:DefaultExperiment", NS).get("stopTime")) == 0.5


def test_ssd_structure_omsimulator_imports(tmp_path, builtin_fmus):
    """What OMSimulator 3.0's importer needs (issue 10 item 6), checked on the XML alone."""
    sc = scenario("paper_timevarying")
    with zipfile.ZipFile(export_ssp(sc, tmp_path / "system.ssp")) as zf:
        text = zf.read("SystemStructure.ssd").decode()
    root = ET.fromstring(text)
    # It matches prefixed names literally: the prefixes are part of the contract.
    for prefix in ("ssd", "ssc", "ssv", "oms"):
        assert f'xmlns:{prefix}="{NS[prefix]}"' in text
    system = root.find("ssd:System", NS)
    # (a) its fixed-step master on the system, as the first annotation (the only one it reads)
    first = system.find("ssd:Annotations/ssc:Annotation", NS)
    assert first.get("type") == "org.openmodelica"
    master = first.find("oms:Annotations/oms:SimulationInformation/oms:FixedStepMaster", NS)
    assert master.get("description") == "oms-ma" and float(master.get("stepSize")) == sc.experiment.step
    # (b) no String connectors (AeroLoad's and RailExcitation's String parameters are bound ones)
    kinds = [c[0].tag.rsplit("}", 1)[1] for c in system.iterfind("ssd:Elements/ssd:Component/ssd:Connectors/"
                                                                 "ssd:Connector", NS)]
    assert kinds and "String" not in kinds
    # ... and no ssv:String it would reject: String parameters at their start value stay in our annotation
    assert not system.findall(".//ssv:String", NS)
    # (c) only what it accepts at the top level; our annotation kept on the system, after its own
    assert [el.tag.rsplit("}", 1)[1] for el in root] == ["System", "Units", "DefaultExperiment"]
    ours = system.findall("ssd:Annotations/ssc:Annotation", NS)[1]
    assert ours.get("type") == "org.elevator-cosim" and ours.find("ec:Scenario", NS).get("name") == sc.name
    # (d) a system name of its own, and identifiers throughout
    assert system.get("name") != root.get("name")
    names = [root.get("name"), system.get("name")] + [c.get("name") for c in system.iterfind(".//ssd:Component", NS)]
    assert all(re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", n) for n in names)


def test_ssd_model_name_is_an_identifier(tmp_path, builtin_fmus):
    sc = scenario("paper_timevarying")
    sc.name = "paper-run.2"
    ssp = export_ssp(sc, tmp_path / "system.ssp")
    with zipfile.ZipFile(ssp) as zf:
        root = ET.fromstring(zf.read("SystemStructure.ssd"))
    assert root.get("name") == "paper_run_2"
    assert import_ssp(ssp, extract_dir=tmp_path / "x").name == "paper-run.2"


def test_export_warns_what_other_tools_run_differently(tmp_path, builtin_fmus, caplog):
    sc = scenario("paper_timevarying", ["experiment.stop=0.5", "aero.profile=jerk_limited"])
    sc.components[1].step_multiple = 2
    sc.connections[0].factor = 2.0
    export_ssp(sc, tmp_path / "system.ssp")
    text = caplog.text
    assert "gauss-seidel" in text and "StepSizeHint" in text and "LinearTransformation" in text
    assert "String parameters profile" in text  # not at its start value: OMSimulator cannot apply it
    with zipfile.ZipFile(tmp_path / "system.ssp") as zf:
        root = ET.fromstring(zf.read("SystemStructure.ssd"))
    assert root.find(".//ssv:Parameter[@name='profile']/ssv:String", NS).get("value") == "jerk_limited"


def test_import_reads_our_annotation_at_the_top_level_too(tmp_path, builtin_fmus):
    """SSPs exported before OMSimulator support carry it at the SSD's top level."""
    sc = scenario("paper_timevarying")
    ssp = export_ssp(sc, tmp_path / "system.ssp")
    with zipfile.ZipFile(ssp) as zf:
        root = ET.fromstring(zf.read("SystemStructure.ssd"))
    system = root.find("ssd:System", NS)
    annotations = system.find("ssd:Annotations", NS)
    ours = annotations.findall("ssc:Annotation", NS)[1]
    annotations.remove(ours)
    ET.SubElement(root, f"{{{NS['ssd']}}}Annotations").append(ours)
    old = tmp_path / "old"
    old.mkdir()
    (old / "SystemStructure.ssd").write_bytes(ET.tostring(root))
    back = import_ssp(old / "SystemStructure.ssd")
    assert back.name == sc.name and back.experiment.algorithm == "jacobi" and back.outputs == sc.outputs


def test_import_round_trip(tmp_path, builtin_fmus):
    sc = scenario("paper_timevarying", ["experiment.stop=0.5", "dyn.substeps=2"])
    sc.components[1].step_multiple = 2
    sc.connections[0].factor = 2.0
    ssp = export_ssp(sc, tmp_path / "system.ssp")
    back = import_ssp(ssp, extract_dir=tmp_path / "x")
    assert back.name == sc.name
    assert back.experiment == sc.experiment
    assert back.connections == sc.connections
    assert back.outputs == sc.outputs
    for a, b in zip(back.components, sc.components):
        # String parameters at their start value (aero.profile, rail.mode) come back from our annotation
        assert (a.name, a.parameters, a.step_multiple) == (b.name, b.parameters, b.step_multiple)
        assert Path(a.fmu) == (tmp_path / "x" / "resources" / f"{a.name}.fmu").resolve()
    validate_scenario(back)


def compare(ours, theirs, columns):
    for col in columns:
        t, values = theirs[col]
        ours_t = ours["time"].to_numpy()
        rows = np.searchsorted(ours_t, t - 1e-12)
        assert np.allclose(ours_t[rows], t, atol=1e-12), col
        expected = ours[col].to_numpy()[rows]
        scale = max(np.abs(expected).max(), 1e-300)
        np.testing.assert_allclose(values, expected, rtol=0, atol=1e-9 * scale, err_msg=col)


def test_libcosim_runs_exported_paper_ssp_like_us(tmp_path, builtin_fmus):
    pytest.importorskip("libcosimpy")
    sc = scenario("paper_timevarying")
    ssp = export_ssp(sc, tmp_path / "system.ssp")
    theirs = libcosim_run(ssp, list(COMPARED), sc.experiment.stop)
    assert len(theirs["dyn.a_cx"][0]) >= 499
    compare(our_run(sc), theirs, COMPARED)


def test_libcosim_runs_external_c_fmu_ssp_like_us(tmp_path, builtin_fmus, cfd_fmu):
    pytest.importorskip("libcosimpy")
    sc = scenario("external_aero")
    ssp = export_ssp(sc, tmp_path / "system.ssp")
    cols = ["aero.v", "cfd.F_hx", "dyn.a_cx", "dyn.a_cy"]
    compare(our_run(sc), libcosim_run(ssp, cols, sc.experiment.stop), cols)


def test_run_ssp_equals_run_toml(tmp_path, builtin_fmus):
    from elevator_cosim.cli import main

    sc = scenario("paper_timevarying")
    ssp = export_ssp(sc, tmp_path / "system.ssp")
    assert main(["validate", str(ssp)]) == 0
    assert main(["run", str(ssp), "-o", str(tmp_path / "ssp"), "--no-progress"]) == 0
    assert main(["run", str(SCENARIOS / "paper_timevarying.toml"), "-o", str(tmp_path / "toml"), "--no-progress",
                 *sum((["--set", s] for s in SHORT), [])]) == 0
    import pandas as pd

    a = pd.read_csv(tmp_path / "ssp" / "results.csv")
    b = pd.read_csv(tmp_path / "toml" / "results.csv")
    pd.testing.assert_frame_equal(a, b, check_exact=True)


@pytest.mark.parametrize("slow", [
    "aero",
    "rail",
    "dyn",
])
def test_libcosim_multirate_step_size_hint(tmp_path, builtin_fmus, slow):
    pytest.importorskip("libcosimpy")
    sc = scenario("paper_timevarying")
    sc.component(slow).step_multiple = 2
    ssp = export_ssp(sc, tmp_path / "system.ssp")
    cols = ["aero.F_hx", "rail.e_1", "dyn.a_cx"]
    theirs = libcosim_run(ssp, cols, sc.experiment.stop)
    slow_column = next(c for c in cols if c.startswith(slow + "."))
    assert len(theirs[slow_column][0]) == 250  # libcosim honoured the StepSizeHint
    compare(our_run(sc), theirs, cols)
