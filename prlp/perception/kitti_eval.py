"""Held-out detection figures on labelled KITTI object frames: LiDAR alone and fused.

For each frame the LiDAR classifier is, with ``held_out`` (the default), refitted without that
frame (:func:`prlp.perception.train_classifier.fit` on the simulator plus the other frames), so
no figure is a training-set figure. Each frame is then perceived by
:class:`prlp.perception.pipeline.FramePerception` twice: LiDAR only, and fused with the chosen
2-D detector (HOG by default; ONNX when ``onnx_model`` is set), and scored by
:func:`prlp.perception.evaluate.score_frame`.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

from prlp.config import IngestParams
from prlp.perception.evaluate import score_frame, summarise
from prlp.perception.kitti_object import find_scans, read_frame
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

    Returns:
        ``{mode: {"pooled": {...}, "frames": [...]}}`` plus ``"held_out"``.
    """
    from prlp.perception import train_classifier as tc

    scans = find_scans(folder)
    frames = [read_frame(s, image="fusion" in modes, root=folder) for s in scans]
    lp = params.lidar
    out: dict[str, Any] = {"held_out": held_out, "max_range_m": max_range}
    rows: dict[str, list[dict[str, Any]]] = {m: [] for m in modes}
    with tempfile.TemporaryDirectory() as tmp:
        if held_out:
            sim = tc.sim_samples(seed, lp)
            per = {f.name: tc.frame_samples(f, lp) for f in frames}
        for k, frame in enumerate(frames):
            p_lidar = lp
            if held_out:
                train = tc.Samples.concat([sim] + [s for n, s in per.items() if n != frame.name])
                path = tc.fit(train).save(Path(tmp) / f"heldout{k}.json")
                p_lidar = lp.model_copy(update={"decision": "model", "classifier": str(path)})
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
    for mode in modes:
        out[mode] = {"pooled": summarise(rows[mode]), "frames": rows[mode]}
    return out
