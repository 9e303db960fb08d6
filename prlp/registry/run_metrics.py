"""The DVC metrics files of a retrain as MLflow metrics.

:func:`read_metrics` reads ``metrics/<stem>.json`` (:data:`prlp.metrics.METRIC_FILES`);
:func:`dataset_metrics` flattens one dataset's entries to ``{key: [(value, step), ...]}`` (the
child run's metrics); :func:`headline_metrics` keeps the few shown on the parent run.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from prlp.errors import InputError, located
from prlp.metrics import METRIC_FILES


def read_metrics(metrics_dir: Path) -> dict[str, dict[str, Any]]:
    """The DVC metrics files present under ``metrics_dir``, by stem (missing files are skipped).

    Raises:
        InputError: The folder does not exist or holds none of the metrics files; a file is not
            valid JSON or not a mapping of datasets.
    """
    metrics_dir = Path(metrics_dir)
    if not metrics_dir.is_dir():
        raise InputError(located(metrics_dir, "no such metrics folder"))
    if not any((metrics_dir / f"{stem}.json").exists() for stem in METRIC_FILES):
        names = ", ".join(f"{stem}.json" for stem in METRIC_FILES)
        raise InputError(located(metrics_dir, f"holds none of the metrics files ({names})"))
    out: dict[str, dict[str, Any]] = {}
    for stem in METRIC_FILES:
        path = metrics_dir / f"{stem}.json"
        if not path.exists():
            continue
        try:
            content = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise InputError(located(path, f"not valid JSON ({exc})")) from exc
        if not isinstance(content, dict):
            raise InputError(located(path, "expected one top-level key per dataset"))
        out[stem] = content
    return out


def dataset_metrics(metrics: Mapping[str, Mapping[str, Any]], dataset: str) -> dict[str, list]:
    """Flatten the metrics of one dataset to MLflow metrics ``{key: [(value, step), ...]}``.

    Lists are logged as one metric with steps (``trajectory.ade.lstm`` at step T = 1..8); the
    value at the production horizon is added as ``trajectory.ade.lstm.at_t_pred``. Level names are
    turned into safe keys (``Jointly Safe`` → ``jointly_safe``). Non-numeric leaves are skipped.
    """
    out: dict[str, list[tuple[float, int]]] = {}

    def put(key: str, value: Any, step: int = 0) -> None:
        if isinstance(value, bool) or not isinstance(value, int | float):
            return
        try:
            number = float(value)
        except OverflowError:  # an integer beyond float range: not a metric
            return
        if math.isfinite(number):
            out.setdefault(key, []).append((number, step))

    traj = metrics.get("trajectory", {}).get(dataset, {})
    t_pred = traj.get("t_pred")
    put("trajectory.t_pred", t_pred)
    study = traj.get("t_pred_study")  # the horizons the curves follow (default 1..n)
    for kind in ("ade", "fde"):
        for model, values in (traj.get(kind) or {}).items():
            if not isinstance(values, list):
                continue
            horizons = study if isinstance(study, list) else list(range(1, len(values) + 1))
            for horizon, value in zip(horizons, values, strict=False):
                put(f"trajectory.{kind}.{_key(model)}", value, int(horizon))
            if t_pred in horizons and horizons.index(t_pred) < len(values):
                put(f"trajectory.{kind}.{_key(model)}.at_t_pred", values[horizons.index(t_pred)])

    clus = metrics.get("clustering", {}).get(dataset, {})
    put("clustering.k", clus.get("k"))
    for method, value in (clus.get("silhouette") or {}).items():
        put(f"clustering.silhouette.{_key(method)}", value)
    for crit in ("aic", "bic"):
        for k, value in (clus.get(crit) or {}).items():
            if str(k).isdigit():
                put(f"clustering.{crit}", value, int(k))

    clf = metrics.get("classifier", {}).get(dataset, {})
    point = clf.get("operating_point") or {}  # the served Φ_all's (prlp.risk.operating_point)
    for name in ("dangerous_bias", "risky_bias"):
        put(f"classifier.operating_point.{name}", point.get(name))
    for level, value in ((point.get("calibration") or {}).get("miss") or {}).items():
        put(f"classifier.operating_point.training_miss.{_key(level)}", value)
    put(
        "classifier.operating_point.training_false_warning",
        (point.get("calibration") or {}).get("false_warning"),
    )
    for inputs, kernels in clf.items():
        if inputs == "operating_point":
            continue
        for kernel, numbers in (kernels if isinstance(kernels, dict) else {}).items():
            if not isinstance(numbers, dict):  # e.g. {"best": {"all": "gaussian"}}
                continue
            for name, value in numbers.items():
                put(f"classifier.{_key(inputs)}.{_key(kernel)}.{_key(name)}", value)

    risk = metrics.get("risk", {}).get(dataset, {})
    put("risk.accuracy", risk.get("accuracy"))
    for level, value in (risk.get("error") or {}).items():
        put(f"risk.error.{_key(level)}", value)
    put("risk.false_warning", risk.get("false_warning"))
    put("risk.missed_warning", risk.get("missed_warning"))
    for k, rates in ((risk.get("error_per_horizon") or {}).get("model") or {}).items():
        for level, value in (rates or {}).items():
            put(f"risk.error_per_horizon.{_key(level)}", value, int(k))
    for level, value in ((risk.get("now") or {}).get("error") or {}).items():
        put(f"risk.now.error.{_key(level)}", value)
    labels = risk.get("labels") or []
    for i, row in enumerate(risk.get("confusion") or []):
        for j, value in enumerate(row or []):
            if i < len(labels) and j < len(labels):
                put(f"risk.confusion.{_key(labels[i])}.{_key(labels[j])}", value)
    return out


def headline_metrics(metrics: Mapping[str, Mapping[str, Any]], dataset: str) -> dict[str, float]:
    """The few numbers shown per dataset on the parent run.

    Accuracy, miss rates, false warnings and the ADE at T_pred.
    """
    flat = dataset_metrics(metrics, dataset)
    keep = (
        "risk.accuracy",
        "risk.error.",
        "risk.false_warning",
        "trajectory.ade.lstm.at_t_pred",
    )
    return {
        f"{_key(dataset)}.{key}": values[-1][0]
        for key, values in flat.items()
        if key.startswith(keep)
    }


def _key(name: Any) -> str:
    """A metric-key-safe name: lower case, spaces and odd characters → ``_``."""
    return re.sub(r"[^0-9a-zA-Z_\-.]+", "_", str(name).strip()).strip("_").lower()
