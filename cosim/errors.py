"""Exceptions raised by the co-simulation master.

Scenario mistakes (unknown names, bad ranges, algebraic loops that were not
allowed) are ``ValueError``; anything that goes wrong while FMUs run is a
:class:`CosimError`, and a failed FMI call in particular an :class:`FMUError`.
"""

from __future__ import annotations

from typing import Any

#: FMI 2.0 status codes (``fmi2Status``) by value.
STATUS_NAMES = ("fmi2OK", "fmi2Warning", "fmi2Discard", "fmi2Error", "fmi2Fatal", "fmi2Pending")


def status_name(status: int | None) -> str:
    """Return the FMI name of a status code, e.g. ``3 -> "fmi2Error"``."""
    if status is None:
        return "unknown status"
    if 0 <= status < len(STATUS_NAMES):
        return STATUS_NAMES[status]
    return f"illegal status {status}"


class CosimError(Exception):
    """A failure while a co-simulation runs.

    Parameters
    ----------
    detail : str
        What went wrong (for FMI calls: the FMU's last logged message, if any).
    instance : str, optional
        Component (FMU instance) name.
    function : str, optional
        FMI function without the ``fmi2`` prefix, e.g. ``"doStep"``.
    status : int, optional
        ``fmi2Status`` the function returned.
    time : float, optional
        Simulation time [s] at which the failure happened (for ``doStep``:
        the start of the communication step).

    Attributes
    ----------
    results : pandas.DataFrame or None
        Results recorded up to the failure, attached by :class:`cosim.execution.Execution`.
    """

    def __init__(
        self,
        detail: str = "",
        *,
        instance: str | None = None,
        function: str | None = None,
        status: int | None = None,
        time: float | None = None,
    ) -> None:
        self.detail = detail
        self.instance = instance
        self.function = function
        self.status = status
        self.time = time
        self.results: Any = None
        super().__init__(self._format())

    @property
    def status_name(self) -> str:
        """FMI name of :attr:`status` (``"fmi2Error"``...)."""
        return status_name(self.status)

    def _format(self) -> str:
        where = ""
        if self.instance is not None or self.function is not None:
            where = ".".join(p for p in (self.instance, self.function) if p)
        if self.time is not None:
            where = f"{where} at t={self.time:.6g} s" if where else f"at t={self.time:.6g} s"
        if self.status is not None:
            where = f"{where} returned {self.status_name}" if where else self.status_name
        if where and self.detail:
            return f"{where}: {self.detail}"
        return where or self.detail


class FMUError(CosimError):
    """An FMI function returned ``fmi2Discard``, ``fmi2Error`` or ``fmi2Fatal``
    (or the FMU could not be loaded or instantiated)."""


class SimulationEnded(Exception):
    """An FMU ended the simulation: FMI 2.0 ``fmi2DoStep`` returned ``fmi2Discard`` and
    ``fmi2GetBooleanStatus(fmi2Terminated)`` is true. Not a failure: the execution ends the run
    normally at the start of that step (:class:`cosim.execution.Execution`), as FMPy does.

    Attributes
    ----------
    instance : str
        The component.
    time : float or None
        The start of the step it ended [s].
    """

    def __init__(self, instance: str, time: float | None) -> None:
        super().__init__(f"component {instance} ended the simulation at t = {time:g} s"
                         if time is not None else f"component {instance} ended the simulation")
        self.instance, self.time = instance, time
