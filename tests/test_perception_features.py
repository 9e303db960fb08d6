"""Physics in the LiDAR detector: occlusion and the highest beam.

* ``occluded``: the sliver of a person half hidden behind another is found although it is
  narrower than a whole body; a free-standing thin post is not relaxed so;
* ``ceiling_slope``: near returns, whose elevation a real sensor's laser offsets inflate, do not
  raise the highest beam's estimate.
"""

from __future__ import annotations

import numpy as np

from prlp.config import LidarParams
from prlp.perception import lidar
from prlp.perception.scan_geometry import ceiling_slope, ring_index
from prlp.sim import lidar as lidar_sim


def test_near_returns_do_not_raise_the_beam_ceiling() -> None:
    rng = np.random.default_rng(1)
    sensor = np.array([0.0, 0.0, 1.7], np.float32)
    az = rng.uniform(-np.pi, np.pi, 4000)
    far_r = rng.uniform(10.0, 40.0, 4000)
    far_el = rng.uniform(-20.0, 3.0, 4000)  # highest beam +3°
    near_r = rng.uniform(2.5, 6.0, 400)
    near_el = rng.uniform(-10.0, 8.0, 400)  # offsets inflate near elevations up to +8°
    r = np.r_[far_r, near_r]
    el = np.radians(np.r_[far_el, near_el])
    a = np.r_[az, az[:400]]
    x, y, z = r * np.cos(a), r * np.sin(a), sensor[2] + r * np.tan(el)
    slope = ceiling_slope(x, y, z, sensor)
    assert np.degrees(np.arctan(slope)) < 3.2, np.degrees(np.arctan(slope))
    # Without far returns it falls back to the near ones (and still finds a ceiling).
    near_only = ceiling_slope(x[4000:], y[4000:], z[4000:], sensor)
    assert np.degrees(np.arctan(near_only)) > 5.0


def test_a_person_half_hidden_behind_another_is_found_and_a_free_thin_post_is_not() -> None:
    model = lidar_sim.LidarModel()  # 32 beams
    h = model.height_m
    cyl = np.array(
        [
            (12.0, 0.0, 0.25, -h, 1.75 - h),  # in front
            (20.0, 0.3, 0.25, -h, 1.75 - h),  # behind it: only a sliver is seen
            (20.0, -6.0, 0.25, -h, 1.75 - h),  # in the open
            (15.0, 5.0, 0.04, -h, 1.7 - h),  # a thin free-standing post, person-tall
        ]
    )
    pts, _, _ = lidar_sim.scan(
        model, *model.rays(), cyl, np.zeros((0, 7)), np.full(len(cyl), 0.4),
        np.random.default_rng(0),
    )  # fmt: skip
    tf = np.eye(4)
    tf[2, 3] = h
    params = LidarParams()
    scan = lidar.segment(pts, tf, params, 25.0)
    cl = scan.clusters

    def row(x: float, y: float) -> int:
        return int(np.linalg.norm(cl.centre - [x, y], axis=1).argmin())

    hidden, free, post = row(20.0, 0.3), row(20.0, -6.0), row(15.0, 5.0)
    assert np.linalg.norm(cl.centre[post] - [15.0, 5.0]) < 0.3  # the post is a cluster
    assert cl.columns["width"][hidden] < params.ped_min_width_m  # narrower than any whole body
    assert cl.columns["occluded"][hidden] > 0 and cl.columns["occluded"][free] == 0
    assert cl.columns["occluded"][post] == 0
    found = scan.candidates.xy
    for x, y in ((12.0, 0.0), (20.0, 0.3), (20.0, -6.0)):
        assert np.linalg.norm(found - [x, y], axis=1).min() < 0.3, (x, y)
    assert np.linalg.norm(found - [15.0, 5.0], axis=1).min() > 1.0


def _ring_scan(rings: int, per_ring: int, sweep: float, width: float) -> np.ndarray:
    azimuth = np.linspace(-width / 2, width / 2, per_ring)[:: int(sweep)]
    az = np.tile(azimuth, rings)
    return np.column_stack([10 * np.cos(az), 10 * np.sin(az), np.zeros_like(az)])


def test_ring_index_follows_the_sweep_either_way_and_cropped_scans() -> None:
    for sweep in (1.0, -1.0):
        for width in (2 * np.pi - 0.01, np.radians(90)):  # a full turn, a camera-view crop
            ring = ring_index(_ring_scan(5, 300, sweep, width))
            assert np.bincount(ring).tolist() == [300] * 5
    assert ring_index(np.zeros((0, 3))).shape == (0,)


def test_ring_index_finds_the_64_beams_of_a_real_kitti_scan(shared_data) -> None:
    scan = shared_data / "sensors/kitti-object-000000-000005/training/velodyne/000000.bin"
    points = np.fromfile(scan, dtype=np.float32).reshape(-1, 4)
    ring = ring_index(points)
    # the scan starts mid-turn, so its first ring may be split between the start and the end
    assert np.all(np.diff(ring) >= 0) and ring.max() + 1 in (64, 65)
    elevation = np.degrees(np.arctan2(points[:, 2], np.hypot(points[:, 0], points[:, 1])))
    spread = [np.median(elevation[ring == r]) for r in range(1, 60)]
    assert np.all(np.abs(np.diff(spread)) < 2.0)  # neighbouring rings are neighbouring beams
