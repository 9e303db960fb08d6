"""What the demo feeds the platform: a fleet history (tracks) and each night's new bags.

* :func:`write_history`: earlier drives of the fleet, already perceived, as a data lake holds
  them: one tracks partition per drive in the ingest's partition store (``data/interim``),
  with its manifest row (status ``ingested``, ``format`` empty: no bag kept, ``path``
  ``fleet-history/<name>``). They are simulated by :func:`prlp.sim.fleet.scene_tracks`
  (interactive urban-intersection and campus scenes, perception noise) and never perceived
  again: the pipeline reads them beside the new bags' partitions.
* :func:`synthesize_bags`: the night's new drives as real bags (ROS 1, ROS 2 sqlite3, mcap) in
  the landing zone, recorded from the same interactive scenes with simulated LiDAR and camera,
  plus optionally one truncated upload that the ingest must quarantine. The nightly flow
  perceives them through the production ingest.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

__all__ = ["BAG_FORMATS", "History", "synthesize_bags", "write_history"]

BAG_FORMATS: tuple[str, ...] = ("ros1", "sqlite3", "mcap")
"""Formats of the night's bags, cycled."""


@dataclass
class History:
    """The fleet history written into the partition store.

    Attributes:
        drives: Drives (one partition each).
        tracks: Pedestrian tracks.
        rows: Track rows (10 Hz).
        seconds: Total drive time (s).
    """

    drives: int = 0
    tracks: int = 0
    rows: int = 0
    seconds: float = 0.0


def write_history(
    store_dir: Path,
    drives: int,
    seed: int,
    duration_s: float,
    *,
    max_range_m: float,
    on_drive: Callable[[str], None] | None = None,
) -> History:
    """Write ``drives`` simulated, already-perceived drives into the partition store.

    Drive ``i`` is scene kind ``urban``/``campus`` (alternating) with seed ``seed + i``.

    Args:
        store_dir: The ingest's partition store (``data/interim``).
        drives: Number of drives.
        seed: Seed of the first drive.
        duration_s: Length of each drive (s).
        max_range_m: Range of the simulated perception (the ingest's ``max_range_m``).
        on_drive: Called with each drive's name when written.

    Returns:
        What was written.
    """
    import io

    from prlp.bags.ingest import ManifestRow
    from prlp.bags.partitions import PartitionStore, scene_id
    from prlp.schema import validate
    from prlp.sim.fleet import scene_tracks
    from prlp.sim.scenes import KINDS

    store = PartitionStore(store_dir)
    key = "fleet-history"  # perceived by an earlier night's ingest, not re-read by this one
    rows: list[dict[str, object]] = []
    out = History()
    with store.locked(timeout_s=60.0):
        for i in range(drives):
            kind = KINDS[i % len(KINDS)]
            name = f"history_{i:04d}_{kind}"
            tracks = scene_tracks(kind, seed + i, duration_s, scene=name, max_range_m=max_range_m)
            buf = io.BytesIO()
            tracks.to_csv(buf, index=False, float_format="%.6f")
            bag_id = "sha256:" + hashlib.sha256(buf.getvalue()).hexdigest()
            scene = scene_id(name, bag_id)
            tracks = tracks.assign(
                scene=scene, track_id=tracks["track_id"].str.replace(name, scene, regex=False)
            )
            tracks = validate(tracks, "tracks", source=name).assign(bag_id=bag_id)
            row = ManifestRow(
                bag_id=bag_id,
                name=name,
                scene=scene,
                path=f"fleet-history/{name}",
                duration_s=duration_s,
                frames=int(duration_s * 10),
                tracks=int(tracks["track_id"].nunique()),
                rows=len(tracks),
                ingest_key=key,
            )
            if len(tracks):
                row.partition = store.write_partition(bag_id, key, tracks)
            rows.append(row.record())
            out.drives += 1
            out.tracks += row.tracks
            out.rows += row.rows
            out.seconds += duration_s
            if on_drive is not None:
                on_drive(name)
        store.commit(rows)
    return out


def synthesize_bags(
    landing: Path,
    count: int,
    duration_s: float,
    seed: int,
    *,
    prefix: str = "drive",
    broken: bool = False,
    on_bag: Callable[[Path], None] | None = None,
) -> list[Path]:
    """Record ``count`` interactive drives as bags (+ ``sensors.yaml``) in the landing zone.

    Drive ``i`` is an ``urban`` or ``campus`` scene (alternating) with seed ``seed + i``,
    recorded in the formats of :data:`BAG_FORMATS` in turn; with ``broken`` a truncated copy
    of the first ROS 1 bag is added (a failed upload the ingest must quarantine).

    Returns:
        The bags written, the broken one last.
    """
    from prlp.bags.sensors import dump_sensors
    from prlp.bags.write import bag_target
    from prlp.sim.drive import DriveOptions, synthetic_sensors, write_drive
    from prlp.sim.scenes import KINDS

    options = DriveOptions()
    landing.mkdir(parents=True, exist_ok=True)
    bags = []
    for i in range(count):
        kind = KINDS[i % len(KINDS)]
        fmt = BAG_FORMATS[i % len(BAG_FORMATS)]
        target = bag_target(landing, f"{prefix}_{i:02d}_{kind}", fmt)  # type: ignore[arg-type]
        bags.append(write_drive(target, kind, fmt, seed + i, duration_s, options=options))  # type: ignore[arg-type]
        if on_bag is not None:
            on_bag(target)
    dump_sensors(synthetic_sensors(options), landing / "sensors.yaml")
    if broken:
        first = next((b for b in bags if b.suffix == ".bag"), None)
        if first is not None:
            data = first.read_bytes()
            (landing / f"{prefix}_upload_truncated.bag").write_bytes(data[: len(data) // 4])
            bags.append(landing / f"{prefix}_upload_truncated.bag")
    return bags
