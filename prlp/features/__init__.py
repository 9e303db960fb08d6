"""Feature extraction (paper section 2.1): resampling, LOWESS smoothing, relative velocity, TTC.

* :func:`compute_features` turns a tracks table into a features table.
* :mod:`prlp.features.causal` is the past-only filter of the runtime view (the ``*_c`` columns
  and :class:`OnlineCausalFilter`, what a vehicle runs per frame).
* :mod:`prlp.features.kinematics` holds the pure maths (:func:`relative_velocity`,
  :func:`time_to_collision`) that other modules apply to predicted trajectories.
"""

from __future__ import annotations

from prlp.features.causal import CAUSAL_COLUMNS, OnlineCausalFilter, causal_positions
from prlp.features.kinematics import relative_velocity, time_to_collision
from prlp.features.pipeline import FeatureSummary, build_features, compute_features

__all__ = [
    "CAUSAL_COLUMNS",
    "FeatureSummary",
    "OnlineCausalFilter",
    "build_features",
    "causal_positions",
    "compute_features",
    "relative_velocity",
    "time_to_collision",
]
