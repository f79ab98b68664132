"""A plain FMPy host of one FMU instance, FMI 2.0 or 3.0 behind one interface, keeping its log.

The native-vs-Python FMU tests drive both builds of an FMU through it, step by step, and
compare the outputs and the logged messages.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

ERROR = 3


@dataclass
class Instance:
    """One instantiated FMU (``fmu`` is FMPy's FMU2Slave or FMU3Slave) and its messages."""

    fmu: Any
    version: int
    vr: dict[str, int]
    types: dict[str, str]
    directory: str
    messages: list[tuple[int, str]] = field(default_factory=list)
    _keep: Any = None  # the ctypes callbacks, alive as long as the instance

    def set(self, values: Mapping[str, Any]) -> None:
        for name, value in values.items():
            vr, kind = [self.vr[name]], self.types[name]
            if kind in ("Real", "Float64"):
                (self.fmu.setReal if self.version == 2 else self.fmu.setFloat64)(vr, [float(value)])
            elif kind in ("Integer", "Int32"):
                (self.fmu.setInteger if self.version == 2 else self.fmu.setInt32)(vr, [int(value)])
            else:
                self.fmu.setString(vr, [str(value)])

    def get(self, names: Sequence[str]) -> list[float]:
        vrs = [self.vr[n] for n in names]
        return list(self.fmu.getReal(vrs) if self.version == 2 else self.fmu.getFloat64(vrs))

    def start(self, parameters: Mapping[str, Any], t_start: float = 0.0) -> None:
        """Initialization with ``parameters``: enter, set, exit (raises FMPy's exception on an error)."""
        if self.version == 2:
            self.fmu.setupExperiment(startTime=t_start)
            self.fmu.enterInitializationMode()
        else:
            self.fmu.enterInitializationMode(startTime=t_start)
        self.set(parameters)
        self.fmu.exitInitializationMode()

    def step(self, t: float, h: float) -> None:
        self.fmu.doStep(t, h)

    def get_state(self) -> Any:
        return self.fmu.getFMUstate() if self.version == 2 else self.fmu.getFMUState()

    def set_state(self, state: Any) -> None:
        (self.fmu.setFMUstate if self.version == 2 else self.fmu.setFMUState)(state)

    def errors(self) -> list[str]:
        return [m for s, m in self.messages if s >= ERROR]

    def close(self) -> None:
        try:
            self.fmu.terminate()
        except Exception:  # an instance in an error state need not terminate
            pass
        self.fmu.freeInstance()
        shutil.rmtree(self.directory, ignore_errors=True)


def open_instance(path: Path, name: str = "inst") -> Instance:
    """Extract ``path`` and instantiate it (co-simulation, logging on, every message kept)."""
    from fmpy import extract, read_model_description

    md = read_model_description(str(path))
    version = int(md.fmiVersion[0])
    directory = extract(str(path))
    inst = Instance(None, version, {v.name: v.valueReference for v in md.modelVariables},
                    {v.name: v.type for v in md.modelVariables}, directory)
    identifier = md.coSimulation.modelIdentifier
    if version == 2:
        from fmpy.fmi1 import calloc, free
        from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                               fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

        def logger(env, instance, status, category, message):
            inst.messages.append((int(status), message.decode("utf-8", "replace")))

        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        inst._keep = (callbacks, logger)
        inst.fmu = FMU2Slave(guid=md.guid, unzipDirectory=directory, modelIdentifier=identifier, instanceName=name)
        inst.fmu.instantiate(callbacks=callbacks, loggingOn=True)
    else:
        from fmpy.fmi3 import FMU3Slave

        def log_message(env, status, category, message):
            inst.messages.append((int(status), message.decode("utf-8", "replace")))

        inst._keep = log_message
        inst.fmu = FMU3Slave(guid=md.guid, unzipDirectory=directory, modelIdentifier=identifier, instanceName=name)
        inst.fmu.instantiate(loggingOn=True, logMessage=log_message)
    return inst
