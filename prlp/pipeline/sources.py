"""Where each dataset's input lives, and the ``sources`` stage that links it into the project.

``dvc.yaml`` runs one ``foreach`` body per dataset of ``params.yaml``. The first stage of each,
``prlp pipeline sources DATASET``, validates the **whole** params file (so a bad key anywhere stops
the first stage) and links ``data/external/<dataset>`` to the dataset's input: a folder of the
shared public data (``$PRLP_SHARED_DATA``, default ``../shared/data``), or, for the drive bags,
the per-bag tracks partitions the ingest wrote (``data/interim/tracks``; the marker file then
records the hash of the ingest's manifest beside it). The import stage depends on that link,
so ``dvc.lock`` names the same path on every machine while DVC still hashes the real files
behind it. DVC cannot read environment variables, hence a stage that runs every time (it is
cheap) and resolves the folder anew.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

from prlp.config import TRACKS_STORE, Params
from prlp.errors import ConfigError, InputError, located
from prlp.io import write_json
from prlp.paths import shared_data_dir

__all__ = [
    "EXTERNAL",
    "PARTITIONS",
    "SOURCES",
    "Source",
    "check_datasets",
    "link_source",
    "manifest_digest",
    "source_dir",
]

EXTERNAL = Path("data/external")
"""Folder of the source links, relative to the project directory."""

PARTITIONS = Path(TRACKS_STORE) / "tracks"
"""The per-bag tracks partitions of the ingest (``<bag_id>.parquet``), relative to the project."""

MANIFEST = "manifest.parquet"
"""The ingest's manifest, beside the partitions folder (``data/interim/manifest.parquet``)."""


@dataclass(frozen=True)
class Source:
    """Where a dataset's input lives and how the import stage reads it.

    Attributes:
        adapter: ``kitti`` | ``vci`` | ``bags``.
        folder: Folder under the shared public data, or (``bags``) under the project.
        public: Whether the folder is under the shared public data.
    """

    adapter: str
    folder: str
    public: bool = True


SOURCES: dict[str, Source] = {
    "kitti": Source("kitti", "kitti-tracking"),
    "vci-dut": Source("vci", "vci-dut"),
    "vci-citr": Source("vci", "vci-citr"),
    "bags": Source("bags", PARTITIONS.as_posix(), public=False),
}
"""The datasets the pipeline knows, by the name used in ``params.yaml`` ``datasets``."""


def _unknown(name: str) -> str:
    return f"datasets: unknown dataset {name!r} (known: {', '.join(SOURCES)})"


def check_datasets(params: Params, params_path: Path, dataset: str | None = None) -> None:
    """Every dataset of ``params.datasets`` is known, and ``dataset`` (if given) is listed.

    Raises:
        ConfigError: An unknown dataset, or ``dataset`` not listed; names the params file.
    """
    unknown = [name for name in params.datasets if name not in SOURCES]
    if unknown:
        raise ConfigError(located(params_path, _unknown(unknown[0])))
    if dataset is not None and dataset not in params.datasets:
        raise ConfigError(located(params_path, f"datasets: {dataset!r} is not listed"))


def source_dir(dataset: str, root: Path, shared: Path | None = None) -> Path:
    """The real folder holding a dataset's input.

    Args:
        dataset: A dataset name of :data:`SOURCES`.
        root: Project directory.
        shared: Shared public data folder (default :func:`prlp.paths.shared_data_dir`).

    Raises:
        ConfigError: Unknown dataset name.
        InputError: The folder does not exist.
    """
    if dataset not in SOURCES:
        raise ConfigError(_unknown(dataset))
    src = SOURCES[dataset]
    base = (shared or shared_data_dir()) if src.public else root
    path = (base / src.folder).resolve()
    if not path.is_dir():
        hint = (
            " (set PRLP_SHARED_DATA)"
            if src.public
            else " (ingest bags first: `prlp flow ingest`, or `dvc pull`)"
        )
        raise InputError(located(path, f"source folder of dataset {dataset!r} not found{hint}"))
    return path


def link_source(dataset: str, params: Params, params_path: Path, root: Path, marker: Path) -> Path:
    """Link ``data/external/<dataset>`` to its source and write the stage's marker file.

    Args:
        dataset: Dataset name (must be listed in ``datasets`` of params.yaml).
        params: The validated params (of ``params_path``).
        params_path: The params file (named in errors).
        root: Project directory.
        marker: JSON file naming the dataset's adapter (the stage's output; constant content,
            it only orders the import stage after this one).

    Returns:
        The link path.

    Raises:
        ConfigError: The dataset is unknown or not listed.
        InputError: The source folder does not exist, or the link path is a real folder.
    """
    check_datasets(params, params_path, dataset)
    target = source_dir(dataset, root)
    link = root / EXTERNAL / dataset
    link.parent.mkdir(parents=True, exist_ok=True)
    # inside the project the link is relative, so a copied workspace (dvc exp --temp) works
    src = SOURCES[dataset]
    pointee = str(target) if src.public else os.path.relpath(target, link.parent)
    if link.is_symlink() or link.exists():
        if link.is_symlink() and os.readlink(link) == pointee:
            pointee = ""
        elif link.is_symlink() or link.is_file():
            link.unlink()
        else:
            raise InputError(located(link, "is a real folder; expected a link (remove it)"))
    if pointee:
        tmp = link.with_name(f".{link.name}.tmp")
        if tmp.is_symlink() or tmp.exists():
            tmp.unlink()
        tmp.symlink_to(pointee, target_is_directory=True)
        os.replace(tmp, link)
    content: dict[str, str] = {"dataset": dataset, "adapter": src.adapter, "source": src.folder}
    if src.adapter == "bags":  # which partitions are good is the manifest's word: track it
        content["manifest"] = manifest_digest(target.parent / MANIFEST)
    write_json(content, marker)
    return link


MANIFEST_KEYS: tuple[str, ...] = ("bag_id", "scene", "status", "rows", "ingest_key", "partition")
"""The manifest columns that decide what the import reads (which partitions, of which bags)."""


def manifest_digest(path: Path) -> str:
    """``sha256:<hex>`` of what the import reads from an ingest manifest (empty when absent).

    Only :data:`MANIFEST_KEYS`, rows sorted by bag id, in canonical JSON: the error messages
    and the bag paths (absolute where the bags were given so, and in a quarantine message)
    differ from one clone to another, and must not change ``dvc.lock``.
    """
    if not path.is_file():
        return ""
    import pandas as pd

    table = pd.read_parquet(path, columns=list(MANIFEST_KEYS)).sort_values("bag_id")
    records = table.astype(object).where(table.notna(), None).to_dict(orient="records")
    text = json.dumps(records, sort_keys=True, separators=(",", ":"), default=_plain)
    return "sha256:" + hashlib.sha256(text.encode("utf-8")).hexdigest()


def _plain(value: object) -> object:
    """A numpy scalar as the Python number it holds (for the canonical JSON)."""
    item = getattr(value, "item", None)
    return item() if callable(item) else str(value)
