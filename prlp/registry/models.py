"""Log and register the three models of a retrain (trajectory, classifier, risk).

Registered names: ``prlp-trajectory``, ``prlp-risk-classifier``, ``prlp-risk``.

Order (so that no half-registered bundle exists):

1. every model is saved locally, uploaded as an MLflow *logged model* of the retrain run and
   finalized ``READY``; a failure here marks it ``FAILED`` and registers nothing;
2. only then are registry versions created, tagged ``prlp.status=pending`` and linked by a common
   ``prlp.bundle`` id; if any creation fails, the versions already created in this bundle are
   deleted (best effort: when the server itself is gone, a leftover stays ``pending``);
3. finally every version is tagged ``prlp.status=registered``. The gate refuses versions that are
   not ``registered``, so a leftover is never aliased champion.

How each model is saved (formats, signature, the bundled code): :mod:`prlp.registry.model_files`.
"""

from __future__ import annotations

import contextlib
import tempfile
import uuid
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pandas as pd

from prlp.config import MlflowParams
from prlp.errors import PRLPError
from prlp.io import read_json
from prlp.registry.client import with_retries
from prlp.registry.model_files import (
    ModelParts,
    save_classifier_model,
    save_risk_model,
    save_trajectory_model,
)

if TYPE_CHECKING:
    from mlflow import MlflowClient
    from mlflow.entities import LoggedModel
    from mlflow.entities.model_registry import ModelVersion

TRAJECTORY = "prlp-trajectory"
CLASSIFIER = "prlp-risk-classifier"
RISK = "prlp-risk"
MODEL_NAMES = (TRAJECTORY, CLASSIFIER, RISK)


def log_models(
    client: MlflowClient,
    run_id: str,
    parts: ModelParts,
    params: MlflowParams,
    example: pd.DataFrame | None = None,
) -> dict[str, str]:
    """Save and upload the models as logged models of ``run_id``; nothing is registered yet.

    Returns:
        ``{registered model name: LoggedModel}`` (all finalized ``READY``).
    """
    experiment_id = client.get_run(run_id).info.experiment_id
    config = read_json(Path(parts.predictor) / "predictor.json")
    served = {key: config[key] for key in ("min_obs", "max_obs", "view") if key in config}
    savers: list[tuple[str, Any]] = [(RISK, lambda p: save_risk_model(parts, p, example))]
    if parts.classifier is not None:
        savers.insert(0, (CLASSIFIER, lambda p: save_classifier_model(parts.classifier, p)))
    if parts.trajectory is not None:
        savers.insert(
            0,
            (
                TRAJECTORY,
                lambda p: save_trajectory_model(Path(parts.trajectory), p, served, example),
            ),
        )
    logged: dict[str, LoggedModel] = {}
    with tempfile.TemporaryDirectory(prefix="prlp-models-") as tmp:
        for name, save in savers:
            local = Path(tmp) / name
            save(local)
            model = with_retries(
                lambda n=name: client.create_logged_model(
                    experiment_id, name=n, source_run_id=run_id, tags={"prlp.model": n}
                ),
                f"create logged model {name}",
                params,
                client.tracking_uri,
            )
            try:
                with_retries(
                    lambda m=model.model_id, d=local: client.log_model_artifacts(m, str(d)),
                    f"upload model {name}",
                    params,
                    client.tracking_uri,
                )
                model = client.finalize_logged_model(model.model_id, "READY")
            except BaseException:
                _quietly(lambda m=model.model_id: client.finalize_logged_model(m, "FAILED"))
                raise
            logged[name] = model
    return logged


def register_bundle(
    client: MlflowClient,
    run_id: str,
    logged: Mapping[str, LoggedModel],
    tags: Mapping[str, str],
    params: MlflowParams,
) -> dict[str, ModelVersion]:
    """Create one registry version per logged model, all or none (see the module docstring).

    Args:
        client: MLflow client.
        run_id: The retrain run.
        logged: ``{registered model name: LoggedModel}`` from :func:`log_models`.
        tags: Tags for every version (gate metrics, lineage).
        params: Retry policy.

    Returns:
        ``{name: ModelVersion}``, every version tagged ``prlp.status=registered``.

    Raises:
        PRLPError: Registration failed; the versions created so far were deleted.
    """
    bundle = uuid.uuid4().hex[:12]
    created: dict[str, ModelVersion] = {}
    base = {**tags, "prlp.bundle": bundle, "prlp.status": "pending", "prlp.run_id": run_id}
    try:
        for name in MODEL_NAMES:  # components first; prlp-risk last, carrying the links
            if name not in logged:
                continue
            ensure_registered_model(client, name, params)
            links = {f"prlp.version.{n}": v.version for n, v in created.items()}
            # The artifact location, not "models:/<id>": a direct-database store resolves the
            # latter through the *global* tracking URI, not this client's.
            created[name] = with_retries(
                lambda n=name, t={**base, **links}: client.create_model_version(
                    n,
                    source=logged[n].artifact_location,
                    run_id=run_id,
                    tags=t,
                    model_id=logged[n].model_id,
                    await_creation_for=0,
                ),
                f"register a version of {name}",
                params,
                client.tracking_uri,
            )
        for name, mv in created.items():
            with_retries(
                lambda n=name, v=mv.version: client.set_model_version_tag(
                    n, v, "prlp.status", "registered"
                ),
                f"tag {name} version {mv.version}",
                params,
                client.tracking_uri,
            )
    except Exception as exc:
        for name, mv in created.items():
            _quietly(lambda n=name, v=mv.version: client.delete_model_version(n, v))
        if isinstance(exc, PRLPError):
            raise
        raise PRLPError(f"registering the models of run {run_id} failed: {exc}") from exc
    return created


def ensure_registered_model(client: MlflowClient, name: str, params: MlflowParams) -> None:
    """Create the registered model ``name`` unless it exists (safe when racing another run)."""
    from mlflow.exceptions import MlflowException

    def create() -> None:
        try:
            client.create_registered_model(name, description=_DESCRIPTIONS.get(name))
        except MlflowException as exc:
            if exc.error_code != "RESOURCE_ALREADY_EXISTS":
                raise

    with_retries(create, f"create registered model {name}", params, client.tracking_uri)


_DESCRIPTIONS = {
    TRAJECTORY: "Pedestrian trajectory predictor (LSTM state_dict, pyfunc).",
    CLASSIFIER: "Risk-level classifier (scikit-learn SVM, skops).",
    RISK: "Composed risk predictor: observed tracks -> future risk-level sequence (pyfunc).",
}


def _quietly(call: Any) -> None:
    """Run a cleanup call; its failure must not hide the failure being cleaned up after."""
    with contextlib.suppress(Exception):
        call()
