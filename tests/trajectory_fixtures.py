"""Synthetic features tables for the trajectory tests (pedestrians walking in the vehicle frame)."""

from __future__ import annotations

import numpy as np
import pandas as pd

from prlp.features.causal import with_causal_columns

FPS = 6.5


def synthetic_features(
    n_tracks: int = 30,
    length: int = 30,
    seed: int = 0,
    noise: float = 0.0,
    turn: float = 0.3,
    scenes: int = 6,
) -> pd.DataFrame:
    """Tracks of an ego vehicle driving at 3–6 m/s past pedestrians that walk and turn.

    Relative motion in the vehicle frame is the pedestrian velocity minus the ego speed along x;
    pedestrians turn at a constant rate (``turn`` rad/s, random sign), so constant velocity is
    not exact and something is there to learn. Track ``i`` is in scene ``s{i % scenes}``. The
    runtime-view columns ``x_c, y_c, vx_c, vy_c, ttc_c`` are the causal filter of the (noisy)
    positions (:func:`prlp.features.causal.with_causal_columns`).
    """
    rng = np.random.default_rng(seed)
    dt = 1.0 / FPS
    rows = []
    for i in range(n_tracks):
        n = int(rng.integers(length // 2, length + 1))
        ego = rng.uniform(3.0, 6.0)
        heading = rng.uniform(-np.pi, np.pi)
        rate = turn * rng.choice([-1.0, 1.0])
        speed = rng.uniform(0.8, 1.6)
        h = heading + rate * dt * np.arange(n)
        vx = speed * np.cos(h) - ego
        vy = speed * np.sin(h)
        x = rng.uniform(15.0, 30.0) + np.cumsum(vx) * dt + rng.normal(0, noise, n)
        y = rng.uniform(-8.0, 8.0) + np.cumsum(vy) * dt + rng.normal(0, noise, n)
        t = np.arange(n) * dt
        rows.append(
            pd.DataFrame(
                {
                    "dataset": "synthetic",
                    "scene": f"s{i % scenes}",
                    "track_id": f"p{i}",
                    "frame": np.arange(n, dtype=np.int64),
                    "t": t,
                    "x": x,
                    "y": y,
                    "ego_speed": ego,
                    "ego_yaw_rate": 0.0,
                    "source": "synthetic",
                    "vx": np.r_[0.0, np.diff(x) / dt],
                    "vy": np.r_[0.0, np.diff(y) / dt],
                    "ttc": 10.0,
                }
            )
        )
    # Runtime-view columns: the past-only filter of the same (raw) positions.
    return with_causal_columns(pd.concat(rows, ignore_index=True), 1.0, 10.0, fps=FPS)
