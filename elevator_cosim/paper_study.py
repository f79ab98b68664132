"""The paper's comparison (Qin & Yang 2021, Table 4) as an ensemble study over rail realisations.

The paper compares one run at fixed contact stiffness with one at time-varying
stiffness and reports the change of the peak responses. One random rail
realisation per case makes that change noisy, so here every case runs for an
ensemble of seeds, in one of these designs (``N`` seeds ``A .. A+N-1``):

``paired``
    both cases with the same seed ``s`` (same excitation): the change isolates the stiffness;
``unpaired``
    ``fixed`` with seed ``s``, ``time_varying`` with seed ``s + N`` (each its own excitation, as
    two independent runs would be);
``both`` (default)
    both of the above, plus the null comparison ``fixed_vs_fixed`` (``fixed`` seed ``s`` vs seed ``s + N``):
    the change an unpaired comparison shows with no stiffness change at all.

Each :class:`PaperVariant` is one set of modelling choices (ours, the paper's
printed signs or matrices, the calibrated k_c, all printed). Runs go through the
batched monolithic runner (``monolithic=True``) or as co-simulations of the
shipped scenarios on :mod:`elevator_cosim.engine` (in-process or Dask).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Iterable, Iterator, Mapping, Sequence

import numpy as np
import pandas as pd

from components.aero import PAPER_COEFFICIENTS, AeroCoefficients, AeroLoad
from components.metrics import RESPONSE_NAMES, constant_speed_window, ensemble_summary, signal_statistics
from components.model import DEFAULT_VARIANT, ModelVariant
from components.monolithic import MonolithicConfig
from components.params import CALIBRATED_C_HX, CALIBRATED_PARAMS, DEFAULT_PARAMS, ElevatorParams
from components.profile import SpeedProfile, paper_profile
from components.rail import TimeRailExcitation
from elevator_cosim.choices import DESIGNS  # noqa: F401 (re-exported: the designs' names)
from elevator_cosim.engine import (RIDE_FIGURES, STATISTICS, Engine, RunSpec, RunStore, pending, ride_figures, run_specs,
                                   worker_count)

from components.ensemble import EnsembleResult, run_ensemble

log = logging.getLogger(__name__)

#: case -> stiffness mode of the dynamics
CASES = {"fixed": "fixed", "time_varying": "quasi_static"}
#: case -> shipped scenario of the co-simulation path
CASE_SCENARIOS = {"fixed": "paper_fixed", "time_varying": "paper_timevarying"}
#: the paper's % change of max |.|, time-varying vs fixed (Sec. 4.3 and Conclusions); a_z not given
PAPER_MAX_ABS_CHANGE = {"a_cx": 16.97, "a_cy": 8.04, "alpha_y": 15.13}
RIDE_SIGNALS = ("a_cx", "a_cy")
KEY_COLUMNS = ("variant", "seed", "case")
Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class PaperVariant:
    """One set of modelling choices for the comparison.

    Attributes
    ----------
    name, description : str
    model : ModelVariant
        Excitation signs and matrices (ours or the paper's printed ones).
    calibrated : bool
        Use :data:`~components.params.CALIBRATED_PARAMS` and ``CALIBRATED_C_HX``
        (k_c fitted to the paper's range) instead of the assumed defaults.
    """

    name: str
    description: str
    model: ModelVariant = DEFAULT_VARIANT
    calibrated: bool = False

    @property
    def params(self) -> ElevatorParams:
        """Structural parameters of the variant."""
        return CALIBRATED_PARAMS if self.calibrated else DEFAULT_PARAMS

    @property
    def C_hx(self) -> float:
        """Aero force coefficient of the variant."""
        return CALIBRATED_C_HX if self.calibrated else PAPER_COEFFICIENTS.C_hx

    def config(self, t_stop: float, dt: float, settings: Mapping[str, float] | None = None,
               profile: SpeedProfile | None = None) -> MonolithicConfig:
        """Monolithic configuration of the variant (stiffness mode and seed set per run).

        ``settings``: scenario parameters as ``run --set`` names (:data:`MONOLITHIC_SETTINGS`) applied
        on top of the variant, e.g. ``{"dyn.k_s": 1.5e5, "aero.C_hx": 2.0, "rail.sigma": 8e-4}``.
        ``profile``: the paper's ride (:func:`~components.profile.paper_profile`) to use, default a new
        one; configs sharing one profile object have it evaluated once by the batched runner.
        """
        groups = split_settings(settings or {})
        params = self.params.replace(**groups["dyn"]) if groups["dyn"] else self.params
        coefficients = {"C_hx": self.C_hx, **{k: v for k, v in groups["aero"].items() if k.startswith("C_")}}
        aero = AeroLoad(**{k: v for k, v in groups["aero"].items() if not k.startswith("C_")},
                        coefficients=AeroCoefficients(**coefficients))
        return MonolithicConfig(params=params, dt=dt, t_stop=t_stop, variant=self.model, aero=aero,
                                rail=TimeRailExcitation(**groups["rail"]),
                                profile=paper_profile() if profile is None else profile)

    def overrides(self, settings: Mapping[str, float] | None = None) -> list[str]:
        """Scenario overrides turning the shipped paper scenarios into this variant (plus ``settings``)."""
        signs, matrices = self.model.codes
        out = {"dyn.excitation_signs": str(signs), "dyn.matrices": str(matrices), "aero.C_hx": repr(self.C_hx)}
        out.update({f"dyn.{k}": repr(v) for k, v in self.params.as_dict().items() if v != DEFAULT_PARAMS.as_dict()[k]})
        split_settings(settings or {})  # the same names as config() takes
        out.update({k: repr(float(v)) for k, v in (settings or {}).items()})
        return [f"{k}={v}" for k, v in out.items()]


#: scenario parameters (``run --set`` names) the monolithic runner maps onto its configuration:
#: every structural parameter of the dynamics, the aero load's constants and the rail's noise level
MONOLITHIC_SETTINGS = (tuple(f"dyn.{k}" for k in DEFAULT_PARAMS.as_dict())
                       + tuple(f"aero.{k}" for k in ("rho", "area", "ref_length", "C_hx", "C_hy", "C_pm", "C_ym",
                                                     "C_rm"))
                       + ("rail.sigma",))


def split_settings(settings: Mapping[str, float]) -> dict[str, dict[str, float]]:
    """``{"dyn.k_s": v, ...}`` -> ``{"dyn": {"k_s": v}, "aero": {...}, "rail": {...}}`` (``ValueError`` for others)."""
    out: dict[str, dict[str, float]] = {"dyn": {}, "aero": {}, "rail": {}}
    for name, value in settings.items():
        if name not in MONOLITHIC_SETTINGS:
            raise ValueError(f"parameter {name!r}: the monolithic runner takes dyn.<structural parameter>, "
                             f"aero.rho/area/ref_length/C_hx..C_rm or rail.sigma")
        component, field_name = name.split(".", 1)
        out[component][field_name] = float(value)
    return out


VARIANTS: dict[str, PaperVariant] = {v.name: v for v in (
    PaperVariant("ours", "matrices from the Lagrangian, +k_c e for every roller (from the potential), "
                         "assumed parameters"),
    PaperVariant("printed_signs", "as ours, with the excitation signs of the paper's printed F_12",
                 ModelVariant(excitation_signs="printed")),
    PaperVariant("printed_matrices", "as ours, with the paper's printed K and C (typos included)",
                 ModelVariant(matrices="printed")),
    PaperVariant("calibrated", "as ours, with E_r and C_hx calibrated to the paper's k_c(F_pre) and +5.2 %",
                 calibrated=True),
    PaperVariant("literal", "the paper as printed: printed signs and matrices on the calibrated set",
                 ModelVariant("printed", "printed"), calibrated=True),
)}


def parse_seeds(text: str) -> list[int]:
    """``"A:B"`` (A inclusive, B exclusive), ``"A-B"`` inclusive or ``"1,4,9"`` -> list of seeds >= 0."""
    text = text.strip()
    try:
        if ":" in text:
            a, b = (int(x) for x in text.split(":"))
            seeds = list(range(a, b))
        elif "-" in text[1:]:
            a, b = (int(x) for x in text.split("-"))
            seeds = list(range(a, b + 1))
        else:
            seeds = [int(x) for x in text.split(",")]
    except ValueError:
        raise ValueError(f"--seeds: expected A:B, A-B or a comma list of integers, got {text!r}") from None
    if not seeds or min(seeds) < 0 or len(set(seeds)) != len(seeds):
        raise ValueError(f"--seeds: need distinct seeds >= 0, got {text!r}")
    return seeds


def comparison_pairs(seeds: Sequence[int], design: str) -> dict[str, list[tuple[tuple[str, int], tuple[str, int]]]]:
    """The (reference run, compared run) pairs of each comparison, runs as ``(case, seed)``.

    Unpaired comparisons take seed ``s + N`` (``N`` = number of seeds, offset past
    the largest seed so that no seed is reused) for the compared run.
    """
    if design not in DESIGNS:
        raise ValueError(f"design must be one of {DESIGNS}, got {design!r}")
    seeds = [int(s) for s in seeds]
    offset = max(len(seeds), max(seeds) - min(seeds) + 1)
    out: dict[str, list] = {}
    if design in ("paired", "both"):
        out["paired"] = [(("fixed", s), ("time_varying", s)) for s in seeds]
    if design in ("unpaired", "both"):
        out["unpaired"] = [(("fixed", s), ("time_varying", s + offset)) for s in seeds]
    if design == "both":
        out["fixed_vs_fixed"] = [(("fixed", s), ("fixed", s + offset)) for s in seeds]
    return out


def required_runs(seeds: Sequence[int], design: str) -> list[tuple[str, int]]:
    """Every ``(case, seed)`` the design needs, each once, fixed first then by seed."""
    runs = {run for pairs in comparison_pairs(seeds, design).values() for pair in pairs for run in pair}
    return sorted(runs, key=lambda r: (list(CASES).index(r[0]), r[1]))


def metric_columns() -> list[str]:
    """Per-run metric columns of ``runs.csv``."""
    cols = [f"{s}.{stat}" for s in RESPONSE_NAMES for stat in STATISTICS]
    return cols + [f"{s}.{fig}" for s in RIDE_SIGNALS for fig in RIDE_FIGURES]


# --------------------------------------------------------------------------- running


@dataclass
class StudyPlan:
    """What to run: variants, seeds, design, the ride and where results go."""

    variants: Sequence[str]
    seeds: Sequence[int]
    design: str = "both"
    t_stop: float = 22.0
    dt: float = 1e-3
    runs: list[tuple[str, str, int]] = field(init=False)

    def __post_init__(self) -> None:
        unknown = [v for v in self.variants if v not in VARIANTS]
        if unknown:
            raise ValueError(f"unknown variant {unknown[0]!r} (known: {', '.join(VARIANTS)})")
        self.runs = [(v, case, seed) for v in self.variants for case, seed in required_runs(self.seeds, self.design)]


def _key(variant: str, seed: int, case: str) -> tuple:
    return (str(variant), str(seed), str(case))


def run_monolithic_study(plan: StudyPlan, store: RunStore, progress: Progress | None = None,
                         engine: Engine | None = None) -> None:
    """Run the plan's missing runs with the batched monolithic runner, appending rows to ``store``.

    The runs are batched by :func:`monolithic_tasks` (a seed's two cases paired, chunks of seeds), in
    this process or one task per chunk on a Dask ``engine``. The compiled step gives a run the same
    bits in any batch, so the rows do not depend on the chunking (without numba, NumPy's products
    can differ in the last bit with the batch size).
    """
    done = store.done_keys()
    todo = [(v, c, s) for v, c, s in plan.runs if _key(v, s, c) not in done]
    total, count = len(todo), 0
    if progress is not None:
        progress(0, total)
    workers = worker_count(engine) if engine is not None else 0
    tasks = [task for variant in plan.variants for task in monolithic_tasks(plan, variant, todo, workers)]
    results = engine.map(run_monolithic_task, tasks) if workers else _in_process(tasks)
    for task, rows in results:
        if isinstance(rows, BaseException):  # the task was lost (a worker died)
            error = f"task lost: {type(rows).__name__}: {' '.join(str(rows).split())}"
            rows = _error_rows(task.variant, task.cases, task.seeds, error)
        for row in rows:
            store.append(row)
            count += 1
            if progress is not None:
                progress(count, total)


#: seeds per batch of the in-process monolithic study: its recorded signals take ~1.4 MB per run
CHUNK_SEEDS = 64


@dataclass(frozen=True)
class MonolithicTask:
    """One batch of the monolithic study: a variant's cases for some seeds.

    With both cases, the batch runs them paired (:func:`components.ensemble.run_ensemble`): one rail
    excitation per seed serves its fixed and its time-varying run.
    """

    variant: str
    cases: tuple[str, ...]
    seeds: tuple[int, ...]
    t_stop: float
    dt: float


def monolithic_tasks(plan: StudyPlan, variant: str, todo: Sequence[tuple[str, str, int]],
                     workers: int) -> list[MonolithicTask]:
    """The batches of ``variant``'s runs among ``todo`` (variant, case, seed): the seeds that need both
    cases paired, the others by case; in chunks of at most :data:`CHUNK_SEEDS` seeds, and on a cluster
    in a multiple of its ``workers`` chunks (at least two each) so that they finish together."""
    by_seed: dict[int, list[str]] = {}
    for v, case, seed in todo:
        if v == variant:
            by_seed.setdefault(int(seed), []).append(case)
    groups: dict[tuple[str, ...], list[int]] = {}
    for seed, cases in by_seed.items():
        groups.setdefault(tuple(c for c in CASES if c in cases), []).append(seed)
    tasks = []
    for cases, seeds in groups.items():
        parts = -(-len(seeds) // CHUNK_SEEDS)
        if workers:  # a multiple of the workers, >= 2 each: none waits for a last chunk run alone
            parts = workers * max(2, -(-parts // workers))
        parts = min(parts, max(1, len(seeds) // 2))  # chunks of >= 2 seeds: a one-row batch takes BLAS's vector path
        tasks += [MonolithicTask(variant, cases, tuple(int(s) for s in part), plan.t_stop, plan.dt)
                  for part in np.array_split(np.array(sorted(seeds)), max(1, parts))]
    return tasks


def run_monolithic_task(task: MonolithicTask) -> list[dict[str, Any]]:
    """The rows of one :class:`MonolithicTask` (module level: it is shipped to Dask workers)."""
    config = VARIANTS[task.variant].config(task.t_stop, task.dt)
    return _monolithic_rows(config, task.variant, task.cases, task.seeds)


def _in_process(tasks: Sequence[MonolithicTask]) -> Iterator[tuple[MonolithicTask, list[dict[str, Any]]]]:
    """``(task, rows)`` of each task, in this process: a batch's ride figures are computed in a second
    thread while the next batch runs (the compiled step releases the GIL)."""
    from elevator_cosim.background import Background

    pending = None
    for task in tasks:
        config = VARIANTS[task.variant].config(task.t_stop, task.dt)
        batch = _batch(config, task.variant, task.cases, task.seeds)
        if pending is not None:
            yield pending[0], pending[1].result()
        pending = (task, Background(_rows, config, task.variant, task.cases, task.seeds, *batch, name="ride figures"))
    if pending is not None:
        yield pending[0], pending[1].result()


def _monolithic_rows(config: MonolithicConfig, variant: str, cases: Sequence[str],
                     seeds: Sequence[int]) -> list[dict[str, Any]]:
    """Rows of ``cases`` x ``seeds`` (case-major), one batch; a failed batch gives rows with its error."""
    return _rows(config, variant, cases, seeds, *_batch(config, variant, cases, seeds))


def _batch(config: MonolithicConfig, variant: str, cases: Sequence[str],
           seeds: Sequence[int]) -> tuple[EnsembleResult | None, str, float]:
    """``(result, error, wall)``: the batch's ensemble (None and the error's text if it failed), its wall time [s]."""
    t0 = time.perf_counter()
    try:
        # statistics from the recorded series, in _rows (the in-process study's second thread)
        result = run_ensemble(config, seeds, [CASES[c] for c in cases], signals=RESPONSE_NAMES,
                              statistics=(), record=True)
    except Exception as exc:  # noqa: BLE001 -- the batch fails as rows; other batches go on
        log.warning("monolithic batch %s/%s failed: %s", variant, "+".join(cases), exc)
        return None, f"{type(exc).__name__}: {' '.join(str(exc).split())}", time.perf_counter() - t0
    return result, "", time.perf_counter() - t0


def _error_rows(variant: str, cases: Sequence[str], seeds: Sequence[int], error: str) -> list[dict[str, Any]]:
    """The rows of a batch that failed or was lost: every (case, seed) with the ``error``."""
    return [{"variant": variant, "seed": s, "case": c, "error": error} for c in cases for s in seeds]


def _rows(config: MonolithicConfig, variant: str, cases: Sequence[str], seeds: Sequence[int],
          result: EnsembleResult | None, error: str, wall: float) -> list[dict[str, Any]]:
    """The rows of a :func:`_batch`: statistics and ride figures of every run (or the batch's error)."""
    if result is None:
        return _error_rows(variant, cases, seeds, error)
    t0 = time.perf_counter()
    t = result.time
    _, v, _ = config.profile.evaluate(t)
    window = constant_speed_window(t, v)
    rows = []
    for m, case in enumerate(cases):
        # time first: (steps, seeds, signals), the statistics of every run and signal in one pass
        stats = signal_statistics(np.swapaxes(result.series[m], 0, 1), STATISTICS)
        for i, seed in enumerate(seeds):
            row = {"variant": variant, "seed": int(seed), "case": case}
            row.update({f"{name}.{st}": float(stats[st][i, k]) for k, name in enumerate(RESPONSE_NAMES)
                        for st in STATISTICS})
            row.update(run_metrics(t, {}, result.series[m, i], window))
            rows.append(row)
    per_run = round((wall + time.perf_counter() - t0) / (len(seeds) * len(cases)), 6)
    for row in rows:
        row.update(error="", wall_time_s=per_run)
    return rows


def run_metrics(t: np.ndarray, stats: Mapping[str, Any], series: np.ndarray,
                window: tuple[float, float] | None) -> dict[str, float]:
    """A batched run's :func:`metric_columns`: its ``<signal>.<stat>`` entries of ``stats`` and the
    W_d ride figures of its recorded ``series`` (n_steps+1, len(RESPONSE_NAMES))."""
    row = {k: stats[k] for k in stats if "." in k}
    for name in RIDE_SIGNALS:
        row.update(ride_figures(t, series[:, RESPONSE_NAMES.index(name)], name, window))
    return row


def cosim_specs(plan: StudyPlan, record: Iterable[tuple[str, str, int]] = ()) -> list[RunSpec]:
    """One :class:`RunSpec` per run of the plan: the shipped paper scenario of its case, variant overrides."""
    from elevator_cosim.resolver import shipped_scenario

    record = set(record)
    specs = []
    for variant, case, seed in plan.runs:
        overrides = VARIANTS[variant].overrides() + [f"rail.seed={seed}", f"experiment.stop={plan.t_stop!r}",
                                                     f"experiment.step={plan.dt!r}"]
        specs.append(RunSpec(labels=(("variant", variant), ("seed", seed), ("case", case)),
                             scenario=str(shipped_scenario(CASE_SCENARIOS[case])), overrides=tuple(overrides),
                             signals=RESPONSE_NAMES, statistics=STATISTICS, ride=RIDE_SIGNALS, speed="v",
                             record=(variant, case, seed) in record))
    return specs


def run_cosim_study(plan: StudyPlan, store: RunStore, engine: Engine, progress: Progress | None = None) -> None:
    """Run the plan's missing runs as co-simulations on ``engine``, appending rows to ``store`` as they finish."""
    for _ in run_specs(pending(cosim_specs(plan), store), engine, store, progress):
        pass


def recorded_pair(variant: str, seed: int, t_stop: float, dt: float, monolithic: bool) -> dict[str, pd.DataFrame]:
    """Full time series of both cases for one seed (the report's figures), unprefixed columns."""
    from components.monolithic import run_monolithic

    config = VARIANTS[variant].config(t_stop, dt)
    if monolithic:
        return {case: run_monolithic(replace(config, stiffness_mode=mode, rail=config.rail.with_seed(seed)))
                for case, mode in CASES.items()}
    from elevator_cosim.study import strip_prefix
    from elevator_cosim.engine import simulate

    plan = StudyPlan([variant], [seed], "paired", t_stop, dt)
    return {spec.labels[2][1]: strip_prefix(simulate(spec.scenario, spec.overrides)) for spec in cosim_specs(plan)}


# --------------------------------------------------------------------------- summary


def pair_changes(runs: pd.DataFrame, seeds: Sequence[int], design: str) -> pd.DataFrame:
    """% change of every metric for every comparison pair.

    Returns
    -------
    pandas.DataFrame
        Columns ``variant``, ``design`` (paired / unpaired / fixed_vs_fixed), ``seed_ref``,
        ``seed_other`` and one column per metric: ``100 (other - ref) / ref`` [%].
        A pair with a failed or missing run has NaN metrics.
    """
    metrics = [c for c in metric_columns() if c in runs.columns]
    ok = runs[runs["error"].fillna("").astype(str) == ""] if "error" in runs else runs
    table = ok.drop_duplicates(list(KEY_COLUMNS), keep="last").set_index(list(KEY_COLUMNS))[metrics].astype(float)
    labels, refs, others = [], [], []
    for variant in dict.fromkeys(runs["variant"]):
        for name, pairs in comparison_pairs(seeds, design).items():
            for (case_r, seed_r), (case_o, seed_o) in pairs:
                labels.append({"variant": variant, "design": name, "seed_ref": seed_r, "seed_other": seed_o})
                refs.append((variant, seed_r, case_r))
                others.append((variant, seed_o, case_o))
    frame = pd.DataFrame(labels, columns=["variant", "design", "seed_ref", "seed_other"])
    if not labels:
        return frame.reindex(columns=list(frame.columns) + metrics)
    # a missing run (failed, or not run) is a row of NaN: its pair's changes are NaN
    ref = table.reindex(pd.MultiIndex.from_tuples(refs)).to_numpy()
    other = table.reindex(pd.MultiIndex.from_tuples(others)).to_numpy()
    changes = pd.DataFrame(100.0 * (other - ref) / ref, columns=metrics)
    return pd.concat([frame, changes], axis=1)


def summarize(changes: pd.DataFrame, confidence: float = 0.95) -> pd.DataFrame:
    """Ensemble statistics of the % changes per variant, design, signal and statistic, beside the paper.

    Returns
    -------
    pandas.DataFrame
        Columns ``variant, design, signal, statistic, n, mean, sd, p5, p50, p95,
        ci_low, ci_high, paper`` (``paper``: the paper's value for max_abs, else NaN) [%].
    """
    metrics = [c for c in changes.columns if "." in c]
    rows = []
    for (variant, design), group in changes.groupby(["variant", "design"], sort=False):
        for metric in metrics:
            signal, stat = metric.split(".", 1)
            row = {"variant": variant, "design": design, "signal": signal, "statistic": stat}
            row.update(ensemble_summary(group[metric].to_numpy(), confidence))
            row["paper"] = PAPER_MAX_ABS_CHANGE.get(signal, math.nan) if stat == "max_abs" else math.nan
            rows.append(row)
    return pd.DataFrame(rows)
