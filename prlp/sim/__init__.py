"""Synthetic drives: simulated pedestrians, ego motion and sensors, recorded as bags."""
