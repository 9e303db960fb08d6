"""The run report of a retrain: built and logged to the MLflow run on every retrain.

It gathers, under ``<project>/reports/``, the data summary (:func:`prlp.report.stats.write_stats`
over the features of every dataset), the gate's decision (``gate.json``) and copies of the
metrics files, renders :func:`prlp.report.html.build_report` over them and the plots folder,
and logs ``report.html`` under ``report/`` of the run.
"""

from __future__ import annotations

import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from prlp.config import Params
from prlp.metrics import METRIC_FILES

__all__ = ["REPORT_DIR", "build_run_report"]

REPORT_DIR = Path("reports")
"""Folder of the run report inside the project (git-ignored)."""


def _features(root: Path, datasets: list[str]) -> tuple[Any, list[Path]]:
    import pandas as pd

    from prlp.io import read_parquet

    paths = [root / "data" / "processed" / ds / "features.parquet" for ds in datasets]
    paths = [p for p in paths if p.exists()]
    if not paths:
        return None, []
    return pd.concat([read_parquet(p) for p in paths], ignore_index=True), paths


def build_run_report(
    root: Path,
    params: Params,
    run_id: str,
    gate: Mapping[str, Any],
    *,
    title: str = "PRLP retrain report",
    meta: Mapping[str, str] | None = None,
    log: bool = True,
) -> Path:
    """Write ``<root>/reports/report.html`` for a retrain and log it to its MLflow run.

    Args:
        root: Project directory (after ``dvc repro``: ``metrics/``, ``plots/``, features).
        params: The validated params (``datasets``, ``mlflow``).
        run_id: The retrain's MLflow parent run.
        gate: The gate's decision as JSON-able data (``promote``, ``reason``, ``version``,
            ``checks`` ...), written to ``gate.json``.
        title: Page title.
        meta: More key/value lines under the title.
        log: Log the report to the MLflow run.

    Returns:
        The report path.
    """
    from prlp.io import write_json
    from prlp.report.html import build_report
    from prlp.report.stats import write_stats

    out = root / REPORT_DIR
    out.mkdir(parents=True, exist_ok=True)
    features, inputs = _features(root, list(params.datasets))
    figures: list[Path] = []
    if features is not None:
        stats = write_stats(features, out, [p.relative_to(root) for p in inputs])
        figures.append(stats.figure)
    write_json(dict(gate), out / "gate.json")
    for name in METRIC_FILES:
        src = root / "metrics" / f"{name}.json"
        if src.exists():
            shutil.copy2(src, out / f"{name}.json")
    lines = {"MLflow run": run_id, "datasets": ", ".join(params.datasets), **(meta or {})}
    report = build_report(
        out, root / "plots", out / "report.html", title=title, meta=lines, extra_figures=figures
    )
    if log:
        from prlp.registry.client import make_client

        make_client(params.mlflow).log_artifact(run_id, str(report), "report")
    return report
