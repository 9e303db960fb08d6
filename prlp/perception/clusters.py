"""Range-adaptive BEV clustering of obstacle points, and the split of side-by-side groups.

Clusters are 8-connected components of the obstacle occupancy grid, whose cell follows the
sensor's measured azimuth step (:func:`prlp.perception.scan_geometry.cluster_cell`);
components larger than a small group (buildings, cars) are dropped on the grid, and groups of
2–4 people walking side by side are split (:func:`split_groups`).
"""

from __future__ import annotations

import itertools

import numpy as np
from scipy import ndimage

from prlp.config import LidarParams

_EIGHT = np.ones((3, 3), dtype=bool)


def grid_components(
    ox: np.ndarray, oy: np.ndarray, extent: float, cell: float
) -> tuple[np.ndarray, np.ndarray, int]:
    """8-connected components of the occupancy grid of the points ``(ox, oy)``.

    Args:
        ox: ``(M,)`` x of the obstacle points (m), ``|x| < extent``.
        oy: ``(M,)`` y of the obstacle points (m), ``|y| < extent``.
        extent: Half-size of the square grid around the origin (m).
        cell: Grid cell size (m).

    Returns:
        ``(grid_labels, labels, n_clusters)``: component label of each grid cell and of each
        point (1..n), and their number.
    """
    n = int(np.ceil(2 * extent / cell))
    ix = np.clip(((ox + extent) * (1.0 / cell)).astype(np.int32), 0, n - 1)
    iy = np.clip(((oy + extent) * (1.0 / cell)).astype(np.int32), 0, n - 1)
    occupied = np.zeros((n, n), dtype=bool)
    occupied[ix, iy] = True
    grid_labels, n_clusters = ndimage.label(occupied, structure=_EIGHT)
    return grid_labels, grid_labels[ix, iy], int(n_clusters)


def small_components(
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
