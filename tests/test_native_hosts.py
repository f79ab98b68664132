"""The native FMUs (issue 23) in other FMI tools: FMPy's validation, the Reference FMUs' fmusim
and the FMU Compliance Checker, FMI 2.0 and 3.0 (libcosim: tests/test_fmu_cosim.py; OMSimulator:
tests/test_ssp_omsimulator.py).

The C tools are found as the existing tests find tools: an environment variable naming the
executable or the command on PATH (``FMUSIM`` / ``fmusim``: fmusim v0.0.39, the last release
before it left modelica/Reference-FMUs; ``FMUCHECK`` / ``fmuCheck.linux64``); each test skips
saying so when its tool is absent.
"""
from __future__ import annotations

import csv
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from fmus.build import BUILTIN_FMUS

NATIVES = [(name, version) for version in (2, 3) for name in BUILTIN_FMUS]
IDS = [f"{name}-fmi{version}" for name, version in NATIVES]


def _tool(variable: str, command: str) -> str | None:
    found = os.environ.get(variable) or shutil.which(command)
    return found if found and os.access(found, os.X_OK) else None


@pytest.mark.parametrize("name, version", NATIVES, ids=IDS)
def test_fmpy_validates_the_native_fmus(native_fmus, name: str, version: int) -> None:
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(native_fmus[name, version])) == []


@pytest.mark.slow  # builds FMUs (fixtures through request)
@pytest.mark.parametrize("name, version", [*NATIVES, ("AeroLoad-python", 2)], ids=[*IDS, "AeroLoad-python-fmi2"])
def test_fmusim_runs_the_native_fmus(request, name: str, version: int, tmp_path: Path) -> None:
    """Each native FMU, and a Python one (fmusim passes the state itself to fmi2FreeFMUstate)."""
    fmusim = _tool("FMUSIM", "fmusim")
    if fmusim is None:
        pytest.skip("set FMUSIM to the Reference FMUs' fmusim (v0.0.39) or put fmusim on PATH")
    if name.endswith("-python"):
        fmu = request.getfixturevalue("fmu_paths")[name[:-len("-python")]]
    else:
        fmu = request.getfixturevalue("native_fmus")[name, version]
    out = tmp_path / "out.csv"
    state = tmp_path / "state.bin"
    common = ["--interface-type", "cs", "--output-interval", "0.001"]
    # fmusim ends with exit code 1 on any warning: a clean run is exit code 0
    first = subprocess.run([fmusim, *common, "--stop-time", "1", "--output-file", str(out),
                            "--final-fmu-state-file", str(state), str(fmu)], capture_output=True, text=True,
                           timeout=300)
    assert first.returncode == 0, first.stdout + first.stderr
    with out.open(newline="") as f:
        rows = list(csv.reader(f))
    assert len(rows) == 1002 and rows[0][0] == "time"
    values = np.array(rows[1:], dtype=float)
    assert np.all(np.isfinite(values)) and np.any(values[:, 1:] != 0.0)
    # the saved FMU state resumes the run (fmusim serializes it, then restores it into a new instance)
    resumed = subprocess.run([fmusim, *common, "--start-time", "1", "--stop-time", "1.5", "--output-file",
                              str(tmp_path / "resumed.csv"), "--initial-fmu-state-file", str(state), str(fmu)],
                             capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stdout + resumed.stderr


@pytest.mark.parametrize("name, version", NATIVES, ids=IDS)
def test_the_compliance_checker_reports_no_error(native_fmus, name: str, version: int, tmp_path: Path) -> None:
    checker = _tool("FMUCHECK", "fmuCheck.linux64")
    if checker is None:
        pytest.skip("set FMUCHECK to the FMU Compliance Checker (fmuCheck.linux64) or put it on PATH")
    result = subprocess.run([checker, "-h", "1e-3", "-s", "1", "-o", str(tmp_path / "out.csv"), "-t", str(tmp_path),
                             str(native_fmus[name, version])], capture_output=True, text=True, timeout=300)
    text = result.stdout + result.stderr
    summary = re.search(r"Checker reported:?\s*(\d+)\s*Warning\(s\)\s*(\d+)\s*Error\(s\)", text)
    if version == 3 and "version detection" in text:
        pytest.skip("this fmuCheck reads FMI 1.0 and 2.0 only (2.0.4: 'Error in FMU version detection')")
    assert summary is not None, text[-3000:]
    assert int(summary.group(2)) == 0, text[-3000:]
