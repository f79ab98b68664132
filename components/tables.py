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

import math
import os
import re
import stat
from pathlib import Path
from typing import Sequence

import numpy as np

_BOM = b"\xef\xbb\xbf"
_NUMBER = re.compile(rb"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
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
    numbered = ((k, _fields(line)) for k, line in enumerate(lines, start=1) if line.strip(b" \t"))
    header = next(numbered, None)
    if header is None:
        raise ValueError(f"{name}: no header line")
    cols = [_text(field) for field in header[1]]
    _check_columns(name, cols, first, allowed, required)
    rows = [_row(name, k, fields, cols) for k, fields in numbered]
    values = np.array(rows, dtype=float).reshape(len(rows), len(cols))
    return cols[0], values[:, 0].copy(), {c: values[:, j].copy() for j, c in enumerate(cols) if j > 0}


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
    repeated = [c for j, c in enumerate(cols) if c in cols[:j]]
    if repeated:
        raise ValueError(f"{name}: column {repeated[0]!r} appears twice")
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
