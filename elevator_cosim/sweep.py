"""Parameter sweeps and Monte Carlo of any scenario on the run engine.

A sweep file (TOML) names a base scenario, fixed settings, the varied
parameters and the metrics to keep::

    scenario = "paper_timevarying"        # a shipped scenario name or a .toml path (relative to this file)
    combine = "factorial"                 # or "zip": the i-th values of every list together

    [set]                                 # fixed overrides, as with `run --set`
    "experiment.stop" = 5.0

    [vary]
    "aero.C_hx" = [0.0, 1.2, 2.4]         # a list
    "dyn.F_pre" = {start = 30, stop = 50, num = 3}   # a range (end points included)
    "rail.seed" = {seeds = "0:10"}        # seeds A:B (B excluded)

    [metrics]
    signals = ["a_cx", "alpha_y"]         # column names, or their part after "component."
    statistics = ["max_abs", "rms"]       # max_abs, rms, mean_abs, peak_to_peak, min, max, mean
    ride = ["a_cx"]                       # W_d ride figures of these accelerations
    speed = "v"                           # speed column for the constant-speed window

One row per combination goes to ``runs.csv`` as it finishes (``--resume`` runs
only what is missing; a failed run is a row with its ``error``).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from components.metrics import RESPONSE_NAMES
from elevator_cosim.engine import KNOWN_STATISTICS, STATISTICS, RunSpec

COMBINE = ("factorial", "zip")


@dataclass(frozen=True)
class Sweep:
    """A parsed sweep: base scenario, fixed overrides, varied values and metrics."""

    scenario: Path
    fixed: tuple[str, ...]
    varied: dict[str, list[Any]]
    combine: str = "factorial"
    signals: tuple[str, ...] = RESPONSE_NAMES
    statistics: tuple[str, ...] = STATISTICS
    ride: tuple[str, ...] = ()
    speed: str | None = None

    def combinations(self) -> list[dict[str, Any]]:
        """Every ``{parameter: value}`` of the sweep, in order."""
        names = list(self.varied)
        if self.combine == "zip":
            lengths = {len(v) for v in self.varied.values()}
            if len(lengths) > 1:
                raise ValueError(f"combine = 'zip' needs lists of one length, got {sorted(lengths)}")
            return [dict(zip(names, values)) for values in zip(*self.varied.values())]
        return [dict(zip(names, values)) for values in itertools.product(*self.varied.values())]

    def specs(self) -> list[RunSpec]:
        """One :class:`RunSpec` per combination."""
        specs = []
        for combo in self.combinations():
            overrides = self.fixed + tuple(f"{k}={_literal(v)}" for k, v in combo.items())
            specs.append(RunSpec(labels=tuple(combo.items()), scenario=str(self.scenario), overrides=overrides,
                                 signals=self.signals, statistics=self.statistics, ride=self.ride,
                                 speed=self.speed))
        return specs


def _literal(value: Any) -> str:
    return repr(value) if isinstance(value, float) else str(value)


def expand_values(name: str, spec: Any) -> list[Any]:
    """A ``[vary]`` entry -> its list of values (a list, ``{start, stop, num}`` or ``{seeds = "A:B"}``)."""
    if isinstance(spec, list):
        values = spec
    elif isinstance(spec, dict) and set(spec) == {"seeds"}:
        from elevator_cosim.paper_study import parse_seeds

        values = parse_seeds(str(spec["seeds"]))
    elif isinstance(spec, dict) and set(spec) == {"start", "stop", "num"}:
        num = spec["num"]
        if not isinstance(num, int) or num < 1:
            raise ValueError(f"vary.{name}.num: must be an integer >= 1, got {num!r}")
        values = [float(x) for x in np.linspace(float(spec["start"]), float(spec["stop"]), num)]
    else:
        raise ValueError(f"vary.{name}: expected a list, {{start, stop, num}} or {{seeds = \"A:B\"}}, got {spec!r}")
    if not values:
        raise ValueError(f"vary.{name}: no values")
    return values


def load_sweep(path: str | Path) -> Sweep:
    """Read and check a sweep file (``ValueError`` naming the bad field)."""
    from cosim.scenario import tomllib
    from elevator_cosim.resolver import shipped_scenario

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no such sweep file: {path}")
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    unknown = set(data) - {"scenario", "combine", "set", "vary", "metrics"}
    if unknown:
        raise ValueError(f"{path}: unknown field(s) {', '.join(sorted(unknown))}")
    if "scenario" not in data:
        raise ValueError(f"{path}: scenario: missing (a shipped scenario name or a .toml path)")
    scenario = Path(str(data["scenario"]))
    if scenario.suffix != ".toml":
        scenario = shipped_scenario(str(data["scenario"]))
    elif not scenario.is_absolute():
        scenario = path.parent / scenario
    combine = data.get("combine", "factorial")
    if combine not in COMBINE:
        raise ValueError(f"{path}: combine: must be one of {COMBINE}, got {combine!r}")
    vary = data.get("vary", {})
    if not vary:
        raise ValueError(f"{path}: vary: give at least one parameter to vary")
    metrics = data.get("metrics", {})
    bad = set(metrics) - {"signals", "statistics", "ride", "speed"}
    if bad:
        raise ValueError(f"{path}: metrics: unknown field(s) {', '.join(sorted(bad))}")
    statistics = tuple(metrics.get("statistics", STATISTICS))
    wrong = [s for s in statistics if s not in KNOWN_STATISTICS]
    if wrong:
        raise ValueError(f"{path}: metrics.statistics: unknown {wrong[0]!r} (known: {', '.join(KNOWN_STATISTICS)})")
    fixed = tuple(f"{k}={_literal(v)}" for k, v in data.get("set", {}).items())
    return Sweep(scenario, fixed, {k: expand_values(k, v) for k, v in vary.items()}, combine,
                 tuple(metrics.get("signals", RESPONSE_NAMES)), statistics, tuple(metrics.get("ride", ())),
                 metrics.get("speed"))


def parameter_sweep(parameter: str, values: Sequence[float], stop: float, step: float) -> Sweep:
    """The classic sweep: the paper's fixed vs time-varying comparison over one parameter.

    ``parameter`` is ``C_hx`` or an ``ElevatorDynamics`` structural parameter; both
    stiffness modes run for every value (``dyn.stiffness_mode`` 0 and 1).
    """
    from components.params import DEFAULT_PARAMS
    from elevator_cosim.resolver import shipped_scenario

    if parameter != "C_hx" and parameter not in DEFAULT_PARAMS.as_dict():
        raise ValueError(f"unknown sweep parameter {parameter!r} (C_hx or one of {', '.join(DEFAULT_PARAMS.as_dict())})")
    name = "aero.C_hx" if parameter == "C_hx" else f"dyn.{parameter}"
    signals = RESPONSE_NAMES + tuple(f"k_c{i}" for i in range(1, 13))
    return Sweep(shipped_scenario("paper_timevarying"), (f"experiment.stop={stop!r}", f"experiment.step={step!r}"),
                 {name: [float(v) for v in values], "dyn.stiffness_mode": [0, 1]}, "factorial", signals,
                 ("max_abs", "rms", "min", "max"))


def comparison_table(runs: "Any", parameter_column: str) -> "Any":
    """Per value of the classic sweep: % change of max |.| (mode 1 vs 0) and the k_c range of mode 1."""
    import pandas as pd

    ok = runs[runs["error"].fillna("").astype(str) == ""]
    rows = {}
    for value, group in ok.groupby(parameter_column, sort=True):
        by_mode = group.set_index("dyn.stiffness_mode")
        if not {0, 1} <= set(by_mode.index):
            continue
        fixed, varying = by_mode.loc[0], by_mode.loc[1]
        row = {f"max_abs_change_pct_{s}": 100.0 * (varying[f"{s}.max_abs"] - fixed[f"{s}.max_abs"])
               / fixed[f"{s}.max_abs"] for s in RESPONSE_NAMES}
        row["k_c_min"] = min(varying[f"k_c{i}.min"] for i in range(1, 13))
        row["k_c_max"] = max(varying[f"k_c{i}.max"] for i in range(1, 13))
        rows[value] = row
    frame = pd.DataFrame.from_dict(rows, orient="index")
    frame.index.name = parameter_column.split(".", 1)[1]
    return frame


# --------------------------------------------------------------------------- the monolithic path


@dataclass(frozen=True)
class MonolithicSweepTask:
    """Values of a classic sweep's parameter run by one batch of :func:`components.ensemble.run_ensemble_sets`."""

    parameter: str                 # the scenario name, e.g. "aero.C_hx" or "dyn.k_s"
    values: tuple[float, ...]
    seed: int
    stop: float
    step: float
    signals: tuple[str, ...]
    statistics: tuple[str, ...]


def run_monolithic_task(task: MonolithicSweepTask) -> list[dict[str, Any]]:
    """Rows (as the co-simulation sweep's) of one task: both stiffness modes of every value."""
    import time

    from components.ensemble import run_ensemble_sets
    from elevator_cosim.paper_study import VARIANTS

    t0 = time.perf_counter()
    configs = [VARIANTS["ours"].config(task.stop, task.step, {task.parameter: v}) for v in task.values]
    try:
        res = run_ensemble_sets(configs, [task.seed], ("fixed", "quasi_static"), signals=task.signals,
                                statistics=task.statistics)
    except Exception as exc:  # noqa: BLE001 -- the batch fails as rows; other batches go on
        error = f"{type(exc).__name__}: {' '.join(str(exc).split())}"
        return [{task.parameter: v, "dyn.stiffness_mode": m, "error": error} for v in task.values for m in (0, 1)]
    wall = (time.perf_counter() - t0) / len(res.stats)
    rows = []
    for rec in res.stats.to_dict("records"):
        row = {task.parameter: task.values[int(rec["set"])], "dyn.stiffness_mode": int(rec["stiffness_mode"] != "fixed")}
        row.update({k: v for k, v in rec.items() if "." in k})
        rows.append({**row, "error": "", "wall_time_s": round(wall, 6)})
    return rows


def run_monolithic_sweep(sweep: Sweep, store: Any, engine: Any, progress: Any = None) -> int:
    """Run the classic sweep's missing values on the batched runner (``engine``: in-process or Dask),
    appending rows to ``store``; the number of values run."""
    parameter = next(iter(sweep.varied))
    done = store.done_keys()
    todo = [float(v) for v in sweep.varied[parameter]
            if not {(str(float(v)), "0"), (str(float(v)), "1")} <= done]
    from elevator_cosim.engine import parallel_lanes

    tasks = monolithic_tasks(sweep, todo, parallel_lanes(engine))
    count = 0
    if progress is not None:
        progress(0, 2 * len(todo))
    for task, rows in engine.map(run_monolithic_task, tasks):
        if isinstance(rows, BaseException):  # the task was lost (a worker died)
            error = f"task lost: {type(rows).__name__}: {' '.join(str(rows).split())}"
            rows = [{parameter: v, "dyn.stiffness_mode": m, "error": error} for v in task.values for m in (0, 1)]
        for row in rows:
            store.append(row)
        count += len(rows)
        if progress is not None:
            progress(count, 2 * len(todo))
    return len(todo)


def monolithic_tasks(sweep: Sweep, values: Sequence[float], workers: int) -> list[MonolithicSweepTask]:
    """``values`` of the classic sweep as batches (one; or ``2 workers`` to share among Dask workers or
    engine threads)."""
    from cosim.scenario import load_scenario

    parameter = next(iter(sweep.varied))
    scenario = load_scenario(sweep.scenario)
    rail = next(c for c in scenario.components if c.name == "rail")
    seed = int(dict(rail.parameters).get("seed", 0))
    fixed = dict(item.split("=", 1) for item in sweep.fixed)
    parts = max(1, min(2 * workers, len(values))) if workers else 1
    return [MonolithicSweepTask(parameter, tuple(float(v) for v in part), seed, float(fixed["experiment.stop"]),
                                float(fixed["experiment.step"]), sweep.signals, sweep.statistics)
            for part in np.array_split(np.array(values), parts) if len(part)]
