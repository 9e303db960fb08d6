"""Writing bags in the three formats (ROS 1 ``.bag``, ROS 2 sqlite3, ROS 2 mcap) with rosbags.

:class:`BagWriter` hides the format: the same calls write the same messages, serialized for
ROS 1 or CDR, with the right ``std_msgs/Header`` (ROS 1 has ``seq``). The ``make_*`` builders take
plain numpy arrays and return typestore message objects; they are what the simulator and the
tests use to write bags.
"""

from __future__ import annotations

from pathlib import Path
from types import TracebackType
from typing import Any, Literal, Self

import numpy as np

from prlp.bags import msgs

Format = Literal["ros1", "sqlite3", "mcap"]
FORMATS: tuple[Format, ...] = ("ros1", "sqlite3", "mcap")


def bag_target(out_dir: str | Path, stem: str, fmt: Format) -> Path:
    """The path a bag of ``fmt`` named ``stem`` gets under ``out_dir``.

    ROS 1 bags are ``STEM.bag`` files, ROS 2 bags are directories ``STEM.sqlite3/`` and
    ``STEM.mcap/`` (so the three formats of one drive can sit side by side).
    """
    out_dir = Path(out_dir)
    return out_dir / (f"{stem}.bag" if fmt == "ros1" else f"{stem}.{fmt}")


class BagWriter:
    """Write messages to a new bag of any supported format.

    Example:
        >>> with BagWriter(path, "mcap") as bag:  # doctest: +SKIP
        ...     bag.write("/odom", msgs.ODOMETRY, stamp_ns, bag.odometry(...))

    Args:
        path: Target file (ROS 1) or directory (ROS 2); must not exist.
        fmt: ``ros1``, ``sqlite3`` or ``mcap``.
        compress: Compress: lz4 chunks (ROS 1), zstd chunks (mcap), zstd messages (sqlite3).
    """

    def __init__(self, path: str | Path, fmt: Format, compress: bool = False) -> None:
        if fmt not in FORMATS:
            raise ValueError(f"unknown bag format {fmt!r}; expected one of {FORMATS}")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.fmt = fmt
        self.ros = 1 if fmt == "ros1" else 2
        self.store = msgs.typestore(self.ros)
        self._connections: dict[str, Any] = {}
        self._seq: dict[str, int] = {}
        if fmt == "ros1":
            from rosbags.rosbag1 import Writer as Writer1

            self._writer: Any = Writer1(self.path)
            if compress:
                self._writer.set_compression(Writer1.CompressionFormat.LZ4)
        else:
            from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin
            from rosbags.rosbag2 import Writer as Writer2

            plugin = StoragePlugin.MCAP if fmt == "mcap" else StoragePlugin.SQLITE3
            self._writer = Writer2(self.path, version=9, storage_plugin=plugin)
            if compress:  # zstd chunks (mcap) or zstd messages (sqlite3)
                mode = CompressionMode.STORAGE if fmt == "mcap" else CompressionMode.MESSAGE
                self._writer.set_compression(mode, CompressionFormat.ZSTD)

    def __enter__(self) -> Self:
        self._writer.open()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._writer.close()

    def write(self, topic: str, msgtype: str, stamp_ns: int, message: object) -> None:
        """Serialize and write one message (the connection is created on first use)."""
        conn = self._connections.get(topic)
        if conn is None:
            conn = self._writer.add_connection(topic, msgtype, typestore=self.store)
            self._connections[topic] = conn
        if self.ros == 1:
            data = self.store.serialize_ros1(message, msgtype)
        else:
            data = self.store.serialize_cdr(message, msgtype)
        self._writer.write(conn, int(stamp_ns), data)

    # ----------------------------------------------------------------- message builders
    def _t(self, name: str) -> Any:
        return self.store.types[name]

    def header(self, stamp_ns: int, frame_id: str, topic: str = "") -> object:
        """A ``std_msgs/Header`` (with an increasing ``seq`` per topic on ROS 1)."""
        stamp = self._t("builtin_interfaces/msg/Time")(
            sec=int(stamp_ns // 1_000_000_000), nanosec=int(stamp_ns % 1_000_000_000)
        )
        if self.ros == 1:
            seq = self._seq.get(topic, 0)
            self._seq[topic] = seq + 1
            return self._t("std_msgs/msg/Header")(seq=seq, stamp=stamp, frame_id=frame_id)
        return self._t("std_msgs/msg/Header")(stamp=stamp, frame_id=frame_id)

    def pointcloud2(
        self,
        stamp_ns: int,
        frame_id: str,
        points: np.ndarray,
        topic: str = "",
        ring: np.ndarray | None = None,
    ) -> object:
        """A ``PointCloud2`` in the Velodyne ROS 2 driver layout.

        Fields ``x, y, z, intensity`` (float32 at 0, 4, 8, 12), ``ring`` (uint16 at 16) and
        ``time`` (float32 at 18): a packed, unaligned 22-byte point.

        Args:
            stamp_ns: Header stamp.
            frame_id: Sensor frame.
            points: ``(N, 4)`` x, y, z, intensity.
            topic: Topic (for the ROS 1 ``seq`` counter).
            ring: Beam index per point (uint16), zeros when omitted.
        """
        dtype = np.dtype(
            {
                "names": ["x", "y", "z", "intensity", "ring", "time"],
                "formats": ["<f4", "<f4", "<f4", "<f4", "<u2", "<f4"],
                "offsets": [0, 4, 8, 12, 16, 18],
                "itemsize": 22,
            }
        )
        n = len(points)
        rec = np.zeros(n, dtype=dtype)
        for i, name in enumerate(("x", "y", "z", "intensity")):
            rec[name] = points[:, i]
        if ring is not None:
            rec["ring"] = ring
        field = self._t("sensor_msgs/msg/PointField")
        fields = [
            field(name=name, offset=off, datatype=dt, count=1)
            for name, off, dt in (
                ("x", 0, 7),
                ("y", 4, 7),
                ("z", 8, 7),
                ("intensity", 12, 7),
                ("ring", 16, 4),
                ("time", 18, 7),
            )
        ]
        return self._t(msgs.POINTCLOUD2)(
            header=self.header(stamp_ns, frame_id, topic),
            height=1,
            width=n,
            fields=fields,
            is_bigendian=False,
            point_step=22,
            row_step=22 * n,
            data=rec.view(np.uint8).reshape(-1),
            is_dense=True,
        )

    def image(self, stamp_ns: int, frame_id: str, bgr: np.ndarray, topic: str = "") -> object:
        """A raw ``sensor_msgs/Image`` (``bgr8``)."""
        h, w = bgr.shape[:2]
        return self._t(msgs.IMAGE)(
            header=self.header(stamp_ns, frame_id, topic),
            height=h,
            width=w,
            encoding="bgr8",
            is_bigendian=0,
            step=3 * w,
            data=np.ascontiguousarray(bgr, dtype=np.uint8).reshape(-1),
        )

    def compressed_image(
        self, stamp_ns: int, frame_id: str, bgr: np.ndarray, topic: str = "", quality: int = 85
    ) -> object:
        """A JPEG ``sensor_msgs/CompressedImage``."""
        import cv2

        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, quality])
        if not ok:
            raise RuntimeError("JPEG encoding failed")
        return self._t(msgs.COMPRESSED_IMAGE)(
            header=self.header(stamp_ns, frame_id, topic),
            format="jpeg",
            data=buf.reshape(-1).astype(np.uint8),
        )

    def camera_info(
        self, stamp_ns: int, frame_id: str, k: np.ndarray, width: int, height: int, topic: str = ""
    ) -> object:
        """A ``CameraInfo`` for an undistorted pinhole camera with intrinsics ``k`` (3×3)."""
        k = np.asarray(k, dtype=np.float64)
        p = np.zeros((3, 4))
        p[:, :3] = k
        roi = self._t("sensor_msgs/msg/RegionOfInterest")(
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        )
        kwargs: dict[str, Any] = {
            "header": self.header(stamp_ns, frame_id, topic),
            "height": height,
            "width": width,
            "distortion_model": "plumb_bob",
            "binning_x": 0,
            "binning_y": 0,
            "roi": roi,
        }
        names = ("D", "K", "R", "P") if self.ros == 1 else ("d", "k", "r", "p")
        kwargs[names[0]] = np.zeros(5)
        kwargs[names[1]] = k.reshape(-1)
        kwargs[names[2]] = np.eye(3).reshape(-1)
        kwargs[names[3]] = p.reshape(-1)
        return self._t(msgs.CAMERA_INFO)(**kwargs)

    def _quaternion(self, roll: float, pitch: float, yaw: float) -> object:
        cr, sr = np.cos(roll / 2), np.sin(roll / 2)
        cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
        cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
        return self._t("geometry_msgs/msg/Quaternion")(
            x=float(sr * cp * cy - cr * sp * sy),
            y=float(cr * sp * cy + sr * cp * sy),
            z=float(cr * cp * sy - sr * sp * cy),
            w=float(cr * cp * cy + sr * sp * sy),
        )

    def tf_message(
        self, stamp_ns: int, transforms: list[tuple[str, str, tuple[float, ...], tuple[float, ...]]]
    ) -> object:
        """A ``TFMessage`` of ``(parent, child, xyz, rpy)`` transforms (child pose in parent)."""
        items = []
        for parent, child, xyz, rpy in transforms:
            tr = self._t("geometry_msgs/msg/Transform")(
                translation=self._t("geometry_msgs/msg/Vector3")(
                    x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2])
                ),
                rotation=self._quaternion(*rpy),
            )
            items.append(
                self._t("geometry_msgs/msg/TransformStamped")(
                    header=self.header(stamp_ns, parent),
                    child_frame_id=child,
                    transform=tr,
                )
            )
        return self._t(msgs.TFMESSAGE)(transforms=items)

    def odometry(
        self,
        stamp_ns: int,
        x: float,
        y: float,
        yaw: float,
        speed: float,
        yaw_rate: float,
        frame_id: str = "odom",
        child_frame_id: str = "base_link",
        topic: str = "",
    ) -> object:
        """A ``nav_msgs/Odometry``: planar pose in ``frame_id``, body-frame twist."""
        vec = self._t("geometry_msgs/msg/Vector3")
        pose = self._t("geometry_msgs/msg/Pose")(
            position=self._t("geometry_msgs/msg/Point")(x=float(x), y=float(y), z=0.0),
            orientation=self._quaternion(0.0, 0.0, yaw),
        )
        twist = self._t("geometry_msgs/msg/Twist")(
            linear=vec(x=float(speed), y=0.0, z=0.0), angular=vec(x=0.0, y=0.0, z=float(yaw_rate))
        )
        cov = np.zeros(36)
        return self._t(msgs.ODOMETRY)(
            header=self.header(stamp_ns, frame_id, topic),
            child_frame_id=child_frame_id,
            pose=self._t("geometry_msgs/msg/PoseWithCovariance")(pose=pose, covariance=cov),
            twist=self._t("geometry_msgs/msg/TwistWithCovariance")(twist=twist, covariance=cov),
        )

    def detection2d_array(
        self, stamp_ns: int, frame_id: str, boxes: np.ndarray, topic: str = ""
    ) -> object:
        """A ``vision_msgs/Detection2DArray`` of ``(M, 5)`` boxes ``x1, y1, x2, y2, score``."""
        t = self._t
        pose_cov = t("geometry_msgs/msg/PoseWithCovariance")(
            pose=t("geometry_msgs/msg/Pose")(
                position=t("geometry_msgs/msg/Point")(x=0.0, y=0.0, z=0.0),
                orientation=t("geometry_msgs/msg/Quaternion")(x=0.0, y=0.0, z=0.0, w=1.0),
            ),
            covariance=np.zeros(36),
        )
        header = self.header(stamp_ns, frame_id, topic)
        dets = []
        for x1, y1, x2, y2, score in np.asarray(boxes, dtype=float).reshape(-1, 5):
            cx, cy, sx, sy = (x1 + x2) / 2, (y1 + y2) / 2, x2 - x1, y2 - y1
            if self.ros == 1:
                center = t("geometry_msgs/msg/Pose2D")(x=cx, y=cy, theta=0.0)
                result = t("vision_msgs/msg/ObjectHypothesisWithPose")(
                    id=0, score=score, pose=pose_cov
                )
                empty = t(msgs.IMAGE)(
                    header=header,
                    height=0,
                    width=0,
                    encoding="",
                    is_bigendian=0,
                    step=0,
                    data=np.zeros(0, np.uint8),
                )
                extra: dict[str, Any] = {"source_img": empty}
            else:
                center = t("vision_msgs/msg/Pose2D")(
                    position=t("vision_msgs/msg/Point2D")(x=cx, y=cy), theta=0.0
                )
                result = t("vision_msgs/msg/ObjectHypothesisWithPose")(
                    hypothesis=t("vision_msgs/msg/ObjectHypothesis")(
                        class_id="pedestrian", score=score
                    ),
                    pose=pose_cov,
                )
                extra = {"id": ""}
            bbox = t("vision_msgs/msg/BoundingBox2D")(center=center, size_x=sx, size_y=sy)
            dets.append(
                t("vision_msgs/msg/Detection2D")(
                    header=header, results=[result], bbox=bbox, **extra
                )
            )
        return t(msgs.DETECTION2DARRAY)(header=header, detections=dets)
