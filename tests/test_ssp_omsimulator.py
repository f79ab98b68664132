"""Exported SSPs run in OMSimulator 3.0 and give our master's results.

OMSimulator is found as a command (``$OMSIMULATOR`` or ``OMSimulator`` on PATH)
and as its Python package (``pip install omsimulator``, or the
``lib/<arch>/OMSimulator`` folder beside a source build's ``bin/OMSimulator``);
each test runs once per way found and is skipped when there is none.

Algorithm correspondence: OMSimulator's fixed-step master ``oms-ma`` (the
``oms:FixedStepMaster`` our export writes, input extrapolation off by default)
steps every component from t_k to t_k+1, then transfers all outputs to inputs:
Jacobi, like our ``algorithm = "jacobi"``, with one difference: it transfers
along its dependency graph (the FMUs' ModelStructure), so a component with
direct feedthrough passes a new input on at the same communication point,
where our Jacobi and libcosim's add one step of delay per such link. Runs are
equal when no connected output depends directly on a connected input (the
paper scenario); see the external_aero test. At each time it records a row before
and a row after that transfer; our master records outputs after the step and
before the transfer, so the first row at each time is compared. Tolerance:
1e-9 of each column's largest magnitude, as for libcosim (the runs are the
same arithmetic; OMSimulator's time is t += h, ours k*h, so rounding may differ).

Our FMUs carry their own C wrapper (issue 10) and instantiate in C hosts: the
tests using them probe that once per way and fail, with OMSimulator's message,
if it regresses.
"""

from __future__ import annotations

import copy
import importlib.util
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim.scenario import apply_overrides, load_scenario, scenario_from_dict
from cosim.system import validate_scenario
from cosim.ssp import export_ssp

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
RTOL = 1e-9
TIMEOUT = 600  # [s] per OMSimulator run

_PYTHON_RUNNER = """
import sys
from OMSimulator import SSP
ssp, step, result = sys.argv[1], float(sys.argv[2]), sys.argv[3]
model = SSP(ssp).instantiate()
model.setFixedStepSize(step)  # its Python importer does not read oms:FixedStepMaster
model.setResultFile(result)
model.initialize()
model.simulate()
model.terminate()
model.delete()
"""


def _cli() -> Path | None:
    found = os.environ.get("OMSIMULATOR") or shutil.which("OMSimulator")
    return Path(found).resolve() if found else None


def _python_path() -> str | None:
    """A PYTHONPATH entry under which ``import OMSimulator`` works ("" when it already does)."""
    if importlib.util.find_spec("OMSimulator") is not None:
        return ""
    cli = _cli()
    if cli is not None:
        for package in sorted((cli.parent.parent / "lib").glob("*/OMSimulator/__init__.py")):
            return str(package.parent.parent)
    return None


def _run(cmd: list[str], cwd: Path, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=TIMEOUT)


def run_omsimulator(way: str, ssp: Path, stop: float, step: float, cwd: Path) -> tuple[Path, str]:
    """Run ``ssp`` to ``stop`` [s]; return the ``.mat`` result file and the tool's output."""
    result = cwd / f"{ssp.stem}_{way}.mat"
    if way == "cli":
        # The command line always sets the stop time (default 1 s), not from the SSD.
        proc = _run([str(_cli()), str(ssp), f"--stopTime={stop!r}", f"--resultFile={result}"], cwd)
    else:
        env = dict(os.environ)
        extra = _python_path()
        if extra:
            env["PYTHONPATH"] = os.pathsep.join(p for p in (extra, env.get("PYTHONPATH")) if p)
        proc = _run([sys.executable, "-c", _PYTHON_RUNNER, str(ssp), repr(step), str(result)], cwd, env)
    output = proc.stdout + proc.stderr
    if proc.returncode != 0 or not result.is_file():
        raise RuntimeError(f"OMSimulator ({way}) exit {proc.returncode} on {ssp.name}:\n{output[-3000:]}")
    return result, output


def read_mat(path: Path) -> dict[str, np.ndarray]:
    """OMSimulator's result file (MATLAB v4, OpenModelica 'binTrans' layout) as name -> values."""
    from scipy.io import loadmat

    mat = loadmat(str(path), chars_as_strings=False)
    names = ["".join(row).rstrip("\x00 ").strip() for row in np.asarray(mat["name"]).T]
    info = mat["dataInfo"]
    rows = mat["data_2"].shape[1]
    out = {}
    for i, name in enumerate(names):
        table, col = (2, 0) if i == 0 else (int(info[0, i]), int(info[1, i]))
        values = np.sign(col or 1) * mat[f"data_{table}"][abs(col) - 1 if i else 0]
        out[name] = values if table == 2 else np.full(rows, values[0])  # data_1: parameters
    return out


def _first_rows(mat: dict[str, np.ndarray], ours) -> np.ndarray:
    """Mask of OMSimulator's first row at each of our times; a sliver step (see the rounding
    test) adds no time of its own."""
    ours_t = ours["time"].to_numpy()
    index = np.rint((mat["time"] - ours_t[0]) / (ours_t[1] - ours_t[0]))
    return np.r_[True, np.diff(index) > 0]


def compare(ours, mat: dict[str, np.ndarray], columns: list[str]) -> float:
    """Check OMSimulator's first row at each time against our run; return the worst relative error."""
    t = mat["time"]
    ours_t = ours["time"].to_numpy()
    first = _first_rows(mat, ours)
    np.testing.assert_allclose(t[first], ours_t, rtol=0, atol=1e-9 * ours_t[-1])
    worst = 0.0
    for col in columns:
        key = next(k for k in mat if k == f"root.{col}" or k.endswith(f".root.{col}"))
        expected = ours[col].to_numpy()
        scale = max(np.abs(expected).max(), 1e-300)
        np.testing.assert_allclose(mat[key][first], expected, rtol=0, atol=RTOL * scale, err_msg=col)
        worst = max(worst, np.abs(mat[key][first] - expected).max() / scale)
    return worst


def our_run(sc):
    """Our master's Jacobi run of ``sc``, recording every output."""
    from cosim.execution import Execution
    from cosim.spec import OutputSpec
    from cosim.system import resolve_system

    sc = copy.deepcopy(sc)
    sc.experiment.algorithm = "jacobi"
    sc.outputs = OutputSpec()
    with Execution(resolve_system(sc)) as ex:
        return ex.run()


WAYS = [
    pytest.param("cli", marks=pytest.mark.skipif(_cli() is None, reason="no OMSimulator command "
                                                 "($OMSIMULATOR or OMSimulator on PATH)")),
    pytest.param("python", marks=pytest.mark.skipif(_python_path() is None, reason="no OMSimulator Python "
                                                    "package (pip install omsimulator)")),
]


@pytest.fixture(scope="module", params=WAYS)
def way(request) -> str:
    return request.param


@pytest.fixture(scope="module")
def our_fmus_instantiate(way, builtin_fmus, tmp_path_factory) -> None:
    """Fail unless our FMUs instantiate in OMSimulator (probed once per way; a regression, not a skip)."""
    sc = validate_scenario(scenario_from_dict({
        "name": "probe", "experiment": {"start": 0.0, "stop": 2e-3, "step": 1e-3, "algorithm": "jacobi"},
        "components": [{"name": "aero", "fmu": "builtin:AeroLoad"}], "connections": []}))
    folder = tmp_path_factory.mktemp(f"oms_probe_{way}")
    ssp = export_ssp(sc, folder / "probe.ssp")
    try:
        run_omsimulator(way, ssp, sc.experiment.stop, sc.experiment.step, folder)
    except RuntimeError as exc:
        if "fmi2Instantiate() failed" not in str(exc):
            raise
        message = str(exc)
    else:
        return
    lines = [ln.strip() for ln in message.splitlines() if "failed" in ln]
    pytest.fail("our FMUs no longer instantiate in OMSimulator (they do with their C wrapper, issue 10): "
                + " | ".join(lines[:2]), pytrace=False)


def test_c_fmu_ssp_parameters(way, cfd_fmu, tmp_path):
    """The C CfdSurrogate alone: Real parameter bindings (and an input's start value) reach it."""
    sc = validate_scenario(scenario_from_dict({
        "name": "cfd-only", "experiment": {"start": 0.0, "stop": 0.05, "step": 1e-3, "algorithm": "jacobi"},
        "components": [{"name": "cfd", "fmu": str(cfd_fmu),
                        "parameters": {"v": 5.0, "rho": 1.1, "area": 4.0, "C_hx_2": 1.3}}],
        "connections": []}))
    ssp = export_ssp(sc, tmp_path / "cfd.ssp")
    mat, _ = run_omsimulator(way, ssp, sc.experiment.stop, sc.experiment.step, tmp_path)
    ours = our_run(sc)
    assert ours["cfd.C_hx"].iloc[-1] == pytest.approx((1.3 + 1.15) / 2)  # the parameter changed the result
    compare(ours, read_mat(mat), ["cfd.F_hx", "cfd.C_hx"])


@pytest.mark.skipif(not os.environ.get("REFERENCE_FMUS"),
                    reason="set REFERENCE_FMUS to a folder of built Reference FMUs (FMI 2.0)")
def test_reference_fmus_ssp_like_us(way, tmp_path):
    """VanDerPol -> Feedthrough (the Reference FMUs): OMSimulator equals our Jacobi run."""
    folder = Path(os.environ["REFERENCE_FMUS"])
    sc = validate_scenario(scenario_from_dict({
        "name": "vdp_feedthrough", "experiment": {"start": 0.0, "stop": 2.0, "step": 1e-2, "algorithm": "jacobi"},
        "components": [{"name": "vdp", "fmu": str(folder / "VanDerPol.fmu"), "parameters": {"mu": 2.0}},
                       {"name": "ft", "fmu": str(folder / "Feedthrough.fmu"),
                        "parameters": {"Float64_fixed_parameter": 3.0}}],
        "connections": [{"from": "vdp.x0", "to": "ft.Float64_continuous_input"},
                        {"from": "vdp.x1", "to": "ft.Float64_discrete_input"}]}))
    ssp = export_ssp(sc, tmp_path / "vdp.ssp")
    mat, _ = run_omsimulator(way, ssp, sc.experiment.stop, sc.experiment.step, tmp_path)
    compare(our_run(sc), read_mat(mat), ["vdp.x0", "vdp.x1", "ft.Float64_continuous_output",
                                         "ft.Float64_discrete_output"])


PAPER_COLUMNS = ["aero.z", "aero.F_hx", "rail.e_1", "rail.e_12", "dyn.a_cx", "dyn.a_cy", "dyn.alpha_y", "dyn.k_c1"]


def _paper_run(way, name, tmp_path, stop=0.5, native=False):
    sc = load_scenario(SCENARIOS / f"{name}.toml")
    if native:  # the native builds of the builtin: FMUs (what export-ssp --native packs)
        from elevator_cosim.resolver import native_builtin

        for comp in sc.components:
            comp.fmu = native_builtin(comp.fmu)
    sc = validate_scenario(apply_overrides(sc, [f"experiment.stop={stop}"]))
    ssp = export_ssp(sc, tmp_path / f"{name}.ssp")
    mat, output = run_omsimulator(way, ssp, sc.experiment.stop, sc.experiment.step, tmp_path)
    assert "Unknown ParameterBinding-type" not in output  # no ssv:String left for it to reject
    return our_run(sc), read_mat(mat)


def test_paper_ssp_like_us(way, our_fmus_instantiate, tmp_path):
    """The paper ride exported and run in OMSimulator equals our Jacobi run. To 1.2 s: there
    OMSimulator's accumulated time ends 2e-14 s short, so it adds a sliver step."""
    ours, theirs = _paper_run(way, "paper_timevarying", tmp_path, stop=1.2)
    compare(ours, theirs, PAPER_COLUMNS)


@pytest.mark.slow  # builds the native FMUs
def test_native_paper_ssp_like_us(way, tmp_path):
    """The same with the native FMUs (no Python in OMSimulator's process at all)."""
    ours, theirs = _paper_run(way, "paper_timevarying", tmp_path, stop=1.2, native=True)
    compare(ours, theirs, PAPER_COLUMNS)


def test_external_c_fmu_feedthrough_resolved_by_omsimulator(way, our_fmus_instantiate, cfd_fmu, tmp_path):
    """aero.v -> cfd (direct feedthrough v -> F_hx) -> dyn: OMSimulator transfers along its
    dependency graph, so dyn gets F_hx of the *new* speed at the same communication point,
    one step earlier than our Jacobi (and libcosim). The sources agree exactly; the car's
    response differs by that delay only (measured over 0.5 s: 4.8e-7 of max |a_cx|)."""
    ours, theirs = _paper_run(way, "external_aero", tmp_path)
    compare(ours, theirs, ["aero.v", "cfd.F_hx"])
    with pytest.raises(AssertionError):
        compare(ours, theirs, ["dyn.a_cx"])
    expected = ours["dyn.a_cx"].to_numpy()
    difference = theirs[next(k for k in theirs if k.endswith("root.dyn.a_cx"))][_first_rows(theirs, ours)] - expected
    assert np.abs(difference).max() < 1e-5 * np.abs(expected).max()


def test_dynamics_fmu_takes_omsimulator_time_rounding(builtin_fmus):
    """OMSimulator's master accumulates time (t += h, clipped to the stop time): the last step
    comes shortened by the rounding (4e-9 h at the paper's 22 s) or a sliver step (~1e-15 s)
    follows it. ElevatorDynamics, whose Newmark step is fixed, takes both; a real change of
    the step is still refused. (No OMSimulator needed.)"""
    from fmpy.fmi1 import FMICallException

    from fmu_chain import open_slave

    h = 1e-3
    slave = open_slave(builtin_fmus["ElevatorDynamics"], "dyn")
    try:
        fmu = slave.fmu
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        slave.set_real(["e_1"], [1e-4])
        t = 0.0
        for _ in range(3):
            fmu.doStep(t, h)
            t += h
        fmu.doStep(t, h * (1 - 4e-9))
        t += h * (1 - 4e-9)
        after = slave.get_real(["a_cx", "a_cy"])
        fmu.doStep(t, 1e-15)
        assert slave.get_real(["a_cx", "a_cy"]) == after  # a sliver integrates nothing
        with pytest.raises(FMICallException):
            fmu.doStep(t, 1.5 * h)
    finally:
        slave.close()
