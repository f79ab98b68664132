"""``elevator-cosim`` command line: run, validate, export-ssp, inspect, build-fmus, paper, sweep, ride-quality.

Failure policy (the README's "Exit codes")
    0 success; 2 bad input, one line naming the file, key or option; 1 a run
    that failed (the results up to the failure and a manifest saying "failed"
    are kept); 130 interrupted (Ctrl-C; the rows so far are kept); 3 an internal
    error (a bug: one line, "please report"); 143 terminated (SIGTERM; the rows
    so far are kept). A run whose simulation process dies by a signal (an FMU
    crashed) is a failed run: one line naming component, FMI function and time
    (see :mod:`elevator_cosim.supervise`). ``--debug`` shows the traceback.

A run writes into a fresh hidden folder beside the output folder (its name is
printed when the run starts; ``results.csv`` grows there as rows are computed)
and moves it into place when it ends (ok, failed, crashed or interrupted), so a
folder never mixes two runs, and a run refused before its first step leaves the
old one as it was. If everything was killed (``kill -9``), the folder stays, and
the next run into the same output folder names it.

Adding a subcommand
    Write ``configure(parser)`` (add its arguments) and ``handler(args) -> int``,
    and register them with :func:`command` -- in this module or in a module
    listed in :data:`COMMAND_MODULES` (imported when the parser is built)::

        @command("ride-quality", "ISO 2631 ride quality of a results.csv", configure=_ride_args)
        def cmd_ride_quality(args): ...

    Raise :class:`CliError` (or ``ValueError``/``ScenarioError``) for bad input;
    the policy above applies to every command. Registering a name again
    replaces the earlier command (modules in :data:`COMMAND_MODULES` load last).
    Helpers for commands: :func:`open_system`, :func:`run_scenario`,
    :func:`run_system`, :class:`_Progress` via :func:`progress_bar`.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime as _dt
import functools
import hashlib
import json
import logging
import os
import platform
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

from elevator_cosim.running import execute, one_line  # noqa: F401 -- execute: the API

log = logging.getLogger(__name__)

EXIT_OK, EXIT_RUN_FAILED, EXIT_BAD_INPUT, EXIT_INTERNAL, EXIT_INTERRUPTED = 0, 1, 2, 3, 130
EXIT_TERMINATED = 143  # SIGTERM (batch schedulers, docker stop): 128 + 15, as a shell reports it
PACKAGES = ("numpy", "scipy", "pandas", "fmpy", "pythonfmu", "elevator-cosim")
PEAK_VARIABLES = ("a_cx", "a_cy", "alpha_y")
#: modules that register further subcommands with :func:`command` (imported by :func:`build_parser`)
COMMAND_MODULES: tuple[str, ...] = ("elevator_cosim.commands", "elevator_cosim.ride_quality",
                                    "elevator_cosim.sensitivity_command")
#: runs estimated longer than this [s] announce their estimate before the progress bar
ANNOUNCE_AFTER = 5.0
REPORT_URL = "https://github.com/elevator-cosim/elevator-cosim/issues"


class CliError(Exception):
    """A user-facing failure: ``message`` is printed, ``code`` is the exit status."""

    def __init__(self, message: str, code: int = EXIT_BAD_INPUT) -> None:
        super().__init__(message)
        self.code = code


# --------------------------------------------------------------------------- command registry


@dataclass(frozen=True)
class Command:
    """One subcommand: name, help line, ``configure(parser)`` and ``handler(args) -> int``.

    ``teardown=False``: the console script ends the process without the interpreter's
    teardown (``os._exit`` once stdout and stderr are flushed, ~0.2 s less), for a handler
    that has closed everything it wrote when it returns and leaves no process or thread behind.
    """

    name: str
    help: str
    handler: Callable[[argparse.Namespace], int]
    configure: Callable[[argparse.ArgumentParser], None] | None = None
    teardown: bool = True


COMMANDS: dict[str, Command] = {}
#: set by :func:`main` for a command registered with ``teardown=False`` (see :func:`exit_quietly`)
_exit_without_teardown = False


def command(name: str, help_text: str, configure: Callable[[argparse.ArgumentParser], None] | None = None,
            teardown: bool = True):
    """Decorator registering ``handler(args) -> int`` as subcommand ``name`` (see the module docstring
    and :class:`Command` for ``teardown``)."""

    def register(handler: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
        COMMANDS[name] = Command(name, help_text, handler, configure, teardown)
        return handler

    return register


# --------------------------------------------------------------------------- scenario loading


def _limits(args: argparse.Namespace) -> Any:
    from cosim.system import Limits

    limit = getattr(args, "time_limit", None)
    return Limits(max_seconds=limit if limit else None)


def experiment_overrides(overrides: Sequence[str]) -> dict[str, Any]:
    """``{"step": 0.001}`` from ``--set experiment.step=0.001`` (what an SSP import needs first)."""
    from cosim.scenario import parse_value

    out = {}
    for item in overrides:
        target, eq, raw = item.partition("=")
        if eq and target.strip().startswith("experiment."):
            out[target.strip()[len("experiment."):]] = parse_value(raw.strip())
    return out


@contextlib.contextmanager
def open_system(path: str | Path, overrides: Sequence[str] = (), limits: Any = None,
                isolate: bool = False) -> Iterator[Any]:
    """Load (``.toml``, or ``.ssp`` extracted to a temp dir), override and resolve a scenario.

    ``isolate``: every component whose FMU is not ``builtin:`` runs in its own
    process (``process = "separate"``, see :mod:`cosim.isolated`).

    Yields
    ------
    ResolvedSystem
        Every check ``run`` makes before its first step has passed. For an
        ``.ssp`` the extracted FMUs live until the block exits.
    """
    from cosim.scenario import apply_overrides, load_scenario
    from cosim.system import resolve_system
    from elevator_cosim.resolver import fmu_resolver

    path = Path(path)
    if not path.exists():
        raise CliError(f"no such scenario file: {path}")
    with contextlib.ExitStack() as stack:
        if path.suffix.lower() in (".ssp", ".ssd"):
            from cosim.ssp import import_ssp

            folder = stack.enter_context(tempfile.TemporaryDirectory(prefix="elevator-cosim-ssp-"))
            scenario = import_ssp(path, extract_dir=Path(folder), experiment=experiment_overrides(overrides))
        else:
            scenario = load_scenario(path)
        if overrides:
            scenario = apply_overrides(scenario, overrides)
        if isolate:
            from cosim.me_system import runs_model_exchange
            from cosim.scenario import fmu_scheme

            for comp in scenario.components:  # model exchange runs in the master's process (cosim.me)
                if (fmu_scheme(comp.fmu) or ("",))[0] != "builtin" and not runs_model_exchange(scenario, comp,
                                                                                               fmu_resolver):
                    comp.process = "separate"
        yield resolve_system(scenario, fmu_resolver, limits=limits)


# --------------------------------------------------------------------------- run artefacts


def sha256_of(path: Path) -> str:
    """Hex SHA-256 of a file, read in chunks."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def package_versions() -> dict[str, str | None]:
    """Installed versions of the packages that decide a run's numbers."""
    from importlib import metadata

    versions: dict[str, str | None] = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    if versions["elevator-cosim"] is None:
        versions["elevator-cosim"] = _checkout_version()
    return versions


def _checkout_version() -> str | None:
    """Version from pyproject.toml when running from a checkout that is not installed."""
    from cosim.scenario import tomllib

    pyproject = Path(__file__).resolve().parents[1] / "pyproject.toml"
    try:
        return tomllib.loads(pyproject.read_text())["project"]["version"] + "+checkout"
    except (OSError, KeyError, ValueError):
        return None


def _fmu_records(system: Any) -> tuple[dict[str, Any], dict[str, Any]]:
    """Per component: FMU path and hash; and every seed-like parameter (set or default)."""
    fmus: dict[str, Any] = {}
    seeds: dict[str, Any] = {}
    for comp in system.components:
        path = comp.path.resolve()
        fmus[comp.name] = {"fmu": comp.fmu, "path": str(path),
                           "sha256": sha256_of(path) if path.is_file() else None}
        values = dict(comp.parameters)
        for var in comp.description.parameters:
            if "seed" in var.name.lower():
                seeds[f"{comp.name}.{var.name}"] = values.get(var.name, var.typed_start)
    return fmus, seeds


def _input_records(system: Any) -> list[dict[str, Any]]:
    """Per ``[[inputs]]`` table: its file and SHA-256 (the run depends on its content)."""
    from cosim.inputs import table_path

    scenario = system.source_scenario
    paths = [table_path(scenario, table).resolve() for table in scenario.inputs]
    return [{"file": str(path), "sha256": sha256_of(path) if path.is_file() else None} for path in paths]


def build_manifest(system: Any, source: Path, wall_time: float, status: str, rows: int,
                   overrides: Sequence[str], loop: dict[str, Any] | None = None) -> dict[str, Any]:
    """The manifest.json content of a run (see ``docs/scenario-format.md``).

    ``loop``: the master's step loop (``step_kernel``, ``reason``), as :func:`execute` reports it.
    """
    fmus, seeds = _fmu_records(system)
    exp = system.experiment
    return {
        "scenario": system.name,
        "source": str(Path(source).resolve()),
        "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "status": status,
        "wall_time_s": round(wall_time, 6),
        "rows": rows,
        "experiment": {"start": exp.start, "stop": exp.stop, "step": exp.step, "algorithm": exp.algorithm,
                       "extrapolation": exp.extrapolation, "steps": system.n_steps},
        "estimate": {"memory_bytes": system.estimate.memory_bytes, "seconds": system.estimate.seconds},
        "overrides": list(overrides),
        "master_loop": dict(loop or {}),
        "fmus": fmus,
        "inputs": _input_records(system),
        "seeds": seeds,
        "versions": package_versions(),
        "platform": platform.platform(),
    }


def write_results(df: Any, out_dir: Path) -> Path:
    """Write ``results.csv`` with ``time`` first, then ``component.variable`` columns."""
    path = out_dir / "results.csv"
    if df is None:
        return path
    cols = ["time"] + [c for c in df.columns if c != "time"]
    df[cols].to_csv(path, index=False)
    return path


def summarize(df: Any) -> list[str]:
    """Short text summary: peaks of the ride quantities, range of k_c, else min/max per column."""
    if df is None or len(df) == 0:
        return ["no results recorded"]
    cols = [c for c in df.columns if c != "time"]
    lines = []
    for short in PEAK_VARIABLES:
        for col in (c for c in cols if c.rsplit(".", 1)[-1] == short):
            i = df[col].abs().to_numpy().argmax()
            lines.append(f"peak |{col}| = {abs(df[col].iloc[i]):.6g} at t = {df['time'].iloc[i]:.6g} s")
    kc = [c for c in cols if c.rsplit(".", 1)[-1].startswith("k_c")]
    if kc:
        values = df[kc].to_numpy()
        lines.append(f"k_c range over {len(kc)} rollers: [{values.min():.6g}, {values.max():.6g}] N/m")
    if not lines:
        for col in cols[:12]:
            lines.append(f"{col}: min {df[col].min():.6g}, max {df[col].max():.6g}")
        if len(cols) > 12:
            lines.append(f"... and {len(cols) - 12} more columns")
    return lines


# --------------------------------------------------------------------------- output folders


def check_output_folder(out: Path, option: str = "-o") -> None:
    """Refuse (exit 2) an output path that is a file, or a non-empty folder that holds no earlier run."""
    if out.exists() and not out.is_dir():
        raise CliError(f"{option} {out}: is a file, not a folder")
    if out.is_dir() and any(out.iterdir()) and not (out / "manifest.json").is_file():
        raise CliError(f"{option} {out}: the folder exists and holds no earlier run (no manifest.json); "
                       "choose a new or empty folder")
    parent = out.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK):
        raise CliError(f"{option} {out}: cannot create a folder under {parent}")


@contextlib.contextmanager
def fresh_folder(out: Path) -> Iterator[Path]:
    """Yield a new hidden folder beside ``out``; on exit it replaces ``out``.

    The previous content of ``out`` is removed only once the new folder is in
    place. If the block raises before it wrote a ``manifest.json``, the new
    folder is discarded and ``out`` stays as it was, unless rows were streamed
    into it: it then stays where it is, as when the process dies (``out``
    untouched, a hidden ``.<name>.partial-*`` folder that the next run names).
    """
    out.parent.mkdir(parents=True, exist_ok=True)
    # the pid in the name tells a later run whether the writer is gone (supervise.killed_runs)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-{os.getpid()}-", dir=out.parent))
    try:
        yield staging
    except BaseException:
        if not (staging / "manifest.json").is_file():
            if not _holds_rows(staging / "results.csv"):
                shutil.rmtree(staging, ignore_errors=True)
            raise
        _publish(staging, out)
        raise
    _publish(staging, out)


def _holds_rows(csv_path: Path) -> bool:
    """Whether a streamed ``results.csv`` holds more than its header."""
    try:
        with open(csv_path, "rb") as fh:
            return fh.read(1 << 16).count(b"\n") > 1
    except OSError:
        return False


def _publish(staging: Path, out: Path) -> None:
    old = None
    if out.exists():
        old = out.with_name(f".{out.name}.old-{os.getpid()}-{time.monotonic_ns()}")
        out.rename(old)
    staging.rename(out)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


# --------------------------------------------------------------------------- run


@dataclass
class RunOutcome:
    """What one ``run`` produced."""

    out_dir: Path
    results: Any
    wall_time: float
    error: BaseException | None = None
    summary: list[str] = field(default_factory=list)
    figure: Path | None = None
    loop: dict[str, Any] = field(default_factory=dict)


class _Progress:
    """``progress(step, total)`` callback drawing a tqdm bar on stderr from the first call on."""

    def __init__(self, enabled: bool, estimate: float | None = None) -> None:
        self.bar = None
        self.enabled = enabled
        self.estimate = estimate

    def __call__(self, step: int, total: int) -> None:
        if not self.enabled:
            return
        if self.bar is None:
            from tqdm import tqdm

            desc = f"run (estimate {self.estimate:.0f} s)" if self.estimate and self.estimate > ANNOUNCE_AFTER else "run"
            self.bar = tqdm(total=total, unit="step", file=sys.stderr, dynamic_ncols=True, leave=False,
                            desc=desc, mininterval=0.5)
        self.bar.update(step - self.bar.n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def progress_bar(args: argparse.Namespace, estimate: float | None = None) -> "_Progress":
    """A ``progress(step, total)`` callback honouring ``--no-progress`` and a terminal on stderr."""
    return _Progress(_show_progress(args), estimate)


def manifest_status(error: BaseException | None, loop: dict[str, Any] | None = None) -> str:
    """``ok``, ``ok: component stair ended the simulation at t = 9 s``, ``interrupted``,
    ``terminated`` or ``failed: <one line>``."""
    from cosim.execution import interrupt_signal
    from elevator_cosim.supervise import Crashed

    if error is None:
        ended = (loop or {}).get("ended_by")
        return "ok" if not ended else f"ok: component {ended[0]} ended the simulation at t = {ended[1]:g} s"
    if isinstance(error, KeyboardInterrupt):
        return "terminated" if interrupt_signal(error) == signal.SIGTERM else "interrupted"
    if isinstance(error, Crashed):
        return error.manifest_status()
    return f"failed: {one_line(error)}"


def run_system(system: Any, source: Path, out: Path, overrides: Sequence[str], show_progress: bool,
               plot: bool = False, hang_timeout: float | None = None,
               term_grace: float | None = None) -> RunOutcome:
    """Run a resolved system into a fresh folder that then replaces ``out``.

    Writes ``scenario.toml`` (resolved), ``results.csv`` (as rows are computed, by
    the supervised simulation process), ``manifest.json`` and, with ``plot``,
    ``results.png``; a failed, crashed or interrupted run keeps what it recorded.
    A second Ctrl-C while the run's rows and manifest are being written waits until
    they are (the manifest's ``rows`` are the lines of ``results.csv``).
    ``hang_timeout``, ``term_grace`` [s]: see :func:`elevator_cosim.supervise.supervised`.
    """
    from cosim.scenario import resolved_scenario_toml

    from cosim.execution import deferred_interrupts

    from elevator_cosim import supervise

    check_output_folder(out)
    for folder in supervise.killed_runs(out):
        sys.stderr.write(f"elevator-cosim: an earlier run was killed; its rows are in {folder}\n")
    estimate = system.estimate.seconds
    if show_progress and estimate > ANNOUNCE_AFTER:
        sys.stderr.write(f"elevator-cosim: {system.estimate}\n")
    figure = None
    # Ctrl-C while the artefacts are written waits until they are complete
    with deferred_interrupts() as late_interrupt, fresh_folder(out) as folder:
        sys.stderr.write(f"elevator-cosim: rows go to {folder.resolve()} as they are computed "
                         f"(moved to {out} at the end)\n")
        (folder / "scenario.toml").write_text(resolved_scenario_toml(system.scenario), encoding="utf-8")
        progress = _Progress(show_progress, estimate)
        t0 = time.perf_counter()
        loop: dict[str, Any] = {}
        ahead: dict[str, Any] = {}  # the figure laid out while the child steps
        with late_interrupt.holding() if supervise.enabled() else contextlib.nullcontext():
            # pandas for the results and the figure's matplotlib (~1 s of imports) while the child
            # steps, on the core it leaves free
            meanwhile = functools.partial(_prepare_figure, system, ahead) if plot else _import_pandas
            results, error = supervise.execute_supervised(system, progress, loop, folder / "results.csv",
                                                          hang_timeout, term_grace, meanwhile=meanwhile)
            wall = time.perf_counter() - t0
            rows = 0 if results is None else len(results)
            manifest = build_manifest(system, source, wall, manifest_status(error, loop), rows, overrides, loop)
            (folder / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n", encoding="utf-8")
        if plot and results is not None:
            from elevator_cosim.plots import plot_run

            figure = plot_run(results, folder / "results.png", ahead.get("figure"))
    if figure is not None:
        figure = out / figure.name
    if late_interrupt.is_set() and error is None:
        terminated = getattr(late_interrupt, "signum", signal.SIGINT) == signal.SIGTERM
        raise CliError(f"{'terminated' if terminated else 'interrupted'} after the run had completed; its results "
                       f"are complete in {out}", EXIT_TERMINATED if terminated else EXIT_INTERRUPTED)
    return RunOutcome(out, results, wall, error, summarize(results), figure, loop)


def _import_pandas() -> None:
    import pandas  # noqa: F401 -- run_system's results and summary


def _prepare_figure(system: Any, ahead: dict[str, Any]) -> None:
    """run_system's figure before the results: pandas and matplotlib imported, a first small figure
    drawn, the panels laid out for the system's columns (``ahead["figure"]``)."""
    from elevator_cosim import plots

    plots.warm_up()
    ahead["figure"] = plots.prepare_run(["time", *map(str, system.columns)])


def run_scenario(path: Path, out_dir: Path | None, overrides: Sequence[str], show_progress: bool,
                 plot: bool = False, limits: Any = None, hang_timeout: float | None = None,
                 isolate: bool = False, term_grace: float | None = None) -> RunOutcome:
    """Load, resolve, run and write the artefacts of one scenario file (see :func:`run_system`)."""
    with open_system(path, overrides, limits, isolate) as system:
        out = out_dir if out_dir is not None else Path("results") / system.name
        return run_system(system, path, out, overrides, show_progress, plot, hang_timeout, term_grace)


def _show_progress(args: argparse.Namespace) -> bool:
    return not getattr(args, "no_progress", False) and sys.stderr.isatty()


def _scenario_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="scenario .toml (or .ssp)")
    p.add_argument("--set", action="append", metavar="COMP.VAR=VALUE",
                   help="override a parameter (or experiment.FIELD); repeatable")
    p.add_argument("--time-limit", type=float, default=None, metavar="SECONDS",
                   help="stop a run (exit 2, rows so far kept) once its first steps project a longer wall time")


def _run_args(p: argparse.ArgumentParser) -> None:
    _scenario_args(p)
    p.add_argument("-o", "--output", type=Path, default=None, help="output folder (default results/<name>)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-plot", action="store_true", help="do not draw results.png")
    p.add_argument("--hang-timeout", type=float, default=None, metavar="SECONDS",
                   help="fail the run when no FMI call returns for this long (default: never)")
    p.add_argument("--isolate", action="store_true",
                   help="run every non-builtin FMU in its own process (a crash there fails the run cleanly)")
    p.add_argument("--term-grace", type=_seconds, default=None, metavar="SECONDS",
                   help="after SIGTERM, abort (rows kept, exit 143) an FMU call that has not returned within "
                        "this long (default 10)")


def _seconds(text: str) -> float:
    """A non-negative number of seconds (an argparse type)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number of seconds: {text!r}") from None
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"must be >= 0 s, got {text}")
    return value


@command("run", "run a scenario and write results.csv, results.png, scenario.toml, manifest.json",
         configure=_run_args, teardown=False)  # its folder is complete and its FMUs freed when it returns
def cmd_run(args: argparse.Namespace) -> int:
    """``run SCENARIO``."""
    from cosim.execution import TimeLimitExceeded

    outcome = run_scenario(Path(args.scenario), args.output, args.set or [], _show_progress(args),
                           plot=not args.no_plot, limits=_limits(args), hang_timeout=args.hang_timeout,
                           isolate=args.isolate, term_grace=args.term_grace)
    rows = 0 if outcome.results is None else len(outcome.results)
    print(f"results in {outcome.out_dir} ({rows} rows, {outcome.wall_time:.3f} s wall)")
    if outcome.figure is not None:
        print(f"  figure: {outcome.figure}")
    for line in outcome.summary:
        print("  " + line)
    ended = outcome.loop.get("ended_by")
    if ended and outcome.error is None:
        print(f"  component {ended[0]} ended the simulation at t = {ended[1]:g} s")
    _raise_for_signal(outcome.error, rows, outcome.out_dir)
    if isinstance(outcome.error, TimeLimitExceeded):  # the limit is the user's input: exit 2
        raise CliError(f"--time-limit: {one_line(outcome.error)}; the {rows} rows so far are in "
                       f"{outcome.out_dir}", EXIT_BAD_INPUT)
    if outcome.error is not None:
        raise CliError(f"run failed: {one_line(outcome.error)} (results up to the failure are in "
                       f"{outcome.out_dir})", EXIT_RUN_FAILED) from outcome.error
    return EXIT_OK


def _raise_for_signal(error: BaseException | None, rows: int, out_dir: Path) -> None:
    """The CliError of a run ended by Ctrl-C (130), SIGTERM (143) or a crash (1), if it was."""
    from cosim.execution import interrupt_signal
    from elevator_cosim.supervise import Aborted, Crashed

    if isinstance(error, KeyboardInterrupt):
        terminated = interrupt_signal(error) == signal.SIGTERM
        how = "terminated" if terminated else "interrupted"
        if isinstance(error, Aborted):
            how += f" ({error.line()})"
        raise CliError(f"{how}; the {rows} rows so far are in {out_dir}",
                       EXIT_TERMINATED if terminated else EXIT_INTERRUPTED)
    if isinstance(error, Crashed):
        raise CliError(f"{error.line()} (the {rows} rows up to it are in {out_dir})", EXIT_RUN_FAILED)


# --------------------------------------------------------------------------- other commands


@command("validate", "check a scenario (data, FMU interfaces, parameter ranges, size) without running it",
         configure=_scenario_args)
def cmd_validate(args: argparse.Namespace) -> int:
    """``validate SCENARIO``: every check ``run`` makes before its first step."""
    with open_system(Path(args.scenario), args.set or [], _limits(args)) as system:
        exp = system.experiment
        print(f"OK: {system.name}: {len(system.components)} components, {len(system.connections)} connections, "
              f"{system.n_steps} steps of {exp.step:g} s ({exp.algorithm}), {len(system.columns)} outputs, "
              f"{len(system.events)} events")
        print(f"  estimate: {system.estimate}")
        limit = system.limits.max_seconds
        if limit is not None and system.estimate.seconds > limit:
            print(f"  note: the prior exceeds --time-limit {limit:g} s; `run --time-limit` decides from the "
                  "measured cost of its first steps")
    return EXIT_OK


def _export_args(p: argparse.ArgumentParser) -> None:
    _scenario_args(p)
    p.add_argument("-o", "--output", type=Path, required=True, help="the .ssp file to write")
    p.add_argument("--native", action="store_true",
                   help="pack the native C builds of the builtin: FMUs (builtin:Name_native: no Python needed)")


@command("export-ssp", "write the scenario as an SSP 1.0 archive with its FMUs", configure=_export_args)
def cmd_export_ssp(args: argparse.Namespace) -> int:
    """``export-ssp SCENARIO -o system.ssp``."""
    from cosim.ssp import export_ssp

    if args.output.is_dir():
        raise CliError(f"-o {args.output}: is a folder; give the .ssp file to write")
    from elevator_cosim.resolver import builtin_fmu, native_builtin

    with open_system(Path(args.scenario), args.set or [], _limits(args)) as system:
        scenario = system.scenario
        for comp in scenario.components:  # FMUs as resolved here (builtin: ones already built)
            native = native_builtin(comp.fmu) if getattr(args, "native", False) else comp.fmu
            comp.fmu = str(builtin_fmu(native.split(":", 1)[1]) if native != comp.fmu
                           else system.component(comp.name).path)
        path = export_ssp(scenario, args.output)
    print(f"wrote {path}")
    return EXIT_OK


def _range(var: Any) -> str:
    """Declared range of a variable for ``inspect``: ``[0, 10]``, ``{a, b}``, ``+ 2 rules``."""
    if var.items:
        text = "{" + ", ".join(f"{n}={v}" for n, v in var.items) + "}"
    elif var.choices:
        text = "{" + ", ".join(var.choices) + "}"
    elif var.min is None and var.max is None:
        text = ""
    else:
        lo = "(-inf" if var.min is None else f"[{var.min:g}"
        hi = "inf)" if var.max is None else f"{var.max:g}]"
        text = f"{lo}, {hi}"
    if var.rules:
        text += f" + {len(var.rules)} rule{'s' if len(var.rules) > 1 else ''}"
    return text.strip()


def inspect_lines(fmu: Path) -> list[str]:
    """Header and variable table of an FMU's modelDescription (through :func:`cosim.description.describe`)."""
    from cosim.description import describe

    desc = describe(fmu)
    md = desc.model_description
    kinds = [k for k, v in (("co-simulation", md.coSimulation), ("model exchange", md.modelExchange)) if v]
    lines = [f"{md.modelName}  (FMI {md.fmiVersion}, {', '.join(kinds) or 'no interface'})",
             f"  guid {md.guid}; generated by {md.generationTool or 'unknown tool'}"]
    if md.description:
        lines.append(f"  {md.description}")
    header = ("name", "causality", "variability", "type", "unit", "start", "range", "description")
    rows = [header]
    for v in desc.variables.values():
        rows.append((v.name, v.causality, v.variability, v.fmi_type or v.type, v.unit or "",  # FMI 3.0: Float64 ...
                     "" if v.start is None else str(v.start), _range(v), v.description or ""))
    widths = [max(len(r[i]) for r in rows) for i in range(len(header) - 1)]
    for row in rows:
        lines.append("  ".join(cell.ljust(w) for cell, w in zip(row[:-1], widths)) + "  " + row[-1])
    return lines


def _inspect_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("fmu", help="an .fmu file, or builtin:NAME")
    p.add_argument("--fmpy", action="store_true", help="FMPy's own summary (fmpy.dump) after the table")


@command("inspect", "list the variables of an FMU (causality, units, defaults, declared ranges)",
         configure=_inspect_args)
def cmd_inspect(args: argparse.Namespace) -> int:
    """``inspect FMU``."""
    from cosim.errors import FMUError

    from cosim.scenario import fmu_scheme
    from elevator_cosim.resolver import fmu_resolver

    path = fmu_resolver(args.fmu, Path.cwd()) if fmu_scheme(args.fmu) else Path(args.fmu)
    if not path.exists():
        raise CliError(f"no such FMU: {path}")
    try:
        lines = inspect_lines(path)
    except FMUError as exc:
        raise CliError(exc.detail) from exc
    for line in lines:
        print(line)
    if args.fmpy:
        import fmpy

        sys.stdout.flush()
        fmpy.dump(str(path))
    return EXIT_OK


def _build_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, default=None, help="output folder (default: where builtin: FMUs are read)")
    p.add_argument("--fmi-version", type=int, choices=(2, 3), default=2,
                   help="FMI 2.0 (default) or FMI 3.0 co-simulation FMUs, from the same models")
    p.add_argument("--native", action="store_true",
                   help="the native C builds (<Name>_native.fmu: Linux, Windows, macOS, ARM; no Python needed)")


@command("build-fmus", "build AeroLoad, RailExcitation, ElevatorDynamics (prints the folder)",
         configure=_build_args)
def cmd_build_fmus(args: argparse.Namespace) -> int:
    """``build-fmus [--out DIR] [--fmi-version {2,3}] [--native]``."""
    from fmus.build import build_all
    from fmus.native_build import build_all_native
    from elevator_cosim.resolver import build_dir

    version = getattr(args, "fmi_version", 2)
    out = args.out.absolute() if args.out is not None else build_dir(version)  # relative: the current directory
    if out.exists() and not out.is_dir():
        raise CliError(f"--out {out}: is a file, not a folder")
    native = getattr(args, "native", False)
    sys.stderr.write(f"elevator-cosim: building the {'native ' if native else ''}FMI {version}.0 FMUs into {out}\n")
    if native:
        from fmus.wrapper import BuildError

        try:
            result = build_all_native(out, fmi_version=version)
        except BuildError as exc:  # no compiler, a failing cross compile: one message, no traceback
            raise CliError(f"building the native FMUs failed: {exc}") from exc
    else:
        result = build_all(out) if version == 2 else build_all(out, fmi_version=version)
    print(f"FMUs in {out}")
    for path in (result.values() if isinstance(result, dict) else (result or [])):
        print(f"  {path}")
    return EXIT_OK


# --------------------------------------------------------------------------- parser and main


def build_parser() -> argparse.ArgumentParser:
    """The argparse parser of ``elevator-cosim`` (every registered :class:`Command`)."""
    import importlib

    for module in COMMAND_MODULES:
        importlib.import_module(module)
    parser = argparse.ArgumentParser(prog="elevator-cosim",
                                     description="FMI 2.0 co-simulation of elevator horizontal ride vibration")
    parser.add_argument("--debug", action="store_true", help="debug logging and tracebacks on errors")
    # SUPPRESS: a subcommand's default must not overwrite "--debug" given before the subcommand.
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help="debug logging and tracebacks on errors")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for cmd in COMMANDS.values():
        p = sub.add_parser(cmd.name, parents=[common], help=cmd.help, description=cmd.help)
        if cmd.configure is not None:
            cmd.configure(p)
        p.set_defaults(func=cmd.handler)
    return parser


class _StderrHandler(logging.StreamHandler):
    """Writes to whatever ``sys.stderr`` is at emit time (it may be replaced after setup)."""

    def __init__(self) -> None:
        super().__init__(sys.stderr)

    @property  # type: ignore[override]
    def stream(self) -> Any:
        return sys.stderr

    @stream.setter
    def stream(self, value: Any) -> None:
        pass


def _configure_logging(debug: bool) -> None:
    root = logging.getLogger()
    handler = next((h for h in root.handlers if isinstance(h, _StderrHandler)), None)
    if handler is None:
        handler = _StderrHandler()
        handler.setFormatter(logging.Formatter("%(levelname)s: %(name)s: %(message)s"))
        root.addHandler(handler)
    # Without --debug, errors reach the user once, as the final one-line message (the
    # master puts the FMU's own last message into it); the log shows warnings only.
    handler.filters.clear()
    if not debug:
        handler.addFilter(lambda record: record.levelno < logging.ERROR)
    root.setLevel(logging.DEBUG if debug else logging.WARNING)


def _exit_code(exc: BaseException) -> int:
    # imports nothing: a Ctrl-C that cut an import short must not make this import it again
    # (a half-imported pandas then fails with an AttributeError instead of exiting 130)
    if isinstance(exc, CliError):
        return exc.code
    if isinstance(exc, KeyboardInterrupt):
        return EXIT_TERMINATED if getattr(exc, "signum", signal.SIGINT) == signal.SIGTERM else EXIT_INTERRUPTED
    errors = sys.modules.get("cosim.errors")
    if isinstance(exc, subprocess.CalledProcessError) or (errors is not None and isinstance(exc, errors.CosimError)):
        return EXIT_RUN_FAILED
    return EXIT_BAD_INPUT


def _announce_builds() -> None:
    from elevator_cosim import resolver

    resolver.notify = lambda message: sys.stderr.write(f"elevator-cosim: {message}\n")


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``elevator-cosim`` console script; returns the exit status (see the module doc)."""
    from cosim.errors import CosimError

    global _exit_without_teardown
    parser = build_parser()
    args = parser.parse_args(argv)
    _exit_without_teardown = not COMMANDS[args.command].teardown
    _configure_logging(args.debug)
    _announce_builds()
    try:
        return args.func(args)
    except (CliError, CosimError, OSError, ValueError, ImportError,
            subprocess.CalledProcessError, KeyboardInterrupt) as exc:
        if args.debug:
            raise
        message = str(exc) if _is_scenario_error(exc) else one_line(exc)
        if isinstance(exc, ImportError):
            message = f"a required module is missing: {message}"
        elif isinstance(exc, KeyboardInterrupt) and not isinstance(exc, CliError):
            message = "terminated" if _exit_code(exc) == EXIT_TERMINATED else "interrupted"
        sys.stderr.write(f"elevator-cosim: error: {message}\n")
        return _exit_code(exc)
    except Exception as exc:  # noqa: BLE001 -- a CLI user gets one line, never a traceback
        if args.debug:
            raise
        sys.stderr.write(f"elevator-cosim: internal error: {type(exc).__name__}: {one_line(exc)} "
                         f"-- please report it ({REPORT_URL}) with the output of --debug\n")
        return EXIT_INTERNAL


def _is_scenario_error(exc: BaseException) -> bool:
    """Whether ``exc`` is a :class:`cosim.scenario.ScenarioError` (its message lists every problem, a line
    each). Only a command that loaded :mod:`cosim.scenario` can raise one: the check does not import it
    (0.4 s, which ``paper --monolithic`` never needs)."""
    scenario = sys.modules.get("cosim.scenario")
    return scenario is not None and isinstance(exc, scenario.ScenarioError)


class Terminated(KeyboardInterrupt):
    """SIGTERM before a run handles signals itself (start-up): exits 143 as Ctrl-C exits 130."""

    signum = signal.SIGTERM


def _terminated(signum: int, frame: Any) -> None:
    raise Terminated("terminated")


def console_main() -> None:
    """Console-script wrapper of :func:`main`: its exit code; Ctrl-C (130) or SIGTERM (143) at any
    moment of start-up (imports, argument parsing) one line, never a traceback."""
    signal.signal(signal.SIGTERM, _terminated)
    code: int | None = None
    for _ in range(_EXIT_ATTEMPTS):  # each pass survives one more signal on the way out
        try:
            if code is None:
                try:
                    code = main()
                except KeyboardInterrupt as exc:  # before main's own handling (imports, argument parsing)
                    code = _exit_code(exc)
                    sys.stderr.write(f"elevator-cosim: error: "
                                     f"{'terminated' if code == EXIT_TERMINATED else 'interrupted'}\n")
            exit_quietly(code)
        except KeyboardInterrupt as exc:  # between main's return and exit_quietly's ignoring the signals
            if code is None:
                code = _exit_code(exc)
    exit_quietly(code if code is not None else EXIT_INTERRUPTED)


#: signals console_main outlasts before it exits with the code it has (a user cannot type more)
_EXIT_ATTEMPTS = 100


def exit_quietly(code: int) -> None:
    """``sys.exit(code)`` with SIGINT and SIGTERM ignored: the interpreter's shutdown puts back the
    default actions, and a Ctrl-C then would kill the process by the signal instead of this code.
    After a command registered with ``teardown=False``: ``os._exit(code)`` once the output is flushed."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)
    if _exit_without_teardown:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):  # a closed pipe (``| head``) or stream: nothing more to say
                pass
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    console_main()
