"""Camera–LiDAR fusion on the real KITTI frames (shared data): what the camera adds.

The frames' labelled pedestrian boxes stand in for a good 2-D detector (recorded detections),
once exact and once with 10 % of the boxes missed and ±2 px jitter. Fused with the LiDAR, the
boxes confirm the LiDAR's pedestrians and reject its false candidates in the camera's view:
precision rises well above LiDAR alone at (nearly) the same recall; the position stays the
LiDAR's.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import shared_subdir

from prlp.config import IngestParams
from prlp.perception.evaluate import score_frame, summarise
from prlp.perception.kitti_object import find_scans, read_frame
from prlp.perception.pipeline import FramePerception

pytestmark = pytest.mark.shared_data


def test_camera_boxes_confirm_and_reject_lidar_candidates(shared_data: Path) -> None:
    root = shared_subdir(shared_data, "sensors")
    frames = [read_frame(s, image=False, root=root) for s in find_scans(root)]
    rng = np.random.default_rng(0)
    rows: dict[str, list] = {"lidar": [], "exact": [], "noisy": []}
    for k, frame in enumerate(frames):
        boxes = np.array([np.r_[o.box, 0.9] for o in frame.objects if o.kind == "Pedestrian"])
        boxes = boxes.reshape(-1, 5)
        noisy = boxes[rng.random(len(boxes)) > 0.1].copy()
        noisy[:, :4] += rng.normal(0.0, 2.0, (len(noisy), 4))
        for mode, detector, recorded in (
            ("lidar", "lidar", None),
            ("exact", "topic", boxes),
            ("noisy", "topic", noisy),
        ):
            params = IngestParams(detector=detector, max_range_m=30.0)
            sensor_frame = replace(frame.sensor_frame(k, with_image=False), detections=recorded)
            dets = FramePerception(params)(sensor_frame)
            rows[mode].append(score_frame(dets.xy, frame))
    lidar, exact, noisy = (summarise(rows[m]) for m in ("lidar", "exact", "noisy"))
    assert lidar["gt"] >= 15
    assert exact["recall"] >= lidar["recall"] - 1e-9 and exact["precision"] >= 0.9, exact
    assert exact["precision"] >= lidar["precision"] + 0.1, (lidar, exact)
    assert noisy["recall"] >= lidar["recall"] - 0.1 and noisy["precision"] >= 0.85, noisy
    assert exact["rmse"] <= 0.3


def test_a_candidate_the_camera_leaves_unboxed_only_continues_tracks(shared_data: Path) -> None:
    root = shared_subdir(shared_data, "sensors")
    frame = next(
        f
        for f in (read_frame(s, image=False, root=root) for s in find_scans(root))
        if sum(o.kind == "Pedestrian" for o in f.objects) >= 3
    )
    boxes = np.array([np.r_[o.box, 0.9] for o in frame.objects if o.kind == "Pedestrian"])
    params = IngestParams(max_range_m=30.0, camera={"confirm_above": 1.0})  # only a box confirms
    lidar = FramePerception(params.model_copy(update={"detector": "lidar"}))(
        frame.sensor_frame(0, with_image=False)
    )
    # The recorded detections miss every pedestrian: each LiDAR candidate in view is unboxed.
    unboxed = replace(frame.sensor_frame(0, with_image=False), detections=boxes[:0])
    perception = FramePerception(params.model_copy(update={"detector": "topic"}))
    tracked, _ = perception.detect(unboxed)
    in_view = tracked.source == "unboxed"
    assert in_view.sum() >= 1 and len(tracked) == len(lidar)  # kept for the tracker ...
    single = perception(unboxed)
    assert "unboxed" not in set(single.source) and len(single) == len(lidar) - in_view.sum()
