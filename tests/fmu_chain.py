"""A minimal FMPy master for the three FMUs: the hand-written reference loop of the FMU tests.

:func:`run_chain` steps ``AeroLoad -> RailExcitation -> ElevatorDynamics``
with a fixed communication step, either Gauss--Seidel (sources first, each
consumer gets the values at ``t + h``: reproduces
:func:`components.monolithic.run_monolithic` exactly) or Jacobi (all FMUs
step with the inputs of the previous communication point, then the outputs
are transferred: what libcosim's fixed-step algorithm does).
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Mapping, Optional, Sequence

import numpy as np
from fmpy.fmi1 import FMICallException

Value = float | int | str
ChainAlgorithm = Literal["gauss-seidel", "jacobi"]

AERO_OUTPUTS = ("F_hx", "F_hy", "M_pm", "M_ym", "M_rm")
EXCITATIONS = tuple(f"e_{i}" for i in range(1, 13))


@dataclass
class Slave:
    """One instantiated FMU with its value references and the messages it logged.

    Attributes
    ----------
    fmu : fmpy.fmi2.FMU2Slave
    vr : dict
        Variable name -> value reference.
    types : dict
        Variable name -> FMI type name.
    messages : list of (int, str)
        ``(fmi2Status, message)`` logged by the FMU.
    """

    fmu: Any
    vr: dict[str, int]
    types: dict[str, str]
    messages: list[tuple[int, str]] = field(default_factory=list)
    _callbacks: Any = None  # keeps the ctypes logger callback alive
    _extracted: Optional[str] = None

    def set(self, values: Mapping[str, Value]) -> None:
        """Set variables of any type by name."""
        for name, value in values.items():
            kind = self.types[name]
            if kind == "Real":
                self.fmu.setReal([self.vr[name]], [float(value)])
            elif kind == "Integer":
                self.fmu.setInteger([self.vr[name]], [int(value)])
            elif kind == "String":
                self.fmu.setString([self.vr[name]], [str(value)])
            else:
                raise ValueError(f"{name}: unsupported type {kind}")

    def get_real(self, names: Sequence[str]) -> list[float]:
        """Real values of ``names``."""
        return self.fmu.getReal([self.vr[n] for n in names])

    def set_real(self, names: Sequence[str], values: Sequence[float]) -> None:
        """Set Real ``names`` to ``values``."""
        self.fmu.setReal([self.vr[n] for n in names], list(values))

    def close(self) -> None:
        """Terminate and free the instance; delete the folder :func:`open_slave` extracted into."""
        try:
            self.fmu.terminate()
        except FMICallException:  # FMI 2.0: only an initialized instance terminates (not after an error)
            pass
        finally:
            self.fmu.freeInstance()
            if self._extracted is not None:
                shutil.rmtree(self._extracted, ignore_errors=True)

    def errors(self) -> list[str]:
        """Messages logged with status fmi2Error or worse."""
        return [msg for status, msg in self.messages if status >= 3]


def open_slave(fmu_path: Path, instance_name: str, unzipdir: Optional[Path] = None) -> Slave:
    """Extract (unless ``unzipdir`` is an extracted FMU) and instantiate an FMU with FMPy.

    Parameters
    ----------
    fmu_path : Path
        The ``.fmu`` file (or its extracted folder when ``unzipdir`` is None and it is a folder).
    instance_name : str
    unzipdir : Path, optional
        Folder the FMU was extracted into.

    Returns
    -------
    Slave
    """
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                           fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
    from fmpy.fmi1 import calloc, free

    md = read_model_description(str(fmu_path))
    directory = str(unzipdir) if unzipdir is not None else extract(str(fmu_path))
    slave = Slave(fmu=None, vr={v.name: v.valueReference for v in md.modelVariables},
                  types={v.name: v.type for v in md.modelVariables})

    def logger(env: Any, name: bytes, status: int, category: bytes, message: bytes) -> None:
        slave.messages.append((int(status), message.decode("utf-8", "replace")))

    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(logger)
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    slave._callbacks = (callbacks, logger)
    slave._extracted = None if unzipdir is not None else directory
    slave.fmu = FMU2Slave(guid=md.guid, unzipDirectory=directory,
                          modelIdentifier=md.coSimulation.modelIdentifier, instanceName=instance_name)
    slave.fmu.instantiate(callbacks=callbacks, loggingOn=True)
    return slave


def run_chain(fmus: Mapping[str, Path], t_stop: float, step: float,
              parameters: Optional[Mapping[str, Mapping[str, Value]]] = None,
              algorithm: ChainAlgorithm = "gauss-seidel", t_start: float = 0.0,
              outputs: Sequence[str] = ()) -> np.ndarray:
    """Run the three FMUs and return the ``ElevatorDynamics`` outputs on the grid.

    Parameters
    ----------
    fmus : mapping
        ``"AeroLoad"``, ``"RailExcitation"``, ``"ElevatorDynamics"`` -> FMU path.
    t_stop, step, t_start : float [s]
        Grid ``t_start + n step``, ``n = 0 .. round((t_stop - t_start)/step)``.
    parameters : mapping, optional
        FMU name -> {variable: value} set before initialization.
    algorithm : {"gauss-seidel", "jacobi"}
    outputs : sequence of str
        ``ElevatorDynamics`` outputs to record (default: all its outputs).

    Returns
    -------
    ndarray (N+1, len(outputs))
        Row ``n`` is at ``t_start + n step``.
    """
    parameters = parameters or {}
    names = ("AeroLoad", "RailExcitation", "ElevatorDynamics")
    slaves = {n: open_slave(fmus[n], n.lower()) for n in names}
    aero, rail, dyn = (slaves[n] for n in names)
    if not outputs:
        from fmpy import read_model_description

        md = read_model_description(str(fmus["ElevatorDynamics"]))
        outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    try:
        for name, slave in slaves.items():
            slave.fmu.setupExperiment(startTime=t_start)
            slave.fmu.enterInitializationMode()
            slave.set(parameters.get(name, {}))
        _transfer(aero, rail, dyn)  # initial values, sources first
        for slave in slaves.values():
            slave.fmu.exitInitializationMode()
        n_steps = int(round((t_stop - t_start) / step))
        rows = [dyn.get_real(outputs)]
        for n in range(n_steps):
            t = t_start + n * step
            if algorithm == "gauss-seidel":
                aero.fmu.doStep(t, step)
                rail.set_real(["z"], aero.get_real(["z"]))
                rail.fmu.doStep(t, step)
                _transfer(aero, rail, dyn, z=False)
                dyn.fmu.doStep(t, step)
            else:
                for slave in slaves.values():
                    slave.fmu.doStep(t, step)
                _transfer(aero, rail, dyn)
            rows.append(dyn.get_real(outputs))
        return np.array(rows)
    finally:
        for slave in slaves.values():
            slave.close()


def _transfer(aero: Slave, rail: Slave, dyn: Slave, z: bool = True) -> None:
    """Copy ``AeroLoad.z -> RailExcitation.z`` and the loads and excitations to the dynamics."""
    if z:
        rail.set_real(["z"], aero.get_real(["z"]))
    dyn.set_real(AERO_OUTPUTS, aero.get_real(AERO_OUTPUTS))
    dyn.set_real(EXCITATIONS, rail.get_real(EXCITATIONS))
