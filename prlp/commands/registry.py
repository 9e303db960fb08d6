"""CLI commands: ``prlp registry log | promote | regate | show`` (MLflow tracking and registry).

The tracking store is ``$MLFLOW_TRACKING_URI``, else ``mlflow.tracking_uri`` of params.yaml, else
``sqlite:///.prlp/mlflow.db``. mlflow is imported inside the commands (``prlp --help`` stays fast).

Exit codes (:mod:`prlp.errors`): 0 done (promoted, or logged without gating); 3 the gate rejected
the candidate; 1 anything that stopped the command (missing metrics folder, unreachable server).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from prlp.commands.options import ParamsOpt
from prlp.errors import EXIT_REJECTED, InputError, located

if TYPE_CHECKING:
    from prlp.config import Params

app = typer.Typer(
    help="MLflow runs, registered models and the promotion gate.", no_args_is_help=True
)


@app.command("log")
def log_command(
    metrics_dir: Annotated[Path, typer.Option(help="Folder of the DVC metrics files.")] = Path(
        "metrics"
    ),
    predictor_dir: Annotated[
        Path | None,
        typer.Option(help="Saved RiskPredictor directory: register its models and run the gate."),
    ] = None,
    plots_dir: Annotated[Path | None, typer.Option(help="Folder of PNG figures to log.")] = None,
    data_summary: Annotated[
        Path | None, typer.Option(help="JSON file describing the training data.")
    ] = None,
    bag: Annotated[
        list[str] | None, typer.Option("--bag", help="Id of a drive bag trained on (repeatable).")
    ] = None,
    dataset: Annotated[
        str | None,
        typer.Option(
            help="Dataset whose pipeline built --predictor-dir (default: "
            "orchestration.register_dataset, else the first of datasets)."
        ),
    ] = None,
    params_path: ParamsOpt = None,
) -> None:
    """Log a retrain (parent run + one child per dataset); optionally register and gate it."""
    from prlp.config import load_params
    from prlp.registry.model_files import ModelParts
    from prlp.registry.tracking import log_retrain

    params = load_params(params_path)
    if predictor_dir is not None:
        _require_project_rules(params, params_path)
    if plots_dir is not None and not plots_dir.is_dir():  # asked for figures: none is not done
        raise InputError(located(plots_dir, "no such folder of figures (--plots-dir)"))
    # the predictor is checked before a run is created: a bad one leaves no orphan run
    parts = ModelParts.from_predictor_dir(predictor_dir) if predictor_dir is not None else None
    run = log_retrain(
        params, metrics_dir, plots_dir=plots_dir, data_summary=data_summary, bag_ids=bag or ()
    )
    typer.echo(f"run {run.run_id} ({len(run.children)} dataset run(s))")
    if parts is not None:
        from prlp.registry.register import register_and_gate

        decision = register_and_gate(
            run.run_id,
            parts,
            metrics_dir,
            params,
            dataset=dataset or params.orchestration.register_dataset or params.datasets[0],
        )
        typer.echo(f"prlp-risk version {decision.version}: {decision.verdict}: {decision.reason}")
        if not decision.promote:
            raise typer.Exit(EXIT_REJECTED)


def _require_project_rules(params: Params, params_path: Path | None) -> None:
    """Refuse to register under gate rules other than the project's ``params.yaml``'s.

    The version is held to the rules it is registered under (:mod:`prlp.registry.rules`); in a
    DVC project (a ``params.yaml`` and a ``dvc.lock`` here) those are the project's, the file
    its metrics were made with, not a file handed to this command.
    """
    from prlp.config import load_params

    project = Path("params.yaml")
    if params_path is None or not project.is_file() or not Path("dvc.lock").is_file():
        return
    if params_path.resolve() == project.resolve():
        return
    own = load_params(project)
    if own.gate != params.gate or sorted(own.datasets) != sorted(params.datasets):
        raise InputError(
            located(
                params_path,
                "its gate rules or datasets differ from the project's params.yaml (the file "
                "dvc.lock was made with): register under the project's rules",
            )
        )


@app.command("promote")
def promote_command(
    version: Annotated[
        str | None, typer.Option("--version", help="prlp-risk version to gate.")
    ] = None,
    run_id: Annotated[
        str | None, typer.Option("--run-id", help="Gate the prlp-risk version of a run.")
    ] = None,
    params_path: ParamsOpt = None,
) -> None:
    """Run the promotion gate on a prlp-risk version (exit code 3 when it is rejected)."""
    _gate(version, run_id, params_path, None)


@app.command("regate")
def regate_command(
    reason: Annotated[
        str, typer.Option("--reason", help="Why the champion's numbers cannot be trusted.")
    ],
    version: Annotated[
        str | None, typer.Option("--version", help="prlp-risk version to re-gate.")
    ] = None,
    run_id: Annotated[
        str | None, typer.Option("--run-id", help="Re-gate the prlp-risk version of a run.")
    ] = None,
    params_path: ParamsOpt = None,
) -> None:
    """Re-gate a version without comparing it with the champion (audited; exit 3 if rejected).

    For a champion whose recorded numbers were wrong: every absolute rule of the gate still
    applies; the reason, who ran it ($PRLP_USER, else the login name) and the champion it
    replaced are recorded as tags on the version, its run and the registered model.
    """
    _gate(version, run_id, params_path, reason)


def _gate(
    version: str | None, run_id: str | None, params_path: Path | None, reason: str | None
) -> None:
    from prlp.config import load_params
    from prlp.errors import InputError
    from prlp.registry.client import check_reachable, make_client, with_retries
    from prlp.registry.models import RISK
    from prlp.registry.promotion import gate_version, require_version

    if (version is None) == (run_id is None):
        raise InputError("give exactly one of --version or --run-id")
    if run_id is not None and not re.fullmatch(r"[0-9a-f]{32}", run_id):
        raise InputError(f"--run-id {run_id!r}: not an MLflow run id (32 hex digits)")
    if version is not None and not re.fullmatch(r"[1-9][0-9]{0,17}", version):
        raise InputError(f"--version {version!r}: not a model version number")
    params = load_params(params_path)
    client = make_client(params.mlflow)
    check_reachable(client, params.mlflow)
    if run_id is not None:
        found = with_retries(
            lambda: client.search_model_versions(f"name='{RISK}' and run_id='{run_id}'"),
            "find the run's model version",
            params.mlflow,
            client.tracking_uri,
        )
        if not found:
            raise InputError(f"run {run_id} has no registered {RISK} version")
        version = str(max(found, key=lambda mv: int(mv.version)).version)
    else:
        require_version(client, RISK, str(version))
    decision = gate_version(
        client,
        str(version),
        params.gate,
        params.mlflow,
        required=params.datasets,
        regate_reason=reason,
    )
    typer.echo(f"{RISK} version {decision.version}: {decision.verdict}: {decision.reason}")
    if not decision.promote:
        raise typer.Exit(EXIT_REJECTED)


@app.command("show")
def show_command(
    last: Annotated[int, typer.Option(help="How many recent gate decisions to list.")] = 5,
    params_path: ParamsOpt = None,
) -> None:
    """Champion and challenger of every model, and the latest gate decisions."""
    from rich.console import Console
    from rich.table import Table

    from prlp.config import load_params
    from prlp.registry.client import check_reachable, make_client, with_retries
    from prlp.registry.models import MODEL_NAMES, RISK
    from prlp.registry.promotion import CHALLENGER, CHAMPION, version_by_alias

    params = load_params(params_path)
    client = make_client(params.mlflow)
    check_reachable(client, params.mlflow)
    console = Console()
    aliases = Table(title=f"Registered models ({client.tracking_uri})")
    for col in ("model", "alias", "version", "run", "decision", "metrics"):
        aliases.add_column(col)
    for name in MODEL_NAMES:
        for alias in (CHAMPION, CHALLENGER):
            mv = with_retries(
                lambda n=name, a=alias: version_by_alias(client, n, a),
                "read the aliases",
                params.mlflow,
                client.tracking_uri,
            )
            if mv is None:
                aliases.add_row(name, alias, "-", "", "", "")
                continue
            tags = mv.tags or {}
            summary = ", ".join(
                f"{k.removeprefix('prlp.metric.')}={v}"
                for k, v in sorted(tags.items())
                if k.startswith("prlp.metric.")
            )
            aliases.add_row(
                name,
                alias,
                str(mv.version),  # an int on a sqlite store, a str over HTTP
                str(mv.run_id or "")[:12],
                str(tags.get("prlp.gate.decision", "")),
                summary,
            )
    console.print(aliases)
    versions = with_retries(
        lambda: client.search_model_versions(f"name='{RISK}'", order_by=["version_number DESC"]),
        "list versions",
        params.mlflow,
        client.tracking_uri,
    )
    decided = [mv for mv in versions if "prlp.gate.decision" in (mv.tags or {})][:last]
    history = Table(title=f"Last {last} gate decisions ({RISK})")
    for col in ("#", "version", "time", "decision", "champion before", "reason"):
        history.add_column(col)
    for mv in decided:
        tags = mv.tags
        mode = " (re-gate)" if tags.get("prlp.gate.mode") == "regate" else ""
        history.add_row(
            str(tags.get("prlp.gate.sequence", "")),
            str(mv.version),
            str(tags.get("prlp.gate.time", "")),
            str(tags["prlp.gate.decision"]) + mode,
            str(tags.get("prlp.gate.champion_before", "")),
            str(tags.get("prlp.gate.reason", ""))[:160],
        )
    console.print(history)
