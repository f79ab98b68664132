"""Our FMUs as strict and safe as the Reference FMUs (issue 18).

* A hostile C host of our own (``tests/c_fmu/fmi2_fuzz.c``) runs every bad sequence in a
  forked child with a timeout: a crash, an exit or a hang fails the case. It also walks
  the FMI 2.0 state machine table (every function in every state).
* The state format: round trip, and random, truncated, crafted (pickle) or foreign bytes
  refused with a message; the codec itself in-process.
* ``SystemExit``/``KeyboardInterrupt``/``GeneratorExit`` from a slave are fmi2Error.
* Resource URIs (``%00``, ``LOCALHOST``), non-UTF-8 instance names.
* Declared maxima of the work-scaling parameters; the worker-thread benchmark script.

The C-host, FMPy and bounds tests run on the native FMUs too (``<Name>_native``, issue 23:
the same behaviour without Python), skipped while a native model is not ported.
"""
from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
import textwrap
import zlib
from pathlib import Path
from urllib.parse import quote

import numpy as np
import pytest

from fmus import _bridge
from fmus.build import BUILTIN_FMUS

ROOT = Path(__file__).resolve().parents[1]
CASES = ("crafted_pickle", "random_bytes", "truncated_and_corrupted", "null_state_arguments",
         "parameters_beyond_max", "bad_step_arguments", "step_off_time", "fixed_parameter_after_init",
         "illegal_sequences", "long_messages", "locking_logger", "create_free_cycles")
N_FUNCTIONS, N_STATES = 23, 5  # rows and columns of the host's state machine table
#: the Python FMUs and their native builds
FUZZED = (*BUILTIN_FMUS, *(f"{name}_native" for name in BUILTIN_FMUS))


# ---------------------------------------------------------------------- the state codec, in-process
def test_state_codec_round_trip_is_exact_and_typed() -> None:
    value = {"values": {"x": 1.5, "n": 3, "s": "ü", "none": None, "flag": True},
             "arrays": [np.arange(6.0).reshape(2, 3), np.array([1, -2], dtype=np.int64), np.array([True, False])],
             "tuple": (np.float64(2.5), np.int64(7)), "nested": {"deep": [[1.0, float("nan")], []]},
             "bits": np.array([np.nextafter(1.0, 2.0), -0.0, np.inf])}
    blob = _bridge.encode_state("F", "{guid}", 4, value)
    machine, back = _bridge.decode_state(blob, "F", "{guid}")
    assert machine == 4
    assert back["values"] == value["values"] and back["tuple"] == (2.5, 7)
    for got, want in zip(back["arrays"], value["arrays"]):
        assert got.dtype == want.dtype and got.shape == want.shape and np.array_equal(got, want)
    assert back["bits"].tobytes() == value["bits"].tobytes()  # bit for bit, -0.0 included
    assert back["nested"]["deep"][0][0] == 1.0 and np.isnan(back["nested"]["deep"][0][1])


@pytest.mark.parametrize("value", [object(), {1: 2.0}, np.array(["a"]), np.zeros(2, dtype=np.complex128),
                                   [[[[[[[[[[[[[[[[[[1]]]]]]]]]]]]]]]]]], 2**70])
def test_state_codec_stores_only_its_types(value) -> None:
    with pytest.raises(TypeError):
        _bridge.encode_state("F", "g", 4, value)


def _frame(payload: bytes, fmu: str = "F", guid: str = "g", version: int = 1, machine: int = 4) -> bytes:
    head = _bridge._HEADER.pack(_bridge.STATE_MAGIC, version, machine) + _bridge._text(fmu) + _bridge._text(guid)
    return head + _bridge._COUNT.pack(zlib.crc32(payload)) + payload


@pytest.mark.parametrize("data, message", [
    (b"", "not a serialized FMU state"),
    (b"csys\nexit\n(I7\ntR.", "not a serialized FMU state"),  # pickle of sys.exit(7)
    (bytes(range(256)) * 4, "not a serialized FMU state"),
    (_frame(b"N", version=9), "format version 9"),
    (_frame(b"N", fmu="Other"), "belongs to 'Other'"),
    (_frame(b"N", guid="h"), "GUID h"),
    (_frame(b"N", machine=3), "unknown FMI state code 3"),
    (_frame(b"N")[:-1], "truncated"),
    (_frame(b"NN"), "stray bytes"),
    (_frame(b"X"), "unknown type tag"),
    (_frame(b"l" + _bridge._COUNT.pack(2**31)), "claims 2147483648 items"),
    (_frame(b"ad\x01" + _bridge._COUNT.pack(10**9)), "truncated"),
    (_frame(b"l\x01\x00\x00\x00" * 40 + b"N"), "nested deeper"),
    (_frame(b"s\x02\x00\x00\x00\xff\xfe"), "not UTF-8"),
])
def test_state_codec_refuses_foreign_bytes_with_a_message(data: bytes, message: str) -> None:
    with pytest.raises(_bridge.StateFormatError, match=message.replace("(", r"\(")):
        _bridge.decode_state(data, "F", "g")


def test_state_codec_notices_every_flipped_byte() -> None:
    blob = bytearray(_bridge.encode_state("F", "g", 4, {"q": np.linspace(0.0, 1.0, 17), "n": 5}))
    for at in range(len(blob)):
        blob[at] ^= 0x01
        with pytest.raises(_bridge.StateFormatError):
            _bridge.decode_state(bytes(blob), "F", "g")
        blob[at] ^= 0x01


def test_no_pickle_in_the_fmus() -> None:
    for path in (ROOT / "fmus").glob("*.py"):
        assert "import pickle" not in path.read_text(), path


# ---------------------------------------------------------------------- the declared bounds
@pytest.mark.slow  # builds FMUs (fixtures through request)
@pytest.mark.parametrize("native", [False, True], ids=["python", "native"])
def test_every_work_scaling_parameter_declares_its_bound(request, native: bool) -> None:
    from fmpy import read_model_description

    paths = _native_paths(request) if native else request.getfixturevalue("fmu_paths")

    def variables(name: str) -> dict:
        return {v.name: v for v in read_model_description(str(paths[name])).modelVariables}

    dyn, rail = variables("ElevatorDynamics"), variables("RailExcitation")
    assert int(dyn["substeps"].max) == 1000
    assert int(rail["sg_window"].max) == 1001 and int(rail["sg_polyorder"].max) == 1000
    assert float(rail["sample_interval"].min) == 1e-6 and float(rail["sample_spacing"].min) == 1e-6
    doc = (ROOT / "docs" / "fmu-interface.md").read_text(encoding="utf-8")
    assert "at most 1000, so that a doStep stays short" in doc


def _native_paths(request) -> dict[str, Path]:
    """The native FMUs (FMI 2.0) by the Python FMU's name; skips while one is not ported."""
    natives = request.getfixturevalue("native_fmus")
    return {name: natives[name] for name in BUILTIN_FMUS}


def _bounded_parameters() -> list[tuple[str, str, float]]:
    """``(fmu, parameter, value past a declared bound)`` for every bounded Real/Integer parameter."""
    from fmus.aero_load import AeroLoad
    from fmus.elevator_dynamics import ElevatorDynamics
    from fmus.rail_excitation import RailExcitation

    cases = []
    for cls in (AeroLoad, RailExcitation, ElevatorDynamics):
        for spec in cls.variable_specs():
            if spec.causality != "parameter" or spec.type == "String":
                continue
            step = 1 if spec.type == "Integer" else 0.5
            cases += [(cls.FMU_NAME, spec.name, spec.min - step)] if spec.min is not None else []
            cases += [(cls.FMU_NAME, spec.name, spec.max + step)] if spec.max is not None else []
    return cases


@pytest.mark.slow  # builds FMUs (fixtures through request)
@pytest.mark.parametrize("native", [False, True], ids=["python", "native"])
def test_a_parameter_past_its_declared_bound_is_refused_at_run_time(request, native: bool, tmp_path) -> None:
    """A host that ignores min/max (FMPy does not check them) gets fmi2Error naming the parameter."""
    from fmpy import extract
    from fmpy.fmi1 import FMICallException

    from fmu_chain import open_slave

    fmu_paths = _native_paths(request) if native else request.getfixturevalue("fmu_paths")
    cases = _bounded_parameters()
    assert {fmu for fmu, _, _ in cases} == set(BUILTIN_FMUS) and len(cases) > 30
    unpacked = {name: Path(extract(str(fmu_paths[name]), str(tmp_path / name))) for name in BUILTIN_FMUS}
    accepted = []
    for fmu, name, value in cases:
        slave = open_slave(fmu_paths[fmu], "bounds", unzipdir=unpacked[fmu])
        try:
            slave.fmu.setupExperiment(startTime=0.0)
            slave.fmu.enterInitializationMode()
            slave.set({name: int(value) if isinstance(value, int) else value})
            slave.fmu.exitInitializationMode()
            accepted.append((fmu, name, value))
        except FMICallException:
            errors = [message for status, message in slave.messages if status >= 3]
            assert errors and name in errors[-1], (fmu, name, value, slave.messages)
        finally:
            slave.close()
    assert accepted == []


# ---------------------------------------------------------------------- the hostile C host
@pytest.fixture(scope="session")
def c_fuzz_host(c_fmu_builder, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return c_fmu_builder.build_c_host("fmi2_fuzz", tmp_path_factory.mktemp("fuzz") / "fmi2_fuzz")


@pytest.fixture(scope="session")
def fuzz_host(c_fuzz_host: Path) -> Path:
    """The hostile host for the Python FMUs (a C host starts Python: it needs the shared libpython)."""
    from fmus.wrapper import find_libpython

    if find_libpython() is None:
        pytest.skip("this Python has no shared libpython: a C host cannot start it")
    return c_fuzz_host


@pytest.fixture(scope="session")
def unpacked_fmus(c_fmu_builder, fmu_paths: dict[str, Path], tmp_path_factory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("strict")
    return {name: c_fmu_builder.unpack_fmu(fmu_paths[name], base / name) for name in BUILTIN_FMUS}


def _fuzzed(request, name: str) -> tuple[Path, Path]:
    """(host, unpacked FMU) of a Python FMU or of a native one (``<Name>_native``: no libpython needed)."""
    if not name.endswith("_native"):
        return request.getfixturevalue("fuzz_host"), request.getfixturevalue("unpacked_fmus")[name]
    builder = request.getfixturevalue("c_fmu_builder")
    fmu = request.getfixturevalue("native_fmus")[name[:-len("_native")]]
    folder = request.getfixturevalue("tmp_path_factory").getbasetemp() / "strict_native" / name
    if not folder.is_dir():
        builder.unpack_fmu(fmu, folder)
    return request.getfixturevalue("c_fuzz_host"), folder


def _fuzz(host: Path, *args: str, timeout: float = 900) -> subprocess.CompletedProcess:
    return subprocess.run([str(host), *args], capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, "CASE_TIMEOUT": "120"})


@pytest.mark.slow  # builds FMUs (fixtures through request)
@pytest.mark.parametrize("name", FUZZED)
def test_bad_sequences_neither_crash_exit_nor_hang(request, name: str) -> None:
    host, folder = _fuzzed(request, name)
    result = _fuzz(host, "cases", str(folder))
    verdicts = [line for line in result.stdout.splitlines() if line.startswith(("PASS", "FAIL"))]
    assert [line.split()[1].rstrip(":") for line in verdicts] == list(CASES), result.stdout + result.stderr
    assert result.returncode == 0 and all(v.startswith("PASS") for v in verdicts), result.stdout + result.stderr


@pytest.mark.slow  # builds FMUs (fixtures through request)
@pytest.mark.parametrize("name", FUZZED)
def test_state_machine_table_every_function_in_every_state(request, name: str) -> None:
    host, folder = _fuzzed(request, name)
    result = _fuzz(host, "table", str(folder))
    lines = result.stdout.splitlines()
    rows = [line for line in lines if " in " in line]
    assert len(rows) == N_FUNCTIONS * N_STATES, result.stdout + result.stderr
    assert result.returncode == 0 and not [r for r in rows if r.startswith("FAIL")], result.stdout
    refused = [r for r in rows if "(illegal call sequence" in r]
    assert all(r.endswith("(illegal call sequence, state named)") for r in refused), refused
    assert "PASS fmi2DoStep in Terminated: status 3 (illegal call sequence, state named)" in refused
    assert "PASS fmi2ExitInitializationMode in Instantiated: status 3 (illegal call sequence, state named)" in refused
    assert "PASS fmi2SetupExperiment in StepComplete: status 3 (illegal call sequence, state named)" in refused
    assert not [r for r in rows if "in StepComplete" in r and "fmi2DoStep" in r and "illegal" in r]


@pytest.mark.skipif(not os.environ.get("REFERENCE_FMUS"), reason="set REFERENCE_FMUS to a folder with the "
                    "Reference FMUs' Dahlquist.fmu (FMI 2.0, built from modelica/Reference-FMUs with cmake)")
def test_the_table_is_the_reference_fmus_table(fuzz_host: Path, c_fmu_builder, tmp_path: Path) -> None:
    """The host's expectations agree with the Reference FMUs (which have no Error state: 4 columns)."""
    folder = c_fmu_builder.unpack_fmu(Path(os.environ["REFERENCE_FMUS"]) / "Dahlquist.fmu", tmp_path / "Dahlquist")
    result = _fuzz(fuzz_host, "table", str(folder))
    rows = [line for line in result.stdout.splitlines() if " in " in line]
    assert len([r for r in rows if r.startswith("PASS")]) == N_FUNCTIONS * (N_STATES - 1), result.stdout
    assert result.returncode == 0 and not [r for r in rows if r.startswith("FAIL")], result.stdout


def _resource_uri(folder: Path, host: str = "") -> str:
    return f"file://{host}" + quote(str(folder / "resources"))


@pytest.mark.parametrize("uri_of, name, outcome, message", [
    (lambda d: _resource_uri(d, "LOCALHOST"), "fine", "INSTANCE", ""),
    (lambda d: _resource_uri(d, "LocalHost"), "fine", "INSTANCE", ""),
    (lambda d: _resource_uri(d) + "%00/evil", "nul", "NULL", "encoded NUL (%00)"),
    (lambda d: _resource_uri(d, "remote.example"), "remote", "NULL", "remote host"),
    (lambda d: _resource_uri(d), "caf\xe9", "NULL", "instance name is not valid UTF-8 (byte 0xE9 at offset 3)"),
])
@pytest.mark.slow  # builds FMUs (fixtures through request)
@pytest.mark.parametrize("fmu", ["AeroLoad", "AeroLoad_native"])
def test_resource_uri_and_instance_name(request, fmu: str, uri_of, name: str, outcome: str, message: str) -> None:
    host, folder = _fuzzed(request, fmu)
    uri = uri_of(folder)
    args = [str(host), "instantiate", str(folder), uri]
    result = subprocess.run([os.fsencode(a) for a in args] + [name.encode("latin-1")], capture_output=True,
                            timeout=300)
    out = result.stdout.decode("utf-8", "replace")
    verdict = [line for line in out.splitlines() if line in ("NULL", "INSTANCE")]
    assert result.returncode == 0 and verdict == [outcome], out + result.stderr.decode(errors="replace")
    assert message in out


# ---------------------------------------------------------------------- through FMPy (a Python host)
@pytest.mark.slow  # builds FMUs (fixtures through request)
@pytest.mark.parametrize("native", [False, True], ids=["python", "native"])
def test_state_round_trip_and_garbage_through_fmpy(request, native: bool) -> None:
    from fmpy.fmi1 import FMICallException

    from fmu_chain import open_slave

    paths = _native_paths(request) if native else request.getfixturevalue("fmu_paths")
    dyn = open_slave(paths["ElevatorDynamics"], "dyn")
    try:
        dyn.fmu.setupExperiment(startTime=0.0)
        dyn.fmu.enterInitializationMode()
        dyn.fmu.exitInitializationMode()
        for n in range(3):
            dyn.set_real(["F_hx"], [10.0 * n])
            dyn.fmu.doStep(n * 1e-3, 1e-3)
        blob = dyn.fmu.serializeFMUstate(dyn.fmu.getFMUstate())
        assert bytes(blob[:8]) == _bridge.STATE_MAGIC

        def run() -> list:
            rows = []
            for n in range(3, 8):
                dyn.set_real(["F_hx"], [10.0 * n])
                dyn.fmu.doStep(n * 1e-3, 1e-3)
                rows.append(dyn.get_real(["a_cx", "theta_y", "f_c1"]))
            return rows

        first = run()
        dyn.fmu.setFMUstate(dyn.fmu.deSerializeFMUstate(blob))
        assert run() == first  # bit-identical
        for garbage in (b"csys\nexit\n(I7\ntR.", bytes(blob[:-5]), b"\x00" * 64):
            with pytest.raises(FMICallException) as info:
                dyn.fmu.deSerializeFMUstate(garbage)
            assert info.value.status == 3
        assert sum("fmi2DeSerializeFMUstate failed: StateFormatError" in m for m in dyn.errors()) == 3
        dyn.fmu.doStep(8e-3, 1e-3)  # a refused state leaves the instance as it was
    finally:
        dyn.close()


QUITTER = textwrap.dedent('''\
    """Test FMU whose doStep raises the BaseException named by its parameter ``kind``."""
    from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real


    class Quitter(Fmi2Slave):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.kind = 0
            self.y = 0.0
            self.register_variable(Integer("kind", causality=Fmi2Causality.parameter,
                                           variability=Fmi2Variability.tunable))
            self.register_variable(Real("y", causality=Fmi2Causality.output))

        def do_step(self, current_time, step_size):
            if self.kind == 1:
                raise SystemExit(7)
            if self.kind == 2:
                raise KeyboardInterrupt
            if self.kind == 3:
                raise GeneratorExit
            self.y = current_time + step_size
            return True
    ''')

HOST_SCRIPT = textwrap.dedent('''\
    import sys
    from fmpy import extract, read_model_description
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
    fmu, kind = sys.argv[1], int(sys.argv[2])
    md = read_model_description(fmu)
    slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(fmu), modelIdentifier="Quitter", instanceName="q")
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(lambda env, name, status, cat, msg: print("LOG", status, msg.decode()))
    slave.instantiate(callbacks=callbacks)
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.setInteger([next(v.valueReference for v in md.modelVariables if v.name == "kind")], [kind])
    slave.exitInitializationMode()
    try:
        try:
            slave.doStep(0.0, 0.1)
            print("OK")
        except FMICallException as exc:
            print("STATUS", exc.status)
        for _ in range(1000):  # a KeyboardInterrupt is passed on to this host after the call
            pass
        print("ALIVE")
    except KeyboardInterrupt:
        print("INTERRUPTED")
    slave.freeInstance()
    ''')


@pytest.fixture(scope="session")
def quitter_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from test_c_host import _pythonfmu_fmu

    return _pythonfmu_fmu(tmp_path_factory.mktemp("quitter"), "Quitter", QUITTER)


@pytest.mark.slow
@pytest.mark.parametrize("kind, expected", [(0, ["OK", "ALIVE"]), (1, ["STATUS 3", "ALIVE"]),
                                            (2, ["INTERRUPTED"]), (3, ["STATUS 3", "ALIVE"])])
def test_base_exceptions_from_a_slave_are_fmi2error(quitter_fmu: Path, kind: int, expected: list[str]) -> None:
    result = subprocess.run([sys.executable, "-c", HOST_SCRIPT, str(quitter_fmu), str(kind)], capture_output=True,
                            text=True, timeout=300, cwd=ROOT)
    lines = [line for line in result.stdout.splitlines() if line in ("OK", "ALIVE", "INTERRUPTED")
             or line.startswith("STATUS")]
    assert result.returncode == 0 and lines == expected, result.stdout + result.stderr
    if kind:
        name = {1: "SystemExit: 7", 2: "KeyboardInterrupt", 3: "GeneratorExit"}[kind]
        assert f"LOG 3 q: fmi2DoStep(t=0.0, h=0.1) failed: {name}" in result.stdout, result.stdout


# ---------------------------------------------------------------------- the worker-thread benchmark
def test_worker_thread_benchmark_runs_and_threads_cost_alike(builtin_fmus) -> None:
    spec = importlib.util.spec_from_file_location("bench_fmu_threads", ROOT / "benchmarks" / "bench_fmu_threads.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    results = bench.main(["--steps", "2000"])
    assert set(results) == {f"{name}/this" for name in BUILTIN_FMUS}
    main_us, worker_us = results["AeroLoad/this"]
    # a thread state made per call cost 9x (issue 18); a loose bound for a shared machine
    assert worker_us < 4.0 * main_us, results
