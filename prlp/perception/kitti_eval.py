"""Held-out detection figures on labelled KITTI object frames: LiDAR alone and fused.

Besides the labelled frames, the frames of the pedestrian-free KITTI raw drives
(:func:`prlp.perception.kitti_raw.negative_frames`) are scored: every detection on them in
the camera's view is a FP. ``pooled`` counts the labelled frames only (comparable across
versions), ``with_negatives`` all of them.

For each frame the LiDAR classifier is, with ``held_out`` (the default), refitted without that
frame (:func:`prlp.perception.train_classifier.held_out_fit` on the simulator plus the other
frames, threshold chosen without it; a negative drive is held out whole), so no figure is a
training-set figure. Each frame is then perceived by
:class:`prlp.perception.pipeline.FramePerception` twice: LiDAR only, and fused with the chosen
2-D detector (HOG by default; ONNX when ``onnx_model`` is set), and scored by
:func:`prlp.perception.evaluate.score_frame`.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from prlp.config import IngestParams
from prlp.perception.evaluate import score_frame, summarise
from prlp.perception.kitti_object import KittiFrame, find_scans, read_frame
from prlp.perception.pipeline import FramePerception


def evaluate_kitti(
    folder: Path,
    params: IngestParams,
    *,
    seed: int,
    modes: tuple[str, ...] = ("lidar", "fusion"),
    held_out: bool = True,
    max_range: float = 25.0,
    max_distance: float = 1.0,
    ignore_cyclists: bool = False,
    transform: Callable[[KittiFrame], KittiFrame] | None = None,
) -> dict[str, Any]:
    """Score detections on every labelled KITTI frame under ``folder``.

    Args:
        folder: Folder searched for labelled KITTI object frames.
        params: Ingest parameters (LiDAR, camera, detector settings).
        seed: Seed of the simulated training scans (held-out refits).
        modes: ``lidar`` (LiDAR only) and/or ``fusion`` (with ``params.detector`` when it is a
            2-D source, else HOG).
        held_out: Refit the classifier without each frame before scoring it.
        max_range: Counted pedestrians are within this of the LiDAR (m).
        max_distance: Largest distance of a match (m).
        ignore_cyclists: Count a detection on a cyclist neither way.
        transform: Applied to every real frame as read, the scored ones and the held-out
            classifiers' real training frames alike (``benchmarks/bench_perception_beams.py``
            thins the scans to fewer beams with it).

    Returns:
        ``{mode: {"pooled": {...}, "with_negatives": {...}, "frames": [...]}}`` plus
        ``"held_out"``, ``"max_range_m"``, ``"labelled_frames"`` and ``"negative_frames"`` (how
        many of each were scored).
    """
    from prlp.perception import kitti_raw
    from prlp.perception import train_classifier as tc

    scans = find_scans(folder)
    frames = [read_frame(s, image="fusion" in modes, root=folder) for s in scans]
    negatives = kitti_raw.negative_frames(folder, image="fusion" in modes)
    if transform is not None:
        frames, negatives = [transform(f) for f in frames], [transform(f) for f in negatives]
    lp = params.lidar
    out: dict[str, Any] = {
        "held_out": held_out,
        "max_range_m": max_range,
        "labelled_frames": len(frames),
        "negative_frames": len(negatives),
    }
    rows: dict[str, list[dict[str, Any]]] = {m: [] for m in modes}
    models: dict[str, Path] = {}
    with tempfile.TemporaryDirectory() as tmp:
        if held_out:
            sim = tc.sim_samples(seed, lp)
            reals = tc.prepare(frames + negatives, lp, max_range)
            validation = tc.sim_validation(seed, lp)
        for k, frame in enumerate(frames + negatives):
            p_lidar = lp
            if held_out:
                group = kitti_raw.holdout_group(frame.name)
                if group not in models:
                    model = tc.held_out_fit(sim, reals, lp, exclude=group, validation=validation)
                    models[group] = model.save(Path(tmp) / f"heldout{len(models)}.json")
                p_lidar = lp.model_copy(
                    update={"decision": "model", "classifier": str(models[group])}
                )
            for mode in modes:
                detector = "lidar"
                if mode == "fusion":
                    detector = params.detector if params.detector in ("hog", "onnx") else "hog"
                p = params.model_copy(
                    update={"lidar": p_lidar, "detector": detector, "max_range_m": max_range + 5}
                )
                dets = FramePerception(p)(frame.sensor_frame(k, with_image=mode == "fusion"))
                row = score_frame(
                    dets.xy,
                    frame,
                    max_range=max_range,
                    max_distance=max_distance,
                    ignore_cyclists=ignore_cyclists,
                )
                rows[mode].append({"name": frame.name, **row})
    labelled = {f.name for f in frames}
    for mode in modes:
        out[mode] = {
            "pooled": summarise([r for r in rows[mode] if r["name"] in labelled]),
            "with_negatives": summarise(rows[mode]),
            "frames": rows[mode],
        }
    return out
