"""Ground removal of a LiDAR scan: base-frame transform and the patch-wise local ground.

The lowest point of each ``cell`` of a bird's-eye grid is the ground there, unless it departs
by more than ``max_step`` from the median of the lowest points of the occupied cells of its 5×5
neighbourhood (a cell hit only on a body or a car side, or a spurious return below the road),
where that median is used instead (and where that neighbourhood is nearly empty, as in the
shadow behind a car, the median over 15×15 m), capped at a robust lower plane +
``plane_tolerance``. This follows sloped and curved roads and kerbs (the test is local, not a
global plane).
"""

from __future__ import annotations

import numpy as np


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


def base_rows(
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
    return ground_xyz(xyz[:, 0], xyz[:, 1], xyz[:, 2], extent, cell, max_step, plane_tolerance)


def ground_xyz(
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
