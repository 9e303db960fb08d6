"""Pedestrian perception: LiDAR and 2D detection, camera-LiDAR fusion, multi-object tracking.

Modules (import them directly; this package imports nothing heavy):

* :mod:`~prlp.perception.lidar` — ground removal, BEV clustering, pedestrian test (``segment``);
* :mod:`~prlp.perception.detect2d` — HOG, ONNX (YOLO-style) and recorded 2D boxes;
* :mod:`~prlp.perception.fusion` — projection, box–cluster association, camera-only depth;
* :mod:`~prlp.perception.tracking` — constant-velocity Kalman + Hungarian tracker (world frame);
* :mod:`~prlp.perception.pipeline` — ``perceive(frames, params, scene=...)`` → tracks table;
* :mod:`~prlp.perception.evaluate` — CLEAR-MOT figures against ground truth, box matching.
"""
