"""Global sensitivity of the paper comparison: Sobol and delta indices over the assumed parameters.

The paper's structural parameters (its Table 3) and aero coefficients (Table 2) are
lost, so ours are assumed (:data:`components.params.PARAM_INFO`). This study asks
which of them drive the answer: each parameter set of a Saltelli design (SALib's
Sobol' sequence, ``N (D + 2)`` sets for ``D`` parameters) runs both cases of the
paper comparison, paired (the same rail seeds for ``fixed`` and ``time_varying``),
and SALib's Sobol analysis gives first-order and total indices of every case's
peaks, of their % changes and of their absolute changes (time-varying minus fixed
peak: no near-zero denominator). Beside it, SALib's moment-independent delta
(Borgonovo 2007, estimated from the given data as Plischke et al. 2013) holds where
Sobol's variance decomposition does not: an output with heavy tails (a ratio with a
denominator near 0) has Sobol intervals wider than the indices, reported as
unresolved, while delta depends on the whole output distribution, not its variance.

Parameters are named as scenario parameters (``run --set`` names, ``dyn.k_s``,
``aero.C_hx``, ``rail.sigma``), so every sample is one ``run`` of the shipped paper
scenarios with :meth:`elevator_cosim.paper_study.PaperVariant.overrides` of its values.
A sample's row holds, per case, the mean over the seeds of each run metric of
``paper``'s ``runs.csv``, and the mean over the seeds of the paired % changes.
The rail seeds are common to all sets (common random numbers): the outputs are then
deterministic functions of the parameters, as Sobol analysis needs.

Work goes in chunks of sets (one batched run of :func:`components.ensemble.run_ensemble_sets`
each, or co-simulations), in-process or on Dask workers (:class:`elevator_cosim.engine.Engine`);
rows are appended to ``samples.csv`` as chunks finish (``--resume`` runs only missing samples).
"""

from __future__ import annotations

import contextlib
import io
import json
import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import pandas as pd

from components.metrics import RESPONSE_NAMES
from elevator_cosim import paper_study as ps
from elevator_cosim.engine import STATISTICS, Engine, RunStore, parallel_lanes

log = logging.getLogger(__name__)

Progress = Callable[[int, int], None]

#: default ranges of every assumed parameter: name -> (low, high, reasoning). The defaults
#: (components.params, README) lie inside; the paper's own values (F_pre, rho, A, l, sigma) are not varied.
DEFAULT_RANGES: dict[str, tuple[float, float, str]] = {
    "dyn.m_cf": (2200.0, 4600.0, "empty car + frame of a 7 m/s, 1600 kg lift ~2.2-3 t, plus up to the rated load"),
    "dyn.J_x": (2900.0, 6100.0, "the assumed box inertia scaled with the mass range (J ~ m at fixed shape)"),
    "dyn.J_y": (2850.0, 5950.0, "as J_x"),
    "dyn.J_z": (1800.0, 3800.0, "as J_x"),
    "dyn.m_g": (1.5, 5.0, "a 125-200 mm roller (~1 kg) with bearing and lever arm"),
    "dyn.k_s": (5.0e4, 2.0e5, "no source: a factor 2 either side of the assumed spring"),
    "dyn.c_gf": (400.0, 1600.0, "no source: a factor 2 either side of the assumed damper"),
    "dyn.h_1": (1.9, 2.5, "shoes at the top of a 4-5 m car frame, centroid within +-0.3 m of the assumed height"),
    "dyn.h_2": (1.7, 2.3, "as h_1, bottom shoes"),
    "dyn.w_g": (0.95, 1.25, "half the rail gauge of 2.0-2.4 m wide cars"),
    "dyn.R_g": (0.0625, 0.1, "roller diameters 125-200 mm of high-speed roller guides"),
    "dyn.l_g": (0.02, 0.035, "tyre widths 20-35 mm"),
    "dyn.E_r": (5.5e6, 1.0e7, "+-30 %: the paper's k_c (1.28-1.40e5 N/m at 40 N) pins E* l within ~10 % for the "
                              "assumed geometry; wider as R_g and l_g vary too"),
    "dyn.nu_r": (0.45, 0.499, "rubber and polyurethane tyres are nearly incompressible"),
    "aero.C_hx": (0.6, 2.4, "the paper's Table 2 is lost: a factor 2 either side of 1.2 (calibrated 1.157)"),
}
#: samples per task of the monolithic runner: a set costs ~50 ms, so a task takes a second or
#: two (progress and ``--resume`` lose little, Dask's few ms per task do not count) and holds
#: its sets' recorded responses (~1.4 MB per set of the 22 s ride)
SETS_PER_CHUNK = 32
#: columns of a sample row's per-case metrics and paired changes: % of the fixed case's value ...
CHANGE = "change_pct"
#: ... and absolute (time-varying minus fixed, in the metric's unit)
ABS_CHANGE = "change_abs"
#: the sensitivity measures ``--method`` offers
METHODS = ("sobol", "delta")
#: bootstrap resamples of the delta indices' confidence intervals (each costs a density estimate
#: per class and parameter: ~2 s per output at 2048 rows and 15 parameters)
DELTA_RESAMPLES = 10
#: fewer given-data rows give no delta (NaN): too few points per class for a density
DELTA_MIN_ROWS = 64
#: the study's outputs (Sobol indices are computed for each): the peaks of each case and their % changes
PEAK = "max_abs"
#: a % change below this for every set is reported as zero, without Sobol indices: the cases'
#: round-off differences (the compiled step's accelerations carry ~5e-12 of their peak, so an
#: unchanged peak differs by up to ~1e-9 %); a physical change is many orders larger
ROUND_OFF_PCT = 1e-6


def parse_param(text: str) -> tuple[str, float, float]:
    """``"dyn.k_s=5e4:2e5"`` -> ``("dyn.k_s", 5e4, 2e5)`` (``ValueError`` naming ``--param``)."""
    name, eq, rng = text.partition("=")
    low, colon, high = rng.partition(":")
    try:
        lo, hi = float(low), float(high)
    except ValueError:
        lo = hi = math.nan
    if not eq or not colon or not (math.isfinite(lo) and math.isfinite(hi)) or not lo < hi:
        raise ValueError(f"--param {text!r}: expected NAME=LOW:HIGH with LOW < HIGH, e.g. dyn.k_s=5e4:2e5")
    ps.split_settings({name.strip(): lo})  # a name the runner takes, else ValueError
    return name.strip(), lo, hi


@dataclass
class SensitivityPlan:
    """What the study runs: parameters with ranges, the design size, seeds and the ride."""

    bounds: dict[str, tuple[float, float]]
    n: int = 1024
    seeds: Sequence[int] = (0,)
    t_stop: float = 22.0
    dt: float = 1e-3
    variant: str = "ours"
    sampler_seed: int = 0
    samples: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        if not self.bounds:
            raise ValueError("--param: give at least one parameter")
        if self.n < 2 or self.n & (self.n - 1):
            raise ValueError(f"--samples: must be a power of 2 >= 2 (Sobol' sequence), got {self.n}")
        if self.variant not in ps.VARIANTS:
            raise ValueError(f"unknown variant {self.variant!r} (known: {', '.join(ps.VARIANTS)})")
        ps.split_settings({k: lo for k, (lo, _) in self.bounds.items()})
        self.samples = saltelli_samples(self.problem, self.n, self.sampler_seed)

    @property
    def names(self) -> list[str]:
        return list(self.bounds)

    @property
    def problem(self) -> dict[str, Any]:
        """SALib's problem definition."""
        return {"num_vars": len(self.bounds), "names": self.names, "bounds": [list(b) for b in self.bounds.values()]}

    def settings(self, i: int) -> dict[str, float]:
        """Sample ``i``'s parameter values as ``run --set`` settings."""
        return {k: float(v) for k, v in zip(self.names, self.samples[i])}

    def overrides(self, i: int) -> list[str]:
        """``--set`` overrides reproducing sample ``i`` (both paper scenarios; the rail seed is added per run)."""
        return (ps.VARIANTS[self.variant].overrides(self.settings(i))
                + [f"experiment.stop={self.t_stop!r}", f"experiment.step={self.dt!r}"])

    def describe(self) -> dict[str, Any]:
        """The plan as recorded in ``plan.json`` / the manifest (a resume must match it)."""
        return {"parameters": {k: list(v) for k, v in self.bounds.items()}, "n": self.n,
                "sets": len(self.samples), "seeds": [int(s) for s in self.seeds], "t_stop": self.t_stop,
                "dt": self.dt, "variant": self.variant, "sampler": "SALib.sample.sobol (Saltelli, first and total order)",
                "sampler_seed": self.sampler_seed}


def saltelli_samples(problem: Mapping[str, Any], n: int, seed: int = 0) -> np.ndarray:
    """Saltelli design (n (D + 2), D) of SALib's scrambled Sobol' sequence, first and total order."""
    from SALib.sample import sobol

    return sobol.sample(dict(problem), n, calc_second_order=False, seed=seed)


def sobol_indices(problem: Mapping[str, Any], y: np.ndarray, seed: int = 0, confidence: float = 0.95,
                  atol: float = 0.0) -> pd.DataFrame:
    """First-order and total Sobol indices of outputs ``y`` (n (D + 2),) on a :func:`saltelli_samples` design.

    Returns
    -------
    pandas.DataFrame
        Columns ``parameter, S1, S1_conf, ST, ST_conf`` (``conf``: half-width of the
        bootstrap ``confidence`` interval); NaN when ``y`` is constant (spread within
        ``atol`` or 1e-12 of its size) or not finite.
    """
    from SALib.analyze import sobol

    y = np.asarray(y, dtype=float)
    names = list(problem["names"])
    if _constant(y, atol):
        nan = [math.nan] * len(names)
        return pd.DataFrame({"parameter": names, "S1": nan, "S1_conf": nan, "ST": nan, "ST_conf": nan})
    # the bootstrap's seed + 1: SALib 1.6 leaves the bootstrap unseeded for seed 0 ("if seed:")
    res = sobol.analyze(dict(problem), y, calc_second_order=False, conf_level=confidence, seed=seed + 1)
    return pd.DataFrame({"parameter": names, "S1": res["S1"], "S1_conf": res["S1_conf"],
                         "ST": res["ST"], "ST_conf": res["ST_conf"]})


def delta_indices(problem: Mapping[str, Any], x: np.ndarray, y: np.ndarray, seed: int = 0,
                  confidence: float = 0.95, atol: float = 0.0, resamples: int = DELTA_RESAMPLES) -> pd.DataFrame:
    """Borgonovo's moment-independent delta and the given-data S1 of outputs ``y`` at inputs ``x``.

    SALib's ``delta.analyze`` (Plischke et al. 2013: class-conditional densities of
    the output by kernel density estimation, bias-reduced by bootstrap) on the ranks of
    ``y``: delta is invariant under a monotone transformation of the output, and on the
    ranks a heavy tail no longer stretches the density grid over empty space (an output
    ``1/|x_1 - 1/2| + 50 x_2`` gave an unrelated input delta 0.23 on the values, 0.04 on
    the ranks). ``delta`` is SALib's plain-bootstrap (``raw``) estimate, the classic
    one; ``delta_S1`` its given-data first-order index, of the ranks. A parameter without
    effect reads delta ~0.04 at 2048 rows (the estimator's bias), not 0.

    Parameters
    ----------
    x : ndarray (n, D)
        Any space-filling sample of the inputs (no design needed).
    y : ndarray (n,)

    Returns
    -------
    pandas.DataFrame
        Columns ``parameter, delta, delta_conf, delta_S1, delta_S1_conf`` (``conf``: half-width
        of the bootstrap ``confidence`` interval); NaN when ``y`` is constant (as
        :func:`sobol_indices`), not finite, or has fewer than :data:`DELTA_MIN_ROWS` values.
    """
    import warnings

    from SALib.analyze import delta

    from components.transition import single_threaded_blas

    y = np.asarray(y, dtype=float)
    names = list(problem["names"])
    if _constant(y, atol) or len(y) < DELTA_MIN_ROWS:
        nan = [math.nan] * len(names)
        return pd.DataFrame({"parameter": names, "delta": nan, "delta_conf": nan, "delta_S1": nan,
                             "delta_S1_conf": nan})
    # single-threaded BLAS: each kernel density evaluation solves a 1x1 triangular system, and
    # OpenBLAS's threads made that 50x slower on a loaded machine
    notices = io.StringIO()  # SALib prints its binning notices: they go to the log, not the CLI user
    # record=True: SALib's warnings (small classes; it sets the filter to "once" itself) are kept, not shown
    with (warnings.catch_warnings(record=True), single_threaded_blas(), contextlib.redirect_stdout(notices),
          contextlib.redirect_stderr(notices)):
        res = delta.analyze(dict(problem), np.asarray(x, dtype=float), _ranks(y), num_resamples=resamples,
                            conf_level=confidence, seed=seed + 1, method="all")
    if notices.getvalue().strip():
        log.debug("SALib delta: %s", notices.getvalue().strip())
    return pd.DataFrame({"parameter": names, "delta": res["delta_raw"], "delta_conf": res["delta_raw_conf"],
                         "delta_S1": res["S1"], "delta_S1_conf": res["S1_conf"]})


def _ranks(y: np.ndarray) -> np.ndarray:
    """``y``'s ranks scaled to (0, 1]: delta is invariant under a monotone transformation of the output,
    and its kernel density estimates resolve the bulk of a heavy-tailed output only on its ranks."""
    from scipy.stats import rankdata

    return rankdata(y) / len(y)


def _constant(y: np.ndarray, atol: float) -> bool:
    """``y`` not finite, or its spread within ``atol`` or 1e-12 of its size: no indices."""
    return not np.all(np.isfinite(y)) or np.ptp(y) <= max(atol, 1e-12 * max(1.0, float(np.max(np.abs(y)))))


def given_data_rows(n: int, d: int) -> np.ndarray:
    """Rows of a :func:`saltelli_samples` design (n (d + 2), d) that form its base samples A and B.

    SALib lays the design out as ``[A_j, AB_1j, ..., AB_dj, B_j]`` per base point ``j``: the
    2 n rows of A and B are two independent scrambled Sobol' samples, the sample the
    given-data delta estimator needs (the AB rows would repeat their coordinates).
    """
    starts = np.arange(n) * (d + 2)
    return np.sort(np.concatenate([starts, starts + d + 1]))


# --------------------------------------------------------------------------- rows


def metric_names() -> list[str]:
    """Per-run metrics (as ``paper``'s ``runs.csv``)."""
    return ps.metric_columns()


def sample_columns(names: Sequence[str]) -> list[str]:
    """Columns of ``samples.csv`` after ``sample``: the values, each case's metrics, the % changes."""
    metrics = metric_names()
    return (list(names) + [f"{case}.{m}" for case in ps.CASES for m in metrics]
            + [f"{change}.{m}" for change in (CHANGE, ABS_CHANGE) for m in metrics])


def output_columns() -> list[str]:
    """Outputs with indices: each case's peaks, their % changes and their absolute changes."""
    peaks = [f"{s}.{PEAK}" for s in RESPONSE_NAMES]
    return ([f"{case}.{p}" for case in ps.CASES for p in peaks]
            + [f"{change}.{p}" for change in (CHANGE, ABS_CHANGE) for p in peaks])


def sample_row(sample: int, settings: Mapping[str, float], runs: Mapping[tuple[str, int], Mapping[str, Any]],
               seeds: Sequence[int]) -> dict[str, Any]:
    """One sample's row from its runs ``{(case, seed): metrics or {"error": text}}``."""
    row: dict[str, Any] = {"sample": sample, **settings}
    errors = [r["error"] for r in runs.values() if r.get("error")]
    if errors:
        row["error"] = errors[0]
        return row
    names = metric_names()
    # every metric at once, (metrics, seeds) per case: each row's mean is the mean of its seeds' values
    per_case = {case: np.array([[float(runs[(case, s)][m]) for s in seeds] for m in names]) for case in ps.CASES}
    means = {case: values.mean(axis=1) for case, values in per_case.items()}
    fixed, varying = per_case["fixed"], per_case["time_varying"]
    with np.errstate(divide="ignore", invalid="ignore"):
        changes = np.mean(100.0 * (varying - fixed) / fixed, axis=1)
    absolute = np.mean(varying - fixed, axis=1)
    for j, m in enumerate(names):
        for case in ps.CASES:
            row[f"{case}.{m}"] = float(means[case][j])
        row[f"{CHANGE}.{m}"] = float(changes[j])
    for j, m in enumerate(names):
        row[f"{ABS_CHANGE}.{m}"] = float(absolute[j])
    row["error"] = ""
    return row


@dataclass(frozen=True)
class SampleChunk:
    """A chunk of samples for one worker: ``(sample id, settings)`` pairs and the ride."""

    samples: tuple[tuple[int, dict[str, float]], ...]
    seeds: tuple[int, ...]
    t_stop: float
    dt: float
    variant: str
    monolithic: bool


def run_chunk(chunk: SampleChunk) -> list[dict[str, Any]]:
    """Run a chunk (module level: it is shipped to Dask workers); its sample rows."""
    t0 = time.perf_counter()
    runner = _monolithic_runs if chunk.monolithic else _cosim_runs
    try:
        runs = runner(chunk)
    except Exception as exc:  # noqa: BLE001 -- the chunk fails as rows; other chunks go on
        log.warning("sensitivity chunk of samples %d.. failed: %s", chunk.samples[0][0], exc)
        error = f"{type(exc).__name__}: {' '.join(str(exc).split())}"
        runs = [{(case, s): {"error": error} for case in ps.CASES for s in chunk.seeds} for _ in chunk.samples]
    wall = (time.perf_counter() - t0) / len(chunk.samples)
    rows = [sample_row(i, settings, r, chunk.seeds) for (i, settings), r in zip(chunk.samples, runs)]
    for row in rows:
        row["wall_time_s"] = round(wall, 6)
    return rows


def _monolithic_runs(chunk: SampleChunk) -> list[dict[tuple[str, int], dict[str, Any]]]:
    """Every (case, seed) of every sample of the chunk in one batched run (rows per sample)."""
    from components.ensemble import run_ensemble_sets
    from components.metrics import constant_speed_window

    from components.profile import paper_profile

    variant = ps.VARIANTS[chunk.variant]
    ride = paper_profile()  # one object for every set: the batched runner evaluates it once, not per set
    configs = [variant.config(chunk.t_stop, chunk.dt, settings, ride) for _, settings in chunk.samples]
    modes = list(ps.CASES.values())
    res = run_ensemble_sets(configs, chunk.seeds, modes, signals=RESPONSE_NAMES, statistics=STATISTICS, record=True)
    _, v, _ = configs[0].profile.evaluate(res.time)
    window = constant_speed_window(res.time, v)
    out: list[dict[tuple[str, int], dict[str, Any]]] = [{} for _ in configs]
    by_mode = {mode: case for case, mode in ps.CASES.items()}
    S = len(chunk.seeds)
    for rec in res.stats.to_dict("records"):
        i, seed, mode = int(rec["set"]), int(rec["seed"]), rec["stiffness_mode"]
        series = res.series[modes.index(mode), i * S + chunk.seeds.index(seed)]
        out[i][(by_mode[mode], seed)] = ps.run_metrics(res.time, rec, series, window)
    return out


def _cosim_runs(chunk: SampleChunk) -> list[dict[tuple[str, int], dict[str, Any]]]:
    """Every (case, seed) of every sample as a co-simulation of the shipped paper scenario."""
    from elevator_cosim.engine import RunSpec, run_one
    from elevator_cosim.resolver import shipped_scenario

    variant = ps.VARIANTS[chunk.variant]
    out = []
    for _, settings in chunk.samples:
        base = variant.overrides(settings) + [f"experiment.stop={chunk.t_stop!r}", f"experiment.step={chunk.dt!r}"]
        runs = {}
        for case, scenario in ps.CASE_SCENARIOS.items():
            for seed in chunk.seeds:
                spec = RunSpec(labels=(("case", case), ("seed", seed)), scenario=str(shipped_scenario(scenario)),
                               overrides=tuple(base + [f"rail.seed={seed}"]), signals=RESPONSE_NAMES,
                               statistics=STATISTICS, ride=ps.RIDE_SIGNALS, speed="v")
                runs[(case, seed)] = run_one(spec).row
        out.append(runs)
    return out


# --------------------------------------------------------------------------- running


def chunks(plan: SensitivityPlan, todo: Sequence[int], monolithic: bool, size: int) -> list[SampleChunk]:
    """The missing samples ``todo`` in chunks of ``size`` (one batched run, or one worker task, each)."""
    seeds = tuple(int(s) for s in plan.seeds)
    return [SampleChunk(tuple((i, plan.settings(i)) for i in todo[k:k + size]), seeds, plan.t_stop, plan.dt,
                        plan.variant, monolithic) for k in range(0, len(todo), size)]


def chunk_size(plan: SensitivityPlan, monolithic: bool, workers: int) -> int:
    """Samples per chunk: :data:`SETS_PER_CHUNK`, fewer so every worker gets work."""
    if not monolithic:
        return 1
    return max(1, min(SETS_PER_CHUNK, math.ceil(len(plan.samples) / max(1, 2 * workers))))


def open_store(plan: SensitivityPlan, out: Path, resume: bool) -> RunStore:
    """``samples.csv`` (and ``plan.json``); a resume must find the same plan and the same sample values."""
    plan_file = out / "plan.json"
    if resume and plan_file.exists():
        old = json.loads(plan_file.read_text(encoding="utf-8"))
        if old != json.loads(json.dumps(plan.describe())):
            diff = sorted(k for k in old if old.get(k) != plan.describe().get(k))
            raise ValueError(f"--resume: {out} holds another study (different {', '.join(diff) or 'plan'}); "
                             "use the same options or a new -o")
    store = RunStore(out / "samples.csv", ("sample",), sample_columns(plan.names), resume=resume)
    done = store.frame()
    if len(done):
        values = done[plan.names].to_numpy(dtype=float)
        if not np.array_equal(values, plan.samples[done["sample"].to_numpy(dtype=int)]):
            raise ValueError(f"--resume: {out / 'samples.csv'} holds other parameter values; use a new -o")
    plan_file.write_text(json.dumps(plan.describe(), indent=2) + "\n", encoding="utf-8")
    return store


def run_study(plan: SensitivityPlan, store: RunStore, engine: Engine, monolithic: bool,
              progress: Progress | None = None) -> int:
    """Run the plan's missing samples on ``engine``, appending rows to ``store``; the number run now."""
    done = {int(k[0]) for k in store.done_keys()}
    todo = [i for i in range(len(plan.samples)) if i not in done]
    workers = max(1, parallel_lanes(engine))
    tasks = chunks(plan, todo, monolithic, chunk_size(plan, monolithic, workers))
    count = 0
    if progress is not None:
        progress(0, len(todo))
    for task, rows in engine.map(run_chunk, tasks):
        if isinstance(rows, BaseException):  # the task was lost (a worker died)
            error = f"task lost: {type(rows).__name__}: {' '.join(str(rows).split())}"
            rows = [{"sample": i, **s, "error": error} for i, s in task.samples]
        for row in rows:
            store.append(row)
        count += len(rows)
        if progress is not None:
            progress(count, len(todo))
    return len(todo)


# --------------------------------------------------------------------------- analysis


def ordered_samples(plan: SensitivityPlan, frame: pd.DataFrame) -> pd.DataFrame:
    """The successful rows of ``samples.csv`` in sample order, one per sample (the last written)."""
    ok = frame[frame["error"].fillna("").astype(str) == ""] if "error" in frame else frame
    ok = ok.drop_duplicates("sample", keep="last").set_index("sample").sort_index()
    return ok.reindex(range(len(plan.samples)))


#: index columns and their confidence half-widths, by measure
INDEX_COLUMNS = {"sobol": ("S1", "ST"), "delta": ("delta", "delta_S1")}


def round_off(samples: pd.DataFrame, output: str) -> float:
    """The spread of ``output`` over the samples below which it is constant (round-off) [its unit]."""
    kind, metric = output.split(".", 1)
    if kind == CHANGE:  # the cases' round-off differences, in %
        return ROUND_OFF_PCT
    if kind == ABS_CHANGE:  # the same, relative to the fixed case's peak
        return 1e-2 * ROUND_OFF_PCT * float(np.nanmax(np.abs(samples[f"fixed.{metric}"].to_numpy(dtype=float))))
    return 0.0


def analyze(plan: SensitivityPlan, samples: pd.DataFrame, methods: Sequence[str] = METHODS,
            outputs: Sequence[str] | None = None) -> pd.DataFrame:
    """``indices.csv``: ``parameter, output``, the indices of ``methods`` and ``unresolved``, for every output.

    ``sobol``: ``S1, S1_conf, ST, ST_conf`` on the Saltelli design; ``delta``: ``delta,
    delta_conf, delta_S1, delta_S1_conf`` on its base rows (:func:`given_data_rows`).
    ``unresolved`` names the indices whose confidence interval is wider than the index itself
    (half-width > |index|) or lies outside [0, 1]: such an index says nothing, whatever its value. ``outputs``: a
    subset of :func:`output_columns` (default all).
    """
    unknown = [m for m in methods if m not in METHODS]
    if unknown or not methods:
        raise ValueError(f"--method: expected some of {', '.join(METHODS)}, got {', '.join(unknown) or 'none'}")
    rows = given_data_rows(plan.n, len(plan.names))
    parts = []
    for out in output_columns() if outputs is None else outputs:
        y, atol = samples[out].to_numpy(dtype=float), round_off(samples, out)
        idx = pd.DataFrame({"parameter": plan.names})
        if "sobol" in methods:
            idx = idx.merge(sobol_indices(plan.problem, y, plan.sampler_seed, atol=atol), on="parameter")
        if "delta" in methods:
            idx = idx.merge(delta_indices(plan.problem, plan.samples[rows], y[rows], plan.sampler_seed, atol=atol),
                            on="parameter")
        idx.insert(1, "output", out)
        idx["unresolved"] = _unresolved(idx, [c for m in methods for c in INDEX_COLUMNS[m]])
        parts.append(idx)
    return pd.concat(parts, ignore_index=True)


def _unresolved(idx: pd.DataFrame, columns: Sequence[str]) -> list[str]:
    """Per parameter, the indices whose interval is wider than the index, or lies outside [0, 1]."""
    def flagged(c: str) -> np.ndarray:
        value, conf = idx[c].to_numpy(dtype=float), idx[f"{c}_conf"].to_numpy(dtype=float)
        return (conf > np.abs(value)) | (value - conf > 1.0) | (value + conf < 0.0)

    flags = [flagged(c) for c in columns]
    return [" ".join(c for c, f in zip(columns, row) if f) for row in zip(*flags)]


def change_ranges(samples: pd.DataFrame) -> pd.DataFrame:
    """Range of each % change of the peaks over the samples: ``signal, min, max, mean, sd, p5, p50, p95,
    argmin, argmax, paper``."""
    rows = []
    for s in RESPONSE_NAMES:
        x = samples[f"{CHANGE}.{s}.{PEAK}"].dropna()
        rows.append({"signal": s, "min": x.min(), "max": x.max(), "mean": x.mean(), "sd": x.std(ddof=1),
                     "p5": x.quantile(0.05), "p50": x.median(), "p95": x.quantile(0.95),
                     "argmin": int(x.idxmin()), "argmax": int(x.idxmax()),
                     "paper": ps.PAPER_MAX_ABS_CHANGE.get(s, math.nan)})
    return pd.DataFrame(rows)


def closest_to_paper(samples: pd.DataFrame) -> tuple[int, float, bool]:
    """The sample nearest the paper's three % changes (Euclidean, in % points); whether it reaches all three."""
    paper = ps.PAPER_MAX_ABS_CHANGE
    cols = [f"{CHANGE}.{s}.{PEAK}" for s in paper]
    x = samples[cols].dropna()
    target = np.array(list(paper.values()))
    dist = np.sqrt(((x.to_numpy() - target) ** 2).sum(axis=1))
    best = int(x.index[int(np.argmin(dist))])
    reached = bool((x.to_numpy() >= target).all(axis=1).any())
    return best, float(dist.min()), reached


# --------------------------------------------------------------------------- report


def leading(indices: pd.DataFrame, output: str, k: int = 3, by: str = "ST", resolved: bool = False) -> pd.DataFrame:
    """The ``k`` parameters with the largest index ``by`` (total Sobol index, or ``delta``) of ``output``.

    With ``resolved``, only indices whose confidence interval is not wider than the index.
    """
    if by not in indices:
        return indices.iloc[:0]
    rows = indices[indices["output"] == output].dropna(subset=[by])
    if resolved and "unresolved" in rows:
        rows = rows.loc[np.array([by not in str(flags).split() for flags in rows["unresolved"].fillna("")], dtype=bool)]
    return rows.sort_values(by, ascending=False).head(k)


def _short(name: str) -> str:
    return name.split(".", 1)[1]


#: an index below this is no leading parameter, resolved or not: Sobol's ST of a parameter without
#: effect is ~0 to round-off, delta's ~0.03-0.05 at 2048 rows (the estimator's bias)
LEADING_FLOOR = {"ST": 0.01, "delta": 0.06}


def measures_compared(indices: pd.DataFrame, output: str, k: int = 3) -> str:
    """In words: ``output``'s leading parameters by Sobol ST and by delta (resolved ones above
    :data:`LEADING_FLOOR` only), which both measures name and where they disagree."""
    by = {"Sobol ST": "ST", "delta": "delta"}
    leads, parts = {}, []
    for label, column in by.items():
        if column not in indices:
            continue
        lead = leading(indices, output, k, column, resolved=True)
        lead = lead[lead[column] >= LEADING_FLOOR[column]]
        leads[label] = list(lead["parameter"])
        if len(lead):
            parts.append(f"by {label} " + ", ".join(f"{_short(r['parameter'])} {r[column]:.2f} ± {r[column + '_conf']:.2f}"
                                                    for r in lead.to_dict("records")))
        elif len(leading(indices, output, k, column)):
            parts.append(f"by {label}: none resolved above {LEADING_FLOOR[column]:g} (intervals wider than the indices)")
    if not parts:
        return "constant over the samples, to round-off (no indices)"
    if len(leads) == 2 and all(leads.values()):
        sobol, delta = leads.values()
        both = [_short(p) for p in sobol if p in delta]
        only = [f"{_short(p)} (Sobol only)" for p in sobol if p not in delta]
        only += [f"{_short(p)} (delta only)" for p in delta if p not in sobol]
        parts.append(f"both measures: {', '.join(both) or 'none in common'}"
                     + (f"; they disagree on {', '.join(only)}" if only else "; they agree"))
    return "; ".join(parts)


#: the indices drawn as bars, with their legend labels
BAR_LABELS = {"S1": "S1 (first order)", "ST": "ST (total)", "delta": "delta (Borgonovo)"}


def plot_indices(indices: pd.DataFrame, path: Path) -> Path:
    """S1, ST and delta bars (with their confidence intervals) of every output, one panel each."""
    import matplotlib.pyplot as plt

    from elevator_cosim.plots import save_figure

    outputs = list(dict.fromkeys(indices["output"]))
    cols = 4
    rows = math.ceil(len(outputs) / cols)
    names = list(dict.fromkeys(indices["parameter"]))
    # one parameter axis for all: its names beside the first column only (a quarter of the texts to draw)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 0.22 * len(names) * rows + 1.5 * rows), squeeze=False,
                             sharey=True)
    y = np.arange(len(names))
    for ax, out in zip(axes.flat, outputs):
        sub = indices[indices["output"] == out].set_index("parameter").reindex(names)
        bars = [(c, label) for c, label in BAR_LABELS.items() if c in sub]
        width = 0.8 / len(bars)
        for j, (column, label) in enumerate(bars):
            ax.barh(y - 0.4 + width * (j + 0.5), sub[column], width, xerr=sub[f"{column}_conf"], label=label)
        ax.set_title(out, fontsize=8)
        ax.set_xlim(-0.05, 1.05)
        if sub[bars[0][0]].isna().all():
            ax.text(0.5, 0.5, "constant output", transform=ax.transAxes, ha="center")
    axes.flat[0].set_yticks(y, [n.split(".", 1)[1] for n in names])
    axes.flat[0].invert_yaxis()  # the first parameter on top, in every panel (shared)
    for ax in axes.flat:
        ax.tick_params(axis="y", labelsize=7)
    for ax in list(axes.flat)[len(outputs):]:
        ax.set_axis_off()
    axes.flat[0].legend(fontsize=7, loc="lower right")
    save_figure(fig, path)
    return path


def plot_scatter(samples: pd.DataFrame, indices: pd.DataFrame, path: Path, k: int = 3) -> Path:
    """% change of each peak against its ``k`` leading parameters (by total index), one panel each."""
    import matplotlib.pyplot as plt

    from elevator_cosim.plots import save_figure

    by = "ST" if "ST" in indices else "delta"
    outs = [f"{CHANGE}.{s}.{PEAK}" for s in RESPONSE_NAMES if len(leading(indices, f"{CHANGE}.{s}.{PEAK}", k, by))]
    if not outs:
        outs = [f"{CHANGE}.{RESPONSE_NAMES[0]}.{PEAK}"]
    fig, axes = plt.subplots(len(outs), k, figsize=(4 * k, 2.8 * len(outs)), squeeze=False)
    for row, out in zip(axes, outs):
        lead = list(leading(indices, out, k, by)["parameter"])
        for j, ax in enumerate(row):
            if j >= len(lead):
                ax.set_axis_off()
                continue
            ax.scatter(samples[lead[j]], samples[out], s=2, alpha=0.4)
            signal = out.split(".")[1]
            if signal in ps.PAPER_MAX_ABS_CHANGE:
                ax.axhline(ps.PAPER_MAX_ABS_CHANGE[signal], color="C3", lw=1, label="paper")
                ax.legend(fontsize=7)
            if float(samples[out].abs().max()) > 100.0:  # heavy tails (a ratio with a small denominator)
                ax.set_yscale("symlog", linthresh=10.0)
            ax.set_xlabel(lead[j])
            ax.set_ylabel(f"{signal} max |.| change [%]", fontsize=8)
    save_figure(fig, path)
    return path


def _fmt(x: float) -> str:
    return "—" if x is None or not math.isfinite(x) else f"{x:+.3g}"


def answers(plan: SensitivityPlan, samples: pd.DataFrame, indices: pd.DataFrame) -> list[str]:
    """The study's answers in words (Markdown lines)."""
    done = samples.dropna(subset=[f"{CHANGE}.{s}.{PEAK}" for s in RESPONSE_NAMES])
    lines = [f"Over the {len(done)} parameter sets (of {len(plan.samples)}), the % change of max |.| "
             "(time-varying vs fixed, paired, mean over the seeds) ranges:", ""]
    ranges = change_ranges(done)
    for r in ranges.to_dict("records"):
        paper = r["paper"]
        reached = int((done[f"{CHANGE}.{r['signal']}.{PEAK}"] >= paper).sum()) if math.isfinite(paper) else None
        tail = "" if reached is None else (f"; the paper's {paper:+.2f} % is reached by {reached} set(s)" if reached
                                           else f"; the paper's {paper:+.2f} % is reached by no set")
        if max(abs(r["min"]), abs(r["max"])) < ROUND_OFF_PCT:
            lines.append(f"- **{r['signal']}**: 0 for every set (to round-off, |change| < {ROUND_OFF_PCT:g} %){tail}")
            continue
        lines.append(f"- **{r['signal']}**: {_fmt(r['min'])} % (sample {r['argmin']}) to {_fmt(r['max'])} % "
                     f"(sample {r['argmax']}); 5/50/95 %: {_fmt(r['p5'])} / {_fmt(r['p50'])} / {_fmt(r['p95'])} %, "
                     f"mean {_fmt(r['mean'])} %, sd {r['sd']:.3g}{tail}")
    best, dist, reached_all = closest_to_paper(done)
    changes = ", ".join(f"{s} {_fmt(done.loc[best, f'{CHANGE}.{s}.{PEAK}'])} %" for s in ps.PAPER_MAX_ABS_CHANGE)
    lines += ["", ("Some sampled set reaches all three of the paper's changes (paired) at once."
                   if reached_all else "No sampled set reaches the paper's three changes (paired) at once.")
              + f" The nearest (Euclidean distance {dist:.3g} % points) is sample {best}: {changes}, with",
              "", "```", "elevator-cosim run paper_timevarying " + " ".join(f"--set {o}" for o in plan.overrides(best))
              + f" --set rail.seed={int(plan.seeds[0])}", "```", "",
              "(and the same with `paper_fixed`). The leading parameters (largest index ± 95 % CI; an index "
              "whose interval is wider than itself is unresolved and not counted):", ""]
    for s in RESPONSE_NAMES:
        for change, what in ((CHANGE, "% change"), (ABS_CHANGE, "absolute change")):
            lines.append(f"- {what} of {s}: {measures_compared(indices, f'{change}.{s}.{PEAK}')}")
    for case in ps.CASES:
        lines.append(f"- max |a_cx|, {case}: {measures_compared(indices, f'{case}.a_cx.{PEAK}', 2)}")
    return lines


def _cell(row: Mapping[str, Any], column: str) -> str:
    if column not in row or not math.isfinite(row[column]):
        return "—"
    flag = " (unresolved)" if column in str(row.get("unresolved") or "").split() else ""
    return f"{row[column]:.3f} ± {row[column + '_conf']:.3f}{flag}"


def index_table(indices: pd.DataFrame, plan: SensitivityPlan) -> list[str]:
    """The report's table of the changes' indices, every measure, unresolved ones marked."""
    columns = [c for c in ("S1", "ST", "delta", "delta_S1") if c in indices]
    lines = ["", "## Indices of the changes", "",
             "An index marked unresolved has a 95 % interval wider than itself: it says nothing. delta "
             "(Borgonovo) measures the shift of the whole output distribution, so it holds where heavy "
             "tails make the variance-based Sobol indices unresolved.", "",
             "| output | parameter | " + " | ".join(columns) + " |", "|---|---|" + "---|" * len(columns)]
    by = "ST" if "ST" in indices else "delta"
    for change, what in ((CHANGE, "% change"), (ABS_CHANGE, "abs. change")):
        for s in RESPONSE_NAMES:
            for r in leading(indices, f"{change}.{s}.{PEAK}", len(plan.names), by).to_dict("records"):
                lines.append(f"| {s} {what} | `{r['parameter']}` | " + " | ".join(_cell(r, c) for c in columns) + " |")
    return lines


def write_report(out: Path, plan: SensitivityPlan, samples: pd.DataFrame, indices: pd.DataFrame,
                 manifest: Mapping[str, Any], reasons: Mapping[str, str], worker: Any = None) -> Path:
    """``report.md`` with the answers, the parameter table, the indices and the figures.

    ``worker``: an :class:`elevator_cosim.background.ForkedWorker` that draws the indices figure while
    this process draws the scatter and writes the text (else both are drawn here).
    """
    figures = out / "figures"
    figures.mkdir(exist_ok=True)
    drawn = None if worker is None else worker.submit(plot_indices, indices, figures / "indices.png")
    if drawn is None:
        plot_indices(indices, figures / "indices.png")
    plot_scatter(samples.dropna(subset=[f"{CHANGE}.a_cx.{PEAK}"]), indices, figures / "scatter.png")
    lines = ["# Sensitivity of the paper comparison (Sobol and delta indices)", "",
             f"{len(plan.names)} parameters, N = {plan.n} ({len(plan.samples)} parameter sets, Saltelli design), "
             f"seeds {list(plan.seeds)}, {plan.t_stop:g} s ride at dt = {plan.dt:g} s, variant `{plan.variant}`; "
             f"backend: {manifest['backend']}; {manifest['wall_time_s']:.1f} s.", "", "## Answers", ""]
    lines += answers(plan, samples, indices)
    lines += ["", "## Parameters", "", "| parameter | low | high | why this range |", "|---|---|---|---|"]
    lines += [f"| `{k}` | {lo:g} | {hi:g} | {reasons.get(k, 'given with --param')} |"
              for k, (lo, hi) in plan.bounds.items()]
    lines += index_table(indices, plan)
    lines += ["", "All outputs (each case's peaks too) are in `indices.csv`; every sample in `samples.csv`.", "",
              "![S1 and ST of every output](figures/indices.png)", "",
              "![% change against the leading parameters](figures/scatter.png)", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines), encoding="utf-8")
    if drawn is not None:
        drawn.result()
    return path
