"""Well-known locations and the one bag finder.

The repository root, the shared public data, the work directory of embedded stores, and what
counts as a drive recording (:func:`is_bag`, :func:`find_bags`): every part of the project that
looks for bags (the ingest CLI and flow, ``prlp predict``, the DVC pipeline) asks here.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = [
    "BAG_SUFFIXES",
    "PARTIAL_SUFFIXES",
    "REPO_ROOT",
    "bag_format",
    "find_bags",
    "is_bag",
    "shared_data_dir",
    "work_dir",
]

REPO_ROOT = Path(__file__).resolve().parent.parent

BAG_SUFFIXES: tuple[str, ...] = (".bag", ".mcap", ".sqlite3", ".db3")
"""Names of bags: ROS 1 ``STEM.bag`` files, single ``STEM.mcap`` files, ROS 2 bag folders
(``STEM.mcap/``, ``STEM.sqlite3/``, ``STEM.db3/`` or any folder holding a ``metadata.yaml``
or a ``.mcap``/``.db3`` storage file)."""

PARTIAL_SUFFIXES: tuple[str, ...] = (".part", ".tmp")
"""Suffixes of uploads still in progress: never bags."""

_STORAGE_SUFFIXES = (".mcap", ".db3", ".sqlite3")


def shared_data_dir() -> Path:
    """Folder of the public datasets: ``$PRLP_SHARED_DATA``, else ``../shared/data``."""
    env = os.environ.get("PRLP_SHARED_DATA")
    return Path(env).resolve() if env else (REPO_ROOT.parent / "shared" / "data").resolve()


def work_dir() -> Path:
    """Where embedded stores live (MLflow sqlite, DVC remote): ``$PRLP_HOME`` or ``./.prlp``."""
    return Path(os.environ.get("PRLP_HOME", ".prlp")).resolve()


def bag_format(path: str | Path) -> str | None:
    """The format of a drive recording: ``ros1``, ``mcap``, ``sqlite3``, or None if not a bag.

    Hidden entries and partial uploads (``.part``, ``.tmp``) are not bags. A ROS 2 folder is
    told by its storage files (``*.mcap`` → ``mcap``, ``*.db3``/``*.sqlite3`` → ``sqlite3``),
    else by its ``metadata.yaml`` and name suffix.
    """
    path = Path(path)
    if path.name.startswith(".") or path.suffix in PARTIAL_SUFFIXES:
        return None
    if path.is_file():
        if path.suffix == ".bag":
            return "ros1"
        if path.suffix == ".mcap":
            return "mcap"
        return None
    if not path.is_dir():
        return None
    suffixes = {p.suffix for p in path.iterdir() if not p.name.startswith(".")}
    if ".mcap" in suffixes:
        return "mcap"
    if suffixes & {".db3", ".sqlite3"}:
        return "sqlite3"
    if (path / "metadata.yaml").is_file() and path.suffix in _STORAGE_SUFFIXES:
        return "mcap" if path.suffix == ".mcap" else "sqlite3"
    return None


def is_bag(path: str | Path) -> bool:
    """Whether ``path`` is a complete drive recording (see :func:`bag_format`)."""
    return bag_format(path) is not None


def find_bags(folder: str | Path) -> list[Path]:
    """The bags directly under ``folder``, sorted by name (a missing folder has none).

    Other files (``sensors.yaml``, partial uploads, hidden files) are ignored.
    """
    folder = Path(folder)
    if not folder.is_dir():
        return []
    return sorted((p for p in folder.iterdir() if is_bag(p)), key=lambda p: p.name)
