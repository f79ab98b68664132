"""Shared pytest configuration.

* Makes the checkout importable without installing it.
* Ends the test process safely after FMUs were loaded in it: pythonfmu 0.7.0's
  wrapper can abort the process at exit (see :mod:`cosim.hostexit`), which
  would turn a green session red after every report was written.
"""

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

_session_status = {"code": 0}


def pytest_sessionfinish(session, exitstatus):
    _session_status["code"] = int(exitstatus)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    from cosim.hostexit import flush_and_exit, fmu_binary_mapped

    if fmu_binary_mapped():
        flush_and_exit(_session_status["code"])
