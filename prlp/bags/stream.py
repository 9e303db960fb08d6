"""A bag as a stream of time-aligned :class:`~prlp.bags.frames.SensorFrame`.

Frames are triggered by LiDAR sweeps (by camera images when the bag has no LiDAR). Each frame
carries the decoded cloud, the camera image and recorded detections nearest in header time
(within ``sync_tolerance_s``), the extrinsics from ``/tf_static`` (or the sensors file) and the
ego state from the odometry/GPS messages up to the sweep (:class:`~prlp.bags.ego.PastEgo`). The
bag is read in two passes: small topics first (odometry, GPS, IMU, ``/tf_static``,
camera_info), then one streaming pass over clouds, images and detections that holds only a few
messages at a time.

Bad input policy (each raises :class:`~prlp.errors.BagError` naming the bag and the problem):
missing topic, wrong message type, no LiDAR or camera topic, header time going backwards on a
sensor or ego topic, two sweeps (frames) with the same header stamp, every point cloud empty, an
image whose size differs from its camera_info, a camera_info with a zero/negative/non-finite
focal length, an undecodable cloud or image, a missing extrinsic, and a cloud whose points are
*all* NaN/inf, a point beyond ``max_coordinate_m`` (corrupt bytes decode to huge floats), an
ego speed beyond 100 m/s, and a JPEG whose marker structure is broken. Individual NaN/inf
points are dropped and counted (:attr:`FrameStats.dropped_points`).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from prlp.bags import decode, msgs
from prlp.bags.ego import PastEgo, ego_from_reader, require_topic
from prlp.bags.frames import CameraModel, SensorFrame
from prlp.bags.reader import open_bag, read_messages, topic_types
from prlp.bags.sensors import Extrinsic, Sensors, autodetect
from prlp.errors import BagError, located

_BUFFER = 8  # images/detections kept around the newest sweep


@dataclass
class FrameStats:
    """Counters filled while frames are read (for the manifest).

    Attributes:
        n_frames: Frames yielded.
        dropped_points: NaN/inf LiDAR points dropped.
        frames_without_image: LiDAR frames with no camera image within the tolerance.
        frames_without_ego: Frames outside the ego topic's time span (no ego state).
        topics: The sensors map actually used.
        camera_skipped: Why an autodetected camera was left out ("" = it was not).
    """

    n_frames: int = 0
    dropped_points: int = 0
    frames_without_image: int = 0
    frames_without_ego: int = 0
    topics: dict[str, str] = field(default_factory=dict)
    camera_skipped: str = ""


def _frame(name: str) -> str:
    return name.lstrip("/")


def static_tree(messages: list[Any]) -> dict[str, tuple[str, np.ndarray]]:
    """Child frame → (parent frame, 4×4 child→parent transform) from ``TFMessage`` messages."""
    tree: dict[str, tuple[str, np.ndarray]] = {}
    for message in messages:
        for tf in message.transforms:
            tree[_frame(tf.child_frame_id)] = (
                _frame(tf.header.frame_id),
                decode.transform_matrix(tf.transform),
            )
    return tree


def frame_to_base(
    frame: str,
    base: str,
    tree: dict[str, tuple[str, np.ndarray]],
    fallback: dict[str, Extrinsic],
) -> np.ndarray | None:
    """Compose the static transforms from ``frame`` up to ``base``.

    ``/tf_static`` is used first; a frame not in it but listed in the sensors file's
    ``extrinsics`` is taken as posed directly in the base frame.

    Returns:
        The 4×4 transform ``frame → base``, or None when the chain does not reach ``base``.
    """
    out = np.eye(4)
    current, seen = _frame(frame), set()
    fallback = {_frame(k): v for k, v in fallback.items()}
    while current != _frame(base):
        if current in seen:
            return None
        seen.add(current)
        if current in tree:
            parent, mat = tree[current]
            out = mat @ out
            current = parent
        elif current in fallback:
            out = fallback[current].matrix() @ out
            current = _frame(base)
        else:
            return None
    return out


def _resolve(
    frame: str, bag: Path, sensors: Sensors, tree: dict[str, tuple[str, np.ndarray]], what: str
) -> np.ndarray:
    mat = frame_to_base(frame, sensors.base_frame, tree, sensors.extrinsics)
    if mat is None:
        raise BagError(
            located(
                bag,
                f"no transform from the {what} frame '{frame}' to '{sensors.base_frame}' in "
                f"{sensors.tf_static} or the sensors file's extrinsics",
            )
        )
    return mat


def _optional_camera(reader: Any, bag: Path, sensors: Sensors) -> tuple[Sensors, str]:
    """Leave out an autodetected camera the LiDAR path could never use (see :func:`iter_frames`)."""
    if sensors.camera_image is None:
        return sensors, ""
    topic = sensors.camera_image
    why = ""
    if sensors.camera_info is None:
        why = f"{topic} has no camera_info topic"
    else:
        first = next((m for *_, m in read_messages(reader, bag, [topic])), None)
        encoding = getattr(first, "encoding", None)  # a CompressedImage has a format instead
        if encoding is not None and encoding not in decode.IMAGE_ENCODINGS:
            why = f"{topic} has encoding {encoding!r}, which no detector here reads"
    if not why:
        return sensors, ""
    return sensors.model_copy(update={"camera_image": None, "camera_info": None}), why


def _check_roles(types: dict[str, str], bag: Path, sensors: Sensors) -> dict[str, str]:
    if sensors.lidar is None and sensors.camera_image is None:
        have = ", ".join(f"{t} ({ty})" for t, ty in sorted(types.items())) or "none"
        raise BagError(
            located(bag, f"no LiDAR or camera topic to perceive pedestrians from (topics: {have})")
        )
    if sensors.camera_image is not None and sensors.camera_info is None:
        raise BagError(
            located(bag, f"camera image {sensors.camera_image} has no camera_info topic")
        )
    found = {}
    for role, topic in sensors.topics().items():
        found[role] = require_topic(types, bag, role, topic)
    return found


class _Nearest:
    """A short buffer of (stamp, payload) for nearest-in-time matching."""

    def __init__(self, topic: str | None) -> None:
        self.topic = topic
        self.items: deque[tuple[int, Any]] = deque(maxlen=_BUFFER)
        self.last = -(2**63)
        self.count = 0

    def push(self, stamp: int, payload: Any, bag: Path) -> None:
        if stamp < self.last:
            raise BagError(
                located(
                    bag,
                    f"time goes backwards on {self.topic}: message {self.count} has stamp "
                    f"{stamp} ns, earlier than the previous {self.last} ns",
                )
            )
        self.last = stamp
        self.count += 1
        self.items.append((stamp, payload))

    def passed(self, stamp: int, ended: bool) -> bool:
        """Whether no later message can be closer to ``stamp`` than the ones seen (time order)."""
        return self.topic is None or ended or self.last > stamp

    def nearest(self, stamp: int, tol_ns: int) -> tuple[int, Any] | None:
        best = min(self.items, key=lambda it: abs(it[0] - stamp), default=None)
        if best is None or abs(best[0] - stamp) > tol_ns:
            return None
        return best


def iter_frames(
    bag_path: str | Path,
    sensors: Sensors | None = None,
    *,
    sync_tolerance_s: float = 0.05,
    ego_max_gap_s: float = 0.5,
    max_coordinate_m: float = 1000.0,
    stats: FrameStats | None = None,
    needs_images: bool = True,
) -> Iterator[SensorFrame]:
    """Stream the time-aligned sensor frames of a bag.

    Args:
        bag_path: ROS 1 ``.bag`` file or ROS 2 bag directory (sqlite3 or mcap).
        sensors: Topic map; None finds topics by message type.
        sync_tolerance_s: Largest header-time gap between a sweep and the image/detections paired
            with it (s).
        ego_max_gap_s: Frames further than this outside the ego topic's span get ``ego=None`` (s).
        max_coordinate_m: A finite LiDAR point beyond this on any axis (sensor frame) is
            implausible: the bag is corrupt (m).
        stats: Optional counters filled while iterating.
        needs_images: The detector reads camera images. False (a LiDAR detector that never does):
            in a bag with a LiDAR and no detections topic, an *autodetected* camera that could
            never be used — no camera_info topic, or an encoding no decoder reads (a depth,
            Bayer or YUV stream) — is left out instead of costing the bag
            (:attr:`FrameStats.camera_skipped` says why). A camera named in a sensors file,
            and a usable one, are read and checked as always.

    Yields:
        Frames in time order, ``index`` 0, 1, ...; ``t`` from the first frame.

    Raises:
        BagError: See the module docstring for the bad-input policy.
    """
    bag = Path(bag_path)
    stats = stats if stats is not None else FrameStats()
    tol = int(sync_tolerance_s * 1e9)
    with open_bag(bag) as reader:
        types = topic_types(reader)
        if sensors is None:
            sensors = autodetect(types)
            if not needs_images and sensors.lidar is not None and sensors.detections is None:
                sensors, stats.camera_skipped = _optional_camera(reader, bag, sensors)
        found = _check_roles(types, bag, sensors)
        stats.topics = sensors.topics()

        # Pass 1: small topics.
        tf_msgs = []
        if sensors.tf_static in types:
            require_topic(types, bag, "tf_static", sensors.tf_static)
            tf_msgs = [m for *_, m in read_messages(reader, bag, [sensors.tf_static])]
        tree = static_tree(tf_msgs)
        ego_table = ego_from_reader(reader, bag, sensors)
        ego = PastEgo(ego_table, ego_max_gap_s) if ego_table is not None else None
        camera = None
        if sensors.camera_image is not None:
            info_topics = [sensors.camera_info] if sensors.camera_info else []
            info = next((m for *_, m in read_messages(reader, bag, info_topics)), None)
            if info is None:
                raise BagError(located(bag, f"camera_info topic {sensors.camera_info} is empty"))
            try:
                k, width, height = decode.camera_intrinsics(info)
            except ValueError as exc:
                raise BagError(located(bag, f"{sensors.camera_info}: {exc}")) from exc
            frame_id = info.header.frame_id
            camera = CameraModel(
                k=k,
                width=width,
                height=height,
                camera_to_base=_resolve(frame_id, bag, sensors, tree, "camera"),
                frame_id=_frame(frame_id),
            )

        # Pass 2: stream sweeps, images and detections.
        trigger = sensors.lidar or sensors.camera_image
        compressed = found.get("camera_image") == msgs.COMPRESSED_IMAGE
        images = _Nearest(sensors.camera_image if sensors.lidar else None)
        dets = _Nearest(sensors.detections)
        pending: deque[tuple[int, np.ndarray | None, Any]] = deque()
        lidar_to_base: np.ndarray | None = None
        last_trigger = -(2**63)
        n_trigger = 0
        empty_sweeps = 0
        state: dict[str, int] = {"index": 0}

        def emit(stamp: int, points: np.ndarray | None, image_msg: Any) -> SensorFrame:
            extras: dict[str, object] = {}
            if sensors.lidar is not None:
                match = images.nearest(stamp, tol) if sensors.camera_image else None
                image_msg = match[1] if match else None
                if sensors.camera_image and match is None:
                    stats.frames_without_image += 1
                if match:
                    extras["image_dt_s"] = (match[0] - stamp) / 1e9
            image = None
            if image_msg is not None:
                try:
                    image = decode.image_bgr(image_msg, compressed)
                except ValueError as exc:
                    raise BagError(located(bag, f"{sensors.camera_image}: {exc}")) from exc
                if camera is not None and image.shape[:2] != (camera.height, camera.width):
                    raise BagError(
                        located(
                            bag,
                            f"{sensors.camera_image}: image size {image.shape[1]}x"
                            f"{image.shape[0]} differs from {sensors.camera_info}'s "
                            f"{camera.width}x{camera.height}",
                        )
                    )
            det = dets.nearest(stamp, tol) if sensors.detections else None
            state.setdefault("t0", stamp)
            frame = SensorFrame(
                index=state["index"],
                t=(stamp - state["t0"]) / 1e9,
                stamp_ns=stamp,
                points=points,
                lidar_to_base=lidar_to_base if points is not None else None,
                image=image,
                camera=camera if image is not None or det else None,
                detections=det[1] if det else None,
                ego=ego.at(stamp) if ego is not None else None,
                extras=extras,
            )
            stats.frames_without_ego += ego is not None and frame.ego is None
            state["index"] += 1
            stats.n_frames += 1
            return frame

        def ready(ended: bool) -> Iterator[SensorFrame]:
            while pending:
                stamp = pending[0][0]
                caught_up = images.passed(stamp, ended) and dets.passed(stamp, ended)
                if not ended and not caught_up and len(pending) <= _BUFFER:
                    return
                yield emit(*pending.popleft())

        topics = [t for t in (sensors.lidar, sensors.camera_image, sensors.detections) if t]
        for topic, _, _, message in read_messages(reader, bag, topics):
            stamp = decode.stamp_ns(message)
            if topic == sensors.detections:
                try:
                    dets.push(stamp, decode.detections_xyxys(message), bag)
                except (AttributeError, ValueError) as exc:
                    raise BagError(located(bag, f"{topic}: unusable detections ({exc})")) from exc
            elif topic == sensors.camera_image and sensors.lidar is not None:
                images.push(stamp, message, bag)
            if topic == trigger:
                if stamp < last_trigger:
                    raise BagError(
                        located(
                            bag,
                            f"time goes backwards on {topic}: message {n_trigger} has stamp "
                            f"{stamp} ns, earlier than the previous {last_trigger} ns",
                        )
                    )
                if stamp == last_trigger:
                    raise BagError(
                        located(
                            bag,
                            f"duplicate timestamp on {topic}: message {n_trigger} has the same "
                            f"stamp {stamp} ns as the previous one",
                        )
                    )
                last_trigger = stamp
                points = None
                if topic == sensors.lidar:
                    points = _points(message, bag, topic, n_trigger, stats, max_coordinate_m)
                    empty_sweeps += len(points) == 0
                    if lidar_to_base is None:
                        lidar_to_base = _resolve(
                            message.header.frame_id, bag, sensors, tree, "LiDAR"
                        )
                n_trigger += 1
                pending.append((stamp, points, None if sensors.lidar else message))
            yield from ready(ended=False)
        yield from ready(ended=True)
        if stats.n_frames == 0:
            raise BagError(located(bag, f"{trigger} has no messages: no frames to perceive"))
        if sensors.lidar is not None and empty_sweeps == n_trigger:
            raise BagError(located(bag, f"{sensors.lidar}: all {n_trigger} point clouds are empty"))
        if ego_table is not None and stats.frames_without_ego == stats.n_frames:
            ego_topic = sensors.odometry or sensors.gps
            raise BagError(
                located(
                    bag,
                    f"no frame of {trigger} falls within the stamps of {ego_topic} "
                    f"({int(ego_table['stamp_ns'].iloc[0])}..{int(ego_table['stamp_ns'].iloc[-1])}"
                    f" ns, first frame {state['t0']} ns): the two clocks differ",
                )
            )


def _points(
    message: Any, bag: Path, topic: str, index: int, stats: FrameStats, max_coordinate_m: float
) -> np.ndarray:
    try:
        points = decode.pointcloud2_xyzi(message)
    except ValueError as exc:
        raise BagError(located(bag, f"{topic} message {index}: {exc}")) from exc
    finite = np.isfinite(points[:, :3]).all(axis=1)
    bad = int(len(points) - finite.sum())
    if bad:
        if bad == len(points):
            raise BagError(located(bag, f"{topic} message {index}: all {bad} points are NaN/inf"))
        stats.dropped_points += bad
        points = points[finite]
    far = np.abs(points[:, :3]) > max_coordinate_m
    if far.any():
        n_far = int(far.any(axis=1).sum())
        top = float(np.abs(points[:, :3]).max())
        raise BagError(
            located(
                bag,
                f"{topic} message {index}: {n_far} implausible point(s) beyond "
                f"{max_coordinate_m:g} m (max |coordinate| {top:.3g} m)",
            )
        )
    return points
