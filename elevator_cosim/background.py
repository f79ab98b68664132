"""Work a study does beside its runner: one call in a daemon thread of this process.

The batched runner spends most of its time in code that releases the GIL (the compiled Newmark
step, NumPy's and SciPy's loops), so a second thread drawing the report's figures or computing
the ride figures of a finished chunk runs on the other core meanwhile. The thread is a daemon:
an interrupted study exits at once instead of waiting for a figure.
"""

from __future__ import annotations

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
