"""Corpus of bad bags, built from real synthetic drives (``prlp.sim``) and then damaged.

:func:`base_bags` records one short synthetic drive per format (ROS 1, ROS 2 sqlite3, ROS 2
mcap) with LiDAR, a JPEG camera, camera info, odometry and ``/tf_static``. :func:`build_corpus`
derives every bad input of issue 11 from them, either by damaging bytes (truncation, corrupt
chunk/index, zero bytes, wrong extension, path tricks in ``metadata.yaml``, 2,000 flipped bytes
in an mcap with and without recorded CRCs) or by re-recording
the drive message by message with one edit (:func:`rewrite`: unknown message type, missing
topic, duplicate or backwards timestamps, NaN/inf or empty clouds, images of the wrong size,
zero focal length).

Each :class:`BadBag` says which words its error must contain. A few entries are *tolerated*
inputs (``expect_ok``): damage the policy absorbs without losing the bag (some NaN points).
"""

from __future__ import annotations

import copy
import shutil
import struct
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from prlp.bags import msgs
from prlp.bags.write import FORMATS, BagWriter, Format

SUFFIX = {"ros1": ".bag", "sqlite3": ".sqlite3", "mcap": ".mcap"}
LIDAR = "/velodyne_points"
IMAGE = "/camera/image_raw/compressed"
INFO = "/camera/camera_info"
ODOM = "/odom"

# (topic, msgtype, log_time_ns, message) → replacement messages (empty list = drop it)
Message = tuple[str, str, int, Any]
Edit = Callable[[Message, int, BagWriter], list[Message]]


@dataclass(frozen=True)
class BadBag:
    """One bad input of the corpus.

    Attributes:
        path: The damaged bag (file or ROS 2 folder).
        kind: Damage kind (``truncated``, ``corrupt_chunk`` ...).
        fmt: Format it was derived from.
        expect: Substrings its error must contain (one of each tuple entry's alternatives).
        expect_ok: The bag is valid input (damage tolerated); it must be ingested.
        sensors: A sensors file to ingest it with (None = autodetect).
    """

    path: Path
    kind: str
    fmt: str
    expect: tuple[tuple[str, ...], ...] = ()
    expect_ok: bool = False
    sensors: Path | None = None
    notes: dict[str, Any] = field(default_factory=dict)

    @property
    def name(self) -> str:
        """File or folder name of the bag."""
        return self.path.name


def sensors_file(path: Path) -> Path:
    """The sensors file of the base drives (what ``prlp synth`` writes beside its bags)."""
    from prlp.bags.sensors import dump_sensors
    from prlp.sim.drive import synthetic_sensors

    return dump_sensors(synthetic_sensors(_options()), path)


def _options() -> Any:
    from prlp.sim.drive import DriveOptions
    from prlp.sim.lidar import LidarModel

    return DriveOptions(
        camera_hz=5.0, image="jpeg", detections=False, lidar=LidarModel(azimuth_steps=600)
    )


def base_bags(out: Path, duration_s: float = 0.6) -> dict[str, Path]:
    """One short synthetic drive per format (truth tables removed: they are not bag files)."""
    from prlp.sim.drive import write_drive

    opts = _options()
    bags = {}
    for i, fmt in enumerate(FORMATS):
        bag = out / f"base_{fmt}{SUFFIX[fmt]}"
        write_drive(bag, "crossing", fmt, seed=11 + i, duration_s=duration_s, options=opts)
        for extra in out.glob(f"{bag.name}.*"):
            extra.unlink()
        bags[fmt] = bag
    return bags


def copy_bag(src: Path, dst: Path) -> Path:
    """Copy a bag file or ROS 2 folder."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    if src.is_dir():
        shutil.copytree(src, dst)
    else:
        shutil.copy2(src, dst)
    return dst


def storage_file(bag: Path) -> Path:
    """The file holding the messages: the ``.bag`` itself, or the ROS 2 folder's storage file."""
    if bag.is_file():
        return bag
    return next(p for p in sorted(bag.iterdir()) if p.suffix in (".mcap", ".db3"))


def read_all(bag: Path) -> list[Message]:
    """Every message of a bag, deserialized, in log-time order."""
    from rosbags.highlevel import AnyReader

    from prlp.bags.msgs import typestore

    with AnyReader([bag], default_typestore=typestore(2)) as reader:
        return [
            (c.topic, c.msgtype, t, reader.deserialize(raw, c.msgtype))
            for c, t, raw in reader.messages()
        ]


_MESSAGES: dict[Path, list[Message]] = {}


def rewrite(src: Path, dst: Path, fmt: Format, edit: Edit) -> Path:
    """Re-record ``src`` as ``dst`` with ``edit`` applied to every message.

    ``edit((topic, msgtype, log_ns, msg), index_on_topic, writer)`` returns the messages to
    write instead (``[]`` drops it); it gets a copy of the message and may change it. Messages
    keep their log-time order.
    """
    if src not in _MESSAGES:
        _MESSAGES[src] = read_all(src)
    counts: dict[str, int] = {}
    with BagWriter(dst, fmt) as bag:
        bag.store.register(_CUSTOM)
        for topic, msgtype, log_ns, msg in _MESSAGES[src]:
            index = counts.get(topic, 0)
            counts[topic] = index + 1
            message = (topic, msgtype, log_ns, copy.deepcopy(msg))
            for topic_, msgtype_, log_ns_, msg_ in edit(message, index, bag):
                bag.write(topic_, msgtype_, log_ns_, msg_)
    return dst


_CUSTOM_TYPE = "acme_msgs/msg/Blob"
_CUSTOM: dict[str, Any] = {}


def _init_custom() -> None:
    from rosbags.typesys import get_types_from_msg

    _CUSTOM.update(get_types_from_msg("uint8[] payload\n", _CUSTOM_TYPE))


_init_custom()


def _stamp(bag: BagWriter, ns: int) -> Any:
    return bag.store.types["builtin_interfaces/msg/Time"](
        sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000)
    )


def _with_stamp(msg: Any, bag: BagWriter, ns: int) -> Any:
    msg.header.stamp = _stamp(bag, ns)
    return msg


def _header_ns(msg: Any) -> int:
    s = msg.header.stamp
    return int(s.sec) * 1_000_000_000 + int(s.nanosec)


def _cloud_points(msg: Any) -> np.ndarray:
    from prlp.bags.decode import pointcloud2_xyzi

    return pointcloud2_xyzi(msg)


def _cloud_like(bag: BagWriter, msg: Any, points: np.ndarray) -> Any:
    return bag.pointcloud2(_header_ns(msg), msg.header.frame_id, points, LIDAR)


# ----------------------------------------------------------------------------- edits


def edit_unknown_type(m: Message, i: int, bag: BagWriter) -> list[Message]:
    """The LiDAR topic recorded with a custom type nobody knows."""
    if m[0] == LIDAR:
        blob = bag.store.types[_CUSTOM_TYPE](payload=np.zeros(8, np.uint8))
        return [(m[0], _CUSTOM_TYPE, m[2], blob)]
    return [m]


def drop_topics(*topics: str) -> Edit:
    """Leave out every message of ``topics``."""

    def edit(m: Message, i: int, bag: BagWriter) -> list[Message]:
        return [] if m[0] in topics else [m]

    return edit


def edit_duplicate_stamps(m: Message, i: int, bag: BagWriter) -> list[Message]:
    """Sweep 3 recorded twice with the same header stamp (a merged or replayed recording)."""
    if m[0] == LIDAR and i == 3:
        return [m, m]
    return [m]


def edit_backwards(m: Message, i: int, bag: BagWriter) -> list[Message]:
    """Sweep 4 claims a header stamp 0.25 s before sweep 3."""
    if m[0] == LIDAR and i == 4:
        return [(m[0], m[1], m[2], _with_stamp(m[3], bag, _header_ns(m[3]) - 250_000_000))]
    return [m]


def edit_odom_backwards(m: Message, i: int, bag: BagWriter) -> list[Message]:
    """Odometry message 10 jumps 1 s back in header time."""
    if m[0] == ODOM and i == 10:
        return [(m[0], m[1], m[2], _with_stamp(m[3], bag, _header_ns(m[3]) - 1_000_000_000))]
    return [m]


def cloud_edit(change: Callable[[np.ndarray, int], np.ndarray]) -> Edit:
    """Replace the points of every sweep by ``change(points, sweep index)``."""

    def edit(m: Message, i: int, bag: BagWriter) -> list[Message]:
        if m[0] != LIDAR:
            return [m]
        return [(m[0], m[1], m[2], _cloud_like(bag, m[3], change(_cloud_points(m[3]), i)))]

    return edit


def _all_nan_at(k: int) -> Callable[[np.ndarray, int], np.ndarray]:
    def change(p: np.ndarray, i: int) -> np.ndarray:
        if i == k:
            p = p.copy()
            p[:, 0] = np.nan
            p[::2, 1] = np.inf
        return p

    return change


def _some_bad(p: np.ndarray, i: int) -> np.ndarray:
    p = p.copy()
    p[:5, 0], p[5:10, 1], p[10:15, 2] = np.nan, np.inf, -np.inf
    return p


def _empty_at(k: int | None) -> Callable[[np.ndarray, int], np.ndarray]:
    def change(p: np.ndarray, i: int) -> np.ndarray:
        return p[:0] if k is None or i == k else p

    return change


def edit_image_size(m: Message, i: int, bag: BagWriter) -> list[Message]:
    """JPEG images of 160×120 while camera_info says 640×480."""
    if m[0] != IMAGE:
        return [m]
    import cv2

    img = np.full((120, 160, 3), 90, np.uint8)
    ok, data = cv2.imencode(".jpg", img)
    assert ok
    msg = m[3]
    msg.data = np.frombuffer(data.tobytes(), np.uint8)
    return [m]


def edit_raw_image_short(m: Message, i: int, bag: BagWriter) -> list[Message]:
    """Raw images whose payload is shorter than height × step (the topic's type becomes Image)."""
    if m[0] != IMAGE:
        return [m]
    img = np.full((480, 640, 3), 90, np.uint8)
    msg = bag.image(_header_ns(m[3]), m[3].header.frame_id, img, IMAGE)
    msg.data = msg.data[: len(msg.data) // 2]
    return [(IMAGE, msgs.IMAGE, m[2], msg)]


def edit_zero_focal(m: Message, i: int, bag: BagWriter) -> list[Message]:
    """camera_info with K and P all zeros."""
    if m[0] != INFO:
        return [m]
    msg = m[3]
    for name in ("k", "p", "K", "P"):
        if hasattr(msg, name):
            setattr(msg, name, np.zeros_like(getattr(msg, name)))
    return [m]


def edit_nan_odom(m: Message, i: int, bag: BagWriter) -> list[Message]:
    """Odometry message 5 with a NaN position."""
    if m[0] == ODOM and i == 5:
        m[3].pose.pose.position.x = float("nan")
    return [m]


# ----------------------------------------------------------------------------- byte damage


def truncate(src: Path, dst: Path, fraction: float | int) -> Path:
    """Copy ``src`` and cut its storage file at ``fraction`` of its size (or at a byte offset)."""
    copy_bag(src, dst)
    file = storage_file(dst)
    data = file.read_bytes()
    cut = int(fraction) if fraction >= 1 else int(len(data) * fraction)
    file.write_bytes(data[:cut])
    return dst


def zero_bytes(src: Path, dst: Path, which: str = "storage") -> Path:
    """Copy ``src`` and empty its storage file (or ``metadata.yaml``)."""
    copy_bag(src, dst)
    target = dst / "metadata.yaml" if which == "metadata" else storage_file(dst)
    target.write_bytes(b"")
    return dst


def corrupt_ros1_chunk(src: Path, dst: Path) -> Path:
    """Overwrite the header of the first message record inside the first chunk of a ROS 1 bag."""
    data = bytearray(src.read_bytes())
    first = data.find(b"op=\x02", 13 + 4096)
    assert first > 0
    data[first - 12 : first] = b"\xff" * 12
    dst.write_bytes(bytes(data))
    return dst


def corrupt_ros1_index(src: Path, dst: Path) -> Path:
    """Overwrite the chunk-info/connection records at the end of a ROS 1 bag (its index)."""
    data = bytearray(src.read_bytes())
    index_pos = _ros1_header_fields(bytes(data))["index_pos"]
    data[index_pos : index_pos + 64] = b"\xa5" * 64
    dst.write_bytes(bytes(data))
    return dst


def _ros1_header_fields(data: bytes) -> dict[str, int]:
    """The integer fields of a ROS 1 bag's header record (``index_pos``, counts)."""
    (hlen,) = struct.unpack_from("<I", data, 13)
    pos, end, out = 17, 17 + hlen, {}
    while pos < end:
        (flen,) = struct.unpack_from("<I", data, pos)
        name, _, value = data[pos + 4 : pos + 4 + flen].partition(b"=")
        if len(value) in (4, 8):
            out[name.decode()] = int.from_bytes(value, "little")
        pos += 4 + flen
    return out


def _mcap_records(data: bytes) -> Iterable[tuple[int, int, int]]:
    pos = 8
    while pos + 9 <= len(data):
        op = data[pos]
        length = struct.unpack_from("<Q", data, pos + 1)[0]
        yield pos, op, length
        if op == 0x02:  # footer
            return
        pos += 9 + length


def corrupt_mcap_chunk(src: Path, dst: Path) -> Path:
    """Overwrite the start of the records inside the first Chunk of an mcap bag."""
    copy_bag(src, dst)
    file = storage_file(dst)
    data = bytearray(file.read_bytes())
    pos = next(p for p, op, _ in _mcap_records(bytes(data)) if op == 0x06)
    comp_len = struct.unpack_from("<I", data, pos + 9 + 28)[0]
    records = pos + 9 + 28 + 4 + comp_len + 8
    data[records : records + 16] = b"\xff" * 16
    file.write_bytes(bytes(data))
    return dst


def corrupt_mcap_index(src: Path, dst: Path) -> Path:
    """Overwrite the summary section (chunk indexes, statistics) of an mcap bag."""
    copy_bag(src, dst)
    file = storage_file(dst)
    data = bytearray(file.read_bytes())
    # footer: opcode(1) len(8) summary_start(8) summary_offset_start(8) crc(4), then magic(8)
    footer = len(data) - 8 - (1 + 8 + 20)
    summary_start = struct.unpack_from("<Q", data, footer + 9)[0]
    end = footer
    rng = np.random.default_rng(1)
    data[summary_start:end] = rng.integers(0, 256, end - summary_start, np.uint8).tobytes()
    file.write_bytes(bytes(data))
    return dst


def corrupt_sqlite_pages(src: Path, dst: Path) -> Path:
    """Overwrite 8 KiB in the middle of a ROS 2 sqlite3 database."""
    copy_bag(src, dst)
    file = storage_file(dst)
    data = bytearray(file.read_bytes())
    mid = len(data) // 2
    data[mid : mid + 8192] = np.random.default_rng(0).integers(0, 256, 8192, np.uint8).tobytes()
    file.write_bytes(bytes(data))
    return dst


def corrupt_sqlite_schema(src: Path, dst: Path) -> Path:
    """Overwrite the first page after the sqlite header (the schema table)."""
    copy_bag(src, dst)
    file = storage_file(dst)
    data = bytearray(file.read_bytes())
    data[100:4096] = b"\x00" * (4096 - 100)
    file.write_bytes(bytes(data))
    return dst


def metadata_paths(src: Path, dst: Path, relative: str) -> Path:
    """Copy a ROS 2 bag and make ``metadata.yaml`` name its storage file as ``relative``."""
    copy_bag(src, dst)
    meta = dst / "metadata.yaml"
    storage = storage_file(dst).name
    meta.write_text(meta.read_text().replace(f"- {storage}", f"- {relative}"))
    return dst


# ----------------------------------------------------------------------------- the corpus


def build_corpus(out: Path, bases: dict[str, Path]) -> list[BadBag]:
    """Write every bad input under ``out`` (one folder per kind) and describe it."""
    corpus: list[BadBag] = []
    truncated = ("truncated or corrupt", "corrupt chunk", "malformed", "empty")

    def add(path: Path, kind: str, fmt: str, *expect: tuple[str, ...], **kw: Any) -> None:
        corpus.append(BadBag(path, kind, fmt, tuple(expect), **kw))

    for fmt, base in bases.items():
        sfx = SUFFIX[fmt]
        size = storage_file(base).stat().st_size
        tail = 0.9 if fmt == "sqlite3" else size - 100  # sqlite's last pages may be free space
        for label, cut in (("head", 64), ("q1", 0.25), ("half", 0.5), ("tail", tail)):
            add(truncate(base, out / f"trunc_{label}_{fmt}{sfx}", cut), "truncated", fmt, truncated)
        if fmt != "ros1":
            add(
                zero_bytes(base, out / f"zero_storage_{fmt}{sfx}"),
                "zero_bytes",
                fmt,
                ("empty", "truncated or corrupt"),
            )
            add(
                zero_bytes(base, out / f"zero_meta_{fmt}{sfx}", "metadata"),
                "zero_bytes",
                fmt,
                ("metadata", "truncated or corrupt"),
            )
            storage = storage_file(base).name
            add(
                metadata_paths(base, out / f"dotdot_{fmt}{sfx}", f"../{storage}"),
                "path_traversal",
                fmt,
                expect_ok=True,
            )
            add(
                metadata_paths(base, out / f"abspath_{fmt}{sfx}", f"/tmp/{storage}"),
                "path_traversal",
                fmt,
                expect_ok=True,
            )
        edits: list[tuple[str, Edit, tuple[tuple[str, ...], ...], dict[str, Any]]] = [
            ("unknown_type", edit_unknown_type, (("message type",), (_CUSTOM_TYPE,)), {}),
            ("missing_lidar", drop_topics(LIDAR), (("lidar topic /velodyne_points",),), {}),
            ("duplicate_stamps", edit_duplicate_stamps, (("duplicate",), (LIDAR,)), {}),
            ("backwards", edit_backwards, (("time goes backwards on /velodyne_points",),), {}),
            ("odom_backwards", edit_odom_backwards, (("time goes backwards on /odom",),), {}),
            ("nan_cloud", cloud_edit(_all_nan_at(2)), (("all", "NaN/inf"), (LIDAR,)), {}),
            ("nan_odom", edit_nan_odom, (("NaN/inf",), (ODOM,)), {}),
            ("empty_clouds", cloud_edit(_empty_at(None)), (("no points", "empty"), (LIDAR,)), {}),
            ("image_size", edit_image_size, (("160x120", "size"), (IMAGE,)), {}),
            ("image_short", edit_raw_image_short, (("payload",), (IMAGE,)), {}),
            ("zero_focal", edit_zero_focal, (("focal length",), (INFO,)), {}),
        ]
        for kind, edit, expect, kw in edits:
            add(rewrite(base, out / f"{kind}_{fmt}{sfx}", fmt, edit), kind, fmt, *expect, **kw)
        # tolerated: a few NaN/inf points (dropped and counted), one empty sweep
        add(
            rewrite(base, out / f"some_nan_{fmt}{sfx}", fmt, cloud_edit(_some_bad)),
            "some_nan_points",
            fmt,
            expect_ok=True,
        )
        add(
            rewrite(base, out / f"one_empty_{fmt}{sfx}", fmt, cloud_edit(_empty_at(2))),
            "one_empty_cloud",
            fmt,
            expect_ok=True,
        )
    ros1 = bases["ros1"]
    out.mkdir(parents=True, exist_ok=True)
    add(corrupt_ros1_chunk(ros1, out / "chunk_ros1.bag"), "corrupt_chunk", "ros1", truncated)
    add(corrupt_ros1_index(ros1, out / "index_ros1.bag"), "corrupt_index", "ros1", truncated)
    add(
        corrupt_mcap_chunk(bases["mcap"], out / "chunk_mcap.mcap"),
        "corrupt_chunk",
        "mcap",
        truncated,
    )
    add(
        corrupt_mcap_index(bases["mcap"], out / "index_mcap.mcap"),
        "corrupt_index",
        "mcap",
        truncated,
    )
    add(
        corrupt_sqlite_pages(bases["sqlite3"], out / "pages_sqlite3.sqlite3"),
        "corrupt_chunk",
        "sqlite3",
        truncated,
    )
    add(
        corrupt_sqlite_schema(bases["sqlite3"], out / "schema_sqlite3.sqlite3"),
        "corrupt_index",
        "sqlite3",
        truncated,
    )
    # 2,000 flipped bytes in the middle of an mcap (issue 17): no CRC recorded (rosbags writes
    # none: the decoded data's plausibility must catch it), and with the CRCs a recorder writes
    from prlp.bags.fixtures import flip_bytes, record_mcap_crcs

    flipped = copy_bag(bases["mcap"], out / "flipped_mcap.mcap")
    flip_bytes(flipped, 2000, seed=0)
    add(flipped, "flipped_bytes", "mcap", ("corrupt", "implausible", "NaN/inf"))
    crc = record_mcap_crcs(copy_bag(bases["mcap"], out / "flipped_crc_mcap.mcap"))
    flip_bytes(crc, 2000, seed=0)
    add(crc, "flipped_bytes", "mcap", ("CRC mismatch",))
    zero = out / "zero_ros1.bag"
    zero.write_bytes(b"")
    add(zero, "zero_bytes", "ros1", ("empty",))
    # wrong extensions: ROS 1 data named .mcap / .db3, an mcap file named .bag (each with its own
    # content: a copy of another bag would be the same bag, deduplicated by content)
    from prlp.bags.fixtures import make_bag

    small = out / "small"
    for name, fmt, sweeps in (
        ("ros1_as.mcap", "ros1", 3),
        ("ros1_as.db3", "ros1", 4),
        ("mcap_as.bag", "mcap", 3),
    ):
        src = make_bag(small / f"{name}.{fmt}", fmt, sweeps=sweeps)  # type: ignore[arg-type]
        target = out / name
        shutil.copy2(storage_file(src), target)
        add(
            target,
            "wrong_extension",
            "ros1" if "ros1" in name else "mcap",
            (*truncated, "not a bag"),
        )
    return corpus
