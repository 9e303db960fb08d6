"""Task runner and retrain lock, chosen from ``params.orchestration`` and the environment.

The environment overrides params so that a deployment can be pointed at a cluster with no code
or file change: ``PRLP_TASK_RUNNER`` (threads | dask | ray | sequential), ``PRLP_MAX_WORKERS``,
``PRLP_DASK_ADDRESS`` (``tcp://scheduler:8786``) and ``PRLP_RAY_ADDRESS`` (``ray://head:10001``).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from prlp.config import OrchestrationParams
from prlp.errors import ConfigError

__all__ = ["RUNNERS", "RunnerChoice", "describe", "resolve", "retrain_lock", "task_runner"]

log = logging.getLogger("prlp.flows")
RUNNERS = ("threads", "dask", "ray", "sequential")


@dataclass(frozen=True)
class RunnerChoice:
    """The resolved task-runner settings (params overridden by the environment)."""

    kind: str
    max_workers: int
    dask_address: str | None
    dask_processes: bool
    ray_address: str | None


def resolve(params: OrchestrationParams) -> RunnerChoice:
    """Apply the ``PRLP_*`` environment overrides to the orchestration params.

    Raises:
        ConfigError: An override names an unknown runner or is not a positive integer.
    """
    kind = os.environ.get("PRLP_TASK_RUNNER", params.task_runner)
    if kind not in RUNNERS:
        raise ConfigError(f"PRLP_TASK_RUNNER={kind!r}: expected one of {', '.join(RUNNERS)}")
    workers = os.environ.get("PRLP_MAX_WORKERS", str(params.max_workers))
    if not workers.isdigit() or int(workers) < 1:
        raise ConfigError(f"PRLP_MAX_WORKERS={workers!r}: expected a positive integer")
    return RunnerChoice(
        kind=kind,
        max_workers=int(workers),
        dask_address=os.environ.get("PRLP_DASK_ADDRESS", params.dask_address) or None,
        dask_processes=params.dask_processes,
        ray_address=os.environ.get("PRLP_RAY_ADDRESS", params.ray_address) or None,
    )


def task_runner(choice: RunnerChoice, api_url: str | None = None) -> Any:
    """Build the Prefect task runner for ``choice``.

    ``sequential`` is a one-thread pool, so every kind runs through the same ``submit`` path.

    Args:
        choice: The resolved settings.
        api_url: The Prefect API the flow runs against (the ephemeral one included). Worker
            processes of a local Dask cluster or Ray get it as ``PREFECT_API_URL``, so their
            task runs report to the flow's API instead of each starting an ephemeral server.
            An existing cluster (``dask_address``/``ray_address``) must be configured with it.

    Raises:
        ConfigError: Ray was chosen but ``prefect-ray`` is not installed.
    """
    from prefect.task_runners import ThreadPoolTaskRunner

    if choice.kind == "threads":
        return ThreadPoolTaskRunner(max_workers=choice.max_workers)
    if choice.kind == "sequential":
        return ThreadPoolTaskRunner(max_workers=1)
    if choice.kind == "dask":
        from prefect_dask import DaskTaskRunner

        if choice.dask_address:
            return DaskTaskRunner(address=choice.dask_address)
        kwargs: dict[str, Any] = {
            "n_workers": choice.max_workers,
            "threads_per_worker": 1,
            "processes": choice.dask_processes,
            "dashboard_address": None,
        }
        if api_url and choice.dask_processes:
            kwargs["env"] = {"PREFECT_API_URL": api_url}
        return DaskTaskRunner(cluster_kwargs=kwargs)
    try:
        from prefect_ray import RayTaskRunner
    except ImportError as exc:
        raise ConfigError(
            "task_runner 'ray' needs the prefect-ray package (pip install prefect-ray)"
        ) from exc
    if choice.ray_address:
        return RayTaskRunner(address=choice.ray_address)
    init: dict[str, Any] = {"num_cpus": choice.max_workers}
    if api_url:
        init["runtime_env"] = {"env_vars": {"PREFECT_API_URL": api_url}}
    return RayTaskRunner(init_kwargs=init)


def describe(choice: RunnerChoice) -> str:
    """A short human description of a runner choice, for logs and artifacts."""
    if choice.kind == "dask":
        return f"dask ({choice.dask_address or f'local cluster, {choice.max_workers} workers'})"
    if choice.kind == "ray":
        return f"ray ({choice.ray_address or 'local'})"
    if choice.kind == "threads":
        return f"threads ({choice.max_workers})"
    return "sequential"


@contextmanager
def retrain_lock(root: Path, params: OrchestrationParams) -> Iterator[None]:
    """Hold the retrain lock: a file lock in the project, plus the Prefect global concurrency limit.

    The file lock (``.prlp/retrain.lock``) serialises retrains on one machine, whatever the API
    (ephemeral included). The global concurrency limit ``params.retrain_limit`` (one slot,
    created if missing) serialises them across workers and machines sharing a Prefect server.

    Raises:
        TimeoutError: Another retrain held the lock for longer than ``params.lock_timeout_s``.
    """
    from filelock import FileLock, Timeout

    lock_path = root / ".prlp" / "retrain.lock"
    lock_path.parent.mkdir(parents=True, exist_ok=True)
    try:
        with FileLock(lock_path, timeout=params.lock_timeout_s), _global_limit(params):
            yield
    except Timeout as exc:
        raise TimeoutError(f"{lock_path}: another retrain is still running") from exc


@contextmanager
def _global_limit(params: OrchestrationParams) -> Iterator[None]:
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.actions import GlobalConcurrencyLimitCreate
    from prefect.concurrency.sync import concurrency
    from prefect.exceptions import ObjectAlreadyExists, ObjectNotFound

    name = params.retrain_limit
    with get_client(sync_client=True) as client:
        try:
            client.read_global_concurrency_limit_by_name(name)
        except ObjectNotFound:
            with suppress(ObjectAlreadyExists):  # another run created it meanwhile
                client.create_global_concurrency_limit(
                    GlobalConcurrencyLimitCreate(name=name, limit=1)
                )
    with concurrency(name, occupy=1, timeout_seconds=params.lock_timeout_s, strict=True):
        yield
