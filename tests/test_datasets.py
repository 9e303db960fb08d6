"""Dataset adapters: both frame conversions on hand-made files, then the real public data."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import shared_subdir

from prlp.config import FeatureParams, ImportParams, InteractionRule
from prlp.datasets import load_kitti, load_vci
from prlp.datasets.kitti import camera_to_vehicle, parse_calibration
from prlp.datasets.vci import VCI_FPS, ego_motion, find_clips, to_vehicle_frame
from prlp.errors import InputError
from prlp.features import compute_features

PARAMS = ImportParams()

# Idealised KITTI calibration: velodyne 0.27 m behind and 0.08 m above the camera, IMU 0.81 m
# behind, 0.32 m right of and 0.80 m below the velodyne (close to the real rig).
CALIB = """\
P0: 721.5 0 609.6 0 0 721.5 172.9 0 0 0 1 0
R_rect 1 0 0 0 1 0 0 0 1
Tr_velo_cam 0 -1 0 0 0 0 -1 -0.08 1 0 0 -0.27
Tr_imu_velo 1 0 0 -0.81 0 1 0 0.32 0 0 1 -0.80
"""


def label(frame: int, tid: int, kind: str, xyz: tuple[float, float, float]) -> str:
    """A KITTI tracking label line with the box's bottom centre at camera ``xyz``."""
    x, y, z = xyz
    return f"{frame} {tid} {kind} 0 0 0.0 100 100 150 200 1.7 0.6 0.8 {x} {y} {z} 0.0"


def write_kitti(root: Path, lines: list[str], frames: int = 3) -> Path:
    for sub in ("label", "calib", "oxts"):
        (root / sub).mkdir(parents=True, exist_ok=True)
    (root / "label" / "0000.txt").write_text("\n".join(lines) + "\n")
    (root / "calib" / "0000.txt").write_text(CALIB)
    oxts = np.zeros((frames, 30))
    oxts[:, 8] = 7.5  # vf
    oxts[:, 22] = 0.1  # wu
    np.savetxt(root / "oxts" / "0000.txt", oxts)
    return root


def test_kitti_pedestrian_ahead_left_comes_out_ahead_left(tmp_path: Path) -> None:
    # Camera frame: x right, y down, z forward. 3 m left, 10 m ahead, on the ground.
    root = write_kitti(
        tmp_path / "kitti",
        [
            label(0, 4, "Pedestrian", (-3.0, 1.6, 10.0)),
            label(1, 4, "Pedestrian", (-3.0, 1.6, 9.0)),
            label(1, 5, "Car", (2.0, 1.6, 12.0)),
            label(2, 6, "Pedestrian", (1.0, 1.6, -5.0)),  # behind the vehicle
            label(2, 7, "Pedestrian", (0.0, 1.6, 80.0)),  # beyond max_range_m
            "2 -1 DontCare -1 -1 -10 0 0 1 1 -1000 -1000 -1000 -10 -1 -1 -1",
        ],
    )
    df = load_kitti(root, PARAMS)
    assert df["track_id"].unique().tolist() == ["kitti:0000:4"]
    first = df.iloc[0]
    # velo = (z + 0.27, -x, -(y + 0.08)); imu = velo - (-0.81, 0.32, -0.80)
    assert first["x"] == pytest.approx(10.0 + 0.27 + 0.81)
    assert first["y"] == pytest.approx(3.0 - 0.32)
    assert first["x"] > 0 and first["y"] > 0
    assert df["t"].tolist() == [0.0, 0.1]
    assert df["ego_speed"].tolist() == [7.5, 7.5] and df["ego_yaw_rate"].tolist() == [0.1, 0.1]
    assert (df["dataset"] == "kitti").all() and (df["scene"] == "0000").all()
    assert df["source"].iloc[0] == "kitti/label/0000.txt"


def test_kitti_transform_is_the_inverse_of_the_calibration_chain(tmp_path: Path) -> None:
    path = tmp_path / "calib.txt"
    path.write_text(CALIB)
    transform = camera_to_vehicle(parse_calibration(path), path)
    imu_point = np.array([11.0, 2.0, -0.9, 1.0])
    chain = np.eye(4)
    chain[:3, :] = np.array([0, -1, 0, 0, 0, 0, -1, -0.08, 1, 0, 0, -0.27]).reshape(3, 4)
    imu_velo = np.eye(4)
    imu_velo[:3, :] = np.array([1, 0, 0, -0.81, 0, 1, 0, 0.32, 0, 0, 1, -0.80]).reshape(3, 4)
    np.testing.assert_allclose(transform @ (chain @ imu_velo @ imu_point), imu_point)


def test_kitti_errors_name_the_file(tmp_path: Path) -> None:
    root = write_kitti(tmp_path / "k", [label(5, 1, "Pedestrian", (0.0, 1.6, 10.0))], frames=3)
    with pytest.raises(InputError, match=r"oxts/0000.txt: has 3 records but 0000.txt uses frame 5"):
        load_kitti(root, PARAMS)
    (root / "calib" / "0000.txt").write_text("R_rect 1 0 0 0 1 0 0 0 1\n")
    (root / "label" / "0000.txt").write_text(label(0, 1, "Pedestrian", (0.0, 1.6, 10.0)) + "\n")
    with pytest.raises(InputError, match=r"calib/0000.txt: calibration has no Tr_velo_cam"):
        load_kitti(root, PARAMS)
    with pytest.raises(InputError, match="no calib/ folder"):
        (root / "calib" / "0000.txt").unlink()
        (root / "calib").rmdir()
        load_kitti(root, PARAMS)
    with pytest.raises(InputError, match="no such KITTI folder"):
        load_kitti(tmp_path / "missing", PARAMS)


def test_vci_left_handed_rule_heading_east_and_south() -> None:
    # Drone frame: +y is down on the image. Car at the origin heading +x (east on the image):
    # a pedestrian 10 m east and 3 m up the image (north) is ahead-left of it.
    x, y = to_vehicle_frame(np.array([10.0]), np.array([-3.0]), 0.0, 0.0, 0.0, 1.0)
    assert x[0] == pytest.approx(11.0) and y[0] == pytest.approx(3.0)
    # Heading +y (south on the image): its left is east (+x).
    x, y = to_vehicle_frame(np.array([3.0]), np.array([10.0]), 0.0, 0.0, np.pi / 2, 1.0)
    assert x[0] == pytest.approx(11.0) and y[0] == pytest.approx(3.0)


def test_vci_yaw_rate_is_left_positive() -> None:
    # psi growing turns the car towards +y (down the image), i.e. to its right.
    veh = pd.DataFrame({"frame": np.arange(10), "psi_est": 0.05 * np.arange(10) * 30 / 29.97})
    np.testing.assert_allclose(ego_motion(veh, 29.97)["yaw_rate"], -1.5)


def write_vci_clip(folder: Path, clip: str = "intersection_01") -> Path:
    """Two driving cars (east- and westbound), one parked car, two pedestrians."""
    folder.mkdir(parents=True, exist_ok=True)
    frames = np.arange(60)
    speed = 2.0
    dt = 1 / VCI_FPS["vci-dut"]
    east = pd.DataFrame(
        {
            "id": 0,
            "frame": frames,
            "label": "veh",
            "x_est": speed * dt * frames,
            "y_est": 10.0,
            "psi_est": 0.0,
            "vel_est": speed,
        }
    )
    parked = pd.DataFrame(
        {
            "id": 1,
            "frame": frames,
            "label": "veh",
            "x_est": 30.0,
            "y_est": 10.0,
            "psi_est": np.pi,
            "vel_est": 0.0,
        }
    )
    west = pd.DataFrame(
        {
            "id": 2,
            "frame": frames,
            "label": "veh",
            "x_est": 40.0 - speed * dt * frames,
            "y_est": 12.0,
            "psi_est": np.pi,
            "vel_est": speed,
        }
    )
    pd.concat([east, parked, west]).to_csv(folder / f"{clip}_traj_veh_filtered.csv", index=False)
    still = pd.DataFrame(
        {
            "id": 0,
            "frame": frames,
            "label": "ped",
            "x_est": 15.0,
            "y_est": 7.0,
            "vx_est": 0.0,
            "vy_est": 0.0,
        }
    )
    behind = pd.DataFrame(
        {
            "id": 1,
            "frame": frames,
            "label": "ped",
            "x_est": -20.0,
            "y_est": 10.0,
            "vx_est": 0.0,
            "vy_est": 0.0,
        }
    )
    path = folder / f"{clip}_traj_ped_filtered.csv"
    pd.concat([still, behind]).to_csv(path, index=False)
    return path


def test_vci_every_driving_vehicle_is_an_ego_in_turn(tmp_path: Path) -> None:
    write_vci_clip(tmp_path / "clips")
    df = load_vci(tmp_path / "clips", PARAMS)
    assert sorted(df["track_id"].unique()) == [
        "vci-dut:intersection_01:v0:p0",
        "vci-dut:intersection_01:v2:p0",
    ]
    assert sorted(df["scene"].unique()) == ["intersection_01/veh0", "intersection_01/veh2"]
    east = df[df["scene"] == "intersection_01/veh0"]
    west = df[df["scene"] == "intersection_01/veh2"]
    # 3 m north of both roads' lines: left of the eastbound car, right of the westbound one.
    np.testing.assert_allclose(east["y"], 3.0)
    np.testing.assert_allclose(west["y"], -5.0)
    assert east["x"].iloc[0] == pytest.approx(16.0)  # 15 m ahead of the centre, 1 m axle offset
    assert (east["x"].diff().dropna() < 0).all()  # the car approaches the standing pedestrian
    assert east["t"].iloc[0] == 0.0 and (east["ego_speed"] == 2.0).all()
    assert (df["dataset"] == "vci-dut").all()


def test_vci_dataset_detection_and_override(tmp_path: Path) -> None:
    write_vci_clip(tmp_path / "a", "front_interaction_01")
    assert load_vci(tmp_path / "a", PARAMS)["dataset"].iloc[0] == "vci-citr"
    assert load_vci(tmp_path / "a", PARAMS, "vci-dut")["dataset"].iloc[0] == "vci-dut"
    write_vci_clip(tmp_path / "b", "clip_7")
    with pytest.raises(InputError, match="pass --dataset"):
        load_vci(tmp_path / "b", PARAMS)
    with pytest.raises(InputError, match="unknown VCI dataset 'vci-x'"):
        load_vci(tmp_path / "b", PARAMS, "vci-x")


def test_vci_single_clip_file_and_field_of_view(tmp_path: Path) -> None:
    ped = write_vci_clip(tmp_path / "one")
    narrow = ImportParams.model_validate({"vci": {"fov_y_abs_m": 4.0}})
    df = load_vci(ped, narrow)
    assert df["scene"].unique().tolist() == ["intersection_01/veh0"]  # |y| = 5 is outside
    assert find_clips(ped)[0].name == "intersection_01"


# ---- the real public data --------------------------------------------------------------------


def test_kitti_public_pedestrians_are_ahead(shared_data: Path) -> None:
    df = load_kitti(shared_subdir(shared_data, "kitti-tracking"), PARAMS)
    assert (df["x"] > 0).all()
    assert (np.hypot(df["x"], df["y"]) <= PARAMS.kitti.max_range_m).all()
    assert df["track_id"].nunique() > 50 and df["scene"].nunique() >= 10
    assert df["ego_speed"].between(-1, 30).all()  # m/s: a city drive
    assert df["ego_yaw_rate"].abs().max() < 1.0  # rad/s


def test_kitti_public_relative_velocity_matches_the_oxts_speed(shared_data: Path) -> None:
    # With the car driving (vf > 3 m/s), pedestrians walk slowly: the relative velocity along x
    # is about -vf. This checks the camera -> vehicle axes and the OXTS column together.
    tracks = load_kitti(shared_subdir(shared_data, "kitti-tracking"), PARAMS)
    features = compute_features(tracks, FeatureParams(interaction=InteractionRule(enabled=False)))
    moving = features[(features["frame"] > 0) & (features["ego_speed"] > 3.0)]
    assert len(moving) > 200
    residual = (moving["vx"] + moving["ego_speed"]).median()
    assert abs(residual) < 0.6, residual  # measured: -0.2 m/s
    assert moving["vx"].median() < -3.0


def rotated_velocity_error(tracks: pd.DataFrame, clip_ped: Path, fps: float) -> dict[str, float]:
    """Compare d/dt of converted positions with the dataset's velocities, ego motion included.

    In the ego frame (``h`` = heading, ``l`` = left, yaw rate ``w``), the relative position
    ``r = (d·h, d·l)`` with ``d = p_ped − p_rear`` moves as
    ``dx/dt = (v_ped − v_rear)·h + w·y`` and ``dy/dt = (v_ped − v_rear)·l − w·x``.
    ``v_ped`` is the dataset's ``vx_est, vy_est``; ``v_rear`` the rear axle's velocity from the
    vehicle's track. Returns median errors with this model and without the ego-motion terms.
    """
    peds = pd.read_csv(clip_ped)
    vehs = pd.read_csv(str(clip_ped).replace("_ped_", "_veh_"))
    errors, naive, agree = [], [], []
    for tid, g in tracks.groupby("track_id"):
        vid, pid = (int(s[1:]) for s in tid.split(":")[-2:])
        veh = vehs[vehs["id"] == vid].sort_values("frame").set_index("frame")
        ped = peds[peds["id"] == pid].set_index("frame")
        tv = veh.index.to_numpy() / fps
        psi_v = veh["psi_est"].to_numpy()
        rear_vx = np.gradient(veh["x_est"].to_numpy() - np.cos(psi_v), tv)
        rear_vy = np.gradient(veh["y_est"].to_numpy() - np.sin(psi_v), tv)
        rear = pd.DataFrame({"vx": rear_vx, "vy": rear_vy}, index=veh.index)
        g = g.sort_values("frame")
        frames = g["frame"].to_numpy()
        inner = np.r_[False, (np.diff(frames) == 1)[1:] & (np.diff(frames) == 1)[:-1], False]
        if inner.sum() < 5:
            continue
        t, x, y, causal_w = (g[c].to_numpy() for c in ("t", "x", "y", "ego_yaw_rate"))
        # the kinematic identity holds at an instant: the central yaw rate of the vehicle file
        # (the adapter's own is a backward difference, what a vehicle knows; checked beside)
        central = pd.Series(-np.gradient(np.unwrap(psi_v), tv), index=veh.index)
        w = central.loc[frames].to_numpy()
        agree.append((w, causal_w))
        psi = veh.loc[frames, "psi_est"].to_numpy()
        h = np.column_stack([np.cos(psi), np.sin(psi)])
        left = np.column_stack([np.sin(psi), -np.cos(psi)])
        v_ped = ped.loc[frames, ["vx_est", "vy_est"]].to_numpy()
        d = v_ped - rear.loc[frames, ["vx", "vy"]].to_numpy()
        measured = np.column_stack([np.gradient(x, t), np.gradient(y, t)])
        model = np.column_stack([(d * h).sum(1) + w * y, (d * left).sum(1) - w * x])
        rotated_only = np.column_stack([(v_ped * h).sum(1), (v_ped * left).sum(1)])
        errors.append(np.linalg.norm(measured - model, axis=1)[inner])
        naive.append(np.linalg.norm(measured - rotated_only, axis=1)[inner])
    return {
        "median": float(np.median(np.concatenate(errors))),
        "p90": float(np.quantile(np.concatenate(errors), 0.9)),
        "naive_median": float(np.median(np.concatenate(naive))),
        "yaw_rate_correlation": float(
            np.corrcoef(*(np.concatenate(side) for side in zip(*agree, strict=True)))[0, 1]
        ),
    }


@pytest.mark.parametrize(
    ("folder", "clip", "dataset"),
    [
        ("vci-dut", "trajectories_filtered/intersection_01", "vci-dut"),
        ("vci-dut", "trajectories_filtered/roundabout_01", "vci-dut"),
        ("vci-citr", "trajectories_filtered/vci_front/front_interaction_01", "vci-citr"),
        ("vci-citr", "trajectories_filtered/vci_lat_bi/bidirection_normal_driving_02", "vci-citr"),
    ],
)
def test_vci_public_velocities_agree_with_converted_positions(
    shared_data: Path, folder: str, clip: str, dataset: str
) -> None:
    ped = shared_subdir(shared_data, folder) / f"{clip}_traj_ped_filtered.csv"
    if not ped.exists():
        pytest.skip(f"{ped} not found")
    tracks = load_vci(ped, PARAMS)
    assert (tracks["dataset"] == dataset).all()
    assert tracks["x"].between(0, 30).all() and (tracks["y"].abs() <= 15).all()
    err = rotated_velocity_error(tracks, ped, VCI_FPS[dataset])
    # Measured: 0.13-0.19 m/s median (the dataset's own velocity-vs-position noise); without the
    # ego-motion terms the error is 3-5 m/s, and a wrong handedness or yaw sign breaks it too.
    assert err["median"] < 0.3, err
    assert err["p90"] < 0.6, err
    assert err["naive_median"] > 5 * err["median"], err
    # the adapter's causal yaw rate (one-frame backward difference): the same signal and sign,
    # noisier than the two-frame central one (measured pooled correlation 0.80-0.87)
    assert err["yaw_rate_correlation"] > 0.7, err


def test_the_vci_yaw_rate_uses_no_later_frame() -> None:
    """A vehicle knows its yaw rate at frame k from the headings up to frame k."""
    frames = np.arange(30)
    psi = 0.02 * frames
    veh = pd.DataFrame({"frame": frames, "psi_est": psi})
    later = veh.assign(psi_est=np.where(frames == 21, psi + 0.5, psi))  # only frame 21 changes
    a, b = ego_motion(veh, 23.976)["yaw_rate"], ego_motion(later, 23.976)["yaw_rate"]
    np.testing.assert_array_equal(a[:21], b[:21])
    assert a[21] != b[21]
