"""Synthetic features tables of pedestrians crossing in front of a moving vehicle.

For tests and benchmarks only (the studies run on real data). Every track is a pedestrian walking
at a constant velocity while the vehicle drives at a constant speed (possibly braking to a stop),
seen in the vehicle frame at 6.5 fps; velocity and TTC follow eqs. 2–4.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from prlp.features.causal import with_causal_columns
from prlp.features.kinematics import relative_velocity, time_to_collision


def crossing_features(
    n_tracks: int, frames: int = 30, fps: float = 6.5, seed: int = 0, dataset: str = "synthetic"
) -> pd.DataFrame:
    """A features table (``prlp.schema.FEATURES``) of ``n_tracks`` crossing pedestrians.

    Args:
        n_tracks: Number of tracks.
        frames: Frames per track.
        fps: Frame rate (Hz).
        seed: Random seed.
        dataset: Value of the ``dataset`` column.

    Returns:
        The table, ``n_tracks * frames`` rows.
    """
    rng = np.random.default_rng(seed)
    dt = 1.0 / fps
    t = np.arange(frames) * dt
    ego = rng.uniform(0.0, 8.0, n_tracks)  # vehicle speed (m/s)
    brake = rng.random(n_tracks) < 0.3  # some vehicles slow down to let the pedestrian pass
    x0 = rng.uniform(5.0, 35.0, n_tracks)
    y0 = rng.choice([-1.0, 1.0], n_tracks) * rng.uniform(1.0, 10.0, n_tracks)
    walk = -np.sign(y0) * rng.uniform(0.5, 1.8, n_tracks)  # walking towards the other side
    speed = np.where(brake[:, None], ego[:, None] * np.exp(-t[None, :] / 2.0), ego[:, None])
    x = x0[:, None] - np.cumsum(speed * dt, axis=1) + speed[:, :1] * dt
    y = y0[:, None] + walk[:, None] * t[None, :]
    x = x + rng.normal(0, 0.02, x.shape)
    y = y + rng.normal(0, 0.02, y.shape)
    xy = np.stack([x, y], axis=-1)
    v = relative_velocity(xy, dt)
    ttc = time_to_collision(x, y, v[..., 0], v[..., 1], 10.0)
    ids = np.repeat([f"s{i:05d}" for i in range(n_tracks)], frames)
    table = pd.DataFrame(
        {
            "dataset": dataset,
            "scene": np.repeat([f"scene{i % 7}" for i in range(n_tracks)], frames),
            "track_id": ids,
            "frame": np.tile(np.arange(frames), n_tracks).astype(np.int64),
            "t": np.tile(t, n_tracks),
            "x": x.ravel(),
            "y": y.ravel(),
            "ego_speed": speed.ravel(),
            "ego_yaw_rate": 0.0,
            "source": "synthetic",
            "vx": v[..., 0].ravel(),
            "vy": v[..., 1].ravel(),
            "ttc": ttc.ravel(),
        }
    )
    # The runtime view: the past-only filter of the same (noisy, raw) positions.
    return with_causal_columns(table, window_s=1.0, ttc_cap_s=10.0, fps=fps)
