"""LiDAR pedestrian detection on clouds ray-cast here (32 beams, ground, people, pole, wall)."""

from __future__ import annotations

import numpy as np
import pytest

from prlp.config import LidarParams
from prlp.perception.ground import ground_height, to_base
from prlp.perception.lidar import segment

SENSOR_Z = 1.9  # LiDAR above the ground at the vehicle (m)
LIDAR_TO_BASE = np.array(
    [[1.0, 0, 0, 1.2], [0, 1.0, 0, 0.0], [0, 0, 1.0, SENSOR_Z], [0, 0, 0, 1.0]]
)  # LiDAR 1.2 m ahead of the rear axle, base frame on the ground


def raycast(
    people: list[tuple[float, float]],
    *,
    slope: float = 0.0,
    radius: float = 0.22,
    height: float = 1.75,
    poles: tuple[tuple[float, float], ...] = (),
    wall_y: float | None = None,
    azimuth_step_deg: float = 0.2,
    seed: int = 0,
) -> np.ndarray:
    """A 32-beam scan (HDL-32E elevations) in the LiDAR frame, as ``(N, 4)`` float32.

    Ground: the plane ``z = slope * x`` (base frame); people: vertical cylinders; poles: 4 m
    cylinders of radius 0.08; wall: the plane ``y = wall_y``, 3 m high.
    """
    rng = np.random.default_rng(seed)
    elev = np.deg2rad(np.linspace(-30.67, 10.67, 32))
    azim = np.deg2rad(np.arange(0.0, 360.0, azimuth_step_deg))
    el, az = np.meshgrid(elev, azim, indexing="ij")
    d = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], -1).reshape(-1, 3)
    o = LIDAR_TO_BASE[:3, 3]
    best = np.full(len(d), np.inf)
    # Ground plane z = slope * x  →  o_z + t d_z = slope (o_x + t d_x).
    denom = d[:, 2] - slope * d[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (slope * o[0] - o[2]) / denom
    best = np.where((t > 0) & (t < 80), t, best)

    def cylinders(items: list[tuple[float, float]], r: float, h: float) -> None:
        nonlocal best
        for cx, cy in items:
            px, py = o[0] - cx, o[1] - cy
            a = d[:, 0] ** 2 + d[:, 1] ** 2
            b = 2 * (px * d[:, 0] + py * d[:, 1])
            c = px**2 + py**2 - r**2
            disc = b**2 - 4 * a * c
            with np.errstate(invalid="ignore", divide="ignore"):
                th = (-b - np.sqrt(disc)) / (2 * a)
            z = o[2] + th * d[:, 2]
            g = slope * cx
            hit = (disc > 0) & (th > 0) & (z >= g) & (z <= g + h)
            best = np.where(hit & (th < best), th, best)

    cylinders(people, radius, height)
    cylinders(list(poles), 0.08, 4.0)
    if wall_y is not None:
        with np.errstate(divide="ignore", invalid="ignore"):
            tw = (wall_y - o[1]) / d[:, 1]
            z = o[2] + tw * d[:, 2]
            x = o[0] + tw * d[:, 0]
            hit = (tw > 0) & (z >= slope * x) & (z <= slope * x + 3.0)
        best = np.where(hit & (tw < best), tw, best)
    ok = np.isfinite(best)
    rng_m = best[ok] + rng.normal(0, 0.01, ok.sum())
    xyz = d[ok] * rng_m[:, None]
    pts = np.column_stack([xyz, rng.random(len(xyz))]).astype(np.float32)
    return pts


PEOPLE = [
    (6.0, 2.0),
    (8.0, -3.0),
    (12.0, 0.5),
    (15.0, -1.0),
    (18.0, -5.0),
    (22.0, 2.0),
    (-7.0, 3.0),
    (3.0, -9.0),
    (10.0, 10.0),
    (20.0, -10.0),
]


def _nearest(found: np.ndarray, truth: list[tuple[float, float]]) -> np.ndarray:
    truth_arr = np.asarray(truth)
    if len(found) == 0:
        return np.full(len(truth_arr), np.inf)
    return np.linalg.norm(truth_arr[:, None] - found[None], axis=2).min(axis=1)


def test_ten_pedestrians_found_at_their_centres() -> None:
    pts = raycast(PEOPLE, poles=((9.0, 4.0), (14.0, -2.5)), wall_y=13.0)
    assert 35_000 < len(pts) < 60_000  # upward beams hit nothing but the wall
    scan = segment(pts, LIDAR_TO_BASE, LidarParams(), max_range=25.0)
    err = _nearest(scan.candidates.xy, PEOPLE)
    assert (err < 0.15).all(), err
    assert len(scan.candidates) == len(PEOPLE)  # no pole, wall or ground patch


def test_surface_correction_removes_the_near_surface_bias() -> None:
    pts = raycast(PEOPLE)
    raw = segment(pts, LIDAR_TO_BASE, LidarParams(surface_correction=False), max_range=25.0)
    round_body = LidarParams(body_depth_ratio=1.0)  # the cylinders here are round
    fixed = segment(pts, LIDAR_TO_BASE, round_body, max_range=25.0)
    default = segment(pts, LIDAR_TO_BASE, LidarParams(), max_range=25.0)
    raw_err = _nearest(raw.candidates.xy, PEOPLE)
    fixed_err = _nearest(fixed.candidates.xy, PEOPLE)
    default_err = _nearest(default.candidates.xy, PEOPLE)
    assert raw_err.mean() > 0.12  # centroid of the visible half-cylinder: π/4·R ≈ 0.17 m short
    assert fixed_err.mean() < 0.04
    # The default assumes a body shallower than wide (0.65): it undershoots round cylinders.
    assert fixed_err.mean() < default_err.mean() < 0.5 * raw_err.mean()


@pytest.mark.parametrize("slope", [0.06, -0.1])
def test_sloped_ground_is_removed(slope: float) -> None:
    pts = raycast(PEOPLE, slope=slope)
    scan = segment(pts, LIDAR_TO_BASE, LidarParams(), max_range=25.0)
    base = to_base(pts, LIDAR_TO_BASE)
    base = base[(np.abs(base[:, 0]) < 27) & (np.abs(base[:, 1]) < 27)]
    # Ground estimate follows the slope.
    g = ground_height(base, 27.0, 1.0, 0.3)
    on_ground = np.abs(base[:, 2] - slope * base[:, 0]) < 0.05
    assert np.abs(g[on_ground] - slope * base[on_ground, 0]).max() < 0.15
    err = _nearest(scan.candidates.xy, PEOPLE)
    assert (err < 0.2).all(), err
    assert len(scan.candidates) == len(PEOPLE)


def test_too_small_and_too_tall_objects_are_not_pedestrians() -> None:
    child_like = raycast([(8.0, 0.0)], height=0.8)  # below ped_min_height_m
    tall = raycast([(8.0, 0.0)], height=2.6)  # above ped_max_height_m
    wide = raycast([(8.0, 0.0)], radius=0.9)  # footprint 1.8 m
    for pts in (child_like, tall, wide):
        assert len(segment(pts, LIDAR_TO_BASE, LidarParams(), max_range=25.0).candidates) == 0


def test_range_limit_and_empty_scans() -> None:
    pts = raycast([(10.0, 0.0), (30.0, 0.0)])
    scan = segment(pts, LIDAR_TO_BASE, LidarParams(), max_range=25.0)
    assert len(scan.candidates) == 1 and scan.candidates.xy[0, 0] < 25.0
    empty = segment(np.zeros((0, 4), np.float32), LIDAR_TO_BASE, LidarParams(), 25.0)
    assert len(empty.candidates) == 0
