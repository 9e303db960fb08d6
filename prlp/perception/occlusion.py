"""Which clusters are partly hidden: a nearer obstacle right beside them in azimuth.

A person walking behind another (in a group, behind a pole or a parked car's corner) shows the
LiDAR only a sliver of their body: narrower across the ray than any whole person. Such a
cluster is *occluded* on a side when, within ``flank_m`` of its edge in azimuth, some obstacle
return is more than ``margin_m`` nearer to the sensor than the cluster: whatever lies behind
that return is hidden, so the body may extend there. The width a whole body needs is then not
required of it (:func:`prlp.perception.decision.decide`).
"""

from __future__ import annotations

import numpy as np


def occluded_sides(
    obstacle_xy: np.ndarray,
    cluster_xy: np.ndarray,
    cluster_row: np.ndarray,
    n_clusters: int,
    sensor_xy: np.ndarray,
    *,
    bin_rad: float,
    flank_m: float = 0.3,
    margin_m: float = 0.3,
) -> np.ndarray:
    """Share (0, ½ or 1) of the two azimuth flanks of each cluster hidden by nearer obstacles.

    Args:
        obstacle_xy: ``(M, 2)`` every obstacle point of the scan (base frame, m).
        cluster_xy: ``(P, 2)`` the points of the described clusters.
        cluster_row: ``(P,)`` row (0..n_clusters-1) of each of those points' cluster.
        n_clusters: Number of clusters.
        sensor_xy: The LiDAR's position (m).
        bin_rad: Azimuth bin of the range image (about the sensor's azimuth step, rad).
        flank_m: Width beside each edge of a cluster searched for a nearer obstacle (m).
        margin_m: How much nearer an obstacle must be to hide something (m).

    Returns:
        ``(n_clusters,)`` shares in {0, 0.5, 1}.
    """
    if n_clusters == 0 or len(obstacle_xy) == 0:
        return np.zeros(n_clusters)
    n_bins = max(int(np.ceil(2 * np.pi / bin_rad)), 8)
    step = 2 * np.pi / n_bins
    c = cluster_xy - sensor_xy
    caz = np.arctan2(c[:, 1], c[:, 0])
    count = np.bincount(cluster_row, minlength=n_clusters)
    rng = np.bincount(cluster_row, np.hypot(c[:, 0], c[:, 1]), n_clusters) / np.maximum(count, 1)
    # Range image: the nearest obstacle return per azimuth bin (only returns near enough to
    # hide some cluster matter).
    d = obstacle_xy - sensor_xy
    dist = np.hypot(d[:, 0], d[:, 1])
    near_enough = dist < rng.max() - margin_m
    d, dist = d[near_enough], dist[near_enough]
    b = np.minimum(((np.arctan2(d[:, 1], d[:, 0]) + np.pi) / step).astype(np.int64), n_bins - 1)
    nearest = np.full(n_bins, np.inf, dtype=dist.dtype)  # same dtype: the fast ufunc.at path
    np.minimum.at(nearest, b, dist)
    # Azimuths relative to the cluster's mean direction, so a cluster across ±π stays whole.
    mx = np.bincount(cluster_row, c[:, 0], n_clusters)
    my = np.bincount(cluster_row, c[:, 1], n_clusters)
    first = np.arctan2(my, mx)
    rel = np.angle(np.exp(1j * (caz - first[cluster_row])))
    lo = np.full(n_clusters, np.inf)
    hi = np.full(n_clusters, -np.inf)
    np.minimum.at(lo, cluster_row, rel)
    np.maximum.at(hi, cluster_row, rel)
    lo, hi = np.where(count > 0, lo, 0.0), np.where(count > 0, hi, 0.0)
    # Bins of the two flanks of every cluster, gathered into one (K, 2, W) index array.
    flank = flank_m / np.maximum(rng, 1.0)
    edges = np.stack([[first + hi, first + hi + flank], [first + lo - flank, first + lo]], axis=1)
    i0 = np.floor((edges[0] + np.pi) / step).astype(np.int64)  # (2, K)
    i1 = np.floor((edges[1] + np.pi) / step).astype(np.int64) + 1
    i0, i1 = i0.T, i1.T  # (K, 2)
    width = np.maximum(i1 - i0, 1)
    w = np.arange(int(width.max()))
    idx = (i0[:, :, None] + w) % n_bins
    valid = w < width[:, :, None]
    near = np.where(valid, nearest[idx], np.inf).min(axis=2)  # (K, 2)
    hidden = (near < (rng - margin_m)[:, None]) & (count > 0)[:, None]
    return hidden.sum(axis=1) / 2
