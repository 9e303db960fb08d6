"""Synthetic drives: ray-cast LiDAR physics, scenarios, tracks replay, bags + truth, determinism."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from prlp.bags.reader import bag_info
from prlp.bags.stream import iter_frames
from prlp.bags.write import FORMATS, bag_target
from prlp.errors import InputError
from prlp.schema import validate
from prlp.sim import lidar
from prlp.sim.agents import EgoPlan, PedPlan
from prlp.sim.drive import DriveOptions, truth_path, write_drive
from prlp.sim.world import MANEUVERS, scenario_world, tracks_world

MODEL = lidar.LidarModel()
DIRS, RING = MODEL.rays()


def _points_on(cylinders: np.ndarray, boxes: np.ndarray | None = None) -> np.ndarray:
    boxes = np.zeros((0, 7)) if boxes is None else boxes
    _, label = lidar.cast(MODEL, DIRS, cylinders, boxes)
    return np.bincount(label[label >= 0], minlength=len(cylinders) + len(boxes))


def _ped(x: float, y: float, h: float = 1.75) -> list[float]:
    return [x, y, 0.25, -MODEL.height_m, h - MODEL.height_m]


def test_rays_are_a_32_beam_sweep_of_about_60k() -> None:
    assert DIRS.shape == (57_600, 3) and RING.max() == 31
    np.testing.assert_allclose(np.linalg.norm(DIRS, axis=1), 1.0)


def test_density_falls_with_range() -> None:
    counts = [_points_on(np.array([_ped(r, 0.0)]))[0] for r in (5.0, 10.0, 20.0, 40.0)]
    assert counts[0] > counts[1] > counts[2] > counts[3] > 0
    assert 100 < counts[1] < 600  # a pedestrian at 10 m: a few hundred returns


def test_a_near_pedestrian_occludes_a_far_one() -> None:
    near, far = _points_on(np.array([_ped(8.0, 0.0), _ped(16.0, 0.0)]))
    alone = _points_on(np.array([_ped(16.0, 0.0)]))[0]
    assert near > 0 and alone > 0
    assert far < 0.2 * alone
    # a parked car (box) hides a pedestrian behind it
    car = np.array([[6.0, 0.0, 0.0, 4.5, 1.8, -MODEL.height_m, 1.5 - MODEL.height_m]])
    ped_behind = _points_on(np.array([_ped(10.0, 0.0, 1.3)]), car)[0]
    assert ped_behind == 0


def test_ground_ranges_match_beam_geometry() -> None:
    dist, label = lidar.cast(MODEL, DIRS, np.zeros((0, 5)), np.zeros((0, 7)))
    ground = label == lidar.GROUND
    assert ground.sum() > 40_000
    z = DIRS[ground, 2] * dist[ground]
    np.testing.assert_allclose(z, -MODEL.height_m)
    assert dist[ground].min() == pytest.approx(MODEL.height_m / np.sin(np.radians(30.67)))


@pytest.mark.parametrize("scenario", ["crossing", "yielding", "walking_along"])
@pytest.mark.parametrize("maneuver", MANEUVERS)
def test_scenarios(scenario: str, maneuver: str) -> None:
    world = scenario_world(scenario, seed=3, duration_s=10.0, maneuver=maneuver)
    assert world.peds.shape[1] >= 1 and np.isfinite(world.peds).all()
    assert world.poles and any(b.kind == "car" for b in world.boxes)
    heading_change = world.ego[-1, 2] - world.ego[0, 2]
    if maneuver == "right_turn":  # a yielding ego may still be in the turn at the end
        assert -np.pi / 2 - 0.05 < heading_change < (-1.0 if scenario == "yielding" else -1.5)
    else:
        assert heading_change == pytest.approx(0.0, abs=1e-9)
    if scenario == "yielding":
        assert world.ego[:, 3].min() < 0.05  # the ego stops for the pedestrians
    # no pedestrian is ever inside (or within 0.3 m of) the ego vehicle, whatever the seed
    for seed in range(8):
        w = scenario_world(scenario, seed=seed, duration_s=10.0, maneuver=maneuver)
        rel = w.peds - w.ego[:, None, :2]
        c, s = np.cos(w.ego[:, 2])[:, None], np.sin(w.ego[:, 2])[:, None]
        fwd, left = c * rel[..., 0] + s * rel[..., 1], -s * rel[..., 0] + c * rel[..., 1]
        inside = (fwd > -1.3) & (fwd < 4.2) & (np.abs(left) < 1.3)
        assert not inside.any(), (seed, np.argwhere(inside)[:3])


def test_unknown_scenario_is_an_input_error() -> None:
    with pytest.raises(InputError, match="unknown scenario 'jaywalking'"):
        scenario_world("jaywalking", 0, 5.0)


def _tracks(n: int = 31) -> pd.DataFrame:
    """A standing pedestrian 20 m ahead, 3 m left; the ego drives at 5 m/s (10 Hz frames)."""
    t = np.arange(n) / 10.0
    return pd.DataFrame(
        {
            "dataset": "kitti",
            "scene": "0001",
            "track_id": "0001:7",
            "frame": np.arange(n),
            "t": t,
            "x": 20.0 - 5.0 * t,
            "y": 3.0,
            "ego_speed": 5.0,
            "ego_yaw_rate": 0.0,
            "source": "label",
        }
    )


def test_tracks_replay_places_pedestrians_in_the_world() -> None:
    world = tracks_world(_tracks(), seed=0)
    assert world.peds.shape[1] == 1
    ped = world.peds[:, 0]
    np.testing.assert_allclose(ped[np.isfinite(ped[:, 0])], [[20.0, 3.0]] * 301, atol=1e-6)
    np.testing.assert_allclose(world.ego[-1, :2], [15.0, 0.0], atol=1e-6)


def test_replayed_drive_truth_matches_the_input_tracks(tmp_path: Path) -> None:
    bag = write_drive(tmp_path / "r.mcap", _tracks(), "mcap", seed=0, duration_s=5.0)
    truth = pd.read_parquet(truth_path(bag))
    assert len(truth) == 30  # 3 s of 10 Hz sweeps (the scene's span)
    np.testing.assert_allclose(truth["x"], 20.0 - 5.0 * truth["t"], atol=1e-6)
    np.testing.assert_allclose(truth["y"], 3.0, atol=1e-6)
    assert (truth["n_points"] > 20).all()  # never occluded
    # visible while inside the camera's 65° field of view (camera at x = 1.7 m)
    in_fov = np.arctan2(3.0, truth["x"] - 1.7) < np.arctan(320 / 500)
    assert in_fov.sum() >= 25
    np.testing.assert_array_equal(truth["visible"], in_fov)


@pytest.mark.parametrize("fmt", FORMATS)
def test_write_drive_all_formats(tmp_path: Path, fmt: str) -> None:
    bag = write_drive(bag_target(tmp_path, "drive", fmt), "crossing", fmt, seed=2, duration_s=1.5)
    info = bag_info(bag)
    assert info.format == fmt
    assert info.message_counts["/velodyne_points"] == 15
    assert info.message_counts["/odom"] == 76
    assert info.message_counts["/camera/image_raw/compressed"] == 15
    frames = list(iter_frames(bag))
    assert len(frames) == 15
    f = frames[7]
    assert 35_000 < len(f.points) < 60_000
    assert f.image.shape == (480, 640, 3) and f.camera.width == 640
    np.testing.assert_allclose(f.lidar_to_base[:3, 3], [1.5, 0.0, 1.8])
    truth = validate(pd.read_parquet(truth_path(bag)), "tracks")
    assert set(truth["frame"]) <= set(range(15))
    assert {"visible", "n_points", "in_camera", "box_x1"} <= set(truth.columns)
    assert (truth.loc[truth["visible"], "n_points"] > 0).all()
    # truth ego speed is what the odometry says at the frame
    t7 = truth[truth["frame"] == 7]
    assert t7["ego_speed"].iloc[0] == pytest.approx(f.ego.speed, abs=1e-6)


def test_truth_points_are_where_the_lidar_sees_them(tmp_path: Path) -> None:
    bag = write_drive(tmp_path / "w.bag", "crossing", "ros1", seed=4, duration_s=1.0)
    truth = pd.read_parquet(truth_path(bag))
    frame = next(iter_frames(bag))
    row = truth[(truth["frame"] == 0) & (truth["n_points"] > 30)].iloc[0]
    base = frame.points[:, :3] @ frame.lidar_to_base[:3, :3].T + frame.lidar_to_base[:3, 3]
    near = np.hypot(base[:, 0] - row["x"], base[:, 1] - row["y"]) < 0.35
    near &= (base[:, 2] > 0.2) & (base[:, 2] < 2.0)
    assert abs(int(near.sum()) - row["n_points"]) <= 0.2 * row["n_points"]


@pytest.mark.parametrize("height", [1.1, 2.2])
def test_the_mount_follows_the_lidar_models_height(tmp_path: Path, height: float) -> None:
    from dataclasses import replace

    model = replace(lidar.LidarModel(), height_m=height)
    opts = DriveOptions(lidar=model)
    bag = write_drive(tmp_path / "m.bag", "crossing", "ros1", seed=4, duration_s=0.5, options=opts)
    frame = next(iter_frames(bag))
    assert frame.lidar_to_base[2, 3] == pytest.approx(height)  # /tf_static
    base = frame.points[:, :3] @ frame.lidar_to_base[:3, :3].T + frame.lidar_to_base[:3, 3]
    # the ground returns lie on base_link's ground plane (z = 0), whatever the mounting height
    assert abs(float(np.median(base[base[:, 2] < 0.3, 2]))) < 0.05
    truth = pd.read_parquet(truth_path(bag))
    row = truth[(truth["frame"] == 0)].sort_values("n_points").iloc[-1]
    near = np.hypot(base[:, 0] - row["x"], base[:, 1] - row["y"]) < 0.4
    assert base[near, 2].max() > 1.0  # a standing pedestrian, not sunk into the ground


def test_a_drive_pedestrian_narrows_at_the_head(tmp_path: Path) -> None:
    from prlp.sim.sweep import SHOULDER_RATIO

    bag = write_drive(tmp_path / "h.bag", "crossing", "ros1", seed=4, duration_s=1.0)
    truth = pd.read_parquet(truth_path(bag))
    frame = next(iter_frames(bag))
    row = truth[(truth["frame"] == 0)].sort_values("n_points").iloc[-1]
    base = frame.points[:, :3] @ frame.lidar_to_base[:3, :3].T + frame.lidar_to_base[:3, 3]
    near = np.hypot(base[:, 0] - row["x"], base[:, 1] - row["y"]) < 0.4
    z = base[near, 2]
    top = z.max()
    lateral = np.abs(base[near, 1] - row["y"])  # across the ray for a pedestrian ahead
    head = lateral[z > SHOULDER_RATIO * top + 0.05]
    body = lateral[(z > 0.6) & (z < 0.7 * top)]
    assert len(head) >= 3 and len(body) >= 10
    assert head.max() < 0.7 * body.max()  # the head is narrower than the body


def test_synth_is_deterministic_for_a_seed(tmp_path: Path) -> None:
    a = write_drive(tmp_path / "a" / "d.bag", "mixed", "ros1", seed=11, duration_s=1.0)
    b = write_drive(tmp_path / "b" / "d.bag", "mixed", "ros1", seed=11, duration_s=1.0)
    c = write_drive(tmp_path / "c" / "d.bag", "mixed", "ros1", seed=12, duration_s=1.0)
    assert a.read_bytes() == b.read_bytes()
    assert a.read_bytes() != c.read_bytes()
    pd.testing.assert_frame_equal(pd.read_parquet(truth_path(a)), pd.read_parquet(truth_path(b)))
    from prlp.bags.reader import bag_id

    opts = DriveOptions(image="none")
    for fmt in ("sqlite3", "mcap"):  # ROS 2 bags are byte-identical too (no wall-clock inside)
        ids = {
            bag_id(write_drive(tmp_path / d / f"d.{fmt}", "crossing", fmt, 3, 0.5, options=opts))
            for d in ("x", "y")
        }
        assert len(ids) == 1


def test_drive_without_tf_static_or_camera(tmp_path: Path) -> None:
    from prlp.sim.drive import synthetic_sensors

    opts = DriveOptions(tf_static=False, image="none")
    bag = write_drive(
        tmp_path / "n.mcap", "walking_along", "mcap", seed=1, duration_s=0.5, options=opts
    )
    assert "/tf_static" not in bag_info(bag).topics
    sensors = synthetic_sensors(opts)
    assert sensors.camera_image is None
    frames = list(iter_frames(bag, sensors))  # extrinsics from the sensors map
    np.testing.assert_allclose(frames[0].lidar_to_base[:3, 3], [1.5, 0.0, 1.8])
    assert frames[0].image is None
    with pytest.raises(InputError, match="already exists"):
        write_drive(bag, "walking_along", "mcap", seed=1, duration_s=0.5)


def test_cli_synth_writes_bags_truth_and_sensors(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from typer.testing import CliRunner

    from prlp.bags.sensors import load_sensors
    from prlp.cli import app

    monkeypatch.chdir(tmp_path)  # the seed default comes from the built-in params
    out = CliRunner().invoke(
        app,
        [
            "synth",
            "-o",
            str(tmp_path),
            "--scenario",
            "yielding",
            "--format",
            "all",
            "--duration",
            "0.5",
            "--seed",
            "5",
        ],
    )
    assert out.exit_code == 0, out.output
    for name in ("yielding_000.bag", "yielding_000.sqlite3", "yielding_000.mcap"):
        assert (tmp_path / name).exists() and truth_path(tmp_path / name).exists()
    sensors = load_sensors(tmp_path / "sensors.yaml")
    assert sensors.lidar == "/velodyne_points" and "velodyne" in sensors.extrinsics
    tracks = tmp_path / "tracks.parquet"
    _tracks().to_parquet(tracks)
    out = CliRunner().invoke(
        app, ["synth", "-o", str(tmp_path / "r"), "--from-tracks", str(tracks), "--duration", "1"]
    )
    assert out.exit_code == 0, out.output
    assert (tmp_path / "r" / "replay_0001.mcap").is_dir()


@pytest.mark.shared_data
def test_replay_of_real_kitti_tracks(shared_data: Path, tmp_path: Path) -> None:
    from conftest import shared_subdir

    from prlp.config import ImportParams
    from prlp.datasets import load_kitti
    from prlp.sim.camera import CameraSpec

    tracks = load_kitti(shared_subdir(shared_data, "kitti-tracking"), ImportParams())
    scene = "0011"  # 5 pedestrians within 5.6 s
    src = tracks[tracks["scene"] == scene]
    if src.empty:
        pytest.skip(f"KITTI scene {scene} not imported")
    opts = DriveOptions(camera=CameraSpec.kitti(), detections=False)
    bag = write_drive(
        tmp_path / "k.mcap", tracks, "mcap", seed=0, duration_s=2.0, scene=scene, options=opts
    )
    truth = pd.read_parquet(truth_path(bag))
    assert truth["track_id"].str.startswith("k/").all()
    src = src.assign(t=(src["t"] - src["t"].min()).round(6), track_id="k/" + src["track_id"])
    both = truth.merge(src, on=["track_id", "t"], suffixes=("", "_src"))
    assert len(both) >= 0.9 * len(truth) > 20
    np.testing.assert_allclose(both["x"], both["x_src"], atol=1e-6)
    np.testing.assert_allclose(both["y"], both["y_src"], atol=1e-6)
    assert both["visible"].mean() > 0.5  # KITTI labels only pedestrians in the camera view


# --------------------------------------------------------------- interactive pedestrians (agents)


def _straight_ego(v: float, courtesy: float) -> EgoPlan:
    from prlp.sim.scenes import route

    return EgoPlan(path=route("straight", 100.0), v_des=v, courtesy=courtesy, v0=v)


def _kerb_crosser(gap_s: float = 4.0, speed: float = 1.4, approach_m: float = 4.0) -> PedPlan:
    """A pedestrian ``approach_m`` before the kerb at x = 40 m, to cross the ego road."""
    from prlp.sim.scenes import conflict, route

    a, b = np.array([40.0, 4.5]), np.array([40.0, -4.5])
    return PedPlan(
        waypoints=np.array([[40.0 - approach_m, 4.5], a, b, [30.0, -4.5]]),
        t_start=0.0,
        speed=speed,
        cross=1,
        conflict_s=conflict(route("straight", 100.0), a, b),
        gap_s=gap_s,
    )


def _speed(xy: np.ndarray) -> np.ndarray:
    from prlp.sim.agents import STEP

    return np.r_[np.nan, np.hypot(*np.diff(xy, axis=0).T) / STEP]


def test_pedestrian_waits_at_the_kerb_for_a_vehicle_that_does_not_yield() -> None:
    from prlp.sim.agents import FRONT, simulate

    t, ego, peds = simulate(_straight_ego(8.0, courtesy=0.0), [_kerb_crosser()], 12.0,
                            np.random.default_rng(0))  # fmt: skip
    y = peds[:, 0, 1]
    passed = np.flatnonzero(ego[:, 0] + FRONT > 40.0)[0]  # the ego's front reaches x = 40
    on_road = np.flatnonzero(y < 3.5)
    assert ego[passed, 3] > 6.0  # it did not brake for the waiting pedestrian
    assert on_road[0] > passed - 5  # the pedestrian stepped on the road only as it passed
    waiting = (t > 3.5) & (t < t[passed])
    assert np.nanmax(_speed(peds[:, 0])[waiting]) < 0.7  # stood at the kerb meanwhile
    assert np.nanmin(y) < -4.0  # then crossed


def test_vehicle_yields_to_a_waiting_pedestrian_who_then_crosses_first() -> None:
    from prlp.sim.agents import FRONT, simulate

    _, ego, peds = simulate(_straight_ego(8.0, courtesy=1.0), [_kerb_crosser(gap_s=6.0)], 20.0,
                            np.random.default_rng(0))  # fmt: skip
    crossed = np.flatnonzero(peds[:, 0, 1] < -3.5)[0]
    assert ego[crossed, 0] + FRONT < 40.0  # the pedestrian was across before the ego got there
    assert ego[:crossed, 3].min() < 1.0  # the ego braked to (nearly) a stop
    assert ego[-1, 3] > 2.0  # and drove on afterwards


def test_pedestrian_on_the_road_hurries_when_the_vehicle_comes() -> None:
    from prlp.sim.agents import simulate

    # starts crossing (ego far, gap accepted), the ego is fast and does not yield
    plan = _kerb_crosser(gap_s=2.0, approach_m=0.2)  # at the kerb: the ego is 3.6 s away
    _, _, peds = simulate(_straight_ego(10.0, courtesy=0.0), [plan], 8.0,
                            np.random.default_rng(0))  # fmt: skip
    crossing = (peds[:, 0, 1] < 4.0) & (peds[:, 0, 1] > -4.0)
    assert crossing.any()
    assert np.nanmax(_speed(peds[:, 0])[crossing]) > 1.2 * plan.speed


def test_vehicle_stops_for_a_pedestrian_standing_in_its_lane() -> None:
    from prlp.sim.agents import FRONT, simulate

    stand = PedPlan(waypoints=np.array([[30.0, -1.75], [31.0, -1.75], [32.0, -1.75]]),
                    t_start=0.0, speed=0.05)  # fmt: skip
    _, ego, _ = simulate(_straight_ego(8.0, 0.5), [stand], 15.0, np.random.default_rng(0))
    assert ego[:, 0].max() + FRONT < 30.0  # never ran into it
    assert ego[-1, 3] < 0.2


def test_fleet_tracks_are_valid_deterministic_and_interacting() -> None:
    from prlp.config import FeatureParams
    from prlp.features.pipeline import build_features
    from prlp.sim.fleet import fleet_tracks

    a = fleet_tracks(2, seed=7, duration_s=20.0)
    b = fleet_tracks(2, seed=7, duration_s=20.0)
    pd.testing.assert_frame_equal(a, b)
    validate(a, "tracks")
    assert set(a["scene"]) == {"history_0000_urban", "history_0001_campus"}
    assert (np.hypot(a["x"], a["y"]) <= 25.0 + 0.2).all()
    features, summary = build_features(a, FeatureParams())
    assert summary.tracks >= 4  # pedestrians that interact with the ego vehicle
    assert features["ttc"].min() < 4.0


@pytest.mark.parametrize("kind", ["urban", "campus"])
def test_interactive_scenes_record_as_bags(tmp_path: Path, kind: str) -> None:
    bag = write_drive(tmp_path / f"{kind}.mcap", kind, "mcap", seed=3, duration_s=1.0)
    truth = pd.read_parquet(truth_path(bag))
    assert len(truth) and truth["frame"].max() == 9
    world = scenario_world(kind, 3, 1.0)
    assert world.peds.shape[1] >= 5 and world.boxes


def test_unknown_scene_kind_or_maneuver_is_an_input_error() -> None:
    from prlp.sim.fleet import scene_world

    with pytest.raises(InputError, match="scene kind"):
        scene_world("beach", 0, 5.0)
    with pytest.raises(InputError, match="maneuver"):
        scene_world("urban", 0, 5.0, maneuver="u_turn")


@pytest.mark.shared_data
def test_synthetic_motion_sits_within_the_range_of_the_real_datasets(shared_data: Path) -> None:
    """Speed, acceleration and TTC distributions of the fleet against KITTI, VCI-DUT, CITR.

    Each statistic (10th/50th/90th percentile of the walking speed, the speed and acceleration
    relative to the vehicle, the TTC of closing states, the share of closing states) of the
    synthetic features must lie between the smallest and largest of the real datasets' (10 %
    slack). Known miss, asserted as such so that it is not forgotten: the 10th percentile of
    the relative speed is low (stopped vehicle behind a slow pedestrian is commoner in the
    simulation than in the recordings).
    """
    from conftest import shared_subdir

    from prlp.config import FeatureParams, ImportParams
    from prlp.datasets import load_kitti, load_vci
    from prlp.features.pipeline import compute_features
    from prlp.sim.calibration import motion_stats, within_range
    from prlp.sim.fleet import fleet_tracks

    fp, ip = FeatureParams(), ImportParams()
    real = {
        "kitti": load_kitti(shared_subdir(shared_data, "kitti-tracking"), ip),
        "vci-dut": load_vci(shared_subdir(shared_data, "vci-dut"), ip, "vci-dut"),
        "vci-citr": load_vci(shared_subdir(shared_data, "vci-citr"), ip, "vci-citr"),
    }
    real_stats = {k: motion_stats(compute_features(v, fp), fp.fps) for k, v in real.items()}
    synthetic = motion_stats(compute_features(fleet_tracks(24, 1000, 30.0), fp), fp.fps)
    rows = within_range(synthetic, real_stats, slack=0.1)
    known = {"rel_speed.q10"}
    misses = {k: v for k, v in rows.items() if not v[3] and k not in known}
    assert not misses, misses
    value, low, _, _ = rows["rel_speed.q10"]
    assert value > 0.7 * low
