"""Where the wall time of ``elevator-cosim run`` goes (issue 25, item 2), against the straightforward loop.

Usage::

    python benchmarks/bench_run_setup.py            # the paper ride (paper_timevarying, 22 s at 1 ms)
    python benchmarks/bench_run_setup.py --quick    # a 2 s ride
    python benchmarks/bench_run_setup.py --stop 5 --repeat 3

Rows, all measured in one run (the ratios are what to compare on a shared machine):

* ``run`` as a process (``python -m elevator_cosim.cli run SCENARIO -o OUT``, the default
  outputs, figure included) and with ``--no-plot``, wall clock, best of ``--repeat``;
* the straightforward NumPy loop of the same ride (``benchmarks/straightforward.py`` through
  :func:`bench_native.straightforward_seconds`), and the process walls as multiples of it;
* the pieces, each timed in a fresh interpreter that does what ``run`` does one phase after
  the other (unsupervised, so that each phase is seen): interpreter start, the imports of the
  run path before the fork, loading and resolving the scenario, extracting and instantiating the
  FMUs (the pythonfmu start, their scipy), the stepping (the compiled kernel over the Python FMUs,
  rows into memory),
  the CSV stream of those rows (:class:`cosim.observers.CSVObserver`, the same blocks as the
  kernel's), terminating and freeing the FMUs, importing pandas and making the results' DataFrame,
  the manifest, the summary, the figure (its imports timed apart; ``run`` imports pandas and
  matplotlib on a parent thread while the child steps: ``pandas import``, ``plot imports``) and the
  supervisor's fork with the results handed back (:func:`supervise.supervised`); each phase the
  least of ``--repeat`` interpreters. The child processes run without ``PYTHONDONTWRITEBYTECODE``
  (as an installed package, whose modules have their bytecode; the warm-up run writes the
  checkout's), unless ``--as-is``. ``rest`` is the process wall less the phases on its path
  (all but those two): interpreter shutdown, the pipes, the load's noise, and the imports beside the
  child when no core was free for them.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
SCENARIO = ROOT / "scenarios" / "paper_timevarying.toml"

#: the phases, in the order :func:`pieces` times them (names as printed)
PHASES = ("interpreter", "imports", "resolve", "instantiate", "stepping", "csv", "close", "pandas import",
          "to DataFrame", "manifest", "summary", "plot imports", "plot", "fork")
#: the phases that ``run`` does on a parent thread while the supervised child steps (not on the wall's path
#: when a core is free)
BESIDE = ("pandas import", "plot imports")

# The instrumented run: executed by a fresh interpreter (``python -c``), prints the phases as JSON.
_PIECES = r"""
import json, sys, time
t0 = time.perf_counter()
from pathlib import Path
import elevator_cosim.cli as cli
cli.build_parser()
from cosim.execution import Execution
from cosim.observers import CSVObserver
from elevator_cosim import supervise
supervise._preload()
times = {"imports": time.perf_counter() - t0}
scenario, stop, folder = sys.argv[1], sys.argv[2], Path(sys.argv[3])

def phase(name, fn, *args):
    t = time.perf_counter()
    out = fn(*args)
    times[name] = time.perf_counter() - t
    return out

with cli.open_system(scenario, [f"experiment.stop={stop}"]) as system:
    times["resolve"] = time.perf_counter() - t0 - times["imports"]
    execution = Execution(system, frames=False)  # as run's child: Rows, no pandas
    phase("instantiate", execution.open)
    rows = phase("stepping", execution.run)
    kernel = execution.kernel_used
    phase("close", execution.close)
    data, columns = rows.data, rows.columns[1:]

    def csv_stream():
        from cosim.kernel import BLOCK_STEPS
        obs = CSVObserver(folder / "results.csv")
        obs.start(columns, len(data))
        obs.record(0, float(data[0, 0]), data[0, 1:])
        steps = list(range(len(data)))
        for i in range(1, len(data), BLOCK_STEPS):
            block = data[i:i + BLOCK_STEPS]
            obs.record_block(steps[i:i + len(block)], block[:, 0], block[:, 1:])
        obs.finish()

    phase("csv", csv_stream)

    def manifest():
        m = cli.build_manifest(system, Path(scenario), 1.0, "ok", len(results), [])
        (folder / "manifest.json").write_text(json.dumps(m, indent=2) + "\n", encoding="utf-8")

    def pandas_import():
        import pandas  # noqa: F401

    phase("pandas import", pandas_import)
    results = phase("to DataFrame", rows.to_dataframe)
    phase("manifest", manifest)
    phase("summary", cli.summarize, results)

    def plot_imports():
        import elevator_cosim.plots  # noqa: F401

    phase("plot imports", plot_imports)

    def plot():
        from elevator_cosim.plots import plot_run
        plot_run(results, folder / "results.png")

    phase("plot", plot)
    phase("fork", supervise.supervised, lambda: results)
print(json.dumps({"times": times, "kernel": kernel, "rows": len(results)}))
"""


#: the environment of the measured processes (see the module docstring)
ENV = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}


def timed_command(command: list[str]) -> float:
    """Wall clock of one command (run from the checkout); raises with its stderr if it fails."""
    t0 = time.perf_counter()
    result = subprocess.run(command, capture_output=True, text=True, cwd=ROOT, env=ENV)
    seconds = time.perf_counter() - t0
    if result.returncode != 0:
        raise RuntimeError(f"{' '.join(command)} failed:\n{result.stderr[-3000:]}")
    return seconds


def process_seconds(stop: float, folder: Path, plot: bool = True) -> float:
    """``elevator-cosim run`` of the paper scenario as a user starts it (default outputs), wall clock."""
    command = [sys.executable, "-m", "elevator_cosim.cli", "run", str(SCENARIO), "--no-progress",
               "--set", f"experiment.stop={stop}", "-o", str(folder / ("run" if plot else "run-no-plot"))]
    return timed_command(command + ([] if plot else ["--no-plot"]))


def pieces(stop: float, folder: Path) -> dict[str, float]:
    """The phases of one run (see the module docstring) [s], measured in one fresh interpreter."""
    interpreter = timed_command([sys.executable, "-c", "pass"])
    result = subprocess.run([sys.executable, "-c", _PIECES, str(SCENARIO), repr(stop), str(folder)],
                            capture_output=True, text=True, cwd=ROOT, env=ENV)
    if result.returncode != 0:
        raise RuntimeError(f"the instrumented run failed:\n{result.stderr[-3000:]}")
    report = json.loads(result.stdout.strip().splitlines()[-1])
    if not report["kernel"]:
        raise RuntimeError("the instrumented run stepped in Python, not with the compiled kernel")
    return {"interpreter": interpreter, **report["times"]}


def least_pieces(stop: float, folder: Path, repeat: int) -> dict[str, float]:
    """Each phase's least time over ``repeat`` instrumented interpreters [s] (the load's noise is additive)."""
    runs = [pieces(stop, Path(tempfile.mkdtemp(dir=folder))) for _ in range(repeat)]
    return {name: min(run[name] for run in runs) for name in PHASES}


def best(fn, repeat: int, *args, **kwargs) -> float:
    return min(fn(*args, **kwargs) for _ in range(repeat))


def main(argv: list[str] | None = None) -> dict[str, float]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a 2 s ride instead of the paper's 22 s")
    parser.add_argument("--stop", type=float, default=None, help="the ride's end [s] (default 22, --quick 2)")
    parser.add_argument("--repeat", type=int, default=2, help="the best of this many runs of each measurement")
    parser.add_argument("--no-warm-up", action="store_true",
                        help="no first run to build the FMUs and the kernel and warm the caches")
    parser.add_argument("--as-is", action="store_true", help="keep PYTHONDONTWRITEBYTECODE in the processes' environment")
    args = parser.parse_args(argv)
    if args.as_is:
        ENV.update(os.environ)
    stop = args.stop if args.stop is not None else 2.0 if args.quick else 22.0
    from bench_native import straightforward_seconds

    with tempfile.TemporaryDirectory(prefix="bench-run-setup-") as tmp:
        folder = Path(tmp)
        if not args.no_warm_up:
            process_seconds(stop, folder)  # builds the builtin FMUs and the kernel if needed; warms the caches
        wall = best(process_seconds, args.repeat, stop, folder)
        wall_no_plot = best(process_seconds, args.repeat, stop, folder, plot=False)
        loop = best(straightforward_seconds, args.repeat, stop, 1e-3)
        split = least_pieces(stop, folder, args.repeat)
    out = {"process": wall, "process_no_plot": wall_no_plot, "straightforward": loop, **split,
           "rest": wall - sum(split[p] for p in PHASES if p not in BESIDE)}
    print(f"paper_timevarying, {stop:g} s at 1 ms ({int(round(stop / 1e-3)) + 1} rows), one run of this script:")
    print(f"  run as a process:       {wall:7.3f} s = {wall / loop:5.2f} x the straightforward loop")
    print(f"  run --no-plot:          {wall_no_plot:7.3f} s = {wall_no_plot / loop:5.2f} x")
    print(f"  straightforward loop:   {loop:7.3f} s")
    print(f"  the pieces (least of {args.repeat} instrumented interpreters; x: of the straightforward loop):")
    for name in (*PHASES, "rest"):
        note = "  (beside the stepping, on a parent thread)" if name in BESIDE else ""
        print(f"    {name:<14} {out[name]:7.3f} s  {out[name] / loop:5.2f} x{note}")
    return out


if __name__ == "__main__":
    main()
