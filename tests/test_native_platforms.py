"""The native FMUs' binaries for other platforms (issue 23): run where they can run here.

* Windows x86-64: the ``win64`` DLLs under wine (Debian ``wine64``), driven by the C host
  ``tests/c_fmu/native_chain.c`` cross-compiled with mingw-w64;
* Linux aarch64: the ``aarch64-linux`` binaries under ``qemu-aarch64`` (``qemu-user``, with the
  Debian cross libc in ``/usr/aarch64-linux-gnu``), the host cross-compiled with
  ``aarch64-linux-gnu-gcc``;

each the three FMUs chained over the first seconds of the paper ride, compared with the same host
on the Linux x86-64 binaries: aarch64 gives the same bits (no contraction anywhere:
``-ffp-contract=off``; glibc's libm on both; built with ``-ffp-contract=fast`` the aarch64 FMUs
differed by 6e-15 of a peak and this test failed), Windows differs in the last bits (its C runtime's
libm is not glibc's) and must stay within 1e-9 of each output's peak. macOS binaries are built and
packaged (``test_native_core.py``) but cannot run here. Every test skips, saying why, when a tool
is missing (``.ci/run`` installs them).
"""
from __future__ import annotations

import os
import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest

from fmus.native_build import NATIVE_DIR, zig_version
from native_lib import wine

pytestmark = pytest.mark.skipif(zig_version() is None, reason="the cross builds need zig (pip install "
                                "'ziglang==0.13.0', in the test extras): without it only linux64 is built")

ROOT = Path(__file__).resolve().parents[1]
HOST = ROOT / "tests" / "c_fmu" / "native_chain.c"
CHAIN = ("AeroLoad", "RailExcitation", "ElevatorDynamics")
STEPS = 1500
AARCH64_SYSROOT = Path("/usr/aarch64-linux-gnu")
#: what a Linux binary may load: glibc's libraries (libpthread only for errno: zig's 2.17 stubs put it there)
GLIBC_LIBRARIES = {"libc.so.6", "libm.so.6", "libpthread.so.0"}


@pytest.fixture(scope="module")
def chain_fmus(native_fmus, tmp_path_factory) -> dict[str, Path]:
    """The three native FMUs (FMI 2.0, every platform) unpacked."""
    base = tmp_path_factory.mktemp("chain")
    folders = {}
    for name in CHAIN:
        with zipfile.ZipFile(native_fmus[name]) as archive:
            archive.extractall(base / name)
        folders[name] = base / name
    return folders


def _guids(folders: dict[str, Path]) -> dict[str, str]:
    from fmpy import read_model_description

    return {name: read_model_description(str(folder / "modelDescription.xml")).guid for name, folder in folders.items()}


def _compile(compiler: str, out: Path, *extra: str) -> Path:
    from fmus.wrapper import fmi2_headers

    if shutil.which(compiler) is None:
        pytest.skip(f"{compiler} is not installed (Debian: see .ci/run)")
    subprocess.run([compiler, "-std=c99", "-O1", "-Wall", "-Wextra", "-Werror", "-I", str(fmi2_headers()), "-I",
                    str(NATIVE_DIR), str(HOST), "-o", str(out), *extra], check=True, capture_output=True, text=True)
    return out


def _run(command: list[str], folders: dict[str, Path], folder: str, extension: str, path=str,
         env: dict | None = None) -> np.ndarray:
    guids = _guids(folders)
    args = [str(STEPS)]
    for name in CHAIN:
        args += [path(folders[name] / "binaries" / folder / f"{name}_native{extension}"), guids[name]]
    result = subprocess.run([*command, *args], capture_output=True, text=True, timeout=600,
                            env={**os.environ, **(env or {})})
    lines = result.stdout.replace("\r", "").splitlines()
    assert result.returncode == 0 and lines and lines[-1] == "OK", result.stdout[-2000:] + result.stderr[-2000:]
    rows = [line.split()[1:] for line in lines if line[:1].isdigit()]
    assert len(rows) == STEPS + 1
    return np.array([[int(x, 16) for x in row] for row in rows], dtype=np.uint64).view(np.float64)


@pytest.fixture(scope="module")
def reference(chain_fmus, tmp_path_factory) -> np.ndarray:
    """The Linux x86-64 numbers: the host compiled here on the linux64 binaries."""
    host = _compile("gcc", tmp_path_factory.mktemp("host") / "native_chain", "-ldl")
    return _run([str(host)], chain_fmus, "linux64", ".so")


@pytest.mark.skipif(not AARCH64_SYSROOT.is_dir() or shutil.which("qemu-aarch64") is None,
                    reason="qemu-aarch64 (qemu-user) and the aarch64 libc (libc6-dev-arm64-cross) are needed")
def test_aarch64_binaries_under_qemu_give_the_x86_64_bits(chain_fmus, reference, tmp_path: Path) -> None:
    host = _compile("aarch64-linux-gnu-gcc", tmp_path / "native_chain_aarch64", "-ldl")
    got = _run(["qemu-aarch64", "-L", str(AARCH64_SYSROOT), str(host)], chain_fmus, "aarch64-linux", ".so")
    assert np.count_nonzero(reference) > reference.size // 2  # the ride moves
    assert got.tobytes() == reference.tobytes()  # bit for bit: no FMA contraction, glibc's libm on both


@pytest.mark.skipif(wine() is None, reason="wine64 is not installed (Debian: apt-get install wine64)")
def test_windows_dlls_under_wine_give_the_linux_numbers(chain_fmus, reference, tmp_path: Path) -> None:
    host = _compile("x86_64-w64-mingw32-gcc", tmp_path / "native_chain.exe", "-static")
    prefix = Path(os.environ.get("ELEVCOSIM_WINEPREFIX") or Path.home() / ".cache" / "elevator-cosim" / "wine")
    got = _run([wine(), str(host)], chain_fmus, "win64", ".dll", path=lambda p: "Z:" + str(p).replace("/", "\\"),
               env={"WINEDEBUG": "-all", "WINEPREFIX": str(prefix)})
    peak = np.maximum(np.abs(reference).max(axis=0), np.finfo(float).tiny)
    worst = float((np.abs(got - reference) / peak).max())
    # the Windows C runtime's libm (exp, sin, pow ...) is not glibc's: the last bits differ (measured 4e-15)
    assert worst <= 1e-9, worst


def _dll_imports(dll: Path) -> set[str]:
    out = subprocess.run(["x86_64-w64-mingw32-objdump", "-p", str(dll)], capture_output=True, text=True,
                         check=True).stdout
    return {line.split(":", 1)[1].strip().lower() for line in out.splitlines() if "DLL Name:" in line}


@pytest.mark.parametrize("name", CHAIN)
def test_binaries_link_only_the_c_runtime(native_fmus, name: str, tmp_path: Path) -> None:
    """linux64 and aarch64-linux: glibc's own libraries only (NEEDED libc, libm; libpthread, where zig's
    glibc 2.17 stubs resolve ``__errno_location``), symbols of at most glibc 2.17's ABI; win64: the C
    runtime and KERNEL32 only."""
    if shutil.which("readelf") is None:
        pytest.skip("readelf (binutils) is needed")
    with zipfile.ZipFile(native_fmus[name]) as archive:
        archive.extractall(tmp_path)
    for folder in ("linux64", "aarch64-linux"):
        binary = tmp_path / "binaries" / folder / f"{name}_native.so"
        dynamic = subprocess.run(["readelf", "-d", str(binary)], capture_output=True, text=True, check=True).stdout
        needed = {line.split("[")[1].rstrip("]") for line in dynamic.splitlines() if "(NEEDED)" in line}
        assert needed <= GLIBC_LIBRARIES, (folder, needed)
        symbols = subprocess.run(["readelf", "--dyn-syms", "-W", str(binary)], capture_output=True, text=True,
                                 check=True).stdout
        versions = {line.split("@")[1].split()[0] for line in symbols.splitlines() if " UND " in line and "@" in line}
        assert all(tuple(map(int, v[6:].split("."))) <= (2, 17) for v in versions), (folder, versions)
    if shutil.which("x86_64-w64-mingw32-objdump"):
        imports = _dll_imports(tmp_path / "binaries" / "win64" / f"{name}_native.dll")
        assert imports and all(i.startswith("api-ms-win-crt-") or i in {"kernel32.dll", "ucrtbase.dll",
                                                                         "msvcrt.dll"} for i in imports), imports
