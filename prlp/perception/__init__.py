"""Pedestrian perception: LiDAR and 2D detection, camera-LiDAR fusion, multi-object tracking."""
