"""Camera–LiDAR fusion: projection, box–cluster association and camera-only ground-plane depth.

Geometry conventions: the camera optical frame has z forward, x right, y down; the base frame
x forward, y left, z up (origin rear-axle midpoint). ``CameraModel.camera_to_base`` maps the
first to the second.

Association of a 2D box with the LiDAR: the points of the person-like clusters of the scan are
projected into the image and vote for their cluster when inside a box. A box takes the pedestrian
candidate with most votes, or else a *partial* candidate (a cluster that an occlusion keeps from
passing every LiDAR test), each at most once → source ``"fusion"`` at the cluster's bias-corrected
position. A box with no such cluster is dropped (its points belong to an occluder or the
background: placing it at their depth makes false positives). Without LiDAR a box is placed where
the ray through its bottom centre meets the ground plane (source ``"camera"``): the bottom centre
is between the feet, i.e. the body centre on the ground.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from prlp.bags.frames import CameraModel
from prlp.perception.lidar import LidarScan


@dataclass(frozen=True)
class Detections:
    """Pedestrian detections of one frame in the base frame.

    Attributes:
        xy: ``(K, 2)`` positions (m, base frame).
        score: ``(K,)`` confidences.
        source: ``(K,)`` ``"fusion"``, ``"lidar"`` or ``"camera"`` per detection.
    """

    xy: np.ndarray
    score: np.ndarray
    source: np.ndarray

    def __len__(self) -> int:
        return len(self.xy)

    @staticmethod
    def empty() -> Detections:
        """No detections."""
        return Detections(np.zeros((0, 2)), np.zeros(0), np.zeros(0, dtype=object))

    @staticmethod
    def concat(parts: list[Detections]) -> Detections:
        """Stack several detection sets."""
        parts = [p for p in parts if len(p)]
        if not parts:
            return Detections.empty()
        return Detections(
            np.concatenate([p.xy for p in parts]),
            np.concatenate([p.score for p in parts]),
            np.concatenate([p.source for p in parts]),
        )


def project(points_base: np.ndarray, camera: CameraModel) -> tuple[np.ndarray, np.ndarray]:
    """Project base-frame points into the image.

    Args:
        points_base: ``(N, 3)`` points in the base frame.
        camera: The camera.

    Returns:
        ``(uv, depth)``: ``(N, 2)`` pixel coordinates and ``(N,)`` depth along the optical axis
        (m; ≤ 0 behind the camera, where ``uv`` is meaningless).
    """
    base_to_cam = np.linalg.inv(np.asarray(camera.camera_to_base, dtype=np.float64))
    p = np.asarray(points_base, dtype=np.float64)
    cam = p @ base_to_cam[:3, :3].T + base_to_cam[:3, 3]
    depth = cam[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        pix = cam @ np.asarray(camera.k, dtype=np.float64).T
        uv = pix[:, :2] / pix[:, 2:3]
    return uv, depth


def in_view(xy: np.ndarray, z: float, camera: CameraModel, margin_px: float = 0.0) -> np.ndarray:
    """Whether base-frame positions ``xy`` at height ``z`` project into the image."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    if len(xy) == 0:
        return np.zeros(0, dtype=bool)
    uv, depth = project(np.column_stack([xy, np.full(len(xy), z)]), camera)
    with np.errstate(invalid="ignore"):
        return (
            (depth > 0.5)
            & (uv[:, 0] >= -margin_px)
            & (uv[:, 0] < camera.width + margin_px)
            & (uv[:, 1] >= -margin_px)
            & (uv[:, 1] < camera.height + margin_px)
        )


def ground_point(
    u: np.ndarray, v: np.ndarray, camera: CameraModel, ground_z: float = 0.0
) -> np.ndarray:
    """Intersect the rays through pixels ``(u, v)`` with the ground plane ``z = ground_z``.

    Args:
        u: Pixel columns.
        v: Pixel rows.
        camera: The camera.
        ground_z: Height of the ground plane in the base frame (m).

    Returns:
        ``(N, 2)`` base-frame positions; NaN where the ray does not hit the ground ahead.
    """
    u = np.atleast_1d(np.asarray(u, dtype=np.float64))
    v = np.atleast_1d(np.asarray(v, dtype=np.float64))
    rays = np.linalg.solve(np.asarray(camera.k, np.float64), np.vstack([u, v, np.ones_like(u)]))
    tf = np.asarray(camera.camera_to_base, dtype=np.float64)
    d = (tf[:3, :3] @ rays).T
    origin = tf[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (ground_z - origin[2]) / d[:, 2]
    out = origin[:2] + s[:, None] * d[:, :2]
    out[~(s > 0)] = np.nan
    return out


def camera_only(
    boxes: np.ndarray, camera: CameraModel, ground_z: float, max_range: float
) -> Detections:
    """Place 2D boxes on the ground plane (no LiDAR): source ``"camera"``."""
    if len(boxes) == 0:
        return Detections.empty()
    u = 0.5 * (boxes[:, 0] + boxes[:, 2])
    xy = ground_point(u, boxes[:, 3], camera, ground_z)
    ok = np.isfinite(xy).all(axis=1) & (np.hypot(xy[:, 0], xy[:, 1]) <= max_range)
    return Detections(xy[ok], boxes[ok, 4], np.full(int(ok.sum()), "camera", dtype=object))


def fuse(
    boxes: np.ndarray,
    scan: LidarScan,
    camera: CameraModel,
    *,
    min_box_points: int,
    max_range: float,
) -> tuple[Detections, np.ndarray]:
    """Associate 2D boxes with the LiDAR clusters of the same instant.

    The obstacle points projecting into the central part of a box vote for their cluster. A box
    takes the pedestrian candidate with most votes, else the *partial* candidate (a cluster an
    occlusion keeps from passing every test) with most votes; each cluster is taken once,
    boxes with most votes first. A box with fewer than ``min_box_points`` votes for any such
    cluster is dropped: its points belong to an occluder, a wall or nothing.

    Args:
        boxes: ``(M, 5)`` ``x1, y1, x2, y2, score`` (pixels).
        scan: The segmented LiDAR scan.
        camera: The camera of the boxes.
        min_box_points: Fewest points of a cluster inside a box to associate them.
        max_range: Detections farther than this are dropped (m).

    Returns:
        ``(detections, used)``: the fused detections (source ``"fusion"``) and a boolean mask
        over ``scan.candidates`` of the candidates taken by a box.
    """
    strong, partial = scan.candidates, scan.partial
    n_strong = len(strong)
    used = np.zeros(n_strong, dtype=bool)
    pool = n_strong + len(partial)
    if len(boxes) == 0 or pool == 0:
        return Detections.empty(), used
    clusters = np.concatenate([strong.cluster, partial.cluster])
    member = np.isin(scan.labels, clusters)
    points = scan.obstacles[member]
    labels = scan.labels[member]
    uv, depth = project(points, camera)
    front = depth > 0.5
    uv, labels = uv[front], labels[front]
    column = {int(lab): k for k, lab in enumerate(clusters)}
    col = np.array([column[int(lab)] for lab in labels], dtype=int) if len(labels) else labels
    votes = np.zeros((len(boxes), pool))
    for b, (x1, y1, x2, y2, _score) in enumerate(boxes):
        inset = 0.15 * (x2 - x1)  # boxes are wider than the body: use their central part
        margin = 0.05 * (y2 - y1)  # a ring at head height may graze the top edge
        inside = (
            (uv[:, 0] >= x1 + inset)
            & (uv[:, 0] <= x2 - inset)
            & (uv[:, 1] >= y1 - margin)
            & (uv[:, 1] <= y2 + margin)
        )
        votes[b] = np.bincount(col[inside], minlength=pool)
    xy, score = [], []
    taken = np.zeros(pool, dtype=bool)
    for b in np.argsort(-votes.max(axis=1), kind="stable"):
        row = np.where(taken | (votes[b] < min_box_points), 0, votes[b])
        if row.max() <= 0:
            continue
        k = (
            int(np.argmax(row[:n_strong]))
            if row[:n_strong].max(initial=0) > 0
            else n_strong + int(np.argmax(row[n_strong:]))
        )
        taken[k] = True
        if k < n_strong:
            used[k] = True
            xy.append(strong.xy[k])
            score.append(max(float(boxes[b, 4]), float(strong.score[k])))
        else:
            xy.append(partial.xy[k - n_strong])
            score.append(float(boxes[b, 4]) * float(partial.score[k - n_strong]))
    if not xy:
        return Detections.empty(), used
    xy_arr = np.asarray(xy, dtype=np.float64)
    ok = np.hypot(xy_arr[:, 0], xy_arr[:, 1]) <= max_range
    det = Detections(xy_arr[ok], np.asarray(score)[ok], np.full(int(ok.sum()), "fusion", object))
    return det, used
