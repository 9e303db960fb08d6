"""Atomic file outputs and validated table reads.

Every output is written to a temporary file in the target's folder and renamed into place, so a
crash never leaves a half-written Parquet, JSON or model file behind.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import math
import os
import shutil
import tempfile
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pandas as pd

from prlp.errors import InputError, located

__all__ = [
    "atomic_dir",
    "atomic_path",
    "check_updatable",
    "missing_as_null",
    "read_json",
    "read_json_object",
    "read_parquet",
    "require_folder",
    "update_json",
    "write_json",
    "write_parquet",
]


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
    except OSError as exc:
        if exc.filename not in (None, tmp_name) or exc.errno is None:
            raise  # about another file (its own name is in it), or not a system error
        # disk full, a size limit, permissions: the same OSError (retried as I/O), naming the
        # output rather than its hidden temporary file; the target is left as it was
        raise OSError(exc.errno, f"{exc.strerror}, writing", str(target)) from exc
    finally:
        if tmp.exists():
            tmp.unlink()


def require_folder(path: str | Path, role: str) -> Path:
    """``path`` as an output folder: absent or a folder, never a file.

    Raises:
        InputError: A file stands there (named, with the folder's ``role``).
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise InputError(located(path, f"is a file, not {role}"))
    return path


@contextmanager
def atomic_dir(target: str | Path, marker: str, what: str = "output") -> Iterator[Path]:
    """Yield a fresh temporary folder beside ``target`` that replaces it on success.

    The folder then holds exactly what the block wrote: no file of an earlier output is left
    behind (a reused predictor folder keeps no stale model). On failure ``target`` is left as
    it was and the temporary folder is removed. A symlinked ``target`` is resolved: the folder
    it points to is replaced, the link stays. Only an earlier output is replaced: an existing
    folder that holds files but not ``marker`` (the file every such output has, e.g.
    ``predictor.json``) is refused and nothing is deleted; ``what`` names the kind of output in
    that error.

    Raises:
        InputError: ``target`` is a file, or a folder of something else.
    """
    target = Path(target)
    if target.is_symlink():
        target = target.resolve()
    held = sorted(p.name for p in require_folder(target, "an output folder").glob("*"))
    if held and marker not in held:
        raise InputError(
            located(
                target,
                f"holds files and is not a {what} folder ({', '.join(held[:5])}; no {marker}): "
                "give a new folder or an earlier one; nothing was deleted",
            )
        )
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    old = target.parent / f"{tmp.name}.old"
    try:
        yield tmp
        os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp makes 0700
        if target.exists():
            os.replace(target, old)
        try:
            os.replace(tmp, target)
        except OSError:
            if old.exists():
                os.replace(old, target)  # roll back: the earlier output stays
            raise
    finally:
        for leftover in (tmp, old):
            if leftover.exists():
                shutil.rmtree(leftover)


def file_md5(path: str | Path) -> str:
    """The md5 hex digest of a file's bytes (the digest ``dvc.lock`` records for a file)."""
    return hashlib.md5(Path(path).read_bytes(), usedforsecurity=False).hexdigest()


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


def missing_as_null(data: Any) -> Any:
    """``data`` with every non-finite float (a number that could not be measured) as None.

    Strict JSON has no NaN: :func:`write_json` refuses one, so outputs whose numbers may be
    undefined (a recall with no true pedestrian in range) are written through this.
    """
    if isinstance(data, float) and not math.isfinite(data):
        return None
    if isinstance(data, Mapping):
        return {key: missing_as_null(value) for key, value in data.items()}
    if isinstance(data, list | tuple):
        return [missing_as_null(value) for value in data]
    return data


def read_json(path: str | Path) -> Any:
    """Read a JSON file, or raise an :class:`InputError` naming it."""
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except FileNotFoundError as exc:
        raise InputError(located(path, "no such file")) from exc
    except IsADirectoryError as exc:
        raise InputError(located(path, "is a directory, not a JSON file")) from exc
    except UnicodeDecodeError as exc:
        raise InputError(located(path, "not a JSON file (not UTF-8 text)")) from exc
    except json.JSONDecodeError as exc:
        raise InputError(located(path, f"not valid JSON ({exc})")) from exc


def read_json_object(path: str | Path) -> dict[str, Any]:
    """Read a JSON file that must hold an object, or raise an :class:`InputError` naming it."""
    content = read_json(path)
    if not isinstance(content, dict):
        raise InputError(located(path, f"expected a JSON object, found {type(content).__name__}"))
    return content


def check_updatable(*paths: str | Path | None) -> None:
    """Refuse, before any work, metrics files that :func:`update_json` could not update.

    Raises:
        InputError: A path is a directory, or an existing file is not a JSON object.
    """
    for path in paths:
        if path is not None and Path(path).exists():
            read_json_object(path)  # a folder, binary or non-object content is named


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
    data = read_json_object(path) if path.exists() else {}
    data[key] = value
    return write_json(data, path)
