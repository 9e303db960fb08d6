"""Tracking accuracy against ground truth (CLEAR-MOT figures) and 2D box recall/precision.

:func:`evaluate_tracks` follows the CLEAR-MOT protocol (as in ``motmetrics``): per frame,
predictions are matched to truth positions within ``max_distance`` — correspondences of the
previous frame are kept while still within the threshold, the rest by the Hungarian method on
distance. A truth object is *counted* when visible and within ``max_range`` of the vehicle;
a prediction matched to an uncounted truth (hidden, out of range) is neither a true nor a
false positive. An ID switch is a counted truth object matched to a different track than at
its previous match.

* recall = TP / GT, precision = TP / (TP + FP), MOTA = 1 − (FN + FP + IDSW) / GT,
* RMSE of position over the TP matches, ID switches per 1000 truth track-frames.

:func:`score_frame` scores the detections of one labelled KITTI object frame (no tracks):
labelled pedestrians within a range of the LiDAR and in the camera's view, KITTI's
``DontCare`` regions and ``Person_sitting`` ignored; :func:`summarise` pools frames.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd
from scipy.optimize import linear_sum_assignment

from prlp.perception.kitti_object import KittiFrame


def evaluate_tracks(
    pred: pd.DataFrame,
    truth: pd.DataFrame,
    *,
    max_distance: float = 0.75,
    max_range: float = 25.0,
    visibility_column: str = "visible",
    min_visibility: float = 0.5,
) -> dict[str, float]:
    """CLEAR-MOT figures of predicted tracks against truth tracks (both in the vehicle frame).

    Args:
        pred: Predicted tracks (``frame, track_id, x, y``).
        truth: Truth tracks (``frame, track_id, x, y`` and optionally ``visibility_column``
            or ``visibility``, bool or a 0–1 fraction; absent = all visible). The simulator's
            truth (:func:`prlp.sim.drive.truth_path`) has ``visible``.
        max_distance: Largest distance of a match (m).
        max_range: Truth beyond this distance from the vehicle is not counted (m).
        visibility_column: Column of ``truth`` saying whether the sensors can see the object.
        min_visibility: Truth with visibility below this is not counted.

    Returns:
        ``gt, tp, fp, fn, idsw, recall, precision, mota, rmse, idsw_per_1000, frames``.
    """
    truth = truth.copy()
    column = next((c for c in (visibility_column, "visibility") if c in truth.columns), None)
    vis = truth[column].astype(float).to_numpy() if column else np.ones(len(truth))
    rng = np.hypot(truth["x"].to_numpy(float), truth["y"].to_numpy(float))
    truth["_care"] = (vis >= min_visibility) & (rng <= max_range)
    pred_groups = {f: g for f, g in pred.groupby("frame")}
    last_match: dict[str, str] = {}  # truth id -> pred id at its last match
    prev_pairs: dict[str, str] = {}  # truth id -> pred id in the previous frame
    tp = fp = fn = idsw = 0
    sq_err = 0.0
    frames = sorted(set(truth["frame"]) | set(pred["frame"]))
    for f in frames:
        tg = truth[truth["frame"] == f]
        pg = pred_groups.get(f)
        t_ids = tg["track_id"].astype(str).to_numpy()
        t_xy = tg[["x", "y"]].to_numpy(float)
        care = tg["_care"].to_numpy(bool)
        if pg is None or len(pg) == 0:
            fn += int(care.sum())
            prev_pairs = {}
            continue
        p_ids = pg["track_id"].astype(str).to_numpy()
        p_xy = pg[["x", "y"]].to_numpy(float)
        dist = np.linalg.norm(t_xy[:, None, :] - p_xy[None, :, :], axis=2)
        pairs = _match(dist, t_ids, p_ids, prev_pairs, max_distance)
        matched_pred = {j for _, j in pairs}
        new_pairs = {}
        for i, j in pairs:
            new_pairs[t_ids[i]] = p_ids[j]
            if not care[i]:
                continue
            tp += 1
            sq_err += float(dist[i, j] ** 2)
            before = last_match.get(t_ids[i])
            if before is not None and before != p_ids[j]:
                idsw += 1
            last_match[t_ids[i]] = p_ids[j]
        matched_truth = {i for i, _ in pairs}
        fn += sum(1 for i in range(len(t_ids)) if care[i] and i not in matched_truth)
        fp += sum(1 for j in range(len(p_ids)) if j not in matched_pred)
        prev_pairs = new_pairs
    gt = tp + fn
    return {
        "gt": float(gt),
        "tp": float(tp),
        "fp": float(fp),
        "fn": float(fn),
        "idsw": float(idsw),
        "recall": tp / gt if gt else float("nan"),
        "precision": tp / (tp + fp) if tp + fp else float("nan"),
        "mota": 1.0 - (fn + fp + idsw) / gt if gt else float("nan"),
        "rmse": float(np.sqrt(sq_err / tp)) if tp else float("nan"),
        "idsw_per_1000": 1000.0 * idsw / gt if gt else float("nan"),
        "frames": float(len(frames)),
    }


def _match(
    dist: np.ndarray,
    t_ids: np.ndarray,
    p_ids: np.ndarray,
    prev: dict[str, str],
    max_distance: float,
) -> list[tuple[int, int]]:
    """Keep last frame's correspondences within the threshold, Hungarian for the rest."""
    pairs: list[tuple[int, int]] = []
    p_index = {pid: j for j, pid in enumerate(p_ids)}
    used_t, used_p = set(), set()
    for i, tid in enumerate(t_ids):
        j = p_index.get(prev.get(tid, ""))
        if j is not None and j not in used_p and dist[i, j] <= max_distance:
            pairs.append((i, j))
            used_t.add(i)
            used_p.add(j)
    rest_t = [i for i in range(len(t_ids)) if i not in used_t]
    rest_p = [j for j in range(len(p_ids)) if j not in used_p]
    if rest_t and rest_p:
        sub = dist[np.ix_(rest_t, rest_p)]
        rows, cols = linear_sum_assignment(np.where(sub <= max_distance, sub, 1e6))
        for r, c in zip(rows, cols, strict=True):
            if sub[r, c] <= max_distance:
                pairs.append((rest_t[r], rest_p[c]))
    return pairs


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pairwise IoU of boxes ``(N, >=4)`` and ``(M, >=4)`` given as ``x1, y1, x2, y2``."""
    a = np.asarray(a, float)[:, None, :4]
    b = np.asarray(b, float)[None, :, :4]
    iw = np.clip(np.minimum(a[..., 2], b[..., 2]) - np.maximum(a[..., 0], b[..., 0]), 0, None)
    ih = np.clip(np.minimum(a[..., 3], b[..., 3]) - np.maximum(a[..., 1], b[..., 1]), 0, None)
    inter = iw * ih
    area_a = (a[..., 2] - a[..., 0]) * (a[..., 3] - a[..., 1])
    area_b = (b[..., 2] - b[..., 0]) * (b[..., 3] - b[..., 1])
    return inter / np.maximum(area_a + area_b - inter, 1e-9)


def box_matches(pred: np.ndarray, truth: np.ndarray, min_iou: float = 0.5) -> int:
    """Number of one-to-one matches of predicted and truth boxes with IoU ≥ ``min_iou``."""
    if len(pred) == 0 or len(truth) == 0:
        return 0
    iou = box_iou(truth, pred)
    rows, cols = linear_sum_assignment(-iou)
    return int((iou[rows, cols] >= min_iou).sum())


def score_frame(
    det_xy: np.ndarray,
    frame: KittiFrame,
    *,
    max_range: float = 25.0,
    max_distance: float = 1.0,
    camera_view: bool = True,
    ignore_cyclists: bool = False,
) -> dict[str, Any]:
    """Detection figures of one labelled KITTI frame (KITTI's conventions, positions in 2-D).

    Counted: labelled pedestrians within ``max_range`` of the LiDAR (horizontal) and, when
    ``camera_view``, seen by the camera (labels exist only there). Detections are matched
    one-to-one to every person-like label (Hungarian, within ``max_distance``): a match to a
    counted pedestrian is a TP; a match to an uncounted one (beyond range, ``Person_sitting``,
    or a ``Cyclist`` when ``ignore_cyclists``) counts neither way; an unmatched detection in the
    counted region is a FP unless it projects into a ``DontCare`` box. A detection matched to a
    cyclist is a FP unless ``ignore_cyclists``.

    Returns:
        ``gt, tp, fp, fn, sq_err`` (sum of squared TP position errors, m²).
    """
    from prlp.perception.fusion import project
    from prlp.perception.kitti_object import in_camera_view

    sensor = frame.lidar_to_base[:2, 3]
    det = np.asarray(det_xy, dtype=np.float64).reshape(-1, 2)
    peds = [o for o in frame.objects if o.kind == "Pedestrian"]
    ignored = [o for o in frame.objects if o.kind == "Person_sitting"]
    if ignore_cyclists:
        ignored += [o for o in frame.objects if o.kind == "Cyclist"]
    t_xy = np.array([o.xy for o in peds + ignored]).reshape(-1, 2)
    care = np.zeros(len(t_xy), dtype=bool)
    if len(peds):
        p_xy = t_xy[: len(peds)]
        care[: len(peds)] = np.hypot(*(p_xy - sensor).T) <= max_range
        if camera_view:
            care[: len(peds)] &= in_camera_view(p_xy, frame.camera)
    d_rng = np.hypot(*(det - sensor).T) if len(det) else np.zeros(0)
    counted = d_rng <= max_range
    if camera_view and len(det):
        counted &= in_camera_view(det, frame.camera)
    tp = fp = 0
    sq = 0.0
    matched_det: set[int] = set()
    matched_truth: set[int] = set()
    if len(det) and len(t_xy):
        dist = np.linalg.norm(t_xy[:, None] - det[None], axis=2)
        rows, cols = linear_sum_assignment(np.where(dist <= max_distance, dist, 1e6))
        for i, j in zip(rows, cols, strict=True):
            if dist[i, j] > max_distance:
                continue
            matched_det.add(int(j))
            matched_truth.add(int(i))
            if care[i]:
                tp += 1
                sq += float(dist[i, j] ** 2)
    dontcare = np.array([o.box for o in frame.objects if o.kind == "DontCare"]).reshape(-1, 4)
    for j in range(len(det)):
        if j in matched_det or not counted[j]:
            continue
        if len(dontcare):
            uv, depth = project(np.r_[det[j], -0.4][None], frame.camera)
            u, v = uv[0]
            in_dc = (
                (u >= dontcare[:, 0])
                & (u <= dontcare[:, 2])
                & (v >= dontcare[:, 1] - 20)
                & (v <= dontcare[:, 3] + 20)
            )
            if depth[0] > 0 and in_dc.any():
                continue
        fp += 1
    gt = int(care.sum())
    fn = sum(1 for i in range(len(t_xy)) if care[i] and i not in matched_truth)
    return {"gt": gt, "tp": tp, "fp": fp, "fn": fn, "sq_err": sq}


def summarise(rows: list[dict[str, Any]]) -> dict[str, float]:
    """Pool per-frame counts (:func:`score_frame`) into recall, precision and RMSE."""
    tot = {k: float(sum(r[k] for r in rows)) for k in ("gt", "tp", "fp", "fn", "sq_err")}
    tp, gt, fp = tot["tp"], tot["gt"], tot["fp"]
    return {
        "frames": float(len(rows)),
        "gt": gt,
        "tp": tp,
        "fp": fp,
        "fn": tot["fn"],
        "recall": tp / gt if gt else float("nan"),
        "precision": tp / (tp + fp) if tp + fp else float("nan"),
        "rmse": float(np.sqrt(tot["sq_err"] / tp)) if tp else float("nan"),
    }
