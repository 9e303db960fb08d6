"""2D detection (ONNX model built here, HOG on a real frame) and camera–LiDAR fusion geometry."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from prlp.bags.frames import CameraModel, SensorFrame
from prlp.config import CameraParams, IngestParams
from prlp.errors import ConfigError, InputError
from prlp.perception import detect2d
from prlp.perception.fusion import camera_only, ground_point, project
from prlp.perception.pipeline import FramePerception, perceive

# Camera 1.5 m above the ground, 1.7 m ahead of the rear axle, looking forward, pitched 5° down.
PITCH = np.deg2rad(5.0)


def camera() -> CameraModel:
    # Optical axes in base coordinates: z_opt = forward (pitched down), x_opt = right, y_opt = down.
    fwd = np.array([np.cos(PITCH), 0.0, -np.sin(PITCH)])
    right = np.array([0.0, -1.0, 0.0])
    down = np.cross(fwd, right)
    tf = np.eye(4)
    tf[:3, :3] = np.column_stack([right, down, fwd])
    tf[:3, 3] = [1.7, 0.0, 1.5]
    k = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    return CameraModel(k=k, width=640, height=480, camera_to_base=tf)


def test_projection_and_ground_back_projection_are_inverse() -> None:
    cam = camera()
    ground = np.array([[8.0, 1.5, 0.0], [15.0, -3.0, 0.0], [4.0, 0.2, 0.0]])
    uv, depth = project(ground, cam)
    assert (depth > 0).all()
    back = ground_point(uv[:, 0], uv[:, 1], cam, ground_z=0.0)
    assert np.allclose(back, ground[:, :2], atol=1e-9)
    # A point straight ahead at camera height lies on the principal column, above the centre
    # row by the pitch.
    uv2, _ = project(np.array([[21.7, 0.0, 1.5]]), cam)
    assert uv2[0, 0] == pytest.approx(320.0)
    assert uv2[0, 1] == pytest.approx(240 - 500 * np.tan(PITCH), abs=1e-6)
    # Rays above the horizon never meet the ground.
    assert np.isnan(ground_point([320.0], [10.0], cam)).all()


def test_camera_only_places_box_bottoms_on_the_ground() -> None:
    cam = camera()
    feet = np.array([[10.0, 2.0, 0.0], [18.0, -1.0, 0.0]])
    uv, _ = project(feet, cam)
    boxes = np.column_stack([uv[:, 0] - 10, uv[:, 1] - 80, uv[:, 0] + 10, uv[:, 1], [0.9, 0.8]])
    det = camera_only(boxes, cam, ground_z=0.0, max_range=25.0)
    assert np.allclose(det.xy, feet[:, :2], atol=1e-6)
    assert list(det.source) == ["camera", "camera"]
    assert len(camera_only(boxes, cam, ground_z=0.0, max_range=12.0)) == 1


def test_recorded_boxes_without_lidar_give_camera_tracks() -> None:
    cam = camera()
    frames = []
    for k in range(8):
        foot = np.array([[12.0 - 0.1 * k, 1.0, 0.0]])
        uv, _ = project(foot, cam)
        box = np.array([[uv[0, 0] - 12, uv[0, 1] - 70, uv[0, 0] + 12, uv[0, 1], 0.9]])
        frames.append(SensorFrame(index=k, t=0.1 * k, stamp_ns=k, camera=cam, detections=box))
    out = perceive(frames, IngestParams(), scene="cam")
    assert set(out["source"]) == {"camera"} and out["track_id"].nunique() == 1
    assert np.allclose(out["x"].to_numpy(), 12.0 - 0.1 * out["frame"].to_numpy(), atol=0.05)


def _yolo_onnx(path: Path, layout: str, boxes: list[list[float]]) -> Path:
    """A constant-output ONNX 'detector' (its output ignores the image but depends on it)."""
    onnx = pytest.importorskip("onnx")
    from onnx import TensorProto, helper

    n = 200
    if layout == "v8":  # (1, 4 + C, N), C = 2 classes (person = 0)
        out = np.zeros((1, 6, n), np.float32)
        for i, (cx, cy, w, h, score) in enumerate(boxes):
            out[0, :, i] = [cx, cy, w, h, score, 0.01]
        out[0, 4, len(boxes)] = 0.0
    else:  # v5: (1, N, 5 + C)
        out = np.zeros((1, n, 7), np.float32)
        for i, (cx, cy, w, h, score) in enumerate(boxes):
            out[0, i] = [cx, cy, w, h, 1.0, score, 0.01]
    const = helper.make_tensor("c", TensorProto.FLOAT, out.shape, out.ravel().tolist())
    nodes = [
        helper.make_node("ReduceMean", ["images"], ["m"], keepdims=0),
        helper.make_node("Mul", ["m", "zero"], ["z"]),
        helper.make_node("Add", ["c", "z"], ["output0"]),
    ]
    graph = helper.make_graph(
        nodes,
        "tiny",
        [helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, 64, 64])],
        [helper.make_tensor_value_info("output0", TensorProto.FLOAT, list(out.shape))],
        initializer=[const, helper.make_tensor("zero", TensorProto.FLOAT, [], [0.0])],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    onnx.save(model, str(path))
    return path


@pytest.mark.parametrize("layout", ["v8", "v5"])
def test_onnx_detector_parses_yolo_outputs_and_undoes_the_letterbox(
    tmp_path: Path, layout: str
) -> None:
    # Model input 64×64; a 128×64 (w×h) image is letterboxed with gain 0.5 and 16 px top pad.
    model = _yolo_onnx(
        tmp_path / "tiny.onnx",
        layout,
        [[32, 32, 8, 20, 0.9], [10, 40, 4, 8, 0.2], [32.5, 32, 8, 20, 0.8]],
    )
    det = detect2d.OnnxDetector(model, min_score=0.3)
    assert det.input_hw == (64, 64)
    boxes = det(np.zeros((64, 128, 3), np.uint8))
    # The low-score box is dropped, the duplicate suppressed; coordinates back in image pixels.
    assert boxes.shape == (1, 5)
    assert np.allclose(boxes[0, :4], [56, 12, 72, 52], atol=1e-4)
    assert boxes[0, 4] == pytest.approx(0.9, abs=1e-6)


def test_onnx_path_in_the_pipeline_and_its_errors(tmp_path: Path) -> None:
    model = _yolo_onnx(tmp_path / "tiny.onnx", "v8", [[32, 40, 6, 16, 0.9]])
    cam = camera()
    frame = SensorFrame(
        index=0, t=0.0, stamp_ns=0, image=np.zeros((480, 640, 3), np.uint8), camera=cam
    )
    params = IngestParams(detector="onnx", onnx_model=str(model))
    det = FramePerception(params)(frame)
    assert len(det) == 1 and det.source[0] == "camera"
    # 640×480 → 64×48 (gain 0.1) + 8 px top pad: the box bottom (row 48) is image row 400.
    expected = ground_point([320.0], [400.0], cam)[0]
    assert np.allclose(det.xy[0], expected, atol=1e-3)
    with pytest.raises(ConfigError, match="onnx_model"):
        FramePerception(IngestParams(detector="onnx"))
    with pytest.raises(InputError, match="not found"):
        FramePerception(IngestParams(detector="onnx", onnx_model=str(tmp_path / "no.onnx")))(frame)
    (tmp_path / "bad.onnx").write_bytes(b"not a model")
    with pytest.raises(InputError, match="not a loadable ONNX model"):
        detect2d.OnnxDetector(tmp_path / "bad.onnx")


def test_nms_and_recorded_box_filtering() -> None:
    boxes = np.array(
        [
            [0, 0, 10, 20, 0.9],
            [1, 0, 11, 20, 0.8],
            [30, 0, 40, 20, 0.7],
            [50, 0, 40, 20, 0.9],
            [60, 0, 70, 20, 0.1],
        ]
    )
    kept = detect2d.filter_boxes(boxes, min_score=0.3, iou=0.5)
    assert kept[:, 0].tolist() == [0, 30]  # duplicate suppressed, inverted and weak dropped
    assert detect2d.filter_boxes(None, 0.3, 0.5).shape == (0, 5)


def test_hog_finds_people_on_a_real_street_frame(shared_data: Path) -> None:
    import cv2
    from conftest import shared_subdir

    from prlp.perception.evaluate import box_matches

    seq = shared_subdir(shared_data, "sensors/mot17-mini-boxmot") / "train/MOT17-05-FRCNN"
    image = cv2.imread(str(seq / "img1/000001.jpg"))
    gt = np.loadtxt(seq / "gt/gt.txt", delimiter=",")
    gt = gt[(gt[:, 0] == 1) & (gt[:, 6] == 1) & (gt[:, 7] == 1)]
    truth = np.column_stack([gt[:, 2], gt[:, 3], gt[:, 2] + gt[:, 4], gt[:, 3] + gt[:, 5]])
    cam = CameraParams()
    hog = detect2d.HogDetector(cam.hog_scale, 480, cam.min_score, cam.nms_iou)
    boxes = hog(image)
    hits = box_matches(boxes, truth, min_iou=0.4)
    assert hits >= 2 and hits / len(boxes) >= 0.5
