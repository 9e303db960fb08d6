"""Careful readers of dataset text files: every problem becomes an InputError naming the file."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from prlp.errors import InputError, located


def require_path(path: Path, what: str = "file or folder") -> Path:
    """Return ``path`` if it exists, else raise an InputError naming it.

    Args:
        path: The path to check.
        what: What was expected there, for the message.

    Returns:
        The same path.

    Raises:
        InputError: The path does not exist.
    """
    if not path.exists():
        raise InputError(located(path, f"no such {what}"))
    return path


def read_csv_table(path: Path, columns: Sequence[str], finite: Sequence[str] = ()) -> pd.DataFrame:
    """Read a CSV file that must hold ``columns``, with finite values in ``finite``.

    Args:
        path: CSV file with a header row.
        columns: Columns that must be present (others are dropped).
        finite: Columns whose values must all be finite numbers.

    Returns:
        The table restricted to ``columns``.

    Raises:
        InputError: Missing or empty file, unparsable CSV, missing column, or NaN/inf values.
    """
    require_path(path, "file")
    if path.stat().st_size == 0:
        raise InputError(located(path, "file is empty"))
    try:
        df = pd.read_csv(path)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise InputError(located(path, f"not a readable CSV file ({exc})")) from exc
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise InputError(located(path, f"missing column(s) {', '.join(missing)}"))
    if df.empty:
        raise InputError(located(path, "file has a header but no rows"))
    df = df[list(columns)]
    for name in finite:
        values = pd.to_numeric(df[name], errors="coerce").to_numpy(dtype=float)
        bad = ~np.isfinite(values)
        if bad.any():
            row = int(np.flatnonzero(bad)[0]) + 2  # 1-based, after the header line
            raise InputError(
                located(
                    path,
                    f"column {name} has {int(bad.sum())} NaN/non-numeric value(s) "
                    f"(first on line {row})",
                )
            )
        df[name] = values
    return df


def read_numeric_rows(path: Path, min_columns: int) -> np.ndarray:
    """Read a whitespace-separated numeric text file with at least ``min_columns`` per row.

    Args:
        path: Text file, one record per line.
        min_columns: Minimum number of columns every row must have.

    Returns:
        A 2-D float array (rows × columns).

    Raises:
        InputError: Missing/empty file, non-numeric values, or too few columns.
    """
    require_path(path, "file")
    if path.stat().st_size == 0:
        raise InputError(located(path, "file is empty"))
    try:
        data = np.loadtxt(path, ndmin=2)
    except ValueError as exc:
        raise InputError(located(path, f"not a numeric table ({exc})")) from exc
    if data.shape[1] < min_columns:
        raise InputError(
            located(path, f"expected at least {min_columns} columns per line, got {data.shape[1]}")
        )
    return data
