"""The data summary of a run, written in one place: stats.json, stats.csv and a figure.

The files hold the paper's Table I per dataset and its Fig. 6 (feature distributions).

``prlp stats`` and the retrain flow's run report both call :func:`write_stats`, so the file has
one layout (``table_i``, ``paper_table_i``, ``quantiles``, ``inputs``) whoever writes it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from prlp.io import atomic_path, write_json
from prlp.report.summary import (
    PAPER_TABLE_I,
    feature_quantiles,
    plot_feature_distributions,
    table_one,
)

__all__ = ["StatsFiles", "write_stats"]


@dataclass(frozen=True)
class StatsFiles:
    """The files :func:`write_stats` wrote, and the Table I it computed."""

    json: Path
    csv: Path
    figure: Path
    table: pd.DataFrame


def write_stats(
    features: pd.DataFrame,
    out_dir: str | Path,
    inputs: Sequence[str | Path] = (),
    figure: str | Path | None = None,
) -> StatsFiles:
    """Write ``stats.json`` and ``stats.csv`` (Table I per dataset) and the distribution figure.

    Args:
        features: A features table (one or several datasets).
        out_dir: Folder of ``stats.json`` and ``stats.csv``.
        inputs: The features files the table came from (recorded in ``stats.json``).
        figure: Path of the PNG (default ``<out_dir>/feature_distributions.png``).

    Returns:
        The written files and the table.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    table = table_one(features)
    csv = out_dir / "stats.csv"
    with atomic_path(csv) as tmp:
        table.to_csv(tmp, float_format="%.4f")
    data = {
        "table_i": {str(k): dict(v) for k, v in table.to_dict(orient="index").items()},
        "paper_table_i": PAPER_TABLE_I,
        "quantiles": feature_quantiles(features),
        "inputs": [str(p) for p in inputs],
    }
    path = write_json(data, out_dir / "stats.json")
    png = plot_feature_distributions(
        features, Path(figure) if figure is not None else out_dir / "feature_distributions.png"
    )
    return StatsFiles(path, csv, png, table)
