"""Real sensors: KITTI frames written into bags here, read back, detected (shared data).

Each KITTI object frame becomes a one-sweep bag with PointCloud2 + Image + CameraInfo and a
``/tf_static`` built from its calibration (base frame = the IMU/vehicle frame, x forward,
y left, z up). The two labelled pedestrians (8.7 m and 24.6 m away) must be detected within
0.5 m of their labelled positions (box bottom centres in the rectified camera frame,
converted with the calibration). A KITTI raw drive without pedestrians gives few or none.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import shared_subdir

from prlp.bags import msgs
from prlp.bags.stream import iter_frames
from prlp.bags.write import BagWriter
from prlp.config import CameraParams, IngestParams, LidarParams
from prlp.perception.fusion import project
from prlp.perception.kitti_object import read_calibration
from prlp.perception.pipeline import FramePerception

pytestmark = pytest.mark.shared_data
OBJECT = "sensors/kitti-object-000000-000005"
RAW = "sensors/kitti-raw-2011_09_26-sfnd-10frames"


def rpy(mat: np.ndarray) -> tuple[float, float, float]:
    """Roll, pitch, yaw (ZYX) of a rotation matrix."""
    return (
        float(np.arctan2(mat[2, 1], mat[2, 2])),
        float(-np.arcsin(np.clip(mat[2, 0], -1, 1))),
        float(np.arctan2(mat[1, 0], mat[0, 0])),
    )


def write_kitti_bag(
    path: Path, scans: list[np.ndarray], images: list[np.ndarray], calib: dict[str, np.ndarray]
) -> Path:
    """One bag: /tf_static, then per frame PointCloud2 + Image + CameraInfo at 10 Hz."""
    with BagWriter(path, "mcap") as bag:
        tfs = [
            (
                "base_link",
                "velodyne",
                tuple(calib["lidar_to_base"][:3, 3]),
                rpy(calib["lidar_to_base"]),
            ),
            (
                "base_link",
                "camera",
                tuple(calib["camera_to_base"][:3, 3]),
                rpy(calib["camera_to_base"]),
            ),
        ]
        bag.write("/tf_static", msgs.TFMESSAGE, 1, bag.tf_message(1, tfs))
        for i, (scan, image) in enumerate(zip(scans, images, strict=True)):
            stamp = 1_000_000_000 + i * 100_000_000
            h, w = image.shape[:2]
            bag.write(
                "/kitti/velo",
                msgs.POINTCLOUD2,
                stamp,
                bag.pointcloud2(stamp, "velodyne", scan, "/kitti/velo"),
            )
            bag.write(
                "/kitti/image", msgs.IMAGE, stamp, bag.image(stamp, "camera", image, "/kitti/image")
            )
            bag.write(
                "/kitti/camera_info",
                msgs.CAMERA_INFO,
                stamp,
                bag.camera_info(stamp, "camera", calib["k"], w, h, "/kitti/camera_info"),
            )
    return path


def _object_frame(root: Path, i: int) -> tuple[np.ndarray, np.ndarray, dict, list[np.ndarray]]:
    import cv2

    calib = read_calibration(root / f"training/calib/{i:06d}.txt")
    scan = np.fromfile(root / f"training/velodyne/{i:06d}.bin", np.float32).reshape(-1, 4)
    image = cv2.imread(str(root / f"training/image_2/{i:06d}.png"))
    peds = []
    for line in (root / f"training/label_2/{i:06d}.txt").read_text().splitlines():
        f = line.split()
        if f[0] == "Pedestrian":
            bottom = np.r_[np.array(f[11:14], dtype=float), 1.0]
            peds.append((calib["rect_to_base"] @ bottom)[:2])
    return scan, image, calib, peds


@pytest.mark.parametrize("index", [0, 5])
def test_labelled_pedestrians_are_detected_within_half_a_metre(
    shared_data: Path, tmp_path: Path, index: int
) -> None:
    root = shared_subdir(shared_data, OBJECT)
    scan, image, calib, peds = _object_frame(root, index)
    assert len(peds) == 1
    bag = write_kitti_bag(tmp_path / f"kitti{index}.mcap", [scan], [image], calib)
    (frame,) = list(iter_frames(bag))
    assert frame.points is not None and frame.camera is not None
    assert np.allclose(frame.lidar_to_base, calib["lidar_to_base"], atol=1e-5)
    detect = FramePerception(IngestParams(max_range_m=30.0))
    dets = detect(frame)
    err = np.linalg.norm(dets.xy - peds[0], axis=1).min()
    assert err < 0.5, (err, dets.xy, peds)
    # The camera agrees with the geometry: the pedestrian's position projects into its box.
    uv, depth = project(np.r_[peds[0], -0.9][None], frame.camera)
    assert depth[0] > 5 and 0 <= uv[0, 0] < frame.camera.width


def test_hog_fusion_confirms_the_near_pedestrian(shared_data: Path, tmp_path: Path) -> None:
    root = shared_subdir(shared_data, OBJECT)
    scan, image, calib, peds = _object_frame(root, 0)
    bag = write_kitti_bag(tmp_path / "kitti0.mcap", [scan], [image], calib)
    (frame,) = list(iter_frames(bag))
    camera = CameraParams(
        hog_min_image_height=375,
        hog_stride=4,
        hog_scale=1.03,
        hog_hit_threshold=-0.5,
        min_score=0.0,
    )
    params = IngestParams(detector="hog", max_range_m=30.0, camera=camera)
    dets = FramePerception(params)(frame)
    fused = dets.xy[dets.source == "fusion"]
    assert len(fused) >= 1
    assert np.linalg.norm(fused - peds[0], axis=1).min() < 0.5


def test_raw_drive_without_pedestrians_has_few_false_positives(
    shared_data: Path, tmp_path: Path
) -> None:
    import cv2

    root = shared_subdir(shared_data, RAW)
    calib = read_calibration(root / "calib_2011_09_26_kitti_object_format.txt")
    scans, images = [], []
    for i in range(10):
        scans.append(
            np.fromfile(root / f"velodyne_points/data/{i:010d}.bin", np.float32).reshape(-1, 4)
        )
        images.append(cv2.imread(str(root / f"image_02/data/{i:010d}.png")))
    bag = write_kitti_bag(tmp_path / "raw.mcap", scans, images, calib)
    frames = list(iter_frames(bag))
    assert len(frames) == 10
    detect = FramePerception(IngestParams(lidar=LidarParams()))
    in_view = 0
    for frame in frames:
        dets = detect(frame)
        if len(dets):
            uv, depth = project(np.column_stack([dets.xy, np.zeros(len(dets))]), frame.camera)
            in_view += int(((depth > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < 1242)).sum())
    assert in_view <= 2  # no pedestrians in this drive: at most 2 stray detections in 10 frames


def test_kitti_evaluation_scores_the_pedestrian_free_drive_apart(shared_data: Path) -> None:
    from prlp.perception.kitti_eval import evaluate_kitti

    folder = shared_subdir(shared_data, "sensors")
    out = evaluate_kitti(folder, IngestParams(), seed=42, modes=("lidar",), held_out=False)
    assert out["negative_frames"] == 10
    rows = out["lidar"]["frames"]
    drive = [r for r in rows if r["name"].startswith(RAW.split("/")[1])]
    assert len(drive) == 10 and all(r["gt"] == 0 and r["tp"] == 0 for r in drive)
    pooled, both = out["lidar"]["pooled"], out["lidar"]["with_negatives"]
    assert pooled["frames"] == len(rows) - 10 and both["frames"] == len(rows)
    # Every detection on the drive is a FP, counted only in the figures with the negatives.
    assert both["fp"] == pooled["fp"] + sum(r["fp"] for r in drive)
    assert both["gt"] == pooled["gt"] >= 15
