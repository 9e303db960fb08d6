"""Retrain flow: ``dvc repro`` → MLflow run → registered models → promotion gate.

The pipeline is reproduced with the project's own ``dvc.yaml`` (so the flow and the audit trail
are the same thing; DVC runs through :func:`prlp.pipeline.runner.run_dvc`, with the
single-thread BLAS pins and ``DVC_SITE_CACHE_DIR``), then :mod:`prlp.registry` logs the run,
registers ``prlp-trajectory``, ``prlp-risk-classifier`` and ``prlp-risk`` and applies the gate,
and the HTML run report (:func:`flows.run_report.build_run_report`) is built and logged to the
run, every time. The flow returns a :class:`RetrainResult` and publishes a markdown artifact
``prlp-retrain`` with the headline metrics and the gate's decision. Two retrains never overlap:
see :func:`flows.runners.retrain_lock`.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from prefect import flow, get_run_logger, task
from prefect.artifacts import create_markdown_artifact
from prefect.cache_policies import NO_CACHE
from prefect.runtime import flow_run

from flows import runners, versioning
from flows.project import retrain_params
from flows.run_report import build_run_report
from prlp.config import Params
from prlp.errors import PRLPError
from prlp.io import read_json

__all__ = ["RetrainResult", "retrain"]


@dataclass
class RetrainResult:
    """Outcome of a retrain (the flow's return value).

    Attributes:
        run_id: MLflow parent run of the retrain.
        version: The new ``prlp-risk`` version.
        promoted: Whether the gate promoted it to ``champion``.
        reason: The gate's reason.
        metrics: Headline metrics per dataset (accuracy, Dangerous/Alert miss rates).
        repro: Last lines of ``dvc repro``.
        gate: The gate's decision as JSON-able data (what ``gate.json`` of the report holds).
        report: The run report (``<project>/reports/report.html``), logged to the run.
        report_error: Why the run report failed (the flow then fails, after the artifact).
    """

    run_id: str
    version: str | None
    promoted: bool
    reason: str
    metrics: dict[str, dict[str, float]] = field(default_factory=dict)
    repro: str = ""
    gate: dict[str, Any] = field(default_factory=dict)
    report: str | None = None
    report_error: str | None = None

    @property
    def verdict(self) -> str:
        """``promoted to champion`` or ``rejected``."""
        return "promoted to champion" if self.promoted else "rejected"

    def to_markdown(self) -> str:
        """The artifact text: verdict, reason, metrics table (and a failed report's error)."""
        lines = [
            f"# Retrain: prlp-risk v{self.version or '?'} {self.verdict}",
            "",
            f"**Gate:** {self.reason}",
            "",
            f"MLflow run: `{self.run_id}`",
            "",
            *([f"**Run report failed:** {self.report_error}", ""] if self.report_error else []),
            "| dataset | accuracy | Dangerous miss rate | Alert miss rate | false warnings |",
            "|---|---|---|---|---|",
        ]
        for ds, m in sorted(self.metrics.items()):
            lines.append(
                f"| {ds} | {m.get('accuracy', float('nan')):.3f} | "
                f"{m.get('dangerous_error', float('nan')):.3f} | "
                f"{m.get('alert_error', float('nan')):.3f} | "
                f"{m.get('false_warning', float('nan')):.3f} |"
            )
        return "\n".join(lines) + "\n"


@task(name="dvc repro", cache_policy=NO_CACHE)
def repro(root: Path, targets: list[str] | None, force: bool) -> str:
    """Reproduce the DVC pipeline of the project (``dvc repro [targets]``); return its output."""
    args = ["repro", *(["--force"] if force else []), *(targets or [])]
    out = versioning.dvc(args, root)
    return "\n".join(out.strip().splitlines()[-10:])


@task(name="register and gate", cache_policy=NO_CACHE, persist_result=False)
def register(root: Path, params: Params, bag_ids: list[str]) -> RetrainResult:
    """Log the retrain to MLflow, register the models, run the promotion gate.

    Uses :mod:`prlp.registry` exactly as ``prlp registry log --predictor-dir`` does: the run
    from the project's ``metrics/`` (and ``plots/``), the models from the saved predictor of
    ``orchestration.register_dataset`` (default: the first of ``datasets``).
    """
    from prlp.registry.model_files import ModelParts
    from prlp.registry.register import register_and_gate
    from prlp.registry.tracking import log_retrain

    # Embedded stores (MLflow sqlite, artifacts) live in the project's .prlp, as for the stages.
    os.environ.setdefault("PRLP_HOME", str(root / ".prlp"))
    dataset = params.orchestration.register_dataset or params.datasets[0]
    predictor = root / "models" / dataset / "predictor"
    plots = root / "plots"
    run = log_retrain(
        params,
        root / "metrics",
        plots_dir=plots if plots.is_dir() else None,
        repo=root,
        bag_ids=bag_ids,
        extra_tags={"prefect.flow_run_id": str(flow_run.id or ""), "prlp.registered": dataset},
    )
    decision = register_and_gate(
        run.run_id,
        ModelParts.from_predictor_dir(predictor),
        root / "metrics",
        params,
        dataset=dataset,
    )
    metrics = {
        ds: {
            "accuracy": m.accuracy,
            "dangerous_error": m.dangerous_error,
            "alert_error": m.alert_error,
            "false_warning": m.false_warning,
        }
        for ds, m in decision.candidate.datasets.items()
    }
    version = None if decision.version is None else str(decision.version)
    gate = {
        **decision.numbers(),
        "promote": decision.promote,
        "reason": decision.reason,
        "version": version,
        "champion_before": decision.champion_version,
    }
    return RetrainResult(
        run_id=run.run_id,
        version=version,
        promoted=decision.promote,
        reason=decision.reason,
        metrics=metrics,
        gate=gate,
    )


@task(name="run report", cache_policy=NO_CACHE, persist_result=False)
def report(root: Path, params: Params, result: RetrainResult) -> str:
    """Build the HTML run report of this retrain and log it to its MLflow run."""
    verdict = "champion" if result.promoted else "not promoted"
    path = build_run_report(
        root,
        params,
        result.run_id,
        result.gate,
        title="PRLP retrain report",
        meta={"prlp-risk version": f"{result.version} ({verdict})", "gate": result.reason},
    )
    return str(path)


@flow(name="prlp-retrain", log_prints=True)
def retrain(
    project_dir: str = ".",
    params_file: str | None = None,
    overrides: dict[str, Any] | None = None,
    targets: list[str] | None = None,
    force: bool = False,
) -> RetrainResult:
    """Reproduce the pipeline, log and register the models, and gate the new risk model.

    Args:
        project_dir: Project directory (``dvc.yaml``, ``params.yaml``).
        params_file: Params file: ``<project_dir>/params.yaml`` (the default), the file
            ``dvc repro`` reads; any other is refused (:func:`flows.project.retrain_params`).
        overrides: Dotted-key overrides of ``ingest``, ``orchestration`` or ``mlflow`` only
            (what no stage or gate reads: use ``dvc exp run -S`` for the rest).
        targets: DVC stages to reproduce (default: the whole pipeline).
        force: Re-run stages even if their inputs did not change.

    Returns:
        The retrain result (also published as the ``prlp-retrain`` markdown artifact).
    """
    logger = get_run_logger()
    root = Path(project_dir).resolve()
    params = retrain_params(root, params_file, overrides)
    with runners.retrain_lock(root, params.orchestration):
        output = repro(root, targets, force)
        logger.info("dvc repro: %s", output.splitlines()[-1] if output else "done")
        if targets:
            _refuse_stale(root, targets)
        result = register(root, params, _bag_ids(root, params))
        try:
            result.report = report(root, params, result)
        except Exception as exc:  # the gate has acted: say what it did, then fail the run
            result.report_error = f"{type(exc).__name__}: {exc}"
    result.repro = output
    logger.info(
        "prlp-risk v%s: %s (%s)",
        result.version,
        "promoted" if result.promoted else "rejected",
        result.reason,
    )
    try:
        create_markdown_artifact(
            result.to_markdown(), key="prlp-retrain", description=result.reason[:200]
        )
    except Exception as exc:  # an artifact is a nicety, never a failure
        logging.getLogger("prlp.flows").warning("no retrain artifact: %s", exc)
    if result.report_error is not None:
        raise PRLPError(
            f"prlp-risk v{result.version} was {result.verdict} ({result.reason}) and the "
            f"registry keeps that decision, but the run report failed: {result.report_error}"
        )
    return result


def _refuse_stale(root: Path, targets: list[str]) -> None:
    """Refuse to register after a partial ``dvc repro`` that left stages out of date.

    The gate reads ``metrics/`` and the registry the saved predictor: with any stage of the
    pipeline not rerun, they could describe other models than the ones just built.

    Raises:
        PRLPError: Some stage is out of date (named), or ``dvc status`` cannot tell.
    """
    try:
        stale = versioning.stale_stages(root)
    except ValueError as exc:
        raise PRLPError(f"{root}: cannot tell which stages are out of date: {exc}") from exc
    if stale:
        raise PRLPError(
            f"{root}: after dvc repro {' '.join(targets)}, stage(s) {', '.join(stale)} are out "
            "of date, so the metrics and models may not be this run's; nothing registered: "
            "retrain without --target (or with targets that cover them)"
        )


def _bag_ids(root: Path, params: Params) -> list[str]:
    """Bags behind the training data: those ``import@bags`` collected (none without bags)."""
    if "bags" not in params.datasets:
        return []
    from prlp.pipeline.stages import BAGS_FILE

    path = root / "data" / "interim" / "bags" / BAGS_FILE
    if not path.exists():
        return []
    return sorted(str(b) for b in read_json(path).get("bag_ids", []))
