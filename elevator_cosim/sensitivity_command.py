"""The ``sensitivity`` subcommand: Sobol indices of the paper comparison (:mod:`elevator_cosim.sensitivity`).

Registered with :func:`elevator_cosim.cli.command`; the CLI imports this module
(see ``COMMAND_MODULES``). Bad input raises ``ValueError`` (one line, exit 2).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import sys
import time
from pathlib import Path
from typing import Any

from elevator_cosim.cli import command
from elevator_cosim.commands import (EXIT_OK, EXIT_RUN_FAILED, RunProgress, _add_engine_options,
                                     _add_threads_option, _versions, in_process_threads)


def _sensitivity_args(p: argparse.ArgumentParser) -> None:
    from elevator_cosim.choices import VARIANT_NAMES

    p.add_argument("--param", action="append", default=None, metavar="NAME=LOW:HIGH",
                   help="a parameter (run --set name, e.g. dyn.k_s=5e4:2e5) and its range; repeatable "
                        "(default: every assumed parameter with its documented range)")
    p.add_argument("--samples", type=int, default=256, metavar="N",
                   help="Saltelli base sample N, a power of 2 (N (D + 2) parameter sets; default 256)")
    p.add_argument("--seeds", default="0:1", help="rail seeds of every set, paired across cases (default 0:1)")
    p.add_argument("--variant", choices=list(VARIANT_NAMES), default="ours", help="model variant (default ours)")
    p.add_argument("--monolithic", action="store_true", help="batched in-process runs instead of co-simulations")
    p.add_argument("-o", "--output", type=Path, default=Path("results") / "sensitivity", help="output folder")
    p.add_argument("--stop", type=float, default=22.0, help="ride duration [s] (default the paper's 22 s)")
    p.add_argument("--step", type=float, default=1e-3, help="time step [s]")
    p.add_argument("--sampler-seed", type=int, default=0, help="seed of the scrambled Sobol' sequence")
    p.add_argument("--method", action="append", choices=["sobol", "delta"], default=None,
                   help="sensitivity measure, repeatable: sobol (S1, ST: variance-based) and/or delta "
                        "(Borgonovo's moment-independent index, SALib; holds for heavy tails); default both")
    _add_threads_option(p)
    _add_engine_options(p)


def _warm_figures() -> None:
    """matplotlib imported and a first figure drawn (in the figures' child, while the sets run)."""
    from elevator_cosim.plots import warm_up

    warm_up()


def _run_sets(args: argparse.Namespace, plan: Any, store: Any, sa: Any) -> tuple[int, float, str]:
    """Run the plan's missing sets on the engine of ``args``: (sets run now, their wall time [s], backend)."""
    from elevator_cosim.engine import Engine

    engine = Engine(args.workers, args.scheduler, in_process_threads(args, args.monolithic))
    backend = f"{'monolithic (batched runner)' if args.monolithic else 'co-simulation'}, {engine.description}"
    progress = RunProgress(not args.no_progress and sys.stderr.isatty(), unit="set")
    t0 = time.perf_counter()
    try:
        with engine:
            ran = sa.run_study(plan, store, engine, args.monolithic, progress)
    finally:
        progress.close()
    return ran, time.perf_counter() - t0, backend


@command("sensitivity", "Sobol and delta indices of the paper comparison over the assumed parameters: samples.csv, "
         "indices.csv, report.md with figures", configure=_sensitivity_args)
def cmd_sensitivity(args: argparse.Namespace) -> int:
    """``sensitivity``: run the Saltelli design (resumable), then indices, report and manifest."""
    from elevator_cosim import sensitivity as sa
    from elevator_cosim.background import ForkedWorker
    from elevator_cosim.paper_study import parse_seeds

    if args.param:
        parsed = [sa.parse_param(p) for p in args.param]
        bounds = {name: (lo, hi) for name, lo, hi in parsed}
    else:
        bounds = {name: (lo, hi) for name, (lo, hi, _) in sa.DEFAULT_RANGES.items()}
    plan = sa.SensitivityPlan(bounds, args.samples, parse_seeds(args.seeds), args.stop, args.step, args.variant,
                              args.sampler_seed)
    out: Path = args.output
    out.mkdir(parents=True, exist_ok=True)
    store = sa.open_store(plan, out, args.resume)
    # the indices figure is drawn in a child while this process draws the scatter and writes the text,
    # forked before the engine starts a thread; its matplotlib is imported while the sets run
    with ForkedWorker("sensitivity figures") as figures:
        figures.submit(_warm_figures)
        t0 = time.perf_counter()
        ran, runs_wall, backend = _run_sets(args, plan, store, sa)
        frame = store.frame()
        samples = sa.ordered_samples(plan, frame)
        failed = int(samples[sa.output_columns()[0]].isna().sum())
        methods = tuple(dict.fromkeys(args.method or sa.METHODS))
        indices = sa.analyze(plan, samples, methods)
        indices.to_csv(out / "indices.csv", index=False)
        manifest = {"command": "sensitivity",
                    "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
                    **plan.describe(), "methods": list(methods), "backend": backend, "resume": args.resume,
                    "ran_now": ran, "failed": failed, "runs_wall_time_s": round(runs_wall, 3),
                    "wall_time_s": round(time.perf_counter() - t0, 3),
                    "runs_per_s": round(2 * len(plan.seeds) * ran / runs_wall, 3) if ran else None,
                    "files": ["samples.csv", "indices.csv", "report.md", "figures/", "plan.json"],
                    "versions": _versions()}
        reasons = {k: r for k, (_, _, r) in sa.DEFAULT_RANGES.items()}
        report = sa.write_report(out, plan, samples, indices, manifest, reasons, figures)
    (out / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n", encoding="utf-8")
    for line in sa.answers(plan, samples, indices):
        print(line)
    print(f"{len(plan.samples)} parameter sets ({failed} failed, {ran} run now) in {out}: samples.csv, indices.csv, "
          f"{report.name}, manifest.json")
    if failed:
        print(f"failed sets (rows with their error in samples.csv): {failed}; rerun with --resume", file=sys.stderr)
        return EXIT_RUN_FAILED
    return EXIT_OK
