"""Readers of the metrics files (one per step) and the headline scalars of a dataset."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from prlp.io import read_json
from prlp.metrics._checks import T, _mapping, _Where
from prlp.metrics.entries import (
    INPUT_SETS,
    ClassifierMetrics,
    ClusteringMetrics,
    RiskMetrics,
    TrajectoryMetrics,
)

METRIC_FILES: tuple[str, ...] = ("trajectory", "clustering", "classifier", "risk")
"""The metrics files of the pipeline, one per step (``metrics/<step>.json``)."""

RESERVED_KEYS = frozenset({"views"})
"""Top-level keys of a metrics file that are not datasets."""


# --------------------------------------------------------------------------- readers


def _datasets(data: Any, where: _Where, parse: Callable[[Any, _Where], T]) -> dict[str, T]:
    """Parse every dataset entry of a metrics object (the top level must be an object)."""
    top = _mapping(data, _Where(where.path))
    return {str(ds): parse(e, where / ds) for ds, e in top.items() if ds not in RESERVED_KEYS}


def _read(path: str | Path, parse: Callable[[Any, _Where], T], lenient: bool) -> dict[str, T]:
    path = Path(path)
    return _datasets(read_json(path), _Where(path, lenient=lenient), parse)


def read_trajectory(path: str | Path, *, lenient: bool = False) -> dict[str, TrajectoryMetrics]:
    """``metrics/trajectory.json`` (or a per-dataset part): ``{dataset: TrajectoryMetrics}``.

    Every ``read_<step>`` reader has this contract.

    Args:
        path: The metrics file.
        lenient: Read values of the wrong type as absent instead of raising (module doc).

    Raises:
        InputError: The file is missing, not JSON, not an object, or (unless lenient) an
            entry is malformed.
    """
    return _read(path, TrajectoryMetrics.parse, lenient)


def read_clustering(path: str | Path, *, lenient: bool = False) -> dict[str, ClusteringMetrics]:
    """``metrics/clustering.json``: ``{dataset: ClusteringMetrics}`` (see read_trajectory)."""
    return _read(path, ClusteringMetrics.parse, lenient)


def read_classifier(path: str | Path, *, lenient: bool = False) -> dict[str, ClassifierMetrics]:
    """``metrics/classifier.json``: ``{dataset: ClassifierMetrics}`` (see read_trajectory)."""
    return _read(path, ClassifierMetrics.parse, lenient)


def read_risk(path: str | Path, *, lenient: bool = False) -> dict[str, RiskMetrics]:
    """``metrics/risk.json``: ``{dataset: RiskMetrics}`` (see read_trajectory)."""
    return _read(path, RiskMetrics.parse, lenient)


def parse_risk(content: Any, *, lenient: bool = False) -> dict[str, RiskMetrics]:
    """The content of ``metrics/risk.json`` already in memory, read as :func:`read_risk` does.

    Args:
        content: ``{dataset: {"accuracy": a, "error": {level: miss rate}, ...}}``.
        lenient: Read values of the wrong type as absent (the gate's reading: a string, a
            boolean or a list is not a number, and an absent number rejects the candidate).

    Raises:
        InputError: ``content`` is not an object, or (unless lenient) an entry is malformed.
    """
    return _datasets(content, _Where(None, lenient=lenient), RiskMetrics.parse)


def parse_clustering(content: Any, *, lenient: bool = False) -> dict[str, ClusteringMetrics]:
    """The content of ``metrics/clustering.json`` already in memory (see :func:`parse_risk`)."""
    return _datasets(content, _Where(None, lenient=lenient), ClusteringMetrics.parse)


_READERS: dict[str, Callable[[str | Path], dict[str, Any]]] = {
    "trajectory": read_trajectory,
    "clustering": read_clustering,
    "classifier": read_classifier,
    "risk": read_risk,
}


def read_entry(folder: str | Path, step: str, dataset: str) -> Any | None:
    """One dataset's entry of ``<folder>/<step>.json`` (merged file or a part); None if absent.

    Args:
        folder: Folder of the metrics file (``metrics`` or ``data/metrics/<dataset>``).
        step: One of :data:`METRIC_FILES`.
        dataset: Dataset name.

    Raises:
        InputError: The file exists but is malformed.
    """
    if step not in _READERS:
        raise ValueError(f"step must be one of {', '.join(METRIC_FILES)}, got {step!r}")
    path = Path(folder) / f"{step}.json"
    return _READERS[step](path).get(dataset) if path.exists() else None


def read_speed(path: str | Path) -> dict[str, Any]:
    """A measured-speed side file (``metrics/speed/<ds>.json``): ``{}`` when absent.

    These numbers (observations or predictions per second) depend on the machine, so they live
    outside the DVC-tracked outputs; nothing compares them run to run.

    Raises:
        InputError: The file exists but is not a JSON object.
    """
    path = Path(path)
    if not path.exists():
        return {}
    return dict(_mapping(read_json(path), _Where(path)))


def headline(folder: str | Path, dataset: str) -> dict[str, Any]:
    """The headline scalars of one dataset (the DVC metrics table row; runtime view).

    ADE/FDE of both models at ``t_pred``, K, method and silhouette of the clustering, accuracy
    of the chosen SVMs, accuracy and Dangerous/Alert miss rates of the future risk levels.
    Missing entries are left out (``dvc metrics show`` cannot show lists or nulls usefully).

    Args:
        folder: Folder of ``<step>.json`` files holding ``dataset`` (merged or parts).
        dataset: Dataset name.

    Returns:
        A flat mapping of scalars, keys sorted as written by :func:`prlp.io.write_json`.
    """
    out: dict[str, Any] = {}
    traj: TrajectoryMetrics | None = read_entry(folder, "trajectory", dataset)
    if traj is not None:
        for metric in ("ade", "fde"):
            for model in ("lstm", "cv"):
                out[f"{metric}_{model}"] = traj.at(metric, model)
    clus: ClusteringMetrics | None = read_entry(folder, "clustering", dataset)
    if clus is not None:
        out["k"] = clus.k
        out["cluster_method"] = clus.method
        out["silhouette"] = clus.silhouette.get(clus.method or "")
    clf: ClassifierMetrics | None = read_entry(folder, "classifier", dataset)
    if clf is not None:
        for inputs in INPUT_SETS:
            out[f"svm_{inputs}_kernel"] = clf.best.get(inputs)
            out[f"svm_{inputs}_accuracy"] = clf.accuracy(inputs)
    risk: RiskMetrics | None = read_entry(folder, "risk", dataset)
    if risk is not None:
        out["risk_accuracy"] = risk.accuracy
        out["dangerous_error"] = risk.dangerous_error
        out["alert_error"] = risk.alert_error
    return {
        k: v
        for k, v in out.items()
        if v is not None and not (isinstance(v, float) and not math.isfinite(v))
    }
