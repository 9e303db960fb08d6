"""Per-bag tracks partitions: each bag is perceived once, the pipeline reads the set.

A *store* folder (``prlp ingest -o OUTDIR``; the ingest flow's ``data/interim``) holds::

    <store>/tracks/<hex>.parquet   tracks of one good bag (hex = its content hash, the bag id)
    <store>/manifest.parquet       one row per bag id (schema :data:`prlp.schema.MANIFEST`)
    <store>/.ingest.lock           held by a writer for its whole run

Write protocol (:class:`PartitionStore`): a writer takes the lock, removes the temporaries a
killed writer left, writes each new partition atomically (its ingest key in the Parquet
metadata), then replaces the manifest atomically, merged by bag id: **the manifest is the
commit point**. A bag whose id and ingest key (:func:`ingest_key`: ingest params + sensors file)
are in the manifest is not read again. Readers (:func:`collect_tracks`) read only the partitions
the manifest lists and check that each one carries the manifest's ingest key, so a reader never
mixes the outputs of two runs. The ingest key covers the ingest params, the sensors file, the
ONNX detector file and the perception + bag-reading code (:func:`code_version`): a change of
any of them makes the next ingest read the stored bags again.

Scene ids are ``<bag stem>-<8 hex of the bag id>`` (:func:`scene_id`): ``x.bag`` and ``x.mcap``,
or two different ``x.bag`` on two nights, never share track ids.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

from prlp.errors import ConfigError, InputError, PRLPError, SchemaError, located

if TYPE_CHECKING:
    import pandas as pd

    from prlp.config import IngestParams

__all__ = [
    "INGESTED",
    "LOCK_NAME",
    "MANIFEST_NAME",
    "QUARANTINED",
    "TRACKS_DIR",
    "PartitionStore",
    "code_version",
    "collect_tracks",
    "ingest_key",
    "inside",
    "scene_id",
    "scene_name",
    "short",
]

INGESTED = "ingested"
QUARANTINED = "quarantined"
TRACKS_DIR = "tracks"
MANIFEST_NAME = "manifest.parquet"
LOCK_NAME = ".ingest.lock"
KEY_METADATA = b"prlp.ingest_key"
_TEMP_SUFFIXES = (".parquet", ".json", ".part", ".tmp")
# params that change where or how long, not what a bag's tracks are
_KEY_EXCLUDED = ("sensors", "lock_timeout_s")
_CODE_EXCLUDED = ("write.py", "fixtures.py", "sensors.example.yaml")


def short(bag_id: str) -> str:
    """The hex digest of a bag id (``sha256:<hex>`` → ``<hex>``), used in file names."""
    return bag_id.split(":")[-1]


def scene_name(path: str | Path) -> str:
    """A bag's file or folder name without its format suffix (``drive.mcap`` → ``drive``)."""
    name = Path(path).name
    for suffix in (".bag", ".mcap", ".sqlite3", ".db3"):
        if name.endswith(suffix) and len(name) > len(suffix):
            return name[: -len(suffix)]
    return name


def scene_id(path: str | Path, bag_id: str) -> str:
    """The scene of a bag's tracks: ``<stem>-<first 8 hex of its bag id>`` (unique per bag)."""
    return f"{scene_name(path)}-{short(bag_id)[:8]}"


@functools.cache
def code_version() -> str:
    """Hash of the code that turns a bag into tracks: ``prlp/perception`` and ``prlp/bags``.

    Every file of both packages except the bag writers (``write.py``, ``fixtures.py``) and
    compiled caches; a change of perception or bag reading makes every partition stale.
    """
    package = Path(__file__).resolve().parent.parent
    digest = hashlib.sha256()
    for folder in ("perception", "bags"):
        for path in sorted((package / folder).rglob("*")):
            if not path.is_file() or "__pycache__" in path.parts or path.suffix == ".pyc":
                continue
            if folder == "bags" and path.name in _CODE_EXCLUDED:
                continue
            digest.update(path.relative_to(package).as_posix().encode() + b"\0")
            digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def ingest_key(params: IngestParams, sensors: str | Path | None = None) -> str:
    """Hash of what decides a bag's tracks: ingest params, sensors file, detector, code.

    Args:
        params: The ``ingest`` section (its ``sensors`` path and lock timeout are left out; the
            ONNX detector file's bytes are hashed when it exists).
        sensors: The sensors file used (its content is hashed), or None (topics autodetected).

    Returns:
        ``"<16 hex>"``; equal keys mean equal tracks for the same bag (see :func:`code_version`).
        The detector counts by its bytes, not its path (the key is the same in every clone).

    Raises:
        ConfigError: ``onnx_model`` is set but no such file (its bags would all fail).
    """
    dump = params.model_dump(mode="json")
    for name in _KEY_EXCLUDED:
        dump.pop(name, None)
    if params.onnx_model:
        dump["onnx_model"] = "<file bytes>"
    digest = hashlib.sha256(json.dumps(dump, sort_keys=True).encode())
    digest.update(b"\0code\0" + code_version().encode())
    if sensors is not None:
        digest.update(b"\0sensors\0" + Path(sensors).read_bytes())
    if params.onnx_model:
        model = Path(params.onnx_model)
        if not model.is_file():
            raise ConfigError(located(model, "ingest.onnx_model: no such ONNX detector file"))
        digest.update(b"\0onnx\0" + hashlib.sha256(model.read_bytes()).digest())
    return digest.hexdigest()[:16]


def inside(folder: str | Path, relative: str | Path) -> Path:
    """``folder / relative`` resolved, refused unless it stays inside ``folder``.

    Paths read from data (a manifest's ``path``) go through here before becoming write targets.

    Raises:
        InputError: The path escapes the folder (``..``, absolute path, symlink out).
    """
    base = Path(folder).resolve()
    target = (base / relative).resolve()
    if target == base or not target.is_relative_to(base):
        raise InputError(located(relative, f"path escapes its folder {base}"))
    return target


class PartitionStore:
    """A folder of per-bag tracks partitions and their manifest (see the module docstring).

    Args:
        folder: The store folder (created on the first commit).
    """

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        self.tracks_dir = self.folder / TRACKS_DIR
        self.manifest_path = self.folder / MANIFEST_NAME
        self.lock_path = self.folder / LOCK_NAME

    def partition(self, bag_id: str) -> Path:
        """The partition file of ``bag_id``."""
        return self.tracks_dir / f"{short(bag_id)}.parquet"

    def relative(self, path: Path) -> str:
        """``path`` relative to the store folder (as the manifest records it)."""
        return path.relative_to(self.folder).as_posix()

    @contextmanager
    def locked(self, timeout_s: float) -> Iterator[PartitionStore]:
        """Hold the store's writer lock (one writer at a time), then clean stale temporaries.

        Raises:
            PRLPError: Another writer held the lock for ``timeout_s``.
        """
        from filelock import FileLock, Timeout

        self.folder.mkdir(parents=True, exist_ok=True)
        lock = FileLock(str(self.lock_path))
        try:
            lock.acquire(timeout=timeout_s)
        except Timeout as exc:
            raise PRLPError(
                located(self.lock_path, f"another ingest holds this store (waited {timeout_s:g} s)")
            ) from exc
        try:
            self.clean_stale()
            yield self
        finally:
            lock.release()

    def clean_stale(self) -> list[Path]:
        """Remove the hidden temporaries of killed writers (call with the lock held).

        Returns:
            The files removed.
        """
        removed = []
        for folder in (self.folder, self.tracks_dir):
            if not folder.is_dir():
                continue
            for path in folder.iterdir():
                if (
                    path.is_file()
                    and path.name.startswith(".")
                    and path.name != LOCK_NAME
                    and path.name.endswith(_TEMP_SUFFIXES)
                ):
                    path.unlink(missing_ok=True)
                    removed.append(path)
        return removed

    def read_manifest(self) -> pd.DataFrame:
        """The manifest (validated), or an empty one with the manifest columns."""
        from prlp.io import read_parquet
        from prlp.schema import empty, validate

        if not self.manifest_path.exists():
            return empty("manifest")
        table = read_parquet(self.manifest_path)
        if table.empty:
            return empty("manifest")
        return validate(table, "manifest", source=self.manifest_path)

    def known(self, manifest: pd.DataFrame, bag_id: str, key: str) -> dict[str, Any] | None:
        """The manifest row of ``bag_id`` if it can be reused as is, else None (read the bag).

        Reusable: same ingest key and, for an ingested bag, its partition present with that key.
        """
        hit = manifest[manifest["bag_id"] == bag_id]
        if hit.empty:
            return None
        row = _record(hit.iloc[0].to_dict())
        if row["ingest_key"] != key:
            return None
        if row["status"] == INGESTED and row["partition"]:
            part = self.folder / str(row["partition"])
            if not part.is_file() or _partition_key(part) != key:
                return None
        return row

    def write_partition(self, bag_id: str, key: str, tracks: pd.DataFrame) -> str:
        """Write one bag's tracks atomically (ingest key in the metadata); return its path."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        from prlp.io import atomic_path

        target = self.partition(bag_id)
        table = pa.Table.from_pandas(tracks.reset_index(drop=True), preserve_index=False)
        meta = dict(table.schema.metadata or {})
        meta[KEY_METADATA] = key.encode()
        meta[b"prlp.bag_id"] = bag_id.encode()
        table = table.replace_schema_metadata(meta)
        with atomic_path(target) as tmp:
            pq.write_table(table, tmp, compression="zstd")
        return self.relative(target)

    def commit(self, rows: Iterable[dict[str, Any]]) -> pd.DataFrame:
        """Merge rows into the manifest by bag id (new rows win) and replace it atomically.

        Args:
            rows: Manifest records (:data:`prlp.schema.MANIFEST` columns).

        Returns:
            The committed manifest, sorted by name and bag id.

        Raises:
            SchemaError: A row breaks the manifest schema, or two bags share a scene id.
        """
        import pandas as pd
        import pyarrow as pa
        import pyarrow.parquet as pq

        from prlp.io import atomic_path
        from prlp.schema import MANIFEST, validate

        new = pd.DataFrame(list(rows), columns=MANIFEST.names)
        old = self.read_manifest()
        old = old[~old["bag_id"].isin(new["bag_id"])]
        parts = [f for f in (old, new) if not f.empty]
        if not parts:
            return old
        table = pd.concat(parts, ignore_index=True)
        table = table.sort_values(["name", "bag_id"], kind="stable").reset_index(drop=True)
        table = validate(table, "manifest", source=self.manifest_path)
        dup = table["scene"].duplicated()
        if dup.any():
            scene = table.loc[dup, "scene"].iloc[0]
            raise SchemaError(located(self.manifest_path, f"two bags share the scene {scene!r}"))
        arrow = pa.Table.from_pandas(table[MANIFEST.names], schema=MANIFEST, preserve_index=False)
        with atomic_path(self.manifest_path) as tmp:
            pq.write_table(arrow, tmp, compression="zstd")
        return table


def _record(raw: dict[str, Any]) -> dict[str, Any]:
    """A manifest row as plain Python values (pandas NA → None)."""
    import pandas as pd

    return {
        k: (None if not isinstance(v, str | dict) and pd.isna(v) else v) for k, v in raw.items()
    }


def _partition_key(path: Path) -> str | None:
    import pyarrow.parquet as pq

    try:
        meta = pq.read_schema(path).metadata or {}
    except Exception:  # an unreadable partition is rewritten
        return None
    value = meta.get(KEY_METADATA)
    return value.decode() if value else None


def _store_of(folder: Path) -> PartitionStore:
    folder = folder.resolve()  # the pipeline reads it through a link (data/external/bags)
    if (folder / MANIFEST_NAME).is_file():
        return PartitionStore(folder)
    if folder.name == TRACKS_DIR and (folder.parent / MANIFEST_NAME).is_file():
        return PartitionStore(folder.parent)
    raise InputError(located(folder, f"no {MANIFEST_NAME}: not a tracks partition store"))


def collect_tracks(folder: str | Path) -> pd.DataFrame:
    """Read the partition set of a store into one validated tracks table.

    Args:
        folder: The store folder (holding ``manifest.parquet`` and ``tracks/``) or its
            ``tracks/`` subfolder, or a symbolic link to either.

    Returns:
        The tracks of every ingested bag in manifest order (TRACKS columns, then ``bag_id``).

    Raises:
        InputError: No manifest, or a listed partition is missing or unreadable.
        SchemaError: A partition does not carry its manifest row's ingest key (an interrupted
            ingest: rerun it), no ingested bag has tracks, or the tracks are invalid
            (duplicate ``(track_id, frame)``, NaN positions...).
    """
    import pyarrow.dataset as ds

    from prlp.schema import validate

    store = _store_of(Path(folder))
    manifest = store.read_manifest()
    good = manifest[(manifest["status"] == INGESTED) & (manifest["rows"] > 0)]
    files = []
    for rec in good.to_dict("records"):
        part = inside(store.folder, str(rec["partition"]))
        if not part.is_file():
            raise InputError(located(part, f"partition of {rec['name']} is missing"))
        if _partition_key(part) != rec["ingest_key"]:
            raise SchemaError(
                located(part, "partition and manifest disagree (interrupted ingest: run it again)")
            )
        files.append(os.fspath(part))
    if not files:
        raise SchemaError(located(store.manifest_path, "no ingested bag has tracks"))
    try:
        table = ds.dataset(files, format="parquet").to_table().to_pandas()
    except Exception as exc:  # pyarrow raises several unrelated types
        raise InputError(located(store.tracks_dir, f"unreadable partitions ({exc})")) from exc
    order = {bag: i for i, bag in enumerate(good["bag_id"])}  # manifest order, deterministic
    table = table.iloc[table["bag_id"].map(order).argsort(kind="stable")]
    return validate(table.reset_index(drop=True), "tracks", source=store.folder)
