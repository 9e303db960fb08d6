"""Typed readers of the metrics files (DESIGN.md, "Metrics files"): one reader per file.

Every pipeline metrics file is a JSON object with one top-level key per dataset; the top-level
keys of each dataset entry hold the **runtime view** (what the gate reads), and further views
sit beside them under ``"views"`` (``{"paper": {...}}``). The readers here are the one place that
knows those layouts; the summary stage, the registry, the gate, the report and the demo read
the metrics through them.

* :func:`read_trajectory` — ``metrics/trajectory.json``: ``t_pred``, ADE/FDE curves per model.
* :func:`read_clustering` — ``metrics/clustering.json``: K, method, silhouettes, levels, naming.
* :func:`read_classifier` — ``metrics/classifier.json``: accuracy per input set and kernel.
* :func:`read_risk` — ``metrics/risk.json``: accuracy, confusion, per-level miss rates.
* :func:`read_speed` — ``metrics/speed/<ds>.json``: measured speeds (untracked side file).

Numbers are checked for type: a string or a boolean where a number belongs is an
:class:`~prlp.errors.InputError` naming the file and the dotted key (never silently a number).
A missing optional number is ``None``. Ranges are not checked here (that is the gate's rule).
With ``lenient=True`` (the promotion gate's reading, :func:`parse_risk`) a value of the wrong
type reads as absent instead (``None``, an empty block): only JSON numbers count, and the gate
rejects absent numbers. A top-level ``"views"`` key (:data:`RESERVED_KEYS`) is no dataset.

The package: :mod:`prlp.metrics.entries` holds the typed entries (one parser per file),
:mod:`prlp.metrics.readers` the file readers and the headline, and ``_checks`` the type checks
they share; everything public is imported here.
"""

from prlp.metrics.entries import (
    ALERT,
    DANGEROUS,
    INPUT_SETS,
    ClassifierMetrics,
    ClusteringMetrics,
    KernelScore,
    Naming,
    RiskMetrics,
    TrajectoryMetrics,
)
from prlp.metrics.readers import (
    METRIC_FILES,
    RESERVED_KEYS,
    headline,
    parse_clustering,
    parse_risk,
    read_classifier,
    read_clustering,
    read_entry,
    read_risk,
    read_speed,
    read_trajectory,
)

__all__ = [
    "ALERT",
    "DANGEROUS",
    "INPUT_SETS",
    "METRIC_FILES",
    "RESERVED_KEYS",
    "ClassifierMetrics",
    "ClusteringMetrics",
    "KernelScore",
    "Naming",
    "RiskMetrics",
    "TrajectoryMetrics",
    "headline",
    "parse_clustering",
    "parse_risk",
    "read_classifier",
    "read_clustering",
    "read_entry",
    "read_risk",
    "read_speed",
    "read_trajectory",
]
