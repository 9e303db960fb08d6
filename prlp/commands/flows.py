"""CLI commands: ``prlp flow ingest|retrain|nightly`` and ``prlp deploy serve|apply``.

The flows live in the ``flows`` package (Prefect); Prefect is imported inside the commands only,
so ``prlp --help`` stays fast. Without ``PREFECT_API_URL`` the flows run on Prefect's ephemeral
API (a local SQLite server started by the process); with it, against that server.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from prlp.errors import PRLPError

__all__ = ["deploy_app", "flow_app", "register"]

flow_app = typer.Typer(
    help="Run the Prefect flows (ingest, retrain, nightly).", no_args_is_help=True
)
deploy_app = typer.Typer(help="Deploy the nightly flow on a schedule.", no_args_is_help=True)

_PROJECT = typer.Option(Path("."), "--project", "-C", help="Project directory.")
_PARAMS = typer.Option(
    None, "--params", help="Params file (default: <project>/params.yaml; retrains read only it)."
)
_PATHS = typer.Argument(None, help="Bags to ingest (default: the landing zone).")
_TARGETS = typer.Option(None, "--target", help="DVC stage(s) to reproduce (repeatable).")


def register(app: typer.Typer) -> None:
    """Add this module's commands to the root app."""
    app.add_typer(flow_app, name="flow")
    app.add_typer(deploy_app, name="deploy")


def _overrides(
    runner: str | None, workers: int | None, dask_address: str | None
) -> dict[str, Any] | None:
    out: dict[str, Any] = {}
    if runner:
        out["orchestration.task_runner"] = runner
    if workers:
        out["orchestration.max_workers"] = workers
    if dask_address:
        out["orchestration.task_runner"] = runner or "dask"
        out["orchestration.dask_address"] = dask_address
    return out or None


def _env() -> None:
    import os

    os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
    os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
    os.environ.setdefault("DVC_NO_ANALYTICS", "1")
    # the ephemeral API server can take long to start on a busy machine (default 20 s)
    os.environ.setdefault("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "90")


@flow_app.command("ingest")
def flow_ingest(
    paths: list[Path] = _PATHS,
    project: Path = _PROJECT,
    params: Path | None = _PARAMS,
    runner: str | None = typer.Option(
        None, "--runner", help="threads | dask | ray | sequential (default: params)."
    ),
    workers: int | None = typer.Option(None, "--workers", min=1, help="Concurrent bag workers."),
    dask_address: str | None = typer.Option(
        None, "--dask-address", help="Scheduler of a running Dask cluster (implies --runner dask)."
    ),
) -> None:
    """Ingest new bags: tracks, quarantine of bad bags, data version (dvc add/push)."""
    _env()
    from flows.ingest import ingest

    state = ingest(
        str(project),
        [str(p) for p in paths] if paths else None,
        str(params) if params else None,
        _overrides(runner, workers, dask_address),
        return_state=True,
    )
    summary = _result(state, "ingest")
    _echo_ingest(summary)
    if summary.quarantined:
        from prlp.errors import EXIT_PARTIAL

        raise SystemExit(EXIT_PARTIAL)  # as `prlp ingest`: some bag quarantined


@flow_app.command("retrain")
def flow_retrain(
    project: Path = _PROJECT,
    params: Path | None = _PARAMS,
    target: list[str] = _TARGETS,
    force: bool = typer.Option(False, "--force", help="Re-run stages even if unchanged."),
) -> None:
    """Reproduce the pipeline (dvc repro), log to MLflow, register and gate the models."""
    _env()
    from flows.retrain import retrain

    state = retrain(
        str(project),
        str(params) if params else None,
        None,
        target or None,
        force,
        return_state=True,
    )
    result = _result(state, "retrain")
    typer.echo(_retrain_line(result))
    if result.report:
        typer.echo(f"report: {result.report}")
    if not result.promoted:
        from prlp.errors import EXIT_REJECTED

        raise SystemExit(EXIT_REJECTED)  # as `prlp registry log`: the gate rejected it


@flow_app.command("nightly")
def flow_nightly(
    project: Path = _PROJECT,
    params: Path | None = _PARAMS,
    force_retrain: bool = typer.Option(False, "--force-retrain", help="Retrain even if unchanged."),
) -> None:
    """Ingest new bags, then retrain if anything changed.

    Exits 3 when the gate rejected the retrain's candidate, else 4 when a bag was quarantined
    (as ``flow retrain`` and ``flow ingest`` do), 0 when everything was done.
    """
    _env()
    from flows.nightly import nightly

    state = nightly(
        str(project), str(params) if params else None, None, force_retrain, return_state=True
    )
    result = _result(state, "nightly")
    _echo_ingest(result.ingest)
    typer.echo(
        _retrain_line(result.retrain)
        if result.retrain
        else f"retrain: skipped ({result.skipped_reason})"
    )
    if result.retrain and result.retrain.report:
        typer.echo(f"report: {result.retrain.report}")
    from prlp.errors import EXIT_PARTIAL, EXIT_REJECTED

    if result.retrain and not result.retrain.promoted:
        raise SystemExit(EXIT_REJECTED)  # the night's candidate was not promoted
    if result.ingest.quarantined:
        raise SystemExit(EXIT_PARTIAL)  # done, but some of the night's bags were quarantined


def _echo_ingest(summary: Any) -> None:
    """The ingest flow's summary line, its quarantined bags and its data-version warnings."""
    typer.echo(f"ingest: {summary.message}")
    for name, error in summary.quarantined.items():
        typer.echo(f"  quarantined {name}: {error}", err=True)
    for warning in summary.version.get("warnings", []):
        typer.echo(f"  warning: {warning}", err=True)


def _result(state: Any, what: str) -> Any:
    if not state.is_completed():
        exc = state.result(raise_on_failure=False)
        if isinstance(exc, PRLPError):
            raise exc
        raise PRLPError(f"{what} flow {state.name.lower()}: {exc}")
    return state.result()


def _retrain_line(result: Any) -> str:
    verdict = "promoted to champion" if result.promoted else "not promoted"
    return f"retrain: prlp-risk v{result.version} {verdict} ({result.reason}); run {result.run_id}"


@deploy_app.command("serve")
def deploy_serve(
    project: Path = _PROJECT,
    params: Path | None = _PARAMS,
    name: str = typer.Option("prlp-nightly", "--name", help="Deployment name."),
    cron: str | None = typer.Option(None, "--cron", help="Cron schedule (default: params)."),
) -> None:
    """Serve the nightly flow on its cron schedule from this process (Ctrl-C stops it)."""
    _env()
    from flows.deploy import serve

    serve(project.resolve(), str(params) if params else None, name=name, cron=cron)


@deploy_app.command("apply")
def deploy_apply(
    project: Path = _PROJECT,
    params: Path | None = _PARAMS,
    pool: str | None = typer.Option(None, "--pool", help="Process work pool (default: params)."),
    cron: str | None = typer.Option(None, "--cron", help="Cron schedule (default: params)."),
) -> None:
    """Create the work pool, the retrain concurrency limit and the three deployments.

    Needs ``PREFECT_API_URL`` (a Prefect server); start a worker with
    ``prefect worker start --pool <pool>``.
    """
    _env()
    from flows.deploy import apply

    for line in apply(project.resolve(), str(params) if params else None, pool=pool, cron=cron):
        typer.echo(line)
