"""The FMI 3.0 builds of our three FMUs (``build-fmus --fmi-version 3``), through FMPy.

* FMPy's ``validate_fmu`` finds no problem;
* ``fmpy.simulate_fmu`` runs each;
* the FMU-state round trip (get, serialize, deserialize, set) resumes bit for bit,
  ``time`` included;
* the paper ride (``scenarios/paper_timevarying.toml``'s components, connections and
  parameters) stepped with a plain FMPy ``FMU3Slave`` loop equals the same loop on the
  FMI 2.0 FMUs (``FMU2Slave``) bit for bit;
* FMI 3.0 specifics: ``time``, ``fmi3DoStep``'s outputs, the state machine's messages
  named with FMI 3.0 functions, unsupported types refused with a message.
"""

from __future__ import annotations

import ctypes
import re
import shutil
import sys
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import pytest

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from fmus.build import BUILTIN_FMUS, build_all

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper_timevarying.toml"


@pytest.fixture(scope="module")
def fmus3(tmp_path_factory) -> dict[str, Path]:
    return build_all(tmp_path_factory.mktemp("fmi3"), fmi_version=3)


@pytest.fixture(scope="module")
def fmus2(tmp_path_factory) -> dict[str, Path]:
    return build_all(tmp_path_factory.mktemp("fmi2"), fmi_version=2)


# ---------------------------------------------------------------------- a version-neutral FMPy slave
class Slave:
    """One FMU instance through FMPy's ``FMU2Slave`` or ``FMU3Slave``, by variable name."""

    def __init__(self, path: Path, name: str, workdir: Path) -> None:
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave
        from fmpy.fmi3 import FMU3Slave

        self.md = read_model_description(str(path))
        self.version = 3 if self.md.fmiVersion.startswith("3") else 2
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.types = {v.name: v.type for v in self.md.modelVariables}
        self.messages: list[tuple[int, str]] = []
        unzipped = extract(str(path), unzipdir=str(workdir / f"{name}_{self.version}"))
        cls = FMU3Slave if self.version == 3 else FMU2Slave
        self.fmu = cls(guid=self.md.guid, unzipDirectory=unzipped,
                       modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        if self.version == 3:
            def log(env: Any, status: int, category: bytes, message: bytes) -> None:
                self.messages.append((int(status), message.decode()))

            self.fmu.instantiate(logMessage=log)
        else:
            self.fmu.instantiate()

    def set(self, values: Mapping[str, Any]) -> None:
        for name, value in values.items():
            kind, vr = self.types[name], [self.vr[name]]
            if kind in ("Real", "Float64"):
                (self.fmu.setFloat64 if self.version == 3 else self.fmu.setReal)(vr, [float(value)])
            elif kind in ("Integer", "Int32"):
                (self.fmu.setInt32 if self.version == 3 else self.fmu.setInteger)(vr, [int(value)])
            elif kind == "Boolean":
                self.fmu.setBoolean(vr, [bool(value)])
            else:
                self.fmu.setString(vr, [str(value)])

    def get(self, names: list[str]) -> list[float]:
        vrs = [self.vr[n] for n in names]
        return self.fmu.getFloat64(vrs) if self.version == 3 else self.fmu.getReal(vrs)

    def enter_initialization(self, start: float) -> None:
        if self.version == 3:
            self.fmu.enterInitializationMode(startTime=start)
        else:
            self.fmu.setupExperiment(startTime=start)
            self.fmu.enterInitializationMode()

    def step(self, t: float, h: float) -> None:
        result = self.fmu.doStep(t, h)
        if self.version == 3:
            assert result == (False, False, False, t + h)

    def close(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()


def _connections(scenario: Mapping[str, Any]) -> list[tuple[str, str, str, str]]:
    """``(from component, variable, to component, variable)`` with ``range:`` expanded."""
    out = []
    for src, dst in scenario["connections"].items():
        pairs = [(src, dst)]
        match = re.fullmatch(r"range:(.*)\{(\d+)\.\.(\d+)\}", src)
        if match:
            dst_base = re.fullmatch(r"range:(.*)\{\d+\.\.\d+\}", dst).group(1)
            pairs = [(f"{match.group(1)}{i}", f"{dst_base}{i}")
                     for i in range(int(match.group(2)), int(match.group(3)) + 1)]
        for a, b in pairs:
            (ca, va), (cb, vb) = a.split(".", 1), b.split(".", 1)
            out.append((ca, va, cb, vb))
    return out


def paper_ride(fmus: Mapping[str, Path], workdir: Path, stop: float | None = None) -> np.ndarray:
    """The paper ride through ``fmus`` (Gauss-Seidel in component order): every Real/Float64
    output of every component at every communication point, shape ``(n_steps + 1, n_outputs)``."""
    scenario = tomllib.loads(PAPER.read_text(encoding="utf-8"))
    exp = scenario["experiment"]
    start, h = float(exp["start"]), float(exp["step"])
    n_steps = int(round(((stop if stop is not None else exp["stop"]) - start) / h))
    slaves = {}
    for comp in scenario["components"]:
        fmu_name = comp["fmu"].split(":", 1)[1]
        slaves[comp["name"]] = s = Slave(fmus[fmu_name], comp["name"], workdir)
        s.set(comp.get("parameters", {}))
    order = [comp["name"] for comp in scenario["components"]]
    links = _connections(scenario)
    outputs = {name: [v.name for v in s.md.modelVariables if v.causality == "output"] for name, s in slaves.items()}

    def transfer(into: str) -> None:
        for ca, va, cb, vb in links:
            if cb == into:
                slaves[cb].set({vb: slaves[ca].get([va])[0]})

    def record() -> list[float]:
        return [x for name in order for x in slaves[name].get(outputs[name])]

    for name in order:
        slaves[name].enter_initialization(start)
    for name in order:  # initial values along the connections, sources first
        transfer(name)
    for name in order:
        slaves[name].fmu.exitInitializationMode()
    rows = [record()]
    for n in range(n_steps):
        t = start + n * h
        for name in order:
            transfer(name)
            slaves[name].step(t, h)
        rows.append(record())
    for s in slaves.values():
        s.close()
    return np.array(rows)


# ---------------------------------------------------------------------- tests
def test_fmpy_validates_the_fmi3_fmus(fmus3) -> None:
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    for name, path in fmus3.items():
        assert validate_fmu(str(path)) == [], name
        md = read_model_description(str(path))
        assert md.fmiVersion == "3.0"
        assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
        assert md.guid  # the instantiationToken


def test_fmi3_variables_are_the_fmi2_variables(fmus2, fmus3) -> None:
    """Same names, value references, causalities, starts and units, plus FMI 3.0's ``time``."""
    from fmpy import read_model_description

    kinds = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"}
    for name in BUILTIN_FMUS:
        v2 = {v.name: v for v in read_model_description(str(fmus2[name])).modelVariables}
        v3 = {v.name: v for v in read_model_description(str(fmus3[name])).modelVariables}
        assert set(v3) == set(v2) | {"time"}
        assert v3["time"].causality == "independent"
        assert v3["time"].valueReference not in {v.valueReference for v in v2.values()}
        for var, a in v2.items():
            b = v3[var]
            assert (b.valueReference, b.causality, b.variability, kinds[a.type], b.unit) == \
                (a.valueReference, a.causality, a.variability, b.type, a.unit), (name, var)
            assert str(b.start) == str(a.start), (name, var)


def test_simulate_fmu_runs_each_fmi3_fmu(fmus3, fmus2) -> None:
    import fmpy

    for name, path in fmus3.items():
        r3 = fmpy.simulate_fmu(str(path), stop_time=0.05, step_size=1e-3, output_interval=1e-3)
        r2 = fmpy.simulate_fmu(str(fmus2[name]), stop_time=0.05, step_size=1e-3, output_interval=1e-3)
        assert len(r3) > 10
        for column in r2.dtype.names:
            assert np.array_equal(r3[column], r2[column]), (name, column)


def test_paper_ride_fmi3_equals_fmi2_bit_for_bit(fmus2, fmus3, tmp_path) -> None:
    """Deliverable 3 from the FMU side: the whole 22 s paper ride, plain FMPy loops."""
    ride3 = paper_ride(fmus3, tmp_path)
    ride2 = paper_ride(fmus2, tmp_path)
    assert ride3.shape == ride2.shape and ride3.shape[0] == 22001
    assert np.abs(ride2).max() > 0  # the ride moves the car
    assert np.array_equal(ride3, ride2)


def test_fmu_state_round_trip_resumes_exactly(fmus3, tmp_path) -> None:
    """Get, serialize, deserialize and set a state mid-ride: the continuation is bit-identical,
    ``time`` is restored with it; a foreign byte string is refused with a message."""
    s = Slave(fmus3["ElevatorDynamics"], "dyn", tmp_path)
    s.set({"F_hx": 100.0})
    s.enter_initialization(0.0)
    s.fmu.exitInitializationMode()
    h = 1e-3
    outs = [v.name for v in s.md.modelVariables if v.causality == "output"]
    for n in range(20):
        s.set({"e_1": 1e-4 * np.sin(n)})
        s.step(n * h, h)
    state = s.fmu.getFMUState()
    blob = s.fmu.serializeFMUState(state)
    s.fmu.freeFMUState(state)

    def continuation() -> list[list[float]]:
        rows = []
        for n in range(20, 40):
            s.set({"e_1": 1e-4 * np.cos(n)})
            s.step(n * h, h)
            rows.append(s.get(outs + ["time"]))
        return rows

    first = continuation()
    restored = s.fmu.deserializeFMUState(blob)
    s.fmu.setFMUState(restored)
    s.fmu.freeFMUState(restored)
    assert s.get(["time"]) == [20 * h]
    assert continuation() == first
    assert first[-1][-1] == 40 * h and any(x != 0 for x in first[-1][:-1])
    from fmpy.fmi1 import FMICallException

    with pytest.raises(FMICallException):
        s.fmu.deserializeFMUState(b"not a state" * 10)
    assert s.messages and s.messages[-1][0] == 3 and "fmi3DeserializeFMUState" in s.messages[-1][1], s.messages
    s.close()


@pytest.mark.slow  # builds FMUs (fixtures through request)
@pytest.mark.parametrize("native", [False, True], ids=["python", "native"])
def test_fmi3_calls_name_fmi3_functions_and_refuse_what_is_not_there(request, native: bool, tmp_path) -> None:
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi3 import fmi3ValueReference

    fmu = request.getfixturevalue("native_fmus")["AeroLoad", 3] if native else request.getfixturevalue("fmus3")["AeroLoad"]
    s = Slave(fmu, "aero", tmp_path)
    with pytest.raises(FMICallException):  # before initialization
        s.fmu.doStep(0.0, 1e-3)
    assert any("fmi3DoStep is not allowed in state Instantiated" in m for _, m in s.messages), s.messages
    assert not any("fmi2" in m for _, m in s.messages)
    s.enter_initialization(0.0)
    s.fmu.exitInitializationMode()
    with pytest.raises(FMICallException):  # no Event Mode
        s.fmu.enterStepMode()
    assert "hasEventMode=false" in s.messages[-1][1]
    with pytest.raises(FMICallException):  # no UInt8 variables
        s.fmu.getUInt8([0])
    assert "no variables of that type" in s.messages[-1][1]
    vrs = (fmi3ValueReference * 2)(s.vr["v"], s.vr["z"])
    values = (ctypes.c_double * 2)()
    status = s.fmu.dll.fmi3GetFloat64(s.fmu.component, vrs, 2, values, 3)  # nValues != nValueReferences
    assert status == 3 and "nValues=3" in s.messages[-1][1]
    assert s.get(["time", "v"])[0] == 0.0
    s.step(0.0, 0.5)
    assert s.get(["v", "time", "z"])[1] == 0.5
    with pytest.raises(FMICallException):  # time cannot be set (an error: the instance is then in Error)
        s.fmu.setFloat64([s.vr["time"]], [1.0])
    assert "independent variable" in s.messages[-1][1] and "fmi3SetFloat64" in s.messages[-1][1]
    s.fmu.freeInstance()


def test_build_fmus_cli_writes_fmi3_fmus(tmp_path, monkeypatch, capsys) -> None:
    from fmpy import read_model_description

    from elevator_cosim import cli

    monkeypatch.chdir(tmp_path)
    assert cli.main(["build-fmus", "--fmi-version", "3", "--out", "out3"]) == 0
    for name in BUILTIN_FMUS:
        assert read_model_description(str(tmp_path / "out3" / f"{name}.fmu")).fmiVersion == "3.0"
    shutil.rmtree(tmp_path / "out3")


def test_builtin_option_selects_the_fmi_version(monkeypatch, tmp_path) -> None:
    import fmus.build

    from elevator_cosim import resolver

    assert resolver.parse_builtin("AeroLoad") == ("AeroLoad", 2)
    assert resolver.parse_builtin("AeroLoad_fmi3") == ("AeroLoad", 3)
    assert resolver.parse_builtin("AeroLoad_fmi2") == ("AeroLoad", 2)
    with pytest.raises(ValueError, match="no built-in FMU 'AeroLoad_fmi4'"):
        resolver.builtin_fmu("AeroLoad_fmi4")
    assert resolver.build_dir(3) == resolver.build_dir() / "fmi3"
    built = []
    monkeypatch.setattr(resolver, "build_dir", lambda version=2: tmp_path / f"v{version}")
    monkeypatch.setattr(fmus.build, "builtin_fmu_path",
                        lambda name, folder, version=2: built.append((name, version)) or folder / name)
    resolver.builtin_fmu("RailExcitation_fmi3")
    assert built == [("RailExcitation", 3)]


def test_master_paper_scenario_on_fmi3_fmus_equals_fmi2(fmus2, fmus3, tmp_path, monkeypatch, capsys) -> None:
    """Deliverable 3 through our master: scenarios/paper_timevarying.toml with
    ``builtin:*_fmi3`` components gives the FMI 2.0 scenario's results.csv bit for bit."""
    import pandas as pd

    from elevator_cosim import cli, resolver

    folders = {2: next(iter(fmus2.values())).parent, 3: next(iter(fmus3.values())).parent}
    monkeypatch.setattr(resolver, "build_dir", lambda version=2: folders[version])
    text = PAPER.read_text(encoding="utf-8")
    for name in BUILTIN_FMUS:
        text = text.replace(f'"builtin:{name}"', f'"builtin:{name}_fmi3"')
    assert text.count("_fmi3") == 3
    (tmp_path / "paper3.toml").write_text(text, encoding="utf-8")
    assert cli.main(["run", str(tmp_path / "paper3.toml"), "-o", str(tmp_path / "r3")]) == 0
    assert cli.main(["run", str(PAPER), "-o", str(tmp_path / "r2")]) == 0
    r3, r2 = (pd.read_csv(tmp_path / r / "results.csv") for r in ("r3", "r2"))
    assert list(r3.columns) == list(r2.columns) and len(r2) == 22001
    assert np.array_equal(r3.to_numpy(), r2.to_numpy())


# ---------------------------------------------------------------------- a C host (no Python in it)
@pytest.fixture(scope="module")
def c_host3(c_fmu_builder, tmp_path_factory) -> Path:
    """tests/c_fmu/fmi3_host.c compiled with FMPy's FMI 3.0 headers."""
    from fmus.wrapper import find_libpython

    if find_libpython() is None:
        pytest.skip("this Python has no shared libpython: a C host cannot start it")
    return c_fmu_builder.build_c_host("fmi3_host", tmp_path_factory.mktemp("c_host3") / "fmi3_host")


@pytest.fixture(scope="module")
def unpacked3(fmus3, tmp_path_factory) -> dict[str, Path]:
    """The FMI 3.0 FMUs unpacked below a folder whose name has a space, ``#``, ``%`` and ``ü``."""
    import zipfile

    base = tmp_path_factory.mktemp("unpacked3") / "we#ird %20 dïr"
    for name, path in fmus3.items():
        with zipfile.ZipFile(path) as archive:
            archive.extractall(base / name)
    return {name: base / name for name in fmus3}


def _run_host(host: Path, *args: str, prefix: tuple[str, ...] = (), env: dict | None = None):
    import os
    import subprocess

    return subprocess.run([*prefix, str(host), *args], capture_output=True, text=True, timeout=900,
                          env={**os.environ, **(env or {})})


def test_c_host_runs_the_whole_fmi3_sequence_on_all_fmus(c_host3, unpacked3) -> None:
    result = _run_host(c_host3, "run", "20", *(str(unpacked3[n]) for n in BUILTIN_FMUS))
    assert result.returncode == 0, result.stdout + result.stderr
    assert [line.split()[1] for line in result.stdout.splitlines() if line.startswith("OK")] == list(BUILTIN_FMUS)
    # the only messages are the refusals the host provokes (8 per FMU), none at warning level
    logged = [line for line in result.stdout.splitlines() if line.startswith("LOG")]
    assert len(logged) == 8 * len(BUILTIN_FMUS) and all(line.startswith("LOG 3 ") for line in logged)


N_FUNCTIONS3, N_STATES3 = 21, 5  # rows and columns of fmi3_host's state machine table


def _check_fmi3_table(result) -> None:
    rows = [line for line in result.stdout.splitlines() if line.startswith(("PASS", "FAIL", "SKIP"))]
    assert len(rows) == N_FUNCTIONS3 * N_STATES3 and not [r for r in rows if not r.startswith("PASS")], \
        result.stdout + result.stderr
    assert result.returncode == 0, result.stdout + result.stderr
    refused = [r for r in rows if "(illegal call sequence" in r]
    assert all(r.endswith("(illegal call sequence, state named)") for r in refused), refused
    for cell in ("fmi3DoStep in Terminated", "fmi3DoStep in InitializationMode", "fmi3EnterStepMode in StepMode",
                 "fmi3ExitInitializationMode in Instantiated", "fmi3EnterInitializationMode in StepMode",
                 "fmi3SetFloat64 in Error", "fmi3Terminate in Error"):
        assert f"PASS {cell}: status 3 (illegal call sequence, state named)" in refused, cell
    assert not [r for r in rows if "in StepMode" in r and "fmi3DoStep" in r and "illegal" in r]
    assert "fmi2" not in result.stdout  # every message names the FMI 3.0 function


@pytest.mark.parametrize("name", BUILTIN_FMUS)
def test_fmi3_state_machine_table_every_function_in_every_state(c_host3, unpacked3, name) -> None:
    """As the FMI 2.0 table (tests/test_fmu_strict.py): each refusal names the function and the state."""
    _check_fmi3_table(_run_host(c_host3, "table", str(unpacked3[name])))


@pytest.mark.parametrize("name", BUILTIN_FMUS)
def test_fmi3_state_machine_table_of_the_native_fmus(c_fmu_builder, native_fmus, tmp_path, name) -> None:
    """The native core's FMI 3.0 state machine: the same table as the Python FMUs' wrapper."""
    import zipfile

    host = c_fmu_builder.build_c_host("fmi3_host", tmp_path / "fmi3_host")
    with zipfile.ZipFile(native_fmus[name, 3]) as archive:
        archive.extractall(tmp_path / name)
    _check_fmi3_table(_run_host(host, "table", str(tmp_path / name)))


def test_c_host_runs_the_whole_fmi3_sequence_on_the_native_fmus(c_fmu_builder, native_fmus, tmp_path) -> None:
    """The same C host on the native FMI 3.0 FMUs (no libpython needed): the same calls, the same refusals."""
    import zipfile

    host = c_fmu_builder.build_c_host("fmi3_host", tmp_path / "fmi3_host")
    base = tmp_path / "we#ird %20 dïr"
    for name in BUILTIN_FMUS:
        with zipfile.ZipFile(native_fmus[name, 3]) as archive:
            archive.extractall(base / name)
    result = _run_host(host, "run", "20", *(str(base / n) for n in BUILTIN_FMUS))
    assert result.returncode == 0, result.stdout + result.stderr
    assert [line.split()[1] for line in result.stdout.splitlines() if line.startswith("OK")] == \
        [f"{n}_native" for n in BUILTIN_FMUS]
    logged = [line for line in result.stdout.splitlines() if line.startswith("LOG")]
    assert len(logged) == 8 * len(BUILTIN_FMUS) and all(line.startswith("LOG 3 ") for line in logged)
    if shutil.which("valgrind") is not None:  # the native core: no invalid access, nothing leaked
        log = tmp_path / "valgrind.log"
        checked = _run_host(host, "run", "3", *(str(base / n) for n in BUILTIN_FMUS),
                            prefix=("valgrind", "--error-exitcode=9", "--leak-check=full",
                                    "--errors-for-leak-kinds=definite", f"--log-file={log}"))
        assert checked.returncode == 0, log.read_text(errors="replace")[-3000:]


@pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind is not installed")
def test_c_host_fmi3_under_valgrind(c_host3, unpacked3, tmp_path) -> None:
    log = tmp_path / "valgrind.log"
    result = _run_host(c_host3, "run", "3", str(unpacked3["AeroLoad"]), env={"PYTHONMALLOC": "malloc"},
                       prefix=("valgrind", "--error-limit=no", f"--log-file={log}"))
    assert result.returncode == 0, result.stdout + result.stderr
    assert "OK AeroLoad" in result.stdout
    text = log.read_text(errors="replace")
    assert "ERROR SUMMARY" in text
    # as tests/test_c_host.py: glibc's ld.so over-reads rpath strings while numpy loads (not ours)
    blocks = re.split(r"\n==\d+== \n", text)
    assert [b for b in blocks if re.search(r"Invalid (read|write|free)", b) and "dl-load.c" not in b] == []
