"""Model exchange FMUs in the master: instances, and groups integrated by one solver.

A model exchange (ME) FMU is equations without a solver; the master integrates it.

:class:`MESlave` (FMI 2.0) and :class:`MESlave3` (FMI 3.0) are the
:class:`~cosim.simulator.Simulator` of one ME instance: the life cycle, status
handling and typed access of :class:`cosim.slave.Slave` /
:class:`cosim.slave3.Slave3`, instantiated for model exchange, plus the ME calls
bound once (``SetTime``, ``SetContinuousStates``, ``GetDerivatives``...).

:class:`MEGroup` integrates the members of one group (:mod:`cosim.me_system`) as
one ODE system over each communication step, following the FMI pseudo-code (and
``fmpy.simulate_fmu``'s ME loop, whose numbers it reproduces):

* the right-hand side sets time and states of every member, evaluates the Real
  connections between members in dependency order (an algebraic loop among them by
  fixed-point iteration, ``experiment.fixed_point``) and gets the derivatives;
* the integrator (:class:`CVode`: SUNDIALS CVODE as FMPy ships it, BDF or Adams,
  dense Newton; or :class:`FixedStep`: Euler or RK4 with substeps) stops at the
  next communication point, the next time event (``nextEventTime``) or a state
  event (a root of the event indicators; CVODE's root finding, or a sign change
  at a fixed step's end);
* after each integrator step ``completedIntegratorStep`` (when the FMU asks for
  it); at a time, state or step event every member enters event mode and the
  discrete states are updated (``newDiscreteStates`` / ``updateDiscreteStates``,
  connections evaluated between rounds) until none needs another round, then
  continuous-time mode again and the integrator restarts from the (possibly
  reinitialised) states;
* an FMU that sets ``terminateSimulation`` ends the run normally after that
  communication step (:attr:`MESlave.stop_requested`, as FMI 3.0 co-simulation).

The group is the step of its first member in scenario order; the other members'
steps are no-ops (:class:`cosim.algorithm.FixedStepAlgorithm` transfers and
fetches all members at the first one's turn). Inputs from outside the group are
held over the communication step; when they change (or an event sets a value) the
integrator restarts at the communication point, as at an event.

A solver failure (too much work, no convergence, ``CV_TOO_CLOSE``...) raises
:class:`~cosim.errors.FMUError` with function ``CVode``, the time and CVODE's message.
"""

from __future__ import annotations

import ctypes
import logging
import math
from ctypes import byref, c_bool, c_double, c_int, c_size_t, c_void_p
from typing import Any, Callable, Mapping, Sequence

import numpy as np
from fmpy.fmi2 import FMU2Model
from fmpy.fmi3 import FMU3Model

from . import blackbox as _blackbox
from .description import EVENT_INDICATOR_REF
from .errors import CosimError, FMUError
from .me_system import MAX_STEP_FRACTION, MEGroupSpec, MEOptions
from .slave import Slave, _nothing
from .slave3 import Slave3

log = logging.getLogger(__name__)

#: CVODE's limit of internal steps between two stops (FMPy's)
MAX_NUM_STEPS = 500
#: rounds of event iteration before an event is declared not to converge
MAX_EVENT_ROUNDS = 100
#: why the compiled step kernel does not drive an ME FMU
KERNEL_REASON = "is a model exchange FMU: the master integrates it in Python (no compiled kernel)"


def _isclose(a: float, b: float) -> bool:
    """``math.isclose`` with its default relative tolerance 1e-9, FMPy's test for reaching a time."""
    return math.isclose(a, b)


class _Raw:
    """An FMU's C function called with plain integers and floats (addresses instead of
    ctypes arrays: no conversion per call). ``argtypes`` as ctypes types."""

    def __new__(cls, dll: Any, name: str, *argtypes: Any) -> Any:
        address = ctypes.cast(getattr(dll, name), c_void_p).value
        return ctypes.CFUNCTYPE(c_int, *argtypes)(address)


class _MEFunctions:
    """The model exchange calls of one instance, FMI 2.0 spelling (:class:`_MEFunctions3`: 3.0).

    ``set_x``/``get_dx``/``get_x``/``get_z``/``nominals`` take the address of a float64 buffer
    and a count; ``update()`` returns ``(again, terminate, next_event_time or None)``.
    """

    P = "fmi2"

    def __init__(self, slave: Slave) -> None:
        dll, self.slave, self.c = slave.fmu.dll, slave, slave._component
        vp, sz = c_void_p, c_size_t
        self.raw = {
            "SetTime": _Raw(dll, self.P + "SetTime", vp, c_double),
            "SetContinuousStates": _Raw(dll, self.P + "SetContinuousStates", vp, vp, sz),
            "GetDerivatives": _Raw(dll, self.P + self.DERIVATIVES, vp, vp, sz),
            "GetEventIndicators": _Raw(dll, self.P + "GetEventIndicators", vp, vp, sz),
            "GetContinuousStates": _Raw(dll, self.P + "GetContinuousStates", vp, vp, sz),
            "GetNominalsOfContinuousStates": _Raw(dll, self.P + "GetNominalsOfContinuousStates", vp, vp, sz),
            "EnterEventMode": _Raw(dll, self.P + "EnterEventMode", vp),
            "EnterContinuousTimeMode": _Raw(dll, self.P + "EnterContinuousTimeMode", vp),
        }
        self._bind_events(dll)

    DERIVATIVES = "GetDerivatives"
    #: its name in messages
    DERIVATIVES_CALL = "getDerivatives"

    def _bind_events(self, dll: Any) -> None:
        self._info = _EventInfo2()
        self._new_discrete = _Raw(dll, "fmi2NewDiscreteStates", c_void_p, c_void_p)
        self._completed = _Raw(dll, "fmi2CompletedIntegratorStep", c_void_p, c_int, c_void_p, c_void_p)
        self._flags = (c_int(), c_int())
        self._flag_addresses = tuple(ctypes.addressof(f) for f in self._flags)

    def call(self, function: str, *args: Any) -> None:
        """One call by name, its status checked (the name without prefix, as in the message)."""
        status = self.raw[function](self.c, *args)
        if status:
            self.slave.check(function[:1].lower() + function[1:], status)

    def update(self) -> tuple[bool, bool, float | None]:
        """``fmi2NewDiscreteStates``: ``(another round needed, terminate, next event time or None)``."""
        info = self._info
        _blackbox.mark(self.slave.name, "fmi2NewDiscreteStates", self.slave.time)
        status = self._new_discrete(self.c, ctypes.addressof(info))
        if status:
            self.slave.check("newDiscreteStates", status)
        return (bool(info.newDiscreteStatesNeeded), bool(info.terminateSimulation),
                info.nextEventTime if info.nextEventTimeDefined else None)

    def completed(self) -> tuple[bool, bool]:
        """``fmi2CompletedIntegratorStep``: ``(enter event mode, terminate)``."""
        event, terminate = self._flags
        status = self._completed(self.c, 1, *self._flag_addresses)
        if status:
            self.slave.check("completedIntegratorStep", status)
        return bool(event.value), bool(terminate.value)


class _EventInfo2(ctypes.Structure):
    _fields_ = [("newDiscreteStatesNeeded", c_int), ("terminateSimulation", c_int),
                ("nominalsOfContinuousStatesChanged", c_int), ("valuesOfContinuousStatesChanged", c_int),
                ("nextEventTimeDefined", c_int), ("nextEventTime", c_double)]


class _MEFunctions3(_MEFunctions):
    """FMI 3.0: ``fmi3GetContinuousStateDerivatives``, ``fmi3UpdateDiscreteStates``..."""

    P = "fmi3"
    DERIVATIVES = "GetContinuousStateDerivatives"
    DERIVATIVES_CALL = "getContinuousStateDerivatives"

    def _bind_events(self, dll: Any) -> None:
        vp = c_void_p
        self._update = _Raw(dll, "fmi3UpdateDiscreteStates", vp, vp, vp, vp, vp, vp, vp)
        self._completed = _Raw(dll, "fmi3CompletedIntegratorStep", vp, c_bool, vp, vp)
        self._bools = (c_bool * 7)()
        self._base = ctypes.addressof(self._bools)
        self._next = c_double()

    def update(self) -> tuple[bool, bool, float | None]:
        """``fmi3UpdateDiscreteStates``: ``(another round needed, terminate, next event time or None)``."""
        b, base = self._bools, ctypes.addressof(self._bools)
        _blackbox.mark(self.slave.name, "fmi3UpdateDiscreteStates", self.slave.time)
        status = self._update(self.c, base, base + 1, base + 2, base + 3, base + 4, ctypes.addressof(self._next))
        if status:
            self.slave.check("updateDiscreteStates", status)
        return bool(b[0]), bool(b[1]), self._next.value if b[4] else None

    def completed(self) -> tuple[bool, bool]:
        """``fmi3CompletedIntegratorStep``: ``(enter event mode, terminate)``."""
        status = self._completed(self.c, True, self._base + 5, self._base + 6)
        if status:
            self.slave.check("completedIntegratorStep", status)
        return bool(self._bools[5]), bool(self._bools[6])


class _MEMixin:
    """What an ME instance adds to its co-simulation base class (the first base of the two
    concrete classes below): ME instantiation, the ME calls, the group's stepper."""

    FUNCTIONS: type[_MEFunctions] = _MEFunctions
    kernel_reason = KERNEL_REASON

    def _me_init(self) -> None:
        #: set when an FMU asked to end the simulation (``terminateSimulation``)
        self.stop_requested = False
        self.group: MEGroup | None = None
        self.me: _MEFunctions | None = None
        self.next_event_time: float | None = None
        info = self.description.me
        self.n_states = info.n_states if info is not None else 0
        self.n_indicators = info.n_event_indicators if info is not None else 0
        self.needs_completed = bool(info.needs_completed_integrator_step) if info is not None else False

    def _bind_me(self) -> None:
        self.me = self.FUNCTIONS(self)

    # -- life cycle ---------------------------------------------------------------------

    def exit_initialization_mode(self) -> None:
        """Leave initialization mode, update the discrete states until none needs another
        round (the FMU's initial event) and enter continuous-time mode."""
        super().exit_initialization_mode()
        self.initial_events()

    def initial_events(self) -> None:
        """The event iteration that follows initialization, then continuous-time mode."""
        for _ in range(MAX_EVENT_ROUNDS):
            again, terminate, self.next_event_time = self.me.update()
            if terminate:
                log.warning("%s requested the end of the simulation during initialization", self.name)
                self.stop_requested = True
                break
            if not again:
                break
        self.me.call("EnterContinuousTimeMode")

    def reset(self) -> None:
        """As the base class (terminate, reset); forgets the group and a termination request."""
        super().reset()
        self.stop_requested = False
        self.group = None
        self.next_event_time = None

    def set_values(self, values: Mapping[str, Any]) -> None:
        """Set variables by name (events, input tables); the group's integrator restarts."""
        super().set_values(values)
        if self.group is not None:
            self.group.changed = True

    # -- the algorithm's view -----------------------------------------------------------

    def stepper(self) -> Callable[[float, float], None]:
        """``step(t, h)``: the whole group's integration for its first member, else nothing."""
        if self.group is None:
            raise CosimError("a model exchange instance steps in a group (cosim.me.attach_groups)",
                             instance=self.name, function="doStep")
        return self.group.advance if self.group.head is self else _no_step

    def do_step(self, t: float, h: float, no_set_prior: bool = True) -> None:
        self.stepper()(t, h)

    def c_functions(self) -> None:
        """``None``: the compiled kernel does not drive ME FMUs (see :data:`KERNEL_REASON`)."""
        return None

    def real_reader(self, refs: Sequence[int], out: np.ndarray) -> Callable[[], None]:
        """As the base class; FMI 2.0's unnamed event indicators (``__event_indicator[k]``,
        :data:`cosim.description.EVENT_INDICATOR_REF`) come from ``GetEventIndicators``."""
        virtual = [k for k, ref in enumerate(refs) if ref >= EVENT_INDICATOR_REF]
        if not virtual:
            return super().real_reader(refs, out)
        plain = [k for k in range(len(refs)) if k not in virtual]
        values = np.zeros(len(plain))
        read = super().real_reader([refs[k] for k in plain], values) if plain else _nothing
        z = np.zeros(max(self.n_indicators, 1))
        picks = np.array([refs[k] - EVENT_INDICATOR_REF for k in virtual], dtype=np.intp)
        slave = self

        def read_with_indicators() -> None:
            read()
            out[plain] = values
            slave.me.call("GetEventIndicators", z.ctypes.data, slave.n_indicators)
            out[virtual] = z[picks]

        return read_with_indicators

    def real_writer(self, refs: Sequence[int], values: np.ndarray) -> Callable[[], None]:
        """As the base class; a changed value restarts the group's integrator."""
        return self._watched(super().real_writer(refs, values), values)

    def value_writer(self, kind: str, refs: Sequence[int], values: np.ndarray) -> Callable[[], None]:
        return self._watched(super().value_writer(kind, refs, values), values)

    def _watched(self, write: Callable[[], None], values: np.ndarray) -> Callable[[], None]:
        if write is _nothing:
            return write
        last = np.full(values.shape, np.nan)
        equal = np.array_equal
        slave = self

        def watched() -> None:
            if not equal(values, last):
                last[:] = values
                if slave.group is not None:
                    slave.group.changed = True
            write()

        return watched


def _no_step(t: float, h: float) -> None:
    """A group member's step: its group's first member integrates them all."""


class MESlave(_MEMixin, Slave):
    """One FMI 2.0 model exchange instance (``fmi2Instantiate`` with ``fmi2ModelExchange``)."""

    FMPY_CLASS = FMU2Model

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._me_init()

    def _bind(self) -> None:
        fn = self.fmu.dll
        self._component = self.fmu.component
        self._get_real, self._set_real = fn.fmi2GetReal, fn.fmi2SetReal
        self._do_step = None
        self._get_integer, self._get_boolean = fn.fmi2GetInteger, fn.fmi2GetBoolean
        self._set_integer, self._set_boolean = fn.fmi2SetInteger, fn.fmi2SetBoolean
        self._bind_me()


class MESlave3(_MEMixin, Slave3):
    """One FMI 3.0 model exchange instance (``fmi3InstantiateModelExchange``)."""

    FMPY_CLASS = FMU3Model
    FUNCTIONS = _MEFunctions3

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._me_init()

    def _bind(self) -> None:
        super()._bind()
        self._bind_me()


def open_me_slave(component: Any, logging_on: bool) -> Slave:
    """An (unopened) :class:`MESlave` or :class:`MESlave3` of a resolved ME component."""
    cls = MESlave3 if component.description.fmi_version.startswith("3.") else MESlave
    return cls(component.path, component.name, component.description, logging_on=logging_on)


# ----------------------------------------------------------------------------- groups


def attach_groups(system: Any, simulators: Mapping[str, Any]) -> list["MEGroup"]:
    """Make the :class:`MEGroup` of each of ``system.me_groups`` over the open ``simulators``
    (before the algorithm binds their steppers)."""
    groups = []
    exp = system.experiment
    for spec in system.me_groups:
        members = [_unwrap(simulators[name]) for name in spec.members]
        options = [system.component(name).me for name in spec.members]
        first = min(spec.members, key=[c.name for c in system.components].index)
        groups.append(MEGroup(spec, members, options, head=_unwrap(simulators[first]),
                              start=exp.start, stop=exp.stop, step=exp.step * system.component(first).step_multiple,
                              fixed_point_tolerance=exp.fixed_point_tolerance, max_iterations=exp.max_iterations))
    return groups


def _unwrap(sim: Any) -> Any:
    """The ME instance behind a pool's lease (:class:`cosim.pool.PooledSimulator`)."""
    inner = getattr(sim, "simulator", None)
    return inner if isinstance(inner, _MEMixin) else sim


class MEGroup:
    """The members of one ME group integrated as one ODE system (see the module docstring).

    Parameters
    ----------
    spec : MEGroupSpec
        Members (evaluation order) and the connections between them.
    members : sequence of MESlave or MESlave3
        Open instances, in ``spec.members`` order.
    options : sequence of MEOptions
        Each member's; the group integrates with the first member's solver, the smallest
        tolerance and max_step and the largest substeps of all.
    head : MESlave or MESlave3
        The member whose step integrates the group (the first in scenario order).
    start, stop, step : float
        The run's start and stop [s] and the group's communication step [s].
    fixed_point_tolerance, max_iterations
        Of an algebraic loop among the members (``spec.iterate``).
    """

    def __init__(self, spec: MEGroupSpec, members: Sequence[Any], options: Sequence[MEOptions], *, head: Any,
                 start: float, stop: float, step: float, fixed_point_tolerance: float = 1e-9,
                 max_iterations: int = 100) -> None:
        self.spec, self.members, self.head = spec, list(members), head
        self.solver = options[self.members.index(head)].solver
        self.tolerance = min(o.tolerance for o in options)
        steps = [o.max_step for o in options if o.max_step is not None]
        self.max_step = min(steps) if steps else (stop - start) * MAX_STEP_FRACTION
        self.substeps = max(o.substeps for o in options)
        self.start, self.stop, self.step = start, stop, step
        self.fp_tolerance, self.max_iterations = fixed_point_tolerance, max_iterations
        self.changed = False
        self.integrator: CVode | FixedStep | None = None
        self.time = start
        offsets = np.cumsum([0] + [m.n_states for m in self.members])
        zoffsets = np.cumsum([0] + [m.n_indicators for m in self.members])
        self.nx, self.nz = int(offsets[-1]), int(zoffsets[-1])
        self._x_off = [int(o) * 8 for o in offsets[:-1]]
        self._z_off = [int(o) * 8 for o in zoffsets[:-1]]
        self._feeds = self._bind_connections()
        self._completing = [m for m in self.members if m.needs_completed]
        for m in self.members:
            m.group = self

    # -- connections inside the group -------------------------------------------------------

    def _bind_connections(self) -> list[Callable[[], None]]:
        """One closure per member with inputs inside the group, in evaluation order: read the
        sources' outputs, ``factor * value + offset``, set the member's inputs."""
        by_name = {m.name: m for m in self.members}
        feeds = []
        for member in self.members:
            conns = [c for c in self.spec.connections if c.target.component == member.name]
            if not conns:
                continue
            values = np.zeros(len(conns))
            reads = []
            sources = list(dict.fromkeys(c.source.component for c in conns))
            for source in sources:
                positions = [k for k, c in enumerate(conns) if c.source.component == source]
                sim = by_name[source]
                refs = [sim.description.variables[conns[k].source.variable].value_reference for k in positions]
                if len(sources) == 1:  # one source: it writes the member's input values directly
                    reads.append((sim.real_reader(refs, values), None, None))
                    continue
                buffer = np.zeros(len(positions))
                reads.append((sim.real_reader(refs, buffer), buffer, np.array(positions, dtype=np.intp)))
            factor = np.array([c.factor for c in conns])
            offset = np.array([c.offset for c in conns])
            refs = [member.description.variables[c.target.variable].value_reference for c in conns]
            write = super(_MEMixin, member).real_writer(refs, values)  # not watched: no restart
            feeds.append(_feed(reads, values, factor, offset, write))
        return feeds

    @property
    def has_connections(self) -> bool:
        """Whether members feed each other (then :meth:`propagate` has work to do)."""
        return bool(self._feeds)

    def propagate(self) -> None:
        """Evaluate the connections inside the group (the states and time already set):
        once in dependency order, or by fixed-point sweeps around an algebraic loop."""
        feeds = self._feeds
        if not self.spec.iterate:
            for feed in feeds:
                feed()
            return
        previous = None
        for _ in range(max(2, self.max_iterations)):
            for feed in feeds:
                feed()
            current = np.concatenate([f.values for f in feeds])
            if previous is not None and np.max(np.abs(current - previous) / (1.0 + np.abs(current))) \
                    <= self.fp_tolerance:
                return
            previous = current
        raise CosimError(f"the algebraic loop through {', '.join(self.spec.members)} did not converge in "
                         f"{self.max_iterations} sweeps", instance=self.head.name, function="getDerivatives",
                         time=self.time)

    # -- the system's functions -------------------------------------------------------------

    def _functions(self) -> tuple[Callable, Callable, Callable, Callable, Callable]:
        """``rhs(t, x, dx)``, ``roots(t, x, z)``, ``get_x(x)``, ``set(t, x)``, ``nominals(x)`` over
        addresses of float64 buffers, for the integrators."""
        members = [(m.me.raw, m.me.c, m.n_states, off, m.n_indicators, zoff, m)
                   for m, off, zoff in zip(self.members, self._x_off, self._z_off)]
        propagate = self.propagate if self._feeds else None
        box = _blackbox.active()
        names = [m.name for m in self.members]
        fmi = "fmi3GetContinuousStateDerivatives" if isinstance(self.head, MESlave3) else "fmi2GetDerivatives"

        def check(m: Any, function: str, status: int, t: float) -> None:
            m.check(function, status, t)

        def set_state(t: float, x: int) -> None:
            if box is not None:
                box.enter(box.index(names[0]), _blackbox.FUNCTION_ID.get(fmi, -1), t)
            for raw, c, nx, off, _, _, m in members:
                m.time = t
                status = raw["SetTime"](c, t)
                if status:
                    check(m, "setTime", status, t)
                if nx:
                    status = raw["SetContinuousStates"](c, x + off, nx)
                    if status:
                        check(m, "setContinuousStates", status, t)
            if propagate is not None:
                propagate()

        if len(members) == 1 and propagate is None and box is None:
            raw, c, nx, _, nz, _, m = members[0]
            set_time, set_x, get_dx = raw["SetTime"], raw["SetContinuousStates"], raw["GetDerivatives"]

            def rhs(t: float, x: int, dx: int) -> None:  # the one-FMU case, as few Python calls as can be
                if status := set_time(c, t):
                    check(m, "setTime", status, t)
                if status := set_x(c, x, nx):
                    check(m, "setContinuousStates", status, t)
                if status := get_dx(c, dx, nx):
                    check(m, m.me.DERIVATIVES_CALL, status, t)
        else:
            def rhs(t: float, x: int, dx: int) -> None:
                set_state(t, x)
                for raw, c, nx, off, _, _, m in members:
                    if nx:
                        status = raw["GetDerivatives"](c, dx + off, nx)
                        if status:
                            check(m, m.me.DERIVATIVES_CALL, status, t)

        def roots(t: float, x: int, z: int) -> None:
            set_state(t, x)
            for raw, c, _, _, nz, zoff, m in members:
                if nz:
                    status = raw["GetEventIndicators"](c, z + zoff, nz)
                    if status:
                        check(m, "getEventIndicators", status, t)

        def get_x(x: int) -> None:
            for raw, c, nx, off, _, _, m in members:
                if nx:
                    status = raw["GetContinuousStates"](c, x + off, nx)
                    if status:
                        check(m, "getContinuousStates", status, self.time)

        def nominals(x: int) -> None:
            for raw, c, nx, off, _, _, m in members:
                if nx:
                    status = raw["GetNominalsOfContinuousStates"](c, x + off, nx)
                    if status:
                        check(m, "getNominalsOfContinuousStates", status, self.time)

        return rhs, roots, get_x, set_state, nominals

    def _start(self, t: float) -> None:
        rhs, roots, get_x, set_state, nominals = self._functions()
        self._set_state = set_state
        name = self.head.name
        if self.solver.startswith("cvode"):
            self.integrator = CVode(self.nx, self.nz, rhs, roots, get_x, nominals, t, adams=self.solver == "cvode-adams",
                                    rtol=self.tolerance, max_step=self.max_step, name=name)
        else:
            self.integrator = FixedStep(self.nx, self.nz, rhs, roots, get_x, t, rk4=self.solver == "rk4",
                                        h=self.step / self.substeps)
        self.time = t

    # -- one communication step ---------------------------------------------------------------

    def advance(self, t0: float, h: float) -> None:
        """Integrate every member from ``t0`` to ``t0 + h`` [s] (events handled on the way)."""
        t1 = t0 + h
        if self.integrator is None:
            self._start(t0)
        elif self.changed:
            self.integrator.reset(t0)
        self.changed = False
        t = t0
        integrator, set_state, x = self.integrator, self._set_state, self.integrator.x_address
        completing = self._completing
        while not (t > t1 or _isclose(t, t1)):
            target, next_event = t1, self._next_event()
            if next_event is not None and (next_event < t or _isclose(next_event, t)):
                next_event = None  # a time event that is not ahead (an FMU's mistake) would never be left
            if next_event is not None and next_event < target and not _isclose(target, next_event):
                target = next_event
            time_event = next_event is not None and _isclose(target, next_event)
            state_event, t = integrator.step(t, target)
            self.time = t
            set_state(t, x)
            step_event = False
            for m in completing:
                event, terminate = m.me.completed()
                step_event |= event
                if terminate:
                    return self._terminated(m, t)
            if time_event or state_event or step_event:
                if self._event(t):
                    return None
                integrator.reset(t)
        self.time = t
        return None

    def _next_event(self) -> float | None:
        """The earliest next time event of the members [s], ``None`` when none has one."""
        if len(self.members) == 1:
            return self.members[0].next_event_time
        return min((m.next_event_time for m in self.members if m.next_event_time is not None), default=None)

    def _event(self, t: float) -> bool:
        """Event mode for every member at ``t``: discrete states updated until no member needs
        another round; ``True`` when one asked to end the simulation."""
        for m in self.members:
            _blackbox.mark(m.name, m.FMI_PREFIX + "EnterEventMode", t)
            m.me.call("EnterEventMode")
        for _ in range(MAX_EVENT_ROUNDS):
            again = False
            if self._feeds:
                self.propagate()
            for m in self.members:
                more, terminate, m.next_event_time = m.me.update()
                if terminate:
                    self._terminated(m, t)
                    return True
                again |= more
            if not again:
                break
        else:
            raise CosimError(f"the event iteration at t={t:.6g} s did not end after {MAX_EVENT_ROUNDS} rounds",
                             instance=self.head.name, function="newDiscreteStates", time=t)
        if self._feeds:
            self.propagate()
        for m in self.members:
            m.me.call("EnterContinuousTimeMode")
        log.debug("event at t=%.9g s in %s", t, ", ".join(m.name for m in self.members))
        return False

    def _terminated(self, member: Any, t: float) -> None:
        log.warning("%s requested the end of the simulation at t=%g s (terminateSimulation)", member.name, t)
        member.stop_requested = True
        self.time = t

    def close(self) -> None:
        if self.integrator is not None:
            self.integrator.close()
            self.integrator = None


def _feed(reads: list, values: np.ndarray, factor: np.ndarray, offset: np.ndarray,
          write: Callable[[], None]) -> Callable[[], None]:
    affine = bool(np.any(factor != 1.0) or np.any(offset != 0.0))

    def feed() -> None:
        for read, buffer, positions in reads:
            read()
            if buffer is not None:
                values[positions] = buffer
        if affine:
            np.multiply(values, factor, out=values)
            np.add(values, offset, out=values)
        write()

    feed.values = values
    return feed


# ----------------------------------------------------------------------------- integrators


class CVode:
    """CVODE (SUNDIALS 7, the libraries FMPy ships) over the group's functions.

    As ``fmpy.simulate_fmu`` configures it: dense Newton iteration with difference-quotient
    Jacobian (BDF) or Adams-Moulton, relative tolerance ``rtol``, absolute tolerance the
    states' nominal values times ``rtol``, largest step ``max_step``, at most
    :data:`MAX_NUM_STEPS` internal steps per stop, root finding on the event indicators.
    A system without states integrates one dummy state (FMPy's choice) so that time events
    and indicators still work.
    """

    def __init__(self, nx: int, nz: int, rhs: Callable, roots: Callable, get_x: Callable, nominals: Callable,
                 t0: float, *, adams: bool, rtol: float, max_step: float, name: str) -> None:
        from fmpy.sundials import cvode as cv
        from fmpy.sundials import cvode_ls, nvector_serial as nv, sundials_context as ctx
        from fmpy.sundials import sunlinsol_dense, sunmatrix_dense
        from fmpy.sundials.libraries import sundials_core, sundials_cvode
        from fmpy.sundials.sundials_types import SUNContext, SUNErrHandlerFn

        self.cv, self.name, self.rtol = cv, name, rtol
        self.discrete = nx == 0
        self.n, self.nz = (1 if self.discrete else nx), nz
        self.error: BaseException | None = None
        self.message = ""
        self._get_x, self._nominals = get_x, nominals
        self.sunctx = SUNContext()
        self._ok(ctx.SUNContext_Create(0, byref(self.sunctx)), "SUNContext_Create")  # SUN_COMM_NULL
        self.x = nv.N_VNew_Serial(self.n, self.sunctx)
        self.abstol = nv.N_VNew_Serial(self.n, self.sunctx)
        self.x_address = ctypes.cast(nv.NV_DATA_S(self.x), c_void_p).value
        self._abstol = np.ctypeslib.as_array(nv.NV_DATA_S(self.abstol), (self.n,))
        self._xs = np.ctypeslib.as_array(nv.NV_DATA_S(self.x), (self.n,))
        self._data: dict[int, int] = {}
        self._load_x()
        self.mem = cv.CVodeCreate(cv.CV_ADAMS if adams else cv.CV_BDF, self.sunctx)
        # own prototypes: the callbacks take addresses (c_void_p), not FMPy's N_Vector objects
        rhs_type = ctypes.CFUNCTYPE(c_int, c_double, c_void_p, c_void_p, c_void_p)
        root_type = ctypes.CFUNCTYPE(c_int, c_double, c_void_p, c_void_p, c_void_p)
        self._rhs = rhs_type(self._wrap_rhs(rhs))
        self._roots = root_type(self._wrap_roots(roots))
        init = ctypes.CFUNCTYPE(c_int, c_void_p, c_void_p, c_double, c_void_p)(
            ctypes.cast(sundials_cvode.CVodeInit, c_void_p).value)
        root_init = ctypes.CFUNCTYPE(c_int, c_void_p, c_int, c_void_p)(
            ctypes.cast(sundials_cvode.CVodeRootInit, c_void_p).value)
        self._handler = SUNErrHandlerFn(self._on_error)
        # ours only: SUNDIALS' default handler prints every failure to stderr (FMPy's does); the
        # message reaches the user in the FMUError instead
        clear = getattr(sundials_core, "SUNContext_ClearErrHandlers", None)
        if clear is not None:
            clear.argtypes, clear.restype = [SUNContext], c_int
            clear(self.sunctx)
        self._ok(ctx.SUNContext_PushErrHandler(self.sunctx, self._handler, None), "SUNContext_PushErrHandler")
        self._ok(init(self.mem, ctypes.cast(self._rhs, c_void_p), t0, ctypes.cast(self.x, c_void_p)), "CVodeInit")
        self._ok(cv.CVodeSVtolerances(self.mem, rtol, self.abstol), "CVodeSVtolerances")
        self._ok(root_init(self.mem, nz, ctypes.cast(self._roots, c_void_p)), "CVodeRootInit")
        self.A = sunmatrix_dense.SUNDenseMatrix(self.n, self.n, self.sunctx)
        self.LS = sunlinsol_dense.SUNLinSol_Dense(self.x, self.A, self.sunctx)
        self._ok(cvode_ls.CVodeSetLinearSolver(self.mem, self.LS, self.A), "CVodeSetLinearSolver")
        self._ok(cv.CVodeSetMaxStep(self.mem, max_step), "CVodeSetMaxStep")
        self._ok(cv.CVodeSetMaxNumSteps(self.mem, MAX_NUM_STEPS), "CVodeSetMaxNumSteps")
        self._ok(cv.CVodeSetNoInactiveRootWarn(self.mem), "CVodeSetNoInactiveRootWarn")
        self._tret = c_double(0.0)
        self._root_info = (c_int * max(nz, 1))()
        cvode = ctypes.CFUNCTYPE(c_int, c_void_p, c_double, c_void_p, c_void_p, c_int)(
            ctypes.cast(sundials_cvode.CVode, c_void_p).value)
        mem, yout, tret, normal = self.mem, ctypes.cast(self.x, c_void_p).value, ctypes.addressof(self._tret), \
            cv.CV_NORMAL
        self._cvode = lambda tout: cvode(mem, tout, yout, tret, normal)

    def _ok(self, flag: int, what: str) -> None:
        if flag != 0:
            raise FMUError(f"{what} failed (flag {flag}){': ' + self.message if self.message else ''}",
                           instance=self.name, function="CVode")

    def _on_error(self, line: int, func: bytes, file: bytes, msg: bytes, code: int, user: Any, ctx: Any) -> None:
        self.message = (msg or b"").decode("utf-8", "replace")

    def _address(self, vector: int) -> int:
        """The data pointer of an N_Vector_Serial (its content's ``data``), cached per vector."""
        data = self._data.get(vector)
        if data is None:
            content = c_void_p.from_address(vector).value
            data = c_void_p.from_address(content + 16).value  # {sunindextype length; int own_data; double *data}
            self._data[vector] = data
        return data

    def _wrap_rhs(self, rhs: Callable) -> Callable:
        address, discrete = self._address, self.discrete

        def f(t: float, y: int, ydot: int, _user: int) -> int:
            try:
                if discrete:
                    c_double.from_address(address(ydot)).value = 0.0
                else:
                    rhs(t, address(y), address(ydot))
                return 0
            except BaseException as exc:  # never let an exception cross the C boundary
                self.error = exc
                return -1

        return f

    def _wrap_roots(self, roots: Callable) -> Callable:
        address, discrete = self._address, self.discrete

        def g(t: float, y: int, z: int, _user: int) -> int:
            try:
                roots(t, 0 if discrete else address(y), z)
                return 0
            except BaseException as exc:
                self.error = exc
                return -1

        return g

    def _load_x(self) -> None:
        if self.discrete:
            self._xs[:] = 1.0
            self._abstol[:] = 1.0
        else:
            self._get_x(self.x_address)
            self._nominals(self._abstol.ctypes.data)
        self._abstol *= self.rtol

    def step(self, t: float, t_next: float) -> tuple[bool, float]:
        """Integrate from ``t`` towards ``t_next`` [s]; ``(root found, time reached)``.
        ``x_address`` then holds the states at that time."""
        flag = self._cvode(t_next)  # (CVODE's own history is the state: x is only its output)
        if flag == 0:
            return False, self._tret.value
        if self.error is not None:
            error, self.error = self.error, None
            raise error
        if flag < 0:
            raise FMUError(f"CVODE failed (flag {flag} {_CV_FLAGS.get(flag, '')}): {self.message}",
                           instance=self.name, function="CVode", time=self._tret.value or t)
        return flag == 2, self._tret.value  # CV_ROOT_RETURN

    @property
    def xs(self) -> np.ndarray:
        return self._xs

    def reset(self, t: float) -> None:
        """Restart at ``t`` from the FMUs' states (after an event or a changed input)."""
        self._load_x()
        self.cv.CVodeReInit(self.mem, t, self.x)

    def close(self) -> None:
        """Free CVODE's memory, the linear solver, the matrix, the vectors and the context."""
        if self.mem is None:
            return
        from fmpy.sundials.libraries import sundials_core

        self.cv.CVodeFree(byref(c_void_p(self.mem)))
        self.mem = None
        vp = c_void_p
        for name, handle in (("SUNLinSolFree", self.LS), ("SUNMatDestroy", self.A), ("N_VDestroy", self.x),
                             ("N_VDestroy", self.abstol)):
            ctypes.CFUNCTYPE(None, vp)(ctypes.cast(getattr(sundials_core, name), vp).value)(
                ctypes.cast(handle, vp).value)
        ctypes.CFUNCTYPE(c_int, vp)(ctypes.cast(sundials_core.SUNContext_Free, vp).value)(
            ctypes.addressof(self.sunctx))

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # pragma: no cover - interpreter shutdown
            pass


#: CVODE's return flags by value, for messages
_CV_FLAGS = {-1: "CV_TOO_MUCH_WORK", -2: "CV_TOO_MUCH_ACC", -3: "CV_ERR_FAILURE", -4: "CV_CONV_FAILURE",
             -5: "CV_LINIT_FAIL", -6: "CV_LSETUP_FAIL", -7: "CV_LSOLVE_FAIL", -8: "CV_RHSFUNC_FAIL",
             -9: "CV_FIRST_RHSFUNC_ERR", -10: "CV_REPTD_RHSFUNC_ERR", -11: "CV_UNREC_RHSFUNC_ERR",
             -12: "CV_RTFUNC_FAIL", -20: "CV_MEM_FAIL", -21: "CV_MEM_NULL", -22: "CV_ILL_INPUT",
             -23: "CV_NO_MALLOC", -24: "CV_BAD_K", -25: "CV_BAD_T", -26: "CV_BAD_DKY", -27: "CV_TOO_CLOSE"}


class FixedStep:
    """Explicit Euler or classical Runge–Kutta 4 with step ``h`` [s] (a communication step over
    ``substeps``), shortened to reach a stop; a state event is a sign change of an event
    indicator over a step (no root finding: the event is at the step's end)."""

    def __init__(self, nx: int, nz: int, rhs: Callable, roots: Callable, get_x: Callable, t0: float, *,
                 rk4: bool, h: float) -> None:
        self.nx, self.nz, self.rk4, self.h = nx, nz, rk4, h
        self._rhs, self._roots, self._get_x = rhs, roots, get_x
        self.x = np.zeros(max(nx, 1))
        self.x_address = self.x.ctypes.data
        self._k = [np.zeros(max(nx, 1)) for _ in range(4)]
        self._tmp = np.zeros(max(nx, 1))
        self._z = np.zeros(max(nz, 1))
        self._z_prev = np.zeros(max(nz, 1))
        self.reset(t0)

    def reset(self, t: float) -> None:
        self._get_x(self.x_address)
        if self.nz:
            self._roots(t, self.x_address, self._z.ctypes.data)

    def _f(self, t: float, x: np.ndarray, out: np.ndarray) -> None:
        self._rhs(t, x.ctypes.data, out.ctypes.data)

    def step(self, t: float, t_next: float) -> tuple[bool, float]:
        """One step from ``t`` of ``h`` (less to reach ``t_next``); ``(state event, time reached)``."""
        h = self.h
        if t + h > t_next or _isclose(t + h, t_next):
            h = t_next - t
        x, k, tmp = self.x, self._k, self._tmp
        if self.nx:
            self._get_x(self.x_address)
            self._f(t, x, k[0])
            if self.rk4:
                np.multiply(k[0], h / 2, out=tmp)
                tmp += x
                self._f(t + h / 2, tmp, k[1])
                np.multiply(k[1], h / 2, out=tmp)
                tmp += x
                self._f(t + h / 2, tmp, k[2])
                np.multiply(k[2], h, out=tmp)
                tmp += x
                self._f(t + h, tmp, k[3])
                x += (h / 6) * (k[0] + 2 * k[1] + 2 * k[2] + k[3])
            else:
                x += h * k[0]
        t_new = t_next if h != self.h else t + h
        if not self.nz:
            return False, t_new
        self._z_prev[:] = self._z
        self._roots(t_new, self.x_address, self._z.ctypes.data)
        crossed = np.any((self._z_prev[:self.nz] > 0) != (self._z[:self.nz] > 0))
        return bool(crossed), t_new

    def close(self) -> None:
        return None


__all__ = ["CVode", "FixedStep", "KERNEL_REASON", "MEGroup", "MESlave", "MESlave3", "attach_groups",
           "open_me_slave"]
