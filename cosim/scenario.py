"""Scenario files: load (TOML), validate, override, and write back.

Validation has two phases, both collecting every problem before raising one
:class:`ScenarioError`:

(a) :func:`load_scenario` / :func:`scenario_from_dict` check the data alone
    (types, ranges, names, time grid, connection syntax) before any FMU is
    touched;
(b) :func:`cosim.system.resolve_system` checks the scenario against each FMU's
    ``modelDescription.xml`` (read, never instantiated) and the run's limits,
    and returns the frozen :class:`~cosim.system.ResolvedSystem` a run takes.

The format is documented in ``docs/scenario-format.md``.
"""

from __future__ import annotations

import fnmatch
import functools
import json
import logging
import math
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

import tomli_w

from cosim.inputs import INTERPOLATIONS, SAMPLES, table_path
from cosim.me_system import ME_KEYS, parse_options
from cosim.spec import (
    ComponentSpec,
    Connection,
    Event,
    Experiment,
    InputTable,
    OutputSpec,
    Scenario,
    PATTERN_KINDS,
    Value,
    VariablePattern,
    VariableRef,
    partition_ref,
)

log = logging.getLogger(__name__)

ALGORITHMS = ("gauss-seidel", "jacobi")
EXTRAPOLATIONS = ("hold", "linear")
GRID_TOLERANCE = 1e-9

_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
#: component names: identifiers, joined by '.' for the flattened systems of an imported SSP (``sub.gain``)
_COMPONENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(?:\.[A-Za-z_][A-Za-z0-9_]*)*\Z")
_RANGE = re.compile(r"\{(-?\d+)\.\.(-?\d+)\}")
#: name prefixes: ``range:`` (connections and outputs), ``glob:`` and ``re:`` (outputs); see docs/scenario-format.md
NAME_PREFIXES = ("range", *PATTERN_KINDS)
_ARROW = "->"
_GLOB_CHARS = set("*?[")

_TOP_KEYS = {"name", "description", "experiment", "components", "connections", "outputs", "events", "inputs"}
_EXPERIMENT_KEYS = {
    "start", "stop", "step", "algorithm", "extrapolation", "fixed_point", "max_iterations", "fixed_point_tolerance",
    "tolerance",  # deprecated name of fixed_point_tolerance
}
_COMPONENT_KEYS = {"name", "fmu", "step_multiple", "parameters", "tolerance", "process", "interface", *ME_KEYS}
PROCESSES = ("same", "separate")
_CONNECTION_KEYS = {"from", "to", "factor", "offset"}
_OUTPUT_KEYS = {"variables", "interval"}
_EVENT_KEYS = {"time", "target", "set", "bias"}
_INPUT_KEYS = {"file", "interpolation", "sample"}


# --------------------------------------------------------------------------- errors


@dataclass
class Problem:
    """One problem found in a scenario.

    Parameters
    ----------
    key : str
        Key path in the scenario, e.g. ``"components.dyn.step_multiple"`` or ``"connections[3]"``.
    message : str
        What is wrong.
    line : int or None
        1-based line in the scenario file, when it could be located.
    """

    key: str
    message: str
    line: int | None = None

    def format(self, source: str | Path | None) -> str:
        """Return ``file:line: key: message`` (parts omitted when unknown)."""
        where = str(source) if source is not None else "<scenario>"
        if self.line is not None:
            where += f":{self.line}"
        return f"{where}: {self.key}: {self.message}" if self.key else f"{where}: {self.message}"


class ScenarioError(ValueError):
    """A scenario is invalid; ``problems`` lists every problem found.

    The message names the file, the key path and the line (when known) of each problem.
    """

    def __init__(self, problems: list[Problem], source: str | Path | None = None) -> None:
        self.problems = list(problems)
        self.source = source
        lines = [p.format(source) for p in self.problems]
        if len(lines) == 1:
            text = lines[0]
        else:
            text = f"{len(lines)} problems in scenario:\n  " + "\n  ".join(lines)
        super().__init__(text)


class _Locator:
    """Find the line of a key or value in the raw TOML text (tomllib gives no positions)."""

    _HEADER = re.compile(r"^\s*\[\[?\s*([^\]]+?)\s*\]\]?")

    def __init__(self, text: str | None) -> None:
        self.lines = text.splitlines() if text else []

    def _headers(self) -> list[tuple[int, str, bool]]:
        out = []
        for i, raw in enumerate(self.lines):
            m = self._HEADER.match(raw)
            if m:
                out.append((i, m.group(1).replace('"', "").replace(" ", ""), raw.lstrip().startswith("[[")))
        return out

    def _section_range(self, section: str | None, index: int | None) -> tuple[int, int, int | None]:
        if section is None:
            headers = self._headers()
            return 0, headers[0][0] if headers else len(self.lines), None
        headers = self._headers()
        matches = [h for h in headers if h[1] == section]
        if index is not None and any(h[2] for h in matches):
            matches = [h for h in matches if h[2]]
            hit = matches[index] if index < len(matches) else None
        else:
            hit = matches[0] if matches else None
        if hit is None:
            # Inline form ("section = ..."): search from that line to the end.
            pattern = re.compile(rf'^\s*"?{re.escape(section)}"?\s*=')
            for i, raw in enumerate(self.lines):
                if pattern.match(raw):
                    return i, len(self.lines), i
            return 0, len(self.lines), None
        start = hit[0]
        end = len(self.lines)
        for i, name, _ in headers:
            if i > start and not name.startswith(section + "."):
                end = i
                break
        return start, end, start

    def line(
        self,
        section: str | None = None,
        index: int | None = None,
        key: str | None = None,
        needle: str | tuple[str, ...] | None = None,
    ) -> int | None:
        """1-based line of ``key =`` (or of ``needle``) inside ``[section]`` / the index-th ``[[section]]``.

        ``needle`` may be several candidates, tried in order (most specific first).
        """
        if not self.lines:
            return None
        start, end, header = self._section_range(section, index)
        if key is not None:
            pattern = re.compile(rf'^\s*"?{re.escape(key)}"?\s*=')
            for i in range(start, end):
                if pattern.match(self.lines[i]):
                    return i + 1
        needles = (needle,) if isinstance(needle, str) else (needle or ())
        for candidate in needles:
            for rng in (range(start, end), range(len(self.lines))):
                for i in rng:
                    if candidate in self.lines[i]:
                        return i + 1
        return header + 1 if header is not None else None


class Problems:
    """Collects problems with their key path and line."""

    def __init__(self, text: str | None) -> None:
        self.items: list[Problem] = []
        self.locate = _Locator(text)

    def add(self, path: str, message: str, /, **where: Any) -> None:
        self.items.append(Problem(path, message, self.locate.line(**where) if where else None))


# --------------------------------------------------------------------------- phase (a)


def load_scenario(path: str | Path) -> Scenario:
    """Load and check (phase a, no FMU touched) a scenario TOML file.

    Parameters
    ----------
    path : str or Path
        The ``.toml`` file.

    Returns
    -------
    Scenario
        With ``source`` set to the absolute file path.

    Raises
    ------
    ScenarioError
        For a TOML syntax error (with its line) or any data problem (all listed).
    FileNotFoundError
        If the file does not exist.
    """
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError([Problem("", f"not a TOML text file (byte {exc.start} is not UTF-8)")], path) from None
    except IsADirectoryError:
        raise ScenarioError([Problem("", "is a folder, not a scenario file")], path) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        line = getattr(exc, "lineno", None)
        if line is None:
            m = re.search(r"line (\d+)", str(exc))
            line = int(m.group(1)) if m else None
        raise ScenarioError([Problem("", f"TOML syntax error: {exc}", line)], path) from None
    return scenario_from_dict(data, source=path.resolve(), text=text, display=path)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _number(errs: Problems, data: Mapping, key: str, path: str, where: dict, default: float | None = None,
            required: bool = False) -> float | None:
    if key not in data:
        if required:
            errs.add(path, "is required", **{k: v for k, v in where.items() if k != "key"})
        return default
    value = data[key]
    if not _is_number(value) or not math.isfinite(value):
        errs.add(path, f"must be a finite number, got {value!r}", **where)
        return default
    return float(value)


def _is_multiple(value: float, step: float) -> bool:
    n = value / step
    return abs(n - round(n)) <= GRID_TOLERANCE * max(1.0, abs(n))


def _unknown_keys(errs: Problems, data: Mapping, allowed: set[str], prefix: str, where: dict) -> None:
    for key in data:
        if key not in allowed:
            sep = "." if prefix else ""
            errs.add(f"{prefix}{sep}{key}", f"unknown key (allowed: {', '.join(sorted(allowed))})",
                     **dict(where, key=key))


def _experiment(errs: Problems, data: Any) -> Experiment:
    if data is None:
        errs.add("experiment", "is required ([experiment] with at least stop and step)")
        return Experiment()
    if not isinstance(data, dict):
        errs.add("experiment", "must be a table", key="experiment")
        return Experiment()
    _unknown_keys(errs, data, _EXPERIMENT_KEYS, "experiment", {"section": "experiment"})

    def w(k: str) -> dict:
        return {"section": "experiment", "key": k}

    start = _number(errs, data, "start", "experiment.start", w("start"), 0.0)
    stop = _number(errs, data, "stop", "experiment.stop", w("stop"), required=True)
    step = _number(errs, data, "step", "experiment.step", w("step"), required=True)
    exp = Experiment()
    exp.start = start if start is not None else 0.0
    if step is not None and step <= 0:
        errs.add("experiment.step", f"must be > 0, got {step!r}", **w("step"))
        step = None
    if stop is not None and stop <= exp.start:
        errs.add("experiment.stop", f"must be greater than start ({exp.start!r}), got {stop!r}", **w("stop"))
        stop = None
    if stop is not None and step is not None and not _is_multiple(stop - exp.start, step):
        errs.add("experiment.step",
                 f"(stop - start)/step = {(stop - exp.start) / step!r} is not an integer: "
                 f"step {step!r} does not divide the interval [{exp.start!r}, {stop!r}]", **w("step"))
    exp.stop = stop if stop is not None else exp.stop
    exp.step = step if step is not None else exp.step
    for key, allowed in (("algorithm", ALGORITHMS), ("extrapolation", EXTRAPOLATIONS)):
        if key in data:
            if data[key] in allowed:
                setattr(exp, key, data[key])
            else:
                errs.add(f"experiment.{key}", f"must be one of {', '.join(allowed)}, got {data[key]!r}", **w(key))
    if "fixed_point" in data:
        if isinstance(data["fixed_point"], bool):
            exp.fixed_point = data["fixed_point"]
        else:
            errs.add("experiment.fixed_point", f"must be true or false, got {data['fixed_point']!r}",
                     **w("fixed_point"))
    if "max_iterations" in data:
        value = data["max_iterations"]
        if isinstance(value, int) and not isinstance(value, bool) and value >= 1:
            exp.max_iterations = value
        else:
            errs.add("experiment.max_iterations", f"must be an integer >= 1, got {value!r}", **w("max_iterations"))
    key = "fixed_point_tolerance"
    if "tolerance" in data:
        if key in data:
            errs.add("experiment.tolerance", "is the deprecated name of fixed_point_tolerance; give only one",
                     **w("tolerance"))
        else:
            log.warning("experiment.tolerance is deprecated: call it experiment.fixed_point_tolerance (the FMUs' "
                        "solver tolerance is [[components]] tolerance)")
            key = "tolerance"
    tol = _positive(errs, data, key, f"experiment.{key}", w(key), exp.fixed_point_tolerance)
    if tol is not None:
        exp.fixed_point_tolerance = tol
    return exp


def _positive(errs: Problems, data: Mapping, key: str, path: str, where: dict,
              default: float | None) -> float | None:
    """``data[key]`` as a number > 0 (``default`` when absent or bad, the problem recorded)."""
    value = _number(errs, data, key, path, where, default)
    if value is not None and value <= 0:
        errs.add(path, f"must be > 0, got {value!r}", **where)
        return default
    return value


def _scalar_ok(value: Any) -> bool:
    return isinstance(value, (bool, int, str)) or (isinstance(value, float) and math.isfinite(value))


def _component(errs: Problems, data: Any, index: int, seen: set[str]) -> ComponentSpec | None:
    where = {"section": "components", "index": index}
    if not isinstance(data, dict):
        errs.add(f"components[{index}]", "must be a table", **where)
        return None
    name = data.get("name")
    valid_name = isinstance(name, str) and bool(_COMPONENT.match(name))
    prefix = f"components.{name}" if valid_name and name not in seen else f"components[{index}]"
    if not valid_name:
        errs.add(f"components[{index}].name",
                 f"must be an identifier ([A-Za-z_][A-Za-z0-9_]*), got {name!r}", **where, key="name")
    elif name in seen:
        errs.add(f"components[{index}].name", f"duplicate component name {name!r}", **where, key="name")
    _unknown_keys(errs, data, _COMPONENT_KEYS, prefix, where)
    fmu = data.get("fmu")
    if not isinstance(fmu, str) or not fmu.strip():
        errs.add(f"{prefix}.fmu", f"must be a non-empty string (\"builtin:Name\" or a path), got {fmu!r}",
                 **where, key="fmu")
        fmu = ""
    elif fmu_scheme(fmu) is not None and not _IDENT.match(fmu_scheme(fmu)[1]):
        errs.add(f"{prefix}.fmu", f"the name after {fmu_scheme(fmu)[0]!r}: must be an identifier, got {fmu!r}",
                 **where, key="fmu")
    step_multiple = data.get("step_multiple", 1)
    if not isinstance(step_multiple, int) or isinstance(step_multiple, bool) or step_multiple < 1:
        errs.add(f"{prefix}.step_multiple", f"must be an integer >= 1, got {step_multiple!r}",
                 **where, key="step_multiple")
        step_multiple = 1
    process = data.get("process", "same")
    if process not in PROCESSES:
        errs.add(f"{prefix}.process", f"must be \"same\" or \"separate\", got {process!r}", **where, key="process")
        process = "same"
    params = data.get("parameters", {})
    if not isinstance(params, dict):
        errs.add(f"{prefix}.parameters", "must be a table of variable = value", **where, key="parameters")
        params = {}
    clean: dict[str, Value] = {}
    for pname, value in params.items():
        if not _scalar_ok(value):
            hint = " (quote dotted variable names: \"a.b\" = 1)" if isinstance(value, dict) else ""
            errs.add(f"{prefix}.parameters.{pname}",
                     f"must be a number, boolean or string, got {value!r}{hint}", **where, key=pname)
            continue
        clean[pname] = value
    tolerance = _positive(errs, data, "tolerance", f"{prefix}.tolerance", dict(where, key="tolerance"), None)
    me_options = parse_options(errs, data, prefix, where)
    if valid_name:
        seen.add(name)
    if not valid_name:
        return None
    return ComponentSpec(name=name, fmu=fmu, parameters=clean, step_multiple=step_multiple, tolerance=tolerance,
                         process=process, **me_options)


def _expand(text: str) -> list[str] | None:
    """Expand one ``{a..b}`` range; ``None`` if the range is malformed."""
    ranges = _RANGE.findall(text)
    if len(ranges) != 1:
        return None
    lo, hi = int(ranges[0][0]), int(ranges[0][1])
    if hi < lo:
        return None
    return [_RANGE.sub(str(i), text) for i in range(lo, hi + 1)]


def split_prefix(text: str) -> tuple[str | None, str]:
    """``("glob", "dyn.f_c*")`` for ``"glob:dyn.f_c*"``; ``(None, text)`` for a literal name.

    A name starts with its component, an identifier, so a ``word:`` prefix never
    collides with a variable name (FMI structured names may hold ``[ ] . ' * ?``
    and spaces, never before the component's dot).
    """
    head, colon, rest = text.partition(":")
    if colon and head in NAME_PREFIXES and "." not in head:
        return head, rest
    return None, text


def _endpoints(text: str) -> list[str] | None:
    """One connection endpoint: ``[text]`` if literal, its range expanded for ``range:``."""
    kind, rest = split_prefix(text)
    if kind is None:
        return [text]
    return _expand(rest) if kind == "range" else None


def _parse_ref(text: Any, components: set[str]) -> tuple[VariableRef | None, str | None]:
    """Parse ``"comp.var"``; return (ref, error message)."""
    if not isinstance(text, str):
        return None, f"must be a string \"component.variable\", got {text!r}"
    comp, dot, var = partition_ref(text.strip(), components)
    if not dot or not var:
        return None, f"{text!r} is not of the form \"component.variable\""
    if not _COMPONENT.match(comp):
        return None, f"{text!r}: component name {comp!r} is not an identifier"
    if comp not in components:
        return None, f"{text!r}: unknown component {comp!r} (components: {', '.join(sorted(components)) or 'none'})"
    return VariableRef(comp, var), None


def _raw_connections(errs: Problems, data: Any) -> list[tuple[str, dict, Any, dict]]:
    """Normalise the three connection forms to (key path, location, entry, fields)."""
    out: list[tuple[str, dict, Any, dict]] = []
    if isinstance(data, dict):
        for src, tgt in data.items():
            key = f"connections.{json.dumps(src)}"
            where = {"section": "connections", "needle": json.dumps(src)}
            targets = tgt if isinstance(tgt, list) else [tgt]
            for t in targets:
                out.append((key, where, src, {"from": src, "to": t}))
    elif isinstance(data, list):
        for i, entry in enumerate(data):
            key = f"connections[{i}]"
            if isinstance(entry, str):
                where = {"section": "connections", "needle": entry}
                src, arrow, tgt = entry.partition(_ARROW)
                if not arrow:
                    errs.add(key, f"{entry!r}: expected \"component.variable -> component.variable\"", **where)
                    continue
                out.append((key, where, entry, {"from": src.strip(), "to": tgt.strip()}))
            elif isinstance(entry, dict):
                needle = entry.get("from") if isinstance(entry.get("from"), str) else None
                where = {"section": "connections", "index": i, "needle": needle}
                _unknown_keys(errs, entry, _CONNECTION_KEYS, key, where)
                if "from" not in entry or "to" not in entry:
                    errs.add(key, "needs both 'from' and 'to'", **where)
                    continue
                out.append((key, where, entry, entry))
            else:
                errs.add(key, f"must be a string \"a.x -> b.y\" or a table {{from, to}}, got {entry!r}",
                         section="connections")
    elif data is not None:
        errs.add("connections", "must be a table {\"a.x\" = \"b.y\"} or an array", key="connections")
    return out


def _connections(errs: Problems, data: Any, components: set[str]) -> list[Connection]:
    result: list[Connection] = []
    for key, where, _entry, fields in _raw_connections(errs, data):
        ok = True
        coeffs = {}
        for name, default in (("factor", 1.0), ("offset", 0.0)):
            value = fields.get(name, default)
            if not _is_number(value) or not math.isfinite(value):
                errs.add(f"{key}.{name}", f"must be a finite number, got {value!r}", **where)
                ok = False
            coeffs[name] = float(value) if _is_number(value) else default
        src_text, tgt_text = fields["from"], fields["to"]
        if not isinstance(src_text, str) or not isinstance(tgt_text, str):
            errs.add(key, f"endpoints must be strings, got {src_text!r} -> {tgt_text!r}", **where)
            continue
        srcs, tgts = _endpoints(src_text), _endpoints(tgt_text)
        if srcs is None or tgts is None:
            errs.add(key, f"bad pattern in {src_text!r} -> {tgt_text!r} (connections take literal names or "
                          "\"range:comp.x_{a..b}\" with one {a..b}, a <= b)", **where)
            continue
        if len(srcs) != len(tgts):
            errs.add(key, f"{src_text!r} expands to {len(srcs)} variables but {tgt_text!r} to {len(tgts)}", **where)
            continue
        for s, t in zip(srcs, tgts):
            sref, serr = _parse_ref(s, components)
            tref, terr = _parse_ref(t, components)
            for err in (serr, terr):
                if err:
                    errs.add(key, err, **where)
            if sref is not None and tref is not None and ok:
                result.append(Connection(sref, tref, coeffs["factor"], coeffs["offset"]))
    return result


def ref_needles(ref: VariableRef) -> tuple[str, ...]:
    """Text that locates a (possibly range-expanded) variable in the TOML source."""
    text = str(ref)
    stem = re.sub(r"\d+$", "", text)
    return (f'"{text}"', f"{text} ", f"{stem}{{", text)


def _check_driven_once(errs: Problems, connections: list[Connection]) -> None:
    drivers: dict[VariableRef, VariableRef] = {}
    for c in connections:
        if c.target in drivers:
            errs.add(f"connections[{c.source} -> {c.target}]",
                     f"input {c.target} is driven twice (already by {drivers[c.target]})",
                     section="connections", needle=ref_needles(c.source))
        else:
            drivers[c.target] = c.source


def _outputs(errs: Problems, data: Any, components: set[str], exp: Experiment) -> OutputSpec:
    spec = OutputSpec()
    if data is None:
        return spec
    if not isinstance(data, dict):
        errs.add("outputs", "must be a table", key="outputs")
        return spec
    where = {"section": "outputs"}
    _unknown_keys(errs, data, _OUTPUT_KEYS, "outputs", where)
    names = data.get("variables", [])
    if not isinstance(names, list):
        errs.add("outputs.variables", "must be an array of \"component.variable\" names (patterns: "
                 "\"glob:comp.x*\", \"re:comp.x.*\")", **where, key="variables")
        names = []
    for i, name in enumerate(names):
        problem = _output_name(spec.variables, name, components)
        if problem:
            errs.add(f"outputs.variables[{i}]", problem, **where, needle=name if isinstance(name, str) else None)
    if "interval" in data:
        interval = _number(errs, data, "interval", "outputs.interval", dict(where, key="interval"))
        if interval is not None:
            if interval <= 0:
                errs.add("outputs.interval", f"must be > 0, got {interval!r}", **where, key="interval")
            elif exp.step > 0 and not _is_multiple(interval, exp.step):
                errs.add("outputs.interval", f"{interval!r} is not a multiple of experiment.step {exp.step!r}",
                         **where, key="interval")
            else:
                spec.interval = interval
    return spec


def _output_name(out: list, name: Any, components: set[str]) -> str | None:
    """Append the references or patterns of one ``outputs.variables`` entry to ``out``; else say why not."""
    if not isinstance(name, str) or "." not in name:
        return f"must be \"component.variable\", got {name!r}"
    kind, text = split_prefix(name)
    comp, _, var = partition_ref(text, components)
    if kind == "glob":
        matched = [c for c in sorted(components) if fnmatch.fnmatchcase(c, comp)]
        if not matched or not var:
            return f"{name!r}: no component matches {comp!r}"
        out.extend(VariablePattern("glob", c, var) for c in matched)
        return None
    if kind == "range":
        expanded = _expand(text)
        if expanded is None:
            return f"{name!r}: a range needs one {{a..b}} with a <= b"
    else:
        expanded = [text]
    if comp not in components or not var:
        hint = f" (patterns need a prefix: \"glob:{text}\")" if set(comp) & _GLOB_CHARS else ""
        return f"{name!r}: unknown component {comp!r} (components: {', '.join(sorted(components))}){hint}"
    if kind == "re":
        try:
            re.compile(var)
        except re.error as exc:
            return f"{name!r}: bad regular expression: {exc}"
        out.append(VariablePattern("re", comp, var))
        return None
    out.extend(VariableRef(comp, partition_ref(e, components)[2]) for e in expanded)
    return None


def _events(errs: Problems, data: Any, components: set[str], exp: Experiment) -> list[Event]:
    if data is None:
        return []
    if not isinstance(data, list):
        errs.add("events", "must be an array of tables ([[events]])", key="events")
        return []
    events: list[Event] = []
    for i, entry in enumerate(data):
        key = f"events[{i}]"
        where = {"section": "events", "index": i}
        if not isinstance(entry, dict):
            errs.add(key, "must be a table {time, target, set|bias}", **where)
            continue
        _unknown_keys(errs, entry, _EVENT_KEYS, key, where)
        time = _number(errs, entry, "time", f"{key}.time", dict(where, key="time"), required=True)
        if time is not None and not (exp.start <= time <= exp.stop):
            errs.add(f"{key}.time", f"{time!r} is outside the experiment [{exp.start!r}, {exp.stop!r}]",
                     **where, key="time")
            time = None
        ref, err = _parse_ref(entry.get("target"), components)
        if err:
            errs.add(f"{key}.target", err, **where, key="target")
        actions = [a for a in ("set", "bias") if a in entry]
        if len(actions) != 1:
            errs.add(key, "needs exactly one of 'set' or 'bias'", **where)
            continue
        action = actions[0]
        value = entry[action]
        if not _scalar_ok(value) or (action == "bias" and not _is_number(value)):
            kind = "a number" if action == "bias" else "a number, boolean or string"
            errs.add(f"{key}.{action}", f"must be {kind}, got {value!r}", **where, key=action)
            continue
        if time is not None and ref is not None:
            events.append(Event(time=time, target=ref, action=action, value=value))
    events.sort(key=lambda e: e.time)  # stable: same-time events keep file order
    return events


def _inputs(errs: Problems, data: Any) -> list[InputTable]:
    """``[[inputs]]`` tables (phase a: keys and types; the files are read in phase b)."""
    if data is None:
        return []
    if not isinstance(data, list):
        errs.add("inputs", "must be an array of tables ([[inputs]] with file = \"table.csv\")", key="inputs")
        return []
    tables = []
    for i, entry in enumerate(data):
        key, where = f"inputs[{i}]", {"section": "inputs", "index": i}
        if not isinstance(entry, dict):
            errs.add(key, "must be a table {file, interpolation, sample}", **where)
            continue
        _unknown_keys(errs, entry, _INPUT_KEYS, key, where)
        file = entry.get("file")
        if not isinstance(file, str) or not file.strip():
            errs.add(f"{key}.file", f"must be the path of a CSV file, got {file!r}", **where, key="file")
            continue
        choices = {"interpolation": (None, *INTERPOLATIONS), "sample": SAMPLES}
        fields = {"interpolation": entry.get("interpolation"), "sample": entry.get("sample", "start")}
        ok = True
        for name, value in fields.items():
            if value not in choices[name]:
                allowed = ", ".join(c for c in choices[name] if c)
                errs.add(f"{key}.{name}", f"must be one of {allowed}, got {value!r}", **where, key=name)
                ok = False
        if ok:
            tables.append(InputTable(file=file, interpolation=fields["interpolation"], sample=fields["sample"]))
    return tables


def scenario_from_dict(
    data: Mapping[str, Any],
    source: Path | None = None,
    text: str | None = None,
    display: str | Path | None = None,
) -> Scenario:
    """Build a :class:`Scenario` from parsed TOML data, checking it (phase a).

    Parameters
    ----------
    data : mapping
        The parsed TOML document.
    source : Path, optional
        The scenario file (relative FMU paths resolve against its folder).
    text : str, optional
        The raw TOML text, used only to find line numbers for messages.
    display : str or Path, optional
        How to name the file in messages (default ``source``).

    Raises
    ------
    ScenarioError
        Listing every problem found.
    """
    errs = Problems(text)
    _unknown_keys(errs, data, _TOP_KEYS, "", {"section": None})
    name = data.get("name", source.stem if source is not None else None)
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_.-]+", name or ""):
        errs.add("name", f"must be a non-empty string of letters, digits, '_', '-', '.', got {name!r}",
                 section=None, key="name")
        name = "scenario"
    if "description" in data and not isinstance(data["description"], str):
        errs.add("description", "must be a string", section=None, key="description")
    exp = _experiment(errs, data.get("experiment"))
    raw_components = data.get("components")
    components: list[ComponentSpec] = []
    if not isinstance(raw_components, list) or not raw_components:
        errs.add("components", "at least one [[components]] table is required", key="components")
    else:
        seen: set[str] = set()
        for i, entry in enumerate(raw_components):
            comp = _component(errs, entry, i, seen)
            if comp is not None:
                components.append(comp)
    names = {c.name for c in components}
    if any(p.key == "components" or p.key.endswith("].name") for p in errs.items):
        # a bad or duplicate component name would make every reference to it a follow-on error
        raise ScenarioError(errs.items, display if display is not None else source)
    connections = _connections(errs, data.get("connections"), names)
    _check_driven_once(errs, connections)
    outputs = _outputs(errs, data.get("outputs"), names, exp)
    events = _events(errs, data.get("events"), names, exp)
    inputs = _inputs(errs, data.get("inputs"))
    if errs.items:
        raise ScenarioError(errs.items, display if display is not None else source)
    return Scenario(name=name, components=components, connections=connections, experiment=exp,
                    outputs=outputs, events=events, source=source, inputs=inputs)


# --------------------------------------------------------------------------- FMU resolution


#: ``(fmu_string, scenario_dir) -> Path`` of an FMU file
FmuResolver = Callable[[str, "Path | None"], Path]

#: entry-point group of FMU name schemes: ``name = "module:function"``, ``function(rest) -> Path``
SCHEME_GROUP = "cosim.fmu_schemes"
_SCHEME = re.compile(r"([A-Za-z][A-Za-z0-9_+-]+):(?![/\\])(.*)\Z")


def fmu_scheme(fmu: str) -> tuple[str, str] | None:
    """``("builtin", "AeroLoad")`` for ``"builtin:AeroLoad"``; ``None`` for a path."""
    m = _SCHEME.match(fmu)
    return (m.group(1), m.group(2)) if m else None


@functools.lru_cache(maxsize=None)
def _scheme_resolvers() -> dict[str, Any]:
    from importlib.metadata import entry_points

    return {ep.name: ep for ep in entry_points(group=SCHEME_GROUP)}


def default_fmu_resolver(fmu: str, scenario_dir: Path | None) -> Path:
    """A path (relative ones against ``scenario_dir``, else the working directory), or
    ``scheme:name`` handed to the resolver an installed package registers under the
    entry-point group :data:`SCHEME_GROUP` (the elevator application registers ``builtin``).

    Raises
    ------
    ValueError
        For a scheme nobody registered.
    """
    scheme = fmu_scheme(fmu)
    if scheme is not None:
        entry = _scheme_resolvers().get(scheme[0])
        if entry is None:
            known = ", ".join(sorted(_scheme_resolvers())) or "none installed"
            raise ValueError(f"no FMU resolver for {scheme[0]!r}: (known schemes: {known})")
        return Path(entry.load()(scheme[1]))
    path = Path(fmu).expanduser()
    if not path.is_absolute() and scenario_dir is not None:
        path = Path(scenario_dir) / path
    return path


def resolve_fmu(scenario: Scenario, component: ComponentSpec, fmu_resolver: FmuResolver | None = None) -> Path:
    """Path of a component's FMU file through ``fmu_resolver`` (default :func:`default_fmu_resolver`)."""
    scenario_dir = Path(scenario.source).parent if scenario.source is not None else None
    return Path((fmu_resolver or default_fmu_resolver)(component.fmu, scenario_dir))


def read_description(path: Path) -> Any:
    """FMPy's ``ModelDescription`` of an FMU, through the master's one reader (:func:`cosim.description.describe`)."""
    from cosim.description import describe

    return describe(path).model_description


# --------------------------------------------------------------------------- overrides


def parse_value(text: str) -> Value:
    """Parse a ``--set`` value as a TOML value (``1e-3``, ``true``, ``"x"``); bare words become strings."""
    try:
        value = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text
    return value if _scalar_ok(value) else text


def apply_overrides(scenario: Scenario, overrides: Iterable[str]) -> Scenario:
    """Return a copy of ``scenario`` with ``comp.var=value`` settings applied and re-checked.

    Parameters
    ----------
    scenario : Scenario
    overrides : iterable of str
        ``"component.variable=value"`` (a parameter or input start value) or
        ``"experiment.field=value"`` (e.g. ``experiment.stop=2.0``). Values are
        TOML literals; a bare word is a string.

    Raises
    ------
    ScenarioError
        For a malformed override, an unknown component or experiment field, or
        any problem of the modified scenario (phase a).
    """
    data = scenario_to_dict(scenario)
    problems: list[Problem] = []
    comps = {c["name"]: c for c in data["components"]}
    for item in overrides:
        key = f"--set {item}"
        target, eq, raw = item.partition("=")
        comp, dot, var = partition_ref(target.strip(), comps)
        if not eq or not dot or not var:
            problems.append(Problem(key, "expected component.variable=value"))
            continue
        value = parse_value(raw.strip())
        if comp == "experiment" and comp not in comps:
            if var == "tolerance":
                log.warning("--set experiment.tolerance is deprecated: use experiment.fixed_point_tolerance")
                var = "fixed_point_tolerance"
            if var not in _EXPERIMENT_KEYS:
                problems.append(Problem(key, f"unknown experiment field {var!r}"))
                continue
            data["experiment"][var] = value
        elif comp in comps:
            comps[comp].setdefault("parameters", {})[var] = value
        else:
            problems.append(Problem(key, f"unknown component {comp!r} (components: {', '.join(comps)})"))
    if problems:
        raise ScenarioError(problems, scenario.source)
    return scenario_from_dict(data, source=scenario.source)


# --------------------------------------------------------------------------- writing back


def scenario_to_dict(scenario: Scenario, absolute_paths: bool = False) -> dict[str, Any]:
    """The scenario as TOML-ready data (connections expanded, one table each).

    Parameters
    ----------
    absolute_paths : bool
        Write FMU paths absolute (for a scenario copy stored elsewhere).
    """
    exp = scenario.experiment
    components = []
    for comp in scenario.components:
        fmu = comp.fmu
        if absolute_paths and fmu_scheme(fmu) is None:
            fmu = str(resolve_fmu(scenario, comp).resolve())
        entry: dict[str, Any] = {"name": comp.name, "fmu": fmu, "step_multiple": comp.step_multiple}
        if comp.tolerance is not None:
            entry["tolerance"] = comp.tolerance
        if comp.process != "same":
            entry["process"] = comp.process
        for key in ("interface", *ME_KEYS):
            if getattr(comp, key) is not None:
                entry[key] = getattr(comp, key)
        if comp.parameters:
            entry["parameters"] = dict(comp.parameters)
        components.append(entry)
    data: dict[str, Any] = {
        "name": scenario.name,
        "experiment": {
            "start": exp.start, "stop": exp.stop, "step": exp.step, "algorithm": exp.algorithm,
            "extrapolation": exp.extrapolation, "fixed_point": exp.fixed_point,
            "max_iterations": exp.max_iterations, "fixed_point_tolerance": exp.fixed_point_tolerance,
        },
        "components": components,
        "connections": [
            {"from": str(c.source), "to": str(c.target), "factor": c.factor, "offset": c.offset}
            for c in scenario.connections
        ],
        "outputs": {"variables": [str(v) for v in scenario.outputs.variables]},
    }
    if scenario.events:
        data["events"] = [{"time": e.time, "target": str(e.target), e.action: e.value} for e in scenario.events]
    if scenario.outputs.interval is not None:
        data["outputs"]["interval"] = scenario.outputs.interval
    if scenario.inputs:
        data["inputs"] = [_input_entry(scenario, table, absolute_paths) for table in scenario.inputs]
    return data


def _input_entry(scenario: Scenario, table: InputTable, absolute_paths: bool) -> dict[str, Any]:
    entry: dict[str, Any] = {"file": str(table_path(scenario, table).resolve()) if absolute_paths else table.file,
                             "sample": table.sample}
    if table.interpolation is not None:
        entry["interpolation"] = table.interpolation
    return entry


def resolved_scenario_toml(scenario: Scenario) -> str:
    """The scenario fully expanded (connections, outputs, unit factors, absolute FMU paths) as TOML.

    Loading the text back with :func:`load_scenario` gives an equal scenario
    (up to ``source``).
    """
    header = f"# Resolved scenario {scenario.name!r}"
    if scenario.source is not None:
        header += f" from {scenario.source}"
    return header + "\n" + tomli_w.dumps(scenario_to_dict(scenario, absolute_paths=True))


