"""A flight recorder for FMI calls: which component, function and step were in progress.

A supervisor (``elevator_cosim.supervise``) maps a small :class:`BlackBox` into
shared memory before it forks the process that runs the simulation, and
:func:`activate` makes it this process's box. Before every FMI call the master
writes, with plain stores, the component's index, the function's id and the
step (or the time): the compiled step kernel (``_stepkernel.c``, three stores
per call through the plan's ``box`` pointer) and the :class:`cosim.slave.Slave`
closures of the Python loop. When the process dies by a signal (a segfault in
an FMU, the OOM killer), the supervisor reads the box it still maps and names
what was in progress: ``component cfd crashed (SIGSEGV) in fmi2DoStep at t = 15.000 s``.

Nothing here changes a result: the box is written, never read, by the process
that simulates. Without an active box the slaves bind their usual closures and
the kernel writes into a private dummy box.
"""

from __future__ import annotations

import ctypes
import mmap
from dataclasses import dataclass
from typing import Any, Callable, Sequence

#: names of the function ids; 0-4 are the kernel's operation kinds (SET, STEP, GET, RECORD, READ)
FUNCTIONS = ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal", "recording", "fmi2Get*", "fmi2Instantiate",
             "fmi2SetupExperiment", "fmi2EnterInitializationMode", "fmi2ExitInitializationMode",
             "fmi2Terminate", "fmi2FreeInstance", "fmi2Reset", "fmi2SetInteger", "fmi2SetBoolean",
             "fmi2SetString", "fmi2GetInteger", "fmi2GetBoolean", "fmi2GetString", "fmi2GetFMUstate",
             "fmi2SetFMUstate", "fmi2FreeFMUstate",
             # FMI 3.0 (cosim.slave3): after the FMI 2.0 ids, which the kernel's operation kinds use
             "fmi3Instantiate", "fmi3InstantiateCoSimulation", "fmi3EnterInitializationMode",
             "fmi3ExitInitializationMode", "fmi3DoStep", "fmi3Terminate", "fmi3FreeInstance", "fmi3Reset",
             "fmi3GetFloat64", "fmi3SetFloat64", "fmi3GetInt32", "fmi3SetInt32", "fmi3GetBoolean",
             "fmi3SetBoolean", "fmi3GetFMUState", "fmi3SetFMUState", "fmi3FreeFMUState",
             # model exchange (cosim.me): the integrator's right-hand side and the event calls
             "fmi2GetDerivatives", "fmi2EnterEventMode", "fmi2NewDiscreteStates",
             "fmi3GetContinuousStateDerivatives", "fmi3EnterEventMode", "fmi3UpdateDiscreteStates")
FUNCTION_ID = {name: k for k, name in enumerate(FUNCTIONS)}
SET_REAL, DO_STEP, GET_REAL, READ = 0, 1, 2, 4
MAX_COMPONENTS = 64
NAME_BYTES = 48
NO_STEP = -1


class BoxStruct(ctypes.Structure):
    """The shared layout; its first three fields are the C kernel's ``sk_box``."""

    _fields_ = [
        ("comp", ctypes.c_int32),       # component index (kernel: unit index == index here)
        ("func", ctypes.c_int32),       # index into FUNCTIONS
        ("step", ctypes.c_int64),       # base step in progress (kernel), NO_STEP otherwise
        ("time", ctypes.c_double),      # time [s] when step is NO_STEP
        ("active", ctypes.c_int32),     # 1 from the first record on
        ("n_names", ctypes.c_int32),
        ("start", ctypes.c_double),     # the grid: t = start + step * h
        ("h", ctypes.c_double),
        ("read_comp", ctypes.c_int32 * MAX_COMPONENTS),  # kernel READ op j -> component index
        ("read_func", ctypes.c_int32 * MAX_COMPONENTS),  # kernel READ op j -> function id
        ("names", (ctypes.c_char * NAME_BYTES) * MAX_COMPONENTS),
        ("alive", ctypes.c_int32),      # 1 once a forked child is past Python's after-fork reset
    ]


@dataclass(frozen=True)
class Record:
    """What the box says was in progress."""

    component: str | None
    function: str | None
    time: float | None

    def where(self) -> str:
        """``"component cfd ... in fmi2DoStep at t = 15.000 s"`` parts, for a message."""
        parts = []
        if self.function:
            parts.append(f"in {self.function}")
        if self.time is not None:
            parts.append(f"at t = {self.time:.3f} s")
        return " ".join(parts)


class BlackBox:
    """A :class:`BoxStruct` in anonymous shared memory (inherited across ``fork``)."""

    def __init__(self) -> None:
        self._map = mmap.mmap(-1, ctypes.sizeof(BoxStruct))
        self.struct = BoxStruct.from_buffer(self._map)
        self.struct.step = NO_STEP
        self.struct.comp = -1
        self.struct.func = -1
        self.address = ctypes.addressof(self.struct)
        self._index: dict[str, int] = {}

    # -- the simulating process ------------------------------------------------------

    def register(self, names: Sequence[str], start: float = 0.0, h: float = 0.0) -> None:
        """Component names in the algorithm's order (index = kernel unit index), and the grid."""
        s = self.struct
        self._index = {}
        for k, name in enumerate(list(names)[:MAX_COMPONENTS]):
            s.names[k].value = name.encode("utf-8")[:NAME_BYTES - 1]
            self._index[name] = k
        s.n_names = len(self._index)
        s.start, s.h = float(start), float(h)
        s.active = 1

    def index(self, name: str) -> int:
        """The index of component ``name`` (registered on first use)."""
        k = self._index.get(name)
        if k is None:
            k = len(self._index)
            if k >= MAX_COMPONENTS:
                return -1
            self.struct.names[k].value = name.encode("utf-8")[:NAME_BYTES - 1]
            self._index[name] = k
            self.struct.n_names = k + 1
        return k

    def enter(self, comp: int, func: int, time: float | None) -> None:
        """Record a call made from Python (setup, events, the Python loop's closures)."""
        s = self.struct
        s.comp, s.func, s.step = comp, func, NO_STEP
        s.time = float("nan") if time is None else time
        s.active = 1

    def kernel_reads(self, components: Sequence[str], functions: Sequence[str]) -> None:
        """The kernel's READ operations: component and FMI getter of each, in order."""
        for j, (comp, func) in enumerate(list(zip(components, functions))[:MAX_COMPONENTS]):
            self.struct.read_comp[j] = self.index(comp)
            self.struct.read_func[j] = FUNCTION_ID.get(func, READ)

    # -- the supervisor --------------------------------------------------------------

    def head(self) -> bytes:
        """The call fields (component, function, step, time) as bytes: they change with every call."""
        return bytes(self._map[:BoxStruct.active.offset])

    def record(self) -> Record:
        """Decode what was in progress (after the simulating process died)."""
        s = self.struct
        if not s.active or s.func < 0:
            return Record(None, None, None)
        comp, func = int(s.comp), int(s.func)
        if s.step != NO_STEP and func == READ and 0 <= comp < MAX_COMPONENTS:
            comp, func = int(s.read_comp[comp]), int(s.read_func[comp])
        name = s.names[comp].value.decode("utf-8", "replace") if 0 <= comp < s.n_names else None
        function = FUNCTIONS[func] if 0 <= func < len(FUNCTIONS) else None
        if s.step != NO_STEP:
            time: float | None = s.start + s.step * s.h
        else:
            time = None if s.time != s.time else float(s.time)  # NaN: no time known
        return Record(name, function, time)


_ACTIVE: list[BlackBox] = []
_DUMMY = BoxStruct()  # the kernel's target when no box is active: stores go nowhere useful


def activate(box: BlackBox | None) -> None:
    """Make ``box`` this process's box (``None``: none)."""
    _ACTIVE.clear()
    if box is not None:
        _ACTIVE.append(box)


def active() -> BlackBox | None:
    """This process's box, if a supervisor set one."""
    return _ACTIVE[0] if _ACTIVE else None


def mark(component: str, function: str, time: float | None) -> None:
    """Record a call about to be made from Python, if a box is active (setup, events, cleanup)."""
    box = active()
    if box is not None:
        box.enter(box.index(component), FUNCTION_ID.get(function, -1), time)


def marked(call: Callable, slave: Any, function: str, timed: bool = False) -> Callable:
    """``call`` recording itself in the active box first; ``call`` itself when no box is active.

    ``timed``: ``call(t, h)`` (a stepper: ``t`` is recorded); else ``call()``, and the
    slave's ``time`` is recorded. Costs four attribute stores per call (Python loop only).
    """
    box = active()
    if box is None:
        return call
    s, comp, func = box.struct, box.index(slave.name), FUNCTION_ID[function]
    if timed:
        def marked_step(t: float, h: float) -> None:
            s.comp, s.func, s.step, s.time = comp, func, NO_STEP, t
            call(t, h)

        return marked_step

    def marked_call() -> None:
        t = slave.time
        s.comp, s.func, s.step, s.time = comp, func, NO_STEP, _NAN if t is None else t
        call()

    return marked_call


_NAN = float("nan")


def kernel_address() -> int:
    """Address of the struct the compiled kernel writes into (the active box, else a dummy)."""
    box = active()
    return box.address if box is not None else ctypes.addressof(_DUMMY)


__all__ = ["BlackBox", "FUNCTIONS", "FUNCTION_ID", "Record", "activate", "active", "kernel_address", "mark",
           "marked"]
