"""Reading the headed numeric CSV tables the components accept (profiles, coefficients, rails).

The format is small and defined here, so that the C port of the FMUs
(``fmus/native/ec_table.c``) reads every file exactly as this module does: the
same numbers, the same refusals with the same messages and line numbers.

* The file is read as bytes; a UTF-8 byte-order mark at its start is skipped.
  Lines end at ``\\n``; a ``\\r`` before it is dropped (CRLF files read as LF
  ones); the last line may lack its ``\\n``.
* Fields are separated by ``,`` and stripped of spaces and tabs; a field in
  double quotes (``"t"``) loses them.
* Blank lines are skipped. The first other line is the header (column names).
* Every data line has as many fields as the header, and each field is a decimal
  number ``[+-]digits[.digits][(e|E)[+-]digits]`` (or ``.digits``), read as
  ``float()`` reads it (correctly rounded), and finite.

Errors name the file and, for a data line, its number (1-based, counting every
line of the file, blank ones too).
"""

from __future__ import annotations

import functools
import io
import math
import os
import re
import stat
from pathlib import Path
from typing import Sequence

import numpy as np

_BOM = b"\xef\xbb\xbf"
_NUMBER = re.compile(rb"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_PLAIN_BYTES = b"0123456789.eE+- \t,\n"
PANDAS_BYTES = 2**20
"""Data of at least this many bytes is parsed by pandas when it can be (importing pandas
costs more than reading a smaller table line by line) [bytes]."""
SHOWN_BYTES = 40
"""Longest part of a bad field quoted in a message [bytes] (the rest is ``...``)."""


def read_table(path: str | Path, first: Sequence[str], allowed: Sequence[str],
               required: Sequence[str] = ()) -> tuple[str, np.ndarray, dict[str, np.ndarray]]:
    """Read a headed CSV whose first column is the abscissa.

    Parameters
    ----------
    path : str or Path
        CSV file with a header row (format: module docstring).
    first : sequence of str
        Accepted names of the first column (e.g. ``("t", "v")``).
    allowed : sequence of str
        Accepted names of the other columns.
    required : sequence of str
        Columns that must be present.

    Returns
    -------
    (str, ndarray (n,), dict[str, ndarray (n,)])
        Name and values of the first column, and the other columns by name.

    Raises
    ------
    ValueError
        Naming the file (and the line of a bad data value): missing or unreadable
        file, no header, wrong first column, unknown, repeated or missing columns,
        a line with the wrong number of fields, a value that is not a finite number.
    """
    name = os.fspath(path)
    lines = _read_bytes(name).split(b"\n")
    if lines[0].startswith(_BOM):
        lines[0] = lines[0][len(_BOM):]
    lines = [line[:-1] if line.endswith(b"\r") else line for line in lines]
    start = next((k for k, line in enumerate(lines) if line.strip(b" \t")), None)
    if start is None:
        raise ValueError(f"{name}: no header line")
    cols = [_text(field) for field in _fields(lines[start])]
    _check_columns(name, cols, first, allowed, required)
    values = _data(name, lines, start + 1, cols)
    return cols[0], values[:, 0].copy(), {c: values[:, j].copy() for j, c in enumerate(cols) if j > 0}


def _data(name: str, lines: list[bytes], start: int, cols: list[str]) -> np.ndarray:
    """The numbers (n, len(cols)) of the data lines ``lines[start:]`` (ends removed).

    A line of plain numbers (the common case) is checked by one regular expression and
    converted with the others at the end; any other line field by field (blank, quoted,
    or bad: then the first bad line, in file order, names itself).
    """
    fast = _plain_numbers(lines, start, len(cols))
    if fast is not None:
        return fast
    plain = _plain_line(len(cols))
    texts: list[bytes] = []  # the data lines, as comma-separated numbers
    numbers: list[int] = []  # their line numbers
    for k in range(start, len(lines)):
        line = lines[k]
        if not plain.fullmatch(line):
            if not line.strip(b" \t"):
                continue
            fields = _fields(line)
            if len(fields) != len(cols) or not all(_NUMBER.fullmatch(field) for field in fields):
                _check_finite(name, texts, numbers, cols)  # an earlier line's overflow comes first
                _row(name, k + 1, fields, cols)  # raises
            line = b",".join(fields)
        texts.append(line)
        numbers.append(k + 1)
    return _check_finite(name, texts, numbers, cols)


def _check_finite(name: str, texts: list[bytes], numbers: list[int], cols: list[str]) -> np.ndarray:
    """The numbers of the lines ``texts``; ValueError for the first that overflows to inf."""
    fields = b",".join(texts).split(b",") if texts else []
    values = np.array(list(map(float, fields)), dtype=float).reshape(len(texts), len(cols))
    bad = np.flatnonzero(~np.isfinite(values).all(axis=1))
    if bad.size:
        _row(name, numbers[bad[0]], _fields(texts[bad[0]]), cols)  # raises
    return values


def _plain_numbers(lines: list[bytes], start: int, n_cols: int) -> np.ndarray | None:
    """All data lines at once with pandas' C parser, when that reads them as the format does.

    Only bodies of at least :data:`PANDAS_BYTES` of the bytes of plain numbers (digits,
    ``.eE+-``, spaces, tabs, commas and line ends: no quotes, no ``\\r`` inside a line, no
    ``inf``/``nan`` words), where pandas' correctly rounded parse is ``float()`` field by
    field; ``None`` (read line by line) if pandas is not importable or anything differs: a
    refused value, a missing or extra field, a count of rows other than the non-blank lines'.
    """
    body = b"\n".join(lines[start:])
    if len(body) < PANDAS_BYTES or body.translate(None, _PLAIN_BYTES):
        return None
    rows = sum(1 for line in lines[start:] if line.strip(b" \t"))
    try:
        import pandas as pd
    except ImportError:  # the FMUs run without pandas
        return None
    # pandas before 3.0 rounds correctly only when asked (3.0 does by default, and deprecates asking)
    exact = {"float_precision": "round_trip"} if int(pd.__version__.split(".")[0]) < 3 else {}
    try:
        values = pd.read_csv(io.BytesIO(body), header=None, dtype=np.float64, skipinitialspace=True,
                             **exact).to_numpy()
    except (ValueError, pd.errors.ParserError, pd.errors.EmptyDataError):
        return None
    if values.shape != (rows, n_cols) or not np.isfinite(values).all():
        return None
    return values


@functools.lru_cache(maxsize=32)
def _plain_line(n_cols: int) -> re.Pattern:
    """A line of ``n_cols`` unquoted numbers, spaces and tabs around them."""
    field = rb"[ \t]*" + _NUMBER.pattern + rb"[ \t]*"
    return re.compile(field + (rb"," + field) * (n_cols - 1))


def _read_bytes(name: str) -> bytes:
    """The file's bytes; ValueError naming the file if it is missing, not a file or unreadable."""
    try:
        info = os.stat(name)
        if not stat.S_ISREG(info.st_mode):
            raise ValueError(f"{name}: not a regular file")
        with open(name, "rb") as stream:
            return stream.read()
    except FileNotFoundError:
        raise ValueError(f"{name}: file not found") from None
    except OSError as exc:
        raise ValueError(f"{name}: cannot read ({exc.strerror})") from None


def _fields(line: bytes) -> list[bytes]:
    """Fields of one line (without its end): split at commas, stripped, quotes removed."""
    out = []
    for field in line.split(b","):
        field = field.strip(b" \t")
        if len(field) >= 2 and field[:1] == b'"' and field[-1:] == b'"':
            field = field[1:-1]
        out.append(field)
    return out


def _text(field: bytes) -> str:
    """A field as text: bytes outside ASCII, and NUL, as ``\\xNN`` (C strings end at NUL)."""
    return field.decode("ascii", "backslashreplace").replace("\0", "\\x00")


def _check_columns(name: str, cols: list[str], first: Sequence[str], allowed: Sequence[str],
                   required: Sequence[str]) -> None:
    if cols[0] not in first:
        raise ValueError(f"{name}: first column must be one of {list(first)}, got {cols[:1]}")
    unknown = [c for c in cols[1:] if c not in allowed]
    if unknown:
        raise ValueError(f"{name}: unknown column(s) {unknown}, expected some of {list(allowed)}")
    seen: set[str] = set()
    for c in cols:  # the first name seen before (stops there: a header may be huge)
        if c in seen:
            raise ValueError(f"{name}: column {c!r} appears twice")
        seen.add(c)
    missing = [c for c in required if c not in cols]
    if missing:
        raise ValueError(f"{name}: missing column {missing[0]!r} (have {cols})")


def _row(name: str, line: int, fields: list[bytes], cols: list[str]) -> list[float]:
    """The numbers of data line ``line``; ValueError naming the file, line and column."""
    if len(fields) != len(cols):
        raise ValueError(f"{name}: line {line}: {len(fields)} fields, the header has {len(cols)}")
    row = []
    for field, col in zip(fields, cols):
        value = float(field) if _NUMBER.fullmatch(field) else float("nan")
        if not math.isfinite(value):
            raise ValueError(f"{name}: line {line}, column {col!r}: {_shown(field)} is not a finite number")
        row.append(value)
    return row


def _shown(field: bytes) -> str:
    """``repr`` of a bad field's first :data:`SHOWN_BYTES` bytes (``...`` if cut)."""
    cut = field[:SHOWN_BYTES]
    return repr(_text(cut)) + ("..." if len(field) > SHOWN_BYTES else "")
