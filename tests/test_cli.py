"""The ``elevator-cosim`` command line: exit codes, one-line errors without tracebacks,
the run artefacts, failure handling, inspect/export-ssp/build-fmus/paper."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pandas as pd
import pytest

from cosim.cli import main
from cosim.scenario import ScenarioError, load_scenario
from test_scenario import BASE, ERROR_CASES, PHASE_B_CASES, SINK_VARS, SRC_VARS, _md

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
SHIPPED = sorted(SCENARIOS.glob("*.toml"))


def cli(capsys, *args: str) -> tuple[int, str, str]:
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


# ----------------------------------------------------------------------------- validate


@pytest.mark.parametrize("path", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_validate_shipped_scenarios_ok(capsys, builtin_fmus, cfd_fmu, path):
    code, out, err = cli(capsys, "validate", str(path))
    assert code == 0, err
    assert out.startswith("OK: ")
    assert "WARNING" not in err  # every input of the shipped systems is connected


@pytest.mark.parametrize("old,new,key,words", ERROR_CASES, ids=[c[2] + ":" + c[1][:20] for c in ERROR_CASES])
def test_every_data_error_exits_2_with_key_and_no_traceback(tmp_path, capsys, old, new, key, words):
    path = tmp_path / "bad.toml"
    path.write_text(BASE.replace(old, new, 1))
    code, out, err = cli(capsys, "validate", str(path))
    assert code == 2
    assert key in err and words in err and str(path) in err
    assert "Traceback" not in err and out == ""


@pytest.fixture
def fake_fmu_dir(tmp_path) -> Path:
    """Description-only FMUs at tmp/fmus/{Src,Sink}.fmu (phase b needs no binaries)."""
    folder = tmp_path / "fmus"
    folder.mkdir()
    for name, variables in (("Src", SRC_VARS), ("Sink", SINK_VARS)):
        with zipfile.ZipFile(folder / f"{name}.fmu", "w") as zf:
            zf.writestr("modelDescription.xml", _md(name, variables))
    return folder


@pytest.mark.parametrize("old,new,words", [c for c in PHASE_B_CASES if "builtin" not in c[1]],
                         ids=[c[2] for c in PHASE_B_CASES if "builtin" not in c[1]])
def test_every_fmu_check_error_exits_2(tmp_path, capsys, fake_fmu_dir, old, new, words):
    text = BASE.replace('"builtin:Src"', '"fmus/Src.fmu"').replace('"builtin:Sink"', '"fmus/Sink.fmu"')
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(old, new, 1))
    code, out, err = cli(capsys, "validate", str(path))
    assert code == 2
    assert words in err and "Traceback" not in err


def test_unconnected_input_is_a_warning_not_an_error(tmp_path, capsys, fake_fmu_dir):
    text = BASE.replace('"builtin:Src"', '"fmus/Src.fmu"').replace('"builtin:Sink"', '"fmus/Sink.fmu"')
    path = tmp_path / "ok.toml"
    path.write_text(text)
    code, out, err = cli(capsys, "validate", str(path))
    assert code == 0 and out.startswith("OK")
    assert "WARNING" in err and "dyn.spare is not connected" in err


def test_missing_file_exits_2(capsys, tmp_path):
    code, out, err = cli(capsys, "validate", str(tmp_path / "nope.toml"))
    assert code == 2 and "no such scenario file" in err and "Traceback" not in err
    code, out, err = cli(capsys, "inspect", str(tmp_path / "nope.fmu"))
    assert code == 2 and "no such FMU" in err


def test_bad_set_exits_2(capsys, tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(BASE)
    code, _, err = cli(capsys, "validate", str(path), "--set", "wing.C_hx=2")
    assert code == 2 and "unknown component 'wing'" in err


def test_debug_shows_the_exception(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(BASE.replace("step = 1e-3", "step = 0.0"))
    with pytest.raises(ScenarioError):
        main(["validate", str(path), "--debug"])
    with pytest.raises(ScenarioError):
        main(["--debug", "validate", str(path)])


def test_subprocess_error_is_one_line_without_traceback(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(BASE.replace("step_multiple = 2", "step_multiple = 0"))
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-m", "cosim.cli", "validate", str(path)], capture_output=True,
                          text=True, env=env, cwd=tmp_path, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    line = path.read_text().splitlines().index("step_multiple = 0") + 1
    assert len(lines) == 1 and f"bad.toml:{line}: components.dyn.step_multiple" in lines[0]
    assert "Traceback" not in proc.stderr
    proc = subprocess.run([sys.executable, "-m", "cosim.cli", "run", "missing.toml"], capture_output=True,
                          text=True, env=env, cwd=tmp_path, timeout=120)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr


# ----------------------------------------------------------------------------- run


def test_run_writes_results_scenario_and_manifest(tmp_path, capsys, builtin_fmus):
    out_dir = tmp_path / "out"
    code, out, err = cli(capsys, "run", str(SCENARIOS / "paper_timevarying.toml"), "-o", str(out_dir),
                         "--set", "experiment.stop=0.2", "--set", "rail.seed=7", "--no-progress")
    assert code == 0, err
    df = pd.read_csv(out_dir / "results.csv")
    assert list(df.columns[:2]) == ["time", "aero.v"] and "dyn.k_c12" in df.columns
    assert len(df) == 201 and df["time"].iloc[-1] == pytest.approx(0.2)
    resolved = load_scenario(out_dir / "scenario.toml")
    assert resolved.experiment.stop == 0.2
    assert resolved.component("rail").parameters["seed"] == 7
    assert len(resolved.connections) == 18
    manifest = json.loads((out_dir / "manifest.json").read_text())
    assert manifest["status"] == "ok" and manifest["rows"] == 201
    assert manifest["seeds"] == {"rail.seed": 7}
    assert manifest["experiment"]["steps"] == 200
    assert set(manifest["versions"]) >= {"numpy", "scipy", "fmpy", "pythonfmu", "elevator-cosim"}
    import hashlib

    dyn = manifest["fmus"]["dyn"]
    assert dyn["sha256"] == hashlib.sha256(Path(dyn["path"]).read_bytes()).hexdigest()
    assert manifest["wall_time_s"] > 0
    assert "peak |dyn.a_cx|" in out and "k_c range" in out
    assert (out_dir / "results.png").stat().st_size > 10_000 and "figure:" in out


def test_run_default_output_dir(tmp_path, capsys, builtin_fmus, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, _, err = cli(capsys, "run", str(SCENARIOS / "paper_fixed.toml"), "--set", "experiment.stop=0.01",
                       "--no-progress")
    assert code == 0, err
    assert (tmp_path / "results" / "paper_fixed" / "results.csv").is_file()


FAILING = """\
name = "failing"
[experiment]
stop = 1.0
step = 1e-3
[[components]]
name = "aero"
fmu = "builtin:AeroLoad"
[[components]]
name = "cfd"
fmu = "{cfd}"
[components.parameters]
fail_at = 0.3
[connections]
"aero.v" = "cfd.v"
"""


def test_failing_fmu_exits_1_and_keeps_results(tmp_path, capsys, builtin_fmus, cfd_fmu):
    path = tmp_path / "failing.toml"
    path.write_text(FAILING.format(cfd=cfd_fmu))
    code, out, err = cli(capsys, "run", str(path), "-o", str(tmp_path / "out"), "--no-progress")
    assert code == 1
    assert "run failed" in err and "cfd" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1 and "requested failure at t = 0.3" in err
    df = pd.read_csv(tmp_path / "out" / "results.csv")
    assert 0.25 < df["time"].iloc[-1] < 0.3 + 1e-9
    assert df["cfd.F_hx"].iloc[-1] > 0
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert manifest["status"].startswith("failed") and manifest["rows"] == len(df)


def test_run_with_progress_bar_on_a_terminal(tmp_path, capsys, builtin_fmus, monkeypatch):
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    code, _, err = cli(capsys, "run", str(SCENARIOS / "paper_fixed.toml"), "-o", str(tmp_path),
                       "--set", "experiment.stop=0.05")
    assert code == 0
    assert "step" in err  # tqdm wrote its bar to stderr


# ----------------------------------------------------------------------------- other commands


def test_inspect_lists_variables(capsys, cfd_fmu):
    code, out, _ = cli(capsys, "inspect", str(cfd_fmu))
    assert code == 0
    assert "CfdSurrogate  (FMI 2.0, co-simulation)" in out
    row = next(line for line in out.splitlines() if line.startswith("F_hx"))
    assert row.split()[:5] == ["F_hx", "output", "continuous", "Real", "N"]
    row = next(line for line in out.splitlines() if line.startswith("rho"))
    assert "1.225" in row and "Air density" in row


def test_export_ssp(tmp_path, capsys, builtin_fmus):
    target = tmp_path / "sub" / "system.ssp"
    code, out, err = cli(capsys, "export-ssp", str(SCENARIOS / "paper_fixed.toml"), "-o", str(target))
    assert code == 0, err
    with zipfile.ZipFile(target) as zf:
        assert "SystemStructure.ssd" in zf.namelist()


def test_build_fmus(tmp_path, capsys):
    pytest.importorskip("fmus.build")
    code, out, err = cli(capsys, "build-fmus", "--out", str(tmp_path))
    assert code == 0, err
    assert {p.name for p in tmp_path.glob("*.fmu")} == {"AeroLoad.fmu", "RailExcitation.fmu",
                                                       "ElevatorDynamics.fmu"}


# The paper command (ensemble study) is tested in test_paper_study.py and test_engine.py.


def test_ctrl_c_exits_130_and_keeps_results(tmp_path, capsys, builtin_fmus, monkeypatch):
    import cosim.cli as cli_module

    def interrupt(self, step, total):
        if step >= total // 2:
            raise KeyboardInterrupt

    monkeypatch.setattr(cli_module._Progress, "__call__", interrupt)
    code, _, err = cli(capsys, "run", str(SCENARIOS / "paper_fixed.toml"), "-o", str(tmp_path),
                       "--set", "experiment.stop=0.2")
    assert code == 130 and "interrupted" in err and "Traceback" not in err
    df = pd.read_csv(tmp_path / "results.csv")
    assert 0.05 < df["time"].iloc[-1] < 0.2
    assert json.loads((tmp_path / "manifest.json").read_text())["status"] == "interrupted"


def test_documented_example_validates(tmp_path, capsys, builtin_fmus):
    doc = (ROOT / "docs" / "scenario-format.md").read_text()
    example = doc.split("```toml\n", 1)[1].split("```", 1)[0]
    path = tmp_path / "example.toml"
    path.write_text(example)
    code, out, err = cli(capsys, "validate", str(path))
    assert code == 0, err
    assert "1 events" in out


def test_resolved_scenario_reruns_identically(tmp_path, capsys, builtin_fmus, cfd_fmu):
    first, second = tmp_path / "a", tmp_path / "b"
    args = ["--set", "experiment.stop=0.1", "--no-progress"]
    assert cli(capsys, "run", str(SCENARIOS / "external_aero.toml"), "-o", str(first), *args)[0] == 0
    assert cli(capsys, "run", str(first / "scenario.toml"), "-o", str(second), "--no-progress")[0] == 0
    pd.testing.assert_frame_equal(pd.read_csv(first / "results.csv"), pd.read_csv(second / "results.csv"),
                                  check_exact=True)
    assert (first / "scenario.toml").read_text().split("\n", 1)[1] == \
        (second / "scenario.toml").read_text().split("\n", 1)[1]


def test_unexpected_error_is_one_line_without_traceback(capsys, monkeypatch):
    import cosim.cli as cli_module

    def boom(args):
        raise RuntimeError("Newmark Newton iteration did not converge\nat step 12")

    build_parser = cli_module.build_parser  # subcommands bind their function at build time
    monkeypatch.setattr(cli_module, "build_parser", lambda: _rebind(build_parser(), boom))
    code, out, err = cli(capsys, "validate", "x.toml")
    assert code == 1
    assert err.count("\n") == 1 and "internal error: RuntimeError: Newmark Newton" in err
    assert "Traceback" not in err


def _rebind(parser, func):
    for action in parser._subparsers._group_actions:
        for sub in action.choices.values():
            sub.set_defaults(func=func)
    return parser


def test_sweep_command(tmp_path, capsys):
    code, out, err = cli(capsys, "sweep", "F_pre", "30", "40", "-o", str(tmp_path), "--stop", "2",
                         "--step", "2e-3", "--no-progress")
    assert code == 0, err
    frame = pd.read_csv(tmp_path / "sweep.csv", index_col=0)
    assert list(frame.index) == [30.0, 40.0]
    # a higher preload stiffens every contact (Hertz: k_c grows with F)
    assert frame.loc[40.0, "k_c_min"] > frame.loc[30.0, "k_c_min"]
    assert (tmp_path / "sweep.png").stat().st_size > 10_000
    code, _, err = cli(capsys, "sweep", "mass", "1")
    assert code == 2 and "unknown sweep parameter 'mass'" in err
