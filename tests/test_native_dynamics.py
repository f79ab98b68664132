"""The native ElevatorDynamics FMU against the Python one, FMI 2.0 and 3.0.

In a plain FMPy loop fed with the paper ride's aero loads and rail excitation (the Python
AeroLoad/RailExcitation physics), every stiffness mode the native build has, the printed
variants, damped Newmark and substeps 1 and 3 (the nonlinear mode: equal bits, as ec_nonlinear
follows the Python's defined arithmetic); a restored FMU state continues bit for bit;
bad parameters, inputs and steps are refused with the Python FMU's very messages; and through
our master on the paper scenario. Outputs agree to round-off: the C sums its products in
another order than NumPy's BLAS (tests/test_native_linear.py measures the paper ride at
~3e-13 of each output's peak); the bound is 1e-12.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import pytest

from components.aero import AERO_NAMES
from components.dynamics import OUTPUT_NAMES
from components.rail import EXCITATION_NAMES
from tests.native_dyn import paper_inputs, peak_relative
from tests.test_native_nonlinear import numpy_exp_log_are_libm
from tests.native_host import open_instance as _open  # moved there by native-rail (merge fix, native-nl)

pytestmark = pytest.mark.slow
INPUTS = AERO_NAMES + EXCITATION_NAMES
RTOL = 1e-12
H = 1e-3


@pytest.fixture(scope="module")
def dyn_fmus(native_fmus, tmp_path_factory) -> dict[tuple[str, int], Path]:
    """(kind, FMI version) -> FMU: the Python ElevatorDynamics and its native build."""
    from fmus.build import builtin_fmu_path

    base = tmp_path_factory.mktemp("dyn_fmus")
    fmus = {}
    for version in (2, 3):
        fmus["python", version] = builtin_fmu_path("ElevatorDynamics", base / f"python{version}", fmi_version=version)
        fmus["native", version] = native_fmus["ElevatorDynamics", version]
    return fmus


@pytest.fixture(scope="module")
def ride() -> np.ndarray:
    return paper_inputs(22000)


def _reals(inst, names) -> list[float]:
    vrs = [inst.vr[n] for n in names]
    return list(inst.fmu.getReal(vrs) if inst.version == 2 else inst.fmu.getFloat64(vrs))


def _set_inputs(inst, u) -> None:
    vrs = [inst.vr[n] for n in INPUTS]
    (inst.fmu.setReal if inst.version == 2 else inst.fmu.setFloat64)(vrs, [float(x) for x in u])


def _stepped(inst, U: np.ndarray, n0: int, n1: int) -> list[list[float]]:
    rows = []
    for n in range(n0, n1):
        _set_inputs(inst, U[n + 1])
        inst.step(n * H, H)
        rows.append(_reals(inst, OUTPUT_NAMES))
    return rows


class _StartFailed(Exception):
    """exitInitializationMode failed (FMPy raises): the instance, for its messages."""

    def __init__(self, inst) -> None:
        super().__init__("initialization failed")
        self.inst = inst


def _started(path: Path, parameters: Mapping[str, Any], U: np.ndarray, name: str = "dyn"):
    """An instance initialized with ``parameters`` and the inputs ``U[0]`` at t = 0."""
    inst = _open(path, name)
    try:
        if inst.version == 2:
            inst.fmu.setupExperiment(startTime=0.0)
            inst.fmu.enterInitializationMode()
        else:
            inst.fmu.enterInitializationMode(startTime=0.0)
        inst.set(parameters)
        _set_inputs(inst, U[0])
        inst.fmu.exitInitializationMode()
    except Exception as exc:
        raise _StartFailed(inst) from exc
    return inst


def _run(path: Path, parameters: Mapping[str, Any], U: np.ndarray) -> np.ndarray:
    """Outputs after initialization with U[0] and after each doStep with U[n] at its end."""
    inst = _started(path, parameters, U)
    try:
        rows = [_reals(inst, OUTPUT_NAMES)] + _stepped(inst, U, 0, len(U) - 1)
        assert not inst.errors(), inst.messages
        return np.array(rows)
    finally:
        inst.close()


def _compare(dyn_fmus, version: int, parameters: Mapping[str, Any], U: np.ndarray) -> float:
    native = _run(dyn_fmus["native", version], parameters, U)
    python = _run(dyn_fmus["python", version], parameters, U)
    difference = float(np.max(peak_relative(native, python)))
    assert difference <= RTOL, (parameters, difference)
    assert np.std(python[:, 0]) > 0
    return difference


CASES = {
    "fixed": {"stiffness_mode": 0},
    "quasi_static": {"stiffness_mode": 1},
    "fixed-printed": {"stiffness_mode": 0, "excitation_signs": 1, "matrices": 1},
    "quasi_static-printed-signs": {"stiffness_mode": 1, "excitation_signs": 1},
    "quasi_static-printed-matrices": {"stiffness_mode": 1, "matrices": 1},
    "quasi_static-damped-newmark": {"stiffness_mode": 1, "beta": 0.3025, "gamma": 0.6},
    "quasi_static-substeps-3": {"stiffness_mode": 1, "substeps": 3},
    "fixed-substeps-3": {"stiffness_mode": 0, "substeps": 3},
    "nonlinear": {"stiffness_mode": 2},
    "nonlinear-printed-substeps-3": {"stiffness_mode": 2, "excitation_signs": 1, "matrices": 1, "substeps": 3},
}


#: FMI 3.0 shares the model and the core with FMI 2.0: a few cases there
RIDE_CASES = [(2, case) for case in CASES] + [(3, case) for case in ("fixed", "quasi_static-substeps-3",
                                                                     "nonlinear-printed-substeps-3")]


@pytest.mark.parametrize("version, case", RIDE_CASES, ids=[f"fmi{v}-{c}" for v, c in RIDE_CASES])
def test_ride_start_equals_the_python_fmu(dyn_fmus, ride, version, case):
    difference = _compare(dyn_fmus, version, CASES[case], ride[:1001])
    if CASES[case]["stiffness_mode"] == 2 and numpy_exp_log_are_libm():
        assert difference == 0.0  # the nonlinear mode's arithmetic is defined: equal bits


def test_the_whole_paper_ride(dyn_fmus, ride):
    _compare(dyn_fmus, 2, {"stiffness_mode": 1}, ride)  # the fixed mode's: tests/test_native_linear.py


@pytest.mark.parametrize("parameters", [{"stiffness_mode": 1}, {"stiffness_mode": 0, "substeps": 3},
                                        {"stiffness_mode": 2}], ids=["quasi_static", "fixed-substeps-3", "nonlinear"])
def test_a_restored_state_continues_bit_for_bit(dyn_fmus, ride, parameters):
    """Into the same instance (a rollback) and into a fresh one (a new model built from the state)."""
    for version in (2, 3):
        path = dyn_fmus["native", version]
        inst = _started(path, parameters, ride)
        try:
            _stepped(inst, ride, 0, 300)
            get, put, serialize, deserialize = (
                ("getFMUstate", "setFMUstate", "serializeFMUstate", "deSerializeFMUstate") if version == 2
                else ("getFMUState", "setFMUState", "serializeFMUState", "deserializeFMUState"))
            state = getattr(inst.fmu, get)()
            blob = getattr(inst.fmu, serialize)(state)
            ahead = _stepped(inst, ride, 300, 600)
            getattr(inst.fmu, put)(state)
            assert _stepped(inst, ride, 300, 600) == ahead
            fresh = _open(path, "fresh")
            try:
                getattr(fresh.fmu, put)(getattr(fresh.fmu, deserialize)(blob))
                assert _stepped(fresh, ride, 300, 600) == ahead
            finally:
                fresh.close()
        finally:
            inst.close()


def _messages(path: Path, parameters: Mapping[str, Any], u0=None, steps=()) -> list[str]:
    """Error messages of an initialization with ``parameters`` and inputs ``u0``, then of ``steps`` ((t, h, u))."""
    U = np.zeros((1, 17)) if u0 is None else np.asarray(u0, dtype=float)[None]
    inst = None
    try:
        inst = _started(path, parameters, U)
        for t, h, u in steps:
            _set_inputs(inst, u)
            try:
                inst.step(t, h)
            except Exception:  # FMPy raises on fmi2Error/fmi2Discard; the messages are compared
                pass
    except _StartFailed as failed:
        inst = failed.inst
    finally:
        messages = inst.errors()
        inst.close()
    return messages


def test_bad_input_is_refused_with_the_python_messages(dyn_fmus):
    zero, nan = np.zeros(17), np.where(np.arange(17) == 6, np.nan, 0.0)
    inf = np.where(np.arange(17) == 0, np.inf, 0.0)
    cases = [({"m_cf": 0.0}, None, ()), ({"k_s": -1.0}, None, ()), ({"nu_r": 0.5}, None, ()),
             ({"nu_r": 0.6}, None, ()), ({"J_z": float("nan")}, None, ()), ({"F_pre": 1e9}, None, ()),
             ({"beta": 0.0}, None, ()), ({"beta": 0.7}, None, ()), ({"gamma": -0.1}, None, ()),
             ({"stiffness_mode": -1}, None, ()), ({"stiffness_mode": 3}, None, ()), ({"substeps": 0}, None, ()),
             ({"stiffness_mode": 2, "beta": 0.0}, None, ()), ({"stiffness_mode": 2}, nan, ()),
             ({"stiffness_mode": 2}, None, [(0.0, H, np.full(17, 0.5))]),            # beyond the Hertz law
             ({"substeps": 1001}, None, ()), ({"excitation_signs": 2}, None, ()), ({"matrices": -1}, None, ()),
             ({}, nan, ()), ({}, np.full(17, 1e308), ()),
             ({"stiffness_mode": 1}, None, [(0.0, H, zero), (H, 2 * H, zero)]),      # another h
             ({}, None, [(0.0, H, zero), (0.5 * H, H, zero)]),                       # off the grid
             ({}, None, [(0.0, H, zero), (3 * H, H, zero)]),                         # not the FMU's time
             ({}, None, [(0.0, H, zero), (5 * H, 1e-10, zero)]),                     # a sliver elsewhere
             ({}, None, [(0.0, H, zero), (H, 1e-10, zero), (H, H, inf)]),            # a sliver, then inf
             ({"substeps": 3}, None, [(0.0, H, zero), (2 * H, H, zero)])]
    for version in (2, 3):
        for parameters, u0, steps in cases:
            native = _messages(dyn_fmus["native", version], parameters, u0, steps)
            python = _messages(dyn_fmus["python", version], parameters, u0, steps)
            assert native == python, (version, parameters, steps)
            assert native, (parameters, steps)


def test_the_master_runs_the_paper_scenario_on_the_native_fmu(dyn_fmus, tmp_path_factory):
    from cosim.execution import Execution
    from cosim.scenario import default_fmu_resolver, load_scenario
    from cosim.system import resolve_system
    from fmus import build

    folder = tmp_path_factory.mktemp("paper_fmus")

    def resolver(native: bool):
        def resolve(spec, scenario_dir):
            if spec == "builtin:ElevatorDynamics" and native:
                return dyn_fmus["native", 2]
            if spec.startswith("builtin:"):
                return build.builtin_fmu_path(spec.split(":", 1)[1], build_dir=folder)
            return default_fmu_resolver(spec, scenario_dir)
        return resolve

    sc = load_scenario(Path(__file__).resolve().parents[1] / "scenarios" / "paper_timevarying.toml")
    sc.experiment = dataclasses.replace(sc.experiment, stop=3.0)
    frames = {}
    for native in (True, False):
        with Execution(resolve_system(sc, resolver(native))) as ex:
            frames[native] = ex.run()
    columns = [c for c in frames[False].columns if c.startswith("dyn.")]
    assert len(columns) == 29
    got, ref = frames[True][columns].to_numpy(), frames[False][columns].to_numpy()
    assert np.max(peak_relative(got, ref)) <= RTOL
