"""Bad bags: each gives a clear error naming the bag and the problem, is recorded as failed in
the manifest, and the other bags of the run go on.

Policy (see prlp/bags/stream.py): truncated/corrupt/empty bags, missing topics, unexpected message
types, header time going backwards, a cloud whose points are all NaN/inf and a camera_info with
a zero focal length fail the bag. Individual NaN/inf points are dropped and counted.
"""

from __future__ import annotations

import shutil
import struct
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from prlp.bags.fixtures import START_NS, fixed_track_perceive, make_bag
from prlp.bags.ingest import ingest_bags
from prlp.bags.partitions import collect_tracks
from prlp.bags.sensors import Sensors
from prlp.bags.write import BagWriter
from prlp.errors import EXIT_PARTIAL, InputError

GOOD_ROWS = 5


_standin = fixed_track_perceive


_GOOD: list[Path] = []


@pytest.fixture(scope="module", autouse=True)
def _good_bags(tmp_path_factory: pytest.TempPathFactory) -> None:
    """Two good bags shared by the module: every run is good1, the bad bag, good2."""
    root = tmp_path_factory.mktemp("good")
    _GOOD[:] = [
        make_bag(root / "good1.bag", "ros1"),
        make_bag(root / "good2.mcap", "mcap", sweeps=6),
    ]


def _run(tmp_path: Path, bad: Path, sensors: Sensors | None = None) -> tuple[str, pd.DataFrame]:
    """Ingest a good bag, the bad one and another good bag; return the bad bag's error."""
    good1, good2 = _GOOD
    tmp_path.mkdir(parents=True, exist_ok=True)
    out = tmp_path / "out"
    if sensors is not None:
        import yaml

        sensors_file = tmp_path / "sensors.yaml"
        sensors_file.write_text(yaml.safe_dump(sensors.model_dump(exclude_none=True)))
    manifest = ingest_bags(
        [good1, bad, good2],
        out,
        sensors_file if sensors else None,
        progress=False,
        perceive=_standin,
    )
    statuses = [r.status for r in manifest.rows]
    assert statuses == ["ingested", "quarantined", "ingested"], manifest.rows
    row = manifest.rows[1]
    assert row.error.startswith(str(bad)), row.error  # names the bag first
    assert row.tracks == 0 and row.partition is None
    assert row.error_type == "BagError"  # the exception type, recorded by type
    written = pd.read_parquet(out / "manifest.parquet")
    by_id = written.set_index("bag_id")
    assert by_id.loc[row.bag_id, "status"] == "quarantined"
    assert by_id.loc[row.bag_id, "error"] == row.error
    tracks = collect_tracks(out)
    assert sorted(s.rsplit("-", 1)[0] for s in tracks["scene"].unique()) == ["good1", "good2"]
    assert len(tracks) == GOOD_ROWS + 6
    return row.error, written


def _copy(src: Path, dst: Path) -> Path:
    if src.is_dir():
        shutil.copytree(src, dst)
    else:
        shutil.copy(src, dst)
    return dst


def _storage_file(bag: Path) -> Path:
    return bag if bag.is_file() else next(p for p in bag.iterdir() if p.suffix in (".mcap", ".db3"))


@pytest.mark.parametrize("fmt", ["ros1", "sqlite3", "mcap"])
def test_truncated_bag(tmp_path: Path, fmt: str) -> None:
    name = {"ros1": "t.bag", "sqlite3": "t.sqlite3", "mcap": "t.mcap"}[fmt]
    bag = make_bag(tmp_path / "src" / name, fmt, sweeps=10, camera_hz=10.0)
    bad = _copy(bag, tmp_path / name)
    file = _storage_file(bad)
    data = file.read_bytes()
    file.write_bytes(data[: len(data) // 2])
    error, _ = _run(tmp_path, bad)
    assert "truncated or corrupt" in error


def test_corrupt_chunk_ros1(tmp_path: Path) -> None:
    bag = make_bag(tmp_path / "src" / "c.bag", "ros1", sweeps=10, camera_hz=10.0)
    data = bytearray(bag.read_bytes())
    first = data.find(b"op=\x02", 13 + 4096)  # the first message record inside the first chunk
    data[first - 12 : first] = b"\xff" * 12  # destroy its header length and fields
    bad = tmp_path / "c.bag"
    bad.write_bytes(bytes(data))
    error, _ = _run(tmp_path, bad)
    assert "corrupt chunk or message record" in error


def test_corrupt_chunk_mcap(tmp_path: Path) -> None:
    bag = make_bag(tmp_path / "src" / "c.mcap", "mcap", sweeps=10, camera_hz=10.0)
    bad = _copy(bag, tmp_path / "c.mcap")
    file = _storage_file(bad)
    data = bytearray(file.read_bytes())
    pos = 8  # after the magic: walk the records to the first Chunk (opcode 0x06)
    while data[pos] != 0x06:
        pos += 9 + struct.unpack_from("<Q", data, pos + 1)[0]
    comp_len = struct.unpack_from("<I", data, pos + 9 + 28)[0]
    records = pos + 9 + 28 + 4 + comp_len + 8
    data[records : records + 16] = b"\xff" * 16
    file.write_bytes(bytes(data))
    error, _ = _run(tmp_path, bad)
    assert "corrupt chunk or message record" in error


def test_corrupt_sqlite3_pages(tmp_path: Path) -> None:
    bag = make_bag(tmp_path / "src" / "c.sqlite3", "sqlite3", sweeps=10, camera_hz=10.0)
    bad = _copy(bag, tmp_path / "c.sqlite3")
    file = _storage_file(bad)
    data = bytearray(file.read_bytes())
    mid = len(data) // 2
    data[mid : mid + 8192] = np.random.default_rng(0).integers(0, 256, 8192, np.uint8).tobytes()
    file.write_bytes(bytes(data))
    error, _ = _run(tmp_path, bad)
    assert "malformed" in error or "corrupt" in error


def test_empty_bags(tmp_path: Path) -> None:
    zero = tmp_path / "zero.bag"
    zero.write_bytes(b"")
    error, _ = _run(tmp_path, zero)
    assert "empty" in error
    none = tmp_path / "none.mcap"
    with BagWriter(none, "mcap"):
        pass
    error, _ = _run(tmp_path / "b", none)
    assert "bag is empty (no messages)" in error


def test_missing_topic(tmp_path: Path) -> None:
    bad = make_bag(tmp_path / "m.sqlite3", "sqlite3")
    sensors = Sensors(
        lidar="/velodyne_points",
        odometry="/odom",
        camera_image="/cam/image",
        camera_info="/cam/info",
    )
    # the good bags have no camera either: put the bad one in a run of its own sensors map
    from prlp.bags.ingest import ingest_bag

    result = ingest_bag(bad, sensors, perceive=_standin)
    assert not result.ok
    assert result.row.error.startswith(str(bad))
    assert "camera_image topic /cam/image is not in the bag" in result.row.error
    assert "/velodyne_points" in result.row.error  # lists what the bag has
    # and in a run: a LiDAR topic that only the bad bag lacks
    bad2 = make_bag(tmp_path / "cam_only.mcap", "mcap", lidar=False, camera_hz=10.0)
    error, _ = _run(tmp_path / "run", bad2, Sensors(lidar="/velodyne_points", odometry="/odom"))
    assert "lidar topic /velodyne_points is not in the bag" in error


def test_unknown_message_type(tmp_path: Path) -> None:
    bad = make_bag(tmp_path / "u.mcap", "mcap", lidar_msgtype="acme_msgs/msg/Blob")
    error, _ = _run(tmp_path, bad, Sensors(lidar="/velodyne_points", odometry="/odom"))
    assert "lidar topic /velodyne_points has message type acme_msgs/msg/Blob" in error
    assert "expected sensor_msgs/msg/PointCloud2" in error
    error, _ = _run(tmp_path / "auto", _copy(bad, tmp_path / "auto.mcap"))  # autodetect
    assert "no LiDAR or camera topic" in error and "acme_msgs/msg/Blob" in error


def test_time_going_backwards(tmp_path: Path) -> None:
    stamps = [START_NS + k * 100_000_000 for k in range(5)]
    stamps[3] = stamps[1] - 1  # sweep 3 claims to be older than sweep 2
    bad = make_bag(tmp_path / "b.bag", "ros1", lidar_stamps=stamps)
    error, _ = _run(tmp_path, bad)
    assert "time goes backwards on /velodyne_points: message 3 has stamp" in error


def test_nan_inf_points(tmp_path: Path) -> None:
    def some_bad(k: int) -> np.ndarray:
        pts = np.ones((20, 4), np.float32)
        pts[0, 0], pts[1, 1], pts[2, 2] = np.nan, np.inf, -np.inf
        return pts

    def all_bad_at_2(k: int) -> np.ndarray:
        pts = np.ones((20, 4), np.float32)
        if k == 2:
            pts[:, 0] = np.nan
        return pts

    ok = make_bag(tmp_path / "some.mcap", "mcap", cloud=some_bad)
    bad = make_bag(tmp_path / "all.mcap", "mcap", cloud=all_bad_at_2)
    error, _ = _run(tmp_path, bad)
    assert "/velodyne_points message 2: all 20 points are NaN/inf" in error
    m = ingest_bags([ok], tmp_path / "out2", progress=False, perceive=_standin)
    assert m.rows[0].status == "ingested" and m.rows[0].dropped_points == 15  # 3 per sweep, dropped


def test_camera_info_zero_focal_length(tmp_path: Path) -> None:
    bad = make_bag(tmp_path / "f.sqlite3", "sqlite3", camera_hz=10.0, camera_k=np.zeros((3, 3)))
    error, _ = _run(tmp_path, bad)
    assert "/camera/camera_info: camera_info has an invalid focal length (fx=0, fy=0)" in error


def test_not_a_bag_and_missing_path(tmp_path: Path) -> None:
    text = tmp_path / "notes.txt"
    text.write_text("hello")
    error, _ = _run(tmp_path, text)
    assert "not a bag" in error
    # a missing path is not a bad bag but a wrong command: an error, nothing written
    with pytest.raises(InputError, match=r"absent\.bag: no such bag"):
        ingest_bags([_GOOD[0], tmp_path / "absent.bag"], tmp_path / "b", progress=False)
    assert not (tmp_path / "b").exists()


def test_cli_ingest_reports_failed_bags_and_goes_on(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from typer.testing import CliRunner

    from prlp.cli import app

    monkeypatch.chdir(tmp_path)  # built-in params defaults
    good = make_bag(tmp_path / "g.bag", "ros1", sweeps=3)
    bad = tmp_path / "bad.bag"
    bad.write_bytes(good.read_bytes()[:5000])
    result = CliRunner().invoke(
        app, ["ingest", str(good), str(bad), "-o", str(tmp_path / "o"), "--no-progress"]
    )
    assert result.exit_code == EXIT_PARTIAL, result.output  # some bag quarantined: own code
    assert f"quarantined: {bad}: cannot open bag" in result.output
    manifest = pd.read_parquet(tmp_path / "o" / "manifest.parquet")
    assert list(manifest["name"]) == ["bad.bag", "g.bag"]
    assert list(manifest["status"]) == ["quarantined", "ingested"]


def test_cli_ingest_reads_the_sensors_file_beside_the_bags(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """As the ingest flow does: a bad sensors.yaml beside the bag is read and named."""
    from typer.testing import CliRunner

    from prlp.cli import app

    monkeypatch.chdir(tmp_path)
    good = make_bag(tmp_path / "g.bag", "ros1", sweeps=3)
    (tmp_path / "sensors.yaml").write_text("lidar_topic: /velodyne_points\n")  # unknown key
    result = CliRunner().invoke(app, ["ingest", str(good), "-o", "o", "--no-progress"])
    said = f"{result.output} {result.exception}"  # the console script prints the exception
    assert result.exit_code == 1, said
    assert f"{tmp_path / 'sensors.yaml'}: unknown key 'lidar_topic'" in said
    assert not (tmp_path / "o").exists()  # nothing written
    (tmp_path / "sensors.yaml").unlink()
    result = CliRunner().invoke(app, ["ingest", str(good), "-o", "o", "--no-progress"])
    assert result.exit_code == 0, result.output  # no file: topics found by message type


def test_cli_ingest_of_only_bad_bags_says_nothing_was_ingested(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from typer.testing import CliRunner

    from prlp.cli import app

    monkeypatch.chdir(tmp_path)
    bad = tmp_path / "bad.bag"
    bad.write_bytes(make_bag(tmp_path / "g.bag", "ros1", sweeps=3).read_bytes()[:5000])
    result = CliRunner().invoke(app, ["ingest", str(bad), "-o", "o", "--no-progress"])
    assert result.exit_code == EXIT_PARTIAL, result.output
    assert "no bag ingested" in result.output and "wrote" not in result.output


def test_duplicate_sweep_stamps(tmp_path: Path) -> None:
    stamps = [START_NS + k * 100_000_000 for k in range(5)]
    stamps[2] = stamps[1]
    bad = make_bag(tmp_path / "dup.mcap", "mcap", lidar_stamps=stamps)
    error, _ = _run(tmp_path, bad)
    assert "duplicate timestamp on /velodyne_points: message 2" in error


def test_all_clouds_empty(tmp_path: Path) -> None:
    bad = make_bag(tmp_path / "e.bag", "ros1", cloud=lambda k: np.zeros((0, 4), np.float32))
    error, _ = _run(tmp_path, bad)
    assert "/velodyne_points: all 5 point clouds are empty" in error


def test_image_size_differs_from_camera_info(tmp_path: Path) -> None:
    bad = make_bag(tmp_path / "s.sqlite3", "sqlite3", camera_hz=10.0, info_size=(640, 480))
    error, _ = _run(tmp_path, bad)
    assert "image size 320x240 differs from /camera/camera_info's 640x480" in error
