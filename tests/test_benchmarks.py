"""Smoke test of the physics benchmark (``--quick``): it runs and reports, no timing assertion."""

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def load_bench(name: str = "bench_physics"):
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_quick_without_fmus(capsys):
    results = load_bench().main(["--quick", "--no-fmus", "--markdown"])
    out = capsys.readouterr().out
    assert "straightforward NumPy loop" in out and "| ensemble" in out
    assert results["monolithic"] > 0 and [row[0] for row in results["ensemble"]] == [1, 2]


@pytest.mark.slow
def test_quick_with_fmus(capsys, builtin_fmus):
    results = load_bench().main(["--quick"])
    assert results["master_vs_mono"] < 1e-9  # Gauss-Seidel master = monolithic run
    assert set(k for k in results if k.startswith("doStep.")) == {
        "doStep.AeroLoad", "doStep.RailExcitation", "doStep.ElevatorDynamics", "doStep.ElevatorDynamics (fixed)"}


@pytest.mark.slow
def test_run_setup_split_quick(capsys, builtin_fmus):
    """bench_run_setup on a short ride: the process walls, the loop and every phase, measured (no timing assertion)."""
    spec = importlib.util.spec_from_file_location("bench_run_setup", ROOT / "benchmarks" / "bench_run_setup.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    out = module.main(["--stop", "0.2", "--repeat", "1", "--no-warm-up"])  # builtin_fmus built them
    assert all(out[name] > 0 for name in (*module.PHASES, "process", "process_no_plot", "straightforward"))
    assert "x the straightforward loop" in capsys.readouterr().out


@pytest.mark.slow
def test_study_split_quick(capsys):
    """bench_study_split --quick: the paper command as a process and its pieces, against one ride."""
    rows = load_bench("bench_study_split").main(["--quick", "--workers", "0"])
    out = capsys.readouterr().out
    assert "x ride" in out and "paper, in-process" in out
    assert all(v > 0 for v in rows.values()) and rows["  runner"] < rows["paper, in-process"]
