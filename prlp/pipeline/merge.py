"""The ``merge`` and ``summary`` stages: per-dataset metrics parts → the contract files.

Every per-dataset stage owns its part ``data/metrics/<dataset>/<step>.json`` (DVC forbids two
stages writing one file); ``merge`` builds ``metrics/<step>.json`` with one top-level key per
dataset (the metrics contract), ``summary`` the headline scalars DVC shows as its metrics.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from prlp.errors import InputError, located
from prlp.io import read_json, write_json
from prlp.metrics import METRIC_FILES, headline

__all__ = ["merge_metrics", "write_summary"]


def merge_metrics(
    datasets: Sequence[str], parts: Path, out: Path, steps: Sequence[str] = METRIC_FILES
) -> list[Path]:
    """Merge per-dataset metrics parts into one file per step, keyed by dataset.

    Args:
        datasets: Datasets to merge, in order (``params.datasets``: a dataset removed from
            params.yaml leaves no stale key behind).
        parts: Folder of the parts, ``<parts>/<dataset>/<step>.json``.
        out: Folder of the merged files, ``<out>/<step>.json``.
        steps: Metrics steps to merge.

    Returns:
        The merged files.

    Raises:
        InputError: A part is missing, or does not hold exactly its dataset's key.
    """
    written = []
    for step in steps:
        merged: dict[str, Any] = {}
        for dataset in datasets:
            path = parts / dataset / f"{step}.json"
            data = read_json(path)
            if not isinstance(data, dict) or list(data) != [dataset]:
                keys = list(data) if isinstance(data, dict) else type(data).__name__
                raise InputError(
                    located(path, f"expected the single top-level key {dataset!r}, got {keys}")
                )
            merged[dataset] = data[dataset]
        written.append(write_json(merged, out / f"{step}.json"))
    return written


def write_summary(dataset: str, parts: Path, out: Path) -> Path:
    """Write the headline scalars of one dataset (:func:`prlp.metrics.headline`) to ``out``.

    ``dvc metrics show`` flattens every numeric leaf of every metrics file into a column and
    cannot show lists, so the contract files are too wide to read there; this summary, one file
    per dataset (one table row each), is what the pipeline declares as DVC metrics.
    """
    folder = parts / dataset
    scalars = headline(folder, dataset)
    if not scalars:  # an empty summary would replace the last one and exit 0
        raise InputError(
            located(folder, f"no metrics part of dataset {dataset!r} (run its stages first)")
        )
    return write_json(scalars, out)
