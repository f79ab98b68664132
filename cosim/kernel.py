"""The compiled step kernel: the master's fixed-step loop for a block of steps, in C.

:mod:`cosim.algorithm` steps each component through Python closures over
ctypes: a few microseconds of interpreter and ctypes work per FMI call, more
than a simple FMU's whole step. For the common case (single-rate
Gauss–Seidel or Jacobi without iterated loops, FMU slaves), :class:`StepKernel`
runs the same calls in the same order from C (``_stepkernel.c``): one ctypes
call per block of steps, which sets the inputs (with the connections'
factor and offset; Real, then Integer and Boolean ones through ``fmi2SetInteger`` /
``fmi2SetBoolean``), steps, gets the outputs into the algorithm's value space
and copies the recorded columns into a row buffer (reading, on recording
steps, recorded variables that the algorithm does not fetch: parameters,
Integer and Boolean outputs).

The C source is compiled on first use with the system C compiler (``$CC``,
``cc`` or ``gcc``) into a per-user cache (``$ELEVCOSIM_KERNEL_CACHE``, else
``$XDG_CACHE_HOME/elevator-cosim/kernel`` or ``~/.cache/elevator-cosim/kernel``),
named by the hash of source, compiler and flags, so a changed source is
rebuilt and concurrent processes (Dask workers) never see a half-written
library. Without a compiler, or when compiling fails, :func:`library` returns
``None`` (logged once) and the master keeps its Python loop. ``ELEVCOSIM_KERNEL=0``
turns the kernel off (as does ``Execution(..., kernel=False)``).

Before every FMI call the kernel stores the component index and the operation
(and once per step the step index) into the plan's ``box``: the active
:mod:`cosim.blackbox` box of a supervised process, else a dummy, so a
supervisor can name the call in progress when an FMU crashes the process.

With a ``journal`` (:class:`cosim.observers.BlockJournal`, offered by the run's CSV stream)
the block's rows go into a file-backed mapping and the kernel stores the row count after
every row (one store per row; not resolvable from the noise of the loaded machine, see the
README's costs), so the rows of a block that crashes are
on disk up to the step that crashed (:func:`cosim.observers.recover_block`).

FMI 3.0 slaves (:mod:`cosim.slave3`) run in the same loop through adapters at the end of
``_stepkernel.c`` that have the FMI 2.0 signatures and make one FMI 3.0 call each
(``fmi3DoStep``, ``fmi3Get/SetFloat64``, ``Int32``, ``Boolean``); the slave's
``CFunctions.problem`` refuses other FMI 3.0 types and array elements, and the master
then steps in Python (``kernel_reason`` names the variable).

Results are bit-identical to the Python loop: same FMI calls, same order, the
same float64 operations (the build disables fused multiply-add contraction).

GIL
    The kernel is called through :class:`ctypes.CDLL`, which releases the GIL
    for the block; each call into a Python FMU (our wrapper) takes it with
    ``PyGILState_Ensure`` and gives it back, so other Python threads (a progress
    bar, a Dask worker's heartbeat) run between FMI calls even with C FMUs that
    never enter Python. When every FMU is a Python FMU, the block is called
    through :class:`ctypes.PyDLL` instead (GIL held: ``PyGILState_Ensure`` is
    then a counter increment); the interpreter still hands the GIL to other
    threads every switch interval while the FMUs' Python code runs. Measured
    with three trivial Python FMUs (8 FMI calls per step): 11.4 us/step held,
    12.6 us/step released; another thread ticking every millisecond still
    ticks during the run (tests/test_kernel.py).
"""

from __future__ import annotations

import ctypes
import hashlib
import logging
import os
import subprocess
import sys
import tempfile
import threading
from dataclasses import dataclass, field
from pathlib import Path
from shutil import which as _which
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from . import blackbox as _blackbox

log = logging.getLogger(__name__)

SOURCE = Path(__file__).resolve().with_name("_stepkernel.c")
ENV_SWITCH = "ELEVCOSIM_KERNEL"
ENV_CACHE = "ELEVCOSIM_KERNEL_CACHE"
CFLAGS = ("-std=c99", "-D_POSIX_C_SOURCE=199309L", "-O2", "-fPIC", "-shared", "-ffp-contract=off",
          "-fno-fast-math", "-Wall", "-Wextra")

#: longest block of steps per kernel call: Ctrl-C, progress and other threads wait at most this long
BLOCK_STEPS = 256

SET, STEP, GET, RECORD, READ = range(5)
FUNCTIONS = ("setReal", "doStep", "getReal")
READ_TYPES = ("Real", "Integer", "Boolean")
_DONE, _FMI_STATUS, _STOPPED = range(3)


class KernelUnavailable(RuntimeError):
    """The kernel cannot run this execution (the message says why); the Python loop runs it."""


def enabled_by_environment() -> bool:
    """False when ``ELEVCOSIM_KERNEL`` is ``0``, ``false``, ``no`` or ``off``."""
    return os.environ.get(ENV_SWITCH, "1").strip().lower() not in ("0", "false", "no", "off")


# ----------------------------------------------------------------------------- the library


class _Component(ctypes.Structure):
    _fields_ = [
        ("component", ctypes.c_void_p),
        ("do_step", ctypes.c_void_p),
        ("get_real", ctypes.c_void_p),
        ("set_real", ctypes.c_void_p),
        ("in_refs", ctypes.c_void_p),
        ("src_idx", ctypes.c_void_p),
        ("factor", ctypes.c_void_p),
        ("offset", ctypes.c_void_p),
        ("in_values", ctypes.c_void_p),
        ("out_refs", ctypes.c_void_p),
        ("out_values", ctypes.c_void_p),
        ("n_in", ctypes.c_int64),
        ("n_out", ctypes.c_int64),
        ("affine", ctypes.c_int64),
        ("seconds", ctypes.c_double * 3),
        ("calls", ctypes.c_int64 * 3),
        ("set_integer", ctypes.c_void_p),
        ("set_boolean", ctypes.c_void_p),
        ("get_integer", ctypes.c_void_p),
        ("get_boolean", ctypes.c_void_p),
        ("n_in_int", ctypes.c_int64),
        ("n_in_bool", ctypes.c_int64),
        ("n_out_int", ctypes.c_int64),
        ("n_out_bool", ctypes.c_int64),
        ("scratch", ctypes.c_void_p),
        ("failed", ctypes.c_int64),
    ]


class _Read(ctypes.Structure):
    _fields_ = [
        ("component", ctypes.c_void_p),
        ("get", ctypes.c_void_p),
        ("type", ctypes.c_int64),
        ("refs", ctypes.c_void_p),
        ("n", ctypes.c_int64),
        ("scratch", ctypes.c_void_p),
        ("values", ctypes.c_void_p),
    ]


class _Op(ctypes.Structure):
    _fields_ = [("kind", ctypes.c_int32), ("comp", ctypes.c_int32)]


class _Plan(ctypes.Structure):
    _fields_ = [
        ("comps", ctypes.c_void_p),
        ("ops", ctypes.c_void_p),
        ("n_ops", ctypes.c_int64),
        ("start", ctypes.c_double),
        ("h", ctypes.c_double),
        ("space", ctypes.c_void_p),
        ("rec_idx", ctypes.c_void_p),
        ("n_rec", ctypes.c_int64),
        ("reads", ctypes.c_void_p),
        ("extra", ctypes.c_void_p),
        ("decimation", ctypes.c_int64),
        ("rows", ctypes.c_void_p),
        ("max_rows", ctypes.c_int64),
        ("stop", ctypes.c_void_p),
        ("timing", ctypes.c_int64),
        ("box", ctypes.c_void_p),
        ("row_count", ctypes.c_void_p),
    ]


class _Result(ctypes.Structure):
    _fields_ = [("step", ctypes.c_int64), ("op", ctypes.c_int64), ("status", ctypes.c_int64),
                ("rows", ctypes.c_int64)]


@dataclass(frozen=True)
class Library:
    """The loaded kernel: ``run`` releases the GIL, ``run_held`` keeps it (see the module's *GIL*)."""

    path: Path
    run: Any
    run_held: Any


_LOCK = threading.Lock()
_LIBRARY: list[Library | None] = []  # empty: not tried yet


def library() -> Library | None:
    """The compiled kernel, built on first use; ``None`` if it cannot be built (logged once)."""
    with _LOCK:
        if not _LIBRARY:
            try:
                _LIBRARY.append(_load(build()))
            except (KernelUnavailable, OSError) as exc:  # OSError: e.g. a cache folder gone read-only
                log.info("compiled step kernel unavailable, the master steps in Python: %s", exc)
                _LIBRARY.append(None)
        return _LIBRARY[0]


def reset_library() -> None:
    """Forget the loaded (or failed) kernel, so the next :func:`library` tries again (tests)."""
    with _LOCK:
        _LIBRARY.clear()


def c_compiler() -> str:
    """``$CC``, else ``cc``, else ``gcc``, else the compiler Python was built with, if installed.

    Raises
    ------
    KernelUnavailable
        If none is installed.
    """
    import sysconfig

    candidates = [os.environ.get("CC"), "cc", "gcc", (sysconfig.get_config_var("CC") or "").split(" ")[0]]
    for name in filter(None, candidates):
        found = _which(name)
        if found:
            return found
    raise KernelUnavailable("no C compiler (set CC, or install one: Debian/Ubuntu `apt-get install gcc`)")


def cache_dir() -> Path:
    """Where compiled kernels are kept (see the module docstring)."""
    override = os.environ.get(ENV_CACHE)
    if override:
        return Path(override)
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "elevator-cosim" / "kernel"


def _fallback_dir() -> Path:
    """A per-user folder under the temporary directory, when the cache is not writable."""
    return Path(tempfile.gettempdir()) / f"elevator-cosim-{os.getuid()}" / "kernel"


def build() -> Path:
    """The kernel's shared library for the current source, compiled if not cached.

    Raises
    ------
    KernelUnavailable
        No compiler, not Linux/macOS, or the compilation failed.
    """
    if not sys.platform.startswith(("linux", "darwin")):
        raise KernelUnavailable(f"not built on {sys.platform}")
    compiler = c_compiler()
    try:
        source = SOURCE.read_bytes()
    except OSError as exc:
        raise KernelUnavailable(f"kernel source missing: {exc}") from exc
    key = hashlib.sha256(b"\0".join([source, compiler.encode(), " ".join(CFLAGS).encode(),
                                     sys.platform.encode()])).hexdigest()[:16]
    name = f"stepkernel-{key}.so"
    try:
        folders = [cache_dir()]
    except (KeyError, RuntimeError):  # no home directory (some containers)
        folders = []
    for folder in (*folders, _fallback_dir()):
        target = folder / name
        if target.is_file():
            return target
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError:
            continue
        if os.access(folder, os.W_OK):
            return _compile(compiler, target)
    raise KernelUnavailable(f"no writable cache folder for the compiled kernel ({', '.join(map(str, folders))})")


def _compile(compiler: str, target: Path) -> Path:
    tmp = target.with_name(f".{target.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    command = [compiler, *CFLAGS, str(SOURCE), "-o", str(tmp)]
    try:
        result = subprocess.run(command, capture_output=True, text=True, timeout=120)
    except (OSError, subprocess.SubprocessError) as exc:
        raise KernelUnavailable(f"cannot run {compiler}: {exc}") from exc
    if result.returncode != 0:
        tmp.unlink(missing_ok=True)
        raise KernelUnavailable(f"compiling {SOURCE.name} failed: {result.stderr.strip()[-2000:]}")
    if result.stderr.strip():
        log.debug("compiler messages for %s:\n%s", SOURCE.name, result.stderr.strip())
    os.replace(tmp, target)  # atomic: a concurrent process sees the old file or the new one
    log.debug("compiled the step kernel into %s", target)
    return target


def _load(path: Path) -> Library:
    try:
        free, held = ctypes.CDLL(str(path)), ctypes.PyDLL(str(path))
    except OSError as exc:
        raise KernelUnavailable(f"cannot load {path}: {exc}") from exc
    sizeof = free.sk_sizeof
    sizeof.restype, sizeof.argtypes = ctypes.c_int64, [ctypes.c_int]
    for which, struct in enumerate((_Component, _Op, _Plan, _Result, _Read)):
        if sizeof(which) != ctypes.sizeof(struct):
            raise KernelUnavailable(f"{path.name}: struct {struct.__name__} does not match the C source")
    functions = []
    for dll in (free, held):
        run = dll.sk_run
        run.restype = ctypes.c_int
        run.argtypes = [ctypes.c_void_p, ctypes.c_int64, ctypes.c_int64, ctypes.c_int64, ctypes.c_void_p]
        functions.append(run)
    return Library(path, *functions)


# ----------------------------------------------------------------------------- a kernel run


@dataclass
class KernelUnit:
    """One component as the kernel sees it (built by :meth:`cosim.algorithm.FixedStepAlgorithm.step_kernel`).

    Attributes
    ----------
    name : str
        Component name.
    functions : cosim.slave.CFunctions
        The slave's component pointer and FMI function addresses.
    input_refs, output_refs : sequence of int
        Value references of the connected inputs and the fetched outputs.
    src_idx : ndarray (n_in,) int
        Source of each input in the value space.
    factor, offset : ndarray (n_in,) float64
        The connections' coefficients; edited in place by events.
    in_values, out_values : ndarray float64
        Views of the value space (inputs, outputs) the FMI calls read and write.
    affine : callable
        ``affine() -> bool``: whether the factor/offset apply now.
    input_kinds, output_kinds : mapping of str to int
        How many inputs / outputs are ``"Real"``, ``"Integer"``, ``"Boolean"`` (in that
        order in the refs and buffers); empty: all Real.
    """

    name: str
    functions: Any
    input_refs: Sequence[int]
    output_refs: Sequence[int]
    src_idx: np.ndarray
    factor: np.ndarray
    offset: np.ndarray
    in_values: np.ndarray
    out_values: np.ndarray
    affine: Callable[[], bool]
    input_kinds: Mapping[str, int] = field(default_factory=dict)
    output_kinds: Mapping[str, int] = field(default_factory=dict)


@dataclass(frozen=True)
class KernelRead:
    """Recorded variables of one component that are not in the value space, read on recording steps.

    Attributes
    ----------
    name : str
        Component name.
    type : {"Real", "Integer", "Boolean"}
        Which FMI getter; Integer and Boolean values are recorded as float64.
    refs : sequence of int
        Value references, in one call.
    functions : cosim.slave.CFunctions
    """

    name: str
    type: str
    refs: Sequence[int]
    functions: Any

    def address(self) -> int:
        """The getter's address (0: unknown)."""
        f = self.functions
        return {"Real": f.get_real, "Integer": f.get_integer, "Boolean": f.get_boolean}[self.type]


def _getter_name(read: KernelRead) -> str:
    """The FMI getter a read calls, for the black box: ``fmi2GetInteger``, ``fmi3GetInt32`` ..."""
    if getattr(read.functions.slave, "FMI_PREFIX", "fmi2") == "fmi3":
        return "fmi3Get" + {"Real": "Float64", "Integer": "Int32"}.get(read.type, read.type)
    return "fmi2Get" + read.type


def _refs_problem(functions: Any, refs: Sequence[int]) -> None:
    """Raise :class:`KernelUnavailable` if the slave says the kernel cannot move ``refs``.

    ``functions.problem(refs) -> str | None`` (optional; FMI 3.0 slaves, :mod:`cosim.slave3`):
    e.g. an array element or a type other than Float64, Int32, Boolean.
    """
    problem = getattr(functions, "problem", None)
    reason = problem(refs) if problem is not None else None
    if reason:
        raise KernelUnavailable(reason)


Emit = Callable[[np.ndarray, np.ndarray], None]
"""``emit(step_indices (m,) int64, values (m, n_columns) float64)``: rows recorded by a block."""


class StepKernel:
    """A compiled loop over ``units`` for one run; see :meth:`run`.

    Parameters
    ----------
    lib : Library
    units : sequence of KernelUnit
    program : sequence of (kind, unit index)
        One base step's operations (``SET``, ``STEP``, ``GET``); ``RECORD`` is appended.
    space : ndarray float64
        The algorithm's value space (``units`` hold views into it).
    start, step : float
        The base grid, ``t_n = start + n * step`` [s].
    record_index : ndarray (n_columns,) int
        Recorded columns' positions in ``space`` (``i >= 0``), or ``-1 - j`` for the
        ``j``-th value of ``reads`` (their values concatenated in order).
    decimation : int
        A row for every step ``n`` with ``(n + 1) % decimation == 0``.
    stop_flag : ctypes.c_int32, optional
        Nonzero makes the kernel return at the end of the step in progress.
    timing : bool
        Accumulate seconds per component and FMI function (see :meth:`timings`).
    reads : sequence of KernelRead
        Getter calls made on recording steps only, in this order, after the step.
    block : int
        Most steps per :meth:`run` (the row buffer's length).
    hold_gil : bool, optional
        Call the block with the GIL held (:class:`ctypes.PyDLL`) or released
        (:class:`ctypes.CDLL`); default: held iff every FMU runs Python (module docstring).
    journal : cosim.observers.BlockJournal, optional
        The row buffer in a file-backed mapping of shape ``(block, n_columns)``: the kernel
        stores the row count after every row, so the rows of a block in progress survive a crash.
    """

    def __init__(self, lib: Library, units: Sequence[KernelUnit], program: Sequence[tuple[int, int]],
                 space: np.ndarray, start: float, step: float, record_index: np.ndarray, decimation: int,
                 *, stop_flag: ctypes.c_int32 | None = None, timing: bool = False,
                 reads: Sequence[KernelRead] = (), block: int = BLOCK_STEPS,
                 hold_gil: bool | None = None, journal: Any = None) -> None:
        if space.dtype != np.float64 or not space.flags.c_contiguous:
            raise ValueError("the value space must be contiguous float64")
        self.units = list(units)
        self.start, self.step = float(start), float(step)
        self.decimation = int(decimation)
        self.block = int(block)
        self._keep: list[Any] = [space]  # everything the C side points to
        self._comps = (_Component * max(1, len(self.units)))()
        for k, unit in enumerate(self.units):
            self._fill(self._comps[k], unit)
        self.reads = list(reads)
        self._reads, extra = self._fill_reads(self.reads)
        ops = [*program, *((READ, j) for j in range(len(self.reads))), (RECORD, 0)]
        self._program = ops
        self._ops = (_Op * len(ops))(*(_Op(kind, comp) for kind, comp in ops))
        rec = self._hold(np.ascontiguousarray(record_index, dtype=np.int64))
        n_extra = sum(len(r.refs) for r in self.reads)
        if len(rec) and (rec.max() >= len(space) or -1 - rec.min() >= n_extra):
            raise ValueError("record_index points outside the value space or the reads")
        self.journal = journal if journal is not None and journal.rows.shape == (self.block, len(rec)) else None
        self.rows = self.journal.rows if self.journal is not None else np.zeros((self.block, len(rec)))
        self._stop = stop_flag if stop_flag is not None else ctypes.c_int32(0)
        self._plan = _Plan(
            comps=ctypes.addressof(self._comps), ops=ctypes.addressof(self._ops), n_ops=len(ops),
            start=self.start, h=self.step, space=space.ctypes.data, rec_idx=rec.ctypes.data, n_rec=len(rec),
            reads=ctypes.addressof(self._reads), extra=extra.ctypes.data,
            decimation=self.decimation, rows=self.rows.ctypes.data, max_rows=self.block,
            stop=ctypes.addressof(self._stop), timing=1 if timing else 0,
            box=_blackbox.kernel_address(),
            row_count=self.journal.count_address if self.journal is not None else 0,
        )
        box = _blackbox.active()
        if box is not None:  # a supervisor decodes the kernel's READ operations through this table
            box.kernel_reads([r.name for r in self.reads], [_getter_name(r) for r in self.reads])
        self._result = _Result()
        if hold_gil is None:
            hold_gil = all(getattr(u.functions, "python", False) for u in self.units)
        self.holds_gil = bool(hold_gil)
        self._run = lib.run_held if self.holds_gil else lib.run
        self._plan_ref, self._result_ref = ctypes.byref(self._plan), ctypes.byref(self._result)

    def _fill_reads(self, reads: Sequence[KernelRead]) -> tuple[ctypes.Array, np.ndarray]:
        extra = self._hold(np.zeros(max(1, sum(len(r.refs) for r in reads))))
        structs = (_Read * max(1, len(reads)))()
        pos = 0
        for rd, read in zip(structs, reads):
            if read.type not in READ_TYPES or not read.address():
                raise KernelUnavailable(f"{read.name}: no FMI getter for recorded {read.type} variables")
            _refs_problem(read.functions, read.refs)
            n = len(read.refs)
            scratch = self._hold(np.zeros(max(1, n), dtype=np.int32))
            rd.component, rd.get, rd.type = read.functions.component, read.address(), READ_TYPES.index(read.type)
            rd.refs, rd.n, rd.scratch = self._refs(read.refs), n, scratch.ctypes.data
            rd.values = extra.ctypes.data + 8 * pos
            pos += n
        return structs, extra

    def _hold(self, array: np.ndarray) -> np.ndarray:
        self._keep.append(array)
        return array

    def _refs(self, refs: Sequence[int]) -> int:
        arr = (ctypes.c_uint * max(1, len(refs)))(*refs)
        self._keep.append(arr)
        return ctypes.addressof(arr)

    def _fill(self, c: _Component, unit: KernelUnit) -> None:
        f = unit.functions
        for array in (unit.factor, unit.offset, unit.in_values, unit.out_values):
            if array.dtype != np.float64 or not array.flags.c_contiguous:
                raise ValueError(f"{unit.name}: kernel buffers must be contiguous float64")
        _refs_problem(f, [*unit.input_refs, *unit.output_refs])
        src = self._hold(np.ascontiguousarray(unit.src_idx, dtype=np.int64))
        c.component, c.do_step, c.get_real, c.set_real = f.component, f.do_step, f.get_real, f.set_real
        c.in_refs, c.out_refs = self._refs(unit.input_refs), self._refs(unit.output_refs)
        c.src_idx, c.factor, c.offset = src.ctypes.data, unit.factor.ctypes.data, unit.offset.ctypes.data
        c.in_values, c.out_values = unit.in_values.ctypes.data, unit.out_values.ctypes.data
        c.n_in, c.n_out = len(unit.input_refs), len(unit.output_refs)
        c.affine = 1 if unit.affine() else 0
        self._keep.extend([unit.factor, unit.offset, unit.in_values, unit.out_values])
        self._fill_typed(c, unit)

    def _fill_typed(self, c: _Component, unit: KernelUnit) -> None:
        """The Integer / Boolean ports' counts, FMI functions and scratch ints."""
        f = unit.functions
        counts = {"n_in_int": unit.input_kinds.get("Integer", 0), "n_in_bool": unit.input_kinds.get("Boolean", 0),
                  "n_out_int": unit.output_kinds.get("Integer", 0), "n_out_bool": unit.output_kinds.get("Boolean", 0)}
        needs = {"set_integer": counts["n_in_int"], "set_boolean": counts["n_in_bool"],
                 "get_integer": counts["n_out_int"], "get_boolean": counts["n_out_bool"]}
        for name, n in needs.items():
            address = getattr(f, name, 0)
            if n and not address:
                raise KernelUnavailable(f"{unit.name}: no address of fmi2{name.title().replace('_', '')}")
            setattr(c, name, address or 0)
        for name, n in counts.items():
            setattr(c, name, n)
        scratch = self._hold(np.zeros(max(1, len(unit.input_refs), len(unit.output_refs)), dtype=np.int32))
        c.scratch = scratch.ctypes.data

    # -- running ---------------------------------------------------------------------------

    def run(self, n0: int, n1: int, emit: Emit) -> int:
        """Steps ``n0`` .. ``n1 - 1`` (at most :attr:`block` of them); returns the next step.

        Recorded rows go to ``emit`` before anything is raised. The returned step
        is ``n1`` unless the stop flag was set (then the step after the one in
        progress) or the block was longer than :attr:`block`.

        Raises
        ------
        CosimError
            An FMI call returned worse than ``fmi2Warning`` (raised by the
            slave's own status check, as on the Python path; a warning is
            logged there and the run goes on).
        """
        for c, unit in zip(self._comps, self.units):
            c.affine = 1 if unit.affine() else 0  # events may have changed the coefficients
        n, op = n0, 0
        journal = self.journal
        while True:
            if journal is not None:
                journal.begin(n)
            code = self._run(self._plan_ref, n, op, n1, self._result_ref)
            r = self._result
            self._emit(n, r.step, r.rows, emit)
            if code != _FMI_STATUS:
                self._advance_time(r.step)
                return r.step
            n, op = r.step, r.op
            self._check(n, op, r.status)  # raises unless a warning
            op += 1
            if any(getattr(u.functions.slave, "stop_requested", False) for u in self.units):
                n1 = n + 1  # an FMI 3.0 terminateSimulation: finish this step, then return

    def _emit(self, n0: int, end: int, count: int, emit: Emit) -> None:
        """Hand the rows of steps ``m`` in ``(n0, end]`` with ``m % decimation == 0`` to ``emit``."""
        dec = self.decimation
        first = (n0 // dec + 1) * dec
        steps = np.arange(first, end + 1, dec, dtype=np.int64)
        if len(steps) != count:  # pragma: no cover - a kernel bug, never user input
            raise RuntimeError(f"step kernel wrote {count} rows for steps {n0}..{end}, expected {len(steps)}")
        if count:
            rows = self.rows[:count].view()
            rows.flags.writeable = False  # observers copy what they keep: the buffer is reused
            emit(steps, rows)

    def _advance_time(self, n: int) -> None:
        """Each slave's ``time`` as the Python stepper leaves it after step ``n - 1``."""
        if n > 0:
            self._set_times(n - 1, set(range(len(self.units))))

    def _check(self, n: int, op: int, status: int) -> None:
        """Let the failing call's slave judge ``status`` with the Python path's message and time."""
        kind, comp = self._program[op]
        if kind == READ:
            read = self.reads[comp]
            self._set_times(n, {c for k, c in self._program if k == STEP})
            read.functions.slave.check("get" + read.type, int(status))
            return
        self._set_times(n, {c for k, c in self._program[:op] if k == STEP})
        slave = self.units[comp].functions.slave
        function = FUNCTIONS[kind]
        if kind != STEP:  # which of the typed calls returned the status
            function = function[:3] + READ_TYPES[self._comps[comp].failed]
        slave.check(function, int(status), self.start + n * self.step if kind == STEP else None)

    def _set_times(self, n: int, stepped: set[int]) -> None:
        """Slaves' ``time`` during step ``n``: its end for the ``stepped`` units, else its start."""
        t = self.start + n * self.step
        for k, unit in enumerate(self.units):
            if k in stepped:
                unit.functions.slave.time = t + self.step
            elif n > 0:
                unit.functions.slave.time = self.start + (n - 1) * self.step + self.step

    def timings(self) -> dict[str, dict[str, float]]:
        """Seconds spent in each component's FMI calls (zeros unless built with ``timing=True``).

        Returns
        -------
        dict
            ``{component: {"setReal": s, "doStep": s, "getReal": s, "steps": n}}``; ``setReal``
            includes gathering the inputs from the value space; with Integer or Boolean
            ports ``setReal`` / ``getReal`` include their setters / getters too. Measured around each call
            from C with ``clock_gettime(CLOCK_MONOTONIC)``.
        """
        out = {}
        for c, unit in zip(self._comps, self.units):
            entry = {name: float(c.seconds[k]) for k, name in enumerate(FUNCTIONS)}
            entry["steps"] = int(c.calls[STEP])
            out[unit.name] = entry
        return out


__all__ = ["BLOCK_STEPS", "KernelRead", "KernelUnavailable", "KernelUnit", "Library", "StepKernel", "build",
           "c_compiler", "cache_dir", "enabled_by_environment", "library", "reset_library"]
