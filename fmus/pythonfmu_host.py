"""What a Python host still has to do for Python FMUs: the one remaining workaround.

Our wrapper (:mod:`fmus.wrapper`) fixed what used to need host-side code: the
exit-time crash of pythonfmu 0.7.0's binary (``os._exit`` at the end of every
host), resource folders whose URI needs percent-decoding (a symlink to a plain
path), ``fmi2Fatal`` for a Python exception. What remains is inherent to
running an FMU's Python in the host's interpreter:

* the FMU's modules (its slave, its bundled ``components``, possibly its
  bundled ``pythonfmu``) stay in ``sys.modules`` after the instance is freed,
  and a stock pythonfmu wrapper also leaves the FMU's ``resources`` folder on
  ``sys.path``. Once the folder is deleted those entries shadow the host's own
  packages with modules whose files no longer exist (for example a later
  in-process pythonfmu build would pick up the bundled copy, which has no
  binaries). :func:`forget_fmu_modules` drops them; call it after the last
  instance from that folder is freed (``cosim.slave.Slave`` does).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path


def forget_fmu_modules(folder: Path) -> None:
    """Drop ``sys.path`` and ``sys.modules`` entries that live in ``folder`` (an unpacked FMU)."""
    prefixes = {str(folder), os.path.realpath(folder)}

    def inside(path: str | None) -> bool:
        return bool(path) and any(path == p or path.startswith(p + os.sep) for p in prefixes)

    sys.path[:] = [p for p in sys.path if not inside(p)]
    for name, module in list(sys.modules.items()):
        if inside(getattr(module, "__file__", None)):
            del sys.modules[name]
