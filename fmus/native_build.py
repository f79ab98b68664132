"""Build the native FMUs (issue 23): the three FMUs in C99, for five platforms in one archive.

``build_native_fmu("AeroLoad")`` writes ``AeroLoad_native.fmu``: the C core of
``fmus/native`` (``ec_core.c`` with ``ec_fmi2.c`` or ``ec_fmi3.c``) over the FMU's model
(``aero_load.c`` ...) and the physics sources, compiled for

==================  =====================  ==========================================
platform (FMI 3.0)  FMI 2.0 folder         binary
==================  =====================  ==========================================
x86_64-linux        linux64                ``.so``, glibc >= 2.17 symbols, libc/libm only
aarch64-linux       aarch64-linux (*)      ``.so``, glibc >= 2.17
x86_64-windows      win64                  ``.dll`` (MinGW-w64 ABI, UCRT)
x86_64-darwin       darwin64 (universal)   ``.dylib``
aarch64-darwin      darwin64 (universal)   ``.dylib``
==================  =====================  ==========================================

(*) FMI 2.0 names no folder for ARM Linux; FMPy 0.3.32 (``fmpy.platform``) and the Reference
FMUs' fmusim (``FMI_PLATFORM`` = system + bits) look in ``binaries/linux64`` on aarch64 as
on x86-64, so an FMI 2.0 host there needs the FMI 3.0 FMU, or the ``aarch64-linux`` folder (the
FMI 3.0 tuple) named explicitly. macOS FMI 2.0 hosts look in ``darwin64`` whatever the CPU: it
holds one universal (fat) Mach-O of both slices.

The interface is the Python FMU's by construction: the modelDescription is written from the
same :class:`~fmus._runtime.VarSpec` declarations (:func:`fmus.modeldescription.complete_model_description`)
with a model identifier and GUID of its own (``<Name>_native``), ``needsExecutionTool=false``
and no Python resources; the variable tables the C code uses are generated from the same specs
(:mod:`fmus.native_variables`). The C sources ship in ``sources/`` (FMI 2.0: listed in
``CoSimulation/SourceFiles``; FMI 3.0: ``sources/buildDescription.xml``), with the generated
``ec_config.h`` naming the model, so a tool compiles them for a platform we do not build
without any flag.

Toolchain: ``zig cc`` from the PyPI package ``ziglang`` (pinned in ``pyproject.toml``), one
compiler for every target, no SDK needed. Every target is built with ``-O2 -ffp-contract=off``
(no FMA contraction: the numbers must not depend on the target) and without fast-math,
stripped, without build ids: the same sources give the same bytes. Without ``ziglang`` only
the x86-64 Linux binary is built, with the system C compiler, and a warning says so.
Compiled binaries are cached by their inputs (:func:`binary_cache_dir`), so a test session or a
second build compiles each once.
"""

from __future__ import annotations

import hashlib
import importlib
import json
import logging
import os
import shutil
import struct
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Optional, Sequence

from fmus import wrapper
from fmus._runtime import BUILD_INFO_FILE, hash_sources
from fmus.modeldescription import complete_model_description, deterministic_guid, fmi3_model_description
from fmus.native_variables import FMUS as NATIVE_SPECS
from fmus.wrapper import BuildError

log = logging.getLogger(__name__)

FMUS_DIR = Path(__file__).resolve().parent
NATIVE_DIR = FMUS_DIR / "native"
SUFFIX = "_native"
#: FMU name -> its model file in fmus/native (the model's ``const ec_model`` is ``ec_<stem>_model``)
MODEL_FILES = {name: f"{prefix}.c" for name, (_, _, prefix) in NATIVE_SPECS.items()}
#: the core and the entry points of each FMI version (the rest of fmus/native is the physics)
CORE_FILES = ("ec_core.c", "ec_core.h", "ec_model.h")
ENTRY_FILES = {2: "ec_fmi2.c", 3: "ec_fmi3.c"}
#: what every compile uses, whatever the target (no contraction, no fast-math, C99)
CFLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-fno-fast-math", "-fno-strict-aliasing", "-fPIC", "-shared",
          "-fvisibility=hidden", "-Wall", "-Wextra")
ZIG_VERSION = "0.13.0"
"""The ``ziglang`` release the cross builds are made with (pinned: the bytes depend on it)."""


@dataclass(frozen=True)
class Target:
    """One platform a native FMU carries a binary for."""

    tuple: str          # FMI 3.0 platform tuple
    fmi2: str           # FMI 2.0 folder (a standard name where FMI 2.0 has one)
    zig: str            # zig's target triple
    extension: str
    flags: tuple = ()   # target-specific linker flags


TARGETS = (
    Target("x86_64-linux", "linux64", "x86_64-linux-gnu.2.17", ".so", ("-s", "-Wl,--build-id=none")),
    Target("aarch64-linux", "aarch64-linux", "aarch64-linux-gnu.2.17", ".so", ("-s", "-Wl,--build-id=none")),
    Target("x86_64-windows", "win64", "x86_64-windows-gnu", ".dll", ("-s",)),
    Target("x86_64-darwin", "darwin64", "x86_64-macos", ".dylib", ("-s",)),
    Target("aarch64-darwin", "darwin64", "aarch64-macos", ".dylib", ("-s",)),
)
HOST_TARGET = TARGETS[0]


# ---------------------------------------------------------------------- which FMUs exist
@dataclass(frozen=True)
class NativeFmu:
    """What a native FMU is built from: its Python slave class (the interface) and its C model."""

    name: str                  # the Python FMU's name (AeroLoad ...)
    module: str                # the slave class's module and name
    cls: str
    model_file: Path           # the C model, defining ``const ec_model <symbol>``
    symbol: str
    options: tuple = ()        # CoSimulation capability flags, (name, value) pairs

    @property
    def identifier(self) -> str:
        return model_identifier(self.name)


def native_fmu(name: str) -> NativeFmu:
    """The spec of the native build of the Python FMU ``name``."""
    if name not in NATIVE_SPECS:
        raise ValueError(f"unknown native FMU {name!r}; expected one of {tuple(NATIVE_SPECS)}")
    from fmus.build import _COMMON_OPTIONS, _FMU_SOURCES

    module, cls, prefix = NATIVE_SPECS[name]
    options = {**_COMMON_OPTIONS, **_FMU_SOURCES[name][1]}
    return NativeFmu(name, module, cls, NATIVE_DIR / MODEL_FILES[name], f"ec_{prefix}_model",
                     tuple(sorted(options.items())))


def available_fmus() -> tuple[str, ...]:
    """The FMUs whose C model file exists in ``fmus/native`` (the others are still being ported)."""
    return tuple(name for name in NATIVE_SPECS if (NATIVE_DIR / MODEL_FILES[name]).is_file())


def _spec(fmu: "str | NativeFmu") -> NativeFmu:
    spec = fmu if isinstance(fmu, NativeFmu) else native_fmu(fmu)
    if not spec.model_file.is_file():
        raise BuildError(f"the native {spec.name} is not built yet: {spec.model_file} does not exist")
    return spec


def model_identifier(name: str) -> str:
    """``AeroLoad`` -> ``AeroLoad_native`` (model identifier, binary and archive name)."""
    return name + SUFFIX


def library_sources() -> list[Path]:
    """The physics sources every native FMU compiles: ``fmus/native/ec_*.c`` but the core's."""
    own = {*CORE_FILES, *ENTRY_FILES.values()}
    return [p for p in sorted(NATIVE_DIR.glob("ec_*.c")) if p.name not in own]


def shipped_sources(fmu: NativeFmu, fmi_version: int) -> list[Path]:
    """Every file the FMU's ``sources/`` holds (its generated ``ec_config.h`` apart)."""
    headers = sorted(NATIVE_DIR.glob("*.h"))
    return [NATIVE_DIR / "ec_core.c", NATIVE_DIR / ENTRY_FILES[fmi_version], fmu.model_file, *library_sources(),
            *headers]


def compiled_sources(fmu: NativeFmu, fmi_version: int) -> list[str]:
    """Names of the ``.c`` files compiled into the binary (what ``SourceFiles`` lists)."""
    return [p.name for p in shipped_sources(fmu, fmi_version) if p.suffix == ".c"]


# ---------------------------------------------------------------------- versions and hashes
def zig_version() -> Optional[str]:
    """The installed ``ziglang`` version, or ``None`` without it."""
    try:
        from importlib.metadata import version

        return version("ziglang")
    except Exception:  # not installed (PackageNotFoundError) or broken metadata
        return None


def source_hash(fmu: "str | NativeFmu", fmi_version: int) -> str:
    """Hash of everything a native FMU is made of: its C sources, the Python specs and builders
    its modelDescription comes from, the toolchain and flags."""
    fmu = _spec(fmu)
    files = [(f"native/{p.name}", p.read_bytes()) for p in shipped_sources(fmu, fmi_version)]
    files += [(f"fmus/{n}", (FMUS_DIR / n).read_bytes())
              for n in ("native_build.py", "modeldescription.py", "_runtime.py", "_source.py")]
    module_file = importlib.import_module(fmu.module).__file__
    files.append(("slave.py", Path(module_file).read_bytes()))
    from fmus.build import project_version

    extra = f"{project_version()}|zig {zig_version()}|{' '.join(CFLAGS)}|fmi{fmi_version}"
    return hash_sources(files, extra=extra)


# ---------------------------------------------------------------------- the modelDescription
def model_description(fmu: NativeFmu, fmi_version: int, digest: str) -> bytes:
    """The native FMU's modelDescription: the Python FMU's interface, its own identity.

    Written from the slave class's specs as :mod:`fmus.build` writes the Python FMU's (same
    variables, value references, causality, variability, units, starts, ranges, rules,
    DefaultExperiment, ModelStructure), with ``modelName``/``modelIdentifier`` ``<Name>_native``,
    a GUID of the native sources, ``needsExecutionTool=false`` and the C sources listed.
    """
    from fmus.build import _pythonfmu_version, project_version

    slave_class = getattr(importlib.import_module(fmu.module), fmu.cls)
    identifier = fmu.identifier
    with tempfile.TemporaryDirectory(prefix="elevcosim_md_") as tmp:
        slave = slave_class(instance_name="modelDescription", resources=tmp)
        slave.modelName = identifier
        options = {**dict(fmu.options), "needsExecutionTool": False}
        raw = ET.tostring(slave.to_xml(options), encoding="UTF-8")
    info = {"version": project_version(), "source_hash": digest, "components_hash": "", "module_prefix": "",
            "pythonfmu_version": _pythonfmu_version()}
    xml = complete_model_description(raw, list(slave_class.variable_specs()), info,
                                     dict(slave_class.output_dependencies()))
    root = ET.fromstring(xml)
    root.attrib.pop("generationDateAndTime", None)
    root.set("generationTool", f"elevator-cosim {project_version()} (native C, zig {zig_version() or 'none'})")
    root.set("guid", deterministic_guid(identifier, digest))
    build = root.find("VendorAnnotations/Tool/Build")
    for attr in ("componentsHash", "modulePrefix"):
        build.attrib.pop(attr, None)
    build.set("native", "true")
    cs = root.find("CoSimulation")
    files = ET.SubElement(cs, "SourceFiles")
    for source in compiled_sources(fmu, fmi_version):
        ET.SubElement(files, "File", name=source)
    ET.indent(root, space="  ")
    xml = ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"
    if fmi_version == 3:
        xml, _ = fmi3_model_description(xml)  # SourceFiles is not FMI 3.0: buildDescription.xml instead
    return xml


def build_description(fmu: NativeFmu) -> bytes:
    """``sources/buildDescription.xml`` of the FMI 3.0 FMU (FMI 3.0 section 2.5)."""
    root = ET.Element("fmiBuildDescription", fmiVersion="3.0")
    config = ET.SubElement(root, "BuildConfiguration", modelIdentifier=fmu.identifier)
    files = ET.SubElement(config, "SourceFileSet", language="C99")
    for source in compiled_sources(fmu, 3):
        ET.SubElement(files, "SourceFile", name=source)
    ET.SubElement(config, "Library", name="m", description="libm (not needed on Windows)")
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"


def config_header(fmu: NativeFmu, guid: str) -> bytes:
    """``ec_config.h``: which model the core serves, its identifier and GUID (sources/ compile without flags)."""
    return (f"/* generated by fmus/native_build.py: the model this FMU's core serves */\n"
            f"#ifndef EC_CONFIG_H\n#define EC_CONFIG_H\n"
            f"#define EC_MODEL {fmu.symbol}\n"
            f"#define EC_MODEL_IDENTIFIER \"{fmu.identifier}\"\n"
            f"#define EC_GUID \"{guid}\"\n#endif\n").encode("ascii")


def _guid(xml: bytes) -> str:
    root = ET.fromstring(xml)
    return root.get("guid") or root.get("instantiationToken", "")


# ---------------------------------------------------------------------- compiling
def binary_cache_dir() -> Path:
    """Where compiled binaries are kept by the hash of their inputs (``$ELEVCOSIM_NATIVE_CACHE``,
    else ``~/.cache/elevator-cosim/native``)."""
    override = os.environ.get("ELEVCOSIM_NATIVE_CACHE")
    if override:
        return Path(override)
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return cache / "elevator-cosim" / "native"


def targets(all_platforms: bool = True) -> tuple[Target, ...]:
    """The targets a build makes: all five with zig, else the host's x86-64 Linux one."""
    if not all_platforms:
        return (HOST_TARGET,)
    return TARGETS if zig_version() is not None else (HOST_TARGET,)


def _compiler(target: Target) -> list[str]:
    if zig_version() is not None:
        return [sys.executable, "-m", "ziglang", "cc", "-target", target.zig]
    if target is not HOST_TARGET or not sys.platform.startswith("linux"):
        raise BuildError(f"cross-compiling for {target.tuple} needs zig: pip install 'ziglang=={ZIG_VERSION}'")
    return [wrapper.c_compiler()]


def _zig_environment() -> dict[str, str]:
    cache = binary_cache_dir() / "zig-cache"
    return {**os.environ, "ZIG_GLOBAL_CACHE_DIR": str(cache), "ZIG_LOCAL_CACHE_DIR": str(cache)}


def _fmi_headers(fmi_version: int) -> Path:
    folder = wrapper.fmi2_headers()  # FMPy's copies of both versions' headers
    if not (folder / f"fmi{fmi_version}Functions.h").is_file():
        raise BuildError(f"fmi{fmi_version}Functions.h not found in {folder}")
    return folder


def compile_binary(target: Target, stage: Path, sources: Sequence[str], fmi_version: int, dest: Path) -> Path:
    """Compile ``sources`` (names in ``stage``, with ``ec_config.h``) for ``target`` into ``dest``.

    Cached in :func:`binary_cache_dir` by the hash of the inputs, the target and the toolchain.
    """
    digest = hashlib.sha256()
    for file in sorted(stage.iterdir()):
        digest.update(file.name.encode() + b"\0" + file.read_bytes())
    digest.update(repr((target, tuple(sources), CFLAGS, zig_version(), fmi_version)).encode())
    cached = binary_cache_dir() / "bin" / f"{digest.hexdigest()[:24]}{target.extension}"
    if not cached.is_file():
        command = [*_compiler(target), *CFLAGS, *target.flags, "-I", ".", "-I", str(_fmi_headers(fmi_version)),
                   *sources, "-o", f"out{target.extension}", "-lm"]
        result = subprocess.run(command, cwd=stage, capture_output=True, text=True, env=_zig_environment())
        if result.returncode != 0:
            raise BuildError(f"compiling the native FMU for {target.tuple} failed:\n"
                             f"{' '.join(command)}\n{result.stderr.strip()[-4000:]}")
        if result.stderr.strip():
            log.warning("compiler warnings for %s:\n%s", target.tuple, result.stderr.strip()[-4000:])
        cached.parent.mkdir(parents=True, exist_ok=True)
        partial = cached.with_name(f".{cached.name}.{os.getpid()}")
        shutil.copyfile(stage / f"out{target.extension}", partial)
        os.replace(partial, cached)
        for leftover in stage.glob("out*"):  # the next target compiles in the same folder
            leftover.unlink()
    dest.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(cached, dest)
    return dest


_FAT_MAGIC = 0xCAFEBABE
_MACHO_CPU = {0x01000007: "x86_64", 0x0100000C: "arm64"}


def universal_macho(slices: Sequence[bytes]) -> bytes:
    """One universal (fat) Mach-O of thin 64-bit ``slices``, as ``lipo -create`` writes it.

    (FMI 2.0 has one macOS folder, ``darwin64``; a universal binary loads on both CPUs.)
    """
    align = 14  # 2**14 = 16 KiB, the page size of arm64 macOS
    page = 1 << align
    entries, placed = [], []
    position = struct.calcsize(">II") + struct.calcsize(">iiIII") * len(slices)
    for data in slices:
        cputype, cpusubtype = struct.unpack_from("<ii", data, 4)
        if len(data) < 8 or struct.unpack_from("<I", data)[0] != 0xFEEDFACF or cputype not in _MACHO_CPU:
            raise BuildError("universal_macho: a slice is not a thin 64-bit x86_64/arm64 Mach-O")
        position = (position + page - 1) // page * page
        entries.append(struct.pack(">iiIII", cputype, cpusubtype & 0x00FFFFFF, position, len(data), align))
        placed.append((position, data))
        position += len(data)
    out = bytearray(position)
    head = struct.pack(">II", _FAT_MAGIC, len(slices)) + b"".join(entries)
    out[:len(head)] = head
    for start, data in placed:
        out[start:start + len(data)] = data
    return bytes(out)


# ---------------------------------------------------------------------- the archive
def build_native_fmu(name: "str | NativeFmu", out_dir: Optional[Path] = None, fmi_version: int = 2,
                     all_platforms: bool = True) -> Path:
    """Build ``<out_dir>/<name>_native.fmu`` for FMI ``fmi_version`` (2 or 3).

    Parameters
    ----------
    name : str or NativeFmu
        ``AeroLoad``, ``RailExcitation`` or ``ElevatorDynamics`` (its model file must exist), or
        the spec of another one (the tests' core probe).
    out_dir : Path, optional
        Default :func:`fmus.build.default_build_dir` of ``fmi_version``.
    fmi_version : int
        2 (default) or 3.
    all_platforms : bool
        The five platforms (needs ``ziglang``); ``False``: x86-64 Linux only.

    Returns
    -------
    Path
        The FMU, replaced atomically; same sources, same bytes.
    """
    from fmus.build import _check_version, default_build_dir

    fmu = _spec(name)
    _check_version(fmi_version)
    out = Path(out_dir) if out_dir is not None else default_build_dir(fmi_version)
    digest = source_hash(fmu, fmi_version)
    xml = model_description(fmu, fmi_version, digest)
    guid = _guid(xml)
    identifier = fmu.identifier
    members: dict[str, bytes] = {"modelDescription.xml": xml}
    for source in shipped_sources(fmu, fmi_version):
        members[f"sources/{source.name}"] = source.read_bytes()
    members["sources/ec_config.h"] = config_header(fmu, guid)
    if fmi_version == 3:
        members["sources/buildDescription.xml"] = build_description(fmu)
    info = {"fmu": identifier, "source_hash": digest, "native": True, "fmi_version": fmi_version,
            "zig": zig_version(), "platforms": [t.tuple for t in targets(all_platforms)]}
    members[f"resources/{BUILD_INFO_FILE}"] = json.dumps(info, indent=2, sort_keys=True).encode("utf-8")
    members.update(_binaries(fmu, fmi_version, members, targets(all_platforms)))
    out.mkdir(parents=True, exist_ok=True)
    final = out / f"{identifier}.fmu"
    wrapper.write_zip(final, members)
    log.info("built %s (%s) for %s", final, digest[:12], ", ".join(info["platforms"]))
    return final


def _binaries(fmu: NativeFmu, fmi_version: int, members: Mapping[str, bytes],
              chosen: Sequence[Target]) -> dict[str, bytes]:
    """``binaries/<folder>/<id><ext>`` of every target in ``chosen``."""
    identifier = fmu.identifier
    sources = compiled_sources(fmu, fmi_version)
    with tempfile.TemporaryDirectory(prefix="elevcosim_native_") as tmp:
        def compile_one(target: Target) -> bytes:
            stage = Path(tmp) / target.tuple  # a folder per target: the compiles run in parallel
            stage.mkdir()
            for member, data in members.items():
                if member.startswith("sources/") and member.endswith((".c", ".h")):
                    (stage / member[len("sources/"):]).write_bytes(data)
            return compile_binary(target, stage, sources, fmi_version, Path(tmp) / f"{target.tuple}.bin").read_bytes()

        with ThreadPoolExecutor(max_workers=2) as pool:  # a shared machine: two compilers at a time
            built = dict(zip(chosen, pool.map(compile_one, chosen)))
    result = {}
    if fmi_version == 3:
        for target, data in built.items():
            result[f"binaries/{target.tuple}/{identifier}{target.extension}"] = data
        return result
    darwin = [data for target, data in built.items() if target.fmi2 == "darwin64"]
    for target, data in built.items():
        if target.fmi2 != "darwin64":
            result[f"binaries/{target.fmi2}/{identifier}{target.extension}"] = data
    if darwin:
        result[f"binaries/darwin64/{identifier}.dylib"] = universal_macho(darwin)
    return result


def read_build_info(fmu: Path) -> dict[str, Any]:
    """The build record of a native FMU (``{}`` if absent)."""
    from fmus.build import read_fmu_build_info

    return read_fmu_build_info(fmu)


def is_stale(fmu: Path, name: str, fmi_version: int = 2, all_platforms: bool = True) -> bool:
    """Whether ``fmu`` is missing, from other sources, or lacks a platform this build would make."""
    if not Path(fmu).is_file():
        return True
    info = read_build_info(Path(fmu))
    wanted = {t.tuple for t in targets(all_platforms)}
    return info.get("source_hash") != source_hash(name, fmi_version) or not wanted <= set(info.get("platforms", ()))


def native_fmu_path(name: str, build_dir: Optional[Path] = None, fmi_version: int = 2) -> Path:
    """Path of an up-to-date native FMU ``<name>_native``, building it when missing or stale."""
    from fmus.build import default_build_dir

    _spec(name)
    folder = Path(build_dir) if build_dir is not None else default_build_dir(fmi_version)
    fmu = folder / f"{model_identifier(name)}.fmu"
    if is_stale(fmu, name, fmi_version):
        log.info("building %s (FMI %d.0) into %s (missing or stale)", model_identifier(name), fmi_version, folder)
        build_native_fmu(name, folder, fmi_version)
    return fmu


def build_all_native(out_dir: Optional[Path] = None, fmi_version: int = 2) -> dict[str, Path]:
    """Every native FMU whose model exists (:func:`available_fmus`); name -> FMU path."""
    return {name: build_native_fmu(name, out_dir, fmi_version) for name in available_fmus()}


def main(argv: Optional[Sequence[str]] = None) -> int:
    """``python -m fmus.native_build [--out DIR] [--fmi-version {2,3}]``."""
    import argparse

    parser = argparse.ArgumentParser(description="Build the native elevator-cosim FMUs.")
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--fmi-version", type=int, choices=(2, 3), default=2)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    for name, path in build_all_native(args.out, args.fmi_version).items():
        log.info("%s: %s", name, path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
