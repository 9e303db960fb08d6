"""Automatic interaction rule: which tracks involve the ego vehicle at all.

The paper removed the trajectories of car-following scenes by hand, for "lack of direct
interaction between the ego vehicle and a pedestrian". Here the rule is geometric. The ego
**path** is the strip ahead of the vehicle, ``x ≥ 0`` and ``|y| ≤ path_half_width_m``. A frame
*interacts* when the pedestrian is within ``max_distance_m`` and, extrapolating the current
relative motion at constant velocity, is in the path now or enters it within ``horizon_s``. A
track is kept when at least ``min_frames`` of its frames interact.

So a pedestrian walking along the sidewalk while the car drives or follows traffic (relative
motion parallel to the path, outside it) is dropped; one crossing in front of a moving or stopped
car, walking in the ego lane, or reached by the car turning towards it is kept.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike

from prlp.config import InteractionRule


def path_entry_time(
    x: ArrayLike,
    y: ArrayLike,
    vx: ArrayLike,
    vy: ArrayLike,
    half_width_m: float,
    horizon_s: float,
) -> np.ndarray:
    """Earliest ``τ ∈ [0, horizon_s]`` at which ``p + v·τ`` lies in the ego path, else ``inf``.

    The path is ``{x ≥ 0, |y| ≤ half_width_m}``; the segment is clipped against its three
    half-planes (Liang–Barsky), elementwise with broadcasting.

    Args:
        x: Relative position x (m).
        y: Relative position y (m).
        vx: Relative velocity x (m/s).
        vy: Relative velocity y (m/s).
        half_width_m: Half-width of the ego path (m).
        horizon_s: Extrapolation horizon (s).

    Returns:
        Entry time (s), ``inf`` where the extrapolated motion never enters the path.
    """
    x, y, vx, vy = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (x, y, vx, vy)))
    lo = np.zeros(x.shape)
    hi = np.full(x.shape, float(horizon_s))
    # Each constraint reads a + b·τ ≥ 0.
    for a, b in ((x, vx), (half_width_m - y, -vy), (half_width_m + y, vy)):
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            root = -a / b
        lo = np.where(b > 0, np.maximum(lo, root), lo)
        hi = np.where(b < 0, np.minimum(hi, root), hi)
        hi = np.where((b == 0) & (a < 0), -np.inf, hi)
    return np.where(lo <= hi, lo, np.inf)


def interacting_frames(features: pd.DataFrame, rule: InteractionRule) -> np.ndarray:
    """Boolean mask of the rows (frames) of a features table that interact with the ego.

    Args:
        features: Table with ``x, y, vx, vy``.
        rule: The interaction rule.

    Returns:
        One bool per row.
    """
    x, y = features["x"].to_numpy(), features["y"].to_numpy()
    entry = path_entry_time(
        x,
        y,
        features["vx"].to_numpy(),
        features["vy"].to_numpy(),
        rule.path_half_width_m,
        rule.horizon_s,
    )
    return (np.hypot(x, y) <= rule.max_distance_m) & np.isfinite(entry)


def interacting_tracks(features: pd.DataFrame, rule: InteractionRule) -> pd.Series:
    """Which tracks pass the rule.

    Args:
        features: Features table (``track_id, x, y, vx, vy``).
        rule: The interaction rule.

    Returns:
        A bool Series indexed by ``track_id``.
    """
    hits = pd.Series(interacting_frames(features, rule), index=features.index)
    return hits.groupby(features["track_id"]).sum() >= rule.min_frames
