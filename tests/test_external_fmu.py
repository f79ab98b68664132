"""The C "CFD surrogate" FMU: compiled with gcc here, valid, correct alone, and a drop-in
replacement for AeroLoad's F_hx in the master."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc is needed to build the C FMU")

V_TABLE = np.array([0.0, 2.0, 4.0, 6.0, 8.0])
C_DEFAULT = np.array([1.20, 1.18, 1.16, 1.15, 1.14])


def closed_form(v: float, rho: float = 1.225, area: float = 3.8, table=C_DEFAULT) -> float:
    c = np.interp(abs(v), V_TABLE, table)
    return 0.5 * c * rho * v * v * area


def test_builds_fresh_with_gcc(tmp_path, c_fmu_builder):
    fmu = c_fmu_builder.build_c_fmu(tmp_path, force=True)
    import zipfile

    with zipfile.ZipFile(fmu) as zf:
        names = set(zf.namelist())
    assert {"modelDescription.xml", "binaries/linux64/CfdSurrogate.so", "sources/CfdSurrogate.c"} <= names


def test_validates_with_zero_problems(cfd_fmu):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(cfd_fmu)) == []


@pytest.mark.parametrize("v", [0.0, 1.0, 2.0, 5.0, 7.9, 8.0, 12.0, -3.0])
def test_alone_in_fmpy_matches_closed_form(cfd_fmu, v):
    from fmpy import simulate_fmu

    res = simulate_fmu(str(cfd_fmu), stop_time=0.01, step_size=1e-3, start_values={"v": v},
                       output=["F_hx", "C_hx"])
    assert np.allclose(res["F_hx"], closed_form(v), rtol=1e-14, atol=0.0)
    assert np.allclose(res["C_hx"], np.interp(abs(v), V_TABLE, C_DEFAULT), rtol=1e-14)


def test_alone_with_parameters_and_input_signal(cfd_fmu):
    from fmpy import simulate_fmu

    table = np.array([1.0, 1.1, 1.3, 1.2, 0.9])
    params = {"rho": 1.2, "area": 4.0, **{f"C_hx_{k}": c for k, c in enumerate(table)}}
    signal = np.array([(0.0, 0.0), (1.0, 10.0)], dtype=[("time", float), ("v", float)])
    res = simulate_fmu(str(cfd_fmu), stop_time=1.0, step_size=1e-2, output_interval=1e-2,
                       start_values=params, input=signal,
                       output=["F_hx", "C_hx"])
    # fmpy sets the input at t before doStep(t, h) and records after it, at t + h.
    v_used = np.clip(res["time"] - 1e-2, 0.0, None) * 10.0
    expected = [closed_form(v, 1.2, 4.0, table) for v in v_used]
    assert np.allclose(res["F_hx"][1:], expected[1:], rtol=1e-12)


def test_fail_at_makes_dostep_fail(cfd_fmu):
    from fmpy import simulate_fmu

    with pytest.raises(Exception, match="doStep|fmi2DoStep|failed"):
        simulate_fmu(str(cfd_fmu), stop_time=0.1, step_size=1e-2, start_values={"fail_at": 0.05})


def test_external_scenario_validates(cfd_fmu, builtin_fmus):
    from cosim.scenario import load_scenario
    from cosim.system import validate_scenario

    sc = validate_scenario(load_scenario(SCENARIOS / "external_aero.toml"))
    assert sc.component("cfd").fmu == "../build/fmus/CfdSurrogate.fmu"
    assert any(str(c.source) == "cfd.F_hx" and str(c.target) == "dyn.F_hx" for c in sc.connections)


def run(path: Path, overrides: list[str]):
    from cosim.execution import Execution
    from cosim.scenario import apply_overrides, load_scenario
    from cosim.system import resolve_system
    from elevator_cosim.resolver import fmu_resolver

    system = resolve_system(apply_overrides(load_scenario(path), overrides), fmu_resolver)
    with Execution(system) as ex:
        return ex.run()


def test_external_fmu_in_master_equals_aeroload(cfd_fmu, builtin_fmus):
    """With all table coefficients = AeroLoad's constant C_hx, the car responds identically."""
    stop = ["experiment.stop=0.5"]
    constant = [f"cfd.C_hx_{k}=1.2" for k in range(5)] + ["cfd.rho=1.225", "cfd.area=3.8"]
    ext = run(SCENARIOS / "external_aero.toml", stop + constant)
    ref = run(SCENARIOS / "paper_timevarying.toml", stop + ["aero.C_hx=1.2", "aero.rho=1.225", "aero.area=3.8"])
    assert len(ext) == len(ref) == 501
    assert np.abs(ext["cfd.F_hx"]).max() > 0.0
    np.testing.assert_allclose(ext["cfd.F_hx"], ref["aero.F_hx"], rtol=1e-13, atol=1e-300)
    for col in ("dyn.a_cx", "dyn.a_cy", "dyn.alpha_y"):
        scale = np.abs(ref[col]).max()
        np.testing.assert_allclose(ext[col], ref[col], rtol=0, atol=1e-11 * scale)


def test_external_fmu_table_changes_the_force(cfd_fmu, builtin_fmus):
    ext = run(SCENARIOS / "external_aero.toml", ["experiment.stop=0.5"])
    v = ext["aero.v"].to_numpy()
    expected = [closed_form(x) for x in v]
    np.testing.assert_allclose(ext["cfd.F_hx"], expected, rtol=1e-13, atol=1e-300)



_FOREIGN_LOGGER_SCRIPT = r'''
import gc, sys
from pathlib import Path
from fmpy import simulate_fmu
from cosim.errors import CosimError
from cosim.execution import Execution
from cosim.scenario import scenario_from_dict
from cosim.system import resolve_system

cfd = sys.argv[1]

def foreign_fmpy_slave():
    """fmpy.simulate_fmu with a logger takes FMPy's process-wide logger proxy, whose callback dies with the call."""
    simulate_fmu(cfd, stop_time=0.002, step_size=1e-3, logger=lambda *args: None)
    gc.collect()
    # new callbacks reuse the freed closure memory the proxy still points at: a dangling
    # proxy now sends the C FMU's messages into these (or into garbage)
    from fmpy.fmi2 import fmi2CallbackLoggerTYPE
    HIJACK.extend(fmi2CallbackLoggerTYPE(lambda *args: None) for _ in range(64))

HIJACK = []

system = resolve_system(scenario_from_dict({
    "name": "foreign_logger", "experiment": {"start": 0.0, "stop": 0.01, "step": 1e-3},
    "components": [{"name": "cfd", "fmu": cfd, "parameters": {"fail_at": 0.005}}], "connections": []}))
if sys.argv[2] == "before":
    foreign_fmpy_slave()
with Execution(system) as ex:
    if sys.argv[2] == "during":
        foreign_fmpy_slave()
    try:
        ex.run()
    except CosimError as exc:
        print("failed as asked:", exc)
'''


@pytest.mark.parametrize("when", ["before", "during"])
def test_fmpy_simulate_with_a_logger_in_the_same_process_does_not_break_our_logger(tmp_path, cfd_fmu, when):
    """A C FMU's log message after fmpy.simulate_fmu(logger=...) ran in the process (FMPy's proxy has one global logger)."""
    import subprocess
    import sys

    script = tmp_path / "foreign.py"
    script.write_text(_FOREIGN_LOGGER_SCRIPT)
    proc = subprocess.run([sys.executable, str(script), str(cfd_fmu), when], capture_output=True, text=True,
                          cwd=ROOT, env={**__import__("os").environ, "PYTHONPATH": str(ROOT)}, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "requested failure at t = 0.005" in proc.stdout
