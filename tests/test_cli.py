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

from elevator_cosim.cli import main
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
    """Description-only FMUs at tmp/fmus/{Src,Sink}.fmu (phase b needs only an empty binary)."""
    folder = tmp_path / "fmus"
    folder.mkdir()
    for name, variables in (("Src", SRC_VARS), ("Sink", SINK_VARS)):
        with zipfile.ZipFile(folder / f"{name}.fmu", "w") as zf:
            zf.writestr("modelDescription.xml", _md(name, variables))
            zf.writestr(f"binaries/linux64/{name}.so", b"")  # never loaded: validate checks it is there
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


def test_exit_without_teardown_keeps_the_output_and_the_code():
    """run's process ends by os._exit: what it printed (block-buffered into a pipe) is still flushed."""
    from elevator_cosim.cli import COMMANDS

    assert not COMMANDS["run"].teardown and COMMANDS["validate"].teardown
    code = ("import sys\nfrom elevator_cosim import cli\ncli._exit_without_teardown = True\n"
            "print('x' * 5000, end='')\nsys.stderr.write('line\\n')\ncli.exit_quietly(3)\n")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}  # stdout into a pipe: block-buffered
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, env=env, timeout=60)
    assert (proc.returncode, proc.stdout, proc.stderr) == (3, "x" * 5000, "line\n")


@pytest.mark.slow  # two fresh interpreters importing the CLI (~2 s each)
def test_subprocess_error_is_one_line_without_traceback(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(BASE.replace("step_multiple = 2", "step_multiple = 0"))
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-m", "elevator_cosim.cli", "validate", str(path)], capture_output=True,
                          text=True, env=env, cwd=tmp_path, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    line = path.read_text().splitlines().index("step_multiple = 0") + 1
    assert len(lines) == 1 and f"bad.toml:{line}: components.dyn.step_multiple" in lines[0]
    assert "Traceback" not in proc.stderr
    proc = subprocess.run([sys.executable, "-m", "elevator_cosim.cli", "run", "missing.toml"], capture_output=True,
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
    from cosim import kernel

    assert manifest["master_loop"]["step_kernel"] is (kernel.enabled_by_environment() and kernel.library() is not None)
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
    lines = err.strip().splitlines()  # where the rows go (said at the start), then the one error line
    assert len(lines) == 2 and lines[0].startswith("elevator-cosim: rows go to ")
    assert "requested failure at t = 0.3" in lines[1]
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


@pytest.mark.slow
def test_build_fmus(tmp_path, capsys):
    code, out, err = cli(capsys, "build-fmus", "--out", str(tmp_path))
    assert code == 0, err
    assert {p.name for p in tmp_path.glob("*.fmu")} == {"AeroLoad.fmu", "RailExcitation.fmu",
                                                       "ElevatorDynamics.fmu"}


# The paper command (ensemble study) is tested in test_paper_study.py and test_engine.py.


def test_ctrl_c_exits_130_and_keeps_results(tmp_path, capsys, builtin_fmus, monkeypatch):
    import elevator_cosim.cli as cli_module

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
    import elevator_cosim.cli as cli_module

    def boom(args):
        raise RuntimeError("Newmark Newton iteration did not converge\nat step 12")

    build_parser = cli_module.build_parser  # subcommands bind their function at build time
    monkeypatch.setattr(cli_module, "build_parser", lambda: _rebind(build_parser(), boom))
    code, out, err = cli(capsys, "validate", "x.toml")
    assert code == 3
    assert err.count("\n") == 1 and "internal error: RuntimeError: Newmark Newton" in err
    assert "please report" in err
    assert "Traceback" not in err


def _rebind(parser, func):
    for action in parser._subparsers._group_actions:
        for sub in action.choices.values():
            sub.set_defaults(func=func)
    return parser


@pytest.mark.slow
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


# ----------------------------------------------------------------------------- the broken-scenario corpus

BROKEN = sorted((ROOT / "tests" / "broken").glob("*.toml"))


def _expectation(path: Path) -> tuple[str, bool]:
    lines = path.read_text().splitlines()
    return lines[0].removeprefix("# expect: "), "# builtin" in lines[:3]


@pytest.fixture
def corpus_dir(tmp_path) -> Path:
    """tmp/ with description-only fake FMUs in fmus/ and a non-FMU file fmus/NotAnFmu.fmu."""
    from fmu_sources.fake import fake_fmus

    fake_fmus(tmp_path / "fmus")
    (tmp_path / "fmus" / "NotAnFmu.fmu").write_text("not a zip archive")
    return tmp_path


def _refused_alike(capsys, path: Path, out_dir: Path, words: str) -> None:
    messages = []
    for args in (["validate", str(path)], ["run", str(path), "-o", str(out_dir), "--no-progress"]):
        code, out, err = cli(capsys, *args)
        assert code == 2, (args, err)
        lines = err.strip().splitlines()
        assert len(lines) == 1, err
        assert words in lines[0] and str(path) in lines[0], lines[0]
        assert "Traceback" not in err and out == ""
        messages.append(lines[0])
    assert messages[0] == messages[1]  # validate is exactly what run checks before its first step
    assert not out_dir.exists()


@pytest.mark.parametrize("path", [p for p in BROKEN if not _expectation(p)[1]], ids=lambda p: p.stem)
def test_broken_scenario_refused_by_validate_and_run_alike(capsys, corpus_dir, path):
    words, _ = _expectation(path)
    target = corpus_dir / path.name
    target.write_text(path.read_text())
    _refused_alike(capsys, target, corpus_dir / "out", words)


@pytest.mark.slow
@pytest.mark.parametrize("path", [p for p in BROKEN if _expectation(p)[1]], ids=lambda p: p.stem)
def test_broken_builtin_scenario_refused_by_validate_and_run_alike(capsys, tmp_path, builtin_fmus, path):
    words, _ = _expectation(path)
    _refused_alike(capsys, path, tmp_path / "out", words)


def test_binary_scenario_names_the_file(capsys, tmp_path):
    path = tmp_path / "image.toml"
    path.write_bytes(b"\x89PNG\r\n\x1a\n\x00\xff\xfe")
    _refused_alike(capsys, path, tmp_path / "out", "not a TOML text file")


def test_validate_labels_its_time_estimate_a_rough_prior(capsys, corpus_dir):
    path = corpus_dir / "long.toml"
    path.write_text('name = "long"\n[experiment]\nstop = 1e4\nstep = 1e-3\n[outputs]\ninterval = 1.0\n'
                    '[[components]]\nname = "r"\nfmu = "fmus/Ramp.fmu"\n')
    code, out, err = cli(capsys, "validate", str(path))
    assert code == 0 and "roughly" in out and "rough prior" in out and "note" not in out
    # the prior never refuses: `run --time-limit` measures (tests/test_time_limit.py)
    code, out, err = cli(capsys, "validate", str(path), "--time-limit", "60")
    assert code == 0 and "prior exceeds --time-limit 60 s" in out


@pytest.mark.parametrize("option", ["-o", "--out"])
def test_output_path_on_a_file_exits_2(capsys, corpus_dir, option):
    a_file = corpus_dir / "file.txt"
    a_file.write_text("x")
    scenario = corpus_dir / "ok.toml"
    scenario.write_text('name = "ok"\n[experiment]\nstop = 1.0\nstep = 0.1\n[[components]]\nname = "r"\n'
                        'fmu = "fmus/Ramp.fmu"\n')
    args = ["run", str(scenario), "-o", str(a_file)] if option == "-o" else ["build-fmus", "--out", str(a_file)]
    code, out, err = cli(capsys, *args)
    assert code == 2 and "is a file, not a folder" in err and len(err.strip().splitlines()) == 1
    assert a_file.read_text() == "x"


def test_run_refuses_a_folder_that_holds_no_run(capsys, corpus_dir):
    scenario = corpus_dir / "ok.toml"
    scenario.write_text('name = "ok"\n[experiment]\nstop = 1.0\nstep = 0.1\n[[components]]\nname = "r"\n'
                        'fmu = "fmus/Ramp.fmu"\n')
    (corpus_dir / "mine").mkdir()
    (corpus_dir / "mine" / "notes.txt").write_text("keep me")
    code, _, err = cli(capsys, "run", str(scenario), "-o", str(corpus_dir / "mine"))
    assert code == 2 and "holds no earlier run" in err
    assert (corpus_dir / "mine" / "notes.txt").read_text() == "keep me"


def test_inspect_a_non_fmu_exits_2(capsys, corpus_dir):
    code, out, err = cli(capsys, "inspect", str(corpus_dir / "fmus" / "NotAnFmu.fmu"))
    assert code == 2 and "not an FMU" in err and len(err.strip().splitlines()) == 1


@pytest.mark.slow
def test_inspect_shows_declared_ranges(capsys, builtin_fmus):
    code, out, _ = cli(capsys, "inspect", str(builtin_fmus["RailExcitation"]))
    assert code == 0
    assert "{time, position, measured}" in next(line for line in out.splitlines() if line.startswith("mode "))
    assert "[1, 1001] + 2 rules" in next(line for line in out.splitlines() if line.startswith("sg_window "))


# ----------------------------------------------------------------------------- failure policy: folders, Ctrl-C


def test_refused_run_leaves_the_previous_folder_as_it_was(tmp_path, capsys, builtin_fmus):
    out_dir = tmp_path / "out"
    good = ["run", str(SCENARIOS / "paper_fixed.toml"), "-o", str(out_dir), "--no-progress", "--no-plot",
            "--set", "experiment.stop=0.02"]
    assert cli(capsys, *good)[0] == 0
    before = {p.name: p.read_bytes() for p in out_dir.iterdir()}
    for bad in (["--set", "dyn.stiffness_mode=7"], ["--set", "rail.mode=timee"], ["--set", "experiment.stop=1e9"]):
        code, _, err = cli(capsys, *good, *bad)
        assert code == 2, err
        assert {p.name: p.read_bytes() for p in out_dir.iterdir()} == before
    assert json.loads(before["manifest.json"])["status"] == "ok"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".out.")]  # no staging folder left


def test_rerun_replaces_the_folder_completely(tmp_path, capsys, builtin_fmus):
    out_dir = tmp_path / "out"
    args = ["run", str(SCENARIOS / "paper_fixed.toml"), "-o", str(out_dir), "--no-progress",
            "--set", "experiment.stop=0.02"]
    assert cli(capsys, *args)[0] == 0 and (out_dir / "results.png").is_file()
    assert cli(capsys, *args, "--no-plot")[0] == 0
    assert not (out_dir / "results.png").exists()  # nothing of the first run is left


def test_ctrl_c_during_validation_exits_130_and_touches_nothing(tmp_path, capsys, corpus_dir, monkeypatch):
    import signal

    import cosim.system

    scenario = corpus_dir / "ok.toml"
    scenario.write_text('name = "ok"\n[experiment]\nstop = 1.0\nstep = 0.1\n[[components]]\nname = "r"\n'
                        'fmu = "fmus/Ramp.fmu"\n')
    real = cosim.system.resolve_system

    def interrupted(*args, **kwargs):
        signal.raise_signal(signal.SIGINT)
        return real(*args, **kwargs)

    monkeypatch.setattr(cosim.system, "resolve_system", interrupted)
    code, out, err = cli(capsys, "run", str(scenario), "-o", str(corpus_dir / "out"))
    assert code == 130 and err.strip() == "elevator-cosim: error: interrupted"
    assert not (corpus_dir / "out").exists()


def test_ctrl_c_while_writing_results_completes_them(tmp_path, capsys, builtin_fmus, monkeypatch):
    import signal

    import elevator_cosim.cli as cli_module

    real = cli_module.build_manifest  # results.csv is on disk by then; the manifest is written next

    def interrupted(*args, **kwargs):
        signal.raise_signal(signal.SIGINT)
        return real(*args, **kwargs)

    monkeypatch.setattr(cli_module, "build_manifest", interrupted)
    code, _, err = cli(capsys, "run", str(SCENARIOS / "paper_fixed.toml"), "-o", str(tmp_path / "out"),
                       "--no-progress", "--set", "experiment.stop=0.05")
    assert code == 130 and "results are complete" in err
    assert len(pd.read_csv(tmp_path / "out" / "results.csv")) == 51
    assert json.loads((tmp_path / "out" / "manifest.json").read_text())["status"] == "ok"


def _spawn_run(tmp_path: Path, stop: str) -> tuple[subprocess.Popen, Path]:
    out_dir = tmp_path / "out"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "elevator_cosim.cli", "run", str(SCENARIOS / "paper_fixed.toml"),
                             "-o", str(out_dir), "--no-plot", "--set", f"experiment.stop={stop}"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=tmp_path)
    return proc, out_dir


@pytest.mark.parametrize("moment", ["loading", "stepping"])
def test_ctrl_c_in_a_subprocess_exits_130_with_the_rows_so_far(tmp_path, builtin_fmus, moment):
    """SIGINT to a real CLI process: while it loads, and while it steps (mostly inside an FMU call)."""
    import signal
    import time

    proc, out_dir = _spawn_run(tmp_path, "600.0")  # far longer than the test waits
    deadline = time.monotonic() + 60
    while not list(tmp_path.glob(".out.partial-*/scenario.toml")) and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.0 if moment == "loading" else 8.0)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "fmi2Fatal" not in err and "Traceback" not in err
    manifest = json.loads((out_dir / "manifest.json").read_text())
    assert manifest["status"] == "interrupted"
    rows = len(pd.read_csv(out_dir / "results.csv"))
    assert rows == manifest["rows"] and rows < 600001
    if moment == "stepping":
        assert rows > 10


def test_cli_says_when_and_where_it_builds_a_builtin_fmu(tmp_path, capsys, monkeypatch):
    import fmus.build

    import elevator_cosim.resolver as resolver

    built = []
    monkeypatch.setattr(resolver, "build_dir", lambda: tmp_path / "fmus")
    monkeypatch.setattr(fmus.build, "is_stale", lambda path, digest=None: True)
    monkeypatch.setattr(fmus.build, "builtin_fmu_path", lambda name, folder: built.append(name) or folder / name)
    path = tmp_path / "s.toml"
    path.write_text('name = "b"\n[experiment]\nstop = 1.0\nstep = 0.1\n[[components]]\nname = "a"\n'
                    'fmu = "builtin:AeroLoad"\n')
    code, _, err = cli(capsys, "validate", str(path))
    assert built == ["AeroLoad"]
    assert f"building the built-in FMU AeroLoad into {tmp_path / 'fmus'}" in err
    assert code == 2  # the monkeypatched build produced no FMU: refused, naming the file


def test_parser_choices_name_what_the_study_modules_define() -> None:
    """The light names offered by the parser (fast --help) agree with their definitions."""
    from components.metrics import AXIS_WEIGHTING
    from elevator_cosim import choices, paper_study

    assert choices.VARIANT_NAMES == tuple(paper_study.VARIANTS)
    assert choices.AXES == tuple(sorted(AXIS_WEIGHTING))
    assert paper_study.DESIGNS is choices.DESIGNS
