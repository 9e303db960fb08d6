"""Nightly flow: ingest the day's bags, then retrain when something changed.

Deployed with a cron schedule (``params.orchestration.cron``) by ``prlp deploy serve`` (a
``flow.serve`` process) or ``prlp deploy apply`` / ``prefect deploy`` with the repository's
``prefect.yaml`` (a process work pool and its worker). Both deployments allow one run at a time
(a deployment concurrency limit); the retrain step also holds the retrain lock, so a manual
retrain and a nightly one never overlap either.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

from prefect import flow, get_run_logger

from flows import versioning
from flows.ingest import IngestSummary, ingest
from flows.project import retrain_params
from flows.retrain import RetrainResult, retrain

__all__ = ["NightlyResult", "nightly"]


@dataclass
class NightlyResult:
    """What the nightly run did: the ingest summary and the retrain result (None if skipped)."""

    ingest: IngestSummary
    retrain: RetrainResult | None
    skipped_reason: str | None = None


@flow(name="prlp-nightly", log_prints=True)
def nightly(
    project_dir: str = ".",
    params_file: str | None = None,
    overrides: dict[str, Any] | None = None,
    force_retrain: bool = False,
) -> NightlyResult:
    """Ingest new bags, then retrain if bags were ingested or the pipeline is out of date.

    Args:
        project_dir: Project directory.
        params_file: Params file: ``<project_dir>/params.yaml`` (the default; the retrain
            refuses another, :func:`flows.project.retrain_params`).
        overrides: Dotted-key overrides of ``ingest``, ``orchestration`` or ``mlflow``.
        force_retrain: Retrain even when nothing changed.

    Returns:
        The ingest summary and the retrain result.
    """
    logger = get_run_logger()
    root = Path(project_dir).resolve()
    if root.is_dir():  # refused before any bag moves (the ingest names a missing project)
        retrain_params(root, params_file, overrides)
    summary = cast(IngestSummary, ingest(project_dir, None, params_file, overrides))
    if not (force_retrain or summary.ingested or versioning.pipeline_changed(root)):
        reason = "no new bags and the pipeline is up to date"
        logger.info("retrain skipped: %s", reason)
        return NightlyResult(summary, None, reason)
    result: RetrainResult = retrain(project_dir, params_file, overrides)
    return NightlyResult(summary, result)
