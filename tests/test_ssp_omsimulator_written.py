"""SSPs written by OMSimulator's own Python API import and run here as OMSimulator runs them.

Skipped without OMSimulator (``$OMSIMULATOR`` or ``OMSimulator`` on PATH, with
its Python package beside it, as in tests/test_ssp_omsimulator.py). The SSP is
written by OMSimulator at test time from our C test FMU: a nested system, inline
values, an ``.ssv`` parameter set with an ``.ssm`` mapping, and a value on a
system's parameter connector wired to a component's input. (CfdSurrogate's
ports have no pair of equal units, so no output-to-input connection here. Each
component has one binding: OMSimulator's API writes a second
``ssd:ParameterBindings`` element for inline values beside an ``.ssv``
reference, which its own reader then ignores; we apply both.)
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from test_ssp_omsimulator import _python_path, read_mat, run_omsimulator

STOP, STEP = 0.05, 1e-3

WRITER = """
import sys
from OMSimulator import SSP, CRef, SSV, SSM, Connector, Causality, SignalType
fmu, out, work = sys.argv[1:4]
model = SSP(temp_dir=work + "/tmp")
model.addResource(fmu, new_name="resources/cfd.fmu")
model.addSystem(CRef("default", "aero"))
model.activeVariant.system.elements[CRef("aero")].addConnector(Connector("speed", Causality.parameter, SignalType.Real))
model.addComponent(CRef("default", "aero", "front"), "resources/cfd.fmu")
model.addComponent(CRef("default", "rear"), "resources/cfd.fmu")
model.setValue(CRef("default", "aero", "speed"), 6.0)
model.setValue(CRef("default", "aero", "front", "rho"), 1.3)
model.activeVariant.system.addConnector(Connector("rear_speed", Causality.parameter, SignalType.Real))
model.setValue(CRef("default", "rear_speed"), 4.0)
ssv = SSV()
ssv.setValue("A", 5.0)
ssv.export(work + "/p.ssv")
ssm = SSM()
ssm.mapParameter("A", "area")
ssm.export(work + "/p.ssm")
model.addResource(work + "/p.ssv", "resources/p.ssv")
model.addResource(work + "/p.ssm", "resources/p.ssm")
model.addSSVReference(CRef("default", "rear"), "resources/p.ssv", "resources/p.ssm")
model.addConnection(CRef("default", "aero", "speed"), CRef("default", "aero", "front", "v"))
model.addConnection(CRef("default", "rear", "v"), CRef("default", "rear_speed"))  # written input first
model.export(out)
"""

pytestmark = pytest.mark.skipif(_python_path() is None, reason="no OMSimulator (set $OMSIMULATOR to a built "
                                                                "bin/OMSimulator with its Python package)")


def _write_with_omsimulator(cfd_fmu: Path, folder: Path) -> Path:
    env = dict(os.environ)
    extra = _python_path()
    if extra:
        env["PYTHONPATH"] = os.pathsep.join(p for p in (extra, env.get("PYTHONPATH")) if p)
    out = folder / "written.ssp"
    proc = subprocess.run([sys.executable, "-c", WRITER, str(cfd_fmu), str(out), str(folder)], cwd=folder,
                          env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0 and out.is_file(), proc.stdout + proc.stderr
    return out


def test_an_ssp_omsimulator_wrote_runs_here_like_in_omsimulator(tmp_path, cfd_fmu):
    from cosim.execution import Execution
    from cosim.ssp import import_ssp
    from cosim.system import resolve_system

    ssp = _write_with_omsimulator(cfd_fmu, tmp_path)
    scenario = import_ssp(ssp, extract_dir=tmp_path / "x", experiment={"stop": STOP, "step": STEP})
    assert sorted(c.name for c in scenario.components) == ["aero.front", "rear"]
    # the value on the subsystem's parameter connector reaches the input wired to it
    assert scenario.component("aero.front").parameters == {"rho": 1.3, "v": 6.0}
    assert scenario.component("rear").parameters == {"area": 5.0, "v": 4.0}  # .ssv through .ssm; the root's value
    assert scenario.connections == []
    with Execution(resolve_system(scenario)) as ex:
        ours = ex.run()
    mat = read_mat(run_omsimulator("python", ssp, STOP, STEP, tmp_path)[0])
    # OMSimulator names the nested one default.aero.front, ours aero.front; compare its first row per time
    times = ours["time"].to_numpy()
    first = np.r_[True, np.diff(np.rint(mat["time"] / STEP)) > 0]
    for column in ("rear.F_hx", "aero.front.F_hx"):
        key = next(k for k in mat if k.endswith("." + column))
        assert np.allclose(mat[key][first][: len(times)], ours[column].to_numpy(), rtol=1e-9, atol=0), column
