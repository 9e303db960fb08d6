"""LiDAR pedestrian detection: ground removal, BEV clustering and a pedestrian shape test.

The whole pipeline is grid-based numpy (no per-point Python), so a 60k-point scan takes a few
milliseconds:

1. transform the scan to the base frame and keep points between ``min_range_m`` of the sensor
   and ``max_range_m`` (+ a margin) of the vehicle;
2. **ground**: the lowest point of each ``ground_cell_m`` cell is the ground there, unless it
   departs by more than ``ground_max_step_m`` from the median of the lowest points of the
   occupied cells of its 5×5 neighbourhood (a cell hit only on a body or a car side, or a
   spurious return below the road), where that median is used instead (and where that
   neighbourhood is nearly empty, as in the shadow behind a car, the median over 15×15 m).
   This follows sloped and curved roads (the test is local, not a global plane);
3. **obstacles** are the points ``min_height_m``–``max_height_m`` above the local ground;
4. **clusters** are 8-connected components of the obstacle occupancy grid (``cluster_cell_m``);
5. a cluster is a **pedestrian** when its top is ``ped_min_height_m``–``ped_max_height_m`` above
   ground, its bottom at most ``ped_max_bottom_m``, its vertical extent at least
   ``ped_min_vertical_extent_m`` (not a slice of a car roof or a single ring), its footprint at
   most ``ped_max_footprint_m``, its width across the viewing ray (√12·σ of the points across the
   ray) ``ped_min_width_m``–``ped_max_width_m`` (not a pole, nor a sliver of a wall or car side
   seen at a grazing angle, nor the back of a car), its depth spread along the ray (σ) at most
   ``ped_max_depth_std_m`` (a body's visible surface is shallow; a car corner is not), its
   thickness (σ along its thinnest horizontal direction) at least ``ped_min_thickness_m`` when it
   is at least ``ped_flat_test_width_m`` wide (a body is curved, a wall or car face is flat; a
   narrow slice of either is flat) and it has enough points for its range (``min_points_at_10m`` ×
   (10 m / r)², floor 3).

The LiDAR sees only the near surface of a body, so the centroid of its points lies in front of
the body's centre: for a round cross-section of radius R sampled uniformly across the viewing
ray, the mean is π/4·R closer to the sensor; for an elliptical one (half-width R, half-depth
d) it is π/4·d. R is estimated from the spread of the points across the ray (uniform spread:
R = √3·σ), d = ``body_depth_ratio``·R, and the position is shifted back along the ray by π/4·d.
People are shallower than they are wide (chest depth ≈ 0.6–0.7 × shoulder width), hence the
default ratio 0.65; a round body (e.g. a cylinder model) has ratio 1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from prlp.config import LidarParams

_EIGHT = np.ones((3, 3), dtype=bool)


@dataclass(frozen=True)
class Candidates:
    """Pedestrian candidates of one scan (base frame).

    Attributes:
        xy: ``(K, 2)`` estimated body centres on the ground (m).
        score: ``(K,)`` confidence in [0, 1].
        cluster: ``(K,)`` cluster label of each candidate (index into :class:`LidarScan` labels).
    """

    xy: np.ndarray
    score: np.ndarray
    cluster: np.ndarray

    def __len__(self) -> int:
        return len(self.xy)


@dataclass(frozen=True)
class LidarScan:
    """The segmented scan: obstacle points with their cluster labels, and the candidates.

    Attributes:
        obstacles: ``(M, 3)`` non-ground points in range (base frame, float32).
        height: ``(M,)`` height of each obstacle point above the local ground (m).
        labels: ``(M,)`` cluster label of each obstacle point (1..n; 0 = unclustered).
        sensor_xy: LiDAR position in the base frame (m), origin of the viewing rays.
        ground_z: ``(M,)`` local ground height under each obstacle point (base frame z, m).
        candidates: The clusters that passed the pedestrian test.
        partial: Clusters that may be partly occluded people (see :func:`segment`); used only
            when a camera box confirms them.
    """

    obstacles: np.ndarray
    height: np.ndarray
    labels: np.ndarray
    sensor_xy: np.ndarray
    ground_z: np.ndarray
    candidates: Candidates
    partial: Candidates


def to_base(points: np.ndarray, lidar_to_base: np.ndarray | None) -> np.ndarray:
    """Transform LiDAR points ``(N, >=3)`` to the base frame; returns ``(N, 3)`` float32."""
    pts = np.asarray(points, dtype=np.float32)
    if lidar_to_base is None:
        return np.ascontiguousarray(pts[:, :3])
    tf = np.asarray(lidar_to_base, dtype=np.float32)
    out = np.empty((len(pts), 3), dtype=np.float32)
    # Column by column: avoids a slow small-matrix BLAS path on strided (N, 4) input.
    for i in range(3):
        out[:, i] = pts[:, 0] * tf[i, 0] + pts[:, 1] * tf[i, 1] + pts[:, 2] * tf[i, 2] + tf[i, 3]
    return out


def ground_height(
    xyz: np.ndarray, extent: float, cell: float, max_step: float, plane_tolerance: float = 0.5
) -> np.ndarray:
    """Local ground height under each point (base-frame z, m).

    Args:
        xyz: ``(N, 3)`` points, all with ``|x|, |y| < extent``.
        extent: Half-size of the square grid around the origin (m).
        cell: Grid cell size (m).
        max_step: A cell whose lowest point is more than this above or below the median of the
            lowest points of the occupied cells of its 5×5 neighbourhood is taken to have no
            (valid) ground return, and gets that median (m).
        plane_tolerance: The ground is never more than this above the robust lower plane
            fitted to the cell grounds (m).

    Returns:
        ``(N,)`` ground z under each point.
    """
    n = int(np.ceil(2 * extent / cell))
    ix = np.clip(((xyz[:, 0] + extent) / cell).astype(np.int32), 0, n - 1)
    iy = np.clip(((xyz[:, 1] + extent) / cell).astype(np.int32), 0, n - 1)
    flat = ix * n + iy
    lowest = np.full(n * n, np.inf, dtype=np.float32)
    np.minimum.at(lowest, flat, xyz[:, 2])
    grid = lowest.reshape(n, n)
    reference, support = _finite_median(grid, radius=2)
    # Where the 5×5 neighbourhood has too few occupied cells (the shadow behind a car, sparse
    # far rings), fall back to the median of the lowest points of the surrounding 15×15 m
    # (3×3 blocks of 5×5 cells).
    block = 5
    m = -(-n // block)
    padded = np.pad(grid, (0, m * block - n), constant_values=np.inf)
    coarse = padded.reshape(m, block, m, block).min(axis=(1, 3))
    coarse_ref, _ = _finite_median(coarse, radius=1)
    coarse_ref = np.repeat(np.repeat(coarse_ref, block, axis=0), block, axis=1)[:n, :n]
    reference = np.where(support >= 3, reference, coarse_ref)
    with np.errstate(invalid="ignore"):  # inf - inf in empty areas
        off = np.abs(grid - reference) > max_step
    ground = np.where(off & np.isfinite(reference), reference, grid)
    # Where everything around is object (a pedestrian seen above a car in front of a
    # building), the local minima are no ground: cap the ground at a robust plane + tolerance.
    plane = _lower_plane(ground, extent, cell)
    if plane is not None:
        ground = np.minimum(ground, plane + plane_tolerance)
    return ground.reshape(-1)[flat]


def _lower_plane(ground: np.ndarray, extent: float, cell: float) -> np.ndarray | None:
    """Plane ``z = a + b·x + c·y`` through the lower envelope of the cell grounds (or None).

    Least squares, refitted three times on the cells at most 0.2 m above the previous plane,
    so objects standing on the ground drop out.
    """
    n = ground.shape[0]
    centres = (np.arange(n) + 0.5) * cell - extent
    gx, gy = np.meshgrid(centres, centres, indexing="ij")
    finite = np.isfinite(ground)
    if finite.sum() < 10:
        return None
    a = np.column_stack([np.ones(int(finite.sum())), gx[finite], gy[finite]])
    z = ground[finite].astype(np.float64)
    keep = np.ones(len(z), dtype=bool)
    coef = np.zeros(3)
    for _ in range(4):
        if keep.sum() < 10:
            break
        ak = a[keep]
        coef = np.linalg.solve(ak.T @ ak + 1e-9 * np.eye(3), ak.T @ z[keep])  # normal equations
        keep = z - a @ coef < 0.2
    return (coef[0] + coef[1] * gx + coef[2] * gy).astype(np.float32)


def _finite_median(grid: np.ndarray, radius: int) -> tuple[np.ndarray, np.ndarray]:
    """Lower median of the finite cells in each ``(2r+1)²`` window, and their number.

    Returns:
        ``(median, count)``; the median is inf where no cell of the window is finite.
    """
    padded = np.pad(grid, radius, constant_values=np.inf)
    size = 2 * radius + 1
    windows = np.lib.stride_tricks.sliding_window_view(padded, (size, size))
    flat = np.sort(windows.reshape(grid.size, size * size), axis=1)
    finite = np.isfinite(flat).sum(axis=1)
    pick = np.maximum(finite - 1, 0) // 2
    median = flat[np.arange(grid.size), pick].reshape(grid.shape)
    return median, finite.reshape(grid.shape)


def min_points(range_m: np.ndarray, at_10m: float) -> np.ndarray:
    """Minimum point count of a pedestrian cluster at ``range_m`` (falls with range², floor 3)."""
    return np.maximum(3.0, at_10m * (10.0 / np.maximum(range_m, 1.0)) ** 2)


def segment(
    points: np.ndarray,
    lidar_to_base: np.ndarray | None,
    params: LidarParams,
    max_range: float,
) -> LidarScan:
    """Segment one scan and detect pedestrian candidates.

    Args:
        points: ``(N, >=3)`` LiDAR points in the LiDAR frame.
        lidar_to_base: 4×4 LiDAR → base transform (None = points already in the base frame).
        params: LiDAR detection parameters.
        max_range: Candidates farther than this from the base origin are dropped (m).

    Returns:
        The segmented scan with its candidates.
    """
    sensor = (
        np.zeros(3, np.float32)
        if lidar_to_base is None
        else np.asarray(lidar_to_base, np.float32)[:3, 3]
    )
    xyz = to_base(points, lidar_to_base)
    extent = max_range + 2.0
    x, y = xyz[:, 0], xyz[:, 1]
    d_sensor2 = (x - sensor[0]) ** 2 + (y - sensor[1]) ** 2
    # Comparisons are False for NaN, so non-finite points drop out here too.
    keep = (np.abs(x) < extent) & (np.abs(y) < extent) & (d_sensor2 > params.min_range_m**2)
    keep &= np.abs(xyz[:, 2]) < 1e3
    xyz = xyz[keep]
    if len(xyz) == 0:
        return _empty_scan(sensor)
    ground = ground_height(
        xyz, extent, params.ground_cell_m, params.ground_max_step_m, params.ground_plane_tolerance_m
    )
    height = xyz[:, 2] - ground
    obstacle = (height > params.min_height_m) & (height < params.max_height_m)
    obs, height, ground = xyz[obstacle], height[obstacle], ground[obstacle]
    if len(obs) == 0:
        return _empty_scan(sensor)

    cell = params.cluster_cell_m
    n = int(np.ceil(2 * extent / cell))
    ix = np.clip(((obs[:, 0] + extent) / cell).astype(np.int32), 0, n - 1)
    iy = np.clip(((obs[:, 1] + extent) / cell).astype(np.int32), 0, n - 1)
    occupied = np.zeros((n, n), dtype=bool)
    occupied[ix, iy] = True
    grid_labels, n_clusters = ndimage.label(occupied, structure=_EIGHT)
    labels = grid_labels[ix, iy].astype(np.int32)
    candidates, partial = _pedestrians(
        obs, height, labels, n_clusters, sensor[:2], params, max_range
    )
    return LidarScan(obs, height, labels, sensor[:2].copy(), ground, candidates, partial)


def _pedestrians(
    obs: np.ndarray,
    height: np.ndarray,
    labels: np.ndarray,
    n_clusters: int,
    sensor_xy: np.ndarray,
    params: LidarParams,
    max_range: float,
) -> tuple[Candidates, Candidates]:
    """Apply the pedestrian size/shape test to every cluster and place the survivors.

    Returns:
        ``(candidates, partial)``: clusters that pass every test, and clusters that fail only
        the tests an occlusion breaks (point count, top/bottom height, vertical extent) while
        being small, low enough and wide enough to be part of a person.
    """
    del n_clusters  # clusters are reduced in label order below
    order = np.argsort(labels, kind="stable")
    lab = labels[order]
    starts = np.flatnonzero(np.r_[True, lab[1:] != lab[:-1]])
    ids = lab[starts]
    count = np.diff(np.r_[starts, len(lab)]).astype(np.float64)
    x = obs[order, 0].astype(np.float64)
    y = obs[order, 1].astype(np.float64)
    h = height[order]
    top = np.maximum.reduceat(h, starts)
    bottom = np.minimum.reduceat(h, starts)
    footprint = np.maximum(
        np.maximum.reduceat(x, starts) - np.minimum.reduceat(x, starts),
        np.maximum.reduceat(y, starts) - np.minimum.reduceat(y, starts),
    )
    mx = np.add.reduceat(x, starts) / count
    my = np.add.reduceat(y, starts) / count
    rng = np.hypot(mx - sensor_xy[0], my - sensor_xy[1])
    plausible = (
        (count >= 3)
        & (top >= 0.5 * params.ped_min_height_m)
        & (top <= params.ped_max_height_m)
        & (footprint <= params.ped_max_footprint_m)
        & (np.hypot(mx, my) <= max_range + 1.0)
    )
    strong = (
        plausible
        & (count >= min_points(rng, params.min_points_at_10m))
        & (top >= params.ped_min_height_m)
        & (bottom <= params.ped_max_bottom_m)
        & (top - bottom >= params.ped_min_vertical_extent_m)
    )
    sel = np.flatnonzero(plausible)
    if len(sel) == 0:
        return _no_candidates(), _no_candidates()
    cnt = count[sel]
    sxx = np.add.reduceat(x * x, starts)[sel] / cnt - mx[sel] ** 2
    syy = np.add.reduceat(y * y, starts)[sel] / cnt - my[sel] ** 2
    sxy = np.add.reduceat(x * y, starts)[sel] / cnt - mx[sel] * my[sel]
    centre = np.column_stack([mx[sel], my[sel]])
    ray = centre - sensor_xy
    u = ray / np.maximum(np.linalg.norm(ray, axis=1, keepdims=True), 1e-6)
    # Spread across the viewing ray, along u_perp = (-uy, ux). A body is as wide as it is
    # deep, so it is wide across every ray; a slice of a wall or a car side seen at a
    # grazing angle is thin across the ray (its extent runs along it).
    var_lat = np.maximum(u[:, 1] ** 2 * sxx + u[:, 0] ** 2 * syy - 2 * u[:, 0] * u[:, 1] * sxy, 0)
    width = np.sqrt(12.0 * var_lat)
    # Spread along the ray: the visible surface of a body is shallow (σ ≈ 0.05–0.15 m);
    # a car corner or a wall seen edge-on runs along the ray.
    var_along = np.maximum(u[:, 0] ** 2 * sxx + u[:, 1] ** 2 * syy + 2 * u[:, 0] * u[:, 1] * sxy, 0)
    shallow = np.sqrt(var_along) <= params.ped_max_depth_std_m
    # Thickness: σ along the thinnest horizontal direction. The visible arc of a body as wide
    # as a person is curved (σ ≳ 0.04 m); a wall or car face is flat down to the range noise.
    # A narrow slice of a body (partly occluded) is flat too, so only wide clusters are tested.
    trace, det = sxx + syy, sxx * syy - sxy**2
    thinnest = np.sqrt(np.maximum(trace / 2 - np.sqrt(np.maximum(trace**2 / 4 - det, 0)), 0))
    curved = (thinnest >= params.ped_min_thickness_m) | (width < params.ped_flat_test_width_m)
    if params.surface_correction:
        radius = np.clip(np.sqrt(3.0 * var_lat), *params.body_radius_m)
        depth = params.body_depth_ratio * radius  # half-depth of the body along the ray
        centre = centre + u * (np.pi / 4.0 * depth)[:, None]
    in_range = np.hypot(centre[:, 0], centre[:, 1]) <= max_range
    expected = min_points(rng[sel], params.min_points_at_10m)
    shape = 1.0 - np.clip(np.abs(top[sel] - 1.7) / 1.0, 0.0, 0.8)
    score = np.clip(shape * np.sqrt(np.minimum(1.0, cnt / (3.0 * expected))), 0.05, 1.0)
    narrow = (width <= params.ped_max_width_m) & curved
    is_strong = strong[sel] & (width >= params.ped_min_width_m) & narrow & shallow & in_range
    is_partial = ~is_strong & (width >= 0.5 * params.ped_min_width_m) & narrow & shallow & in_range
    ids_sel = ids[sel].astype(np.int32)
    return (
        Candidates(centre[is_strong], score[is_strong], ids_sel[is_strong]),
        Candidates(centre[is_partial], 0.5 * score[is_partial], ids_sel[is_partial]),
    )


def _no_candidates() -> Candidates:
    return Candidates(np.zeros((0, 2)), np.zeros(0), np.zeros(0, dtype=np.int32))


def _empty_scan(sensor: np.ndarray) -> LidarScan:
    empty3 = np.zeros((0, 3), np.float32)
    empty = np.zeros(0, np.float32)
    labels = np.zeros(0, np.int32)
    none = _no_candidates()
    return LidarScan(empty3, empty, labels, sensor[:2].copy(), empty, none, none)
