"""Shared pytest configuration.

* Makes the checkout importable without installing it.
* Gives SIGINT its default back when the suite inherited it ignored.
* Session fixtures building the FMUs once.
"""

import importlib.util
import shutil
import signal
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

# A suite started as a background job of a non-interactive shell (`cmd &`) inherits SIGINT ignored, and
# so would every process it starts: the Ctrl-C tests need Python's own handler (the children then
# start with the default disposition, a caught signal not surviving exec).
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture(scope="session")
def fmu_paths(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The three FMUs, built once per session into a private folder."""
    from fmus.build import BUILTIN_FMUS, builtin_fmu_path

    folder = tmp_path_factory.getbasetemp() / "elevcosim_fmus"
    return {name: builtin_fmu_path(name, folder) for name in BUILTIN_FMUS}


@pytest.fixture(scope="session")
def builtin_fmus() -> dict[str, Path]:
    """The three FMUs where ``builtin:`` scenarios find them (built when missing or stale)."""
    from fmus.build import BUILTIN_FMUS, builtin_fmu_path

    return {name: builtin_fmu_path(name) for name in BUILTIN_FMUS}


@pytest.fixture(scope="session")
def c_fmu_builder():
    """``tests/c_fmu/build.py`` as a module (tests/ is not a package); skips without gcc."""
    if shutil.which("gcc") is None:
        pytest.skip("gcc is needed to build the C FMU")
    spec = importlib.util.spec_from_file_location("c_fmu_build", ROOT / "tests" / "c_fmu" / "build.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def cfd_fmu(c_fmu_builder) -> Path:
    """CfdSurrogate.fmu built where scenarios/external_aero.toml expects it."""
    return c_fmu_builder.build_c_fmu()


class NativeFmus:
    """The native FMUs of a session, each built on first use: ``native_fmus["AeroLoad", 3]`` is
    ``AeroLoad_native.fmu`` for FMI 3.0 (``native_fmus["AeroLoad"]``: FMI 2.0). A test asking for
    an FMU whose C model does not exist yet is skipped, naming the missing file."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self._paths: dict[tuple[str, int], Path] = {}

    def __getitem__(self, key) -> Path:
        from fmus import native_build

        name, version = (key, 2) if isinstance(key, str) else key
        if (name, version) not in self._paths:
            if name not in native_build.available_fmus():
                pytest.skip(f"the native {name} is not ported yet (no fmus/native/{native_build.MODEL_FILES[name]})")
            self._paths[name, version] = native_build.build_native_fmu(name, self.folder / f"fmi{version}", version)
        return self._paths[name, version]

    def available(self) -> tuple[str, ...]:
        """The FMUs that have a native build."""
        from fmus import native_build

        return native_build.available_fmus()


@pytest.fixture(scope="session")
def native_fmus(tmp_path_factory: pytest.TempPathFactory) -> NativeFmus:
    """The native FMUs (``fmus/native_build.py``), FMI 2.0 and 3.0, built once per session on first use
    (the compiled binaries are cached across sessions by their inputs)."""
    return NativeFmus(tmp_path_factory.getbasetemp() / "elevcosim_native")


#: fixtures that build FMUs: a test using one is marked ``slow`` (``pytest -m "not slow"`` skips it)
_BUILDING_FIXTURES = {"fmu_paths", "builtin_fmus", "c_fmu_builder", "cfd_fmu", "native_fmus"}


def pytest_collection_modifyitems(config, items):
    for item in items:
        if _BUILDING_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.slow)

