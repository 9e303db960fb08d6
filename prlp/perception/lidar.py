"""LiDAR pedestrian detection: ground removal, BEV clustering and a pedestrian decision.

The whole pipeline is grid-based numpy (no per-point Python): a 120k-point 64-beam scan takes
about 10 ms of one core.

1. transform the scan to the base frame and keep points between ``min_range_m`` of the sensor
   and ``max_range_m`` (+ a margin) of the vehicle; measure the scan's angular point density
   (:func:`scan_density`), which makes the rest independent of the sensor (16–128 beams);
2. **ground** (patch-wise): the lowest point of each ``ground_cell_m`` cell is the ground
   there, unless it departs by more than ``ground_max_step_m`` from the median of the lowest
   points of the occupied cells of its 5×5 neighbourhood (a cell hit only on a body or a car
   side, or a spurious return below the road), where that median is used instead (and where
   that neighbourhood is nearly empty, as in the shadow behind a car, the median over
   15×15 m), capped at a robust lower plane + ``ground_plane_tolerance_m``. This follows
   sloped and curved roads and kerbs (the test is local, not a global plane);
3. **obstacles** are the points ``min_height_m``–``max_height_m`` above the local ground;
4. **clusters** are 8-connected components of the obstacle occupancy grid, whose cell follows
   the sensor's measured azimuth step (:func:`azimuth_spacing`, :func:`cluster_cell`);
   components larger than a small group (buildings, cars) are dropped on the grid, and groups
   of 2–4 people walking side by side are split (:func:`split_groups`);
5. every plausible cluster is described by shape features (:func:`cluster_features`: height,
   extent, width across the ray, depth spread, thickness, footprint, fill of its angular area
   given the scan's density) and the **decision** (:func:`decide`) is the fitted logistic model
   shipped as JSON (:mod:`prlp.perception.classifier`, trained on real KITTI frames plus
   simulated 16/32/64/128-beam scans by :mod:`prlp.perception.train_classifier`), or the
   hand-set limits of :func:`rule_decision` with ``decision: rules``.

The LiDAR sees only the near surface of a body, so the centroid of its points lies in front of
the body's centre: for a round cross-section of radius R sampled uniformly across the viewing
ray, the mean is π/4·R closer to the sensor; for an elliptical one (half-width R, half-depth
d) it is π/4·d. R is estimated from the spread of the points across the ray (uniform spread:
R = √3·σ), d = ``body_depth_ratio``·R, and the position is shifted back along the ray by π/4·d.
People are shallower than they are wide (chest depth ≈ 0.6–0.7 × shoulder width), hence the
default ratio 0.65; a round body (e.g. a cylinder model) has ratio 1.
"""

from __future__ import annotations

import itertools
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
        partial: Clusters that may be partly occluded people (see :func:`decide`); used only
            when a camera box confirms them.
        clusters: Shape features of every plausible cluster (see :class:`Clusters`).
        density: Angular point density of the scan (points/deg², :func:`scan_density`).
        sensor_z: LiDAR height in the base frame (m).
        spacing: The scan's azimuth step (rad, :func:`azimuth_spacing`; NaN = unknown).
    """

    obstacles: np.ndarray
    height: np.ndarray
    labels: np.ndarray
    sensor_xy: np.ndarray
    ground_z: np.ndarray
    candidates: Candidates
    partial: Candidates
    clusters: Clusters
    density: float
    sensor_z: float = 0.0
    spacing: float = float("nan")


def to_base(points: np.ndarray, lidar_to_base: np.ndarray | None) -> np.ndarray:
    """Transform LiDAR points ``(N, >=3)`` to the base frame; returns ``(N, 3)`` float32."""
    pts = np.asarray(points, dtype=np.float32)
    if lidar_to_base is None:
        return np.ascontiguousarray(pts[:, :3])
    tf = np.asarray(lidar_to_base, dtype=np.float32)
    if pts.ndim == 2 and pts.shape[1] >= 4 and pts.flags.c_contiguous:
        # One float32 GEMM over all columns (extra columns times zero): ~2x faster than per-axis.
        rot = np.zeros((pts.shape[1], 3), dtype=np.float32)
        rot[:3] = tf[:3, :3].T
        out = pts @ rot
        out += tf[:3, 3]
        return out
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
    return _ground_xyz(xyz[:, 0], xyz[:, 1], xyz[:, 2], extent, cell, max_step, plane_tolerance)


def _ground_xyz(
    x: np.ndarray,
    y: np.ndarray,
    z: np.ndarray,
    extent: float,
    cell: float,
    max_step: float,
    plane_tolerance: float = 0.5,
) -> np.ndarray:
    """:func:`ground_height` on coordinate rows."""
    n = int(np.ceil(2 * extent / cell))
    ix = np.clip(((x + extent) * (1.0 / cell)).astype(np.int32), 0, n - 1)
    iy = np.clip(((y + extent) * (1.0 / cell)).astype(np.int32), 0, n - 1)
    flat = ix * n + iy
    lowest = np.full(n * n, np.inf, dtype=np.float32)
    np.minimum.at(lowest, flat, z.astype(np.float32, copy=False))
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


def scan_density(xyz: np.ndarray, sensor: np.ndarray, stride: int = 4) -> float:
    """Angular point density of a scan near the horizon (points per square degree).

    Counted in the elevation band −12°…−2° seen from the sensor (every automotive LiDAR covers
    it, and it hits the ground or objects within range), over the azimuth actually covered
    (occupied 1° bins, so a scan cropped to the camera view is not taken for a sparse one).
    It makes point counts comparable across sensors: 16, 32, 64 or 128 beams.
    """
    d = xyz[::stride] - sensor  # every 4th point is plenty for a density
    horiz = np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2)
    lo, hi = np.tan(np.radians(-12.0)), np.tan(np.radians(-2.0))
    band = (d[:, 2] >= lo * horiz) & (d[:, 2] < hi * horiz) & (horiz > 1.0)
    n_band = int(np.count_nonzero(band))
    if n_band * stride < 100:
        return float("nan")
    az = np.floor(np.degrees(np.arctan2(d[band, 1], d[band, 0]))).astype(np.int32) + 180
    covered = int(np.count_nonzero(np.bincount(az, minlength=361)))
    return float(stride * n_band / (max(covered, 1) * 10.0))


def azimuth_spacing(x: np.ndarray, y: np.ndarray, z: np.ndarray, sensor: np.ndarray) -> float:
    """Median azimuth step between neighbouring returns of one beam (rad), or NaN.

    Measured on the returns 3°–7° below the sensor (one or more beams of every sensor) within
    ±22° ahead, grouped by elevation in 0.1° bins (about one beam each) and sorted by azimuth
    within a bin. NaN (then the smallest cell is used) when too few returns are there.
    """
    dx = x - sensor[0]
    front = np.flatnonzero((dx > 1.0) & (np.abs(y - sensor[1]) < 0.4 * dx))  # ±22° ahead
    dx, dy, dz = dx[front], y[front] - sensor[1], z[front] - sensor[2]
    h2 = dx * dx + dy * dy
    lo, hi = np.tan(np.radians(-7.0)), np.tan(np.radians(-3.0))
    band = (dz < 0) & (dz * dz >= (hi * hi) * h2) & (dz * dz <= (lo * lo) * h2)
    if np.count_nonzero(band) < 50:
        return float("nan")
    bx, by = dx[band], dy[band]
    elev_bin = np.round(np.arctan(dz[band] / np.sqrt(h2[band])) / np.radians(0.1)).astype(np.int32)
    az = np.arctan2(by, bx)
    order = np.lexsort((az, elev_bin))
    step = np.diff(az[order])
    same = np.diff(elev_bin[order]) == 0
    step = step[same & (step > 1e-5)]
    return float(np.median(step)) if len(step) >= 25 else float("nan")


def cluster_cell(spacing: float, params: LidarParams) -> float:
    """BEV clustering cell of a scan: its azimuth point spacing at ``cluster_ref_range_m``.

    ``cluster_spacings`` azimuth steps (:func:`azimuth_spacing`) at the reference range,
    clipped to ``cluster_cell_m``…2 × ``cluster_cell_m``: people standing 0.3 m from a wall
    stay apart on a dense sensor, and the sparse far returns of one body on a coarse one stay
    together. (The vertical beam spacing makes no gaps in the bird's-eye view: it is not used.)
    """
    if not np.isfinite(spacing) or spacing <= 0:
        return params.cluster_cell_m
    width = params.cluster_spacings * spacing * params.cluster_ref_range_m
    return float(np.clip(width, params.cluster_cell_m, 2 * params.cluster_cell_m))


def segment(
    points: np.ndarray,
    lidar_to_base: np.ndarray | None,
    params: LidarParams,
    max_range: float,
    *,
    spacing: float | None = None,
) -> LidarScan:
    """Segment one scan and detect pedestrian candidates.

    Args:
        points: ``(N, >=3)`` LiDAR points in the LiDAR frame (a 4th column is intensity).
        lidar_to_base: 4×4 LiDAR → base transform (None = points already in the base frame).
        params: LiDAR detection parameters.
        max_range: Candidates farther than this from the base origin are dropped (m).
        spacing: The sensor's azimuth step (rad) when known (a property of the sensor: callers
            perceiving a stream measure it once, :attr:`LidarScan.spacing`); None = measure.

    Returns:
        The segmented scan with its candidates.
    """
    sensor3 = (
        np.zeros(3, np.float32)
        if lidar_to_base is None
        else np.asarray(lidar_to_base, np.float32)[:3, 3]
    )
    points = np.asarray(points)
    x, y, z = _base_rows(points, lidar_to_base)
    inten = (
        np.ascontiguousarray(points[:, 3], np.float32)
        if points.ndim == 2 and points.shape[1] >= 4
        else np.zeros(len(x), np.float32)
    )
    extent = max_range + 2.0
    # Comparisons are False for NaN, so non-finite points drop out here too.
    keep = (np.abs(x) < extent) & (np.abs(y) < extent) & (np.abs(z) < 1e3)
    keep &= (x - sensor3[0]) ** 2 + (y - sensor3[1]) ** 2 > params.min_range_m**2
    x, y, z, inten = x[keep], y[keep], z[keep], inten[keep]
    if len(x) == 0:
        return _empty_scan(sensor3)
    density = scan_density(np.column_stack([x[::4], y[::4], z[::4]]), sensor3, stride=1) * 4
    ground = _ground_xyz(
        x, y, z, extent, params.ground_cell_m, params.ground_max_step_m,
        params.ground_plane_tolerance_m,
    )  # fmt: skip
    height = z - ground
    obstacle = (height > params.min_height_m) & (height < params.max_height_m)
    ground_inten = inten[::8][~obstacle[::8]]
    ref_intensity = float(np.median(ground_inten)) if len(ground_inten) else 0.0
    ox, oy, oz = x[obstacle], y[obstacle], z[obstacle]
    height, ground, inten = height[obstacle], ground[obstacle], inten[obstacle]
    if len(ox) == 0:
        return _empty_scan(sensor3)

    if spacing is None:
        spacing = azimuth_spacing(x, y, z, sensor3)
    cell = cluster_cell(spacing, params)
    n = int(np.ceil(2 * extent / cell))
    ix = np.clip(((ox + extent) * (1.0 / cell)).astype(np.int32), 0, n - 1)
    iy = np.clip(((oy + extent) * (1.0 / cell)).astype(np.int32), 0, n - 1)
    occupied = np.zeros((n, n), dtype=bool)
    occupied[ix, iy] = True
    grid_labels, n_clusters = ndimage.label(occupied, structure=_EIGHT)
    labels = grid_labels[ix, iy]
    # Only components small enough to be a person are described point by point (buildings,
    # cars and hedges hold most obstacle points and are dropped here, on the cell grid).
    limit = max(params.ped_max_footprint_m, params.split_max_footprint_m)
    small, wide = _small_components(grid_labels, n_clusters, cell, limit, params.split_width_m)
    sub = np.flatnonzero(small[labels])
    labels = labels.astype(np.int32, copy=True)
    sub_xy = np.column_stack([ox[sub], oy[sub]])
    if params.split_width_m > 0 and len(sub):
        # Two or three people walking side by side make one component: split it.
        grp = np.flatnonzero(wide[labels[sub]])
        if len(grp):
            labels[sub[grp]] = split_groups(
                sub_xy[grp], height[sub[grp]], labels[sub[grp]], sensor3[:2], params,
                n_clusters + 1,
            )  # fmt: skip
    # The highest beam's slope: a cluster whose top reaches it may be cut by the field of view.
    ceiling = _ceiling_slope(x[::16], y[::16], z[::16], sensor3)
    clusters = cluster_features(
        sub_xy,
        height[sub],
        inten[sub],
        labels[sub],
        sensor3[:2],
        params,
        density,
        ref_intensity,
        ground=ground[sub],
        sensor_z=float(sensor3[2]),
        ceiling_slope=ceiling,
    )
    candidates, partial = decide(clusters, params, max_range)
    return LidarScan(
        np.column_stack([ox, oy, oz]),
        height,
        labels,
        sensor3[:2].copy(),
        ground,
        candidates,
        partial,
        clusters,
        density,
        float(sensor3[2]),
        spacing,
    )


def split_groups(
    xy: np.ndarray,
    height: np.ndarray,
    labels: np.ndarray,
    sensor_xy: np.ndarray,
    params: LidarParams,
    first: int,
) -> np.ndarray:
    """Split components wider than one person into ``k`` people by 2-D k-means.

    A component is a split candidate when its width across the viewing ray exceeds
    ``split_width_m`` or its footprint ``ped_max_footprint_m`` (up to
    ``split_max_footprint_m``); ``k`` = its size over ``split_person_m`` (2–4), seeded at
    quantiles along its principal axis, 5 Lloyd iterations. The split is kept only when the
    height profile dips between every two neighbours (the highest point within 8 cm of their
    boundary is at least ``split_dip_m`` below both tops): heads and shoulders stand out, the
    back of a car or a hedge does not. New labels start at ``first``.

    Returns:
        The labels with split components relabelled.
    """
    order = np.argsort(labels, kind="stable")
    lab = labels[order]
    starts = np.flatnonzero(np.r_[True, lab[1:] != lab[:-1]])
    ends = np.r_[starts[1:], len(lab)]
    count = (ends - starts).astype(np.float64)
    px, py = xy[order, 0].astype(np.float64), xy[order, 1].astype(np.float64)
    ph = height[order]
    mx, my = np.add.reduceat(px, starts) / count, np.add.reduceat(py, starts) / count
    sxx = np.add.reduceat(px * px, starts) / count - mx**2
    syy = np.add.reduceat(py * py, starts) / count - my**2
    sxy = np.add.reduceat(px * py, starts) / count - mx * my
    ray = np.column_stack([mx, my]) - sensor_xy
    u = ray / np.maximum(np.linalg.norm(ray, axis=1, keepdims=True), 1e-6)
    var_lat = np.maximum(u[:, 1] ** 2 * sxx + u[:, 0] ** 2 * syy - 2 * u[:, 0] * u[:, 1] * sxy, 0)
    width = np.sqrt(12.0 * var_lat)
    foot = np.maximum(
        np.maximum.reduceat(px, starts) - np.minimum.reduceat(px, starts),
        np.maximum.reduceat(py, starts) - np.minimum.reduceat(py, starts),
    )
    wide = (width > params.split_width_m) | (foot > params.ped_max_footprint_m)
    wide &= (foot <= params.split_max_footprint_m) & (count >= 2 * params.min_cluster_points)
    top = np.maximum.reduceat(ph, starts)
    wide &= (top >= params.ped_min_height_m) & (top <= params.ped_max_height_m + 0.3)
    out = lab.copy()
    nxt = first
    for c in np.flatnonzero(wide):
        a, b = starts[c], ends[c]
        pts = np.column_stack([px[a:b], py[a:b]])
        k = min(4, max(2, round(max(width[c], foot[c]) / params.split_person_m)))
        cov = np.array([[sxx[c], sxy[c]], [sxy[c], syy[c]]])
        axis = np.linalg.eigh(cov)[1][:, -1]
        t = (pts - pts.mean(axis=0)) @ axis
        centres = pts[np.argsort(t)[((np.arange(k) + 0.5) / k * len(t)).astype(int)]]
        fit = pts[:: max(1, len(pts) // 120)]  # ~120 points fit the centres
        for _ in range(5):
            member = _nearest(fit, centres)
            n_j = np.bincount(member, minlength=k)
            has = n_j > 0
            centres[has, 0] = np.bincount(member, fit[:, 0], k)[has] / n_j[has]
            centres[has, 1] = np.bincount(member, fit[:, 1], k)[has] / n_j[has]
        member = _nearest(pts, centres)
        if _dips(t, ph[a:b], member, (centres - pts.mean(axis=0)) @ axis, k, params.split_dip_m):
            out[a:b] = nxt + member
            nxt += k
    result = np.empty_like(labels)
    result[order] = out
    return result


def _nearest(pts: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """Index of the nearest centre of each point (2-D)."""
    d = (pts[:, None, 0] - centres[None, :, 0]) ** 2
    d += (pts[:, None, 1] - centres[None, :, 1]) ** 2
    return d.argmin(axis=1)


def _dips(
    t: np.ndarray, h: np.ndarray, member: np.ndarray, centre_t: np.ndarray, k: int, dip: float
) -> bool:
    """Whether the height profile along ``t`` dips by ``dip`` between every two neighbours."""
    rank = np.argsort(centre_t)
    tops = np.array([h[member == j].max() if (member == j).any() else -np.inf for j in range(k)])
    for left, right in itertools.pairwise(rank):
        mid = 0.5 * (centre_t[left] + centre_t[right])
        band = np.abs(t - mid) < 0.08
        boundary = h[band].max() if band.any() else 0.0  # a gap: no points between them
        if boundary > min(tops[left], tops[right]) - dip:
            return False
    return True


def _ceiling_slope(x: np.ndarray, y: np.ndarray, z: np.ndarray, sensor: np.ndarray) -> float:
    """Tangent of the highest beam's elevation (99.9th percentile of the returns' slopes)."""
    horiz = np.sqrt((x - sensor[0]) ** 2 + (y - sensor[1]) ** 2)
    far = horiz > 2.0
    if far.sum() < 50:
        return 1.0
    return float(np.percentile((z[far] - sensor[2]) / horiz[far], 99.9))


def _base_rows(
    points: np.ndarray, lidar_to_base: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Base-frame ``x, y, z`` of the points as three contiguous float32 rows."""
    pts = np.asarray(points, dtype=np.float32)
    if pts.ndim != 2 or len(pts) == 0:
        empty = np.zeros(0, np.float32)
        return empty, empty, empty
    if lidar_to_base is None:
        return (np.ascontiguousarray(pts[:, i]) for i in range(3))  # type: ignore[return-value]
    tf = np.asarray(lidar_to_base, dtype=np.float32)
    rot = np.zeros((3, pts.shape[1]), dtype=np.float32)
    rot[:, :3] = tf[:3, :3]
    rows = rot @ pts.T  # (3, N) C-contiguous: one float32 GEMM
    rows += tf[:3, 3:4]
    return rows[0], rows[1], rows[2]


def _small_components(
    grid_labels: np.ndarray, n_clusters: int, cell: float, max_footprint: float, wide: float
) -> tuple[np.ndarray, np.ndarray]:
    """``(n + 1,)`` masks over component labels from their grid bounding boxes.

    Returns:
        ``(small, wide)``: bounding box at most ``max_footprint`` + a cell; and, among those,
        at least ``wide`` − a cell in some direction (candidates for :func:`split_groups`).
    """
    size = np.zeros(n_clusters + 1)
    for k, box in enumerate(ndimage.find_objects(grid_labels), start=1):
        if box is not None:
            size[k] = max(box[0].stop - box[0].start, box[1].stop - box[1].start) * cell
    small = (size > 0) & (size <= max_footprint + 2 * cell)
    return small, small & (size >= wide - cell)


@dataclass(frozen=True)
class Clusters:
    """Per-cluster shape features of the *plausible* clusters of a scan (base frame).

    Plausible: at least 3 points, top between half ``ped_min_height_m`` and
    ``ped_max_height_m`` + 0.3 m, footprint at most ``ped_max_footprint_m``.

    Attributes:
        ids: Cluster label of each row (as in :attr:`LidarScan.labels`).
        centre: ``(K, 2)`` body centre estimate (surface-corrected when enabled).
        columns: Feature name → ``(K,)`` values: ``count``, ``range`` (from the sensor),
            ``top``, ``bottom``, ``extent`` (top − bottom), ``h_std``, ``width`` (√12·σ across
            the ray), ``depth_std`` (σ along the ray), ``thickness`` (σ along the thinnest
            horizontal direction), ``footprint`` (largest x/y extent), ``log_fill`` (log of
            the points over those the scan's angular density puts on the cluster's angular
            area), ``intensity_rel`` (mean intensity over the ground's median) and
            ``headroom`` (see :func:`cluster_features`).
    """

    ids: np.ndarray
    centre: np.ndarray
    columns: dict[str, np.ndarray]

    def __len__(self) -> int:
        return len(self.ids)


def cluster_features(
    obs: np.ndarray,
    height: np.ndarray,
    intensity: np.ndarray,
    labels: np.ndarray,
    sensor_xy: np.ndarray,
    params: LidarParams,
    density: float,
    ref_intensity: float,
    *,
    ground: np.ndarray | None = None,
    sensor_z: float = 0.0,
    ceiling_slope: float = 1.0,
) -> Clusters:
    """Shape features of every plausible cluster (see :class:`Clusters`), vectorised.

    ``ground`` (base-frame ground z under each point), ``sensor_z`` and ``ceiling_slope``
    (tangent of the highest beam) give ``headroom``: how far below the highest beam the
    cluster's top is (≤ 0: the object may be taller than it looks, as a pole near a sensor with
    a narrow vertical field of view).
    """
    order = np.argsort(labels, kind="stable")
    lab = labels[order]
    starts = np.flatnonzero(np.r_[True, lab[1:] != lab[:-1]])
    ids = lab[starts]
    count = np.diff(np.r_[starts, len(lab)]).astype(np.float64)
    x = obs[order, 0].astype(np.float64)
    y = obs[order, 1].astype(np.float64)
    h = height[order].astype(np.float64)
    top = np.maximum.reduceat(h, starts)
    bottom = np.minimum.reduceat(h, starts)
    footprint = np.maximum(
        np.maximum.reduceat(x, starts) - np.minimum.reduceat(x, starts),
        np.maximum.reduceat(y, starts) - np.minimum.reduceat(y, starts),
    )
    plausible = (
        (count >= 3)
        & (ids > 0)
        & (top >= 0.5 * params.ped_min_height_m)
        & (top <= params.ped_max_height_m + 0.3)
        & (footprint <= params.ped_max_footprint_m)
    )
    sel = np.flatnonzero(plausible)
    if len(sel) == 0:
        return Clusters(np.zeros(0, np.int32), np.zeros((0, 2)), _empty_columns())
    cnt = count[sel]
    mx = np.add.reduceat(x, starts)[sel] / cnt
    my = np.add.reduceat(y, starts)[sel] / cnt
    sxx = np.add.reduceat(x * x, starts)[sel] / cnt - mx**2
    syy = np.add.reduceat(y * y, starts)[sel] / cnt - my**2
    sxy = np.add.reduceat(x * y, starts)[sel] / cnt - mx * my
    mh = np.add.reduceat(h, starts)[sel] / cnt
    h_std = np.sqrt(np.maximum(np.add.reduceat(h * h, starts)[sel] / cnt - mh**2, 0))
    inten = np.add.reduceat(intensity[order].astype(np.float64), starts)[sel] / cnt
    g = ground[order].astype(np.float64) if ground is not None else np.zeros(len(order))
    ground_mean = np.add.reduceat(g, starts)[sel] / cnt
    centre = np.column_stack([mx, my])
    ray = centre - sensor_xy
    rng = np.maximum(np.linalg.norm(ray, axis=1), 1e-6)
    u = ray / rng[:, None]
    # Spread across the viewing ray, along u_perp = (-uy, ux): a body is wide across every
    # ray; a slice of a wall or a car side seen at a grazing angle is thin across it.
    var_lat = np.maximum(u[:, 1] ** 2 * sxx + u[:, 0] ** 2 * syy - 2 * u[:, 0] * u[:, 1] * sxy, 0)
    width = np.sqrt(12.0 * var_lat)
    var_along = np.maximum(u[:, 0] ** 2 * sxx + u[:, 1] ** 2 * syy + 2 * u[:, 0] * u[:, 1] * sxy, 0)
    trace, det = sxx + syy, sxx * syy - sxy**2
    thinnest = np.sqrt(np.maximum(trace / 2 - np.sqrt(np.maximum(trace**2 / 4 - det, 0)), 0))
    ext = top[sel] - bottom[sel]
    # Points the scan's angular density would put on the cluster's angular area.
    area_deg2 = (np.maximum(width, 0.1) / rng) * (np.maximum(ext, 0.1) / rng) * (180 / np.pi) ** 2
    dens = density if np.isfinite(density) and density > 0 else 1.0
    fill = cnt / np.maximum(dens * area_deg2, 1e-6)
    if params.surface_correction:
        radius = np.clip(np.sqrt(3.0 * var_lat), *params.body_radius_m)
        depth = params.body_depth_ratio * radius  # half-depth of the body along the ray
        centre = centre + u * (np.pi / 4.0 * depth)[:, None]
    columns = {
        "count": cnt,
        "range": rng,
        "top": top[sel],
        "bottom": bottom[sel],
        "extent": ext,
        "h_std": h_std,
        "width": width,
        "depth_std": np.sqrt(var_along),
        "thickness": thinnest,
        "footprint": footprint[sel],
        "log_fill": np.log(np.clip(fill, 1e-3, 1e3)),
        "intensity_rel": inten / max(ref_intensity, 1e-6) if ref_intensity > 0 else inten * 0,
        "headroom": np.clip(sensor_z + rng * ceiling_slope - (ground_mean + top[sel]), -1, 2),
    }
    return Clusters(ids[sel].astype(np.int32), centre, columns)


FEATURE_COLUMNS = (
    "count",
    "range",
    "top",
    "bottom",
    "extent",
    "h_std",
    "width",
    "depth_std",
    "thickness",
    "footprint",
    "log_fill",
    "intensity_rel",
    "headroom",
)


def _empty_columns() -> dict[str, np.ndarray]:
    return {name: np.zeros(0) for name in FEATURE_COLUMNS}


def decide(
    clusters: Clusters, params: LidarParams, max_range: float
) -> tuple[Candidates, Candidates]:
    """The pedestrian decision on the plausible clusters.

    ``params.decision == "model"``: the JSON logistic model (:mod:`prlp.perception.classifier`,
    ``params.classifier`` or the shipped file) gives each cluster a probability; a cluster
    with at least ``params.min_cluster_points`` points is a candidate at or above the model's
    threshold, its top ``ped_min_height_m``–``ped_max_height_m`` above the ground and its width
    across the ray at least ``ped_min_width_m``, a
    *partial* candidate (kept for the camera to confirm) at or above
    ``params.partial_threshold``. ``"rules"``: the hand-set size/shape limits of
    :func:`rule_decision`.

    Returns:
        ``(candidates, partial)``.
    """
    if len(clusters) == 0:
        return _no_candidates(), _no_candidates()
    col = clusters.columns
    in_range = np.hypot(clusters.centre[:, 0], clusters.centre[:, 1]) <= max_range
    if params.decision == "rules":
        is_strong, is_partial, score = rule_decision(clusters, params)
    else:
        from prlp.perception.classifier import load

        model = load(params.classifier)
        score = model.probability(col)
        # Physical envelope on top of the model: a whole body is 1.0-2.1 m tall and at least
        # 0.25 m wide across the ray (by default); a lower, narrower or partial one may still
        # be rescued by a camera box (partial).
        enough = col["count"] >= params.min_cluster_points
        body = (col["top"] >= params.ped_min_height_m) & (col["top"] <= params.ped_max_height_m)
        body &= col["width"] >= params.ped_min_width_m
        is_strong = enough & body & (score >= model.threshold)
        is_partial = ~is_strong & (score >= params.partial_threshold)
    is_strong &= in_range
    is_partial &= in_range
    return (
        Candidates(clusters.centre[is_strong], score[is_strong], clusters.ids[is_strong]),
        Candidates(clusters.centre[is_partial], score[is_partial], clusters.ids[is_partial]),
    )


def rule_decision(
    clusters: Clusters, params: LidarParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hand-set limits (the detector before the fitted model): ``(strong, partial, score)``.

    A pedestrian's top is ``ped_min_height_m``–``ped_max_height_m`` above ground, its bottom at
    most ``ped_max_bottom_m``, its vertical extent at least ``ped_min_vertical_extent_m``, its
    width across the ray ``ped_min_width_m``–``ped_max_width_m``, its depth σ at most
    ``ped_max_depth_std_m``, its thickness at least ``ped_min_thickness_m`` when it is at least
    ``ped_flat_test_width_m`` wide, and it has ``min_points_at_10m`` × (10 m / r)² points.
    """
    c = clusters.columns
    top, bottom, cnt, width = c["top"], c["bottom"], c["count"], c["width"]
    expected = min_points(c["range"], params.min_points_at_10m)
    strong = (
        (cnt >= expected)
        & (top >= params.ped_min_height_m)
        & (top <= params.ped_max_height_m)
        & (bottom <= params.ped_max_bottom_m)
        & (top - bottom >= params.ped_min_vertical_extent_m)
    )
    shallow = c["depth_std"] <= params.ped_max_depth_std_m
    curved = (c["thickness"] >= params.ped_min_thickness_m) | (width < params.ped_flat_test_width_m)
    narrow = (width <= params.ped_max_width_m) & curved & (top <= params.ped_max_height_m)
    is_strong = strong & (width >= params.ped_min_width_m) & narrow & shallow
    is_partial = ~is_strong & (width >= 0.5 * params.ped_min_width_m) & narrow & shallow
    shape = 1.0 - np.clip(np.abs(top - 1.7) / 1.0, 0.0, 0.8)
    score = np.clip(shape * np.sqrt(np.minimum(1.0, cnt / (3.0 * expected))), 0.05, 1.0)
    return is_strong, is_partial, np.where(is_strong, score, 0.5 * score)


def _no_candidates() -> Candidates:
    return Candidates(np.zeros((0, 2)), np.zeros(0), np.zeros(0, dtype=np.int32))


def _empty_scan(sensor: np.ndarray) -> LidarScan:
    empty3 = np.zeros((0, 3), np.float32)
    empty = np.zeros(0, np.float32)
    labels = np.zeros(0, np.int32)
    none = _no_candidates()
    clusters = Clusters(np.zeros(0, np.int32), np.zeros((0, 2)), _empty_columns())
    return LidarScan(
        empty3,
        empty,
        labels,
        sensor[:2].copy(),
        empty,
        none,
        none,
        clusters,
        float("nan"),
        float(sensor[2]),
    )
