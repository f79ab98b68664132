"""``elevator-cosim`` command line: run, validate, export-ssp, inspect, build-fmus, paper, sweep, ride-quality.

Every expected failure ends in one line on stderr and an exit code: 2 for bad
input (scenario, file, value), 1 for a failed run (results up to the failure
are still written), 130 for Ctrl-C. ``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime as _dt
import hashlib
import json
import logging
import platform
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

log = logging.getLogger(__name__)

EXIT_OK, EXIT_RUN_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130
PACKAGES = ("numpy", "scipy", "pandas", "fmpy", "pythonfmu", "elevator-cosim")
PEAK_VARIABLES = ("a_cx", "a_cy", "alpha_y")


class CliError(Exception):
    """A user-facing failure: ``message`` is printed, ``code`` is the exit status."""

    def __init__(self, message: str, code: int = EXIT_BAD_INPUT) -> None:
        super().__init__(message)
        self.code = code


# --------------------------------------------------------------------------- scenario loading


@contextlib.contextmanager
def open_scenario(path: str | Path, overrides: Sequence[str] = ()) -> Iterator[Any]:
    """Load, override and fully validate a scenario (``.toml``, or ``.ssp`` extracted to a temp dir).

    Yields
    ------
    Scenario
        Validated (phase a and b). For an ``.ssp`` the extracted FMUs live until the block exits.
    """
    from cosim.scenario import apply_overrides, load_scenario, validate_scenario

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no such scenario file: {path}")
    with contextlib.ExitStack() as stack:
        if path.suffix.lower() == ".ssp":
            from cosim.ssp import import_ssp

            folder = stack.enter_context(tempfile.TemporaryDirectory(prefix="elevator-cosim-ssp-"))
            scenario = import_ssp(path, extract_dir=Path(folder))
        else:
            scenario = load_scenario(path)
        if overrides:
            scenario = apply_overrides(scenario, overrides)
        yield validate_scenario(scenario)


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


def _fmu_records(scenario: Any) -> tuple[dict[str, Any], dict[str, Any]]:
    """Per component: FMU path and hash; and every seed-like parameter (set or default)."""
    from cosim.scenario import read_description, resolve_fmu

    fmus: dict[str, Any] = {}
    seeds: dict[str, Any] = {}
    for comp in scenario.components:
        path = resolve_fmu(scenario, comp).resolve()
        fmus[comp.name] = {"fmu": comp.fmu, "path": str(path), "sha256": sha256_of(path)}
        for var in read_description(path).modelVariables:
            if "seed" in var.name.lower() and var.causality == "parameter":
                seeds[f"{comp.name}.{var.name}"] = comp.parameters.get(var.name, _start(var))
    return fmus, seeds


def _start(var: Any) -> Any:
    if var.start is None:
        return None
    with contextlib.suppress(ValueError):
        return int(var.start) if var.type in ("Integer", "Enumeration") else float(var.start)
    return var.start


def build_manifest(scenario: Any, source: Path, wall_time: float, status: str, rows: int,
                   overrides: Sequence[str]) -> dict[str, Any]:
    """The manifest.json content of a run (see ``docs/scenario-format.md``)."""
    fmus, seeds = _fmu_records(scenario)
    exp = scenario.experiment
    return {
        "scenario": scenario.name,
        "source": str(Path(source).resolve()),
        "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "status": status,
        "wall_time_s": round(wall_time, 6),
        "rows": rows,
        "experiment": {"start": exp.start, "stop": exp.stop, "step": exp.step, "algorithm": exp.algorithm,
                       "extrapolation": exp.extrapolation,
                       "steps": int(round((exp.stop - exp.start) / exp.step))},
        "overrides": list(overrides),
        "fmus": fmus,
        "seeds": seeds,
        "versions": package_versions(),
        "platform": platform.platform(),
    }


def write_results(df: Any, out_dir: Path) -> Path:
    """Write ``results.csv`` with ``time`` first, then ``component.variable`` columns."""
    if df is None:
        return out_dir / "results.csv"
    if "time" not in df.columns:
        df = df.reset_index()
        df = df.rename(columns={df.columns[0]: "time"})
    cols = ["time"] + [c for c in df.columns if c != "time"]
    path = out_dir / "results.csv"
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


# --------------------------------------------------------------------------- run


@dataclass
class RunOutcome:
    """What one ``run`` produced."""

    out_dir: Path
    results: Any
    wall_time: float
    error: BaseException | None = None
    summary: list[str] = field(default_factory=list)


class _Progress:
    """``progress(step, total)`` callback drawing a tqdm bar on stderr."""

    def __init__(self, enabled: bool) -> None:
        self.bar = None
        self.enabled = enabled

    def __call__(self, step: int, total: int) -> None:
        if not self.enabled:
            return
        if self.bar is None:
            from tqdm import tqdm

            self.bar = tqdm(total=total, unit="step", file=sys.stderr, dynamic_ncols=True, leave=False)
        self.bar.update(step - self.bar.n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def execute(scenario: Any, progress: Callable[[int, int], None] | None) -> tuple[Any, BaseException | None]:
    """Run through :class:`cosim.execution.Execution`; return (results, error or None).

    A failed or interrupted run returns the partial results attached to the
    exception (``exc.results``) so they can still be written.
    """
    from cosim.errors import CosimError
    from cosim.execution import Execution

    try:
        with Execution(scenario) as execution:
            try:
                return execution.run(progress=progress), None
            except (CosimError, KeyboardInterrupt) as exc:
                partial = getattr(exc, "results", None)
                return (execution.results() if partial is None else partial), exc
    except CosimError as exc:  # failed before the first step: nothing recorded
        return getattr(exc, "results", None), exc


def run_scenario(path: Path, out_dir: Path | None, overrides: Sequence[str], show_progress: bool) -> RunOutcome:
    """Load, validate, run and write ``results.csv``, ``scenario.toml``, ``manifest.json``."""
    from cosim.scenario import resolved_scenario_toml

    with open_scenario(path, overrides) as scenario:
        out = out_dir if out_dir is not None else Path("results") / scenario.name
        out.mkdir(parents=True, exist_ok=True)
        (out / "scenario.toml").write_text(resolved_scenario_toml(scenario), encoding="utf-8")
        progress = _Progress(show_progress)
        t0 = time.perf_counter()
        try:
            results, error = execute(scenario, progress)
        finally:
            progress.close()
        wall = time.perf_counter() - t0
        write_results(results, out)
        if error is None:
            status = "ok"
        elif isinstance(error, KeyboardInterrupt):
            status = "interrupted"
        else:
            status = f"failed: {_one_line(error)}"
        rows = 0 if results is None else len(results)
        manifest = build_manifest(scenario, path, wall, status, rows, overrides)
        (out / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n", encoding="utf-8")
    return RunOutcome(out, results, wall, error, summarize(results))


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip() or type(exc).__name__
    return " ".join(text.split())


def cmd_run(args: argparse.Namespace) -> int:
    """``run SCENARIO``."""
    show = not args.no_progress and sys.stderr.isatty()
    outcome = run_scenario(Path(args.scenario), args.output, args.set or [], show)
    print(f"results in {outcome.out_dir} ({0 if outcome.results is None else len(outcome.results)} rows, "
          f"{outcome.wall_time:.3f} s wall)")
    if not args.no_plot and outcome.results is not None:
        from cosim.plots import plot_run

        figure = plot_run(outcome.results, outcome.out_dir / "results.png")
        if figure is not None:
            print(f"  figure: {figure}")
    for line in outcome.summary:
        print("  " + line)
    if isinstance(outcome.error, KeyboardInterrupt):
        raise CliError("interrupted; results up to the interruption are written", EXIT_INTERRUPTED)
    if outcome.error is not None:
        raise CliError(f"run failed: {_one_line(outcome.error)} (results up to the failure are in "
                       f"{outcome.out_dir})", EXIT_RUN_FAILED) from outcome.error
    return EXIT_OK


# --------------------------------------------------------------------------- other commands


def cmd_validate(args: argparse.Namespace) -> int:
    """``validate SCENARIO``: both validation phases, no run."""
    with open_scenario(Path(args.scenario), args.set or []) as sc:
        exp = sc.experiment
        steps = int(round((exp.stop - exp.start) / exp.step))
        print(f"OK: {sc.name}: {len(sc.components)} components, {len(sc.connections)} connections, "
              f"{steps} steps of {exp.step:g} s ({exp.algorithm}), {len(sc.outputs.variables)} outputs, "
              f"{len(sc.events)} events")
    return EXIT_OK


def cmd_export_ssp(args: argparse.Namespace) -> int:
    """``export-ssp SCENARIO -o system.ssp``."""
    from cosim.ssp import export_ssp

    with open_scenario(Path(args.scenario), args.set or []) as sc:
        path = export_ssp(sc, args.output)
    print(f"wrote {path}")
    return EXIT_OK


def inspect_lines(fmu: Path) -> list[str]:
    """Header and variable table of an FMU's modelDescription."""
    from cosim.scenario import read_description

    md = read_description(fmu)
    kinds = [k for k, v in (("co-simulation", md.coSimulation), ("model exchange", md.modelExchange)) if v]
    lines = [f"{md.modelName}  (FMI {md.fmiVersion}, {', '.join(kinds) or 'no interface'})",
             f"  guid {md.guid}; generated by {md.generationTool or 'unknown tool'}"]
    if md.description:
        lines.append(f"  {md.description}")
    header = ("name", "causality", "variability", "type", "unit", "start", "description")
    rows = [header]
    for v in md.modelVariables:
        unit = v.unit or (v.declaredType.unit if v.declaredType is not None and v.declaredType.unit else "")
        rows.append((v.name, v.causality or "", v.variability or "", v.type, unit or "",
                     "" if v.start is None else str(v.start), v.description or ""))
    widths = [max(len(r[i]) for r in rows) for i in range(len(header) - 1)]
    for row in rows:
        lines.append("  ".join(cell.ljust(w) for cell, w in zip(row[:-1], widths)) + "  " + row[-1])
    return lines


def cmd_inspect(args: argparse.Namespace) -> int:
    """``inspect FMU``."""
    path = Path(args.fmu)
    if not path.exists():
        raise FileNotFoundError(f"no such FMU: {path}")
    for line in inspect_lines(path):
        print(line)
    return EXIT_OK


def cmd_build_fmus(args: argparse.Namespace) -> int:
    """``build-fmus [--out DIR]``."""
    from fmus.build import build_all

    result = build_all(args.out) if args.out is not None else build_all()
    paths = result.values() if isinstance(result, dict) else (result or [])
    for path in paths:
        print(path)
    return EXIT_OK


# --------------------------------------------------------------------------- parser and main


def build_parser() -> argparse.ArgumentParser:
    """The argparse parser of ``elevator-cosim``."""
    parser = argparse.ArgumentParser(prog="elevator-cosim",
                                     description="FMI 2.0 co-simulation of elevator horizontal ride vibration")
    parser.add_argument("--debug", action="store_true", help="debug logging and tracebacks on errors")
    # SUPPRESS: a subcommand's default must not overwrite "--debug" given before the subcommand.
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help="debug logging and tracebacks on errors")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def scenario_cmd(name: str, help_text: str) -> argparse.ArgumentParser:
        p = sub.add_parser(name, parents=[common], help=help_text, description=help_text)
        p.add_argument("scenario", help="scenario .toml (or .ssp for run/validate)")
        p.add_argument("--set", action="append", metavar="COMP.VAR=VALUE",
                       help="override a parameter (or experiment.FIELD); repeatable")
        return p

    p = scenario_cmd("run", "run a scenario and write results.csv, scenario.toml, manifest.json")
    p.add_argument("-o", "--output", type=Path, default=None, help="output folder (default results/<name>)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-plot", action="store_true", help="do not draw results.png")
    p.set_defaults(func=cmd_run)
    scenario_cmd("validate", "check a scenario (data and FMU interfaces) without running it").set_defaults(
        func=cmd_validate)
    p = scenario_cmd("export-ssp", "write the scenario as an SSP 1.0 archive with its FMUs")
    p.add_argument("-o", "--output", type=Path, required=True, help="the .ssp file to write")
    p.set_defaults(func=cmd_export_ssp)
    p = sub.add_parser("inspect", parents=[common], help="list the variables of an FMU")
    p.add_argument("fmu", help="an .fmu file")
    p.set_defaults(func=cmd_inspect)
    p = sub.add_parser("build-fmus", parents=[common], help="build AeroLoad, RailExcitation, ElevatorDynamics")
    p.add_argument("--out", type=Path, default=None, help="output folder (default: the build folder)")
    p.set_defaults(func=cmd_build_fmus)
    # study commands (elevator_cosim): paper ensemble, sweeps on the run engine, ride quality of any CSV
    from elevator_cosim.commands import add_paper_parser, add_sweep_parser
    from elevator_cosim.ride_quality import add_ride_quality_parser

    for add in (add_paper_parser, add_sweep_parser, add_ride_quality_parser):
        add(sub, [common])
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
    from cosim.errors import CosimError

    if isinstance(exc, CliError):
        return exc.code
    if isinstance(exc, KeyboardInterrupt):
        return EXIT_INTERRUPTED
    if isinstance(exc, (CosimError, subprocess.CalledProcessError)):
        return EXIT_RUN_FAILED
    return EXIT_BAD_INPUT


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``elevator-cosim`` console script; returns the exit status."""
    from cosim.errors import CosimError
    from cosim.scenario import ScenarioError

    parser = build_parser()
    args = parser.parse_args(argv)
    _configure_logging(args.debug)
    try:
        return args.func(args)
    except (CliError, ScenarioError, CosimError, FileNotFoundError, OSError, ValueError, ImportError,
            subprocess.CalledProcessError, KeyboardInterrupt) as exc:
        if args.debug:
            raise
        message = str(exc) if isinstance(exc, ScenarioError) else _one_line(exc)
        if isinstance(exc, ImportError):
            message = f"a required module is missing: {message}"
        sys.stderr.write(f"elevator-cosim: error: {message}\n")
        return _exit_code(exc)
    except Exception as exc:  # noqa: BLE001 -- a CLI user gets one line, never a traceback
        if args.debug:
            raise
        sys.stderr.write(f"elevator-cosim: internal error: {type(exc).__name__}: {_one_line(exc)} "
                         "(run with --debug for the traceback)\n")
        return 1


def console_main() -> None:
    """Console-script wrapper of :func:`main` that exits safely after loading FMUs."""
    from cosim.hostexit import flush_and_exit

    flush_and_exit(main())


if __name__ == "__main__":
    console_main()
