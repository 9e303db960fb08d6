"""Ingest flow: new drive bags in the landing zone → tracks → data version.

1. **find new bags**: bags in ``data/landing/`` (or the given paths), hashed; bags whose content
   is already in the manifest are not processed again (an interrupted run's bags are only moved).
2. **ingest <bag>**: one task per bag, run concurrently by the task runner of
   ``params.orchestration`` (threads, Dask, Ray or sequential), retried on transient errors
   (I/O, network) but not on a corrupt bag.
3. **record bags**: per-bag tracks, manifest (the commit point), combined tracks table; good bags
   move to ``data/raw/``, bad ones to ``data/quarantine/`` with ``<name>.error.json``.
4. **version data**: ``dvc add`` + optional git commit + ``dvc push``; warns (never fails) when
   there is no DVC/git repository or no remote.

The work itself is :func:`prlp.bags.ingest.ingest_bag`; this module only orchestrates it.
"""

from __future__ import annotations

import logging
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd
from prefect import flow, get_run_logger, task
from prefect.artifacts import create_markdown_artifact
from prefect.cache_policies import NO_CACHE
from prefect.states import Completed

from flows import bagstore, runners, versioning
from flows.bagstore import INGESTED, QUARANTINED, Layout
from flows.project import project_params
from prlp.config import Params
from prlp.errors import InputError, PRLPError, located
from prlp.io import write_parquet


@dataclass(frozen=True)
class BagPlan:
    """One bag found by the flow.

    Attributes:
        path: Where the bag is now.
        name: Its file or folder name.
        bag_id: Content hash (sha256).
        known: Its manifest status if it was seen before (``ingested``/``quarantined``), else None.
    """

    path: str
    name: str
    bag_id: str
    known: str | None = None


@dataclass
class IngestSummary:
    """Result of one ingest run (also the flow's return value).

    Attributes:
        ingested: Names of bags ingested by this run.
        quarantined: Name → error of bags that failed in this run.
        skipped: Names of bags already in the manifest (only moved if still in the landing zone).
        tracks: Rows in the combined tracks table after the run.
        runner: The task runner used.
        version: What ``dvc``/``git`` did.
    """

    ingested: list[str] = field(default_factory=list)
    quarantined: dict[str, str] = field(default_factory=dict)
    skipped: list[str] = field(default_factory=list)
    tracks: int = 0
    runner: str = ""
    version: dict[str, Any] = field(default_factory=dict)

    @property
    def message(self) -> str:
        """One-line summary."""
        return (
            f"{len(self.ingested)} ingested, {len(self.quarantined)} quarantined, "
            f"{len(self.skipped)} already known; {self.tracks} track rows"
        )


def _transient(task: Any, task_run: Any, state: Any) -> bool:
    """Retry condition: retry I/O-type errors, never a :class:`PRLPError` (a bad bag stays bad)."""
    exc = state.data if isinstance(state.data, BaseException) else None
    if exc is None:
        exc = state.result(raise_on_failure=False)
    return isinstance(exc, BaseException) and not isinstance(exc, PRLPError)


@task(name="find new bags", cache_policy=NO_CACHE)
def find_bags(layout: Layout, paths: list[str] | None) -> list[BagPlan]:
    """List candidate bags (landing zone or ``paths``) with their content hash and known status."""
    if paths:
        found = [Path(p).resolve() for p in paths]
        missing = [p for p in found if not p.exists()]
        if missing:
            raise InputError(located(missing[0], "no such bag"))
    else:
        found = bagstore.discover(layout.landing)
    manifest = bagstore.read_manifest(layout.manifest)
    known = dict(zip(manifest["bag_id"], manifest["status"], strict=True))
    plans = []
    for path in found:
        bag = bagstore.bag_id(path)
        plans.append(BagPlan(str(path), path.name, bag, known.get(bag)))
        known.setdefault(bag, "duplicate")  # a second copy in the same run is not reprocessed
    return plans


_TRANSIENT = re.compile(
    r": (OSError|TimeoutError|ConnectionError|InterruptedError|BlockingIOError)\b"
)


@dataclass
class BagTracks:
    """What :func:`ingest_one` returns for a good bag: its tracks and a few manifest facts."""

    tracks: pd.DataFrame
    info: dict[str, Any]


@task(name="ingest bag", task_run_name="ingest {name}", cache_policy=NO_CACHE, persist_result=False)
def ingest_one(path: str, name: str, params: Params, root: str) -> BagTracks:
    """Read, perceive and track one bag (:func:`prlp.bags.ingest.ingest_bag`).

    Raises:
        BagError: The bag is corrupt, truncated or unusable (never retried).
        OSError: A transient I/O error while reading it (retried).
    """
    from prlp.bags.ingest import ingest_bag
    from prlp.errors import BagError

    result = ingest_bag(Path(path), _sensors(Path(root), params), params.ingest)
    if not result.ok:
        if _TRANSIENT.search(result.row.error):
            raise OSError(result.row.error)
        raise BagError(result.row.error)
    row = result.row
    info = {"format": row.format, "duration_s": row.duration_s, "frames": row.n_frames}
    return BagTracks(result.tracks, info)


def _sensors(root: Path, params: Params) -> Path | None:
    """The bags' sensors file, as the DVC import stage finds it (None = autodetect topics)."""
    orch = params.orchestration
    for candidate in (
        root / orch.raw / "sensors.yaml",
        root / orch.landing / "sensors.yaml",
        root / params.ingest.sensors,
    ):
        if candidate.is_file():
            return candidate
    return None


@task(name="record bags", cache_policy=NO_CACHE)
def record(
    layout: Layout, done: dict[str, BagTracks], failed: dict[str, str], plans: list[BagPlan]
) -> pd.DataFrame:
    """Write per-bag tracks, the manifest, the combined tracks; move bags to raw or quarantine."""
    by_id = {p.bag_id: p for p in plans}
    rows, moves = [], []
    for bag, result in done.items():
        plan = by_id[bag]
        write_parquet(result.tracks, layout.bag_tracks(bag))
        target = bagstore.destination(layout.raw, plan.name, bag)
        rows.append(
            bagstore.manifest_row(
                bag, plan.name, INGESTED, layout.relative(target), result.tracks, None, result.info
            )
        )
        moves.append((Path(plan.path), target))
    for bag, error in failed.items():
        plan = by_id[bag]
        target = bagstore.destination(layout.quarantine, plan.name, bag)
        bagstore.write_error(layout.quarantine, target.name, bag, error)
        rows.append(
            bagstore.manifest_row(bag, plan.name, QUARANTINED, layout.relative(target), None, error)
        )
        moves.append((Path(plan.path), target))
    manifest = (
        bagstore.update_manifest(layout.manifest, rows)
        if rows
        else bagstore.read_manifest(layout.manifest)
    )
    # Bags seen before but still in the landing zone (an interrupted run): finish their move.
    paths = dict(zip(manifest["bag_id"], manifest["path"], strict=True))
    for plan in plans:
        if plan.known is not None and plan.bag_id in paths:
            moves.append((Path(plan.path), layout.root / paths[plan.bag_id]))
    sensors = layout.landing / "sensors.yaml"  # versioned with the bags (as `prlp synth` writes it)
    # also on the rerun of an interrupted run, whose bags are all known (``done`` is empty)
    if sensors.is_file() and (done or (manifest["status"] == INGESTED).any()):
        moves.append((sensors, layout.raw / "sensors.yaml"))
    tracks = bagstore.rebuild_tracks(layout, manifest)
    for source, target in list(moves):  # companions (``<bag>.truth.parquet``) go along
        for extra in bagstore.companions(source):
            moves.append((extra, target.with_name(target.name + extra.name[len(source.name) :])))
    for source, target in moves:
        if layout.landing in source.parents:
            bagstore.move(source, target)
        elif target.parent == layout.raw:  # a bag given by path is copied, never moved
            bagstore.copy(source, target)
    return tracks


@task(name="version data", cache_policy=NO_CACHE)
def version(layout: Layout, params: Params, message: str) -> versioning.VersionReport:
    """``dvc add data/raw`` (the pipeline's ``import@bags`` stage reads it); commit, push."""
    orch = params.orchestration
    return versioning.version_data(
        layout.root,
        [layout.raw],
        push=orch.dvc_push,
        git_commit=orch.git_commit,
        message=message,
        fallback_remote=layout.root / orch.dvc_remote if orch.dvc_remote else None,
    )


@flow(name="prlp-ingest", log_prints=True)
def ingest(
    project_dir: str = ".",
    paths: list[str] | None = None,
    params_file: str | None = None,
    overrides: dict[str, Any] | None = None,
) -> Any:
    """Ingest new bags of the landing zone (or ``paths``) into the tracks table and data version.

    Landing-zone bags are moved to ``data/raw`` or ``data/quarantine``; bags given by ``paths``
    are copied to ``data/raw`` when good and left in place (with an error file) when bad.

    The task runner is built from ``params.orchestration`` and the ``PRLP_*`` environment when
    the run starts (:mod:`flows.runners`), so one deployment serves threads, Dask and Ray.

    Args:
        project_dir: Project directory (holds ``params.yaml`` and ``data/``).
        paths: Bags to ingest instead of the landing zone's.
        params_file: Params file (default: ``<project_dir>/params.yaml``).
        overrides: Dotted-key params overrides (``{"orchestration.task_runner": "dask"}``).

    Returns:
        A ``Completed`` state holding the :class:`IngestSummary`, named ``Quarantined`` when
        some bag was quarantined (calling the flow returns the summary).
    """
    logger = get_run_logger()
    root = Path(project_dir).resolve()
    params = project_params(root, params_file, overrides)
    choice = runners.resolve(params.orchestration)
    layout = Layout.from_params(root, params.orchestration)
    plans = find_bags(layout, paths)
    summary = IngestSummary(runner=runners.describe(choice))
    new = [p for p in plans if p.known is None]
    summary.skipped = [p.name for p in plans if p.known is not None]
    logger.info("%d bags found, %d new; task runner %s", len(plans), len(new), summary.runner)
    done, failed = _process(new, params, root, choice)
    for plan in new:
        if plan.bag_id in done:
            summary.ingested.append(plan.name)
        else:
            summary.quarantined[plan.name] = failed[plan.bag_id]
            logger.warning("quarantined %s: %s", plan.name, failed[plan.bag_id])
    summary.tracks = len(record(layout, done, failed, plans))
    if params.orchestration.dvc_add:
        report = version(layout, params, f"data: ingest ({summary.message})")
        summary.version = asdict(report)
    _artifact(summary)
    logger.info(summary.message)
    name = "Quarantined" if summary.quarantined else "Completed"
    return Completed(data=summary, name=name, message=summary.message)


def _process(
    plans: list[BagPlan], params: Params, root: Path, choice: runners.RunnerChoice
) -> tuple[dict[str, BagTracks], dict[str, str]]:
    """Run :func:`ingest_one` for every bag on the chosen task runner; split good from bad."""
    done: dict[str, BagTracks] = {}
    failed: dict[str, str] = {}
    if not plans:
        return done, failed
    work = ingest_one.with_options(
        retries=params.orchestration.retries,
        retry_delay_seconds=params.orchestration.retry_delay_s,
        retry_condition_fn=_transient,
    )
    with runners.task_runner(choice, _api_url()) as runner:
        futures = {
            p.bag_id: runner.submit(
                work,
                parameters={"path": p.path, "name": p.name, "params": params, "root": str(root)},
            )
            for p in plans
        }
        for bag, future in futures.items():
            future.wait()
            state = future.state
            if state.is_completed():
                done[bag] = future.result()
            else:
                failed[bag] = _one_line(state.result(raise_on_failure=False))
    return done, failed


def _api_url() -> str | None:
    """The API this flow run reports to (a real server or this process's ephemeral one)."""
    from prefect.context import FlowRunContext

    context = FlowRunContext.get()
    return str(context.client.api_url).rstrip("/") if context and context.client else None


def _one_line(exc: object) -> str:
    text = str(exc).strip() or type(exc).__name__
    return text.splitlines()[0]


def _artifact(summary: IngestSummary) -> None:
    lines = [f"# Ingest: {summary.message}", "", f"Task runner: {summary.runner}", ""]
    if summary.ingested:
        lines += ["## Ingested", *[f"- `{n}`" for n in summary.ingested], ""]
    if summary.quarantined:
        lines += ["## Quarantined", "| bag | error |", "|---|---|"]
        lines += [f"| `{n}` | {e.replace('|', '/')} |" for n, e in summary.quarantined.items()]
    for warning in summary.version.get("warnings", []):
        lines.append(f"> {warning}")
    try:
        create_markdown_artifact("\n".join(lines), key="prlp-ingest", description=summary.message)
    except Exception as exc:  # an artifact is a nicety, never a failure
        logging.getLogger("prlp.flows").warning("no ingest artifact: %s", exc)
