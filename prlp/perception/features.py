"""Shape features of LiDAR clusters (the inputs of the pedestrian decision).

Height, vertical extent and spread, width across the viewing ray, depth spread, thickness,
footprint, fill of the cluster's angular area given the scan's density, relative intensity and
headroom below the highest beam; and the surface-corrected body centre (see
:mod:`prlp.perception.lidar`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from prlp.config import LidarParams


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
            area), ``intensity_rel`` (mean intensity over the ground's median),
            ``headroom`` (see :func:`cluster_features`) and ``occluded`` (share of the two azimuth
            flanks hidden by a nearer obstacle, set by the detector:
            :func:`prlp.perception.occlusion.occluded_sides`).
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
        return Clusters(np.zeros(0, np.int32), np.zeros((0, 2)), empty_columns())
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
        "occluded": np.zeros(len(sel)),  # set by the detector (it has every obstacle point)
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
    "occluded",
)


def empty_columns() -> dict[str, np.ndarray]:
    """Empty feature columns (no plausible cluster)."""
    return {name: np.zeros(0) for name in FEATURE_COLUMNS}
