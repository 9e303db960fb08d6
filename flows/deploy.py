"""Deployments of the flows: a ``serve`` process, or work-pool deployments for workers.

* :func:`serve`: ``flow.serve`` of the nightly flow on ``params.orchestration.cron`` (one process
  that both schedules and runs; fine for a single machine).
* :func:`apply`: a ``process`` work pool, the retrain global concurrency limit and deployments
  ``prlp-nightly`` (cron), ``prlp-ingest`` and ``prlp-retrain`` (on demand) made with
  ``flow.from_source(project, entrypoint).deploy(...)``; any number of
  ``prefect worker start --pool <pool>`` processes then run them. ``prefect.yaml`` at the
  repository root describes the same deployments for ``prefect deploy --all``.

Every deployment allows one run at a time (``concurrency_limit=1``, later runs wait).
"""

from __future__ import annotations

from pathlib import Path

from flows.project import retrain_params

__all__ = ["apply", "serve"]

ENTRYPOINTS = {
    "prlp-nightly": "flows/nightly.py:nightly",
    "prlp-ingest": "flows/ingest.py:ingest",
    "prlp-retrain": "flows/retrain.py:retrain",
}


def _limit() -> object:
    from prefect.client.schemas.objects import ConcurrencyLimitConfig, ConcurrencyLimitStrategy

    return ConcurrencyLimitConfig(limit=1, collision_strategy=ConcurrencyLimitStrategy.ENQUEUE)


def serve(root: Path, params_file: str | None, *, name: str, cron: str | None) -> None:
    """Serve the nightly flow from this process on its cron schedule."""
    from prefect.schedules import Cron

    from flows.nightly import nightly

    orch = retrain_params(root, params_file).orchestration  # the nightly refuses another file
    nightly.serve(
        name=name,
        schedule=Cron(cron or orch.cron, timezone=orch.timezone),
        parameters={"project_dir": str(root), "params_file": params_file},
        global_limit=_limit(),
        tags=["prlp"],
    )


def apply(root: Path, params_file: str | None, *, pool: str | None, cron: str | None) -> list[str]:
    """Create the work pool, concurrency limit and deployments on the Prefect server.

    Returns:
        One line per object created or updated.
    """
    from prefect import flow
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.actions import GlobalConcurrencyLimitCreate, WorkPoolCreate
    from prefect.exceptions import ObjectAlreadyExists, ObjectNotFound
    from prefect.schedules import Cron

    orch = retrain_params(root, params_file).orchestration  # the nightly refuses another file
    pool = pool or orch.work_pool
    lines = []
    with get_client(sync_client=True) as client:
        try:
            client.read_work_pool(pool)
        except ObjectNotFound:
            client.create_work_pool(WorkPoolCreate(name=pool, type="process"))
            lines.append(f"work pool {pool} (process) created")
        try:
            client.create_global_concurrency_limit(
                GlobalConcurrencyLimitCreate(name=orch.retrain_limit, limit=1)
            )
            lines.append(f"global concurrency limit {orch.retrain_limit} (1) created")
        except ObjectAlreadyExists:
            pass
    params = {"project_dir": str(root), "params_file": params_file}
    source = Path(__file__).resolve().parent.parent  # the code; the project is a parameter
    for name, entrypoint in ENTRYPOINTS.items():
        schedule = (
            [Cron(cron or orch.cron, timezone=orch.timezone)] if name == "prlp-nightly" else None
        )
        deployment_id = flow.from_source(source=str(source), entrypoint=entrypoint).deploy(
            name=name,
            work_pool_name=pool,
            schedules=schedule,
            parameters=params,
            concurrency_limit=_limit(),
            tags=["prlp"],
            print_next_steps=False,
        )
        when = f" on {cron or orch.cron} {orch.timezone}" if schedule else ""
        lines.append(f"deployment {name} ({entrypoint}){when}: {deployment_id}")
    lines.append(f"start a worker: prefect worker start --pool {pool}")
    return lines
