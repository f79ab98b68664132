"""The FMU wrapper binary: compiling ``elevcosim_fmi2.c`` (FMI 2.0) or ``elevcosim_fmi3.c``
(FMI 3.0: the FMI 2.0 wrapper as its core plus the FMI 3.0 entry points) and fitting it into an FMU.

Every Python FMU we build gets, instead of pythonfmu's C++ wrapper:

* ``binaries/linux64/<modelIdentifier>.so`` compiled here from
  ``fmus/wrapper/elevcosim_fmi2.c`` with the system C compiler (``$CC``,
  ``cc`` or ``gcc``); it does not link libpython, so it loads in any host
  (FMI 3.0: ``binaries/x86_64-linux/``, from ``elevcosim_fmi3.c``, which exports only ``fmi3*``);
* ``resources/<bridge module>.py``, the Python side (:mod:`fmus._bridge`),
  under a name unique to its source;
* ``resources/elevcosim_python.json``, where the C side finds the libpython,
  the Python home and the site-packages of the build environment, and the
  packages the FMU needs (see :func:`python_record`).

:func:`install_wrapper` retrofits any FMU built by pythonfmu (the test FMUs,
your own scripts). Archives are written reproducibly (:func:`write_zip`).
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import zipfile
from pathlib import Path
from typing import Any, Iterable, Mapping, Optional, Sequence

log = logging.getLogger(__name__)

WRAPPER_DIR = Path(__file__).resolve().parent
C_SOURCE = WRAPPER_DIR / "elevcosim_fmi2.c"
#: the FMI 3.0 binary: the FMI 2.0 wrapper as its core plus the FMI 3.0 adapters
C_SOURCE_FMI3 = WRAPPER_DIR / "elevcosim_fmi3.c"
#: the message and resource-URI rules the wrapper shares with the native FMUs (fmus/native)
TEXT_HEADER = WRAPPER_DIR.parent / "native" / "ec_text.h"
#: the FMI 3.0 entry points that only refuse, shared with the native FMI 3.0 binary
FMI3_REFUSALS_HEADER = WRAPPER_DIR.parent / "native" / "ec_fmi3_refusals.h"
FMI_VERSIONS = (2, 3)
BRIDGE_SOURCE = WRAPPER_DIR.parent / "_bridge.py"
RECORD_FILE = "elevcosim_python.json"
PLATFORM_DIR = "binaries/linux64"
#: the same platform as FMI 3.0 names it
PLATFORM_DIR_FMI3 = "binaries/x86_64-linux"
ZIP_DATE = (1980, 1, 1, 0, 0, 0)
"""Timestamp of every archive member (the earliest a zip can hold): reproducible FMUs."""

CFLAGS = ("-std=c99", "-D_POSIX_C_SOURCE=200809L", "-pedantic", "-O2", "-fPIC", "-shared", "-fvisibility=hidden",
          "-Wall", "-Wextra", "-s", "-Wl,--build-id=none", "-frandom-seed=elevcosim_fmi2")
LIBS = ("-ldl", "-lpthread")


class BuildError(RuntimeError):
    """An FMU (or its wrapper binary) could not be built."""


# ---------------------------------------------------------------------- the binary
def c_compiler() -> str:
    """The C compiler to use: ``$CC``, else ``cc``, else ``gcc``.

    Raises
    ------
    BuildError
        If none is installed.
    """
    compiler = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not compiler:
        raise BuildError("no C compiler found to build the FMU wrapper binary: install one "
                         "(Debian/Ubuntu: `apt-get install gcc`) or set CC")
    return compiler


def fmi2_headers() -> Path:
    """Folder holding the FMI 2.0 headers (``fmi2Functions.h``; the copy shipped with FMPy)."""
    import fmpy

    folder = Path(fmpy.__file__).resolve().parent / "c-code"
    if not (folder / "fmi2Functions.h").is_file():
        raise BuildError(f"fmi2Functions.h not found in {folder}")
    return folder


def c_sources(fmi_version: int = 2) -> tuple[Path, ...]:
    """The C sources of the wrapper binary for FMI ``fmi_version`` (2 or 3), the compiled one last
    (first the native FMUs' ``ec_text.h``: both follow the same text rules)."""
    if fmi_version not in FMI_VERSIONS:
        raise ValueError(f"fmi_version must be one of {FMI_VERSIONS}, got {fmi_version!r}")
    if fmi_version == 2:
        return (TEXT_HEADER, C_SOURCE)
    return (TEXT_HEADER, FMI3_REFUSALS_HEADER, C_SOURCE, C_SOURCE_FMI3)


def compile_wrapper(dest: Path, fmi_version: int = 2) -> Path:
    """Compile the wrapper for FMI ``fmi_version`` (2 or 3) into the shared library ``dest``.

    The compile runs in a temporary folder on copies named as in ``fmus/wrapper``,
    stripped and without a build id, so the same source and compiler give the
    same bytes wherever the checkout is. The FMI 3.0 headers are FMPy's copies too.
    """
    sources = c_sources(fmi_version)
    compiler = c_compiler()
    if not sys.platform.startswith("linux"):
        raise BuildError(f"the FMU wrapper is packaged for linux64 only, not {sys.platform}")
    dest = Path(dest)
    with tempfile.TemporaryDirectory(prefix="elevcosim_cc_") as tmp:
        for source in sources:
            shutil.copyfile(source, Path(tmp) / source.name)
        command = [compiler, *CFLAGS, "-I", str(fmi2_headers()), sources[-1].name, "-o", "wrapper.so", *LIBS]
        try:
            result = subprocess.run(command, cwd=tmp, capture_output=True, text=True)
        except OSError as exc:
            raise BuildError(f"cannot run the C compiler {compiler!r}: {exc} (Debian/Ubuntu: "
                             f"`apt-get install gcc`)") from exc
        if result.returncode != 0:
            raise BuildError(f"compiling {sources[-1]} failed:\n{result.stderr.strip()[-4000:]}")
        if result.stderr.strip():
            log.warning("compiler warnings for %s:\n%s", sources[-1].name, result.stderr.strip())
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(Path(tmp) / "wrapper.so", dest)
    return dest


# ---------------------------------------------------------------------- the Python side
def bridge_module_name(fmi_version: int = 2) -> str:
    """Module name of the bundled bridge, unique to its source and the C sources."""
    data = BRIDGE_SOURCE.read_bytes() + b"".join(b"\0" + source.read_bytes() for source in c_sources(fmi_version))
    digest = hashlib.sha256(data).hexdigest()
    return f"_elevcosim_bridge_{digest[:12]}"


def find_libpython() -> Optional[str]:
    """The shared libpython of this interpreter, or ``None`` if it is linked statically and none is installed.

    ``ELEVCOSIM_LIBPYTHON`` at build time wins.
    """
    override = os.environ.get("ELEVCOSIM_LIBPYTHON")
    if override:
        return override
    get = sysconfig.get_config_var
    names = [n for n in (get("INSTSONAME"), get("LDLIBRARY")) if n and ".so" in n]
    names.append(f"libpython{sys.version_info[0]}.{sys.version_info[1]}.so.1.0")
    folders = [get("LIBDIR"), get("LIBPL")]
    multiarch = get("MULTIARCH")
    for root in ("/usr/lib", "/usr/local/lib", "/lib"):
        folders += [f"{root}/{multiarch}" if multiarch else None, root]
    for folder in filter(None, folders):
        for name in names:
            candidate = Path(folder) / name
            if candidate.is_file():
                return str(candidate)
    return None


def _isolated_environment() -> bool:
    """Whether this interpreter runs in a venv that hides the base site-packages."""
    if sys.prefix == sys.base_prefix:
        return False
    cfg = Path(sys.prefix) / "pyvenv.cfg"
    try:
        text = cfg.read_text(encoding="utf-8").lower()
    except OSError:
        return True
    return "include-system-site-packages = true" not in text


def python_record(model_identifier: str, slave_module: str, slave_class: str,
                  requires: Sequence[str] = (), log_modules: Sequence[str] = (),
                  fmi3_time_vr: Optional[int] = None) -> dict[str, Any]:
    """The wrapper's build record (``resources/elevcosim_python.json``).

    Parameters
    ----------
    model_identifier : str
        Name of the FMU (used in messages).
    slave_module, slave_class : str
        The pythonfmu slave to instantiate.
    requires : sequence of str
        Packages imported before the slave (a missing one is reported in one line).
    log_modules : sequence of str
        Loggers whose records go to the host's logger.
    fmi3_time_vr : int, optional
        For an FMI 3.0 FMU: the value reference of its independent variable ``time``
        (served by the bridge); ``None`` for FMI 2.0.
    """
    paths = sysconfig.get_paths()
    site_packages = list(dict.fromkeys([paths["purelib"], paths["platlib"]]))
    fmi3 = {} if fmi3_time_vr is None else {"fmi_version": 3, "time_vr": int(fmi3_time_vr)}
    return {
        **fmi3,
        "model_identifier": model_identifier,
        "bridge_module": bridge_module_name(3 if fmi3 else 2),
        "slave_module": slave_module,
        "slave_class": slave_class,
        "requires": list(requires),
        "log_modules": list(log_modules),
        "python_version": f"{sys.version_info[0]}.{sys.version_info[1]}",
        "libpython": find_libpython() or "",
        "python_home": sys.base_prefix,
        "site_packages": site_packages,
        "isolated": _isolated_environment(),
    }


def wrapper_files(record: Mapping[str, Any], binary: Path, model_description: bytes) -> dict[str, bytes]:
    """Archive members the wrapper adds or replaces, for an FMU with ``record``.

    The GUID of ``model_description`` goes into the record: ``fmi2Instantiate``
    refuses another one (a host mixing up FMUs).
    """
    record = {**record, "guid": _guid(model_description)}
    return {
        f"{PLATFORM_DIR_FMI3 if record.get('fmi_version') == 3 else PLATFORM_DIR}/{record['model_identifier']}.so":
            Path(binary).read_bytes(),
        f"resources/{record['bridge_module']}.py": BRIDGE_SOURCE.read_bytes(),
        f"resources/{RECORD_FILE}": json.dumps(dict(record), indent=2, sort_keys=True).encode("utf-8"),
    }


# ---------------------------------------------------------------------- archives
def write_zip(dest: Path, members: Mapping[str, bytes]) -> None:
    """Write ``members`` to ``dest`` reproducibly and atomically.

    ``modelDescription.xml`` first, then the other members sorted by name;
    fixed timestamps and permissions; only files (no directory entries).
    """
    dest = Path(dest)
    order = sorted(members, key=lambda name: (name != "modelDescription.xml", name))
    tmp = dest.with_name(f".{dest.name}.{os.getpid()}.tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as archive:
        for name in order:
            info = zipfile.ZipInfo(name, date_time=ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = (0o755 if name.endswith(".so") else 0o644) << 16
            info.create_system = 3  # Unix, whatever the build machine
            archive.writestr(info, members[name], compresslevel=9)
    os.replace(tmp, dest)


def read_members(fmu: Path) -> dict[str, bytes]:
    """All file members of ``fmu`` (directory entries and byte-code caches dropped)."""
    with zipfile.ZipFile(fmu) as archive:
        return {item.filename: archive.read(item) for item in archive.infolist()
                if not item.is_dir() and "__pycache__/" not in item.filename}


def _guid(model_description: bytes) -> str:
    import xml.etree.ElementTree as ET

    root = ET.fromstring(model_description)
    return root.get("guid") or root.get("instantiationToken", "")


def _model_identifier(members: Mapping[str, bytes]) -> str:
    import xml.etree.ElementTree as ET

    root = ET.fromstring(members["modelDescription.xml"])
    node = root.find("CoSimulation")
    if node is None:
        raise BuildError("the FMU has no CoSimulation element")
    return node.get("modelIdentifier", "")


def install_wrapper(fmu: Path, requires: Iterable[str] = (), binary: Optional[Path] = None) -> Path:
    """Replace pythonfmu's wrapper in the pythonfmu-built ``fmu`` by ours, in place.

    Parameters
    ----------
    fmu : Path
        An FMU built by ``pythonfmu build`` / ``FmuBuilder.build_FMU``.
    requires : iterable of str
        Packages the slave needs (checked at instantiation, e.g. ``("numpy",)``).
    binary : Path, optional
        An already compiled wrapper (default: compile one).

    Returns
    -------
    Path
        ``fmu``, rewritten reproducibly.
    """
    fmu = Path(fmu)
    members = read_members(fmu)
    identifier = _model_identifier(members)
    slave_module = members["resources/slavemodule.txt"].decode("utf-8").strip()
    record = python_record(identifier, slave_module, identifier, requires, ())
    with tempfile.TemporaryDirectory(prefix="elevcosim_wrap_") as tmp:
        binary = Path(binary) if binary is not None else compile_wrapper(Path(tmp) / "wrapper.so")
        members = {name: data for name, data in members.items() if not name.startswith("binaries/")}
        members.update(wrapper_files(record, binary, members["modelDescription.xml"]))
    write_zip(fmu, members)
    return fmu
