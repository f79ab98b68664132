"""One FMI 3.0 co-simulation FMU instance over FMPy (:class:`Slave3`), as :class:`cosim.slave.Slave` is for 2.0.

:class:`Slave3` shares :class:`~cosim.slave.Slave`'s life cycle (extract, instantiate,
terminate, free, clean up, even after a failure), status handling and
:class:`~cosim.simulator.Simulator` interface; what differs is FMI 3.0's:

* instantiation with ``fmi3InstantiateCoSimulation`` (no event mode, no early return, no
  intermediate update), the experiment passed to ``fmi3EnterInitializationMode``;
* ``fmi3DoStep``: ``terminateSimulation`` sets :attr:`Slave3.stop_requested`, and the
  execution ends the run normally after that step (as ``fmpy.simulate_fmu`` does: the
  step's results are recorded); an early return (never allowed) raises
  :class:`~cosim.errors.FMUError`; ``eventHandlingNeeded`` is ignored, as FMPy does without
  event mode;
* typed access: the master's kinds (Real, Integer, Boolean; see :mod:`cosim.fmi3`) are
  moved with the variable's own FMI 3.0 type (``fmi3GetFloat32``, ``fmi3SetUInt8`` ...),
  one call per type of a reader's or writer's references in their order; an array
  element is read from, and written into (get, change, set), its whole array.

The compiled step kernel (:mod:`cosim.kernel`) drives an FMI 3.0 slave through the
adapters at the end of ``_stepkernel.c`` (one FMI 3.0 call each, the Python loop's), for
scalar Float64, Int32 and Boolean ports; for anything else :meth:`Slave3.c_functions`'
``problem`` names the variable and the execution steps in Python (``kernel_reason``).
"""

from __future__ import annotations

import ctypes
import logging
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np
from fmpy.fmi3 import FMU3Slave

from . import fmi3
from .description import VariableInfo
from .errors import FMUError
from .slave import CFunctions, Slave, Value, _nothing, to_boolean, vr_array

log = logging.getLogger(__name__)

#: ctypes and numpy type of each FMI 3.0 type moved through the value space, and its FMI function suffix
_CTYPES: dict[str, tuple[Any, Any, str]] = {
    "Float64": (ctypes.c_double, np.float64, "Float64"), "Float32": (ctypes.c_float, np.float32, "Float32"),
    "Int8": (ctypes.c_int8, np.int8, "Int8"), "UInt8": (ctypes.c_uint8, np.uint8, "UInt8"),
    "Int16": (ctypes.c_int16, np.int16, "Int16"), "UInt16": (ctypes.c_uint16, np.uint16, "UInt16"),
    "Int32": (ctypes.c_int32, np.int32, "Int32"), "UInt32": (ctypes.c_uint32, np.uint32, "UInt32"),
    "Int64": (ctypes.c_int64, np.int64, "Int64"), "UInt64": (ctypes.c_uint64, np.uint64, "UInt64"),
    "Enumeration": (ctypes.c_int64, np.int64, "Int64"), "Boolean": (ctypes.c_bool, np.bool_, "Boolean"),
}
#: FMI 3.0 types the kernel's adapters move (scalars only)
KERNEL_TYPES = ("Float64", "Int32", "Boolean")
#: the kernel's (FMI 2.0) function names -> the FMI 3.0 call they make, for messages
_RENAMES = {"getReal": "getFloat64", "setReal": "setFloat64", "getInteger": "getInt32", "setInteger": "setInt32"}
#: added to a doStep status by the kernel's adapter: terminateSimulation or earlyReturn was set
STOP_FLAG = 16


class _Adapter(ctypes.Structure):
    """Mirror of ``sk_fmi3`` in ``_stepkernel.c``."""

    _fields_ = [
        ("instance", ctypes.c_void_p),
        ("do_step", ctypes.c_void_p),
        ("get_float64", ctypes.c_void_p),
        ("set_float64", ctypes.c_void_p),
        ("get_int32", ctypes.c_void_p),
        ("set_int32", ctypes.c_void_p),
        ("get_boolean", ctypes.c_void_p),
        ("set_boolean", ctypes.c_void_p),
        ("bools", ctypes.c_void_p),
        ("n_bools", ctypes.c_int64),
        ("terminate", ctypes.c_int64),
        ("early_return", ctypes.c_int64),
        ("last_successful_time", ctypes.c_double),
    ]


@dataclass(frozen=True)
class CFunctions3(CFunctions):
    """:class:`~cosim.slave.CFunctions` of an FMI 3.0 slave: ``component`` is the kernel's adapter.

    ``problem(refs)`` says why the kernel cannot move these references (``None``: it can);
    ``keep`` holds the adapter and its scratch memory.
    """

    problem: Callable[[Sequence[int]], str | None] | None = None
    keep: Any = None


class Slave3(Slave):
    """One FMI 3.0 co-simulation FMU instance; use as ``with Slave3(path, "ff") as s: ...``.

    Parameters and life cycle as :class:`cosim.slave.Slave`. FMI 3.0 has no
    ``setupExperiment``: :meth:`setup_experiment` keeps start, stop and tolerance for
    ``fmi3EnterInitializationMode``.
    """

    FMI_PREFIX = "fmi3"
    FMPY_CLASS = FMU3Slave
    FMU_STATE = "FMUState"

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._by_ref = {v.value_reference: v for v in self.description.variables.values()}
        self._experiment: tuple[float, float | None, float | None] = (0.0, None, None)
        self._fn: dict[str, Any] = {}
        self._adapter: _Adapter | None = None
        #: set when fmi3DoStep returned terminateSimulation = true (the run ends after that step)
        self.stop_requested = False

    # -- life cycle ---------------------------------------------------------------------

    def _instantiate(self) -> None:
        slave = self  # the callback must not keep the FMPy object alive through a bound method

        def on_log(_env: Any, status: int, _category: bytes, message: bytes) -> None:
            slave._on_log(int(status), message.decode("utf-8", "replace") if message else "")

        self.fmu.instantiate(loggingOn=self.logging_on, logMessage=on_log)

    def _bind(self) -> None:
        dll = self.fmu.dll
        self._component = self.fmu.component
        step = ("DoStep",) if self.description.interface == "co-simulation" else ()  # not in an ME-only binary
        self._fn = {name: getattr(dll, "fmi3" + name) for name in (
            *step, *(f"{op}{suffix}" for op in ("Get", "Set") for suffix in {s for _, _, s in _CTYPES.values()}),
            "GetString", "SetString")}
        self._do_step = self._fn.get("DoStep")
        self._get_real, self._set_real = self._fn["GetFloat64"], self._fn["SetFloat64"]
        self._get_integer, self._set_integer = self._fn["GetInt32"], self._fn["SetInt32"]
        self._get_boolean, self._set_boolean = self._fn["GetBoolean"], self._fn["SetBoolean"]

    def reset(self) -> None:
        """As :meth:`Slave.reset` (``fmi3Terminate``, ``fmi3Reset``); forgets a termination request."""
        super().reset()
        self.stop_requested = False

    def setup_experiment(self, start: float, stop: float | None = None, tolerance: float | None = None) -> None:
        """Keep start [s], stop [s] and tolerance for :meth:`enter_initialization_mode`."""
        self.time = start
        self._experiment = (start, stop, tolerance)

    def enter_initialization_mode(self) -> None:
        """``fmi3EnterInitializationMode`` with the experiment of :meth:`setup_experiment`."""
        start, stop, tolerance = self._experiment
        self._call("enterInitializationMode", tolerance is not None, 0.0 if tolerance is None else tolerance,
                   start, stop is not None, 0.0 if stop is None else stop)
        self.phase = "initializing"

    # -- status handling ----------------------------------------------------------------

    def check(self, function: str, status: int, time: float | None = None) -> None:
        """As :meth:`Slave.check`, with FMI 3.0 names; a status with :data:`STOP_FLAG` (the
        kernel's ``fmi3DoStep`` reported ``terminateSimulation`` or an early return) goes to
        :meth:`_stopped`."""
        function = _RENAMES.get(function, function)
        stopped = bool(status & STOP_FLAG)
        super().check(function, status & ~STOP_FLAG, time)
        if stopped:
            adapter = self._adapter
            self._stopped(bool(adapter.terminate) if adapter is not None else True,
                          adapter.last_successful_time if adapter is not None else None,
                          self.time if time is None else time)

    def _stopped(self, terminate: bool, last_time: float | None, t: float) -> None:
        """``fmi3DoStep`` set ``terminateSimulation``: :attr:`stop_requested`, which ends the run
        after this step (:class:`cosim.execution.Execution`); an early return (never allowed) raises."""
        if terminate:
            self.stop_requested = True
            return
        raise FMUError(f"returned early at t={last_time:.6g} s although early return was not allowed",
                       instance=self.name, function="doStep", time=t)

    # -- stepping -----------------------------------------------------------------------

    def do_step(self, t: float, h: float, no_set_prior: bool = True) -> None:
        """One communication step from ``t`` [s] of size ``h`` [s] (``fmi3DoStep``)."""
        self._step_once(t, h, no_set_prior)

    def stepper(self) -> Callable[[float, float], None]:
        """``step(t, h)``: ``fmi3DoStep`` bound once, with its output flags allocated once."""
        do_step, handle, check = self._do_step, self._component, self.check
        terminate, early, last = ctypes.c_bool(), ctypes.c_bool(), ctypes.c_double()
        flags = (ctypes.byref(ctypes.c_bool()), ctypes.byref(terminate), ctypes.byref(early), ctypes.byref(last))

        def step(t: float, h: float) -> None:
            status = do_step(handle, t, h, True, *flags)
            if status:
                check("doStep", status, t)
            if terminate.value or early.value:
                self._stopped(terminate.value, last.value, t)
            self.time = t + h

        return step

    def _step_once(self, t: float, h: float, no_set_prior: bool) -> None:
        event, terminate, early, last = ctypes.c_bool(), ctypes.c_bool(), ctypes.c_bool(), ctypes.c_double(t + h)
        status = self._do_step(self._component, t, h, no_set_prior, ctypes.byref(event), ctypes.byref(terminate),
                               ctypes.byref(early), ctypes.byref(last))
        if status:
            self.check("doStep", status, t)
        if terminate.value or early.value:
            self._stopped(terminate.value, last.value, t)
        self.time = t + h

    # -- hot path -----------------------------------------------------------------------

    def real_reader(self, refs: Sequence[int], out: np.ndarray) -> Callable[[], None]:
        """``read()``: Real-kind values (Float64, Float32) of ``refs`` into ``out`` (float64, ``(len(refs),)``)."""
        return self._bind_values("Real", refs, out, reading=True)

    def real_writer(self, refs: Sequence[int], values: np.ndarray) -> Callable[[], None]:
        """``write()``: Real-kind values of ``values`` into the variables ``refs``."""
        return self._bind_values("Real", refs, values, reading=False)

    def value_reader(self, kind: str, refs: Sequence[int], out: np.ndarray) -> Callable[[], None]:
        """``read()``: values of one kind (``"Real"``, ``"Integer"``, ``"Boolean"``) into ``out`` as float64."""
        return self._bind_values(kind, refs, out, reading=True)

    def value_writer(self, kind: str, refs: Sequence[int], values: np.ndarray) -> Callable[[], None]:
        """``write()``: values of one kind from ``values`` (Integer truncated, Boolean ``!= 0``)."""
        return self._bind_values(kind, refs, values, reading=False)

    def _bind_values(self, kind: str, refs: Sequence[int], buffer: np.ndarray, reading: bool) -> Callable[[], None]:
        n = len(refs)
        if n == 0:
            return _nothing
        if buffer.dtype != np.float64 or not buffer.flags.c_contiguous or buffer.shape != (n,):
            raise ValueError(f"{self.name}: {'get' if reading else 'set'}{kind} buffer must be contiguous "
                             f"float64 of shape ({n},)")
        infos = [self._ref_info(ref) for ref in refs]
        for info in infos:
            if info.kind != kind or info.fmi_type not in _CTYPES:
                raise ValueError(f"{self.name}.{info.name} is {info.fmi_type}: no {kind} access in the step loop")
        calls = [self._group_call(group, buffer, reading) for group in _groups(infos)]
        if len(calls) == 1:
            call = calls[0]
        else:
            def call() -> None:
                for c in calls:
                    c()
        call.buffer = buffer  # keep the memory alive, as Slave._bind_real
        return call

    def _group_call(self, group: "_Group", buffer: np.ndarray, reading: bool) -> Callable[[], None]:
        """One FMI 3.0 call (an array element: get, or get then set) for one group of references."""
        ctype, dtype, suffix = _CTYPES[group.fmi_type]
        get, put = self._fn["Get" + suffix], self._fn["Set" + suffix]
        function, name = (get, "get" + suffix) if reading else (put, "set" + suffix)
        handle, check = self._component, self.check
        pos = group.positions
        if group.size is None and group.fmi_type == "Float64" and pos == list(range(len(buffer))):
            # all of the buffer, in order: the FMU reads / writes it directly (the kernel's call)
            vrs, n = vr_array(group.refs), len(group.refs)
            ptr = buffer.ctypes.data_as(ctypes.POINTER(ctypes.c_double))

            def direct() -> None:
                status = function(handle, vrs, n, ptr, n)
                if status:
                    check(name, status)

            return direct
        count = group.size if group.size is not None else len(group.refs)
        vrs, nvr = vr_array(group.refs), len(group.refs)
        scratch = (ctype * count)()
        view = np.frombuffer(scratch, dtype=dtype)
        # consecutive positions (the usual case): slices, no fancy indexing
        index: Any = slice(pos[0], pos[-1] + 1) if pos == list(range(pos[0], pos[-1] + 1)) else np.asarray(pos, np.intp)
        picks = np.asarray(group.elements, dtype=np.intp) if group.size is not None else slice(None)
        boolean = group.fmi_type == "Boolean"

        def read() -> None:
            status = get(handle, vrs, nvr, scratch, count)
            if status:
                check("get" + suffix, status)
            buffer[index] = view[picks]

        def write() -> None:
            if group.size is not None:  # the rest of the array keeps its values
                status = get(handle, vrs, nvr, scratch, count)
                if status:
                    check("get" + suffix, status)
            values = buffer[index]
            view[picks] = values != 0.0 if boolean else values
            status = put(handle, vrs, nvr, scratch, count)
            if status:
                check("set" + suffix, status)

        return read if reading else write

    def _ref_info(self, ref: int) -> VariableInfo:
        try:
            return self._by_ref[ref]
        except KeyError:
            raise ValueError(f"{self.name} ({self.path.name}) has no variable with reference {ref}") from None

    def c_functions(self) -> CFunctions3 | None:
        """The kernel's adapter over this instance (see the module docstring); ``None`` unless open and healthy.

        Raises
        ------
        cosim.kernel.KernelUnavailable
            The kernel library cannot be built (its adapters live there).
        """
        if self.fmu is None or not self.healthy or not self._component:
            return None
        from . import kernel

        lib = kernel.library()
        if lib is None:
            raise kernel.KernelUnavailable("the kernel could not be compiled (see the log)")
        dll = ctypes.CDLL(str(lib.path))
        dll.sk3_adapter.restype, dll.sk3_adapter.argtypes = ctypes.c_void_p, [ctypes.c_int]
        dll.sk_sizeof.restype, dll.sk_sizeof.argtypes = ctypes.c_int64, [ctypes.c_int]
        if dll.sk_sizeof(5) != ctypes.sizeof(_Adapter):
            raise kernel.KernelUnavailable(f"{lib.path.name}: struct _Adapter does not match the C source")
        address = [dll.sk3_adapter(k) for k in range(7)]
        bools = (ctypes.c_bool * (len(self.description.variables) + 1))()

        def raw(function: Any) -> int:
            return ctypes.cast(function, ctypes.c_void_p).value

        self._adapter = _Adapter(self._component, raw(self._do_step), raw(self._get_real), raw(self._set_real),
                                 raw(self._get_integer), raw(self._set_integer), raw(self._get_boolean),
                                 raw(self._set_boolean), ctypes.addressof(bools), len(bools), 0, 0, 0.0)
        return CFunctions3(ctypes.addressof(self._adapter), address[0], address[1], address[2], False, self,
                           address[3], address[5], address[4], address[6],
                           problem=self._kernel_problem, keep=(self._adapter, bools))

    def _kernel_problem(self, refs: Sequence[int]) -> str | None:
        """Why the kernel's adapters cannot move ``refs`` (``None``: they can)."""
        for ref in refs:
            info = self._ref_info(ref)
            if info.element is not None:
                return (f"{self.name}.{info.name} is an element of an FMI 3.0 array; "
                        "the kernel moves scalar variables only")
            if info.fmi_type not in KERNEL_TYPES:
                return (f"{self.name}.{info.name} is an FMI 3.0 {info.fmi_type}; "
                        f"the kernel moves {', '.join(KERNEL_TYPES)} only")
        return None

    # -- typed access by name (setup, events) -------------------------------------------

    def set_values(self, values: Mapping[str, Value]) -> None:
        """Set variables by name with their FMI 3.0 setter (array elements: the whole array).

        Raises
        ------
        ValueError
            Unknown variable, a type the master cannot set (Binary, Clock) or a value that
            does not convert to the variable's type or lies outside its integer type's range.
        """
        scalars: dict[str, tuple[list[int], list[Any]]] = {}
        arrays: dict[int, dict[int, Any]] = {}
        for name, value in values.items():
            info = self._info(name)
            converted = _convert3(value, info, self.name)
            vr, position = fmi3.split_ref(info.value_reference)
            if position is None:
                refs, vals = scalars.setdefault(info.fmi_type, ([], []))
                refs.append(vr)
                vals.append(converted)
            else:
                arrays.setdefault(vr, {})[position] = (info, converted)
        for fmi_type, (refs, vals) in scalars.items():
            self._set_typed(fmi_type, refs, vals)
        for vr, changes in arrays.items():
            info = next(iter(changes.values()))[0]
            current = self._get_typed(info.fmi_type, [vr], info.element[1])
            for position, (_, converted) in changes.items():
                current[position] = converted
            self._set_typed(info.fmi_type, [vr], current)

    def get_values(self, names: Iterable[str]) -> dict[str, Value]:
        """Get variables by name as Python values (Boolean as bool, integers as int)."""
        out: dict[str, Value] = {}
        for name in names:
            info = self._info(name)
            if info.fmi_type not in _CTYPES and info.fmi_type != "String":
                raise ValueError(f"{self.name}.{name} is an FMI 3.0 {info.fmi_type}; the master cannot read it")
            vr, position = fmi3.split_ref(info.value_reference)
            values = self._get_typed(info.fmi_type, [vr], 1 if position is None else info.element[1])
            out[name] = values[0 if position is None else position]
        return out

    def _set_typed(self, fmi_type: str, refs: list[int], values: list[Any]) -> None:
        n = len(values)
        if fmi_type == "String":
            arr: Any = (ctypes.c_char_p * n)(*(v.encode("utf-8") for v in values))
            self._call("setString", vr_array(refs), len(refs), arr, n)
            return
        ctype, _, suffix = _CTYPES[fmi_type]
        self._call("set" + suffix, vr_array(refs), len(refs), (ctype * n)(*values), n)

    def _get_typed(self, fmi_type: str, refs: list[int], count: int) -> list[Any]:
        if fmi_type == "String":
            arr: Any = (ctypes.c_char_p * count)()
            self._call("getString", vr_array(refs), len(refs), arr, count)
            return [v.decode("utf-8") if v is not None else "" for v in arr]
        ctype, _, suffix = _CTYPES[fmi_type]
        arr = (ctype * count)()
        self._call("get" + suffix, vr_array(refs), len(refs), arr, count)
        return list(arr)


@dataclass
class _Group:
    """References of one reader/writer moved by one FMI 3.0 call: scalars of one type, or one array."""

    fmi_type: str
    refs: list[int]
    positions: list[int]
    elements: list[int]
    size: int | None = None


def _groups(infos: Sequence[VariableInfo]) -> list[_Group]:
    """Consecutive scalars of one FMI 3.0 type share a call; each array is one call, in first-use order."""
    groups: list[_Group] = []
    arrays: dict[int, _Group] = {}
    for pos, info in enumerate(infos):
        vr, element = fmi3.split_ref(info.value_reference)
        if element is None:
            last = groups[-1] if groups else None
            if last is None or last.size is not None or last.fmi_type != info.fmi_type:
                last = _Group(info.fmi_type, [], [], [])
                groups.append(last)
            last.refs.append(vr)
            last.positions.append(pos)
            continue
        group = arrays.get(vr)
        if group is None:
            group = arrays[vr] = _Group(info.fmi_type, [vr], [], [], info.element[1])
            groups.append(group)
        group.positions.append(pos)
        group.elements.append(element)
    return groups


def _convert3(value: Value, info: VariableInfo, instance: str) -> Any:
    """``value`` as the Python value of ``info``'s FMI 3.0 type (ints range-checked)."""
    where = f"{instance}.{info.name} ({info.fmi_type})"
    fmi_type = info.fmi_type
    if fmi_type == "String":
        return str(value)
    if fmi_type == "Boolean":
        return to_boolean(value, where)
    if fmi_type not in _CTYPES:
        raise ValueError(f"{where}: the master cannot set an FMI 3.0 {fmi_type}")
    if isinstance(value, (bool, str)):
        raise ValueError(f"{where}: {value!r} is not a number")
    if fmi_type in fmi3.INT_RANGE:
        if float(value) != int(value):
            raise ValueError(f"{where}: {value!r} is not an integer")
        lo, hi = fmi3.INT_RANGE[fmi_type]
        if not lo <= int(value) <= hi:
            raise ValueError(f"{where}: {value!r} is outside [{lo}, {hi}]")
        return int(value)
    return float(value)


__all__ = ["CFunctions3", "KERNEL_TYPES", "STOP_FLAG", "Slave3"]
