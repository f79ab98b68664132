"""The native FMI core (``fmus/native/ec_core.c``, issue 23) behaves as the Python FMUs do.

The core is tested on a model of its own, ``tests/c_fmu/ec_test_model.c``, whose Python
twin ``tests/native_probe/probe.py`` is an :class:`~fmus._runtime.AdapterSlave` built as our
Python FMUs are: both builds are driven by the same FMPy calls (FMI 2.0 and 3.0) and must give
the same values, statuses and error messages (bounds, fixed parameters, wrong references and
types, initialization probes, a failing step, the grid, FMU states, illegal calls). The
hostile C host (``tests/c_fmu/fmi2_fuzz.c``) runs its cases and the state machine table on the
native probe; the packaging (five platforms, sources, libc/libm only, reproducible bytes, the
universal macOS binary) is checked on the archive.
"""
from __future__ import annotations

import shutil
import struct
import subprocess
import zipfile
from pathlib import Path
from typing import Any, Callable

import pytest

from fmus import native_build
from fmus.native_build import NativeFmu

ROOT = Path(__file__).resolve().parents[1]
PROBE = NativeFmu("NativeProbe", "native_probe.probe", "NativeProbe", ROOT / "tests" / "c_fmu" / "ec_test_model.c",
                  "ec_test_model", (("canGetAndSetFMUstate", True), ("canSerializeFMUstate", True)))
H = 1e-3


@pytest.fixture(scope="module")
def probes(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[str, int], Path]:
    """``(kind, version) -> FMU``: the probe as a Python FMU and as a native one (host platform)."""
    from fmus.build import build_python_fmu

    out = tmp_path_factory.mktemp("probes")
    fmus = {}
    for version in (2, 3):
        fmus["native", version] = native_build.build_native_fmu(PROBE, out / f"native{version}", version,
                                                                all_platforms=False)
        fmus["python", version] = build_python_fmu(ROOT / "tests" / "native_probe" / "probe.py", "NativeProbe",
                                                   out / f"python{version}", helper_packages={},
                                                   options=dict(PROBE.options), fmi_version=version)
    return fmus


def _open(path: Path, workdir: Path) -> Any:
    """test_fmu3's version-neutral slave (FMI 2.0: with a logger that records the messages too)."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

    from test_fmu3 import Slave

    md = read_model_description(str(path))
    if md.fmiVersion.startswith("3"):
        return Slave(path, "probe", workdir)
    slave = Slave.__new__(Slave)  # its methods, our FMI 2.0 instantiation
    slave.md, slave.version, slave.messages = md, 2, []
    slave.vr = {v.name: v.valueReference for v in md.modelVariables}
    slave.types = {v.name: v.type for v in md.modelVariables}
    slave.fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path), unzipdir=str(workdir / "x2")),
                          modelIdentifier=md.coSimulation.modelIdentifier, instanceName="probe")

    def log(env, name, status, category, message):
        slave.messages.append((int(status), message.decode("utf-8", "replace")))

    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(log)
    slave.keep = (callbacks, log)
    slave.fmu.instantiate(callbacks=callbacks)
    return slave


def _call(record: list, what: str, action: Callable[[], Any]) -> Any:
    """Run ``action``; record its result or the status of the FMICallException it raised."""
    from fmpy.fmi1 import FMICallException

    try:
        result = action()
        record.append((what, "ok", result if isinstance(result, (list, float, int, type(None))) else "object"))
        return result
    except FMICallException as exc:
        record.append((what, "status", exc.status))
        return None


def _started(slave: Any, record: list, **parameters: Any) -> None:
    slave.enter_initialization(0.0)
    _call(record, "set", lambda: slave.set(parameters))
    _call(record, "exit", slave.fmu.exitInitializationMode)


def _scenarios(slave: Any, version: int) -> list:
    """One instance through every case; returns the calls' outcomes and, last, the error messages."""
    record: list = []
    get_real = slave.fmu.getFloat64 if version == 3 else slave.fmu.getReal
    set_real = slave.fmu.setFloat64 if version == 3 else slave.fmu.setReal
    get_int = slave.fmu.getInt32 if version == 3 else slave.fmu.getInteger
    vr = slave.vr
    # Initialization Mode: outputs are computed from the current parameters and inputs
    slave.enter_initialization(0.0)
    _call(record, "set u", lambda: slave.set({"u": 1.0, "gain": 3.0}))
    _call(record, "probe y", lambda: get_real([vr["y"]]))
    _call(record, "set bad mode", lambda: slave.set({"mode": "c"}))
    _call(record, "probe bad mode", lambda: get_real([vr["y"], vr["n"]]))  # failure only recorded
    _call(record, "set mode", lambda: slave.set({"mode": "b"}))
    _call(record, "exit", slave.fmu.exitInitializationMode)
    # the grid: steps of h end on t_start + (n + 1) h; another step size ends at t + h
    for n in range(3):
        _call(record, f"step {n}", lambda n=n: slave.fmu.doStep(n * H, H))
        _call(record, f"t_end {n}", lambda: get_real([vr["t_end"], vr["n"], vr["y"]]))
    _call(record, "retune", lambda: set_real([vr["gain"], vr["u"]], [0.25, 4.0]))
    _call(record, "off-grid step", lambda: slave.fmu.doStep(3 * H, 0.37 * H))
    _call(record, "after", lambda: get_real([vr["t_end"], vr["y"]]))
    _call(record, "bad step", lambda: slave.fmu.doStep(3.37 * H, -1.0))  # refused, the instance unchanged
    _call(record, "integers", lambda: get_int([vr["substeps"]]))
    # FMU states: a saved state resumes exactly; foreign bytes are refused with a message
    state = _call(record, "get state", slave.fmu.getFMUState if version == 3 else slave.fmu.getFMUstate)
    first = [(_call(record, "s", lambda k=k: slave.fmu.doStep(3.37 * H + k * H, H)), get_real([vr["t_end"]]))
             for k in range(2)]
    (slave.fmu.setFMUState if version == 3 else slave.fmu.setFMUstate)(state)
    again = [(_call(record, "s", lambda k=k: slave.fmu.doStep(3.37 * H + k * H, H)), get_real([vr["t_end"]]))
             for k in range(2)]
    record.append(("resumed exactly", first == again))
    deserialize = slave.fmu.deserializeFMUState if version == 3 else slave.fmu.deSerializeFMUstate
    for garbage in (b"\x00" * 64, b"csys\nexit\n(I7\ntR."):
        _call(record, "garbage state", lambda g=garbage: deserialize(g))
    # refusals that put the instance in the Error state
    _call(record, "fixed parameter", lambda: slave.set({"offset": 1.0}))
    _call(record, "step in Error", lambda: slave.fmu.doStep(5.37 * H, H))
    _call(record, "reset", slave.fmu.reset)
    _started(slave, record, substeps=11)  # beyond the declared max
    _call(record, "reset", slave.fmu.reset)
    _started(slave, record, fail_at=2.5 * H)
    for n in range(3):
        _call(record, f"failing step {n}", lambda n=n: slave.fmu.doStep(n * H, H))
    _call(record, "reset", slave.fmu.reset)
    _started(slave, record)
    _call(record, "unknown reference", lambda: get_real([999]))
    _call(record, "reset", slave.fmu.reset)
    _started(slave, record)
    _call(record, "wrong type", lambda: get_int([vr["y"]]))
    _call(record, "reset", slave.fmu.reset)
    _started(slave, record)
    _call(record, "set an output", lambda: set_real([vr["y"]], [1.0]))
    if version == 3:
        _call(record, "reset", slave.fmu.reset)
        _started(slave, record)
        _call(record, "step", lambda: slave.fmu.doStep(0.0, 0.5))
        _call(record, "time", lambda: get_real([vr["time"], vr["t_end"]]))
        _call(record, "set time", lambda: set_real([vr["time"]], [1.0]))
    record.append(("errors", [m for status, m in slave.messages if status >= 2]))
    return record


@pytest.mark.slow
@pytest.mark.parametrize("version", [2, 3])
def test_native_core_says_and_does_what_the_python_fmu_does(probes, tmp_path: Path, version: int) -> None:
    outcomes = {}
    for kind in ("python", "native"):
        slave = _open(probes[kind, version], tmp_path / kind)
        try:
            outcomes[kind] = _scenarios(slave, version)
        finally:
            slave.fmu.freeInstance()
    python, native = outcomes["python"], outcomes["native"]
    assert ("resumed exactly", True) in native
    errors = python[-1][1]
    assert len(errors) >= 10 and any("got 11" in m for m in errors) and any("KeyError: 999" in m for m in errors)
    for got, want in zip(native[:-1], python[:-1]):
        assert got == want
    assert len(native) == len(python)
    assert native[-1][1] == errors  # message for message


# ---------------------------------------------------------------------- the hostile C host
@pytest.fixture(scope="module")
def unpacked_probe(probes, c_fmu_builder, tmp_path_factory) -> Path:
    return c_fmu_builder.unpack_fmu(probes["native", 2], tmp_path_factory.mktemp("probe") / "NativeProbe")


@pytest.fixture(scope="module")
def native_fuzz_host(c_fmu_builder, tmp_path_factory) -> Path:
    """tests/c_fmu/fmi2_fuzz.c (it needs no libpython for a native FMU)."""
    return c_fmu_builder.build_c_host("fmi2_fuzz", tmp_path_factory.mktemp("fuzz") / "fmi2_fuzz")


def test_hostile_host_cases_and_the_state_machine_table_on_the_native_core(native_fuzz_host: Path,
                                                                           unpacked_probe: Path) -> None:
    from test_fmu_strict import CASES, N_FUNCTIONS, N_STATES, _fuzz

    result = _fuzz(native_fuzz_host, "cases", str(unpacked_probe), timeout=300)
    verdicts = [line for line in result.stdout.splitlines() if line.startswith(("PASS", "FAIL"))]
    assert [line.split()[1].rstrip(":") for line in verdicts] == list(CASES), result.stdout + result.stderr
    assert result.returncode == 0, result.stdout + result.stderr
    table = _fuzz(native_fuzz_host, "table", str(unpacked_probe), timeout=300)
    rows = [line for line in table.stdout.splitlines() if " in " in line]
    assert len(rows) == N_FUNCTIONS * N_STATES and table.returncode == 0, table.stdout
    assert all(r.endswith("(illegal call sequence, state named)") for r in rows if "(illegal call sequence" in r)


# ---------------------------------------------------------------------- the archive
def test_universal_macho_holds_both_slices_page_aligned() -> None:
    thin = [struct.pack("<Iii", 0xFEEDFACF, cpu, 3) + bytes([k]) * 100 for k, cpu in ((1, 0x01000007),
                                                                                         (2, 0x0100000C))]
    fat = native_build.universal_macho(thin)
    magic, n = struct.unpack_from(">II", fat)
    assert (magic, n) == (0xCAFEBABE, 2)
    for k, data in enumerate(thin):
        cputype, _, offset, size, align = struct.unpack_from(">iiIII", fat, 8 + 20 * k)
        assert offset % (1 << align) == 0 and fat[offset:offset + size] == data
        assert cputype == struct.unpack_from("<i", data, 4)[0]
    with pytest.raises(native_build.BuildError):
        native_build.universal_macho([b"\x7fELF" + bytes(40)])


@pytest.fixture(scope="module")
def all_platform_probe(tmp_path_factory) -> Path:
    if native_build.zig_version() is None:
        pytest.skip("ziglang is not installed: only the host platform is built")
    return native_build.build_native_fmu(PROBE, tmp_path_factory.mktemp("all2"), 2)


@pytest.mark.slow
def test_one_fmu_carries_every_platform_and_its_sources(all_platform_probe: Path) -> None:
    names = set(zipfile.ZipFile(all_platform_probe).namelist())
    assert {"binaries/linux64/NativeProbe_native.so", "binaries/aarch64-linux/NativeProbe_native.so",
            "binaries/win64/NativeProbe_native.dll", "binaries/darwin64/NativeProbe_native.dylib"} <= names
    assert {"sources/ec_core.c", "sources/ec_fmi2.c", "sources/ec_config.h", "sources/ec_test_model.c"} <= names
    assert not any(n.startswith("resources/") and n.endswith(".py") for n in names)
    dylib = zipfile.ZipFile(all_platform_probe).read("binaries/darwin64/NativeProbe_native.dylib")
    assert struct.unpack_from(">II", dylib) == (0xCAFEBABE, 2)  # universal: x86_64 and arm64


@pytest.mark.slow
def test_the_sources_compile_without_flags(all_platform_probe: Path, tmp_path: Path) -> None:
    """What a tool does with sources/ for a platform we do not build: compile every listed file, no -D."""
    import xml.etree.ElementTree as ET

    from fmus.wrapper import fmi2_headers

    if shutil.which("gcc") is None:
        pytest.skip("gcc is needed")
    with zipfile.ZipFile(all_platform_probe) as archive:
        archive.extractall(tmp_path)
    root = ET.fromstring((tmp_path / "modelDescription.xml").read_bytes())
    files = [f.get("name") for f in root.iterfind("CoSimulation/SourceFiles/File")]
    assert "ec_core.c" in files and "ec_test_model.c" in files
    result = subprocess.run(["gcc", "-std=c99", "-shared", "-fPIC", "-I", str(fmi2_headers()), *files, "-o",
                             str(tmp_path / "own.so"), "-lm"], cwd=tmp_path / "sources", capture_output=True,
                            text=True)
    assert result.returncode == 0, result.stderr


def _readelf(*args: str) -> str:
    return subprocess.run(["readelf", *args], capture_output=True, text=True, check=True).stdout


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("readelf") is None, reason="readelf (binutils) is needed")
def test_the_linux_binary_links_nothing_but_glibc(probes, tmp_path: Path) -> None:
    with zipfile.ZipFile(probes["native", 2]) as archive:
        binary = tmp_path / "probe.so"
        binary.write_bytes(archive.read("binaries/linux64/NativeProbe_native.so"))
    needed = sorted(line.split("[")[1].rstrip("]") for line in _readelf("-d", str(binary)).splitlines()
                    if "(NEEDED)" in line)
    assert set(needed) <= {"libc.so.6", "libm.so.6", "libpthread.so.0"}, needed  # glibc's (see test_native_platforms)
    symbols = _readelf("--dyn-syms", "-W", str(binary)).splitlines()
    defined = {line.split()[-1] for line in symbols if " UND " not in line and "FUNC" in line and "GLOBAL" in line}
    assert defined and all(name.startswith("fmi2") for name in defined), defined  # only the FMI API exported
    versions = {line.split("@")[1].split()[0] for line in symbols if " UND " in line and "@" in line}
    assert versions and all(v.startswith("GLIBC_2.") for v in versions), versions


@pytest.mark.slow
def test_same_sources_same_bytes(tmp_path: Path, monkeypatch) -> None:
    """Two builds with empty binary caches (compiled anew) give byte-identical archives."""
    warm = native_build._zig_environment()  # zig's global cache keeps its libc; our code recompiles
    blobs = []
    for k in range(2):
        monkeypatch.setenv("ELEVCOSIM_NATIVE_CACHE", str(tmp_path / f"cache{k}"))
        monkeypatch.setattr(native_build, "_zig_environment",
                            lambda k=k: {**warm, "ZIG_LOCAL_CACHE_DIR": str(tmp_path / f"zig{k}")})
        blobs.append(native_build.build_native_fmu(PROBE, tmp_path / f"out{k}", 3, all_platforms=False).read_bytes())
    assert blobs[0] == blobs[1]


@pytest.mark.slow
def test_cli_builds_and_exports_the_native_fmus(tmp_path: Path, monkeypatch) -> None:
    """build-fmus --native writes the three <Name>_native.fmu; export-ssp --native packs them and
    libcosim runs the SSP; builtin:<Name>_native_fmi3 resolves to the FMI 3.0 build."""
    from fmpy import read_model_description
    from libcosimpy.CosimExecution import CosimExecution

    from elevator_cosim import cli, resolver

    monkeypatch.setattr(resolver, "build_dir", lambda version=2: tmp_path / "builtin" / f"fmi{version}")
    assert cli.main(["build-fmus", "--native", "--out", str(tmp_path / "out")]) == 0
    built = sorted(p.name for p in (tmp_path / "out").glob("*.fmu"))
    assert built == sorted(f"{n}_native.fmu" for n in native_build.available_fmus())
    ssp = tmp_path / "paper.ssp"
    assert cli.main(["export-ssp", str(ROOT / "scenarios" / "paper_timevarying.toml"), "--native", "-o",
                     str(ssp)]) == 0
    with zipfile.ZipFile(ssp) as archive:
        members = [m for m in archive.namelist() if m.endswith(".fmu")]
        archive.extractall(tmp_path / "ssp")
    identifiers = {read_model_description(str(tmp_path / "ssp" / m)).coSimulation.modelIdentifier for m in members}
    assert identifiers == {f"{n}_native" for n in ("AeroLoad", "RailExcitation", "ElevatorDynamics")}
    assert CosimExecution.from_ssp_file(str(ssp)).simulate_until(int(0.05e9))
    fmu3 = resolver.builtin_fmu("AeroLoad_native_fmi3")
    assert read_model_description(str(fmu3)).fmiVersion == "3.0" and fmu3.parent.name == "fmi3"

