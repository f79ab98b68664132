"""Each FMU on its own through FMPy: values, errors, Reset, instances, FMU state, odd paths."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import types
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException

from components.dynamics import OUTPUT_NAMES, ElevatorDynamics as DynamicsModel
from components.params import DEFAULT_PARAMS
from components.profile import paper_profile
from components.rail import PositionRailExcitation, TimeRailExcitation
from fmus import build
from fmus._runtime import resource_dir_from_location
from fmus.build import BUILTIN_FMUS
from fmu_chain import AERO_OUTPUTS, EXCITATIONS, Slave, open_slave

pytestmark = pytest.mark.slow
ERROR = 3


@pytest.fixture
def slaves(fmu_paths: dict[str, Path]):
    """Factory of FMPy instances, closed after the test."""
    opened: list[Slave] = []

    def make(name: str, instance: str = "inst", unzipdir: Path | None = None) -> Slave:
        slave = open_slave(fmu_paths[name], instance, unzipdir)
        opened.append(slave)
        return slave

    yield make
    for slave in opened:
        slave.close()


def _start(slave: Slave, parameters: dict | None = None, t_start: float = 0.0) -> None:
    slave.fmu.setupExperiment(startTime=t_start)
    slave.fmu.enterInitializationMode()
    slave.set(parameters or {})
    slave.fmu.exitInitializationMode()


def _run_dyn(slave: Slave, n_steps: int, h: float = 1e-3, n0: int = 0) -> np.ndarray:
    """Step ElevatorDynamics with a deterministic load history; rows of all outputs."""
    rows = []
    for n in range(n0, n0 + n_steps):
        t_next = (n + 1) * h
        slave.set_real(AERO_OUTPUTS, [120.0 * np.sin(7.0 * t_next), 30.0, 5.0, -4.0, 8.0 * t_next])
        slave.set_real(EXCITATIONS, 1e-4 * np.sin(50.0 * t_next + np.arange(12)))
        slave.fmu.doStep(n * h, h)
        rows.append(slave.get_real(OUTPUT_NAMES))
    return np.array(rows)


# ---------------------------------------------------------------------- each FMU alone
def test_aero_load_closed_form_with_paper_profile(fmu_paths: dict[str, Path]) -> None:
    res = simulate_fmu(str(fmu_paths["AeroLoad"]), stop_time=22.0, step_size=0.01, output_interval=0.01)
    # the FMU evaluates on the exact grid n*h (FMPy's own time column accumulates rounding)
    t = np.arange(len(res)) * 0.01
    np.testing.assert_allclose(res["time"], t, atol=1e-9)
    z, v, a = paper_profile().evaluate(t)
    np.testing.assert_allclose(res["v"], v, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res["z"], z, rtol=0, atol=1e-9)
    np.testing.assert_allclose(res["a_z"], a, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res["F_hx"], 0.5 * 1.2 * 1.225 * v**2 * 3.8, rtol=1e-12, atol=1e-12)
    assert res["F_hx"].max() == pytest.approx(0.5 * 1.2 * 1.225 * 6.3**2 * 3.8, rel=1e-12)
    for name in ("F_hy", "M_pm", "M_ym", "M_rm"):
        assert np.all(res[name] == 0.0)


def test_aero_load_jerk_limited_profile_and_moments(fmu_paths: dict[str, Path]) -> None:
    start = {"profile": "jerk_limited", "v_max": 7.0, "a_max": 1.0, "j_max": 1.2, "distance": 100.0,
             "C_rm": 0.1, "ref_length": 2.0}
    res = simulate_fmu(str(fmu_paths["AeroLoad"]), stop_time=5.0, step_size=0.01, output_interval=0.01,
                       start_values=start)
    from components.profile import JerkLimitedProfile

    z, v, a = JerkLimitedProfile(7.0, 1.0, 1.2, 100.0).evaluate(np.arange(len(res)) * 0.01)
    np.testing.assert_allclose(res["v"], v, atol=1e-12)
    expected = 0.1 * 0.5 * 1.225 * v**2 * 3.8 * 2.0  # M = 1/2 C rho v^2 A l
    np.testing.assert_allclose(res["M_rm"], expected, rtol=1e-12, atol=1e-12)


def test_rail_time_mode_matches_components_and_ignores_step(fmu_paths: dict[str, Path]) -> None:
    fine = simulate_fmu(str(fmu_paths["RailExcitation"]), stop_time=0.2, step_size=1e-3, output_interval=1e-3)
    coarse = simulate_fmu(str(fmu_paths["RailExcitation"]), stop_time=0.2, step_size=4e-3, output_interval=4e-3)
    ref = TimeRailExcitation().excitation_many(np.arange(len(fine)) * 1e-3, 0.0)
    for i, name in enumerate(EXCITATIONS):
        np.testing.assert_allclose(fine[name], ref[:, i], rtol=0, atol=1e-15)
        np.testing.assert_allclose(coarse[name], fine[name][::4], rtol=0, atol=1e-15)
    assert np.std(fine["e_1"]) > 0


def test_rail_position_mode_reads_input_z(slaves) -> None:
    rail = slaves("RailExcitation")
    rail.fmu.setupExperiment(startTime=0.0)
    rail.fmu.enterInitializationMode()
    rail.set({"mode": "position", "seed": 3, "z": 1.0})
    rail.fmu.exitInitializationMode()
    ref = PositionRailExcitation(seed=3, shoe_spacing=4.2, top_offset=2.2)
    np.testing.assert_array_equal(rail.get_real(EXCITATIONS), ref.excitation(0.0, 1.0))
    for n, z in enumerate([1.01, 1.03, 1.06]):
        rail.set_real(["z"], [z])
        rail.fmu.doStep(n * 1e-3, 1e-3)
        np.testing.assert_array_equal(rail.get_real(EXCITATIONS), ref.excitation((n + 1) * 1e-3, z))


def test_dynamics_alone_stays_at_preloaded_rest(fmu_paths: dict[str, Path]) -> None:
    res = simulate_fmu(str(fmu_paths["ElevatorDynamics"]), stop_time=0.1, step_size=1e-3,
                       start_values={"stiffness_mode": 0})
    model = DynamicsModel(DEFAULT_PARAMS)
    assert np.all(res["a_cx"] == 0.0) and np.all(res["theta_z"] == 0.0)
    np.testing.assert_allclose(res["f_c5"], DEFAULT_PARAMS.F_pre, rtol=1e-14)
    np.testing.assert_allclose(res["k_c5"], model.contacts.k_pre, rtol=1e-14)


def test_dynamics_substeps_interpolate_inputs_linearly(slaves) -> None:
    """substeps=2 at h=2 ms with a load ramp equals the model at 1 ms with the ramp sampled."""
    dyn = slaves("ElevatorDynamics")
    _start(dyn, {"stiffness_mode": 2, "substeps": 2})
    model = DynamicsModel(DEFAULT_PARAMS, 1e-3, "nonlinear")
    model.initialize(np.zeros(5), np.zeros(12))
    ramp = np.array([400.0, -300.0, 20.0, 10.0, -15.0])
    for n in range(20):
        t_next = (n + 1) * 2e-3
        dyn.set_real(AERO_OUTPUTS, ramp * t_next)
        dyn.set_real(EXCITATIONS, np.full(12, 1e-2 * t_next))
        dyn.fmu.doStep(n * 2e-3, 2e-3)
        for k in (1, 2):
            t_k = n * 2e-3 + k * 1e-3
            model.step(ramp * t_k, np.full(12, 1e-2 * t_k))
        np.testing.assert_allclose(dyn.get_real(OUTPUT_NAMES), model.outputs(), rtol=1e-9, atol=1e-15)


def test_initial_acceleration_is_consistent_with_initial_inputs(slaves) -> None:
    dyn = slaves("ElevatorDynamics")
    dyn.fmu.setupExperiment(startTime=0.0)
    dyn.fmu.enterInitializationMode()
    dyn.set({"F_hx": 500.0, "stiffness_mode": 0})
    # outputs are initial unknowns: available in Initialization Mode already
    during = dyn.get_real(["a_cx"])[0]
    dyn.fmu.exitInitializationMode()
    model = DynamicsModel(DEFAULT_PARAMS, 1e-3, "fixed")
    model.initialize(np.array([500.0, 0, 0, 0, 0]), np.zeros(12))
    assert dyn.get_real(["a_cx"])[0] == during == model.outputs()[0] != 0.0


@pytest.mark.parametrize("name", BUILTIN_FMUS)
def test_declared_start_values_are_the_instance_values(fmu_paths: dict[str, Path], slaves, name: str) -> None:
    slave = slaves(name)
    slave.fmu.setupExperiment(startTime=0.0)
    slave.fmu.enterInitializationMode()  # FMI 2.0: no fmi2Get* before Initialization Mode
    for v in read_model_description(str(fmu_paths[name])).modelVariables:
        if v.start is None:
            continue
        if v.type == "Real":
            assert slave.fmu.getReal([v.valueReference])[0] == float(v.start), v.name
        elif v.type == "Integer":
            assert slave.fmu.getInteger([v.valueReference])[0] == int(v.start), v.name
        else:
            assert slave.fmu.getString([v.valueReference])[0].decode() == v.start, v.name


# ---------------------------------------------------------------------- error paths
@pytest.mark.parametrize("name, parameters, message", [
    ("RailExcitation", {"mode": "bogus"}, "mode must be one of"),
    ("RailExcitation", {"sg_window": 4}, "sg_window"),
    ("RailExcitation", {"mode": "measured"}, "needs profile_file"),
    ("AeroLoad", {"profile": "table", "profile_file": "/nonexistent/profile.csv"}, "not found"),
    ("ElevatorDynamics", {"m_cf": 0.0}, "m_cf must be > 0"),  # within its declared min 0: the model refuses it
    ("ElevatorDynamics", {"m_cf": -1.0}, "m_cf must be >= 0.0 (its declared min)"),
    ("ElevatorDynamics", {"stiffness_mode": 7}, "stiffness_mode"),
])
def test_model_error_gives_fmi2error_with_the_message(slaves, name: str, parameters: dict, message: str) -> None:
    slave = slaves(name)
    slave.fmu.setupExperiment(startTime=0.0)
    slave.fmu.enterInitializationMode()
    slave.set(parameters)
    with pytest.raises(FMICallException) as info:
        slave.fmu.exitInitializationMode()
    assert info.value.status == ERROR
    assert sum(message in m for m in slave.errors()) == 1, slave.messages
    with pytest.raises(FMICallException) as info:
        slave.fmu.doStep(0.0, 1e-3)  # refused until Reset
    assert info.value.status == ERROR
    assert any("error state" in m and message in m for m in slave.errors()), slave.messages
    # the instance survives: Reset gives a fresh, working instance
    slave.fmu.reset()
    _start(slave)
    slave.fmu.doStep(0.0, 1e-3)


def test_dynamics_refuses_changed_step_and_wrong_time(slaves) -> None:
    dyn = slaves("ElevatorDynamics")
    _start(dyn)
    dyn.fmu.doStep(0.0, 1e-3)
    with pytest.raises(FMICallException):
        dyn.fmu.doStep(1e-3, 2e-3)
    assert any("step size changed" in m for m in dyn.errors())
    dyn2 = slaves("ElevatorDynamics", "other")
    _start(dyn2)
    with pytest.raises(FMICallException):
        dyn2.fmu.doStep(5e-3, 1e-3)
    assert any("the FMU is at t=0.0" in m for m in dyn2.errors())


def test_do_step_before_initialization_is_an_error(slaves) -> None:
    aero = slaves("AeroLoad")
    aero.fmu.setupExperiment(startTime=0.0)
    with pytest.raises(FMICallException):
        aero.fmu.doStep(0.0, 1e-3)
    assert any("fmi2DoStep is not allowed in state Instantiated (illegal call sequence)" in m
               for m in aero.errors()), aero.messages


def test_wrong_value_reference_or_type_is_an_error_not_fatal(slaves) -> None:
    aero = slaves("AeroLoad")
    _start(aero)
    with pytest.raises(FMICallException) as info:
        aero.fmu.getReal([9999])
    assert info.value.status == ERROR
    with pytest.raises(FMICallException):
        aero.fmu.getInteger([aero.vr["v"]])
    assert any("fmi2GetReal failed" in m for m in aero.errors())
    assert any("fmi2GetInteger failed" in m and "not of type Integer" in m for m in aero.errors())
    with pytest.raises(FMICallException):
        aero.fmu.doStep(0.0, 1e-3)  # the instance is in an error state until Reset
    aero.fmu.reset()
    _start(aero)
    aero.fmu.doStep(0.0, 1e-3)


def test_fixed_parameter_cannot_change_after_initialization(slaves) -> None:
    dyn = slaves("ElevatorDynamics")
    _start(dyn)
    with pytest.raises(FMICallException) as info:
        dyn.set({"m_cf": 1.0})
    assert info.value.status == ERROR
    assert dyn.get_real(["m_cf"]) == [DEFAULT_PARAMS.m_cf]  # fmi2Get* is allowed in the Error state
    assert any("'m_cf' is fixed" in m for m in dyn.errors())
    with pytest.raises(FMICallException):  # FMI 2.0: after fmi2Error, Reset or a saved state
        dyn.fmu.doStep(0.0, 1e-3)


# ---------------------------------------------------------------------- Reset, instances
def test_reset_gives_a_fresh_run(slaves) -> None:
    dyn = slaves("ElevatorDynamics")
    _start(dyn, {"stiffness_mode": 1, "m_cf": 2500.0})
    first = _run_dyn(dyn, 40)
    dyn.fmu.reset()
    dyn.fmu.setupExperiment(startTime=0.0)
    dyn.fmu.enterInitializationMode()
    assert dyn.get_real(["m_cf"]) == [DEFAULT_PARAMS.m_cf]
    dyn.set({"stiffness_mode": 1, "m_cf": 2500.0})
    dyn.fmu.exitInitializationMode()
    np.testing.assert_array_equal(_run_dyn(dyn, 40), first)


def test_instances_are_independent(slaves) -> None:
    light, heavy = slaves("ElevatorDynamics", "light"), slaves("ElevatorDynamics", "heavy")
    _start(light, {"m_cf": 2000.0, "stiffness_mode": 0})
    _start(heavy, {"m_cf": 4000.0, "stiffness_mode": 0})
    rows_light, rows_heavy = [], []
    for n in range(30):  # interleaved, one step each
        rows_light.append(_run_dyn(light, 1, n0=n)[0])
        rows_heavy.append(_run_dyn(heavy, 1, n0=n)[0])
    alone = slaves("ElevatorDynamics", "alone")
    _start(alone, {"m_cf": 2000.0, "stiffness_mode": 0})
    np.testing.assert_array_equal(np.array(rows_light), _run_dyn(alone, 30))
    assert not np.allclose(np.array(rows_light)[:, 0], np.array(rows_heavy)[:, 0])


# ---------------------------------------------------------------------- FMU state
@pytest.mark.parametrize("mode", [0, 1, 2])
def test_dynamics_state_round_trip(slaves, mode: int) -> None:
    dyn = slaves("ElevatorDynamics")
    _start(dyn, {"stiffness_mode": mode})
    _run_dyn(dyn, 25)
    state = dyn.fmu.getFMUstate()
    blob = dyn.fmu.serializeFMUstate(state)
    reference = _run_dyn(dyn, 25, n0=25)
    dyn.fmu.setFMUstate(state)
    np.testing.assert_array_equal(_run_dyn(dyn, 25, n0=25), reference)
    restored = dyn.fmu.deSerializeFMUstate(blob)
    dyn.fmu.setFMUstate(restored)
    np.testing.assert_array_equal(_run_dyn(dyn, 25, n0=25), reference)
    # a fresh instance (other process state) resumes from the serialized state too
    fresh = slaves("ElevatorDynamics", "fresh")
    fresh.fmu.setFMUstate(fresh.fmu.deSerializeFMUstate(blob))
    np.testing.assert_array_equal(_run_dyn(fresh, 25, n0=25), reference)
    dyn.fmu.freeFMUstate(state)
    dyn.fmu.freeFMUstate(restored)


@pytest.mark.parametrize("name, outputs", [("AeroLoad", AERO_OUTPUTS + ("v", "z")),
                                           ("RailExcitation", EXCITATIONS)])
def test_source_state_round_trip(slaves, name: str, outputs: tuple) -> None:
    slave = slaves(name)
    _start(slave, {"mode": "position"} if name == "RailExcitation" else {})

    def run(n0: int) -> list:
        rows = []
        for n in range(n0, n0 + 10):
            if name == "RailExcitation":
                slave.set_real(["z"], [0.01 * n])
            slave.fmu.doStep(n * 0.1, 0.1)
            rows.append(slave.get_real(outputs))
        return rows

    run(0)
    blob = slave.fmu.serializeFMUstate(slave.fmu.getFMUstate())
    reference = run(10)
    slave.fmu.setFMUstate(slave.fmu.deSerializeFMUstate(blob))
    assert run(10) == reference


# ---------------------------------------------------------------------- host checks and paths
def test_warning_when_host_imported_a_different_components(slaves, monkeypatch) -> None:
    quiet = slaves("AeroLoad", "same")
    quiet.fmu.setupExperiment(startTime=0.0)  # the wrapper forwards queued messages on the next call
    assert not [m for s, m in quiet.messages if s == 1], "the checkout's components equals the bundled one"
    fake = types.ModuleType("components")
    fake.__version__ = "0.0.0-other"
    monkeypatch.setitem(sys.modules, "components", fake)
    warned = slaves("AeroLoad", "warned")
    warned.fmu.setupExperiment(startTime=0.0)
    assert any(s == 1 and "different 'components'" in m for s, m in warned.messages), warned.messages


def test_resource_location_decoding() -> None:
    assert resource_dir_from_location("file:///tmp/we%23ird%20%2520%20d%C3%AFr/resources") == \
        Path("/tmp/we#ird %20 dïr/resources")
    assert resource_dir_from_location("/plain/path/resources") == Path("/plain/path/resources")
    assert resource_dir_from_location(None) is None


WEIRD = "we#ird %20 dïr"


@pytest.mark.parametrize("folder", [WEIRD, "a b", "100%", "ü/#x", "sp ace#hash%25pct"])
def test_unpack_dir_with_spaces_hash_percent_and_non_ascii(tmp_path: Path, fmu_paths: dict[str, Path], slaves,
                                                          folder: str) -> None:
    """The wrapper decodes the percent-encoded resource URI FMPy passes (RFC 3986)."""
    unzipdir = Path(extract(str(fmu_paths["AeroLoad"]), str(tmp_path / folder)))
    aero = slaves("AeroLoad", "weird", unzipdir=unzipdir)
    _start(aero)
    aero.fmu.doStep(0.0, 1.0)
    assert aero.get_real(["v"])[0] == pytest.approx(float(paper_profile().evaluate(np.array([1.0]))[1][0]))


def test_tmpdir_with_odd_characters_in_a_fresh_process(tmp_path: Path, fmu_paths: dict[str, Path]) -> None:
    """FMPy's own temporary unpack folder under a TMPDIR with ``#``, ``%``, space and ``ü``."""
    tmpdir = tmp_path / WEIRD
    tmpdir.mkdir()
    script = f"from fmpy import simulate_fmu; print(len(simulate_fmu({str(fmu_paths['AeroLoad'])!r}, stop_time=0.01)))"
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300,
                            env={**os.environ, "TMPDIR": str(tmpdir)})
    assert result.returncode == 0, result.stderr
    assert result.stdout.split()[-1] == "11"


# ---------------------------------------------------------------------- tables and self-containment
def test_table_files(tmp_path: Path, slaves) -> None:
    profile = tmp_path / "profile.csv"
    profile.write_text("t,v\n0,0\n1,2\n3,2\n4,0\n")
    coefficients = tmp_path / "coefficients.csv"
    coefficients.write_text("v,C_hx,C_ym\n0,1.0,0.0\n2,2.0,0.5\n")
    aero = slaves("AeroLoad")
    _start(aero, {"profile": "table", "profile_file": str(profile), "coefficient_file": str(coefficients)})
    for n in range(20):
        aero.fmu.doStep(n * 0.1, 0.1)
    v, f_hx, m_ym = aero.get_real(["v", "F_hx", "M_ym"])
    assert v == pytest.approx(2.0)
    assert f_hx == pytest.approx(0.5 * 2.0 * 1.225 * 2.0**2 * 3.8)
    assert m_ym == pytest.approx(0.5 * 0.5 * 1.225 * 2.0**2 * 3.8 * 2.525)
    measured = tmp_path / "rail.csv"
    measured.write_text("t," + ",".join(f"e_{i}" for i in range(1, 7)) + "\n"
                        "0," + ",".join(["0"] * 6) + "\n1," + ",".join(str(i * 1e-3) for i in range(1, 7)) + "\n")
    rail = slaves("RailExcitation", "measured")
    _start(rail, {"mode": "measured", "profile_file": str(measured)})
    rail.fmu.doStep(0.0, 0.5)
    np.testing.assert_allclose(rail.get_real(EXCITATIONS), np.tile(0.5e-3 * np.arange(1, 7), 2), rtol=1e-12)


def test_fmus_run_without_the_checkout_and_without_pandas(tmp_path: Path, fmu_paths: dict[str, Path]) -> None:
    """The bundled components suffice: no checkout on sys.path, pandas not importable."""
    script = textwrap.dedent(f"""\
        import sys
        sys.modules["pandas"] = None  # any 'import pandas' now fails
        sys.path = [p for p in sys.path if p not in ("", {str(Path(build.__file__).parents[1])!r})]
        from fmpy import simulate_fmu
        for name, path in {dict((k, str(v)) for k, v in fmu_paths.items())!r}.items():
            result = simulate_fmu(path, stop_time=0.05, step_size=1e-3)
            assert len(result) == 51, name
        assert "components" not in sys.modules
        print("ok", flush=True)
        """)
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                            cwd=tmp_path, timeout=300)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "ok"


def test_aero_coefficients_are_tunable_between_steps(slaves) -> None:
    aero = slaves("AeroLoad")
    _start(aero)
    h, forces = 0.01, []
    for n in range(800):
        if n == 500:
            aero.set_real(["C_hx", "rho"], [2.4, 1.0])  # a retuned surrogate from t = 5 s on
        aero.fmu.doStep(n * h, h)
        forces.append(aero.get_real(["F_hx"])[0])
    t = (np.arange(800) + 1) * h
    v = paper_profile().velocity(t)
    expected = np.where(t <= 5.0 + 1e-12, 0.5 * 1.2 * 1.225, 0.5 * 2.4 * 1.0) * v**2 * 3.8
    np.testing.assert_allclose(forces, expected, rtol=1e-12, atol=1e-12)



def test_wrong_guid_gives_no_instance_and_one_error_line(fmu_paths: dict[str, Path], tmp_path: Path) -> None:
    from fmpy.fmi2 import FMU2Slave

    messages = []
    slave = open_slave(fmu_paths["AeroLoad"], "ok")  # the right GUID works
    slave.close()
    unzipdir = extract(str(fmu_paths["AeroLoad"]), str(tmp_path / "AeroLoad"))
    fmu = FMU2Slave(guid="{00000000-0000-0000-0000-000000000000}", unzipDirectory=unzipdir,
                    modelIdentifier="AeroLoad", instanceName="wrong")
    from fmpy.fmi2 import fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(lambda env, name, status, cat, msg: messages.append((status, msg)))
    with pytest.raises(Exception, match="Failed to instantiate"):
        fmu.instantiate(callbacks=callbacks)
    assert len(messages) == 1 and messages[0][0] == ERROR and b"does not match this FMU" in messages[0][1]
    fmu.freeLibrary()
