"""Supervised runs: the simulation in a forked child, its death by a signal a one-line failure.

:func:`supervised` runs a function in a child process made with ``fork`` (the
resolved system, the progress bar and everything else the parent prepared are
inherited, nothing is re-imported: see :data:`STARTUP` in the README for the
measured cost) and returns its result, or raises what it raised. Before the
fork the parent maps a :class:`cosim.blackbox.BlackBox` into shared memory; the
child's master writes the component, FMI function and step in progress into
it. When the child dies by a signal (an FMU's segfault, the OOM killer) the
parent raises :class:`Crashed` with ``component cfd crashed (SIGSEGV) in
fmi2DoStep at t = 15.000 s``; the rows the child streamed to disk are kept.

Signals
    The child runs in its own process group, so a terminal's Ctrl-C reaches the
    parent only, which forwards SIGINT and SIGTERM to the child once per signal:
    the first stops the run after the step in progress (the child's
    :func:`cosim.execution.deferred_interrupts`), the second aborts it; a child
    that still has not ended :data:`KILL_AFTER` seconds after the second (an FMU
    stuck in C) is killed and reported with the call in progress. The child gets
    SIGTERM when its parent dies (Linux ``PR_SET_PDEATHSIG``), so ``kill -9``
    of the CLI still ends the simulation cleanly with its rows on disk.

Hangs
    With ``hang_timeout`` (``run --hang-timeout``, or ``$ELEVCOSIM_HANG_TIMEOUT``
    for every supervised run, e.g. on Dask workers) a child whose black box has
    not changed for that long (no FMI call returned) is killed and reported as
    :class:`Crashed` with ``hung`` instead of a signal name.

Output
    The child's ``sys.stdout``/``sys.stderr`` (log messages, the progress bar)
    go through a pipe that the parent copies to its own ``sys.stderr``, so they
    appear wherever the parent's would (a terminal, a captured test stream).

``ELEVCOSIM_SUPERVISE=0`` runs the function in this process instead (no crash
protection); so does a platform without ``fork``.
"""

from __future__ import annotations

import codecs
import ctypes
import faulthandler
import io
import logging
import os
import pickle
import select
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any, Callable, TypeVar

from cosim import blackbox
from cosim import execution as _execution
from cosim.errors import CosimError

log = logging.getLogger(__name__)

T = TypeVar("T")
ENV_SWITCH = "ELEVCOSIM_SUPERVISE"
ENV_HANG = "ELEVCOSIM_HANG_TIMEOUT"
#: seconds a child may take to end after the second forwarded signal before it is killed
KILL_AFTER = 3.0
_POLL = 0.1
_PR_SET_PDEATHSIG = 1


class Crashed(CosimError):
    """The simulation process died by a signal (or was killed as hung): what was in progress.

    Attributes
    ----------
    signal_name : str
        ``"SIGSEGV"`` ... or ``"hung"``.
    record : cosim.blackbox.Record
        Component, FMI function and time in progress, from the black box.
    """

    def __init__(self, signal_name: str, record: blackbox.Record, hung_for: float | None = None) -> None:
        self.signal_name = signal_name
        self.record = record
        self.hung_for = hung_for
        super().__init__(self.line(), instance=record.component, function=record.function, time=record.time)

    def line(self) -> str:
        """``component cfd crashed (SIGSEGV) in fmi2DoStep at t = 15.000 s``."""
        who = f"component {self.record.component}" if self.record.component else "the simulation"
        if self.signal_name == "hung":
            what = f"hung (no FMI call returned for {self.hung_for:g} s; killed)"
        elif self.signal_name == "SIGKILL-after-interrupt":
            what = "did not stop after the interrupt (killed)"
        else:
            what = f"crashed ({self.signal_name})"
        where = self.record.where()
        return f"{who} {what}{' ' + where if where else ''}"

    @property
    def after_interrupt(self) -> bool:
        """Killed because it did not stop after a second Ctrl-C (the CLI exits 130, not 1)."""
        return self.signal_name == "SIGKILL-after-interrupt"

    def manifest_status(self) -> str:
        """``failed: component cfd crashed (SIGSEGV) in fmi2DoStep at t = 15.000 s``."""
        return f"failed: {self.line()}"

    def _format(self) -> str:
        return self.detail

    def __reduce__(self) -> tuple:
        return (type(self), (self.signal_name, self.record, self.hung_for), {"results": self.results})


def enabled() -> bool:
    """Whether runs are supervised here: ``fork`` exists and ``ELEVCOSIM_SUPERVISE`` is not ``0``."""
    off = os.environ.get(ENV_SWITCH, "1").strip().lower() in ("0", "false", "no", "off")
    return hasattr(os, "fork") and not off


def default_hang_timeout() -> float | None:
    """``$ELEVCOSIM_HANG_TIMEOUT`` in seconds, or ``None`` (no hang detection)."""
    text = os.environ.get(ENV_HANG, "").strip()
    try:
        value = float(text) if text else 0.0
    except ValueError:
        log.warning("ignoring %s=%r (not a number of seconds)", ENV_HANG, text)
        return None
    return value if value > 0 else None


def supervised(target: Callable[[], T], hang_timeout: float | None = None) -> T:
    """``target()`` in a supervised child process (see the module docstring); its result.

    Parameters
    ----------
    target : callable
        Runs in the child; its return value (or exception) must pickle.
    hang_timeout : float, optional
        Kill a child whose black box stands still this long [s]; default
        :func:`default_hang_timeout`.

    Raises
    ------
    Crashed
        The child died by a signal, or hung.
    BaseException
        Whatever ``target`` raised in the child.
    """
    if not enabled():
        return target()
    if hang_timeout is None:
        hang_timeout = default_hang_timeout()
    box = blackbox.BlackBox()
    result_r, result_w = os.pipe()
    output_r, output_w = os.pipe()
    sys.stdout.flush()
    sys.stderr.flush()
    flag = _execution.active_stop_flag()
    already = flag is not None and flag.is_set()  # the child's copy of the flag says so too
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child's coverage is not collected
        os.close(result_r)
        os.close(output_r)
        _child(target, box, result_w, output_w, os.getppid())
    os.close(result_w)
    os.close(output_w)
    # a signal deferred by the parent between the fork and the forwarder would never reach the child
    late = None if flag is None or already else flag
    return _supervise(pid, box, result_r, output_r, hang_timeout, late)


def execute_supervised(system: Any, progress: Any, loop: dict[str, Any], csv_path: Path,
                       hang_timeout: float | None = None) -> tuple[Any, BaseException | None]:
    """:func:`elevator_cosim.cli.execute` in a supervised child that streams ``results.csv``.

    Parameters
    ----------
    system : cosim.system.ResolvedSystem
    progress : elevator_cosim.cli._Progress
        Drawn (and closed) by the child.
    loop : dict
        Receives the child's step loop (``step_kernel``, ``reason``).
    csv_path : Path
        The :class:`cosim.observers.CSVObserver` stream (flushed every second and block).
    hang_timeout : float, optional
        See :func:`supervised`.

    Returns
    -------
    (pandas.DataFrame or None, BaseException or None)
        The results and the error as :func:`~elevator_cosim.cli.execute` returns
        them; after a crash the rows read back from ``csv_path`` and the :class:`Crashed`.
    """
    from cosim.observers import CSVObserver, drop_partial_line
    from elevator_cosim.cli import execute

    _preload()

    def child() -> tuple[Any, BaseException | None, dict[str, Any]]:
        progress(0, system.n_steps)  # the bar appears before the FMUs are loaded
        try:
            results, error = execute(system, progress, loop, [CSVObserver(csv_path)])
        finally:
            progress.close()
        if error is not None:
            error.results = None  # sent once, as ``results``
        return results, error, dict(loop)

    try:
        results, error, child_loop = supervised(child, hang_timeout)
    except Crashed as crash:
        if csv_path.is_file():
            drop_partial_line(csv_path)  # killed in a write: its last line may be cut
        return rows_on_disk(csv_path), crash
    loop.update(child_loop)
    return results, error


def _preload() -> None:
    """Import (and load the kernel) before the fork: what the child imports, the parent imports
    again to unpickle the results (pandas alone ~0.3 s); inherited, it costs nothing."""
    import pandas  # noqa: F401 -- the results come back as a DataFrame

    from cosim import execution, kernel  # noqa: F401

    if kernel.enabled_by_environment():
        kernel.library()


def rows_on_disk(csv_path: Path) -> Any:
    """The rows a dead process left in its CSV stream (``None`` if it wrote none)."""
    import pandas as pd

    try:
        return pd.read_csv(csv_path)
    except (OSError, pd.errors.EmptyDataError):
        return None


def killed_runs(out: Path) -> list[Path]:
    """Staging folders of earlier runs into ``out`` whose process is gone and that hold rows.

    A run stages in ``.<name>.partial-<pid>-*`` (see :func:`elevator_cosim.cli.fresh_folder`).
    A ``results.csv`` whose last line the kill cut is cut back to its last complete line.
    """
    from cosim.observers import drop_partial_line

    found = []
    for folder in sorted(out.parent.glob(f".{out.name}.partial-*")):
        pid_text = folder.name.rsplit(".partial-", 1)[-1].split("-", 1)[0]
        if pid_text.isdigit() and not _alive(int(pid_text)) and (folder / "results.csv").is_file():
            if drop_partial_line(folder / "results.csv"):
                log.info("removed the cut last line of %s", folder / "results.csv")
            found.append(folder.resolve())
    return found


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


# ----------------------------------------------------------------------------- the child


def _child(target: Callable[[], Any], box: blackbox.BlackBox, result_w: int, output_w: int,
           parent: int) -> None:  # pragma: no cover - runs in the forked child
    code = 0
    try:
        os.setpgid(0, 0)  # a terminal's Ctrl-C goes to the parent, which forwards it once
        _die_with(parent)
        if faulthandler.is_enabled():
            faulthandler.disable()  # the parent reports a crash; no traceback dump on the way
        stream = io.TextIOWrapper(io.FileIO(output_w, "w", closefd=False), encoding="utf-8",
                                  errors="replace", line_buffering=True, write_through=True)
        sys.stdout = sys.stderr = stream
        blackbox.activate(box)
        box.struct.alive = 1  # signals from now on are not lost in the after-fork reset
        try:
            payload: tuple[str, Any] = ("ok", target())
        except BaseException as exc:  # noqa: BLE001 -- handed to the parent, which raises it
            payload = ("raise", exc)
        try:
            data = pickle.dumps(payload, protocol=pickle.HIGHEST_PROTOCOL)
        except Exception as exc:  # noqa: BLE001 -- an unpicklable result or exception
            data = pickle.dumps(("raise", RuntimeError(f"{type(payload[1]).__name__}: {payload[1]} "
                                                       f"(not picklable: {exc})")))
        with open(result_w, "wb", closefd=False) as fh:
            fh.write(data)
        stream.flush()
    except BaseException:  # noqa: BLE001 -- e.g. the parent is gone (broken pipe)
        code = 70
    finally:
        os._exit(code)


def _die_with(parent: int) -> None:  # pragma: no cover - runs in the forked child
    """SIGTERM this process when the parent dies (Linux); a clean stop with the rows kept."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    except (OSError, AttributeError):
        return
    if os.getppid() != parent:  # it died before prctl
        os.kill(os.getpid(), signal.SIGTERM)


# ----------------------------------------------------------------------------- the parent


class _Forwarder:
    """Forwards SIGINT/SIGTERM to the child while installed (main thread only); counts them.

    Until the child says it is alive (``box.alive``) signals are held: Python's
    after-fork reset in the child would drop a signal that arrives during it.
    """

    def __init__(self, pid: int, box: blackbox.BlackBox) -> None:
        self.pid, self.box, self.count, self.last = pid, box, 0, 0.0
        self.previous: dict[int, Any] = {}
        self.held: list[int] = []

    def __enter__(self) -> "_Forwarder":
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self.previous[sig] = signal.signal(sig, self._forward)
        return self

    def _forward(self, signum: int, frame: Any) -> None:
        self.count += 1
        self.last = time.monotonic()
        self.held.append(signum)
        self.release()

    def release(self) -> None:
        """Send the held signals once the child is alive."""
        if not self.held or not self.box.struct.alive:
            return
        held, self.held = self.held, []
        for signum in held:
            try:
                os.kill(self.pid, signum)
            except ProcessLookupError:
                pass

    def __exit__(self, *exc: Any) -> None:
        for sig, handler in self.previous.items():
            signal.signal(sig, handler)


def _supervise(pid: int, box: blackbox.BlackBox, result_r: int, output_r: int,
               hang_timeout: float | None, late: Any = None) -> Any:
    chunks: list[bytes] = []
    decoder = codecs.getincrementaldecoder("utf-8")(errors="replace")
    open_fds = {result_r, output_r}
    killed: tuple[str, float | None] | None = None
    last_state, last_change = None, time.monotonic()
    with _Forwarder(pid, box) as forwarder:
        if late is not None and late.is_set():
            forwarder._forward(getattr(late, "signum", None) or signal.SIGINT, None)
        while open_fds:
            forwarder.release()
            try:
                ready, _, _ = select.select(list(open_fds), [], [], _POLL)
            except InterruptedError:  # pragma: no cover - PEP 475 retries select
                continue
            for fd in ready:
                data = os.read(fd, 1 << 16)
                if not data:
                    open_fds.discard(fd)
                    os.close(fd)
                elif fd == result_r:
                    chunks.append(data)
                else:
                    sys.stderr.write(decoder.decode(data))
                    sys.stderr.flush()
            now = time.monotonic()
            state = _box_state(box)
            if state != last_state:
                last_state, last_change = state, now
            if killed is None and hang_timeout is not None and now - last_change > hang_timeout:
                killed = ("hung", hang_timeout)
                _kill(pid)
            if killed is None and forwarder.count >= 2 and now - forwarder.last > KILL_AFTER:
                killed = ("SIGKILL-after-interrupt", None)
                _kill(pid)
        _, status = os.waitpid(pid, 0)
    for fd in open_fds:
        os.close(fd)
    tail = decoder.decode(b"", final=True)
    if tail:
        sys.stderr.write(tail)
    if killed is not None:
        raise Crashed(killed[0], box.record(), killed[1])
    if os.WIFSIGNALED(status):
        raise Crashed(signal.Signals(os.WTERMSIG(status)).name, box.record())
    if not chunks:
        raise Crashed(f"exit status {os.waitstatus_to_exitcode(status)}", box.record())
    kind, value = pickle.loads(b"".join(chunks))
    if kind == "raise":
        raise value
    return value


def _box_state(box: blackbox.BlackBox) -> bytes:
    """The box's call fields as bytes (a NaN time compares equal to itself this way)."""
    return box.head()


def _kill(pid: int) -> None:
    try:
        os.kill(pid, signal.SIGKILL)
    except ProcessLookupError:
        pass


__all__ = ["Crashed", "default_hang_timeout", "enabled", "execute_supervised", "killed_runs", "rows_on_disk",
           "supervised"]
