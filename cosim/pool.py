"""Reuse of FMU instances across runs: a pool of reset slaves.

Extracting an FMU, loading its library and instantiating it costs more than
a short run of a simple FMU. A :class:`SlavePool` keeps the instances of
finished runs and hands them to the next run of the same component after
``fmi2Reset`` (FMI 2.0: "as after instantiate"); the execution then sets up
the experiment and sets the parameters exactly as on a fresh instance.

Typical use (one pool per process, e.g. per Dask worker)::

    with SlavePool() as pool:
        for system in systems:
            with Execution(system, simulator_factory=pool) as ex:
                ex.run()

Safety
    An instance goes back to the pool only when its run ended normally or
    with an ordinary error raised elsewhere (another component's failure, bad
    input) or a clean :class:`~cosim.execution.Interrupted` stop, and only
    when it never returned ``fmi2Error``/``fmi2Fatal`` itself. It is reset
    when released; if ``fmi2Reset`` fails, the instance is closed and that
    FMU is never pooled again in this pool (each run then gets a fresh
    instance). Any other exit (e.g. a second Ctrl-C inside an FMU call)
    closes the instance.

Key
    ``(component name, FMU path, file size, file mtime, GUID, logging_on)``:
    a rebuilt FMU file is a new key, and an instance keeps the name it logs under.
"""

from __future__ import annotations

import logging
import os
import threading
from collections import OrderedDict
from pathlib import Path
from types import TracebackType
from typing import Any, Callable, Sequence

from .execution import Interrupted, open_slave
from .simulator import Simulator
from .system import ResolvedComponent

log = logging.getLogger(__name__)

PoolKey = tuple[str, str, int, int, str, bool, str]


def pool_key(component: ResolvedComponent, logging_on: bool) -> PoolKey | None:
    """The key under which ``component``'s instances are pooled; ``None`` if its file cannot be read."""
    try:
        stat = os.stat(component.path)
    except OSError:
        return None
    return (component.name, str(Path(component.path).resolve()), stat.st_size, stat.st_mtime_ns,
            component.description.guid, bool(logging_on), component.interface)


class SlavePool:
    """Idle, reset FMU instances by :func:`pool_key`; a ``simulator_factory`` for :class:`~cosim.execution.Execution`.

    Parameters
    ----------
    opener : callable, optional
        ``opener(component, logging_on) -> Simulator`` making a fresh (unopened)
        instance; default :func:`cosim.execution.open_slave`. The simulator must
        have ``reset()`` to be pooled; one without is closed after its run.
    max_idle : int
        Most idle instances kept over all keys; the least recently used go first.

    Attributes
    ----------
    stats : dict
        ``opened`` (fresh instances), ``reused``, ``reset_failed``, ``discarded``.
    """

    def __init__(self, opener: Callable[[ResolvedComponent, bool], Simulator] | None = None,
                 *, max_idle: int = 32) -> None:
        if max_idle < 0:
            raise ValueError(f"max_idle must be >= 0, got {max_idle}")
        self.opener = opener if opener is not None else open_slave
        self.max_idle = max_idle
        self.stats = {"opened": 0, "reused": 0, "reset_failed": 0, "discarded": 0}
        self._idle: OrderedDict[tuple[PoolKey, int], Any] = OrderedDict()
        self._serial = 0
        self._no_reset: set[PoolKey] = set()
        self._lock = threading.Lock()
        self._closed = False

    # -- the factory ----------------------------------------------------------------------

    def __call__(self, component: ResolvedComponent, logging_on: bool) -> "PooledSimulator":
        """A lease on an instance of ``component``, opened (or taken from the pool) on entry."""
        return PooledSimulator(self, component, logging_on)

    @property
    def n_idle(self) -> int:
        """Instances waiting in the pool."""
        return len(self._idle)

    def _acquire(self, component: ResolvedComponent, logging_on: bool) -> tuple[Any, PoolKey | None]:
        key = pool_key(component, logging_on)
        with self._lock:
            if self._closed:
                raise RuntimeError("the slave pool is closed")
            for k in reversed(self._idle):
                if k[0] == key:
                    self.stats["reused"] += 1
                    return self._idle.pop(k), key
        sim = self.opener(component, logging_on)
        if hasattr(sim, "__enter__"):
            sim.__enter__()
        self.stats["opened"] += 1
        return sim, key

    def _release(self, sim: Any, key: PoolKey | None, reusable: bool) -> None:
        if not (reusable and key is not None and key not in self._no_reset and self.max_idle > 0
                and hasattr(sim, "reset") and sim.healthy and not self._closed):
            self.stats["discarded"] += 1
            _close(sim)
            return
        try:
            sim.reset()
        except Exception as exc:  # noqa: BLE001 -- an FMU that cannot reset gets fresh instances
            log.info("%s: reset failed (%s); not reusing instances of this FMU", sim.name, exc)
            self.stats["reset_failed"] += 1
            self._no_reset.add(key)
            _close(sim)
            return
        with self._lock:
            self._serial += 1
            self._idle[(key, self._serial)] = sim
            evicted = [self._idle.popitem(last=False)[1] for _ in range(len(self._idle) - self.max_idle)]
        for old in evicted:
            _close(old)

    def warm(self, components: Sequence[ResolvedComponent], logging_on: bool = True) -> None:
        """Have an idle instance of every component ready, opening one where none is idle.

        For a supervisor that forks each run (``elevator_cosim.supervise``): the
        child leases from its copy of the pool, so it gets an instance this
        process opened once and never stepped, and this pool is never changed by a run.
        """
        for component in components:
            key = pool_key(component, logging_on)
            with self._lock:
                if key is None or any(k[0] == key for k in self._idle):
                    continue
            lease = self(component, logging_on)
            lease.__enter__()
            lease.__exit__(None, None, None)

    # -- lifecycle ------------------------------------------------------------------------

    def close(self) -> None:
        """Close every idle instance (idempotent); leases still out close theirs on exit."""
        with self._lock:
            self._closed = True
            idle = list(self._idle.values())
            self._idle.clear()
        for sim in idle:
            _close(sim)

    def __enter__(self) -> "SlavePool":
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


class PooledSimulator:
    """One run's lease on a pooled instance: the :class:`~cosim.simulator.Simulator` it wraps.

    Entering takes an instance (reset, from the pool, or fresh); leaving
    returns it (see the module's *Safety*) or closes it. Every simulator
    method is the instance's own, so the hot-path closures the algorithm binds
    are the instance's: a lease adds nothing per step.
    """

    def __init__(self, pool: SlavePool, component: ResolvedComponent, logging_on: bool) -> None:
        self._pool = pool
        self._component = component
        self._logging_on = logging_on
        self._sim: Any = None
        self._key: PoolKey | None = None
        self.name = component.name
        self.description = component.description

    def __enter__(self) -> "PooledSimulator":
        if self._sim is None:
            self._sim, self._key = self._pool._acquire(self._component, self._logging_on)
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        sim, self._sim = self._sim, None
        if sim is not None:
            clean = exc is None or isinstance(exc, (Exception, Interrupted))
            self._pool._release(sim, self._key, clean)

    @property
    def simulator(self) -> Any:
        """The leased instance (``None`` outside the context)."""
        return self._sim

    def __getattr__(self, name: str) -> Any:
        sim = self.__dict__.get("_sim")
        if sim is None:
            raise AttributeError(f"{name!r}: the lease on {self.__dict__.get('name')!r} is not entered")
        return getattr(sim, name)


def _close(sim: Any) -> None:
    try:
        if hasattr(sim, "__exit__"):
            sim.__exit__(None, None, None)
        elif hasattr(sim, "close"):
            sim.close()
    except Exception:  # noqa: BLE001 -- cleanup never hides the run's own outcome
        log.exception("%s: error while closing a pooled instance", getattr(sim, "name", "?"))


__all__ = ["PooledSimulator", "SlavePool", "pool_key"]
