"""Vectorised feature maths of paper section 2.1: relative velocity (eqs. 2–3) and TTC (eq. 4).

Pure NumPy, no table handling: the trajectory and risk modules call these on predicted
trajectories of any batch shape.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike


def relative_velocity(xy: np.ndarray, dt: float) -> np.ndarray:
    """Relative velocity by backward differences, zero on the first frame (eqs. 2–3).

    ``v(t) = (p(t) − p(t−1)) / dt`` along the time axis, ``v(1) = 0``.

    Args:
        xy: Positions, shape ``(..., T, 2)`` (m), time on the second-to-last axis.
        dt: Time between consecutive frames (s), > 0.

    Returns:
        Velocities of the same shape (m/s).

    Raises:
        ValueError: ``dt`` is not positive or the last axis is not of size 2.
    """
    if not dt > 0:
        raise ValueError(f"dt must be positive, got {dt}")
    xy = np.asarray(xy, dtype=float)
    if xy.ndim < 2 or xy.shape[-1] != 2:
        raise ValueError(f"xy must have shape (..., T, 2), got {xy.shape}")
    v = np.zeros_like(xy)
    v[..., 1:, :] = np.diff(xy, axis=-2) / dt
    return v


def time_to_collision(
    x: ArrayLike, y: ArrayLike, vx: ArrayLike, vy: ArrayLike, cap_s: float = 10.0
) -> np.ndarray:
    """Approximate time to collision (eq. 4), elementwise with broadcasting.

    ``TTC = |p| / c`` with the closing speed ``c = −v·p/|p|`` (the relative velocity projected
    on the direction towards the vehicle). When the pedestrian is not closing (``c ≤ 0``), or
    the TTC exceeds ``cap_s``, the TTC is ``cap_s``. A pedestrian at the origin has TTC 0.

    Args:
        x: Relative position along the vehicle's heading (m).
        y: Relative lateral position, left positive (m).
        vx: Relative velocity along x (m/s).
        vy: Relative velocity along y (m/s).
        cap_s: Time horizon and upper bound (s); the paper uses 10 s.

    Returns:
        TTC in seconds, in ``[0, cap_s]``, with the broadcast shape of the inputs.
    """
    x, y, vx, vy = (np.asarray(a, dtype=float) for a in (x, y, vx, vy))
    dist = np.hypot(x, y)
    # c·|p| = −v·p, so |p|/c = |p|²/(−v·p): no division by a zero distance.
    approach = -(vx * x + vy * y)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        ttc = np.where(approach > 0, dist**2 / approach, cap_s)
    ttc = np.where(dist == 0, 0.0, ttc)
    return np.minimum(ttc, cap_s)
