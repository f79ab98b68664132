"""Ending a host process that has loaded FMU binaries, without pythonfmu's exit crash.

pythonfmu 0.7.0's wrapper binary releases its interpreter-state ``shared_ptr``
twice when the process exits: once from a C++ static destructor and once from
its ``finalizePythonInterpreter`` ELF destructor (found with valgrind: an
invalid read in ``finalizePythonInterpreter`` of a block freed by
``__run_exit_handlers``). The heap is then corrupted and glibc aborts with
"corrupted double-linked list" (SIGABRT, exit status 134) *after* all work is
done: measured here in 7 of 50 runs of a script that simulated our three FMUs.
FMPy's ``dlclose`` does not unmap the library (it is C++ with unique symbols),
so the destructors always run at exit.

The real fix belongs in a replacement wrapper binary (pythonfmu defect 2, an
issue of its own). Until then, hosts we control -- the CLI and the test
session -- flush their output and end with :func:`os._exit` when an FMU binary
is still mapped, which skips the ELF destructors (harmless for any FMU: the
instances were already freed through FMI).
"""

from __future__ import annotations

import logging
import os
import re
import sys

_FMU_BINARY = re.compile(r"/binaries/(linux64|linux32)/[^/]+\.so( \(deleted\))?$")


def fmu_binary_mapped() -> bool:
    """True if an FMU's shared library is mapped in this process (Linux; False elsewhere)."""
    try:
        with open("/proc/self/maps", encoding="utf-8", errors="replace") as maps:
            return any(_FMU_BINARY.search(line.rstrip("\n")) for line in maps)
    except OSError:
        return False


def flush_and_exit(code: int) -> None:
    """Exit with ``code``; skip ELF destructors when an FMU binary is mapped."""
    if not fmu_binary_mapped():
        sys.exit(code)
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(code)
