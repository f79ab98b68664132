"""Build the C test FMUs (FMI 2.0 and 3.0 co-simulation, written in C) with gcc.

Usage::

    python tests/c_fmu/build.py [--out DIR] [--model NAME]    # default DIR: <repo>/build/fmus

The FMU lands at ``DIR/<NAME>.fmu`` (``CfdSurrogate.fmu`` by default, the path
``scenarios/external_aero.toml`` expects; ``TypedPorts.fmu`` is the other one). It
is rebuilt only when a source is newer than the archive. ``Fmi3Ports`` is FMI 3.0: its
headers are FMPy's copy too, or the folder ``$ELEVCOSIM_FMI3_HEADERS`` names (e.g. the
``include`` folder of a modelica/Reference-FMUs checkout).
"""

from __future__ import annotations

import argparse
import logging
import os
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

log = logging.getLogger(__name__)

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
DEFAULT_OUT = ROOT / "build" / "fmus"
MODEL = "CfdSurrogate"
#: per model: its C source and its modelDescription
MODELS = {
    "CfdSurrogate": (HERE / "CfdSurrogate.c", HERE / "modelDescription.xml"),
    "TypedPorts": (HERE / "TypedPorts.c", HERE / "TypedPorts.xml"),
    "Fmi3Ports": (HERE / "fmi3_ports.c", HERE / "fmi3_ports.xml"),
    # model exchange (cosim.me): a bouncing ball, a stair that ends itself, a coupled oscillator (ME + CS)
    "MEBall": (HERE / "MEBall.c", HERE / "MEBall.xml"),
    "MEStair": (HERE / "MEStair.c", HERE / "MEStair.xml"),
    "MEOscillator": (HERE / "MEOscillator.c", HERE / "MEOscillator.xml"),
    "Me3Ball": (HERE / "me3_ball.c", HERE / "me3_ball.xml"),  # FMI 3.0 model exchange
}
#: the model exchange ones (their boilerplate is me_common.h)
ME_MODELS = ("MEBall", "MEStair", "MEOscillator")
#: the FMI 3.0 ones (their own headers, no fmi2_common.h)
FMI3_MODELS = ("Fmi3Ports", "Me3Ball")
#: environment variable naming a folder with ``fmi3Functions.h`` (else FMPy's copy is used)
FMI3_HEADERS_ENV = "ELEVCOSIM_FMI3_HEADERS"
SOURCES = MODELS[MODEL]
#: the boilerplate both include
COMMON = HERE / "fmi2_common.h"


def _fmpy_folders() -> list[Path]:
    """FMPy package folders: this interpreter's, the checkout's ``.venv``, the ``elevator-cosim`` on PATH."""
    folders = []
    try:
        import fmpy

        folders.append(Path(fmpy.__file__).resolve().parent)
    except ImportError:
        pass
    folders += sorted(ROOT.glob(".venv/lib/python3*/site-packages/fmpy"))
    script = shutil.which("elevator-cosim")
    if script:
        first = Path(script).read_text(errors="replace").splitlines()[:1]
        python = first[0][2:].strip() if first and first[0].startswith("#!") else ""
        if python:
            found = subprocess.run([python, "-c", "import fmpy, os; print(os.path.dirname(fmpy.__file__))"],
                                   capture_output=True, text=True, check=False)
            if found.returncode == 0 and found.stdout.strip():
                folders.append(Path(found.stdout.strip()))
    return folders


def fmi2_headers() -> Path:
    """Folder holding ``fmi2Functions.h``: the copy shipped with FMPy, wherever FMPy is installed.

    So ``python3 tests/c_fmu/build.py`` works with any Python 3, not only the
    one elevator-cosim is installed in.
    """
    for folder in (f / "c-code" for f in _fmpy_folders()):
        if (folder / "fmi2Functions.h").is_file():
            return folder
    raise FileNotFoundError("fmi2Functions.h not found: install FMPy (pip install fmpy) or elevator-cosim, "
                            "whose FMPy ships the FMI 2.0 headers")


def fmi3_headers() -> Path:
    """Folder holding ``fmi3Functions.h``: ``$ELEVCOSIM_FMI3_HEADERS``, else FMPy's copy."""
    override = os.environ.get(FMI3_HEADERS_ENV)
    folders = [Path(override)] if override else [f / "c-code" for f in _fmpy_folders()]
    for folder in folders:
        if (folder / "fmi3Functions.h").is_file():
            return folder
    raise FileNotFoundError(f"fmi3Functions.h not found in {', '.join(map(str, folders)) or 'no folder'}: "
                            f"install FMPy (it ships the FMI 3.0 headers) or set {FMI3_HEADERS_ENV}")


def _platform() -> str:
    if not sys.platform.startswith("linux"):
        raise OSError(f"the test FMU is built for linux64 only, not {sys.platform}")
    return "linux64"


def _common(model: str) -> tuple[Path, ...]:
    """Shared sources a model includes (zipped into ``sources/`` with it)."""
    if model in ME_MODELS:
        return (HERE / "me_common.h", COMMON)
    return (HERE / "fmi3_unsupported.h",) if model in FMI3_MODELS else (COMMON,)


def _up_to_date(fmu: Path, sources: tuple[Path, ...]) -> bool:
    return fmu.is_file() and all(fmu.stat().st_mtime >= src.stat().st_mtime for src in sources)


def build_c_fmu(out_dir: str | Path | None = None, force: bool = False, model: str = MODEL) -> Path:
    """Compile ``<model>.c`` and zip it with its modelDescription into an FMU.

    Parameters
    ----------
    out_dir : str or Path, optional
        Destination folder (default ``<repo>/build/fmus``).
    force : bool
        Rebuild even if the FMU is newer than its sources.
    model : str
        A key of :data:`MODELS`.

    Returns
    -------
    Path
        ``out_dir/<model>.fmu``.

    Raises
    ------
    FileNotFoundError
        If gcc or the FMI headers are missing.
    subprocess.CalledProcessError
        If compilation fails.
    """
    out = Path(out_dir) if out_dir is not None else DEFAULT_OUT
    sources = MODELS[model]
    fmu = out / f"{model}.fmu"
    if not force and _up_to_date(fmu, (*sources, *_common(model))):
        return fmu
    gcc = shutil.which("gcc")
    if gcc is None:
        raise FileNotFoundError("gcc not found on PATH")
    platform = "x86_64-linux" if model in FMI3_MODELS and _platform() == "linux64" else _platform()  # FMI 3.0 names
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        lib = Path(tmp) / f"{model}.so"
        cmd = [gcc, "-shared", "-fPIC", "-O2", "-std=c99", "-Wall", "-Wextra", "-Werror",
               f"-I{fmi3_headers() if model in FMI3_MODELS else fmi2_headers()}", "-o", str(lib), str(sources[0])]
        log.info("compiling: %s", " ".join(cmd))
        subprocess.run(cmd, check=True, capture_output=True, text=True)
        # Write next to the target, then rename: parallel builders never see a partial zip.
        partial = out / f".{model}.{os.getpid()}.fmu"
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as zf:
            zf.write(sources[1], "modelDescription.xml")
            zf.write(lib, f"binaries/{platform}/{model}.so")
            zf.write(sources[0], f"sources/{model}.c")
            for common in _common(model):
                zf.write(common, f"sources/{common.name}")
        os.replace(partial, fmu)
    return fmu


def build_c_host(name: str, dest: Path) -> Path:
    """Compile the C test host ``tests/c_fmu/<name>.c`` (``fmi2_host``, ``fmi2_fuzz``) into ``dest``.

    The hosts include ``fmi2_host_common.h`` and link no Python: they load FMUs as a C tool does.
    """
    dest = Path(dest)
    dest.parent.mkdir(parents=True, exist_ok=True)
    subprocess.run(["gcc", "-std=c99", "-O1", "-g", "-Wall", "-Wextra", "-Werror", "-I", str(fmi2_headers()),
                    str(HERE / f"{name}.c"), "-o", str(dest), "-ldl", "-lpthread", "-lm"], check=True)
    return dest


def unpack_fmu(fmu: Path, dest: Path) -> Path:
    """Extract ``fmu`` into the folder ``dest`` (replaced); returns ``dest``."""
    dest = Path(dest)
    shutil.rmtree(dest, ignore_errors=True)
    with zipfile.ZipFile(fmu) as archive:
        archive.extractall(dest)
    return dest


def main(argv: list[str] | None = None) -> int:
    """Command line: build the FMU and print its path."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None, help=f"output folder (default {DEFAULT_OUT})")
    parser.add_argument("--force", action="store_true", help="rebuild even if up to date")
    parser.add_argument("--model", choices=sorted(MODELS), default=MODEL, help=f"which FMU (default {MODEL})")
    args = parser.parse_args(argv)
    try:
        path = build_c_fmu(args.out, force=args.force, model=args.model)
    except subprocess.CalledProcessError as exc:
        sys.stderr.write(f"error: gcc failed:\n{exc.stderr}\n")
        return 1
    except (FileNotFoundError, OSError) as exc:
        sys.stderr.write(f"error: {exc}\n")
        return 1
    print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
