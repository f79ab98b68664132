"""Build the three FMUs with pythonfmu, self-contained and valid.

``build_all()`` writes ``AeroLoad.fmu``, ``RailExcitation.fmu`` and
``ElevatorDynamics.fmu``; ``builtin_fmu_path(name)`` returns an up-to-date FMU,
building it when it is missing or stale (used for ``fmu = "builtin:AeroLoad"``).

What the build adds to pythonfmu 0.7.0:

* the ``components`` package and the shared runtime (:mod:`fmus._runtime`, :mod:`fmus._source`) are
  bundled in ``resources`` under module names unique to the FMU and its
  sources, ``_elevcosim_<fmu>_<hash>``, ``..._runtime``, ``..._source``, ``..._components``
  (imports rewritten at build time), so FMUs from different builds never
  share modules in one process and the host needs only numpy/scipy/pandas
  (defect 4);
* ``resources/elevcosim_build.json`` and a ``VendorAnnotations`` record hold
  the project version and the source hash (staleness check, host-mismatch
  warning at instantiation);
* a complete modelDescription (:mod:`fmus.modeldescription`, defect 1) with
  ``canGetAndSetFMUstate`` / ``canSerializeFMUstate`` (defect 3);
* our own wrapper binary (:mod:`fmus.wrapper`, C source compiled here with the
  system C compiler) instead of pythonfmu's ``binaries/linux64/<model>.so``
  (defect 2): it loads in any FMI host, C or Python; ``wrapper_binary=`` uses
  an already compiled one;
* reproducible archives: the same sources and build environment give
  byte-identical FMUs (fixed member order and timestamps, no generation date).

Run ``python -m fmus.build [--out DIR] [--write-doc]``.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import re
import subprocess
import sys
import tempfile
import zipfile
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator, Mapping, Optional, Sequence

from fmus import wrapper
from fmus._runtime import BUILD_INFO_FILE, hash_sources, package_files
from fmus.modeldescription import complete_model_description, fmi3_model_description
from fmus.wrapper import BuildError

log = logging.getLogger(__name__)

BUILTIN_FMUS = ("AeroLoad", "RailExcitation", "ElevatorDynamics")

FMUS_DIR = Path(__file__).resolve().parent
COMPONENTS_DIR = FMUS_DIR.parent / "components"
DOC_PATH = FMUS_DIR.parent / "docs" / "fmu-interface.md"

#: FMU name -> (slave script in fmus/, CoSimulation capability flags)
_FMU_SOURCES: dict[str, tuple[str, dict[str, bool]]] = {
    "AeroLoad": ("aero_load.py", {"canHandleVariableCommunicationStepSize": True}),
    "RailExcitation": ("rail_excitation.py", {"canHandleVariableCommunicationStepSize": True}),
    "ElevatorDynamics": ("elevator_dynamics.py", {"canHandleVariableCommunicationStepSize": False}),
}
_COMMON_OPTIONS = {"canGetAndSetFMUstate": True, "canSerializeFMUstate": True}
#: packages the built-in FMUs import (checked at instantiation: a missing one is one clear line)
REQUIRED_PACKAGES = ("numpy", "scipy")


# ---------------------------------------------------------------------- versions and hashes
def project_version() -> str:
    """The project version (``components.__version__``, same as ``pyproject.toml``)."""
    text = (COMPONENTS_DIR / "__init__.py").read_text(encoding="utf-8")
    match = re.search(r"^__version__\s*=\s*['\"]([^'\"]+)['\"]", text, re.M)
    if match is None:
        raise BuildError(f"no __version__ in {COMPONENTS_DIR / '__init__.py'}")
    return match.group(1)


def _pythonfmu_version() -> str:
    from pythonfmu._version import __version__

    return __version__


def source_hash(fmi_version: int = 2) -> str:
    """Hash of the ``fmus/`` and ``components/`` sources, the wrapper's C sources for FMI
    ``fmi_version``, the project and pythonfmu versions."""
    files = [(f"fmus/{name}", content) for name, content in package_files(FMUS_DIR)]
    files += [(f"components/{name}", content) for name, content in package_files(COMPONENTS_DIR)]
    files += [(f"fmus/wrapper/{source.name}", source.read_bytes()) for source in wrapper.c_sources(fmi_version)]
    return hash_sources(files, extra=f"{project_version()}|pythonfmu {_pythonfmu_version()}")


def module_prefix(name: str, digest: str) -> str:
    """Unique module name of FMU ``name`` built from sources with hash ``digest``."""
    return f"_elevcosim_{name.lower()}_{digest[:12]}"


# ---------------------------------------------------------------------- default locations
def default_build_dir(fmi_version: int = 2) -> Path:
    """``<repo>/build/fmus`` in a checkout, else the user cache (``~/.cache/elevator-cosim/fmus``);
    the FMI 3.0 FMUs in its subfolder ``fmi3``."""
    root = FMUS_DIR.parent
    if (root / "pyproject.toml").is_file() and (root / ".git").exists():
        folder = root / "build" / "fmus"
    else:
        cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
        folder = cache / "elevator-cosim" / "fmus"
    _check_version(fmi_version)
    return folder if fmi_version == 2 else folder / f"fmi{fmi_version}"


def read_fmu_build_info(fmu: Path) -> dict[str, Any]:
    """The build record stored in an FMU built here (``{}`` if absent or unreadable)."""
    try:
        with zipfile.ZipFile(fmu) as archive:
            return json.loads(archive.read(f"resources/{BUILD_INFO_FILE}").decode("utf-8"))
    except (OSError, KeyError, zipfile.BadZipFile, json.JSONDecodeError):
        return {}


def is_stale(fmu: Path, digest: Optional[str] = None, fmi_version: int = 2) -> bool:
    """Whether ``fmu`` is missing or was built from other sources than the current ones."""
    if not Path(fmu).is_file():
        return True
    return read_fmu_build_info(Path(fmu)).get("source_hash") != (digest or source_hash(fmi_version))


def builtin_fmu_path(name: str, build_dir: Optional[Path] = None, fmi_version: int = 2) -> Path:
    """Path of an up-to-date built-in FMU, building it if missing or stale.

    Parameters
    ----------
    name : str
        One of :data:`BUILTIN_FMUS`.
    build_dir : Path, optional
        Defaults to :func:`default_build_dir` of ``fmi_version``.
    fmi_version : int
        2 (default) or 3.

    Returns
    -------
    Path
        ``<build_dir>/<name>.fmu``.
    """
    _check_name(name)
    build_dir = Path(build_dir) if build_dir is not None else default_build_dir(fmi_version)
    fmu = build_dir / f"{name}.fmu"
    if is_stale(fmu, fmi_version=fmi_version):
        log.info("building %s (FMI %d.0) into %s (missing or stale)", name, fmi_version, build_dir)
        build_fmu(name, build_dir, fmi_version=fmi_version)
    return fmu


def build_all(out_dir: Optional[Path] = None, wrapper_binary: Optional[Path] = None,
              fmi_version: int = 2) -> dict[str, Path]:
    """Build all :data:`BUILTIN_FMUS` for FMI ``fmi_version`` into ``out_dir``; returns name -> FMU path.

    A ``wrapper_binary`` must have been compiled for the same ``fmi_version``.
    """
    _check_version(fmi_version)
    binary = wrapper_binary
    with tempfile.TemporaryDirectory(prefix="elevcosim_w_") as tmp:
        if binary is None:  # one compile for the three FMUs
            binary = wrapper.compile_wrapper(Path(tmp) / "wrapper.so", fmi_version)
        return {name: build_fmu(name, out_dir, binary, fmi_version) for name in BUILTIN_FMUS}


def build_fmu(name: str, out_dir: Optional[Path] = None, wrapper_binary: Optional[Path] = None,
              fmi_version: int = 2) -> Path:
    """Build one built-in FMU.

    Parameters
    ----------
    name : str
        One of :data:`BUILTIN_FMUS`.
    out_dir : Path, optional
        Destination folder (default :func:`default_build_dir`).
    wrapper_binary : Path, optional
        An already compiled :mod:`fmus.wrapper` binary for ``fmi_version`` (default: compile it).
    fmi_version : int
        2 (default) or 3: an FMI 2.0 or FMI 3.0 co-simulation FMU from the same slave class.

    Returns
    -------
    Path
        ``<out_dir>/<name>.fmu``, replaced atomically.
    """
    _check_name(name)
    _check_version(fmi_version)
    script, flags = _FMU_SOURCES[name]
    digest = source_hash(fmi_version)
    return build_python_fmu(
        FMUS_DIR / script, name, Path(out_dir) if out_dir is not None else default_build_dir(fmi_version),
        helper_packages={"components": COMPONENTS_DIR}, digest=digest,
        options={**_COMMON_OPTIONS, **flags}, wrapper_binary=wrapper_binary, fmi_version=fmi_version,
    )


def _check_name(name: str) -> None:
    if name not in BUILTIN_FMUS:
        raise ValueError(f"unknown built-in FMU {name!r}; expected one of {BUILTIN_FMUS}")


def _check_version(fmi_version: int) -> None:
    if fmi_version not in wrapper.FMI_VERSIONS:
        raise ValueError(f"fmi_version must be one of {wrapper.FMI_VERSIONS}, got {fmi_version!r}")


# ---------------------------------------------------------------------- generic builder
def build_python_fmu(script: Path, name: str, out_dir: Path, helper_packages: Mapping[str, Path],
                     digest: Optional[str] = None, options: Optional[Mapping[str, bool]] = None,
                     wrapper_binary: Optional[Path] = None, fmi_version: int = 2) -> Path:
    """Build an FMU from an :class:`~fmus._runtime.AdapterSlave` script with bundled helpers.

    The script and every helper package are renamed to
    ``<prefix>``, ``<prefix>_<package>`` (``<prefix>`` unique to ``name`` and
    ``digest``) and their imports rewritten, as are the modules of :data:`RUNTIME_MODULES`.

    The build runs in a fresh interpreter, for two reasons: pythonfmu copies
    its wrapper binary and sources from the ``pythonfmu`` package that is
    imported, which in a process that has loaded a pythonfmu FMU can be the
    copy in that FMU's resources (no binaries, maybe deleted); and importing
    the slave script must not leave modules behind in the caller.

    Parameters
    ----------
    script : Path
        Slave script defining exactly one most-derived ``AdapterSlave`` subclass named ``name``.
    name : str
        FMU model name (= class name = model identifier).
    out_dir : Path
        Destination folder; the FMU is ``<out_dir>/<name>.fmu``.
    helper_packages : mapping
        Import name -> package folder, bundled under unique names.
    digest : str, optional
        Source hash; default: hash of the script, the runtime and the helpers.
    options : mapping, optional
        pythonfmu CoSimulation flags (``canGetAndSetFMUstate`` ...).
    wrapper_binary : Path, optional
        An already compiled :mod:`fmus.wrapper` binary (default: compile it with the
        system C compiler; a missing compiler is a :class:`BuildError`).
    fmi_version : int
        2 (default) or 3.

    Returns
    -------
    Path
    """
    request = {
        # absolute: the build process runs in the package folder, a relative out_dir means the caller's
        "script": str(script), "name": name, "out_dir": str(Path(out_dir).absolute()),
        "helper_packages": {pkg: str(path) for pkg, path in helper_packages.items()},
        "digest": digest, "options": dict(options or {}),
        "wrapper_binary": None if wrapper_binary is None else str(wrapper_binary),
        "fmi_version": fmi_version,
    }
    code = ("import json, sys; sys.path.insert(0, sys.argv[1]); "
            "from fmus.build import _build_request; print(_build_request(json.loads(sys.argv[2])))")
    result = subprocess.run([sys.executable, "-c", code, str(FMUS_DIR.parent), json.dumps(request)],
                            capture_output=True, text=True, cwd=FMUS_DIR.parent)
    if result.returncode != 0:
        raise BuildError(f"building {name} failed:\n{result.stderr.strip()[-4000:]}")
    return Path(result.stdout.strip().splitlines()[-1])


def _build_request(request: Mapping[str, Any]) -> str:
    """Entry point of the build subprocess: build, return the FMU path."""
    path = _build_python_fmu_here(
        Path(request["script"]), request["name"], Path(request["out_dir"]),
        {pkg: Path(p) for pkg, p in request["helper_packages"].items()}, request["digest"],
        request["options"], None if request["wrapper_binary"] is None else Path(request["wrapper_binary"]),
        request.get("fmi_version", 2))
    return str(path)


def _build_python_fmu_here(script: Path, name: str, out_dir: Path, helper_packages: Mapping[str, Path],
                           digest: Optional[str] = None, options: Optional[Mapping[str, bool]] = None,
                           wrapper_binary: Optional[Path] = None, fmi_version: int = 2) -> Path:
    """:func:`build_python_fmu` in this process (see there)."""
    script = Path(script).resolve()
    helpers = {pkg: Path(path).resolve() for pkg, path in helper_packages.items()}
    if digest is None:
        digest = _hash_inputs(script, helpers, fmi_version)
    prefix = module_prefix(name, digest)
    info = {
        "fmu": name,
        "version": project_version(),
        "source_hash": digest,
        "components_hash": hash_sources(package_files(helpers["components"])) if "components" in helpers else "",
        "module_prefix": prefix,
        "pythonfmu_version": _pythonfmu_version(),
    }
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="elevcosim_build_") as tmp:
        stage = Path(tmp) / "stage"
        renames = _stage_sources(stage, script, prefix, helpers)
        (stage / BUILD_INFO_FILE).write_text(json.dumps(info, indent=2, sort_keys=True), encoding="utf-8")
        raw_fmu = Path(tmp) / f"{name}.fmu"
        binary = Path(wrapper_binary) if wrapper_binary is not None else \
            wrapper.compile_wrapper(Path(tmp) / "wrapper.so", fmi_version)
        with _isolated_import(stage, prefix):
            _run_pythonfmu(stage / f"{prefix}.py", raw_fmu, stage, dict(options or {}))
            model_class = _model_class(prefix, name)
            specs = list(model_class.variable_specs())
            dependencies = dict(model_class.output_dependencies())
        record_args = (name, prefix, name, REQUIRED_PACKAGES if "components" in helpers else (),
                       sorted({prefix, *renames.values()}))
        final = out_dir / f"{name}.fmu"
        _postprocess(raw_fmu, final, specs, dependencies, info, record_args, binary, fmi_version)
    log.info("built %s (%s) with modules %s", final, digest[:12], sorted(renames.values()))
    return final


#: modules of ``fmus`` bundled into every FMU (renamed ``<prefix><name>``): the slave runtime
RUNTIME_MODULES = ("_runtime", "_source")


def _hash_inputs(script: Path, helpers: Mapping[str, Path], fmi_version: int = 2) -> str:
    files = [("script.py", script.read_bytes())]
    files += [(f"{name[1:]}.py", (FMUS_DIR / f"{name}.py").read_bytes()) for name in RUNTIME_MODULES]
    files += [("modeldescription.py", (FMUS_DIR / "modeldescription.py").read_bytes()),
             ("bridge.py", wrapper.BRIDGE_SOURCE.read_bytes()), ("wrapper.c", wrapper.C_SOURCE.read_bytes()),
              ("ec_text.h", wrapper.TEXT_HEADER.read_bytes())]
    if fmi_version != 2:
        files.append(("wrapper3.c", wrapper.C_SOURCE_FMI3.read_bytes()))
        files.append(("ec_fmi3_refusals.h", wrapper.FMI3_REFUSALS_HEADER.read_bytes()))
    for pkg, path in sorted(helpers.items()):
        files += [(f"{pkg}/{n}", c) for n, c in package_files(path)]
    return hash_sources(files, extra=f"{project_version()}|pythonfmu {_pythonfmu_version()}")


def _stage_sources(stage: Path, script: Path, prefix: str, helpers: Mapping[str, Path]) -> dict[str, str]:
    """Copy script, runtime and helpers into ``stage`` under unique names; return the renames."""
    renames = {f"fmus.{name}": f"{prefix}{name}" for name in RUNTIME_MODULES}
    renames.update({pkg: f"{prefix}_{pkg}" for pkg in helpers})
    stage.mkdir(parents=True)
    _write_rewritten(script, stage / f"{prefix}.py", renames)
    for name in RUNTIME_MODULES:
        _write_rewritten(FMUS_DIR / f"{name}.py", stage / f"{prefix}{name}.py", renames)
    for pkg, path in helpers.items():
        for rel, _ in package_files(path):
            _write_rewritten(path / rel, stage / renames[pkg] / rel, renames)
    return renames


_IMPORT_RE = re.compile(r"^(?P<head>[ \t]*(?:from|import)[ \t]+)(?P<module>[A-Za-z_][\w.]*)(?P<tail>.*)$", re.M)


def rewrite_imports(source: str, renames: Mapping[str, str]) -> str:
    """Rewrite ``from X[.y] import ...`` / ``import X.y as z`` for every ``X`` in ``renames``.

    Raises
    ------
    BuildError
        For ``import X`` / ``import X.y`` without ``as`` (the bound name would change).
    """
    def replace(match: re.Match) -> str:
        module, head, tail = match["module"], match["head"], match["tail"]
        for old, new in renames.items():
            if module == old or module.startswith(old + "."):
                if head.strip().startswith("import") and " as " not in tail:
                    raise BuildError(f"cannot bundle 'import {module}' without 'as': use 'from {module} import ...'")
                return f"{head}{new}{module[len(old):]}{tail}"
        return match.group(0)

    return _IMPORT_RE.sub(replace, source)


def _write_rewritten(src: Path, dest: Path, renames: Mapping[str, str]) -> None:
    dest.parent.mkdir(parents=True, exist_ok=True)
    dest.write_text(rewrite_imports(src.read_text(encoding="utf-8"), renames), encoding="utf-8")


@contextmanager
def _isolated_import(stage: Path, prefix: str) -> Iterator[None]:
    """Let pythonfmu import the staged modules, then forget them.

    pythonfmu imports the script by module name and leaves it (and its path)
    behind; a later FMU instance in this process must import the copies in
    its own resources instead.
    """
    saved_path = list(sys.path)
    try:
        yield
    finally:
        sys.path[:] = [p for p in saved_path if p != str(stage)]
        for module in [m for m in sys.modules if m == prefix or m.startswith(prefix + "_")]:
            del sys.modules[module]


def _run_pythonfmu(script: Path, dest: Path, stage: Path, options: dict[str, bool]) -> None:
    from pythonfmu.builder import FmuBuilder

    # pythonfmu's own binaries are dropped afterwards (fmus.wrapper replaces them)
    project_files = [p for p in stage.iterdir() if p != script]
    try:
        FmuBuilder.build_FMU(script, dest=dest, project_files=project_files, **options)
    except Exception as exc:
        raise BuildError(f"pythonfmu failed to build {script.name}: {exc}") from exc


def _model_class(prefix: str, name: str) -> Any:
    module = sys.modules.get(prefix)
    model_class = getattr(module, name, None)
    if model_class is None:
        raise BuildError(f"the slave script defines no class {name!r}")
    return model_class


_GENERATION_DATE = re.compile(rb'\s+generationDateAndTime="[^"]*"')


def _postprocess(raw_fmu: Path, final: Path, specs: Sequence[Any], dependencies: Mapping[str, Sequence[str]],
                 info: Mapping[str, Any], record_args: Sequence[Any], binary: Path, fmi_version: int = 2) -> None:
    """Write ``final``: ``raw_fmu`` with the completed modelDescription and our wrapper.

    pythonfmu's binaries (all platforms: ours is linux64 only) are dropped; the
    generation date is removed (optional in FMI 2.0) so the archive is reproducible.
    For FMI 3.0 the modelDescription is converted (:func:`fmus.modeldescription.fmi3_model_description`)
    and the wrapper's record names the value reference of ``time``.
    ``record_args`` are :func:`fmus.wrapper.python_record`'s positional arguments.
    """
    members = wrapper.read_members(raw_fmu)
    xml = _GENERATION_DATE.sub(b"", complete_model_description(members["modelDescription.xml"], specs, info,
                                                               dependencies), count=1)
    time_vr = None
    if fmi_version == 3:
        xml, time_vr = fmi3_model_description(xml)
    members["modelDescription.xml"] = xml
    record = wrapper.python_record(*record_args, fmi3_time_vr=time_vr)
    members = {item: data for item, data in members.items() if not item.startswith("binaries/")}
    members.update(wrapper.wrapper_files(record, binary, members["modelDescription.xml"]))
    wrapper.write_zip(final, members)


# ---------------------------------------------------------------------- interface documentation
_DOC_HEADER = """\
# FMU interface

<!-- Generated by `python -m fmus.build --write-doc` from the built FMUs'
modelDescription.xml; tests/test_fmu_build.py checks it is up to date. Do not edit. -->

Three FMI 2.0 co-simulation FMUs, built with pythonfmu by
`elevator-cosim build-fmus [--out DIR]` (or `fmus.build.build_all()`), default
folder `build/fmus/` in a checkout. Each bundles the `components` package it
runs in its `resources` under a module name unique to the FMU and its sources,
so the host Python needs only numpy and scipy. A scenario refers to
them as `fmu = "builtin:AeroLoad"` etc.; they are rebuilt when missing or when
the hash of the `fmus/` + `components/` sources differs from the one recorded
in the FMU (`resources/elevcosim_build.json`, `VendorAnnotations`).

## Timing contract

- Outputs at a communication point are the state at the end of the step just
  taken; after `exitInitializationMode` they are the values at the start time.
- Inputs set before `doStep(t, h)` are the values at the END of that step,
  `t + h` (Newmark needs the loads at `t + h`). A Gauss-Seidel master that
  steps the sources first (`AeroLoad`, set `RailExcitation.z`, `RailExcitation`,
  set the `ElevatorDynamics` inputs, `ElevatorDynamics`) reproduces the
  monolithic run (`components.monolithic.run_monolithic`) exactly. A Jacobi
  master (e.g. libcosim's fixed-step algorithm) feeds the values at `t`: a
  one-step delay of the sources.
- `ElevatorDynamics` computes the consistent initial acceleration from the
  inputs set before `exitInitializationMode`. In Initialization Mode the
  outputs can already be read (computed from the current parameters and
  inputs), so masters can propagate initial values along connections.
- Time is derived from the communication point: `n = round((t - t_start)/h)`
  with `h` the step of the first `doStep`, output time `t_start + (n + 1) h`;
  it is never accumulated (steps of `t_{n+1} - t_n` within 1e-9 relative
  count as `h`).
- `ElevatorDynamics`: Newmark step `dt = h / substeps`, fixed at the first
  `doStep`; another `h` later, or a `doStep` at a point other than the FMU's
  current time, is refused (`canHandleVariableCommunicationStepSize=false`).
  With `substeps > 1` the inputs are interpolated linearly between the
  previous and the new communication point. `AeroLoad` and `RailExcitation`
  accept variable steps.
- `ModelStructure`: outputs change only in `doStep`, so `AeroLoad` and
  `ElevatorDynamics` outputs declare no dependencies (no direct feedthrough);
  `RailExcitation` outputs declare a dependency on `z` (exact in position
  mode, a safe superset otherwise) so that masters step the position source
  first. All outputs are `InitialUnknowns` depending on all knowns.

## Behaviour

- The FMI 2.0 state machine is checked by the wrapper as the Reference FMUs
  do: each function only in the states FMI 2.0 allows (`fmi2DoStep` only
  after `exitInitializationMode` and before `fmi2Terminate`, no `fmi2Get*`
  before Initialization Mode, ...); otherwise fmi2Error with one message
  naming the function and the state ("illegal call sequence"). A refused call
  or argument (NULL pointers, `h <= 0`, NaN or infinite `t`/`h`) changes
  nothing; an error of the model puts the instance in the Error state, where
  only `fmi2Get*`, the FMU-state functions, `fmi2Reset` and
  `fmi2FreeInstance` are allowed. Every fmi2Error comes with a message, and a
  call that logs an error never returns fmi2OK.
- Full FMU state get/set/serialize (`canGetAndSetFMUstate`,
  `canSerializeFMUstate`): the Newmark state arrays, step counters, inputs of
  the previous step and all variables. The serialized form is a versioned,
  typed format of our own (header `ECFMUST`, format version, model
  identifier, GUID, the FMI state, a CRC-32, then tagged numbers, strings and
  little-endian float64/int64 arrays): decoding never runs code; random,
  truncated, corrupted or another FMU's bytes give fmi2Error with a message.
  Restoring a state also restores the FMI state it was taken in.
- `fmi2Reset` gives a fresh instance; several instances in one process are
  independent.
- An error inside the model (invalid parameter, bad call sequence, failing
  table lookup, any Python exception) makes that call return fmi2Error and
  logs one fmi2Error message with the Python message; the instance then
  refuses to step (fmi2Error) until `fmi2Reset` or restoring a saved state.
  An invalid parameter is reported by `exitInitializationMode`; a wrong value
  reference or type by that `fmi2Get*`/`fmi2Set*`. fmi2Fatal only if the
  instance is unusable (`fmi2Reset` could not create a new model object).
  Warnings and errors always reach the host's logger; status-OK messages only
  with debug logging on. Python `logging` records of the FMU's modules reach
  it too, during the call that made them.
- Parameters are `fixed`: setting one after initialization is fmi2Error
  (the value is kept). `AeroLoad`'s coefficients, `rho`, `area` and
  `ref_length` are `tunable`.
- No hangs: every parameter that scales the work declares its bound in the
  modelDescription, checked at `exitInitializationMode` (fmi2Error naming
  it): `substeps` <= 1000, `sg_window` <= 1001, `sample_interval` and
  `sample_spacing` >= 1e-6; table files are read only up to 64 MiB.
- No Python exception ever leaves a call, `SystemExit`, `KeyboardInterrupt`
  and `GeneratorExit` included: each is fmi2Error with its message (in a
  Python host a Ctrl-C is passed on to the host when the call returns).
- Instantiation logs a warning if the host process has imported a different
  `components` (version or source hash) than the bundled one.
- File parameters (`profile_file`, `coefficient_file`) are absolute paths or
  relative to the host's working directory: headed CSV (comma-separated, a
  header line of column names, one decimal number per field; CRLF, a UTF-8 BOM,
  blank lines, spaces and quotes around fields are accepted; the format is in
  `components/tables.py`), at most 64 MiB. A malformed file is refused naming
  the file and the line, the same in the Python and the native FMUs.
- The binary (`binaries/linux64/<name>.so`) is our own C wrapper
  (`fmus/wrapper/`), not pythonfmu's: it loads in C hosts (it does not link
  libpython: it uses the host's Python, or starts the one recorded in
  `resources/elevcosim_python.json`), takes the GIL around every call (hosts
  may step instances from several threads; a host thread Python does not
  know gets one Python thread state on its first call, kept until it exits,
  so a worker thread's doStep costs what the main thread's does), never
  finalizes Python, and decodes the resource URI per RFC 3986 (spaces, `#`,
  `%`, non-ASCII; the host `localhost` in any case; `%00` refused). The
  host's logger is called with the GIL released and no lock of ours held
  (messages are queued during the call), each message at most 1000 bytes
  with its terminator, cut on a UTF-8 boundary. A non-UTF-8 instance name or
  GUID is refused with a message saying so.
  A missing libpython, numpy or scipy makes `fmi2Instantiate` return NULL
  after one fmi2Error message naming what is missing and how to fix it.
  Environment overrides for C hosts: `ELEVCOSIM_LIBPYTHON`,
  `ELEVCOSIM_PYTHONHOME`, `ELEVCOSIM_SITE_PACKAGES` (see the README).

## FMI 3.0 builds

`elevator-cosim build-fmus --fmi-version 3` (`fmus.build.build_all(fmi_version=3)`;
scenarios: `fmu = "builtin:AeroLoad_fmi3"`, built into `build/fmus/fmi3/`) writes
the same three FMUs as FMI 3.0 co-simulation FMUs. The tables below (FMI 2.0 types)
hold for them with `Real` = `Float64`, `Integer` = `Int32`; in addition:

- `time` (causality `independent`, unit `s`, the next free value reference): the
  start time after `fmi3EnterInitializationMode`, `t + h` after `fmi3DoStep(t, h)`;
  readable with `fmi3GetFloat64`, never settable; kept in FMU states.
- `instantiationToken` is the FMU's GUID; `ModelStructure` has the same `Output`
  dependencies and `InitialUnknown`s; the build record is an `Annotation`.
- `fmi3EnterInitializationMode` does what `fmi2SetupExperiment` +
  `fmi2EnterInitializationMode` do; the state machine, FMU-state format, argument
  checks and logging rules are those above (messages name the FMI 3.0 functions).
  `hasEventMode=false`: after `fmi3ExitInitializationMode` the instance is in Step
  Mode; `fmi3EnterStepMode`/`fmi3EnterEventMode` are refused (fmi3Error with a
  message). `fmi3DoStep` sets `eventHandlingNeeded`, `earlyReturn` false,
  `terminateSimulation` true only after a discarded step, `lastSuccessfulTime` `t + h`
  (the communication point after a failed step). Variables are scalars: `nValues`
  must equal `nValueReferences`. The other types (Float32, Int8 ... UInt64, Binary,
  Clock), Configuration Mode, derivatives and the Model Exchange / Scheduled
  Execution functions return fmi3Error with a message.
- The binary is `binaries/x86_64-linux/<name>.so`, compiled from
  `fmus/wrapper/elevcosim_fmi3.c`, which includes the FMI 2.0 wrapper as its core and
  exports only `fmi3*` symbols.

## Native builds

`elevator-cosim build-fmus --native [--fmi-version 3]` (`fmus.native_build`; scenarios:
`fmu = "builtin:AeroLoad_native"`, `builtin:AeroLoad_native_fmi3`) writes `<Name>_native.fmu`:
the same FMUs in C99 (`fmus/native/`), with this interface and these rules (the tables below
hold for them: the modelDescription is written from the same declarations), model identifier
and GUID of their own, `needsExecutionTool="false"`, no Python resources. One archive carries
`binaries/` for `x86_64-linux`/`linux64`, `aarch64-linux`, `x86_64-windows`/`win64`,
`x86_64-darwin` + `aarch64-darwin` (FMI 2.0: one universal `darwin64`), and the C sources
(`sources/`, FMI 3.0 with `buildDescription.xml`). The state machine, argument checks, FMU-state
format (header `ECFMUST`, CRC-32; a native state is not a Python FMU's state: the model
identifiers differ), message texts and bounds are those above; there is no Python, so
"Python exception" reads "model error" and nothing is imported at instantiation.
"""


def interface_markdown(fmu_paths: Optional[Mapping[str, Path]] = None) -> str:
    """The interface documentation (docs/fmu-interface.md) generated from the modelDescriptions.

    Parameters
    ----------
    fmu_paths : mapping, optional
        FMU name -> path; default :func:`builtin_fmu_path` for every built-in FMU.

    Returns
    -------
    str
        Markdown with one table per FMU.
    """
    from fmpy import read_model_description

    paths = dict(fmu_paths) if fmu_paths else {n: builtin_fmu_path(n) for n in BUILTIN_FMUS}
    parts = [_DOC_HEADER]
    for name in BUILTIN_FMUS:
        md = read_model_description(str(paths[name]))
        flags = md.coSimulation
        parts.append(f"\n## {name}\n\n{md.description}\n\n"
                     f"canHandleVariableCommunicationStepSize={str(flags.canHandleVariableCommunicationStepSize).lower()}, "
                     f"canGetAndSetFMUstate={str(flags.canGetAndSetFMUstate).lower()}, "
                     f"canSerializeFMUstate={str(flags.canSerializeFMUstate).lower()}\n\n"
                     "| name | causality | type | unit | default | description |\n"
                     "|---|---|---|---|---|---|\n")
        for v in md.modelVariables:
            start = "" if v.start is None else (f'"{v.start}"' if v.type == "String" else str(v.start))
            description = (v.description or "").replace("|", "\\|")
            parts.append(f"| `{v.name}` | {v.causality} | {v.type} | {v.unit or ''} | {start} | {description} |\n")
    return "".join(parts)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """``python -m fmus.build [--out DIR] [--fmi-version {2,3}] [--write-doc]``."""
    parser = argparse.ArgumentParser(description="Build the elevator-cosim FMUs.")
    parser.add_argument("--out", type=Path, default=None, help="output folder (default: build/fmus)")
    parser.add_argument("--fmi-version", type=int, choices=wrapper.FMI_VERSIONS, default=2,
                        help="FMI 2.0 (default) or 3.0 FMUs")
    parser.add_argument("--write-doc", action="store_true", help=f"regenerate {DOC_PATH} (FMI 2.0 FMUs)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    if args.write_doc and args.fmi_version != 2:
        parser.error("--write-doc documents the FMI 2.0 FMUs")
    paths = build_all(args.out, fmi_version=args.fmi_version)
    for name, path in paths.items():
        log.info("%s: %s", name, path)
    if args.write_doc:
        DOC_PATH.write_text(interface_markdown(paths), encoding="utf-8")
        log.info("wrote %s", DOC_PATH)
    return 0


if __name__ == "__main__":
    sys.exit(main())
