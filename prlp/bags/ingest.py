"""Ingest drive bags: read → perceive → tracks, with a manifest row per bag.

:func:`ingest_bag` is a pure per-bag function (no output files) returning an
:class:`IngestResult`: the bag's tracks and its manifest row. A bad bag never raises: its
result has ``status == "failed"`` and an error naming the bag and the problem (call
:meth:`IngestResult.raise_for_status` to get the :class:`~prlp.errors.BagError`). This is what
the Prefect flow maps over bags concurrently and uses to quarantine failures.

:func:`ingest_bags` runs it over many bags with a progress bar and writes
``OUTDIR/tracks.parquet`` (the good bags' tracks, atomically), ``OUTDIR/manifest.parquet`` and
``OUTDIR/manifest.json`` (one row per bag, failed ones included).
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from prlp.bags.frames import SensorFrame
from prlp.errors import BagError, ConfigError, PRLPError, located

if TYPE_CHECKING:
    import pandas as pd

    from prlp.bags.sensors import Sensors
    from prlp.config import IngestParams

Perceive = Callable[..., "pd.DataFrame"]

MANIFEST_COLUMNS = (
    "bag_id",
    "path",
    "scene",
    "format",
    "start_ns",
    "duration_s",
    "message_counts",
    "status",
    "error",
    "n_frames",
    "n_tracks",
    "n_rows",
    "dropped_points",
)


def scene_name(path: str | Path) -> str:
    """Scene name of a bag: its file or folder name without the format suffix."""
    name = Path(path).name
    for suffix in (".bag", ".mcap", ".sqlite3", ".db3"):
        if name.endswith(suffix) and len(name) > len(suffix):
            return name[: -len(suffix)]
    return name


@dataclass
class ManifestRow:
    """What the manifest records about one bag.

    Attributes:
        bag_id: Content hash (``sha256:...``) of the bag's files; empty if unreadable.
        path: The bag path as given.
        scene: Scene name of its tracks.
        format: ``ros1``, ``sqlite3``, ``mcap`` (or empty when not a bag).
        start_ns: First message log time (ns), or -1.
        duration_s: Span of the messages (s), or NaN.
        message_counts: Topic → message count.
        status: ``ok`` or ``failed``.
        error: Why it failed (names the bag and the problem); empty when ok.
        n_frames: Sensor frames read.
        n_tracks: Distinct pedestrian tracks.
        n_rows: Track rows.
        dropped_points: NaN/inf LiDAR points dropped.
    """

    bag_id: str
    path: str
    scene: str
    format: str = ""
    start_ns: int = -1
    duration_s: float = float("nan")
    message_counts: dict[str, int] = field(default_factory=dict)
    status: str = "ok"
    error: str = ""
    n_frames: int = 0
    n_tracks: int = 0
    n_rows: int = 0
    dropped_points: int = 0

    def record(self) -> dict[str, Any]:
        """A flat record (``message_counts`` as a sorted JSON string) for tables."""
        out = asdict(self)
        out["message_counts"] = json.dumps(self.message_counts, sort_keys=True)
        return out


@dataclass
class IngestResult:
    """The outcome of ingesting one bag.

    Attributes:
        row: Its manifest row.
        tracks: Its tracks (TRACKS schema plus ``bag_id``); empty when failed or no pedestrian.
    """

    row: ManifestRow
    tracks: pd.DataFrame

    @property
    def ok(self) -> bool:
        """Whether the bag was ingested."""
        return self.row.status == "ok"

    def raise_for_status(self) -> IngestResult:
        """Return self if ok, else raise the bag's :class:`BagError`."""
        if not self.ok:
            raise BagError(self.row.error)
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
    on_frame: Callable[[int], None] | None = None,
) -> IngestResult:
    """Ingest one bag: hash it, read its frames, perceive pedestrians, validate the tracks.

    Args:
        path: ROS 1 ``.bag`` file or ROS 2 bag directory.
        sensors: Sensors map, or the path of a sensors file; None finds topics by type.
        params: Ingest parameters (default: ``params.yaml``'s ``ingest`` section defaults).
        perceive: ``perceive(frames, params, *, scene, dataset) -> tracks``; default
            :func:`prlp.perception.pipeline.perceive`.
        dataset: ``dataset`` value of the tracks.
        scene: Scene name (default: :func:`scene_name` of the path).
        on_frame: Called with each frame index as it is read (progress).

    Returns:
        The result; never raises for a bad bag (``status == "failed"`` with the error). An
        unexpected exception is recorded the same way, as ``"<bag>: <Type>: <message>"``.

    Raises:
        ConfigError: The sensors file is invalid (a configuration problem, not a bad bag).
    """
    from prlp.bags.reader import bag_format, bag_id, info_of, open_bag
    from prlp.bags.stream import FrameStats, iter_frames
    from prlp.schema import empty, validate

    if params is None:
        from prlp.config import IngestParams

        params = IngestParams()
    sensors = _resolve_sensors(sensors)
    path = Path(path)
    row = ManifestRow(bag_id="", path=str(path), scene=scene or scene_name(path))
    stats = FrameStats()
    tracks = empty("tracks")
    try:
        row.format = bag_format(path)
        row.bag_id = bag_id(path)
        with open_bag(path) as reader:
            info = info_of(reader, path)
        row.start_ns, row.duration_s = info.start_ns, info.duration_s
        row.message_counts = info.message_counts
        frames = iter_frames(
            path,
            sensors,
            sync_tolerance_s=params.sync_tolerance_s,
            ego_max_gap_s=params.ego_max_gap_s,
            stats=stats,
        )
        run = perceive or _default_perceive()
        tracks = run(_counting(frames, on_frame), params, scene=row.scene, dataset=dataset)
        if len(tracks):
            tracks = validate(tracks, "tracks", source=path)
        tracks = tracks.assign(bag_id=row.bag_id)
    except ConfigError:
        raise
    except Exception as exc:  # a bad bag must not stop the others: record it as failed
        message = str(exc) if isinstance(exc, PRLPError) else f"{type(exc).__name__}: {exc}"
        row.status = "failed"
        row.error = message if str(path) in message else located(path, message)
        tracks = empty("tracks").assign(bag_id=row.bag_id)
    row.n_frames = stats.n_frames
    row.dropped_points = stats.dropped_points
    if row.status == "ok":
        row.n_rows = len(tracks)
        row.n_tracks = int(tracks["track_id"].nunique()) if len(tracks) else 0
    return IngestResult(row=row, tracks=tracks)


@dataclass
class Manifest:
    """The manifest of an ingest run: one :class:`ManifestRow` per bag."""

    rows: list[ManifestRow] = field(default_factory=list)

    @property
    def failed(self) -> list[ManifestRow]:
        """Rows of the bags that failed."""
        return [r for r in self.rows if r.status != "ok"]

    def to_frame(self) -> pd.DataFrame:
        """The manifest as a table (columns :data:`MANIFEST_COLUMNS`)."""
        import pandas as pd

        return pd.DataFrame([r.record() for r in self.rows], columns=list(MANIFEST_COLUMNS))

    def write(self, outdir: str | Path) -> Path:
        """Write ``manifest.parquet`` and ``manifest.json`` atomically; return the Parquet path."""
        from prlp.io import write_json, write_parquet

        outdir = Path(outdir)
        records = []
        for r in self.rows:
            rec = asdict(r)
            if rec["duration_s"] != rec["duration_s"]:  # NaN is not JSON
                rec["duration_s"] = None
            records.append(rec)
        write_json(records, outdir / "manifest.json")
        return write_parquet(self.to_frame(), outdir / "manifest.parquet")

    @classmethod
    def read(cls, path: str | Path) -> Manifest:
        """Read a ``manifest.parquet`` back."""
        from prlp.io import read_parquet

        df = read_parquet(path)
        rows = []
        for rec in df.to_dict("records"):
            rec["message_counts"] = json.loads(rec["message_counts"] or "{}")
            rows.append(ManifestRow(**{k: rec[k] for k in MANIFEST_COLUMNS}))
        return cls(rows)


def combine_tracks(results: Iterable[IngestResult]) -> pd.DataFrame:
    """Concatenate the tracks of the good results into one validated table (maybe empty)."""
    import pandas as pd

    from prlp.schema import empty, validate

    parts = [r.tracks for r in results if r.ok and len(r.tracks)]
    if not parts:
        return empty("tracks").assign(bag_id=pd.Series(dtype="string"))
    return validate(pd.concat(parts, ignore_index=True), "tracks", source="ingested bags")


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
    """Ingest many bags; a failing bag is recorded and the others go on.

    Writes ``OUTDIR/tracks.parquet`` (good bags' tracks, plus ``bag_id``), and the manifest
    (``OUTDIR/manifest.parquet`` and ``.json``). Two bags with the same content are ingested once
    (the second is recorded as failed: duplicate); bags with the same scene name get their format
    appended to the scene (``drive-mcap``) so track ids stay unique.

    Args:
        paths: Bags (files or ROS 2 folders).
        outdir: Output folder.
        sensors_file: Sensors file; None finds topics by message type in each bag.
        params: Ingest parameters.
        progress: Show a rich progress bar.
        perceive: Perception function (default: :func:`prlp.perception.pipeline.perceive`).
        dataset: ``dataset`` value of the tracks.

    Returns:
        The manifest.
    """
    from prlp.bags.reader import bag_format
    from prlp.io import write_parquet

    sensors = _resolve_sensors(sensors_file)
    outdir = Path(outdir)
    results: list[IngestResult] = []
    seen_ids: dict[str, str] = {}
    seen_scenes: set[str] = set()

    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
    )

    bar = Progress(
        TextColumn("[bold]ingest[/] {task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        disable=not progress,
        transient=False,
    )
    with bar:
        task = bar.add_task("", total=len(paths))
        for raw in paths:
            path = Path(raw)
            scene = scene_name(path)
            if scene in seen_scenes:
                with contextlib.suppress(PRLPError):
                    scene = f"{scene}-{bag_format(path)}"
            seen_scenes.add(scene)

            def tick(index: int, name: str = path.name) -> None:
                bar.update(task, description=f"{name}: frame {index + 1}")

            result = ingest_bag(
                path, sensors, params, perceive, dataset=dataset, scene=scene, on_frame=tick
            )
            bid = result.row.bag_id
            if result.ok and bid in seen_ids:
                result.row.status = "failed"
                result.row.error = located(
                    path, f"same content as {seen_ids[bid]} (already ingested in this run)"
                )
                result.row.n_tracks = result.row.n_rows = 0
            elif result.ok:
                seen_ids[bid] = str(path)
            results.append(result)
            bar.update(task, advance=1, description=f"{path.name}: {result.row.status}")
    manifest = Manifest([r.row for r in results])
    write_parquet(combine_tracks(results), outdir / "tracks.parquet")
    manifest.write(outdir)
    return manifest
