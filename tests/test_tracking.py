"""Multi-pedestrian tracker: crossing targets, birth/death, ego-motion compensation, tables."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from prlp.bags.frames import EgoState, SensorFrame
from prlp.config import IngestParams, TrackerParams
from prlp.errors import BagError
from prlp.perception.evaluate import evaluate_tracks
from prlp.perception.pipeline import perceive
from prlp.perception.tracking import PedestrianTracker, to_vehicle, to_world

DT = 1 / 6.5


def _run(tracker: PedestrianTracker, frames: list[np.ndarray]) -> pd.DataFrame:
    rows = []
    for k, xy in enumerate(frames):
        rows += tracker.step(k, k * DT, xy, ["lidar"] * len(xy))
    return pd.DataFrame(rows)


def test_crossing_targets_keep_their_identities() -> None:
    rng = np.random.default_rng(3)
    frames = []
    for k in range(40):
        t = k * DT
        a = (2.0 + 1.4 * t, 10.0 + 1.0 * t)  # walking up-right
        b = (2.0 + 1.4 * t, 16.0 - 1.0 * t)  # walking down-right; paths cross at t = 3 s
        frames.append(np.array([a, b]) + rng.normal(0, 0.05, (2, 2)))
    out = _run(PedestrianTracker(TrackerParams()), frames)
    assert out["track"].nunique() == 2
    for track, rows in out.groupby("track"):
        y = rows.sort_values("frame")["y"].to_numpy()
        slope = np.sign(np.diff(y[[0, -1]]))[0]
        assert np.all(np.sign(np.diff(y[::8])) == slope), f"track {track} swapped"
    assert len(out) == 80  # every frame of both, the tentative rows back-filled


def test_birth_needs_min_hits_and_death_after_max_misses() -> None:
    params = TrackerParams(min_hits=3, max_misses=2)
    one = np.array([[5.0, 0.0]])
    none = np.zeros((0, 2))
    clutter = [one, none, one, none, one, none]  # never 3 consecutive hits: never confirmed
    assert _run(PedestrianTracker(params), clutter).empty
    seq = [one] * 4 + [none] * 2 + [one] * 2 + [none] * 3 + [one] * 3
    out = _run(PedestrianTracker(params), seq)
    # Frames 0-7 one track (its 2-frame gap filled by prediction), then 3 misses end it and a
    # new one starts; the trailing misses of the first are not emitted.
    assert out.groupby("track")["frame"].apply(list).tolist() == [
        [0, 1, 2, 3, 4, 5, 6, 7],
        [11, 12, 13],
    ]
    assert out.loc[out["frame"].isin([4, 5]), "source"].eq("coasted").all()
    assert out.loc[~out["frame"].isin([4, 5]), "source"].eq("lidar").all()
    no_fill = _run(PedestrianTracker(params.model_copy(update={"fill_gaps": False})), seq)
    assert no_fill.groupby("track")["frame"].apply(list).tolist()[0] == [0, 1, 2, 3, 6, 7]


def test_weak_detections_continue_confirmed_tracks_but_never_start_one() -> None:
    params = TrackerParams(min_hits=3, max_misses=1, weak_gate_m=1.0)
    walk = [np.array([[5.0 + 0.2 * k, 1.0]]) for k in range(12)]
    none = np.zeros((0, 2))

    def run(tracker: PedestrianTracker, weak_from: int, far: bool = False) -> pd.DataFrame:
        rows = []
        for k, xy in enumerate(walk):
            strong, weak = (xy, None) if k < weak_from else (none, xy + (3.0 if far else 0.05))
            rows += tracker.step(k, k * DT, strong, ["lidar"] * len(strong), weak)
        return pd.DataFrame(rows)

    # Confirmed after 3 frames, then only weak: the track goes on through all 12 frames.
    out = run(PedestrianTracker(params), weak_from=4)
    assert out["track"].nunique() == 1
    assert out["frame"].tolist() == list(range(12))
    assert out.loc[out["frame"] >= 4, "source"].eq("partial").all()
    # A weak detection beyond the gate does not continue it: the track ends after max_misses.
    assert run(PedestrianTracker(params), weak_from=4, far=True)["frame"].max() == 3
    # Weak detections alone never start a track.
    assert run(PedestrianTracker(params), weak_from=0).empty
    # weak_gate_m = 0 turns the second association off.
    off = PedestrianTracker(params.model_copy(update={"weak_gate_m": 0.0}))
    assert run(off, weak_from=4)["frame"].max() == 3


def test_unboxed_detections_continue_tracks_but_never_start_one() -> None:
    params = TrackerParams(min_hits=3, max_misses=1)
    walk = [np.array([[5.0 + 0.2 * k, 1.0]]) for k in range(10)]

    def run(sources: list[str]) -> pd.DataFrame:
        tracker, rows = PedestrianTracker(params), []
        for k, (xy, source) in enumerate(zip(walk, sources, strict=True)):
            rows += tracker.step(k, k * DT, xy, [source])
        return pd.DataFrame(rows)

    # Born from a confirmed detection, the track goes on through frames the camera left
    # unboxed (the 2-D detector missed it), while still tentative and once confirmed.
    mixed = ["lidar", "unboxed", "lidar", "unboxed", "unboxed", *["lidar"] * 5]
    out = run(mixed)
    assert out["track"].nunique() == 1 and out["frame"].tolist() == list(range(10))
    assert out.loc[out["frame"] == 1, "source"].item() == "unboxed"
    # Never boxed (clutter the camera sees and rejects): no track at all; boxed once (a false
    # 2-D detection on clutter), it is never confirmed by the frames it stays unboxed.
    assert run(["unboxed"] * 10).empty
    assert run(["lidar", *["unboxed"] * 9]).empty


def test_static_pedestrian_stays_static_in_the_world_while_ego_turns() -> None:
    ped_world = np.array([20.0, 5.0])
    poses = []
    frames = []
    for k in range(60):
        t = k * DT
        yaw = 0.4 * t  # turning left at 0.4 rad/s, 5 m/s
        x, y = 5.0 / 0.4 * np.sin(yaw), 5.0 / 0.4 * (1 - np.cos(yaw))
        poses.append((x, y, yaw))
        frames.append(to_vehicle(ped_world[None], (x, y, yaw)))
    tracker = PedestrianTracker(TrackerParams())
    rows = []
    for k, (xy, pose) in enumerate(zip(frames, poses, strict=True)):
        rows += tracker.step(k, k * DT, to_world(xy, pose), ["lidar"])
    out = pd.DataFrame(rows)
    assert out["track"].nunique() == 1 and len(out) == 60
    assert np.allclose(out[["x", "y"]].to_numpy(), ped_world, atol=1e-6)
    # The vehicle-frame view moves a lot (that is what the compensation removes).
    assert np.ptp(np.vstack(frames)[:, 1]) > 5.0


def _frames_from_points(world_xy: list[np.ndarray], poses: list[tuple[float, float, float]]):
    """SensorFrames whose 'LiDAR' carries pillars at given world positions (vehicle frame)."""
    for k, (xy, pose) in enumerate(zip(world_xy, poses, strict=True)):
        local = to_vehicle(xy, pose)
        pts = []
        for px, py in local:
            ang = np.linspace(-np.pi / 2, np.pi / 2, 15) + np.arctan2(py, px) + np.pi
            for z in np.linspace(0.3, 1.7, 8):  # near surface of a 0.2 m radius body
                pts.append(
                    np.column_stack(
                        [
                            px + 0.2 * np.cos(ang),
                            py + 0.2 * np.sin(ang),
                            np.full(15, z),
                            np.zeros(15),
                        ]
                    )
                )
        # Ground ring points so that the ground grid has ground.
        gx, gy = np.meshgrid(np.arange(-26.0, 26.0, 0.5), np.arange(-26.0, 26.0, 0.5))
        ground = np.column_stack([gx.ravel(), gy.ravel(), np.zeros(gx.size), np.zeros(gx.size)])
        cloud = np.vstack([ground, *pts]).astype(np.float32)
        speed = 1.0
        yield SensorFrame(
            index=k,
            t=k * DT,
            stamp_ns=int(k * DT * 1e9),
            points=cloud,
            lidar_to_base=np.eye(4),
            ego=EgoState(*pose, speed=speed, yaw_rate=0.2),
        )


def test_perceive_returns_validated_tracks_in_the_vehicle_frame() -> None:
    world = [np.array([[15.0, 3.0], [12.0, -4.0 + 1.2 * k * DT]]) for k in range(30)]
    poses = [(1.0 * k * DT, 0.2 * k * DT, 0.05 * k * DT) for k in range(30)]
    out = perceive(_frames_from_points(world, poses), IngestParams(), scene="s1")
    assert list(out.columns[:10]) == [
        "dataset",
        "scene",
        "track_id",
        "frame",
        "t",
        "x",
        "y",
        "ego_speed",
        "ego_yaw_rate",
        "source",
    ]
    assert out["track_id"].nunique() == 2 and set(out["source"]) <= {"lidar", "coasted"}
    assert out["track_id"].str.startswith("s1:").all()
    truth = []
    for k, (xy, pose) in enumerate(zip(world, poses, strict=True)):
        for n, p in enumerate(to_vehicle(xy, pose)):
            truth.append({"frame": k, "track_id": f"p{n}", "x": p[0], "y": p[1]})
    m = evaluate_tracks(out, pd.DataFrame(truth), max_distance=0.5)
    assert m["recall"] == 1.0 and m["precision"] == 1.0 and m["idsw"] == 0
    assert m["rmse"] < 0.12  # points on a half circle: the uniform-spread radius model is rough
    assert (out["ego_speed"] == 1.0).all()


def test_perceive_rejects_frames_without_sensors() -> None:
    frames = [SensorFrame(index=k, t=k * 0.1, stamp_ns=k) for k in range(3)]
    with pytest.raises(BagError, match="no LiDAR or camera topic"):
        perceive(frames, IngestParams(), scene="empty")
    with pytest.raises(BagError, match="no sensor frames"):
        perceive([], IngestParams(), scene="none")


def test_evaluation_counts_switches_false_positives_and_hidden_truth() -> None:
    truth = pd.DataFrame(
        {
            "frame": [0, 1, 2, 3, 0, 1, 2, 3],
            "track_id": ["a"] * 4 + ["b"] * 4,
            "x": [5.0] * 4 + [30.0] * 4,
            "y": [0.0] * 8,
            "visibility": [1, 1, 1, 1, 1, 1, 1, 1],
        }
    )
    pred = pd.DataFrame(
        {
            "frame": [0, 1, 2, 3, 2, 1],
            "track_id": ["p", "p", "q", "q", "r", "s"],
            "x": [5.1, 5.0, 5.0, 5.0, 12.0, 30.2],
            "y": [0.0] * 6,
        }
    )
    m = evaluate_tracks(pred, truth, max_distance=0.5, max_range=25.0)
    # b is beyond range: not counted, and s (on b) is no false positive. r is one.
    assert m["gt"] == 4 and m["tp"] == 4 and m["fp"] == 1 and m["idsw"] == 1
    assert m["mota"] == pytest.approx(1 - 2 / 4)
    assert m["rmse"] == pytest.approx(np.sqrt(0.01 / 4))
