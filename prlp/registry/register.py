"""Register a retrain run's models as one bundle and gate it: ``prlp registry log``.

:func:`register_and_gate` reads the candidate's metrics once
(:class:`prlp.registry.candidate.CandidateMetrics`), refuses metrics of another model or
another lock, logs and registers the bundle (:mod:`prlp.registry.models`), and hands the new
``prlp-risk`` version to :func:`prlp.registry.promotion.gate_version`, which moves the aliases.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pandas as pd

from prlp.config import MlflowParams, Params
from prlp.registry.candidate import CandidateMetrics, check_lineage, check_same_model
from prlp.registry.client import check_reachable, make_client, with_retries
from prlp.registry.gate import GateDecision, GateMetrics
from prlp.registry.model_files import ModelParts
from prlp.registry.models import RISK, log_models, register_bundle
from prlp.registry.promotion import (
    CHAMPION,
    METRICS_TAG,
    gate_version,
    stored_metrics,
    version_by_alias,
)
from prlp.registry.rules import rules_tags

if TYPE_CHECKING:
    from mlflow import MlflowClient

__all__ = ["register_and_gate"]


def register_and_gate(
    run_id: str,
    parts: ModelParts | Path,
    metrics: Mapping[str, Any] | Path,
    params: Params,
    *,
    example: pd.DataFrame | None = None,
    audit_id: str | None = None,
    evaluate_champion: Callable[[Path], Mapping[str, Any]] | None = None,
    client: MlflowClient | None = None,
    clustering: Mapping[str, Any] | None = None,
    dataset: str | None = None,
) -> GateDecision:
    """Log the models of a retrain run, register them as one bundle, and gate the risk model.

    Args:
        run_id: The retrain (parent) run from :func:`prlp.registry.tracking.log_retrain`.
        parts: The models on disk, or the directory written by ``RiskPredictor.save``.
        metrics: Content of ``metrics/risk.json`` (or its path, or the metrics directory; a
            path also gives ``clustering.json`` beside it).
        params: The validated params (``gate`` and ``mlflow`` sections are read).
        example: Input example for ``prlp-risk`` (default: a small synthetic track).
        audit_id: Id of the audit set behind ``metrics`` (default: the run's ``prlp.audit_id``).
        evaluate_champion: Called with the downloaded champion predictor directory when the
            champion's stored metrics come from a different audit set; returns its risk metrics
            on the candidate's audit set. Without it such a candidate is rejected.
        client: MLflow client (default: :func:`prlp.registry.client.make_client`).
        clustering: Content of ``metrics/clustering.json`` (its ``naming.ok`` per dataset);
            default: read beside ``metrics`` when that is a path.
        dataset: The dataset whose pipeline built ``parts`` (``models/<dataset>/predictor``):
            its ``risk.json`` entry must have scored the trajectory model, kernel and operating
            point the predictor serves, and the versions are tagged
            ``prlp.registered_dataset``. The other datasets' entries are the same recipe's
            models on their own data (the recipe must pass there too).

    Returns:
        The gate decision (``decision.version`` is the new ``prlp-risk`` version); the
        candidate must cover ``params.datasets``.

    Raises:
        RegistryUnavailableError: The server did not answer after the retries (nothing registered).
        PRLPError: Registration failed (partial versions deleted).
    """
    mp = params.mlflow
    client = client or make_client(mp)
    candidate = CandidateMetrics.load(metrics, clustering)
    if not isinstance(parts, ModelParts):
        parts = ModelParts.from_predictor_dir(parts)
    check_same_model(candidate, Path(parts.predictor), dataset)
    check_reachable(client, mp)
    run = with_retries(lambda: client.get_run(run_id), "read the run", mp, client.tracking_uri)
    check_lineage(candidate.files, run.data.tags, Path(parts.predictor))
    audit_id = audit_id or run.data.tags.get("prlp.audit_id")
    recipe_id = run.data.tags.get("prlp.recipe_id")
    cand = GateMetrics.from_risk(
        candidate.risk,
        audit_id=audit_id,
        clustering=candidate.clustering,
        recipe_id=recipe_id,
    )
    logged = log_models(client, run_id, parts, mp, example)
    tags = {METRICS_TAG: cand.to_json(), "prlp.datasets": ",".join(sorted(cand.datasets))}
    for ds, m in sorted(cand.datasets.items()):
        tags[f"prlp.metric.{ds}.accuracy"] = f"{m.accuracy:.6g}"
        tags[f"prlp.metric.{ds}.dangerous_error"] = f"{m.dangerous_error:.6g}"
        tags[f"prlp.metric.{ds}.alert_error"] = f"{m.alert_error:.6g}"
        tags[f"prlp.metric.{ds}.false_warning"] = f"{m.false_warning:.6g}"
        tags[f"prlp.metric.{ds}.naming_ok"] = str(m.naming_ok).lower()
    if audit_id:
        tags["prlp.audit_id"] = audit_id
    if dataset:
        tags["prlp.registered_dataset"] = dataset
    tags |= rules_tags(params.gate, params.datasets)  # the rules every later gate is held to
    versions = register_bundle(client, run_id, logged, tags, mp)
    overrides = _reevaluate_champion(client, cand, evaluate_champion, mp)
    return gate_version(
        client,
        str(versions[RISK].version),
        params.gate,
        mp,
        required=params.datasets,
        champion_metrics=overrides,
    )


def _reevaluate_champion(
    client: MlflowClient,
    cand: GateMetrics,
    evaluate: Callable[[Path], Mapping[str, Any]] | None,
    mp: MlflowParams,
) -> dict[str, GateMetrics]:
    """Champion metrics on the candidate's audit set, when they differ and an evaluator exists."""
    champ = version_by_alias(client, RISK, CHAMPION)
    if champ is None or evaluate is None:
        return {}
    stored = stored_metrics(champ)
    if stored is not None and (stored.audit_id == cand.audit_id or not cand.audit_id):
        return {}
    import mlflow.artifacts

    with tempfile.TemporaryDirectory(prefix="prlp-champion-") as tmp:
        local = with_retries(
            lambda: mlflow.artifacts.download_artifacts(  # source, not models:/ (global URI)
                artifact_uri=champ.source, dst_path=tmp, tracking_uri=client.tracking_uri
            ),
            "download the champion",
            mp,
            client.tracking_uri,
        )
        from prlp.registry.serving import verify_model_dir

        risk = evaluate(verify_model_dir(Path(local)))  # checked MLmodel, its predictor folder
    return {champ.version: GateMetrics.from_risk_metrics(risk, audit_id=cand.audit_id)}
