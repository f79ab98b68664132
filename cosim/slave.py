"""One FMI 2.0 co-simulation FMU instance over FMPy, as a context manager.

:class:`Slave` owns one instance's whole lifecycle: extract to a private
temporary folder, instantiate, set up, initialize, step, terminate, free, and
remove the folder, the latter steps even when an earlier one failed. It
implements :class:`cosim.simulator.Simulator`, the interface the algorithm uses.

The hot path (:meth:`Slave.real_reader`, :meth:`Slave.real_writer`,
:meth:`Slave.stepper`) binds the FMU's C functions once to preallocated
buffers and checks each returned status once, here: FMPy's list-based
``getReal``/``setReal`` build new ctypes arrays and lists on every call, which
costs more than a simple FMU's step. The modelDescription is read by
:func:`cosim.description.describe` (re-exported here).
"""

from __future__ import annotations

import ctypes
import logging
import os
import shutil
import sys
import tempfile
import weakref
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, Callable, Iterable, Mapping, Sequence

import fmpy
import numpy as np
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)

from . import blackbox as _blackbox
from .description import FMUDescription, VariableInfo, describe
from .errors import FMUError, SimulationEnded, status_name

log = logging.getLogger(__name__)

FMI_OK, FMI_WARNING, FMI_DISCARD, FMI_ERROR, FMI_FATAL = range(5)
_FMI2_TERMINATED = 3  # fmi2StatusKind fmi2Terminated
_LOG_LEVELS = (logging.DEBUG, logging.WARNING, logging.WARNING, logging.ERROR, logging.CRITICAL)

Value = float | int | bool | str


# ----------------------------------------------------------------------------- slave


def real_array(n: int) -> ctypes.Array:
    """A zeroed ``c_double`` array of length ``n`` (at least 1, so pointers are valid)."""
    return (ctypes.c_double * max(n, 1))()


def vr_array(refs: Sequence[int]) -> ctypes.Array:
    """A ``c_uint`` array of value references."""
    arr = (ctypes.c_uint * max(len(refs), 1))()
    arr[: len(refs)] = list(refs)
    return arr


class Slave:
    """One FMU instance; use as ``with Slave(path, "dyn") as s: ...``.

    Parameters
    ----------
    fmu_path : path-like
        The ``.fmu`` file.
    name : str
        Instance name (the scenario's component name), used in every message.
    description : FMUDescription, optional
        Reuse an already read description.
    logging_on : bool
        Ask the FMU to send its log messages (routed to the ``logging`` logger
        ``cosim.fmu.<name>``; errors are also quoted in :class:`FMUError`).

    Notes
    -----
    Life cycle: ``open`` (in ``__enter__``) extracts and instantiates;
    ``close`` (in ``__exit__``) terminates if the instance was initialized and
    is healthy, frees it unless it returned ``fmi2Fatal`` (after which FMI
    forbids any call), unloads the library and deletes the extraction folder.
    ``fmi2Warning`` is logged, not raised.

    :class:`cosim.slave3.Slave3` (FMI 3.0) shares the life cycle and status handling:
    it overrides the FMPy class, :meth:`_instantiate`, :meth:`_bind` and the typed access.
    """

    #: prefix of the FMI function names (``fmi2DoStep``), for calls and messages
    FMI_PREFIX = "fmi2"
    #: FMPy's class for one instance
    FMPY_CLASS: Any = FMU2Slave
    #: how the FMU state functions spell it (``fmi2GetFMUstate``; FMI 3.0: ``fmi3GetFMUState``)
    FMU_STATE = "FMUstate"

    def __init__(
        self,
        fmu_path: str | os.PathLike,
        name: str,
        description: FMUDescription | None = None,
        *,
        logging_on: bool = True,
    ) -> None:
        self.path = Path(fmu_path)
        self.name = name
        self.description = description if description is not None else describe(self.path)
        self.logging_on = logging_on
        self.fmu: FMU2Slave | None = None
        self.unzip_dir: Path | None = None
        self.phase = "closed"
        self.last_message = ""
        self.time: float | None = None
        self._log = logging.getLogger(f"cosim.fmu.{name}")
        self.instance_name = name
        self._callbacks: fmi2CallbackFunctions | None = None
        self._python_fmu = False
        self._get_integer: Any = None
        self._get_boolean: Any = None
        self._set_integer: Any = None
        self._set_boolean: Any = None

    # -- context management -------------------------------------------------------------

    def __enter__(self) -> "Slave":
        self.open()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    @property
    def variables(self) -> dict[str, VariableInfo]:
        """The FMU's variables by name (from the modelDescription)."""
        return self.description.variables

    def open(self) -> None:
        """Extract the FMU into a fresh temporary folder and instantiate it."""
        if self.phase != "closed":
            return
        self.instance_name = _unique_instance_name(self.name)
        self.unzip_dir = Path(tempfile.mkdtemp(prefix=f"cosim_{self.name}_"))
        try:
            fmpy.extract(str(self.path), unzipdir=str(self.unzip_dir))
            self.fmu = self.FMPY_CLASS(
                guid=self.description.guid,
                unzipDirectory=str(self.unzip_dir),
                modelIdentifier=self.description.model_identifier,
                instanceName=self.instance_name,
            )
        except Exception as exc:
            self._remove_dir()
            raise FMUError(f"cannot load {self.path}: {exc}", instance=self.name, function="instantiate") from exc
        _REGISTRY[self.instance_name] = self
        _blackbox.mark(self.name, self.FMI_PREFIX + "Instantiate", None)
        try:
            self._instantiate()
        except Exception as exc:
            _REGISTRY.pop(self.instance_name, None)
            self._unload()
            self._remove_dir()
            raise FMUError(
                self.last_message or str(exc), instance=self.name, function="instantiate"
            ) from exc
        self.phase = "instantiated"
        self._bind()

    def _instantiate(self) -> None:
        """``fmi2Instantiate`` through FMPy, logging through the shared callbacks."""
        self._callbacks = _shared_callbacks()
        self.fmu.instantiate(callbacks=self._callbacks, loggingOn=self.logging_on)

    def _bind(self) -> None:
        """The hot FMI functions, resolved once after instantiation."""
        fn = self.fmu.dll
        # FMPy attaches argtypes/restype to these ctypes function objects; calling them
        # directly skips FMPy's per-call wrapper and exception machinery.
        self._component = self.fmu.component
        self._do_step, self._get_real, self._set_real = _hot_functions(fn, self.unzip_dir)
        self._python_fmu = _runs_python(self.unzip_dir)
        self._get_integer, self._get_boolean = fn.fmi2GetInteger, fn.fmi2GetBoolean
        self._set_integer, self._set_boolean = fn.fmi2SetInteger, fn.fmi2SetBoolean

    def reset(self) -> None:
        """Make the open instance as after instantiation, for another run (:class:`cosim.pool.SlavePool`).

        ``fmi2Terminate`` if the instance was initialized, then ``fmi2Reset``;
        start values are the FMU's defaults again, so the next run sets up the
        experiment and its parameters as on a fresh instance.

        Raises
        ------
        FMUError
            The instance is not open or failed before (FMI forbids reusing it), or
            ``fmi2Terminate``/``fmi2Reset`` returned a status worse than warning
            (the instance is then marked unhealthy; close it).
        """
        if self.fmu is None or not self.healthy:
            raise FMUError(f"cannot reset an instance that is {self.phase}", instance=self.name, function="reset")
        if self.phase in ("initializing", "running"):
            self._call("terminate")
            self.phase = "terminated"
        self._call("reset")
        self.phase = "instantiated"
        self.time = None
        self.last_message = ""

    def close(self) -> None:
        """Terminate, free, unload and clean up; safe to call more than once."""
        if self.fmu is None:
            self._remove_dir()
            return
        try:
            if self.phase in ("initializing", "running"):
                _blackbox.mark(self.name, self.FMI_PREFIX + "Terminate", self.time)
                status = getattr(self.fmu.dll, self.FMI_PREFIX + "Terminate")(self._component)
                if status > FMI_WARNING:
                    self._log.warning("%sTerminate returned %s", self.FMI_PREFIX, status_name(status))
            if self.phase != "fatal":
                _blackbox.mark(self.name, self.FMI_PREFIX + "FreeInstance", self.time)
                getattr(self.fmu.dll, self.FMI_PREFIX + "FreeInstance")(self._component)
        except Exception:  # never let cleanup hide the original failure
            log.exception("%s: error while freeing the instance", self.name)
        finally:
            _REGISTRY.pop(self.instance_name, None)
            self._unload()
            self._remove_dir()
            self.phase = "closed"

    def _unload(self) -> None:
        if self.fmu is None:
            return
        try:
            if self.phase != "fatal":
                self.fmu.freeLibrary()
        except Exception:
            log.exception("%s: error while unloading the library", self.name)
        self.fmu = None

    def _remove_dir(self) -> None:
        if self.unzip_dir is not None:
            _forget_python_imports(self.unzip_dir)
            shutil.rmtree(self.unzip_dir, ignore_errors=True)
            self.unzip_dir = None

    def _on_log(self, status: int, text: str) -> None:
        if status >= FMI_WARNING:
            self.last_message = text
        level = _LOG_LEVELS[status] if 0 <= status < len(_LOG_LEVELS) else logging.ERROR
        self._log.log(level, "%s", text)

    # -- status handling ----------------------------------------------------------------

    def check(self, function: str, status: int, time: float | None = None) -> None:
        """Raise :class:`FMUError` for a status worse than ``fmi2Warning``.

        Parameters
        ----------
        function : str
            FMI function without the ``fmi2`` prefix, for the message.
        status : int
            The returned ``fmi2Status``.
        time : float, optional
            Simulation time [s] for the message (defaults to the last step's end).
        """
        if status <= FMI_OK:
            return
        if status == FMI_WARNING:
            self._log.warning("%s%s returned fmi2Warning%s", self.FMI_PREFIX, function[:1].upper() + function[1:],
                              f": {self.last_message}" if self.last_message else "")
            return
        if status == FMI_DISCARD and function == "doStep" and self._ended_simulation():
            raise SimulationEnded(self.name, self.time if time is None else time)
        self.phase = "fatal" if status >= FMI_FATAL else "error"
        raise FMUError(
            self.last_message,
            instance=self.name,
            function=function,
            status=status,
            time=self.time if time is None else time,
        )

    def _ended_simulation(self) -> bool:
        """After a discarded ``fmi2DoStep``: whether ``fmi2GetBooleanStatus(fmi2Terminated)`` says
        the FMU ended the simulation (the Reference FMUs' Stair does at 9 s)."""
        value = ctypes.c_int(0)
        try:
            status = self.fmu.dll.fmi2GetBooleanStatus(self._component, _FMI2_TERMINATED, ctypes.byref(value))
        except (AttributeError, ctypes.ArgumentError, OSError):
            return False
        return status == FMI_OK and bool(value.value)

    def _call(self, function: str, *args: Any) -> None:
        if self.fmu is None:
            raise FMUError("instance is not open", instance=self.name, function=function)
        _blackbox.mark(self.name, self.FMI_PREFIX + function[:1].upper() + function[1:], self.time)
        status = getattr(self.fmu.dll, self.FMI_PREFIX + function[:1].upper() + function[1:])(self._component, *args)
        self.check(function, status)

    # -- experiment phases --------------------------------------------------------------

    def setup_experiment(self, start: float, stop: float | None = None, tolerance: float | None = None) -> None:
        """``fmi2SetupExperiment`` with start [s], optional stop [s] and tolerance."""
        self.time = start
        self._call(
            "setupExperiment",
            tolerance is not None,
            0.0 if tolerance is None else tolerance,
            start,
            stop is not None,
            0.0 if stop is None else stop,
        )

    def enter_initialization_mode(self) -> None:
        self._call("enterInitializationMode")
        self.phase = "initializing"

    def exit_initialization_mode(self) -> None:
        self._call("exitInitializationMode")
        self.phase = "running"

    def do_step(self, t: float, h: float, no_set_prior: bool = True) -> None:
        """One communication step from ``t`` [s] of size ``h`` [s]; raises on discard/error.

        ``no_set_prior=False`` tells the FMU a state may be restored before the
        next step (fixed-point iteration).
        """
        _blackbox.mark(self.name, self.FMI_PREFIX + "DoStep", t)
        status = self._do_step(self._component, t, h, 1 if no_set_prior else 0)
        if status:
            self.check("doStep", status, t)
        self.time = t + h

    @property
    def healthy(self) -> bool:
        """False after an FMI call returned ``fmi2Error`` or ``fmi2Fatal``."""
        return self.phase not in ("error", "fatal")

    @property
    def can_get_and_set_state(self) -> bool:
        return self.description.can_get_and_set_state

    # -- hot path: bound closures, one status check each --------------------------------

    def stepper(self) -> Callable[[float, float], None]:
        """``step(t, h)``: ``fmi2DoStep`` bound once (the algorithm's per-step call)."""
        do_step, handle, check = self._do_step, self._component, self.check

        def step(t: float, h: float) -> None:
            status = do_step(handle, t, h, 1)
            if status:
                check("doStep", status, t)
            self.time = t + h

        return _blackbox.marked(step, self, self.FMI_PREFIX + "DoStep", timed=True)

    def real_reader(self, refs: Sequence[int], out: np.ndarray) -> Callable[[], None]:
        """``read()``: ``fmi2GetReal`` of value references ``refs`` into ``out``.

        ``out`` is a C-contiguous float64 array of shape ``(len(refs),)`` (e.g. a
        view into the algorithm's value space); it must outlive the closure.
        """
        return self._bind_real(self._get_real, "getReal", refs, out)

    def real_writer(self, refs: Sequence[int], values: np.ndarray) -> Callable[[], None]:
        """``write()``: ``fmi2SetReal`` of value references ``refs`` from ``values`` (as :meth:`real_reader`)."""
        return self._bind_real(self._set_real, "setReal", refs, values)

    def _bind_real(self, function: Any, name: str, refs: Sequence[int], buffer: np.ndarray) -> Callable[[], None]:
        n = len(refs)
        if n == 0:
            return _nothing
        if buffer.dtype != np.float64 or not buffer.flags.c_contiguous or buffer.shape != (n,):
            raise ValueError(f"{self.name}: {name} buffer must be contiguous float64 of shape ({n},)")
        vrs = vr_array(refs)
        ptr = buffer.ctypes.data_as(ctypes.POINTER(ctypes.c_double))
        handle, check = self._component, self.check

        def call() -> None:
            status = function(handle, vrs, n, ptr)
            if status:
                check(name, status)

        call.buffer = buffer  # keep the memory the pointer refers to alive
        return _blackbox.marked(call, self, self.FMI_PREFIX + name[:1].upper() + name[1:])

    def value_reader(self, kind: str, refs: Sequence[int], out: np.ndarray) -> Callable[[], None]:
        """``read()``: ``fmi2Get<kind>`` of ``refs`` into the float64 array ``out`` (as :meth:`real_reader`).

        ``kind`` is ``"Real"``, ``"Integer"`` (also Enumeration) or ``"Boolean"``; Integer values
        land as exact float64 numbers, Boolean ones as 0.0 / 1.0.
        """
        if kind == "Real":
            return self.real_reader(refs, out)
        return self._bind_ints(kind, refs, out, reading=True)

    def value_writer(self, kind: str, refs: Sequence[int], values: np.ndarray) -> Callable[[], None]:
        """``write()``: ``fmi2Set<kind>`` of ``refs`` from the float64 array ``values``.

        Integer values are truncated to ``int`` (the master only moves whole numbers
        there); a Boolean is ``values != 0``.
        """
        if kind == "Real":
            return self.real_writer(refs, values)
        return self._bind_ints(kind, refs, values, reading=False)

    def _bind_ints(self, kind: str, refs: Sequence[int], buffer: np.ndarray, reading: bool) -> Callable[[], None]:
        if kind not in ("Integer", "Boolean"):
            raise ValueError(f"{self.name}: no {kind} access in the step loop")
        n = len(refs)
        name = ("get" if reading else "set") + kind
        if n == 0:
            return _nothing
        if buffer.dtype != np.float64 or not buffer.flags.c_contiguous or buffer.shape != (n,):
            raise ValueError(f"{self.name}: {name} buffer must be contiguous float64 of shape ({n},)")
        function = {"getInteger": self._get_integer, "getBoolean": self._get_boolean,
                    "setInteger": self._set_integer, "setBoolean": self._set_boolean}[name]
        vrs, scratch = vr_array(refs), (ctypes.c_int * n)()
        ints = np.frombuffer(scratch, dtype=np.intc)
        handle, check, boolean = self._component, self.check, kind == "Boolean"
        not_equal = np.not_equal

        def read() -> None:
            status = function(handle, vrs, n, scratch)
            if status:
                check(name, status)
            if boolean:
                not_equal(ints, 0, out=buffer)
            else:
                buffer[:] = ints

        def write() -> None:
            if boolean:
                not_equal(buffer, 0.0, out=ints)
            else:
                ints[:] = buffer
            status = function(handle, vrs, n, scratch)
            if status:
                check(name, status)

        call = read if reading else write
        call.buffer = buffer  # keep the memory alive, as _bind_real
        return call

    def c_functions(self) -> "CFunctions | None":
        """This instance's ``fmi2Component`` and hot FMI function addresses, for a compiled
        loop (:mod:`cosim.kernel`); ``None`` unless the instance is open and healthy."""
        if self.fmu is None or not self.healthy or not self._component:
            return None

        def address(function: Any) -> int:
            return ctypes.cast(function, ctypes.c_void_p).value if function is not None else 0

        return CFunctions(self._component, address(self._do_step), address(self._get_real),
                          address(self._set_real), self._python_fmu, self,
                          address(self._get_integer), address(self._get_boolean),
                          address(self._set_integer), address(self._set_boolean))

    # -- typed access by name (setup, events; not the hot loop) -------------------------

    def set_values(self, values: Mapping[str, Value]) -> None:
        """Set variables by name, converting each value to the variable's FMI type.

        Raises
        ------
        ValueError
            Unknown variable or a value that does not convert to its type.
        """
        groups: dict[str, tuple[list[int], list[Any]]] = {}
        for name, value in values.items():
            info = self._info(name)
            kind = _setter_kind(info.type)
            refs, vals = groups.setdefault(kind, ([], []))
            refs.append(info.value_reference)
            vals.append(_convert(value, info, self.name))
        for kind, (refs, vals) in groups.items():
            n = len(refs)
            if kind == "Real":
                arr: Any = (ctypes.c_double * n)(*vals)
            elif kind == "Integer":
                arr = (ctypes.c_int * n)(*vals)
            elif kind == "Boolean":
                arr = (ctypes.c_int * n)(*(1 if v else 0 for v in vals))
            else:
                arr = (ctypes.c_char_p * n)(*(v.encode("utf-8") for v in vals))
            self._call("set" + kind, vr_array(refs), n, arr)

    def get_values(self, names: Iterable[str]) -> dict[str, Value]:
        """Get variables by name as Python values of their FMI type."""
        out: dict[str, Value] = {}
        for name in names:
            info = self._info(name)
            kind = _setter_kind(info.type)
            ref = vr_array([info.value_reference])
            if kind == "Real":
                buf: Any = (ctypes.c_double * 1)()
            elif kind in ("Integer", "Boolean"):
                buf = (ctypes.c_int * 1)()
            else:
                buf = (ctypes.c_char_p * 1)()
            self._call("get" + kind, ref, 1, buf)
            value = buf[0]
            if kind == "Boolean":
                value = bool(value)
            elif kind == "String":
                value = value.decode("utf-8") if value is not None else ""
            out[name] = value
        return out

    def _info(self, name: str) -> VariableInfo:
        try:
            return self.description.variables[name]
        except KeyError:
            raise ValueError(f"{self.name} ({self.path.name}) has no variable {name!r}") from None

    # -- batched Real access (hot loop) -------------------------------------------------

    def real_refs(self, names: Sequence[str]) -> ctypes.Array:
        """Resolve Real variable names once into a ``c_uint`` value-reference array."""
        refs = []
        for name in names:
            info = self._info(name)
            if info.type != "Real":
                raise ValueError(f"{self.name}.{name} is {info.type}, not Real")
            refs.append(info.value_reference)
        return vr_array(refs)

    def get_real_into(self, refs: ctypes.Array, n: int, out: Any) -> None:
        """``fmi2GetReal`` of ``n`` references into ``out`` (a ctypes array or pointer)."""
        status = self._get_real(self._component, refs, n, out)
        if status:
            self.check("getReal", status)

    def set_real_from(self, refs: ctypes.Array, n: int, values: Any) -> None:
        """``fmi2SetReal`` of ``n`` references from ``values`` (a ctypes array or pointer)."""
        status = self._set_real(self._component, refs, n, values)
        if status:
            self.check("setReal", status)

    def get_real(self, refs: ctypes.Array, out: np.ndarray | None = None) -> np.ndarray:
        """Get Real values, shape ``(len(refs),)``; convenience over :meth:`get_real_into`."""
        n = len(refs)
        buf = real_array(n)
        self.get_real_into(refs, n, buf)
        values = np.frombuffer(buf, dtype=np.float64, count=n)
        if out is None:
            return values.copy()
        out[:] = values
        return out

    def set_real(self, refs: ctypes.Array, values: Sequence[float] | np.ndarray) -> None:
        """Set Real values, shape ``(len(refs),)``."""
        n = len(refs)
        buf = real_array(n)
        np.frombuffer(buf, dtype=np.float64, count=n)[:] = values
        self.set_real_from(refs, n, buf)

    # -- FMU state (fixed-point iteration) ----------------------------------------------

    def get_state(self) -> ctypes.c_void_p:
        """``fmi2GetFMUstate``: a new state handle (free it with :meth:`free_state`)."""
        state = ctypes.c_void_p()
        self._call("get" + self.FMU_STATE, ctypes.byref(state))
        return state

    def set_state(self, state: ctypes.c_void_p) -> None:
        self._call("set" + self.FMU_STATE, state)

    def free_state(self, state: ctypes.c_void_p) -> None:
        self._call("free" + self.FMU_STATE, ctypes.byref(state))


@dataclass(frozen=True)
class CFunctions:
    """What a C loop needs to drive one instance (see :meth:`Slave.c_functions`).

    Attributes
    ----------
    component : int
        The ``fmi2Component`` pointer.
    do_step, get_real, set_real : int
        Addresses of ``fmi2DoStep``, ``fmi2GetReal``, ``fmi2SetReal``.
    python : bool
        The FMU runs Python code in this interpreter (our wrapper): each call takes the GIL.
    slave : Slave
        The instance, for its status check and its ``time``.
    get_integer, get_boolean, set_integer, set_boolean : int
        Addresses of ``fmi2GetInteger``, ``fmi2GetBoolean``, ``fmi2SetInteger``,
        ``fmi2SetBoolean`` (0 if unknown).
    """

    component: int
    do_step: int
    get_real: int
    set_real: int
    python: bool
    slave: "Slave"
    get_integer: int = 0
    get_boolean: int = 0
    set_integer: int = 0
    set_boolean: int = 0


_PYTHON_WRAPPER_RECORD = "elevcosim_python.json"  # resources/ of FMUs with our Python wrapper (fmus/wrapper)


def _runs_python(unzip_dir: Path) -> bool:
    """Whether the extracted FMU has our Python wrapper (its calls run in this interpreter)."""
    return (unzip_dir / "resources" / _PYTHON_WRAPPER_RECORD).is_file()


def _hot_functions(dll: Any, unzip_dir: Path) -> list[Any]:
    """``fmi2DoStep``, ``fmi2GetReal``, ``fmi2SetReal`` of ``dll`` (FMPy's, with argtypes).

    ctypes releases the GIL around every foreign call, and our Python wrapper takes
    it straight back (``PyGILState_Ensure``). For an FMU with that wrapper the three
    are called through a ``PyDLL`` handle, which keeps the GIL held: the same calls
    without the round trip. Other FMUs (C code) keep the GIL released.
    """
    names = ("fmi2DoStep", "fmi2GetReal", "fmi2SetReal")
    plain = [getattr(dll, name) for name in names]
    if not _runs_python(unzip_dir):
        return plain
    held = ctypes.PyDLL(dll._name, handle=dll._handle)
    functions = []
    for function, name in zip(plain, names):
        bound = getattr(held, name)
        bound.argtypes, bound.restype = function.argtypes, function.restype
        functions.append(bound)
    return functions


def _nothing() -> None:
    return None


# FMPy's native logger proxy (which formats C varargs) keeps one logger per process,
# so all slaves share one callbacks struct and messages are routed by instance name.
_REGISTRY: "weakref.WeakValueDictionary[str, Slave]" = weakref.WeakValueDictionary()
_CALLBACKS: list[fmi2CallbackFunctions] = []


def _forget_python_imports(folder: Path) -> None:
    """Drop ``sys.path`` entries and ``sys.modules`` entries that live in ``folder``.

    FMUs built with pythonfmu run in the host's interpreter and put their
    ``resources`` folder first on ``sys.path``, importing their own copy of
    ``pythonfmu`` and their model modules from it. Once the folder is deleted
    those entries would shadow the host's packages with modules whose files
    no longer exist (e.g. a later in-process pythonfmu build would use the
    bundled copy, which has no binaries). Called only after the instance is freed.
    """
    prefixes = {str(folder), os.path.realpath(folder)}

    def inside(path: str | None) -> bool:
        return bool(path) and any(path == p or path.startswith(p + os.sep) for p in prefixes)

    sys.path[:] = [p for p in sys.path if not inside(p)]
    for name, module in list(sys.modules.items()):
        if inside(getattr(module, "__file__", None)):
            del sys.modules[name]


def _unique_instance_name(name: str) -> str:
    if name not in _REGISTRY:
        return name
    k = 2
    while f"{name}#{k}" in _REGISTRY:
        k += 1
    return f"{name}#{k}"


def _log_message(env: Any, instance: bytes, status: int, category: bytes, message: bytes) -> None:
    name = instance.decode("utf-8", "replace") if instance else ""
    text = message.decode("utf-8", "replace") if message else ""
    slave = _REGISTRY.get(name)
    if slave is not None:
        slave._on_log(status, text)
    else:
        level = _LOG_LEVELS[status] if 0 <= status < len(_LOG_LEVELS) else logging.ERROR
        logging.getLogger(f"cosim.fmu.{name}").log(level, "%s", text)


_LOGGER_FN = fmi2CallbackLoggerTYPE(_log_message)


def _shared_callbacks() -> fmi2CallbackFunctions:
    """The one callbacks struct of all slaves, with FMPy's formatting proxy (re)installed."""
    if not _CALLBACKS:
        cb = fmi2CallbackFunctions()
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(fmpy.free)
        _CALLBACKS.append(cb)
    reclaim_logger()
    return _CALLBACKS[0]


def reclaim_logger() -> None:
    """Point FMPy's process-wide logger proxy back at our callback.

    FMPy's proxy keeps ONE Python callback per process: every ``FMU2Slave``
    that FMPy itself instantiates later takes it over, and once that object is
    garbage collected a C FMU's next log message jumps into freed memory
    (seen as a segfault in ``logMessage``). Called at every instantiation and
    before a run's first step, so our slaves always log through a callback
    that lives as long as the process.
    """
    if not _CALLBACKS:
        return
    cb = _CALLBACKS[0]
    cb.logger = _LOGGER_FN  # the proxy takes over whatever cb.logger is: never itself
    try:
        from fmpy.logging import addLoggerProxy

        addLoggerProxy(ctypes.byref(cb))
    except Exception:  # pragma: no cover - platform without FMPy's proxy library
        log.debug("FMPy logger proxy unavailable; C FMU messages stay unformatted")


def _setter_kind(fmi_type: str) -> str:
    if fmi_type in ("Real", "Float64", "Float32"):
        return "Real"
    if fmi_type in ("Integer", "Enumeration"):
        return "Integer"
    if fmi_type in ("Boolean", "String"):
        return fmi_type
    raise ValueError(f"unsupported FMI type {fmi_type}")


def to_boolean(value: Value, where: str) -> bool:
    """``value`` (bool, 0/1, ``"true"``/``"false"``) as a bool; ``ValueError`` naming ``where`` otherwise."""
    if isinstance(value, (bool, np.bool_)) or value in (0, 1):
        return bool(value)
    if isinstance(value, str) and value.lower() in ("true", "false"):
        return value.lower() == "true"
    raise ValueError(f"{where}: {value!r} is not a Boolean")


def _convert(value: Value, info: VariableInfo, instance: str) -> Any:
    kind = _setter_kind(info.type)
    where = f"{instance}.{info.name} ({info.type})"
    if kind == "String":
        return str(value)
    if kind == "Boolean":
        return to_boolean(value, where)
    if isinstance(value, bool) or isinstance(value, str):
        raise ValueError(f"{where}: {value!r} is not a number")
    if kind == "Integer":
        if float(value) != int(value):
            raise ValueError(f"{where}: {value!r} is not an integer")
        return int(value)
    return float(value)
