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
``supervised(meanwhile=...)`` gives the parent work of its own while the child
runs (``run`` imports pandas and matplotlib there: the child returns its rows as
:class:`cosim.observers.Rows` and never imports either).

Signals
    The child runs in its own process group, so a terminal's Ctrl-C reaches the
    parent only. The parent forwards the first SIGINT or SIGTERM to the child,
    which stops after the step in progress (:func:`cosim.execution.deferred_interrupts`),
    and says at once what it waits for: ``stopping after component m returns from
    fmi3DoStep (Ctrl-C again to abort)`` when no FMI call has returned for 0.25 s (a long
    call), else ``stopping after the step in progress``. The second signal, or the end of the
    SIGTERM grace (:data:`TERM_GRACE`, ``run --term-grace``) while the call has not
    returned, aborts the child: its watchdog thread writes the rows it holds
    (:func:`cosim.observers.salvage`, whole lines) and ends the process at once, even
    inside an FMU call that never returns; :class:`Aborted` (a ``KeyboardInterrupt``,
    so exit 130 or 143) carries the call in progress. A child still alive
    :data:`KILL_AFTER` seconds later is killed.

No orphans
    The child watches a pipe whose only writer is the parent (the lifeline): when
    the parent dies (``kill -9``, a caller's timeout), the watchdog sees the pipe
    close, asks for a stop after the step in progress and, :data:`ORPHAN_GRACE`
    seconds later (0.25 s once no FMI call has returned for that long: a call that does
    not return), salvages the rows and exits. Its output pipes close with it; the
    isolated FMU processes (:mod:`cosim.isolated`) and Dask's worker processes die with
    their parents too.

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
ENV_TERM_GRACE = "ELEVCOSIM_TERM_GRACE"
#: seconds a child may take to end after it was told to abort before it is killed
KILL_AFTER = 3.0
#: seconds after a SIGTERM before a child whose FMU call has not returned is aborted (``run --term-grace``)
TERM_GRACE = 10.0
#: seconds an orphaned child (its parent died) gets to stop after its step before it salvages and exits
ORPHAN_GRACE = 1.0
#: seconds without an FMI call returning after which an orphaned child stops waiting for its step
_STILL = 0.25
#: the exit status of a child that aborted itself (its rows written)
ABORT_EXIT = 75
_ABORT = b"A"
_POLL = 0.1
#: the lifelines' write ends this process holds (a forked child closes those that are not its own)
_LIFELINES: set[int] = set()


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
        else:
            what = f"crashed ({self.signal_name})"
        where = self.record.where()
        return f"{who} {what}{' ' + where if where else ''}"

    def manifest_status(self) -> str:
        """``failed: component cfd crashed (SIGSEGV) in fmi2DoStep at t = 15.000 s``."""
        return f"failed: {self.line()}"

    def _format(self) -> str:
        return self.detail

    def __reduce__(self) -> tuple:
        return (type(self), (self.signal_name, self.record, self.hung_for), {"results": self.results})


class Aborted(_execution.Interrupted):
    """A run aborted by a second Ctrl-C, or by the end of the SIGTERM grace: the rows on disk are its rows.

    Attributes
    ----------
    record : cosim.blackbox.Record
        What was in progress when the child was told to abort.
    grace : float or None
        The SIGTERM grace that ran out (``None``: a second signal).
    """

    def __init__(self, signum: int, record: blackbox.Record, grace: float | None = None) -> None:
        super().__init__(record.time, signum)
        self.record, self.grace = record, grace
        self.args = (self.line(),)

    def line(self) -> str:
        """``component m aborted in fmi3DoStep at t = 0.200 s (the 10 s SIGTERM grace ran out)``."""
        who = f"component {self.record.component}" if self.record.component else "the simulation"
        where = self.record.where()
        why = (f"the {self.grace:g} s SIGTERM grace ran out" if self.grace is not None
               else "second Ctrl-C" if self.signum == signal.SIGINT else "second signal")
        return f"{who} aborted{' ' + where if where else ''} ({why})"

    def __reduce__(self) -> tuple:
        return (type(self), (self.signum, self.record, self.grace), self.__dict__)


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


def default_term_grace() -> float:
    """``$ELEVCOSIM_TERM_GRACE`` in seconds, else :data:`TERM_GRACE`."""
    text = os.environ.get(ENV_TERM_GRACE, "").strip()
    try:
        return float(text) if text else TERM_GRACE
    except ValueError:
        log.warning("ignoring %s=%r (not a number of seconds)", ENV_TERM_GRACE, text)
        return TERM_GRACE


def supervised(target: Callable[[], T], hang_timeout: float | None = None, term_grace: float | None = None,
               meanwhile: Callable[[], Any] | None = None) -> T:
    """``target()`` in a supervised child process (see the module docstring); its result.

    Parameters
    ----------
    target : callable
        Runs in the child; its return value (or exception) must pickle.
    hang_timeout : float, optional
        Kill a child whose black box stands still this long [s]; default
        :func:`default_hang_timeout`.
    term_grace : float, optional
        Seconds after a SIGTERM before a child that has not stopped is aborted;
        default :func:`default_term_grace`.
    meanwhile : callable, optional
        Work of this process that does not need the result (e.g. importing what the
        caller needs next): run on a thread started after the fork (the child never has
        it) and joined before this returns; what it raises is logged and dropped.
        Not run when runs are not supervised here.

    Raises
    ------
    Crashed
        The child died by a signal, or hung.
    Aborted
        A second signal, or the SIGTERM grace, aborted the child.
    BaseException
        Whatever ``target`` raised in the child.
    """
    if not enabled():
        return target()
    if hang_timeout is None:
        hang_timeout = default_hang_timeout()
    if term_grace is None:
        term_grace = default_term_grace()
    box = blackbox.BlackBox()
    result_r, result_w = os.pipe()
    output_r, output_w = os.pipe()
    life_r, life_w = os.pipe()
    sys.stdout.flush()
    sys.stderr.flush()
    flag = _execution.active_stop_flag()
    # from before the fork on, a signal is counted here and forwarded once the child can hear it
    with _Forwarder(box) as forwarder:
        already = flag is not None and flag.is_set()  # the child starts stopped
        pid = os.fork()
        if pid == 0:  # pragma: no cover - the child's coverage is not collected
            os.close(result_r)
            os.close(output_r)
            os.close(life_w)
            _child(target, box, result_w, output_w, life_r, already)
        os.close(result_w)
        os.close(output_w)
        os.close(life_r)
        _LIFELINES.add(life_w)
        helper = _start(meanwhile)
        try:
            # a child that starts stopped had its first signal: the next one is the second, an abort
            first = flag.signum if already else None
            return _Supervisor(pid, box, forwarder, life_w, hang_timeout, term_grace, first).run(result_r, output_r)
        finally:
            _LIFELINES.discard(life_w)
            os.close(life_w)
            if helper is not None:
                helper.join()


def _start(work: Callable[[], Any] | None) -> threading.Thread | None:
    """``work()`` on a daemon thread (its exception logged), or ``None`` without work."""
    if work is None:
        return None

    def run() -> None:
        try:
            work()
        except Exception:  # noqa: BLE001 -- the caller does the work again and sees the error there
            log.debug("work beside the supervised child failed", exc_info=True)

    thread = threading.Thread(target=run, name="supervise-meanwhile", daemon=True)
    thread.start()
    return thread


def execute_supervised(system: Any, progress: Any, loop: dict[str, Any], csv_path: Path,
                       hang_timeout: float | None = None, term_grace: float | None = None,
                       meanwhile: Callable[[], Any] | None = None) -> tuple[Any, BaseException | None]:
    """:func:`elevator_cosim.running.execute` in a supervised child that streams ``results.csv``.

    Parameters
    ----------
    system : cosim.system.ResolvedSystem
    progress : elevator_cosim.cli._Progress
        Drawn (and closed) by the child.
    loop : dict
        Receives the child's step loop (``step_kernel``, ``reason``, ``ended_by``).
    csv_path : Path
        The :class:`cosim.observers.CSVObserver` stream (flushed every second and block,
        the kernel's block in progress in its journal).
    hang_timeout, term_grace : float, optional
        See :func:`supervised`.
    meanwhile : callable, optional
        Work of this process while the child runs (see :func:`supervised`), e.g. importing
        pandas, which the results need.

    Returns
    -------
    (pandas.DataFrame or None, BaseException or None)
        The results and the error as :func:`~elevator_cosim.running.execute` returns
        them; after a crash or an abort the rows read back from ``csv_path`` (whole
        lines, the kernel's block in progress included) and the :class:`Crashed` or
        :class:`Aborted`.
    """
    from cosim.observers import CSVObserver, Rows
    from elevator_cosim.running import execute

    _preload()

    def child() -> tuple[Any, BaseException | None, dict[str, Any]]:
        progress(0, system.n_steps)  # the bar appears before the FMUs are loaded
        try:
            # Rows, not a DataFrame: they unpickle into one here, and the child never imports pandas
            results, error = execute(system, progress, loop, [CSVObserver(csv_path)], frames=False)
        finally:
            progress.close()
        if error is not None:
            error.results = None  # sent once, as ``results``
        return results, error, dict(loop)

    try:
        results, error, child_loop = supervised(child, hang_timeout, term_grace, meanwhile)
    except (Crashed, Aborted) as stop:
        salvage_rows(csv_path)
        return rows_on_disk(csv_path), stop
    loop.update(child_loop)
    if isinstance(results, Rows):  # not supervised here (ELEVCOSIM_SUPERVISE=0): not pickled either
        results = results.to_dataframe()
    return results, error


def _preload() -> None:
    """Import the master (and load the kernel) before the fork: both processes use it, and
    inherited it costs nothing. Not pandas: the child returns :class:`cosim.observers.Rows`, and
    the parent can import pandas while the child steps (``execute_supervised(meanwhile=...)``)."""
    from cosim import execution, kernel  # noqa: F401

    if kernel.enabled_by_environment():
        kernel.library()


def salvage_rows(csv_path: Path) -> int:
    """What a dead writer left in ``csv_path``: its cut last line removed, the kernel block it was
    in appended (:func:`cosim.observers.recover_block`); returns the rows appended."""
    from cosim.observers import drop_partial_line, recover_block

    if not csv_path.is_file():
        return 0
    if drop_partial_line(csv_path):  # killed in a write: its last line may be cut
        log.info("removed the cut last line of %s", csv_path)
    return recover_block(csv_path)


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
    A ``results.csv`` whose last line the kill cut is cut back to its last complete line,
    and the kernel block the run was in is appended (:func:`salvage_rows`).
    """
    found = []
    for folder in sorted(out.parent.glob(f".{out.name}.partial-*")):
        pid_text = folder.name.rsplit(".partial-", 1)[-1].split("-", 1)[0]
        if pid_text.isdigit() and not _alive(int(pid_text)) and (folder / "results.csv").is_file():
            salvage_rows(folder / "results.csv")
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


def _child(target: Callable[[], Any], box: blackbox.BlackBox, result_w: int, output_w: int, life_r: int,
           stopped: bool) -> None:  # pragma: no cover - runs in the forked child
    code = 0
    try:
        os.setpgid(0, 0)  # a terminal's Ctrl-C goes to the parent, which forwards it once
        for fd in _LIFELINES:  # another supervised child's: its parent must stay its only writer
            os.close(fd)
        _LIFELINES.clear()
        if faulthandler.is_enabled():
            faulthandler.disable()  # the parent reports a crash; no traceback dump on the way
        stream = io.TextIOWrapper(io.FileIO(output_w, "w", closefd=False), encoding="utf-8",
                                  errors="replace", line_buffering=True, write_through=True)
        sys.stdout = sys.stderr = stream
        blackbox.activate(box)
        watchdog = _Watchdog(life_r)
        with _execution.deferred_interrupts(on_second=watchdog.abort_soon, announce=False) as flag:
            if stopped:
                flag.set()
            watchdog.start(flag)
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


class _Watchdog:  # pragma: no cover - runs in the forked child
    """The child's thread that ends it when the parent dies or says so, whatever the main thread does.

    It waits on the lifeline (EOF: the parent died; :data:`_ABORT`: abort), on a pipe of
    its own (:meth:`abort_soon`) and on the signal wake-up pipe (``signal.set_wakeup_fd``):
    a first signal sets the stop flag's C mirror at once, so the compiled kernel stops after
    the step in progress even before the Python handler runs; a second aborts. Aborting
    writes the rows the process holds (:func:`cosim.observers.salvage`) and calls
    ``os._exit``, which ends the main thread too, also inside an FMU call that never returns.
    """

    def __init__(self, life_r: int) -> None:
        self.life_r = life_r
        self.wake_r, self.wake_w = os.pipe()
        self.sig_r, self.sig_w = os.pipe()
        os.set_blocking(self.sig_w, False)
        self.signals = 0

    def start(self, flag: Any) -> None:
        self.flag = flag
        signal.set_wakeup_fd(self.sig_w, warn_on_full_buffer=False)
        threading.Thread(target=self._watch, name="supervise-watchdog", daemon=True).start()

    def abort_soon(self, signum: int) -> None:
        """From a signal handler: abort on the watchdog's thread (the main thread may hold a stream's lock)."""
        os.write(self.wake_w, _ABORT)

    def _watch(self) -> None:
        while True:
            ready, _, _ = select.select([self.life_r, self.wake_r, self.sig_r], [], [])
            if self.wake_r in ready:
                break
            if self.sig_r in ready and self._signalled(os.read(self.sig_r, 64)):
                break
            if self.life_r not in ready:
                continue
            data = os.read(self.life_r, 1)
            if data == _ABORT:
                break
            if not data:  # the parent died: stop after the step in progress, or end anyway
                self._orphaned()
                break
        _abort()

    def _orphaned(self) -> None:
        """Ask the main thread to stop after its step and give it :data:`ORPHAN_GRACE` seconds, less
        if no FMI call returns meanwhile (the black box stands still: a call that does not return)."""
        self.flag.signum = signal.SIGTERM
        self.flag.set()
        box = blackbox.active()
        t0 = last_change = time.monotonic()
        state = None if box is None else box.head()
        while time.monotonic() - t0 < ORPHAN_GRACE:
            time.sleep(0.05)
            now_state = None if box is None else box.head()
            if now_state != state:
                state, last_change = now_state, time.monotonic()
            elif time.monotonic() - last_change > _STILL:
                return

    def _signalled(self, signums: bytes) -> bool:
        """Signals that reached the child: the first stops the kernel's loop; True for a second."""
        for signum in signums:
            self.signals += 1
            if self.signals == 1 and not self.flag.is_set():
                self.flag.signum = signum
                self.flag.c_flag.value = 1  # the Python handler sets the flag itself when it runs
        return self.signals >= 2


def _abort() -> None:  # pragma: no cover - runs in the forked child
    from cosim.observers import salvage

    try:
        salvage()
    finally:
        os._exit(ABORT_EXIT)


# ----------------------------------------------------------------------------- the parent


class _Forwarder:
    """Counts SIGINT/SIGTERM while installed (main thread only); the supervisor forwards them."""

    def __init__(self, box: blackbox.BlackBox) -> None:
        self.box = box
        self.signals: list[int] = []
        self.previous: dict[int, Any] = {}

    def __enter__(self) -> "_Forwarder":
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self.previous[sig] = signal.signal(sig, self._count)
        return self

    def _count(self, signum: int, frame: Any) -> None:
        self.signals.append(signum)

    def __exit__(self, *exc: Any) -> None:
        for sig, handler in self.previous.items():
            signal.signal(sig, handler)
        flag = _execution.active_stop_flag()
        if flag is not None and self.signals and not flag.is_set():  # the caller's flag learns of them
            flag.signum = self.signals[0]
            flag.set()


class _Supervisor:
    """The parent's loop over one child: output, result, signals, grace, hang and kill."""

    def __init__(self, pid: int, box: blackbox.BlackBox, forwarder: _Forwarder, life_w: int,
                 hang_timeout: float | None, term_grace: float, first: int | None = None) -> None:
        self.pid, self.box, self.forwarder, self.life_w = pid, box, forwarder, life_w
        self.hang_timeout, self.term_grace = hang_timeout, term_grace
        self.handled = 0  # signals acted on
        self.first = first  # the first signal (forwarded, or had before the fork)
        self.grace_ends: float | None = None
        self.aborted: tuple[float, blackbox.Record, float | None] | None = None  # when, what, grace
        self.killed: tuple[str, float | None] | None = None
        self.last_change = time.monotonic()  # when the black box last changed (an FMI call began)

    def run(self, result_r: int, output_r: int) -> Any:
        chunks: list[bytes] = []
        decoder = codecs.getincrementaldecoder("utf-8")(errors="replace")
        open_fds = {result_r, output_r}
        last_state = None
        while open_fds:
            self._signals()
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
            state = _box_state(self.box)
            if state != last_state:
                last_state, self.last_change = state, now
            if self.killed is None and self.hang_timeout is not None and now - self.last_change > self.hang_timeout:
                self.killed = ("hung", self.hang_timeout)
                _kill(self.pid)
            if self.grace_ends is not None and now > self.grace_ends and self.aborted is None:
                self._abort(self.term_grace)
            if self.aborted is not None and self.killed is None and now - self.aborted[0] > KILL_AFTER:
                self.killed = ("aborted", None)
                _kill(self.pid)
        _, status = os.waitpid(self.pid, 0)
        for fd in open_fds:
            os.close(fd)
        tail = decoder.decode(b"", final=True)
        if tail:
            sys.stderr.write(tail)
        return self._outcome(status, b"".join(chunks))

    def _signals(self) -> None:
        """Act on the signals counted since the last look, once the child can hear them."""
        signals = self.forwarder.signals
        if self.handled == len(signals) or not self.box.struct.alive:
            return
        for signum in signals[self.handled:]:
            self.handled += 1
            if self.first is None:
                self.first = signum
                self._forward(signum)
            elif self.aborted is None:
                self._abort(None)

    def _forward(self, signum: int) -> None:
        try:
            os.kill(self.pid, signum)
        except ProcessLookupError:
            return
        if signum == signal.SIGTERM:
            self.grace_ends = time.monotonic() + self.term_grace
        self._announce(signum)

    def _announce(self, signum: int) -> None:
        """The one line a forwarded signal gets, at once: the call the run waits for when no FMI call
        has returned for :data:`_STILL` seconds (a long call), else the step in progress."""
        record = self.box.record()
        named = time.monotonic() - self.last_change >= _STILL and record.component and record.function
        waits = f"component {record.component} returns from {record.function}" if named else "the step in progress"
        again = "Ctrl-C again to abort"
        if signum == signal.SIGTERM:
            again = f"aborted after {self.term_grace:g} s; {again}"
        log.warning("stopping after %s (%s)", waits, again)

    def _abort(self, grace: float | None) -> None:
        """Tell the child to write its rows and end now (its watchdog), and start the kill timer."""
        self.aborted = (time.monotonic(), self.box.record(), grace)
        try:
            os.write(self.life_w, _ABORT)
        except OSError:  # the child is gone already
            pass

    def _outcome(self, status: int, data: bytes) -> Any:
        payload = None
        if data:
            try:
                payload = pickle.loads(data)
            except Exception:  # noqa: BLE001 -- cut by an abort or a kill in the write
                payload = None
        if self.aborted is not None and payload is None:
            _, record, grace = self.aborted
            raise Aborted(self.first or signal.SIGINT, record, grace)
        if self.killed is not None and payload is None:
            raise Crashed(self.killed[0], self.box.record(), self.killed[1])
        if os.WIFSIGNALED(status) and payload is None:
            raise Crashed(signal.Signals(os.WTERMSIG(status)).name, self.box.record())
        if payload is None:
            raise Crashed(f"exit status {os.waitstatus_to_exitcode(status)}", self.box.record())
        kind, value = payload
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


__all__ = ["ABORT_EXIT", "Aborted", "Crashed", "default_hang_timeout", "default_term_grace", "enabled",
           "execute_supervised", "killed_runs", "rows_on_disk", "salvage_rows", "supervised"]
