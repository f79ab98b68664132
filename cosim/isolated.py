"""An FMU in its own process behind the :class:`~cosim.simulator.Simulator` interface.

``process = "separate"`` on a scenario component (``run --isolate`` for every
non-builtin FMU) makes :func:`cosim.execution.open_slave` return an
:class:`IsolatedSlave`: entering it forks a server process that opens the FMU
as an ordinary :class:`~cosim.slave.Slave`; the master's process never loads
the FMU's library. A crash of the FMU (a segfault, an abort) kills only the
server: the next call raises :class:`~cosim.errors.FMUError` naming the
component, the FMI function in progress (from the server's
:mod:`cosim.blackbox`) and the time, so the run fails as after an
``fmi2Error``: its rows are kept and the other components are closed properly.

Transport
    Values go through shared memory: each bound reader and writer
    (:meth:`IsolatedSlave.real_reader`, :meth:`IsolatedSlave.real_writer`) owns
    a slice of one anonymous shared map. Calls go through a pipe pair: a fixed
    header (operation, ``t``, ``h``, payload length) plus a pickled payload for
    the rare calls (set-up, events, state). A writer only copies its values into
    the map and marks them pending; the server applies pending writes before any
    operation, and a step request runs ``setReal`` (pending), ``doStep`` and every
    bound ``getReal`` into the map in one round trip, so the master's
    set/step/get of one step cost one request. A reader whose values are not
    fresh (a write or step came after its last read) asks the server.

Steps without a sleep (x86-64, more than one CPU; ``ELEVCOSIM_ISOLATED_SPIN=0`` turns it off)
    A step request is ``t``, ``h`` and a sequence number in a shared control
    block (:class:`_Control`); the server, which waits for its next request
    spinning for up to :data:`SPIN_SECONDS` before it sleeps on the pipe, sees it
    at once, and the master spins for the reply the same way. Waking a sleeping
    process costs more than the whole step here (~10 µs each way), so this saves
    two wake-ups per step. A step's reply goes down the pipe too when it is an
    error or the master has stopped spinning (``waiting``; the master then sleeps
    in ``select`` for at most a millisecond at a time, so a flag seen late costs a
    millisecond, never a hang); a crashed server shows as the pipe's end of file;
    a wake-up header (``_WAKE``) on the request pipe rouses a sleeping server.

The compiled step kernel cannot call into another process; a system with an
isolated component steps in the Python loop (``kernel_reason`` says why).
"""

from __future__ import annotations

import ctypes
import faulthandler
import logging
import mmap
import os
import pickle
import platform
import select
import signal
import struct
import sys
import time
from types import TracebackType
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from . import blackbox as _blackbox
from .description import FMUDescription
from .errors import FMUError

log = logging.getLogger(__name__)

_HEADER = struct.Struct("<Bddiq")  # operation, t, h, payload bytes, request number
_REPLY = struct.Struct("<Bi")  # 0 ok / 1 raised, payload bytes
_STEP, _READ, _CALL, _BIND_READ, _BIND_WRITE, _CLOSE, _WAKE = range(7)
_OK, _RAISED = 0, 1
_OK_REPLY = _REPLY.pack(_OK, 0)
_WAKE_HEADER = _HEADER.pack(_WAKE, 0.0, 0.0, 0, 0)
#: how long either side spins for the other before it sleeps on its pipe [s]
SPIN_SECONDS = 200e-6
_STALE_BATCH = 1024  # replies of spun steps read from the pipe at once (a pipe holds ~13 000)


def spin_enabled() -> bool:
    """Whether steps spin (x86-64's ordered stores make the control block safe without fences)."""
    if os.environ.get("ELEVCOSIM_ISOLATED_SPIN", "1").strip().lower() in ("0", "false", "no", "off"):
        return False
    return platform.machine().lower() in ("x86_64", "amd64") and (os.cpu_count() or 1) > 1


class _Control(ctypes.Structure):
    """The shared control block of one isolated FMU."""

    _fields_ = [
        ("request", ctypes.c_int64),   # number of the latest request (the master writes it last)
        ("reply", ctypes.c_int64),     # number of the latest answered request (the server writes it last)
        ("op", ctypes.c_int32),        # the latest request's operation
        ("status", ctypes.c_int32),    # the latest reply's status
        ("sleeping", ctypes.c_int32),  # the server sleeps on the pipe: wake it with _WAKE
        ("waiting", ctypes.c_int32),   # the master sleeps on the pipe: the server writes the reply there
        ("piped", ctypes.c_int64),     # number of the latest reply also written down the pipe
        ("t", ctypes.c_double),
        ("h", ctypes.c_double),
    ]


def _spin_until(control: _Control, field: str, value: int, seconds: float) -> bool:
    """Spin until ``control.<field> >= value`` or ``seconds`` have passed; whether it did."""
    get = getattr
    if seconds <= 0.0:
        return get(control, field) >= value
    deadline = time.perf_counter() + seconds
    while True:
        for _ in range(64):
            if get(control, field) >= value:
                return True
        if time.perf_counter() > deadline:
            return get(control, field) >= value
        os.sched_yield()
_MAX_BINDINGS = 1024
#: why the compiled kernel does not step a system with an isolated component
KERNEL_REASON = "runs in a separate process (process = \"separate\")"


class IsolatedSlave:
    """A :class:`~cosim.slave.Slave` in a forked server process (see the module docstring).

    Parameters
    ----------
    fmu_path, name, description, logging_on
        As for :class:`~cosim.slave.Slave`.
    capacity : int, optional
        float64 slots of the shared value map (default: room for every variable four times).
    """

    kernel_reason = KERNEL_REASON

    def __init__(self, fmu_path: str | os.PathLike, name: str, description: FMUDescription, *,
                 logging_on: bool = True, capacity: int | None = None) -> None:
        self.path, self.name, self.description, self.logging_on = fmu_path, name, description, logging_on
        self.capacity = int(capacity or max(256, 4 * len(description.variables)))
        self.time: float | None = None
        self.pid: int | None = None
        self._dead: str | None = None
        self._box = _blackbox.BlackBox()
        self._map: mmap.mmap | None = None
        self._values = np.empty(0)
        self._pending: memoryview | None = None  # per writer: 1 = values waiting for the server
        self._epoch = 0  # bumped by every write, set or step: outputs may have changed
        self._fresh_epoch = 0  # the epoch in which the last step refreshed every reader
        self._read_epoch: dict[int, int] = {}  # per reader (binding index): the epoch of its last own read
        self._used = 0
        self._n_bound = 0
        self._to_server = self._from_server = -1
        self._spin = spin_enabled()
        self._control_map = mmap.mmap(-1, ctypes.sizeof(_Control))
        self._control = _Control.from_buffer(self._control_map)
        self._seq = 0  # number of the latest request
        self._stale = 0  # replies of spun steps still in the pipe

    # -- lifecycle ------------------------------------------------------------------------

    def __enter__(self) -> "IsolatedSlave":
        self.open()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def open(self) -> None:
        """Fork the server and open the FMU there (its instantiation errors are raised here)."""
        if self.pid is not None:
            return
        self._map = mmap.mmap(-1, 8 * self.capacity + _MAX_BINDINGS)
        self._values = np.frombuffer(self._map, dtype=np.float64, count=self.capacity)
        self._pending = memoryview(self._map)[8 * self.capacity:]
        down_r, down_w = os.pipe()
        up_r, up_w = os.pipe()
        sys.stderr.flush()
        pid = os.fork()
        if pid == 0:  # pragma: no cover - the server process
            os.close(down_w)
            os.close(up_r)
            _serve(self, down_r, up_w)
        os.close(down_r)
        os.close(up_w)
        self.pid, self._to_server, self._from_server = pid, down_w, up_r
        self._request(_CALL, payload=("open", (), {}), function="instantiate")

    def close(self) -> None:
        """Terminate and free the FMU in the server, end the server (idempotent)."""
        if self.pid is None:
            return
        try:
            if self._dead is None:
                self._request(_CLOSE, function="terminate")
        except FMUError as exc:
            log.warning("%s: %s", self.name, exc)
        finally:
            for fd in (self._to_server, self._from_server):
                os.close(fd)
            self._reap(block=True)
            self.pid = None

    @property
    def healthy(self) -> bool:
        """False once the server died or the FMU failed."""
        return self._dead is None and (self.pid is None or self._call("healthy_value"))

    @property
    def can_get_and_set_state(self) -> bool:
        return self.description.can_get_and_set_state

    def c_functions(self) -> None:
        """No C entry points: the FMU lives in another process (the kernel steps in Python)."""
        return None

    # -- the Simulator interface ----------------------------------------------------------

    def setup_experiment(self, start: float, stop: float | None = None, tolerance: float | None = None) -> None:
        self.time = start
        self._call("setup_experiment", start, stop, tolerance)

    def enter_initialization_mode(self) -> None:
        self._call("enter_initialization_mode")

    def exit_initialization_mode(self) -> None:
        self._call("exit_initialization_mode")

    def stepper(self) -> Callable[[float, float], None]:
        """``step(t, h)``: pending writes, ``doStep`` and every bound read, in one request."""
        box = _blackbox.active()
        mark = None if box is None else _blackbox.marked(lambda t, h: None, self, self._prefix() + "DoStep", timed=True)
        send = self._send_step_spinning if self._spin else self._send_step

        def step(t: float, h: float) -> None:
            if mark is not None:
                mark(t, h)
            if self._dead is not None:
                raise FMUError(self._dead, instance=self.name, function="doStep", time=t)
            try:
                reply = send(t, h)
            except (OSError, EOFError):  # EOFError: a crashed server, seen while reading stale replies
                raise self._crashed("doStep", t) from None
            if reply != _OK_REPLY:
                self._reply(reply, "doStep", t)
            self._epoch += 1
            self._fresh_epoch = self._epoch
            self.time = t + h

        return step

    def _send_step(self, t: float, h: float) -> bytes:
        """A step through the pipe; the first bytes of its reply."""
        self._seq += 1
        self._read_stale()
        os.write(self._to_server, _HEADER.pack(_STEP, t, h, 0, self._seq))
        return os.read(self._from_server, _REPLY.size)

    def _send_step_spinning(self, t: float, h: float) -> bytes:
        """A step through the control block (see the module docstring); the first bytes of its reply."""
        c = self._control
        self._seq = seq = self._seq + 1
        c.t, c.h, c.op = t, h, _STEP
        c.request = seq
        if c.sleeping:
            os.write(self._to_server, _WAKE_HEADER)
        if not _spin_until(c, "reply", seq, SPIN_SECONDS):
            os.write(self._to_server, _WAKE_HEADER)  # it may have gone to sleep as we looked
            self._read_stale()
            if not self._sleep_for_reply(seq):
                return os.read(self._from_server, _REPLY.size)
        if c.piped == seq:  # an error, or the server saw us waiting: the reply is in the pipe
            if c.status != _OK:
                self._read_stale()
                return os.read(self._from_server, _REPLY.size)
            self._stale += 1
            if self._stale >= _STALE_BATCH:
                self._read_stale()
        return _OK_REPLY

    def _sleep_for_reply(self, seq: int) -> bool:
        """Sleep until reply ``seq`` is in the control block (True) or the pipe has bytes (False)."""
        c, fd = self._control, self._from_server
        c.waiting = 1
        try:
            while c.reply < seq:
                if select.select([fd], [], [], 1e-3)[0]:
                    return c.reply >= seq and c.piped != seq
            return True
        finally:
            c.waiting = 0

    def _read_stale(self) -> None:
        """Read the replies of spun steps from the pipe, so the next one read is this request's."""
        if self._stale:
            _read_exactly(self._from_server, self._stale * _REPLY.size)
            self._stale = 0

    def do_step(self, t: float, h: float, no_set_prior: bool = True) -> None:
        self._call("do_step", t, h, no_set_prior)
        self.time = t + h

    def real_reader(self, refs: Sequence[int], out: np.ndarray) -> Callable[[], None]:
        """``read()``: the values the server put into this reader's slice (asked for if not fresh)."""
        k, region = self._bind(_BIND_READ, refs)
        request, seen = self._request, self._read_epoch
        seen[k] = -1

        def read() -> None:
            epoch = self._epoch
            if self._fresh_epoch != epoch and seen[k] != epoch:
                request(_READ, float(k), function="getReal")
                seen[k] = epoch
            out[:] = region

        return read

    def real_writer(self, refs: Sequence[int], values: np.ndarray) -> Callable[[], None]:
        """``write()``: ``values`` into this writer's slice, applied by the server before its next operation."""
        k, region = self._bind(_BIND_WRITE, refs)
        pending = self._pending

        def write() -> None:
            region[:] = values
            pending[k] = 1
            self._epoch += 1  # an input changed: every output may have

        return write

    def set_values(self, values: Mapping[str, Any]) -> None:
        self._epoch += 1
        self._call("set_values", dict(values))

    def get_values(self, names: Iterable[str]) -> dict[str, Any]:
        return self._call("get_values", list(names))

    def get_state(self) -> int:
        """A token for ``fmi2GetFMUstate`` in the server."""
        return self._call("get_state_token")

    def set_state(self, state: int) -> None:
        self._epoch += 1
        self._call("set_state_token", state)

    def free_state(self, state: int) -> None:
        self._call("free_state_token", state)

    # -- transport ------------------------------------------------------------------------

    def _bind(self, op: int, refs: Sequence[int]) -> tuple[int, np.ndarray]:
        n = len(refs)
        if self._used + n > self.capacity or self._n_bound >= _MAX_BINDINGS:
            raise FMUError(f"shared value map full ({self.capacity} values)", instance=self.name, function="bind")
        start, k = self._used, self._n_bound
        self._used += n
        self._n_bound += 1
        self._request(op, payload=(k, list(refs), start))
        return k, self._values[start:start + n]

    def _prefix(self) -> str:
        """``fmi2`` or ``fmi3``: how the black box names this FMU's functions."""
        return "fmi3" if self.description.fmi_version.startswith("3.") else "fmi2"

    def _call(self, method: str, *args: Any) -> Any:
        function = method.replace("_value", "").replace("_token", "")
        return self._request(_CALL, payload=(method, args, {}), function=function)

    def _request(self, op: int, t: float = 0.0, h: float = 0.0, payload: Any = None,
                 function: str = "call") -> Any:
        if self._dead is not None:
            raise FMUError(self._dead, instance=self.name, function=function, time=self.time)
        _blackbox.mark(self.name, self._prefix() + function[:1].upper() + function[1:], t if op == _STEP else self.time)
        data = b"" if payload is None else pickle.dumps(payload, protocol=pickle.HIGHEST_PROTOCOL)
        self._seq = seq = self._seq + 1
        try:
            self._read_stale()
            os.write(self._to_server, _HEADER.pack(op, t, h, len(data), seq) + data)
            self._control.op = op  # after the pipe: a spinning server that sees the number reads it there
            self._control.request = seq
            reply = os.read(self._from_server, _REPLY.size)
        except (OSError, EOFError):
            raise self._crashed(function, self.time) from None
        return self._reply(reply, function, self.time)

    def _reply(self, reply: bytes, function: str, time: float | None) -> Any:
        """The rest of a reply whose first bytes are ``reply``: its value, or raise its exception."""
        try:
            if len(reply) < _REPLY.size:
                reply += _read_exactly(self._from_server, _REPLY.size - len(reply))
            status, size = _REPLY.unpack(reply)
            body = _read_exactly(self._from_server, size) if size else b""
        except (OSError, EOFError):
            raise self._crashed(function, time) from None
        if status == _RAISED:
            raise pickle.loads(body)
        return pickle.loads(body) if body else None

    def _crashed(self, function: str, time: float | None) -> FMUError:
        """The error for a server that died: signal, FMI function and time from its black box."""
        how = self._reap(block=True)
        record = self._box.record()
        self._dead = f"the FMU's process {how}"
        fmi = record.function[4:5].lower() + record.function[5:] if record.function else function
        return FMUError(self._dead, instance=self.name, function=fmi,
                        time=record.time if record.time is not None else time)

    def _reap(self, block: bool) -> str:
        if self.pid is None:
            return "ended"
        try:
            _, status = os.waitpid(self.pid, 0 if block else os.WNOHANG)
        except ChildProcessError:
            return "ended"
        if os.WIFSIGNALED(status):
            return f"crashed ({signal.Signals(os.WTERMSIG(status)).name})"
        return f"exited with status {os.waitstatus_to_exitcode(status)}"


def _read_exactly(fd: int, n: int) -> bytes:
    chunks, left = [], n
    while left:
        chunk = os.read(fd, left)
        if not chunk:
            raise EOFError
        chunks.append(chunk)
        left -= len(chunk)
    return b"".join(chunks)


# ----------------------------------------------------------------------------- the server


class _Server:
    """The FMU's side: a real Slave, its bound closures over the shared map, pending writes."""

    def __init__(self, owner: IsolatedSlave) -> None:
        from .slave import Slave
        from .slave3 import Slave3

        kind = Slave3 if owner.description.fmi_version.startswith("3.") else Slave
        self.slave = kind(owner.path, owner.name, owner.description, logging_on=owner.logging_on)
        self.values, self.pending = owner._values, owner._pending
        self.readers: list[Callable[[], None]] = []
        self.writers: list[tuple[int, Callable[[], None]]] = []
        self.states: dict[int, Any] = {}

    def flush_writes(self) -> None:
        pending = self.pending
        for k, write in self.writers:
            if pending[k]:
                pending[k] = 0
                write()

    def handle(self, op: int, t: float, h: float, payload: Any) -> Any:
        self.flush_writes()
        if op == _STEP:
            self.step(t, h)
            for read in self.readers:
                read()
            return None
        if op == _READ:
            self.readers[int(t)]()
            return None
        if op in (_BIND_READ, _BIND_WRITE):
            k, refs, start = payload
            region = self.values[start:start + len(refs)]
            if op == _BIND_READ:
                while len(self.readers) <= k:
                    self.readers.append(lambda: None)
                self.readers[k] = self.slave.real_reader(refs, region)
            else:
                self.writers.append((k, self.slave.real_writer(refs, region)))
            return None
        method, args, kwargs = payload
        return getattr(self, method)(*args, **kwargs)

    # methods reached through _CALL
    def open(self) -> None:
        self.slave.open()
        self.step = self.slave.stepper()

    def healthy_value(self) -> bool:
        return self.slave.healthy

    def setup_experiment(self, *args: Any) -> None:
        self.slave.setup_experiment(*args)

    def enter_initialization_mode(self) -> None:
        self.slave.enter_initialization_mode()

    def exit_initialization_mode(self) -> None:
        self.slave.exit_initialization_mode()

    def do_step(self, *args: Any) -> None:
        self.slave.do_step(*args)

    def set_values(self, values: dict[str, Any]) -> None:
        self.slave.set_values(values)

    def get_values(self, names: list[str]) -> dict[str, Any]:
        return self.slave.get_values(names)

    def get_state_token(self) -> int:
        state = self.slave.get_state()
        self.states[id(state)] = state
        return id(state)

    def set_state_token(self, token: int) -> None:
        self.slave.set_state(self.states[token])

    def free_state_token(self, token: int) -> None:
        self.slave.free_state(self.states.pop(token))


def _next_request(requests: int, control: _Control | None = None,
                  done: int = 0) -> tuple[int, float, float, Any, int]:  # pragma: no cover - server process
    """The next request read from the pipe (wake-ups skipped), or, woken by one, a step that
    the control block holds: ``(op, t, h, payload, number)``; ``_WAKE`` when woken for nothing."""
    while True:
        if control is not None and control.request > done and control.op == _STEP:
            return _STEP, control.t, control.h, None, control.request
        head = _read_exactly(requests, _HEADER.size)
        op, t, h, size, seq = _HEADER.unpack(head)
        if op != _WAKE:
            payload = pickle.loads(_read_exactly(requests, size)) if size else None
            return op, t, h, payload, seq
        if control is None:
            continue
        return _WAKE, 0.0, 0.0, None, 0


def _serve(owner: IsolatedSlave, requests: int, replies: int) -> None:  # pragma: no cover - server process
    code = 0
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # the master stops the run; the FMU finishes its call
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        if faulthandler.is_enabled():
            faulthandler.disable()  # the master reports the crash; no traceback dump on the way
        try:
            ctypes.CDLL(None).prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG: no orphaned FMU
        except (OSError, AttributeError):
            pass
        _blackbox.activate(owner._box)
        owner._box.register([owner.name])
        server = _Server(owner)
        control, done = owner._control, 0
        while True:
            if owner._spin and _spin_until(control, "request", done + 1, SPIN_SECONDS):
                seq = control.request
                if control.op == _STEP:  # in the control block
                    op, t, h, payload = _STEP, control.t, control.h, None
                else:  # in the pipe, written before the number
                    op, t, h, payload, seq = _next_request(requests)
            else:
                control.sleeping = 1
                op, t, h, payload, seq = _next_request(requests, control, done)
                control.sleeping = 0
            if op == _WAKE:
                continue
            done = seq
            if op == _CLOSE:
                server.slave.close()
                os.write(replies, _REPLY.pack(_OK, 0))
                break
            try:
                result = server.handle(op, t, h, payload)
                body, status = (b"" if result is None else pickle.dumps(result)), _OK
            except Exception as exc:  # noqa: BLE001 -- raised again in the master
                exc.results = None
                body, status = pickle.dumps(exc), _RAISED
            if op != _STEP or status != _OK or control.waiting or not owner._spin:
                os.write(replies, _REPLY.pack(status, len(body)) + body)
                control.piped = seq
            control.status = status
            control.reply = seq
    except EOFError:  # the master went away: close the FMU as well as we can
        code = 0
    except BaseException:  # noqa: BLE001
        code = 70
    finally:
        os._exit(code)


__all__ = ["IsolatedSlave", "KERNEL_REASON"]
