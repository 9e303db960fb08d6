"""LiDAR pedestrian detection: the detector that wires ground, clusters, features, decision.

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
   given the scan's density), marked
   *occluded* when a nearer obstacle hides one of its flanks (:func:`occluded_sides`: the
   sliver of a person behind another need not be a whole body wide), and the **decision**
   (:func:`decide`) is the fitted logistic model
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

The steps live in their own modules: :mod:`~prlp.perception.ground` (1–3),
:mod:`~prlp.perception.scan_geometry` (density, azimuth step, highest beam),
:mod:`~prlp.perception.clusters` (4), :mod:`~prlp.perception.features`,
:mod:`~prlp.perception.occlusion` and :mod:`~prlp.perception.decision` (5); this module runs
them on one scan (:func:`segment`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from prlp.config import LidarParams
from prlp.perception.clusters import grid_components, small_components, split_groups
from prlp.perception.decision import Candidates, decide, min_points, no_candidates, rule_decision
from prlp.perception.features import (
    FEATURE_COLUMNS,
    Clusters,
    cluster_features,
    empty_columns,
)
from prlp.perception.ground import base_rows, ground_height, ground_xyz, to_base
from prlp.perception.occlusion import occluded_sides
from prlp.perception.scan_geometry import (
    azimuth_spacing,
    ceiling_slope,
    cluster_cell,
    scan_density,
)

__all__ = [
    "FEATURE_COLUMNS",
    "Candidates",
    "Clusters",
    "LidarScan",
    "azimuth_spacing",
    "cluster_cell",
    "cluster_features",
    "decide",
    "ground_height",
    "min_points",
    "rule_decision",
    "scan_density",
    "segment",
    "split_groups",
    "to_base",
]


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
    x, y, z = base_rows(points, lidar_to_base)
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
    ground = ground_xyz(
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
    grid_labels, labels, n_clusters = grid_components(ox, oy, extent, cell)
    # Only components small enough to be a person are described point by point (buildings,
    # cars and hedges hold most obstacle points and are dropped here, on the cell grid).
    limit = max(params.ped_max_footprint_m, params.split_max_footprint_m)
    small, wide = small_components(grid_labels, n_clusters, cell, limit, params.split_width_m)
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
    ceiling = ceiling_slope(x[::16], y[::16], z[::16], sensor3)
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
    clusters = _with_occlusion(
        clusters, labels[sub], sub_xy, (ox, oy), sensor3, spacing, params.ped_min_width_m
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


def _with_occlusion(
    clusters: Clusters,
    point_labels: np.ndarray,
    point_xy: np.ndarray,
    obstacle: tuple[np.ndarray, np.ndarray],
    sensor: np.ndarray,
    spacing: float,
    min_width: float,
) -> Clusters:
    """The clusters with their ``occluded`` column (:func:`occluded_sides`).

    Only clusters narrower than ``min_width`` are tested: the decision reads ``occluded`` only
    to excuse a body narrower than a whole one (:func:`decide`), so wider clusters keep 0 and a
    scan without narrow clusters skips the range image. Every second obstacle return of
    ``obstacle`` (x, y) maps the occluders: a surface that hides a body holds many returns, and
    half of them map it as well (at half the cost).
    """
    if len(clusters) == 0:
        return clusters
    narrow = np.flatnonzero(clusters.columns["width"] < min_width)
    occ = np.zeros(len(clusters))
    if len(narrow):
        row_of = np.full(int(max(point_labels.max(initial=0), clusters.ids.max())) + 1, -1)
        row_of[clusters.ids[narrow]] = np.arange(len(narrow))
        rows = row_of[point_labels]
        on = rows >= 0
        bin_rad = spacing if np.isfinite(spacing) and spacing > 0 else float(np.radians(0.2))
        ox, oy = obstacle
        occ[narrow] = occluded_sides(
            np.column_stack([ox[::2], oy[::2]]), point_xy[on], rows[on], len(narrow),
            sensor[:2], bin_rad=bin_rad,
        )  # fmt: skip
    return replace(clusters, columns={**clusters.columns, "occluded": occ})


def _empty_scan(sensor: np.ndarray) -> LidarScan:
    empty3 = np.zeros((0, 3), np.float32)
    empty = np.zeros(0, np.float32)
    labels = np.zeros(0, np.int32)
    none = no_candidates()
    clusters = Clusters(np.zeros(0, np.int32), np.zeros((0, 2)), empty_columns())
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
