"""Pure-Python simulators with the behaviour of the test FMUs (Ramp, Gain, Sum, Lag, FailAfter).

:class:`FakeSlave` implements :class:`cosim.simulator.Simulator` without FMI,
so the algorithm tier (Gauss-Seidel, Jacobi, multi-rate, loops, events,
failures, interrupts) runs in milliseconds. :func:`fake_fmus` writes
description-only FMUs (a zip with just a ``modelDescription.xml`` declaring the
same variables and dependencies as ``build.py`` gives the real ones), so the
one validation path (:func:`cosim.system.resolve_system`) is the real one.
"""
from __future__ import annotations

import copy
import math
import signal
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from cosim.description import FMUDescription
from cosim.errors import FMUError

#: (name, causality, variability, type, start)
Var = tuple[str, str, str, str, Any]


@dataclass(frozen=True)
class FakeModel:
    """Declaration and behaviour of one fake FMU.

    ``init(v, t0)`` runs on leaving initialization mode, ``step(v, t, h)`` on
    every step (returns ``None`` or an error message), ``computed`` gives
    outputs evaluated whenever they are read (direct feedthrough).
    """

    variables: tuple[Var, ...]
    dependencies: Mapping[str, tuple[str, ...]]
    state: bool = True
    init: Callable[[dict, float], None] = lambda v, t0: None
    step: Callable[[dict, float, float], str | None] = lambda v, t, h: None
    computed: Mapping[str, Callable[[dict], float]] = field(default_factory=dict)


def _ramp_step(v: dict, t: float, h: float) -> None:
    v["y"] = v["offset"] + v["slope"] * (t + h)
    v["steps"] += 1


def _lag_step(v: dict, t: float, h: float) -> None:
    a = v["a"]
    if a == 0.0:
        v["x"] += h * v["b"] * v["u"]
    else:
        e = math.exp(-a * h)
        v["x"] = e * v["x"] + (1.0 - e) * v["b"] * v["u"] / a


def _fail_step(v: dict, t: float, h: float) -> str | None:
    if t > v["t_fail"]:
        return f"deliberate failure at t={t:.6g}"
    return None


MODELS: dict[str, FakeModel] = {
    "Ramp": FakeModel(
        (("slope", "parameter", "tunable", "Real", 1.0), ("offset", "parameter", "tunable", "Real", 0.0),
         ("y", "output", "continuous", "Real", 0.0), ("steps", "output", "discrete", "Integer", 0)),
        {"y": (), "steps": ()}, state=False,
        init=lambda v, t0: v.__setitem__("y", v["offset"] + v["slope"] * t0), step=_ramp_step),
    "Gain": FakeModel(
        (("k", "parameter", "tunable", "Real", 1.0), ("b", "parameter", "tunable", "Real", 0.0),
         ("u", "input", "continuous", "Real", 0.0), ("y", "output", "continuous", "Real", 0.0)),
        {"y": ("u",)}, computed={"y": lambda v: v["k"] * v["u"] + v["b"]}),
    "Sum": FakeModel(
        (("u1", "input", "continuous", "Real", 0.0), ("u2", "input", "continuous", "Real", 0.0),
         ("y", "output", "continuous", "Real", 0.0)),
        {"y": ("u1", "u2")}, computed={"y": lambda v: v["u1"] + v["u2"]}),
    "Lag": FakeModel(
        (("a", "parameter", "fixed", "Real", 1.0), ("b", "parameter", "fixed", "Real", 1.0),
         ("x0", "parameter", "fixed", "Real", 0.0), ("u", "input", "continuous", "Real", 0.0),
         ("x", "output", "continuous", "Real", 0.0)),
        {"x": ()}, init=lambda v, t0: v.__setitem__("x", v["x0"]), step=_lag_step),
    "FailAfter": FakeModel(
        (("raise_error", "parameter", "fixed", "Boolean", False), ("t_fail", "parameter", "fixed", "Real", 0.5),
         ("u", "input", "continuous", "Real", 0.0), ("y", "output", "continuous", "Real", 0.0)),
        {"y": ("u",)}, state=False, step=_fail_step, computed={"y": lambda v: v["u"]}),
}


def model_description(name: str, model: FakeModel) -> str:
    """The modelDescription.xml of a fake FMU."""
    index = {var[0]: i for i, var in enumerate(model.variables, start=1)}
    svs = []
    for i, (vname, causality, variability, vtype, start) in enumerate(model.variables, start=1):
        st = "" if causality == "output" else f' start="{str(start).lower() if vtype == "Boolean" else start}"'
        init = ' initial="exact"' if causality == "parameter" else ""
        svs.append(f'<ScalarVariable name="{vname}" valueReference="{i}" causality="{causality}" '
                   f'variability="{variability}"{init}><{vtype}{st}/></ScalarVariable>')
    outputs = "".join(
        f'<Unknown index="{index[out]}" dependencies="{" ".join(str(index[d]) for d in deps)}"/>'
        for out, deps in model.dependencies.items())
    state = "true" if model.state else "false"
    return (f'<?xml version="1.0"?><fmiModelDescription fmiVersion="2.0" modelName="{name}" guid="fake-{name}">'
            f'<CoSimulation modelIdentifier="{name}" canGetAndSetFMUstate="{state}"/>'
            f'<ModelVariables>{"".join(svs)}</ModelVariables>'
            f'<ModelStructure><Outputs>{outputs}</Outputs></ModelStructure></fmiModelDescription>')


def fake_fmus(folder: Path) -> dict[str, Path]:
    """Write a description-only FMU per fake model into ``folder``; ``{name: path}``."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = {}
    for name, model in MODELS.items():
        path = folder / f"{name}.fmu"
        with zipfile.ZipFile(path, "w") as zf:
            zf.writestr("modelDescription.xml", model_description(name, model))
            zf.writestr(f"binaries/linux64/{name}.so", b"")  # never loaded: validate checks it is there
        paths[name] = path
    return paths


class FakeSlave:
    """A :class:`cosim.simulator.Simulator` running a :class:`FakeModel` in Python.

    ``interrupt_at``: raise SIGINT inside the ``doStep`` starting at that time
    [s], as Ctrl-C landing inside an FMU call would.
    """

    opened: list["FakeSlave"] = []

    def __init__(self, model: FakeModel, name: str, description: FMUDescription,
                 interrupt_at: float | None = None) -> None:
        self.model = model
        self.name = name
        self.description = description
        self.values: dict[str, Any] = {v[0]: v[4] for v in model.variables}
        self.by_ref = {info.value_reference: info.name for info in description.variables.values()}
        self.phase = "closed"
        self.interrupt_at = interrupt_at
        self.t0 = 0.0
        self.time = 0.0

    # -- lifecycle
    def __enter__(self) -> "FakeSlave":
        self.phase = "instantiated"
        FakeSlave.opened.append(self)
        return self

    def __exit__(self, *exc: Any) -> None:
        self.phase = "closed"

    def reset(self) -> None:
        """``fmi2Reset``: the start values again, as after instantiation (refused after a failure)."""
        if not self.healthy:
            raise FMUError("cannot reset a failed instance", instance=self.name, function="reset", status=3)
        self.values = {v[0]: v[4] for v in self.model.variables}
        self.phase = "instantiated"
        self.t0 = self.time = 0.0

    @property
    def healthy(self) -> bool:
        return self.phase not in ("error", "fatal")

    @property
    def can_get_and_set_state(self) -> bool:
        return self.model.state

    def setup_experiment(self, start: float, stop: float | None = None, tolerance: float | None = None) -> None:
        self.t0 = self.time = start

    def enter_initialization_mode(self) -> None:
        self.phase = "initializing"

    def exit_initialization_mode(self) -> None:
        self.model.init(self.values, self.t0)
        self.phase = "running"

    # -- stepping
    def do_step(self, t: float, h: float, no_set_prior: bool = True) -> None:
        if self.interrupt_at is not None and t >= self.interrupt_at - 1e-12:
            self.interrupt_at = None
            signal.raise_signal(signal.SIGINT)
        message = self.model.step(self.values, t, h)
        if message is not None:
            fatal = bool(self.values.get("raise_error"))
            self.phase = "fatal" if fatal else "error"
            raise FMUError(message, instance=self.name, function="doStep", status=4 if fatal else 2, time=t)
        self.time = t + h

    def stepper(self) -> Callable[[float, float], None]:
        return self.do_step

    # -- values
    def _get(self, name: str) -> Any:
        fn = self.model.computed.get(name)
        return fn(self.values) if fn is not None else self.values[name]

    def real_reader(self, refs: Sequence[int], out: np.ndarray) -> Callable[[], None]:
        names = [self.by_ref[r] for r in refs]

        def read() -> None:
            out[:] = [self._get(n) for n in names]

        return read

    def real_writer(self, refs: Sequence[int], values: np.ndarray) -> Callable[[], None]:
        names = [self.by_ref[r] for r in refs]

        def write() -> None:
            for n, x in zip(names, values.tolist()):
                self.values[n] = x

        return write

    def set_values(self, values: Mapping[str, Any]) -> None:
        for name, value in values.items():
            if name not in self.values:
                raise ValueError(f"{self.name} has no variable {name!r}")
            self.values[name] = value

    def get_values(self, names: Iterable[str]) -> dict[str, Any]:
        return {n: self._get(n) for n in names}

    # -- state
    def get_state(self) -> Any:
        return copy.deepcopy((self.values, self.time))

    def set_state(self, state: Any) -> None:
        values, self.time = copy.deepcopy(state)
        self.values.update(values)

    def free_state(self, state: Any) -> None:
        pass


def fake_factory(interrupt_at: Mapping[str, float] | None = None):
    """A ``simulator_factory`` for :class:`cosim.execution.Execution` building :class:`FakeSlave`."""
    def factory(component: Any, logging_on: bool) -> FakeSlave:
        model = MODELS[component.description.model_name]
        return FakeSlave(model, component.name, component.description,
                         (interrupt_at or {}).get(component.name))
    return factory
