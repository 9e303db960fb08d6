"""KITTI object-detection frames (scan, image, calibration, labels) read for perception.

A *frame* is one LiDAR scan with its calibration, optionally its left colour image and its
labels. Three folder layouts are recognised (all found in public copies of KITTI):

* ``training/{velodyne,calib,label_2,image_2}/ID.{bin,txt,txt,png}`` (the KITTI archive);
* ``{velodyne,calib,label_2,image_2}/ID.*`` (the same without ``training/``);
* ``*/ID.bin`` with ``ID.txt`` (calibration), ``ID_gt.txt`` (labels) and ``ID.png`` beside it.

Geometry: the base frame is the IMU/vehicle frame (x forward, y left, z up), as in
:mod:`prlp.datasets.kitti`; ``lidar_to_base`` is the inverse of ``Tr_imu_to_velo``. A label's
``X Y Z`` is the bottom centre of its 3-D box in the rectified reference camera frame, mapped to
the base frame by the inverse of ``R0_rect · Tr_velo_to_cam · Tr_imu_to_velo``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from prlp.bags.frames import CameraModel, SensorFrame
from prlp.errors import InputError, located


@dataclass(frozen=True)
class KittiObject:
    """One labelled object of a frame.

    Attributes:
        kind: KITTI type (``Pedestrian``, ``Cyclist``, ``Car``, ``DontCare``, ...).
        xy: Bottom centre of the 3-D box in the base frame (m); NaN for ``DontCare``.
        box: 2-D box ``x1, y1, x2, y2`` in the image (px).
        occluded: KITTI occlusion state (0 visible … 3 unknown).
        size: ``h, w, l`` of the 3-D box (m).
        yaw: Heading of the 3-D box about the base z axis (rad).
    """

    kind: str
    xy: np.ndarray
    box: np.ndarray
    occluded: int
    size: tuple[float, float, float]
    yaw: float


@dataclass(frozen=True)
class KittiFrame:
    """A KITTI object frame.

    Attributes:
        name: Frame name (``folder/ID``).
        points: ``(N, 4)`` float32 scan ``x, y, z, reflectance`` (LiDAR frame).
        lidar_to_base: 4×4 LiDAR → base transform.
        camera: The left colour camera (image_2) model.
        image: BGR image or None.
        objects: Labelled objects (empty when the frame has no labels).
    """

    name: str
    points: np.ndarray
    lidar_to_base: np.ndarray
    camera: CameraModel
    image: np.ndarray | None
    objects: tuple[KittiObject, ...]

    def sensor_frame(self, index: int = 0, *, with_image: bool = True) -> SensorFrame:
        """The frame as perception's input (no ego state)."""
        return SensorFrame(
            index=index,
            t=0.1 * index,
            stamp_ns=index,
            points=self.points,
            lidar_to_base=self.lidar_to_base,
            image=self.image if with_image else None,
            camera=self.camera,
        )


def read_calibration(path: Path) -> dict[str, np.ndarray]:
    """KITTI object calibration → ``k``, ``lidar_to_base``, ``camera_to_base``, ``rect_to_base``.

    Raises:
        InputError: The file is missing or lacks ``P2``, ``R0_rect``, ``Tr_velo_to_cam`` or
            ``Tr_imu_to_velo``.
    """
    if not path.is_file():
        raise InputError(located(path, "calibration file not found"))
    d: dict[str, np.ndarray] = {}
    for line in path.read_text().splitlines():
        if ":" in line:
            key, values = line.split(":", 1)
            try:
                d[key.strip()] = np.array(values.split(), dtype=float)
            except ValueError as exc:
                raise InputError(located(path, f"non-numeric value in {key.strip()}")) from exc
    need = ("P2", "R0_rect", "Tr_velo_to_cam", "Tr_imu_to_velo")
    missing = [k for k in need if k not in d]
    if missing:
        raise InputError(located(path, f"calibration lacks {', '.join(missing)}"))
    p2 = d["P2"].reshape(3, 4)
    r0, v2c, i2v = np.eye(4), np.eye(4), np.eye(4)
    r0[:3, :3] = d["R0_rect"].reshape(3, 3)
    v2c[:3] = d["Tr_velo_to_cam"].reshape(3, 4)
    i2v[:3] = d["Tr_imu_to_velo"].reshape(3, 4)
    k = p2[:, :3]
    rect_to_cam2 = np.eye(4)
    rect_to_cam2[:3, 3] = np.linalg.solve(k, p2[:, 3])  # image_2 sits beside the reference camera
    imu_to_rect = r0 @ v2c @ i2v
    return {
        "k": k,
        "lidar_to_base": np.linalg.inv(i2v),
        "camera_to_base": np.linalg.inv(rect_to_cam2 @ imu_to_rect),
        "rect_to_base": np.linalg.inv(imu_to_rect),
    }


def read_labels(path: Path, rect_to_base: np.ndarray) -> tuple[KittiObject, ...]:
    """Parse a ``label_2`` file into objects in the base frame.

    Raises:
        InputError: A line has fewer than 15 fields or a non-numeric field.
    """
    out = []
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        f = line.split()
        if not f:
            continue
        if len(f) < 15:
            raise InputError(located(path, f"line {number}: {len(f)} fields, expected 15"))
        try:
            nums = np.array(f[1:15], dtype=float)
        except ValueError as exc:
            raise InputError(located(path, f"line {number}: non-numeric field")) from exc
        h, w, length = nums[7:10]
        bottom = np.r_[nums[10:13], 1.0]
        xy = (rect_to_base @ bottom)[:2] if f[0] != "DontCare" else np.full(2, np.nan)
        # rotation_y is about the camera's y (down) axis; the base z axis points up.
        yaw = float(-nums[13] - np.pi / 2)
        out.append(KittiObject(f[0], xy, nums[3:7].copy(), int(nums[1]), (h, w, length), yaw))
    return tuple(out)


def _layout(scan: Path) -> tuple[Path, Path | None, Path | None]:
    """Calibration, label and image paths of a scan, whatever the folder layout."""
    stem, parent = scan.stem, scan.parent
    if parent.name == "velodyne":
        root = parent.parent
        calib = root / "calib" / f"{stem}.txt"
        label = root / "label_2" / f"{stem}.txt"
        image = root / "image_2" / f"{stem}.png"
    else:
        calib = parent / f"{stem}.txt"
        label = parent / f"{stem}_gt.txt"
        image = parent / f"{stem}.png"
    return calib, label if label.is_file() else None, image if image.is_file() else None


def find_scans(folder: Path, *, labelled: bool = True) -> list[Path]:
    """Every KITTI object scan (``.bin`` with a calibration) under ``folder``, sorted.

    Args:
        folder: Where to look (recursively).
        labelled: Keep only scans that have a label file.
    """
    out = []
    for scan in sorted(Path(folder).rglob("*.bin")):
        calib, label, _ = _layout(scan)
        if calib.is_file() and (label is not None or not labelled):
            out.append(scan)
    return out


def read_frame(scan: Path, *, image: bool = True, root: Path | None = None) -> KittiFrame:
    """Read one KITTI object frame from its scan path (see the module docstring for layouts).

    Args:
        scan: The ``.bin`` scan.
        image: Also read the image (needs OpenCV).
        root: Frame names are relative to this folder (default: the scan's grandparent).

    Raises:
        InputError: The scan or its calibration is missing or malformed.
    """
    scan = Path(scan)
    if not scan.is_file():
        raise InputError(located(scan, "scan not found"))
    raw = np.fromfile(scan, dtype=np.float32)
    if raw.size == 0 or raw.size % 4:
        raise InputError(located(scan, f"{raw.size} floats, not a multiple of 4 (x, y, z, i)"))
    calib_path, label_path, image_path = _layout(scan)
    calib = read_calibration(calib_path)
    img = None
    width, height = 1242, 375
    if image and image_path is not None:
        import cv2

        img = cv2.imread(str(image_path))
        if img is None:
            raise InputError(located(image_path, "unreadable image"))
        height, width = img.shape[:2]
    objects = read_labels(label_path, calib["rect_to_base"]) if label_path else ()
    camera = CameraModel(calib["k"], int(width), int(height), calib["camera_to_base"], "image_2")
    base = root if root is not None else scan.parent.parent
    try:
        name = str(scan.relative_to(base).with_suffix(""))
    except ValueError:
        name = str(scan.with_suffix(""))
    return KittiFrame(name, raw.reshape(-1, 4), calib["lidar_to_base"], camera, img, objects)


def in_camera_view(
    xy: np.ndarray, camera: CameraModel, heights: tuple[float, ...] = (-0.9, 0.0)
) -> np.ndarray:
    """Whether base-frame ground positions are seen by the camera (any of ``heights`` in view).

    Args:
        xy: ``(N, 2)`` positions (base frame).
        camera: The camera.
        heights: Base-frame z of the test points above each position (KITTI: the ground is at
            about −0.93 m in the IMU frame, so −0.9 and 0 are the feet and the waist).
    """
    from prlp.perception.fusion import project

    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    seen = np.zeros(len(xy), dtype=bool)
    for z in heights:
        uv, depth = project(np.column_stack([xy, np.full(len(xy), z)]), camera)
        with np.errstate(invalid="ignore"):
            seen |= (
                (depth > 0.5)
                & (uv[:, 0] >= 0)
                & (uv[:, 0] < camera.width)
                & (uv[:, 1] >= 0)
                & (uv[:, 1] < camera.height)
            )
    return seen
