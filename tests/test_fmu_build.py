"""Building the FMUs: validity, modelDescription, staleness, wrapper, unique module names, docs."""

from __future__ import annotations

import shutil
import subprocess
import sys
import textwrap
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from fmus import build
from fmus.build import BUILTIN_FMUS, BuildError, builtin_fmu_path, rewrite_imports
from fmu_chain import open_slave
from fmus.modeldescription import deterministic_guid

pytestmark = pytest.mark.slow


def _model_description(path: Path) -> ET.Element:
    with zipfile.ZipFile(path) as archive:
        return ET.fromstring(archive.read("modelDescription.xml"))


@pytest.mark.parametrize("name", BUILTIN_FMUS)
def test_validate_fmu_reports_no_problems(fmu_paths: dict[str, Path], name: str) -> None:
    assert validate_fmu(str(fmu_paths[name])) == []


@pytest.mark.parametrize("name", BUILTIN_FMUS)
def test_every_variable_has_description_and_reals_have_units(fmu_paths: dict[str, Path], name: str) -> None:
    md = read_model_description(str(fmu_paths[name]))
    units = {u.name for u in md.unitDefinitions}
    for v in md.modelVariables:
        assert v.description, v.name
        if v.type == "Real":
            assert v.unit in units, v.name
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate


def test_units_have_si_base_exponents(fmu_paths: dict[str, Path]) -> None:
    md = read_model_description(str(fmu_paths["ElevatorDynamics"]))
    base = {u.name: u.baseUnit for u in md.unitDefinitions}
    assert (base["N/m"].kg, base["N/m"].m, base["N/m"].s) == (1, 0, -2)
    assert (base["kg.m2"].kg, base["kg.m2"].m) == (1, 2)
    assert (base["rad/s2"].rad, base["rad/s2"].s) == (1, -2)
    unit = {v.name: v.unit for v in md.modelVariables}
    assert unit["E_r"] == "Pa" and unit["c_gf"] == "N.s/m" and unit["k_c7"] == "N/m"


def test_model_structure_dependencies(fmu_paths: dict[str, Path]) -> None:
    # outputs change only in doStep: no direct feedthrough, except the declared z superset
    for name in ("AeroLoad", "ElevatorDynamics"):
        md = read_model_description(str(fmu_paths[name]))
        assert all(u.dependencies == [] for u in md.outputs), name
        outputs = {v.name for v in md.modelVariables if v.causality == "output"}
        assert {u.variable.name for u in md.initialUnknowns} == outputs
    md = read_model_description(str(fmu_paths["RailExcitation"]))
    assert [u.variable.name for u in md.outputs] == [f"e_{i}" for i in range(1, 13)]
    assert all([d.name for d in u.dependencies] == ["z"] for u in md.outputs)


def test_interface_contract_names(fmu_paths: dict[str, Path]) -> None:
    def names(name: str, causality: str) -> list[str]:
        md = read_model_description(str(fmu_paths[name]))
        return [v.name for v in md.modelVariables if v.causality == causality]

    assert names("AeroLoad", "output") == ["v", "z", "a_z", "F_hx", "F_hy", "M_pm", "M_ym", "M_rm"]
    assert names("AeroLoad", "input") == []
    assert names("RailExcitation", "input") == ["z"]
    assert names("ElevatorDynamics", "input") == (
        ["F_hx", "F_hy", "M_pm", "M_ym", "M_rm"] + [f"e_{i}" for i in range(1, 13)])
    dyn_out = names("ElevatorDynamics", "output")
    assert dyn_out[:10] == ["a_cx", "a_cy", "alpha_x", "alpha_y", "alpha_z",
                            "x_cf", "y_cf", "theta_x", "theta_y", "theta_z"]
    assert dyn_out[10:] == [f"f_c{i}" for i in range(1, 13)] + [f"k_c{i}" for i in range(1, 13)]
    for p in ("m_cf", "J_x", "F_pre", "beta", "gamma", "stiffness_mode", "substeps"):
        assert p in names("ElevatorDynamics", "parameter")
    for p in ("sigma", "seed", "sg_window", "sg_polyorder", "mode", "sample_interval",
              "sample_spacing", "shoe_spacing", "profile_file"):
        assert p in names("RailExcitation", "parameter")


def test_defaults_come_from_components(fmu_paths: dict[str, Path]) -> None:
    from components.params import DEFAULT_PARAMS

    md = read_model_description(str(fmu_paths["ElevatorDynamics"]))
    start = {v.name: v.start for v in md.modelVariables}
    for name, value in DEFAULT_PARAMS.as_dict().items():
        assert float(start[name]) == value, name
    assert start["substeps"] == "1"


def test_version_and_hash_recorded(fmu_paths: dict[str, Path]) -> None:
    root = _model_description(fmu_paths["AeroLoad"])
    record = root.find("VendorAnnotations/Tool[@name='elevator-cosim']/Build")
    assert record.get("version") == build.project_version()
    assert record.get("sourceHash") == build.source_hash()
    assert root.get("generationTool").startswith(f"elevator-cosim {build.project_version()}")
    info = build.read_fmu_build_info(fmu_paths["AeroLoad"])
    assert info["source_hash"] == build.source_hash()
    assert info["module_prefix"] == build.module_prefix("AeroLoad", build.source_hash())
    # same sources -> same GUID
    assert root.get("guid") == deterministic_guid("AeroLoad", build.source_hash())


def test_bundled_modules_are_unique_per_fmu(fmu_paths: dict[str, Path]) -> None:
    prefixes = set()
    for name, path in fmu_paths.items():
        with zipfile.ZipFile(path) as archive:
            files = archive.namelist()
            module = archive.read("resources/slavemodule.txt").decode().strip()
        prefix = build.module_prefix(name, build.source_hash())
        assert module == prefix
        assert f"resources/{prefix}_components/dynamics.py" in files
        assert f"resources/{prefix}_runtime.py" in files
        assert not any(f.startswith("resources/components/") for f in files)
        prefixes.add(prefix)
    assert len(prefixes) == 3


def test_builtin_fmu_path_rebuilds_only_when_stale(tmp_path: Path, fmu_paths: dict[str, Path]) -> None:
    path = fmu_paths["AeroLoad"]
    before = path.stat().st_mtime_ns
    assert builtin_fmu_path("AeroLoad", path.parent) == path
    assert path.stat().st_mtime_ns == before
    # an FMU recorded with another source hash is stale and rebuilt
    stale = tmp_path / "AeroLoad.fmu"
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(stale, "w") as dst:
        for item in src.namelist():
            data = src.read(item)
            if item.endswith("elevcosim_build.json"):
                data = data.replace(build.source_hash().encode(), b"0" * 64)
            dst.writestr(item, data)
    assert build.is_stale(stale)
    builtin_fmu_path("AeroLoad", tmp_path)
    assert not build.is_stale(stale)


def test_unknown_builtin_name_is_refused() -> None:
    with pytest.raises(ValueError, match="unknown built-in FMU"):
        builtin_fmu_path("Nope")


def test_default_build_dir_in_checkout() -> None:
    root = Path(build.__file__).resolve().parents[1]
    assert build.default_build_dir() == root / "build" / "fmus"


def test_wrapper_binary_replaces_the_platform_library(tmp_path: Path) -> None:
    wrapper = tmp_path / "wrapper.so"
    wrapper.write_bytes(b"\x7fELF replacement wrapper")
    fmu = build.build_fmu("AeroLoad", tmp_path / "out", wrapper_binary=wrapper)
    with zipfile.ZipFile(fmu) as archive:
        assert archive.read("binaries/linux64/AeroLoad.so") == wrapper.read_bytes()


def test_rewrite_imports() -> None:
    source = textwrap.dedent("""\
        from components.aero import AeroLoad
        from components import params
        import components.rail as rail
        from fmus._runtime import AdapterSlave
        import componentsx
        """)
    out = rewrite_imports(source, {"components": "_u_components", "fmus._runtime": "_u_runtime"})
    assert "from _u_components.aero import AeroLoad" in out
    assert "from _u_components import params" in out
    assert "import _u_components.rail as rail" in out
    assert "from _u_runtime import AdapterSlave" in out
    assert "import componentsx" in out
    with pytest.raises(BuildError):
        rewrite_imports("import components.rail\n", {"components": "_u_components"})


def _helper_fmu(tmp_path: Path, label: str, value: float) -> Path:
    """An FMU from a script named ``slave.py`` with a helper package ``helper`` (VALUE = value)."""
    src = tmp_path / f"src_{label}"
    (src / "helper").mkdir(parents=True)
    (src / "helper" / "__init__.py").write_text(f"VALUE = {value!r}\n")
    (src / "slave.py").write_text(textwrap.dedent("""\
        from fmus._runtime import AdapterSlave, real_output
        from helper import VALUE


        class Probe(AdapterSlave):
            FMU_NAME = "Probe"

            @classmethod
            def variable_specs(cls):
                return (real_output("y", "1", "the helper's VALUE"),)

            def _initialize(self):
                self.values["y"] = VALUE

            def _step(self, current_time, step_size):
                self.values["y"] = VALUE
        """))
    return build.build_python_fmu(src / "slave.py", "Probe", tmp_path / f"fmu_{label}",
                                  helper_packages={"helper": src / "helper"})


def test_same_script_name_different_helpers_do_not_collide(tmp_path: Path) -> None:
    """pythonfmu defect 4: each FMU must use its own bundled helper in one process."""
    fmu_a, fmu_b = _helper_fmu(tmp_path, "a", 1.5), _helper_fmu(tmp_path, "b", 2.5)
    values = []
    slaves = [open_slave(fmu_a, "a"), open_slave(fmu_b, "b")]
    try:
        for slave in slaves:
            slave.fmu.setupExperiment(startTime=0.0)
            slave.fmu.enterInitializationMode()
            slave.fmu.exitInitializationMode()
            slave.fmu.doStep(0.0, 0.1)
            values.append(slave.get_real(["y"])[0])
    finally:
        for slave in slaves:
            slave.close()
    assert values == [1.5, 2.5]


def test_interface_doc_is_up_to_date(fmu_paths: dict[str, Path]) -> None:
    expected = build.interface_markdown(fmu_paths)
    assert build.DOC_PATH.read_text(encoding="utf-8") == expected, (
        "docs/fmu-interface.md is stale: run `python -m fmus.build --write-doc`")


def test_build_after_loading_an_fmu_whose_folder_is_gone(tmp_path: Path, fmu_paths: dict[str, Path]) -> None:
    """The host imported pythonfmu from an FMU's (deleted) resources: the build must not use it."""
    script = textwrap.dedent(f"""\
        import shutil, sys, zipfile
        sys.path.insert(0, {str(Path(build.__file__).parents[1])!r})
        from fmpy import simulate_fmu, extract
        unzipdir = str(extract({str(fmu_paths["AeroLoad"])!r}))
        simulate_fmu(unzipdir, stop_time=0.01, step_size=1e-3)
        import pythonfmu
        assert pythonfmu.__file__.startswith(unzipdir), pythonfmu.__file__
        shutil.rmtree(unzipdir)
        from fmus.build import build_fmu
        fmu = build_fmu("AeroLoad", {str(tmp_path)!r})
        assert "binaries/linux64/AeroLoad.so" in zipfile.ZipFile(fmu).namelist()
        print("ok", flush=True)
        """)
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                            cwd=tmp_path, timeout=300)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip().endswith("ok")


# ---------------------------------------------------------------------- wrapper binary, reproducibility
def test_same_sources_give_byte_identical_fmus(tmp_path: Path, fmu_paths: dict[str, Path]) -> None:
    """Fixed member order and timestamps, no generation date, a deterministic compile."""
    again = build.build_fmu("AeroLoad", tmp_path / "again")
    assert again.read_bytes() == fmu_paths["AeroLoad"].read_bytes()
    with zipfile.ZipFile(again) as archive:
        infos = archive.infolist()
        assert {i.date_time for i in infos} == {(1980, 1, 1, 0, 0, 0)}
        assert infos[0].filename == "modelDescription.xml"
        assert [i.filename for i in infos[1:]] == sorted(i.filename for i in infos[1:])
        assert b"generationDateAndTime" not in archive.read("modelDescription.xml")


@pytest.mark.parametrize("name", BUILTIN_FMUS)
def test_fmus_carry_our_wrapper_and_its_record(fmu_paths: dict[str, Path], name: str) -> None:
    import json

    from fmus import wrapper

    with zipfile.ZipFile(fmu_paths[name]) as archive:
        names = archive.namelist()
        record = json.loads(archive.read(f"resources/{wrapper.RECORD_FILE}"))
        binary = archive.read(f"binaries/linux64/{name}.so")
    assert [n for n in names if n.startswith("binaries/")] == [f"binaries/linux64/{name}.so"]
    assert f"resources/{record['bridge_module']}.py" in names
    assert record["model_identifier"] == name and record["requires"] == ["numpy", "scipy"]
    assert record["python_version"] == f"{sys.version_info[0]}.{sys.version_info[1]}"

@pytest.mark.skipif(shutil.which("readelf") is None, reason="readelf (binutils) is not installed")
def test_wrapper_binary_does_not_link_libpython(fmu_paths: dict[str, Path], tmp_path: Path) -> None:
    with zipfile.ZipFile(fmu_paths["AeroLoad"]) as archive:
        archive.extract("binaries/linux64/AeroLoad.so", tmp_path)
    dynamic = subprocess.run(["readelf", "-d", str(tmp_path / "binaries/linux64/AeroLoad.so")],
                             capture_output=True, text=True, check=True).stdout
    needed = [line for line in dynamic.splitlines() if "(NEEDED)" in line]
    assert needed and not any("libpython" in line for line in needed), needed


def test_missing_c_compiler_is_one_clear_build_error(tmp_path: Path, monkeypatch) -> None:
    from fmus import wrapper

    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setenv("PATH", str(tmp_path))  # no cc, no gcc
    with pytest.raises(BuildError, match=r"no C compiler found.*apt-get install gcc"):
        wrapper.compile_wrapper(tmp_path / "w.so")
    monkeypatch.setenv("CC", str(tmp_path / "not-a-compiler"))
    with pytest.raises(BuildError, match="apt-get install gcc"):
        wrapper.compile_wrapper(tmp_path / "w.so")
