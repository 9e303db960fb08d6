"""Atomic file outputs and validated table reads.

Every output is written to a temporary file in the target's folder and renamed into place, so a
crash never leaves a half-written Parquet, JSON or model file behind.
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import tempfile
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pandas as pd

from prlp.errors import InputError, located

__all__ = ["atomic_path", "read_json", "read_parquet", "update_json", "write_json", "write_parquet"]


@functools.cache
def _umask() -> int:
    """The process umask (read once; ``os.umask`` can only be read by setting it)."""
    with contextlib.suppress(OSError, ValueError):
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextmanager
def atomic_path(target: str | Path, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``target`` that is renamed onto it on success.

    Args:
        target: Final path of the output.
        suffix: Suffix of the temporary file (defaults to the target's).

    Yields:
        The temporary path to write to. It is removed if the block raises.

    Raises:
        InputError: ``target`` is a directory, or a file stands where one of its parent
            folders would go.
    """
    target = Path(target)
    if target.is_dir():
        raise InputError(located(target, "is a directory, not an output file"))
    blocker = next((p for p in target.parents if p.exists() and not p.is_dir()), None)
    if blocker is not None:
        raise InputError(located(target, f"cannot be written: {blocker} is a file, not a folder"))
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(
        prefix=f".{target.name}.",
        suffix=suffix if suffix is not None else target.suffix,
        dir=target.parent,
    )
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        if tmp.exists():  # mkstemp makes 0600: give the output the mode a plain open() would
            os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, target)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_parquet(
    df: pd.DataFrame, path: str | Path, metadata: Mapping[str, str] | None = None
) -> Path:
    """Write a DataFrame to Parquet atomically, deterministically (no index, no timestamps).

    Args:
        df: The table to write.
        path: Destination file.
        metadata: Key/value pairs added to the file's schema metadata (read them back with
            :func:`read_parquet_metadata`).

    Returns:
        The destination path.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = Path(path)
    table = pa.Table.from_pandas(df, preserve_index=False)
    if metadata:
        merged = {
            **(table.schema.metadata or {}),
            **{k.encode(): v.encode() for k, v in metadata.items()},
        }
        table = table.replace_schema_metadata(merged)
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp, compression="zstd")
    return path


def read_parquet_metadata(path: str | Path) -> dict[str, str]:
    """The key/value schema metadata of a Parquet file (pandas' own ``pandas`` key left out).

    Raises:
        InputError: The file is missing or not Parquet.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = Path(path)
    try:
        raw = pq.read_schema(path).metadata or {}
    except (OSError, pa.ArrowInvalid) as exc:
        raise InputError(located(path, f"not a readable Parquet file ({exc})")) from exc
    return {k.decode(): v.decode() for k, v in raw.items() if k != b"pandas"}


def read_parquet(path: str | Path) -> pd.DataFrame:
    """Read a Parquet file, turning a missing or unreadable file into an :class:`InputError`.

    Args:
        path: File to read.

    Returns:
        The table.

    Raises:
        InputError: The file is missing, empty or not Parquet.
    """
    path = Path(path)
    if not path.exists():
        raise InputError(located(path, "no such file"))
    if path.is_dir():
        raise InputError(located(path, "is a directory, expected a Parquet file"))
    if path.stat().st_size == 0:
        raise InputError(located(path, "file is empty"))
    try:
        return pd.read_parquet(path, engine="pyarrow")
    except Exception as exc:  # pyarrow raises several unrelated types
        raise InputError(located(path, f"not a readable Parquet file ({exc})")) from exc


def write_json(data: Any, path: str | Path) -> Path:
    """Write JSON atomically with sorted keys and a trailing newline (stable for DVC hashes).

    Args:
        data: JSON-serialisable object.
        path: Destination file.

    Returns:
        The destination path.
    """
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(data, indent=2, sort_keys=True, allow_nan=False) + "\n")
    return path


def read_json(path: str | Path) -> Any:
    """Read a JSON file, or raise an :class:`InputError` naming it."""
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except FileNotFoundError as exc:
        raise InputError(located(path, "no such file")) from exc
    except json.JSONDecodeError as exc:
        raise InputError(located(path, f"not valid JSON ({exc})")) from exc


def update_json(path: str | Path, key: str, value: Any) -> Path:
    """Set one top-level key (a dataset) of a metrics JSON file, keeping the others.

    Args:
        path: Metrics file; created if missing.
        key: Top-level key to set.
        value: Its new value.

    Returns:
        The metrics path.
    """
    path = Path(path)
    data = read_json(path) if path.exists() else {}
    data[key] = value
    return write_json(data, path)
