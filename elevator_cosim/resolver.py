"""Where the elevator application finds its FMUs and scenarios.

``builtin:Name`` names one of this project's FMUs (``AeroLoad``,
``RailExcitation``, ``ElevatorDynamics``), as FMI 2.0; ``builtin:Name_fmi3`` the
FMI 3.0 build of the same FMU; ``builtin:Name_native`` (``builtin:Name_native_fmi3``)
its native C build (:mod:`fmus.native_build`, every platform in one FMU, no Python
needed); :func:`builtin_fmu` builds it on
first use (or when its sources changed) into :func:`fmus.build.default_build_dir`
and says so through :data:`notify`. The generic master reaches this through the
``cosim.fmu_schemes`` entry point (``builtin = "elevator_cosim.resolver:builtin_fmu"``);
:func:`fmu_resolver` is the same as an explicit ``FmuResolver``.
"""

from __future__ import annotations

import logging
import re
import time
from pathlib import Path
from typing import Callable


log = logging.getLogger(__name__)

BUILTIN = "builtin"
#: ``builtin:AeroLoad_native``: the native C build of ``AeroLoad``
NATIVE_SUFFIX = "_native"
#: called with one line before a built-in FMU is built (the CLI prints it to stderr)
notify: Callable[[str], None] = log.info

_PACKAGE = Path(__file__).resolve().parent


#: ``builtin:`` FMI versions: ``builtin:AeroLoad`` is FMI 2.0, ``builtin:AeroLoad_fmi3`` FMI 3.0
FMI_VERSIONS = (2, 3)


def build_dir(fmi_version: int = 2) -> Path:
    """The folder ``builtin:`` FMUs of FMI ``fmi_version`` are built into and read from
    (the FMI 3.0 ones in the subfolder ``fmi3`` of the FMI 2.0 folder)."""
    from fmus.build import default_build_dir

    return Path(default_build_dir(fmi_version))


def parse_builtin(spec: str) -> tuple[str, int]:
    """``"AeroLoad_fmi3"`` -> ``("AeroLoad", 3)``; ``"AeroLoad"`` (or ``"AeroLoad_fmi2"``) -> ``("AeroLoad", 2)``.

    The version is a name suffix, not an option: the master's scenario check takes
    only identifiers after ``builtin:``.
    """
    match = re.fullmatch(r"(.+)_fmi([0-9]+)", spec)
    if match is None or int(match.group(2)) not in FMI_VERSIONS:
        return spec, 2  # an unknown name (or suffix) is refused by builtin_fmu, naming the built-in ones
    return match.group(1), int(match.group(2))


def builtin_fmu(name: str) -> Path:
    """Path of the up-to-date built-in FMU ``name``, building it first if needed.

    ``name`` may end in ``_fmi3`` for the FMI 3.0 build of the same FMU (``_fmi2``:
    the default FMI 2.0 one); ``Name_native`` is the native C build of ``Name``.

    Raises
    ------
    ValueError
        For a name that is not a built-in FMU.
    """
    from fmus.build import BUILTIN_FMUS, builtin_fmu_path, is_stale

    name, version = parse_builtin(name)
    if name.endswith(NATIVE_SUFFIX) and name[:-len(NATIVE_SUFFIX)] in BUILTIN_FMUS:
        return _native_fmu(name[:-len(NATIVE_SUFFIX)], version)
    if name not in BUILTIN_FMUS:
        raise ValueError(f"no built-in FMU {name!r} (built-in: {', '.join(BUILTIN_FMUS)})")
    # FMI 2.0 calls keep their original form (tests replace these functions)
    folder = build_dir() if version == 2 else build_dir(version)
    target = folder / f"{name}.fmu"
    if not (is_stale(target) if version == 2 else is_stale(target, fmi_version=version)):
        return target
    label = "" if version == 2 else f" (FMI {version}.0)"
    notify(f"building the built-in FMU {name}{label} into {folder} (first use or sources changed; about 10 s)")
    t0 = time.perf_counter()
    path = Path(builtin_fmu_path(name, folder) if version == 2 else builtin_fmu_path(name, folder, version))
    log.info("built %s in %.1f s", path, time.perf_counter() - t0)
    return path


def _native_fmu(name: str, version: int) -> Path:
    """The up-to-date native build of ``name`` (built on first use, as the Python ones)."""
    from fmus.native_build import available_fmus, is_stale, model_identifier, native_fmu_path

    if name not in available_fmus():
        raise ValueError(f"no native build of {name} yet (native: {', '.join(available_fmus()) or 'none'})")
    folder = build_dir(version)
    if is_stale(folder / f"{model_identifier(name)}.fmu", name, version):
        label = "" if version == 2 else f" (FMI {version}.0)"
        notify(f"building the native FMU {model_identifier(name)}{label} into {folder} (first use or sources "
               f"changed; a few seconds, minutes the first time zig builds its C libraries)")
    return native_fmu_path(name, folder, version)


def native_builtin(fmu: str) -> str:
    """``builtin:AeroLoad[_fmi3]`` -> ``builtin:AeroLoad_native[_fmi3]``; any other FMU unchanged."""
    from cosim.scenario import fmu_scheme  # here, not at the top: the CLI imports this module for every command

    scheme = fmu_scheme(fmu)
    if scheme is None or scheme[0] != BUILTIN:
        return fmu
    name, version = parse_builtin(scheme[1])
    if name.endswith(NATIVE_SUFFIX):
        return fmu
    return f"{BUILTIN}:{name}{NATIVE_SUFFIX}" + ("" if version == 2 else f"_fmi{version}")


def fmu_resolver(fmu: str, scenario_dir: Path | None) -> Path:
    """``builtin:Name`` -> :func:`builtin_fmu`; anything else as :func:`cosim.scenario.default_fmu_resolver`."""
    from cosim.scenario import default_fmu_resolver, fmu_scheme

    scheme = fmu_scheme(fmu)
    if scheme is not None and scheme[0] == BUILTIN:
        return builtin_fmu(scheme[1])
    return default_fmu_resolver(fmu, scenario_dir)


def scenario_folders() -> tuple[Path, ...]:
    """The checkout's ``scenarios/`` folder, then the copy installed as package data."""
    return (_PACKAGE.parent / "scenarios", _PACKAGE / "scenarios")


def shipped_scenario(name: str) -> Path:
    """Path of a scenario shipped with the project, e.g. ``shipped_scenario("paper_fixed")``.

    Raises
    ------
    ValueError
        Naming the scenario and the shipped ones.
    """
    for folder in scenario_folders():
        path = folder / f"{name}.toml"
        if path.is_file():
            return path
    known = sorted({p.stem for folder in scenario_folders() if folder.is_dir() for p in folder.glob("*.toml")})
    raise ValueError(f"no shipped scenario called {name!r} (shipped: {', '.join(known) or 'none'})")
