"""The decoded, time-aligned sensor frame handed from bag reading to perception.

Bag reading (:mod:`prlp.bags`) turns a recording into a stream of :class:`SensorFrame`; perception
(:mod:`prlp.perception`) turns frames into pedestrian tracks. This module is the contract between
the two and imports nothing heavy.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class CameraModel:
    """A pinhole camera from ``sensor_msgs/CameraInfo`` plus its pose on the vehicle.

    Attributes:
        k: 3×3 intrinsic matrix (rectified projection, ``P[:3, :3]`` when available).
        width: Image width in pixels.
        height: Image height in pixels.
        camera_to_base: 4×4 transform from the camera optical frame (z forward, x right, y down)
            to the vehicle base frame (x forward, y left, z up; origin rear-axle midpoint).
        frame_id: The camera's TF frame name.
    """

    k: np.ndarray
    width: int
    height: int
    camera_to_base: np.ndarray
    frame_id: str = "camera"


@dataclass(frozen=True)
class EgoState:
    """Ego motion at a frame, in the odometry (world) frame.

    Attributes:
        x: Position of the base frame in the odometry frame (m).
        y: Position of the base frame in the odometry frame (m).
        yaw: Heading (rad, counter-clockwise from the odometry x axis).
        speed: Forward speed (m/s).
        yaw_rate: Yaw rate (rad/s), or None when unknown.
    """

    x: float
    y: float
    yaw: float
    speed: float
    yaw_rate: float | None = None


@dataclass(frozen=True)
class SensorFrame:
    """Everything perception needs at one instant (one LiDAR sweep or camera image).

    Attributes:
        index: Frame number within the bag (0-based, increasing).
        t: Time since the bag's first frame (s).
        stamp_ns: Header stamp of the triggering message (ns).
        points: LiDAR points ``(N, 4)`` float32 ``x, y, z, intensity`` in the LiDAR frame, or None.
        lidar_to_base: 4×4 transform LiDAR frame → base frame, or None when there is no LiDAR.
        image: Camera image ``(H, W, 3)`` uint8 BGR, or None.
        camera: Camera model for ``image``, or None.
        detections: Recorded 2D detections ``(M, 5)``: ``x1, y1, x2, y2, score`` (pixels), or None.
        ego: Ego state at ``t``, or None when the bag has no odometry.
    """

    index: int
    t: float
    stamp_ns: int
    points: np.ndarray | None = None
    lidar_to_base: np.ndarray | None = None
    image: np.ndarray | None = None
    camera: CameraModel | None = None
    detections: np.ndarray | None = None
    ego: EgoState | None = None
    extras: dict[str, object] = field(default_factory=dict)
