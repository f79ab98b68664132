"""Compiling C sources of ``fmus/native`` into a shared library for ctypes tests.

The physics ports are tested function by function against ``components/`` through
ctypes, before (and beside) the FMUs that wrap them.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Optional, Sequence

import pytest

NATIVE = Path(__file__).resolve().parents[1] / "fmus" / "native"
#: the flags every native build uses (no contraction: the numbers must not depend on the target)
CFLAGS = ("-std=c99", "-O2", "-fPIC", "-shared", "-ffp-contract=off", "-fno-fast-math", "-Wall", "-Wextra")
_CACHE = Path(tempfile.gettempdir()) / "elevcosim_native_tests"


def wine() -> Optional[str]:
    """wine64 (Debian puts it in /usr/lib/wine, not on PATH), or a wine on PATH; ``None`` without one."""
    for candidate in (shutil.which("wine64"), "/usr/lib/wine/wine64", shutil.which("wine")):
        if candidate and os.access(candidate, os.X_OK):
            return candidate
    return None


def native_library(sources: Sequence[str], extra_flags: Sequence[str] = ()) -> ctypes.CDLL:
    """Compile ``fmus/native/<sources>`` into one shared library and load it.

    Parameters
    ----------
    sources : sequence of str
        File names in ``fmus/native`` (``"ec_random.c"`` ...).
    extra_flags : sequence of str
        More compiler flags (``-D...``).

    Returns
    -------
    ctypes.CDLL
        The loaded library (cached by the sources' content: a changed file recompiles).
    """
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.skip("gcc is needed to compile the native sources")
    paths = [NATIVE / name for name in sources]
    digest = hashlib.sha256()
    for path in sorted(NATIVE.glob("*.[ch]")):
        digest.update(path.name.encode() + b"\0" + path.read_bytes())
    digest.update(repr((tuple(sources), tuple(extra_flags))).encode())
    target = _CACHE / f"lib_{digest.hexdigest()[:16]}.so"
    if not target.is_file():
        _CACHE.mkdir(parents=True, exist_ok=True)
        partial = target.with_suffix(".tmp")
        command = [gcc, *CFLAGS, *extra_flags, "-I", str(NATIVE), *map(str, paths), "-o", str(partial), "-lm"]
        result = subprocess.run(command, capture_output=True, text=True)
        if result.returncode != 0:
            raise RuntimeError(f"compiling {', '.join(sources)} failed:\n{result.stderr[-4000:]}")
        partial.replace(target)
    return ctypes.CDLL(str(target))
