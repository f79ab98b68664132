"""The ``paper`` and ``sweep`` subcommands (argparse registration + handler pairs).

``cmd_paper(args)`` and ``cmd_sweep(args)``, registered with
:func:`elevator_cosim.cli.command` (the CLI imports this module, see ``COMMAND_MODULES``). Handlers return the exit status and
raise ``ValueError`` / ``FileNotFoundError`` for bad input (the CLI turns them
into one line and exit status 2).
"""

from __future__ import annotations

import argparse
import contextlib
import datetime as _dt
import json
import logging
import os
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence


from elevator_cosim.cli import command

if TYPE_CHECKING:  # pandas costs ~0.4 s at start-up; commands import it when they run
    import pandas as pd

log = logging.getLogger(__name__)

EXIT_OK, EXIT_RUN_FAILED = 0, 1


class RunProgress:
    """``progress(done, total)`` drawing a tqdm bar of runs on stderr (only on a terminal unless forced)."""

    def __init__(self, enabled: bool, unit: str = "run") -> None:
        self.enabled, self.unit, self.bar = enabled, unit, None

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled:
            return
        if self.bar is None:
            from tqdm import tqdm

            self.bar = tqdm(total=total, unit=self.unit, file=sys.stderr, dynamic_ncols=True)
        self.bar.update(done - self.bar.n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _add_engine_options(p: argparse.ArgumentParser) -> None:
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None, metavar="N",
                       help="run on a Dask LocalCluster of N worker processes")
    where.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="run on a running Dask cluster, e.g. tcp://host:8786")
    p.add_argument("--resume", action="store_true", help="keep finished runs of runs.csv, run only what is missing")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _add_threads_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--threads", type=int, default=None, metavar="N",
                   help="with --monolithic in-process: run the batches on N threads (the compiled step releases "
                        "the GIL; default: the cores this process may use, at most 4)")


def in_process_threads(args: argparse.Namespace, monolithic: bool) -> int:
    """Threads of a study's in-process batched runs: ``--threads``, else the usable cores (at most 4);
    1 for co-simulations (FMUs) and on Dask. ``ValueError`` naming ``--threads`` where it does not apply."""
    on_dask = args.workers is not None or args.scheduler is not None
    if args.threads is not None:
        if args.threads < 1:
            raise ValueError(f"--threads: expected at least 1, got {args.threads}")
        if args.threads > 1 and not monolithic:
            raise ValueError("--threads: only with --monolithic (co-simulations run their FMUs in one thread)")
        if args.threads > 1 and on_dask:
            raise ValueError("--threads: only in-process, not with --workers or --scheduler")
        return args.threads
    if not monolithic or on_dask:
        return 1
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(4, cores))


def _versions() -> dict[str, Any]:
    from elevator_cosim.cli import package_versions

    versions = package_versions()
    for name in ("dask", "distributed", "pyarrow"):
        try:
            from importlib import metadata

            versions[name] = metadata.version(name)
        except Exception:  # noqa: BLE001 -- optional packages
            versions[name] = None
    return versions


def write_parquet(frame: pd.DataFrame, path: Path) -> Path | None:
    """``frame`` as Parquet when pyarrow is installed; ``None`` otherwise."""
    try:
        frame.to_parquet(path, index=False)
    except ImportError:
        log.info("pyarrow not installed: no %s", path.name)
        return None
    return path


# --------------------------------------------------------------------------- paper


def _paper_args(p: argparse.ArgumentParser) -> None:
    """Arguments of ``paper`` (the ensemble comparison with the paper)."""
    from elevator_cosim.choices import DESIGNS, VARIANT_NAMES

    p.add_argument("--seeds", default="0:10", help="rail seeds A:B (B excluded), A-B or a list (default 0:10)")
    p.add_argument("--design", choices=DESIGNS, default="both",
                   help="paired (same seed), unpaired (fixed seed s, time-varying seed s+N) or both (default, "
                        "plus the fixed-vs-fixed null comparison)")
    p.add_argument("--variant", action="append", choices=list(VARIANT_NAMES), default=None,
                   help="model variant; repeatable (default: all)")
    p.add_argument("--monolithic", action="store_true", help="batched in-process runs instead of co-simulations")
    p.add_argument("-o", "--output", type=Path, default=Path("results") / "paper", help="output folder")
    p.add_argument("--stop", type=float, default=22.0, help="ride duration [s] (default the paper's 22 s)")
    p.add_argument("--step", type=float, default=1e-3, help="time step [s]")
    p.add_argument("--no-figures", action="store_true", help="no recorded time histories in the report")
    _add_engine_options(p)


@command("paper", "the paper's fixed vs time-varying comparison over an ensemble of rail realisations: "
         "runs.csv, summary.csv, report.md with figures", configure=_paper_args)
def cmd_paper(args: argparse.Namespace) -> int:
    """``paper``: run the ensemble (resumable), then write summary, report and manifest."""
    from elevator_cosim import paper_study as ps
    from elevator_cosim.background import ForkedWorker
    from elevator_cosim.engine import Engine, RunStore

    seeds = ps.parse_seeds(args.seeds)
    plan = ps.StudyPlan(args.variant or list(ps.VARIANTS), seeds, args.design, args.stop, args.step)
    out: Path = args.output
    out.mkdir(parents=True, exist_ok=True)
    store = RunStore(out / "runs.csv", ps.KEY_COLUMNS, ps.metric_columns(), resume=args.resume)
    engine = Engine(args.workers, args.scheduler)
    history_args = (out, plan.variants[0], seeds[0], args.stop, args.step, args.monolithic)
    with contextlib.ExitStack() as stack:
        # the figures are drawn in a child while the runner works (matplotlib holds the GIL: a thread
        # would slow the runner's Python), forked before the engine starts a thread
        figures = stack.enter_context(ForkedWorker("paper figures"))
        histories = None
        if not args.no_figures and args.monolithic:  # co-simulations: after the runs
            histories = figures.submit(_time_histories, *history_args)
        stack.callback(engine.__exit__, None, None, None)  # whatever start() opened, closed on any way out
        engine.start()  # a cluster's workers start while this process sets up the runs
        progress = RunProgress(not args.no_progress and sys.stderr.isatty())
        t0 = time.perf_counter()
        try:
            with engine:
                if args.monolithic:
                    ps.run_monolithic_study(plan, store, progress, engine)
                else:
                    ps.run_cosim_study(plan, store, engine, progress)
                stack.callback(engine.close_in_background().result)  # the workers stop while the report is written
        finally:
            progress.close()
        runs_wall = time.perf_counter() - t0
        time_histories = None
        if not args.no_figures:
            time_histories = histories.result() if histories is not None else _time_histories(*history_args)
        backend = f"{'monolithic (batched runner)' if args.monolithic else 'co-simulation'}, {engine.description}"
        manifest = {
            "seeds": seeds, "seeds_text": args.seeds, "design": args.design,
            "variants": list(plan.variants), "t_stop": args.stop, "dt": args.step, "backend": backend,
            "resume": args.resume, "runs_wall_time_s": round(runs_wall, 3),
        }
        return _paper_outputs(out, plan, store, manifest, time_histories, t0, figures)


def _paper_outputs(out: Path, plan: Any, store: Any, manifest: dict[str, Any], time_histories: list[str] | None,
                   t0: float, figures: Any) -> int:
    """``paper``'s files after its runs: runs.parquet, changes.csv, summary.csv, report.md and manifest.json
    (the histograms drawn by the ``figures`` worker meanwhile)."""
    from elevator_cosim import paper_study as ps
    from elevator_cosim.report import write_report

    runs = store.frame()
    wanted = {(v, str(s), c) for v, c, s in plan.runs}
    runs = runs[[(v, str(s), c) in wanted for v, s, c in runs[list(ps.KEY_COLUMNS)].itertuples(index=False)]]
    changes = ps.pair_changes(runs, plan.seeds, plan.design)
    (out / "figures").mkdir(exist_ok=True)
    variants = list(dict.fromkeys(runs["variant"]))
    drawn = {v: figures.submit(_histogram, changes, v, out / "figures" / f"hist_{v}.png") for v in variants}
    parquet = write_parquet(runs, out / "runs.parquet")
    changes.to_csv(out / "changes.csv", index=False)
    summary = ps.summarize(changes)
    summary.to_csv(out / "summary.csv", index=False)
    failed = runs[runs["error"].fillna("").astype(str) != ""]
    manifest = {
        "command": "paper", "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        **manifest, "runs": len(runs), "failed": len(failed), "wall_time_s": round(time.perf_counter() - t0, 3),
        "files": ["runs.csv"] + (["runs.parquet"] if parquet else [])
        + ["changes.csv", "summary.csv", "report.md", "figures/"], "versions": _versions(),
    }
    report = write_report(out, manifest, runs, changes, summary, None, time_histories=time_histories,
                          histograms={v: job.result() for v, job in drawn.items()})
    (out / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n", encoding="utf-8")
    _print_summary(summary)
    print(f"{len(runs)} runs ({len(failed)} failed) in {out}: runs.csv, summary.csv, {report.name}, manifest.json")
    if len(failed):
        print(f"failed runs (rows with their error in runs.csv): {len(failed)}; rerun with --resume", file=sys.stderr)
        return EXIT_RUN_FAILED
    return EXIT_OK


def _time_histories(out: Path, variant: str, seed: int, stop: float, step: float, monolithic: bool) -> list[str]:
    """The report's time-history section of ``variant``'s ride with rail ``seed``, figures drawn into ``out``."""
    from elevator_cosim import paper_study as ps
    from elevator_cosim.report_figures import time_history_section

    frames = ps.recorded_pair(variant, seed, stop, step, monolithic)
    return time_history_section(frames, out / "figures", f"variant {variant}, seed {seed}")


def _histogram(changes: pd.DataFrame, variant: str, path: Path) -> Path:
    """:func:`elevator_cosim.report_figures.plot_histograms`, imported where it runs (the figures' child)."""
    from elevator_cosim.report_figures import plot_histograms

    return plot_histograms(changes, variant, path)


def _print_summary(summary: pd.DataFrame) -> None:
    rows = summary[summary["statistic"] == "max_abs"]
    cols = ["variant", "design", "signal", "n", "mean", "ci_low", "ci_high", "sd", "paper"]
    print("% change of max |.|, time-varying vs fixed (ensemble mean, 95 % CI):")
    print(rows[cols].to_string(index=False, float_format=lambda x: f"{x:.4g}"))


# --------------------------------------------------------------------------- sweep


def _sweep_args(p: argparse.ArgumentParser) -> None:
    """Arguments of ``sweep SWEEP.toml`` and the classic ``sweep PARAM V1 V2 ...``."""
    p.add_argument("target", help="a sweep .toml, or C_hx / an ElevatorDynamics structural parameter")
    p.add_argument("values", type=float, nargs="*", help="values of PARAM (classic form)")
    p.add_argument("-o", "--output", type=Path, default=Path("results") / "sweep", help="output folder")
    p.add_argument("--stop", type=float, default=22.0, help="stop time of each run [s] (classic form)")
    p.add_argument("--step", type=float, default=1e-3, help="time step [s] (classic form)")
    p.add_argument("--monolithic", action="store_true",
                   help="classic form: batched in-process runs (run_ensemble_sets) instead of co-simulations")
    _add_threads_option(p)
    _add_engine_options(p)


@command("sweep", "a sweep file (base scenario, varied parameters, metrics) or PARAM V1 V2 ... (the paper's "
         "fixed vs time-varying comparison over one parameter), on the run engine", configure=_sweep_args)
def cmd_sweep(args: argparse.Namespace) -> int:
    """``sweep``: every combination on the engine, one row per run in runs.csv as it finishes."""
    from elevator_cosim import sweep as sw
    from elevator_cosim.engine import Engine, RunStore, pending, run_specs

    classic = not args.target.endswith(".toml")
    if classic:
        if not args.values:
            raise ValueError(f"sweep {args.target}: give the values to try (or a sweep .toml file)")
        sweep = sw.parameter_sweep(args.target, args.values, args.stop, args.step)
    else:
        if args.values:
            raise ValueError("a sweep file takes no values")
        sweep = sw.load_sweep(args.target)
        if args.monolithic:
            raise ValueError("--monolithic: only with the classic form PARAM V1 V2 ... (a sweep file runs "
                             "co-simulations of its scenario)")
    specs = sweep.specs()
    out: Path = args.output
    out.mkdir(parents=True, exist_ok=True)
    store = RunStore(out / "runs.csv", list(sweep.varied), specs[0].metric_columns(), resume=args.resume)
    todo = pending(specs, store)
    progress = RunProgress(not args.no_progress and sys.stderr.isatty())
    t0 = time.perf_counter()
    engine = Engine(args.workers, args.scheduler, in_process_threads(args, args.monolithic))
    try:
        with engine:
            if args.monolithic:
                sw.run_monolithic_sweep(sweep, store, engine, progress)
            else:
                for _ in run_specs(todo, engine, store, progress):
                    pass
    finally:
        progress.close()
    runs = store.frame()
    write_parquet(runs, out / "runs.parquet")
    failed = int((runs["error"].fillna("").astype(str) != "").sum())
    manifest = {"command": "sweep", "target": args.target, "scenario": str(sweep.scenario),
                "fixed": list(sweep.fixed), "varied": sweep.varied, "combine": sweep.combine,
                "runs": len(runs), "ran_now": len(todo), "failed": failed,
                "engine": f"monolithic (batched runner), {engine.description}" if args.monolithic else engine.description,
                "wall_time_s": round(time.perf_counter() - t0, 3), "versions": _versions()}
    (out / "manifest.json").write_text(json.dumps(manifest, indent=2, default=str) + "\n", encoding="utf-8")
    if classic:
        from elevator_cosim.plots import plot_sweep

        frame = sw.comparison_table(runs, next(iter(sweep.varied)))
        frame.to_csv(out / "sweep.csv")
        if len(frame):
            plot_sweep(frame, out / "sweep.png")
        print(frame.to_string(float_format=lambda x: f"{x:.4g}"))
    else:
        print(runs.drop(columns=["wall_time_s"]).to_string(index=False, float_format=lambda x: f"{x:.4g}"))
    print(f"{len(runs)} runs ({failed} failed, {len(todo)} run now) in {out / 'runs.csv'}")
    return EXIT_RUN_FAILED if failed else EXIT_OK
