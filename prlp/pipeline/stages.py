"""The ``import`` stage: a dataset's source → its tracks table, in the stage's one process.

``dvc.yaml`` calls ``prlp pipeline import DATASET`` (:mod:`prlp.commands.pipeline`); the public
datasets go through their adapters, the drive bags are read from the ingest's per-bag tracks
partitions (never perceived again). No second Python process is started.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from prlp.config import Params
from prlp.errors import ConfigError, InputError, located
from prlp.io import require_folder, write_json, write_parquet
from prlp.pipeline.sources import EXTERNAL, SOURCES

__all__ = ["BAGS_FILE", "TRACKS_FILE", "import_dataset"]

TRACKS_FILE = "tracks.parquet"
"""The tracks table of a dataset, in its import folder ``data/interim/<dataset>/``."""

BAGS_FILE = "bags.json"
"""The bag ids behind the bags dataset's tracks (lineage of MLflow runs), beside them."""


def _tracks(dataset: str, src: Path, params: Params) -> tuple[pd.DataFrame, list[str] | None]:
    adapter = SOURCES[dataset].adapter
    if adapter == "kitti":
        from prlp.datasets import load_kitti

        return load_kitti(src, params.import_), None
    if adapter == "vci":
        from prlp.datasets import load_vci

        return load_vci(src, params.import_, dataset), None
    from prlp.bags.partitions import collect_tracks

    tracks = collect_tracks(src)
    return tracks, sorted({str(b) for b in tracks["bag_id"]}) if "bag_id" in tracks else []


def import_dataset(dataset: str, params: Params, root: Path, out: Path) -> Path:
    """Turn a dataset's source into ``out/tracks.parquet`` (plus ``bags.json`` for bags).

    KITTI and VCI go through their adapters (:mod:`prlp.datasets`); the drive bags are **not**
    perceived again: the ingest wrote one tracks partition per good bag and
    :func:`prlp.bags.partitions.collect_tracks` reads the set into one validated table.

    Args:
        dataset: Dataset name of :data:`~prlp.pipeline.sources.SOURCES`.
        params: The validated params.
        root: Project directory.
        out: Output folder (the stage's output), relative to ``root`` or absolute.

    Returns:
        The tracks file.

    Raises:
        ConfigError: Unknown dataset.
        InputError: The source link is missing or holds no data.
    """
    if dataset not in SOURCES:
        raise ConfigError(f"datasets: unknown dataset {dataset!r} (known: {', '.join(SOURCES)})")
    src = root / EXTERNAL / dataset
    if not src.exists():
        raise InputError(located(src, "source link missing (run the `sources` stage first)"))
    out = require_folder(root / out, "the stage's output folder")
    present = sorted(p.name for p in out.glob("*"))
    others = [name for name in present if name not in {TRACKS_FILE, BAGS_FILE}]
    if others:  # the folder holds exactly what this stage writes
        raise InputError(
            located(
                out,
                f"holds files this stage does not write ({', '.join(others[:5])}): give the "
                "stage's own folder (dvc.yaml: data/interim/<dataset>) or an empty one; "
                "nothing was deleted",
            )
        )
    tracks, bag_ids = _tracks(dataset, src, params)
    out.mkdir(parents=True, exist_ok=True)
    if bag_ids is None:
        (out / BAGS_FILE).unlink(missing_ok=True)  # another source's bag list would be stale
    path = write_parquet(tracks, out / TRACKS_FILE)
    if bag_ids is not None:
        write_json({"dataset": dataset, "bag_ids": bag_ids}, out / BAGS_FILE)
    return path
