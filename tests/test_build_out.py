"""``build-fmus --out DIR``: a relative DIR is the current directory, not the package folder."""

from __future__ import annotations

import pytest

from elevator_cosim.cli import main


def test_relative_out_is_handed_on_absolute(tmp_path, capsys, monkeypatch):
    import fmus.build

    seen = []
    monkeypatch.setattr(fmus.build, "build_all", lambda out: seen.append(out) or {})
    monkeypatch.chdir(tmp_path)
    assert main(["build-fmus", "--out", "b1"]) == 0
    assert seen == [tmp_path / "b1"]
    assert f"FMUs in {tmp_path / 'b1'}" in capsys.readouterr().out


@pytest.mark.slow
def test_relative_out_dir_of_the_library_builder_is_the_callers(tmp_path, monkeypatch):
    from pathlib import Path

    from fmus.build import build_fmu

    monkeypatch.chdir(tmp_path)
    path = build_fmu("RailExcitation", Path("b1"))
    assert path == (tmp_path / "b1" / "RailExcitation.fmu") and path.is_file()
