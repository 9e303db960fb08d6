"""Ingest flow: new drive bags in the landing zone → per-bag tracks partitions → data version.

1. **find new bags** (under the store's lock, held for the whole run): bags in ``data/landing/``
   (or the given paths), hashed; a bag whose id and ingest key are in the manifest is not read
   again (an interrupted run's bags are only moved). Ingested bags whose ingest key changed
   (new ingest params or sensors file) are read again from ``data/raw``.
2. **ingest <bag>**: one task per bag (:func:`prlp.bags.ingest.store_bag`, the same per-bag step
   as ``prlp ingest``), run concurrently by the task runner of ``params.orchestration``; each
   writes its bag's partition ``data/interim/tracks/<hex>.parquet`` and returns its manifest row.
   A bad bag (:class:`~prlp.errors.BagError`) comes back quarantined; any other error fails the
   task (I/O errors are retried), the good bags are still committed, then **the run fails** and
   the bag stays in ``data/landing/`` for the next run.
3. **record bags**: error files, the manifest (the commit point, merged by bag id), then good
   bags move to ``data/raw/``, bad ones to ``data/quarantine/`` with ``<name>.error.json``.
4. **version data**: ``dvc add`` of ``data/raw``, ``data/interim/tracks`` and the manifest,
   optional git commit, ``dvc push``; warns (never fails) when there is no DVC/git repository or
   no remote.
"""

from __future__ import annotations

import logging
from collections import Counter
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from prefect import flow, get_run_logger, task
from prefect.artifacts import create_markdown_artifact
from prefect.cache_policies import NO_CACHE
from prefect.states import Completed

from flows import bagstore, runners, versioning
from flows.bagstore import INGESTED, Layout
from flows.project import project_params
from prlp.bags.ingest import ManifestRow
from prlp.bags.partitions import PartitionStore, ingest_key
from prlp.config import Params
from prlp.errors import InputError, PRLPError, located


@dataclass(frozen=True)
class BagPlan:
    """One bag found by the flow.

    Attributes:
        path: Where the bag is now.
        name: Its file or folder name.
        bag_id: Content hash (sha256).
        known: Its manifest status if it can be reused as is (``ingested``/``quarantined``),
            ``duplicate`` for a second copy in this run, else None (it is read).
        stored: The bag is already in ``data/raw`` (read again after an ingest-key change).
    """

    path: str
    name: str
    bag_id: str
    known: str | None = None
    stored: bool = False


@dataclass
class IngestSummary:
    """Result of one ingest run (also the flow's return value).

    Attributes:
        ingested: Names of bags ingested by this run.
        quarantined: Name → error of bags quarantined by this run (the bag's path where two
            bags of the run share a name).
        skipped: Names of bags already in the manifest (only moved if still in the landing zone).
        reread: Names of stored bags read again because the ingest key changed.
        tracks: Track rows of every ingested bag after the run.
        runner: The task runner used.
        version: What ``dvc``/``git`` did.
    """

    ingested: list[str] = field(default_factory=list)
    quarantined: dict[str, str] = field(default_factory=dict)
    skipped: list[str] = field(default_factory=list)
    reread: list[str] = field(default_factory=list)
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
    """Retry condition: retry I/O-type errors (OSError), never a PRLPError nor a bug."""
    exc = state.data if isinstance(state.data, BaseException) else None
    if exc is None:
        exc = state.result(raise_on_failure=False)
    return isinstance(exc, OSError) and not isinstance(exc, PRLPError)


@task(name="find new bags", cache_policy=NO_CACHE)
def find_bags(layout: Layout, paths: list[str] | None, key: str) -> list[BagPlan]:
    """Candidate bags (landing zone or ``paths``, plus stored bags whose ingest key changed)."""
    if paths:
        found = [Path(p).resolve() for p in paths]
        missing = [p for p in found if not p.exists()]
        if missing:
            raise InputError(located(missing[0], "no such bag"))
    else:
        found = bagstore.discover(layout.landing)
        ignored = bagstore.not_bags(layout.landing, found)
        if ignored:
            get_run_logger().warning(
                "not bags, left in %s: %s", layout.landing, ", ".join(p.name for p in ignored)
            )
    store = layout.partitions()
    manifest = store.read_manifest()
    plans: list[BagPlan] = []
    seen: set[str] = set()
    for path in found:
        bag = bagstore.bag_id(path)
        if bag in seen:
            plans.append(BagPlan(str(path), path.name, bag, "duplicate"))
            continue
        seen.add(bag)
        known = store.known(manifest, bag, key)
        plans.append(BagPlan(str(path), path.name, bag, known["status"] if known else None))
    stale = manifest[(manifest["status"] == INGESTED) & (manifest["ingest_key"] != key)]
    for rec in stale.to_dict("records"):
        if rec["bag_id"] in seen:
            continue
        where = bagstore.stored_path(layout, INGESTED, rec["path"], rec["name"])
        if where.exists():
            plans.append(BagPlan(str(where), where.name, rec["bag_id"], None, stored=True))
    return plans


@task(name="ingest bag", task_run_name="ingest {name}", cache_policy=NO_CACHE, persist_result=False)
def ingest_one(
    path: str, name: str, bag_id: str, key: str, params: Params, root: str, store: str
) -> ManifestRow:
    """Read, perceive and track one bag and write its partition (:func:`store_bag`).

    Returns:
        Its manifest row: ``ingested``, or ``quarantined`` for a bad bag (a BagError).

    Raises:
        Exception: Anything that is not a problem of the bag (retried when it is an OSError).
    """
    from prlp.bags.ingest import store_bag
    from prlp.bags.sensors import load_sensors

    sensors = _sensors(Path(root), params)
    mapping = load_sensors(sensors) if sensors is not None else None
    return store_bag(PartitionStore(store), Path(path), key, mapping, params.ingest, bag_id=bag_id)


def _detector_at_root(root: Path, params: Params) -> Params:
    """``params`` with a relative ``ingest.onnx_model`` read from the project, not the cwd."""
    model = params.ingest.onnx_model
    if not model or Path(model).is_absolute():
        return params
    ingest = params.ingest.model_copy(update={"onnx_model": str(root / model)})
    return params.model_copy(update={"ingest": ingest})


def _sensors(root: Path, params: Params) -> Path | None:
    """The bags' sensors file, as the DVC import stage finds it (None = autodetect topics).

    Raises:
        InputError: The landing zone's ``sensors.yaml`` differs from the one stored with the
            bags in ``raw/``: the bags of one store share one sensors file, and taking either
            would read some bags with another rig's topics (nothing is moved or deleted).
    """
    orch = params.orchestration
    raw, landing = root / orch.raw / "sensors.yaml", root / orch.landing / "sensors.yaml"
    if raw.is_file() and landing.is_file() and raw.read_bytes() != landing.read_bytes():
        raise InputError(
            located(
                landing,
                f"differs (byte for byte) from {raw}, the sensors file of the stored bags; "
                "the bags of one store share one sensors file: ingest bags of another rig into "
                f"another project, or, if the new file describes every stored bag, replace {raw} "
                "with it (the stored bags are then read again)",
            )
        )
    for candidate in (raw, landing, root / params.ingest.sensors):
        if candidate.is_file():
            return candidate
    return None


@task(name="record bags", cache_policy=NO_CACHE)
def record(layout: Layout, rows: list[ManifestRow], plans: list[BagPlan]) -> int:
    """Error files, the manifest commit, then the moves; return the track rows of the store."""
    by_id = {p.bag_id: p for p in plans if p.known != "duplicate"}
    committed, moves = [], []
    claimed: set[Path] = set()  # two bags given by path may share a name
    for row in rows:
        plan = by_id[row.bag_id]
        source = Path(plan.path)
        if plan.stored and row.status == INGESTED:
            target = source
        elif row.status == INGESTED:
            target = bagstore.destination(layout.raw, plan.name, row.bag_id, claimed)
        else:
            target = bagstore.destination(layout.quarantine, plan.name, row.bag_id, claimed)
            bagstore.write_error(
                layout.quarantine,
                target.name,
                row.bag_id,
                str(row.error),
                str(row.error_type),
                moved_from=source.name if plan.stored else "",
            )
        claimed.add(target)
        committed.append(replace(row, name=plan.name, path=layout.relative(target)).record())
        moves.append((source, target))
    manifest = layout.partitions().commit(committed)
    # Bags seen before but still in the landing zone (an interrupted run): finish their move,
    # to a target resolved inside raw/ or quarantine/ (never the manifest's path as is).
    places = {r["bag_id"]: r for r in manifest.to_dict("records")}
    for plan in plans:
        if plan.known is not None and plan.bag_id in places:
            rec = places[plan.bag_id]
            target = bagstore.stored_path(layout, rec["status"], rec["path"], rec["name"])
            moves.append((Path(plan.path), target))
    planned = {target for _, target in moves}
    moves += [  # stored bags quarantined by an interrupted run (this run's are planned above)
        (source, target)
        for source, target in bagstore.unfinished_quarantine(layout, manifest)
        if target not in planned
    ]
    sensors = layout.landing / "sensors.yaml"  # versioned with the bags (as `prlp synth` writes it)
    # also on the rerun of an interrupted run, whose bags are all known (``rows`` is empty)
    if sensors.is_file() and (rows or (manifest["status"] == INGESTED).any()):
        moves.append((sensors, layout.raw / "sensors.yaml"))
    for source, target in list(moves):  # companions (``<bag>.truth.parquet``) go along
        for extra in bagstore.companions(source):
            moves.append((extra, target.with_name(target.name + extra.name[len(source.name) :])))
    landing, raw = layout.landing.resolve(), layout.raw.resolve()
    quarantine = layout.quarantine.resolve()
    for source, target in moves:
        if source == target:
            continue
        held = source.resolve().parents
        # landed bags move; a stored bag moves from raw/ only when its re-read quarantined it
        if landing in held or (raw in held and target.parent.resolve() == quarantine):
            bagstore.move(source, target)
        elif target.parent.resolve() in (layout.raw.resolve(), layout.quarantine.resolve()):
            bagstore.copy(source, target)  # a bag given by path is copied, never moved
    good = manifest[manifest["status"] == INGESTED]
    return int(good["rows"].sum())


@task(name="version data", cache_policy=NO_CACHE)
def version(layout: Layout, params: Params, message: str) -> versioning.VersionReport:
    """``dvc add`` the bags (``data/raw``) and the partition set (``tracks/`` + manifest); push.

    The pipeline's ``import@bags`` stage reads the partitions: a fresh clone gets them with
    ``dvc pull`` and never perceives a bag again.
    """
    orch = params.orchestration
    store = layout.partitions()
    return versioning.version_data(
        layout.root,
        [layout.raw, store.tracks_dir, store.manifest_path],
        push=orch.dvc_push,
        git_commit=orch.git_commit,
        message=message,
        fallback_remote=layout.root / orch.dvc_remote if orch.dvc_remote else None,
        timeout=orch.lock_timeout_s,
    )


@flow(name="prlp-ingest", log_prints=True)
def ingest(
    project_dir: str = ".",
    paths: list[str] | None = None,
    params_file: str | None = None,
    overrides: dict[str, Any] | None = None,
) -> Any:
    """Ingest new bags of the landing zone (or ``paths``) into tracks partitions and data version.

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

    Raises:
        InputError: The project directory or a given bag does not exist, or the landing zone's
            ``sensors.yaml`` differs from the stored bags' (nothing is moved).
        ConfigError: ``ingest.onnx_model`` names no file (relative: to the project).
        Exception: A bag failed for a reason that is not the bag's (after the others were
            committed); that bag stays where it was.
    """
    logger = get_run_logger()
    root = Path(project_dir).resolve()
    if not root.is_dir():
        raise InputError(located(project_dir, "no such project directory"))
    params = _detector_at_root(root, project_params(root, params_file, overrides))
    choice = runners.resolve(params.orchestration)
    layout = Layout.from_params(root, params.orchestration)
    sensors = _sensors(root, params)
    key = ingest_key(params.ingest, sensors)
    summary = IngestSummary(runner=runners.describe(choice))
    with layout.partitions().locked(params.ingest.lock_timeout_s):
        bagstore.clean_partial(layout.raw, layout.quarantine)
        plans = find_bags(layout, paths, key)
        todo = [p for p in plans if p.known is None]
        summary.skipped = [p.name for p in plans if p.known is not None]
        logger.info(
            "%d bags found, %d to read; task runner %s", len(plans), len(todo), summary.runner
        )
        rows, crashed = _process(todo, params, root, key, layout, choice)
        names = Counter(p.name for p in todo)
        for row in rows:
            plan = next(p for p in todo if p.bag_id == row.bag_id)
            if row.status == INGESTED:
                (summary.reread if plan.stored else summary.ingested).append(plan.name)
            else:  # two bags of one name (given by path) are told apart by their path
                label = plan.name if names[plan.name] == 1 else plan.path
                summary.quarantined[label] = str(row.error)
                logger.warning("quarantined %s: %s", label, row.error)
        summary.tracks = record(layout, rows, plans)
        if params.orchestration.dvc_add and not crashed:  # under the lock: no half-moved raw/
            report = version(layout, params, f"data: ingest ({summary.message})")
            summary.version = asdict(report)
    if crashed:
        name, exc = crashed[0]
        logger.error("ingest of %s failed (not a bad bag, left in place): %r", name, exc)
        raise exc
    _artifact(summary)
    logger.info(summary.message)
    name = "Quarantined" if summary.quarantined else "Completed"
    return Completed(data=summary, name=name, message=summary.message)


def _process(
    plans: list[BagPlan],
    params: Params,
    root: Path,
    key: str,
    layout: Layout,
    choice: runners.RunnerChoice,
) -> tuple[list[ManifestRow], list[tuple[str, BaseException]]]:
    """Run :func:`ingest_one` for every bag on the chosen task runner.

    Returns:
        The manifest rows of the bags that completed (ingested or quarantined), and
        ``(name, exception)`` of the bags whose task failed (the exception as raised).
    """
    rows: list[ManifestRow] = []
    crashed: list[tuple[str, BaseException]] = []
    if not plans:
        return rows, crashed
    work = ingest_one.with_options(
        retries=params.orchestration.retries,
        retry_delay_seconds=params.orchestration.retry_delay_s,
        retry_condition_fn=_transient,
    )
    with runners.task_runner(choice, _api_url()) as runner:
        futures = {
            p.bag_id: runner.submit(
                work,
                parameters={
                    "path": p.path,
                    "name": p.name,
                    "bag_id": p.bag_id,
                    "key": key,
                    "params": params,
                    "root": str(root),
                    "store": str(layout.store),
                },
            )
            for p in plans
        }
        names = {p.bag_id: p.name for p in plans}  # two bags may share a name, never an id
        for bag, future in futures.items():
            name = names[bag]
            future.wait()
            state = future.state
            if state.is_completed():
                rows.append(future.result())
            else:
                exc = state.result(raise_on_failure=False)
                if not isinstance(exc, BaseException):
                    exc = PRLPError(f"{name}: ingest task {state.name.lower()}")
                crashed.append((name, exc))
    return rows, crashed


def _api_url() -> str | None:
    """The API this flow run reports to (a real server or this process's ephemeral one)."""
    from prefect.context import FlowRunContext

    context = FlowRunContext.get()
    return str(context.client.api_url).rstrip("/") if context and context.client else None


def _artifact(summary: IngestSummary) -> None:
    lines = [f"# Ingest: {summary.message}", "", f"Task runner: {summary.runner}", ""]
    if summary.ingested:
        lines += ["## Ingested", *[f"- `{n}`" for n in summary.ingested], ""]
    if summary.reread:
        lines += ["## Read again (ingest params changed)", *[f"- `{n}`" for n in summary.reread]]
    if summary.quarantined:
        lines += ["## Quarantined", "| bag | error |", "|---|---|"]
        lines += [f"| `{n}` | {e.replace('|', '/')} |" for n, e in summary.quarantined.items()]
    for warning in summary.version.get("warnings", []):
        lines.append(f"> {warning}")
    try:
        create_markdown_artifact("\n".join(lines), key="prlp-ingest", description=summary.message)
    except Exception as exc:  # an artifact is a nicety, never a failure
        logging.getLogger("prlp.flows").warning("no ingest artifact: %s", exc)
