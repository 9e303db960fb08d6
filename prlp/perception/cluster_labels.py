"""Labelling LiDAR clusters with ground-truth boxes (training and scoring the cluster decision).

A cluster is labelled by the share of its obstacle points inside the footprint of a truth box
(grown by ``margin`` on every side): ``1`` (pedestrian) when at least half of its points are in a
pedestrian's box, ``0`` (other) when at most a tenth are in any person-like box (pedestrian,
cyclist, person sitting) or when half are in a cyclist's box, and ``-1`` (ambiguous, left out)
otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from prlp.perception.lidar import LidarScan


@dataclass(frozen=True)
class TruthBoxes:
    """Footprints of truth objects in the base frame.

    Attributes:
        xy: ``(K, 2)`` centres (m).
        yaw: ``(K,)`` headings (rad).
        length: ``(K,)`` lengths along the heading (m).
        width: ``(K,)`` widths (m).
        kind: ``(K,)`` ``"pedestrian"``, ``"cyclist"`` or ``"person"`` (other person-like).
    """

    xy: np.ndarray
    yaw: np.ndarray
    length: np.ndarray
    width: np.ndarray
    kind: np.ndarray

    def __len__(self) -> int:
        return len(self.xy)


def inside(points_xy: np.ndarray, boxes: TruthBoxes, margin: float) -> np.ndarray:
    """``(N, K)`` whether each point lies in each box's footprint grown by ``margin``."""
    d = points_xy[:, None, :] - boxes.xy[None, :, :]
    c, s = np.cos(boxes.yaw)[None], np.sin(boxes.yaw)[None]
    along = c * d[..., 0] + s * d[..., 1]
    across = -s * d[..., 0] + c * d[..., 1]
    return (np.abs(along) <= boxes.length / 2 + margin) & (
        np.abs(across) <= boxes.width / 2 + margin
    )


def label_clusters(scan: LidarScan, boxes: TruthBoxes, margin: float = 0.2) -> np.ndarray:
    """``1`` / ``0`` / ``-1`` label of each row of ``scan.clusters`` (see the module docstring)."""
    ids = scan.clusters.ids
    out = np.zeros(len(ids), dtype=np.int8)
    if len(ids) == 0 or len(boxes) == 0:
        return out
    member = np.isin(scan.labels, ids)
    pts = scan.obstacles[member][:, :2].astype(np.float64)
    lab = scan.labels[member]
    hit = inside(pts, boxes, margin)
    row = {int(c): k for k, c in enumerate(ids)}
    r = np.fromiter((row[int(v)] for v in lab), dtype=np.int64, count=len(lab))
    total = np.bincount(r, minlength=len(ids)).astype(float)
    kinds = boxes.kind
    ped = np.bincount(r, weights=hit[:, kinds == "pedestrian"].any(axis=1), minlength=len(ids))
    cyc = np.bincount(r, weights=hit[:, kinds == "cyclist"].any(axis=1), minlength=len(ids))
    anyp = np.bincount(r, weights=hit.any(axis=1), minlength=len(ids))
    ped, cyc, anyp = ped / total, cyc / total, anyp / total
    out[:] = -1
    out[anyp <= 0.1] = 0
    out[cyc >= 0.5] = 0
    out[ped >= 0.5] = 1
    return out
