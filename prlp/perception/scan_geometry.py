"""What a scan tells about its sensor: angular density, azimuth step, highest beam.

These make the detector independent of the sensor (16–128 beams, any mounting height): point
counts are compared with the scan's measured angular density, the clustering cell follows its
azimuth step, and a cluster reaching the highest beam may be cut by the field of view.
"""

from __future__ import annotations

import numpy as np

from prlp.config import LidarParams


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


def ceiling_slope(x: np.ndarray, y: np.ndarray, z: np.ndarray, sensor: np.ndarray) -> float:
    """Tangent of the highest beam's elevation (99.9th percentile of the returns' slopes).

    Measured on returns beyond 8 m when there are enough (else beyond 2 m): a real sensor's
    lasers sit a few centimetres off its nominal origin, which inflates the apparent elevation
    of near returns (KITTI's HDL-64E: about +8° within 8 m against +3.7° beyond).
    """
    horiz = np.sqrt((x - sensor[0]) ** 2 + (y - sensor[1]) ** 2)
    for near in (8.0, 2.0):
        far = horiz > near
        if far.sum() >= 50:
            return float(np.percentile((z[far] - sensor[2]) / horiz[far], 99.9))
    return 1.0


def ring_index(points: np.ndarray, wrap_rad: float = 1.0) -> np.ndarray:
    """Beam (ring) of every return of a scan stored ring after ring, from its azimuth wraps.

    A spinning LiDAR's scan stored in ring-major order (KITTI's ``.bin`` files) sweeps the
    azimuth once per ring, so a new ring starts wherever the azimuth jumps back, against the
    sweep's direction (the sign of most steps), by more than ``wrap_rad`` from one return to
    the next (a full turn, or the width of a scan cropped to the camera's view). It lets a
    benchmark thin a real 64-beam scan to a sparser sensor's (keep ``ring_index(p) % 2 == 0``
    for 32 beams). Not meaningful for clouds stored column by column or deduplicated.

    Args:
        points: ``(N, >=2)`` returns in scan order, ``x, y`` in the sensor frame.
        wrap_rad: Azimuth jump (rad) against the sweep that starts a new ring.

    Returns:
        ``(N,)`` ring index, 0 for the first ring, increasing along the scan.
    """
    points = np.asarray(points)
    step = np.diff(np.arctan2(points[:, 1], points[:, 0])) if len(points) else np.zeros(0)
    small = step[np.abs(step) < wrap_rad]
    sweep = -1.0 if len(small) and np.median(small) < 0 else 1.0
    starts = sweep * step < -wrap_rad
    return np.concatenate([[0], np.cumsum(starts)])[: len(points)].astype(np.int64)
