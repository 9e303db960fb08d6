"""2D pedestrian detectors: OpenCV HOG (default), a user-supplied ONNX model, or recorded boxes.

Every detector maps a BGR ``uint8`` image to an ``(M, 5)`` float array ``x1, y1, x2, y2, score``
in pixels of that image.

* :class:`HogDetector` — ``cv2.HOGDescriptor_getDefaultPeopleDetector``: the only pedestrian
  detector shipped inside a package. Images lower than ``min_image_height`` are upscaled first
  (it misses people under ~100 px), and its 64×128 windows are shrunk to the body (16 px margin
  on every side of the window, i.e. the central 50 % × 75 %).
* :class:`OnnxDetector` — any YOLO-style ONNX file (nothing is downloaded). The image is
  letterboxed to the model's square input (RGB, 0–1, NCHW float32). Output layouts parsed:

  - ``(1, N, 5 + C)``: YOLOv5/v7 rows ``cx, cy, w, h, objectness, class scores...``;
  - ``(1, 4 + C, N)``: YOLOv8/v11 channels-first ``cx, cy, w, h, class scores...`` without
    objectness;
  - ``(1, N, 6)`` / ``(N, 6)``: post-NMS rows ``x1, y1, x2, y2, score, class`` (e.g. YOLOv10,
    or models exported with NMS).

  An output with fewer rows than columns (``4 + C < N``, true of every real model) is read as
  channels-first (v8); otherwise as rows. With 6 values per row the post-NMS form is assumed,
  with ``5 + C`` the v5 form. Only ``person_class`` is kept; boxes are mapped back through the
  letterbox and non-maximum suppressed.
* recorded detections (the bag's detections topic) are already boxes: see
  :func:`filter_boxes`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

import numpy as np

from prlp.errors import InputError, located

#: HOG window and the margin around the body inside it (OpenCV's default people detector).
HOG_WINDOW = (64, 128)
HOG_MARGIN = 16


class Detector2D(Protocol):
    """Anything that maps a BGR image to ``(M, 5)`` boxes ``x1, y1, x2, y2, score``."""

    def __call__(self, image: np.ndarray) -> np.ndarray:
        """Detect pedestrians in one image."""
        ...


def nms(boxes: np.ndarray, iou: float) -> np.ndarray:
    """Greedy non-maximum suppression of ``(M, 5)`` boxes; returns the kept boxes, best first."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 5)
    order = np.argsort(-boxes[:, 4], kind="stable")
    boxes = boxes[order]
    area = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
    keep: list[int] = []
    alive = np.ones(len(boxes), dtype=bool)
    for i in range(len(boxes)):
        if not alive[i]:
            continue
        keep.append(i)
        iw = np.minimum(boxes[i, 2], boxes[:, 2]) - np.maximum(boxes[i, 0], boxes[:, 0])
        ih = np.minimum(boxes[i, 3], boxes[:, 3]) - np.maximum(boxes[i, 1], boxes[:, 1])
        inter = np.clip(iw, 0, None) * np.clip(ih, 0, None)
        overlap = inter / np.maximum(area[i] + area - inter, 1e-9)
        alive &= overlap <= iou
    return boxes[keep]


def filter_boxes(boxes: np.ndarray | None, min_score: float, iou: float) -> np.ndarray:
    """Score threshold and NMS of recorded boxes; ``None`` → no boxes."""
    if boxes is None or len(boxes) == 0:
        return np.zeros((0, 5))
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 5)
    boxes = boxes[
        (boxes[:, 4] >= min_score) & (boxes[:, 2] > boxes[:, 0]) & (boxes[:, 3] > boxes[:, 1])
    ]
    return nms(boxes, iou)


class HogDetector:
    """OpenCV's HOG + linear SVM people detector.

    Args:
        scale: Pyramid scale step of ``detectMultiScale`` (1.05 finds more, 1.2 is 4× faster).
        min_image_height: Images lower than this are upscaled to it first (px).
        min_score: Minimum SVM margin of a kept window (after grouping).
        nms_iou: IoU of the final non-maximum suppression.
        stride: Window stride (px); 4 finds more than 8 at 4× the cost.
        hit_threshold: SVM margin of a window to be a hit before grouping (OpenCV default 0).
    """

    def __init__(
        self,
        scale: float = 1.05,
        min_image_height: int = 720,
        min_score: float = 0.3,
        nms_iou: float = 0.5,
        stride: int = 8,
        hit_threshold: float = 0.0,
    ) -> None:
        import cv2

        self.stride = stride
        self.hit_threshold = hit_threshold
        self.scale = scale
        self.min_image_height = min_image_height
        self.min_score = min_score
        self.nms_iou = nms_iou
        self._hog = cv2.HOGDescriptor()
        self._hog.setSVMDetector(cv2.HOGDescriptor_getDefaultPeopleDetector())  # type: ignore[attr-defined]

    def __call__(self, image: np.ndarray) -> np.ndarray:
        """Detect pedestrians; boxes are in the input image's pixels, shrunk to the body."""
        import cv2

        factor = max(1.0, self.min_image_height / image.shape[0])
        work = (
            image
            if factor == 1.0
            else cv2.resize(image, None, fx=factor, fy=factor, interpolation=cv2.INTER_LINEAR)
        )
        rects, weights = self._hog.detectMultiScale(
            work,
            hitThreshold=self.hit_threshold,
            winStride=(self.stride, self.stride),
            padding=(8, 8),
            scale=self.scale,
        )
        if len(rects) == 0:
            return np.zeros((0, 5))
        r: np.ndarray = np.asarray(rects, dtype=np.float64).reshape(-1, 4)
        w_frac = HOG_MARGIN / HOG_WINDOW[0]
        h_frac = HOG_MARGIN / HOG_WINDOW[1]
        x1 = r[:, 0] + r[:, 2] * w_frac
        x2 = r[:, 0] + r[:, 2] * (1 - w_frac)
        y1 = r[:, 1] + r[:, 3] * h_frac
        y2 = r[:, 1] + r[:, 3] * (1 - h_frac)
        boxes = np.column_stack([x1, y1, x2, y2]) / factor
        boxes = np.column_stack([boxes, np.asarray(weights, dtype=np.float64).reshape(-1)])
        return filter_boxes(boxes, self.min_score, self.nms_iou)


class OnnxDetector:
    """A YOLO-style ONNX detector run with onnxruntime on one CPU thread.

    Args:
        path: The ``.onnx`` file.
        input_size: Square input size when the model's input shape is dynamic (px).
        person_class: Class index of "person" in the output.
        min_score: Minimum confidence (objectness × class score for YOLOv5 layouts).
        nms_iou: IoU of non-maximum suppression.

    Raises:
        InputError: The file is missing or not a loadable ONNX model.
    """

    def __init__(
        self,
        path: str | Path,
        input_size: int = 640,
        person_class: int = 0,
        min_score: float = 0.3,
        nms_iou: float = 0.5,
    ) -> None:
        import onnxruntime as ort

        path = Path(path)
        if not path.is_file():
            raise InputError(located(path, "ONNX detector file not found"))
        options = ort.SessionOptions()
        options.intra_op_num_threads = 1
        options.inter_op_num_threads = 1
        try:
            self._session = ort.InferenceSession(
                str(path), sess_options=options, providers=["CPUExecutionProvider"]
            )
        except Exception as exc:  # onnxruntime raises its own exception types
            raise InputError(located(path, f"not a loadable ONNX model ({exc})")) from exc
        inp = self._session.get_inputs()[0]
        self._input_name = inp.name
        shape = inp.shape
        h = shape[2] if len(shape) == 4 and isinstance(shape[2], int) else input_size
        w = shape[3] if len(shape) == 4 and isinstance(shape[3], int) else input_size
        self.input_hw = (int(h), int(w))
        self.person_class = person_class
        self.min_score = min_score
        self.nms_iou = nms_iou

    def __call__(self, image: np.ndarray) -> np.ndarray:
        """Detect pedestrians; boxes are in the input image's pixels."""
        blob, gain, pad = letterbox(image, self.input_hw)
        out = self._session.run(None, {self._input_name: blob})[0]
        boxes = parse_yolo(np.asarray(out, dtype=np.float64), self.person_class, self.min_score)
        if len(boxes) == 0:
            return boxes
        boxes[:, [0, 2]] = (boxes[:, [0, 2]] - pad[0]) / gain
        boxes[:, [1, 3]] = (boxes[:, [1, 3]] - pad[1]) / gain
        boxes[:, [0, 2]] = boxes[:, [0, 2]].clip(0, image.shape[1])
        boxes[:, [1, 3]] = boxes[:, [1, 3]].clip(0, image.shape[0])
        return nms(boxes, self.nms_iou)


def letterbox(
    image: np.ndarray, hw: tuple[int, int]
) -> tuple[np.ndarray, float, tuple[float, float]]:
    """Resize keeping the aspect ratio and pad to ``hw`` (grey 114), as YOLO models expect.

    Returns:
        ``(blob, gain, (pad_x, pad_y))``: the NCHW float32 RGB blob in 0–1, the scale factor
        and the left/top padding, so that ``model_xy = image_xy * gain + pad``.
    """
    import cv2

    h, w = image.shape[:2]
    gain = min(hw[0] / h, hw[1] / w)
    nh, nw = round(h * gain), round(w * gain)
    resized = cv2.resize(image, (nw, nh), interpolation=cv2.INTER_LINEAR)
    top, left = (hw[0] - nh) // 2, (hw[1] - nw) // 2
    canvas = np.full((hw[0], hw[1], 3), 114, dtype=np.uint8)
    canvas[top : top + nh, left : left + nw] = resized
    blob = canvas[:, :, ::-1].transpose(2, 0, 1)[None].astype(np.float32) / 255.0
    return np.ascontiguousarray(blob), gain, (float(left), float(top))


def parse_yolo(out: np.ndarray, person_class: int, min_score: float) -> np.ndarray:
    """Decode a YOLO-style output tensor to ``(M, 5)`` person boxes in model-input pixels.

    See the module docstring for the layouts recognised.
    """
    if out.ndim == 3:
        out = out[0]
    if out.ndim != 2 or out.size == 0:
        return np.zeros((0, 5))
    if out.shape[0] < out.shape[1] and out.shape[0] >= 5 and out.shape[1] != 6:
        out = out.T  # channels-first (YOLOv8): (4 + C, N) → (N, 4 + C)
        scores = out[:, 4 + person_class]
        cx, cy, w, h = out[:, 0], out[:, 1], out[:, 2], out[:, 3]
    elif out.shape[1] == 6:  # post-NMS rows x1, y1, x2, y2, score, class
        keep = (out[:, 5].round() == person_class) & (out[:, 4] >= min_score)
        return out[keep, :5].copy()
    else:  # YOLOv5 rows: cx, cy, w, h, obj, classes
        scores = out[:, 4] * out[:, 5 + person_class]
        cx, cy, w, h = out[:, 0], out[:, 1], out[:, 2], out[:, 3]
    keep = scores >= min_score
    boxes = np.column_stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2, scores])[keep]
    return boxes
