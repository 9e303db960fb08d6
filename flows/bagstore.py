"""The ingest flow's data layout: landing zone, raw store, quarantine, the tracks partition store.

Plain functions, no Prefect, so every step can be tested and reasoned about on its own. The
layout (paths from ``params.orchestration``, relative to the project directory)::

    data/landing/<bag>                      new drive recordings (drop zone)
    data/raw/<bag>                          ingested bags (DVC-tracked)
    data/quarantine/<bag>, <bag>.error.json bags that failed, each with its error
    data/interim/manifest.parquet           one row per bag ever seen (the commit point)
    data/interim/tracks/<hex>.parquet       tracks of one bag (:mod:`prlp.bags.partitions`)

Idempotency: a run writes per-bag partitions and error files, then the manifest (atomically),
then moves the bags. A run killed anywhere leaves a state from which the next run reaches the
same result: bags still in the landing zone whose id is in the manifest are only moved (to a
target resolved inside its folder, never to a path read from the manifest as is).
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Collection
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import pandas as pd

from prlp.bags.partitions import INGESTED, QUARANTINED, PartitionStore, inside, short
from prlp.config import OrchestrationParams
from prlp.errors import InputError
from prlp.io import write_json
from prlp.paths import find_bags, is_bag

__all__ = [
    "INGESTED",
    "QUARANTINED",
    "Layout",
    "bag_id",
    "clean_partial",
    "companions",
    "copy",
    "destination",
    "discover",
    "error_text",
    "is_bag",
    "move",
    "not_bags",
    "read_manifest",
    "stored_path",
    "write_error",
]


@dataclass(frozen=True)
class Layout:
    """Absolute paths of the ingest flow's folders.

    Attributes:
        root: Project directory.
        landing: Drop zone of new bags.
        raw: Store of ingested bags.
        quarantine: Bags that failed, with their errors.
        store: The tracks partition store (``tracks/``, ``manifest.parquet``).
    """

    root: Path
    landing: Path
    raw: Path
    quarantine: Path
    store: Path

    @classmethod
    def from_params(cls, root: str | Path, params: OrchestrationParams) -> Layout:
        """Resolve the layout of ``params`` against the project directory ``root``."""
        root = Path(root).resolve()
        return cls(
            root=root,
            landing=root / params.landing,
            raw=root / params.raw,
            quarantine=root / params.quarantine,
            store=root / params.store,
        )

    @property
    def manifest(self) -> Path:
        """The manifest table."""
        return PartitionStore(self.store).manifest_path

    def partitions(self) -> PartitionStore:
        """The partition store."""
        return PartitionStore(self.store)

    def relative(self, path: Path) -> str:
        """``path`` relative to the project directory (as stored in the manifest)."""
        return path.relative_to(self.root).as_posix()


def discover(landing: Path) -> list[Path]:
    """Bags in the landing zone, sorted by name (missing folder: none)."""
    return find_bags(landing)


def not_bags(landing: Path, bags: list[Path]) -> list[Path]:
    """Entries of the landing zone that are neither bags, companions, hidden nor sensors.yaml."""
    if not landing.is_dir():
        return []
    names = {b.name for b in bags}
    return sorted(
        p
        for p in landing.iterdir()
        if p.name not in names
        and p.name != "sensors.yaml"
        and not p.name.startswith(".")
        and p.suffix not in (".part", ".tmp")
        and not any(p.name.startswith(n + ".") for n in names)
    )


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


def read_manifest(path: Path) -> pd.DataFrame:
    """The manifest table at ``path`` (validated), or an empty one with the manifest columns."""
    return PartitionStore(Path(path).parent).read_manifest()


def stored_path(layout: Layout, status: str, recorded: str | None, name: str) -> Path:
    """Where a known bag lives: the manifest's ``path`` if it resolves inside its folder.

    The folder is ``raw`` for an ingested bag, ``quarantine`` for a quarantined one. A recorded
    path that escapes it (``../../outside/evil.bag``) is never used: the bag's own name in
    that folder is.

    Raises:
        InputError: Even the bag's name escapes the folder.
    """
    folder = layout.raw if status == INGESTED else layout.quarantine
    if recorded:
        try:
            candidate = inside(layout.root, recorded)
            if candidate.parent == folder.resolve():
                return candidate
        except InputError:
            pass
    target = inside(folder, Path(name).name)
    if target.parent != folder.resolve():
        raise InputError(f"{name}: not a bag name")
    return target


def destination(folder: Path, name: str, bag: str, claimed: Collection[Path] = ()) -> Path:
    """Where a bag named ``name`` goes in ``folder``: its name, or ``<id8>-<name>`` if taken.

    ``claimed`` are the targets already given to other bags of this run (not moved yet).
    """
    target = inside(folder, Path(name).name)
    if (target.exists() and bag_id(target) != bag) or target in claimed:
        target = folder.resolve() / f"{short(bag)[:8]}-{Path(name).name}"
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


def clean_partial(*folders: Path) -> list[Path]:
    """Remove what killed runs left in the bag folders: ``.<bag>.part`` copies, JSON temporaries.

    Returns:
        The entries removed.
    """
    removed = []
    for folder in folders:
        if not folder.is_dir():
            continue
        for path in folder.iterdir():
            if not path.name.startswith("."):
                continue
            if path.name.endswith(".part"):
                shutil.rmtree(path) if path.is_dir() else path.unlink()
                removed.append(path)
            elif path.is_file() and path.name.endswith(".json"):
                path.unlink()
                removed.append(path)
    return removed


def write_error(
    quarantine: Path, name: str, bag: str, error: str, error_type: str, moved_from: str = ""
) -> Path:
    """Write ``<name>.error.json`` beside a quarantined bag.

    ``moved_from`` is the bag's name in ``raw/`` when a stored bag failed its re-read: a run
    interrupted before that move finishes it from there (:func:`unfinished_quarantine`).
    """
    record = {
        "bag_id": bag,
        "name": name,
        "error": error,
        "error_type": error_type,
        "at": datetime.now(UTC).isoformat(timespec="seconds"),
    }
    if moved_from:
        record["moved_from"] = moved_from
    return write_json(record, inside(quarantine, f"{Path(name).name}.error.json"))


def unfinished_quarantine(layout: Layout, manifest: pd.DataFrame) -> list[tuple[Path, Path]]:
    """``(raw bag, quarantine target)`` of stored bags quarantined but not moved yet.

    A stored bag whose re-read failed is committed as quarantined before it leaves ``raw/``;
    its error file names where it was (``moved_from``), so the next run finishes the move.
    """
    moves = []
    for rec in manifest[manifest["status"] == QUARANTINED].to_dict("records"):
        target = stored_path(layout, QUARANTINED, rec["path"], rec["name"])
        if target.exists():
            continue
        origin = _error_field(target.with_name(f"{target.name}.error.json"), "moved_from")
        source = inside(layout.raw, Path(origin).name) if origin else None
        if source is not None and source.exists():
            moves.append((source, target))
    return moves


def error_text(path: Path) -> str:
    """The error recorded for a quarantined bag (empty when none)."""
    return _error_field(path, "error")


def _error_field(path: Path, key: str) -> str:
    """One field of an error file (empty when the file or the field is missing or unreadable)."""
    try:
        return str(json.loads(path.read_text()).get(key, ""))
    except (OSError, ValueError, AttributeError):
        return ""
