"""Work a study does beside its runner: one call in a daemon thread, or in a forked process.

The batched runner spends most of its time in code that releases the GIL (the compiled Newmark
step, NumPy's and SciPy's loops), so a second thread computing the ride figures of a finished
chunk runs on the other core meanwhile (:class:`Background`). Work that holds the GIL most of
its time, as matplotlib drawing figures does, would slow the runner's own Python down: it goes to
a forked child instead (:class:`BackgroundProcess`). Both are daemons: an interrupted study exits
at once instead of waiting for a figure.
"""

from __future__ import annotations

import multiprocessing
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


class BackgroundProcess(Generic[T]):
    """``fn(*args)`` in a forked daemon child process; :meth:`result` waits for its value.

    The child starts with a copy of this process (its imports too) and sends back the value, or
    the exception it raised, pickled; so ``fn``'s value must pickle. Fork it before any other thread
    starts (a thread's locks are copied as they are). Without ``fork`` (Windows), the work runs in
    a :class:`Background` thread instead.

    Parameters
    ----------
    fn : callable
        The work.
    name : str
        The child process's name.
    """

    def __init__(self, fn: Callable[..., T], *args: Any, name: str = "background") -> None:
        self.name = name
        if "fork" not in multiprocessing.get_all_start_methods():
            self._thread: Background[T] | None = Background(fn, *args, name=name)
            return
        self._thread = None
        ctx = multiprocessing.get_context("fork")
        self._receive, send = ctx.Pipe(duplex=False)
        self._process = ctx.Process(target=_child, args=(send, fn, args), name=name, daemon=True)
        self._process.start()
        send.close()  # the child's end: EOF here if the child dies without a word

    def result(self) -> T:
        """The work's return value; its exception if it failed, ``RuntimeError`` if the child died."""
        if self._thread is not None:
            return self._thread.result()
        try:
            ok, value = self._receive.recv()
        except EOFError:
            self._process.join()
            raise RuntimeError(f"{self.name}: the process ended without a result "
                               f"(exit code {self._process.exitcode})") from None
        finally:
            self._receive.close()
        self._process.join()
        if not ok:
            raise value
        return value


def _child(send: Any, fn: Callable[..., Any], args: tuple) -> None:
    """A :class:`BackgroundProcess`'s child: ``fn(*args)``'s value or exception, sent to the parent."""
    try:
        message = (True, fn(*args))
    except BaseException as exc:  # noqa: BLE001 -- handed to the parent's result()
        message = (False, exc)
    try:
        send.send(message)
    except Exception as exc:  # noqa: BLE001 -- an unpicklable value or exception: its text instead
        send.send((False, RuntimeError(f"{type(exc).__name__}: {exc}")))
