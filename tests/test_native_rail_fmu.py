"""The native RailExcitation FMU equals the Python one bit for bit, FMI 2.0 and 3.0, in a plain FMPy loop.

Every mode (time, position, measured CSV of 6 and 12 columns against t and z), several seeds and
Savitzky-Golay windows, steps on and off the grid, FMU state round trips; and bad input refused
with the Python FMU's very messages. A few seconds of ride per case; the whole paper ride once
per FMI version.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Optional, Sequence

import numpy as np
import pytest

from components.rail import EXCITATION_NAMES
from native_host import Instance, open_instance

pytestmark = pytest.mark.slow
FMI_VERSIONS = (2, 3)


@pytest.fixture(scope="module")
def rail_fmus(tmp_path_factory, native_fmus) -> dict[tuple[str, int], Path]:
    """(kind, FMI version) -> FMU: the Python RailExcitation and its native build."""
    from fmus.build import builtin_fmu_path

    base = tmp_path_factory.mktemp("rail_fmus")
    fmus = {}
    for version in FMI_VERSIONS:
        fmus["python", version] = builtin_fmu_path("RailExcitation", base / f"python{version}", fmi_version=version)
        fmus["native", version] = native_fmus["RailExcitation", version]
    return fmus


def _outputs(inst: Instance) -> list[float]:
    return inst.get(EXCITATION_NAMES)


def _ride_z(t: np.ndarray) -> np.ndarray:
    """A car speeding up to ~3 m/s from 1 m: z [m] at times t [s]."""
    return 1.0 + 3.0 * t**2 / (1.0 + t)


def _run(path: Path, parameters: Mapping[str, Any], times: Sequence[float]) -> np.ndarray:
    """Outputs after initialization and after each doStep(times[i], times[i+1] - times[i]), z at the step end."""
    inst = open_instance(path)
    try:
        inst.start({**parameters, "z": float(_ride_z(np.array(times[0])))})
        rows = [_outputs(inst)]
        for t0, t1 in zip(times[:-1], times[1:]):
            inst.set({"z": float(_ride_z(np.array(t1)))})
            inst.step(t0, t1 - t0)
            rows.append(_outputs(inst))
        assert not inst.errors(), inst.messages
        return np.array(rows)
    finally:
        inst.close()


def _both(rail_fmus, version: int, parameters: Mapping[str, Any], times: Sequence[float]) -> None:
    native = _run(rail_fmus["native", version], parameters, times)
    python = _run(rail_fmus["python", version], parameters, times)
    np.testing.assert_array_equal(native, python)
    assert np.std(native[:, 0]) > 0


def _write_csv(path: Path, first: str, n_cols: int, seed: int) -> str:
    rng = np.random.default_rng(seed)
    x = np.cumsum(rng.uniform(0.01, 0.2, 80)) - (1.0 if first == "t" else -0.5)
    E = rng.normal(size=(x.size, n_cols)) * 1e-3
    header = ",".join([first] + list(EXCITATION_NAMES[:n_cols]))
    np.savetxt(path, np.column_stack([x, E]), delimiter=",", header=header, comments="", fmt="%.17g")
    return str(path)


GRID = list(np.arange(1001) * 1e-3)  # 1 s of ride at 1 ms (noise blocks of 4096 samples: crossed at 1e-4 s)


@pytest.mark.parametrize("version", FMI_VERSIONS)
@pytest.mark.parametrize("parameters", [
    {}, {"seed": 3}, {"seed": 2**31 - 1, "sg_window": 11, "sg_polyorder": 2}, {"seed": 7, "sg_window": 51,
                                                                                "sg_polyorder": 5},
    {"sg_window": 1, "sg_polyorder": 0, "sample_interval": 1e-4}, {"seed": 9, "sample_interval": 1e-4},
    {"sigma": 1e-3, "sample_interval": 3e-3},
    {"mode": "position", "seed": 3}, {"mode": "position", "sg_window": 31, "sg_polyorder": 4,
                                      "sample_spacing": 2e-3, "shoe_spacing": 3.0, "top_offset": 1.0},
])
def test_noise_modes_equal_the_python_fmu(rail_fmus, version, parameters):
    _both(rail_fmus, version, parameters, GRID)


@pytest.mark.parametrize("version", FMI_VERSIONS)
@pytest.mark.parametrize("first,n_cols", [("t", 6), ("z", 6), ("t", 12), ("z", 12)])
def test_measured_tables_equal_the_python_fmu(rail_fmus, tmp_path, version, first, n_cols):
    path = _write_csv(tmp_path / f"rail_{first}{n_cols}.csv", first, n_cols, n_cols)
    _both(rail_fmus, version, {"mode": "measured", "profile_file": path, "top_offset": 0.7}, GRID[:1500])


@pytest.mark.parametrize("version", FMI_VERSIONS)
@pytest.mark.parametrize("mode", ["time", "position"])
def test_steps_off_the_grid_and_other_step_sizes(rail_fmus, version, mode):
    rng = np.random.default_rng(1)
    times = list(np.concatenate([[0.0], np.cumsum(rng.uniform(1e-4, 7e-3, 400))]))  # a variable-step master
    _both(rail_fmus, version, {"mode": mode, "seed": 5}, times)
    _both(rail_fmus, version, {"mode": mode, "seed": 5}, list(np.arange(500) * 4e-3 + 0.25))  # h = 4 ms from 0.25 s


@pytest.mark.parametrize("version", FMI_VERSIONS)
def test_the_whole_paper_ride(rail_fmus, version):
    _both(rail_fmus, version, {"seed": 1}, list(np.arange(22001) * 1e-3))


def _states(inst: Instance) -> tuple:
    """(get, set, serialize, deserialize) of the instance's FMU state functions."""
    f = inst.fmu
    if inst.version == 2:
        return f.getFMUstate, f.setFMUstate, f.serializeFMUstate, f.deSerializeFMUstate
    return f.getFMUState, f.setFMUState, f.serializeFMUState, f.deserializeFMUState


def _steps(inst: Instance, n0: int, n1: int) -> list:
    rows = []
    for n in range(n0, n1):
        inst.set({"z": 0.05 * n})
        inst.step(n * 0.1, 0.1)
        rows.append(_outputs(inst))
    return rows


@pytest.mark.parametrize("version", FMI_VERSIONS)
@pytest.mark.parametrize("mode", ["time", "position"])
def test_state_round_trip_continues_bit_for_bit(rail_fmus, version, mode):
    outputs = {}
    for kind in ("native", "python"):
        inst = open_instance(rail_fmus[kind, version])
        try:
            inst.start({"mode": mode, "seed": 4})
            _steps(inst, 0, 30)
            get, _, serialize, _ = _states(inst)
            blob = serialize(get())
            rows = _steps(inst, 30, 60)
            fresh = open_instance(rail_fmus[kind, version], "fresh")  # a new instance resumes from the bytes
            try:
                _, set_state, _, deserialize = _states(fresh)
                set_state(deserialize(blob))
                assert _steps(fresh, 30, 60) == rows
            finally:
                fresh.close()
            outputs[kind] = rows
        finally:
            inst.close()
    assert outputs["native"] == outputs["python"]


def _refusal(path: Path, parameters: Mapping[str, Any], z: Optional[float] = None) -> list[str]:
    """The error messages of an initialization (and, with z, of a step reading z) with ``parameters``."""
    inst = open_instance(path)
    try:
        try:
            inst.start(parameters)
            if z is not None:
                inst.set({"z": z})
                inst.step(0.0, 1e-3)
        except Exception:  # FMPy raises on fmi2Error; the messages are what is compared
            pass
        return inst.errors()
    finally:
        inst.close()


def _bad_files(tmp_path: Path) -> dict[str, str]:
    files = {"missing_e6": "t,e_1,e_2,e_3,e_4,e_5\n0,0,0,0,0,0\n1,1,1,1,1,1\n",
             "not_increasing": "z,e_1,e_2,e_3,e_4,e_5,e_6\n0,0,0,0,0,0,0\n0,1,1,1,1,1,1\n",
             "twelve_missing": "t," + ",".join(EXCITATION_NAMES[:7]) + "\n0" + ",0" * 7 + "\n",
             "bad_first": "time,e_1\n0,0\n"}
    out = {}
    for name, text in files.items():
        (tmp_path / f"{name}.csv").write_text(text)
        out[name] = str(tmp_path / f"{name}.csv")
    out["absent"] = str(tmp_path / "absent.csv")
    return out


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # the Python FMU's numpy on coordinates beyond int64
@pytest.mark.parametrize("version", FMI_VERSIONS)
def test_bad_input_is_refused_with_the_python_messages(rail_fmus, tmp_path, version):
    files = _bad_files(tmp_path)
    cases = [({"mode": "bogus"}, None), ({"sg_window": 4}, None), ({"sg_window": 3, "sg_polyorder": 3}, None),
             ({"sg_polyorder": -1}, None), ({"sigma": -1e-3}, None), ({"seed": -1}, None),
             ({"sg_window": 1003}, None), ({"sample_interval": 0.0}, None), ({"mode": "measured"}, None),
             ({"mode": "position", "shoe_spacing": 0.0}, None), ({"mode": "position"}, float("nan")),
             ({"mode": "time"}, float("inf")), ({"mode": "position", "top_offset": 1e308}, None),
             ({"mode": "position"}, 1e300), ({"sg_polyorder": -2**31}, None), ({"mode": "\xff"}, None)]
    cases += [({"mode": "measured", "profile_file": path}, None) for path in files.values()]
    for parameters, z in cases:
        native = _refusal(rail_fmus["native", version], parameters, z)
        python = _refusal(rail_fmus["python", version], parameters, z)
        assert native == python, parameters
        if z is None or parameters.get("mode") == "position":
            assert native, parameters  # refused (time mode ignores z on the grid, as the Python does)
