"""Work a study does beside its runner: one call in a daemon thread, or in a forked process.

The batched runner spends most of its time in code that releases the GIL (the compiled Newmark
step, NumPy's and SciPy's loops), so a second thread computing the ride figures of a finished
chunk runs on the other core meanwhile (:class:`Background`). Work that holds the GIL most of
its time, as matplotlib drawing figures does, would slow the runner's own Python down: it goes to
a forked child instead (:class:`ForkedWorker`). Both are daemons: an interrupted study exits at
once instead of waiting for a figure.
"""

from __future__ import annotations

import multiprocessing
import signal
import threading
from typing import Any, Callable, Generic, TypeVar

T = TypeVar("T")


class Background(Generic[T]):
    """``fn(*args, **kwargs)`` started in a daemon thread; :meth:`result` waits for it.

    Parameters
    ----------
    fn : callable
        The work; its exception is raised again by :meth:`result`, not lost.
    name : str
        The thread's name (in tracebacks and debuggers).
    """

    def __init__(self, fn: Callable[..., T], *args: Any, name: str = "background", **kwargs: Any) -> None:
        self._value: T | None = None
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, args=(fn, args, kwargs), name=name, daemon=True)
        self._thread.start()

    def _run(self, fn: Callable[..., T], args: tuple, kwargs: dict) -> None:
        try:
            self._value = fn(*args, **kwargs)
        except BaseException as exc:  # noqa: BLE001 -- handed to the caller of result()
            self._error = exc

    def done(self) -> bool:
        """Whether the work has finished (or failed)."""
        return not self._thread.is_alive()

    def result(self) -> T:
        """The work's return value, once it has finished; its exception if it failed."""
        self._thread.join()
        if self._error is not None:
            raise self._error
        return self._value  # type: ignore[return-value]


class ForkedWorker:
    """A forked daemon child that runs the calls given to :meth:`submit`, one after the other.

    The child starts with a copy of this process (its imports too; what it imports later it keeps
    for the next call) and sends back each call's value, or the exception it raised, pickled: the
    functions and values must pickle. Fork it before any other thread starts (a thread's locks are
    copied as they are). Without ``fork`` (Windows) the calls run in one thread of this process.
    A context manager: leaving it ends the child.

    Parameters
    ----------
    name : str
        The child process's name (in errors too).
    """

    def __init__(self, name: str = "background") -> None:
        self.name = name
        self._results: list[tuple[bool, Any]] = []
        self._sent = 0
        self._lock = threading.Lock()
        if "fork" not in multiprocessing.get_all_start_methods():
            from concurrent.futures import ThreadPoolExecutor

            self._pool: Any = ThreadPoolExecutor(1, thread_name_prefix=name)
            return
        self._pool = None
        ctx = multiprocessing.get_context("fork")
        self._conn, child_end = ctx.Pipe()
        self._process = ctx.Process(target=_serve, args=(child_end,), name=name, daemon=True)
        self._process.start()
        child_end.close()  # the child's end: EOF here if the child dies without a word

    def submit(self, fn: Callable[..., T], *args: Any) -> "Pending[T]":
        """Run ``fn(*args)`` in the child after the calls before it; its :class:`Pending` result."""
        if self._pool is not None:
            return Pending(self, -1, self._pool.submit(fn, *args))
        self._conn.send((fn, args))
        self._sent += 1
        return Pending(self, self._sent - 1)

    def _result(self, index: int) -> Any:
        with self._lock:
            while len(self._results) <= index:
                try:
                    self._results.append(self._conn.recv())
                except EOFError:
                    self._process.join()
                    raise RuntimeError(f"{self.name}: the process ended without a result "
                                       f"(exit code {self._process.exitcode})") from None
        ok, value = self._results[index]
        if not ok:
            raise value
        return value

    def close(self, wait: bool = True) -> None:
        """End the child: once its calls are done (``wait``), else at once (or the thread, without fork)."""
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
            return
        try:
            self._conn.send(None)
        except OSError:  # the child is gone already
            pass
        self._conn.close()
        self._process.join(timeout=5.0 if wait else 0.0)
        if self._process.is_alive():
            self._process.terminate()
            self._process.join()

    def __enter__(self) -> "ForkedWorker":
        return self

    def __exit__(self, exc_type: Any, *exc: Any) -> None:
        self.close(wait=exc_type is None)  # an interrupted or failed study does not wait for a figure


class Pending(Generic[T]):
    """A call submitted to a :class:`ForkedWorker`; :meth:`result` waits for its value."""

    def __init__(self, worker: ForkedWorker, index: int, future: Any = None) -> None:
        self._worker, self._index, self._future = worker, index, future

    def result(self) -> T:
        """The call's return value; its exception if it failed, ``RuntimeError`` if the child died."""
        if self._future is not None:
            return self._future.result()
        return self._worker._result(self._index)


def _serve(conn: Any) -> None:
    """A :class:`ForkedWorker`'s child: each ``(fn, args)`` received, its value or exception sent back.

    Ctrl-C reaches the whole process group: the child ignores it (no traceback of its own), the
    parent ends it; SIGTERM takes its default action (the parent's handler raised an exception).
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    while True:
        try:
            call = conn.recv()
        except EOFError:  # the parent is gone
            return
        if call is None:
            return
        fn, args = call
        try:
            message = (True, fn(*args))
        except BaseException as exc:  # noqa: BLE001 -- handed to the parent's result()
            message = (False, exc)
        try:
            conn.send(message)
        except Exception as exc:  # noqa: BLE001 -- an unpicklable value or exception: its text instead
            conn.send((False, RuntimeError(f"{type(exc).__name__}: {exc}")))
