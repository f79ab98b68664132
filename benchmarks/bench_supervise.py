"""What crash protection costs: the supervised child's start-up and the black box in the kernel.

1. Start-up: :func:`elevator_cosim.supervise.supervised` of a trivial function
   (fork, pipes, the child's set-up, pickling the result back, ``waitpid``),
   and a whole short ``run`` (0.01 s of the paper ride, 10 steps) with and
   without supervision (``ELEVCOSIM_SUPERVISE=0``), each in a fresh CLI process.
2. The black box in the compiled step kernel: a chain of three C
   ``CfdSurrogate`` FMUs (8 FMI calls per step, each a few ns: the case where
   two stores per call would show most) stepped by the kernel built from
   ``cosim/_stepkernel.c`` as it is, and by the same source with the black-box
   stores deleted; steps per second of both, alternating, best of ``--repeat``.
3. An isolated FMU (``process = "separate"``, :mod:`cosim.isolated`): the same
   chain in the Python loop with ``c2`` in this process and in its own process;
   the difference per step is the cost of one isolated FMU (setReal, doStep and
   getReal through shared memory and one pipe round trip).
4. The block journal (:class:`cosim.observers.BlockJournal`, the kernel's rows in a
   file-backed mapping, the row count stored after every row): the chain recorded at
   every step, its rows into the journal or into the kernel's private buffer (an
   observer that offers the journal and writes nothing else, so only the kernel is timed);
   and the Python loop streaming ``results.csv`` with its pending rows journaled or not.

Usage::

    python benchmarks/bench_supervise.py [--steps 200000] [--repeat 5]
"""

from __future__ import annotations

import argparse
import ctypes
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

CHAIN = """\
name = "chain"
connections = [
  {{ from = "c1.F_hx", to = "c2.v", factor = 1e-3 }},
  {{ from = "c2.F_hx", to = "c3.v", factor = 1e-3 }},
]
[experiment]
stop = {stop}
step = 1e-3
[[components]]
name = "c1"
fmu = "{fmu}"
[[components]]
name = "c2"
fmu = "{fmu}"
process = "{process}"
[[components]]
name = "c3"
fmu = "{fmu}"
[outputs]
variables = ["c3.F_hx"]
interval = 1.0
"""


def startup(repeat: int) -> None:
    from elevator_cosim.supervise import supervised

    supervised(lambda: 0)  # warm-up
    t0 = time.perf_counter()
    for _ in range(repeat):
        supervised(lambda: 0)
    fork = (time.perf_counter() - t0) / repeat
    print(f"supervised(lambda: 0): {fork * 1e3:.2f} ms per call (fork, pipes, pickle, waitpid; mean of {repeat})")
    walls = {"supervised": float("inf"), "in-process": float("inf")}
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(repeat):  # alternating, so a change in the machine's load hits both
            for label, env in (("supervised", "1"), ("in-process", "0")):
                t0 = time.perf_counter()
                subprocess.run([sys.executable, "-m", "elevator_cosim.cli", "run",
                                str(ROOT / "scenarios" / "paper_fixed.toml"), "-o", f"{tmp}/{label}{k}", "--no-plot",
                                "--set", "experiment.stop=0.01"], check=True, capture_output=True,
                               env=dict(os.environ, ELEVCOSIM_SUPERVISE=env, PYTHONPATH=str(ROOT)))
                walls[label] = min(walls[label], time.perf_counter() - t0)
    for label, wall in walls.items():
        print(f"run paper_fixed 10 steps, {label}: {wall:.3f} s wall (best of {repeat}, whole CLI process)")
    print(f"  supervision adds {1e3 * (walls['supervised'] - walls['in-process']):+.1f} ms to a short run")


def _kernel_without_box(folder: Path) -> Path:
    """The kernel's source with every black-box store removed, compiled as the kernel is."""
    from cosim import kernel

    source = kernel.SOURCE.read_text()
    stripped = re.sub(r"^\s*p->box->\w+ = [^;]+;\n", "", source, flags=re.M)
    if stripped.count("p->box->") != 0 or stripped == source:
        raise SystemExit("could not strip the black-box stores from the kernel source")
    src = folder / "stepkernel_nobox.c"
    src.write_text(stripped)
    lib = folder / "stepkernel_nobox.so"
    subprocess.run([kernel.c_compiler(), *kernel.CFLAGS, str(src), "-o", str(lib)], check=True)
    return lib


def _time_chain(system, steps: int, kernel: bool = True) -> float:
    from cosim.execution import Execution

    with Execution(system, kernel=kernel) as ex:
        t0 = time.perf_counter()
        ex.run()
        wall = time.perf_counter() - t0
        if kernel and not ex.kernel_used:
            raise SystemExit(f"the kernel did not run: {ex.kernel_reason}")
    return wall / steps


def black_box(steps: int, repeat: int) -> None:
    from cosim import kernel
    from cosim.scenario import load_scenario
    from cosim.system import resolve_system

    with tempfile.TemporaryDirectory() as tmp:
        fmu = _c_fmu(Path(tmp))
        path = Path(tmp) / "chain.toml"
        path.write_text(CHAIN.format(fmu=fmu, stop=steps * 1e-3, process="same"))
        system = resolve_system(load_scenario(path))
        with_box = kernel.library()
        plain = ctypes.CDLL(str(_kernel_without_box(Path(tmp))))
        plain.sk_run.restype = ctypes.c_int
        plain.sk_run.argtypes = with_box.run.argtypes
        without_box = kernel.Library(Path("nobox"), plain.sk_run, with_box.run_held)
        best = {"with box": float("inf"), "without box": float("inf")}
        for _ in range(repeat):
            for label, lib in (("with box", with_box), ("without box", without_box)):
                kernel._LIBRARY[:] = [lib]
                best[label] = min(best[label], _time_chain(system, steps))
        kernel._LIBRARY[:] = [with_box]
    for label, per_step in best.items():
        print(f"kernel, 3 C FMUs (8 FMI calls/step), {label}: {per_step * 1e9:.1f} ns/step "
              f"(best of {repeat} x {steps} steps)")
    print(f"  black box: {best['with box'] / best['without box']:.3f} x, "
          f"{(best['with box'] - best['without box']) * 1e9:+.1f} ns/step")


def isolated(steps: int, repeat: int) -> None:
    from cosim.scenario import load_scenario
    from cosim.system import resolve_system

    with tempfile.TemporaryDirectory() as tmp:
        fmu = _c_fmu(Path(tmp))
        systems = {}
        for process in ("same", "separate"):
            path = Path(tmp) / f"chain_{process}.toml"
            path.write_text(CHAIN.format(fmu=fmu, stop=steps * 1e-3, process=process))
            systems[process] = resolve_system(load_scenario(path))
        best = {"same": float("inf"), "separate": float("inf")}
        for _ in range(repeat):
            for process, system in systems.items():
                best[process] = min(best[process], _time_chain(system, steps, kernel=False))
    for process, per_step in best.items():
        print(f"Python loop, 3 C FMUs, c2 process = {process!r}: {per_step * 1e6:.2f} us/step "
              f"(best of {repeat} x {steps} steps)")
    print(f"  one isolated FMU costs {(best['separate'] - best['same']) * 1e6:+.2f} us per step")


class _JournalOnly:
    """An observer that records nothing and offers the kernel a block journal (or not)."""

    def __init__(self, folder: Path | None) -> None:
        self.folder = folder

    def start(self, columns, n_points) -> None:
        pass

    def record(self, step_index, time, values) -> None:
        pass

    def record_block(self, step_indices, times, values) -> None:
        pass

    def finish(self) -> None:
        pass

    def block_journal(self, n_rows, n_columns, start, h, decimation):
        from cosim.observers import BlockJournal

        if self.folder is None:
            return None
        return BlockJournal(self.folder / ".journal.block", n_rows, n_columns, start, h, decimation)


def journal(steps: int, repeat: int) -> None:
    from cosim.execution import Execution
    from cosim.scenario import load_scenario
    from cosim.system import resolve_system

    with tempfile.TemporaryDirectory() as tmp:
        fmu = _c_fmu(Path(tmp))
        path = Path(tmp) / "chain.toml"
        path.write_text(CHAIN.format(fmu=fmu, stop=steps * 1e-3, process="same").replace("interval = 1.0",
                                                                                          "interval = 1e-3"))
        system = resolve_system(load_scenario(path))
        best = {"journal": float("inf"), "private buffer": float("inf")}
        for _ in range(repeat):
            for label, folder in (("private buffer", None), ("journal", Path(tmp))):
                with Execution(system, [_JournalOnly(folder)]) as ex:
                    t0 = time.perf_counter()
                    ex.run()
                    best[label] = min(best[label], (time.perf_counter() - t0) / steps)
                    if not ex.kernel_used or (folder is not None) != (ex._kernel.journal is not None):
                        raise SystemExit(f"not the case to measure: {ex.kernel_reason}")
        path.write_text(CHAIN.format(fmu=fmu, stop=steps * 0.25e-3, process="same").replace(
            "interval = 1.0", "interval = 1e-3"))
        _pending_journal(resolve_system(load_scenario(path)), repeat)
    for label, per_step in best.items():
        print(f"kernel, 3 C FMUs, a row every step into the {label}: {per_step * 1e9:.1f} ns/step "
              f"(best of {repeat} x {steps} steps)")
    print(f"  block journal: {(best['journal'] - best['private buffer']) * 1e9:+.1f} ns/step")


def _pending_journal(system, repeat: int) -> None:
    """The Python loop writing results.csv, its pending rows journaled or not (the journal replaced
    by a throw-away buffer)."""
    import numpy as np

    from cosim.execution import Execution
    from cosim.observers import CSVObserver

    class _Scratch:  # what the journal is written as, in private memory
        def __init__(self, n_rows: int, n_columns: int) -> None:
            self.rows = np.zeros((n_rows, n_columns))
            self.header = type("_Header", (), {"count": 0, "decimation": 0})()

    class _Unjournaled(CSVObserver):
        def _pending_journal(self, n_columns):
            if self._journal is None:
                self._journal = _Scratch(self.flush_every, 1 + n_columns)
            return self._journal

        def finish(self):
            self._journal = None
            super().finish()

    best = {"journaled": float("inf"), "not journaled": float("inf")}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(repeat):
            for label, kind in (("journaled", CSVObserver), ("not journaled", _Unjournaled)):
                with Execution(system, [kind(Path(tmp) / "results.csv")], kernel=False) as ex:
                    t0 = time.perf_counter()
                    ex.run()
                    best[label] = min(best[label], (time.perf_counter() - t0) / system.n_steps)
    for label, per_step in best.items():
        print(f"Python loop, 3 C FMUs, results.csv at every step, pending rows {label}: "
              f"{per_step * 1e6:.2f} us/step (best of {repeat} x {system.n_steps} steps)")
    print(f"  pending-row journal: {(best['journaled'] - best['not journaled']) * 1e6:+.2f} us/step")


def _c_fmu(folder: Path) -> Path:
    import importlib.util

    spec = importlib.util.spec_from_file_location("c_fmu_build", ROOT / "tests" / "c_fmu" / "build.py")
    builder = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(builder)
    return builder.build_c_fmu(folder)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200_000)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--only", choices=("startup", "blackbox", "isolated", "journal"), default=None)
    args = parser.parse_args(argv)
    if args.only in (None, "startup"):
        startup(args.repeat)
    if args.only in (None, "blackbox"):
        black_box(args.steps, args.repeat)
    if args.only in (None, "isolated"):
        isolated(args.steps // 4, args.repeat)
    if args.only in (None, "journal"):
        journal(args.steps, args.repeat)


if __name__ == "__main__":
    main()
