"""Frames → pedestrian tracks: choose detectors, detect, fuse, track, emit the tracks table.

Detector choice (``ingest.detector``):

* ``auto`` (default): LiDAR clusters when a frame has a scan, fused with the recorded
  detections topic when the frame carries one; a frame without a scan uses the camera alone
  (recorded detections, else the ONNX model when ``onnx_model`` is set, else HOG).
* ``lidar``: LiDAR clusters only; the camera is ignored.
* ``hog`` / ``onnx`` / ``topic``: that 2D source, fused with the LiDAR when the frame has a scan,
  camera-only otherwise. Boxes *confirm* LiDAR candidates and *rescue* partial ones (sparse,
  far or partly hidden clusters the LiDAR alone would not report); a candidate the camera sees
  without a box on it is *not confirmed* (source ``"unboxed"``) unless its LiDAR probability is
  at least ``camera.confirm_above``: it may continue a pedestrian's track (without counting
  towards its confirmation), never start one, so clutter the camera never boxes (a trunk, a
  pillar) makes no track while a detector's missed box in one frame does not break a
  pedestrian's; a single frame's detections (:meth:`FramePerception.__call__`) leave it out.
  Candidates outside the camera's view are kept as ``"lidar"``.
* ``fusion``: like the above with the 2D source chosen as topic → onnx → HOG.

Each row's ``source`` says how that position was measured: ``"fusion"`` (box + LiDAR depth),
``"lidar"`` (LiDAR cluster alone), ``"camera"`` (box on the ground plane) or ``"coasted"``
(a short gap of the track filled with its prediction), ``"unboxed"`` (a LiDAR candidate in the
camera's view without a box, continuing a track; see above) or ``"partial"`` (a LiDAR cluster
below the pedestrian threshold that continues a confirmed track: :meth:`FramePerception.detect`
reports these *weak* detections beside the detections, and only the tracker uses them).
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
import pandas as pd

from prlp.bags.frames import SensorFrame
from prlp.config import IngestParams
from prlp.errors import BagError, ConfigError
from prlp.perception import detect2d, fusion, lidar
from prlp.perception.fusion import Detections
from prlp.perception.tracking import UNBOXED, PedestrianTracker, to_vehicle, to_world
from prlp.schema import empty, validate


class FramePerception:
    """Per-frame detection (no tracking) with the detectors chosen by ``params.detector``.

    Args:
        params: The ingest parameters.

    Attributes:
        seen_: Which inputs the frames carried so far: ``{"lidar", "image", "topic"}`` subset.
    """

    def __init__(self, params: IngestParams) -> None:
        self.params = params
        self.seen_: set[str] = set()
        self._hog: detect2d.HogDetector | None = None
        self._onnx: detect2d.OnnxDetector | None = None
        self._spacing: dict[bytes | None, float] = {}
        if params.detector == "onnx" and not params.onnx_model:
            raise ConfigError("ingest.detector is 'onnx' but ingest.onnx_model is not set")

    def __call__(self, frame: SensorFrame) -> Detections:
        """Detect the pedestrians of one frame (base frame positions).

        What one frame alone can claim: without ``"unboxed"`` candidates, which only continue
        a track (in a single frame each would start one).
        """
        dets = self.detect(frame)[0]
        keep = dets.source != UNBOXED
        return Detections(dets.xy[keep], dets.score[keep], dets.source[keep])

    def detect(self, frame: SensorFrame) -> tuple[Detections, np.ndarray]:
        """The detections of one frame and its weak detections (base frame positions).

        Weak detections are the scan's *partial* candidates (below the pedestrian threshold)
        that neither a camera box took nor lie within ``tracker.weak_gate_m`` of a detection:
        ``(W, 2)`` positions that may continue a confirmed track, never start one.
        """
        scan = self._segment(frame)
        dets = self._detections(frame, scan)
        if scan is None or len(scan.partial) == 0:
            return dets, np.zeros((0, 2))
        weak = scan.partial.xy
        if len(dets):
            gap = np.linalg.norm(weak[:, None, :] - dets.xy[None, :, :], axis=2).min(axis=1)
            weak = weak[gap > self.params.tracker.weak_gate_m]
        return dets, weak

    def _segment(self, frame: SensorFrame) -> lidar.LidarScan | None:
        """The frame's segmented scan (None without LiDAR)."""
        if frame.points is None:
            return None
        key = None if frame.lidar_to_base is None else frame.lidar_to_base.tobytes()
        scan = lidar.segment(
            frame.points,
            frame.lidar_to_base,
            self.params.lidar,
            self.params.max_range_m,
            spacing=self._spacing.get(key),
        )
        if np.isfinite(scan.spacing):  # a sensor property: measured once per mounting
            self._spacing[key] = scan.spacing
        return scan

    def _detections(self, frame: SensorFrame, scan: lidar.LidarScan | None) -> Detections:
        p = self.params
        has_lidar = frame.points is not None
        has_image = frame.image is not None and frame.camera is not None
        has_topic = frame.detections is not None and frame.camera is not None
        self.seen_.update(
            name
            for name, ok in (("lidar", has_lidar), ("image", has_image), ("topic", has_topic))
            if ok
        )
        boxes = self._boxes(frame, has_lidar, has_image, has_topic)
        if scan is None:
            if boxes is None or frame.camera is None:
                return Detections.empty()
            return fusion.camera_only(boxes, frame.camera, p.camera.ground_z_m, p.max_range_m)
        cands = scan.candidates
        lidar_only = Detections(cands.xy, cands.score, np.full(len(cands), "lidar", dtype=object))
        if boxes is None or frame.camera is None:
            return lidar_only
        fused, used = fusion.fuse(
            boxes,
            scan,
            frame.camera,
            min_box_points=p.camera.min_box_points,
            max_range=p.max_range_m,
        )
        keep = ~used
        source = lidar_only.source.copy()
        if p.camera.confirm_above <= 1.0 and len(cands):
            # A camera that sees a candidate and puts no box on it does not confirm it, unless
            # the LiDAR alone is sure enough (confirm_above): it may continue a track only.
            seen = fusion.in_view(cands.xy, scan.sensor_z - 1.0, frame.camera)
            source[seen & (cands.score < p.camera.confirm_above)] = UNBOXED
        rest = Detections(lidar_only.xy[keep], lidar_only.score[keep], source[keep])
        return Detections.concat([fused, rest])

    def _boxes(
        self, frame: SensorFrame, has_lidar: bool, has_image: bool, has_topic: bool
    ) -> np.ndarray | None:
        """2D boxes of the frame from the chosen source, or None when no 2D source applies."""
        p, cam = self.params, self.params.camera
        kind = p.detector
        if kind == "lidar":
            return None
        if kind == "auto":
            if has_topic:
                kind = "topic"
            elif has_lidar or not has_image:
                return None
            else:
                kind = "onnx" if p.onnx_model else "hog"
        if kind == "fusion":
            kind = "topic" if has_topic else ("onnx" if p.onnx_model else "hog")
        if kind == "topic":
            return (
                detect2d.filter_boxes(frame.detections, cam.min_score, cam.nms_iou)
                if has_topic
                else None
            )
        if not has_image:
            return None
        if kind == "onnx":
            if self._onnx is None:
                self._onnx = detect2d.OnnxDetector(
                    p.onnx_model or "",
                    cam.onnx_input_size,
                    cam.onnx_person_class,
                    cam.min_score,
                    cam.nms_iou,
                )
            return self._onnx(frame.image) if frame.image is not None else None
        if self._hog is None:
            self._hog = detect2d.HogDetector(
                cam.hog_scale,
                cam.hog_min_image_height,
                cam.min_score,
                cam.nms_iou,
                cam.hog_stride,
                cam.hog_hit_threshold,
            )
        return self._hog(frame.image) if frame.image is not None else None


def perceive(
    frames: Iterable[SensorFrame],
    params: IngestParams,
    *,
    scene: str,
    dataset: str = "bags",
) -> pd.DataFrame:
    """Detect and track the pedestrians of one drive.

    Args:
        frames: The drive's sensor frames in time order.
        params: The ingest parameters (detector, ranges, tracker).
        scene: Scene name (the bag id); track ids are ``f"{scene}:{n}"``.
        dataset: Dataset name of the rows.

    Returns:
        The validated tracks table (vehicle frame, one row per track and matched frame), or an
        empty tracks table when no pedestrian was tracked.

    Raises:
        BagError: No frames, or the frames carry neither LiDAR nor camera data, or the chosen
            detector's input is absent from every frame.
        ConfigError: ``detector`` is ``onnx`` without ``onnx_model``.
        InputError: The ONNX model file is missing or unloadable.
    """
    detect = FramePerception(params)
    tracker = PedestrianTracker(params.tracker)
    rows = []
    ego: dict[int, tuple[tuple[float, float, float], float | None, float | None]] = {}
    pose = (0.0, 0.0, 0.0)
    n_frames = 0
    for frame in frames:
        n_frames += 1
        if frame.ego is not None:
            pose = (frame.ego.x, frame.ego.y, frame.ego.yaw)
        ego[frame.index] = (
            pose,
            None if frame.ego is None else frame.ego.speed,
            None if frame.ego is None else frame.ego.yaw_rate,
        )
        dets, weak = detect.detect(frame)
        rows.extend(
            tracker.step(
                frame.index, frame.t, to_world(dets.xy, pose), dets.source, to_world(weak, pose)
            )
        )
    _check_inputs(detect.seen_, params.detector, n_frames, scene)
    if not rows:
        return empty("tracks")
    table = pd.DataFrame(rows)
    xy = np.empty((len(table), 2))
    frames_arr = table["frame"].to_numpy()
    world = table[["x", "y"]].to_numpy()
    for f in np.unique(frames_arr):
        sel = frames_arr == f
        xy[sel] = to_vehicle(world[sel], ego[int(f)][0])
    out = pd.DataFrame(
        {
            "dataset": dataset,
            "scene": scene,
            "track_id": [f"{scene}:{n}" for n in table["track"]],
            "frame": frames_arr,
            "t": table["t"].to_numpy(),
            "x": xy[:, 0],
            "y": xy[:, 1],
            "ego_speed": [ego[int(f)][1] for f in frames_arr],
            "ego_yaw_rate": [ego[int(f)][2] for f in frames_arr],
            "source": table["source"].to_numpy(),
        }
    )
    out = out.sort_values(["track_id", "frame"], kind="stable").reset_index(drop=True)
    return validate(out, "tracks", source=scene)


def _check_inputs(seen: set[str], detector: str, n_frames: int, scene: str) -> None:
    """Raise a BagError when the frames lack what the detector needs."""
    if n_frames == 0:
        raise BagError(f"{scene}: no sensor frames to perceive")
    if not seen:
        raise BagError(
            f"{scene}: no LiDAR or camera topic (frames carry no PointCloud2, Image or detections)"
        )
    needs = {
        "lidar": {"lidar"},
        "hog": {"image", "lidar"},
        "onnx": {"image", "lidar"},
        "topic": {"topic", "lidar"},
    }.get(detector)
    if detector == "lidar" and "lidar" not in seen:
        raise BagError(f"{scene}: detector 'lidar' but the frames carry no LiDAR topic")
    if needs and not (seen & needs):
        raise BagError(f"{scene}: detector {detector!r} has no input in the frames")
