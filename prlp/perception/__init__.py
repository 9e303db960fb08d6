"""Pedestrian perception: LiDAR and 2D detection, camera-LiDAR fusion, multi-object tracking.

Modules (import them directly; this package imports nothing heavy):

* :mod:`~prlp.perception.lidar` — the LiDAR detector on one scan (``segment``), wiring
  :mod:`~prlp.perception.ground` (ground removal), :mod:`~prlp.perception.scan_geometry`
  (density, azimuth step), :mod:`~prlp.perception.clusters` (range-adaptive clustering),
  :mod:`~prlp.perception.features` (cluster features), :mod:`~prlp.perception.occlusion`
  (partly hidden clusters), :mod:`~prlp.perception.decision` (pedestrian-vs-other decision);
* :mod:`~prlp.perception.detect2d` — HOG, ONNX (YOLO-style) and recorded 2D boxes;
* :mod:`~prlp.perception.fusion` — projection, box–cluster association, camera-only depth;
* :mod:`~prlp.perception.tracking` — constant-velocity Kalman + Hungarian tracker (world frame);
* :mod:`~prlp.perception.pipeline` — ``perceive(frames, params, scene=...)`` → tracks table;
* :mod:`~prlp.perception.evaluate` — CLEAR-MOT figures against ground truth, box matching,
  per-frame scoring of labelled KITTI frames;
* :mod:`~prlp.perception.classifier` — the JSON logistic pedestrian-vs-other cluster model;
* :mod:`~prlp.perception.train_classifier` — fits it on real KITTI frames + simulated scans;
* :mod:`~prlp.perception.cluster_labels` — labels clusters with truth boxes;
* :mod:`~prlp.perception.kitti_object` — reads KITTI object frames (scan, image, calib, labels);
* :mod:`~prlp.perception.kitti_eval` — held-out LiDAR-only and fused figures on those frames.
"""
