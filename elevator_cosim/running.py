"""One run of a resolved system, below both the CLI and its supervisor.

:func:`execute` runs a :class:`cosim.system.ResolvedSystem` through
:class:`cosim.execution.Execution` and returns ``(results, error)`` instead of
raising, so that a caller can always write what was recorded. The CLI
(:mod:`elevator_cosim.cli`) calls :func:`execute` through the supervised child of
:mod:`elevator_cosim.supervise`, which imports this module, not the CLI.
"""

from __future__ import annotations

from typing import Any, Callable, Sequence


def execute(system: Any, progress: Callable[[int, int], None] | None,
            loop: dict[str, Any] | None = None, observers: Sequence[Any] = (),
            frames: bool = True) -> tuple[Any, BaseException | None]:
    """Run through :class:`cosim.execution.Execution`; return (results, error or None).

    A failed or interrupted run returns the partial results attached to the
    exception (``exc.results``) so they can still be written. ``loop``, if given,
    receives which step loop ran (``step_kernel``: bool, ``reason``: why not) and, when an FMU
    ended the simulation, ``ended_by`` (``[component, time]``).
    ``observers``: extra observers (e.g. the CSV stream of :func:`elevator_cosim.cli.run_system`).
    ``frames=False``: the results as :class:`cosim.observers.Rows` (pickled into a DataFrame;
    pandas is not imported here), see :class:`cosim.execution.Execution`.
    """
    from cosim.errors import CosimError
    from cosim.execution import Execution

    execution = None
    try:
        with Execution(system, observers, frames=frames) as execution:
            try:
                return execution.run(progress=progress), None
            except (CosimError, KeyboardInterrupt) as exc:
                partial = getattr(exc, "results", None)
                return (execution.results() if partial is None else partial), exc
    except (CosimError, KeyboardInterrupt) as exc:  # failed or interrupted before the first step
        return getattr(exc, "results", None), exc
    finally:
        if loop is not None and execution is not None:
            loop.update(step_kernel=execution.kernel_used, reason=execution.kernel_reason)
            if execution.ended_by is not None:
                loop["ended_by"] = list(execution.ended_by)


def one_line(exc: BaseException) -> str:
    """An exception as one line (an ``OSError`` as ``file: reason``)."""
    if isinstance(exc, OSError) and exc.strerror and exc.filename:
        return f"{exc.filename}: {exc.strerror}"
    text = str(exc).strip() or type(exc).__name__
    return " ".join(text.split())


__all__ = ["execute", "one_line"]
