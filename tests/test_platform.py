"""``validate`` refuses an FMU that cannot run here: no binary for this platform, an unreadable modelDescription."""

from __future__ import annotations

import zipfile
from pathlib import Path

import pytest

from cosim.description import binary_path, describe, platform_problem
from elevator_cosim.cli import main

MD = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="WinOnly" guid="{win-only}">
  <CoSimulation modelIdentifier="WinOnly"/>
  <ModelVariables>
    <ScalarVariable name="y" valueReference="0" causality="output" variability="continuous" initial="exact">
      <Real start="1.0"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure><Outputs><Unknown index="1" dependencies=""/></Outputs></ModelStructure>
</fmiModelDescription>
"""


def _fmu(path: Path, members: dict[str, bytes | str]) -> Path:
    with zipfile.ZipFile(path, "w") as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    return path


def _scenario(folder: Path, fmu: str) -> Path:
    path = folder / "s.toml"
    path.write_text(f'name = "s"\n[experiment]\nstop = 1.0\nstep = 0.1\n[[components]]\nname = "w"\nfmu = "{fmu}"\n')
    return path


def _cli(capsys, *args: str) -> tuple[int, str, str]:
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def test_binary_path_is_this_platforms_shared_library():
    import fmpy

    assert binary_path("M", "linux64") == "binaries/linux64/M.so"
    assert binary_path("M", "win64") == "binaries/win64/M.dll"
    assert binary_path("M").startswith(f"binaries/{fmpy.platform}/M")


def test_win64_only_fmu_is_refused_by_validate_and_run_naming_its_platforms(tmp_path, capsys):
    _fmu(tmp_path / "WinOnly.fmu", {"modelDescription.xml": MD, "binaries/win64/WinOnly.dll": b"MZ dummy"})
    assert "win64" in platform_problem(describe(tmp_path / "WinOnly.fmu"))
    scenario = _scenario(tmp_path, "WinOnly.fmu")
    for args in (["validate", str(scenario)], ["run", str(scenario), "-o", str(tmp_path / "out"), "--no-plot"]):
        code, out, err = _cli(capsys, *args)
        lines = err.strip().splitlines()
        assert code == 2 and len(lines) == 1, err
        assert "no binary for this platform" in lines[0] and "binaries for: win64" in lines[0]
    assert not (tmp_path / "out").exists()  # refused before anything is written


def test_a_binary_under_another_name_is_refused_too(tmp_path):
    path = _fmu(tmp_path / "WinOnly.fmu", {"modelDescription.xml": MD, "binaries/linux64/Other.so": b""})
    assert "binaries/linux64/WinOnly.so" in platform_problem(describe(path))


def test_the_right_binary_passes(tmp_path):
    path = _fmu(tmp_path / "WinOnly.fmu", {"modelDescription.xml": MD, binary_path("WinOnly"): b""})
    assert platform_problem(describe(path)) is None


@pytest.mark.parametrize("members, words", [
    ({"modelDescription.xml": "<fmiModelDescription fmiVersion='2.0' <broken"}, "cannot read modelDescription"),
    ({"binaries/linux64/WinOnly.so": b""}, "cannot read modelDescription"),
])
def test_unreadable_model_description_exits_2_in_one_line(tmp_path, capsys, members, words):
    _fmu(tmp_path / "WinOnly.fmu", members)
    code, out, err = _cli(capsys, "validate", str(_scenario(tmp_path, "WinOnly.fmu")))
    assert code == 2 and len(err.strip().splitlines()) == 1 and words in err, err


def test_an_fmi3_fmu_needs_its_platform_tuple_folder():
    import fmpy

    assert binary_path("M", fmi_version="3.0") == f"binaries/{fmpy.platform_tuple}/M.so"
