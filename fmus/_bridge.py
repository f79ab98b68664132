"""Python side of the FMU wrapper binary (``fmus/wrapper/elevcosim_fmi2.c``).

Bundled into every FMU's ``resources`` under a name unique to its source
(``_elevcosim_bridge_<hash>``, recorded in ``resources/elevcosim_python.json``).
The C wrapper imports it with the GIL held and calls :func:`instantiate`, then
one method of the returned :class:`Instance` per FMI call. Arrays arrive as
addresses (integers) and are read and written here with ctypes; Real values
cross as one tuple, so ``fmi2GetReal`` with n references is one call into
Python. The C side gives each reference list it sees a key; the accessors for
a list are prepared once per key (:meth:`Instance.get_real`): a slave may
provide them itself (``real_reader(vrs)`` / ``real_writer(vrs)``, see
:class:`fmus._runtime.AdapterSlave`), else they are built from pythonfmu's
variable getters and setters.

It works with any pythonfmu slave class (``Fmi2Slave`` API: ``do_step``,
``get_real(vrs)``, ``_get_fmu_state`` ...). Status rules:

* an exception in a slave callback gives ``fmi2Error`` and one log line with
  the Python message (an exception carrying ``fmi_status`` sets that status
  and its text is the whole message); ``do_step`` returning false gives
  ``fmi2Discard`` (pythonfmu's convention);
* ``fmi2Fatal`` only when the instance is unusable (``fmi2Reset`` could not
  create a new slave object);
* messages the slave queued with ``self.log(...)`` and ``logging`` records of
  the FMU's own modules reach the host's logger during the call that made
  them; status ``fmi2OK`` messages only with debug logging on;
* no Python exception leaves a call, ``BaseException`` included: ``SystemExit``,
  ``KeyboardInterrupt`` and ``GeneratorExit`` from a slave are ``fmi2Error``
  with a message (in a Python host a ``KeyboardInterrupt`` is passed on: the C
  side calls ``PyErr_SetInterrupt`` once the call has returned, so the host's
  own code sees the Ctrl-C).

FMU states are serialized by :func:`encode_state` / :func:`decode_state`: a
versioned, typed format of our own (header with magic, format version, model
identifier and GUID, then tagged scalars, strings, lists, dicts and
little-endian numeric arrays, with a CRC-32). Decoding builds only those types:
bytes from anywhere can never run code, and random, truncated or foreign bytes
are refused with a message.

Only the standard library is imported here, so a missing numpy or scipy is
reported by :func:`instantiate` as one line instead of a traceback.
"""

from __future__ import annotations

import ctypes
import importlib
import inspect
import json
import logging
import operator
import os
import struct
import sys
import threading
import zlib
from pathlib import Path
from typing import Any, Callable, Optional

RECORD_FILE = "elevcosim_python.json"
"""Build record read by the C wrapper and by this module (in ``resources``)."""

OK, WARNING, DISCARD, ERROR, FATAL = range(5)
INTERRUPT = 100
"""Pseudo status of ``bridge_log``: pass a Ctrl-C on to the host once the call returns."""
_CATEGORIES = {OK: "logAll", WARNING: "logStatusWarning", DISCARD: "logStatusDiscard",
               ERROR: "logStatusError", FATAL: "logStatusFatal"}
_LOG_FUNCTION = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p)
_U32, _F64, _INT = ctypes.c_uint32, ctypes.c_double, ctypes.c_int

_active = threading.local()  # .host: the HostLog of the FMI call running in this thread
_prepared_interpreter = False
_prepare_lock = threading.Lock()
_hooked_loggers: set[str] = set()


# ---------------------------------------------------------------------- logging to the host
class HostLog:
    """The host's FMI logger for one instance (through the C wrapper's ``bridge_log``)."""

    def __init__(self, address: int, component: int, instance_name: str, logging_on: bool) -> None:
        self._function = _LOG_FUNCTION(address)
        self._component = component
        self.instance_name = instance_name
        self.logging_on = logging_on

    def emit(self, status: int, message: str, category: Optional[str] = None) -> None:
        """Send ``message``; status-OK messages only with debug logging on."""
        if status == OK and not self.logging_on:
            return
        self._function(self._component, int(status), (category or _CATEGORIES.get(status, "logAll")).encode(),
                       message.encode("utf-8", "replace"))

    def interrupt_host(self) -> None:
        """Ask the C side to raise the host's SIGINT handling once the running call returns."""
        self._function(self._component, INTERRUPT, b"", b"")

    def close(self) -> None:
        """Forget the C component: later messages are dropped, not sent to freed memory."""
        self._function = lambda *args: None


class _HostHandler(logging.Handler):
    """Routes ``logging`` records of the FMU's modules to the host's logger of the running call."""

    def emit(self, record: logging.LogRecord) -> None:
        host = getattr(_active, "host", None)
        if host is None:  # outside an FMI call: behave as if the record propagated
            root = logging.getLogger()
            if root.isEnabledFor(record.levelno):
                root.handle(record)
            return
        status = ERROR if record.levelno >= logging.ERROR else WARNING if record.levelno >= logging.WARNING else OK
        try:
            host.emit(status, f"{host.instance_name}: {record.name}: {record.getMessage()}")
        except Exception:  # a logging handler must never raise into the model
            self.handleError(record)


def _hook_loggers(names: list[str], logging_on: bool) -> None:
    for name in names:
        logger = logging.getLogger(name)
        if name not in _hooked_loggers:
            logger.addHandler(_HostHandler())
            logger.propagate = False
            logger.setLevel(logging.INFO)
            _hooked_loggers.add(name)
        if logging_on:
            logger.setLevel(logging.DEBUG)


# ---------------------------------------------------------------------- finding the packages
def read_record(resources: Path) -> dict[str, Any]:
    """The wrapper's build record in ``resources``."""
    return json.loads((resources / RECORD_FILE).read_text(encoding="utf-8"))


def _prepare_interpreter(record: dict[str, Any]) -> None:
    """In an interpreter the C wrapper started: use the build environment's site-packages.

    ``ELEVCOSIM_SITE_PACKAGES`` (``os.pathsep``-separated) replaces the recorded
    folders. Like a venv without system site-packages, the base installation's
    site-packages are dropped when the record says the build environment was isolated.
    """
    global _prepared_interpreter
    with _prepare_lock:  # two host threads may instantiate at once
        if not _prepared_interpreter:
            _use_site_packages(record)
            _prepared_interpreter = True


def _use_site_packages(record: dict[str, Any]) -> None:
    import site

    if not hasattr(sys, "argv"):
        sys.argv = [""]
    override = os.environ.get("ELEVCOSIM_SITE_PACKAGES")
    folders = [p for p in override.split(os.pathsep) if p] if override else list(record.get("site_packages", []))
    if override or record.get("isolated", False):
        base = set(site.getsitepackages()) | {site.getusersitepackages()}
        sys.path[:] = [p for p in sys.path if p not in base]
    before = list(sys.path)
    for folder in folders:
        site.addsitedir(folder)
    added = [p for p in sys.path if p not in before]
    sys.path[:] = added + before


def missing_requirement(record: dict[str, Any], embedded: bool) -> Optional[str]:
    """One line naming the first required package that cannot be imported, or ``None``."""
    fmu = record.get("model_identifier", "FMU")
    for package in record.get("requires", []):
        try:
            importlib.import_module(package)
        except Exception as exc:  # ImportError, or a broken binary extension
            reason = f"{type(exc).__name__}: {exc}"
            version = ".".join(map(str, sys.version_info[:3]))
            if embedded:
                where = os.environ.get("ELEVCOSIM_SITE_PACKAGES") or os.pathsep.join(record.get("site_packages", []))
                return (f"{fmu}: Python package '{package}' is not importable ({reason}) from {where or '(none)'} "
                        f"with Python {version} at {sys.base_prefix}: install it there "
                        f"(`python{sys.version_info[0]}.{sys.version_info[1]} -m pip install {package}` in that "
                        f"environment) or set ELEVCOSIM_SITE_PACKAGES to the site-packages of an environment "
                        f"that has it")
            return (f"{fmu}: Python package '{package}' is not importable in this host's Python "
                    f"({sys.executable}, Python {version}): {reason}; install it "
                    f"(`{sys.executable} -m pip install {package}`)")
    return None


def _slave_class(resources: Path, record: dict[str, Any]) -> type:
    """Import the slave module named by pythonfmu's ``slavemodule.txt``; return its slave class."""
    module_name = record.get("slave_module") or (resources / "slavemodule.txt").read_text(encoding="utf-8").strip()
    module = importlib.import_module(module_name)
    named = getattr(module, record.get("slave_class") or "", None)
    if inspect.isclass(named):
        return named
    from pythonfmu import Fmi2Slave

    # pythonfmu's rule: the non-abstract Fmi2Slave subclass with the longest MRO
    candidates = [obj for _, obj in inspect.getmembers(module, inspect.isclass)
                  if issubclass(obj, Fmi2Slave) and not inspect.isabstract(obj)]
    if not candidates:
        raise ImportError(f"module {module_name} defines no Fmi2Slave subclass")
    return max(candidates, key=lambda cls: len(inspect.getmro(cls)))


def _remove_path_entry(entry: str) -> None:
    try:
        sys.path.remove(entry)
    except ValueError:
        pass


def instantiate(resources: str, instance_name: str, guid: str, location: str, visible: int,
                logging_on: int, log_address: int, component: int, embedded: int) -> Optional["Instance"]:
    """``fmi2Instantiate``: the bridge object, or ``None`` after logging one line why not.

    ``resources`` was put first on ``sys.path`` by the C wrapper; it is removed
    again once the FMU's top-level modules are imported (their submodules are
    found through the packages' own paths), so the host's ``sys.path`` is unchanged.
    """
    host = HostLog(log_address, component, instance_name, bool(logging_on))
    fmu = "FMU"
    try:
        folder = Path(resources)
        record = read_record(folder)
        fmu = record.get("model_identifier", fmu)
        if record.get("guid") and guid != record["guid"]:
            host.emit(ERROR, f"{instance_name}: GUID {guid!r} does not match this FMU ({fmu}, {record['guid']}): "
                             f"the host passed another FMU's modelDescription")
            return None
        if embedded:
            _prepare_interpreter(record)
        problem = missing_requirement(record, bool(embedded))
        if problem:
            host.emit(ERROR, problem)
            return None
        slave_class = _slave_class(folder, record)
        _hook_loggers(list(record.get("log_modules", [])) + [slave_class.__module__], bool(logging_on))
        identity = (fmu, record.get("guid") or guid)
        if record.get("fmi_version") == 3:
            return Instance3(slave_class, folder, instance_name, bool(visible), host, identity=identity,
                             embedded=bool(embedded), time_vr=int(record["time_vr"]))
        return Instance(slave_class, folder, instance_name, bool(visible), host,
                        identity=identity, embedded=bool(embedded))
    except BaseException as exc:  # SystemExit from a slave module must not end the host
        host.emit(ERROR, f"{instance_name}: cannot instantiate {fmu}: {type(exc).__name__}: {exc}")
        _pass_on_interrupt(exc, bool(embedded), host)
        return None
    finally:
        _remove_path_entry(resources)


# ---------------------------------------------------------------------- FMU state format
STATE_MAGIC = b"ECFMUST\x00"
"""First 8 bytes of every serialized FMU state."""

STATE_FORMAT_VERSION = 1
"""Version of the serialized layout (a state of another version is refused)."""

MACHINE_STATES = (1, 2, 4, 8, 16, 32)
"""Codes of the C wrapper's FMI states a snapshot may record (instantiated .. error)."""

_MAX_DEPTH = 16
_HEADER = struct.Struct("<8sHB")  # magic, format version, C machine state
_COUNT = struct.Struct("<I")
_INT64 = struct.Struct("<q")
_FLOAT64 = struct.Struct("<d")
_ARRAY_TYPES = {b"d": ("<f8", 8), b"q": ("<i8", 8), b"?": ("|b1", 1)}


class StateFormatError(ValueError):
    """Bytes that are not a serialized FMU state of this FMU."""


def encode_state(fmu: str, guid: str, machine: int, value: Any) -> bytes:
    """Serialize ``value`` (None, bool, int, float, str, list, tuple, str-keyed dict,
    float64/int64/bool NumPy arrays, nested) with the header of ``fmu``/``guid``.

    Raises
    ------
    TypeError
        For any other type (nothing is ever pickled).
    """
    out: list[bytes] = []
    _encode(value, out, 0)
    payload = b"".join(out)
    return b"".join([_HEADER.pack(STATE_MAGIC, STATE_FORMAT_VERSION, machine), _text(fmu), _text(guid),
                     _COUNT.pack(zlib.crc32(payload)), payload])


def _text(text: str) -> bytes:
    data = text.encode("utf-8")
    return _COUNT.pack(len(data)) + data


def _encode(value: Any, out: list, depth: int) -> None:
    if depth > _MAX_DEPTH:
        raise TypeError(f"FMU state nested deeper than {_MAX_DEPTH} levels")
    if value is None:
        out.append(b"N")
    elif value is True or value is False:
        out.append(b"T" if value else b"F")
    elif isinstance(value, float):
        out.append(b"f" + _FLOAT64.pack(value))
    elif isinstance(value, int) or _is_numpy_integer(value):
        number = operator.index(value)
        if not -2**63 <= number < 2**63:
            raise TypeError(f"FMU state holds the integer {number}, beyond 64 bits")
        out.append(b"i" + _INT64.pack(number))
    elif isinstance(value, str):
        out.append(b"s" + _text(value))
    elif isinstance(value, (list, tuple)):
        out.append((b"l" if isinstance(value, list) else b"t") + _COUNT.pack(len(value)))
        for item in value:
            _encode(item, out, depth + 1)
    elif isinstance(value, dict):
        out.append(b"m" + _COUNT.pack(len(value)))
        for key, item in value.items():
            if not isinstance(key, str):
                raise TypeError(f"FMU state dict key {key!r} is not a string")
            out.append(_text(key))
            _encode(item, out, depth + 1)
    elif type(value).__module__ == "numpy" and hasattr(value, "dtype") and hasattr(value, "shape"):
        _encode_array(value, out)
    else:
        raise TypeError(f"FMU state holds a {type(value).__name__}, which the state format cannot store")


def _is_numpy_integer(value: Any) -> bool:
    return type(value).__module__ == "numpy" and getattr(getattr(value, "dtype", None), "kind", "") in "iu" \
        and getattr(value, "shape", None) == ()


def _encode_array(array: Any, out: list) -> None:
    kind, size = array.dtype.kind, array.dtype.itemsize
    code = b"d" if (kind, size) == ("f", 8) else b"q" if kind in "iu" and size <= 8 else b"?" if kind == "b" else None
    if code is None or array.ndim > 8:
        raise TypeError(f"FMU state holds an array of {array.dtype} with {array.ndim} dimensions")
    if array.shape == ():
        _encode(array.item(), out, 0)
        return
    data = array.astype(_ARRAY_TYPES[code][0]).tobytes()
    out.append(b"a" + code + bytes([array.ndim]) + b"".join(_COUNT.pack(n) for n in array.shape) + data)


def decode_state(data: bytes, fmu: str, guid: str) -> tuple[int, Any]:
    """``(machine state, value)`` of bytes written by :func:`encode_state` for ``fmu``/``guid``.

    Raises
    ------
    StateFormatError
        With one line saying what is wrong (not a state, another version, FMU or
        GUID, truncated, corrupted, malformed).
    """
    size = len(data)
    if size < _HEADER.size or data[:8] != STATE_MAGIC:
        raise StateFormatError(f"the {size} bytes are not a serialized FMU state of elevator-cosim "
                               f"(no {STATE_MAGIC[:7].decode()} header)")
    reader = _Reader(data, _HEADER.size)
    _, version, machine = _HEADER.unpack_from(data)
    if version != STATE_FORMAT_VERSION:
        raise StateFormatError(f"FMU state format version {version}; this FMU reads version {STATE_FORMAT_VERSION}")
    their_fmu, their_guid = reader.text(), reader.text()
    if their_fmu != fmu or their_guid != guid:
        raise StateFormatError(f"the FMU state belongs to {their_fmu!r} (GUID {their_guid}), not to this FMU "
                               f"{fmu!r} (GUID {guid})")
    if machine not in MACHINE_STATES:
        raise StateFormatError(f"the FMU state records an unknown FMI state code {machine}")
    crc = reader.unpack(_COUNT)
    if zlib.crc32(data[reader.offset:]) != crc:
        raise StateFormatError(f"the FMU state is truncated or corrupted (CRC-32 mismatch over "
                               f"{size - reader.offset} bytes)")
    value = reader.value(0)
    if reader.offset != size:
        raise StateFormatError(f"{size - reader.offset} stray bytes after the FMU state")
    return machine, value


class _Reader:
    """Bounds-checked reading of :func:`encode_state` bytes."""

    def __init__(self, data: bytes, offset: int) -> None:
        self.data, self.offset = data, offset

    def take(self, n: int) -> bytes:
        end = self.offset + n
        if n < 0 or end > len(self.data):
            raise StateFormatError(f"the FMU state is truncated: {n} bytes needed at offset {self.offset} "
                                   f"of {len(self.data)}")
        chunk, self.offset = self.data[self.offset:end], end
        return chunk

    def unpack(self, layout: struct.Struct) -> Any:
        return layout.unpack(self.take(layout.size))[0]

    def count(self) -> int:
        n = self.unpack(_COUNT)
        if n > len(self.data) - self.offset:  # every item takes at least one byte
            raise StateFormatError(f"the FMU state claims {n} items at offset {self.offset}, more than its bytes")
        return n

    def text(self) -> str:
        try:
            return self.take(self.count()).decode("utf-8")
        except UnicodeDecodeError as exc:
            raise StateFormatError(f"the FMU state has a string that is not UTF-8 at offset {self.offset}") from exc

    def value(self, depth: int) -> Any:
        if depth > _MAX_DEPTH:
            raise StateFormatError(f"the FMU state is nested deeper than {_MAX_DEPTH} levels")
        tag = self.take(1)
        if tag in (b"N", b"T", b"F"):
            return None if tag == b"N" else tag == b"T"
        if tag == b"f":
            return self.unpack(_FLOAT64)
        if tag == b"i":
            return self.unpack(_INT64)
        if tag == b"s":
            return self.text()
        if tag in (b"l", b"t"):
            items = [self.value(depth + 1) for _ in range(self.count())]
            return items if tag == b"l" else tuple(items)
        if tag == b"m":
            return {self.text(): self.value(depth + 1) for _ in range(self.count())}
        if tag == b"a":
            return self.array()
        raise StateFormatError(f"the FMU state has an unknown type tag {tag!r} at offset {self.offset - 1}")

    def array(self) -> Any:
        import numpy as np

        code = self.take(1)
        if code not in _ARRAY_TYPES:
            raise StateFormatError(f"the FMU state has an array of unknown type {code!r}")
        ndim = self.take(1)[0]
        if not 1 <= ndim <= 8:
            raise StateFormatError(f"the FMU state has an array with {ndim} dimensions")
        shape = tuple(self.unpack(_COUNT) for _ in range(ndim))
        dtype, itemsize = _ARRAY_TYPES[code]
        n = itemsize
        for extent in shape:
            n *= extent
        return np.frombuffer(self.take(n), dtype=dtype).reshape(shape).astype(dtype[1:], copy=True)


# ---------------------------------------------------------------------- one instance
def _pass_on_interrupt(exc: BaseException, embedded: bool, host: HostLog) -> None:
    """A Ctrl-C that reached a slave in a Python host: raised again in the host once the call returns.

    (In a C host, interrupts are the host's business: the call is only fmi2Error.)
    """
    if isinstance(exc, KeyboardInterrupt) and not embedded:
        host.interrupt_host()


class _State:
    """An FMU state handed to the host (always truthy; the C side holds a reference).

    ``machine`` is the C wrapper's FMI state code when the snapshot was taken
    (restored with it by ``fmi2SetFMUstate``).
    """

    __slots__ = ("value", "blob", "machine")

    def __init__(self, value: Any, machine: int) -> None:
        self.value = value
        self.blob: Optional[bytes] = None
        self.machine = machine


class Instance:
    """One FMU instance: a pythonfmu slave object and the host's logger."""

    def __init__(self, slave_class: type, resources: Path, instance_name: str, visible: bool,
                 host: HostLog, identity: tuple[str, str] = ("FMU", ""), embedded: bool = False) -> None:
        self.identity = identity  # (model identifier, GUID) written into serialized states
        self.embedded = embedded
        self.slave_class = slave_class
        self.resources = resources
        self.name = instance_name
        self.visible = visible
        self.host = host
        self.slave: Any = None
        self._strings: list[bytes] = []  # fmi2GetString results, valid until the next call
        self._readers: dict[int, Callable[[], tuple]] = {}  # key of a reference list -> accessor
        self._writers: dict[int, Callable[[tuple], None]] = {}
        self._new_slave()

    def _new_slave(self) -> None:
        self._readers.clear()
        self._writers.clear()
        _active.host = self.host
        try:
            self.slave = self.slave_class(instance_name=self.name, resources=str(self.resources),
                                          visible=self.visible)
        finally:
            _active.host = None
        self._drain()

    # ------------------------------------------------------------------ plumbing
    def _drain(self) -> None:
        """Forward the messages the slave queued with ``self.log(...)``."""
        queue = getattr(self.slave, "log_queue", None)
        if not queue:
            return
        messages = list(queue)
        queue.clear()
        for message in messages:
            self.host.emit(int(message.status), str(message.msg), message.category)

    def _failed(self, function: str, exc: BaseException) -> int:
        status = getattr(exc, "fmi_status", None)
        if status not in (WARNING, DISCARD, ERROR, FATAL):
            status, text = ERROR, f"{self.name}: {function} failed: {type(exc).__name__}: {exc}"
        else:
            text = f"{self.name}: {exc}"
        self.host.emit(status, text)
        _pass_on_interrupt(exc, self.embedded, self.host)
        return int(status)

    def _run(self, function: str, action: Callable[[], Any]) -> int:
        _active.host = self.host
        try:
            action()
            status = OK
        except BaseException as exc:
            status = self._failed(function, exc)
        finally:
            _active.host = None
        self._drain()
        return status

    # ------------------------------------------------------------------ life cycle
    def setup_experiment(self, tolerance_defined: int, tolerance: float, start: float,
                         stop_defined: int, stop: float) -> int:
        return self._run("fmi2SetupExperiment", lambda: self.slave.setup_experiment(
            start, stop if stop_defined else None, tolerance if tolerance_defined else None))

    def enter_initialization_mode(self) -> int:
        return self._run("fmi2EnterInitializationMode", lambda: self.slave.enter_initialization_mode())

    def exit_initialization_mode(self) -> int:
        return self._run("fmi2ExitInitializationMode", lambda: self.slave.exit_initialization_mode())

    def terminate(self) -> int:
        return self._run("fmi2Terminate", lambda: self.slave.terminate())

    def reset(self) -> int:
        status = self._run("fmi2Reset", self._new_slave)
        if status != OK:
            self.slave = None
            self.host.emit(FATAL, f"{self.name}: fmi2Reset could not create a new model instance; "
                                  f"the instance is unusable (free it)")
            return FATAL
        return OK

    def free(self) -> int:
        self._drain()
        self.slave = None
        self._strings = []
        self.host.close()
        return OK

    def set_debug_logging(self, logging_on: int, n_categories: int, categories: int) -> int:
        self.host.logging_on = bool(logging_on)
        return OK

    def do_step(self, current_time: float, step_size: float) -> int:
        _active.host = self.host
        try:
            status = OK if self.slave.do_step(current_time, step_size) else DISCARD
        except BaseException as exc:
            status = self._failed(f"fmi2DoStep(t={current_time!r}, h={step_size!r})", exc)
        _active.host = None
        if self.slave is not None and self.slave.log_queue:
            self._drain()
        return status

    # ------------------------------------------------------------------ values (hot path)
    def get_real(self, key: int, vr: int, n: int) -> tuple:
        """``fmi2GetReal``: the n values, or ``()`` after logging an error."""
        _active.host = self.host
        try:
            reader = self._readers.get(key)
            if reader is None:
                reader = self._reader((_U32 * n).from_address(vr)[:], key)
            values = reader()
        except BaseException as exc:
            self._failed("fmi2GetReal", exc)
            values = ()
        _active.host = None
        if self.slave is not None and self.slave.log_queue:
            self._drain()
        return values

    def set_real(self, key: int, vr: int, n: int, values: tuple) -> int:
        """``fmi2SetReal`` of the n ``values``."""
        _active.host = self.host
        try:
            writer = self._writers.get(key)
            if writer is None:
                writer = self._writer((_U32 * n).from_address(vr)[:], key)
            writer(values)
            status = OK
        except BaseException as exc:
            status = self._failed("fmi2SetReal", exc)
        _active.host = None
        if self.slave is not None and self.slave.log_queue:
            self._drain()
        return status

    def real_access(self, setter: int, vr: int, n: int) -> Optional[Callable]:
        """The C side's accessor for one Real reference list, or ``None`` (use ``get_real``/``set_real``).

        ``get()`` returns the n values as a tuple (``()`` after logging an error);
        ``set(*values)`` returns the status. The C wrapper keeps it per list, calls it
        without arguments to parse, and drops it at ``fmi2Reset`` (a new slave object).
        """
        try:
            vrs = (_U32 * n).from_address(vr)[:]
            if setter:
                access = _variable_access(self.slave, vrs, "real_writer", _generic_writer)
            else:
                access = _variable_access(self.slave, vrs, "real_reader", _generic_reader)
        except BaseException:  # an invalid list: the generic path reports it, every call
            return None
        if access is None:
            return None
        return self._guarded_writer(access) if setter else self._guarded_reader(access)

    def _guarded_reader(self, reader: Callable[[], tuple]) -> Callable[[], tuple]:
        active, host, slave, failed, drain = _active, self.host, self.slave, self._failed, self._drain

        def get() -> tuple:
            active.host = host
            try:
                values = reader()
            except BaseException as exc:
                failed("fmi2GetReal", exc)
                values = ()
            active.host = None
            if slave.log_queue:
                drain()
            return values

        return get

    def _guarded_writer(self, writer: Callable[[tuple], None]) -> Callable[..., int]:
        active, host, slave, failed, drain = _active, self.host, self.slave, self._failed, self._drain

        def set_(*values: float) -> int:
            active.host = host
            try:
                writer(values)
                status = OK
            except BaseException as exc:
                status = failed("fmi2SetReal", exc)
            active.host = None
            if slave.log_queue:
                drain()
            return status

        return set_

    def _reader(self, vrs: list[int], key: int) -> Callable[[], tuple]:
        """Accessor of the values of ``vrs``, cached under ``key`` if the list is valid."""
        slave = self.slave
        reader = _variable_access(slave, vrs, "real_reader", _generic_reader)
        if reader is None:  # invalid list: pythonfmu's get_real raises with its message, every time
            return lambda: tuple(slave.get_real(vrs))
        if key >= 0:
            self._readers[key] = reader
        return reader

    def _writer(self, vrs: list[int], key: int) -> Callable[[tuple], None]:
        slave = self.slave
        writer = _variable_access(slave, vrs, "real_writer", _generic_writer)
        if writer is None:
            return lambda values: slave.set_real(vrs, list(values))
        if key >= 0:
            self._writers[key] = writer
        return writer

    def get_integer(self, vr: int, n: int, value: int) -> int:
        return self._run("fmi2GetInteger", lambda: _write(_INT, n, value, [
            int(x) for x in self.slave.get_integer((_U32 * n).from_address(vr)[:])]))

    def set_integer(self, vr: int, n: int, value: int) -> int:
        return self._run("fmi2SetInteger", lambda: self.slave.set_integer(
            (_U32 * n).from_address(vr)[:], (_INT * n).from_address(value)[:]))

    def get_boolean(self, vr: int, n: int, value: int) -> int:
        return self._run("fmi2GetBoolean", lambda: _write(_INT, n, value, [
            1 if x else 0 for x in self.slave.get_boolean((_U32 * n).from_address(vr)[:])]))

    def set_boolean(self, vr: int, n: int, value: int) -> int:
        return self._run("fmi2SetBoolean", lambda: self.slave.set_boolean(
            (_U32 * n).from_address(vr)[:], [bool(x) for x in (_INT * n).from_address(value)[:]]))

    def get_string(self, vr: int, n: int, value: int) -> int:
        def get() -> None:
            encoded = [str(s).encode("utf-8") for s in self.slave.get_string((_U32 * n).from_address(vr)[:])]
            if len(encoded) != n:
                raise ValueError(f"{len(encoded)} values for {n} references")
            self._strings = encoded  # the host may read the pointers until the next call
            pointers = (ctypes.c_char_p * n).from_address(value)
            for i, data in enumerate(encoded):
                pointers[i] = data

        return self._run("fmi2GetString", get)

    def set_string(self, vr: int, n: int, value: int) -> int:
        return self._run("fmi2SetString", lambda: self.slave.set_string(
            (_U32 * n).from_address(vr)[:],
            [b.decode("utf-8") if b is not None else "" for b in (ctypes.c_char_p * n).from_address(value)[:]]))

    # ------------------------------------------------------------------ FMU state
    def get_state(self, machine: int) -> Optional[_State]:
        """``fmi2GetFMUstate`` in the C wrapper's state ``machine``: the snapshot, or ``None``."""
        box: list = []
        status = self._run("fmi2GetFMUstate", lambda: box.append(_State(self.slave._get_fmu_state(), machine)))
        return box[0] if status == OK else None

    def set_state(self, state: _State) -> int:
        return self._run("fmi2SetFMUstate", lambda: self.slave._set_fmu_state(state.value))

    def _blob(self, state: _State) -> bytes:
        if state.blob is None:
            state.blob = encode_state(*self.identity, state.machine, state.value)
        return state.blob

    def serialized_size(self, state: _State) -> int:
        return len(state.blob) if self._run("fmi2SerializedFMUstateSize", lambda: self._blob(state)) == OK else -1

    def serialize(self, state: _State, address: int, size: int) -> int:
        def write() -> None:
            blob = self._blob(state)
            if size < len(blob):
                raise ValueError(f"buffer of {size} bytes for a state of {len(blob)} bytes "
                                 f"(call fmi2SerializedFMUstateSize first)")
            ctypes.memmove(address, blob, len(blob))

        return self._run("fmi2SerializeFMUstate", write)

    def deserialize(self, address: int, size: int) -> Optional[_State]:
        """``fmi2DeSerializeFMUstate``: the snapshot (its ``machine`` from the bytes), or ``None``."""
        box: list = []

        def read() -> None:
            machine, value = decode_state(ctypes.string_at(address, size), *self.identity)
            box.append(_State(value, machine))

        status = self._run("fmi2DeSerializeFMUstate", read)
        return box[0] if status == OK else None


class Instance3(Instance):
    """An instance of an FMI 3.0 FMU (``fmus/wrapper/elevcosim_fmi3.c``): :class:`Instance`
    plus the independent variable ``time`` FMI 3.0 requires.

    ``time`` (value reference ``time_vr``, not a variable of the slave) is the start time
    after ``fmi3EnterInitializationMode`` and ``t + h`` after a successful ``fmi3DoStep(t, h)``
    (what ``lastSuccessfulTime`` says); it can be read with ``fmi3GetFloat64`` like any
    Float64 and never set. FMU states hold it beside the slave's snapshot
    (``{"time": t, "slave": snapshot}``), so restoring a state restores it.
    """

    def __init__(self, *args: Any, time_vr: int, **kwargs: Any) -> None:
        self.time_vr = time_vr
        self.time = 0.0
        super().__init__(*args, **kwargs)

    def setup_experiment(self, tolerance_defined: int, tolerance: float, start: float,
                         stop_defined: int, stop: float) -> int:
        status = super().setup_experiment(tolerance_defined, tolerance, start, stop_defined, stop)
        if status <= WARNING:
            self.time = float(start)
        return status

    def reset(self) -> int:
        self.time = 0.0
        return super().reset()

    def do_step(self, current_time: float, step_size: float) -> int:
        status = super().do_step(current_time, step_size)
        if status <= WARNING:
            self.time = current_time + step_size
        return status

    def real_access(self, setter: int, vr: int, n: int) -> Optional[Callable]:
        if self.time_vr in (_U32 * n).from_address(vr)[:]:
            return None  # get_real / set_real (below) handle lists with time
        return super().real_access(setter, vr, n)

    def _reader(self, vrs: list[int], key: int) -> Callable[[], tuple]:
        if self.time_vr not in vrs:
            return super()._reader(vrs, key)
        others = [vr for vr in vrs if vr != self.time_vr]
        inner = super()._reader(others, -1) if others else (lambda: ())
        positions = [i for i, vr in enumerate(vrs) if vr == self.time_vr]

        def read() -> tuple:
            values = list(inner())
            for i in positions:  # ascending: each insert lands at its final index
                values.insert(i, self.time)
            return tuple(values)

        if key >= 0:
            self._readers[key] = read
        return read

    def _writer(self, vrs: list[int], key: int) -> Callable[[tuple], None]:
        if self.time_vr not in vrs:
            return super()._writer(vrs, key)

        def refuse(values: tuple) -> None:
            raise ValueError(f"variable 'time' (value reference {self.time_vr}) is the independent "
                             f"variable and cannot be set")

        return refuse

    def get_state(self, machine: int) -> Optional[_State]:
        state = super().get_state(machine)
        if state is not None:
            state.value = {"time": self.time, "slave": state.value}
        return state

    def set_state(self, state: _State) -> int:
        value = state.value

        def restore() -> None:
            if not (isinstance(value, dict) and set(value) == {"time", "slave"} and isinstance(value["time"], float)):
                raise StateFormatError("not an FMU state of an FMI 3.0 FMU (no time)")
            self.slave._set_fmu_state(value["slave"])
            self.time = value["time"]

        return self._run("fmi2SetFMUstate", restore)


def _real_variables(slave: Any, vrs: list[int]) -> Optional[list]:
    """pythonfmu's variables of ``vrs`` if all exist and are Real, else ``None``."""
    from pythonfmu.variables import Real

    variables = [slave.vars.get(vr) for vr in vrs]
    return variables if all(isinstance(v, Real) for v in variables) else None


def _variable_access(slave: Any, vrs: list[int], protocol: str, generic: Callable) -> Optional[Callable]:
    """The slave's own accessor (``real_reader``/``real_writer``) or a generic one; ``None`` if invalid.

    The generic accessors replace pythonfmu's ``get_real``/``set_real`` only where
    the slave class does not override them.
    """
    own = getattr(slave, protocol, None)
    if own is not None:
        return own(vrs)
    from pythonfmu import Fmi2Slave

    method = "get_real" if protocol == "real_reader" else "set_real"
    if getattr(type(slave), method) is not getattr(Fmi2Slave, method):
        return None
    variables = _real_variables(slave, vrs)
    return None if variables is None else generic(slave, variables)


def _is_default(accessor: Any, slave: Any) -> bool:  # noqa: ARG001
    """Whether ``accessor`` is pythonfmu's default getattr/setattr on the slave itself."""
    return getattr(accessor, "__qualname__", "") == "Fmi2Slave.register_variable.<locals>.<lambda>"


def _generic_reader(slave: Any, variables: list) -> Callable[[], tuple]:
    plain = [v.local_name for v in variables if "." not in v.name and _is_default(v.getter, slave)]
    # the C side converts each value with PyFloat_AsDouble (float(), as pythonfmu does)
    if len(plain) == len(variables):  # all plain attributes: one C-level attrgetter
        get = operator.attrgetter(*plain)
        if len(plain) == 1:
            return lambda: (get(slave),)
        return lambda: get(slave)
    getters = [v.getter for v in variables]
    return lambda: tuple([g() for g in getters])


def _generic_writer(slave: Any, variables: list) -> Callable[[tuple], None]:
    names = [v.local_name for v in variables]
    cls = type(slave)
    if all("." not in v.name and _is_default(v.setter, slave) and not hasattr(cls, v.local_name)
           for v in variables):  # plain instance attributes: one dict update
        attributes = slave.__dict__
        return lambda values: attributes.update(zip(names, values))
    setters = [v.setter for v in variables]
    if any(s is None for s in setters):
        raise TypeError(f"variables {[v.name for v in variables if v.setter is None]} cannot be set")

    def write(values: tuple) -> None:
        for setter, value in zip(setters, values):
            setter(value)

    return write


def _write(ctype: Any, n: int, address: int, values: list) -> None:
    (ctype * n).from_address(address)[:] = values
