"""Ego motion from a bag: ``nav_msgs/Odometry``, or ``NavSatFix`` + ``Imu`` when there is none.

The result is a table ``stamp_ns, t, x, y, yaw, speed, yaw_rate`` in a planar world frame
(odometry frame, or a local east-north frame at the first GPS fix) and :class:`PastEgo`, giving
the :class:`~prlp.bags.frames.EgoState` at any sensor stamp from the messages up to it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from prlp.bags import decode, msgs
from prlp.bags.frames import EgoState
from prlp.bags.reader import open_bag, read_messages, topic_types
from prlp.bags.sensors import Sensors, autodetect
from prlp.errors import BagError, located
from prlp.timeseries import hold_newest, past_rate

MAX_EGO_SPEED_MPS = 100.0
"""An ego speed beyond this (360 km/h) is corrupt data, not a drive."""

EGO_COLUMNS = ("stamp_ns", "t", "x", "y", "yaw", "speed", "yaw_rate")
_EARTH_RADIUS_M = 6_378_137.0


def check_increasing(stamps: np.ndarray, bag: str | Path, topic: str) -> None:
    """Raise a :class:`BagError` if header stamps of a topic ever go backwards."""
    if len(stamps) > 1:
        back = np.flatnonzero(np.diff(stamps) < 0)
        if back.size:
            i = int(back[0]) + 1
            raise BagError(
                located(
                    bag,
                    f"time goes backwards on {topic}: message {i} has stamp {stamps[i]} ns, "
                    f"earlier than the previous {stamps[i - 1]} ns",
                )
            )


MIN_POSE_PATH_M = 0.5
"""A pose track longer than this whose twists are all zero is a pose-only odometry."""


def _odometry_table(messages: list[Any]) -> pd.DataFrame:
    """Odometry poses and twists; speed and yaw rate from the poses when no twist is set.

    The twist is in the message's child frame: the speed is its planar norm (signed by
    ``linear.x`` when that is the dominant axis, i.e. a child frame facing forward), so an
    IMU-frame odometry yawed against the vehicle still gives the speed. Pose-only odometry
    (SLAM/LIO, all twists zero while the pose moves) gets the speed and yaw rate of its poses.
    """
    rows = []
    for m in messages:
        p = m.pose.pose
        tw = m.twist.twist
        planar = float(np.hypot(tw.linear.x, tw.linear.y))
        sign = -1.0 if tw.linear.x < 0 and abs(tw.linear.x) >= abs(tw.linear.y) else 1.0
        rows.append(
            (
                decode.stamp_ns(m),
                p.position.x,
                p.position.y,
                decode.quaternion_yaw(p.orientation),
                sign * planar,
                tw.angular.z,
            )
        )
    table = pd.DataFrame(rows, columns=["stamp_ns", "x", "y", "yaw", "speed", "yaw_rate"])
    if len(table) < 3 or table[["speed", "yaw_rate"]].abs().to_numpy().max() > 0:
        return table
    t = (table["stamp_ns"].to_numpy(np.int64) - int(table["stamp_ns"].iloc[0])) / 1e9
    xy = table[["x", "y"]].to_numpy(float)
    if np.hypot(*np.diff(xy, axis=0).T).sum() <= MIN_POSE_PATH_M or np.any(np.diff(t) <= 0):
        return table  # standing still (or stamps the caller refuses)
    table["speed"] = np.hypot(past_rate(xy[:, 0], t), past_rate(xy[:, 1], t))
    table["yaw_rate"] = past_rate(np.unwrap(table["yaw"].to_numpy(float)), t)
    return table


def _known_orientation(imu: Any) -> bool:
    """Whether an Imu message carries an orientation (REP 145: covariance[0] = -1 = unknown)."""
    q = imu.orientation
    norm = float(np.sqrt(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w))
    return float(imu.orientation_covariance[0]) != -1.0 and norm > 0.5


def _gps_table(fixes: list[Any], imus: list[Any]) -> pd.DataFrame:
    good = [
        f
        for f in fixes
        if f.status.status >= 0 and np.isfinite(f.latitude) and np.isfinite(f.longitude)
    ]
    # A receiver publishing faster than it updates repeats its fix: keep the first of each run
    # (differentiating repeated positions gives 0, then bursts of several times the speed).
    good = [
        f
        for i, f in enumerate(good)
        if i == 0 or (f.latitude, f.longitude) != (good[i - 1].latitude, good[i - 1].longitude)
    ]
    if len(good) < 2:
        raise ValueError("fewer than 2 valid, distinct GPS fixes")
    stamps = np.array([decode.stamp_ns(f) for f in good], dtype=np.int64)
    lat = np.radians([f.latitude for f in good])
    lon = np.radians([f.longitude for f in good])
    x = _EARTH_RADIUS_M * np.cos(lat[0]) * (lon - lon[0])
    y = _EARTH_RADIUS_M * (lat - lat[0])
    ts = (stamps - stamps[0]) / 1e9
    vx, vy = past_rate(x, ts), past_rate(y, ts)  # never from a later fix
    speed = np.hypot(vx, vy)
    yaw = np.unwrap(np.arctan2(vy, vx))  # the course over ground
    yaw_rate = past_rate(yaw, ts)
    if imus:  # the newest IMU sample at or before each fix (the GPS value before the first)
        istamps = np.array([decode.stamp_ns(m) for m in imus], dtype=np.int64)
        it = (istamps - stamps[0]) / 1e9
        rates = hold_newest(ts, it, np.array([m.angular_velocity.z for m in imus], dtype=float))
        yaw_rate = np.where(np.isfinite(rates), rates, yaw_rate)
        oriented = [m for m in imus if _known_orientation(m)]
        if len(oriented) == len(imus):  # an IMU without orientation keeps the GPS course
            iyaw = np.unwrap([decode.quaternion_yaw(m.orientation) for m in imus])
            held = hold_newest(ts, it, np.asarray(iyaw, dtype=float))
            yaw = np.where(np.isfinite(held), held, yaw)
    yaw = np.arctan2(np.sin(yaw), np.cos(yaw))
    return pd.DataFrame(
        {"stamp_ns": stamps, "x": x, "y": y, "yaw": yaw, "speed": speed, "yaw_rate": yaw_rate}
    )


def ego_from_reader(reader: Any, bag: str | Path, sensors: Sensors) -> pd.DataFrame | None:
    """Ego motion table of an open bag, or None when it has neither odometry nor GPS.

    Raises:
        BagError: A configured topic is missing or has the wrong type, time goes backwards,
            or the messages are unusable.
    """
    types = topic_types(reader)
    for role in ("odometry", "gps", "imu"):
        topic = getattr(sensors, role)
        if topic is not None:
            require_topic(types, bag, role, topic)
    if sensors.odometry is not None:
        ms = [m for _, _, _, m in read_messages(reader, bag, [sensors.odometry])]
        table = _odometry_table(ms)
        topic = sensors.odometry
    elif sensors.gps is not None:
        fixes: list[Any] = []
        imus: list[Any] = []
        for topic_, _, _, m in read_messages(reader, bag, [sensors.gps, sensors.imu or ""]):
            (fixes if topic_ == sensors.gps else imus).append(m)
        try:
            table = _gps_table(fixes, imus)
        except ValueError as exc:
            raise BagError(
                located(bag, f"cannot derive ego motion from {sensors.gps}: {exc}")
            ) from exc
        topic = sensors.gps
    else:
        return None
    if table.empty:
        raise BagError(located(bag, f"ego topic {topic} has no messages"))
    check_increasing(table["stamp_ns"].to_numpy(), bag, topic)
    values = table[["x", "y", "yaw", "speed", "yaw_rate"]].to_numpy(dtype=float)
    if not np.isfinite(values).all():
        raise BagError(located(bag, f"ego topic {topic} has NaN/inf poses or twists"))
    fast = np.abs(values[:, 3]) > MAX_EGO_SPEED_MPS
    if fast.any():
        first = float(values[int(np.flatnonzero(fast)[0]), 3])
        raise BagError(
            located(
                bag,
                f"ego topic {topic}: implausible speed {first:.3g} m/s "
                f"({int(fast.sum())} message(s) beyond {MAX_EGO_SPEED_MPS:g} m/s)",
            )
        )
    table.insert(1, "t", (table["stamp_ns"] - table["stamp_ns"].iloc[0]) / 1e9)
    return table[list(EGO_COLUMNS)]


def require_topic(types: dict[str, str], bag: str | Path, role: str, topic: str) -> str:
    """Check that ``topic`` exists in the bag with a type accepted for ``role``.

    Returns:
        The topic's message type.

    Raises:
        BagError: Missing topic (listing what the bag has) or unexpected message type.
    """
    if topic not in types:
        have = ", ".join(sorted(types)) or "none"
        raise BagError(located(bag, f"{role} topic {topic} is not in the bag (topics: {have})"))
    msgtype = types[topic]
    if msgtype not in msgs.ROLE_TYPES[role]:
        expected = " or ".join(msgs.ROLE_TYPES[role])
        raise BagError(
            located(bag, f"{role} topic {topic} has message type {msgtype}, expected {expected}")
        )
    return msgtype


def read_ego_motion(bag: str | Path, sensors: Sensors | None = None) -> pd.DataFrame:
    """Read the ego motion of a bag.

    Args:
        bag: ROS 1 ``.bag`` file or ROS 2 bag directory.
        sensors: Topic map; by default topics are found by message type (odometry preferred,
            else GPS with IMU).

    Returns:
        Columns ``stamp_ns`` (header stamp), ``t`` (s from the first sample), ``x, y`` (m, world
        frame), ``yaw`` (rad), ``speed`` (m/s, forward), ``yaw_rate`` (rad/s).

    Raises:
        BagError: The bag cannot be read, or has no odometry or GPS topic.
    """
    with open_bag(bag) as reader:
        if sensors is None:
            sensors = autodetect(topic_types(reader))
        table = ego_from_reader(reader, bag, sensors)
    if table is None:
        raise BagError(located(bag, "no odometry (nav_msgs/Odometry) or GPS (NavSatFix) topic"))
    return table


class PastEgo:
    """Ego state at any stamp from the ego messages up to it (yaw unwrapped).

    A vehicle knows its state at a LiDAR sweep only from the messages that arrived before it:
    the newest sample at or before the stamp, dead-reckoned to the stamp with its own speed and
    yaw rate (constant speed and turn rate over at most one message period), never interpolated
    towards the next message. Before the first sample, that sample is held (the one look-ahead,
    at the very start of a recording).

    Args:
        table: Output of :func:`read_ego_motion`.
        max_gap_s: Stamps further than this outside the table's span get None.
    """

    def __init__(self, table: pd.DataFrame, max_gap_s: float = 0.5) -> None:
        self.stamps = table["stamp_ns"].to_numpy(dtype=np.int64)
        self.x = table["x"].to_numpy(float)
        self.y = table["y"].to_numpy(float)
        self.yaw = np.unwrap(table["yaw"].to_numpy(float))
        self.speed = table["speed"].to_numpy(float)
        self.yaw_rate = table["yaw_rate"].to_numpy(float)
        self.max_gap_ns = int(max_gap_s * 1e9)

    def at(self, stamp_ns: int) -> EgoState | None:
        """The ego state at ``stamp_ns`` from the messages up to it, or None outside the span."""
        if (
            stamp_ns < self.stamps[0] - self.max_gap_ns
            or stamp_ns > self.stamps[-1] + self.max_gap_ns
        ):
            return None
        i = max(int(np.searchsorted(self.stamps, stamp_ns, side="right")) - 1, 0)
        dt = max(stamp_ns - int(self.stamps[i]), 0) / 1e9
        speed, rate, yaw0 = float(self.speed[i]), float(self.yaw_rate[i]), float(self.yaw[i])
        yaw = yaw0 + rate * dt
        if abs(rate * dt) > 1e-9:  # along the arc of constant speed and turn rate
            radius = speed / rate
            x = float(self.x[i]) + radius * (np.sin(yaw) - np.sin(yaw0))
            y = float(self.y[i]) - radius * (np.cos(yaw) - np.cos(yaw0))
        else:
            x = float(self.x[i]) + speed * np.cos(yaw0) * dt
            y = float(self.y[i]) + speed * np.sin(yaw0) * dt
        wrapped = float(np.arctan2(np.sin(yaw), np.cos(yaw)))
        return EgoState(x=x, y=y, yaw=wrapped, speed=speed, yaw_rate=rate)
