"""The three FMUs coupled: FMPy Gauss-Seidel loop vs the monolithic run, and libcosim."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

from components.dynamics import OUTPUT_NAMES, STIFFNESS_MODES
from components.monolithic import MonolithicConfig, run_monolithic
from fmus.build import BUILTIN_FMUS
from fmu_chain import AERO_OUTPUTS, EXCITATIONS, run_chain

pytestmark = pytest.mark.slow


def max_relative_difference(actual: np.ndarray, expected: np.ndarray) -> float:
    """max |actual - expected| / max |expected|, column by column (columns with range 0 use 1)."""
    scale = np.max(np.abs(expected), axis=0)
    scale[scale == 0.0] = 1.0
    return float(np.max(np.abs(actual - expected) / scale))


@pytest.mark.parametrize("mode, t_stop", [(0, 2.0), (1, 2.0), (2, 2.0)])
def test_gauss_seidel_loop_reproduces_monolithic(fmu_paths: dict[str, Path], mode: int, t_stop: float) -> None:
    """Sources stepped first, dynamics last: the FMU loop is the monolithic run (1 ms steps)."""
    fmu_rows = run_chain(fmu_paths, t_stop, 1e-3, {"ElevatorDynamics": {"stiffness_mode": mode}})
    mono = run_monolithic(MonolithicConfig(stiffness_mode=STIFFNESS_MODES[mode], t_stop=t_stop, dt=1e-3))
    reference = mono[list(OUTPUT_NAMES)].to_numpy()
    assert fmu_rows.shape == reference.shape
    assert max_relative_difference(fmu_rows, reference) <= 1e-9
    assert np.max(np.abs(reference[:, 0])) > 0  # the run is not trivially at rest


def test_gauss_seidel_loop_in_position_mode(fmu_paths: dict[str, Path]) -> None:
    from components.rail import PositionRailExcitation

    rail = {"mode": "position", "seed": 5}
    fmu_rows = run_chain(fmu_paths, 0.5, 1e-3, {"RailExcitation": rail, "ElevatorDynamics": {"stiffness_mode": 1}})
    config = MonolithicConfig(stiffness_mode="quasi_static", t_stop=0.5, dt=1e-3,
                              rail=PositionRailExcitation(seed=5, shoe_spacing=4.2, top_offset=2.2))
    reference = run_monolithic(config)[list(OUTPUT_NAMES)].to_numpy()
    assert max_relative_difference(fmu_rows, reference) <= 1e-9


def _libcosim_run(fmu_paths: dict[str, Path], n_steps: int, step_ns: int, mode: int) -> np.ndarray:
    """Run the three FMUs in libcosim's fixed-step algorithm; rows of the dynamics outputs."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.ERROR)
    execution = CosimExecution.from_step_size(step_ns)
    index, vr = {}, {}
    for name in BUILTIN_FMUS:
        index[name] = execution.add_local_slave(CosimLocalSlave(fmu_path=str(fmu_paths[name]),
                                                                instance_name=name.lower()))
        vr[name] = {v.name: v.valueReference for v in read_model_description(str(fmu_paths[name])).modelVariables}
    assert execution.integer_initial_value(index["ElevatorDynamics"], vr["ElevatorDynamics"]["stiffness_mode"], mode)
    connections = [("AeroLoad", "z", "RailExcitation", "z")]
    connections += [("AeroLoad", n, "ElevatorDynamics", n) for n in AERO_OUTPUTS]
    connections += [("RailExcitation", n, "ElevatorDynamics", n) for n in EXCITATIONS]
    for src, out, dst, inp in connections:
        assert execution.connect_real_variables(index[src], vr[src][out], index[dst], vr[dst][inp]) == 0
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    refs = [vr["ElevatorDynamics"][n] for n in OUTPUT_NAMES]
    rows = []
    for _ in range(n_steps):
        assert execution.step(1)
        rows.append(observer.last_real_values(index["ElevatorDynamics"], refs))
    return np.array(rows)


@pytest.mark.slow  # builds FMUs (fixtures through request)
@pytest.mark.parametrize("native", [False, True], ids=["python", "native"])
def test_libcosim_runs_the_fmus_like_our_jacobi_loop(request, native: bool) -> None:
    """libcosim (an independent FMI importer) steps all FMUs, then transfers: a Jacobi loop
    (on the Python FMUs and on their native builds)."""
    if native:
        natives = request.getfixturevalue("native_fmus")
        fmu_paths = {name: natives[name] for name in BUILTIN_FMUS}
    else:
        fmu_paths = request.getfixturevalue("fmu_paths")
    cosim_rows = _libcosim_run(fmu_paths, 200, 1_000_000, mode=1)
    loop_rows = run_chain(fmu_paths, 0.2, 1e-3, {"ElevatorDynamics": {"stiffness_mode": 1}}, algorithm="jacobi")
    assert max_relative_difference(cosim_rows, loop_rows[1:]) <= 1e-9
    assert np.max(np.abs(cosim_rows[:, 0])) > 0
