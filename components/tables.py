"""Reading the headed numeric CSV tables the components accept (profiles, coefficients, rails)."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np


def read_table(path: str | Path, first: Sequence[str], allowed: Sequence[str],
               required: Sequence[str] = ()) -> tuple[str, np.ndarray, dict[str, np.ndarray]]:
    """Read a headed CSV whose first column is the abscissa.

    Parameters
    ----------
    path : str or Path
        CSV file with a header row.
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
        Naming the file and the column: missing file, wrong first column,
        unknown or missing columns, non-numeric or non-finite values.
    """
    import pandas as pd

    path = Path(path)
    try:
        df = pd.read_csv(path, skipinitialspace=True)
    except FileNotFoundError:
        raise ValueError(f"{path}: file not found") from None
    cols = [str(c).strip() for c in df.columns]
    df.columns = cols
    if not cols or cols[0] not in first:
        raise ValueError(f"{path}: first column must be one of {list(first)}, got {cols[:1]}")
    unknown = [c for c in cols[1:] if c not in allowed]
    if unknown:
        raise ValueError(f"{path}: unknown column(s) {unknown}, expected some of {list(allowed)}")
    missing = [c for c in required if c not in cols]
    if missing:
        raise ValueError(f"{path}: missing column {missing[0]!r} (have {cols})")
    values = {c: _numeric(df[c], path, c) for c in cols}
    return cols[0], values.pop(cols[0]), values


def _numeric(series, path: Path, name: str) -> np.ndarray:
    """Column as a finite float array; ValueError naming the file and column."""
    try:
        out = series.to_numpy(dtype=float)
    except ValueError:
        raise ValueError(f"{path}: column {name!r} is not numeric") from None
    if not np.all(np.isfinite(out)):
        raise ValueError(f"{path}: column {name!r} has missing or non-finite values")
    return out
