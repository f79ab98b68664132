"""Run engine for ensembles and sweeps of any scenario: in-process or on Dask distributed.

A run is a :class:`RunSpec` (a scenario file, ``--set``-style overrides, the
labels that identify it in the results, the metrics to keep). :func:`run_one`
executes one spec through the master and returns a flat row; a failure becomes a
row with its ``error`` text, never an exception, so one bad run does not stop the
others. :class:`Engine` maps specs over a backend:

* no workers, no scheduler: in this process, one run after the other;
* ``workers=N``: a ``distributed.LocalCluster`` of N single-threaded worker
  processes (pythonfmu FMUs run Python under the GIL: threads would not help);
* ``scheduler="tcp://host:8786"``: a running cluster (``dask scheduler`` and
  ``dask worker`` started by the user; the workers need this package installed).

Rows arrive as runs finish; :class:`RunStore` appends each one to a CSV at once
and, with ``resume``, reports which keys are already done (failed runs count as
missing and run again).

:func:`simulate` is the only place that touches the master (``cosim``): it
resolves FMUs through a per-process cache, so each worker builds or locates the
FMUs once, and it takes the FMU instances from the process's
:class:`cosim.pool.SlavePool` (:func:`worker_pool`): each worker (and the
in-process engine) unpacks and instantiates one FMU set per system layout and
reuses it, reset with ``fmi2Reset``, across all its runs. An instance that
failed, or an FMU that cannot reset, is replaced by a fresh one.

:func:`run_one` runs each simulation in a supervised child process
(:mod:`elevator_cosim.supervise`): an FMU that crashes (SIGSEGV) or hangs
(``$ELEVCOSIM_HANG_TIMEOUT``) fails that run's row, with the component, FMI
function and time in ``error``, and never kills a Dask worker; the process's
pool is rebuilt after a failed run.
"""

from __future__ import annotations

import atexit
import concurrent.futures
import csv
import functools
import logging
import math
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Mapping, Sequence

import numpy as np
import pandas as pd

from components.metrics import RESPONSE_NAMES, constant_speed_window, peak_to_peak_summaries

log = logging.getLogger(__name__)

STATISTICS = ("max_abs", "rms", "mean_abs")
KNOWN_STATISTICS = ("max_abs", "rms", "mean_abs", "peak_to_peak", "min", "max", "mean")
#: per-run ride-quality figures [milli-g]: W_d-weighted max / A95 peak-to-peak, whole run and constant speed
RIDE_FIGURES = ("wd_max_pp_mg", "wd_a95_pp_mg", "wd_max_pp_mg_const", "wd_a95_pp_mg_const")
Progress = Callable[[int, int], None]


def _stat(x: np.ndarray, name: str) -> float:
    if name == "max_abs":
        return float(np.max(np.abs(x)))
    if name == "rms":
        return float(np.sqrt(np.mean(x * x)))
    if name == "mean_abs":
        return float(np.mean(np.abs(x)))
    if name == "peak_to_peak":
        return float(np.ptp(x))
    if name in ("min", "max", "mean"):
        return float(getattr(np, name)(x))
    raise ValueError(f"unknown statistic {name!r} (known: {', '.join(KNOWN_STATISTICS)})")


def find_column(df: pd.DataFrame, name: str) -> str:
    """The column ``name`` of a results table, or the one whose ``component.`` suffix is ``name``."""
    if name in df.columns:
        return name
    matches = [c for c in df.columns if c.rsplit(".", 1)[-1] == name]
    if len(matches) != 1:
        raise ValueError(f"results have {'no' if not matches else 'several'} column(s) {name!r}"
                         + (f": {matches}" if matches else ""))
    return matches[0]


def signal_statistics(df: pd.DataFrame, signals: Sequence[str], statistics: Sequence[str] = STATISTICS,
                      ride: Sequence[str] = (), speed: str | None = None) -> dict[str, float]:
    """``{"<signal>.<stat>": value}`` of a recorded run, plus W_d ride figures of the ``ride`` signals.

    Parameters
    ----------
    df : pandas.DataFrame
        Results with a ``time`` column [s].
    signals : sequence of str
        Column names (or their part after ``component.``).
    statistics : sequence of str
        Of ``max_abs``, ``rms``, ``mean_abs``, ``peak_to_peak``.
    ride : sequence of str
        Horizontal accelerations [m/s2] for :data:`RIDE_FIGURES`.
    speed : str, optional
        Speed column [m/s] giving the constant-speed window of the ``_const`` figures.
    """
    row: dict[str, float] = {}
    for name in signals:
        x = df[find_column(df, name)].to_numpy(dtype=float)
        for stat in statistics:
            row[f"{name}.{stat}"] = _stat(x, stat)
    if ride:
        t = df["time"].to_numpy(dtype=float)
        window = constant_speed_window(t, df[find_column(df, speed)].to_numpy()) if speed else None
        for name in ride:
            x = df[find_column(df, name)].to_numpy(dtype=float)
            row.update(ride_figures(t, x, name, window))
    return row


def ride_figures(t: np.ndarray, x: np.ndarray, name: str, window: tuple[float, float] | None) -> dict[str, float]:
    """:data:`RIDE_FIGURES` of one horizontal acceleration ``x`` (n,) [m/s2] as ``{"<name>.<figure>": mg}``."""
    whole, *rest = peak_to_peak_summaries(t, x, "Wd", (None, window) if window else (None,))
    const = rest[0] if rest else {"max_pp_mg": math.nan, "a95_pp_mg": math.nan}
    return {f"{name}.wd_max_pp_mg": whole["max_pp_mg"], f"{name}.wd_a95_pp_mg": whole["a95_pp_mg"],
            f"{name}.wd_max_pp_mg_const": const["max_pp_mg"], f"{name}.wd_a95_pp_mg_const": const["a95_pp_mg"]}


@dataclass(frozen=True)
class RunSpec:
    """One run of a scenario.

    Attributes
    ----------
    labels : tuple of (str, value)
        What identifies the run in the results (e.g. ``(("seed", 3), ("case", "fixed"))``).
    scenario : str
        Scenario ``.toml`` path.
    overrides : tuple of str
        ``comp.var=value`` / ``experiment.field=value`` settings.
    signals, statistics : tuple of str
        Metrics kept: ``<signal>.<stat>`` columns.
    ride : tuple of str
        Horizontal accelerations for the W_d ride figures; ``speed`` the speed column.
    record : bool
        Also return the recorded DataFrame (for figures); not written to the CSV.
    """

    labels: tuple[tuple[str, Any], ...]
    scenario: str
    overrides: tuple[str, ...] = ()
    signals: tuple[str, ...] = RESPONSE_NAMES
    statistics: tuple[str, ...] = STATISTICS
    ride: tuple[str, ...] = ()
    speed: str | None = None
    record: bool = False

    @property
    def key(self) -> tuple:
        """Label values, in label order (the resume key)."""
        return tuple(str(v) for _, v in self.labels)

    def metric_columns(self) -> list[str]:
        """The metric columns a successful run of this spec fills."""
        cols = [f"{s}.{stat}" for s in self.signals for stat in self.statistics]
        return cols + [f"{s}.{fig}" for s in self.ride for fig in RIDE_FIGURES]


@dataclass
class RunResult:
    """A finished run: its flat ``row`` (labels, metrics, ``error``, ``wall_time_s``) and optional ``frame``."""

    row: dict[str, Any]
    frame: pd.DataFrame | None = None


@functools.lru_cache(maxsize=None)
def _cached_fmu(fmu: str, scenario_dir: str | None) -> Path:
    # one resolution (and, for builtin FMUs, one build) per worker process and FMU
    from cosim.scenario import default_fmu_resolver

    return Path(default_fmu_resolver(fmu, None if scenario_dir is None else Path(scenario_dir)))


def cached_fmu_resolver(fmu: str, scenario_dir: Path | None) -> Path:
    """:func:`cosim.scenario.default_fmu_resolver` memoized per process."""
    return _cached_fmu(fmu, None if scenario_dir is None else str(scenario_dir))


_POOL: Any = None
_POOL_LOCK = threading.Lock()
_WORKER_POOL = object()  # simulate()'s default: this process's pool


def worker_pool() -> Any:
    """This process's :class:`cosim.pool.SlavePool` (created on first use, closed at exit)."""
    global _POOL
    with _POOL_LOCK:
        if _POOL is None:
            from cosim.pool import SlavePool

            _POOL = SlavePool()
            atexit.register(close_worker_pool)
        return _POOL


def close_worker_pool() -> None:
    """Close this process's pool and its idle FMU instances (a later run opens a new pool)."""
    global _POOL
    with _POOL_LOCK:
        pool, _POOL = _POOL, None
    if pool is not None:
        pool.close()


def simulate(scenario: str | Path, overrides: Sequence[str] = (), pool: Any = _WORKER_POOL) -> pd.DataFrame:
    """Run one scenario with overrides through the master; the recorded DataFrame.

    The single entry point of this package into ``cosim`` (scenario loading,
    validation and execution).

    Parameters
    ----------
    scenario : path
        Scenario ``.toml`` file.
    overrides : sequence of str
        ``comp.var=value`` / ``experiment.field=value`` settings.
    pool : cosim.pool.SlavePool or None, optional
        Where FMU instances come from: by default this process's :func:`worker_pool`;
        ``None`` opens fresh instances for this run only.
    """
    factory = worker_pool() if pool is _WORKER_POOL else pool
    return _execute(_resolve(scenario, overrides), factory)


def _resolve(scenario: str | Path, overrides: Sequence[str]) -> Any:
    from cosim.scenario import apply_overrides, load_scenario
    from cosim.system import resolve_system

    loaded = load_scenario(scenario)
    if overrides:
        loaded = apply_overrides(loaded, list(overrides))
    return resolve_system(loaded, cached_fmu_resolver)


def _execute(system: Any, factory: Any) -> pd.DataFrame:
    from cosim.execution import Execution

    with Execution(system, simulator_factory=factory) as execution:
        return execution.run()


def _measured_run(system: Any, spec: RunSpec) -> tuple[pd.DataFrame | None, dict[str, float]]:
    """One run and its metrics (in the supervised child): ``(frame if spec.record, metrics)``."""
    frame = _execute(system, worker_pool())
    metrics = signal_statistics(frame, spec.signals, spec.statistics, spec.ride, spec.speed)
    return (frame if spec.record else None), metrics


def run_one(spec: RunSpec) -> RunResult:
    """Run ``spec`` in a supervised child process; a failure is returned as a row whose ``error`` says what went wrong.

    The system is resolved and this process's pool warmed here (:meth:`cosim.pool.SlavePool.warm`),
    so the child (:func:`elevator_cosim.supervise.supervised`) starts from idle instances;
    a child that crashes (or hangs, with ``$ELEVCOSIM_HANG_TIMEOUT``) is this run's
    ``error`` (``component cfd crashed (SIGSEGV) in fmi2DoStep at t = ...``), and the
    pool is rebuilt after any failed run. The worker process itself never dies of an FMU.
    """
    from elevator_cosim.supervise import Crashed, supervised

    row: dict[str, Any] = dict(spec.labels)
    t0 = time.perf_counter()
    frame = None
    try:
        system = _resolve(spec.scenario, spec.overrides)
        worker_pool().warm(system.components)
        frame, metrics = supervised(functools.partial(_measured_run, system, spec))
        row.update(metrics)
        row["error"] = ""
    except Exception as exc:  # noqa: BLE001 -- a failed run is a result row, not the end of the ensemble
        log.warning("run %s failed: %s", spec.key, exc)
        text = exc.line() if isinstance(exc, Crashed) else f"{type(exc).__name__}: {exc}"
        row["error"] = " ".join(text.split())
        close_worker_pool()  # a failed run may leave an instance or its files unusable: fresh ones next
    row["wall_time_s"] = round(time.perf_counter() - t0, 6)
    return RunResult(row, frame)


class Engine:
    """Maps a function over items, in-process or on Dask distributed; a context manager.

    Parameters
    ----------
    workers : int, optional
        Start a ``LocalCluster`` of that many single-threaded worker processes.
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:8786``).
    threads : int
        In-process only: map on this many threads of this process (1: in the caller's thread).
        For functions that are thread-safe and spend their time with the GIL released (the
        batched runner's compiled step); not for FMUs.
    """

    def __init__(self, workers: int | None = None, scheduler: str | None = None, threads: int = 1) -> None:
        if workers is not None and scheduler is not None:
            raise ValueError("give either workers or scheduler, not both")
        if workers is not None and workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        if threads < 1:
            raise ValueError(f"threads must be >= 1, got {threads}")
        if threads > 1 and (workers is not None or scheduler is not None):
            raise ValueError("threads: only in-process (a Dask worker runs one task at a time)")
        self.workers, self.scheduler, self.threads = workers, scheduler, threads
        self.client: Any = None
        self._cluster: Any = None
        self._starting: Any = None  # Background of start()

    @property
    def description(self) -> str:
        """Where the runs go, for manifests and messages."""
        if self.scheduler:
            return f"dask scheduler {self.scheduler}"
        if self.workers:
            return f"dask LocalCluster, {self.workers} worker processes"
        return f"in-process, {self.threads} threads" if self.threads > 1 else "in-process"

    def start(self) -> "Engine":
        """Begin connecting (starting the cluster) in a daemon thread; ``with`` waits for it.

        A ``LocalCluster`` takes seconds to start (its worker processes import their modules): the
        caller's own set-up (its imports) runs meanwhile. In-process, nothing to do.
        """
        if (self.scheduler or self.workers) and self._starting is None and self.client is None:
            from elevator_cosim.background import Background

            self._starting = Background(self._connect, name="dask start")
        return self

    def __enter__(self) -> "Engine":
        if self._starting is not None:
            starting, self._starting = self._starting, None
            starting.result()
        elif self.scheduler or self.workers:
            self._connect()
        return self

    def _connect(self) -> None:
        from distributed import Client, LocalCluster

        # distributed logs every worker start/stop at INFO; follow the application's level
        if logging.getLogger().getEffectiveLevel() > logging.DEBUG:
            for name in ("distributed", "tornado"):
                logging.getLogger(name).setLevel(logging.WARNING)

        if self.scheduler:
            self.client = Client(self.scheduler)
        else:
            import dask

            # Dask's pre-spawn MALLOC_TRIM_THRESHOLD_ pins glibc's mmap threshold at 128 kB, so every
            # large NumPy temporary is mapped and unmapped again: the batched runner took 1.7x the CPU
            # time in a worker; a 32 MB mmap threshold gives it back (benchmarks/bench_sensitivity.py)
            with dask.config.set({"distributed.nanny.pre-spawn-environ.MALLOC_MMAP_THRESHOLD_": 32 << 20}):
                self._cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1, processes=True,
                                             dashboard_address=None)
            self.client = Client(self._cluster)

    def __exit__(self, *exc: Any) -> None:
        if self._starting is not None:  # start() without with: wait for it, to close what it opened
            starting, self._starting = self._starting, None
            try:
                starting.result()
            except Exception:  # noqa: BLE001 -- nothing was opened
                log.debug("the engine's start failed", exc_info=True)
        _close(*self._detach())

    def close_in_background(self) -> "Any":
        """Close as leaving ``with`` does, in a daemon thread (a ``Background``; its ``result()`` waits).

        A ``LocalCluster``'s workers take ~1.5 s to stop: the caller writes its results meanwhile.
        The engine is closed at once for its own ``with`` (which then has nothing left to close).
        """
        from elevator_cosim.background import Background

        return Background(_close, *self._detach(), name="dask close")

    def _detach(self) -> tuple[Any, Any]:
        """``(client, cluster)``, no longer the engine's: whoever takes them closes them."""
        client, cluster = self.client, self._cluster
        self.client = self._cluster = None
        return client, cluster

    def map(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[tuple[Any, Any]]:
        """``(item, fn(item))`` for every item, yielded as each finishes (any order on a cluster).

        When the task itself is lost (a worker process died, e.g. an FMU crashed it),
        the result is the exception instead, so the other items go on.
        """
        items = list(items)
        if self.client is None and self.threads > 1:
            yield from _threaded_map(fn, items, self.threads)
            return
        if self.client is None:
            for item in items:
                yield item, fn(item)
            return
        from distributed import as_completed

        futures = self.client.map(fn, items, pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        try:
            for future in as_completed(futures):
                try:
                    result = future.result()
                except Exception as exc:  # noqa: BLE001 -- a lost task is one failed item
                    result = exc
                yield items[index[future.key]], result
        finally:
            self.client.cancel(futures)


def _threaded_map(fn: Callable[[Any], Any], items: list[Any], threads: int) -> Iterator[tuple[Any, Any]]:
    """``(item, fn(item))`` from ``threads`` threads, as each finishes; an item's exception is raised
    here, as in the caller's thread. Leaving early (an error, Ctrl-C) cancels the items not begun;
    those running end with their item.

    BLAS stays single-threaded meanwhile, the limit held here: the items' own limits nest in it, so
    it is set and lifted in this thread, not by whichever item ends last.
    """
    from components.transition import single_threaded_blas

    pool = concurrent.futures.ThreadPoolExecutor(max_workers=threads, thread_name_prefix="engine")
    try:
        with single_threaded_blas():
            futures = {pool.submit(fn, item): item for item in items}
            for future in concurrent.futures.as_completed(futures):
                yield futures[future], future.result()
    finally:
        pool.shutdown(wait=False, cancel_futures=True)


def _close(client: Any, cluster: Any) -> None:
    """Free the FMU instances each worker (or this process) kept for reuse, then close ``client`` and ``cluster``."""
    if client is not None:
        try:
            client.run(close_worker_pool)
        except Exception:  # noqa: BLE001 -- workers gone already: their atexit hook did it
            log.debug("could not close the workers' slave pools", exc_info=True)
    else:
        close_worker_pool()
    if client is not None:
        client.close()
    if cluster is not None:
        cluster.close()


def run_specs(specs: Sequence[RunSpec], engine: Engine, store: "RunStore | None" = None,
              progress: Progress | None = None) -> Iterator[RunResult]:
    """Run ``specs`` on ``engine``, appending each row to ``store`` as it finishes."""
    total = len(specs)
    if progress is not None:
        progress(0, total)
    for done, (spec, result) in enumerate(engine.map(run_one, specs), start=1):
        if isinstance(result, BaseException):
            error = f"task lost: {type(result).__name__}: {' '.join(str(result).split())}"
            result = RunResult({**dict(spec.labels), "error": error})
        if store is not None:
            store.append(result.row)
        if progress is not None:
            progress(done, total)
        yield result


@dataclass
class RunStore:
    """A results CSV written one row at a time.

    Parameters
    ----------
    path : Path
        The CSV file.
    key_columns : sequence of str
        Label columns identifying a run.
    metric_columns : sequence of str
        Metric columns (empty for failed runs).
    resume : bool
        Keep the existing file and its successful rows; else start a new file.
    """

    path: Path
    key_columns: Sequence[str]
    metric_columns: Sequence[str]
    resume: bool = False
    columns: list[str] = field(init=False)

    def __post_init__(self) -> None:
        self.path = Path(self.path)
        self.columns = [*self.key_columns, *self.metric_columns, "error", "wall_time_s"]
        if self.resume and self.path.exists():
            old = self.frame()
            missing = [c for c in self.key_columns if c not in old.columns]
            if missing:
                raise ValueError(f"cannot resume {self.path}: it has no column {missing[0]!r}")
            # failed rows are dropped, so they run again; the file is rewritten in our column order
            kept = old[old["error"].fillna("").astype(str) == ""] if "error" in old else old
            self._write_header()
            kept.reindex(columns=self.columns).to_csv(self.path, mode="a", header=False, index=False)
        else:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._write_header()

    def _write_header(self) -> None:
        with open(self.path, "w", newline="", encoding="utf-8") as fh:
            csv.writer(fh).writerow(self.columns)

    def done_keys(self) -> set[tuple]:
        """Keys (label values as strings) of the runs already in the file."""
        df = self.frame()
        return {tuple(str(v) for v in row) for row in df[list(self.key_columns)].itertuples(index=False)}

    def append(self, row: Mapping[str, Any]) -> None:
        """Append one run's row (missing columns left empty) and flush it to disk."""
        with open(self.path, "a", newline="", encoding="utf-8") as fh:
            csv.DictWriter(fh, self.columns, extrasaction="ignore").writerow(dict(row))

    def frame(self) -> pd.DataFrame:
        """The file as a DataFrame (``error`` as text)."""
        return pd.read_csv(self.path, dtype={"error": str}, keep_default_na=True)


def pending(specs: Iterable[RunSpec], store: RunStore) -> list[RunSpec]:
    """The specs whose key is not yet in ``store``."""
    done = store.done_keys()
    return [s for s in specs if s.key not in done]


def worker_count(engine: Engine) -> int:
    """Dask workers behind ``engine`` (0 in-process): how many chunks a batched study should make."""
    return len(engine.client.scheduler_info()["workers"]) if engine.client is not None else 0


def parallel_lanes(engine: Engine) -> int:
    """What runs ``engine``'s items at once: its Dask workers, else its threads when more than one
    (0: in the caller's thread); how many chunks a batched study should share out."""
    return worker_count(engine) or (engine.threads if engine.threads > 1 else 0)
