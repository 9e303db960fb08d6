"""Synthetic drives: a simulated world recorded as a bag (ROS 1, ROS 2 sqlite3 or mcap).

Sensor set-up (all in ``base_link``: origin rear-axle midpoint, x forward, y left, z up):

* ``/velodyne_points``: PointCloud2, frame ``velodyne`` at (1.5, 0, 1.8) m, no rotation; 10 Hz,
  32 beams (−30.67°…+10.67°), 0.2° azimuth steps (57,600 rays, ~50k returns), 80 m range,
  σ = 2 cm range noise, 2 % dropout; points packed as x, y, z, intensity, ring, time (22 bytes);
  a pedestrian is a body cylinder and a narrower head (:mod:`prlp.sim.sweep`).
* ``/camera/image_raw/compressed`` (JPEG; ``image="raw"``: ``/camera/image_raw``, bgr8): 10 Hz,
  stamped 12 ms after the sweep, frame ``camera_optical``; ``/camera/camera_info`` with every
  image: 640×480, f = 500 px (65° horizontal field of view), or KITTI's 1242×375, f = 721 px
  (:meth:`CameraSpec.kitti`).
* ``/odom``: Odometry ``odom`` → ``base_link`` at 50 Hz (pose, forward speed, yaw rate).
* ``/detections``: vision_msgs/Detection2DArray with every image: the true boxes of the
  pedestrians in view within ``truth_range_m``, ±2 px jitter, 10 % missed, score 0.6–0.95.
* ``/tf_static`` (once): base_link → velodyne, base_link → camera_link at (1.7, 0, 1.5) m,
  camera_link → camera_optical (rpy −90°, 0, −90°).

Ground truth is written beside the bag as ``<bag>.truth.parquet`` in the TRACKS schema: one row
per pedestrian and LiDAR sweep (``frame`` = sweep index = :attr:`SensorFrame.index`; ``scene`` =
:func:`prlp.bags.ingest.scene_name` of the bag, as ingest names it), ``x, y`` in
``base_link``, plus ``range_m``, ``n_points`` (LiDAR returns on the pedestrian), ``in_camera``,
the image box ``box_x1..box_y2`` (NaN when out of view) and ``visible`` = within
``truth_range_m``, inside the camera's field of view and hit by at least one LiDAR ray (not fully
occluded).

Everything is deterministic for a seed (the bag's content; ROS 2 metadata has no wall-clock).
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import pandas as pd

from prlp.bags import msgs
from prlp.bags.ingest import scene_name
from prlp.bags.sensors import Extrinsic, Sensors
from prlp.bags.write import FORMATS, BagWriter, Format
from prlp.errors import InputError, located
from prlp.sim import lidar as lidar_sim
from prlp.sim.camera import CameraSpec, pedestrian_box, render
from prlp.sim.sweep import lidar_xyz, objects_in_base, sweep
from prlp.sim.world import World, scenario_world, tracks_world

START_NS = 1_700_000_000 * 1_000_000_000  # stamp of the first sweep
OPTICAL_RPY = (-np.pi / 2, 0.0, -np.pi / 2)  # camera_link (x forward) → optical (z forward)
TOPICS = {
    "lidar": "/velodyne_points",
    "image_raw": "/camera/image_raw",
    "image_jpeg": "/camera/image_raw/compressed",
    "camera_info": "/camera/camera_info",
    "odometry": "/odom",
    "detections": "/detections",
    "tf_static": "/tf_static",
}


@dataclass(frozen=True)
class DriveOptions:
    """What a synthetic drive records.

    Attributes:
        lidar_hz: Sweep rate (Hz).
        camera_hz: Image rate (Hz); 0 = no camera.
        odom_hz: Odometry rate (Hz).
        image: ``jpeg`` (CompressedImage), ``raw`` (Image bgr8) or ``none``.
        detections: Record a ``Detection2DArray`` topic.
        tf_static: Record ``/tf_static`` (off: extrinsics come from the sensors file).
        truth_range_m: Farthest pedestrian counted as visible in the truth (m).
        compress: Compress the bag (lz4 / zstd; about a third smaller).
        lidar: The LiDAR model.
        camera: The camera.
    """

    lidar_hz: float = 10.0
    camera_hz: float = 10.0
    odom_hz: float = 50.0
    image: Literal["jpeg", "raw", "none"] = "jpeg"
    detections: bool = True
    tf_static: bool = True
    truth_range_m: float = 40.0
    compress: bool = False
    lidar: lidar_sim.LidarModel = field(default_factory=lidar_sim.LidarModel)
    camera: CameraSpec = field(default_factory=CameraSpec)


def synthetic_sensors(options: DriveOptions | None = None) -> Sensors:
    """The sensors map of a synthetic drive (with its extrinsics as the fallback)."""
    options = options or DriveOptions()
    image = {"jpeg": TOPICS["image_jpeg"], "raw": TOPICS["image_raw"]}.get(options.image)
    has_camera = image is not None and options.camera_hz > 0
    return Sensors(
        lidar=TOPICS["lidar"],
        camera_image=image if has_camera else None,
        camera_info=TOPICS["camera_info"] if has_camera else None,
        odometry=TOPICS["odometry"],
        detections=TOPICS["detections"] if has_camera and options.detections else None,
        base_frame="base_link",
        extrinsics={
            "velodyne": Extrinsic(xyz=lidar_xyz(options.lidar), rpy=(0.0, 0.0, 0.0)),
            "camera_optical": Extrinsic(xyz=options.camera.position, rpy=OPTICAL_RPY),
        },
    )


def truth_path(bag: str | Path) -> Path:
    """Where the ground truth of a bag is written: ``<bag>.truth.parquet`` beside it."""
    bag = Path(bag)
    return bag.with_name(bag.name + ".truth.parquet")


def _colours(n: int, seed: int) -> list[tuple[int, int, int]]:
    rng = np.random.default_rng(seed + 7919)
    out: list[tuple[int, int, int]] = []
    for _ in range(n):
        r, g, b = (int(c) for c in rng.integers(30, 230, size=3))
        out.append((r, g, b))
    return out


def write_drive(
    out_path: str | Path,
    scenario_or_tracks: str | pd.DataFrame,
    fmt: Format = "mcap",
    seed: int = 0,
    duration_s: float = 10.0,
    *,
    maneuver: str | None = None,
    scene: str | None = None,
    options: DriveOptions | None = None,
    overwrite: bool = False,
) -> Path:
    """Simulate a drive and record it as a bag, with its ground truth beside it.

    Args:
        out_path: The bag to create (``.bag`` file for ``ros1``, a directory for ROS 2).
        scenario_or_tracks: A built-in scenario name (``crossing``, ``yielding``,
            ``walking_along``, ``mixed``) or a tracks table to replay.
        fmt: ``ros1``, ``sqlite3`` or ``mcap``.
        seed: Random seed; the same seed gives the same drive.
        duration_s: Drive length (s); a replayed scene is cut to it.
        maneuver: ``straight`` or ``right_turn`` for built-in scenarios.
        scene: Scene of the tracks table to replay (default: the first).
        options: Sensor options (rates, image encoding, topics).
        overwrite: Replace an existing bag.

    Returns:
        The bag path. The truth is at :func:`truth_path` of it.

    Raises:
        InputError: Unknown format or scenario, existing output, or an unusable tracks table.
    """
    if fmt not in FORMATS:
        raise InputError(f"unknown bag format {fmt!r}; expected one of {', '.join(FORMATS)}")
    opt = options or DriveOptions()
    out = Path(out_path)
    if out.exists() and not overwrite:
        raise InputError(located(out, "already exists (pass overwrite=True to replace it)"))
    if isinstance(scenario_or_tracks, str):
        world = scenario_world(scenario_or_tracks, seed, duration_s, maneuver)
    else:
        world = tracks_world(scenario_or_tracks, seed, scene=scene, duration_s=duration_s)
    span = float(world.t[-1])
    duration = min(duration_s, span) if not isinstance(scenario_or_tracks, str) else duration_s
    out.parent.mkdir(parents=True, exist_ok=True)
    # The bag is written under its final name inside a hidden staging folder, then moved: a
    # ROS 2 writer names its storage file after its folder, recorded in metadata.yaml.
    staging = out.with_name(f".{out.name}.tmp{os.getpid()}")
    _remove(staging)
    staging.mkdir()
    tmp = staging / out.name
    try:
        truth = _record(world, tmp, fmt, seed, duration, opt, scene_name=scene_name(out))
        _remove(out)
        os.replace(tmp, out)
    finally:
        _remove(staging)
    from prlp.io import write_parquet

    write_parquet(truth, truth_path(out))
    return out


def _remove(path: Path) -> None:
    if path.is_dir():
        shutil.rmtree(path)
    elif path.exists():
        path.unlink()


def _record(
    world: World,
    path: Path,
    fmt: Format,
    seed: int,
    duration: float,
    opt: DriveOptions,
    scene_name: str,
) -> pd.DataFrame:
    """Write the bag's messages in time order; return the truth table."""
    rng = np.random.default_rng(seed + 1)
    dirs, ring = opt.lidar.rays()
    sensors = synthetic_sensors(opt)
    colours = _colours(len(world.ped_ids), seed)
    n_sweeps = max(int(np.floor(duration * opt.lidar_hz + 1e-9)), 1)
    events: list[tuple[int, int, int]] = []  # (stamp, kind, k) — kind orders same-stamp events
    events += [
        (START_NS + round(k * 1e9 / opt.odom_hz), 0, k)
        for k in range(int(duration * opt.odom_hz) + 1)
    ]
    events += [(START_NS + round(k * 1e9 / opt.lidar_hz), 1, k) for k in range(n_sweeps)]
    if sensors.camera_image is not None:
        n_img = max(int(np.floor(duration * opt.camera_hz + 1e-9)), 1)
        events += [
            (START_NS + round(k * 1e9 / opt.camera_hz) + 12_000_000, 2, k) for k in range(n_img)
        ]
    events.sort()
    truth_rows: list[dict[str, object]] = []
    k_cam = opt.camera.k
    with BagWriter(path, fmt, compress=opt.compress) as bag:
        if opt.tf_static:
            bag.write(
                TOPICS["tf_static"],
                msgs.TFMESSAGE,
                START_NS,
                bag.tf_message(
                    START_NS,
                    [
                        ("base_link", "velodyne", lidar_xyz(opt.lidar), (0.0, 0.0, 0.0)),
                        ("base_link", "camera_link", opt.camera.position, (0.0, 0.0, 0.0)),
                        ("camera_link", "camera_optical", (0.0, 0.0, 0.0), OPTICAL_RPY),
                    ],
                ),
            )
        for stamp, kind, k in events:
            time = (stamp - START_NS) / 1e9
            ego, peds_xy = world.at(time)
            if kind == 0:
                topic = TOPICS["odometry"]
                x, y, yaw, speed, yaw_rate = (float(v) for v in ego)
                msg = bag.odometry(stamp, x, y, yaw, speed, yaw_rate, topic=topic)
                bag.write(topic, msgs.ODOMETRY, stamp, msg)
            elif kind == 1:
                points, rings, obj = sweep(world, ego, peds_xy, opt.lidar, dirs, ring, rng)
                topic = TOPICS["lidar"]
                bag.write(
                    topic,
                    msgs.POINTCLOUD2,
                    stamp,
                    bag.pointcloud2(stamp, "velodyne", points, topic, rings),
                )
                truth_rows += _truth(world, ego, peds_xy, obj, k, time, opt, scene_name)
            else:
                obj = objects_in_base(world, ego, peds_xy)
                peds = [
                    (obj["peds"][i, :2], obj["peds"][i, 2], obj["peds"][i, 4], colours[j])
                    for i, j in enumerate(obj["ped_idx"])
                ]
                box_colours = [
                    (60, 60, 160) if kd == "car" else (150, 160, 170) for kd in obj["box_kind"]
                ]
                boxes = [
                    (np.r_[b[:5], 0.0, b[6]], c)
                    for b, c in zip(obj["boxes"], box_colours, strict=True)
                ]
                img = render(opt.camera, peds, obj["poles"], boxes)
                image_topic = sensors.camera_image
                assert image_topic is not None
                if opt.image == "jpeg":
                    bag.write(
                        image_topic,
                        msgs.COMPRESSED_IMAGE,
                        stamp,
                        bag.compressed_image(stamp, "camera_optical", img, image_topic),
                    )
                else:
                    frame = bag.image(stamp, "camera_optical", img, image_topic)
                    bag.write(image_topic, msgs.IMAGE, stamp, frame)
                info_topic = TOPICS["camera_info"]
                bag.write(
                    info_topic,
                    msgs.CAMERA_INFO,
                    stamp,
                    bag.camera_info(
                        stamp,
                        "camera_optical",
                        k_cam,
                        opt.camera.width,
                        opt.camera.height,
                        info_topic,
                    ),
                )
                if sensors.detections is not None:
                    boxes2d = _detections(opt, obj, rng)
                    det_topic = sensors.detections
                    bag.write(
                        det_topic,
                        msgs.DETECTION2DARRAY,
                        stamp,
                        bag.detection2d_array(stamp, "camera_optical", boxes2d, det_topic),
                    )
    from prlp.schema import empty, validate

    if not truth_rows:
        out = empty("tracks")
        for col in (
            "range_m",
            "n_points",
            "in_camera",
            "box_x1",
            "box_y1",
            "box_x2",
            "box_y2",
            "visible",
        ):
            out[col] = pd.Series(dtype=bool if col in ("in_camera", "visible") else float)
        return out
    return validate(pd.DataFrame(truth_rows), "tracks", source=f"{scene_name} truth")


def _detections(
    opt: DriveOptions, obj: dict[str, np.ndarray], rng: np.random.Generator
) -> np.ndarray:
    """Jittered image boxes of the pedestrians in view (10 % missed), score 0.6–0.95."""
    rows = []
    for i in range(len(obj["peds"])):
        box = pedestrian_box(opt.camera, obj["peds"][i, :2], obj["peds"][i, 2], obj["peds"][i, 4])
        if box is None or np.hypot(*obj["peds"][i, :2]) > opt.truth_range_m or rng.random() < 0.1:
            continue
        jitter = rng.normal(0.0, 2.0, size=4)
        rows.append((*np.add(box, jitter), rng.uniform(0.6, 0.95)))
    return np.asarray(rows, dtype=float).reshape(-1, 5)


def _truth(
    world: World,
    ego: np.ndarray,
    peds_xy: np.ndarray,
    obj: dict[str, np.ndarray],
    frame: int,
    time: float,
    opt: DriveOptions,
    scene: str,
) -> list[dict[str, object]]:
    rows = []
    for i, j in enumerate(obj["ped_idx"]):
        x, y = obj["peds"][i, :2]
        box = pedestrian_box(opt.camera, np.array([x, y]), world.radii[j], world.heights[j])
        rng_m = float(np.hypot(x, y))
        n_pts = int(obj["ped_points"][j])
        rows.append(
            {
                "dataset": "synthetic",
                "scene": scene,
                "track_id": f"{scene}/{world.ped_ids[j]}",
                "frame": frame,
                "t": round(time, 9),
                "x": float(x),
                "y": float(y),
                "ego_speed": float(ego[3]),
                "ego_yaw_rate": float(ego[4]),
                "source": "truth",
                "range_m": rng_m,
                "n_points": n_pts,
                "in_camera": box is not None,
                "box_x1": box[0] if box else np.nan,
                "box_y1": box[1] if box else np.nan,
                "box_x2": box[2] if box else np.nan,
                "box_y2": box[3] if box else np.nan,
                "visible": bool(box is not None and n_pts > 0 and rng_m <= opt.truth_range_m),
            }
        )
    return rows
