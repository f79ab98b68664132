"""Observers: read-only consumers of the values the algorithm already fetched.

The execution calls, in this order, ``start(columns, n_points)`` once,
``record(step_index, time, values)`` at every recorded grid point (``values``
is a read-only float64 array of shape ``(len(columns),)`` that is reused for
the next point: copy what you keep), and ``finish()`` once, also after a
failure or Ctrl-C, so what was recorded up to then is kept.

An observer may also implement ``record_block(step_indices, times, values)``
(shapes ``(m,)``, ``(m,)``, ``(m, len(columns))``, read-only, reused): the
compiled step kernel hands over a block of points at once, and calls
``record`` row by row for an observer without it (:func:`record_rows`).
Either way an observer sees the same points with the same values.

An observer may have ``flush()``: the Python loop calls it about 200 times per
run (the compiled kernel's blocks end as often), so a file it writes holds the
rows up to then if the process dies. An observer with ``block_journal(n_rows,
n_columns)`` may hand the compiled kernel a :class:`BlockJournal`, a file-backed
row buffer: the rows of the block in progress then survive a crash too
(:func:`recover_block` appends them to the CSV stream); :class:`CSVObserver` journals the
rows it has not written yet the same way (the Python loop's), so a crash loses none of them.

:func:`salvage` (a supervised process about to end at once: its parent died, or
a second Ctrl-C) writes every open :class:`CSVObserver`'s pending rows and its
block journal, whole lines only, from any thread.

Observers never call the FMUs, so adding or removing one cannot change a run.
"""

from __future__ import annotations

import csv
import ctypes
import io
import logging
import mmap
import os
import threading
import time
import weakref
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, Sequence, runtime_checkable

import numpy as np

if TYPE_CHECKING:  # pandas is imported where a DataFrame is made (a supervised child never makes one)
    import pandas as pd

log = logging.getLogger(__name__)


@runtime_checkable
class Observer(Protocol):
    """What the execution calls; ``start`` and ``finish`` may be no-ops."""

    def start(self, columns: Sequence[str], n_points: int) -> None: ...

    def record(self, step_index: int, time: float, values: np.ndarray) -> None: ...

    def finish(self) -> None: ...


def record_rows(observer: Observer, step_indices: np.ndarray, times: np.ndarray, values: np.ndarray) -> None:
    """Give ``observer`` a block of points: its ``record_block`` if it has one, else ``record`` per row.

    Parameters
    ----------
    step_indices : ndarray (m,) int
    times : ndarray (m,) [s]
    values : ndarray (m, n_columns)
    """
    block = getattr(observer, "record_block", None)
    if block is not None:
        block(step_indices, times, values)
        return
    record = observer.record
    for n, t, row in zip(step_indices.tolist(), times.tolist(), values):
        record(n, t, row)


class TimeSeriesObserver:
    """All recorded points in a preallocated ``(n_points, 1 + n_columns)`` float64 buffer.

    Column 0 is time [s]; the others are the recorded variables in order.
    :meth:`to_dataframe` returns only the rows recorded so far, so after a
    failure it holds the partial run.
    """

    def __init__(self) -> None:
        self.columns: list[str] = []
        self._buf = np.empty((0, 1))
        self._steps = np.empty(0, dtype=np.int64)
        self._n = 0

    def start(self, columns: Sequence[str], n_points: int) -> None:
        self.columns = list(columns)
        self._buf = np.empty((n_points, 1 + len(self.columns)))
        self._steps = np.empty(n_points, dtype=np.int64)
        self._n = 0

    def record(self, step_index: int, time: float, values: np.ndarray) -> None:
        row = self._buf[self._n]
        row[0] = time
        row[1:] = values
        self._steps[self._n] = step_index
        self._n += 1

    def record_block(self, step_indices: np.ndarray, times: np.ndarray, values: np.ndarray) -> None:
        n, m = self._n, len(step_indices)
        rows = self._buf[n:n + m]
        rows[:, 0] = times
        rows[:, 1:] = values
        self._steps[n:n + m] = step_indices
        self._n += m

    def finish(self) -> None:
        pass

    @property
    def n_recorded(self) -> int:
        """Number of points recorded so far."""
        return self._n

    @property
    def data(self) -> np.ndarray:
        """View of the recorded rows, shape ``(n_recorded, 1 + n_columns)``."""
        return self._buf[: self._n]

    @property
    def step_indices(self) -> np.ndarray:
        """Base-step index of every recorded row, shape ``(n_recorded,)``."""
        return self._steps[: self._n]

    def to_dataframe(self) -> "pd.DataFrame":
        """Columns ``time`` then ``component.variable``, one row per recorded point."""
        return self.rows().to_dataframe()

    def rows(self) -> "Rows":
        """The rows recorded so far (a copy) as :class:`Rows`, without pandas."""
        return Rows(self.data.copy(), ["time", *self.columns])


class Rows:
    """Recorded rows that become a ``pandas.DataFrame`` when unpickled.

    A supervised child (:mod:`elevator_cosim.supervise`) hands its results back as
    ``Rows``, so it never imports pandas (~0.4 s); its parent, which imports pandas
    while the child steps, unpickles them into the DataFrame that
    :meth:`TimeSeriesObserver.to_dataframe` makes.

    Parameters
    ----------
    data : ndarray (n_rows, len(columns))
    columns : list of str
        ``time`` first, then ``component.variable``.
    """

    def __init__(self, data: np.ndarray, columns: list[str]) -> None:
        self.data, self.columns = data, list(columns)

    def __len__(self) -> int:
        return len(self.data)

    def to_dataframe(self) -> "pd.DataFrame":
        """The rows as a DataFrame (the data not copied)."""
        return _dataframe(self.data, self.columns)

    def __reduce__(self) -> tuple[Any, tuple[np.ndarray, list[str]]]:
        return _dataframe, (self.data, self.columns)


def _dataframe(data: np.ndarray, columns: list[str]) -> "pd.DataFrame":
    import pandas as pd

    return pd.DataFrame(data, columns=columns)


class LastValueObserver:
    """Keeps only the latest recorded point (e.g. for a live display or a summary)."""

    def __init__(self) -> None:
        self.columns: list[str] = []
        self.values = np.empty(0)
        self.time: float | None = None
        self.step_index: int | None = None

    def start(self, columns: Sequence[str], n_points: int) -> None:
        self.columns = list(columns)
        self.values = np.full(len(self.columns), np.nan)

    def record(self, step_index: int, time: float, values: np.ndarray) -> None:
        self.values[:] = values
        self.time = time
        self.step_index = step_index

    def record_block(self, step_indices: np.ndarray, times: np.ndarray, values: np.ndarray) -> None:
        if len(step_indices):
            self.record(int(step_indices[-1]), float(times[-1]), values[-1])

    def finish(self) -> None:
        pass

    def as_dict(self) -> dict[str, float]:
        """``{"component.variable": value}`` of the latest point."""
        return dict(zip(self.columns, self.values.tolist()))


def drop_partial_line(path: str | os.PathLike) -> int:
    """Cut a CSV stream after its last complete line (a process killed in a write leaves a part).

    Returns the bytes removed (0 for a file that ends with a newline, or an empty one).
    """
    with open(path, "r+b") as f:
        size = f.seek(0, os.SEEK_END)
        if size == 0:
            return 0
        end = size
        while end > 0:  # back to the last newline, a page at a time
            start = max(0, end - 4096)
            f.seek(start)
            cut = f.read(end - start).rfind(b"\n")
            if cut >= 0:
                end = start + cut + 1
                break
            end = start
        f.truncate(end)
        return size - end


#: the streams a process has open, for :func:`salvage`
_OPEN: "weakref.WeakSet[CSVObserver]" = weakref.WeakSet()


class _JournalHeader(ctypes.Structure):
    """The head of a block journal file; ``count`` is stored by the kernel after every row."""

    _fields_ = [("n_columns", ctypes.c_int64), ("decimation", ctypes.c_int64), ("n0", ctypes.c_int64),
                ("count", ctypes.c_int64), ("start", ctypes.c_double), ("h", ctypes.c_double)]


def journal_path(csv_path: str | os.PathLike) -> Path:
    """The block journal beside a CSV stream: ``.results.csv.block`` for ``results.csv``."""
    path = Path(csv_path)
    return path.with_name(f".{path.name}.block")


class BlockJournal:
    """The compiled kernel's row buffer in a file mapped ``MAP_SHARED`` beside a CSV stream.

    The kernel writes a block's rows here (they are memory stores into the page
    cache, which outlives the process) and stores the number of rows written after
    each; :meth:`begin` records where the block starts. After a crash in the block,
    :func:`recover_block` turns the rows that are not in the CSV yet into lines.
    With ``decimation = 0`` each row carries its time in its first column instead (the
    Python loop's rows that :class:`CSVObserver` has not written yet).

    Parameters
    ----------
    path : path-like
        The journal file (see :func:`journal_path`).
    n_rows, n_columns : int
        The buffer's shape (the kernel's block length, the recorded columns).
    start, h : float
        The base grid, ``t_n = start + n h`` [s], as the recorder computes the times.
    decimation : int
        A row after every step ``m`` with ``m % decimation == 0``; 0: the rows' first column is their time.
    """

    def __init__(self, path: str | os.PathLike, n_rows: int, n_columns: int, start: float, h: float,
                 decimation: int) -> None:
        self.path = Path(path)
        size = ctypes.sizeof(_JournalHeader) + 8 * max(1, n_rows * n_columns)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_TRUNC, 0o644)
        try:
            os.ftruncate(fd, size)
            self._map = mmap.mmap(fd, size, mmap.MAP_SHARED)
        finally:
            os.close(fd)
        self.header = _JournalHeader.from_buffer(self._map)
        self.header.n_columns, self.header.decimation = n_columns, decimation
        self.header.start, self.header.h = start, h
        self.rows = np.ndarray((n_rows, n_columns), dtype=np.float64, buffer=self._map,
                               offset=ctypes.sizeof(_JournalHeader))
        self.count_address = ctypes.addressof(self.header) + _JournalHeader.count.offset

    def begin(self, n0: int) -> None:
        """A kernel call that starts at step ``n0`` writes its rows from the buffer's first on."""
        self.header.count = 0
        self.header.n0 = n0


def recover_block(csv_path: str | os.PathLike) -> int:
    """Append to a CSV stream the rows its block journal holds and it does not; remove the journal.

    The CSV must end with a whole line (see :func:`drop_partial_line`). Rows whose
    time is not after the CSV's last time are already in it. Returns the rows appended.
    """
    csv_path, path = Path(csv_path), journal_path(csv_path)
    if not path.is_file():
        return 0
    try:
        data = path.read_bytes()
        head = _JournalHeader.from_buffer_copy(data[:ctypes.sizeof(_JournalHeader)])
        n_cols, count = int(head.n_columns), int(head.count)
        values = np.frombuffer(data, dtype=np.float64, offset=ctypes.sizeof(_JournalHeader))
        if count <= 0 or n_cols <= 0 or count * n_cols > len(values):
            return 0
        rows = values[:count * n_cols].reshape(count, n_cols)
        if head.decimation == 0:  # timed rows
            times, rows = rows[:, 0], rows[:, 1:]
        else:
            dec = int(head.decimation)
            steps = (int(head.n0) // dec + 1) * dec + dec * np.arange(count, dtype=np.int64)
            times = head.start + steps * head.h  # the block recorder's float operations
        keep = times > _last_time(csv_path)
        lines = _csv_lines(times[keep].tolist(), rows[keep].tolist())
        if lines:
            with open(csv_path, "ab") as fh:
                fh.write(lines.encode("utf-8"))
        return int(keep.sum())
    except (OSError, ValueError) as exc:
        log.warning("could not recover the block in progress from %s: %s", path, exc)
        return 0
    finally:
        path.unlink(missing_ok=True)


def _last_time(csv_path: Path) -> float:
    """The time (first field) of a CSV stream's last line; ``-inf`` for a header alone or no file."""
    try:
        with open(csv_path, "rb") as f:
            size = f.seek(0, os.SEEK_END)
            f.seek(max(0, size - 65536))
            lines = f.read().splitlines()
        return float(lines[-1].split(b",", 1)[0]) if len(lines) > 1 or size > 65536 else float("-inf")
    except (OSError, IndexError, ValueError):
        return float("-inf")


def _csv_lines(times: list[float], rows: list[list[float]]) -> str:
    """CSV lines ``time, values...`` at ``repr`` precision (17 significant digits)."""
    return "".join(repr(t) + "," + ",".join(map(repr, row)) + "\n" for t, row in zip(times, rows))


#: the magnitudes whose shortest round-trip text pyarrow writes in ``repr``'s notation (positional,
#: a fraction): from 1e-4 (below, ``repr`` writes 1e-05) to 1e10 (from there pyarrow writes 1e+10)
_ARROW_REPR_RANGE = (1e-4, 1e10)


def csv_block(times: np.ndarray, values: np.ndarray) -> str:
    """The CSV lines of a block of rows, character for character those of :func:`_csv_lines`.

    Parameters
    ----------
    times : ndarray (m,)
        [s], the first field of each line.
    values : ndarray (m, n)
        The other fields.

    Notes
    -----
    ``repr`` costs about 0.6 us for a 17-digit float, most of a run's CSV stream (22001
    rows of 33 columns: 0.6 s). pyarrow's cast to text writes the same shortest round-trip
    digits (double-conversion's ``ToShortest``) about 5x faster, in ``repr``'s notation for
    the non-integral values in :data:`_ARROW_REPR_RANGE`; every other value (zero, integral,
    tiny, huge, NaN, inf) is written by ``repr`` itself. Without pyarrow: :func:`_csv_lines`.
    """
    pa = _pyarrow()
    rows = np.column_stack((np.asarray(times, dtype=np.float64), np.asarray(values, dtype=np.float64)))
    m, n = rows.shape
    if pa is None or m == 0:
        return _csv_lines(rows[:, 0].tolist(), rows[:, 1:].tolist())
    compute = pa.compute
    x = rows.ravel()
    text = compute.cast(_arrow(pa, pa.float64(), x), pa.string())
    magnitude = np.abs(x)
    lo, hi = _ARROW_REPR_RANGE
    with np.errstate(invalid="ignore"):
        by_repr = ~((magnitude >= lo) & (magnitude < hi)) | (x == np.trunc(x))
    if by_repr.any():
        mask = pa.Array.from_buffers(pa.bool_(), len(x), [None, pa.py_buffer(np.packbits(by_repr, bitorder="little"))])
        text = compute.replace_with_mask(text, mask, _arrow_text(pa, [repr(v) for v in x[by_repr].tolist()]))
    comma, newline = _arrow_text(pa, [",", "\n"])  # scalars from Python strings would import pandas
    cells = pa.ListArray.from_arrays(_arrow(pa, pa.int32(), np.arange(0, m * n + 1, n, dtype=np.int32)), text)
    lines = compute.binary_join(cells, comma)
    whole = pa.ListArray.from_arrays(_arrow(pa, pa.int32(), np.array([0, m], dtype=np.int32)), lines)
    return compute.binary_join(whole, newline)[0].as_py() + "\n"


def _arrow(pa: Any, kind: Any, values: np.ndarray) -> Any:
    """A pyarrow array over ``values``' memory (``pa.array`` would import pandas, ~0.4 s)."""
    return pa.Array.from_buffers(kind, len(values), [None, pa.py_buffer(values)])


def _arrow_text(pa: Any, texts: list[str]) -> Any:
    """A pyarrow string array of ASCII ``texts`` made from its buffers (``pa.array`` would import pandas)."""
    offsets = np.zeros(len(texts) + 1, dtype=np.int32)
    np.cumsum([len(t) for t in texts], out=offsets[1:])
    return pa.Array.from_buffers(pa.string(), len(texts), [None, pa.py_buffer(offsets),
                                                            pa.py_buffer("".join(texts).encode("ascii"))])


_PYARROW: list = []


def _pyarrow():
    """``pyarrow`` with ``pyarrow.compute`` imported, or ``None`` when it is not installed (imported once)."""
    if not _PYARROW:
        try:
            import pyarrow
            import pyarrow.compute  # noqa: F401 -- pyarrow.compute is used as an attribute
        except ImportError:
            pyarrow = None
        _PYARROW.append(pyarrow)
    return _PYARROW[0]


def salvage(timeout: float = 1.0) -> None:
    """Write every open :class:`CSVObserver`'s pending rows and block journal, and keep the streams
    locked: the process is about to end (``os._exit``) and nothing may write after this.

    Safe from any thread while the main thread is anywhere, also inside an FMU call:
    a write in progress completes first (each stream's lock), so the files end with whole lines.
    """
    for observer in list(_OPEN):
        observer.salvage(timeout)


class CSVObserver:
    """Streams every ``decimation``-th recorded point to a CSV file.

    Parameters
    ----------
    path : path-like
        Output file (``.csv``); a ``.parquet`` suffix writes Parquet at
        :meth:`finish` instead, if ``pyarrow`` is installed.
    decimation : int
        Write one of every ``decimation`` recorded points (the first always).
    flush_every : int
        Rows between writes to disk, so a crash loses at most this many.
    flush_seconds : float
        Also write at least this often [s of wall time] while rows arrive, and
        at the end of every block (:meth:`record_block`): a process killed with
        ``kill -9`` leaves every row older than that on disk.

    Notes
    -----
    Numbers are written as ``repr`` writes them (17 significant digits at most), so a
    CSV round trip reproduces the float64 values exactly; a kernel block's lines go
    through :func:`csv_block` (the same characters, ~4x faster with pyarrow). Rows are kept in
    memory between writes and written whole, in one ``write`` call each time, so
    the file on disk ends with a complete line, unless the process is killed
    during a write: Linux stops a write of several pages at a fatal signal
    (``kill -9``, the OOM killer). :func:`drop_partial_line` removes such a
    tail; the supervisor and the next run into the same folder call it.
    """

    def __init__(self, path: str | os.PathLike, decimation: int = 1, flush_every: int = 1000,
                 flush_seconds: float = 1.0) -> None:
        if int(decimation) < 1:
            raise ValueError(f"decimation must be >= 1, got {decimation}")
        self.path = Path(path)
        self.decimation = int(decimation)
        self.flush_every = max(1, int(flush_every))
        self.flush_seconds = float(flush_seconds)
        self.parquet = self.path.suffix.lower() == ".parquet"
        self._file: io.RawIOBase | None = None
        self._count = 0
        self._pending: list[str] = []
        self._n_pending = 0
        self._last_write = 0.0
        self._rows: list[np.ndarray] = []
        self.columns: list[str] = []
        self._lock = threading.Lock()  # one write at a time: the main thread's or salvage's
        self._journal: BlockJournal | None = None  # the kernel's block rows, or (timed) the pending rows

    def start(self, columns: Sequence[str], n_points: int) -> None:
        self.columns = ["time", *columns]
        self._count = 0
        self._pending, self._n_pending = [], 0
        if self.parquet:
            self._rows = []
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        header = io.StringIO(newline="")
        csv.writer(header).writerow(self.columns)
        self._file = open(self.path, "wb", buffering=0)
        self._pending.append(header.getvalue().replace("\r\n", "\n"))
        self._flush()
        _OPEN.add(self)

    def block_journal(self, n_rows: int, n_columns: int, start: float, h: float,
                      decimation: int) -> BlockJournal | None:
        """A :class:`BlockJournal` beside the CSV for the kernel's rows (``None``: Parquet, or decimated)."""
        if self._file is None or self.decimation != 1:
            return None
        self._flush()  # the rows before the kernel's first block (the start point) are on disk first
        self._journal = BlockJournal(journal_path(self.path), n_rows, n_columns, start, h, decimation)
        return self._journal

    def _pending_journal(self, n_columns: int) -> BlockJournal:
        """The timed journal of the rows :meth:`record` keeps until the next write (made on first use)."""
        journal = self._journal
        if journal is None or journal.header.decimation != 0:
            journal = self._journal = BlockJournal(journal_path(self.path), self.flush_every, 1 + n_columns,
                                                   0.0, 0.0, 0)
        return journal


    def record(self, step_index: int, time: float, values: np.ndarray) -> None:
        count = self._count
        self._count += 1
        if count % self.decimation:
            return
        if self.parquet:
            self._rows.append(np.concatenate(([time], values)))
            return
        journal = self._pending_journal(len(values))  # the row survives a crash before the next write
        k = self._n_pending
        journal.rows[k, 0] = time
        journal.rows[k, 1:] = values
        journal.header.count = k + 1
        self._write_lines([float(time)], [values.tolist()])

    def record_block(self, step_indices: np.ndarray, times: np.ndarray, values: np.ndarray) -> None:
        count = self._count
        self._count += len(step_indices)
        keep = np.flatnonzero((count + np.arange(len(step_indices))) % self.decimation == 0)
        if not len(keep):
            return
        if self.parquet:
            self._rows.extend(np.column_stack((times[keep], values[keep])))
            return
        self._write_text(csv_block(times[keep], values[keep]), len(keep))
        self._flush()  # a block's end: its rows go to disk

    def _write_lines(self, times: list[float], rows: list[list[float]]) -> None:
        """CSV lines ``time, values...`` (``repr`` precision), written every ``flush_every`` rows or ``flush_seconds``."""
        self._write_text(_csv_lines(times, rows), len(rows))

    def _write_text(self, lines: str, n_rows: int) -> None:
        """``n_rows`` CSV lines, written every ``flush_every`` rows or ``flush_seconds``."""
        self._pending.append(lines)
        self._n_pending += n_rows
        if self._n_pending >= self.flush_every or time.monotonic() - self._last_write >= self.flush_seconds:
            self._flush()

    def flush(self) -> None:
        """Write the pending lines now (the execution's Python loop calls it about 200 times per run)."""
        self._flush()

    def _flush(self) -> None:
        """Write the pending lines in one call (the file then ends with a whole line)."""
        with self._lock:
            self._write_pending()

    def _write_pending(self) -> None:
        if self._file is not None and self._pending:
            data = "".join(self._pending).encode("utf-8")
            self._pending, self._n_pending = [], 0
            view = memoryview(data)
            while view:
                view = view[self._file.write(view):]
            if self._journal is not None and self._journal.header.decimation == 0:
                self._journal.header.count = 0  # every pending row is in the file now
        self._pending, self._n_pending = [], 0
        self._last_write = time.monotonic()

    def salvage(self, timeout: float = 1.0) -> None:
        """Write the pending rows and the block journal's, then hold the lock for good (see :func:`salvage`)."""
        if not self._lock.acquire(timeout=timeout):
            log.warning("%s: a write did not complete within %g s; its rows may be cut", self.path, timeout)
            return
        if self._file is None:
            return
        self._write_pending()
        if self._journal is not None:
            recover_block(self.path)

    def finish(self) -> None:
        if self.parquet:
            self._write_parquet()
            return
        if self._file is not None:
            self._flush()
            self._file.close()
            self._file = None
        _OPEN.discard(self)
        if self._journal is not None:  # every row of it is in the CSV now
            self._journal.path.unlink(missing_ok=True)
            self._journal = None

    def _write_parquet(self) -> None:
        data = np.array(self._rows).reshape(len(self._rows), len(self.columns))
        frame = _dataframe(data, self.columns)
        try:
            frame.to_parquet(self.path, index=False)
        except ImportError:
            fallback = self.path.with_suffix(".csv")
            log.warning("pyarrow not installed: writing %s instead of %s", fallback, self.path)
            frame.to_csv(fallback, index=False, float_format="%.17g")
