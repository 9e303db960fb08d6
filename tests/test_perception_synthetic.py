"""Accuracy on a short synthetic drive: bag written by the simulator, read back, perceived."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from prlp.bags.stream import iter_frames
from prlp.config import IngestParams
from prlp.perception.evaluate import evaluate_tracks
from prlp.perception.pipeline import perceive
from prlp.sim import drive as sim


def _scene(duration: float = 3.0, fps: float = 10.0) -> pd.DataFrame:
    """Five pedestrians ahead (two crossing, one standing, two walking along), ego at 3 m/s."""
    rows = []
    t = np.arange(0.0, duration + 1e-9, 1 / fps)
    world = {
        "a": lambda s: (14.0, -4.0 + 1.3 * s),
        "b": lambda s: (18.0, 5.0 - 1.2 * s),
        "c": lambda s: (22.0, 3.0),
        "d": lambda s: (9.0 + 1.0 * s, -3.5),
        "e": lambda s: (25.0 - 1.4 * s, 4.0),
    }
    for k, s in enumerate(t):
        ego_x = 3.0 * s
        for name, pos in world.items():
            x, y = pos(s)
            rows.append(
                {
                    "dataset": "test",
                    "scene": "synthetic",
                    "track_id": name,
                    "frame": k,
                    "t": s,
                    "x": x - ego_x,
                    "y": y,
                    "ego_speed": 3.0,
                    "ego_yaw_rate": 0.0,
                    "source": "truth",
                }
            )
    return pd.DataFrame(rows)


def test_short_synthetic_drive_meets_the_accuracy_targets(tmp_path: Path) -> None:
    bag = sim.write_drive(tmp_path / "drive.mcap", _scene(), "mcap", seed=4, duration_s=3.0)
    truth = pd.read_parquet(sim.truth_path(bag))
    tracks = perceive(iter_frames(bag), IngestParams(), scene="drive")
    m = evaluate_tracks(tracks, truth, visibility_column="visible", max_distance=0.75)
    assert m["gt"] >= 100
    assert m["recall"] >= 0.95 and m["precision"] >= 0.95, m
    assert m["rmse"] <= 0.15 and m["idsw"] == 0, m
    # Positions are in the vehicle frame and the ego columns come from the odometry.
    assert tracks["ego_speed"].between(2.5, 3.5).all()
    assert set(tracks["source"]) <= {"lidar", "fusion", "coasted", "partial", "unboxed"}
