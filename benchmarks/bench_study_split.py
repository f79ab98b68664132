"""Where a study's wall time goes (issue 25; not a test): runner, rail, report, imports, workers.

    python benchmarks/bench_study_split.py                 # 300 seeds of the paper ride, as the issue measures
    python benchmarks/bench_study_split.py --quick         # 8 seeds of a 1 s ride (a smoke run)
    python benchmarks/bench_study_split.py --seeds 0:300 --workers 2 --sweep --sensitivity

Measured in one run, every row against the yardstick, one straightforward NumPy ride
(``benchmarks/straightforward.py``) of the same length:

* ``paper --monolithic --design paired --variant ours`` as a process (the whole command: start-up,
  imports, the batched runner, ride figures, summary, report and figures), in-process and on
  ``--workers`` Dask workers;
* its pieces, in this process one after the other: the imports of the paper command (a fresh
  interpreter importing what the command imports, less a bare interpreter), the batched runner
  (:func:`elevator_cosim.paper_study.run_monolithic_study`), of which the rail excitations
  generated as the runner asks for them (``bench_rail.rail_seconds``; also on the NumPy
  reference path, which the runner took before the compiled one), and the report
  (summary, its time-history figures and ``write_report``), which the command draws while the
  runner works;
* with ``--sweep`` / ``--sensitivity``: a classic ``sweep C_hx ... --monolithic`` and a small
  ``sensitivity --monolithic`` as processes, in-process and on the workers.

The numbers to compare are the ratios; seconds depend on the machine and its load.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

#: what ``cmd_paper --monolithic`` imports (its imports row)
PAPER_IMPORTS = ("elevator_cosim.cli", "elevator_cosim.paper_study", "elevator_cosim.engine",
                 "elevator_cosim.report", "components.ensemble", "components.transition_kernel")


def straightforward_seconds(stop: float, dt: float = 1e-3) -> float:
    """One straightforward NumPy ride of ``stop`` seconds [s of wall time]."""
    from bench_native import straightforward_seconds as ride

    return ride(stop, dt)


def process_seconds(args: list[str]) -> float:
    """Wall time [s] of ``elevator-cosim ARGS`` as a process (``RuntimeError`` if it fails)."""
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "elevator_cosim.entry", *args], capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        raise RuntimeError(f"elevator-cosim {' '.join(args)} failed ({done.returncode}): {done.stderr[-2000:]}")
    return wall


def import_seconds(modules: tuple[str, ...] = PAPER_IMPORTS) -> float:
    """Wall time [s] of a fresh interpreter importing ``modules``, less that of a bare one."""
    def wall(code: str) -> float:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], check=True)
        return time.perf_counter() - t0

    return wall("; ".join(f"import {m}" for m in modules)) - wall("pass")


def least(repeat: int, args: Callable[[int], list[str]]) -> float:
    """The least wall time [s] of ``repeat`` runs of ``elevator-cosim args(k)`` (k: 0, 1, ...: a folder each)."""
    return min(process_seconds(args(k)) for k in range(max(1, repeat)))


def paper_args(seeds: str, stop: float, out: Path, workers: int = 0) -> list[str]:
    """The issue's paper command (``--workers`` if ``workers``)."""
    args = ["paper", "--monolithic", "--seeds", seeds, "--design", "paired", "--variant", "ours",
            "--stop", repr(stop), "--no-progress", "-o", str(out)]
    return args + (["--workers", str(workers)] if workers else [])


def in_process_split(seeds: str, stop: float, tmp: Path) -> dict[str, float]:
    """Runner, rail and report of the paper command, timed one after the other in this process [s]."""
    from elevator_cosim import paper_study as ps
    from elevator_cosim.commands import _time_histories
    from elevator_cosim.engine import RunStore
    from elevator_cosim.report import write_report

    plan = ps.StudyPlan(["ours"], ps.parse_seeds(seeds), "paired", stop, 1e-3)
    store = RunStore(tmp / "runs.csv", ps.KEY_COLUMNS, ps.metric_columns())
    t0 = time.perf_counter()
    ps.run_monolithic_study(plan, store)
    runner = time.perf_counter() - t0
    t0 = time.perf_counter()
    runs = store.frame()
    changes = ps.pair_changes(runs, plan.seeds, plan.design)
    summary = ps.summarize(changes)
    histories = _time_histories(tmp, "ours", plan.seeds[0], stop, 1e-3, True)
    write_report(tmp, {"seeds_text": seeds}, runs, changes, summary, None, time_histories=histories)
    report = time.perf_counter() - t0
    from bench_rail import rail_seconds

    return {"runner": runner, "  rail excitations (compiled, in the runner)": rail_seconds(plan.seeds, stop, True),
            "  rail excitations (NumPy reference, before)": rail_seconds(plan.seeds, stop, False),
            "report (drawn beside the runner)": report}


def study_rows(name: str, args: list[str], workers: int, tmp: Path) -> dict[str, float]:
    """Process wall of a study command in-process and on ``workers`` Dask workers [s]."""
    rows = {f"{name}, in-process": process_seconds(args + ["-o", str(tmp / f"{name}-1")])}
    if workers:
        rows[f"{name}, --workers {workers}"] = process_seconds(
            args + ["-o", str(tmp / f"{name}-{workers}"), "--workers", str(workers)])
    return rows


def main(argv: list[str] | None = None) -> dict[str, float]:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", default="0:300")
    p.add_argument("--stop", type=float, default=22.0, help="ride duration [s]")
    p.add_argument("--workers", type=int, default=2, help="Dask workers of the --workers rows (0: none)")
    p.add_argument("--sweep", action="store_true", help="also a classic monolithic sweep of C_hx")
    p.add_argument("--sensitivity", action="store_true", help="also a small monolithic sensitivity study")
    p.add_argument("--quick", action="store_true", help="8 seeds of a 1 s ride")
    p.add_argument("--repeat", type=int, default=1, help="process walls: the least of this many runs")
    args = p.parse_args(argv)
    if args.quick:
        args.seeds, args.stop = "0:8", 1.0
    rows: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        # the yardstick before, between and after the processes (a shared machine's load comes and goes)
        rides = [straightforward_seconds(args.stop)]
        rows["paper, in-process"] = least(args.repeat, lambda k: paper_args(args.seeds, args.stop, tmp / f"p1-{k}"))
        rides.append(straightforward_seconds(args.stop))
        if args.workers:
            rows[f"paper, --workers {args.workers}"] = least(
                args.repeat, lambda k: paper_args(args.seeds, args.stop, tmp / f"pw-{k}", args.workers))
        rows["  imports"] = import_seconds()
        rows.update({f"  {k}": v for k, v in in_process_split(args.seeds, args.stop, tmp / "split").items()})
        if args.sweep:
            values = ["0.6", "0.9", "1.2", "1.5", "1.8", "2.1", "2.4", "2.7"]
            rows.update(study_rows("sweep C_hx (8 values)", ["sweep", "C_hx", *values, "--monolithic", "--stop",
                                                             repr(args.stop), "--no-progress"], args.workers, tmp))
        if args.sensitivity:
            rows.update(study_rows("sensitivity (N 16)", ["sensitivity", "--monolithic", "--samples", "16", "--stop",
                                                          repr(args.stop), "--no-progress"], args.workers, tmp))
        rides.append(straightforward_seconds(args.stop))
    ride = min(rides)
    print(f"seeds {args.seeds}, {args.stop:g} s ride at 1 ms; yardstick: one straightforward NumPy ride {ride:.2f} s "
          f"(the least of {', '.join(f'{r:.2f}' for r in rides)})")
    print(f"{'':50s} {'wall [s]':>9s} {'x ride':>8s}")
    for name, seconds in rows.items():
        print(f"{name:50s} {seconds:9.2f} {seconds / ride:8.2f}")
    if args.workers:
        ratio = rows[f"paper, --workers {args.workers}"] / rows["paper, in-process"]
        print(f"paper --workers {args.workers} / in-process: {ratio:.2f}")
    rows["straightforward ride"] = ride
    return rows


if __name__ == "__main__":
    main()
