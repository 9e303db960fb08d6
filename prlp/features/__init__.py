"""Feature extraction (paper section 2.1): resampling, LOWESS smoothing, relative velocity, TTC.

* :func:`compute_features` turns a tracks table into a features table.
* :mod:`prlp.features.kinematics` holds the pure maths (:func:`relative_velocity`,
  :func:`time_to_collision`) that other modules apply to predicted trajectories.
"""

from __future__ import annotations

from prlp.features.kinematics import relative_velocity, time_to_collision
from prlp.features.pipeline import FeatureSummary, build_features, compute_features

__all__ = [
    "FeatureSummary",
    "build_features",
    "compute_features",
    "relative_velocity",
    "time_to_collision",
]
