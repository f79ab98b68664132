"""Our FMUs in a C host (no Python in the host): tests/c_fmu/fmi2_host.c, compiled here with gcc.

The host runs the whole FMI 2.0 co-simulation sequence (instantiate, setup,
initialization, set/get, doStep, get/set/serialize/free FMU state, terminate,
free, instantiate again, dlclose) on FMUs unpacked into folders whose names
need percent-encoding; two instances per FMU and all three FMUs in one process;
two host threads at once; under valgrind; and the one-line messages when
Python packages or libpython are missing. Also, through FMPy: an exception in
``do_step`` gives fmi2Error with its message, a Python ``logging`` record
reaches the host's logger, a package missing in a Python host is one error line.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import pytest

from fmus.build import BUILTIN_FMUS
from fmus.wrapper import find_libpython

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
HOST_SOURCE = ROOT / "tests" / "c_fmu" / "fmi2_host.c"
ODD = "we#ird %20 dïr"


@pytest.fixture(scope="session")
def c_host(c_fmu_builder, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The C host executable (``c_fmu_builder`` skips without gcc)."""
    if find_libpython() is None:
        pytest.skip("this Python has no shared libpython: a C host cannot start it")
    return c_fmu_builder.build_c_host(HOST_SOURCE.stem, tmp_path_factory.mktemp("c_host") / "fmi2_host")


@pytest.fixture(scope="session")
def unpacked(fmu_paths: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The three FMUs unpacked below a folder with a space, ``#``, ``%`` and ``ü``."""
    base = tmp_path_factory.mktemp("unpacked") / ODD
    dirs = {}
    for name in BUILTIN_FMUS:
        with zipfile.ZipFile(fmu_paths[name]) as archive:
            archive.extractall(base / name)
        dirs[name] = base / name
    return dirs


def _run(c_host: Path, *args: str, env: dict | None = None, timeout: float = 600,
         prefix: tuple[str, ...] = ()) -> subprocess.CompletedProcess:
    return subprocess.run([*prefix, str(c_host), *args], capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, **(env or {})})


@pytest.mark.parametrize("uri", ["file:///", "file:/"])
def test_whole_sequence_all_fmus_two_instances_one_process(c_host: Path, unpacked: dict[str, Path],
                                                            uri: str) -> None:
    result = _run(c_host, "run", "20", *(str(unpacked[n]) for n in BUILTIN_FMUS),
                  env={"HOST_URI": "short" if uri == "file:/" else "long"})
    assert result.returncode == 0, result.stdout + result.stderr
    assert [line.split()[1] for line in result.stdout.splitlines() if line.startswith("OK")] == list(BUILTIN_FMUS)
    assert "LOG" not in result.stdout  # no warning or error on the happy path


def test_two_host_threads_step_two_instances_at_once(c_host: Path, unpacked: dict[str, Path]) -> None:
    result = _run(c_host, "threads", "300", str(unpacked["ElevatorDynamics"]))
    assert result.returncode == 0, result.stdout + result.stderr
    assert "OK ElevatorDynamics threads" in result.stdout


def _one_error_line(result: subprocess.CompletedProcess) -> str:
    assert result.returncode == 0, result.stdout + result.stderr
    assert "NULL 1" in result.stdout, result.stdout
    lines = [line for line in result.stdout.splitlines() if line.startswith("LOG 3 ")]
    assert len(lines) == 1, result.stdout
    return lines[0]


def test_missing_package_gives_null_and_one_line(c_host: Path, unpacked: dict[str, Path], tmp_path: Path) -> None:
    empty = tmp_path / "empty-site-packages"
    empty.mkdir()
    line = _one_error_line(_run(c_host, "missing", str(unpacked["ElevatorDynamics"]),
                                env={"ELEVCOSIM_SITE_PACKAGES": str(empty)}))
    assert "ElevatorDynamics: Python package 'numpy' is not importable" in line
    assert str(empty) in line and "pip install numpy" in line and "ELEVCOSIM_SITE_PACKAGES" in line


def test_missing_libpython_gives_null_and_one_line(c_host: Path, unpacked: dict[str, Path], tmp_path: Path) -> None:
    line = _one_error_line(_run(c_host, "missing", str(unpacked["AeroLoad"]),
                                env={"ELEVCOSIM_LIBPYTHON": str(tmp_path / "libpython-gone.so")}))
    assert "cannot load libpython" in line and "ELEVCOSIM_LIBPYTHON" in line and "apt-get install libpython" in line


def _invalid_accesses(log: str) -> list[str]:
    """valgrind "Invalid read/write/free" reports, except glibc's ld.so over-reading strings.

    ld.so's SSE2 ``strncmp`` reads whole words past the end of rpath strings while
    loading numpy's libraries; valgrind reports it without a suppression on this
    Debian; it is not in our code or in Python.
    """
    blocks = re.split(r"\n==\d+== \n", log)
    return [b for b in blocks if re.search(r"Invalid (read|write|free)", b) and "dl-load.c" not in b]


@pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind is not installed")
def test_valgrind_reports_no_invalid_reads_or_writes(c_host: Path, unpacked: dict[str, Path], tmp_path: Path) -> None:
    log = tmp_path / "valgrind.log"
    result = _run(c_host, "run", "3", str(unpacked["AeroLoad"]), env={"PYTHONMALLOC": "malloc"}, timeout=900,
                  prefix=("valgrind", "--error-limit=no", f"--log-file={log}"))
    assert result.returncode == 0, result.stdout + result.stderr
    assert "OK AeroLoad" in result.stdout
    text = log.read_text(errors="replace")
    assert "ERROR SUMMARY" in text
    assert _invalid_accesses(text) == []


# ---------------------------------------------------------------------- a pythonfmu test FMU
CHATTY = textwrap.dedent('''\
    """Test FMU: logs through ``logging`` in every step; raises once t >= t_fail."""
    import logging

    from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
    from pythonfmu.enums import Fmi2Status

    log = logging.getLogger(__name__)


    class Chatty(Fmi2Slave):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.t_fail = 1e9
            self.y = 0.0
            self.register_variable(Real("t_fail", causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.tunable))
            self.register_variable(Real("y", causality=Fmi2Causality.output))

        def do_step(self, current_time, step_size):
            if current_time >= self.t_fail:
                raise ValueError(f"deliberate failure at t={current_time:g}")
            log.warning("chatty step at t=%g", current_time)
            self.log("queued message", Fmi2Status.warning)
            self.y = current_time + step_size
            return True
    ''')


FRAGILE = textwrap.dedent('''\
    """Test FMU whose model object can be created only once per process (fmi2Reset cannot renew it)."""
    from pythonfmu import Fmi2Causality, Fmi2Slave, Real


    class Fragile(Fmi2Slave):
        created = 0

        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            Fragile.created += 1
            if Fragile.created > 1 and kwargs["instance_name"] != "dummyInstance":
                raise RuntimeError("cannot create a second model object")
            self.y = 0.0
            self.register_variable(Real("y", causality=Fmi2Causality.output))

        def do_step(self, current_time, step_size):
            return True
    ''')


def _pythonfmu_fmu(folder: Path, name: str, source: str) -> Path:
    """``name``.fmu built by pythonfmu from ``source``, then fitted with our wrapper."""
    (folder / f"{name}.py").write_text(source)
    code = ("import sys; from pythonfmu.builder import FmuBuilder; from fmus.wrapper import install_wrapper; "
            "print(install_wrapper(FmuBuilder.build_FMU(sys.argv[1], dest=sys.argv[2])))")
    out = subprocess.run([sys.executable, "-c", code, str(folder / f"{name}.py"), str(folder / "out")],
                         capture_output=True, text=True, cwd=ROOT, check=True)
    return Path(out.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="session")
def chatty_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Chatty.fmu, a pythonfmu slave fitted with our wrapper (:func:`fmus.wrapper.install_wrapper`)."""
    return _pythonfmu_fmu(tmp_path_factory.mktemp("chatty"), "Chatty", CHATTY)


def test_fatal_only_when_the_instance_is_unusable(tmp_path: Path) -> None:
    """fmi2Reset that cannot create a new model object is fmi2Fatal; later calls are refused."""
    from fmpy import extract, read_model_description
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import FMU2Slave

    fmu = _pythonfmu_fmu(tmp_path, "Fragile", FRAGILE)
    md = read_model_description(str(fmu))
    slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu), str(tmp_path / "x")),
                      modelIdentifier="Fragile", instanceName="fragile")
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    slave.doStep(0.0, 0.1)
    with pytest.raises(FMICallException) as info:
        slave.reset()
    assert info.value.status == 4
    with pytest.raises(FMICallException) as info:
        slave.doStep(0.1, 0.1)
    assert info.value.status == 3
    slave.freeInstance()


def test_python_log_record_reaches_the_c_hosts_logger(c_host: Path, chatty_fmu: Path, tmp_path: Path) -> None:
    with zipfile.ZipFile(chatty_fmu) as archive:
        archive.extractall(tmp_path / "Chatty")
    result = _run(c_host, "run", "2", str(tmp_path / "Chatty"))
    assert result.returncode == 0, result.stdout + result.stderr
    assert "LOG 1 first: first: Chatty: chatty step at t=0" in result.stdout
    assert "LOG 1 first: queued message" in result.stdout


def test_exception_in_do_step_is_fmi2error_with_the_message(chatty_fmu: Path) -> None:
    from fmpy import simulate_fmu

    messages = []

    def logger(env, instance, status, category, message):
        messages.append((status, message.decode()))

    with pytest.raises(Exception, match="status 3"):
        simulate_fmu(str(chatty_fmu), stop_time=1.0, step_size=0.1, start_values={"t_fail": 0.3}, logger=logger)
    errors = [m for s, m in messages if s == 3]
    assert len(errors) == 1 and "ValueError: deliberate failure at t=0.3" in errors[0], messages
    assert "fmi2DoStep(t=0.3" in errors[0]


def test_missing_package_in_a_python_host_is_one_error_line_in_fmpys_output(fmu_paths: dict[str, Path]) -> None:
    script = textwrap.dedent(f"""\
        import sys
        sys.modules["scipy"] = None  # as in an environment without scipy
        from fmpy import simulate_fmu
        try:
            simulate_fmu({str(fmu_paths["ElevatorDynamics"])!r}, stop_time=0.01)
        except Exception as exc:
            print("raised:", exc)
        """)
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    errors = [line for line in result.stdout.splitlines() if line.startswith("[ERROR]")]
    assert len(errors) == 1, result.stdout
    assert "ElevatorDynamics: Python package 'scipy' is not importable in this host's Python" in errors[0]
    assert f"{sys.executable} -m pip install scipy" in errors[0]
    assert "raised: Failed to instantiate model" in result.stdout


def test_other_python_version_gives_null_and_one_line(c_host: Path, unpacked: dict[str, Path],
                                                      tmp_path: Path) -> None:
    """An FMU whose recorded packages are for another Python minor version than the libpython."""
    import json

    copy = tmp_path / "AeroLoad"
    shutil.copytree(unpacked["AeroLoad"], copy)
    record_file = copy / "resources" / "elevcosim_python.json"
    record = json.loads(record_file.read_text())
    record["python_version"] = "3.99"
    record_file.write_text(json.dumps(record))
    line = _one_error_line(_run(c_host, "missing", str(copy)))
    running = f"{sys.version_info[0]}.{sys.version_info[1]}"
    assert f"is Python {running} but the FMU's packages are for Python 3.99" in line
    assert "ELEVCOSIM_LIBPYTHON" in line and "ELEVCOSIM_SITE_PACKAGES" in line
