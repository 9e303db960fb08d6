"""Ingest drive bags: read → perceive → tracks, one manifest row and one partition per bag.

:func:`ingest_bag` is a pure per-bag function (no output files) returning an
:class:`IngestResult`: the bag's tracks and its manifest row. Only **bad input** is quarantined:
a :class:`~prlp.errors.BagError` (truncated or corrupt bag, decode error, missing topic,
implausible data) gives ``status == "quarantined"`` with the error, and the exception object
itself travels in :attr:`IngestResult.error`. Anything else (a bug, a full disk, a network
hiccup) raises: the run fails loudly and the bag is retried next time.

:func:`ingest_bags` is what ``prlp ingest`` and the ingest flow share: under the lock of a
:class:`~prlp.bags.partitions.PartitionStore` it skips bags whose id and ingest key are already
in the manifest, writes one partition per new good bag and commits the manifest once.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from prlp.bags.frames import SensorFrame
from prlp.bags.partitions import (
    INGESTED,
    QUARANTINED,
    PartitionStore,
    ingest_key,
    scene_id,
    scene_name,
)
from prlp.errors import BagError, InputError, PRLPError, located

IMAGE_DETECTORS = ("hog", "onnx", "fusion")
"""Detectors that read camera images when the frame has a scan (``auto`` and ``lidar`` do not:
:mod:`prlp.perception.pipeline`), so that only these decode a LiDAR bag's images."""

if TYPE_CHECKING:
    import pandas as pd

    from prlp.bags.sensors import Sensors
    from prlp.config import IngestParams

__all__ = [
    "IngestResult",
    "Manifest",
    "ManifestRow",
    "Perceive",
    "ingest_bag",
    "ingest_bags",
    "scene_name",
]

Perceive = Callable[..., "pd.DataFrame"]


@dataclass
class ManifestRow:
    """What the manifest records about one bag (columns of :data:`prlp.schema.MANIFEST`).

    Attributes:
        bag_id: Content hash (``sha256:...``) of the bag's files.
        name: The bag's file or folder name.
        scene: Scene id of its tracks (``<stem>-<8 hex>``).
        status: ``ingested`` or ``quarantined``.
        error: Why it was quarantined (names the bag and the problem); None when ingested.
        error_type: Class name of that error (``BagError``); None when ingested.
        path: Where the bag is (as given to ``prlp ingest``; project-relative in the flow).
        format: ``ros1``, ``sqlite3``, ``mcap`` (empty when not a bag).
        start_ns: First message log time (ns), or -1.
        duration_s: Span of the messages (s), or None.
        message_counts: Topic → message count.
        frames: Sensor frames read.
        tracks: Distinct pedestrian tracks.
        rows: Track rows.
        dropped_points: NaN/inf LiDAR points dropped.
        ingest_key: :func:`~prlp.bags.partitions.ingest_key` of the run that read it.
        partition: Its tracks partition, relative to the store (None when it has no tracks).
    """

    bag_id: str
    name: str
    scene: str
    status: str = INGESTED
    error: str | None = None
    error_type: str | None = None
    path: str = ""
    format: str = ""
    start_ns: int = -1
    duration_s: float | None = None
    message_counts: dict[str, int] = field(default_factory=dict)
    frames: int = 0
    tracks: int = 0
    rows: int = 0
    dropped_points: int = 0
    ingest_key: str = ""
    partition: str | None = None

    def record(self) -> dict[str, Any]:
        """A flat record (``message_counts`` as a sorted JSON string) for the manifest table."""
        out = asdict(self)
        out["message_counts"] = json.dumps(self.message_counts, sort_keys=True)
        if out["duration_s"] is not None and out["duration_s"] != out["duration_s"]:
            out["duration_s"] = None  # NaN
        return out

    @classmethod
    def from_record(cls, rec: dict[str, Any]) -> ManifestRow:
        """A row back from a manifest record."""
        import pandas as pd

        values: dict[str, Any] = {}
        for name in cls.__dataclass_fields__:
            value = rec.get(name)
            if not isinstance(value, str | dict) and value is not None and pd.isna(value):
                value = None
            values[name] = value
        counts = values["message_counts"]
        values["message_counts"] = json.loads(counts) if isinstance(counts, str) else {}
        for name in ("start_ns", "frames", "tracks", "rows", "dropped_points"):
            values[name] = int(values[name]) if values[name] is not None else 0
        return cls(**values)


@dataclass
class IngestResult:
    """The outcome of ingesting one bag.

    Attributes:
        row: Its manifest row.
        tracks: Its tracks (TRACKS schema plus ``bag_id``); empty when quarantined.
        error: The :class:`BagError` that quarantined it (None when ingested).
    """

    row: ManifestRow
    tracks: pd.DataFrame
    error: BagError | None = None

    @property
    def ok(self) -> bool:
        """Whether the bag was ingested."""
        return self.row.status == INGESTED

    def raise_for_status(self) -> IngestResult:
        """Return self if ingested, else raise the bag's :class:`BagError` (the same object)."""
        if self.error is not None:
            raise self.error
        return self


def _default_perceive() -> Perceive:
    try:
        from prlp.perception.pipeline import perceive
    except ImportError as exc:  # pragma: no cover - perception ships with the package
        raise PRLPError(f"perception is not available ({exc})") from exc
    return perceive


def _resolve_sensors(sensors: Sensors | str | Path | None) -> Sensors | None:
    if sensors is None:
        return None
    if isinstance(sensors, str | Path):
        from prlp.bags.sensors import load_sensors

        return load_sensors(sensors)
    return sensors


def _counting(
    frames: Iterator[SensorFrame], on_frame: Callable[[int], None] | None
) -> Iterator[SensorFrame]:
    for frame in frames:
        if on_frame is not None:
            on_frame(frame.index)
        yield frame


def ingest_bag(
    path: str | Path,
    sensors: Sensors | str | Path | None = None,
    params: IngestParams | None = None,
    perceive: Perceive | None = None,
    *,
    dataset: str = "bags",
    scene: str | None = None,
    bag_id: str | None = None,
    on_frame: Callable[[int], None] | None = None,
) -> IngestResult:
    """Ingest one bag: hash it, check it, read its frames, perceive pedestrians, validate.

    Args:
        path: ROS 1 ``.bag`` file or ROS 2 bag directory.
        sensors: Sensors map, or the path of a sensors file; None finds topics by type.
        params: Ingest parameters (default: ``params.yaml``'s ``ingest`` section defaults).
        perceive: ``perceive(frames, params, *, scene, dataset) -> tracks``; default
            :func:`prlp.perception.pipeline.perceive`.
        dataset: ``dataset`` value of the tracks.
        scene: Scene id (default: :func:`~prlp.bags.partitions.scene_id` of path and bag id).
        bag_id: The bag's content hash when already known (else it is computed).
        on_frame: Called with each frame index as it is read (progress).

    Returns:
        The result. A bad bag (:class:`BagError`) does not raise: ``status == "quarantined"``.

    Raises:
        ConfigError: The sensors file is invalid (a configuration problem, not a bad bag).
        Exception: Anything that is not a problem of the bag (a bug, an I/O error) propagates.
    """
    from prlp.bags.integrity import check_integrity
    from prlp.bags.reader import bag_format, info_of, open_bag
    from prlp.bags.reader import bag_id as content_id
    from prlp.bags.stream import FrameStats, iter_frames
    from prlp.schema import empty, validate

    if params is None:
        from prlp.config import IngestParams

        params = IngestParams()
    sensors = _resolve_sensors(sensors)
    path = Path(path)
    row = ManifestRow(bag_id=bag_id or "", name=path.name, scene=scene or "", path=str(path))
    stats = FrameStats()
    tracks = empty("tracks")
    error: BagError | None = None
    try:
        if not path.exists():
            raise BagError(located(path, "no such bag"))
        row.bag_id = row.bag_id or content_id(path)
        row.scene = row.scene or scene_id(path, row.bag_id)
        row.format = bag_format(path)
        check_integrity(path, row.format)
        with open_bag(path) as reader:
            info = info_of(reader, path)
        row.start_ns, row.duration_s = info.start_ns, info.duration_s
        row.message_counts = info.message_counts
        frames = iter_frames(
            path,
            sensors,
            sync_tolerance_s=params.sync_tolerance_s,
            ego_max_gap_s=params.ego_max_gap_s,
            max_coordinate_m=params.max_coordinate_m,
            stats=stats,
            needs_images=params.detector in IMAGE_DETECTORS,
        )
        run = perceive or _default_perceive()
        tracks = run(_counting(frames, on_frame), params, scene=row.scene, dataset=dataset)
        if len(tracks):
            tracks = validate(tracks, "tracks", source=path)
    except BagError as exc:  # the bag's fault: quarantine it, the others go on
        message = str(exc).strip().splitlines()[0] if str(exc).strip() else "unusable bag"
        error = exc if str(path) in message else type(exc)(located(path, message))
        row.status, row.error, row.error_type = QUARANTINED, str(error), type(exc).__name__
        tracks = empty("tracks")
    tracks = tracks.assign(bag_id=row.bag_id)
    if not row.scene:
        row.scene = scene_name(path)
    row.frames = stats.n_frames
    row.dropped_points = stats.dropped_points
    if row.status == INGESTED:
        row.rows = len(tracks)
        row.tracks = int(tracks["track_id"].nunique()) if len(tracks) else 0
    return IngestResult(row=row, tracks=tracks, error=error)


@dataclass
class Manifest:
    """What one :func:`ingest_bags` run did, one row per distinct bag given.

    Attributes:
        rows: Manifest rows of the bags of the run (read now or reused), in the order given.
        reused: Bag ids whose row was reused (same content and ingest key: not read again).
        duplicates: Path → path of an earlier bag of the run with the same content.
        table: The committed manifest (every bag of the store, older runs included).
    """

    rows: list[ManifestRow] = field(default_factory=list)
    reused: set[str] = field(default_factory=set)
    duplicates: dict[str, str] = field(default_factory=dict)
    table: Any = None

    @property
    def quarantined(self) -> list[ManifestRow]:
        """Rows of the bags that were quarantined."""
        return [r for r in self.rows if r.status != INGESTED]

    def to_frame(self) -> pd.DataFrame:
        """The run's rows as a table (manifest columns)."""
        import pandas as pd

        from prlp.schema import MANIFEST

        return pd.DataFrame([r.record() for r in self.rows], columns=MANIFEST.names)

    @classmethod
    def read(cls, path: str | Path) -> Manifest:
        """Read a ``manifest.parquet`` back."""
        from prlp.io import read_parquet

        df = read_parquet(path)
        return cls([ManifestRow.from_record(rec) for rec in df.to_dict("records")], table=df)


def store_bag(
    store: PartitionStore,
    path: str | Path,
    key: str,
    sensors: Sensors | None,
    params: IngestParams,
    perceive: Perceive | None = None,
    *,
    dataset: str = "bags",
    bag_id: str | None = None,
    on_frame: Callable[[int], None] | None = None,
) -> ManifestRow:
    """Ingest one bag and write its partition (good bags with tracks); return its manifest row.

    The per-bag step of :func:`ingest_bags` and of the ingest flow's task (which then sets
    ``path`` to where it moves the bag). The manifest is not touched: :meth:`PartitionStore.commit`.

    Raises:
        Exception: What :func:`ingest_bag` raises (anything that is not a bad bag).
    """
    result = ingest_bag(
        path, sensors, params, perceive, dataset=dataset, bag_id=bag_id, on_frame=on_frame
    )
    row = result.row
    row.ingest_key = key
    if result.ok and len(result.tracks):
        row.partition = store.write_partition(row.bag_id, key, result.tracks)
    return row


def ingest_bags(
    paths: Sequence[str | Path],
    outdir: str | Path,
    sensors_file: str | Path | None = None,
    params: IngestParams | None = None,
    progress: bool = True,
    perceive: Perceive | None = None,
    *,
    dataset: str = "bags",
) -> Manifest:
    """Ingest many bags into the partition store ``outdir``; bad bags are quarantined.

    Under the store's lock: stale temporaries are removed, bags already in the manifest with the
    same ingest key are reused (not read), every other bag is read and its partition written,
    then the manifest is committed once, merged by bag id (earlier bags are kept).

    Args:
        paths: Bags (files or ROS 2 folders).
        outdir: The store folder (``tracks/<hex>.parquet``, ``manifest.parquet``).
        sensors_file: Sensors file; None finds topics by message type in each bag.
        params: Ingest parameters.
        progress: Show a rich progress bar.
        perceive: Perception function (default: :func:`prlp.perception.pipeline.perceive`).
        dataset: ``dataset`` value of the tracks.

    Returns:
        What the run did.

    Raises:
        InputError: A path does not exist (nothing is written).
        ConfigError: The sensors file is invalid (nothing is written).
        Exception: An error that is not a bad bag: the manifest is not committed.
    """
    from prlp.bags.reader import bag_id as content_id

    if params is None:
        from prlp.config import IngestParams

        params = IngestParams()
    missing = [Path(p) for p in paths if not Path(p).exists()]
    if missing:
        raise InputError(located(missing[0], "no such bag"))
    sensors = _resolve_sensors(sensors_file)
    key = ingest_key(params, sensors_file)
    store = PartitionStore(outdir)
    run = Manifest()

    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    bar = Progress(
        TextColumn("[bold]ingest[/] {task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        disable=not progress,
        transient=False,
    )
    with store.locked(params.lock_timeout_s), bar:
        manifest = store.read_manifest()
        seen: dict[str, str] = {}
        task = bar.add_task("", total=len(paths))
        for raw in paths:
            path = Path(raw)
            bid = content_id(path)
            if bid in seen:
                run.duplicates[str(path)] = seen[bid]
                bar.update(task, advance=1, description=f"{path.name}: duplicate")
                continue
            seen[bid] = str(path)
            known = store.known(manifest, bid, key)
            if known is not None:
                row = ManifestRow.from_record(known)
                run.reused.add(bid)
            else:

                def tick(index: int, name: str = path.name) -> None:
                    bar.update(task, description=f"{name}: frame {index + 1}")

                row = store_bag(
                    store,
                    path,
                    key,
                    sensors,
                    params,
                    perceive,
                    dataset=dataset,
                    bag_id=bid,
                    on_frame=tick,
                )
            run.rows.append(row)
            bar.update(task, advance=1, description=f"{path.name}: {row.status}")
        run.table = store.commit(r.record() for r in run.rows if r.bag_id not in run.reused)
    return run
