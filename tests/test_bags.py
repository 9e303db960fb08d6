"""Bag reading: formats, decoding, frame alignment, extrinsics, ego motion, sensors file, CLI."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
from conftest import shared_subdir

from prlp.bags import decode
from prlp.bags.ego import read_ego_motion
from prlp.bags.fixtures import CAMERA_XYZ, LIDAR_XYZ, START_NS, fixed_track_perceive, make_bag
from prlp.bags.reader import bag_files, bag_id, bag_info
from prlp.bags.sensors import Extrinsic, Sensors, autodetect, load_sensors
from prlp.bags.stream import FrameStats, frame_to_base, iter_frames
from prlp.bags.write import FORMATS, bag_target
from prlp.errors import BagError, ConfigError

REPO = Path(__file__).resolve().parent.parent


def _bag(tmp_path: Path, fmt: str, name: str = "drive", **kw) -> Path:
    return make_bag(bag_target(tmp_path, name, fmt), fmt, **kw)


# ------------------------------------------------------------------------------ decoding
def _cloud_msg(rec: np.ndarray, fields, *, height=1, row_step=None, bigendian=False):
    data = rec.view(np.uint8).reshape(-1)
    return SimpleNamespace(
        fields=[SimpleNamespace(name=n, offset=o, datatype=d, count=1) for n, o, d in fields],
        is_bigendian=bigendian,
        point_step=rec.dtype.itemsize,
        width=len(rec) // height,
        height=height,
        row_step=row_step if row_step is not None else rec.dtype.itemsize * (len(rec) // height),
        data=data,
    )


def test_pointcloud2_any_layout_and_endianness() -> None:
    dtype = np.dtype(
        {
            "names": ["x", "y", "z", "intensity"],
            "formats": [">f4", ">f4", ">f4", ">f8"],
            "offsets": [0, 4, 8, 16],
            "itemsize": 32,
        }
    )
    rec = np.zeros(5, dtype)
    rec["x"], rec["y"], rec["z"], rec["intensity"] = np.arange(5), -np.arange(5), 2.0, 0.5
    out = decode.pointcloud2_xyzi(
        _cloud_msg(
            rec, [("x", 0, 7), ("y", 4, 7), ("z", 8, 7), ("intensity", 16, 8)], bigendian=True
        )
    )
    assert out.dtype == np.float32 and out.shape == (5, 4)
    np.testing.assert_array_equal(out[:, 0], np.arange(5))
    np.testing.assert_array_equal(out[:, 1], -np.arange(5))
    assert np.all(out[:, 3] == 0.5)


def test_pointcloud2_organized_with_row_padding_and_no_intensity() -> None:
    dtype = np.dtype(
        {"names": ["x", "y", "z"], "formats": ["<f4"] * 3, "offsets": [0, 4, 8], "itemsize": 12}
    )
    rec = np.zeros(6, dtype)
    rec["x"] = np.arange(6)
    raw = rec.view(np.uint8).reshape(2, 36)
    padded = np.zeros((2, 40), np.uint8)
    padded[:, :36] = raw
    msg = _cloud_msg(rec, [("x", 0, 7), ("y", 4, 7), ("z", 8, 7)], height=2, row_step=40)
    msg.data = padded.reshape(-1)
    out = decode.pointcloud2_xyzi(msg)
    np.testing.assert_array_equal(out[:, 0], np.arange(6))
    assert np.all(out[:, 3] == 0)


def test_pointcloud2_without_xyz_or_short_payload_is_an_error() -> None:
    dtype = np.dtype(
        {"names": ["x", "y"], "formats": ["<f4"] * 2, "offsets": [0, 4], "itemsize": 8}
    )
    with pytest.raises(ValueError, match="no field"):
        decode.pointcloud2_xyzi(_cloud_msg(np.zeros(3, dtype), [("x", 0, 7), ("y", 4, 7)]))
    dtype = np.dtype(
        {"names": ["x", "y", "z"], "formats": ["<f4"] * 3, "offsets": [0, 4, 8], "itemsize": 12}
    )
    msg = _cloud_msg(np.zeros(4, dtype), [("x", 0, 7), ("y", 4, 7), ("z", 8, 7)])
    msg.data = msg.data[:20]
    with pytest.raises(ValueError, match="payload"):
        decode.pointcloud2_xyzi(msg)


def test_camera_info_zero_focal_length_is_rejected() -> None:
    k = np.zeros(9)
    msg = SimpleNamespace(p=np.zeros(12), k=k, width=640, height=480)
    with pytest.raises(ValueError, match="focal length"):
        decode.camera_intrinsics(msg)


# -------------------------------------------------------------------------- formats + frames
@pytest.mark.parametrize("fmt", FORMATS)
def test_all_formats_round_trip_with_alignment(tmp_path: Path, fmt: str) -> None:
    bag = _bag(tmp_path, fmt, camera_hz=15.0, camera_offset_s=0.01, detections=True)
    info = bag_info(bag)
    assert info.format == fmt
    assert info.message_counts["/velodyne_points"] == 5
    assert info.topics["/detections"][0] == "vision_msgs/msg/Detection2DArray"
    stats = FrameStats()
    frames = list(iter_frames(bag, stats=stats))
    assert [f.index for f in frames] == [0, 1, 2, 3, 4]
    assert stats.n_frames == 5 and stats.frames_without_image == 0
    for f in frames:
        sweep_t = f.index / 10.0
        assert f.t == pytest.approx(sweep_t)
        assert f.stamp_ns == START_NS + round(sweep_t * 1e9)
        assert f.points is not None and f.points.shape == (200, 4)
        assert f.points[0, 3] == f.index  # the cloud of this sweep
        # nearest image in header time: images at 0.01 + k/15 s
        img_times = 0.01 + np.arange(10) / 15.0
        expect = int(np.argmin(np.abs(img_times - sweep_t)))
        assert f.image is not None and f.image[0, 0, 0] == expect
        assert f.extras["image_dt_s"] == pytest.approx(img_times[expect] - sweep_t, abs=1e-6)
        # ego interpolated from 50 Hz odometry: x = 2 t, yaw = 0.1 t
        assert f.ego is not None
        assert f.ego.x == pytest.approx(2.0 * sweep_t, abs=1e-6)
        assert f.ego.yaw == pytest.approx(0.1 * sweep_t, abs=1e-6)
        assert f.ego.speed == pytest.approx(2.0) and f.ego.yaw_rate == pytest.approx(0.1)
        assert f.detections is not None and f.detections.shape == (1, 5)
        np.testing.assert_allclose(f.detections[0, :4], [100, 50, 120, 110])
        assert f.camera is not None and f.camera.k[0, 0] == 400.0


@pytest.mark.parametrize("fmt", FORMATS)
def test_compressed_bags(tmp_path: Path, fmt: str) -> None:
    plain = _bag(tmp_path / "plain", fmt, sweeps=10, camera_hz=10.0)
    packed = _bag(tmp_path / "packed", fmt, sweeps=10, camera_hz=10.0, compress=True)
    size = [sum(f.stat().st_size for f in bag_files(b)) for b in (plain, packed)]
    assert size[1] < 0.8 * size[0]
    a, b = list(iter_frames(plain)), list(iter_frames(packed))
    assert len(a) == len(b) == 10
    for fa, fb in zip(a, b, strict=True):
        np.testing.assert_array_equal(fa.points, fb.points)
        np.testing.assert_array_equal(fa.image, fb.image)


def test_compressed_images_and_camera_only_trigger(tmp_path: Path) -> None:
    bag = _bag(tmp_path, "mcap", lidar=False, camera_hz=10.0, compressed=True)
    frames = list(iter_frames(bag))
    assert len(frames) == 6  # images trigger the frames when there is no LiDAR
    assert all(f.points is None and f.image is not None for f in frames)
    assert [int(f.image[2, 2, 0]) for f in frames] == pytest.approx(list(range(6)), abs=3)
    assert frames[0].image.shape == (240, 320, 3)


def test_extrinsics_from_tf_static_chain(tmp_path: Path) -> None:
    frame = next(iter_frames(_bag(tmp_path, "ros1", camera_hz=10.0)))
    np.testing.assert_allclose(frame.lidar_to_base[:3, 3], LIDAR_XYZ)
    np.testing.assert_allclose(frame.lidar_to_base[:3, :3], np.eye(3), atol=1e-12)
    cam = frame.camera.camera_to_base
    np.testing.assert_allclose(cam[:3, 3], CAMERA_XYZ)
    # optical z (forward) → base x, optical x (right) → base −y, optical y (down) → base −z
    np.testing.assert_allclose(cam[:3, :3] @ [0, 0, 1], [1, 0, 0], atol=1e-9)
    np.testing.assert_allclose(cam[:3, :3] @ [1, 0, 0], [0, -1, 0], atol=1e-9)
    np.testing.assert_allclose(cam[:3, :3] @ [0, 1, 0], [0, 0, -1], atol=1e-9)


def test_extrinsics_fallback_from_sensors_file(tmp_path: Path) -> None:
    bag = _bag(tmp_path, "sqlite3", tf_static=False)
    sensors = Sensors(
        lidar="/velodyne_points",
        odometry="/odom",
        extrinsics={"velodyne": Extrinsic(xyz=(1.0, 0.5, 2.0), rpy=(0.0, 0.0, np.pi / 2))},
    )
    frame = next(iter_frames(bag, sensors))
    np.testing.assert_allclose(frame.lidar_to_base[:3, 3], [1.0, 0.5, 2.0])
    np.testing.assert_allclose(frame.lidar_to_base[:3, :3] @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    with pytest.raises(BagError, match="no transform from the LiDAR frame 'velodyne'"):
        list(iter_frames(bag, Sensors(lidar="/velodyne_points")))


def test_tf_static_wins_over_the_fallback_and_chains_compose() -> None:
    r90 = decode.homogeneous(decode.rpy_matrix(0, 0, np.pi / 2), (1.0, 0.0, 0.0))
    tree = {"a": ("b", r90), "b": ("base_link", decode.homogeneous(np.eye(3), (0, 0, 2.0)))}
    out = frame_to_base("/a", "base_link", tree, {"a": Extrinsic(xyz=(9, 9, 9))})
    np.testing.assert_allclose(out @ [1, 0, 0, 1], [1, 1, 2, 1], atol=1e-12)
    assert frame_to_base("c", "base_link", tree, {}) is None


def test_nan_points_are_dropped_and_counted(tmp_path: Path) -> None:
    def cloud(k: int) -> np.ndarray:
        pts = np.ones((50, 4), np.float32)
        pts[: k + 1, 0] = np.nan
        pts[-1, 2] = np.inf
        return pts

    stats = FrameStats()
    frames = list(iter_frames(_bag(tmp_path, "mcap", cloud=cloud), stats=stats))
    assert [len(f.points) for f in frames] == [48, 47, 46, 45, 44]
    assert stats.dropped_points == sum(k + 2 for k in range(5))
    assert all(np.isfinite(f.points).all() for f in frames)


def test_frames_without_odometry_have_no_ego(tmp_path: Path) -> None:
    frames = list(iter_frames(_bag(tmp_path, "ros1", odom_hz=0.0)))
    assert frames and all(f.ego is None for f in frames)


# ------------------------------------------------------------------------------ ego motion
def test_ego_motion_from_gps_and_imu(tmp_path: Path) -> None:
    bag = _bag(tmp_path, "ros1", sweeps=20, odom_hz=0.0, gps_hz=5.0)
    ego = read_ego_motion(bag)  # autodetect: no odometry → NavSatFix + Imu
    assert list(ego.columns) == ["stamp_ns", "t", "x", "y", "yaw", "speed", "yaw_rate"]
    assert ego["speed"].median() == pytest.approx(2.0, rel=1e-3)
    assert ego["yaw"].median() == pytest.approx(0.3, abs=1e-9)  # from the IMU
    heading = np.arctan2(ego["y"].iloc[-1], ego["x"].iloc[-1])
    assert heading == pytest.approx(0.3, abs=1e-3)  # east-north frame from lat/lon


def test_ego_motion_prefers_odometry(tmp_path: Path) -> None:
    ego = read_ego_motion(_bag(tmp_path, "mcap", gps_hz=5.0))
    assert len(ego) == 27  # the 50 Hz odometry, not the 5 Hz GPS
    np.testing.assert_allclose(ego["x"], 2.0 * ego["t"], atol=1e-9)


@pytest.mark.shared_data
@pytest.mark.parametrize(
    ("name", "odom", "n", "min_path_m"),
    [
        ("test1.bag", "/husky_velocity_controller/odom", 3952, 300.0),
        ("test2.bag", "/jackal_velocity_controller/odom", 3060, 50.0),
    ],
)
def test_real_bags_ego_motion_but_no_perception(
    shared_data: Path, tmp_path: Path, name: str, odom: str, n: int, min_path_m: float
) -> None:
    bag = shared_subdir(shared_data, "bags") / name
    ego = read_ego_motion(bag)
    assert len(ego) == n
    assert ego["stamp_ns"].is_monotonic_increasing
    path = np.hypot(np.diff(ego["x"]), np.diff(ego["y"])).sum()
    assert path > min_path_m
    assert 0.3 < ego["speed"].abs().mean() < 3.0  # a small ground robot
    assert autodetect({odom: "nav_msgs/msg/Odometry"}).odometry == odom
    with pytest.raises(BagError, match=r"test\d\.bag: no LiDAR or camera topic"):
        list(iter_frames(bag))
    from prlp.bags.ingest import ingest_bags

    manifest = ingest_bags([bag], tmp_path / "out", progress=False, perceive=_standin)
    row = manifest.rows[0]
    assert row.status == "quarantined" and "no LiDAR or camera topic" in row.error
    assert row.message_counts[odom] == n and row.duration_s > 60


@pytest.mark.shared_data
def test_gps_ego_of_real_bag(shared_data: Path) -> None:
    bag = shared_subdir(shared_data, "bags") / "test1.bag"
    ego = read_ego_motion(bag, Sensors(gps="/fix", imu="/imu/data"))
    assert len(ego) > 900
    span = np.hypot(ego["x"].max() - ego["x"].min(), ego["y"].max() - ego["y"].min())
    assert 20 < span < 1000  # metres, a campus-scale drive


# ------------------------------------------------------------------------------- sensors file
def test_sensors_file_unknown_key_is_an_error(tmp_path: Path) -> None:
    path = tmp_path / "sensors.yaml"
    path.write_text("lidar: /points\nlidarr: /typo\n")
    with pytest.raises(ConfigError, match=r"sensors.yaml: unknown key 'lidarr'"):
        load_sensors(path)
    path.write_text("extrinsics:\n  velodyne: {xyz: [1, 2], rpy: [0, 0, 0]}\n")
    with pytest.raises(ConfigError, match=r"extrinsics\.velodyne\.xyz"):
        load_sensors(path)


def test_example_sensors_file_loads() -> None:
    sensors = load_sensors(REPO / "prlp" / "bags" / "sensors.example.yaml")
    assert sensors.lidar == "/velodyne_points" and sensors.base_frame == "base_link"
    np.testing.assert_allclose(sensors.extrinsics["velodyne"].matrix()[:3, 3], [1.5, 0, 1.8])


def test_bag_id_is_a_stable_content_hash(tmp_path: Path) -> None:
    a = _bag(tmp_path / "a", "mcap")
    b = _bag(tmp_path / "b", "mcap")
    c = _bag(tmp_path / "c", "mcap", sweeps=6)
    assert bag_id(a) == bag_id(b) != bag_id(c)
    assert bag_id(a).startswith("sha256:") and len(bag_id(a)) == 7 + 64
    # a file's id is its sha256; folders are framed: no folder shares an id with a file or
    # with another folder whose bytes concatenate the same
    import hashlib

    one = tmp_path / "one.bag"
    one.write_bytes(b"abc")
    assert bag_id(one) == "sha256:" + hashlib.sha256(b"abc").hexdigest()
    empty_dir, empty_file = tmp_path / "empty_dir", tmp_path / "empty.bag"
    empty_dir.mkdir()
    empty_file.write_bytes(b"")
    assert bag_id(empty_dir) != bag_id(empty_file)


# ------------------------------------------------------------------------------------ ingest
def _standin(frames, params, *, scene, dataset):
    """Perception stand-in: one 'pedestrian' at the cloud's first point, tracked through."""
    rows = [
        {
            "dataset": dataset,
            "scene": scene,
            "track_id": f"{scene}:0",
            "frame": f.index,
            "t": f.t,
            "x": float(f.points[:, 0].mean()),
            "y": 0.0,
            "ego_speed": f.ego.speed if f.ego else None,
            "ego_yaw_rate": None,
            "source": "lidar",
        }
        for f in frames
    ]
    return pd.DataFrame(rows)


def test_ingest_bags_writes_tracks_and_manifest(tmp_path: Path) -> None:
    from prlp.bags.ingest import Manifest, ingest_bag, ingest_bags
    from prlp.bags.partitions import collect_tracks, scene_id

    bags = [_bag(tmp_path / "in", fmt, name=f"d{i}") for i, fmt in enumerate(FORMATS)]
    result = ingest_bag(bags[0], None, perceive=_standin)
    assert result.ok and result.row.frames == 5 and result.row.tracks == 1
    assert result.raise_for_status() is result
    manifest = ingest_bags(bags, tmp_path / "out", progress=False, perceive=_standin)
    assert [r.status for r in manifest.rows] == ["ingested"] * 3
    tracks = collect_tracks(tmp_path / "out")
    assert len(tracks) == 15 and tracks["bag_id"].nunique() == 3
    assert sorted(tracks["scene"].unique()) == sorted(scene_id(b, bag_id(b)) for b in bags)
    for row in manifest.rows:  # one content-addressed partition per bag
        assert row.partition == f"tracks/{row.bag_id.removeprefix('sha256:')}.parquet"
        assert (tmp_path / "out" / row.partition).is_file()
    back = Manifest.read(tmp_path / "out" / "manifest.parquet")
    assert back.rows == manifest.rows
    assert back.rows[1].format == "sqlite3" and back.rows[1].message_counts["/odom"] == 27


def test_same_content_twice_is_recorded_once(tmp_path: Path) -> None:
    from prlp.bags.ingest import ingest_bags

    a = _bag(tmp_path / "a", "ros1")
    b = _bag(tmp_path / "b", "ros1")
    from prlp.bags.partitions import collect_tracks

    manifest = ingest_bags([a, b], tmp_path / "out", progress=False, perceive=_standin)
    assert [r.status for r in manifest.rows] == ["ingested"]  # one row per bag id
    assert manifest.duplicates == {str(b): str(a)}
    assert len(pd.read_parquet(tmp_path / "out" / "manifest.parquet")) == 1
    assert len(collect_tracks(tmp_path / "out")) == 5


# --------------------------------------------------------------------------------------- CLI
def test_cli_bag_info_and_ego(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from prlp.cli import app

    bag = _bag(tmp_path, "mcap", camera_hz=10.0)
    out = CliRunner().invoke(app, ["bag", "info", str(bag)])
    assert out.exit_code == 0, out.output
    assert "format=mcap" in out.output and "/velodyne_points" in out.output
    assert "sensor_msgs/msg/PointCloud2" in out.output
    ego_file = tmp_path / "ego.parquet"
    out = CliRunner().invoke(app, ["bag", "ego", str(bag), "-o", str(ego_file)])
    assert out.exit_code == 0, out.output
    assert len(pd.read_parquet(ego_file)) == 27


# ------------------------------------------------------------------------------ integrity
def test_jpeg_structure_check_accepts_valid_encodings_and_flags_flipped_bytes() -> None:
    import cv2

    from prlp.bags.integrity import jpeg_problem

    rng = np.random.default_rng(0)
    img = cv2.GaussianBlur(rng.integers(0, 256, (240, 320, 3), dtype=np.uint8), (5, 5), 0)
    for progressive in (0, 1):
        for restart in (0, 4):
            ok, enc = cv2.imencode(
                ".jpg",
                img,
                [cv2.IMWRITE_JPEG_PROGRESSIVE, progressive, cv2.IMWRITE_JPEG_RST_INTERVAL, restart],
            )
            assert ok and jpeg_problem(enc.tobytes()) is None, (progressive, restart)
    for seed in range(5):  # 2,000 flipped bytes (the damage) in the middle
        data = np.frombuffer(enc.tobytes(), np.uint8).copy()
        mid = len(data) // 2
        flips = np.random.default_rng(seed).integers(1, 256, 2000, dtype=np.uint8)
        data[mid - 1000 : mid + 1000] ^= flips
        assert jpeg_problem(data.tobytes()) is not None, seed
    assert jpeg_problem(enc.tobytes()[: len(enc) // 2]) is not None  # cut short
    assert jpeg_problem(b"not a jpeg") == "no JPEG start-of-image marker"


def test_mcap_crc_check_passes_recorded_crcs_and_names_the_damaged_chunk(tmp_path: Path) -> None:
    from prlp.bags.fixtures import record_mcap_crcs
    from prlp.bags.integrity import check_mcap, mcap_files

    bag = _bag(tmp_path, "mcap", sweeps=4)
    file = mcap_files(bag)[0]
    check_mcap(file)  # no CRC recorded (rosbags writes 0): nothing to check, structure fine
    record_mcap_crcs(bag)
    check_mcap(file)
    data = bytearray(file.read_bytes())
    data[len(data) // 2] ^= 0xFF
    file.write_bytes(bytes(data))
    with pytest.raises(BagError, match=r"corrupt chunk at byte \d+: CRC mismatch"):
        check_mcap(file, bag=bag)
    file.write_bytes(bytes(data[: len(data) - 40]))
    with pytest.raises(BagError, match="truncated or corrupt mcap file"):
        check_mcap(file, bag=bag)


def _ns(**kw):
    from types import SimpleNamespace

    return SimpleNamespace(**kw)


def _header(t: float):
    return _ns(stamp=_ns(sec=int(t), nanosec=round((t % 1) * 1e9)))


def _quat(yaw: float):
    return _ns(x=0.0, y=0.0, z=float(np.sin(yaw / 2)), w=float(np.cos(yaw / 2)))


def _odom(t: float, x: float, twist_x: float, twist_y: float, yaw: float = 0.0):
    return _ns(
        header=_header(t),
        pose=_ns(pose=_ns(position=_ns(x=x, y=0.0), orientation=_quat(yaw))),
        twist=_ns(twist=_ns(linear=_ns(x=twist_x, y=twist_y), angular=_ns(z=0.0))),
    )


def test_ego_speed_of_pose_only_odometry_and_of_a_yawed_child_frame() -> None:
    """SLAM/LIO odometry leaves the twist at zero; an IMU-frame twist carries speed along y."""
    from prlp.bags.ego import _odometry_table

    t = np.arange(0, 2, 0.1)
    pose_only = _odometry_table([_odom(s, 10.0 * s, 0.0, 0.0) for s in t])
    np.testing.assert_allclose(pose_only["speed"], 10.0, rtol=1e-6)
    yawed = _odometry_table([_odom(s, 10.0 * s, 0.0, -10.0, yaw=np.pi / 2) for s in t])
    np.testing.assert_allclose(yawed["speed"], 10.0)
    reversing = _odometry_table([_odom(s, -2.0 * s, -2.0, 0.0) for s in t])
    np.testing.assert_allclose(reversing["speed"], -2.0)
    standing = _odometry_table([_odom(s, 0.0, 0.0, 0.0) for s in t])
    assert (standing["speed"] == 0).all()


def _fix(t: float, north_m: float):
    lat = np.degrees(north_m / 6_378_137.0)
    return _ns(header=_header(t), status=_ns(status=0), latitude=float(lat), longitude=0.0)


def _imu(t: float, known: bool):
    return _ns(
        header=_header(t),
        orientation=_quat(0.0) if known else _ns(x=0.0, y=0.0, z=0.0, w=0.0),
        orientation_covariance=np.array([0.01 if known else -1.0] + [0.0] * 8),
        angular_velocity=_ns(z=0.0),
    )


def test_gps_ego_ignores_an_unknown_imu_orientation_and_repeated_fixes() -> None:
    from prlp.bags.ego import _gps_table

    t = np.arange(0, 3, 0.1)
    north = [_fix(s, 10.0 * s) for s in t]
    course = _gps_table(north, [_imu(s, known=False) for s in t])
    np.testing.assert_allclose(course["yaw"], np.pi / 2, atol=1e-6)  # driving north
    trusted = _gps_table(north, [_imu(s, known=True) for s in t])
    np.testing.assert_allclose(trusted["yaw"], 0.0, atol=1e-9)  # the IMU's, when it has one
    # a 1 Hz receiver published at 10 Hz: the repeats are dropped, the speed stays 10 m/s
    repeated = [_fix(s, 10.0 * np.floor(s)) for s in t]
    table = _gps_table(repeated, [])
    assert len(table) == 3
    np.testing.assert_allclose(table["speed"], 10.0, rtol=1e-6)


def test_ego_at_a_sweep_comes_from_the_messages_up_to_it() -> None:
    """Dead-reckoned from the newest message at or before the stamp, never from the next one."""
    from prlp.bags.ego import PastEgo

    speed, rate = 2.0, 0.5  # a constant-speed, constant-turn-rate arc of radius 4 m
    t = np.array([0.0, 1.0, 2.0])
    arc = pd.DataFrame(
        {
            "stamp_ns": (t * 1e9).astype(np.int64),
            "x": 4.0 * np.sin(rate * t),
            "y": 4.0 * (1 - np.cos(rate * t)),
            "yaw": rate * t,
            "speed": speed,
            "yaw_rate": rate,
        }
    )
    state = PastEgo(arc).at(1_600_000_000)
    assert state is not None
    assert (state.x, state.y) == pytest.approx((4.0 * np.sin(0.8), 4.0 * (1 - np.cos(0.8))))
    assert state.yaw == pytest.approx(0.8) and state.speed == speed
    later = arc.assign(x=arc["x"].where(arc.index < 2, 99.0), speed=[2.0, 2.0, 7.0])
    assert PastEgo(later).at(1_600_000_000) == state  # the message at 2 s is not read at 1.6 s
    straight = PastEgo(arc.assign(yaw_rate=0.0, yaw=0.0, y=0.0, x=2.0 * t)).at(500_000_000)
    assert straight is not None and straight.x == pytest.approx(1.0) and straight.y == 0.0
    first = PastEgo(arc).at(-200_000_000)  # before the first message (within the gap): held
    assert first is not None and first.x == 0.0
    assert PastEgo(arc).at(-600_000_000) is None and PastEgo(arc).at(2_600_000_000) is None


def test_gps_ego_takes_the_newest_imu_sample_at_or_before_each_fix() -> None:
    from prlp.bags.ego import _gps_table

    fixes = [_fix(s, 10.0 * s) for s in np.arange(0, 3, 1.0)]
    imus = [_imu(s, known=False) for s in np.arange(0.05, 3, 0.1)]
    for i, imu in enumerate(imus):
        imu.angular_velocity.z = float(i)  # a rate that names its sample
    table = _gps_table(fixes, imus)
    # fix 0 precedes every IMU sample (the GPS rate, 0 driving straight); fix 1 s takes the
    # sample at 0.95 s (index 9), not the one at 1.05 s
    np.testing.assert_allclose(table["yaw_rate"], [0.0, 9.0, 19.0])


def test_a_lidar_on_another_clock_than_the_odometry_is_refused(tmp_path: Path) -> None:
    """GPS vs UTC time: every sweep 18 s after the odometry ends; no frame would get ego."""
    from prlp.bags.fixtures import START_NS

    stamps = [START_NS + 18_000_000_000 + k * 100_000_000 for k in range(5)]
    bag = make_bag(tmp_path / "clock.mcap", "mcap", lidar_stamps=stamps)
    with pytest.raises(BagError, match=r"falls within the stamps of /odom.*the two clocks differ"):
        list(iter_frames(bag))
    stats = FrameStats()
    frames = list(iter_frames(make_bag(tmp_path / "ok.mcap", "mcap"), stats=stats))
    assert frames and stats.frames_without_ego == 0


def test_autodetect_prefers_the_raw_sensor_streams() -> None:
    from prlp.bags import msgs
    from prlp.bags.sensors import autodetect

    found = autodetect(
        {
            "/points_ground": msgs.POINTCLOUD2,
            "/camera/depth/color/points": msgs.POINTCLOUD2,
            "/points_raw": msgs.POINTCLOUD2,
            "/camera/aligned_depth_to_color/image_raw": msgs.IMAGE,
            "/camera/color/image_raw": msgs.IMAGE,
        }
    )
    assert found.lidar == "/points_raw" and found.camera_image == "/camera/color/image_raw"
    assert autodetect({"/points_ground": msgs.POINTCLOUD2}).lidar == "/points_ground"  # the only


def test_an_unusable_autodetected_camera_does_not_cost_a_lidar_bag(tmp_path, monkeypatch) -> None:
    """A Bayer camera: the LiDAR detector never reads images, so the bag is ingested without it;
    a detector that reads images (or a sensors file naming the camera) still refuses it."""
    from prlp.bags.ingest import ingest_bag
    from prlp.bags.write import BagWriter
    from prlp.config import IngestParams

    plain = BagWriter.image

    def bayer(self, *args, **kwargs):
        message = plain(self, *args, **kwargs)
        message.encoding = "bayer_rggb8"
        return message

    monkeypatch.setattr(BagWriter, "image", bayer)
    bag = make_bag(tmp_path / "bayer.mcap", "mcap", camera_hz=10.0)
    stats = FrameStats()
    frames = list(iter_frames(bag, needs_images=False, stats=stats))
    assert frames and all(f.image is None for f in frames)
    assert "'bayer_rggb8'" in stats.camera_skipped and "camera_image" not in stats.topics
    with pytest.raises(BagError, match="'bayer_rggb8' is not supported"):
        list(iter_frames(bag))
    assert ingest_bag(bag, None, perceive=fixed_track_perceive).ok
    hog = ingest_bag(bag, None, IngestParams(detector="hog"), perceive=fixed_track_perceive)
    assert hog.row.status == "quarantined" and "bayer_rggb8" in hog.row.error
