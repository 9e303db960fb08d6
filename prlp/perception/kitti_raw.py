"""Pedestrian-free real KITTI raw drives: real negatives of the LiDAR pedestrian classifier.

:func:`negative_frames` reads every :data:`NEGATIVE_DRIVES` drive under a data folder as
:class:`prlp.perception.kitti_object.KittiFrame` (no labels: every cluster in the camera's view is
a false positive); :func:`holdout_group` names what a held-out evaluation leaves out with a
frame (a whole drive, whose consecutive frames are near copies).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from prlp.bags.frames import CameraModel
from prlp.errors import InputError, located
from prlp.perception.kitti_object import KittiFrame, read_calibration

#: Real KITTI raw drives (folders under the data folder) known to hold no pedestrian (see
#: their ``SOURCE.md``): every cluster they show in the camera's view is a real negative.
NEGATIVE_DRIVES = ("kitti-raw-2011_09_26-sfnd-10frames",)


def negative_frames(folder: Path, *, image: bool = False) -> list[KittiFrame]:
    """The frames of every :data:`NEGATIVE_DRIVES` drive under ``folder`` (no labels).

    A drive is the KITTI raw layout ``velodyne_points/data/*.bin`` (with
    ``image_02/data/*.png``) plus one KITTI object-format calibration ``calib*.txt`` at its
    root. Frame names are ``drive/stem``: :func:`holdout_group` holds a whole drive out at
    once (its consecutive frames are near copies of each other).
    """
    out: list[KittiFrame] = []
    for drive in NEGATIVE_DRIVES:
        root = Path(folder) / drive
        calibs = sorted(root.glob("calib*.txt"))
        scans = sorted((root / "velodyne_points" / "data").glob("*.bin"))
        if not calibs or not scans:
            continue
        cal = read_calibration(calibs[0])
        for scan in scans:
            img = None
            width, height = 1242, 375
            png = root / "image_02" / "data" / f"{scan.stem}.png"
            if image and png.is_file():
                import cv2

                img = cv2.imread(str(png))
                if img is None:
                    raise InputError(located(png, "cannot read the image (not a PNG?)"))
                height, width = img.shape[:2]
            camera = CameraModel(cal["k"], int(width), int(height), cal["camera_to_base"])
            pts = np.fromfile(scan, dtype=np.float32).reshape(-1, 4)
            out.append(
                KittiFrame(f"{drive}/{scan.stem}", pts, cal["lidar_to_base"], camera, img, ())
            )
    return out


def holdout_group(name: str) -> str:
    """What is held out with frame ``name``: its whole drive for a negative drive, else itself."""
    head = name.split("/", 1)[0]
    return head if head in NEGATIVE_DRIVES else name
