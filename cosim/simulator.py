"""The interface between the master algorithm and one simulation unit (libcosim's ``simulator``).

:class:`cosim.slave.Slave` implements it over FMI; a pure-Python model can
implement it too (the algorithm tests use one), so the algorithm never needs
to know about FMI, ctypes or another class's internals.

Hot path
    The algorithm binds, once, a reader and a writer per component to views of
    its value space (:meth:`Simulator.real_reader`, :meth:`Simulator.real_writer`)
    and a stepper (:meth:`Simulator.stepper`), then calls those closures every
    step. An implementation checks each call's status itself and raises
    :class:`cosim.errors.CosimError` (for FMI: :class:`~cosim.errors.FMUError`).
"""

from __future__ import annotations

from typing import Any, Callable, Iterable, Mapping, Protocol, Sequence, runtime_checkable

import numpy as np

from .description import FMUDescription

Value = float | int | bool | str


@runtime_checkable
class Simulator(Protocol):
    """One simulation unit as the algorithm and the execution see it."""

    name: str
    description: FMUDescription

    @property
    def healthy(self) -> bool:
        """False once the unit failed (no state may be freed or restored then)."""

    @property
    def can_get_and_set_state(self) -> bool: ...

    def setup_experiment(self, start: float, stop: float | None = None, tolerance: float | None = None) -> None: ...

    def enter_initialization_mode(self) -> None: ...

    def exit_initialization_mode(self) -> None: ...

    def stepper(self) -> Callable[[float, float], None]:
        """``step(t, h)``: one communication step from ``t`` of size ``h`` [s]."""

    def do_step(self, t: float, h: float, no_set_prior: bool = True) -> None: ...

    def real_reader(self, refs: Sequence[int], out: np.ndarray) -> Callable[[], None]:
        """``read()``: Real values of value references ``refs`` into ``out`` (float64, ``(len(refs),)``)."""

    def real_writer(self, refs: Sequence[int], values: np.ndarray) -> Callable[[], None]:
        """``write()``: Real values of ``values`` into the variables ``refs``."""

    def set_values(self, values: Mapping[str, Value]) -> None:
        """Set variables by name (setup and events; not the hot loop)."""

    def get_values(self, names: Iterable[str]) -> dict[str, Value]: ...

    def get_state(self) -> Any: ...

    def set_state(self, state: Any) -> None: ...

    def free_state(self, state: Any) -> None: ...
