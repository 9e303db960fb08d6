"""Small hand-made bags with known content, for tests and examples.

:func:`make_bag` writes a few seconds of LiDAR sweeps, camera images, odometry, ``/tf_static``
(and optionally GPS/IMU and detections) in any format, with values that make alignment easy to
check: the ego drives along x at 2 m/s (``x = 2 t``, ``yaw = 0.1 t``), each image's pixel
``[0, 0, 0]`` holds its index, and each cloud's first point's intensity holds the sweep index.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from prlp.bags import msgs
from prlp.bags.write import BagWriter, Format

START_NS = 1_600_000_000 * 1_000_000_000
LIDAR_XYZ = (1.5, 0.0, 1.8)
CAMERA_XYZ = (1.7, 0.0, 1.5)
OPTICAL_RPY = (-np.pi / 2, 0.0, -np.pi / 2)
K = np.array([[400.0, 0.0, 160.0], [0.0, 400.0, 120.0], [0.0, 0.0, 1.0]])


def default_cloud(k: int) -> np.ndarray:
    """A 200-point cloud: a pedestrian-sized cluster 8 m ahead plus ground points."""
    rng = np.random.default_rng(k)
    body = np.column_stack(
        [8 + rng.normal(0, 0.1, 100), rng.normal(0, 0.1, 100), rng.uniform(-1.7, 0.0, 100)]
    )
    ground = np.column_stack([rng.uniform(2, 20, 100), rng.uniform(-5, 5, 100), np.full(100, -1.8)])
    pts = np.column_stack([np.vstack([body, ground]), rng.uniform(0, 1, 200)]).astype(np.float32)
    pts[0, 3] = k
    return pts


def make_bag(
    path: str | Path,
    fmt: Format = "mcap",
    *,
    sweeps: int = 5,
    lidar_hz: float = 10.0,
    lidar: bool = True,
    camera_hz: float = 0.0,
    camera_offset_s: float = 0.0,
    compressed: bool = False,
    odom_hz: float = 50.0,
    gps_hz: float = 0.0,
    tf_static: bool = True,
    detections: bool = False,
    camera_k: np.ndarray | None = None,
    cloud: Callable[[int], np.ndarray] = default_cloud,
    lidar_stamps: Sequence[int] | None = None,
    lidar_msgtype: str | None = None,
    compress: bool = False,
    info_size: tuple[int, int] = (320, 240),
) -> Path:
    """Write a small bag with known content.

    Args:
        path: Target (``.bag`` file for ros1, a directory otherwise); must not exist.
        fmt: ``ros1``, ``sqlite3`` or ``mcap``.
        sweeps: Number of LiDAR sweeps (they set the drive length).
        lidar_hz: Sweep rate (Hz).
        lidar: Write the ``/velodyne_points`` topic.
        camera_hz: Image rate (Hz); 0 = no camera.
        camera_offset_s: Image stamps are shifted by this (s).
        compressed: Write JPEG ``CompressedImage`` instead of raw ``Image``.
        odom_hz: Odometry rate (Hz); 0 = none.
        gps_hz: NavSatFix + Imu rate (Hz); 0 = none.
        tf_static: Write ``/tf_static`` (base_link → velodyne, camera_link → camera_optical).
        detections: Write a ``Detection2DArray`` with every image.
        camera_k: Camera intrinsics (default :data:`K`).
        cloud: Sweep index → ``(N, 4)`` points.
        lidar_stamps: Explicit header stamps of the sweeps (ns; default regular).
        lidar_msgtype: Write the LiDAR topic with this (custom, empty-bodied) type instead.
        compress: Write a compressed bag (lz4 / zstd).
        info_size: Width and height the camera_info declares (the images are 320×240).

    Returns:
        The bag path.
    """
    path = Path(path)
    duration = sweeps / lidar_hz
    stamps = (
        list(lidar_stamps)
        if lidar_stamps is not None
        else [START_NS + round(k * 1e9 / lidar_hz) for k in range(sweeps)]
    )
    events: list[tuple[int, int, int]] = []
    if lidar:
        # log (receive) times are regular; header stamps may say otherwise
        events += [(START_NS + round(k * 1e9 / lidar_hz), 1, k) for k in range(len(stamps))]
    if odom_hz:
        events += [
            (START_NS + round(k * 1e9 / odom_hz), 0, k) for k in range(int(duration * odom_hz) + 2)
        ]
    if gps_hz:
        events += [
            (START_NS + round(k * 1e9 / gps_hz), 3, k) for k in range(int(duration * gps_hz) + 2)
        ]
    if camera_hz:
        n = int(duration * camera_hz) + 1
        events += [
            (START_NS + round(k * 1e9 / camera_hz + camera_offset_s * 1e9), 2, k) for k in range(n)
        ]
    events.sort()
    with BagWriter(path, fmt, compress=compress) as bag:
        if lidar_msgtype is not None:
            from rosbags.typesys import get_types_from_msg

            bag.store.register(get_types_from_msg("uint8[] payload\n", lidar_msgtype))
        if tf_static:
            bag.write(
                "/tf_static",
                msgs.TFMESSAGE,
                START_NS,
                bag.tf_message(
                    START_NS,
                    [
                        ("base_link", "velodyne", LIDAR_XYZ, (0.0, 0.0, 0.0)),
                        ("base_link", "camera_link", CAMERA_XYZ, (0.0, 0.0, 0.0)),
                        ("camera_link", "camera_optical", (0.0, 0.0, 0.0), OPTICAL_RPY),
                    ],
                ),
            )
        for log_ns, kind, k in events:
            t = (log_ns - START_NS) / 1e9
            if kind == 0:
                msg = bag.odometry(log_ns, 2.0 * t, 0.0, 0.1 * t, 2.0, 0.1, topic="/odom")
                bag.write("/odom", msgs.ODOMETRY, log_ns, msg)
            elif kind == 1:
                stamp = stamps[k]
                if lidar_msgtype is not None:
                    cls = bag.store.types[lidar_msgtype]
                    bag.write(
                        "/velodyne_points",
                        lidar_msgtype,
                        log_ns,
                        cls(payload=np.zeros(4, np.uint8)),
                    )
                    continue
                msg = bag.pointcloud2(stamp, "velodyne", cloud(k), "/velodyne_points")
                bag.write("/velodyne_points", msgs.POINTCLOUD2, log_ns, msg)
            elif kind == 2:
                img = np.full((240, 320, 3), 90, np.uint8)
                img[0, 0, 0] = k % 256
                topic = "/camera/image_raw" + ("/compressed" if compressed else "")
                if compressed:
                    img[:8, :8] = k % 256  # survives JPEG
                    bag.write(
                        topic,
                        msgs.COMPRESSED_IMAGE,
                        log_ns,
                        bag.compressed_image(log_ns, "camera_optical", img, topic),
                    )
                else:
                    bag.write(
                        topic, msgs.IMAGE, log_ns, bag.image(log_ns, "camera_optical", img, topic)
                    )
                info = bag.camera_info(
                    log_ns,
                    "camera_optical",
                    K if camera_k is None else camera_k,
                    *info_size,
                    "/camera/camera_info",
                )
                bag.write("/camera/camera_info", msgs.CAMERA_INFO, log_ns, info)
                if detections:
                    boxes = np.array([[100.0, 50.0, 120.0, 110.0, 0.5 + 0.01 * k]])
                    bag.write(
                        "/detections",
                        msgs.DETECTION2DARRAY,
                        log_ns,
                        bag.detection2d_array(log_ns, "camera_optical", boxes, "/detections"),
                    )
            else:
                _write_gps(bag, log_ns, t)
    return path


def _write_gps(bag: BagWriter, stamp: int, t: float) -> None:
    """A NavSatFix moving 2 m/s north-east-ish plus an Imu with yaw 0.1 t."""
    types: Any = bag.store.types  # rosbags' generated message classes
    lat0, lon0 = 42.0, -71.0
    north, east = 2.0 * t * np.sin(0.3), 2.0 * t * np.cos(0.3)
    status = types["sensor_msgs/msg/NavSatStatus"](status=0, service=1)
    fix = types[msgs.NAVSATFIX](
        header=bag.header(stamp, "gps", "/fix"),
        status=status,
        latitude=lat0 + np.degrees(north / 6_378_137.0),
        longitude=lon0 + np.degrees(east / (6_378_137.0 * np.cos(np.radians(lat0)))),
        altitude=10.0,
        position_covariance=np.zeros(9),
        position_covariance_type=0,
    )
    bag.write("/fix", msgs.NAVSATFIX, stamp, fix)
    vec = types["geometry_msgs/msg/Vector3"]
    imu = types[msgs.IMU](
        header=bag.header(stamp, "base_link", "/imu"),
        orientation=bag._quaternion(0.0, 0.0, 0.3),
        orientation_covariance=np.zeros(9),
        angular_velocity=vec(x=0.0, y=0.0, z=0.0),
        angular_velocity_covariance=np.zeros(9),
        linear_acceleration=vec(x=0.0, y=0.0, z=9.8),
        linear_acceleration_covariance=np.zeros(9),
    )
    bag.write("/imu", msgs.IMU, stamp, imu)


def fixed_track_perceive(frames, params, *, scene: str, dataset: str):
    """A perception stand-in for ingest tests: one track 8 m ahead at every frame.

    It reads (and so validates) every frame but detects nothing, so a test of bag handling
    does not depend on the detector.
    """
    import pandas as pd

    rows = [
        {
            "dataset": dataset,
            "scene": scene,
            "track_id": f"{scene}:0",
            "frame": frame.index,
            "t": frame.t,
            "x": 8.0,
            "y": 0.0,
            "ego_speed": None,
            "ego_yaw_rate": None,
            "source": "lidar",
        }
        for frame in frames
    ]
    return pd.DataFrame(rows)


def record_mcap_crcs(bag: str | Path) -> Path:
    """Fill in the CRCs of an mcap bag's chunks, data section and summary, in place.

    rosbags' writer records every CRC as 0 ("not recorded"); the ROS 2 mcap plugin records
    them. This turns a rosbags-written mcap into one with checksums, as a real recorder writes.

    Args:
        bag: A ROS 2 mcap bag folder or ``.mcap`` file (uncompressed or lz4/zstd chunks).

    Returns:
        The bag.
    """
    import struct
    import zlib

    from prlp.bags.integrity import _decompress, mcap_files

    for file in mcap_files(bag):
        data = bytearray(file.read_bytes())
        pos = 8
        while pos + 9 <= len(data):
            op = data[pos]
            (length,) = struct.unpack_from("<Q", data, pos + 1)
            body = pos + 9
            if op == 0x06:  # chunk: start, end, uncompressed size, crc, compression, records
                (size,) = struct.unpack_from("<Q", data, body + 16)
                (name_len,) = struct.unpack_from("<I", data, body + 28)
                compression = bytes(data[body + 32 : body + 32 + name_len]).decode()
                at = body + 32 + name_len
                (records_len,) = struct.unpack_from("<Q", data, at)
                records = _decompress(bytes(data[at + 8 : at + 8 + records_len]), compression, size)
                struct.pack_into("<I", data, body + 24, zlib.crc32(records))
            elif op == 0x0F:  # data end: CRC of everything before it
                struct.pack_into("<I", data, body, zlib.crc32(bytes(data[:pos])))
            elif op == 0x02:  # footer: summary CRC from the summary start to this field
                (summary_start,) = struct.unpack_from("<Q", data, body)
                begin = summary_start or pos
                struct.pack_into("<I", data, body + 16, zlib.crc32(bytes(data[begin : body + 16])))
                break
            pos = body + length
        file.write_bytes(bytes(data))
    return Path(bag)


def flip_bytes(bag: str | Path, n: int = 2000, seed: int = 0) -> Path:
    """Flip (XOR with a random non-zero byte) ``n`` bytes in the middle of a bag's storage file.

    Returns:
        The damaged storage file.
    """
    bag = Path(bag)
    files = (
        [bag]
        if bag.is_file()
        else sorted(p for p in bag.iterdir() if p.suffix in (".mcap", ".db3"))
    )
    file = files[0]
    data = np.frombuffer(file.read_bytes(), np.uint8).copy()
    rng = np.random.default_rng(seed)
    start = max(0, len(data) // 2 - n // 2)
    data[start : start + n] ^= rng.integers(1, 256, min(n, len(data) - start), dtype=np.uint8)
    file.write_bytes(data.tobytes())
    return file
