"""The simulator's LiDAR checked against real KITTI HDL-64E scans (shared data).

* Points per pedestrian versus range: every fully visible labelled pedestrian (occlusion 0)
  within 25 m of the LiDAR has about as many returns as a simulated 64-beam scan puts on a
  body (cylinder) at the same range — within a factor of 2.5 each, and the median ratio within
  a factor of 1.6.
* Ground returns: in azimuth sectors of the real pedestrian-free drive holding nothing but
  ground, the number of ground returns per degree in the 5–10 m and 10–20 m annuli matches the
  simulated flat ground within a factor of 2.

So a synthetic test's point counts (and hence its detection figures) mean something for real
scans of that sensor class.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import shared_subdir

from prlp.config import LidarParams
from prlp.perception import lidar
from prlp.perception import train_classifier as tc
from prlp.perception.cluster_labels import TruthBoxes, inside
from prlp.perception.ground import to_base
from prlp.sim import lidar as lidar_sim

pytestmark = pytest.mark.shared_data
RAW = "sensors/kitti-raw-2011_09_26-sfnd-10frames/velodyne_points/data"


def _hdl64() -> tuple[lidar_sim.LidarModel, np.ndarray, np.ndarray]:
    model = replace(tc.SENSORS["hdl64"], dropout=0.0)
    dirs, ring = model.rays()
    return model, dirs, ring


def _sim_points_on_body(rng_m: float, height: float, radius: float = 0.25) -> int:
    model, dirs, ring = _hdl64()
    cyl = np.array([[rng_m, 0.0, radius, -model.height_m, height - model.height_m]])
    _, _, labels = lidar_sim.scan(
        model, dirs, ring, cyl, np.zeros((0, 7)), np.array([0.4]), np.random.default_rng(0)
    )
    return int((labels == 0).sum())


def test_points_per_pedestrian_match_the_real_scans(shared_data: Path) -> None:
    folder = shared_subdir(shared_data, "sensors")
    ratios = []
    for frame in tc.real_frames(folder):
        sensor = frame.lidar_to_base[:2, 3]
        pts = to_base(frame.points, frame.lidar_to_base)
        for obj in frame.objects:
            r = float(np.hypot(*(obj.xy - sensor)))
            if obj.kind != "Pedestrian" or obj.occluded != 0 or r > 25.0:
                continue
            box = TruthBoxes(
                obj.xy[None], np.array([obj.yaw]), np.array([obj.size[2]]),
                np.array([obj.size[1]]), np.array(["pedestrian"], dtype=object),
            )  # fmt: skip
            near = np.hypot(pts[:, 0] - obj.xy[0], pts[:, 1] - obj.xy[1]) < 2.0
            local = pts[near]
            ground = np.percentile(local[:, 2], 2)
            body = inside(local[:, :2].astype(float), box, 0.05)[:, 0]
            body &= (local[:, 2] > ground + 0.2) & (local[:, 2] < ground + obj.size[0] + 0.1)
            real = int(body.sum())
            sim = _sim_points_on_body(r, obj.size[0]) * (obj.size[0] - 0.2) / obj.size[0]
            ratios.append(real / sim)
    ratios = np.asarray(ratios)
    assert len(ratios) >= 8
    assert (ratios > 1 / 2.5).all() and (ratios < 2.5).all(), ratios
    assert 1 / 1.6 < np.median(ratios) < 1.6, ratios
    print(f"real/sim points per pedestrian: median {np.median(ratios):.2f}, {np.round(ratios, 2)}")


def _ground_per_degree(xyz: np.ndarray, sensor: np.ndarray, free: np.ndarray) -> list[float]:
    d = xyz[:, :2] - sensor[:2]
    r = np.hypot(d[:, 0], d[:, 1])
    az = (np.degrees(np.arctan2(d[:, 1], d[:, 0])).astype(int) + 180) % 360
    out = []
    for lo, hi in ((5.0, 10.0), (10.0, 20.0)):
        sel = (r >= lo) & (r < hi) & free[az]
        out.append(sel.sum() / max(int(free.sum()), 1))
    return out


def test_ground_returns_match_the_real_scans(shared_data: Path) -> None:
    folder = shared_subdir(shared_data, RAW)
    calib = shared_subdir(shared_data, "sensors/kitti-raw-2011_09_26-sfnd-10frames")
    from prlp.perception.kitti_object import read_calibration

    tf = read_calibration(calib / "calib_2011_09_26_kitti_object_format.txt")["lidar_to_base"]
    params = LidarParams()
    real = []
    for path in sorted(folder.glob("*.bin"))[:3]:
        pts = np.fromfile(path, np.float32).reshape(-1, 4)
        scan = lidar.segment(pts, tf, params, 25.0)
        xyz = to_base(pts, tf)
        sensor = tf[:3, 3]
        d = scan.obstacles[:, :2] - sensor[:2]
        occupied = np.zeros(360, bool)
        az = (np.degrees(np.arctan2(d[:, 1], d[:, 0])).astype(int) + 180) % 360
        occupied[az[np.hypot(d[:, 0], d[:, 1]) < 22.0]] = True
        free = ~(occupied | np.roll(occupied, 1) | np.roll(occupied, -1))
        assert free.sum() >= 8  # enough open road to compare
        real.append(_ground_per_degree(xyz, sensor, free))
    model, dirs, ring = _hdl64()
    sim_pts, _, _ = lidar_sim.scan(
        model, dirs, ring, np.zeros((0, 5)), np.zeros((0, 7)), np.zeros(0),
        np.random.default_rng(0),
    )  # fmt: skip
    sim = _ground_per_degree(sim_pts[:, :3], np.zeros(3), np.ones(360, bool))
    real_med = np.median(np.asarray(real), axis=0)
    ratio = real_med / np.asarray(sim)
    assert ((ratio > 0.5) & (ratio < 2.0)).all(), (real_med, sim)
    print(f"ground returns per degree real {real_med} sim {np.round(sim, 1)}")
