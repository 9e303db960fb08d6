"""Ego-motion compensation: histories in the frame of the vehicle at the last observation.

Positions of the tracks table are in the *moving* vehicle frame (x forward, y left), so a
pedestrian standing still "moves" with the vehicle's speed and turns with its yaw rate, and the
constant-velocity extrapolation of that relative motion is wrong whenever the vehicle turns or
changes speed. Here every history row is re-expressed in the vehicle frame of the last observed
row, using the ego speed and yaw rate of the rows (dead reckoning, ``dt = 1 / fps``): there a
static pedestrian is static. A prediction made in that frame is mapped back to the vehicle
frame of each future step with the vehicle's motion extrapolated from its last speed and yaw
rate (constant-velocity, constant-turn-rate ego: at run time the vehicle's future is unknown).

Rotations and translations are isometries, so a loss in the compensated frame equals the loss
on the vehicle-frame positions the study scores.

Sign conventions: ``ego_yaw_rate`` is positive turning left (counter-clockwise seen from above,
z up), ``ego_speed`` positive forward; missing values count as 0 (no compensation).
"""

from __future__ import annotations

import numpy as np

FRAMES = ("vehicle", "ego")


def history_poses(speed: np.ndarray, yaw_rate: np.ndarray, dt: float) -> np.ndarray:
    """Pose of the vehicle at each history row relative to the vehicle at the last row.

    Args:
        speed: ``(n, L)`` ego speed at each row (m/s).
        yaw_rate: ``(n, L)`` ego yaw rate at each row (rad/s).
        dt: Time between rows (s).

    Returns:
        ``(n, L, 3)``: ``x, y`` (m) and heading (rad) of row ``j``'s vehicle frame expressed in
        the last row's frame (the last row is ``(0, 0, 0)``). The step from row ``j`` to
        ``j + 1`` uses the speed and yaw rate of row ``j`` (midpoint heading).
    """
    n = speed.shape[0]
    step_turn = yaw_rate[:, :-1] * dt
    heading = np.concatenate([np.zeros((n, 1)), np.cumsum(step_turn, axis=1)], axis=1)
    mid = heading[:, :-1] + 0.5 * step_turn
    dist = speed[:, :-1] * dt
    px = np.concatenate([np.zeros((n, 1)), np.cumsum(dist * np.cos(mid), axis=1)], axis=1)
    py = np.concatenate([np.zeros((n, 1)), np.cumsum(dist * np.sin(mid), axis=1)], axis=1)
    # re-express relative to the last row
    dx, dy = px - px[:, -1:], py - py[:, -1:]
    th_last = heading[:, -1:]
    c, s = np.cos(th_last), np.sin(th_last)
    return np.stack([c * dx + s * dy, -s * dx + c * dy, heading - th_last], axis=-1)


def future_poses(speed: np.ndarray, yaw_rate: np.ndarray, t_pred: int, dt: float) -> np.ndarray:
    """Vehicle poses ``1..t_pred`` steps ahead, relative to now, at constant speed and yaw rate.

    Args:
        speed: ``(n,)`` ego speed now (m/s).
        yaw_rate: ``(n,)`` ego yaw rate now (rad/s).
        t_pred: Horizon (frames).
        dt: Time between frames (s).

    Returns:
        ``(n, t_pred, 3)`` poses ``x, y, heading``.
    """
    k = np.arange(t_pred)[None, :]
    w = yaw_rate[:, None]
    mid = w * (k + 0.5) * dt
    px = np.cumsum(speed[:, None] * dt * np.cos(mid), axis=1)
    py = np.cumsum(speed[:, None] * dt * np.sin(mid), axis=1)
    return np.stack([px, py, w * (k + 1) * dt], axis=-1)


def to_pose_frame(points: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Points ``(..., 2)`` given in the frames ``poses`` ``(..., 3)`` → the reference frame."""
    c, s = np.cos(poses[..., 2]), np.sin(poses[..., 2])
    x, y = points[..., 0], points[..., 1]
    return np.stack([poses[..., 0] + c * x - s * y, poses[..., 1] + s * x + c * y], axis=-1)


def from_pose_frame(points: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Points in the reference frame → the frames ``poses`` (inverse of :func:`to_pose_frame`)."""
    c, s = np.cos(poses[..., 2]), np.sin(poses[..., 2])
    dx, dy = points[..., 0] - poses[..., 0], points[..., 1] - poses[..., 1]
    return np.stack([c * dx + s * dy, -s * dx + c * dy], axis=-1)


def compensate_history(
    history: np.ndarray, lengths: np.ndarray, speed_col: int, yaw_col: int, dt: float
) -> np.ndarray:
    """Right-aligned padded histories with ``x, y`` moved into the last row's vehicle frame.

    Args:
        history: ``(n, L, c)`` histories (valid rows at the end, padding repeats the oldest).
        lengths: ``(n,)`` valid rows.
        speed_col: Column of the ego speed.
        yaw_col: Column of the ego yaw rate.
        dt: Time between rows (s).

    Returns:
        A copy with columns 0–1 compensated; padding rows repeat the oldest valid row again.
    """
    out = history.copy()
    if len(history) == 0:
        return out
    speed = np.nan_to_num(history[:, :, speed_col])
    yaw = np.nan_to_num(history[:, :, yaw_col])
    poses = history_poses(speed, yaw, dt)
    out[:, :, :2] = to_pose_frame(history[:, :, :2], poses)
    width = history.shape[1]
    oldest = width - lengths
    rows = np.maximum(np.arange(width)[None, :], oldest[:, None])
    out[:, :, :2] = np.take_along_axis(out[:, :, :2], rows[:, :, None], axis=1)
    return out


def last_ego(history: np.ndarray, speed_col: int, yaw_col: int) -> tuple[np.ndarray, np.ndarray]:
    """Ego speed and yaw rate of the last row of each history (missing → 0)."""
    last = history[:, -1]
    return np.nan_to_num(last[:, speed_col]), np.nan_to_num(last[:, yaw_col])
