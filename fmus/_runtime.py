"""Shared FMI machinery of the three elevator FMUs (bundled into every FMU).

Each FMU's slave script subclasses :class:`AdapterSlave`. At build time this
module is copied into the FMU's ``resources`` under a module name unique to the
FMU and its sources (``_elevcosim_<fmu>_<hash>_runtime``), so that FMUs from
different builds never share Python modules in one process (pythonfmu defect 4).

What lives here and why it is not in pythonfmu:

* variables are declared once as :class:`VarSpec` (name, causality, type, unit,
  start, description); the build reads the same specs to write units and
  descriptions into the modelDescription;
* every FMI callback is guarded: a model exception is recorded and re-raised
  as :class:`FmiCallError` with a complete message, which the wrapper's bridge
  (:mod:`fmus._bridge`) logs and returns as ``fmi2Error``; the instance then
  refuses to step until it is reset or a saved state is restored;
* the complete FMU state (registered variables *and* the model's internal
  arrays, step counters, ...) is captured by :meth:`AdapterSlave._get_fmu_state`
  and serialized by the bridge's typed state format (no pickle: bytes from a
  file can never run code; pythonfmu defect 3);
* the time grid is derived from the communication point,
  ``n = round((t - t_start) / h)``, never accumulated.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import operator
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Optional, Sequence
from urllib.parse import unquote, urlparse
from urllib.request import url2pathname

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Initial, Fmi2Status

BUILD_INFO_FILE = "elevcosim_build.json"
"""Name of the build record written next to this module in the FMU resources."""

STEP_RTOL = 1e-6
"""Relative tolerance within which a communication step equals the reference step.

Hosts that accumulate time (OMSimulator: ``t += h``) pass a last step shortened by the
accumulated rounding: ``4e-9 h`` at the end of the paper's 22 s ride at 1 ms."""

STATE_FORMAT = 2
"""Version of the FMU-state dict layout (refused if it does not match; 1 was pickled)."""

MAX_TABLE_BYTES = 64 * 2**20
"""Largest table file (profile, coefficients, measured rail) an FMU reads [bytes]: a bound
on the work of initialization, as the declared ``max`` of every work-scaling parameter is
on the work of a step."""

_CAUSALITIES = {
    "parameter": Fmi2Causality.parameter,
    "input": Fmi2Causality.input,
    "output": Fmi2Causality.output,
}
_TYPES = {"Real": Real, "Integer": Integer, "String": String}


@dataclass(frozen=True)
class VarSpec:
    """Declaration of one FMU variable (the public interface contract).

    Parameters
    ----------
    name : str
        FMI variable name.
    causality : {"parameter", "input", "output"}
    type : {"Real", "Integer", "String"}
    start : float, int, str or None
        Default of parameters and inputs; ``None`` for outputs.
    unit : str or None
        Unit symbol as used in the modelDescription (``"N.m"``, ``"m/s2"``);
        ``None`` for Integer/String variables.
    description : str
        One-line description written into the modelDescription.
    tunable : bool
        Parameters only: may be changed between steps (variability ``tunable``);
        the slave's :meth:`AdapterSlave._retune` applies the change before the next step.
    min, max : float or int, optional
        Declared range (inclusive), written as the FMI ``min``/``max`` attributes.
    choices : tuple of str
        String variables: the allowed values (FMI 2.0 cannot declare them; written
        as a ``org.elevator-cosim.constraints`` annotation the master checks).
    rules : tuple of (str, str)
        ``(test, message)``: relations with other parameters that must hold,
        e.g. ``("sg_window % 2 == 1", "must be odd")`` (same annotation).
    """

    name: str
    causality: str
    type: str
    start: Any
    unit: Optional[str]
    description: str
    tunable: bool = False
    min: Optional[float] = None
    max: Optional[float] = None
    choices: tuple = ()
    rules: tuple = ()


def real_parameter(name: str, start: float, unit: str, description: str, tunable: bool = False,
                   **bounds: Any) -> VarSpec:
    """Declare a Real parameter (fixed, or tunable between steps); ``bounds``: ``min``, ``max``, ``rules``."""
    return VarSpec(name, "parameter", "Real", float(start), unit, description, tunable, **bounds)


def real_input(name: str, start: float, unit: str, description: str) -> VarSpec:
    """Declare a continuous Real input."""
    return VarSpec(name, "input", "Real", float(start), unit, description)


def real_output(name: str, unit: str, description: str) -> VarSpec:
    """Declare a continuous Real output (initial="calculated")."""
    return VarSpec(name, "output", "Real", None, unit, description)


def hash_sources(files: Iterable[tuple[str, bytes]], extra: str = "") -> str:
    """SHA-256 over ``(relative name, content)`` pairs, order-independent.

    Parameters
    ----------
    files : iterable of (str, bytes)
        Relative file names (POSIX separators) and their contents.
    extra : str
        Further text mixed into the hash (e.g. the project version).

    Returns
    -------
    str
        64 hexadecimal digits.
    """
    digest = hashlib.sha256()
    for name, content in sorted(files):
        digest.update(name.encode("utf-8") + b"\0")
        digest.update(hashlib.sha256(content).digest())
    digest.update(extra.encode("utf-8"))
    return digest.hexdigest()


def package_files(package_dir: Path) -> list[tuple[str, bytes]]:
    """``(relative name, content)`` of every ``*.py`` file below ``package_dir``."""
    return [
        (path.relative_to(package_dir).as_posix(), path.read_bytes())
        for path in sorted(package_dir.rglob("*.py"))
        if "__pycache__" not in path.parts
    ]


def resource_dir_from_location(location: Optional[str]) -> Optional[Path]:
    """Turn the resource location handed over by the C wrapper into a path.

    The FMI host passes ``fmuResourceLocation`` as a percent-encoded file URI;
    pythonfmu 0.7.0's wrapper strips ``file://`` and decodes only ``%20``.
    Accept plain paths, partially decoded paths and full URIs.

    Parameters
    ----------
    location : str or None
        What pythonfmu passes as ``resources``.

    Returns
    -------
    Path or None
        An existing directory if one can be derived, else the best guess.
    """
    if not location:
        return None
    if location.startswith("file:"):
        return Path(url2pathname(urlparse(location).path))
    candidate = Path(location)
    if candidate.exists():
        return candidate
    decoded = Path(unquote(location))
    return decoded if decoded.exists() else candidate


def read_build_info(directory: Path) -> dict[str, Any]:
    """The build record (version, hashes, module names) stored in ``directory``."""
    path = directory / BUILD_INFO_FILE
    if not path.is_file():
        return {}
    return json.loads(path.read_text(encoding="utf-8"))


def host_components_mismatch(build_info: Mapping[str, Any]) -> Optional[str]:
    """Describe how the host's ``components`` (if imported) differs from the bundled one.

    The FMU always runs its own bundled copy; the message only warns the user
    that the host process mixes two versions of the physics.

    Returns
    -------
    str or None
        ``None`` if no ``components`` is imported or it equals the bundled one.
    """
    host = sys.modules.get("components")
    if host is None or not build_info:
        return None
    host_version = getattr(host, "__version__", None)
    host_file = getattr(host, "__file__", None)
    host_hash = hash_sources(package_files(Path(host_file).parent)) if host_file else None
    if host_version == build_info.get("version") and host_hash == build_info.get("components_hash"):
        return None
    return (
        f"the host process has imported a different 'components' package "
        f"(version {host_version}, hash {str(host_hash)[:12]}, from {host_file}) than the one "
        f"bundled in this FMU (version {build_info.get('version')}, hash "
        f"{str(build_info.get('components_hash'))[:12]}); the FMU uses its bundled copy"
    )


_HERE = Path(__file__).resolve().parent
# read once at import: the unpack folder of the FMU that first imported this module may go away
_BUILD_INFO = read_build_info(_HERE)


def tuple_getter(keys: Sequence[Any]) -> Callable[[Any], tuple]:
    """``operator.itemgetter(*keys)`` that returns a tuple for one key too."""
    if len(keys) == 1:
        return lambda values, key=keys[0]: (values[key],)
    return operator.itemgetter(*keys)


def check_table_file(path: str, parameter: str) -> None:
    """Raise :class:`StepError` if the table file ``path`` is larger than :data:`MAX_TABLE_BYTES`."""
    try:
        size = os.path.getsize(path)
    except OSError:
        return  # the reader reports a missing file with its own message
    if size > MAX_TABLE_BYTES:
        raise StepError(f"{parameter}={path!r} is {size} bytes; tables of at most {MAX_TABLE_BYTES} bytes "
                        f"are read")


class StepError(RuntimeError):
    """A communication step or an initialization the FMU refuses (bad call or bad parameter)."""


class FmiCallError(RuntimeError):
    """A failed FMI call; the message is complete (the bridge prefixes the instance name).

    The wrapper's bridge returns :attr:`fmi_status` for it and logs its text once.
    """

    fmi_status = 3  # fmi2Error


class AdapterSlave(Fmi2Slave):
    """pythonfmu slave with guarded callbacks, a fixed time grid and full state.

    Subclasses define :meth:`variable_specs` and implement :meth:`_initialize`
    (called in ``exitInitializationMode``, and in Initialization Mode when an
    output is read after a change), :meth:`_step` and, for internal
    model state beyond the FMI variables, :meth:`_get_internal_state` /
    :meth:`_set_internal_state`. Variable values live in ``self.values``
    (a ``dict`` keyed by FMI name).
    """

    #: FMI model name = model identifier; overridden by subclasses.
    FMU_NAME = "AdapterSlave"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.build_info = dict(_BUILD_INFO)
        self.resource_dir = resource_dir_from_location(self.resources) or _HERE
        self.values: dict[str, Any] = {}
        self.t_start = 0.0
        self.step_size: Optional[float] = None
        self.phase = "instantiated"  # -> "initialization" -> "stepping"
        self.initialized = False
        self.dirty = True  # parameters/inputs changed since the last initialization
        self.retuned = False  # tunable parameters set since the last doStep
        self.failure: Optional[str] = None
        self._causality: dict[str, str] = {}
        for spec in self.variable_specs():
            self._register(spec)
        self._warn_on_foreign_components()

    # ------------------------------------------------------------------ interface
    @classmethod
    def variable_specs(cls) -> Sequence[VarSpec]:
        """The FMU's variables in value-reference order (overridden by subclasses)."""
        return ()

    @classmethod
    def output_dependencies(cls) -> Mapping[str, Sequence[str]]:
        """Output name -> inputs it is declared to depend on (ModelStructure/Outputs).

        Default: none, since outputs change only in ``doStep``.
        """
        return {}

    def _register(self, spec: VarSpec) -> None:
        """Register ``spec`` with pythonfmu, backed by ``self.values[spec.name]``."""
        self.values[spec.name] = spec.start
        self._causality[spec.name] = spec.causality
        kwargs: dict[str, Any] = {
            "causality": _CAUSALITIES[spec.causality],
            "description": spec.description,
            "getter": self._getter(spec.name, spec.causality == "output"),
        }
        if spec.causality == "output":
            kwargs["variability"] = Fmi2Variability.continuous
            kwargs["initial"] = Fmi2Initial.calculated
            self.values[spec.name] = 0.0
        elif spec.causality == "input":
            kwargs["variability"] = Fmi2Variability.continuous
            kwargs["setter"] = self._setter(spec.name, spec.type)
        else:
            kwargs["variability"] = Fmi2Variability.tunable if spec.tunable else Fmi2Variability.fixed
            kwargs["initial"] = Fmi2Initial.exact
            kwargs["setter"] = self._setter(spec.name, spec.type, fixed=not spec.tunable, parameter=True)
        self.register_variable(_TYPES[spec.type](spec.name, **kwargs))

    def _getter(self, name: str, is_output: bool = False) -> Callable[[], Any]:
        if not is_output:
            return lambda: self.values[name]

        def get_output() -> Any:
            # in Initialization Mode outputs are initial unknowns: compute them from the
            # current parameters and inputs, so masters can propagate initial values
            if self.phase == "initialization" and self.dirty:
                self._initialize_now(final=False)
            return self.values[name]

        return get_output

    def _setter(self, name: str, type_name: str, fixed: bool = False,
                parameter: bool = False) -> Callable[[Any], None]:
        convert = {"Real": float, "Integer": int, "String": str}[type_name]

        def set_value(value: Any) -> None:
            if fixed and self.phase == "stepping":
                raise StepError(f"parameter {name!r} is fixed after initialization; "
                                f"fmi2Set{type_name} refused (the value stays {self.values[name]!r})")
            self.values[name] = convert(value)
            self.dirty = True
            if parameter and self.phase == "stepping":
                self.retuned = True  # a tunable parameter: applied before the next step

        return set_value

    # fast Real access for the wrapper's bridge (fmus._bridge): one accessor per list of
    # value references, prepared once; None for an invalid list (the guarded path reports it)
    def real_reader(self, vrs: Sequence[int]) -> Optional[Callable[[], tuple]]:
        """Accessor returning the values of the Real variables ``vrs`` as a tuple."""
        names = self._real_names(vrs)
        if names is None:
            return None
        get = tuple_getter(names)
        values = self.values
        has_output = any(self._causality[name] == "output" for name in names)

        def read() -> tuple:
            if has_output and self.phase == "initialization" and self.dirty:
                self._initialize_now(final=False)  # as the output getters do
            return get(values)

        return read

    def real_writer(self, vrs: Sequence[int]) -> Optional[Callable[[tuple], None]]:
        """Accessor setting the Real variables ``vrs`` from a tuple of floats."""
        names = self._real_names(vrs)
        if names is None:
            return None
        if all(self._causality[name] == "input" for name in names):
            values = self.values

            def write_inputs(new: tuple) -> None:
                values.update(zip(names, new))
                self.dirty = True

            return write_inputs
        setters = [self.vars[vr].setter for vr in vrs]
        if any(setter is None for setter in setters):
            return None

        def write(new: tuple) -> None:
            for setter, value in zip(setters, new):
                setter(value)

        return write

    def _real_names(self, vrs: Sequence[int]) -> Optional[list[str]]:
        variables = [self.vars.get(vr) for vr in vrs]
        if not all(isinstance(v, Real) for v in variables):
            return None
        return [v.name for v in variables]

    # pythonfmu raises TypeError/KeyError for a wrong type or value reference: the call
    # gives fmi2Error with the message, and the instance refuses to step until Reset
    def get_real(self, vrs: list[int]) -> list[float]:
        return self._guarded_get("fmi2GetReal", super().get_real, vrs, float("nan"))

    def get_integer(self, vrs: list[int]) -> list[int]:
        return self._guarded_get("fmi2GetInteger", super().get_integer, vrs, 0)

    def get_boolean(self, vrs: list[int]) -> list[bool]:
        return self._guarded_get("fmi2GetBoolean", super().get_boolean, vrs, False)

    def get_string(self, vrs: list[int]) -> list[str]:
        return self._guarded_get("fmi2GetString", super().get_string, vrs, "")

    def set_real(self, vrs: list[int], values: list[float]) -> None:
        self._guard("fmi2SetReal failed", lambda: super(AdapterSlave, self).set_real(vrs, values))

    def set_integer(self, vrs: list[int], values: list[int]) -> None:
        self._guard("fmi2SetInteger failed", lambda: super(AdapterSlave, self).set_integer(vrs, values))

    def set_boolean(self, vrs: list[int], values: list[bool]) -> None:
        self._guard("fmi2SetBoolean failed", lambda: super(AdapterSlave, self).set_boolean(vrs, values))

    def set_string(self, vrs: list[int], values: list[str]) -> None:
        self._guard("fmi2SetString failed", lambda: super(AdapterSlave, self).set_string(vrs, values))

    def _guarded_get(self, what: str, getter: Callable[[list[int]], list], vrs: list[int],
                     fallback: Any) -> list:
        result: list = [fallback] * len(vrs)

        def get() -> None:
            result[:] = getter(vrs)

        self._guard(f"{what} failed", get)
        return result

    # ------------------------------------------------------------------ logging
    def log_error(self, message: str) -> None:
        """Log ``message`` through the FMI logger with status fmi2Error."""
        self.log(message, Fmi2Status.error)

    def log_warning(self, message: str) -> None:
        """Log ``message`` through the FMI logger with status fmi2Warning."""
        self.log(message, Fmi2Status.warning)

    def _warn_on_foreign_components(self) -> None:
        message = host_components_mismatch(self.build_info)
        if message:
            self.log_warning(f"{self.instance_name}: {message}")

    def _guard(self, what: str, action: Callable[[], Any], log: bool = True) -> bool:
        """Run ``action``; on any exception mark the instance failed.

        With ``log`` the failure is raised as :class:`FmiCallError` (the call gives
        fmi2Error and its message reaches the host's logger), else only recorded.

        Returns
        -------
        bool
            ``True`` if ``action`` completed (``False`` only without ``log``).
        """
        try:
            action()
        except Exception as exc:  # every model error must reach the FMI log with its message
            self.failure = f"{what}: {type(exc).__name__}: {exc}"
            if log:
                raise FmiCallError(self.failure) from exc
            return False
        return True

    def _initialize_now(self, final: bool) -> None:
        """(Re)initialize from the current parameters and inputs.

        Failures while the master only probes initial outputs (``final=False``)
        are not logged: a parameter may still be set before
        ``exitInitializationMode``, where the failure is logged.
        """
        self.failure = None
        self.initialized = False
        self.dirty = False
        self.initialized = self._guard("initialization failed", self._checked_initialize, log=final)

    def _checked_initialize(self) -> None:
        self.check_parameters()
        self._initialize()

    # ------------------------------------------------------------------ FMI callbacks
    def setup_experiment(self, start_time: float, stop_time: Optional[float] = None,
                         tolerance: Optional[float] = None) -> None:
        self.t_start = float(start_time)

    def enter_initialization_mode(self) -> None:
        self.phase = "initialization"
        self.dirty = True

    def exit_initialization_mode(self) -> None:
        self.phase = "stepping"
        if self.dirty or not self.initialized:
            self._initialize_now(final=True)
        elif self.failure is not None:
            raise FmiCallError(self.failure)

    def check_parameters(self) -> None:
        """Every parameter's declared ``min`` and ``max`` (:class:`StepError` if not).

        A host that ignores the modelDescription's ranges is refused here, before
        the model sees the value; the bounds on the parameters that scale the work
        (``substeps``, filter windows, sample intervals ...) are what keeps every
        ``doStep`` short. Stricter conditions (``> 0``, rules between parameters)
        are checked by the model with its own messages.
        """
        for spec in self.variable_specs():
            if spec.causality != "parameter" or spec.type == "String":
                continue
            value = self.values[spec.name]
            if spec.max is not None and not value <= spec.max:
                raise StepError(f"{spec.name} must be <= {spec.max} (its declared max), got {value!r}")
            if spec.min is not None and not value >= spec.min:
                raise StepError(f"{spec.name} must be >= {spec.min} (its declared min), got {value!r}")

    def do_step(self, current_time: float, step_size: float) -> bool:
        if self.failure is not None:
            raise FmiCallError(
                f"refusing doStep at t={current_time!r}: the instance is in an error state "
                f"({self.failure}); call fmi2Reset or restore a saved FMU state")
        if self.phase != "stepping" or not self.initialized:
            raise FmiCallError("doStep called before exitInitializationMode")
        # _guard inlined: the per-step call builds its failure message only on failure
        try:
            if self.retuned:
                self._retune()
                self.retuned = False
            self._step(float(current_time), float(step_size))
        except Exception as exc:  # every model error must reach the FMI log with its message
            self.failure = f"doStep(t={current_time!r}, h={step_size!r}) failed: {type(exc).__name__}: {exc}"
            raise FmiCallError(self.failure) from exc
        return True

    def _retune(self) -> None:
        """Apply tunable parameters set since the last step (subclasses with tunable ones override)."""

    # ------------------------------------------------------------------ time grid
    def step_end_time(self, current_time: float, step_size: float) -> float:
        """End time of the step ``current_time -> current_time + step_size`` [s].

        The first ``doStep`` fixes the reference step ``h``. A step of size ``h``
        (to ``STEP_RTOL``: masters often pass ``t_{n+1} - t_n``) from a point on
        the grid ``t_start + n h`` ends at ``t_start + (n + 1) h``, with ``n``
        derived from the communication point: time is never accumulated and
        equals the monolithic grid bit for bit. Other steps (variable-step
        masters) end at ``current_time + step_size``.
        """
        if not step_size > 0.0:
            raise StepError(f"communication step size must be > 0, got {step_size!r}")
        if self.step_size is None:
            self.step_size = step_size
        h = self.step_size
        if abs(step_size - h) <= STEP_RTOL * h:
            n = round((current_time - self.t_start) / h)
            if n >= 0 and self.on_grid(current_time, n, h):
                return self.t_start + (n + 1) * h
        return current_time + step_size

    def on_grid(self, current_time: float, n: int, step_size: float) -> bool:
        """Whether ``current_time`` is ``t_start + n step_size`` up to rounding."""
        return abs(self.t_start + n * step_size - current_time) <= 1e-9 * max(step_size, abs(current_time))

    def step_index(self, current_time: float, step_size: float) -> int:
        """Index ``n`` of the communication point ``t_start + n h`` (strict).

        Raises
        ------
        StepError
            If ``h <= 0`` or ``current_time`` is not on the grid.
        """
        if not step_size > 0.0:
            raise StepError(f"communication step size must be > 0, got {step_size!r}")
        n = round((current_time - self.t_start) / step_size)
        if n < 0 or not self.on_grid(current_time, n, step_size):
            raise StepError(
                f"communication point t={current_time!r} is not on the grid t_start + n*h "
                f"(t_start={self.t_start!r}, h={step_size!r})"
            )
        return n

    # ------------------------------------------------------------------ subclass hooks
    def _initialize(self) -> None:
        """Build the model from the parameters and compute the outputs at ``t_start``."""

    def _step(self, current_time: float, step_size: float) -> None:
        """Advance from ``current_time`` by ``step_size``; set the outputs at the end."""
        raise NotImplementedError

    def _get_internal_state(self) -> dict[str, Any]:
        """Model state beyond ``self.values`` (deep-copied, picklable)."""
        return {}

    def _set_internal_state(self, state: Mapping[str, Any]) -> None:
        """Restore what :meth:`_get_internal_state` returned (after ``self.values``)."""

    # ------------------------------------------------------------------ FMU state
    def _get_fmu_state(self) -> dict[str, Any]:
        """Snapshot of everything needed to resume exactly (FMI ``fmi2GetFMUstate``)."""
        internal = self._get_internal_state() if self.initialized else {}
        return copy.deepcopy({
            "format": STATE_FORMAT,
            "fmu": self.FMU_NAME,
            "source_hash": self.build_info.get("source_hash"),
            "values": self.values,
            "t_start": self.t_start,
            "step_size": self.step_size,
            "phase": self.phase,
            "initialized": self.initialized,
            "dirty": self.dirty,
            "failure": self.failure,
            "internal": internal,
        })

    def _set_fmu_state(self, state: Mapping[str, Any]) -> None:
        """Restore a snapshot of :meth:`_get_fmu_state` (FMI ``fmi2SetFMUstate``)."""
        self._guard("fmi2SetFMUstate failed", lambda: self._restore(state))

    def _restore(self, state: Mapping[str, Any]) -> None:
        if state.get("format") != STATE_FORMAT or state.get("fmu") != self.FMU_NAME:
            raise StepError(
                f"FMU state of {state.get('fmu')!r} (format {state.get('format')!r}) cannot be "
                f"restored into {self.FMU_NAME!r} (format {STATE_FORMAT})"
            )
        snapshot = copy.deepcopy(dict(state))
        self._check_restored_values(snapshot["values"])
        self.values.update(snapshot["values"])
        self.t_start = snapshot["t_start"]
        self.step_size = snapshot["step_size"]
        self.phase = snapshot["phase"]
        self.initialized = snapshot["initialized"]
        self.dirty = snapshot["dirty"]
        self.failure = snapshot["failure"]
        if self.initialized:
            self._set_internal_state(snapshot["internal"])

    def _check_restored_values(self, values: Any) -> None:
        """A state's variable values must be this FMU's variables, each of its type and range."""
        if not isinstance(values, dict):
            raise StepError(f"FMU state values are a {type(values).__name__}, not a dict")
        specs = {spec.name: spec for spec in self.variable_specs()}
        for name, value in values.items():
            spec = specs.get(name)
            if spec is None:
                raise StepError(f"FMU state has a value for {name!r}, which is not a variable of {self.FMU_NAME}")
            check_value(spec, value, "FMU state")

    # serialized by the bridge (fmus._bridge.encode_state); never pickled
    @staticmethod
    def _fmu_state_to_bytes(state: Mapping[str, Any]) -> bytes:
        raise NotImplementedError("FMU states are serialized by the wrapper's bridge")

    @staticmethod
    def _fmu_state_from_bytes(state: bytes) -> dict[str, Any]:
        raise NotImplementedError("FMU states are deserialized by the wrapper's bridge")


def check_value(spec: VarSpec, value: Any, what: str) -> None:
    """Raise :class:`StepError` unless ``value`` fits ``spec``'s type and declared ``min``/``max``.

    ``None`` is allowed for outputs that were never computed.
    """
    expected = {"Real": (float, int), "Integer": (int,), "String": (str,)}[spec.type]
    if isinstance(value, bool) or not isinstance(value, expected):
        if value is None and spec.causality == "output":
            return
        raise StepError(f"{what}: {spec.name} must be {spec.type}, got {type(value).__name__}")
    if spec.type == "String":
        return
    if spec.type == "Real" and spec.causality == "parameter" and not math.isfinite(value):
        raise StepError(f"{what}: {spec.name}={value!r} must be finite")
    if spec.min is not None and value < spec.min or spec.max is not None and value > spec.max:
        raise StepError(f"{what}: {spec.name}={value!r} is outside its declared range "
                        f"[{spec.min}, {spec.max}]")
