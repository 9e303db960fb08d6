"""The ingest flow's data layout: landing zone, raw store, quarantine, manifest, tracks table.

Plain functions, no Prefect, so every step can be tested and reasoned about on its own. The
layout (paths from ``params.orchestration``, relative to the project directory)::

    data/landing/<bag>                      new drive recordings (drop zone)
    data/raw/<bag>                          ingested bags (DVC-tracked)
    data/quarantine/<bag>, <bag>.error.json bags that failed, each with its error
    data/interim/bags.manifest.parquet      one row per bag ever seen (the commit point)
    data/interim/bags.tracks.d/<id>.parquet tracks of one bag
    data/interim/bags.tracks.parquet        tracks of every ingested bag, rebuilt from the above

Idempotency: a run writes per-bag tracks, then the manifest (atomically), then the combined
table, then moves the bags. A run killed anywhere leaves a state from which the next run reaches
the same result: bags still in the landing zone whose id is in the manifest are only moved, and
the combined table is always rebuilt from the manifest.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Iterable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import pandas as pd

from prlp.config import OrchestrationParams
from prlp.io import read_parquet, write_json, write_parquet

INGESTED = "ingested"
QUARANTINED = "quarantined"
BAG_SUFFIXES = (".bag", ".mcap", ".db3")
MANIFEST_COLUMNS = (
    "bag_id",
    "name",
    "status",
    "error",
    "path",
    "format",
    "duration_s",
    "frames",
    "tracks",
    "rows",
    "ingested_at",
)
_INTS = ("frames", "tracks", "rows")


@dataclass(frozen=True)
class Layout:
    """Absolute paths of the ingest flow's folders and tables.

    Attributes:
        root: Project directory.
        landing: Drop zone of new bags.
        raw: Store of ingested bags.
        quarantine: Bags that failed, with their errors.
        manifest: Manifest table (one row per bag).
        tracks: Combined tracks table.
    """

    root: Path
    landing: Path
    raw: Path
    quarantine: Path
    manifest: Path
    tracks: Path

    @classmethod
    def from_params(cls, root: str | Path, params: OrchestrationParams) -> Layout:
        """Resolve the layout of ``params`` against the project directory ``root``."""
        root = Path(root).resolve()
        return cls(
            root=root,
            landing=root / params.landing,
            raw=root / params.raw,
            quarantine=root / params.quarantine,
            manifest=root / params.manifest,
            tracks=root / params.tracks,
        )

    @property
    def per_bag(self) -> Path:
        """Folder of the per-bag tracks files."""
        return self.tracks.with_name(self.tracks.name.removesuffix(".parquet") + ".d")

    def bag_tracks(self, bag_id: str) -> Path:
        """The per-bag tracks file of ``bag_id``."""
        return self.per_bag / f"{short(bag_id)}.parquet"

    def relative(self, path: Path) -> str:
        """``path`` relative to the project directory (as stored in the manifest)."""
        return path.relative_to(self.root).as_posix()


def is_bag(path: Path) -> bool:
    """Whether ``path`` looks like a complete drive recording (ROS 1 file, ROS 2 folder, mcap).

    Hidden entries and partial uploads (``.part``, ``.tmp``) are not bags.
    """
    if path.name.startswith(".") or path.suffix in (".part", ".tmp"):
        return False
    if path.is_file():
        return path.suffix in BAG_SUFFIXES
    if path.is_dir():
        return (path / "metadata.yaml").exists() or any(
            p.suffix in BAG_SUFFIXES for p in path.iterdir()
        )
    return False


def discover(landing: Path) -> list[Path]:
    """Bags in the landing zone, sorted by name (missing folder: none)."""
    if not landing.is_dir():
        return []
    return sorted((p for p in landing.iterdir() if is_bag(p)), key=lambda p: p.name)


def companions(bag: Path) -> list[Path]:
    """Files beside a bag that belong to it: ``<bag name>.<something>`` (e.g. its truth table)."""
    if not bag.parent.is_dir():
        return []
    return sorted(
        p for p in bag.parent.iterdir() if p.name.startswith(bag.name + ".") and not is_bag(p)
    )


def bag_id(path: Path) -> str:
    """Content hash of a bag, ``sha256:<hex>`` (:func:`prlp.bags.reader.bag_id`)."""
    from prlp.bags.reader import bag_id as content_id

    return content_id(path)


def short(bag: str) -> str:
    """The hex digest of a bag id (for file names)."""
    return bag.split(":")[-1]


def read_manifest(path: Path) -> pd.DataFrame:
    """The manifest table, or an empty one with the manifest columns."""
    if not path.exists():
        return pd.DataFrame({c: pd.Series(dtype=_dtype(c)) for c in MANIFEST_COLUMNS})
    return read_parquet(path)


def _dtype(column: str) -> str:
    if column in _INTS:
        return "int64"
    return "float64" if column == "duration_s" else "object"


def manifest_row(
    bag: str,
    name: str,
    status: str,
    path: str,
    tracks: pd.DataFrame | None = None,
    error: str | None = None,
    info: dict[str, object] | None = None,
) -> dict[str, object]:
    """One manifest row for a processed bag (``info``: format, duration_s, frames of the bag)."""
    info = info or {}
    return {
        "bag_id": bag,
        "name": name,
        "status": status,
        "error": error,
        "path": path,
        "format": info.get("format", ""),
        "duration_s": float(info.get("duration_s", float("nan"))),
        "frames": int(info.get("frames", 0)),
        "tracks": 0 if tracks is None or tracks.empty else int(tracks["track_id"].nunique()),
        "rows": 0 if tracks is None else len(tracks),
        "ingested_at": datetime.now(UTC).isoformat(timespec="seconds"),
    }


def update_manifest(path: Path, rows: Iterable[dict[str, object]]) -> pd.DataFrame:
    """Add or replace rows (by ``bag_id``) and write the manifest atomically, sorted by name."""
    new = pd.DataFrame(list(rows), columns=list(MANIFEST_COLUMNS))
    old = read_manifest(path)
    old = old[~old["bag_id"].isin(new["bag_id"])]
    frames = [f for f in (old, new) if not f.empty]
    table = pd.concat(frames, ignore_index=True) if frames else new
    table = table.sort_values(["name", "bag_id"], kind="stable").reset_index(drop=True)
    for column in _INTS:
        table[column] = table[column].astype("int64")
    table["duration_s"] = table["duration_s"].astype("float64")
    write_parquet(table, path)
    return table


def destination(folder: Path, name: str, bag: str) -> Path:
    """Where a bag named ``name`` goes in ``folder``: its name, or ``<id8>-<name>`` if taken."""
    target = folder / name
    if target.exists() and bag_id(target) != bag:
        target = folder / f"{short(bag)[:8]}-{name}"
    return target


def move(source: Path, target: Path) -> None:
    """Move a bag (file or folder) to ``target``; a no-op when it is already there.

    If ``target`` already holds the same bag (an earlier run moved a copy), the source is removed.
    """
    if not source.exists():
        return
    target.parent.mkdir(parents=True, exist_ok=True)
    if target.exists():
        shutil.rmtree(source) if source.is_dir() else source.unlink()
        return
    try:
        os.replace(source, target)
    except OSError:  # another file system
        shutil.move(str(source), str(target))


def copy(source: Path, target: Path) -> None:
    """Copy a bag (file or folder) to ``target`` atomically; a no-op when it is already there."""
    if target.exists() or not source.exists():
        return
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".{target.name}.part")
    if tmp.exists():
        shutil.rmtree(tmp) if tmp.is_dir() else tmp.unlink()
    if source.is_dir():
        shutil.copytree(source, tmp)
    else:
        shutil.copy2(source, tmp)
    os.replace(tmp, target)


def write_error(quarantine: Path, name: str, bag: str, error: str) -> Path:
    """Write ``<name>.error.json`` beside a quarantined bag."""
    return write_json(
        {
            "bag_id": bag,
            "name": name,
            "error": error,
            "at": datetime.now(UTC).isoformat(timespec="seconds"),
        },
        quarantine / f"{name}.error.json",
    )


def rebuild_tracks(layout: Layout, manifest: pd.DataFrame) -> pd.DataFrame:
    """Concatenate the per-bag tracks of every ingested bag (manifest order) and write them.

    Args:
        layout: The data layout.
        manifest: The current manifest.

    Returns:
        The combined tracks table (empty when no bag has tracks).
    """
    frames = [
        read_parquet(layout.bag_tracks(b))
        for b in manifest.loc[manifest["status"] == INGESTED, "bag_id"]
        if layout.bag_tracks(b).exists()
    ]
    frames = [f for f in frames if not f.empty]
    if not frames:
        return pd.DataFrame()
    table = pd.concat(frames, ignore_index=True)
    write_parquet(table, layout.tracks)
    return table


def error_text(path: Path) -> str:
    """The error recorded for a quarantined bag (empty when none)."""
    try:
        return str(json.loads(path.read_text()).get("error", ""))
    except (OSError, ValueError):
        return ""
