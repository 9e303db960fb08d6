"""Decoding standard ROS messages into numpy: point clouds, images, camera models, transforms.

Every function takes a deserialized rosbags message (ROS 1 or ROS 2 flavour) and raises
:class:`ValueError` with a short reason when the message is unusable; the bag reader turns that
into a :class:`~prlp.errors.BagError` naming the bag, topic and message.
"""

from __future__ import annotations

from typing import Any

import numpy as np

# sensor_msgs/PointField datatypes → numpy type codes.
_POINTFIELD_TYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}


def stamp_ns(message: Any) -> int:
    """Header stamp of a message in nanoseconds."""
    stamp = message.header.stamp
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def pointcloud2_xyzi(message: Any) -> np.ndarray:
    """Decode a ``PointCloud2`` into ``(N, 4)`` float32 ``x, y, z, intensity``.

    The payload is viewed in place with a structured dtype built from the message's own
    fields, offsets, ``point_step`` and ``row_step`` (any layout, either endianness); only the four
    columns are copied out. ``intensity`` is zero when the cloud has none. Non-finite points
    are kept (the caller decides what to do with them).

    Args:
        message: A deserialized ``sensor_msgs/PointCloud2``.

    Returns:
        The points (a new array).

    Raises:
        ValueError: Missing x/y/z field, unknown field type, or a payload shorter than declared.
    """
    fields = {f.name: f for f in message.fields}
    missing = [name for name in ("x", "y", "z") if name not in fields]
    if missing:
        raise ValueError(f"PointCloud2 has no field(s) {', '.join(missing)}")
    order = ">" if message.is_bigendian else "<"
    names, formats, offsets = [], [], []
    for name in ("x", "y", "z", "intensity"):
        if name not in fields:
            continue
        field = fields[name]
        if field.datatype not in _POINTFIELD_TYPES:
            raise ValueError(f"PointCloud2 field {name} has unknown datatype {field.datatype}")
        names.append(name)
        formats.append(order + _POINTFIELD_TYPES[field.datatype])
        offsets.append(int(field.offset))
    step = int(message.point_step)
    width, height, row_step = int(message.width), int(message.height), int(message.row_step)
    if step <= 0 or any(
        off + np.dtype(f).itemsize > step for off, f in zip(offsets, formats, strict=True)
    ):
        raise ValueError(f"PointCloud2 point_step {step} is smaller than its fields")
    dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": step})
    data = np.asarray(message.data, dtype=np.uint8)
    n = width * height
    if (
        names == ["x", "y", "z", "intensity"]
        and offsets == [0, 4, 8, 12]
        and len(set(formats)) == 1
        and formats[0][1:] == "f4"
        and (height == 1 or row_step == width * step)
        and data.size >= n * step
    ):
        # common layout: x, y, z, intensity float32 at the start of each point: one strided copy
        block = data[: n * step].reshape(n, step)[:, :16]
        return (
            np.ascontiguousarray(block)
            .view(formats[0])
            .reshape(n, 4)
            .astype(np.float32, copy=False)
        )
    if height > 1 and row_step != width * step:
        need = (height - 1) * row_step + width * step
        if data.size < need:
            raise ValueError(f"PointCloud2 payload has {data.size} bytes, needs {need}")
        rows = [
            np.frombuffer(data, dtype=dtype, count=width, offset=r * row_step)
            for r in range(height)
        ]
        rec = np.concatenate(rows)
    else:
        if data.size < n * step:
            raise ValueError(f"PointCloud2 payload has {data.size} bytes, needs {n * step}")
        rec = np.frombuffer(data, dtype=dtype, count=n)
    out = np.empty((n, 4), dtype=np.float32)
    out[:, 0] = rec["x"]
    out[:, 1] = rec["y"]
    out[:, 2] = rec["z"]
    out[:, 3] = rec["intensity"] if "intensity" in names else 0.0
    return out


IMAGE_ENCODINGS = {"bgr8": 3, "rgb8": 3, "mono8": 1, "bgra8": 4, "rgba8": 4}
"""Raw ``sensor_msgs/Image`` encodings :func:`image_bgr` reads, with their channel counts."""


def image_bgr(message: Any, compressed: bool) -> np.ndarray:
    """Decode ``Image`` (bgr8, rgb8, mono8, bgra8, rgba8) or ``CompressedImage`` to BGR uint8.

    Raises:
        ValueError: Unsupported encoding, wrong payload size, or undecodable compressed data.
    """
    import cv2

    data = np.asarray(message.data, dtype=np.uint8)
    if compressed:
        if data.size >= 2 and data[0] == 0xFF and data[1] == 0xD8:
            from prlp.bags.integrity import jpeg_problem

            problem = jpeg_problem(data.tobytes())
            if problem is not None:
                raise ValueError(f"CompressedImage ({message.format}) is corrupt: {problem}")
        img = cv2.imdecode(data, cv2.IMREAD_COLOR)
        if img is None:
            raise ValueError(f"CompressedImage ({message.format}) cannot be decoded")
        return img
    h, w, step, enc = int(message.height), int(message.width), int(message.step), message.encoding
    channels = IMAGE_ENCODINGS.get(enc)
    if channels is None:
        raise ValueError(
            f"Image encoding {enc!r} is not supported (bgr8, rgb8, mono8, bgra8, rgba8)"
        )
    if data.size < h * step or step < w * channels:
        raise ValueError(f"Image payload has {data.size} bytes, needs {h} rows of {step}")
    img = data[: h * step].reshape(h, step)[:, : w * channels].reshape(h, w, channels)
    if enc == "bgr8":
        return np.ascontiguousarray(img)
    conversion = {
        "rgb8": cv2.COLOR_RGB2BGR,
        "mono8": cv2.COLOR_GRAY2BGR,
        "bgra8": cv2.COLOR_BGRA2BGR,
        "rgba8": cv2.COLOR_RGBA2BGR,
    }[enc]
    return cv2.cvtColor(np.ascontiguousarray(img), conversion)


def camera_intrinsics(message: Any) -> tuple[np.ndarray, int, int]:
    """The 3×3 intrinsics of a ``CameraInfo`` (``P[:3, :3]`` when set, else ``K``) and its size.

    Raises:
        ValueError: Zero, negative or non-finite focal length, or zero image size.
    """
    p = np.asarray(getattr(message, "p", getattr(message, "P", None)), dtype=float).reshape(3, 4)
    k = np.asarray(getattr(message, "k", getattr(message, "K", None)), dtype=float).reshape(3, 3)
    mat = p[:, :3] if np.any(p[:, :3]) else k
    fx, fy = mat[0, 0], mat[1, 1]
    if not (np.isfinite(mat).all() and fx > 0 and fy > 0):
        raise ValueError(f"camera_info has an invalid focal length (fx={fx:g}, fy={fy:g})")
    width, height = int(message.width), int(message.height)
    if width <= 0 or height <= 0:
        raise ValueError(f"camera_info has an invalid image size {width}x{height}")
    return mat.copy(), width, height


def quaternion_matrix(x: float, y: float, z: float, w: float) -> np.ndarray:
    """3×3 rotation matrix of a quaternion (normalised first)."""
    q = np.array([x, y, z, w], dtype=float)
    norm = np.linalg.norm(q)
    if not np.isfinite(norm) or norm == 0:
        raise ValueError("quaternion has zero or non-finite norm")
    x, y, z, w = q / norm
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def quaternion_yaw(q: Any) -> float:
    """Yaw (rotation about z, rad) of a ``geometry_msgs/Quaternion``."""
    return float(np.arctan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z)))


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """3×3 rotation matrix ``Rz(yaw) · Ry(pitch) · Rx(roll)`` (the ROS/URDF convention)."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


def homogeneous(rotation: np.ndarray, translation: Any) -> np.ndarray:
    """4×4 transform from a 3×3 rotation and a translation."""
    out = np.eye(4)
    out[:3, :3] = rotation
    out[:3, 3] = np.asarray(translation, dtype=float)
    return out


def transform_matrix(transform: Any) -> np.ndarray:
    """4×4 matrix of a ``geometry_msgs/Transform`` (child frame → parent frame)."""
    r = transform.rotation
    t = transform.translation
    return homogeneous(quaternion_matrix(r.x, r.y, r.z, r.w), (t.x, t.y, t.z))


def detections_xyxys(message: Any) -> np.ndarray:
    """``(M, 5)`` boxes ``x1, y1, x2, y2, score`` of a ``Detection2DArray`` (ROS 1 or ROS 2).

    The score is the best hypothesis' score (1.0 when a detection carries none).
    """
    rows = []
    for det in message.detections:
        bbox = det.bbox
        center = bbox.center
        pos = getattr(center, "position", center)  # vision_msgs 4 (ROS 2) nests a Point2D
        cx, cy = float(pos.x), float(pos.y)
        sx, sy = float(bbox.size_x), float(bbox.size_y)
        scores = [float(getattr(getattr(r, "hypothesis", r), "score", 1.0)) for r in det.results]
        rows.append((cx - sx / 2, cy - sy / 2, cx + sx / 2, cy + sy / 2, max(scores, default=1.0)))
    return np.asarray(rows, dtype=np.float64).reshape(-1, 5)
